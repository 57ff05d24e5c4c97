#pragma once

/// The fused setup (beyond the paper): per frame, the dominant arm from
/// both sensors, weighted by what the Kinect tracks, with the watches'
/// calibration and drift corrected from the Kinect while it can.
///
/// Per bone (upper arm: shoulder -> elbow, arm watch; forearm: elbow ->
/// wrist, wrist watch), with "tracked" meaning both joints of the bone are
/// Tracked by the Kinect:
/// - Output: the corrected watch orientation, cross-faded towards the
///   Kinect orientation by FusionOptions::*_kinect_weight while tracked
///   (over FusionOptions::handover_s, so the trace never jumps at a switch);
///   the corrected watch alone while Inferred or NotTracked; the Kinect alone
///   where the watch has no sample. The measured defaults give the upper arm
///   half the Kinect (its direction comes from two noisy, biased joint
///   positions; the watch's from a calibration) and the forearm none (its
///   Kinect twist is unobservable).
/// - Anchor: the Kinect shoulder, as in K W A. Wrist: the chain's end,
///   pulled towards the Kinect's own wrist position by wrist_kinect_weight
///   while elbow and wrist are Tracked (cross-faded like the bones).
///
/// Corrections (DriftCorrection::mounting_and_heading, the default), both
/// learned only while tracked and while the watches are worn (the replay
/// skips the calibration windows, when a watch lies on the table), both
///   x <- x + g * (x_measured - x),  g = max(w (1 - exp(-dt / tau)), w dt / (w0 + W)),
/// with w the frame's weight (below), W the sum of w dt so far and w0 =
/// FusionOptions::calibration_weight_s. Until W nears tau the estimate is
/// the weighted mean of the Kinect's measurements, the calibration counting
/// as w0 seconds of them, so a session where the Kinect sees the arm for a
/// few seconds only learns from all of them; after that it is a first-order
/// low-pass that forgets at its time constant:
/// - heading psi: a watch's coordinate offset drifts about the vertical
///   (magnetic heading, gyro bias). psi is the angle about world +y between
///   the Kinect's and the watch's bone directions projected on the
///   horizontal plane, weighted by how horizontal both are (a vertical bone
///   says nothing of heading); tau = heading_time_constant_s (10 s: long
///   against the Kinect's frame-to-frame noise, short against a drift of
///   about a degree per minute).
/// - mounting: the bone axis seen in the watch's bone frame,
///   (Ry(psi) * world_q_bone_watch)^-1 * kinect_bone_axis, which corrects the
///   swing part of the bone offset (eq. 2) that an imperfect default pose
///   leaves wrong; tau = mounting_time_constant_s (30 s: the mounting is
///   constant, so only the Kinect's noise limits it).
/// The weight w is how horizontal both directions are for the heading, 1
/// for the mounting. While the Kinect loses the bone, both are held, so the
/// watch continues from its corrected calibration. The corrected watch
/// orientation is
///   Ry(psi) * world_q_bone_watch * Swing(+y -> bone axis).
///
/// Value types; not thread-safe; one FusedArm per presenter and replay.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <presentpostures/setups.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/time.hpp>

namespace presentpostures {

/// What the Kinect corrects of a watch-driven bone while it tracks the bone.
enum class DriftCorrection : std::uint8_t {
  heading,               ///< the heading only (rotation about the vertical)
  mounting_and_heading,  ///< the heading and the bone axis in the watch's frame (mounting)
};

/// Options with their defaults (measured: docs/fusion.md).
struct FusionOptions {
  double heading_time_constant_s = 10.0;   ///< tau of the heading filter
  double mounting_time_constant_s = 30.0;  ///< tau of the bone-axis (mounting) filter
  /// What the calibration counts for against the Kinect, in seconds of
  /// tracked frames (w0 above); infinity: a pure low-pass from the start.
  double calibration_weight_s = 1.0;
  double handover_s = 0.3;  ///< cross-fade between tracked and not tracked
  DriftCorrection correction = DriftCorrection::mounting_and_heading;
  /// Weight of the Kinect orientation against the corrected watch while the
  /// Kinect tracks the bone (1: the Kinect alone, 0: the watch alone, steered).
  double upper_arm_kinect_weight = 0.5;
  double forearm_kinect_weight = 0.0;
  /// Weight of the Kinect's own wrist position against the chain's end while
  /// the Kinect tracks elbow and wrist (their errors are independent, so they average).
  double wrist_kinect_weight = 0.5;
};

namespace detail {
/// The gain g above for a frame dt seconds long of weight w; adds w dt to `seen` (W).
inline double correction_gain(double dt, double weight, double& seen, double time_constant_s,
                              double prior_weight_s) {
  seen += weight * dt;
  const double low_pass = weight * (1 - std::exp(-dt / time_constant_s));
  // An infinite prior weight makes the mean's gain 0: the low-pass alone.
  return std::max(low_pass, weight * dt / (prior_weight_s + seen));
}

/// A cross-fade weight moved towards 1 (on) or 0 by dt / handover_s, within [0, 1].
inline double crossfade(double weight, bool on, double dt, double handover_s) {
  const double step = handover_s > 0 ? dt / handover_s : 1.0;
  return std::clamp(weight + (on ? step : -step), 0.0, 1.0);
}
}  // namespace detail

/// A running heading-drift estimate of one watch-driven bone.
class HeadingCorrection {
 public:
  /// prior_weight_s: w0 above (default: a pure low-pass).
  explicit HeadingCorrection(double time_constant_s,
                             double prior_weight_s = std::numeric_limits<double>::infinity())
      : time_constant_s_(time_constant_s), prior_weight_s_(prior_weight_s) {
    PRESENTPOSTURES_ASSERT(time_constant_s > 0, "HeadingCorrection: time constant must be positive");
    PRESENTPOSTURES_ASSERT(prior_weight_s >= 0, "HeadingCorrection: prior weight must not be negative");
  }

  /// A frame dt seconds after the previous one in which the Kinect tracks
  /// the bone (reference) and the watch gives `watch`, both world_q_bone.
  void update(double dt, const Quaterniond& reference, const Quaterniond& watch) {
    const Eigen::Vector3d a = reference * Eigen::Vector3d::UnitY();
    const Eigen::Vector3d b = watch * Eigen::Vector3d::UnitY();
    const double horizontal = std::hypot(a.x(), a.z()) * std::hypot(b.x(), b.z());
    if (!(horizontal > 1e-6)) return;
    // Rotation about +y taking b's heading onto a's: angle of b to a in the x-z plane.
    const double measured = std::atan2(b.z(), b.x()) - std::atan2(a.z(), a.x());
    const double gain = detail::correction_gain(dt, horizontal, seen_, time_constant_s_, prior_weight_s_);
    // 2 pi spelled out: M_PI is POSIX, not ISO C++ (MSVC and mingw -std=c++17 lack it).
    constexpr double two_pi = 6.283185307179586476925286766559;
    heading_ += gain * std::remainder(measured - heading_, two_pi);
    heading_ = std::remainder(heading_, two_pi);
  }

  double heading_rad() const { return heading_; }
  Quaterniond correct(const Quaterniond& watch) const {
    return Quaterniond(Eigen::AngleAxisd(heading_, Eigen::Vector3d::UnitY()) * watch).normalized();
  }

 private:
  double time_constant_s_, prior_weight_s_;
  double seen_ = 0;  ///< W: the weight of the frames seen so far
  double heading_ = 0;
};

/// A running estimate of the bone axis in the watch's bone frame: corrects
/// the swing part of a bone offset (eq. 2) left wrong by the default pose.
class MountingCorrection {
 public:
  /// prior_weight_s: w0 above (default: a pure low-pass).
  explicit MountingCorrection(double time_constant_s,
                              double prior_weight_s = std::numeric_limits<double>::infinity())
      : time_constant_s_(time_constant_s), prior_weight_s_(prior_weight_s) {
    PRESENTPOSTURES_ASSERT(time_constant_s > 0, "MountingCorrection: time constant must be positive");
    PRESENTPOSTURES_ASSERT(prior_weight_s >= 0, "MountingCorrection: prior weight must not be negative");
  }

  /// A tracked frame dt seconds after the previous: the Kinect's bone axis
  /// (world) and the watch's world_q_bone before this correction.
  void update(double dt, const Eigen::Vector3d& world_axis_reference, const Quaterniond& world_q_bone) {
    const Eigen::Vector3d measured = world_q_bone.conjugate() * world_axis_reference.normalized();
    const double gain = detail::correction_gain(dt, 1.0, seen_, time_constant_s_, prior_weight_s_);
    bone_axis_ = (bone_axis_ + gain * (measured - bone_axis_)).normalized();
    // A Vector3d, not UnitY()'s expression type: one instantiation of rotation_between fewer.
    bone_q_corrected_ = rotation_between(Eigen::Vector3d(0, 1, 0), bone_axis_);
  }

  Quaterniond correct(const Quaterniond& world_q_bone) const {
    return (world_q_bone * bone_q_corrected_).normalized();
  }
  const Eigen::Vector3d& bone_axis() const { return bone_axis_; }

 private:
  double time_constant_s_, prior_weight_s_;
  double seen_ = 0;  ///< W: the tracked time seen so far
  Eigen::Vector3d bone_axis_ = Eigen::Vector3d::UnitY();
  Quaterniond bone_q_corrected_ = Quaterniond::Identity();
};

/// One bone of the fused arm: a watch steered by the Kinect, cross-faded
/// with the Kinect orientation while the Kinect tracks the bone.
class FusedBone {
 public:
  FusedBone(const FusionOptions& options, double kinect_weight)
      : options_(options),
        kinect_weight_(kinect_weight),
        heading_(options.heading_time_constant_s, options.calibration_weight_s),
        mounting_(options.mounting_time_constant_s, options.calibration_weight_s) {}

  /// One frame dt seconds after the previous; `tracked`: the Kinect tracks
  /// both joints of the bone; `learn`: the watch is on its bone, so the
  /// corrections may learn. Returns nullopt when neither source has it.
  std::optional<Quaterniond> update(double dt, bool tracked, const std::optional<Quaterniond>& kinect,
                                    const std::optional<Quaterniond>& watch, bool learn = true) {
    tracked = tracked && kinect.has_value();
    const bool mounting = options_.correction == DriftCorrection::mounting_and_heading;
    if (tracked && watch && learn) {
      heading_.update(dt, *kinect, mounting ? mounting_.correct(*watch) : *watch);
      if (mounting) mounting_.update(dt, *kinect * Eigen::Vector3d::UnitY(), heading_.correct(*watch));
    }
    ramp_ = detail::crossfade(ramp_, tracked, dt, options_.handover_s);
    if (!watch) ramp_ = 1;
    if (!kinect) ramp_ = 0;
    if (!watch) return kinect;
    const Quaterniond corrected = heading_.correct(mounting ? mounting_.correct(*watch) : *watch);
    if (!kinect) return corrected;
    return slerp(corrected, *kinect, ramp_ * kinect_weight_);
  }

  double kinect_weight() const { return ramp_ * kinect_weight_; }
  double heading_rad() const { return heading_.heading_rad(); }
  const Eigen::Vector3d& bone_axis() const { return mounting_.bone_axis(); }

 private:
  FusionOptions options_;
  double kinect_weight_;
  HeadingCorrection heading_;
  MountingCorrection mounting_;
  double ramp_ = 1;
};

/// The fused arm of one presenter, advanced frame by frame.
class FusedArm {
 public:
  FusedArm(const Skeleton<double>& skeleton, kinect_v2::Side dominant, FusionOptions options = {})
      : skeleton_(skeleton),
        shoulder_(kinect_v2::index(kinect_v2::shoulder(dominant))),
        upper_(kinect_v2::index(kinect_v2::elbow(dominant))),
        fore_(kinect_v2::index(kinect_v2::wrist(dominant))),
        upper_fusion_(options, options.upper_arm_kinect_weight),
        fore_fusion_(options, options.forearm_kinect_weight),
        wrist_weight_(options.wrist_kinect_weight),
        handover_s_(options.handover_s) {}

  /// One frame at time t. `states` are the Kinect tracking states of every
  /// joint in this frame; `learn`: the watches are on their bones (false
  /// during calibration windows, so the corrections do not learn from a
  /// watch on the table). Returns the fused wrist; the fused orientations of
  /// the two bones are upper_arm() and forearm() afterwards.
  TracePoint<double> update(Nanoseconds t, const SetupFrame<double>& frame,
                            const std::array<kinect_v2::TrackingState, kinect_v2::joint_count>& states,
                            bool learn = true) {
    const double dt = last_ ? static_cast<double>((t - *last_).count()) * 1e-9 : 0.0;
    last_ = t;
    const auto tracked = [&](std::size_t j) { return states[j] == kinect_v2::TrackingState::Tracked; };
    const std::optional<Quaterniond> upper = upper_fusion_.update(
        dt, tracked(shoulder_) && tracked(upper_), frame.orientation(OrientationSource::kinect, upper_),
        frame.orientation(OrientationSource::arm_watch, upper_), learn);
    const std::optional<Quaterniond> fore = fore_fusion_.update(
        dt, tracked(upper_) && tracked(fore_), frame.orientation(OrientationSource::kinect, fore_),
        frame.orientation(OrientationSource::wrist_watch, fore_), learn);

    TracePoint<double> point;
    point.anchor = shoulder_;
    if (!frame.kinect_position[shoulder_]) {
      point.problem = TraceProblem::anchor_position_missing;
      return point;
    }
    if (!upper || !fore) {
      point.problem = TraceProblem::orientation_missing;
      point.bone = upper ? fore_ : upper_;
      return point;
    }
    upper_arm_ = *upper;
    forearm_ = *fore;
    const Eigen::Vector3d chain = *frame.kinect_position[shoulder_] + skeleton_.bone_vector(upper_, *upper) +
                                  skeleton_.bone_vector(fore_, *fore);
    // The Kinect's own wrist, where tracked, pulls the chain's end; while it
    // is not, the last pull fades out over the hand-over time.
    const bool wrist_seen = tracked(fore_) && tracked(upper_) && frame.kinect_position[fore_];
    wrist_ramp_ = detail::crossfade(wrist_ramp_, wrist_seen, dt, handover_s_);
    if (wrist_seen) wrist_pull_ = *frame.kinect_position[fore_] - chain;
    point.position = chain + wrist_weight_ * wrist_ramp_ * wrist_pull_;
    return point;
  }

  const Quaterniond& upper_arm() const { return upper_arm_; }
  const Quaterniond& forearm() const { return forearm_; }
  std::size_t upper_arm_bone() const { return upper_; }
  std::size_t forearm_bone() const { return fore_; }
  const FusedBone& upper_arm_fusion() const { return upper_fusion_; }
  const FusedBone& forearm_fusion() const { return fore_fusion_; }

 private:
  const Skeleton<double>& skeleton_;
  std::size_t shoulder_, upper_, fore_;
  FusedBone upper_fusion_, fore_fusion_;
  double wrist_weight_, handover_s_;
  double wrist_ramp_ = 0;
  Eigen::Vector3d wrist_pull_ = Eigen::Vector3d::Zero();
  std::optional<Nanoseconds> last_;
  Quaterniond upper_arm_ = Quaterniond::Identity(), forearm_ = Quaterniond::Identity();
};

}  // namespace presentpostures
