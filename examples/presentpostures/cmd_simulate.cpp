// presentpostures simulate --seed N [--setting 1|2] [--duration-s D] [--motion FILE.bvh]
//                          -o SESSION.xdf --truth TRUTH.csv
//
// Writes a synthetic session (sim/simulator.hpp) as a session log and the
// true dominant-wrist path (header t_ms,x,y,z; world frame, metres; t_ms on
// the session log's receive clock, exact to the nanosecond).

#include <cstdio>
#include <memory>
#include <presentpostures/io/bvh.hpp>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/sim/bvh_presenter.hpp>
#include <presentpostures/sim/simulator.hpp>
#include <string>

#include "commands.hpp"
#include "output.hpp"

namespace presentpostures::cli {
namespace {

struct SimulateOptions {
  sim::SimulationOptions simulation;
  std::string output;
  std::string truth;
  std::string motion;
};

/// The longest --duration-s: four hours, within what replay accepts at 10 ms frames.
constexpr double max_simulated_s = 4 * 3600;

void run(const SimulateOptions& options) {
  refuse_output_naming_input(options.truth, {options.output}, "--truth");
  refuse_output_naming_input(options.output, {options.motion}, "-o");
  refuse_output_naming_input(options.truth, {options.motion}, "--truth");
  // --motion: the recorded BVH drives the presenter (retargeted onto the
  // Kinect skeleton, sim/bvh_presenter.hpp), scaled to a seeded height.
  std::unique_ptr<sim::Presenter> presenter;
  if (!options.motion.empty()) {
    sim::BvhPresenterOptions presenter_options;
    presenter_options.setting = options.simulation.setting;
    sim::Random random = sim::Random(options.simulation.seed).fork(11);
    presenter_options.height_m = random.uniform(1.79, 1.98);
    presenter = std::make_unique<sim::BvhPresenter>(io::read_bvh_file<double>(options.motion),
                                                    presenter_options, options.motion);
  }
  if (options.simulation.kinect.latency_min_ms > options.simulation.kinect.latency_max_ms)
    throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                     "--kinect-latency-min-ms is above --kinect-latency-max-ms");
  sim::Simulator simulator(options.simulation, std::move(presenter));
  OutputFile truth(options.truth);
  truth.write("t_ms,x,y,z\n");
  StagedPath output(options.output);
  io::SessionLogWriter log(output.write_path(), "simulated host clock", io::offline_xdf_writer_options());
  char line[160];
  simulator.run(log, [&](Nanoseconds t, const Eigen::Vector3d& wrist) {
    std::snprintf(line, sizeof line, ",%.17g,%.17g,%.17g\n", wrist.x(), wrist.y(), wrist.z());
    truth.write(io::format_decimal_ms(t));
    truth.write(line);
  });
  log.close();
  truth.commit();
  output.commit();
}

}  // namespace

void register_simulate(CLI::App& app) {
  auto options = std::make_shared<SimulateOptions>();
  CLI::App* command =
      app.add_subcommand("simulate", "Write a seeded synthetic session log and its ground truth");
  command->add_option("--seed", options->simulation.seed, "random seed (same seed, same bytes)")
      ->required()
      ->check(UnsignedInteger64());
  command
      ->add_option("--setting", options->simulation.setting,
                   "1: presenter faces the Kinect, 2: faces the board")
      ->check(CLI::IsMember({1, 2}))
      ->capture_default_str();
  command
      ->add_option("--duration-s", options->simulation.duration_s,
                   "session length; default: calibration plus five rounds of the pattern")
      ->check(FiniteRange(1e-3, max_simulated_s));
  command
      ->add_option("--pen-speed", options->simulation.pen_speed,
                   "pen speed along the pattern, m/s (default: drawn from 0.25-0.35 by the seed)")
      ->check(FiniteRange(0.05, 2.0));
  command
      ->add_option("--motion", options->motion,
                   "drive the presenter from a recorded BVH (CMU skeleton names, first frame a T-pose)")
      ->check(CLI::ExistingFile);
  auto& kinect = options->simulation.kinect;
  command
      ->add_option("--kinect-latency-min-ms", kinect.latency_min_ms,
                   "the session's Kinect latency is drawn uniformly from [min, max] ms")
      ->check(CLI::Range(0.0, 1000.0))
      ->capture_default_str();
  command->add_option("--kinect-latency-max-ms", kinect.latency_max_ms, "see --kinect-latency-min-ms")
      ->check(CLI::Range(0.0, 1000.0))
      ->capture_default_str();
  auto& pose = options->simulation.default_pose_wobble;
  command
      ->add_option("--pose-sway-deg", pose.sway_deg,
                   "default pose: peak sway per axis of each dominant-arm bone, degrees (0.2-0.6 Hz)")
      ->check(CLI::Range(0.0, 45.0))
      ->capture_default_str();
  command
      ->add_option("--pose-tremor-deg", pose.tremor_deg,
                   "default pose: peak tremor per axis, degrees (8-12 Hz)")
      ->check(CLI::Range(0.0, 45.0))
      ->capture_default_str();
  auto& alignment = options->simulation.watch.alignment_wobble;
  command
      ->add_option("--alignment-sway-deg", alignment.sway_deg,
                   "alignment pose: peak sway per axis of each hand-held watch, degrees (0.2-0.6 Hz)")
      ->check(CLI::Range(0.0, 45.0))
      ->capture_default_str();
  command->add_option("-o,--output", options->output, "session log (XDF)")->required();
  command->add_option("--truth", options->truth, "true wrist path CSV (t_ms,x,y,z)")->required();
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
