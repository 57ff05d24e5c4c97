// Eq. (6) resampling throughput: the batch resampler against a loop over
// Eigen's Quaternion::slerp with the same bracketing search, and against a
// plain copy of as many output quaternions (the memory-bandwidth bound).
// Two workloads: "down" = an irregular 100 Hz stream onto a 60 Hz grid (about
// one new sample interval per frame, the hard case), "up" = an irregular
// 50 Hz stream onto a 120 Hz grid. Then the streaming resampler's cost per
// pushed sample and per emitted frame. The label names the workload and the
// slerp kernel that ran (kernel.hpp; PRESENTPOSTURES_KERNEL=portable|avx2|avx512
// forces one), which is also in the context header as resample_kernel.
//
//   build-*/benchmarks/bench_resample --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <algorithm>
#include <presentpostures/kernel.hpp>
#include <presentpostures/resample.hpp>
#include <random>
#include <string>
#include <vector>

namespace {

using presentpostures::FrameGrid;
using presentpostures::FrameStatus;
using presentpostures::Nanoseconds;
using presentpostures::Quaternion;

constexpr std::size_t sample_count = 100'000;

/// A smooth random rotation sampled at `rate_hz` with +-20% jitter.
template <class Scalar>
presentpostures::OrientationSeries<Scalar> stream(double rate_hz) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> jitter(0.8, 1.2);
  std::normal_distribution<double> normal(0.0, 0.05);
  presentpostures::OrientationSeries<Scalar> series;
  series.reserve(sample_count);
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  std::int64_t t = 0;
  for (std::size_t i = 0; i < sample_count; ++i) {
    q = (q * Eigen::Quaterniond(1.0, normal(rng), normal(rng), normal(rng))).normalized();
    series.push(Nanoseconds(t), q.cast<Scalar>());
    t += static_cast<std::int64_t>(1e9 / rate_hz * jitter(rng));
  }
  return series;
}

struct Workload {
  const char* name;
  double rate_hz;
  std::int64_t frame_ns;
};
const Workload workloads[] = {{"down", 100.0, 16'666'667}, {"up", 50.0, 8'333'333}};

template <class Scalar>
struct Setup {
  explicit Setup(const Workload& workload)
      : series(stream<Scalar>(workload.rate_hz)), grid(Nanoseconds(0), Nanoseconds(workload.frame_ns)) {
    frames = static_cast<std::size_t>(grid.last_at_or_before(series.times().back()) + 1);
    out.resize(frames);
    status.resize(frames);
  }
  presentpostures::OrientationSeries<Scalar> series;
  FrameGrid grid;
  std::size_t frames = 0;
  std::vector<Quaternion<Scalar>> out;
  std::vector<FrameStatus> status;
};

template <class Scalar>
void report(benchmark::State& state, std::size_t frames) {
  state.SetLabel(std::string(workloads[state.range(0)].name) + " " +
                 presentpostures::to_string(presentpostures::active_resample_kernel()));
  state.counters["frames_per_s"] = benchmark::Counter(
      static_cast<double>(frames) * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

template <class Scalar>
void BM_Batch(benchmark::State& state) {
  Setup<Scalar> setup(workloads[state.range(0)]);
  for (auto _ : state) {
    presentpostures::resample_channel(setup.grid, 0, setup.frames, setup.series.times().data(),
                                      setup.series.samples().data(), setup.series.size(),
                                      presentpostures::GapPolicy{}, setup.out.data(), setup.status.data());
    benchmark::DoNotOptimize(setup.out.data());
    benchmark::ClobberMemory();
  }
  report<Scalar>(state, setup.frames);
}

/// The same bracketing search and edge handling, with Eigen's slerp.
template <class Scalar>
void BM_EigenSlerp(benchmark::State& state) {
  Setup<Scalar> setup(workloads[state.range(0)]);
  const auto& times = setup.series.times();
  const auto& samples = setup.series.samples();
  for (auto _ : state) {
    std::size_t n = 0;
    auto cursor = setup.grid.cursor(0);
    for (std::size_t i = 0; i < setup.frames; ++i, cursor.next()) {
      const std::int64_t t = cursor.time().count();
      presentpostures::detail::advance_bracket(times.data(), times.size(), n, t);
      if (n == 0 || n == times.size()) {
        setup.out[i] = samples[n == 0 ? 0 : n - 1];
        continue;
      }
      const std::int64_t t0 = times[n - 1].count();
      const Scalar fraction = static_cast<Scalar>(t - t0) / static_cast<Scalar>(times[n].count() - t0);
      setup.out[i] = samples[n - 1].slerp(fraction, samples[n]);
    }
    benchmark::DoNotOptimize(setup.out.data());
    benchmark::ClobberMemory();
  }
  report<Scalar>(state, setup.frames);
}

/// Copying as many quaternions as there are frames.
template <class Scalar>
void BM_Copy(benchmark::State& state) {
  Setup<Scalar> setup(workloads[state.range(0)]);
  std::vector<Quaternion<Scalar>> source(setup.frames, Quaternion<Scalar>::Identity());
  for (auto _ : state) {
    std::copy(source.begin(), source.end(), setup.out.begin());
    benchmark::DoNotOptimize(setup.out.data());
    benchmark::ClobberMemory();
  }
  report<Scalar>(state, setup.frames);
}

/// Streaming: push every sample, pull whatever is ready after each push.
template <class Scalar>
void BM_Streaming(benchmark::State& state) {
  Setup<Scalar> setup(workloads[state.range(0)]);
  const auto& times = setup.series.times();
  const auto& samples = setup.series.samples();
  presentpostures::Frame<Scalar> frame;
  std::size_t emitted = 0;
  for (auto _ : state) {
    presentpostures::StreamingResampler<Scalar> resampler(setup.grid, 1);
    for (std::size_t i = 0; i < times.size(); ++i) {
      resampler.push(0, times[i], samples[i]);
      while (resampler.pull(frame)) ++emitted;
    }
    resampler.close_all();
    while (resampler.pull(frame)) ++emitted;
    benchmark::DoNotOptimize(frame.q.data());
  }
  state.counters["samples_per_s"] =
      benchmark::Counter(static_cast<double>(times.size()) * static_cast<double>(state.iterations()),
                         benchmark::Counter::kIsRate);
  state.counters["sec_per_sample"] =
      benchmark::Counter(static_cast<double>(times.size()) * static_cast<double>(state.iterations()),
                         benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.counters["sec_per_frame"] = benchmark::Counter(
      static_cast<double>(emitted), benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  report<Scalar>(state, emitted / static_cast<std::size_t>(state.iterations()));
}

}  // namespace

BENCHMARK_TEMPLATE(BM_Batch, double)->Arg(0)->Arg(1)->ArgName("workload");
BENCHMARK_TEMPLATE(BM_EigenSlerp, double)->Arg(0)->Arg(1)->ArgName("workload");
BENCHMARK_TEMPLATE(BM_Copy, double)->Arg(0)->Arg(1)->ArgName("workload");
BENCHMARK_TEMPLATE(BM_Batch, float)->Arg(0)->Arg(1)->ArgName("workload");
BENCHMARK_TEMPLATE(BM_EigenSlerp, float)->Arg(0)->Arg(1)->ArgName("workload");
BENCHMARK_TEMPLATE(BM_Copy, float)->Arg(0)->Arg(1)->ArgName("workload");
BENCHMARK_TEMPLATE(BM_Streaming, double)->Arg(0)->Arg(1)->ArgName("workload");
BENCHMARK_TEMPLATE(BM_Streaming, float)->Arg(0)->Arg(1)->ArgName("workload");

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::AddCustomContext("resample_kernel",
                              presentpostures::to_string(presentpostures::active_resample_kernel()));
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
