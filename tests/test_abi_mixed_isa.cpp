// One ABI (docs/kernels.md): this translation unit has the default flags,
// abi/abi_native.cpp has -march=native. Library objects made in one are used
// in the other, the library's inline functions exist in both (the linker
// keeps one copy of each, or inlines its own), and the frames must equal
// what this translation unit computes alone: bit for bit in batch, within
// rounding for a streaming resampler fed from both.
#include <algorithm>
#include <catch2/catch.hpp>
#include <presentpostures/resample.hpp>

#include "abi/abi_tu.hpp"

using namespace presentpostures;

namespace {

bool same(const ResampledFrames<double>& a, const ResampledFrames<double>& b) {
  if (a.frame_count != b.frame_count || a.status != b.status) return false;
  for (std::size_t i = 0; i < a.q.size(); ++i)
    if (a.status[i] == FrameStatus::valid && a.q[i].coeffs() != b.q[i].coeffs()) return false;
  return true;
}

}  // namespace

TEST_CASE("translation units with different -m flags link and share the library's objects", "[abi]") {
  WARN("native translation unit: Eigen uses " << abi_test::native_eigen_simd()
                                              << "; this one: " << Eigen::SimdInstructionSetsInUse());
  const abi_test::Layout here{sizeof(detail::SlerpBlock<double>), alignof(detail::SlerpBlock<double>),
                              sizeof(detail::SlerpBlock<float>),  alignof(Quaterniond),
                              sizeof(OrientationSeriesd),         sizeof(StreamingResamplerd),
                              alignof(StreamingResamplerd)};
  CHECK(here == abi_test::native_layout());

  std::vector<Nanoseconds> times;
  std::vector<Quaterniond> samples;
  abi_test::native_stream(5000, times, samples);
  const FrameGrid grid(Nanoseconds(0), Nanoseconds(8'333'333));
  for (ResampleKernel kernel : supported_resample_kernels()) {
    INFO("kernel " << to_string(kernel));
    REQUIRE(use_resample_kernel(kernel));
    // Built (allocated) over there, resampled here and there.
    const std::vector<OrientationSeriesd> series{abi_test::native_series(times, samples)};
    const ResampledFrames<double> here_frames = resample(grid, series);
    REQUIRE(here_frames.frame_count > 5000);
    CHECK(same(here_frames, abi_test::native_batch(grid, series)));

    // A streaming resampler made here, fed half here, half there. Its
    // frames equal the batch frames within rounding, not necessarily bit for
    // bit: each half normalises its samples with its own unit's code, and
    // Eigen uses FMA under -march=native (this machine: identical, 0 rad).
    StreamingResamplerd streaming(grid, 1);
    std::vector<Frame<double>> frames;
    Frame<double> frame;
    const std::size_t half = times.size() / 2;
    for (std::size_t i = 0; i < half; ++i) {
      streaming.push(0, times[i], samples[i]);
      while (streaming.pull(frame)) frames.push_back(frame);
    }
    abi_test::native_push(streaming, times, samples, half, times.size(), frames);
    streaming.close_all();
    while (streaming.pull(frame)) frames.push_back(frame);
    REQUIRE(frames.size() == here_frames.frame_count);
    double worst = 0;
    std::size_t valid = 0;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      REQUIRE(frames[i].status[0] == here_frames.status_at(i, 0));
      if (frames[i].status[0] != FrameStatus::valid) continue;
      ++valid;
      worst = std::max(worst, angular_distance(frames[i].q[0], here_frames.at(i, 0)));
    }
    CHECK(valid + 2 > frames.size());
    CHECK(worst < 1e-14);
    WARN(to_string(kernel) << " kernel: streaming fed by both units vs batch: max " << worst << " rad");

    // Everything in one unit, batch and streaming: bit-identical, as in test_resample.
    StreamingResamplerd alone(grid, 1);
    std::vector<Frame<double>> alone_frames;
    for (std::size_t i = 0; i < times.size(); ++i) {
      alone.push(0, times[i], samples[i]);
      while (alone.pull(frame)) alone_frames.push_back(frame);
    }
    alone.close_all();
    while (alone.pull(frame)) alone_frames.push_back(frame);
    std::vector<OrientationSeriesd> here_series(1);
    for (std::size_t i = 0; i < times.size(); ++i) here_series[0].push(times[i], samples[i]);
    const ResampledFrames<double> here_alone = resample(grid, here_series);
    REQUIRE(alone_frames.size() == here_alone.frame_count);
    std::size_t mismatches = 0;
    for (std::size_t i = 0; i < alone_frames.size(); ++i)
      if (alone_frames[i].status[0] == FrameStatus::valid &&
          alone_frames[i].q[0].coeffs() != here_alone.at(i, 0).coeffs())
        ++mismatches;
    CHECK(mismatches == 0);
  }
  REQUIRE(use_resample_kernel(best_resample_kernel()));
}
