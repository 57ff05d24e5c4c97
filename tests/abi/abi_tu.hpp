#pragma once
// The interface between test_abi_mixed_isa's translation units: abi_native.cpp
// is compiled with -march=native, the rest with the default flags. Library
// objects cross between them both ways.
#include <cstddef>
#include <presentpostures/resample.hpp>
#include <vector>

namespace abi_test {

/// What one translation unit sees of the library's types.
struct Layout {
  std::size_t block_double_size, block_double_align, block_float_size, quaternion_align, series_size,
      streaming_size, streaming_align;
  bool operator==(const Layout& o) const {
    return block_double_size == o.block_double_size && block_double_align == o.block_double_align &&
           block_float_size == o.block_float_size && quaternion_align == o.quaternion_align &&
           series_size == o.series_size && streaming_size == o.streaming_size &&
           streaming_align == o.streaming_align;
  }
};

Layout native_layout();
/// Batch-resamples a series built in another translation unit.
presentpostures::ResampledFrames<double> native_batch(
    const presentpostures::FrameGrid& grid, const std::vector<presentpostures::OrientationSeriesd>& series);
/// Pushes samples from..to-1 into a resampler constructed in another
/// translation unit and pulls whatever frames are ready into `frames`.
void native_push(presentpostures::StreamingResamplerd& resampler,
                 const std::vector<presentpostures::Nanoseconds>& times,
                 const std::vector<presentpostures::Quaterniond>& samples, std::size_t from, std::size_t to,
                 std::vector<presentpostures::Frame<double>>& frames);
/// A random stream of not quite unit samples (the library normalises them).
void native_stream(std::size_t count, std::vector<presentpostures::Nanoseconds>& times,
                   std::vector<presentpostures::Quaterniond>& samples);
/// A series of those samples, built (allocated) in the native translation unit.
presentpostures::OrientationSeriesd native_series(const std::vector<presentpostures::Nanoseconds>& times,
                                                  const std::vector<presentpostures::Quaterniond>& samples);
const char* native_eigen_simd();

}  // namespace abi_test
