// Compiled with -march=native (tests/CMakeLists.txt): Eigen's packet math and
// every inline function here use the widest instructions this CPU has.
#include "abi_tu.hpp"

#include <random>

namespace abi_test {

using namespace presentpostures;

Layout native_layout() {
  return {sizeof(detail::SlerpBlock<double>), alignof(detail::SlerpBlock<double>),
          sizeof(detail::SlerpBlock<float>),  alignof(Quaterniond),
          sizeof(OrientationSeriesd),         sizeof(StreamingResamplerd),
          alignof(StreamingResamplerd)};
}

ResampledFrames<double> native_batch(const FrameGrid& grid, const std::vector<OrientationSeriesd>& series) {
  return resample(grid, series);
}

void native_push(StreamingResamplerd& resampler, const std::vector<Nanoseconds>& times,
                 const std::vector<Quaterniond>& samples, std::size_t from, std::size_t to,
                 std::vector<Frame<double>>& frames) {
  Frame<double> frame;
  for (std::size_t i = from; i < to; ++i) {
    resampler.push(0, times[i], samples[i]);
    while (resampler.pull(frame)) frames.push_back(frame);
  }
}

void native_stream(std::size_t count, std::vector<Nanoseconds>& times, std::vector<Quaterniond>& samples) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> normal(0.0, 0.1);
  std::uniform_real_distribution<double> scale(0.5, 2.0);
  std::uniform_int_distribution<std::int64_t> step(5'000'000, 15'000'000);
  Quaterniond q = Quaterniond::Identity();
  std::int64_t t = 1'000'000;
  for (std::size_t i = 0; i < count; ++i) {
    times.push_back(Nanoseconds(t));
    samples.push_back(Quaterniond(q.coeffs() * scale(rng)));
    q = (q * Quaterniond(1.0, normal(rng), normal(rng), normal(rng))).normalized();
    t += step(rng);
  }
}

OrientationSeriesd native_series(const std::vector<Nanoseconds>& times,
                                 const std::vector<Quaterniond>& samples) {
  OrientationSeriesd series;
  for (std::size_t i = 0; i < times.size(); ++i) series.push(times[i], samples[i]);
  return series;
}

const char* native_eigen_simd() { return Eigen::SimdInstructionSetsInUse(); }

}  // namespace abi_test
