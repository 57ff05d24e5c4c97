// Processing latency of the online pipeline (pipeline/live.hpp) per frame:
// from the start of the push that completes a frame to the frame being in
// the output queue, for two calibrated watches at 100 Hz plus a Kinect
// body at 30 Hz, all four setups (K, K W, K W A, fused) on a 10 ms grid.
//
// One iteration is a 20 s session (2000 frames) pushed as fast as possible
// in receive order; each push that lets frames out is timed with
// steady_clock, and its time counts for every frame it let out (the last of
// them waited that long). Counters: p50_us, p99_us, max_us over all frames
// of all iterations, and frames per iteration.
//
//   ./bench_live --benchmark_counters_tabular=true

#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <presentpostures/pipeline/live.hpp>
#include <vector>

#include "kinect_body_support.hpp"

using namespace presentpostures;

namespace {

struct Input {
  Nanoseconds receive;
  int source;  // 0, 1: watches; 2: the body
  std::uint32_t timestamp_ms = 0;
  Quaterniond q = Quaterniond::Identity();
  Nanoseconds sensor_time{0};
};

/// A body in the rest pose with its forearm and upper arm turned by `angle`.
kinect_v2::Body body_at(double angle) {
  auto pose = kinect_v2::skeleton<double>().rest_pose();
  const Quaterniond turn(Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ()));
  for (const auto joint : {kinect_v2::JointType::ElbowRight, kinect_v2::JointType::WristRight})
    pose[kinect_v2::index(joint)] = turn * pose[kinect_v2::index(joint)];
  return test::tracked_body(1, Eigen::Vector3d(0, 0, 2.5), pose);
}

/// 20 s: watches every 10 ms (delays 5-14 ms), the body every 1/30 s (delay 45 ms), in receive order.
std::vector<Input> session() {
  std::vector<Input> inputs;
  for (std::int64_t ms = 0; ms < 20'000; ms += 10)
    for (int w = 0; w < 2; ++w) {
      const Nanoseconds t = std::chrono::milliseconds(ms + 3 * w);
      const double s = static_cast<double>(t.count()) * 1e-9;
      inputs.push_back({t + std::chrono::milliseconds(5 + (ms * 7 + w * 3) % 10), w,
                        static_cast<std::uint32_t>(1000 + ms),
                        Quaterniond(Eigen::AngleAxisd(s, Eigen::Vector3d::UnitZ())), Nanoseconds(0)});
    }
  for (std::int64_t k = 0; k < 600; ++k) {
    const Nanoseconds t(k * 1'000'000'000 / 30);
    inputs.push_back({t + std::chrono::milliseconds(45), 2, 0, Quaterniond::Identity(), t});
  }
  std::stable_sort(inputs.begin(), inputs.end(),
                   [](const Input& a, const Input& b) { return a.receive < b.receive; });
  return inputs;
}

void BM_LiveFrameLatency(benchmark::State& state) {
  const std::vector<Input> inputs = session();
  std::vector<kinect_v2::Body> bodies;
  for (std::int64_t k = 0; k < 600; ++k) bodies.push_back(body_at(std::sin(static_cast<double>(k) * 0.05)));
  std::vector<double> latency_us;
  std::size_t frames = 0;
  for (auto _ : state) {
    pipeline::LiveOptions options;
    options.setups = {Setup::K, Setup::KW, Setup::KWA, Setup::fused};
    options.presenter.min_tracked_frames = 1;
    options.bone_length_frames = 30;
    pipeline::LivePipeline live(options);
    live.assign_role("w-0", OrientationSource::wrist_watch);
    live.assign_role("a-0", OrientationSource::arm_watch);
    live.set_calibration("w-0", CalibratedSensord(Quaterniond::Identity(), Quaterniond::Identity()));
    live.set_calibration("a-0", CalibratedSensord(Quaterniond::Identity(), Quaterniond::Identity()));
    pipeline::LiveFrame frame;
    std::size_t body = 0;
    for (const Input& in : inputs) {
      const auto begin = std::chrono::steady_clock::now();
      if (in.source < 2)
        live.push_watch(in.source == 0 ? "w-0" : "a-0", in.receive, in.timestamp_ms, in.q);
      else
        live.push_body(in.receive, in.sensor_time, bodies[body++]);
      const std::size_t ready = live.frames_ready();
      if (ready == 0) continue;
      const auto end = std::chrono::steady_clock::now();
      const double us = std::chrono::duration<double, std::micro>(end - begin).count();
      for (std::size_t i = 0; i < ready; ++i) latency_us.push_back(us);
      while (live.pull(frame)) ++frames;
      benchmark::DoNotOptimize(frame);
    }
  }
  std::sort(latency_us.begin(), latency_us.end());
  const auto quantile = [&](double q) {
    return latency_us.empty()
               ? 0.0
               : latency_us[static_cast<std::size_t>(q * static_cast<double>(latency_us.size() - 1))];
  };
  state.counters["p50_us"] = quantile(0.5);
  state.counters["p99_us"] = quantile(0.99);
  state.counters["max_us"] = latency_us.empty() ? 0.0 : latency_us.back();
  state.counters["frames"] = static_cast<double>(frames) / static_cast<double>(state.iterations());
}

}  // namespace

BENCHMARK(BM_LiveFrameLatency)->Unit(benchmark::kMillisecond)->Iterations(5);

BENCHMARK_MAIN();
