// presentpostures calibrate STREAM.csv --align-ms A,B --pose-ms C,D
//
// Calibrates one recorded orientation stream (eqs. 1-2): the coordinate
// offset from the samples in the alignment window, the bone offset from the
// samples in the default-pose window, and prints both with their quality as
// one JSON object. Rows whose quaternion is NaN (a tracker that lost the
// target) are skipped and counted in "skipped_rows"; any other quaternion
// must be finite and within 1e-3 of unit (float data, io/csv.hpp
// check_unit_quaternion), else exit 2 naming the line.

#include <array>
#include <cmath>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <presentpostures/calibration.hpp>
#include <presentpostures/io/csv.hpp>
#include <string>
#include <vector>

#include "commands.hpp"
#include "output.hpp"

namespace presentpostures::cli {
namespace {

struct CalibrateOptions {
  std::string input;
  std::string time_column = "t_ms";
  std::vector<std::string> quaternion_columns{"w", "x", "y", "z"};
  std::vector<double> align_ms;
  std::vector<double> pose_ms;
  std::vector<double> bone_default_wxyz{1, 0, 0, 0};
  std::vector<double> aligned_wxyz;
  double max_spread_deg = 2.0;
};

nlohmann::json wxyz_json(const Quaterniond& q) { return {q.w(), q.x(), q.y(), q.z()}; }

nlohmann::json quality_json(const WindowQuality<double>& quality) {
  return {{"samples", quality.sample_count},
          {"max_spread_deg", quality.max_spread_deg},
          {"rms_spread_deg", quality.rms_spread_deg}};
}

Quaterniond option_quaternion(const std::vector<double>& wxyz, const std::string& option) {
  const auto q = safe_normalized(from_wxyz(wxyz[0], wxyz[1], wxyz[2], wxyz[3]));
  if (!q)
    throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                     option + ": zero or NaN quaternion");
  return *q;
}

void run(const CalibrateOptions& options) {
  std::ifstream file(options.input);
  if (!file) throw InputError({options.input, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::CsvReader csv(file, options.input);
  csv.read_header();
  const std::size_t time_index = csv.column(options.time_column);
  std::vector<std::size_t> q_index;
  for (const auto& name : options.quaternion_columns) q_index.push_back(csv.column(name));

  const auto window_ns = [](const std::vector<double>& ms) {
    return std::pair{Nanoseconds(static_cast<std::int64_t>(std::llround(ms[0] * 1e6))),
                     Nanoseconds(static_cast<std::int64_t>(std::llround(ms[1] * 1e6)))};
  };
  const auto [align_begin, align_end] = window_ns(options.align_ms);
  const auto [pose_begin, pose_end] = window_ns(options.pose_ms);

  std::vector<Quaterniond> align_samples, pose_samples;
  std::size_t rows = 0, skipped = 0;
  while (csv.next_row()) {
    ++rows;
    const Nanoseconds t = csv.time_ms(time_index);
    const std::array<double, 4> wxyz{csv.number(q_index[0]), csv.number(q_index[1]), csv.number(q_index[2]),
                                     csv.number(q_index[3])};
    if (std::isnan(wxyz[0]) || std::isnan(wxyz[1]) || std::isnan(wxyz[2]) || std::isnan(wxyz[3])) {
      ++skipped;
      continue;
    }
    if (wxyz[0] == 0 && wxyz[1] == 0 && wxyz[2] == 0 && wxyz[3] == 0) csv.fail_row("zero quaternion");
    csv.check_unit_quaternion(wxyz, {q_index[0], q_index[1], q_index[2], q_index[3]});
    const Quaterniond q = from_wxyz(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
    if (t >= align_begin && t <= align_end) align_samples.push_back(q.normalized());
    if (t >= pose_begin && t <= pose_end) pose_samples.push_back(q.normalized());
  }

  CalibrationOptionsd calibration;
  calibration.max_spread_deg = options.max_spread_deg;
  if (!options.aligned_wxyz.empty())
    calibration.world_q_sensor_aligned = option_quaternion(options.aligned_wxyz, "--aligned-pose");
  const Quaterniond world_q_bone_default = option_quaternion(options.bone_default_wxyz, "--bone-default");

  nlohmann::json out;
  out["input"] = options.input;
  out["rows"] = rows;
  out["skipped_rows"] = skipped;
  out["quaternion_order"] = "wxyz";
  const auto coordinate = estimate_coordinate_offset(align_samples, calibration);
  out["coordinate_offset"] = {{"quality", quality_json(coordinate.quality)}};
  if (!coordinate) throw std::runtime_error(coordinate.refusal);
  out["coordinate_offset"]["world_q_earth"] = wxyz_json(*coordinate.offset);

  const auto bone = estimate_bone_offset(*coordinate.offset, pose_samples, world_q_bone_default, calibration);
  out["bone_offset"] = {{"quality", quality_json(bone.quality)}};
  if (!bone) throw std::runtime_error(bone.refusal);
  out["bone_offset"]["sensor_q_bone"] = wxyz_json(*bone.offset);

  // Eq. (1) applied back to the windows' means: the alignment window must
  // land on the alignment pose and the default-pose window on the default bone.
  const CalibratedSensord sensor(*coordinate.offset, *bone.offset);
  const auto pose_mean = average_orientations(pose_samples);
  out["check"] = {
      {"default_pose_error_deg",
       detail::degrees(angular_distance(sensor.world_q_bone(pose_mean->mean), world_q_bone_default))}};
  std::cout << out.dump(2) << '\n';
}

}  // namespace

void register_calibrate(CLI::App& app) {
  auto options = std::make_shared<CalibrateOptions>();
  CLI::App* command = app.add_subcommand(
      "calibrate",
      "Coordinate and bone offsets (eqs. 1-2) from an alignment window and a default-pose window");
  command->add_option("input", options->input, "CSV with a time column (decimal ms) and quaternion columns")
      ->required();
  command->add_option("--time-column", options->time_column, "name of the time column (decimal milliseconds)")
      ->capture_default_str();
  command
      ->add_option("--quaternion-columns", options->quaternion_columns,
                   "names of the w,x,y,z columns, in that order")
      ->delimiter(',')
      ->expected(4)
      ->capture_default_str();
  command->add_option("--align-ms", options->align_ms, "alignment-pose window BEGIN,END (ms)")
      ->delimiter(',')
      ->expected(2)
      ->required();
  command->add_option("--pose-ms", options->pose_ms, "default-pose window BEGIN,END (ms)")
      ->delimiter(',')
      ->expected(2)
      ->required();
  command->add_option("--bone-default", options->bone_default_wxyz, "world_q_bone_default as w,x,y,z")
      ->delimiter(',')
      ->expected(4)
      ->capture_default_str();
  command
      ->add_option("--aligned-pose", options->aligned_wxyz,
                   "world_q_sensor in the alignment pose as w,x,y,z (default: the paper's pose)")
      ->delimiter(',')
      ->expected(4);
  command->add_option("--max-spread-deg", options->max_spread_deg, "refuse windows that spread more")
      ->capture_default_str()
      ->check(FinitePositive());
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
