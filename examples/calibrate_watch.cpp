// Calibrates the watches of a recorded session from their packets (eqs. 1-4):
// each watch's clock is fitted (eq. 3 plus skew), its samples are put on the
// common time scale (eq. 4), and the samples inside the session's alignment
// and default-pose windows give the coordinate offset world_q_earth and the
// bone offset sensor_q_bone (eqs. 1-2). Simulated sessions carry the true
// bone offset, which is printed next to the estimate.
//
//   calibrate_watch [SESSION.xdf]   (default: examples/data/session_setting2.xdf)

#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <presentpostures/calibration.hpp>
#include <presentpostures/clock.hpp>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/skeleton.hpp>
#include <string>
#include <vector>

namespace pp = presentpostures;
using pp::Nanoseconds;

namespace {

struct Watch {
  pp::ClockEstimator clock;
  std::vector<std::pair<Nanoseconds, pp::Quaterniond>> samples;  // (sensor time, earth_q_sensor)
};

Nanoseconds seconds(const nlohmann::json& value) {
  return Nanoseconds(std::llround(value.get<double>() * 1e9));
}

pp::Quaterniond wxyz(const nlohmann::json& v) {
  return pp::from_wxyz(v[0].get<double>(), v[1].get<double>(), v[2].get<double>(), v[3].get<double>());
}

}  // namespace

int main(int argc, char** argv) {
  const std::string path = argc > 1 ? argv[1] : "examples/data/session_setting2.xdf";
  std::ifstream file(path, std::ios::binary);
  if (!file) return std::fprintf(stderr, "calibrate_watch: cannot open %s\n", path.c_str()), 2;

  std::map<std::string, Watch> watches;  // by "source-sensor_id"
  std::map<std::string, nlohmann::json> events;
  try {
    pp::io::SessionLogReader reader(file, path);
    while (const auto record = reader.next()) {
      if (const auto* sample = std::get_if<pp::io::WatchSample>(&record->data)) {
        Watch& watch = watches[record->stream->source + "-" + std::to_string(record->stream->sensor_id)];
        const Nanoseconds timestamp = std::chrono::milliseconds(sample->timestamp_ms);
        watch.clock.add(sample->receive_time, timestamp);
        const auto q = pp::safe_normalized(
            pp::from_wxyz(sample->wxyz[0], sample->wxyz[1], sample->wxyz[2], sample->wxyz[3]));
        if (q) watch.samples.emplace_back(timestamp, q->cast<double>());
      } else if (const auto* event = std::get_if<pp::io::SessionEvent>(&record->data)) {
        const auto json = nlohmann::json::parse(event->json, nullptr, false);
        if (json.is_object()) events[json.value("event", "")] = json;
      }
    }
  } catch (const pp::InputError& error) {
    std::fprintf(stderr, "calibrate_watch: %s\n", error.what());
    return 2;
  }
  if (!events.count("alignment_pose") || !events.count("default_pose") || !events.count("bone_assignment")) {
    std::fprintf(stderr, "calibrate_watch: the session marks no alignment and default-pose windows\n");
    return 1;
  }
  const auto& alignment = events["alignment_pose"];
  const auto& pose = events["default_pose"];
  pp::CalibrationOptionsd options;  // max_spread_deg = 2
  if (alignment.contains("world_q_sensor_aligned_wxyz"))
    options.world_q_sensor_aligned = wxyz(alignment["world_q_sensor_aligned_wxyz"]).normalized();
  const pp::Quaterniond world_q_rest_pose = pose.contains("world_q_rest_pose_wxyz")
                                                ? wxyz(pose["world_q_rest_pose_wxyz"]).normalized()
                                                : pp::Quaterniond::Identity();
  const pp::Skeletond skeleton = pp::kinect_v2::skeleton<double>();

  int calibrated = 0;
  for (const auto& assignment : events["bone_assignment"]["assignments"]) {
    const std::string sensor = assignment.value("sensor", "");
    const auto bone = skeleton.find(assignment.value("bone", ""));
    if (!watches.count(sensor) || !bone) continue;
    const Watch& watch = watches[sensor];
    std::vector<pp::Quaterniond> aligned, posed;
    for (const auto& [timestamp, q] : watch.samples) {
      const Nanoseconds t = *watch.clock.to_common(timestamp);  // eq. (4) with the fitted skew
      if (t >= seconds(alignment["begin_s"]) && t <= seconds(alignment["end_s"])) aligned.push_back(q);
      if (t >= seconds(pose["begin_s"]) && t <= seconds(pose["end_s"])) posed.push_back(q);
    }
    const auto coordinate = pp::estimate_coordinate_offset(aligned, options);
    if (!coordinate) {
      std::printf("%s: refused (%s): %s\n", sensor.c_str(), pp::to_string(coordinate.reason),
                  coordinate.refusal.c_str());
      continue;
    }
    const pp::Quaterniond world_q_bone_default = world_q_rest_pose * skeleton.bone(*bone).world_q_bone_rest;
    const auto bone_offset =
        pp::estimate_bone_offset(*coordinate.offset, posed, world_q_bone_default, options);
    if (!bone_offset) {
      std::printf("%s: refused (%s): %s\n", sensor.c_str(), pp::to_string(bone_offset.reason),
                  bone_offset.refusal.c_str());
      continue;
    }
    const pp::Quaterniond& x = *coordinate.offset;
    const pp::Quaterniond& y = *bone_offset.offset;
    const auto segment = watch.clock.segment(0);
    std::printf(
        "%s on %s: clock skew %.1f ppm; alignment %zu samples (spread %.2f deg), pose %zu (%.2f deg)\n",
        sensor.c_str(), skeleton.bone(*bone).name.c_str(), segment.line.skew_ppm(), aligned.size(),
        coordinate.quality.max_spread_deg, posed.size(), bone_offset.quality.max_spread_deg);
    std::printf("  world_q_earth = (%.4f, %.4f, %.4f, %.4f)  sensor_q_bone = (%.4f, %.4f, %.4f, %.4f)\n",
                x.w(), x.x(), x.y(), x.z(), y.w(), y.x(), y.y(), y.z());
    for (const auto& truth : events["simulation_truth"].value("watches", nlohmann::json::array()))
      if (truth.value("sensor", "") == sensor)
        std::printf("  bone offset error against the simulation truth: %.2f deg\n",
                    pp::to_degrees(pp::angular_distance(y, wxyz(truth["sensor_q_bone_wxyz"]).normalized())));
    ++calibrated;
  }
  std::printf("calibrated %d of %zu watches\n", calibrated, watches.size());
  return calibrated > 0 ? 0 : 1;
}
