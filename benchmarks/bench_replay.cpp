// Replay speed and memory of long simulated sessions (Kinect 30 Hz, two
// watches at 100 Hz, frames at 10 ms): the whole pipeline of
// pipeline/replay.hpp (three streaming passes: clocks, calibration, frames,
// traces of K, K W and K W A, Table I), without writing output files.
//
// Counters: realtime_x = session seconds replayed per wall-clock second;
// peak_rss_mb = the process's peak resident memory after the case (the
// 10-minute case runs first, so its number is its own).

#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <filesystem>
#include <presentpostures/pipeline/replay.hpp>
#include <presentpostures/sim/simulator.hpp>
#include <string>

namespace {

using namespace presentpostures;

std::string session(int seconds) {
  const std::string path = (std::filesystem::temp_directory_path() /
                            ("presentpostures_bench_" + std::to_string(seconds) + "s.xdf"))
                               .string();
  if (std::filesystem::exists(path)) return path;
  sim::SimulationOptions options;
  options.seed = 1000 + static_cast<std::uint64_t>(seconds);
  options.duration_s = seconds;
  options.watch.rate_min_hz = options.watch.rate_max_hz = 100;
  sim::Simulator simulator(options);
  io::SessionLogWriter log(path, "simulated host clock", io::offline_xdf_writer_options());
  simulator.run(log, [](Nanoseconds, const Eigen::Vector3d&) {});
  log.close();
  return path;
}

double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;  // Linux: kilobytes
}

void BM_ReplaySession(benchmark::State& state) {
  const int seconds = static_cast<int>(state.range(0));
  const std::string path = session(seconds);
  std::size_t frames = 0;
  for (auto _ : state) {
    pipeline::Replay replay(path, {});
    replay.prepare();
    replay.run([&](const pipeline::ReplayFrame& frame) {
      benchmark::DoNotOptimize(frame.trace.data());
      ++frames;
    });
    benchmark::DoNotOptimize(replay.table().data());
  }
  state.counters["realtime_x"] = benchmark::Counter(
      static_cast<double>(seconds) * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
  state.counters["peak_rss_mb"] = peak_rss_mb();
  state.counters["file_mb"] = static_cast<double>(std::filesystem::file_size(path)) / 1e6;
}

}  // namespace

BENCHMARK(BM_ReplaySession)->Arg(600)->Arg(3600)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK_MAIN();
