#pragma once

/// Kinect v2 adapter: the SDK's body frames as plain types (no Windows SDK
/// needed), their conversion to one virtual IMU sample per joint (the
/// paper's design: every Kinect joint becomes a sensor stream, so Kinect and
/// watch data are interchangeable downstream), streams per tracked body,
/// presenter selection and whole-body poses for the body model.
///
/// Frames: camera space is the world frame (metres, +y up, +z from the
/// sensor into the room, right-handed; see skeleton.hpp for the joints).

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <map>
#include <optional>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/time.hpp>
#include <vector>

namespace presentpostures::kinect_v2 {

/// One joint as the SDK reports it (Joint plus JointOrientation).
struct JointData {
  /// CameraSpacePoint X, Y, Z in metres. The SDK's floats convert to double exactly.
  std::array<double, 3> camera_position_m{};
  /// JointOrientation.Orientation in the SDK's Vector4 component order
  /// (x, y, z, w): absolute, the bone parent(J) -> J along local +y. The SDK
  /// gives all zeros at leaf joints; nullopt when the source has no
  /// orientations at all (the Labanotation CSV).
  std::optional<std::array<double, 4>> orientation_xyzw;
  TrackingState tracking_state = TrackingState::NotTracked;

  /// camera_position_m as an Eigen vector (metres, camera space = world).
  Eigen::Vector3d camera_position() const {
    return {camera_position_m[0], camera_position_m[1], camera_position_m[2]};
  }
};

/// One tracked body (IBody with IsTracked true).
struct Body {
  std::uint64_t tracking_id = 0;
  std::array<JointData, joint_count> joints{};
};

/// One IBodyFrame: RelativeTime in the SDK's 100 ns ticks and its tracked bodies.
struct BodyFrame {
  std::int64_t relative_time_ticks = 0;
  std::vector<Body> bodies;
};

inline Nanoseconds frame_time(const BodyFrame& frame) { return from_kinect_ticks(frame.relative_time_ticks); }

// ---------------------------------------------------------------------------
// Virtual IMU samples

/// Why a virtual IMU sample carries no orientation.
enum class OrientationStatus : std::uint8_t {
  valid,          ///< world_q_bone holds the joint's orientation
  leaf,           ///< a leaf joint: the SDK sends a zero quaternion, which is dropped
  not_in_source,  ///< the recording has no orientations
  invalid,        ///< a non-leaf joint with a zero, NaN or infinite quaternion: dropped
};

/// One joint of one body at one instant, as a sensor sample. A zero
/// quaternion is never passed on: leaf joints (and any invalid orientation)
/// have world_q_bone == nullopt and say why; the body model derives leaf
/// orientations from positions when it needs a full pose (body_pose below).
template <class Scalar>
struct VirtualImuSample {
  std::uint64_t tracking_id = 0;
  JointType joint = JointType::SpineBase;
  Nanoseconds time{};                              ///< RelativeTime of the frame
  std::optional<Quaternion<Scalar>> world_q_bone;  ///< unit, sign as reported
  OrientationStatus orientation_status = OrientationStatus::not_in_source;
  Eigen::Matrix<Scalar, 3, 1> world_position = Eigen::Matrix<Scalar, 3, 1>::Zero();  ///< metres
  TrackingState tracking_state = TrackingState::NotTracked;
};

/// The joint's orientation as a unit quaternion, or why there is none.
template <class Scalar>
std::pair<std::optional<Quaternion<Scalar>>, OrientationStatus> joint_orientation(const JointData& joint_data,
                                                                                  JointType joint) {
  if (!joint_data.orientation_xyzw) return {std::nullopt, OrientationStatus::not_in_source};
  const auto& c = *joint_data.orientation_xyzw;
  const auto q = safe_normalized(from_xyzw(static_cast<Scalar>(c[0]), static_cast<Scalar>(c[1]),
                                           static_cast<Scalar>(c[2]), static_cast<Scalar>(c[3])));
  if (q) return {q, OrientationStatus::valid};
  return {std::nullopt, is_leaf(joint) ? OrientationStatus::leaf : OrientationStatus::invalid};
}

/// One virtual IMU sample per joint of `body`, at `time`.
template <class Scalar>
std::array<VirtualImuSample<Scalar>, joint_count> to_virtual_imu(const Body& body, Nanoseconds time) {
  std::array<VirtualImuSample<Scalar>, joint_count> out;
  for (std::size_t j = 0; j < joint_count; ++j) {
    const JointData& data = body.joints[j];
    auto& sample = out[j];
    sample.tracking_id = body.tracking_id;
    sample.joint = static_cast<JointType>(j);
    sample.time = time;
    std::tie(sample.world_q_bone, sample.orientation_status) = joint_orientation<Scalar>(data, sample.joint);
    sample.world_position = Eigen::Matrix<double, 3, 1>(data.camera_position_m[0], data.camera_position_m[1],
                                                        data.camera_position_m[2])
                                .cast<Scalar>();
    sample.tracking_state = data.tracking_state;
  }
  return out;
}

// ---------------------------------------------------------------------------
// Streams per tracked body and presenter selection

/// One body's frames, in arrival order.
struct BodyStream {
  std::uint64_t tracking_id = 0;
  std::vector<Nanoseconds> times;
  std::vector<Body> bodies;
};

enum class PresenterPolicy : std::uint8_t {
  /// The body present in the most frames; ties go to the nearer body.
  tracked_longest,
  /// The body with the smallest median SpineBase depth (z) over its frames.
  nearest,
};

/// Splits body frames into one stream per tracking id, so two people in
/// view never overwrite each other's joints.
class BodyStreams {
 public:
  void push(const BodyFrame& frame) {
    const Nanoseconds t = frame_time(frame);
    for (const Body& body : frame.bodies) {
      BodyStream& stream = streams_[body.tracking_id];
      stream.tracking_id = body.tracking_id;
      stream.times.push_back(t);
      stream.bodies.push_back(body);
    }
  }

  bool empty() const { return streams_.empty(); }

  std::vector<std::uint64_t> tracking_ids() const {
    std::vector<std::uint64_t> out;
    for (const auto& entry : streams_) out.push_back(entry.first);
    return out;
  }

  /// The stream of `tracking_id`; precondition: it exists.
  const BodyStream& stream(std::uint64_t tracking_id) const {
    const auto it = streams_.find(tracking_id);
    PRESENTPOSTURES_ASSERT(it != streams_.end(), "BodyStreams::stream: unknown tracking id");
    return it->second;
  }

  /// The presenter by `policy` (default: tracked longest, ties to the nearer
  /// body); nullopt when no body was seen.
  std::optional<std::uint64_t> presenter(PresenterPolicy policy = PresenterPolicy::tracked_longest) const {
    std::optional<std::uint64_t> best;
    std::size_t best_frames = 0;
    double best_depth = 0;
    for (const auto& [id, stream] : streams_) {
      const double depth = median_depth(stream);
      const std::size_t frames = stream.bodies.size();
      const bool better =
          !best || (policy == PresenterPolicy::tracked_longest
                        ? (frames > best_frames || (frames == best_frames && depth < best_depth))
                        : depth < best_depth);
      if (better) {
        best = id;
        best_frames = frames;
        best_depth = depth;
      }
    }
    return best;
  }

 private:
  static double median_depth(const BodyStream& stream) {
    std::vector<double> depths;
    for (const Body& body : stream.bodies)
      depths.push_back(body.joints[index(JointType::SpineBase)].camera_position_m[2]);
    if (depths.empty()) return 0;
    const auto mid = depths.begin() + static_cast<std::ptrdiff_t>(depths.size() / 2);
    std::nth_element(depths.begin(), mid, depths.end());
    return *mid;
  }

  std::map<std::uint64_t, BodyStream> streams_;
};

/// The virtual IMU streams of one body: out[j] is joint j's sample stream.
template <class Scalar>
std::array<std::vector<VirtualImuSample<Scalar>>, joint_count> virtual_imu_streams(const BodyStream& stream) {
  std::array<std::vector<VirtualImuSample<Scalar>>, joint_count> out;
  for (std::size_t k = 0; k < stream.bodies.size(); ++k) {
    const auto samples = to_virtual_imu<Scalar>(stream.bodies[k], stream.times[k]);
    for (std::size_t j = 0; j < joint_count; ++j) out[j].push_back(samples[j]);
  }
  return out;
}

/// Joint positions of one body for estimate_bone_lengths: nullopt where the
/// joint is not Tracked (Inferred positions are the SDK's guesses).
template <class Scalar>
std::vector<std::optional<Eigen::Matrix<Scalar, 3, 1>>> tracked_positions(const Body& body) {
  std::vector<std::optional<Eigen::Matrix<Scalar, 3, 1>>> out(joint_count);
  for (std::size_t j = 0; j < joint_count; ++j) {
    const JointData& data = body.joints[j];
    if (data.tracking_state == TrackingState::Tracked)
      out[j] = Eigen::Matrix<Scalar, 3, 1>(static_cast<Scalar>(data.camera_position_m[0]),
                                           static_cast<Scalar>(data.camera_position_m[1]),
                                           static_cast<Scalar>(data.camera_position_m[2]));
  }
  return out;
}

/// Bone lengths of the person in one body stream (median over frames with
/// both ends Tracked; see estimate_bone_lengths).
template <class Scalar>
BoneLengthEstimate<Scalar> estimate_bone_lengths(const Skeleton<Scalar>& skeleton, const BodyStream& stream) {
  std::vector<std::vector<std::optional<Eigen::Matrix<Scalar, 3, 1>>>> frames;
  frames.reserve(stream.bodies.size());
  for (const Body& body : stream.bodies) frames.push_back(tracked_positions<Scalar>(body));
  return presentpostures::estimate_bone_lengths(skeleton, frames);
}

// ---------------------------------------------------------------------------
// Whole-body pose

/// The rotation that turns `reference`'s +y axis onto `direction` by the
/// shortest arc, applied on the world side: the result keeps the reference's
/// twist about the bone as far as a swing allows. Returns `reference` for a
/// (near) zero direction.
template <class Scalar>
Quaternion<Scalar> orientation_towards(const Quaternion<Scalar>& reference,
                                       const Eigen::Matrix<Scalar, 3, 1>& direction) {
  const Scalar norm = direction.norm();
  if (!(norm > Scalar(1e-9))) return reference;
  const Eigen::Matrix<Scalar, 3, 1> axis = reference * Eigen::Matrix<Scalar, 3, 1>::UnitY();
  Quaternion<Scalar> swing = rotation_between(axis, direction / norm);
  return Quaternion<Scalar>((swing * reference).normalized());
}

/// A full pose for the body model (forward kinematics, BVH), and which of
/// its bone orientations were measured rather than derived.
template <class Scalar>
struct BodyPose {
  Eigen::Matrix<Scalar, 3, 1> root_position;  ///< SpineBase, metres
  std::vector<Quaternion<Scalar>> world_q_bone;
  std::array<bool, joint_count> derived{};  ///< true where world_q_bone came from positions
};

/// The body's pose on `skeleton` (the Kinect skeleton, JointType order).
/// Measured orientations are used as they are. A missing one (leaf zero
/// quaternion, invalid, or a recording without orientations) is derived
/// from positions: the bone is swung from a reference orientation onto the
/// reported direction parent(J) -> J, the reference being the parent bone's
/// orientation for leaves (so a hand tip keeps the hand's twist) and the
/// rest orientation otherwise. A root without orientation keeps its rest.
template <class Scalar>
BodyPose<Scalar> body_pose(const Skeleton<Scalar>& skeleton, const Body& body) {
  PRESENTPOSTURES_ASSERT(skeleton.size() == joint_count, "body_pose: the Kinect skeleton has 25 bones");
  BodyPose<Scalar> pose;
  pose.world_q_bone.assign(joint_count, Quaternion<Scalar>::Identity());
  const auto position = [&](std::size_t j) {
    const auto& p = body.joints[j].camera_position_m;
    return Eigen::Matrix<Scalar, 3, 1>(static_cast<Scalar>(p[0]), static_cast<Scalar>(p[1]),
                                       static_cast<Scalar>(p[2]));
  };
  pose.root_position = position(index(JointType::SpineBase));
  for (const std::size_t j : skeleton.evaluation_order()) {
    const auto [measured, status] = joint_orientation<Scalar>(body.joints[j], static_cast<JointType>(j));
    if (measured) {
      pose.world_q_bone[j] = *measured;
      continue;
    }
    pose.derived[j] = true;
    const std::size_t parent = skeleton.bone(j).parent;
    if (parent == no_parent) {
      pose.world_q_bone[j] = skeleton.bone(j).world_q_bone_rest;
      continue;
    }
    const Quaternion<Scalar> reference =
        status == OrientationStatus::leaf ? pose.world_q_bone[parent] : skeleton.bone(j).world_q_bone_rest;
    pose.world_q_bone[j] =
        orientation_towards(reference, Eigen::Matrix<Scalar, 3, 1>(position(j) - position(parent)));
  }
  return pose;
}

using VirtualImuSampled = VirtualImuSample<double>;
using VirtualImuSamplef = VirtualImuSample<float>;
using BodyPosed = BodyPose<double>;
using BodyPosef = BodyPose<float>;

}  // namespace presentpostures::kinect_v2

namespace presentpostures::adapters {
/// Every adapter is reachable as presentpostures::adapters::...; the Kinect
/// names live in presentpostures::kinect_v2 (shared with the body model in
/// skeleton.hpp), and this alias puts them there too.
namespace kinect_v2 = ::presentpostures::kinect_v2;
}  // namespace presentpostures::adapters
