// The live view's server streaming a synthetic presenter, for the browser
// test tests/viewer/viewer_live.mjs (docs/viewer.md, "Live"):
//   viewer_live_server SECONDS
// prints "PORT n" once it listens (127.0.0.1, a port the kernel picked),
// waits up to 120 s for a browser to connect, then streams SECONDS of frames
// in real time (a 10 ms frame grid, sent at 30 fps): the Kinect skeleton's
// rest pose swaying, and a wrist point that writes three 1 s strokes on the
// board with lifts between; exits 0 after a last second of serving.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <thread>

#include "live_view.hpp"

using namespace presentpostures;

int main(int argc, char** argv) try {
  const double seconds = argc > 1 ? std::atof(argv[1]) : 5;
  const auto skeleton = kinect_v2::skeleton<double>();
  const BoardPattern<double> pattern = paper_board_pattern<double>(0.01);
  BoardPlacement<double> board;
  board.world_p_board = Eigen::Vector3d(0, 0.3, 3.0);
  board.world_q_board =
      Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()));  // facing the sensor
  cli::LiveView view({"K", "fused"}, skeleton, board, &pattern, 1);
  std::printf("PORT %u\n", static_cast<unsigned>(view.port()));
  std::fflush(stdout);
  for (int i = 0; i < 12000 && view.clients() == 0; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  if (view.clients() == 0) {
    std::fprintf(stderr, "viewer_live_server: no client connected\n");
    return 1;
  }
  const auto start = std::chrono::steady_clock::now();
  const auto frames = static_cast<std::int64_t>(seconds * 100);
  const auto rest = skeleton.joint_positions(Eigen::Vector3d(0, 0, 2.5), skeleton.rest_pose());
  std::array<kinect_v2::TrackingState, kinect_v2::joint_count> states;
  for (std::int64_t f = 0; f < frames; ++f) {
    std::this_thread::sleep_until(start + std::chrono::milliseconds(10 * f));
    const double t = 0.01 * static_cast<double>(f);
    std::vector<Eigen::Vector3d> joints = rest;
    for (auto& p : joints) p.x() += 0.2 * std::sin(t);
    for (std::size_t j = 0; j < states.size(); ++j)
      states[j] = (j + static_cast<std::size_t>(f / 30)) % 5 == 0 ? kinect_v2::TrackingState::Inferred
                                                                  : kinect_v2::TrackingState::Tracked;
    // Writes for 1 s, lifts for 0.6 s: a horizontal line per stroke at 0.3 m/s.
    const double phase = std::fmod(t, 1.6);
    const double height = phase < 1.0 ? 0.06 : 0.06 + 0.1 * std::sin(M_PI * (phase - 1.0) / 0.6);
    const Eigen::Vector3d board_point(-0.6 + 0.3 * phase + 0.4 * std::floor(t / 1.6), 0.1, height);
    const Eigen::Vector3d wrist = board.world_q_board * board_point + board.world_p_board;
    view.frame(Nanoseconds(10'000'000 * f), {joints, joints}, {wrist, wrist}, states);
  }
  view.finish();
  std::this_thread::sleep_for(std::chrono::seconds(1));
  std::printf("SENT frames %llu strokes %llu\n", static_cast<unsigned long long>(view.frames_sent()),
              static_cast<unsigned long long>(view.strokes_sent()));
  return 0;
} catch (const std::exception& e) {
  std::fprintf(stderr, "viewer_live_server: %s\n", e.what());
  return 1;
}
