// BvhPresenter (sim/bvh_presenter.hpp): the CMU chalkboard recording
// retargeted onto the Kinect skeleton, then a whole session simulated from
// it and replayed (pipeline/replay.hpp): the watch-driven wrist traces must
// give back the recording's own wrist path.

#include <unistd.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <presentpostures/io/bvh.hpp>
#include <presentpostures/pipeline/replay.hpp>
#include <presentpostures/sim/bvh_presenter.hpp>
#include <presentpostures/sim/simulator.hpp>
#include <string>
#include <vector>

using namespace presentpostures;
using kinect_v2::JointType;

namespace {

const std::string cmu_path = std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/cmu_79_32_chalkboard_writing.bvh";

const io::BvhMotion<double>& cmu() {
  static const io::BvhMotion<double> motion = io::read_bvh_file<double>(cmu_path);
  return motion;
}

double degrees(double radians) { return radians * 180 / M_PI; }

struct Errors {
  std::size_t count = 0;
  double mean = 0, median = 0, p95 = 0, max = 0;
};

Errors summarize(std::vector<double> e) {
  Errors out;
  out.count = e.size();
  if (e.empty()) return out;
  std::sort(e.begin(), e.end());
  for (const double v : e) out.mean += v;
  out.mean /= static_cast<double>(e.size());
  out.median = e[e.size() / 2];
  out.p95 = e[static_cast<std::size_t>(0.95 * static_cast<double>(e.size() - 1))];
  out.max = e.back();
  return out;
}

}  // namespace

TEST_CASE("bvh presenter: retargeting keeps the recorded wrist path exactly and the body plausible") {
  const auto& motion = cmu();
  for (const int setting : {1, 2}) {
    sim::BvhPresenterOptions options;
    options.setting = setting;
    options.height_m = 1.9;
    const sim::BvhPresenter presenter(motion, options, cmu_path);
    INFO("setting " << setting);
    const std::size_t hand = *motion.find("RightHand"), head = *motion.find("Head");
    const std::size_t wrist = kinect_v2::index(JointType::WristRight);
    double worst = 0;
    for (std::size_t f = 0; f < motion.frame_count; ++f) {
      const auto expected = presenter.to_world(motion.pose(f).position[hand]);
      worst = std::max(worst, (presenter.frame_pose(f).position[wrist] - expected).norm());
    }
    CHECK(worst < 1e-9);
    // The T-pose is 1.9 m tall (Head's End Site above the lowest point) and stands on the floor.
    const auto first = motion.pose(0);
    const Eigen::Vector3d top = presenter.to_world(*first.end_site[head]);
    CHECK(top.y() - options.floor_y == Approx(1.9).epsilon(1e-9));
    // The default pose holds the T-pose; its arms are within 10 degrees of the rest pose turned.
    const double t_default = 0.5 * (presenter.phases()[3].begin_s + presenter.phases()[3].end_s);
    REQUIRE(presenter.phases()[3].kind == sim::PhaseKind::default_pose);
    const sim::BodyPose pose = presenter.pose(t_default);
    for (const JointType j : {JointType::ElbowRight, JointType::WristRight, JointType::ElbowLeft,
                              JointType::WristLeft, JointType::SpineMid, JointType::SpineShoulder}) {
      const auto b = kinect_v2::index(j);
      const Quaterniond turned(presenter.world_q_rest_pose() *
                               presenter.skeleton().bone(b).world_q_bone_rest);
      CHECK(degrees(angular_distance(pose.world_q_bone[b], turned)) < 10);
    }
    // Facing: setting 1 towards the sensor, setting 2 world +x (the body frame's +z is the front).
    const Eigen::Vector3d front =
        pose.world_q_bone[kinect_v2::index(JointType::SpineMid)] * Eigen::Vector3d::UnitZ();
    const Eigen::Vector3d wanted = setting == 1 ? Eigen::Vector3d(0, 0, -1) : Eigen::Vector3d(1, 0, 0);
    CHECK(degrees(std::acos(std::clamp(front.dot(wanted), -1.0, 1.0))) < 15);
    // About 2.5 m from the sensor.
    CHECK(std::abs(pose.position[0].z() - 2.5) < 0.3);
    // The board is vertical, in front of the writing hand, its normal towards the presenter.
    const auto& board = presenter.board();
    CHECK(std::abs(board.plane().unit_normal.y()) < 1e-12);
    CHECK(board.height_above_board(pose.position[0]) > 0.2);
    CHECK(presenter.board_frames() > 300);
    CHECK(presenter.board_rms_m() < 0.1);
    CHECK(presenter.pattern() == nullptr);
    // Interpolation between recorded frames: halfway lies between the two frames' wrists.
    const double t = presenter.frame_time(100) + 0.5 * motion.frame_time_s;
    const auto mid = presenter.pose(t).position[wrist];
    const auto a = presenter.frame_pose(100).position[wrist], b = presenter.frame_pose(101).position[wrist];
    CHECK((mid - 0.5 * (a + b)).norm() < 0.25 * (a - b).norm() + 1e-6);
  }
}

TEST_CASE("bvh presenter: the forearm carries the recording's pronation") {
  const sim::BvhPresenter presenter(cmu(), {}, cmu_path);
  const std::size_t elbow = kinect_v2::index(JointType::ElbowRight),
                    wrist = kinect_v2::index(JointType::WristRight);
  // Twist of the forearm frame about its own axis relative to the upper arm's frame swung onto it.
  double low = 1e9, high = -1e9;
  for (std::size_t f = 0; f < cmu().frame_count; f += 4) {
    const auto pose = presenter.frame_pose(f);
    const Quaterniond swung = kinect_v2::orientation_towards(
        pose.world_q_bone[elbow], pose.world_q_bone[wrist] * Eigen::Vector3d::UnitY());
    const Quaterniond relative = swung.conjugate() * pose.world_q_bone[wrist];
    const double twist = degrees(2 * std::atan2(relative.y(), relative.w()));
    low = std::min(low, twist);
    high = std::max(high, twist);
  }
  INFO("forearm twist range " << low << " .. " << high << " deg");
  CHECK(high - low > 10);
  CHECK(high - low < 180);
}

TEST_CASE("bvh presenter: a session simulated from the CMU recording replays to the recorded wrist path") {
  const auto dir =
      std::filesystem::temp_directory_path() / ("pp_bvh_presenter_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string log_path = (dir / "session.xdf").string();

  sim::SimulationOptions options;
  options.seed = 7;
  sim::BvhPresenterOptions presenter_options;
  presenter_options.height_m = 1.85;
  auto presenter = std::make_unique<sim::BvhPresenter>(cmu(), presenter_options, cmu_path);
  const double begin_s = presenter->motion_begin_s();
  const double end_s = presenter->frame_time(cmu().frame_count - 1);
  std::vector<std::pair<Nanoseconds, Eigen::Vector3d>> truth;
  {
    sim::Simulator simulator(options, std::move(presenter));
    io::SessionLogWriter log(log_path, "simulated host clock", io::offline_xdf_writer_options());
    simulator.run(log, [&](Nanoseconds t, const Eigen::Vector3d& p) { truth.emplace_back(t, p); });
    log.close();
  }
  REQUIRE(truth.size() > 1000);
  REQUIRE(std::is_sorted(truth.begin(), truth.end(),
                         [](const auto& a, const auto& b) { return a.first < b.first; }));

  pipeline::Replay replay(log_path, {});
  replay.prepare();
  CHECK(!replay.events().pattern);
  std::array<std::vector<double>, 3> errors;
  std::size_t frames = 0;
  replay.run([&](const pipeline::ReplayFrame& frame) {
    const double t = static_cast<double>(frame.time.count()) * 1e-9;
    if (t < begin_s || t > end_s) return;
    ++frames;
    // The truth instant nearest to the frame time.
    auto it = std::lower_bound(truth.begin(), truth.end(), frame.time,
                               [](const auto& e, Nanoseconds x) { return e.first < x; });
    if (it == truth.end() || (it != truth.begin() && frame.time - (it - 1)->first < it->first - frame.time))
      --it;
    for (std::size_t s = 0; s < 3; ++s)
      if (frame.trace[s].position) errors[s].push_back((*frame.trace[s].position - it->second).norm());
  });
  std::filesystem::remove_all(dir);
  REQUIRE(frames > 700);
  const char* names[] = {"K", "KW", "KWA"};
  std::array<Errors, 3> summary;
  for (std::size_t s = 0; s < 3; ++s) {
    summary[s] = summarize(errors[s]);
    std::printf(
        "bvh session, wrist trace vs BVH wrist, %-3s: %zu frames, mean %.2f cm, median %.2f cm, p95 %.2f cm, "
        "max %.2f cm\n",
        names[s], summary[s].count, 100 * summary[s].mean, 100 * summary[s].median, 100 * summary[s].p95,
        100 * summary[s].max);
    CHECK(static_cast<double>(summary[s].count) > 0.95 * static_cast<double>(frames));
  }
  // Bounds: measured with seed 7 (KW mean 3.8 cm, p95 7.0 cm; KWA mean 6.5 cm,
  // p95 8.6 cm) plus a margin. Most of it is the default pose: the recorded
  // T-pose holds the arms 8 degrees below horizontal, so calibrating
  // against the rest pose tilts each watch-driven bone by 8 degrees (the
  // forearm, 0.26 m: 3.6 cm; upper arm and forearm, 0.57 m: up to 8 cm).
  CHECK(summary[1].mean < 0.055);
  CHECK(summary[1].p95 < 0.10);
  CHECK(summary[2].mean < 0.08);
  CHECK(summary[2].p95 < 0.11);
}
