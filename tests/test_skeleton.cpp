#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <numeric>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <presentpostures/skeleton.hpp>
#include <random>
#include <vector>

using namespace presentpostures;
namespace k2 = presentpostures::kinect_v2;

namespace {

using Matrix4L = Eigen::Matrix<long double, 4, 4>;

Quaterniond random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  Quaterniond q(normal(rng), normal(rng), normal(rng), normal(rng));
  return q.normalized();
}

/// A random tree whose bone indices are NOT parents-first (index 0 may be a
/// child of the last bone), with lengths in [0, 0.5] m and random rests.
Skeletond random_skeleton(std::mt19937_64& rng, std::size_t n) {
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t(0));
  std::shuffle(order.begin(), order.end(),
               rng);  // order[i] is the index of the i-th bone of a parents-first build
  std::uniform_real_distribution<double> length(0.0, 0.5);
  std::vector<Bone<double>> bones(n);
  for (std::size_t i = 0; i < n; ++i) {
    Bone<double>& b = bones[order[i]];
    b.name = "bone" + std::to_string(order[i]);
    b.length = length(rng);
    b.parent = i == 0 ? no_parent : order[std::uniform_int_distribution<std::size_t>(0, i - 1)(rng)];
    b.world_q_bone_rest = random_unit(rng);
  }
  return Skeletond(bones);
}

Matrix4L rotation(const Quaterniond& q) {
  Matrix4L m = Matrix4L::Identity();
  m.topLeftCorner<3, 3>() = q.toRotationMatrix().cast<long double>();
  return m;
}
Matrix4L translation(const Eigen::Vector3d& t) {
  Matrix4L m = Matrix4L::Identity();
  m.topRightCorner<3, 1>() = t.cast<long double>();
  return m;
}

/// The oracle: tip frame M_b = M_parent * Rot(parent_q_b) * Trans(0, L_b, 0),
/// root M = Trans(root) * Rot(q_root) * Trans(0, L_root, 0), in long double.
std::vector<Matrix4L> matrix_chain(const Skeletond& skeleton, const Eigen::Vector3d& root,
                                   const std::vector<Quaterniond>& parent_q_bone) {
  const std::size_t n = skeleton.size();
  std::vector<Matrix4L> tip(n);
  std::vector<bool> done(n, false);
  for (std::size_t pass = 0; pass < n; ++pass)
    for (std::size_t b = 0; b < n; ++b) {
      const std::size_t p = skeleton.bone(b).parent;
      if (done[b] || (p != no_parent && !done[p])) continue;
      const Matrix4L base = p == no_parent ? translation(root) : tip[p];
      tip[b] =
          base * rotation(parent_q_bone[b]) * translation(Eigen::Vector3d(0, skeleton.bone(b).length, 0));
      done[b] = true;
    }
  return tip;
}

double median(std::vector<double> v) {
  REQUIRE(!v.empty());
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

Eigen::Vector3d position(const k2::JointData& joint) {
  return {joint.camera_position_m[0], joint.camera_position_m[1], joint.camera_position_m[2]};
}

const io::KinectRecording& keraal() {
  static const io::KinectRecording recording =
      io::read_keraal_file(PRESENTPOSTURES_TEST_DATA_DIR "/keraal_G3_kinect_ELK_P1T1.txt", 30.0);
  return recording;
}

double angle_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / M_PI;
}

}  // namespace

TEST_CASE("forward kinematics matches a 4x4 homogeneous matrix chain on random skeletons") {
  std::mt19937_64 rng(20240601);
  double worst = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const std::size_t n = 1 + static_cast<std::size_t>(trial % 40);
    const Skeletond skeleton = random_skeleton(rng, n);
    std::vector<Quaterniond> parent_q_bone(n);
    for (auto& q : parent_q_bone) q = random_unit(rng);
    std::uniform_real_distribution<double> coordinate(-3.0, 3.0);
    const Eigen::Vector3d root(coordinate(rng), coordinate(rng), coordinate(rng));

    const auto oracle = matrix_chain(skeleton, root, parent_q_bone);
    const auto from_relative = skeleton.joint_positions_from_relative(root, parent_q_bone);
    // World orientations taken from the oracle's matrices drive the absolute path.
    std::vector<Quaterniond> world_q_bone(n);
    for (std::size_t b = 0; b < n; ++b)
      world_q_bone[b] =
          Quaterniond(Eigen::Matrix3d(oracle[b].topLeftCorner<3, 3>().cast<double>())).normalized();
    const auto from_world = skeleton.joint_positions(root, world_q_bone);
    for (std::size_t b = 0; b < n; ++b) {
      const Eigen::Vector3d expected = oracle[b].topRightCorner<3, 1>().cast<double>();
      worst = std::max({worst, (from_relative[b] - expected).norm(), (from_world[b] - expected).norm()});
    }
    // The two representations convert into each other.
    const auto back = skeleton.world_from_relative(skeleton.relative_from_world(world_q_bone));
    for (std::size_t b = 0; b < n; ++b) REQUIRE(angular_distance(back[b], world_q_bone[b]) < 1e-12);
  }
  INFO("largest FK error " << worst << " m");
  CHECK(worst < 1e-12);
}

TEST_CASE("forward kinematics: q and -q give the same joints; chain_position is the chain's sum") {
  std::mt19937_64 rng(7);
  const Skeletond skeleton = k2::skeleton<double>();
  std::vector<Quaterniond> world_q_bone(skeleton.size());
  for (auto& q : world_q_bone) q = random_unit(rng);
  auto flipped = world_q_bone;
  for (auto& q : flipped) q.coeffs() = -q.coeffs();
  const Eigen::Vector3d root(0.1, -0.2, 2.5);
  const auto a = skeleton.joint_positions(root, world_q_bone);
  const auto b = skeleton.joint_positions(root, flipped);
  for (std::size_t j = 0; j < a.size(); ++j) CHECK((a[j] - b[j]).norm() < 1e-15);
  const std::size_t shoulder = k2::index(k2::JointType::ShoulderRight);
  const std::size_t hand = k2::index(k2::JointType::HandTipRight);
  const Eigen::Vector3d chained = skeleton.chain_position(shoulder, a[shoulder], hand, world_q_bone);
  CHECK((chained - a[hand]).norm() < 1e-14);
  CHECK(skeleton.chain(shoulder, hand).size() == 4);  // Elbow, Wrist, Hand, HandTip
}

TEST_CASE("float skeleton agrees with double") {
  std::mt19937_64 rng(11);
  const Skeletond sd = k2::skeleton<double>();
  const Skeletonf sf = k2::skeleton<float>();
  std::vector<Quaterniond> qd(sd.size());
  std::vector<Quaternionf> qf(sd.size());
  for (std::size_t b = 0; b < qd.size(); ++b) {
    qd[b] = random_unit(rng);
    qf[b] = qd[b].cast<float>().normalized();
  }
  const auto pd = sd.joint_positions(Eigen::Vector3d(0, 0, 2), qd);
  const auto pf = sf.joint_positions(Eigen::Vector3f(0, 0, 2), qf);
  for (std::size_t j = 0; j < pd.size(); ++j) CHECK((pd[j] - pf[j].cast<double>()).norm() < 1e-5);
}

TEST_CASE("Kinect v2 definition: 25 joints in JointType order, leaves, names, T-pose") {
  const Skeletond skeleton = k2::skeleton<double>();
  REQUIRE(skeleton.size() == 25);
  CHECK(k2::index(k2::JointType::SpineBase) == 0);
  CHECK(k2::index(k2::JointType::ThumbRight) == 24);
  for (std::size_t j = 0; j < 25; ++j) {
    const auto joint = static_cast<k2::JointType>(j);
    CHECK(skeleton.bone(j).name == k2::name(joint));
    CHECK(k2::joint_from_name(k2::name(joint)) == joint);
    // The SDK's zero-quaternion joints are exactly the skeleton's leaves.
    CHECK(k2::is_leaf(joint) == skeleton.is_leaf(j));
  }
  CHECK(!k2::joint_from_name("wristright"));
  CHECK(skeleton.bone(0).parent == no_parent);
  CHECK(skeleton.bone(k2::index(k2::JointType::Neck)).parent == k2::index(k2::JointType::SpineShoulder));
  CHECK(skeleton.bone(k2::index(k2::JointType::ThumbLeft)).parent == k2::index(k2::JointType::WristLeft));
  CHECK(skeleton.bone(k2::index(k2::JointType::HandTipRight)).parent == k2::index(k2::JointType::HandRight));

  const auto p = skeleton.joint_positions(Eigen::Vector3d::Zero(), skeleton.rest_pose());
  const auto at = [&](k2::JointType j) { return p[k2::index(j)]; };
  // Presenter faces the sensor (-z); their left is -x.
  CHECK(at(k2::JointType::WristLeft).x() < at(k2::JointType::ElbowLeft).x());
  CHECK(at(k2::JointType::ElbowLeft).x() < at(k2::JointType::ShoulderLeft).x());
  CHECK(at(k2::JointType::ShoulderLeft).x() < at(k2::JointType::SpineShoulder).x());
  CHECK(at(k2::JointType::WristRight).x() > at(k2::JointType::ShoulderRight).x());
  CHECK(std::abs(at(k2::JointType::HandTipRight).y() - at(k2::JointType::ShoulderRight).y()) < 1e-12);
  CHECK(at(k2::JointType::Head).y() > at(k2::JointType::Neck).y());
  CHECK(at(k2::JointType::AnkleLeft).y() < at(k2::JointType::KneeLeft).y());
  CHECK(at(k2::JointType::FootLeft).z() < at(k2::JointType::AnkleLeft).z() - 0.1);
  CHECK(std::abs(at(k2::JointType::FootRight).y() - at(k2::JointType::AnkleRight).y()) < 1e-12);
  CHECK(k2::side_of(k2::JointType::HandTipLeft) == k2::Side::left);
  CHECK(k2::side_of(k2::JointType::ThumbRight) == k2::Side::right);
  CHECK(!k2::side_of(k2::JointType::SpineShoulder));
}

TEST_CASE("bone lengths: median over usable frames, robust to outliers") {
  Skeletond skeleton;
  const std::size_t root = skeleton.add_bone("root", no_parent, 0.0, Quaterniond::Identity());
  const std::size_t arm = skeleton.add_bone("arm", root, 0.1, Quaterniond::Identity());
  const std::size_t hand = skeleton.add_bone("hand", arm, 0.1, Quaterniond::Identity());
  using Frame = std::vector<std::optional<Eigen::Vector3d>>;
  std::vector<Frame> frames;
  const double arm_lengths[] = {0.30, 0.31, 0.29, 5.0, 0.30};  // one wild frame
  for (const double length : arm_lengths)
    frames.push_back({Eigen::Vector3d::Zero(), Eigen::Vector3d(length, 0, 0), std::nullopt});
  frames.push_back({Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0.2, 0), Eigen::Vector3d(0, 0.3, 0)});
  frames.push_back({Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0.2, 0), Eigen::Vector3d(0, 0.5, 0)});
  const auto estimate = estimate_bone_lengths(skeleton, frames);
  CHECK(!estimate.length[root]);
  REQUIRE(estimate.length[arm]);
  CHECK(*estimate.length[arm] ==
        Approx(0.30).margin(1e-12));  // median of 0.2, 0.2, 0.29, 0.30, 0.30, 0.31, 5
  CHECK(estimate.frame_count[arm] == 7);
  REQUIRE(estimate.length[hand]);
  CHECK(*estimate.length[hand] == Approx(0.2).margin(1e-12));  // even count: mean of 0.1 and 0.3
  CHECK(estimate.frame_count[hand] == 2);
  apply_bone_lengths(skeleton, estimate);
  CHECK(skeleton.bone(root).length == 0.0);
  CHECK(skeleton.bone(hand).length == Approx(0.2));
}

TEST_CASE("KERAAL: each non-leaf orientation's +y axis points from the parent joint to the joint") {
  const auto& recording = keraal();
  REQUIRE(recording.frames.size() == 193);
  std::vector<double> angles, misread;
  for (const auto& frame : recording.frames) {
    const k2::Body& body = frame.bodies.at(0);
    for (std::size_t j = 1; j < k2::joint_count; ++j) {
      if (k2::is_leaf(static_cast<k2::JointType>(j))) continue;
      const auto& c = *body.joints[j].orientation_xyzw;
      const Eigen::Vector3d bone = position(body.joints[j]) - position(body.joints[k2::parents[j]]);
      const Quaterniond q = from_xyzw(c[0], c[1], c[2], c[3]).normalized();
      angles.push_back(angle_deg(q * Eigen::Vector3d::UnitY(), bone));
      // The dataset note's order (x y z w) applied to the file's numbers.
      const Quaterniond documented = from_xyzw(c[3], c[0], c[1], c[2]).normalized();
      misread.push_back(angle_deg(documented * Eigen::Vector3d::UnitY(), bone));
    }
  }
  REQUIRE(angles.size() == 193 * 17);
  const double median_deg = median(angles);
  WARN("KERAAL +y axis vs parent->joint: median "
       << median_deg << " deg, max " << *std::max_element(angles.begin(), angles.end()) << " deg");
  CHECK(median_deg < 1.0);
  CHECK(median(misread) > 45.0);
}

TEST_CASE("KERAAL: the Kinect's torso and shoulder frames match the rest pose's frame convention") {
  const Skeletond skeleton = k2::skeleton<double>();
  const auto rest = skeleton.relative_from_world(skeleton.rest_pose());
  for (const auto joint : {k2::JointType::SpineMid, k2::JointType::SpineShoulder, k2::JointType::ShoulderLeft,
                           k2::JointType::ShoulderRight}) {
    const std::size_t j = k2::index(joint);
    std::vector<double> errors;
    for (const auto& frame : keraal().frames) {
      const auto samples = k2::to_virtual_imu<double>(frame.bodies.at(0), k2::frame_time(frame));
      const Quaterniond parent_q_bone =
          samples[k2::parents[j]].world_q_bone->conjugate() * *samples[j].world_q_bone;
      errors.push_back(angular_distance(parent_q_bone, rest[j]) * 180.0 / M_PI);
    }
    INFO(k2::name(joint) << " parent-relative vs rest: median " << median(errors) << " deg");
    // Measured: SpineMid 0.9, SpineShoulder 2.5, ShoulderLeft 10.3,
    // ShoulderRight 7.7 deg (the exercise moves the shoulder girdle). A
    // model with the torso frame not turned about y would be off by ~180.
    CHECK(median(errors) < 15.0);
  }
}

TEST_CASE("KERAAL: forward kinematics from the shoulder reproduces the reported wrist") {
  const auto& recording = keraal();
  k2::BodyStreams streams;
  for (const auto& frame : recording.frames) streams.push(frame);
  const k2::BodyStream& stream = streams.stream(*streams.presenter());
  Skeletond skeleton = k2::skeleton<double>();
  apply_bone_lengths(skeleton, k2::estimate_bone_lengths(skeleton, stream));

  for (const auto side : {k2::Side::left, k2::Side::right}) {
    const std::size_t shoulder = k2::index(k2::shoulder(side)), elbow = k2::index(k2::elbow(side)),
                      wrist = k2::index(k2::wrist(side));
    std::vector<double> errors;
    for (const k2::Body& body : stream.bodies) {
      const auto pose = k2::body_pose(skeleton, body);
      REQUIRE(!pose.derived[elbow]);
      REQUIRE(!pose.derived[wrist]);
      const Eigen::Vector3d fk =
          skeleton.chain_position(shoulder, position(body.joints[shoulder]), wrist, pose.world_q_bone);
      const double error = (fk - position(body.joints[wrist])).norm();
      // The Kinect's bone directions are exact (previous test), so the
      // error is the frame's deviation of the Kinect's own bone lengths from
      // the medians: |e| <= |dL_upper| + |dL_forearm| (triangle inequality).
      const double upper = (position(body.joints[elbow]) - position(body.joints[shoulder])).norm();
      const double fore = (position(body.joints[wrist]) - position(body.joints[elbow])).norm();
      const double bound =
          std::abs(upper - skeleton.bone(elbow).length) + std::abs(fore - skeleton.bone(wrist).length) + 1e-4;
      REQUIRE(error <= bound);
      errors.push_back(error);
    }
    const double median_mm = median(errors) * 1e3;
    WARN("KERAAL FK wrist error (" << (side == k2::Side::left ? "left" : "right") << "): median " << median_mm
                                   << " mm, max " << *std::max_element(errors.begin(), errors.end()) * 1e3
                                   << " mm");
    // Measured 11.8 mm (left, the moving arm) and 16.8 mm (right): the
    // Kinect's per-frame upper-arm plus forearm length varies by about that.
    CHECK(median_mm < (side == k2::Side::left ? 15.0 : 20.0));
  }
}
