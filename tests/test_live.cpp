// The online pipeline (pipeline/live.hpp): deadline release behind a silent
// watch, a watch that returns or restarts its clock, watches and bodies that
// appear mid-session, several bodies and the presenter rule, the
// calibration state machine, bounded memory over a long session, and the
// same frames for the same arrival order at full speed and at real pacing
// over loopback UDP.

#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <presentpostures/pipeline/live.hpp>
#include <presentpostures/sim/simulator.hpp>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include "kinect_body_support.hpp"

using namespace presentpostures;
using pipeline::InputState;
using std::chrono::milliseconds;

namespace {

constexpr double pi = 3.141592653589793;

/// The true earth_q_sensor of a synthetic watch at host time t: a steady turn.
Quaterniond watch_truth(Nanoseconds t, double rate_rad_s = 1.0) {
  const double s = static_cast<double>(t.count()) * 1e-9;
  return Quaterniond(Eigen::AngleAxisd(rate_rad_s * s, Eigen::Vector3d(0.3, 1, 0.2).normalized()));
}

/// A body standing in the rest pose at depth z, every joint Tracked.
kinect_v2::Body rest_body(std::uint64_t id, double z) {
  return test::tracked_body(id, Eigen::Vector3d(0, 0, z), kinect_v2::skeleton<double>().rest_pose());
}

/// A synthetic session on a 1 ms host clock: watches at 100 Hz (constant
/// 5 ms network delay), bodies at 30 Hz (40 ms delay). Each source says when
/// it sends; the callback `on_ms` runs every millisecond after the pushes.
struct Scenario {
  struct Watch {
    std::string sensor;
    std::function<bool(Nanoseconds)> sends = [](Nanoseconds) { return true; };
    std::function<std::int64_t(Nanoseconds)> timestamp_ms = [](Nanoseconds t) {
      return 1000 + t.count() / 1'000'000;
    };
    std::function<Quaterniond(Nanoseconds)> orientation = [](Nanoseconds t) { return watch_truth(t); };
  };
  struct Body {
    std::uint64_t id = 1;
    double z = 2.5;
    std::function<bool(Nanoseconds)> sends = [](Nanoseconds) { return true; };
  };
  std::vector<Watch> watches;
  std::vector<Body> bodies;
  Nanoseconds watch_delay = milliseconds(5), body_delay = milliseconds(40);

  template <class OnMs>
  void run(pipeline::LivePipeline& live, Nanoseconds duration, OnMs&& on_ms) const {
    // Pushes happen at receive time, so iterate over receive times.
    for (Nanoseconds now(0); now < duration; now += milliseconds(1)) {
      const Nanoseconds watch_t = now - watch_delay;
      if (watch_t.count() >= 0 && watch_t.count() % 10'000'000 == 0)
        for (const Watch& w : watches)
          if (w.sends(watch_t))
            live.push_watch(w.sensor, now, static_cast<std::uint32_t>(w.timestamp_ms(watch_t)),
                            w.orientation(watch_t));
      const Nanoseconds body_t = now - body_delay;
      // 30 Hz on the 1 ms clock: frames at floor(n * 100 / 3) ms.
      if (body_t.count() >= 0) {
        const std::int64_t ms = body_t.count() / 1'000'000;
        const std::int64_t n = (ms * 3 + 99) / 100;
        if (n * 100 / 3 == ms)
          for (const Body& b : bodies)
            if (b.sends(body_t))
              live.push_body(now, body_t + Nanoseconds(7'000'000'000), rest_body(b.id, b.z));
      }
      on_ms(now);
    }
  }
};

pipeline::LiveOptions options_with(std::vector<Setup> setups = {Setup::K, Setup::KW, Setup::KWA,
                                                                Setup::fused}) {
  pipeline::LiveOptions options;
  options.setups = std::move(setups);
  return options;
}

/// A calibration that maps earth_q_sensor to world_q_bone unchanged.
CalibratedSensord identity_calibration() {
  return CalibratedSensord(Quaterniond::Identity(), Quaterniond::Identity());
}

std::vector<pipeline::LiveFrame> drain(pipeline::LivePipeline& live) {
  std::vector<pipeline::LiveFrame> out;
  pipeline::LiveFrame frame;
  while (live.pull(frame)) out.push_back(frame);
  return out;
}

double angle(const Quaterniond& a, const Quaterniond& b) { return angular_distance(a, b); }

}  // namespace

TEST_CASE("a silent watch never stalls output: frames leave at the deadline, the watch held then missing",
          "[live]") {
  Scenario scenario;
  scenario.watches.push_back({"w-0"});
  scenario.watches.push_back({"a-0"});
  scenario.watches[1].sends = [](Nanoseconds t) { return t < std::chrono::seconds(2); };
  scenario.bodies.push_back({});
  pipeline::LivePipeline live(options_with());
  live.assign_role("w-0", OrientationSource::wrist_watch);
  live.assign_role("a-0", OrientationSource::arm_watch);
  live.set_calibration("w-0", identity_calibration());
  live.set_calibration("a-0", identity_calibration());
  std::vector<pipeline::LiveFrame> frames;
  Nanoseconds newest{0};
  bool deadline_kept = true;
  scenario.run(live, std::chrono::seconds(5), [&](Nanoseconds now) {
    newest = now;
    live.advance(now);  // the host clock, as a live program's loop passes it
    // Every frame whose deadline passed has left.
    if (live.next_frame() && live.grid().time(*live.next_frame()) <= now - live.options().max_latency)
      deadline_kept = false;
    for (auto& f : drain(live)) frames.push_back(std::move(f));
  });
  CHECK(deadline_kept);
  REQUIRE(!frames.empty());
  // Frames are consecutive from the first to (at least) 100 ms before the end.
  for (std::size_t i = 1; i < frames.size(); ++i) REQUIRE(frames[i].index == frames[i - 1].index + 1);
  CHECK(frames.back().time >= newest - milliseconds(100) - milliseconds(10));
  std::size_t held = 0, missing = 0, fresh_after = 0;
  for (const auto& f : frames) {
    const Nanoseconds t = f.time;
    if (t < milliseconds(1900) && t > milliseconds(200)) {
      CHECK(f.quality.watch[1] == InputState::fresh);
      CHECK_FALSE(f.quality.deadline);
    }
    if (t > milliseconds(2100) && t < milliseconds(2150)) {
      CHECK(f.quality.watch[1] == InputState::held);
      ++held;
    }
    if (t > milliseconds(2300)) {
      CHECK(f.quality.watch[1] == InputState::missing);
      CHECK(f.quality.deadline);  // it left because the arm watch never determined it
      CHECK(f.quality.stale_inputs == 1);
      ++missing;
      // The other watch and the Kinect still drive their bones.
      CHECK(f.quality.watch[0] == InputState::fresh);
      fresh_after += f.quality.kinect == InputState::fresh;
      // K W still has its wrist, K W A lost its upper arm (no orientation).
      CHECK(f.setups[1].wrist.position.has_value());
      CHECK(f.setups[2].wrist.problem == TraceProblem::orientation_missing);
      CHECK(f.setups[2].bone_source[kinect_v2::index(kinect_v2::JointType::ElbowRight)] ==
            OrientationSource::kinect);
    }
  }
  CHECK(held > 0);
  CHECK(missing > 200);
  CHECK(fresh_after > 200);
  // The held value is the watch's last sample.
  CHECK(live.counters().deadline_frames > 200);
}

TEST_CASE("a watch that returns resumes, and a restarted watch opens a new clock segment", "[live]") {
  Scenario scenario;
  scenario.watches.push_back({"w-0"});
  scenario.watches.push_back({"r-0"});
  // w-0 is silent for 1.5 s; r-0 restarts at 2 s (its timestamps start again near 0).
  scenario.watches[0].sends = [](Nanoseconds t) { return t < milliseconds(1000) || t >= milliseconds(2500); };
  scenario.watches[1].timestamp_ms = [](Nanoseconds t) {
    const std::int64_t ms = t.count() / 1'000'000;
    return ms < 2000 ? 50'000 + ms : ms - 2000;
  };
  pipeline::LivePipeline live(options_with({Setup::K}));
  live.assign_role("w-0", OrientationSource::wrist_watch);
  live.assign_role("r-0", OrientationSource::arm_watch);
  std::vector<pipeline::LiveFrame> frames;
  scenario.run(live, std::chrono::seconds(4), [&](Nanoseconds) {
    for (auto& f : drain(live)) frames.push_back(std::move(f));
  });
  live.finish();
  for (auto& f : drain(live)) frames.push_back(std::move(f));
  REQUIRE(frames.size() > 350);
  const auto statuses = live.watches();
  REQUIRE(statuses.size() == 2);
  CHECK(statuses[0].clock.segments == 1);
  CHECK(statuses[1].clock.segments == 2);
  CHECK(statuses[1].clock.restarts == 1);
  std::size_t resumed = 0, restarted_fresh = 0;
  for (const auto& f : frames) {
    const Nanoseconds t = f.time;
    // Frames on the common scale sit 5 ms (the network delay) after the host send time.
    const Quaterniond truth = watch_truth(t - milliseconds(5));
    if (t >= milliseconds(2600)) {
      REQUIRE(f.watches[0].state == InputState::fresh);
      CHECK(angle(*f.watches[0].earth_q_sensor, truth) < 1e-6);
      ++resumed;
    }
    if (t > milliseconds(1300) && t < milliseconds(2400)) CHECK(f.watches[0].state == InputState::missing);
    // Across its restart r-0 keeps its place on the common time scale.
    if (t >= milliseconds(2100) && f.watches[1].state == InputState::fresh) {
      CHECK(angle(*f.watches[1].earth_q_sensor, truth) < 1e-6);
      ++restarted_fresh;
    }
  }
  CHECK(resumed > 100);
  CHECK(restarted_fresh > 150);
}

TEST_CASE("a watch and a body that appear mid-session are taken up", "[live]") {
  Scenario scenario;
  scenario.watches.push_back({"w-0"});
  scenario.watches[0].sends = [](Nanoseconds t) { return t >= milliseconds(1500); };
  scenario.watches.push_back({"x-0"});  // a watch from the start, so frames flow before the others come
  scenario.bodies.push_back({});
  scenario.bodies[0].sends = [](Nanoseconds t) { return t >= milliseconds(800); };
  pipeline::LiveOptions options = options_with({Setup::K, Setup::KW});
  options.presenter.min_tracked_frames = 10;
  pipeline::LivePipeline live(options);
  live.assign_role("w-0", OrientationSource::wrist_watch);
  live.set_calibration("w-0", identity_calibration());
  std::vector<pipeline::LiveFrame> frames;
  scenario.run(live, std::chrono::seconds(3), [&](Nanoseconds) {
    for (auto& f : drain(live)) frames.push_back(std::move(f));
  });
  REQUIRE(!frames.empty());
  CHECK(frames.front().time < milliseconds(200));
  bool body_seen = false, watch_seen = false;
  for (const auto& f : frames) {
    if (f.time < milliseconds(800)) CHECK_FALSE(f.presenter.has_value());
    if (f.time > milliseconds(1300)) {
      REQUIRE(f.presenter == std::uint64_t{1});
      CHECK(f.quality.kinect == InputState::fresh);
      CHECK(f.setups[0].wrist.position.has_value());
      body_seen = true;
    }
    if (f.time > milliseconds(1600)) {
      REQUIRE(f.watches.size() == 2);
      CHECK(f.watches[0].sensor == "w-0");  // known from assign_role before its first packet
      CHECK(f.quality.watch[0] == InputState::fresh);
      CHECK(f.setups[1].bone_source[kinect_v2::index(kinect_v2::JointType::WristRight)] ==
            OrientationSource::wrist_watch);
      watch_seen = true;
    }
  }
  CHECK(body_seen);
  CHECK(watch_seen);
}

TEST_CASE("the presenter: the first body tracked long enough, nearest first, kept while in view, switchable",
          "[live]") {
  Scenario scenario;
  scenario.bodies.push_back({1, 3.0});
  scenario.bodies.push_back({2, 2.0});
  scenario.bodies.push_back({3, 1.5});
  scenario.bodies[0].sends = [](Nanoseconds t) { return t < milliseconds(6000); };
  scenario.bodies[1].sends = [](Nanoseconds t) { return t >= milliseconds(2000) && t < milliseconds(4000); };
  // A passer-by, near the camera, glimpsed for 0.5 s (15 frames, below min_tracked_frames).
  scenario.bodies[2].sends = [](Nanoseconds t) { return t >= milliseconds(500) && t < milliseconds(1000); };
  pipeline::LivePipeline live(options_with({Setup::K}));
  std::vector<std::pair<Nanoseconds, std::optional<std::uint64_t>>> presenter;
  scenario.run(live, std::chrono::seconds(8), [&](Nanoseconds now) {
    if (now == milliseconds(3000)) live.set_presenter(std::uint64_t{2});
    if (now == milliseconds(4500)) live.set_presenter(std::nullopt);  // back to the rule
    live.advance(now);  // bodies that leave are forgotten even when nothing else arrives
    presenter.emplace_back(now, live.presenter());
    drain(live);
  });
  const auto at = [&](std::int64_t ms) { return presenter[static_cast<std::size_t>(ms)].second; };
  CHECK_FALSE(at(100).has_value());
  CHECK(at(1100) == std::uint64_t{1});  // tracked for 30 frames; the passer-by never was
  CHECK(at(2900) == std::uint64_t{1});  // body 2 is nearer but the presenter is kept
  CHECK(at(3000) == std::uint64_t{2});  // switched by the call
  CHECK(at(3900) == std::uint64_t{2});
  CHECK(at(4600) == std::uint64_t{2});  // unpinned, out of view for 0.56 s: kept until body_timeout
  // Body 2 left at 4 s (last received 4.04 s): lost after body_timeout, the rule picks body 1.
  CHECK(at(5100) == std::uint64_t{1});
  // Body 1 leaves at 6 s: nobody.
  CHECK_FALSE(at(7500).has_value());
  CHECK(live.counters().forgotten_bodies == 3);
  CHECK(live.bodies().empty());
}

TEST_CASE("calibration state machine: results, refusals and recalibration, reported as they happen",
          "[live][calibration]") {
  // Watch a (wrist) holds q1 in [1, 2] s, turns 40 deg/s in [3, 4] (a spread of 20 degrees, twice
  // the default limit), holds q2 in [5, 6] and q3 in [7, 8], is silent in [11, 12]; watch b (no
  // role) starts at 2.5 s.
  const Quaterniond q1(Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, 3).normalized()));
  const Quaterniond q2(Eigen::AngleAxisd(1.1, Eigen::Vector3d(-1, 0.5, 0.2).normalized()));
  const Quaterniond q3(Eigen::AngleAxisd(2.0, Eigen::Vector3d(0.2, 1, -0.4).normalized()));
  const auto hold_pattern = [&](Nanoseconds t) -> Quaterniond {
    const double s = static_cast<double>(t.count()) * 1e-9;
    if (s < 2.5) return q1;
    if (s < 4.5)
      return Quaterniond(Eigen::AngleAxisd(40 * pi / 180 * (s - 2.5), Eigen::Vector3d::UnitZ())) * q1;
    if (s < 6.5) return q2;
    return q3;
  };
  Scenario scenario;
  scenario.watches.push_back({"a-0"});
  scenario.watches[0].orientation = hold_pattern;
  scenario.watches[0].sends = [](Nanoseconds t) {
    return t < milliseconds(10500) || t > milliseconds(12500);
  };
  scenario.watches.push_back({"b-0"});
  scenario.watches[1].orientation = hold_pattern;
  scenario.watches[1].sends = [](Nanoseconds t) { return t >= milliseconds(2500); };
  pipeline::LivePipeline live(options_with({Setup::KW}));
  live.assign_role("a-0", OrientationSource::wrist_watch);
  const auto s = [](double seconds) { return Nanoseconds(static_cast<std::int64_t>(seconds * 1e9)); };
  std::vector<std::pair<Nanoseconds, pipeline::CalibrationReport>> reports;
  // Windows (common time = host send time + 5 ms) given as the session goes.
  scenario.run(live, std::chrono::seconds(14), [&](Nanoseconds now) {
    if (now == s(0.5)) live.calibration_window(pipeline::CalibrationStep::alignment, {s(1), s(2)});
    if (now == s(2.9)) live.calibration_window(pipeline::CalibrationStep::default_pose, {s(3), s(4)});
    if (now == s(4.9)) live.calibration_window(pipeline::CalibrationStep::default_pose, {s(5), s(6)});
    if (now == s(6.9)) live.begin_calibration(pipeline::CalibrationStep::alignment, s(7));
    if (now == s(8.0)) live.end_calibration(pipeline::CalibrationStep::alignment, s(8));
    if (now == s(8.9)) live.calibration_window(pipeline::CalibrationStep::default_pose, {s(9), s(10)});
    if (now == s(10.9)) live.calibration_window(pipeline::CalibrationStep::alignment, {s(11), s(12)});
    while (auto report = live.pull_report()) reports.emplace_back(now, std::move(*report));
    drain(live);
  });
  const Quaterniond aligned = live.options().calibration.world_q_sensor_aligned;
  const auto skeleton = kinect_v2::skeleton<double>();
  const Quaterniond rest =
      skeleton.bone(kinect_v2::index(kinect_v2::JointType::WristRight)).world_q_bone_rest;
  // Alignment [1, 2]: decided before b's first packet, so a alone.
  REQUIRE(reports.size() == 11);
  const auto report = [&](std::size_t i) -> const pipeline::CalibrationReport& { return reports[i].second; };
  CHECK(report(0).sensor == "a-0");
  CHECK(report(0).step == pipeline::CalibrationStep::alignment);
  REQUIRE(report(0).accepted());
  CHECK(angle(*report(0).estimate.offset, coordinate_offset(q1, aligned)) < 1e-9);
  CHECK(report(0).state == pipeline::CalibrationState::aligned);
  // Reported once the window's end passed, within the latency.
  CHECK(reports[0].first > s(2));
  CHECK(reports[0].first < s(2) + milliseconds(150));
  // Default pose [3, 4]: a moved (refused, stays aligned); b has no alignment.
  CHECK(report(1).sensor == "a-0");
  CHECK(report(1).step == pipeline::CalibrationStep::default_pose);
  CHECK_FALSE(report(1).accepted());
  CHECK(report(1).estimate.refusal.find("moved") != std::string::npos);
  CHECK(report(1).state == pipeline::CalibrationState::aligned);
  CHECK(report(2).sensor == "b-0");
  CHECK(report(2).estimate.refusal.find("no coordinate offset") != std::string::npos);
  // Default pose [5, 6]: a calibrated (eq. 2 against the rest pose); b still has no coordinate offset.
  REQUIRE(report(3).accepted());
  CHECK(report(3).state == pipeline::CalibrationState::calibrated);
  CHECK(angle(*report(3).estimate.offset, bone_offset(coordinate_offset(q1, aligned), q2, rest)) < 1e-9);
  CHECK_FALSE(report(4).accepted());
  // Recalibration of the alignment [7, 8] (begin and end calls): a stays calibrated with the new offset.
  REQUIRE(report(5).accepted());
  CHECK(angle(*report(5).estimate.offset, coordinate_offset(q3, aligned)) < 1e-9);
  CHECK(report(5).state == pipeline::CalibrationState::calibrated);
  REQUIRE(report(6).accepted());
  CHECK(report(6).state == pipeline::CalibrationState::aligned);
  // Default pose [9, 10]: a recalibrated; b has no bone.
  CHECK(report(7).accepted());
  CHECK(report(8).estimate.refusal.find("no bone") != std::string::npos);
  // Alignment [11, 12]: a is silent (refused, the earlier calibration stays); b is taken.
  CHECK(report(9).sensor == "a-0");
  CHECK(report(9).estimate.refusal.find("0 samples") != std::string::npos);
  CHECK(report(9).state == pipeline::CalibrationState::calibrated);
  CHECK(report(10).accepted());
  const auto watches = live.watches();
  REQUIRE(watches[0].sensor_calibration.has_value());
  CHECK(angle(watches[0].sensor_calibration->world_q_earth(), coordinate_offset(q3, aligned)) < 1e-9);
  CHECK(angle(watches[0].sensor_calibration->sensor_q_bone(),
              bone_offset(coordinate_offset(q3, aligned), q3, rest)) < 1e-9);
}

TEST_CASE("memory stays bounded over a long session", "[live][memory]") {
  Scenario scenario;
  scenario.watches.push_back({"w-0"});
  scenario.watches.push_back({"a-0"});
  // The arm watch drops out for 20 s every minute.
  scenario.watches[1].sends = [](Nanoseconds t) { return (t.count() / 1'000'000'000) % 60 < 40; };
  scenario.bodies.push_back({});
  pipeline::LivePipeline live(options_with());
  live.assign_role("w-0", OrientationSource::wrist_watch);
  live.assign_role("a-0", OrientationSource::arm_watch);
  std::size_t max_early = 0, max_late = 0, frames = 0;
  pipeline::LiveFrame frame;
  const Nanoseconds duration = std::chrono::minutes(5);
  scenario.run(live, duration, [&](Nanoseconds now) {
    while (live.pull(frame)) ++frames;
    std::size_t& max = now < std::chrono::minutes(1) ? max_early : max_late;
    max = std::max(max, live.buffered().total());
  });
  INFO("max buffered: first minute " << max_early << ", after " << max_late);
  CHECK(frames > 29'000);
  // The first minute holds the presenter's first bone_length_frames frames; then only the channels' few
  // samples.
  CHECK(max_early <= live.options().bone_length_frames + 100);
  CHECK(max_late <= 60);
}

namespace {

/// One call made on a pipeline, recorded to replay it elsewhere.
struct Call {
  enum class Kind { watch, body, advance } kind = Kind::watch;
  Nanoseconds time{0};
  std::string sensor;
  std::uint32_t timestamp_ms = 0;
  Quaterniond q = Quaterniond::Identity();
  std::int64_t ticks = 0;
  kinect_v2::Body body;
};

void apply(pipeline::LivePipeline& live, const Call& call) {
  switch (call.kind) {
    case Call::Kind::watch: live.push_watch(call.sensor, call.time, call.timestamp_ms, call.q); break;
    case Call::Kind::body: live.push_body(call.time, from_kinect_ticks(call.ticks), call.body); break;
    case Call::Kind::advance: live.advance(call.time); break;
  }
}

kinect_v2::Body to_body(const io::KinectBodySample& sample) {
  kinect_v2::Body body;
  body.tracking_id = sample.tracking_id;
  for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
    const auto& in = sample.joints[j];
    auto& out = body.joints[j];
    out.camera_position_m = in.position_m;
    out.orientation_xyzw = std::array<double, 4>{in.orientation_wxyz[1], in.orientation_wxyz[2],
                                                 in.orientation_wxyz[3], in.orientation_wxyz[0]};
    out.tracking_state = static_cast<kinect_v2::TrackingState>(in.tracking_state);
  }
  return body;
}

bool same_frame(const pipeline::LiveFrame& a, const pipeline::LiveFrame& b) {
  if (a.index != b.index || a.presenter != b.presenter || a.setups.size() != b.setups.size() ||
      a.watches.size() != b.watches.size() || a.quality.deadline != b.quality.deadline)
    return false;
  for (std::size_t s = 0; s < a.setups.size(); ++s) {
    const auto& p = a.setups[s].wrist.position;
    const auto& q = b.setups[s].wrist.position;
    if (p.has_value() != q.has_value() || (p && *p != *q)) return false;
  }
  for (std::size_t w = 0; w < a.watches.size(); ++w) {
    const auto& p = a.watches[w].earth_q_sensor;
    const auto& q = b.watches[w].earth_q_sensor;
    if (a.watches[w].state != b.watches[w].state || p.has_value() != q.has_value() ||
        (p && p->coeffs() != q->coeffs()))
      return false;
  }
  return true;
}

}  // namespace

TEST_CASE("the same arrival order gives the same frames at real pacing over loopback and at full speed",
          "[live][loopback]") {
  // A short simulated session: its watch datagrams go over loopback UDP at
  // their pace, its bodies are pushed when due; every call is recorded.
  sim::SimulationOptions sim_options;
  sim_options.seed = 7;
  sim_options.duration_s = 3;
  const std::string path = (std::filesystem::temp_directory_path() /
                            ("presentpostures_test_live_" + std::to_string(::getpid()) + ".xdf"))
                               .string();
  {
    sim::Simulator simulator(sim_options);
    io::SessionLogWriter log(path, "simulated host clock");
    simulator.run(log, [](Nanoseconds, const Eigen::Vector3d&) {});
    log.close();
  }
  struct Timed {
    Nanoseconds receive;
    std::variant<io::WatchSample, io::KinectBodySample> data;
    std::uint32_t watch = 0;
  };
  std::vector<Timed> records;
  std::map<std::string, std::uint32_t> watch_number;
  pipeline::SessionEvents events;
  {
    std::ifstream file(path, std::ios::binary);
    io::SessionLogReader reader(file, path);
    while (auto record = reader.next()) {
      if (const auto* w = std::get_if<io::WatchSample>(&record->data)) {
        const std::string sensor = record->stream->source + "-" + std::to_string(record->stream->sensor_id);
        const auto number =
            watch_number.emplace(sensor, static_cast<std::uint32_t>(watch_number.size())).first->second;
        records.push_back({w->receive_time, *w, number});
      } else if (const auto* k = std::get_if<io::KinectBodySample>(&record->data)) {
        records.push_back({k->receive_time, *k, 0});
      } else if (const auto* e = std::get_if<io::SessionEvent>(&record->data)) {
        pipeline::detail::read_event(events, *e, "simulated");
      }
    }
  }
  std::filesystem::remove(path);
  std::stable_sort(records.begin(), records.end(),
                   [](const Timed& a, const Timed& b) { return a.receive < b.receive; });
  REQUIRE(records.size() > 500);
  REQUIRE(watch_number.size() == 2);

  adapters::UdpReceiverOptions receiver_options;
  receiver_options.bind_address = "127.0.0.1";
  receiver_options.port = 0;
  receiver_options.poll_timeout = milliseconds(1);
  adapters::UdpReceiver receiver(receiver_options);
  adapters::UdpSender sender({*adapters::parse_ipv4("127.0.0.1"), receiver.port()});

  pipeline::LiveOptions options;
  const auto configure = [&](pipeline::LivePipeline& live) {
    // Over loopback both watches come from 127.0.0.1: sensor ids 0 and 1 tell them apart.
    for (const auto& [sensor, number] : watch_number) {
      const auto role = events.roles.find(sensor);
      if (role != events.roles.end()) live.assign_role("127.0.0.1-" + std::to_string(number), role->second);
    }
    if (events.board) live.set_board(*events.board);
  };
  pipeline::LivePipeline paced(options);
  configure(paced);
  std::vector<Call> calls;
  std::vector<pipeline::LiveFrame> paced_frames;
  const auto record = [&](Call call) {
    apply(paced, call);
    calls.push_back(std::move(call));
    pipeline::LiveFrame frame;
    while (paced.pull(frame)) paced_frames.push_back(frame);
  };
  const auto on_packet = [&](const adapters::ReceivedPacket& packet) {
    Call call;
    call.kind = Call::Kind::watch;
    call.time = packet.receive_time;
    call.sensor = adapters::to_string(packet.sensor);
    call.timestamp_ms = packet.sample.packet.timestamp_ms;
    call.q = packet.sample.earth_q_sensor.cast<double>();
    record(std::move(call));
  };
  const auto steady_now = [] { return Nanoseconds(std::chrono::steady_clock::now().time_since_epoch()); };
  const Nanoseconds start = steady_now() - records.front().receive + milliseconds(20);
  std::size_t sent = 0;
  for (const Timed& r : records) {
    while (steady_now() < start + r.receive) {
      receiver.poll_once(on_packet);
      Call tick;
      tick.kind = Call::Kind::advance;
      tick.time = steady_now();
      record(tick);
    }
    if (const auto* w = std::get_if<io::WatchSample>(&r.data)) {
      adapters::SmartwatchPacket packet;
      packet.sensor_id = r.watch;
      packet.timestamp_ms = w->timestamp_ms;
      packet.w = w->wxyz[0];
      packet.x = w->wxyz[1];
      packet.y = w->wxyz[2];
      packet.z = w->wxyz[3];
      sender.send(&packet, 1);
      ++sent;
    } else {
      const auto& k = std::get<io::KinectBodySample>(r.data);
      Call call;
      call.kind = Call::Kind::body;
      call.time = steady_now();
      call.ticks = k.relative_time_ticks;
      call.body = to_body(k);
      record(std::move(call));
    }
  }
  // Collect the last datagrams (generous: a loaded machine may delay them).
  const Nanoseconds stop = steady_now() + std::chrono::seconds(5);
  while (receiver.counters().accepted < sent && steady_now() < stop) receiver.poll_once(on_packet);
  CHECK(receiver.counters().accepted == sent);

  pipeline::LivePipeline fast(options);
  configure(fast);
  std::vector<pipeline::LiveFrame> fast_frames;
  for (const Call& call : calls) {
    apply(fast, call);
    pipeline::LiveFrame frame;
    while (fast.pull(frame)) fast_frames.push_back(frame);
  }
  REQUIRE(paced_frames.size() > 200);
  REQUIRE(fast_frames.size() == paced_frames.size());
  std::size_t different = 0, with_watches = 0;
  for (std::size_t i = 0; i < paced_frames.size(); ++i) {
    different += !same_frame(paced_frames[i], fast_frames[i]);
    with_watches +=
        paced_frames[i].watches.size() == 2 && paced_frames[i].watches[0].state == InputState::fresh;
  }
  CHECK(different == 0);
  CHECK(with_watches > paced_frames.size() / 2);
  CHECK(paced.counters().watch_packets == sent);
}

TEST_CASE(
    "StreamingResampler: advance_to releases frames behind a silent channel; a push after close reopens",
    "[live][resample]") {
  StreamingResamplerd resampler(FrameGrid(Nanoseconds(0), milliseconds(10)), 2);
  const auto q_at = [](std::int64_t ms) { return watch_truth(milliseconds(ms)); };
  for (std::int64_t ms = 0; ms <= 1000; ms += 10) resampler.push(0, milliseconds(ms), q_at(ms));
  resampler.push(1, milliseconds(0), q_at(0));
  resampler.push(1, milliseconds(10), q_at(10));  // then channel 1 falls silent
  Frame<double> frame;
  std::vector<Frame<double>> frames;
  while (resampler.pull(frame)) frames.push_back(frame);
  REQUIRE(frames.size() == 1);  // frame 1 (10 ms) waits for channel 1's next sample
  resampler.advance_to(milliseconds(500));
  while (resampler.pull(frame)) frames.push_back(frame);
  REQUIRE(frames.size() == 50);
  for (std::size_t k = 1; k < 50; ++k) {
    CHECK(frames[k].status[0] == FrameStatus::valid);
    CHECK(frames[k].status[1] == FrameStatus::missing);
  }
  CHECK(resampler.missing_frames() == 49);
  resampler.close(1);
  while (resampler.pull(frame)) frames.push_back(frame);
  REQUIRE(frames.size() == 100);  // channel 0 determined frames up to 99 (990 ms)
  CHECK(frames[99].status[1] == FrameStatus::after_last);
  // Channel 1 comes back: no abort, it takes part again from frame 100.
  CHECK(resampler.push(1, milliseconds(1200), q_at(1200)) == SampleStatus::accepted);
  for (std::int64_t ms = 1010; ms <= 1300; ms += 10) resampler.push(0, milliseconds(ms), q_at(ms));
  while (resampler.pull(frame)) frames.push_back(frame);
  REQUIRE(frames.size() == 120);
  CHECK(frames[100].status[0] == FrameStatus::valid);
  REQUIRE(frames[110].status[1] == FrameStatus::valid);
  // Frame 110 lies between channel 1's samples at 10 ms and 1200 ms: eq. (6).
  const double s = (1100.0 - 10.0) / (1200.0 - 10.0);
  CHECK(angular_distance(frames[110].q[1], slerp(q_at(10), q_at(1200), s)) < 1e-9);
}
