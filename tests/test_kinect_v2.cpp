#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <fstream>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <sstream>
#include <string>
#include <vector>

using namespace presentpostures;
namespace k2 = presentpostures::kinect_v2;

namespace {

const char* const laban_path = PRESENTPOSTURES_TEST_DATA_DIR "/laban_kinect_drawlines.csv";
const char* const keraal_path = PRESENTPOSTURES_TEST_DATA_DIR "/keraal_G3_kinect_ELK_P1T1.txt";

std::vector<std::string> lines_of(const char* path) {
  std::ifstream file(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(file, line);) lines.push_back(line);
  return lines;
}

std::string joined(const std::vector<std::string>& lines) {
  std::string text;
  for (const auto& line : lines) text += line + "\n";
  return text;
}

/// The InputError message a reader throws on `text`, or "" when it throws none.
template <class Read>
std::string error_of(const std::string& text, Read read) {
  std::istringstream stream(text);
  try {
    read(stream);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

std::string laban_error(const std::string& text) {
  return error_of(text, [](std::istream& s) { io::read_laban_csv(s, "bad.csv"); });
}
std::string keraal_error(const std::string& text) {
  return error_of(text, [](std::istream& s) { io::read_keraal(s, "bad.txt", 30.0); });
}

/// Replaces field `index` (0-based) of a comma- or space-separated line.
std::string with_field(const std::string& line, std::size_t index, const std::string& value, char separator) {
  std::vector<std::string> fields;
  std::string field;
  std::istringstream stream(line);
  while (std::getline(stream, field, separator)) fields.push_back(field);
  fields.at(index) = value;
  std::string out;
  for (std::size_t i = 0; i < fields.size(); ++i) out += (i ? std::string(1, separator) : "") + fields[i];
  return out;
}

k2::Body body_at(std::uint64_t id, double z) {
  k2::Body body;
  body.tracking_id = id;
  for (auto& joint : body.joints) {
    joint.camera_position_m = {0.0, 0.0, z};
    joint.tracking_state = k2::TrackingState::Tracked;
  }
  return body;
}

}  // namespace

TEST_CASE("Labanotation CSV: frames, ticks, tracking states, the inferred wrist frame") {
  const auto recording = io::read_laban_csv_file(laban_path);
  REQUIRE(recording.frames.size() == 213);
  CHECK(recording.has_timestamps);
  CHECK(recording.has_tracking_states);
  CHECK(!recording.has_orientations);
  CHECK(recording.frames.front().relative_time_ticks == 93798244098);
  CHECK(recording.frames.back().relative_time_ticks == 93870583943);
  // Frame times come from the ticks exactly: 100 ns each.
  CHECK(k2::frame_time(recording.frames.back()).count() - k2::frame_time(recording.frames.front()).count() ==
        (93870583943 - 93798244098) * 100);

  std::size_t tracked = 0, inferred = 0, not_tracked = 0, long_gaps = 0;
  std::vector<std::size_t> wrist_inferred;
  for (std::size_t k = 0; k < recording.frames.size(); ++k) {
    const k2::Body& body = recording.frames[k].bodies.at(0);
    CHECK(body.tracking_id == io::file_body_tracking_id);
    for (const auto& joint : body.joints) {
      CHECK(!joint.orientation_xyzw);
      tracked += joint.tracking_state == k2::TrackingState::Tracked;
      inferred += joint.tracking_state == k2::TrackingState::Inferred;
      not_tracked += joint.tracking_state == k2::TrackingState::NotTracked;
    }
    if (body.joints[k2::index(k2::JointType::WristRight)].tracking_state == k2::TrackingState::Inferred)
      wrist_inferred.push_back(k);
    if (k > 0 &&
        k2::frame_time(recording.frames[k]) - k2::frame_time(recording.frames[k - 1]) > from_milliseconds(50))
      ++long_gaps;
  }
  CHECK(tracked == 5308);
  CHECK(inferred == 17);
  CHECK(not_tracked == 0);
  // The one frame in which the drawing (right) wrist is only inferred: line 118.
  CHECK(wrist_inferred == std::vector<std::size_t>{117});
  CHECK(long_gaps == 5);  // ~67 ms steps where the sensor dropped a frame

  // Leaf and non-leaf alike carry no orientation: the adapter says why.
  const auto samples =
      k2::to_virtual_imu<double>(recording.frames[117].bodies[0], k2::frame_time(recording.frames[117]));
  const auto& wrist = samples[k2::index(k2::JointType::WristRight)];
  CHECK(wrist.tracking_state == k2::TrackingState::Inferred);
  CHECK(!wrist.world_q_bone);
  CHECK(wrist.orientation_status == k2::OrientationStatus::not_in_source);
  CHECK(wrist.time == k2::frame_time(recording.frames[117]));
  CHECK(wrist.world_position.x() == recording.frames[117].bodies[0].joints[10].camera_position_m[0]);
}

TEST_CASE("KERAAL: times from the rate, leaf zero quaternions never passed on") {
  const auto recording = io::read_keraal_file(keraal_path, 30.0);
  REQUIRE(recording.frames.size() == 193);
  CHECK(!recording.has_timestamps);
  CHECK(recording.frames[1].relative_time_ticks == 333333);
  CHECK(recording.frames[3].relative_time_ticks == 1000000);
  CHECK(recording.frames[192].relative_time_ticks == 64000000);
  const auto at_25 = io::read_keraal_file(keraal_path, 25.0);
  CHECK(at_25.frames[192].relative_time_ticks == 76800000);

  std::size_t leaves = 0, valid = 0;
  for (const auto& frame : recording.frames) {
    const auto samples = k2::to_virtual_imu<double>(frame.bodies.at(0), k2::frame_time(frame));
    for (const auto& sample : samples) {
      CHECK(sample.tracking_state == k2::TrackingState::Tracked);
      if (sample.world_q_bone) {
        CHECK(std::abs(sample.world_q_bone->norm() - 1.0) < 1e-12);
        CHECK(sample.orientation_status == k2::OrientationStatus::valid);
        ++valid;
      } else {
        CHECK(sample.orientation_status == k2::OrientationStatus::leaf);
        CHECK(k2::is_leaf(sample.joint));
        ++leaves;
      }
    }
  }
  CHECK(leaves == 193 * 7);
  CHECK(valid == 193 * 18);

  // A zero quaternion at a non-leaf joint is dropped as invalid, NaN too.
  k2::Body body = recording.frames[0].bodies[0];
  body.joints[k2::index(k2::JointType::ElbowLeft)].orientation_xyzw = std::array<double, 4>{0, 0, 0, 0};
  body.joints[k2::index(k2::JointType::KneeLeft)].orientation_xyzw =
      std::array<double, 4>{std::nan(""), 0, 0, 1};
  const auto samples = k2::to_virtual_imu<double>(body, Nanoseconds(0));
  CHECK(samples[k2::index(k2::JointType::ElbowLeft)].orientation_status == k2::OrientationStatus::invalid);
  CHECK(!samples[k2::index(k2::JointType::ElbowLeft)].world_q_bone);
  CHECK(samples[k2::index(k2::JointType::KneeLeft)].orientation_status == k2::OrientationStatus::invalid);
}

TEST_CASE("body_pose derives missing orientations from positions; FK gives the joints back") {
  const auto check = [](const k2::Body& body, double tolerance) {
    // Lengths of this very frame, so only the directions are under test.
    Skeletond skeleton = k2::skeleton<double>();
    for (std::size_t j = 1; j < k2::joint_count; ++j) {
      const auto& a = body.joints[j].camera_position_m;
      const auto& b = body.joints[k2::parents[j]].camera_position_m;
      skeleton.set_length(j, std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]));
    }
    const auto pose = k2::body_pose(skeleton, body);
    const auto fk = skeleton.joint_positions(pose.root_position, pose.world_q_bone);
    double worst = 0;
    for (std::size_t j = 0; j < k2::joint_count; ++j) {
      const auto& p = body.joints[j].camera_position_m;
      worst = std::max(worst, (fk[j] - Eigen::Vector3d(p[0], p[1], p[2])).norm());
    }
    CHECK(worst < tolerance);
    return pose;
  };
  // KERAAL: measured orientations (0.002 deg at most off the bone) plus derived leaves.
  const auto keraal = io::read_keraal_file(keraal_path, 30.0);
  const auto pose = check(keraal.frames[50].bodies[0], 1e-4);
  CHECK(pose.derived[k2::index(k2::JointType::HandTipLeft)]);
  CHECK(!pose.derived[k2::index(k2::JointType::HandLeft)]);
  // The hand tip keeps the hand's twist as far as a swing allows: its bone
  // frame differs from the hand's by the angle between the two bone axes only.
  const std::size_t hand = k2::index(k2::JointType::HandLeft), tip = k2::index(k2::JointType::HandTipLeft);
  const double swing = std::acos(std::clamp((pose.world_q_bone[hand] * Eigen::Vector3d::UnitY())
                                                .dot(pose.world_q_bone[tip] * Eigen::Vector3d::UnitY()),
                                            -1.0, 1.0));
  CHECK(angular_distance(pose.world_q_bone[hand], pose.world_q_bone[tip]) == Approx(swing).margin(1e-9));
  // Labanotation: no orientations at all, every bone derived; exact.
  const auto laban = io::read_laban_csv_file(laban_path);
  const auto laban_pose = check(laban.frames[117].bodies[0], 1e-9);
  CHECK(std::all_of(laban_pose.derived.begin(), laban_pose.derived.end(), [](bool d) { return d; }));
}

TEST_CASE("several bodies: one stream per tracking id, presenter selection") {
  k2::BodyStreams streams;
  CHECK(!streams.presenter());
  for (int k = 0; k < 10; ++k) {
    k2::BodyFrame frame;
    frame.relative_time_ticks = 333333 * k;
    frame.bodies.push_back(body_at(72057594037928001ull, 3.0));  // far, in every frame
    if (k >= 4) frame.bodies.push_back(body_at(5, 1.5));         // near, later
    streams.push(frame);
  }
  CHECK(streams.tracking_ids() == std::vector<std::uint64_t>{5, 72057594037928001ull});
  CHECK(streams.stream(5).bodies.size() == 6);
  CHECK(streams.stream(5).times.front() == from_kinect_ticks(333333 * 4));
  CHECK(streams.stream(72057594037928001ull).bodies.size() == 10);
  CHECK(streams.presenter() == 72057594037928001ull);
  CHECK(streams.presenter(k2::PresenterPolicy::nearest) == 5u);
  // Equal frame counts: the nearer body wins.
  k2::BodyStreams tie;
  k2::BodyFrame frame;
  frame.bodies = {body_at(1, 2.5), body_at(2, 2.0)};
  tie.push(frame);
  CHECK(tie.presenter() == 2u);
  // The streams never mix: body 5's joints are its own.
  const auto imu = k2::virtual_imu_streams<double>(streams.stream(5));
  CHECK(imu[0].size() == 6);
  CHECK(imu[3].front().world_position.z() == 1.5);
  CHECK(imu[3].front().tracking_id == 5);
}

TEST_CASE("malformed Labanotation files name the line and column") {
  const auto lines = lines_of(laban_path);
  REQUIRE(lines.size() == 213);
  const std::vector<std::string> head(lines.begin(), lines.begin() + 3);
  auto changed = head;

  changed[1] = with_field(head[1], 8, "3", ',');  // joint 1's tracking state
  CHECK_THAT(laban_error(joined(changed)), Catch::Contains("bad.csv:2:9: integer out of range [0, 2]: 3"));
  changed = head;
  changed[2] = with_field(head[2], 5, "abc", ',');  // joint 1's x
  CHECK_THAT(laban_error(joined(changed)),
             Catch::Contains("bad.csv:3:6: not a finite number for SpineMid.x: 'abc'"));
  changed = head;
  changed[0] = with_field(head[0], 2, "nan", ',');
  CHECK_THAT(laban_error(joined(changed)),
             Catch::Contains("bad.csv:1:3: not a finite number for SpineBase.y"));
  changed = head;
  changed[2] = with_field(head[2], 0, "93798244098", ',');  // back to the first frame's tick
  CHECK_THAT(laban_error(joined(changed)),
             Catch::Contains("bad.csv:3:1: timestamp 93798244098 does not increase"));
  changed = head;
  changed[1] = with_field(head[1], 0, "12x", ',');
  CHECK_THAT(laban_error(joined(changed)), Catch::Contains("bad.csv:2:1: not an integer: '12x'"));
  changed = head;
  changed[1] = head[1].substr(0, head[1].rfind(',', head[1].size() - 2));  // drop the last field
  CHECK_THAT(laban_error(joined(changed)), Catch::Contains("bad.csv:2: expected 101 fields"));
  CHECK_THAT(laban_error(""), Catch::Contains("bad.csv:1: no frames"));
  // Without the trailing comma the line is fine, and CRLF line ends too.
  changed = head;
  changed[0].pop_back();
  changed[1] += "\r";
  CHECK(laban_error(joined(changed)).empty());
}

TEST_CASE("malformed KERAAL files name the line and column") {
  const auto lines = lines_of(keraal_path);
  REQUIRE(lines.size() == 193);
  const std::vector<std::string> head(lines.begin(), lines.begin() + 3);
  CHECK(keraal_error(joined(head)).empty());
  auto changed = head;
  changed[1] = with_field(head[1], 10, "x1", ' ');  // joint 1 (SpineMid), qw
  CHECK_THAT(keraal_error(joined(changed)),
             Catch::Contains("bad.txt:2:11: not a finite number for SpineMid.qw: 'x1'"));
  changed = head;
  changed[2] = with_field(head[2], 0, "inf", ' ');
  CHECK_THAT(keraal_error(joined(changed)),
             Catch::Contains("bad.txt:3:1: not a finite number for SpineBase.x"));
  changed = head;
  changed[1] += " 1.0";
  CHECK_THAT(keraal_error(joined(changed)),
             Catch::Contains("bad.txt:2: expected 175 numbers (25 joints x 7), got 176"));
  changed = head;
  changed[0] = changed[0].substr(0, 100);
  CHECK_THAT(keraal_error(joined(changed)), Catch::Contains("bad.txt:1: expected 175 numbers"));
  CHECK_THAT(keraal_error("\n\n"), Catch::Contains("bad.txt:2: no frames"));
  CHECK_THROWS_AS(io::read_keraal_file("/nonexistent/file.txt", 30.0), InputError);
}
