#pragma once

/// The fused setup (beyond the paper): per frame, the dominant arm from the
/// Kinect where the Kinect tracks it and from the watches where it does not,
/// with the watches' heading drift corrected from the Kinect while it can.
///
/// Per bone:
/// - Upper arm (shoulder -> elbow): the Kinect orientation while shoulder
///   and elbow are Tracked, the arm watch otherwise; the switch is a
///   cross-fade (slerp) of FusionOptions::handover_s, so the trace never
///   jumps. Without an arm watch it stays on the Kinect.
/// - Forearm (elbow -> wrist): the wrist watch (the Kinect forearm is the
///   noisier of the two even when Tracked: its twist is unobservable and its
///   direction comes from two noisy joint positions), falling back to the
///   Kinect only where the watch has no sample.
/// - Anchor: the Kinect shoulder, as in K W A.
///
/// Drift correction: a watch's coordinate offset drifts mostly about the
/// vertical (magnetic heading, gyro bias). While the Kinect tracks a bone,
/// the heading error psi between the Kinect's and the watch's bone direction
/// (projected on the horizontal plane, world +y up) is measured every
/// frame and fed to a first-order low-pass filter,
///   psi <- psi + (1 - exp(-dt / tau)) * wrap(psi_measured - psi),
/// weighted by how horizontal the bone is (a vertical bone says nothing of
/// heading). tau = FusionOptions::heading_time_constant_s (default 10 s):
/// long against the Kinect's frame-to-frame noise, short against the drift
/// (about a degree per minute). While the Kinect loses the bone, psi is held,
/// so the watch continues from its corrected heading. The corrected watch
/// orientation is Ry(psi) * world_q_bone_watch.
///
/// Value type; not thread-safe; one per presenter and replay.

#include <cmath>
#include <optional>
#include <presentpostures/setups.hpp>
#include <presentpostures/skeleton.hpp>

namespace presentpostures {

struct FusionOptions {
  double heading_time_constant_s = 10.0;  ///< tau of the heading-drift low-pass filter
  double handover_s = 0.3;                ///< cross-fade between Kinect and watch
};

/// A running heading-drift estimate of one watch-driven bone.
class HeadingCorrection {
 public:
  explicit HeadingCorrection(double time_constant_s) : time_constant_s_(time_constant_s) {
    PRESENTPOSTURES_ASSERT(time_constant_s > 0, "HeadingCorrection: time constant must be positive");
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
    const double gain = (1 - std::exp(-dt / time_constant_s_)) * horizontal;
    heading_ += gain * std::remainder(measured - heading_, 2 * M_PI);
    heading_ = std::remainder(heading_, 2 * M_PI);
  }

  double heading_rad() const { return heading_; }
  Quaterniond correct(const Quaterniond& watch) const {
    return Quaterniond(Eigen::AngleAxisd(heading_, Eigen::Vector3d::UnitY()) * watch).normalized();
  }

 private:
  double time_constant_s_;
  double heading_ = 0;
};

/// The fused arm of one presenter, advanced frame by frame.
class FusedArm {
 public:
  FusedArm(const Skeleton<double>& skeleton, kinect_v2::Side dominant, FusionOptions options = {})
      : skeleton_(skeleton),
        options_(options),
        shoulder_(kinect_v2::index(kinect_v2::shoulder(dominant))),
        upper_(kinect_v2::index(kinect_v2::elbow(dominant))),
        fore_(kinect_v2::index(kinect_v2::wrist(dominant))),
        upper_heading_(options.heading_time_constant_s),
        fore_heading_(options.heading_time_constant_s) {}

  /// One frame at time t. `states` are the Kinect tracking states of every
  /// joint in this frame. Returns the fused wrist; the fused orientations of
  /// the two bones are upper_arm() and forearm() afterwards.
  TracePoint<double> update(Nanoseconds t, const SetupFrame<double>& frame,
                            const std::array<kinect_v2::TrackingState, kinect_v2::joint_count>& states) {
    const double dt = last_ ? static_cast<double>((t - *last_).count()) * 1e-9 : 0.0;
    last_ = t;
    const auto tracked = [&](std::size_t j) { return states[j] == kinect_v2::TrackingState::Tracked; };
    const auto& kinect_upper = frame.orientation(OrientationSource::kinect, upper_);
    const auto& kinect_fore = frame.orientation(OrientationSource::kinect, fore_);
    const auto& watch_upper = frame.orientation(OrientationSource::arm_watch, upper_);
    const auto& watch_fore = frame.orientation(OrientationSource::wrist_watch, fore_);

    const bool upper_seen = tracked(shoulder_) && tracked(upper_) && kinect_upper;
    if (upper_seen && watch_upper) upper_heading_.update(dt, *kinect_upper, *watch_upper);
    if (tracked(upper_) && tracked(fore_) && kinect_fore && watch_fore)
      fore_heading_.update(dt, *kinect_fore, *watch_fore);

    // Kinect weight of the upper arm: ramps towards 1 while seen, 0 while not.
    const double step = options_.handover_s > 0 ? dt / options_.handover_s : 1.0;
    kinect_weight_ = std::clamp(kinect_weight_ + (upper_seen ? step : -step), 0.0, 1.0);
    if (!watch_upper) kinect_weight_ = 1;
    if (!kinect_upper) kinect_weight_ = 0;

    TracePoint<double> point;
    point.anchor = shoulder_;
    if (!frame.kinect_position[shoulder_]) {
      point.problem = TraceProblem::anchor_position_missing;
      return point;
    }
    std::optional<Quaterniond> upper;
    if (kinect_upper && watch_upper)
      upper = slerp(upper_heading_.correct(*watch_upper), *kinect_upper, kinect_weight_);
    else if (kinect_upper)
      upper = kinect_upper;
    else if (watch_upper)
      upper = upper_heading_.correct(*watch_upper);
    std::optional<Quaterniond> fore =
        watch_fore ? std::optional<Quaterniond>(fore_heading_.correct(*watch_fore)) : kinect_fore;
    if (!upper || !fore) {
      point.problem = TraceProblem::orientation_missing;
      point.bone = upper ? fore_ : upper_;
      return point;
    }
    upper_arm_ = *upper;
    forearm_ = *fore;
    point.position = *frame.kinect_position[shoulder_] + skeleton_.bone_vector(upper_, *upper) +
                     skeleton_.bone_vector(fore_, *fore);
    return point;
  }

  const Quaterniond& upper_arm() const { return upper_arm_; }
  const Quaterniond& forearm() const { return forearm_; }
  std::size_t upper_arm_bone() const { return upper_; }
  std::size_t forearm_bone() const { return fore_; }
  double wrist_watch_heading_rad() const { return fore_heading_.heading_rad(); }
  double arm_watch_heading_rad() const { return upper_heading_.heading_rad(); }
  double upper_arm_kinect_weight() const { return kinect_weight_; }

 private:
  const Skeleton<double>& skeleton_;
  FusionOptions options_;
  std::size_t shoulder_, upper_, fore_;
  HeadingCorrection upper_heading_, fore_heading_;
  double kinect_weight_ = 1;
  std::optional<Nanoseconds> last_;
  Quaterniond upper_arm_ = Quaterniond::Identity(), forearm_ = Quaterniond::Identity();
};

}  // namespace presentpostures
