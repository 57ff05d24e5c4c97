#pragma once

/// The session events a replay or the live pipeline reads
/// (docs/session-log.md): board, pattern and shape windows, calibration
/// windows, bone assignment, frame period, simulation truth.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/io/validate.hpp>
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
  /// Shape names by BoardShapeId: the paper's four, then every other name a
  /// board or shape event uses, in order of first use.
  std::vector<std::string> shape_names{
      to_string(BoardShapeId::large_rectangle), to_string(BoardShapeId::large_circle),
      to_string(BoardShapeId::small_rectangle), to_string(BoardShapeId::small_circle)};

  /// A board lists at most this many shapes with at most max_board_points
  /// outline points in all (each indexed for Table I); past either, entries
  /// are reported and left out. A session names at most max_shape_names.
  static constexpr std::size_t max_board_shapes = 1000;
  static constexpr std::size_t max_board_points = 2'000'000;
  static constexpr std::size_t max_shape_names = 4 * max_board_shapes;

  /// The id of a shape name (a new name gets the next id); nullopt for an
  /// empty name or one past max_shape_names.
  std::optional<BoardShapeId> shape_id(const std::string& name) {
    if (name.empty()) return std::nullopt;
    const auto it = std::find(shape_names.begin(), shape_names.end(), name);
    if (it != shape_names.end()) return static_cast<BoardShapeId>(it - shape_names.begin());
    if (shape_names.size() >= max_shape_names) return std::nullopt;
    shape_names.push_back(name);
    return static_cast<BoardShapeId>(shape_names.size() - 1);
  }
  /// The name of a shape id (shape_id's inverse).
  const std::string& shape_name(BoardShapeId id) const {
    PRESENTPOSTURES_ASSERT(static_cast<std::size_t>(id) < shape_names.size(),
                           "SessionEvents: unknown shape id");
    return shape_names[static_cast<std::size_t>(id)];
  }
};

namespace detail {

inline std::optional<Quaterniond> json_wxyz(const nlohmann::json& value) {
  if (!value.is_array() || value.size() != 4) return std::nullopt;
  for (const auto& c : value)
    if (!c.is_number()) return std::nullopt;
  return safe_normalized(from_wxyz(value[0].get<double>(), value[1].get<double>(), value[2].get<double>(),
                                   value[3].get<double>()));
}

/// The board event's `shapes` list: any number of rectangles and circles of
/// any size and place, each with its own id (a name; the shape events name
/// them, events.shape_id numbers them). Entries that cannot be used go to
/// events.problems and are left out.
inline std::optional<BoardPattern<double>> board_pattern_from_json(const nlohmann::json& shapes,
                                                                   SessionEvents& events) {
  auto& problems = events.problems;
  BoardPattern<double> pattern;
  std::size_t points = 0;
  for (const auto& entry : shapes) {
    // A field of the wrong type makes the entry unusable (reported below), never an exception.
    const auto field = [&](const char* key) {
      return entry.is_object() && entry.contains(key) ? entry[key] : nlohmann::json();
    };
    const std::string id_text = field("id").is_string() ? field("id").get<std::string>() : "";
    const std::string kind = field("kind").is_string() ? field("kind").get<std::string>() : "";
    const nlohmann::json size = field("size_m");
    const nlohmann::json centre = field("board_centre");
    const bool centre_ok = centre.is_array() && centre.size() == 2 && centre[0].is_number() &&
                           centre[1].is_number() && std::isfinite(centre[0].get<double>()) &&
                           std::isfinite(centre[1].get<double>());
    const bool size_ok = size.is_number() && std::isfinite(size.get<double>()) && size.get<double>() > 0 &&
                         size.get<double>() <= 100;
    if (id_text.empty() || (kind != "rectangle" && kind != "circle") || !size_ok || !centre_ok) {
      problems.push_back("board: shape '" + io::printable_excerpt(id_text) +
                         "' left out: needs an id (a non-empty string), kind rectangle or circle, size_m in "
                         "(0, 100] and board_centre [x, y]");
      continue;
    }
    const auto id = events.shape_id(id_text);
    if (!id || pattern.shapes.size() >= SessionEvents::max_board_shapes) {
      problems.push_back("board: shape '" + io::printable_excerpt(id_text) + "' left out: more than " +
                         std::to_string(SessionEvents::max_board_shapes) + " shapes");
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
    points += shape.board_points.size();
    if (points > SessionEvents::max_board_points) {
      problems.push_back("board: shape '" + io::printable_excerpt(id_text) +
                         "' left out: the outlines pass " + std::to_string(SessionEvents::max_board_points) +
                         " points in all");
      points -= shape.board_points.size();
      continue;
    }
    for (auto& point : shape.board_points) point += shape.board_centre;
    pattern.shapes.push_back(std::move(shape));
  }
  if (pattern.shapes.empty()) return std::nullopt;
  return pattern;
}

/// Checked access to one event's JSON fields: a field of the wrong type or
/// out of range throws InputError naming the event (its index in the
/// session, from 1, and time) and the field, never nlohmann's own exception.
class EventFields {
 public:
  EventFields(const nlohmann::json& json, const io::SessionEvent& event, const std::string& source,
              std::size_t index)
      : json_(json), event_(event), source_(source), index_(index) {}

  [[noreturn]] void fail(const std::string& field, const std::string& problem) const {
    char time[40];
    std::snprintf(time, sizeof time, "%.9g", static_cast<double>(event_.time.count()) * 1e-9);
    throw InputError({source_, std::nullopt, std::nullopt, std::nullopt},
                     "event " + std::to_string(index_) + " (at " + time + " s)" +
                         (field.empty() ? std::string() : ", field '" + field + "'") + ": " + problem);
  }
  InputPosition position(const std::string& field) const {
    return {source_ + ": event " + std::to_string(index_) + ", field '" + field + "'", std::nullopt,
            std::nullopt, std::nullopt};
  }
  bool has(const std::string& key) const { return json_.contains(key); }
  const nlohmann::json& at(const std::string& key) const { return json_.find(key).value(); }

  std::string string(const std::string& key, const std::string& fallback) const {
    const auto it = json_.find(key);
    if (it == json_.end()) return fallback;
    if (!it->is_string()) fail(key, "not a string");
    return it->get<std::string>();
  }
  std::optional<double> number(const std::string& key) const {
    const auto it = json_.find(key);
    if (it == json_.end()) return std::nullopt;
    if (!it->is_number() || !std::isfinite(it->get<double>())) fail(key, "not a finite number");
    return it->get<double>();
  }
  double required_number(const std::string& key, const std::string& kind) const {
    const auto value = number(key);
    if (!value) fail(key, "'" + kind + "' needs it (a number)");
    return *value;
  }
  Quaterniond quaternion(const std::string& key) const {
    const auto it = json_.find(key);
    if (it == json_.end() || !it->is_array() || it->size() != 4 ||
        !std::all_of(it->begin(), it->end(), [](const nlohmann::json& c) { return c.is_number(); }))
      fail(key, "not an array of 4 numbers (w, x, y, z)");
    const auto& v = *it;
    const double w = v[0].get<double>(), x = v[1].get<double>(), y = v[2].get<double>(),
                 z = v[3].get<double>();
    io::check_quaternion(w, x, y, z, position(key), "quaternion", false);
    return *safe_normalized(from_wxyz(w, x, y, z));
  }
  Eigen::Vector3d position_m(const std::string& key) const {
    const auto it = json_.find(key);
    if (it == json_.end() || !it->is_array() || it->size() != 3 ||
        !std::all_of(it->begin(), it->end(), [](const nlohmann::json& c) { return c.is_number(); }))
      fail(key, "not an array of 3 numbers (metres)");
    Eigen::Vector3d p;
    for (Eigen::Index c = 0; c < 3; ++c)
      p(c) =
          io::check_position_m((*it)[static_cast<std::size_t>(c)].get<double>(), position(key), "coordinate");
    return p;
  }
  Nanoseconds time_s(const std::string& key, const std::string& kind) const {
    return io::check_time_s(required_number(key, kind), position(key), "time");
  }

 private:
  const nlohmann::json& json_;
  const io::SessionEvent& event_;
  const std::string& source_;
  std::size_t index_;
};

/// Interprets one event; unknown events are counted and kept out of the way.
/// Every field is type- and range-checked (EventFields).
inline void read_event(SessionEvents& events, const io::SessionEvent& event, const std::string& source) {
  ++events.count;
  const nlohmann::json json = nlohmann::json::parse(event.json, nullptr, false);
  const EventFields fields(json, event, source, events.count);
  if (json.is_discarded() || !json.is_object()) fields.fail("", "not a JSON object");
  const std::string kind = fields.string("event", "");
  const auto window = [&]() -> Window {
    const Window w{fields.time_s("begin_s", kind), fields.time_s("end_s", kind)};
    if (w.end < w.begin) fields.fail("end_s", "'" + kind + "' ends before it begins");
    return w;
  };
  if (kind == "session") {
    if (const auto frame_ms = fields.number("frame_ms")) {
      io::check_frame_ms(*frame_ms, fields.position("frame_ms"), "frame_ms");
      events.frame_ms = *frame_ms;
    }
  } else if (kind == "board") {
    BoardPlacement<double> placement;
    placement.world_q_board = fields.quaternion("world_q_board_wxyz");
    placement.world_p_board = fields.position_m("world_p_board");
    events.board = placement;
    events.pattern.reset();
    const std::string pattern = fields.string("pattern", "");  // type-checked even where shapes decide
    if (fields.has("shapes") && fields.at("shapes").is_array() && !fields.at("shapes").empty())
      events.pattern = board_pattern_from_json(fields.at("shapes"), events);
    else if (pattern == "paper")
      events.pattern = paper_board_pattern<double>(0.001);
    else
      events.problems.push_back("board: no 'shapes' list and no \"pattern\": \"paper\": no Table I");
  } else if (kind == "bone_assignment") {
    const std::string dominant = fields.string("dominant", "right");
    if (dominant != "left" && dominant != "right") fields.fail("dominant", "not \"left\" or \"right\"");
    events.dominant = dominant == "left" ? kinect_v2::Side::left : kinect_v2::Side::right;
    if (fields.has("assignments")) {
      const auto& assignments = fields.at("assignments");
      if (!assignments.is_array()) fields.fail("assignments", "not an array");
      for (const auto& entry : assignments) {
        if (!entry.is_object()) fields.fail("assignments", "an entry is not an object");
        const EventFields item(entry, event, source, events.count);
        const std::string role = item.string("role", "");
        const std::string sensor = item.string("sensor", "");
        if (role == "wrist_watch") events.roles[sensor] = OrientationSource::wrist_watch;
        if (role == "arm_watch") events.roles[sensor] = OrientationSource::arm_watch;
      }
    }
  } else if (kind == "alignment_pose") {
    events.alignment = window();
    if (fields.has("world_q_sensor_aligned_wxyz"))
      events.world_q_sensor_aligned = fields.quaternion("world_q_sensor_aligned_wxyz");
  } else if (kind == "default_pose") {
    events.default_pose = window();
    if (fields.has("world_q_rest_pose_wxyz")) {
      events.world_q_rest_pose = fields.quaternion("world_q_rest_pose_wxyz");
      events.has_world_q_rest_pose = true;
    }
  } else if (kind == "shape") {
    const std::string name = fields.string("id", "");
    if (name.empty()) fields.fail("id", "'shape' needs it (a non-empty string)");
    const Window w = window();
    if (const auto id = events.shape_id(name))
      events.shape_windows.push_back({*id, w.begin, w.end});
    else
      events.problems.push_back("shape: '" + io::printable_excerpt(name) + "' left out: more than " +
                                std::to_string(SessionEvents::max_shape_names) +
                                " shape names in the session");
  } else if (kind == "simulation_truth") {
    events.simulation_truth = json;
  }
}

}  // namespace detail

}  // namespace presentpostures::pipeline
