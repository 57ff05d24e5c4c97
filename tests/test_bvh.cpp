#include <catch2/catch.hpp>
#include <cmath>
#include <map>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/io/bvh.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

using namespace presentpostures;
namespace k2 = presentpostures::kinect_v2;

namespace {

Quaterniond random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  return Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
}

/// A deliberately small, independent BVH reader for the test: the
/// hierarchy as written by any BVH tool (ROOT/JOINT/End Site, OFFSET,
/// CHANNELS in any order) and the motion lines.
struct ParsedBvh {
  struct Joint {
    std::string name;
    int parent = -1;
    Eigen::Vector3d offset = Eigen::Vector3d::Zero();
    std::vector<std::string> channels;
    bool end_site = false;
  };
  std::vector<Joint> joints;
  std::size_t frames = 0;
  double frame_time = 0;
  std::vector<std::vector<double>> motion;
};

ParsedBvh parse(const std::string& text) {
  std::istringstream in(text);
  ParsedBvh bvh;
  std::vector<int> stack;
  std::string token;
  in >> token;
  REQUIRE(token == "HIERARCHY");
  while (in >> token) {
    if (token == "ROOT" || token == "JOINT" || token == "End") {
      ParsedBvh::Joint joint;
      in >> joint.name;  // "Site" for End Site
      joint.end_site = token == "End";
      joint.parent = stack.empty() ? -1 : stack.back();
      bvh.joints.push_back(joint);
      in >> token;
      REQUIRE(token == "{");
      stack.push_back(static_cast<int>(bvh.joints.size()) - 1);
    } else if (token == "OFFSET") {
      auto& offset = bvh.joints.at(static_cast<std::size_t>(stack.back())).offset;
      in >> offset.x() >> offset.y() >> offset.z();
    } else if (token == "CHANNELS") {
      std::size_t count = 0;
      in >> count;
      auto& channels = bvh.joints.at(static_cast<std::size_t>(stack.back())).channels;
      channels.resize(count);
      for (auto& channel : channels) in >> channel;
    } else if (token == "}") {
      stack.pop_back();
    } else if (token == "MOTION") {
      break;
    } else {
      FAIL("unexpected token " << token);
    }
  }
  REQUIRE(stack.empty());
  in >> token;
  REQUIRE(token == "Frames:");
  in >> bvh.frames >> token;
  REQUIRE(token == "Frame");
  in >> token >> bvh.frame_time;
  REQUIRE(token == "Time:");
  std::size_t channel_count = 0;
  for (const auto& joint : bvh.joints) channel_count += joint.channels.size();
  for (std::size_t f = 0; f < bvh.frames; ++f) {
    std::vector<double> values(channel_count);
    for (auto& value : values) REQUIRE(in >> value);
    bvh.motion.push_back(values);
  }
  REQUIRE(!(in >> token));
  return bvh;
}

/// World position of every parsed joint (and End Site) in frame f, by a
/// chain of 4x4 matrices: M = M_parent * T(offset) * T(position channels) * R(channels in order).
std::vector<Eigen::Vector3d> parsed_positions(const ParsedBvh& bvh, std::size_t f) {
  std::vector<Eigen::Matrix4d> global(bvh.joints.size());
  std::vector<Eigen::Vector3d> out(bvh.joints.size());
  std::size_t cursor = 0;
  for (std::size_t i = 0; i < bvh.joints.size(); ++i) {
    const auto& joint = bvh.joints[i];
    Eigen::Matrix4d local = Eigen::Matrix4d::Identity();
    local.topRightCorner<3, 1>() = joint.offset;
    for (const auto& channel : joint.channels) {
      const double value = bvh.motion[f][cursor++];
      Eigen::Matrix4d step = Eigen::Matrix4d::Identity();
      const int axis = channel[0] - 'X';
      if (channel.find("position") != std::string::npos) {
        step(axis, 3) = value;
      } else {
        step.topLeftCorner<3, 3>() =
            Eigen::AngleAxisd(value * M_PI / 180.0, Eigen::Vector3d::Unit(axis)).toRotationMatrix();
      }
      local = local * step;
    }
    global[i] =
        joint.parent < 0 ? local : Eigen::Matrix4d(global[static_cast<std::size_t>(joint.parent)] * local);
    out[i] = global[i].topRightCorner<3, 1>();
  }
  return out;
}

/// Checks the written BVH against the skeleton: names, structure, and
/// that the channels reproduce every bone's base and tip.
void check_round_trip(const Skeletond& skeleton, const std::vector<io::BvhPose<double>>& poses,
                      double tolerance) {
  std::ostringstream out;
  io::write_bvh(out, skeleton, poses, Nanoseconds(33333333));
  const ParsedBvh bvh = parse(out.str());
  CHECK(bvh.frames == poses.size());
  CHECK(bvh.frame_time == Approx(0.033333333).margin(1e-12));
  std::map<std::string, std::size_t> by_name;
  std::size_t end_sites = 0;
  for (std::size_t i = 0; i < bvh.joints.size(); ++i) {
    if (bvh.joints[i].end_site) {
      ++end_sites;
      continue;
    }
    by_name[bvh.joints[i].name] = i;
    CHECK(bvh.joints[i].channels.size() == (bvh.joints[i].parent < 0 ? 6u : 3u));
  }
  REQUIRE(by_name.size() == skeleton.size());
  std::size_t leaves = 0;
  for (std::size_t b = 0; b < skeleton.size(); ++b) leaves += skeleton.is_leaf(b);
  CHECK(end_sites == leaves);
  double worst = 0;
  for (std::size_t f = 0; f < poses.size(); ++f) {
    const auto expected = skeleton.joint_positions(poses[f].root_position, poses[f].world_q_bone);
    const auto got = parsed_positions(bvh, f);
    for (std::size_t b = 0; b < skeleton.size(); ++b) {
      const std::size_t i = by_name.at(skeleton.bone(b).name);
      const std::size_t parent = skeleton.bone(b).parent;
      // A BVH joint sits at its bone's base.
      const Eigen::Vector3d base = parent == no_parent ? poses[f].root_position : expected[parent];
      worst = std::max(worst, (got[i] - base).norm());
      if (skeleton.is_leaf(b)) {
        REQUIRE(bvh.joints.at(i + 1).end_site);
        worst = std::max(worst, (got[i + 1] - expected[b]).norm());
      }
    }
  }
  INFO("largest BVH round-trip error " << worst << " m");
  CHECK(worst < tolerance);
}

}  // namespace

TEST_CASE("zyx angles round-trip, including gimbal lock") {
  std::mt19937_64 rng(5);
  std::vector<Quaterniond> cases;
  for (int i = 0; i < 2000; ++i) cases.push_back(random_unit(rng));
  for (const double y : {M_PI / 2, -M_PI / 2})
    for (const double z : {0.3, -2.0}) cases.push_back(io::from_zyx_angles(Eigen::Vector3d(z, y, 1.1)));
  cases.push_back(Quaterniond::Identity());
  cases.push_back(Quaterniond(0, 1, 0, 0));
  for (const auto& q : cases) {
    const Eigen::Vector3d zyx = io::zyx_angles(q);
    CHECK(std::abs(zyx(1)) <= M_PI / 2 + 1e-15);
    CHECK(angular_distance(io::from_zyx_angles(zyx), q) < 1e-7);
  }
}

TEST_CASE("BVH writer: random skeletons and poses come back through an independent parser") {
  std::mt19937_64 rng(99);
  for (int trial = 0; trial < 20; ++trial) {
    Skeletond skeleton;
    std::uniform_real_distribution<double> length(0.0, 0.4);
    skeleton.add_bone("root", no_parent, length(rng), random_unit(rng));
    const std::size_t n = 2 + static_cast<std::size_t>(trial);
    for (std::size_t b = 1; b < n; ++b)
      skeleton.add_bone("b" + std::to_string(b), std::uniform_int_distribution<std::size_t>(0, b - 1)(rng),
                        length(rng), random_unit(rng));
    std::vector<io::BvhPose<double>> poses(5);
    for (auto& pose : poses) {
      pose.root_position = Eigen::Vector3d(0.5, 1.0, -2.0) + 0.1 * Eigen::Vector3d::Random();
      for (std::size_t b = 0; b < n; ++b) pose.world_q_bone.push_back(random_unit(rng));
    }
    check_round_trip(skeleton, poses, 1e-6);
  }
}

TEST_CASE("BVH writer: the KERAAL body, and channels never jump by 360") {
  const auto recording =
      io::read_keraal_file(PRESENTPOSTURES_TEST_DATA_DIR "/keraal_G3_kinect_ELK_P1T1.txt", 30.0);
  Skeletond skeleton = k2::skeleton<double>();
  k2::BodyStreams streams;
  for (const auto& frame : recording.frames) streams.push(frame);
  apply_bone_lengths(skeleton, k2::estimate_bone_lengths(skeleton, streams.stream(*streams.presenter())));
  std::vector<io::BvhPose<double>> poses;
  for (const auto& frame : recording.frames) {
    const auto pose = k2::body_pose(skeleton, frame.bodies[0]);
    poses.push_back({pose.root_position, pose.world_q_bone});
  }
  check_round_trip(skeleton, poses, 1e-6);

  // The rest pose writes zero rotations: every joint frame is world-aligned at rest.
  std::ostringstream rest;
  io::write_bvh(rest, skeleton,
                std::vector<io::BvhPose<double>>{{Eigen::Vector3d::Zero(), skeleton.rest_pose()}},
                Nanoseconds(33333333));
  const auto parsed = parse(rest.str());
  for (const double value : parsed.motion[0]) CHECK(std::abs(value) < 1e-9);

  // A bone spinning steadily: consecutive frames stay within 180 degrees per channel.
  Skeletond spinner;
  spinner.add_bone("root", no_parent, 0.5, Quaterniond::Identity());
  std::vector<io::BvhPose<double>> spin;
  for (int f = 0; f < 50; ++f)
    spin.push_back({Eigen::Vector3d::Zero(),
                    {Quaterniond(Eigen::AngleAxisd(0.4 * f, Eigen::Vector3d(0.2, 0.1, 1).normalized()))}});
  std::ostringstream out;
  io::write_bvh(out, spinner, spin, Nanoseconds(10000000));
  const auto bvh = parse(out.str());
  for (std::size_t f = 1; f < bvh.motion.size(); ++f)
    for (std::size_t c = 3; c < 6; ++c) CHECK(std::abs(bvh.motion[f][c] - bvh.motion[f - 1][c]) < 180.0);
  CHECK(std::abs(bvh.motion.back()[3]) > 360.0);  // unwrapped past a full turn
  check_round_trip(spinner, spin, 1e-6);
}
