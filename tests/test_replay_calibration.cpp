// Replay beyond the paper: sessions without a Kinect (a log of
// `presentpostures receive`), automatic calibration against the Kinect, and
// the fused setup against the paper's three.

#include <catch2/catch.hpp>
#include <filesystem>
#include <presentpostures/pipeline/replay.hpp>
#include <presentpostures/sim/simulator.hpp>
#include <string>
#include <vector>

using namespace presentpostures;

namespace {

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("presentpostures_test_replay_calibration_" + name))
      .string();
}

Quaterniond watch_motion(std::size_t watch, double t) {
  return Quaterniond(Eigen::AngleAxisd(0.8 * std::sin(1.1 * t + static_cast<double>(watch)),
                                       Eigen::Vector3d(1, 2, 0.5 + static_cast<double>(watch)).normalized()));
}

/// Two watches over 20 s at 50 and 80 Hz, a constant 7 ms link delay, a few
/// packets lost; no Kinect, no events (what `receive` records).
struct WatchOnlySession {
  std::string path = temp_path("watch_only.xdf");
  // Per watch: (receive time, sample) as written.
  std::vector<std::vector<std::pair<Nanoseconds, Quaterniond>>> samples{2};

  WatchOnlySession() {
    io::SessionLogWriter log(path, "host steady clock");
    const std::array<double, 2> rate_hz{50, 80};
    const std::array<std::uint32_t, 2> clock_at_zero_ms{123456, 4294957296u};  // the second wraps after 10 s
    for (std::size_t w = 0; w < 2; ++w) {
      const auto count = static_cast<std::size_t>(20 * rate_hz[w]);
      for (std::size_t n = 0; n < count; ++n) {
        if (n % 37 == 5) continue;  // lost
        const std::uint32_t ms =
            static_cast<std::uint32_t>(std::llround(1000.0 * static_cast<double>(n) / rate_hz[w]));
        const Nanoseconds receive = std::chrono::milliseconds(ms) + std::chrono::milliseconds(7);
        const Quaterniond q = watch_motion(w, static_cast<double>(ms) * 1e-3);
        io::WatchSample sample;
        sample.receive_time = receive;
        sample.timestamp_ms = clock_at_zero_ms[w] + ms;  // uint32 arithmetic: wraps
        sample.wxyz = {static_cast<float>(q.w()), static_cast<float>(q.x()), static_cast<float>(q.y()),
                       static_cast<float>(q.z())};
        log.write_watch("192.168.0." + std::to_string(105 + w), 0, sample);
        samples[w].emplace_back(
            receive,
            Quaterniond(sample.wxyz[0], sample.wxyz[1], sample.wxyz[2], sample.wxyz[3]).normalized());
      }
    }
    log.close();
  }
  ~WatchOnlySession() { std::filesystem::remove(path); }
};

}  // namespace

TEST_CASE("replay of a watch-only session: each watch's orientation on the grid", "[replay]") {
  const WatchOnlySession session;
  pipeline::Replay replay(session.path, {});
  replay.prepare();
  REQUIRE(replay.watch_only());
  REQUIRE(replay.watches().size() == 2);
  std::vector<std::size_t> valid(2, 0);
  double worst_rad = 0;
  replay.run([&](const pipeline::ReplayFrame& frame) {
    REQUIRE(frame.watch_orientation.size() == 2);
    for (std::size_t w = 0; w < 2; ++w) {
      const auto& q = frame.watch_orientation[w];
      const auto& s = session.samples[replay.watches()[w].identity == "192.168.0.105-0" ? 0 : 1];
      // The common time is the receive time (the delay is constant), so the
      // expected value is the slerp of the samples received around it.
      const auto after = std::lower_bound(s.begin(), s.end(), frame.time,
                                          [](const auto& sample, Nanoseconds t) { return sample.first < t; });
      if (after == s.end() || (after == s.begin() && after->first != frame.time)) {
        CHECK_FALSE(q.has_value());  // never extrapolated
        continue;
      }
      REQUIRE(q.has_value());
      ++valid[w];
      Quaterniond expected = after->second;
      if (after->first != frame.time) {
        const auto before = std::prev(after);
        const double u = static_cast<double>((frame.time - before->first).count()) /
                         static_cast<double>((after->first - before->first).count());
        expected = slerp(before->second, after->second, u);
      }
      worst_rad = std::max(worst_rad, angular_distance(*q, expected));
    }
  });
  // 20 s at the default 10 ms frames; the float samples limit the agreement.
  CHECK(valid[0] > 1990);
  CHECK(valid[1] > 1990);
  CHECK(worst_rad < 1e-6);
  CHECK(replay.watches()[0].clock.segment_count() + replay.watches()[1].clock.segment_count() == 3);
}

TEST_CASE("replay --calibration auto recovers the watch offsets from motion", "[replay][auto_calibration]") {
  sim::SimulationOptions options;
  options.seed = 12;
  options.setting = 1;
  const std::string path = temp_path("auto.xdf");
  {
    sim::Simulator simulator(options);
    io::SessionLogWriter log(path, "simulated host clock");
    simulator.run(log, [](Nanoseconds, const Eigen::Vector3d&) {});
    log.close();
  }
  const sim::Simulator reference(options);  // the same seed gives the same hidden truth
  pipeline::ReplayOptions replay_options;
  replay_options.calibration_mode = pipeline::CalibrationMode::automatic;
  pipeline::Replay replay(path, replay_options);
  replay.prepare();
  REQUIRE(replay.watches().size() == 2);
  for (const auto& watch : replay.watches()) {
    INFO(watch.identity);
    const auto& truth =
        *std::find_if(reference.watches().begin(), reference.watches().end(),
                      [&](const sim::WatchTruth& w) { return w.source + "-0" == watch.identity; });
    REQUIRE(watch.automatic);
    REQUIRE(watch.sensor);
    CHECK_FALSE(watch.coordinate.offset);  // the poses were not used
    const auto& quality = watch.automatic->quality;
    CHECK(quality.used_count > 100);
    // The Kinect bone direction carries ~3 degrees of joint-position bias and noise;
    // the heading drifts up to 1.5 degrees a minute over the 2-minute window.
    CHECK(detail::degrees(quality.residual.rms_rad) < 10.0);
    CHECK(detail::degrees(angular_distance(watch.sensor->world_q_earth(), truth.world_q_earth_initial)) <
          8.0);
    // Axis mode determines the bone axis in the sensor frame, not the twist about it.
    const Eigen::Vector3d axis = watch.sensor->sensor_q_bone() * Eigen::Vector3d::UnitY();
    const Eigen::Vector3d true_axis = truth.sensor_q_bone * Eigen::Vector3d::UnitY();
    CHECK(detail::degrees(std::atan2(axis.cross(true_axis).norm(), axis.dot(true_axis))) < 6.0);
  }

  SECTION("default: the session has both pose windows, so the poses are used") {
    pipeline::Replay poses(path, {});
    poses.prepare();
    for (const auto& watch : poses.watches()) {
      CHECK_FALSE(watch.automatic);
      CHECK(watch.coordinate.offset);
    }
  }
  std::filesystem::remove(path);
}

TEST_CASE("fused traces the board better than K, K W and K W A (tuning seeds)", "[replay][fusion]") {
  // FusionOptions' defaults were chosen on seeds 101-103 (setting 1) and
  // 201-203 (setting 2); fused won on both metrics on five of those six.
  // This guards two of them; README "Fused setup" has fresh seeds, where it
  // does not always win.
  for (const auto& [seed, setting] : {std::pair<std::uint64_t, int>{102, 1}, {202, 2}}) {
    sim::SimulationOptions options;
    options.seed = seed;
    options.setting = setting;
    const std::string path = temp_path("fused_" + std::to_string(seed) + ".xdf");
    {
      sim::Simulator simulator(options);
      io::SessionLogWriter log(path, "simulated host clock");
      simulator.run(log, [](Nanoseconds, const Eigen::Vector3d&) {});
      log.close();
    }
    pipeline::ReplayOptions replay_options;
    replay_options.setups = {Setup::K, Setup::KW, Setup::KWA, Setup::fused};
    pipeline::Replay replay(path, replay_options);
    replay.prepare();
    replay.run([](const pipeline::ReplayFrame&) {});
    // Mean over the large rectangle and circle, as in README's table.
    std::vector<double> fit(4, 0), coverage(4, 0);
    for (std::size_t s = 0; s < 4; ++s)
      for (const auto& [shape, entry] : replay.table()[s]) {
        if (shape != BoardShapeId::large_rectangle && shape != BoardShapeId::large_circle) continue;
        REQUIRE(entry.metrics);
        fit[s] += entry.metrics->shape_fit.mean / 2;
        coverage[s] += entry.metrics->shape_coverage.mean / 2;
      }
    for (std::size_t s = 0; s < 3; ++s) {
      INFO("seed " << seed << ", setup " << to_string(replay_options.setups[s]) << ": fit " << fit[s]
                   << " vs fused " << fit[3] << ", coverage " << coverage[s] << " vs fused " << coverage[3]);
      CHECK(fit[3] < fit[s]);
      CHECK(coverage[3] < coverage[s]);
    }
    std::filesystem::remove(path);
  }
}
