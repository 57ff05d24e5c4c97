// One ABI (docs/kernels.md): this translation unit has the default flags,
// abi/abi_native.cpp has -march=native. Library objects made in one are used
// in the other, the library's inline functions exist in both (the linker
// keeps one copy of each), and the frames must equal, bit for bit, what this
// translation unit computes alone.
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

  for (ResampleKernel kernel : supported_resample_kernels()) {
    INFO("kernel " << to_string(kernel));
    REQUIRE(use_resample_kernel(kernel));
    // Built (allocated) over there, resampled here and there.
    const std::vector<OrientationSeriesd> series{abi_test::native_series(5000)};
    const FrameGrid grid(Nanoseconds(0), Nanoseconds(8'333'333));
    const ResampledFrames<double> here_frames = resample(grid, series);
    REQUIRE(here_frames.frame_count > 5000);
    CHECK(same(here_frames, abi_test::native_batch(grid, series)));

    // A streaming resampler made here, fed half here, half there.
    StreamingResamplerd streaming(grid, 1);
    std::vector<Frame<double>> frames;
    Frame<double> frame;
    const std::size_t half = series[0].size() / 2;
    for (std::size_t i = 0; i < half; ++i) {
      streaming.push(0, series[0].times()[i], series[0].samples()[i]);
      while (streaming.pull(frame)) frames.push_back(frame);
    }
    abi_test::native_push(streaming, series[0], half, series[0].size(), frames);
    streaming.close_all();
    while (streaming.pull(frame)) frames.push_back(frame);
    REQUIRE(frames.size() == here_frames.frame_count);
    std::size_t mismatches = 0;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      REQUIRE(frames[i].status[0] == here_frames.status_at(i, 0));
      if (frames[i].status[0] == FrameStatus::valid &&
          frames[i].q[0].coeffs() != here_frames.at(i, 0).coeffs())
        ++mismatches;
    }
    CHECK(mismatches == 0);
  }
  REQUIRE(use_resample_kernel(best_resample_kernel()));
}
