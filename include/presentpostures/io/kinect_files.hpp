#pragma once

/// Readers for recorded Kinect v2 bodies:
/// - KERAAL (`*_kinect_*.txt`): one frame per line, whitespace separated,
///   25 joints in JointType order, each `x y z` (metres, camera space) then
///   the orientation **scalar first, `qw qx qy qz`** (the dataset's note says
///   x y z w; the numbers are w x y z: only then does each non-leaf bone's
///   +y axis point from the parent joint to the joint). No timestamps: frame
///   k is at k / rate_hz, rounded to the nearest 100 ns tick. No tracking
///   states: every joint is marked Tracked. One body, tracking id 1.
/// - Labanotation CSV (Microsoft Labanotation Suite): no header, one frame
///   per line, `timestamp` (RelativeTime, 100 ns ticks) then 25 joints x
///   (`x`, `y`, `z` metres, `trackingState` 0/1/2), usually a trailing comma.
///   No orientations. One body, tracking id 1.
///
/// Every problem throws InputError naming source, line and column; the
/// column is the 1-based field number on the line.

#include <cmath>
#include <cstdint>
#include <fstream>
#include <istream>
#include <limits>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/io/validate.hpp>
#include <string>
#include <string_view>
#include <vector>

namespace presentpostures::io {

/// What a reader produced, and what the file did not carry.
struct KinectRecording {
  std::vector<kinect_v2::BodyFrame> frames;
  bool has_orientations = false;
  bool has_tracking_states = false;
  bool has_timestamps = false;
};

/// The tracking id the single-body file formats get.
inline constexpr std::uint64_t file_body_tracking_id = 1;

namespace detail {
inline std::string joint_component(std::size_t joint, const char* component) {
  return std::string(kinect_v2::joint_names[joint]) + "." + component;
}

/// Frame k's time at `rate_hz` in 100 ns ticks, rounded to the nearest tick.
inline std::int64_t ticks_at_rate(std::size_t k, double rate_hz) {
  return static_cast<std::int64_t>(std::llround(static_cast<double>(k) * 1e7 / rate_hz));
}
}  // namespace detail

/// Reads a KERAAL Kinect file. Precondition: 0.01 <= rate_hz <= 1e9 (so
/// frame times of up to 1e9 frames fit the 64-bit tick count).
inline KinectRecording read_keraal(std::istream& stream, const std::string& source, double rate_hz) {
  PRESENTPOSTURES_ASSERT(rate_hz >= 0.01 && rate_hz <= 1e9, "read_keraal: rate_hz must lie in [0.01, 1e9]");
  constexpr std::size_t per_joint = 7;
  constexpr std::size_t expected = kinect_v2::joint_count * per_joint;
  static const char* const components[per_joint] = {"x", "y", "z", "qw", "qx", "qy", "qz"};
  KinectRecording recording;
  recording.has_orientations = true;
  std::string line;
  std::uint64_t line_number = 0;
  std::vector<std::string_view> fields;
  while (std::getline(stream, line)) {
    ++line_number;
    fields.clear();
    std::string_view rest(line);
    while (true) {
      const auto begin = rest.find_first_not_of(" \t\r");
      if (begin == std::string_view::npos) break;
      rest.remove_prefix(begin);
      const auto end = rest.find_first_of(" \t\r");
      fields.push_back(rest.substr(0, end));
      if (end == std::string_view::npos) break;
      rest.remove_prefix(end);
    }
    if (fields.empty()) continue;
    if (recording.frames.size() >= 1000000000)
      throw InputError({source, line_number, std::nullopt, std::nullopt}, "more than 1e9 frames");
    if (fields.size() != expected)
      throw InputError({source, line_number, std::nullopt, std::nullopt},
                       "expected " + std::to_string(expected) + " numbers (25 joints x 7), got " +
                           std::to_string(fields.size()));
    kinect_v2::Body body;
    body.tracking_id = file_body_tracking_id;
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      double v[per_joint];
      for (std::size_t c = 0; c < per_joint; ++c) {
        const std::size_t field = j * per_joint + c;
        if (!parse_double(fields[field], v[c]) || !std::isfinite(v[c]))
          throw InputError({source, line_number, field + 1, std::nullopt},
                           "not a finite number for " + detail::joint_component(j, components[c]) + ": '" +
                               printable_excerpt(fields[field]) + "'");
      }
      for (std::size_t c = 0; c < 3; ++c)
        check_position_m(v[c], {source, line_number, j * per_joint + c + 1, std::nullopt},
                         detail::joint_component(j, components[c]));
      check_quaternion(v[3], v[4], v[5], v[6], {source, line_number, j * per_joint + 4, std::nullopt},
                       detail::joint_component(j, "orientation"), true);
      auto& joint = body.joints[j];
      joint.camera_position_m = {v[0], v[1], v[2]};
      joint.orientation_xyzw = std::array<double, 4>{v[4], v[5], v[6], v[3]};  // file is w x y z
      joint.tracking_state = kinect_v2::TrackingState::Tracked;
    }
    kinect_v2::BodyFrame frame;
    frame.relative_time_ticks = detail::ticks_at_rate(recording.frames.size(), rate_hz);
    frame.bodies.push_back(body);
    recording.frames.push_back(std::move(frame));
  }
  if (recording.frames.empty())
    throw InputError({source, line_number == 0 ? 1 : line_number, std::nullopt, std::nullopt}, "no frames");
  return recording;
}

/// Reads a Labanotation Kinect CSV. Timestamps must strictly increase.
inline KinectRecording read_laban_csv(std::istream& stream, const std::string& source) {
  constexpr std::size_t per_joint = 4;
  constexpr std::size_t expected = 1 + kinect_v2::joint_count * per_joint;
  static const char* const components[per_joint] = {"x", "y", "z", "trackingState"};
  KinectRecording recording;
  recording.has_tracking_states = true;
  recording.has_timestamps = true;
  CsvReader csv(stream, source);
  while (csv.next_row()) {
    std::size_t count = csv.field_count();
    if (count == expected + 1 && csv.field(expected).empty()) count = expected;  // trailing comma
    if (count != expected)
      csv.fail_row("expected " + std::to_string(expected) +
                   " fields (timestamp, 25 joints x 4) and an optional trailing comma, got " +
                   std::to_string(csv.field_count()));
    kinect_v2::BodyFrame frame;
    frame.relative_time_ticks = csv.integer(0, 0, std::numeric_limits<std::int64_t>::max() / 100);
    if (!recording.frames.empty() && frame.relative_time_ticks <= recording.frames.back().relative_time_ticks)
      csv.fail(0, "timestamp " + std::to_string(frame.relative_time_ticks) + " does not increase (previous " +
                      std::to_string(recording.frames.back().relative_time_ticks) + ")");
    kinect_v2::Body body;
    body.tracking_id = file_body_tracking_id;
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      const std::size_t first = 1 + j * per_joint;
      auto& joint = body.joints[j];
      for (std::size_t c = 0; c < 3; ++c) {
        double value = 0;
        if (!parse_double(csv.field(first + c), value) || !std::isfinite(value))
          csv.fail(first + c, "not a finite number for " + detail::joint_component(j, components[c]) + ": '" +
                                  printable_excerpt(csv.field(first + c)) + "'");
        joint.camera_position_m[c] =
            check_position_m(value, {source, csv.line(), first + c + 1, std::nullopt},
                             detail::joint_component(j, components[c]));
      }
      joint.tracking_state = static_cast<kinect_v2::TrackingState>(csv.integer(first + 3, 0, 2));
    }
    frame.bodies.push_back(body);
    recording.frames.push_back(std::move(frame));
  }
  if (recording.frames.empty())
    throw InputError({source, csv.line() == 0 ? 1 : csv.line(), std::nullopt, std::nullopt}, "no frames");
  return recording;
}

/// Opens `path` and reads it with read_keraal; throws InputError when it cannot be opened.
inline KinectRecording read_keraal_file(const std::string& path, double rate_hz) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  return read_keraal(file, path, rate_hz);
}

/// Opens `path` and reads it with read_laban_csv; throws InputError when it cannot be opened.
inline KinectRecording read_laban_csv_file(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  return read_laban_csv(file, path);
}

}  // namespace presentpostures::io
