// presentpostures replay SESSION.xdf [--setup K|KW|KWA|fused|all] [--frame-ms 10]
//                        [--calibration auto|poses] [--truth TRUTH.csv] --out DIR
//
// Replays a session log (pipeline/replay.hpp) and writes, per setup,
// DIR/trace_<setup>.csv (t_ms,x,y,z: world frame, metres; nan where the
// frame has no trace point) and DIR/motion_<setup>.bvh, plus DIR/report.json
// and DIR/traces.svg. With a board pattern in the session, Table I goes to
// stdout and into report.json. A session without a Kinect body (a log of
// `presentpostures receive`) gives DIR/orientation_<sensor>.csv per watch
// instead (t_ms,w,x,y,z: the watch's own earth_q_sensor on the frame grid,
// nan outside its samples) and report.json, no traces and no Table I.
//
// --truth TRUTH.csv (simulate's true wrist path, t_ms,x,y,z): each setup's
// wrist error against it (interpolated at the frame times) goes to stdout
// and report.json, over the writing frames (the true wrist within 0.1 m of
// the board plane) and over every frame after the calibration poses. A
// session without a board pattern then gets DIR/traces.svg too: the truth
// and each setup's trace at the writing frames, projected onto the board
// plane (the truth's best-fit plane if the session has no board).
//
// DIR/viewer.html: the replay in 3-D in a browser, offline (docs/viewer.md);
// --ink [--ink-setup S] [--pen-offset-m M]: DIR/ink.inkml and DIR/ink.svg (docs/ink.md).
//
// traces.svg is bounded whatever the session's length: with a pattern it
// draws each shape's first five windows; from a truth, at most
// figure_max_points points per panel, at least 1 mm apart.

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/io/bvh.hpp>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/io/svg.hpp>
#include <presentpostures/pipeline/replay.hpp>
#include <string>
#include <vector>

#include "commands.hpp"
#include "output.hpp"
#include "replay_outputs_ink.hpp"

namespace presentpostures::cli {
namespace {

struct ReplayCommandOptions {
  std::string input;
  std::string setup = "all";
  double frame_ms = 0;
  std::string calibration;
  std::string truth;
  std::string out;
  bool strict = false;
  std::string kinect_latency = "auto";
  pipeline::ReplayOptions limits;  ///< only the calibration limits are taken from here
  ReplayExtrasOptions extras;      // --ink, --ink-setup; viewer.html (replay_outputs_ink.hpp)
};

constexpr std::size_t figure_windows_per_shape = 5;
constexpr std::size_t figure_max_points = 20000;
constexpr double figure_min_step_m = 0.001;
constexpr double writing_max_height_m = 0.1;

/// simulate's truth file: t_ms,x,y,z in time order.
struct TruthPath {
  std::vector<Nanoseconds> time;
  std::vector<Eigen::Vector3d> wrist;
};

TruthPath read_truth(const std::string& name) {
  std::ifstream file(name);
  if (!file) throw InputError({name, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::CsvReader csv(file, name);
  csv.expect_header({"t_ms", "x", "y", "z"});
  TruthPath truth;
  while (csv.next_row()) {
    const Nanoseconds t = csv.time_ms(0);
    if (!truth.time.empty() && t < truth.time.back()) csv.fail(0, "time goes backwards");
    truth.time.push_back(t);
    truth.wrist.emplace_back(csv.position_m(1), csv.position_m(2), csv.position_m(3));
  }
  if (truth.time.size() < 2)
    throw InputError({name, csv.line() + 1, std::nullopt, std::nullopt}, "needs at least two rows");
  return truth;
}

/// The truth at frame times in increasing order (linear between rows), nullopt outside its span.
class TruthCursor {
 public:
  explicit TruthCursor(const TruthPath& truth) : truth_(truth) {}
  std::optional<Eigen::Vector3d> at(Nanoseconds t) {
    const auto& time = truth_.time;
    if (t < time.front() || t > time.back()) return std::nullopt;
    while (next_ + 1 < time.size() && time[next_] < t) ++next_;
    if (next_ == 0 || time[next_] == t) return truth_.wrist[next_];
    const Nanoseconds span = time[next_] - time[next_ - 1];
    const double s = static_cast<double>((t - time[next_ - 1]).count()) / static_cast<double>(span.count());
    return (1 - s) * truth_.wrist[next_ - 1] + s * truth_.wrist[next_];
  }

 private:
  const TruthPath& truth_;
  std::size_t next_ = 0;
};

/// Adds a figure point: a new polyline after a pen lift, points closer than figure_min_step_m left out.
void add_figure_point(std::vector<std::vector<Eigen::Vector2d>>& lines, std::size_t& points, bool pen_down,
                      const Eigen::Vector2d& p) {
  if (!pen_down) {
    if (!lines.empty() && !lines.back().empty()) lines.emplace_back();
    return;
  }
  if (points >= figure_max_points) return;
  if (lines.empty()) lines.emplace_back();
  if (!lines.back().empty() && (lines.back().back() - p).norm() < figure_min_step_m) return;
  lines.back().push_back(p);
  ++points;
}

nlohmann::json error_json(const std::optional<DistanceSummary<double>>& summary) {
  if (!summary) return {{"frames", 0}};
  return {{"frames", summary->count},
          {"mean_cm", 100 * summary->mean},
          {"median_cm", 100 * summary->median},
          {"p95_cm", 100 * summary->p95},
          {"max_cm", 100 * summary->max}};
}

nlohmann::json wxyz(const Quaterniond& q) { return {q.w(), q.x(), q.y(), q.z()}; }

nlohmann::json offset_json(const OffsetEstimate<double>& estimate) {
  nlohmann::json j = {{"samples", estimate.quality.sample_count},
                      {"max_spread_deg", estimate.quality.max_spread_deg},
                      {"rms_spread_deg", estimate.quality.rms_spread_deg}};
  if (estimate.offset) j["wxyz"] = wxyz(*estimate.offset);
  if (!estimate.refusal.empty()) j["refusal"] = estimate.refusal;
  return j;
}

nlohmann::json auto_calibration_json(const AutoCalibrationEstimate<double>& estimate) {
  const auto& q = estimate.quality;
  nlohmann::json j = {{"samples", q.sample_count},
                      {"used", q.used_count},
                      {"outliers", q.outlier_count},
                      {"motion_deg", detail::degrees(q.motion_rad)},
                      {"axis_spread", q.axis_spread},
                      {"residual_rms_deg_before_refinement", detail::degrees(q.initial.rms_rad)},
                      {"residual_rms_deg", detail::degrees(q.residual.rms_rad)},
                      {"residual_max_deg", detail::degrees(q.residual.max_rad)}};
  if (estimate.sensor) {
    j["coordinate_offset_wxyz"] = wxyz(estimate.sensor->world_q_earth());
    j["bone_offset_wxyz"] = wxyz(estimate.sensor->sensor_q_bone());
  }
  if (!estimate.refusal.empty()) j["refusal"] = estimate.refusal;
  return j;
}

nlohmann::json clock_json(const ClockEstimator& clock) {
  const ClockDiagnostics d = clock.diagnostics();
  nlohmann::json segments = nlohmann::json::array();
  for (std::size_t s = 0; s < clock.segment_count(); ++s) {
    const ClockSegment seg = clock.segment(s);
    segments.push_back({{"first_packet", seg.first_packet},
                        {"packets", seg.packets},
                        {"reordered", seg.reordered},
                        {"duplicates", seg.duplicates},
                        {"start_ms", to_milliseconds(seg.start_time)},
                        {"offset_ms", to_milliseconds(seg.line.offset)},
                        {"skew_ppm", seg.line.skew_ppm()},
                        {"skew_fitted", seg.skew_fitted},
                        {"envelope_width_ms", to_milliseconds(seg.envelope_width)}});
  }
  return {{"packets", d.packets}, {"segments", segments}};
}

// The simulation truth is written by `simulate`; read from a file, it is
// checked like any input: a missing or mistyped field is no check, never UB.
const nlohmann::json& json_field(const nlohmann::json& object, const char* key) {
  static const nlohmann::json none;
  const auto it = object.find(key);
  return it == object.end() ? none : *it;
}
std::string json_string(const nlohmann::json& object, const char* key) {
  const auto& value = json_field(object, key);
  return value.is_string() ? value.get<std::string>() : std::string();
}
double json_number(const nlohmann::json& object, const char* key) {
  const auto& value = json_field(object, key);
  return value.is_number() && std::isfinite(value.get<double>()) ? value.get<double>() : 0.0;
}

/// Compares the replay's estimates with the simulator's truth, when the session carries it.
nlohmann::json truth_check(const pipeline::Replay& replay) {
  const auto& truth = *replay.events().simulation_truth;
  nlohmann::json out = nlohmann::json::array();
  for (const auto& watch : replay.watches()) {
    const auto watches = truth.find("watches");
    if (watches == truth.end() || !watches->is_array()) break;
    for (const auto& entry : *watches) {
      if (!entry.is_object() || json_string(entry, "sensor") != watch.identity) continue;
      nlohmann::json check = {{"sensor", watch.identity}};
      const auto true_bone = pipeline::detail::json_wxyz(json_field(entry, "sensor_q_bone_wxyz"));
      const auto true_coordinate =
          pipeline::detail::json_wxyz(json_field(entry, "world_q_earth_at_zero_wxyz"));
      if (watch.sensor && true_bone)
        check["bone_offset_error_deg"] =
            detail::degrees(angular_distance(watch.sensor->sensor_q_bone(), *true_bone));
      if (watch.sensor && true_coordinate)
        check["coordinate_offset_error_deg"] =
            detail::degrees(angular_distance(watch.sensor->world_q_earth(), *true_coordinate));
      if (watch.clock.segment_count() > 0) {
        const ClockSegment seg = watch.clock.segment(0);
        const double true_skew = json_number(entry, "skew_ppm");
        check["skew_ppm"] = seg.line.skew_ppm();
        check["true_skew_ppm"] = json_number(entry, "host_per_sensor_skew_ppm");
        // Common time of the watch clock reading at host time 0 and at the session's end.
        const double zero_ms = json_number(entry, "timestamp_at_zero_ms");
        for (const double host_s : {0.0, to_milliseconds(watch.last_common) * 1e-3}) {
          const double timestamp_ms = zero_ms + host_s * 1e3 * (1 + true_skew * 1e-6);
          if (!(std::fabs(timestamp_ms) < 9e12)) continue;  // beyond int64 nanoseconds: no check
          const Nanoseconds common = watch.clock.to_common(
              0, Nanoseconds(static_cast<std::int64_t>(std::llround(timestamp_ms * 1e6))));
          check[host_s == 0.0 ? "clock_error_at_start_ms" : "clock_error_at_end_ms"] =
              to_milliseconds(common) - host_s * 1e3;
        }
      }
      out.push_back(check);
    }
  }
  return out;
}

/// The simulated Kinect's constant position bias of the dominant arm's
/// joints, in the world and in board coordinates (x, y along the board,
/// normal): a bias common to the trace that no sensor of the session
/// observes, so every setup anchored at these joints keeps it.
nlohmann::json kinect_bias_check(const pipeline::Replay& replay) {
  const auto& truth = json_field(*replay.events().simulation_truth, "kinect_joint_bias_m");
  if (!truth.is_object()) return nlohmann::json::object();
  const auto side = replay.events().dominant;
  nlohmann::json out = nlohmann::json::object();
  for (const auto joint : {kinect_v2::shoulder(side), kinect_v2::elbow(side), kinect_v2::wrist(side)}) {
    const auto it = truth.find(kinect_v2::name(joint));
    if (it == truth.end() || !it->is_array() || it->size() != 3 ||
        !std::all_of(it->begin(), it->end(), [](const nlohmann::json& c) { return c.is_number(); }))
      continue;
    const Eigen::Vector3d world_bias((*it)[0].get<double>(), (*it)[1].get<double>(), (*it)[2].get<double>());
    nlohmann::json entry = {{"world_m", {world_bias.x(), world_bias.y(), world_bias.z()}}};
    if (replay.events().board) {
      const Eigen::Vector3d board_bias = replay.events().board->world_q_board.conjugate() * world_bias * 100;
      entry["board_cm"] = {board_bias.x(), board_bias.y(), board_bias.z()};
    }
    out[kinect_v2::name(joint)] = entry;
  }
  return out;
}

/// orientation_<sensor>.csv; the sensor's source comes from the log, so only [A-Za-z0-9._-] reach the name.
std::string orientation_file_name(const std::string& identity) {
  std::string name = "orientation_" + identity + ".csv";
  for (char& c : name)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-') c = '_';
  return name;
}

/// A session without a Kinect body: each watch's own orientation on the grid, and the clocks.
void write_watch_only(pipeline::Replay& replay, const ReplayCommandOptions& options) {
  std::vector<std::unique_ptr<OutputStream>> files;
  std::vector<std::unique_ptr<io::CsvWriter>> csv;
  for (const auto& watch : replay.watches()) {
    files.push_back(
        std::make_unique<OutputStream>(options.out + "/" + orientation_file_name(watch.identity)));
    csv.push_back(std::make_unique<io::CsvWriter>(files.back()->stream()));
    csv.back()->field("t_ms").field("w").field("x").field("y").field("z").end_row();
  }
  replay.run([&](const pipeline::ReplayFrame& frame) {
    for (std::size_t w = 0; w < files.size(); ++w) {
      const auto& q = frame.watch_orientation[w];
      csv[w]->milliseconds(frame.time);
      if (q)
        csv[w]->number(q->w()).number(q->x()).number(q->y()).number(q->z());
      else
        csv[w]->field("nan").field("nan").field("nan").field("nan");
      csv[w]->end_row();
    }
  });
  for (auto& writer : csv) writer->flush();
  nlohmann::json watches = nlohmann::json::array();
  for (const auto& watch : replay.watches())
    watches.push_back({{"sensor", watch.identity},
                       {"packets", watch.packets},
                       {"clock", clock_json(watch.clock)},
                       {"orientation_file", orientation_file_name(watch.identity)}});
  const nlohmann::json report = {
      {"input", options.input},
      {"watch_only", true},
      {"frame_ms", to_milliseconds(replay.frame())},
      {"frames", replay.frame_count()},
      {"first_frame_ms", to_milliseconds(replay.grid().time(replay.first_frame()))},
      {"log_truncated", replay.io_truncated()},
      {"late_or_invalid_samples", replay.late_samples()},
      {"units", {{"time", "ms"}, {"quaternion", "w,x,y,z"}}},
      {"orientation", "earth_q_sensor as the watch reports it (uncalibrated)"},
      {"watches", watches}};
  OutputFile report_file(options.out + "/report.json");
  report_file.write(report.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
  for (auto& file : files) file->commit();
  report_file.commit();
  std::printf("watch-only session: %zu watches, %lld frames; orientation_<sensor>.csv in %s\n",
              replay.watches().size(), static_cast<long long>(replay.frame_count()), options.out.c_str());
}

/// --out must be a directory or a new name (created).
void prepare_output_directory(const std::string& out) {
  namespace fs = std::filesystem;
  std::error_code error;
  const fs::file_status status = fs::status(out, error);
  if (fs::exists(status) && !fs::is_directory(status))
    throw command_line_error("--out " + out + " exists and is not a directory");
  fs::create_directories(out, error);
  if (error) throw std::runtime_error("cannot create the directory " + out + ": " + error.message());
}

void run(const ReplayCommandOptions& options) {
  pipeline::ReplayOptions replay_options;
  replay_options.setups = {Setup::K, Setup::KW, Setup::KWA, Setup::fused};
  if (options.setup != "all") {
    const auto setup = setup_from_string(options.setup);
    if (!setup)
      throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                       "--setup: unknown setup '" + options.setup + "'");
    replay_options.setups = {*setup};
  }
  if (options.frame_ms > 0)
    replay_options.frame = Nanoseconds(static_cast<std::int64_t>(std::llround(options.frame_ms * 1e6)));
  if (options.calibration == "auto") replay_options.calibration_mode = pipeline::CalibrationMode::automatic;
  if (options.calibration == "poses") replay_options.calibration_mode = pipeline::CalibrationMode::poses;
  replay_options.calibration.max_spread_deg = options.limits.calibration.max_spread_deg;
  replay_options.auto_min_speed = options.limits.auto_min_speed;
  replay_options.auto_max_residual_deg = options.limits.auto_max_residual_deg;
  replay_options.auto_max_split_deg = options.limits.auto_max_split_deg;
  replay_options.max_heading_disagreement_deg = options.limits.max_heading_disagreement_deg;
  replay_options.latency.min_correlation = options.limits.latency.min_correlation;
  if (options.kinect_latency == "off") {
    replay_options.compensate_latency = false;
  } else if (options.kinect_latency != "auto") {
    char* end = nullptr;
    const double ms = std::strtod(options.kinect_latency.c_str(), &end);
    if (end == options.kinect_latency.c_str() || *end != '\0' || !std::isfinite(ms) || std::abs(ms) > 1000)
      throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                       "--kinect-latency: 'auto', 'off' or milliseconds in [-1000, 1000], not '" +
                           options.kinect_latency + "'");
    replay_options.kinect_latency = Nanoseconds(static_cast<std::int64_t>(std::llround(ms * 1e6)));
  }
  prepare_output_directory(options.out);

  pipeline::Replay replay(options.input, replay_options);
  replay.prepare();
  const auto print_diagnostics = [&](std::size_t from) {
    for (std::size_t i = from; i < replay.diagnostics().size(); ++i)
      std::fprintf(stderr, "replay: %s: %s %s: %s\n", replay.diagnostics()[i].severity.c_str(),
                   replay.diagnostics()[i].sensor.c_str(), replay.diagnostics()[i].step.c_str(),
                   replay.diagnostics()[i].message.c_str());
  };
  print_diagnostics(0);
  const std::size_t prepare_diagnostics = replay.diagnostics().size();
  if (replay.watch_only()) {
    write_watch_only(replay, options);
    return;
  }
  const auto& setups = replay_options.setups;
  const auto frame_count = static_cast<std::size_t>(replay.frame_count());
  ReplayExtrasOptions extras_options = options.extras;
  extras_options.out = options.out;
  ReplayExtras extras(replay, setups, extras_options);

  std::vector<std::unique_ptr<OutputStream>> trace_files, bvh_files;
  std::vector<std::unique_ptr<io::CsvWriter>> traces;
  std::vector<std::unique_ptr<io::BvhWriter<double>>> bvh;
  for (const Setup setup : setups) {
    const std::string name = to_string(setup);
    trace_files.push_back(std::make_unique<OutputStream>(options.out + "/trace_" + name + ".csv"));
    traces.push_back(std::make_unique<io::CsvWriter>(trace_files.back()->stream()));
    traces.back()->field("t_ms").field("x").field("y").field("z").end_row();
    bvh_files.push_back(std::make_unique<OutputStream>(options.out + "/motion_" + name + ".bvh"));
    bvh.push_back(std::make_unique<io::BvhWriter<double>>(bvh_files.back()->stream(), replay.skeleton(),
                                                          frame_count, replay.frame()));
  }
  // Board-plane polylines for the figure: points inside shape windows, broken at window edges.
  std::vector<std::vector<std::vector<Eigen::Vector2d>>> figure(setups.size());
  const auto& events = replay.events();
  const bool board = events.board.has_value() && events.pattern.has_value();
  // The windows drawn: each shape's first figure_windows_per_shape, so the figure stays bounded.
  std::vector<pipeline::Window> figure_windows;
  std::map<BoardShapeId, std::size_t> windows_per_shape;
  for (const auto& w : events.shape_windows)
    if (++windows_per_shape[w.shape] <= figure_windows_per_shape) figure_windows.push_back({w.begin, w.end});

  std::optional<TruthPath> truth;
  std::optional<BoardPlacement<double>> truth_plane;
  if (!options.truth.empty()) {
    truth = read_truth(options.truth);
    truth_plane = events.board;
    if (!truth_plane) {
      const auto plane = fit_plane(truth->wrist);
      if (plane)
        truth_plane = board_placement_on_plane<double>(plane->plane, Eigen::Vector3d::UnitY(),
                                                       -plane->plane.point, plane->plane.point);
    }
  }
  const Nanoseconds calibrated_from =
      std::max(events.alignment ? events.alignment->end : Nanoseconds(0),
               events.default_pose ? events.default_pose->end : Nanoseconds(0));
  std::optional<TruthCursor> truth_cursor;
  if (truth) truth_cursor.emplace(*truth);
  std::vector<std::vector<double>> writing_errors(setups.size()), calibrated_errors(setups.size());
  std::vector<std::vector<Eigen::Vector2d>> truth_figure;
  std::size_t truth_figure_points = 0;
  std::vector<std::size_t> figure_points(setups.size(), 0);
  const bool progress = isatty(STDERR_FILENO) != 0;
  std::vector<kinect_v2::BodyPose<double>> rest(setups.size());
  std::size_t done = 0;
  replay.run([&](const pipeline::ReplayFrame& frame) {
    bool drawing = false;
    for (const auto& w : figure_windows)
      if (frame.time >= w.begin && frame.time < w.end) drawing = true;
    const std::optional<Eigen::Vector3d> true_wrist =
        truth_cursor ? truth_cursor->at(frame.time) : std::nullopt;
    const bool writing = true_wrist && truth_plane &&
                         std::abs(truth_plane->height_above_board(*true_wrist)) <= writing_max_height_m;
    if (!board && truth_plane && true_wrist)
      add_figure_point(truth_figure, truth_figure_points, writing,
                       truth_plane->board_from_world(*true_wrist));
    for (std::size_t s = 0; s < setups.size(); ++s) {
      const auto& p = frame.trace[s].position;
      traces[s]->milliseconds(frame.time);
      if (p)
        traces[s]->number(p->x()).number(p->y()).number(p->z());
      else
        traces[s]->field("nan").field("nan").field("nan");
      traces[s]->end_row();
      if (frame.body[s]) {
        rest[s] = *frame.body[s];
      } else if (rest[s].world_q_bone.empty()) {
        rest[s].root_position = Eigen::Vector3d::Zero();
        rest[s].world_q_bone = replay.skeleton().rest_pose();
      }
      bvh[s]->write_frame(rest[s].root_position, rest[s].world_q_bone);
      if (board) {
        auto& lines = figure[s];
        if (drawing && p) {
          if (lines.empty() || lines.back().empty()) lines.emplace_back();
          lines.back().push_back(replay.events().board->board_from_world(*p));
        } else if (!lines.empty() && !lines.back().empty()) {
          lines.emplace_back();
        }
      } else if (truth_plane && true_wrist) {
        add_figure_point(figure[s], figure_points[s], writing && p,
                         p ? truth_plane->board_from_world(*p) : Eigen::Vector2d::Zero());
      }
      if (p && true_wrist) {
        const double error = (*p - *true_wrist).norm();
        if (writing) writing_errors[s].push_back(error);
        if (frame.time >= calibrated_from) calibrated_errors[s].push_back(error);
      }
    }
    extras.frame(frame);
    if (progress && (++done % 1000 == 0 || done == frame_count))
      std::fprintf(
          stderr, "\rreplay: frame %zu of %zu (%3.0f%%)", done, frame_count,
          100.0 * static_cast<double>(done) / static_cast<double>(std::max<std::size_t>(1, frame_count)));
  });
  if (progress) std::fprintf(stderr, "\n");
  print_diagnostics(prepare_diagnostics);
  for (std::size_t s = 0; s < setups.size(); ++s) {
    bvh[s]->finish();
    traces[s]->flush();
  }
  std::unique_ptr<OutputStream> svg;

  nlohmann::json report;
  report["input"] = options.input;
  report["frame_ms"] = to_milliseconds(replay.frame());
  report["frames"] = frame_count;
  report["first_frame_ms"] = to_milliseconds(replay.grid().time(replay.first_frame()));
  report["log_truncated"] = replay.io_truncated();
  report["late_or_invalid_samples"] = replay.late_samples();
  report["units"] = {{"position", "m"}, {"time", "ms"}, {"table1", "cm"}, {"quaternion", "w,x,y,z"}};
  report["world"] = "Kinect camera space";
  report["kinect"] = {{"frames", replay.kinect().frames}, {"clock", clock_json(replay.kinect().clock)}};
  if (replay.kinect().presenter) report["kinect"]["presenter_tracking_id"] = *replay.kinect().presenter;
  nlohmann::json lengths = nlohmann::json::object();
  for (std::size_t b = 0; b < replay.skeleton().size(); ++b)
    if (replay.bone_lengths().length[b])
      lengths[replay.skeleton().bone(b).name] = *replay.bone_lengths().length[b];
  report["bone_lengths_m"] = lengths;
  nlohmann::json watches = nlohmann::json::array();
  for (const auto& watch : replay.watches()) {
    nlohmann::json j = {
        {"sensor", watch.identity}, {"packets", watch.packets}, {"clock", clock_json(watch.clock)}};
    if (watch.role) j["role"] = to_string(*watch.role);
    if (watch.role && !watch.automatic) j["coordinate_offset"] = offset_json(watch.coordinate);
    if (watch.role && !watch.automatic) j["bone_offset"] = offset_json(watch.bone);
    if (watch.automatic) j["auto_calibration"] = auto_calibration_json(*watch.automatic);
    if (watch.role) j["calibration"] = !watch.sensor ? "none" : watch.automatic ? "auto" : "poses";
    if (watch.automatic_split_deg) j["auto_calibration_split_deg"] = *watch.automatic_split_deg;
    if (watch.role) {
      // Per-watch status: "ok", "doubtful" or "refused", with the diagnostics that made it so.
      std::string status = watch.sensor ? "ok" : "refused";
      nlohmann::json reasons = nlohmann::json::array();
      for (const auto& d : replay.diagnostics())
        if (d.sensor == watch.identity) {
          reasons.push_back(d.message);
          if (watch.sensor && d.severity == "doubtful") status = "doubtful";
        }
      j["calibration_status"] = status;
      j["calibration_reasons"] = reasons;
    }
    watches.push_back(j);
  }
  report["watches"] = watches;
  nlohmann::json diagnostics = nlohmann::json::array();
  const auto number = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); };
  for (const auto& d : replay.diagnostics())
    diagnostics.push_back({{"sensor", d.sensor},
                           {"step", d.step},
                           {"severity", d.severity},
                           {"measured", number(d.measured)},
                           {"limit", number(d.limit)},
                           {"message", d.message}});
  report["diagnostics"] = diagnostics;
  const auto& latency = replay.latency();
  report["kinect_latency"] = {
      {"shift_ms", to_milliseconds(replay.kinect_shift())},
      {"mode", options.kinect_latency},
      {"estimated_ms", latency.delay ? nlohmann::json(to_milliseconds(*latency.delay)) : nlohmann::json()},
      {"correlation", latency.correlation},
      {"pairs", latency.pairs},
      {"watch_rms_speed_rad_s", latency.watch_rms_speed},
      {"refusal", latency.reason}};
  if (replay.events().simulation_truth && replay.events().simulation_truth->contains("kinect_latency_ms")) {
    const auto& t = *replay.events().simulation_truth;
    const double relative = t.value("kinect_latency_ms", 0.0) - t.value("watch_base_delay_ms", 0.0);
    report["kinect_latency"]["simulated_relative_ms"] = relative;
  }
  report["default_pose_heading_deg"] = {
      {"kinect", replay.kinect_heading() ? nlohmann::json(detail::degrees(*replay.kinect_heading()))
                                         : nlohmann::json()},
      {"event",
       replay.event_heading() ? nlohmann::json(detail::degrees(*replay.event_heading())) : nlohmann::json()},
      {"limit", options.limits.max_heading_disagreement_deg}};
  if (replay.events().simulation_truth) {
    report["simulation_check"] = truth_check(replay);
    report["simulation_kinect_bias"] = kinect_bias_check(replay);
  }
  nlohmann::json missing = nlohmann::json::object();
  for (std::size_t s = 0; s < setups.size(); ++s) missing[to_string(setups[s])] = replay.missing()[s];
  report["frames_without_trace"] = missing;

  // Table I and the truth errors go to stdout only once every output is
  // committed: a run that fails prints no table.
  std::string printed;
  // Without one tracked Kinect joint the traces rest on positions the Kinect
  // itself marks as guesses: no table, and the report says why.
  const auto& lengths_found = replay.bone_lengths().length;
  const bool any_tracked = std::any_of(lengths_found.begin(), lengths_found.end(),
                                       [](const std::optional<double>& l) { return l.has_value(); });
  if (board && !any_tracked) {
    const char* reason =
        "the session's Kinect body has no tracked joint (no frame with both ends of a bone tracked)";
    append_printf(printed, "Table I: not computed: %s\n", reason);
    report["table1"] = nullptr;
    report["table1_refusal"] = reason;
  }
  if (board && any_tracked) {
    nlohmann::json table = nlohmann::json::object();
    append_printf(printed,
                  "Table I: distance of the large rectangle and circle traces to the ground truth [cm]\n");
    append_printf(printed, "%-6s %-10s %9s %9s %13s %13s %8s\n", "setup", "shape", "fit_mean", "fit_std",
                  "coverage_mean", "coverage_std", "points");
    for (std::size_t s = 0; s < setups.size(); ++s) {
      nlohmann::json entry = nlohmann::json::object();
      for (const auto& [shape, value] : replay.table()[s]) {
        // The paper's large rectangle and circle, and every shape of the board's own (by its id);
        // the paper's small shapes are in report.json's table1_shapes.
        const bool own = static_cast<std::size_t>(shape) >= board_shape_count;
        if (!own && shape != BoardShapeId::large_rectangle && shape != BoardShapeId::large_circle) continue;
        const std::string name = own ? io::printable_excerpt(replay.events().shape_name(shape))
                                 : shape == BoardShapeId::large_rectangle ? "rectangle"
                                                                          : "circle";
        if (own) {
          if (value.metrics)
            std::printf("%-6s %-10s %9.2f %9.2f %13.2f %13.2f %8zu\n", to_string(setups[s]), name.c_str(),
                        100 * value.metrics->shape_fit.mean, 100 * value.metrics->shape_fit.std_dev,
                        100 * value.metrics->shape_coverage.mean, 100 * value.metrics->shape_coverage.std_dev,
                        value.trace_points);
          else
            std::printf("%-6s %-10s no trace points in the shape's windows\n", to_string(setups[s]),
                        name.c_str());
          continue;
        }
        if (!value.metrics) {
          entry[name] = {{"trace_points", value.trace_points}};
          append_printf(printed, "%-6s %-10s no trace points in the shape's windows\n", to_string(setups[s]),
                        name.c_str());
          continue;
        }
        const auto& m = *value.metrics;
        entry[name] = {{"fit_mean_cm", 100 * m.shape_fit.mean},
                       {"fit_std_cm", 100 * m.shape_fit.std_dev},
                       {"coverage_mean_cm", 100 * m.shape_coverage.mean},
                       {"coverage_std_cm", 100 * m.shape_coverage.std_dev},
                       {"fit_median_cm", 100 * m.shape_fit.median},
                       {"fit_p95_cm", 100 * m.shape_fit.p95},
                       {"fit_max_cm", 100 * m.shape_fit.max},
                       {"trace_points", value.trace_points}};
        append_printf(printed, "%-6s %-10s %9.2f %9.2f %13.2f %13.2f %8zu\n", to_string(setups[s]),
                      name.c_str(), 100 * m.shape_fit.mean, 100 * m.shape_fit.std_dev,
                      100 * m.shape_coverage.mean, 100 * m.shape_coverage.std_dev, value.trace_points);
      }
      table[to_string(setups[s])] = entry;
    }
    report["table1"] = table;
    // Every shape the board lists (the paper's four, or the board event's own), by shape id.
    nlohmann::json all_shapes = nlohmann::json::object();
    for (std::size_t s = 0; s < setups.size(); ++s) {
      nlohmann::json entry = nlohmann::json::object();
      for (const auto& [shape, value] : replay.table()[s]) {
        nlohmann::json e = {{"trace_points", value.trace_points}};
        if (value.metrics)
          e.update({{"fit_mean_cm", 100 * value.metrics->shape_fit.mean},
                    {"fit_p95_cm", 100 * value.metrics->shape_fit.p95},
                    {"coverage_mean_cm", 100 * value.metrics->shape_coverage.mean},
                    {"coverage_std_cm", 100 * value.metrics->shape_coverage.std_dev}});
        entry[replay.events().shape_name(shape)] = e;
      }
      all_shapes[to_string(setups[s])] = entry;
    }
    report["table1_shapes"] = all_shapes;
    report["table1_std_kind"] = distance_std_kind;

    std::vector<std::vector<Eigen::Vector2d>> pattern;
    for (const auto& shape : replay.events().pattern->shapes) pattern.push_back(shape.board_points);
    std::vector<io::SvgPanel> panels{{"ground truth (board pattern)", {}, "#000000"}};
    const char* colours[] = {"#d62728", "#1f77b4", "#2ca02c", "#9467bd"};
    for (std::size_t s = 0; s < setups.size(); ++s)
      panels.push_back({std::string("setup ") + to_string(setups[s]), figure[s], colours[s % 4]});
    svg = std::make_unique<OutputStream>(options.out + "/traces.svg");
    io::write_svg_figure(svg->stream(), pattern, panels);
  }
  if (truth) {
    nlohmann::json errors = nlohmann::json::object();
    append_printf(printed,
                  "wrist trace against %s [cm]; writing: the true wrist within %.2f m of the board plane\n",
                  options.truth.c_str(), writing_max_height_m);
    append_printf(printed, "%-6s %-17s %7s %8s %8s %8s %8s\n", "setup", "frames", "count", "mean", "median",
                  "p95", "max");
    for (std::size_t s = 0; s < setups.size(); ++s) {
      const auto writing = summarize_distances(writing_errors[s]);
      const auto calibrated = summarize_distances(calibrated_errors[s]);
      errors[to_string(setups[s])] = {{"writing", error_json(writing)},
                                      {"after_calibration", error_json(calibrated)}};
      for (const auto& [name, summary] :
           {std::pair{"writing", writing}, std::pair{"after_calibration", calibrated}})
        if (summary)
          append_printf(printed, "%-6s %-17s %7zu %8.2f %8.2f %8.2f %8.2f\n", to_string(setups[s]), name,
                        summary->count, 100 * summary->mean, 100 * summary->median, 100 * summary->p95,
                        100 * summary->max);
    }
    report["truth_error"] = {{"file", options.truth},
                             {"writing_max_height_m", writing_max_height_m},
                             {"after_calibration_from_ms", to_milliseconds(calibrated_from)},
                             {"interpolation", "linear between truth rows"},
                             {"setups", errors}};
    if (!board && truth_plane) {
      std::vector<io::SvgPanel> panels{{"truth (writing frames)", {}, "#000000"}};
      const char* colours[] = {"#d62728", "#1f77b4", "#2ca02c", "#9467bd"};
      for (std::size_t s = 0; s < setups.size(); ++s)
        panels.push_back({std::string("setup ") + to_string(setups[s]), figure[s], colours[s % 4]});
      io::SvgFigureOptions svg_options;
      svg_options.closed_pattern = false;
      svg_options.margin_m = 0.03;
      svg = std::make_unique<OutputStream>(options.out + "/traces.svg");
      io::write_svg_figure(svg->stream(), truth_figure, panels, svg_options);
    }
  }
  report.update(extras.finish(replay));
  printed += extras.printed();
  OutputFile report_file(options.out + "/report.json");
  report_file.write(report.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
  // Every output is complete: only now do they replace what the directory held.
  for (std::size_t s = 0; s < setups.size(); ++s) {
    trace_files[s]->commit();
    bvh_files[s]->commit();
  }
  if (svg) svg->commit();
  extras.commit();
  report_file.commit();
  std::fputs(printed.c_str(), stdout);
  std::fflush(stdout);
  if (options.strict)
    for (const auto& d : replay.diagnostics())
      if (d.step == "setup" && d.severity == "refused") throw std::runtime_error("--strict: " + d.message);
}

}  // namespace

void register_replay(CLI::App& app) {
  auto options = std::make_shared<ReplayCommandOptions>();
  CLI::App* command =
      app.add_subcommand("replay", "Replay a session log: traces per setup, BVH, Table I, figure");
  command->add_option("input", options->input, "session log (XDF)")->required()->check(CLI::ExistingFile);
  command->add_option("--setup", options->setup, "K, KW, KWA, fused or all")
      ->check(CLI::IsMember({"K", "KW", "KWA", "fused", "all"}))
      ->capture_default_str();
  command->add_option("--frame-ms", options->frame_ms, "frame time (default: the session's, else 10)")
      ->check(FiniteRange(0.1, 10000));
  command
      ->add_option("--calibration", options->calibration,
                   "watch calibration: poses (alignment and default pose) or auto (from motion against the "
                   "Kinect); default: poses where the session has both, else auto")
      ->check(CLI::IsMember({"auto", "poses"}));
  command
      ->add_option("--truth", options->truth,
                   "true wrist path (simulate --truth, t_ms,x,y,z): trace errors; figure without a pattern")
      ->check(CLI::ExistingFile);
  command->add_option("--out", options->out, "output directory")->required();
  command->add_flag("--strict", options->strict,
                    "exit non-zero when a requested setup has no trace (after writing the outputs)");
  command
      ->add_option(
          "--kinect-latency", options->kinect_latency,
          "the Kinect's delay after the watches: auto (estimated from the motion), off, or milliseconds")
      ->capture_default_str();
  auto& limits = options->limits;
  command
      ->add_option("--max-pose-spread-deg", limits.calibration.max_spread_deg,
                   "alignment and default pose: refuse a window whose samples lie further from their mean")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command
      ->add_option("--auto-min-speed", limits.auto_min_speed,
                   "automatic calibration: use only instants where the watch turns at least this fast, rad/s")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  command
      ->add_option("--auto-max-residual-deg", limits.auto_max_residual_deg,
                   "automatic calibration: refuse a solve whose residual RMS exceeds this")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command
      ->add_option("--auto-max-split-deg", limits.auto_max_split_deg,
                   "automatic calibration: refuse when the window's halves disagree by more than this")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command
      ->add_option("--max-heading-disagreement-deg", limits.max_heading_disagreement_deg,
                   "default pose: above this the Kinect's heading replaces the event's (reported)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command
      ->add_option("--latency-min-correlation", limits.latency.min_correlation,
                   "Kinect latency: refuse the estimate below this correlation")
      ->check(CLI::Range(-1.0, 1.0))
      ->capture_default_str();
  command->add_flag(
      "--ink", options->extras.ink,
      "digital ink from a setup's wrist trace: DIR/ink.inkml (W3C InkML), DIR/ink.svg (docs/ink.md)");
  command
      ->add_option("--ink-setup", options->extras.ink_setup,
                   "the setup --ink uses (default: fused, else the first)")
      ->check(CLI::IsMember({"K", "KW", "KWA", "fused"}));
  command
      ->add_option("--pen-offset-m", options->extras.pen_offset_m,
                   "--ink's pen offset from the wrist (default: estimated per setup from the session)")
      ->check(CLI::Range(0.0, 0.5));
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
