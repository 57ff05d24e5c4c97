// BVH reader (io/bvh.hpp): round trip with BvhWriter, an independent
// matrix-chain oracle for channel orders, the real CMU recording, and
// malformed input (every truncation, wrong counts, bad numbers, braces).

#include <catch2/catch.hpp>
#include <cmath>
#include <fstream>
#include <presentpostures/io/bvh.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

using namespace presentpostures;

namespace {

const std::string cmu_path = std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/cmu_79_32_chalkboard_writing.bvh";

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

Quaterniond random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  return Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
}

/// A small file exercising every construct: two children, End Sites,
/// position channels in a scrambled order and rotations in X Y Z order.
const std::string small_file =
    "HIERARCHY\n"
    "ROOT Hips\n"
    "{\n"
    "  OFFSET 0 0 0\n"
    "  CHANNELS 6 Zposition Xposition Yposition Xrotation Zrotation Yrotation\n"
    "  JOINT Chest\n"
    "  {\n"
    "    OFFSET 0 1.5 0.25\n"
    "    CHANNELS 3 Xrotation Yrotation Zrotation\n"
    "    End Site\n"
    "    {\n"
    "      OFFSET 0 0.75 0\n"
    "    }\n"
    "  }\n"
    "  JOINT Leg\n"
    "  {\n"
    "    OFFSET 0.5 -0.25 0\n"
    "    CHANNELS 3 Yrotation Xrotation Zrotation\n"
    "    End Site\n"
    "    {\n"
    "      OFFSET 0 -2 0.5\n"
    "    }\n"
    "  }\n"
    "}\n"
    "MOTION\n"
    "Frames: 2\n"
    "Frame Time: 0.04\n"
    "1 2 3 10 20 30 -40 50 60 70 -80 90\n"
    "-1.5 +0.5 4 -170 95 -5 0 0 0 12.5 1e1 -33\n";

/// 4x4 rigid transform of rotation `angle_deg` about axis i.
Eigen::Matrix4d rotation(int axis, double angle_deg) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(angle_deg * M_PI / 180, Eigen::Vector3d::Unit(axis)).toRotationMatrix();
  return m;
}
Eigen::Matrix4d translation(const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topRightCorner<3, 1>() = t;
  return m;
}

}  // namespace

TEST_CASE("bvh reader: the small file parses into the hierarchy and values as written") {
  const auto motion = io::parse_bvh<double>(small_file, "small");
  REQUIRE(motion.joints.size() == 3);
  CHECK(motion.joints[0].name == "Hips");
  CHECK(motion.joints[1].parent == 0);
  CHECK(motion.joints[2].parent == 0);
  CHECK(motion.joints[0].parent == no_parent);
  CHECK(motion.channel_count == 12);
  CHECK(motion.frame_count == 2);
  CHECK(motion.frame_time_s == 0.04);
  CHECK(motion.frame_time() == Nanoseconds(40'000'000));
  CHECK(motion.joints[2].first_column == 9);
  CHECK(motion.joints[2].channels[0] == io::BvhChannel::y_rotation);
  CHECK(motion.joints[1].end_site->isApprox(Eigen::Vector3d(0, 0.75, 0)));
  CHECK(!motion.joints[0].end_site);
  CHECK(motion.value(1, 1) == 0.5);
  CHECK(motion.value(1, 10) == 10.0);
}

TEST_CASE("bvh reader: forward kinematics equals an explicit matrix chain for any channel order") {
  const auto motion = io::parse_bvh<double>(small_file, "small");
  for (std::size_t f = 0; f < motion.frame_count; ++f) {
    const auto v = [&](std::size_t c) { return motion.value(f, c); };
    // Root: position channels are Z X Y, rotations X Z Y (in that order).
    const Eigen::Matrix4d root =
        translation({v(1), v(2), v(0)}) * rotation(0, v(3)) * rotation(2, v(4)) * rotation(1, v(5));
    const Eigen::Matrix4d chest =
        root * translation({0, 1.5, 0.25}) * rotation(0, v(6)) * rotation(1, v(7)) * rotation(2, v(8));
    const Eigen::Matrix4d leg =
        root * translation({0.5, -0.25, 0}) * rotation(1, v(9)) * rotation(0, v(10)) * rotation(2, v(11));
    const auto pose = motion.pose(f);
    CHECK((pose.position[0] - root.topRightCorner<3, 1>()).norm() < 1e-12);
    CHECK((pose.position[1] - chest.topRightCorner<3, 1>()).norm() < 1e-12);
    CHECK((pose.position[2] - leg.topRightCorner<3, 1>()).norm() < 1e-12);
    const Eigen::Vector3d chest_end = (chest * Eigen::Vector4d(0, 0.75, 0, 1)).head<3>();
    const Eigen::Vector3d leg_end = (leg * Eigen::Vector4d(0, -2, 0.5, 1)).head<3>();
    CHECK((*pose.end_site[1] - chest_end).norm() < 1e-12);
    CHECK((*pose.end_site[2] - leg_end).norm() < 1e-12);
    CHECK((pose.world_q_joint[2].toRotationMatrix() - leg.topLeftCorner<3, 3>()).norm() < 1e-12);
  }
}

TEST_CASE("bvh reader: round trip with BvhWriter gives back every joint position to 1e-6 m") {
  std::mt19937_64 rng(20261214);
  std::uniform_real_distribution<double> length(0.02, 0.5), position(-3, 3);
  auto skeleton = kinect_v2::skeleton<double>();
  for (std::size_t b = 1; b < skeleton.size(); ++b) skeleton.set_length(b, length(rng));
  std::vector<io::BvhPose<double>> poses;
  for (int f = 0; f < 40; ++f) {
    io::BvhPose<double> pose;
    pose.root_position = Eigen::Vector3d(position(rng), position(rng), position(rng));
    for (std::size_t b = 0; b < skeleton.size(); ++b) pose.world_q_bone.push_back(random_unit(rng));
    poses.push_back(pose);
  }
  std::ostringstream out;
  io::write_bvh(out, skeleton, poses, Nanoseconds(33'333'333));
  const auto motion = io::parse_bvh<double>(out.str(), "round trip");
  REQUIRE(motion.joints.size() == skeleton.size());
  REQUIRE(motion.frame_count == poses.size());
  CHECK(std::abs(motion.frame_time_s - 0.033333333) < 1e-12);
  double worst = 0;
  for (std::size_t f = 0; f < poses.size(); ++f) {
    const auto expected = skeleton.joint_positions(poses[f].root_position, poses[f].world_q_bone);
    const auto pose = motion.pose(f);
    for (std::size_t b = 0; b < skeleton.size(); ++b) {
      // A bone's tip is its first child's BVH origin, or its End Site.
      const auto j = motion.find(skeleton.bone(b).name);
      REQUIRE(j);
      const auto children = skeleton.children(b);
      Eigen::Vector3d tip;
      if (children.empty()) {
        REQUIRE(motion.joints[*j].end_site);
        tip = *pose.end_site[*j];
      } else {
        tip = pose.position[*motion.find(skeleton.bone(children.front()).name)];
      }
      worst = std::max(worst, (tip - expected[b]).norm());
    }
  }
  CHECK(worst < 1e-6);
}

TEST_CASE("bvh reader: the CMU chalkboard recording") {
  const auto motion = io::read_bvh_file<double>(cmu_path);
  CHECK(motion.frame_count == 965);
  CHECK(motion.frame_time_s == 0.0083333);
  CHECK(motion.joints.size() == 31);
  CHECK(motion.channel_count == 6 + 30 * 3);
  CHECK(motion.joints[0].name == "Hips");
  CHECK(motion.joints[0].channels.size() == 6);
  // The first row's root position (line 186 of the file).
  CHECK(motion.value(0, 0) == -0.5593);
  // Frame 0 is a T-pose: both arms point sideways (the subject's left is
  // +x here), within 15 degrees of horizontal, the arm span about the height.
  const auto pose = motion.pose(0);
  const auto arm = [&](const char* shoulder, const char* hand) {
    return Eigen::Vector3d(pose.position[*motion.find(hand)] - pose.position[*motion.find(shoulder)]);
  };
  const Eigen::Vector3d left = arm("LeftArm", "LeftHand"), right = arm("RightArm", "RightHand");
  CHECK(std::asin(std::abs(left.normalized().y())) * 180 / M_PI < 15);
  CHECK(std::asin(std::abs(right.normalized().y())) * 180 / M_PI < 15);
  CHECK(left.normalized().x() > 0.95);
  CHECK(right.normalized().x() < -0.95);
  const double height =
      pose.end_site[*motion.find("Head")]->y() - pose.position[*motion.find("RightToeBase")].y();
  const double span =
      (pose.position[*motion.find("LeftHand")] - pose.position[*motion.find("RightHand")]).norm();
  CHECK(span > 0.7 * height);
  CHECK(span < 1.1 * height);
  // Later the right hand is raised in front (writing): above the shoulder.
  const auto writing = motion.pose(200);
  CHECK(writing.position[*motion.find("RightHand")].y() > writing.position[*motion.find("RightArm")].y());
}

namespace {

/// The InputError line for `text`, or 0 if it parsed.
std::uint64_t error_line(const std::string& text, std::string* message = nullptr) {
  try {
    io::parse_bvh<double>(text, "bad.bvh");
  } catch (const InputError& e) {
    if (message) *message = e.what();
    REQUIRE(e.position().source == "bad.bvh");
    REQUIRE(e.position().line);
    REQUIRE(e.position().column);
    return *e.position().line;
  }
  return 0;
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  REQUIRE(at != std::string::npos);
  return text.replace(at, from.size(), to);
}

}  // namespace

TEST_CASE("bvh reader: every truncation before the last row is an InputError, never a crash") {
  const std::size_t last_row = small_file.rfind("-1.5");
  for (std::size_t cut = 0; cut < last_row; ++cut) {
    INFO("cut at byte " << cut);
    // A cut inside the first row's last number, just before its newline, leaves a valid number.
    CHECK(error_line(small_file.substr(0, cut)) > 0);
  }
  // The real file cut at spread-out points (inside the hierarchy and the motion).
  const std::string cmu = read_text(cmu_path);
  const std::size_t cmu_last_row = cmu.rfind('\n', cmu.size() - 2);
  for (std::size_t cut = 1; cut < cmu_last_row; cut += cmu_last_row / 23) {
    INFO("CMU cut at byte " << cut);
    CHECK(error_line(cmu.substr(0, cut)) > 0);
  }
}

TEST_CASE("bvh reader: malformed inputs name the line of the problem") {
  struct Case {
    const char* what;
    std::string text;
    std::uint64_t line;
    const char* message;
  };
  const std::vector<Case> cases = {
      {"empty", "", 1, "expected 'HIERARCHY'"},
      {"fewer rows than Frames", replaced(small_file, "Frames: 2", "Frames: 3"), 30, "file ends in frame 3"},
      {"more rows than Frames", replaced(small_file, "Frames: 2", "Frames: 1"), 29,
       "more motion data than Frames: 1"},
      {"short row", replaced(small_file, "70 -80 90\n", "70 -80\n"), 29, "frame 1 of 2 has 11 values"},
      {"long row", replaced(small_file, "70 -80 90\n", "70 -80 90 100\n"), 28, "more values on a line"},
      {"bad number", replaced(small_file, "12.5", "12.5x"), 29, "expected a finite number in frame 2"},
      {"nan", replaced(small_file, "12.5", "nan"), 29, "expected a finite number"},
      {"overflow", replaced(small_file, "12.5", "1e999"), 29, "expected a finite number"},
      {"bad offset", replaced(small_file, "OFFSET 0 1.5 0.25", "OFFSET 0 1..5 0.25"), 8, "OFFSET y"},
      {"missing open brace", replaced(small_file, "JOINT Chest\n  {", "JOINT Chest\n"), 8, "expected '{'"},
      {"missing close brace", replaced(small_file, "    }\n  }\n  JOINT Leg", "    }\n  JOINT Leg"), 24,
       "expected OFFSET, CHANNELS, JOINT, End Site or '}'"},
      {"extra close brace", replaced(small_file, "}\nMOTION", "}\n}\nMOTION"), 25, "expected 'MOTION'"},
      {"too many channels", replaced(small_file, "CHANNELS 3 Xrotation", "CHANNELS 7 Xrotation"), 9,
       "count from 0 to 6"},
      {"unknown channel",
       replaced(small_file, "Yrotation Xrotation Zrotation", "Yrotation Wrotation Zrotation"), 18,
       "expected a channel name"},
      {"channel twice",
       replaced(small_file, "Yrotation Xrotation Zrotation", "Yrotation Yrotation Zrotation"), 18,
       "listed twice"},
      {"missing OFFSET", replaced(small_file, "    OFFSET 0.5 -0.25 0\n", ""), 22, "closed without OFFSET"},
      {"zero frame time", replaced(small_file, "Frame Time: 0.04", "Frame Time: 0"), 27,
       "positive frame time"},
      {"absurd frame count", replaced(small_file, "Frames: 2", "Frames: 99999999999999"), 26, "cannot fit"},
      {"frame count overflow", replaced(small_file, "Frames: 2", "Frames: 999999999999999999999999"), 26,
       "expected a frame count"},
      {"duplicate name", replaced(small_file, "JOINT Leg", "JOINT Chest"), 15, "duplicate joint name"},
      {"JOINT after the root closed", replaced(small_file, "}\nMOTION", "}\nJOINT x\n{\nMOTION"), 25,
       "expected 'MOTION'"},
  };
  for (const auto& c : cases) {
    INFO(c.what);
    std::string message;
    CHECK(error_line(c.text, &message) == c.line);
    CHECK_THAT(message, Catch::Contains(c.message));
  }
}

TEST_CASE("bvh reader: byte soup and deep nesting fail cleanly") {
  std::mt19937_64 rng(7);
  const std::string alphabet = "{} \n\t0123456789.-+eJOINTROOTOFFSETCHANNELS XrotationMOTIONFrames:Time";
  for (int k = 0; k < 300; ++k) {
    std::string text = small_file;
    std::uniform_int_distribution<std::size_t> at(0, text.size() - 1), pick(0, alphabet.size() - 1);
    for (int m = 0; m < 3; ++m) text[at(rng)] = alphabet[pick(rng)];
    try {
      const auto motion = io::parse_bvh<double>(text, "soup");
      CHECK(motion.values.size() == motion.frame_count * motion.channel_count);
      for (std::size_t f = 0; f < motion.frame_count; ++f)
        CHECK(motion.pose(f).position.size() == motion.joints.size());
    } catch (const InputError&) {
    }
  }
  std::string deep = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\n";
  for (int k = 0; k < 20000; ++k) deep += "JOINT j" + std::to_string(k) + " { OFFSET 0 0 0 CHANNELS 0\n";
  CHECK(error_line(deep) > 0);
}

TEMPLATE_TEST_CASE("bvh writer: shortest round-trip numbers, root positions read back bit for bit", "",
                   double, float) {
  using Vector3 = Eigen::Matrix<TestType, 3, 1>;
  std::mt19937_64 rng(20261221);
  // Magnitudes from 1e-30 to 1e5: the reader refuses values beyond +-1e6 (hostile input).
  std::uniform_real_distribution<double> position(-5, 5), exponent(-30, 5);
  const auto skeleton = kinect_v2::skeleton<TestType>();
  std::vector<io::BvhPose<TestType>> poses;
  // Enough frames for several of the writer's 1 MiB chunks.
  for (int f = 0; f < 4000; ++f) {
    io::BvhPose<TestType> pose;
    pose.root_position =
        Vector3(static_cast<TestType>(position(rng)), static_cast<TestType>(std::pow(10.0, exponent(rng))),
                TestType(f % 7 - 3) / 10);
    for (std::size_t b = 0; b < skeleton.size(); ++b)
      pose.world_q_bone.push_back(random_unit(rng).cast<TestType>());
    poses.push_back(pose);
  }
  std::ostringstream out;
  io::write_bvh(out, skeleton, poses, Nanoseconds(10'000'000));
  REQUIRE(out.str().size() > 2 * io::ChunkedWriter::default_chunk_bytes);
  CHECK(out.str().find("Frame Time: 0.01\n") != std::string::npos);
  const auto motion = io::parse_bvh<TestType>(out.str(), "shortest");
  REQUIRE(motion.frame_count == poses.size());
  for (std::size_t f = 0; f < poses.size(); ++f)
    for (std::size_t i = 0; i < 3; ++i)
      REQUIRE(motion.value(f, i) == poses[f].root_position(static_cast<Eigen::Index>(i)));
  // Shortest form: 0.1 is written as "0.1", never "0.100000001" (float) or "0.10000000000000001" (double).
  CHECK(out.str().find(" 0.1 ") != std::string::npos);
  CHECK(out.str().find("0.1000000") == std::string::npos);
}
