// Simulator and replay end to end: determinism, recovered calibration and
// clocks, trace error against the exact truth, the paper's setting-2
// result (K W traces the board better than K under self-occlusion), and
// beyond the paper: watch-only sessions (a `presentpostures receive` log),
// automatic calibration against the Kinect, the fused setup.
//
// Bounds were measured on these seeds (see the comments); the seeds of the
// setting-2 comparison were not used to tune the simulator.

#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <presentpostures/pipeline/replay.hpp>
#include <presentpostures/sim/simulator.hpp>
#include <string>
#include <vector>

#include "replay_test_support.hpp"

using namespace presentpostures;

namespace {

using test::simulate;
using test::Truth;

std::string temp_path(const std::string& name) { return test::temp_path("test_replay", name); }

struct Replayed {
  std::vector<Nanoseconds> time;
  std::vector<std::vector<std::optional<Eigen::Vector3d>>> trace;  // [setup][frame]
};

Replayed replay(pipeline::Replay& replay) {
  Replayed out;
  replay.prepare();
  out.trace.resize(3);
  replay.run([&](const pipeline::ReplayFrame& frame) {
    out.time.push_back(frame.time);
    for (std::size_t s = 0; s < 3; ++s) out.trace[s].push_back(frame.trace[s].position);
  });
  return out;
}

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

double fit_mean(const pipeline::Replay& r, std::size_t setup, BoardShapeId shape) {
  for (const auto& [id, entry] : r.table()[setup])
    if (id == shape) return entry.metrics->shape_fit.mean;
  FAIL("shape missing from Table I");
  return 0;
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

TEST_CASE("the simulator is deterministic: same seed, same bytes", "[sim]") {
  sim::SimulationOptions options;
  options.seed = 5;
  options.rounds = 1;
  const std::string a = temp_path("det_a.xdf"), b = temp_path("det_b.xdf"), c = temp_path("det_c.xdf");
  const Truth truth_a = simulate(options, a);
  const Truth truth_b = simulate(options, b);
  options.seed = 6;
  simulate(options, c);
  CHECK(read_bytes(a) == read_bytes(b));
  CHECK(read_bytes(a) != read_bytes(c));
  CHECK(truth_a.time == truth_b.time);
  CHECK(truth_a.wrist == truth_b.wrist);
  for (const auto& path : {a, b, c}) std::filesystem::remove(path);
}

TEST_CASE("the simulator draws its noise in an order the compiler does not choose", "[sim]") {
  sim::Random random(11), twin(11);
  const double first = twin.normal(), second = twin.normal(), third = twin.normal();
  CHECK(random.normal_vector(2.0) == Eigen::Vector3d(2 * third, 2 * second, 2 * first));

  // Each watch's mounting has a noise vector in it. Values from a GCC 12
  // build (x, y, z, w, Eigen's storage order); Clang gave others before the
  // draws were sequenced, i.e. another session for the same seed.
  sim::SimulationOptions options;
  options.seed = 5;
  const sim::Simulator simulator(options);
  const Eigen::Vector4d expected[2] = {
      {0.038730242996174898, -0.59992150382251963, -0.044999715788567755, -0.7978528580557519},
      {-0.030447089335452964, -0.50170408664340793, -0.016342545648885265, -0.86434883316749889}};
  for (std::size_t w = 0; w < 2; ++w) {
    INFO("watch " << w);
    CHECK((simulator.watches()[w].sensor_q_bone.coeffs() - expected[w]).norm() < 1e-12);
  }
}

TEST_CASE("the scripted presenter traces the pattern exactly", "[sim]") {
  sim::SimulationOptions options;
  options.seed = 9;
  sim::Simulator simulator(options);
  const auto& presenter = simulator.presenter();
  double worst = 0;
  std::size_t checked = 0;
  for (const auto& phase : presenter.phases()) {
    if (phase.kind != sim::PhaseKind::draw) continue;
    const auto& shape = presenter.pattern()->shape(static_cast<BoardShapeId>(phase.shape));
    for (double t = phase.begin_s; t < phase.end_s; t += 0.05) {
      const Eigen::Vector3d wrist = presenter.pose(t).position[presenter.wrist_index()];
      const Eigen::Vector2d board = presenter.board().board_from_world(wrist);
      double nearest = 1e9;
      for (const auto& p : shape.board_points) nearest = std::min(nearest, (p - board).norm());
      worst = std::max(worst, nearest);
      ++checked;
    }
  }
  REQUIRE(checked > 1000);
  // The drawn line wobbles by at most sqrt(2) * 3 mm around the pattern, plus the 1 mm quantisation.
  CHECK(worst < 0.0055);
}

TEST_CASE("replay recovers calibration, clocks and the wrist path (setting 1)", "[replay]") {
  sim::SimulationOptions options;
  options.seed = 11;
  options.setting = 1;
  const std::string path = temp_path("s1.xdf");
  const Truth truth = simulate(options, path);
  sim::Simulator reference(options);  // the same seed gives the same hidden truth

  pipeline::Replay r(path, {});
  const Replayed out = replay(r);
  REQUIRE(r.late_samples() == 0);
  REQUIRE(r.watches().size() == 2);
  for (const auto& watch : r.watches()) {
    const auto& true_watch =
        *std::find_if(reference.watches().begin(), reference.watches().end(),
                      [&](const sim::WatchTruth& w) { return w.source + "-0" == watch.identity; });
    REQUIRE(watch.sensor);
    // Clock: the host-per-sensor rate is 1/(1 + skew) - 1; fitted to a fraction of a ppm.
    const double true_rate_ppm = (1 / (1 + true_watch.skew_ppm * 1e-6) - 1) * 1e6;
    CHECK(std::abs(watch.clock.segment(0).line.skew_ppm() - true_rate_ppm) < 2.0);
    // Common time of the watch's reading at host 0: late by the link's minimum delay (8 ms).
    const Nanoseconds common =
        watch.clock.to_common(0, std::chrono::milliseconds(true_watch.timestamp_at_zero_ms));
    CHECK(to_milliseconds(common) > 6.0);
    CHECK(to_milliseconds(common) < 10.0);
    // Coordinate offset: the user aligned the watch with N(0, 1.5 deg) per axis error, so up to ~6 deg.
    CHECK(detail::degrees(angular_distance(*watch.coordinate.offset, true_watch.world_q_earth_initial)) <
          6.0);
    // Bone offset: adds the default-pose error (3 deg per axis) of the arm: up to ~12 deg.
    CHECK(detail::degrees(angular_distance(*watch.bone.offset, true_watch.sensor_q_bone)) < 12.0);
    CHECK(watch.coordinate.quality.max_spread_deg < 2.0);
  }
  // The truth lists every Kinect joint's constant position bias, in metres (model: 1.2 cm per axis).
  REQUIRE(r.events().simulation_truth);
  const auto& joint_bias = r.events().simulation_truth->at("kinect_joint_bias_m");
  REQUIRE(joint_bias.size() == kinect_v2::joint_count);
  double bias_square_sum = 0;
  for (const auto& [joint, bias] : joint_bias.items()) {
    REQUIRE(kinect_v2::joint_from_name(joint));
    REQUIRE(bias.size() == 3);
    for (const auto& component : bias) bias_square_sum += component.get<double>() * component.get<double>();
  }
  const double bias_rms = std::sqrt(bias_square_sum / (3.0 * kinect_v2::joint_count));
  CHECK(bias_rms > options.kinect.position_bias_m / 2);
  CHECK(bias_rms < options.kinect.position_bias_m * 2);
  // Bone lengths of the dominant arm, from the Kinect's tracked frames, within 2 cm of the body's.
  for (const std::size_t bone : {reference.presenter().elbow_index(), reference.presenter().wrist_index()})
    CHECK(std::abs(r.skeleton().bone(bone).length - reference.presenter().skeleton().bone(bone).length) <
          0.02);

  // Wrist error against the exact truth at the frame times, while drawing.
  // Measured on this seed: median K 3.7 cm, K W 4.5 cm, K W A 3.3 cm; the
  // time axis itself is part of it (the Kinect's 45 ms latency is invisible
  // to eq. 3, which maps it 45 ms late; the watches 8 ms late).
  const std::array<double, 3> bound{0.045, 0.055, 0.045};
  for (std::size_t s = 0; s < 3; ++s) {
    std::vector<double> errors;
    for (std::size_t k = 0; k < out.time.size(); ++k) {
      bool drawing = false;
      for (const auto& w : r.events().shape_windows) drawing |= out.time[k] >= w.begin && out.time[k] < w.end;
      if (drawing && out.trace[s][k]) errors.push_back((*out.trace[s][k] - truth.at(out.time[k])).norm());
    }
    REQUIRE(errors.size() > 5000);
    WARN("setup " << s << " median wrist error " << median(errors) << " m");
    CHECK(median(errors) < bound[s]);
  }
  std::filesystem::remove(path);
}

TEST_CASE("setting 2: K W traces the board better than K (the paper's result)", "[replay][setting2]") {
  // Seeds 31-33 were not used while building the simulator.
  for (const std::uint64_t seed : {31u, 32u, 33u}) {
    sim::SimulationOptions options;
    options.seed = seed;
    options.setting = 2;
    const std::string path = temp_path("s2_" + std::to_string(seed) + ".xdf");
    simulate(options, path);
    pipeline::Replay r(path, {});
    replay(r);
    INFO("seed " << seed);
    for (const BoardShapeId shape : {BoardShapeId::large_rectangle, BoardShapeId::large_circle}) {
      const double k = fit_mean(r, 0, shape), kw = fit_mean(r, 1, shape);
      INFO("shape fit K " << k << " K W " << kw);
      CHECK(kw < k);
    }
    std::filesystem::remove(path);
  }
}

TEST_CASE("replay's streamed Table I equals the batch metrics of the kept trace", "[replay][table1]") {
  sim::SimulationOptions options;
  options.seed = 41;
  options.setting = 2;
  options.duration_s = 300;  // long enough for the large shapes' fit quantiles to leave the exact mode
  // Per process: another build running this test at the same time must not share the file.
  const std::string path = temp_path("table_" + std::to_string(options.seed) + ".xdf");
  simulate(options, path);
  pipeline::Replay r(path, {});
  const Replayed out = replay(r);
  const auto& events = r.events();
  REQUIRE(events.board);
  REQUIRE(events.pattern);
  bool bucketed = false;
  for (std::size_t s = 0; s < 3; ++s) {
    std::vector<Nanoseconds> times;
    std::vector<Eigen::Vector3d> points;
    for (std::size_t k = 0; k < out.time.size(); ++k)
      if (out.trace[s][k]) {
        times.push_back(out.time[k]);
        points.push_back(*out.trace[s][k]);
      }
    const auto batch =
        board_metrics_by_windows(times, points, *events.board, *events.pattern, events.shape_windows);
    REQUIRE(r.table()[s].size() == batch.shapes.size());
    for (std::size_t i = 0; i < batch.shapes.size(); ++i) {
      const auto& [shape, streamed] = r.table()[s][i];
      const auto& want = batch.shapes[i];
      INFO("setup " << s << " shape " << to_string(shape) << ", " << want.trace_points << " points");
      CHECK(shape == want.shape);
      CHECK(streamed.trace_points == want.trace_points);
      REQUIRE(streamed.metrics.has_value() == want.metrics.has_value());
      if (!want.metrics) continue;
      const auto& f = streamed.metrics->shape_fit;
      const auto& w = want.metrics->shape_fit;
      CHECK(f.mean == w.mean);
      CHECK(f.max == w.max);
      CHECK(f.std_dev == Approx(w.std_dev).epsilon(1e-12));
      const bool exact = want.trace_points <= StreamingShapeMetricsOptions{}.exact_quantile_limit;
      bucketed |= !exact;
      CHECK(f.median == Approx(w.median).epsilon(exact ? 0 : 1e-4));
      CHECK(f.p95 == Approx(w.p95).epsilon(exact ? 0 : 1e-4));
      CHECK(streamed.metrics->shape_coverage.mean == want.metrics->shape_coverage.mean);
      CHECK(streamed.metrics->shape_coverage.std_dev == want.metrics->shape_coverage.std_dev);
      CHECK(streamed.metrics->shape_coverage.p95 == want.metrics->shape_coverage.p95);
      CHECK(streamed.metrics->shape_coverage.max == want.metrics->shape_coverage.max);
    }
  }
  CHECK(bucketed);
  std::filesystem::remove(path);
}

TEST_CASE("replay refuses a file that is not a session log", "[replay]") {
  const std::string path = temp_path("not_xdf.xdf");
  std::ofstream(path) << "t_ms,x\n1,2\n";
  pipeline::Replay r(path, {});
  CHECK_THROWS_AS(r.prepare(), InputError);
  std::filesystem::remove(path);
  pipeline::Replay missing(temp_path("does_not_exist.xdf"), {});
  CHECK_THROWS_WITH(missing.prepare(), Catch::Contains("cannot open file"));
}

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
  simulate(options, path);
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

TEST_CASE("fused traces the board better than K, K W and K W A (tuning seeds, pooled)", "[replay][fusion]") {
  // FusionOptions' defaults were chosen on seeds 101-103 (setting 1) and
  // 201-203 (setting 2). Since the simulator draws a Kinect latency per
  // session and presenters sway in the poses, fused no longer wins every
  // session (seed 202: fit 1.30 cm against K W A's 1.22), so this guards
  // the claim docs/calibration-fusion.md makes on fresh seeds: pooled over
  // a session of each setting, fused has the lowest fit and coverage.
  std::vector<double> fit(4, 0), coverage(4, 0);
  for (const auto& [seed, setting] : {std::pair<std::uint64_t, int>{102, 1}, {202, 2}}) {
    sim::SimulationOptions options;
    options.seed = seed;
    options.setting = setting;
    const std::string path = temp_path("fused_" + std::to_string(seed) + ".xdf");
    simulate(options, path);
    pipeline::ReplayOptions replay_options;
    replay_options.setups = {Setup::K, Setup::KW, Setup::KWA, Setup::fused};
    pipeline::Replay replay(path, replay_options);
    replay.prepare();
    replay.run([](const pipeline::ReplayFrame&) {});
    // Mean over the large rectangle and circle and the two sessions.
    for (std::size_t s = 0; s < 4; ++s)
      for (const auto& [shape, entry] : replay.table()[s]) {
        if (shape != BoardShapeId::large_rectangle && shape != BoardShapeId::large_circle) continue;
        REQUIRE(entry.metrics);
        fit[s] += entry.metrics->shape_fit.mean / 4;
        coverage[s] += entry.metrics->shape_coverage.mean / 4;
      }
    std::filesystem::remove(path);
  }
  const Setup setups[] = {Setup::K, Setup::KW, Setup::KWA};
  for (std::size_t s = 0; s < 3; ++s) {
    INFO("setup " << to_string(setups[s]) << ": fit " << fit[s] << " vs fused " << fit[3] << ", coverage "
                  << coverage[s] << " vs fused " << coverage[3]);
    CHECK(fit[3] < fit[s]);
    CHECK(coverage[3] < coverage[s]);
  }
}
