// The fused setup's filters (fusion.hpp): what they converge to, what they
// hold, and that a hand-over never jumps.

#include <catch2/catch.hpp>
#include <cmath>
#include <presentpostures/fusion.hpp>
#include <presentpostures/sim/random.hpp>

using namespace presentpostures;

namespace {

Quaterniond about(double angle_rad, const Eigen::Vector3d& axis) {
  return Quaterniond(Eigen::AngleAxisd(angle_rad, axis.normalized()));
}

/// A bone swinging through many directions (for both filters to observe).
Quaterniond moving_bone(double t) {
  return about(0.9 * std::sin(0.7 * t), Eigen::Vector3d::UnitY()) *
         about(1.2 + 0.5 * std::sin(0.31 * t), Eigen::Vector3d::UnitZ()) *
         about(0.4 * std::sin(1.3 * t), Eigen::Vector3d::UnitX());
}

double axis_error_deg(const Quaterniond& a, const Quaterniond& b) {
  const Eigen::Vector3d u = a * Eigen::Vector3d::UnitY(), v = b * Eigen::Vector3d::UnitY();
  return std::atan2(u.cross(v).norm(), u.dot(v)) * 180 / M_PI;
}

}  // namespace

TEST_CASE("heading correction converges to the watch's heading error and holds it", "[fusion]") {
  const double heading_error = 0.2;  // rad, about world +y
  HeadingCorrection correction(10.0);
  const double dt = 0.01;
  for (int k = 0; k < 10000; ++k) {  // 100 s = 10 time constants
    const Quaterniond truth = moving_bone(k * dt);
    correction.update(dt, truth, about(-heading_error, Eigen::Vector3d::UnitY()) * truth);
  }
  CHECK(correction.heading_rad() == Approx(heading_error).margin(1e-3));
  const double held = correction.heading_rad();
  // A vertical bone says nothing of heading: the estimate does not move.
  correction.update(dt, Quaterniond::Identity(), about(0.5, Eigen::Vector3d::UnitY()));
  CHECK(correction.heading_rad() == held);
  const Quaterniond truth = moving_bone(3.0);
  CHECK(axis_error_deg(correction.correct(about(-heading_error, Eigen::Vector3d::UnitY()) * truth), truth) <
        0.1);
}

TEST_CASE("heading correction: first-order step response with the documented time constant", "[fusion]") {
  // A horizontal bone (weight 1): after t = tau the filter has 1 - 1/e of the step.
  const double tau = 4.0, dt = 0.001, step = 0.1;
  HeadingCorrection correction(tau);
  const Quaterniond horizontal = about(M_PI / 2, Eigen::Vector3d::UnitZ());
  for (int k = 0; k < static_cast<int>(tau / dt); ++k)
    correction.update(dt, horizontal, about(-step, Eigen::Vector3d::UnitY()) * horizontal);
  CHECK(correction.heading_rad() == Approx(step * (1 - std::exp(-1.0))).epsilon(1e-3));
}

TEST_CASE("heading correction with a calibration weight: the weighted mean, then the low-pass", "[fusion]") {
  const Quaterniond horizontal = about(M_PI / 2, Eigen::Vector3d::UnitZ());  // weight 1
  const double dt = 0.01;
  const auto feed = [&](HeadingCorrection& correction, double heading, double seconds) {
    for (int k = 0; k < static_cast<int>(std::lround(seconds / dt)); ++k)
      correction.update(dt, horizontal, about(-heading, Eigen::Vector3d::UnitY()) * horizontal);
  };
  SECTION("while the weight seen is far below tau: the calibration (0) counts as w0 seconds") {
    const double w0 = 2.0, step = 0.1;
    HeadingCorrection correction(1000.0, w0);
    feed(correction, step, 3.0);
    CHECK(correction.heading_rad() == Approx(step * 3.0 / (w0 + 3.0)).epsilon(1e-9));
  }
  SECTION("no weight on the calibration: the first tracked frame sets the estimate") {
    HeadingCorrection correction(10.0, 0.0);
    feed(correction, 0.2, dt);
    CHECK(correction.heading_rad() == Approx(0.2).epsilon(1e-12));
  }
  SECTION("once the weight seen passes tau: the first-order step response") {
    const double tau = 1.0;
    HeadingCorrection correction(tau, 0.0);
    feed(correction, 0.1, 10.0);  // W = 10 tau: the mean's gain dt / W is below the low-pass's
    feed(correction, 0.3, tau);
    CHECK(correction.heading_rad() == Approx(0.3 - 0.2 * std::exp(-1.0)).epsilon(1e-9));
  }
}

TEST_CASE("mounting correction with no weight on the calibration takes the first measured axis", "[fusion]") {
  MountingCorrection correction(30.0, 0.0);
  const Eigen::Vector3d axis = Eigen::Vector3d(0.1, 1.0, -0.2).normalized();
  correction.update(0.01, axis, Quaterniond::Identity());
  CHECK((correction.bone_axis() - axis).norm() < 1e-12);
}

TEST_CASE("mounting correction recovers a wrong bone offset from a moving arm", "[fusion]") {
  // The watch's bone frame is off by 8 degrees of swing (an imperfect default pose).
  const Quaterniond bone_q_error = about(8 * M_PI / 180, Eigen::Vector3d(1, 0, 0.4));
  MountingCorrection correction(30.0);
  const double dt = 0.02;
  double before = 0, after = 0;
  for (int k = 0; k < 30000; ++k) {  // 600 s = 20 time constants
    const Quaterniond truth = moving_bone(k * dt);
    const Quaterniond watch = truth * bone_q_error.conjugate();
    if (k == 0) before = axis_error_deg(watch, truth);
    correction.update(dt, truth * Eigen::Vector3d::UnitY(), watch);
    after = axis_error_deg(correction.correct(watch), truth);
  }
  CHECK(before == Approx(8.0).epsilon(1e-9));
  CHECK(after < 0.01);
}

TEST_CASE("fused bone: sources by tracking state, hand-over without a jump", "[fusion]") {
  FusionOptions options;
  options.handover_s = 0.3;
  const double weight = 0.5, dt = 1.0 / 100;
  FusedBone bone(options, weight);
  const Quaterniond kinect = about(0.3, Eigen::Vector3d::UnitX());
  const Quaterniond watch = about(-0.3, Eigen::Vector3d::UnitX());

  SECTION("no watch: the Kinect; no Kinect: the (corrected) watch; neither: nothing") {
    CHECK(bone.update(dt, true, kinect, std::nullopt)->isApprox(kinect));
    FusedBone fresh(options, weight);
    CHECK(fresh.update(dt, false, std::nullopt, watch)->isApprox(watch));
    CHECK_FALSE(fresh.update(dt, false, std::nullopt, std::nullopt).has_value());
  }

  SECTION("tracked, then lost, then tracked: bounded steps, the documented weights") {
    Quaterniond previous = Quaterniond::Identity();
    bool first = true;
    double largest_step = 0;
    const auto run = [&](bool tracked, int frames) {
      for (int k = 0; k < frames; ++k) {
        const auto q = bone.update(dt, tracked, kinect, watch);
        REQUIRE(q);
        if (!first) largest_step = std::max(largest_step, angular_distance(previous, *q));
        previous = *q;
        first = false;
      }
    };
    run(true, 100);
    // Converged corrections pull the watch onto the Kinect; weight 1/2 of the rest.
    CHECK(bone.kinect_weight() == Approx(weight));
    run(false, 100);
    CHECK(bone.kinect_weight() == 0);
    run(true, 100);
    CHECK(bone.kinect_weight() == Approx(weight));
    // The sources are 0.6 rad apart; a cut would step by up to 0.3 rad, the cross-fade by at most
    // 0.6 rad * weight * dt / handover per frame.
    CHECK(largest_step <= 0.6 * weight * dt / options.handover_s + 1e-9);
  }
}

TEST_CASE("fused bone: no learning while the watch is not worn, the hand-over unchanged", "[fusion]") {
  FusionOptions options;
  FusedBone bone(options, 0.5);
  const Quaterniond kinect = about(1.2, Eigen::Vector3d::UnitZ());
  const Quaterniond watch = about(0.4, Eigen::Vector3d::UnitY()) * kinect;  // 0.4 rad of heading off
  for (int k = 0; k < 100; ++k) bone.update(0.01, true, kinect, watch, false);
  CHECK(bone.heading_rad() == 0);
  CHECK(bone.bone_axis() == Eigen::Vector3d::UnitY());
  CHECK(bone.kinect_weight() == Approx(0.5));
  bone.update(0.01, true, kinect, watch, true);
  CHECK(bone.heading_rad() != 0);
}

TEST_CASE("fused arm: the Kinect wrist pulls the chain while tracked, and fades out when lost", "[fusion]") {
  const Skeletond skeleton = kinect_v2::skeleton<double>();
  const auto side = kinect_v2::Side::right;
  const std::size_t shoulder = kinect_v2::index(kinect_v2::shoulder(side));
  const std::size_t elbow = kinect_v2::index(kinect_v2::elbow(side));
  const std::size_t wrist = kinect_v2::index(kinect_v2::wrist(side));
  FusionOptions options;
  FusedArm arm(skeleton, side, options);

  // Watches and Kinect agree on the bones; the Kinect's reported wrist is 4 cm off the chain's end.
  const Quaterniond upper = about(0.4, Eigen::Vector3d::UnitZ()), fore = about(1.1, Eigen::Vector3d::UnitZ());
  SetupFrame<double> frame(skeleton.size());
  frame.kinect_position[shoulder] = Eigen::Vector3d(0.2, 1.4, 2.0);
  const Eigen::Vector3d chain = *frame.kinect_position[shoulder] + skeleton.bone_vector(elbow, upper) +
                                skeleton.bone_vector(wrist, fore);
  const Eigen::Vector3d kinect_offset(0.04, 0, 0);
  frame.kinect_position[wrist] = chain + kinect_offset;
  frame.orientation(OrientationSource::kinect, elbow) = upper;
  frame.orientation(OrientationSource::kinect, wrist) = fore;
  frame.orientation(OrientationSource::arm_watch, elbow) = upper;
  frame.orientation(OrientationSource::wrist_watch, wrist) = fore;
  std::array<kinect_v2::TrackingState, kinect_v2::joint_count> states;
  states.fill(kinect_v2::TrackingState::Tracked);

  const double dt = 0.01;
  Nanoseconds t{0};
  Eigen::Vector3d previous = chain;
  double largest_step = 0;
  const auto step = [&](int frames) {
    for (int k = 0; k < frames; ++k) {
      t += std::chrono::milliseconds(10);
      const auto point = arm.update(t, frame, states);
      REQUIRE(point.position);
      largest_step = std::max(largest_step, (*point.position - previous).norm());
      previous = *point.position;
    }
  };
  step(100);
  CHECK((previous - (chain + options.wrist_kinect_weight * kinect_offset)).norm() < 1e-9);
  states[wrist] = kinect_v2::TrackingState::Inferred;
  frame.kinect_position[wrist] = chain + Eigen::Vector3d(0.3, 0, 0);  // an Inferred jump: ignored
  step(100);
  CHECK((previous - chain).norm() < 1e-9);
  // The 2 cm pull fades in and out over handover_s: steps of at most 2 cm * dt / handover_s.
  CHECK(largest_step <= options.wrist_kinect_weight * kinect_offset.norm() * dt / options.handover_s + 1e-9);
}
