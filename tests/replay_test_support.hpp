// Helpers shared by the tests that simulate a session and replay it
// (test_replay.cpp, test_calibration_fusion.cpp): the simulator's exact
// wrist truth and a per-process temporary log path.

#pragma once

#include <unistd.h>

#include <algorithm>
#include <cstddef>
#include <filesystem>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/sim/simulator.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <vector>

namespace presentpostures::test {

/// The simulated wrist at every simulated instant.
struct Truth {
  std::vector<Nanoseconds> time;
  std::vector<Eigen::Vector3d> wrist;

  /// The true wrist at t, linearly interpolated between simulated instants.
  Eigen::Vector3d at(Nanoseconds t) const {
    const auto it = std::lower_bound(time.begin(), time.end(), t);
    if (it == time.begin()) return wrist.front();
    if (it == time.end()) return wrist.back();
    const auto i = static_cast<std::size_t>(it - time.begin());
    const double s =
        static_cast<double>((t - time[i - 1]).count()) / static_cast<double>((time[i] - time[i - 1]).count());
    return (1 - s) * wrist[i - 1] + s * wrist[i];
  }
};

/// `<temp>/presentpostures_<test>_<pid>_<name>`: per process, so that test
/// runs of two build trees never share a file.
inline std::string temp_path(const std::string& test, const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          ("presentpostures_" + test + "_" + std::to_string(::getpid()) + "_" + name))
      .string();
}

/// Simulates a session into the log at `path`; returns the wrist truth.
inline Truth simulate(const sim::SimulationOptions& options, const std::string& path) {
  Truth truth;
  sim::Simulator simulator(options);
  io::SessionLogWriter log(path, "simulated host clock", io::offline_xdf_writer_options());
  simulator.run(log, [&](Nanoseconds t, const Eigen::Vector3d& p) {
    truth.time.push_back(t);
    truth.wrist.push_back(p);
  });
  log.close();
  return truth;
}

}  // namespace presentpostures::test
