// presentpostures evaluate --seeds A-B --setting 1|2 [--calibration auto|poses] [--rounds N]
//
// Simulates one session per seed (as `simulate --seed S --setting N`),
// replays it with every setup (as `replay --setup all`) and prints, pooled
// over the seeds, per setup: the wrist-path error (3-D distance of the
// trace to the simulated true wrist, every frame after the calibration
// poses: mean and p95; and the mean over the frames in which the Kinect
// infers the dominant wrist), and Table I's shape fit and coverage of the
// large rectangle and circle (mean over the sessions). The session logs go
// to a temporary directory of this process and are removed.

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <presentpostures/pipeline/replay.hpp>
#include <presentpostures/sim/simulator.hpp>
#include <string>
#include <vector>

#include "commands.hpp"

namespace presentpostures::cli {
namespace {

struct EvaluateOptions {
  std::string seeds;
  int setting = 1;
  int rounds = 5;
  std::string calibration;
};

std::pair<std::uint64_t, std::uint64_t> parse_seeds(const std::string& text) {
  const auto fail = [&] {
    throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                     "--seeds: A-B with 1 <= A <= B < 2^63 and at most 1000 seeds, not '" + text + "'");
  };
  const auto dash = text.find('-');
  try {
    std::size_t used = 0;
    const std::uint64_t a = std::stoull(text.substr(0, dash), &used);
    if (used != text.substr(0, dash).size()) fail();
    std::uint64_t b = a;
    if (dash != std::string::npos) {
      b = std::stoull(text.substr(dash + 1), &used);
      if (used != text.size() - dash - 1) fail();
    }
    if (a < 1 || b < a || b - a >= 1000) fail();
    return {a, b};
  } catch (const std::logic_error&) {
    fail();
  }
  return {0, 0};
}

void run(const EvaluateOptions& options) {
  const auto [first, last] = parse_seeds(options.seeds);
  const std::vector<Setup> setups{Setup::K, Setup::KW, Setup::KWA, Setup::fused};
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("presentpostures_evaluate_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::vector<std::vector<double>> errors(setups.size()), inferred(setups.size());
  std::vector<std::array<std::vector<double>, 4>> table(setups.size());  // fit, coverage x rectangle, circle
  std::size_t diagnostics = 0;
  for (std::uint64_t seed = first; seed <= last; ++seed) {
    sim::SimulationOptions simulation;
    simulation.seed = seed;
    simulation.setting = options.setting;
    simulation.rounds = options.rounds;
    const std::string path = (dir / ("s" + std::to_string(seed) + ".xdf")).string();
    std::vector<Nanoseconds> truth_time;
    std::vector<Eigen::Vector3d> truth_wrist;
    {
      sim::Simulator simulator(simulation);
      io::SessionLogWriter log(path, "simulated host clock", io::offline_xdf_writer_options());
      simulator.run(log, [&](Nanoseconds t, const Eigen::Vector3d& p) {
        truth_time.push_back(t);
        truth_wrist.push_back(p);
      });
      log.close();
    }
    pipeline::ReplayOptions replay_options;
    replay_options.setups = setups;
    if (options.calibration == "auto") replay_options.calibration_mode = pipeline::CalibrationMode::automatic;
    if (options.calibration == "poses") replay_options.calibration_mode = pipeline::CalibrationMode::poses;
    pipeline::Replay replay(path, replay_options);
    replay.prepare();
    const auto& events = replay.events();
    const Nanoseconds calibrated_from =
        std::max(events.alignment ? events.alignment->end : Nanoseconds(0),
                 events.default_pose ? events.default_pose->end : Nanoseconds(0));
    std::size_t cursor = 0;
    replay.run([&](const pipeline::ReplayFrame& frame) {
      if (frame.time < calibrated_from || frame.time < truth_time.front() || frame.time > truth_time.back())
        return;
      while (cursor + 1 < truth_time.size() && truth_time[cursor + 1] < frame.time) ++cursor;
      const std::size_t next = std::min(cursor + 1, truth_time.size() - 1);
      const double span = static_cast<double>((truth_time[next] - truth_time[cursor]).count());
      const double s = span > 0 ? static_cast<double>((frame.time - truth_time[cursor]).count()) / span : 0;
      const Eigen::Vector3d truth = (1 - s) * truth_wrist[cursor] + s * truth_wrist[next];
      for (std::size_t k = 0; k < setups.size(); ++k) {
        if (!frame.trace[k].position) continue;
        const double e = (*frame.trace[k].position - truth).norm();
        errors[k].push_back(e);
        if (frame.wrist_state != kinect_v2::TrackingState::Tracked) inferred[k].push_back(e);
      }
    });
    for (std::size_t k = 0; k < setups.size(); ++k)
      for (const auto& [shape, entry] : replay.table()[k]) {
        if (!entry.metrics) continue;
        const std::size_t column = shape == BoardShapeId::large_rectangle ? 0
                                   : shape == BoardShapeId::large_circle  ? 1
                                                                          : 2;
        if (column > 1) continue;
        table[k][column].push_back(entry.metrics->shape_fit.mean);
        table[k][2 + column].push_back(entry.metrics->shape_coverage.mean);
      }
    for (const auto& d : replay.diagnostics())
      std::fprintf(stderr, "evaluate: seed %llu: %s: %s %s: %s\n", static_cast<unsigned long long>(seed),
                   d.severity.c_str(), d.sensor.c_str(), d.step.c_str(), d.message.c_str());
    diagnostics += replay.diagnostics().size();
    std::fprintf(stderr,
                 "evaluate: seed %llu: Kinect latency %.1f ms simulated, shift %.1f ms estimated (%s)\n",
                 static_cast<unsigned long long>(seed),
                 events.simulation_truth ? events.simulation_truth->value("kinect_latency_ms", 0.0) : 0.0,
                 to_milliseconds(replay.kinect_shift()), replay.latency_method().c_str());
    std::filesystem::remove(path);
  }
  std::filesystem::remove_all(dir);
  const auto mean = [](const std::vector<double>& v) {
    double sum = 0;
    for (const double x : v) sum += x;
    return v.empty() ? NAN : sum / static_cast<double>(v.size());
  };
  std::printf(
      "setting %d, seeds %llu-%llu, calibration %s: wrist-path error [cm] (every frame after the poses), "
      "Table I [cm] (mean over sessions)\n",
      options.setting, static_cast<unsigned long long>(first), static_cast<unsigned long long>(last),
      options.calibration.empty() ? "default" : options.calibration.c_str());
  std::printf("%-6s %8s %8s %14s %10s %10s %10s %10s %8s\n", "setup", "mean", "p95", "inferred_mean",
              "fit_rect", "fit_circ", "cov_rect", "cov_circ", "frames");
  for (std::size_t k = 0; k < setups.size(); ++k) {
    const auto summary = summarize_distances(errors[k]);
    std::printf("%-6s %8.2f %8.2f %14.2f %10.2f %10.2f %10.2f %10.2f %8zu\n", to_string(setups[k]),
                summary ? 100 * summary->mean : NAN, summary ? 100 * summary->p95 : NAN,
                100 * mean(inferred[k]), 100 * mean(table[k][0]), 100 * mean(table[k][1]),
                100 * mean(table[k][2]), 100 * mean(table[k][3]), errors[k].size());
  }
  std::printf("diagnostics: %zu (on stderr)\n", diagnostics);
}

}  // namespace

void register_evaluate(CLI::App& app) {
  auto options = std::make_shared<EvaluateOptions>();
  CLI::App* command = app.add_subcommand(
      "evaluate", "Simulate and replay a range of seeds: wrist-path error and Table I per setup, pooled");
  command->add_option("--seeds", options->seeds, "seeds A-B (inclusive)")->required();
  command->add_option("--setting", options->setting, "1: presenter faces the Kinect, 2: faces the board")
      ->check(CLI::IsMember({1, 2}))
      ->capture_default_str();
  command->add_option("--rounds", options->rounds, "rounds of the pattern per session")
      ->check(CLI::Range(1, 100))
      ->capture_default_str();
  command->add_option("--calibration", options->calibration, "as replay --calibration")
      ->check(CLI::IsMember({"auto", "poses"}));
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
