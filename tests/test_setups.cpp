#include <catch2/catch.hpp>
#include <cmath>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <presentpostures/setups.hpp>
#include <random>

using namespace presentpostures;
namespace k2 = presentpostures::kinect_v2;
using k2::JointType;

namespace {

Quaterniond random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  return Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
}

/// A frame with Kinect orientations and positions for every bone (from FK
/// of random orientations) and independent watch orientations on both arms.
struct Scene {
  Skeletond skeleton = k2::skeleton<double>();
  SetupFrame<double> frame;
  std::vector<Quaterniond> kinect;
  std::vector<Eigen::Vector3d> positions;
  Quaterniond wrist_watch[2], arm_watch[2];

  explicit Scene(std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    kinect.resize(skeleton.size());
    for (auto& q : kinect) q = random_unit(rng);
    positions = skeleton.joint_positions(Eigen::Vector3d(0.2, -0.3, 2.5), kinect);
    for (std::size_t b = 0; b < skeleton.size(); ++b) {
      frame.orientation(OrientationSource::kinect, b) = kinect[b];
      frame.kinect_position[b] = positions[b];
    }
    for (const auto side : {k2::Side::left, k2::Side::right}) {
      const auto s = static_cast<std::size_t>(side);
      wrist_watch[s] = random_unit(rng);
      arm_watch[s] = random_unit(rng);
      frame.orientation(OrientationSource::wrist_watch, k2::index(k2::wrist(side))) = wrist_watch[s];
      frame.orientation(OrientationSource::arm_watch, k2::index(k2::elbow(side))) = arm_watch[s];
    }
  }
  Eigen::Vector3d bone(JointType joint, const Quaterniond& q) const {
    return skeleton.bone_vector(k2::index(joint), q);
  }
};

}  // namespace

TEST_CASE("setups: per-bone sources for left- and right-handed presenters") {
  const auto k = bone_sources(Setup::K, k2::Side::right);
  CHECK(std::all_of(k.begin(), k.end(), [](OrientationSource s) { return s == OrientationSource::kinect; }));
  const auto kw = bone_sources(Setup::KW, k2::Side::left);
  CHECK(kw[k2::index(JointType::WristLeft)] == OrientationSource::wrist_watch);
  CHECK(kw[k2::index(JointType::WristRight)] == OrientationSource::kinect);
  CHECK(kw[k2::index(JointType::ElbowLeft)] == OrientationSource::kinect);
  CHECK(std::count(kw.begin(), kw.end(), OrientationSource::kinect) == 24);
  const auto kwa = bone_sources(Setup::KWA, k2::Side::right);
  CHECK(kwa[k2::index(JointType::WristRight)] == OrientationSource::wrist_watch);
  CHECK(kwa[k2::index(JointType::ElbowRight)] == OrientationSource::arm_watch);
  CHECK(std::count(kwa.begin(), kwa.end(), OrientationSource::kinect) == 23);
  CHECK(setup_from_string("KWA") == Setup::KWA);
  CHECK(!setup_from_string("kw"));
  CHECK(std::string(to_string(Setup::KW)) == "KW");
}

TEST_CASE("setups: the wrist trace is anchored at the top of the first watch-driven bone") {
  const Scene scene(42);
  for (const auto side : {k2::Side::left, k2::Side::right}) {
    const auto s = static_cast<std::size_t>(side);
    const std::size_t shoulder = k2::index(k2::shoulder(side)), elbow = k2::index(k2::elbow(side)),
                      wrist = k2::index(k2::wrist(side));

    const SetupModeld k(scene.skeleton, Setup::K, side);
    CHECK(k.anchor_joint() == shoulder);
    const auto k_point = k.trace(scene.frame);
    REQUIRE(k_point.position);
    CHECK((*k_point.position - scene.positions[wrist]).norm() < 1e-14);

    const SetupModeld k_reported(scene.skeleton, Setup::K, side, KinectTraceMode::reported);
    CHECK(k_reported.anchor_joint() == wrist);
    CHECK(*k_reported.trace(scene.frame).position == scene.positions[wrist]);

    const SetupModeld kw(scene.skeleton, Setup::KW, side);
    CHECK(kw.anchor_joint() == elbow);
    const auto kw_point = kw.trace(scene.frame);
    REQUIRE(kw_point.position);
    CHECK(kw_point.anchor == elbow);
    const Eigen::Vector3d kw_expected =
        scene.positions[elbow] + scene.bone(k2::wrist(side), scene.wrist_watch[s]);
    CHECK((*kw_point.position - kw_expected).norm() < 1e-14);

    const SetupModeld kwa(scene.skeleton, Setup::KWA, side);
    CHECK(kwa.anchor_joint() == shoulder);
    const auto kwa_point = kwa.trace(scene.frame);
    REQUIRE(kwa_point.position);
    const Eigen::Vector3d kwa_expected = scene.positions[shoulder] +
                                         scene.bone(k2::elbow(side), scene.arm_watch[s]) +
                                         scene.bone(k2::wrist(side), scene.wrist_watch[s]);
    CHECK((*kwa_point.position - kwa_expected).norm() < 1e-14);
    // The watch really replaced the Kinect's bone.
    CHECK((*kw_point.position - scene.positions[wrist]).norm() > 1e-3);

    const auto orientations = kwa.orientations(scene.frame);
    CHECK(orientations[elbow]->isApprox(scene.arm_watch[s]));
    CHECK(orientations[shoulder]->isApprox(scene.kinect[shoulder]));
  }
}

TEST_CASE("setups: a missing orientation or anchor position is reported, not guessed") {
  Scene scene(3);
  const SetupModeld kw(scene.skeleton, Setup::KW, k2::Side::right);
  auto frame = scene.frame;
  frame.orientation(OrientationSource::wrist_watch, k2::index(JointType::WristRight)).reset();
  auto point = kw.trace(frame);
  CHECK(!point.position);
  CHECK(point.problem == TraceProblem::orientation_missing);
  CHECK(point.bone == k2::index(JointType::WristRight));

  frame = scene.frame;
  frame.kinect_position[k2::index(JointType::ElbowRight)].reset();
  point = kw.trace(frame);
  CHECK(!point.position);
  CHECK(point.problem == TraceProblem::anchor_position_missing);
  // K W A does not need the elbow's position.
  CHECK(SetupModeld(scene.skeleton, Setup::KWA, k2::Side::right).trace(frame).position);

  // A per-frame source table (as a fused setup would pick) moves the anchor.
  auto sources = bone_sources(Setup::K, k2::Side::right);
  sources[k2::index(JointType::HandRight)] = OrientationSource::wrist_watch;
  frame = scene.frame;
  frame.orientation(OrientationSource::wrist_watch, k2::index(JointType::HandRight)) =
      Quaterniond::Identity();
  point = trace_joint(scene.skeleton, sources, frame, k2::index(JointType::HandTipRight));
  REQUIRE(point.position);
  CHECK(point.anchor == k2::index(JointType::WristRight));
}

TEST_CASE("setups on KERAAL: K W with the Kinect's own forearm as the watch equals K anchored at the elbow") {
  const auto recording =
      io::read_keraal_file(PRESENTPOSTURES_TEST_DATA_DIR "/keraal_G3_kinect_ELK_P1T1.txt", 30.0);
  k2::BodyStreams streams;
  for (const auto& frame : recording.frames) streams.push(frame);
  const auto& stream = streams.stream(*streams.presenter());
  Skeletond skeleton = k2::skeleton<double>();
  apply_bone_lengths(skeleton, k2::estimate_bone_lengths(skeleton, stream));
  const SetupModeld kw(skeleton, Setup::KW, k2::Side::left);
  TraceOptions elbow_anchor;
  elbow_anchor.kinect_fk_anchor = k2::index(JointType::ElbowLeft);
  const auto k_sources = bone_sources(Setup::K, k2::Side::left);
  for (std::size_t i = 0; i < stream.bodies.size(); ++i) {
    const auto samples = k2::to_virtual_imu<double>(stream.bodies[i], stream.times[i]);
    SetupFrame<double> frame;
    for (std::size_t j = 0; j < k2::joint_count; ++j) {
      frame.orientation(OrientationSource::kinect, j) = samples[j].world_q_bone;
      frame.kinect_position[j] = samples[j].world_position;
    }
    frame.orientation(OrientationSource::wrist_watch, k2::index(JointType::WristLeft)) =
        samples[k2::index(JointType::WristLeft)].world_q_bone;
    const auto a = kw.trace(frame);
    const auto b = trace_joint(skeleton, k_sources, frame, k2::index(JointType::WristLeft), elbow_anchor);
    REQUIRE(a.position);
    REQUIRE(b.position);
    CHECK((*a.position - *b.position).norm() < 1e-15);
  }
}
