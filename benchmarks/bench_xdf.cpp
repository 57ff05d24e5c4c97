// Session log throughput: writing watch packets and Kinect bodies through
// SessionLogWriter (the recorder's hot path, flush policy included, to a
// temporary file) and streaming them back with SessionLogReader.

#include <benchmark/benchmark.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <presentpostures/io/session_log.hpp>
#include <string>

using namespace presentpostures;

namespace {

std::string bench_path(const char* name) {
  return (std::filesystem::temp_directory_path() / ("pp_bench_xdf_" + std::to_string(::getpid()) + name))
      .string();
}

constexpr int watch_samples = 100000;

void write_watch_file(const std::string& path) {
  io::SessionLogWriter writer(path, "bench");
  io::WatchSample sample;
  for (int i = 0; i < watch_samples; ++i) {
    sample.receive_time = Nanoseconds(std::int64_t{1000000000} + std::int64_t{i} * 5000000);
    sample.timestamp_ms = static_cast<std::uint32_t>(i * 5);
    sample.wxyz = {0.5f, 0.5f, 0.5f, static_cast<float>(i) * 1e-6f};
    writer.write_watch("192.168.0.105", static_cast<std::uint32_t>(i % 4), sample);
  }
  writer.close();
}

void BM_WriteWatchSamples(benchmark::State& state) {
  const std::string path = bench_path("_write.xdf");
  std::uint64_t bytes = 0;
  for (auto _ : state) {
    write_watch_file(path);
    bytes += std::filesystem::file_size(path);
  }
  state.SetItemsProcessed(state.iterations() * watch_samples);
  state.SetBytesProcessed(static_cast<std::int64_t>(bytes));
  std::filesystem::remove(path);
}
BENCHMARK(BM_WriteWatchSamples)->Unit(benchmark::kMillisecond);

void BM_ReadWatchSamples(benchmark::State& state) {
  const std::string path = bench_path("_read.xdf");
  write_watch_file(path);
  for (auto _ : state) {
    std::ifstream in(path, std::ios::binary);
    io::SessionLogReader reader(in, path);
    std::size_t n = 0;
    while (const auto record = reader.next()) n += record->data.index() == 0;
    benchmark::DoNotOptimize(n);
  }
  state.SetItemsProcessed(state.iterations() * watch_samples);
  state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(std::filesystem::file_size(path)));
  std::filesystem::remove(path);
}
BENCHMARK(BM_ReadWatchSamples)->Unit(benchmark::kMillisecond);

void BM_WriteKinectBodies(benchmark::State& state) {
  const std::string path = bench_path("_kinect.xdf");
  constexpr int bodies = 3000;  // 100 s of one body at 30 Hz
  io::KinectBodySample body;
  for (auto& joint : body.joints) joint.tracking_state = 2;
  for (auto _ : state) {
    io::SessionLogWriter writer(path, "bench");
    for (int i = 0; i < bodies; ++i) {
      body.receive_time = Nanoseconds(std::int64_t{i} * 33333333);
      body.relative_time_ticks = std::int64_t{i} * 333333;
      writer.write_kinect(body);
    }
    writer.close();
  }
  state.SetItemsProcessed(state.iterations() * bodies);
  std::filesystem::remove(path);
}
BENCHMARK(BM_WriteKinectBodies)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
