#pragma once

/// The session events a replay or the live pipeline reads
/// (docs/session-log.md): board, pattern and shape windows, calibration
/// windows, bone assignment, frame period, simulation truth.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/metrics.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/setups.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <vector>

namespace presentpostures::pipeline {

struct Window {
  Nanoseconds begin{0}, end{0};
  bool contains(Nanoseconds t) const { return t >= begin && t <= end; }
};

/// What the session's events say (docs/session-log.md).
struct SessionEvents {
  std::optional<BoardPlacement<double>> board;
  std::optional<BoardPattern<double>> pattern;
  std::vector<ShapeWindow> shape_windows;
  std::optional<Window> alignment, default_pose;
  std::optional<Quaterniond> world_q_sensor_aligned;
  Quaterniond world_q_rest_pose =
      Quaterniond::Identity();                     ///< turns the skeleton's rest pose for the default pose
  bool has_world_q_rest_pose = false;              ///< the default_pose event gave world_q_rest_pose
  std::map<std::string, OrientationSource> roles;  ///< "192.168.0.105-0" -> wrist_watch / arm_watch
  kinect_v2::Side dominant = kinect_v2::Side::right;
  std::optional<double> frame_ms;
  std::optional<nlohmann::json> simulation_truth;
  std::vector<std::string> problems;  ///< events (or parts) that could not be used, and why
  std::size_t count = 0;
};

namespace detail {

inline Nanoseconds seconds_to_ns(double s) {
  return Nanoseconds(static_cast<std::int64_t>(std::llround(s * 1e9)));
}

inline std::optional<Quaterniond> json_wxyz(const nlohmann::json& value) {
  if (!value.is_array() || value.size() != 4) return std::nullopt;
  for (const auto& c : value)
    if (!c.is_number()) return std::nullopt;
  return safe_normalized(from_wxyz(value[0].get<double>(), value[1].get<double>(), value[2].get<double>(),
                                   value[3].get<double>()));
}

inline std::optional<BoardShapeId> shape_from_string(const std::string& text) {
  for (std::size_t i = 0; i < board_shape_count; ++i)
    if (text == to_string(static_cast<BoardShapeId>(i))) return static_cast<BoardShapeId>(i);
  return std::nullopt;
}

/// The board event's `shapes` list: rectangles and circles of any size and
/// place, each with one of the four shape ids (the shape events name them).
/// Entries that cannot be used go to `problems` and are left out.
inline std::optional<BoardPattern<double>> board_pattern_from_json(const nlohmann::json& shapes,
                                                                   std::vector<std::string>& problems) {
  BoardPattern<double> pattern;
  for (const auto& entry : shapes) {
    const std::string id_text = entry.is_object() ? entry.value("id", "") : "";
    const auto id = shape_from_string(id_text);
    const std::string kind = entry.is_object() ? entry.value("kind", "") : "";
    const auto& size = entry.is_object() ? entry.value("size_m", nlohmann::json()) : nlohmann::json();
    const auto& centre = entry.is_object() ? entry.value("board_centre", nlohmann::json()) : nlohmann::json();
    const bool centre_ok = centre.is_array() && centre.size() == 2 && centre[0].is_number() &&
                           centre[1].is_number() && std::isfinite(centre[0].get<double>()) &&
                           std::isfinite(centre[1].get<double>());
    const bool size_ok = size.is_number() && std::isfinite(size.get<double>()) && size.get<double>() > 0 &&
                         size.get<double>() <= 100;
    if (!id || (kind != "rectangle" && kind != "circle") || !size_ok || !centre_ok) {
      problems.push_back("board: shape '" + id_text +
                         "' left out: needs an id of the four shape ids, kind rectangle or circle, size_m in "
                         "(0, 100] and board_centre [x, y]");
      continue;
    }
    if (std::any_of(pattern.shapes.begin(), pattern.shapes.end(),
                    [&](const auto& s) { return s.id == *id; })) {
      problems.push_back("board: shape '" + id_text + "' listed twice; the second is left out");
      continue;
    }
    BoardShape<double> shape{*id,
                             kind == "circle" ? ShapeKind::circle : ShapeKind::rectangle,
                             size.get<double>(),
                             Point2<double>(centre[0].get<double>(), centre[1].get<double>()),
                             {}};
    // 1 mm spacing as the paper pattern, at most 100000 points per outline.
    const double spacing = std::max(0.001, 4 * shape.size / 100000);
    shape.board_points = shape_outline(shape.kind, shape.size, spacing);
    for (auto& point : shape.board_points) point += shape.board_centre;
    pattern.shapes.push_back(std::move(shape));
  }
  if (pattern.shapes.empty()) return std::nullopt;
  return pattern;
}

/// Interprets one event; unknown events are counted and kept out of the way.
inline void read_event(SessionEvents& events, const io::SessionEvent& event, const std::string& source) {
  ++events.count;
  const auto fail = [&](const std::string& problem) {
    throw InputError(
        {source, std::nullopt, std::nullopt, std::nullopt},
        "event at " + std::to_string(static_cast<double>(event.time.count()) * 1e-9) + " s: " + problem);
  };
  nlohmann::json json = nlohmann::json::parse(event.json, nullptr, false);
  if (json.is_discarded() || !json.is_object()) fail("not a JSON object");
  const std::string kind = json.value("event", "");
  const auto window = [&]() -> Window {
    if (!json.contains("begin_s") || !json.contains("end_s") || !json["begin_s"].is_number() ||
        !json["end_s"].is_number())
      fail("'" + kind + "' needs numbers begin_s and end_s");
    const Window w{seconds_to_ns(json["begin_s"].get<double>()), seconds_to_ns(json["end_s"].get<double>())};
    if (w.end < w.begin) fail("'" + kind + "' ends before it begins");
    return w;
  };
  if (kind == "session") {
    if (json.contains("frame_ms") && json["frame_ms"].is_number())
      events.frame_ms = json["frame_ms"].get<double>();
  } else if (kind == "board") {
    BoardPlacement<double> placement;
    const auto q = json.contains("world_q_board_wxyz") ? json_wxyz(json["world_q_board_wxyz"]) : std::nullopt;
    const auto& p = json.value("world_p_board", nlohmann::json());
    if (!q || !p.is_array() || p.size() != 3) fail("'board' needs world_q_board_wxyz and world_p_board");
    placement.world_q_board = *q;
    placement.world_p_board = Eigen::Vector3d(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
    events.board = placement;
    events.pattern.reset();
    if (json.contains("shapes") && json["shapes"].is_array() && !json["shapes"].empty())
      events.pattern = board_pattern_from_json(json["shapes"], events.problems);
    else if (json.value("pattern", "") == "paper")
      events.pattern = paper_board_pattern<double>(0.001);
    else
      events.problems.push_back("board: no 'shapes' list and no \"pattern\": \"paper\": no Table I");
  } else if (kind == "bone_assignment") {
    events.dominant =
        json.value("dominant", "right") == "left" ? kinect_v2::Side::left : kinect_v2::Side::right;
    for (const auto& entry : json.value("assignments", nlohmann::json::array())) {
      const std::string role = entry.value("role", "");
      const std::string sensor = entry.value("sensor", "");
      if (role == "wrist_watch") events.roles[sensor] = OrientationSource::wrist_watch;
      if (role == "arm_watch") events.roles[sensor] = OrientationSource::arm_watch;
    }
  } else if (kind == "alignment_pose") {
    events.alignment = window();
    if (json.contains("world_q_sensor_aligned_wxyz")) {
      events.world_q_sensor_aligned = json_wxyz(json["world_q_sensor_aligned_wxyz"]);
      if (!events.world_q_sensor_aligned) fail("world_q_sensor_aligned_wxyz is not a quaternion");
    }
  } else if (kind == "default_pose") {
    events.default_pose = window();
    if (json.contains("world_q_rest_pose_wxyz")) {
      const auto q = json_wxyz(json["world_q_rest_pose_wxyz"]);
      if (!q) fail("world_q_rest_pose_wxyz is not a quaternion");
      events.world_q_rest_pose = *q;
      events.has_world_q_rest_pose = true;
    }
  } else if (kind == "shape") {
    const auto id = shape_from_string(json.value("id", ""));
    if (!id) fail("unknown shape id");
    const Window w = window();
    events.shape_windows.push_back({*id, w.begin, w.end});
  } else if (kind == "simulation_truth") {
    events.simulation_truth = json;
  }
}

}  // namespace detail

}  // namespace presentpostures::pipeline
