#pragma once

/// VMC protocol sender (OSC over UDP, protocol.vmc.info, "Marionette"
/// receive spec): one OSC bundle per frame, so the public VMC receivers
/// (EVMC4U for Unity, VMC4UE/VRM4U for Unreal, VMC4B for Blender, the Godot
/// VMC tracker) animate a VRM/humanoid avatar. Needs liblo (Debian
/// liblo-dev); the core headers never include this one.
///
/// A bundle holds, in this order:
///   /VMC/Ext/Root/Pos ,sfffffff "root" p.x p.y p.z q.x q.y q.z q.w   (origin, identity)
///   /VMC/Ext/Bone/Pos ,sfffffff {HumanBodyBones name} p.x p.y p.z q.x q.y q.z q.w   (19 bones)
///   /VMC/Ext/OK       ,iii      loaded=1, calibration state (0 uncalibrated, 3 calibrated), mode 0
///   /VMC/Ext/T        ,f        seconds since the sender started
/// Bone transforms are LOCAL (relative to the parent HumanBodyBone), in
/// Unity's left-handed frame (x right, y up, z forward, metres), rotations
/// as deltas from the humanoid T-pose, as a normalised VRM avatar expects
/// (every local rotation identity = T-pose).
///
/// Conversion from a Kinect-skeleton pose (camera space: right-handed, x to
/// the presenter's right when facing the sensor, y up, z from the sensor
/// into the room, metres; skeleton.hpp):
///  - mirror z: p_unity = S p_kinect with S = diag(1, 1, -1), so a presenter
///    facing the sensor (-z) becomes an avatar facing Unity's +z, right hand
///    still at +x (not mirrored). A rotation R becomes S R S: quaternion
///    (w, x, y, z) -> (w, -x, -y, z).
///  - the world delta of Kinect bone J is world_q_bone[J] * rest[J]^-1 (rest:
///    the skeleton's T-pose, facing the sensor); HumanBodyBone X driven by
///    bone J has world rotation D_X = S (world_q_bone[J] rest[J]^-1) S.
///  - local rotation: D_parent(X)^-1 D_X (Hips: D_Hips); local position: the
///    offset of X's base joint from its parent's base joint, in the parent's
///    rotated frame, D_parent^-1 (S b_X - S b_parent); Hips: S b_SpineBase
///    (root at the camera origin, identity).
/// Mapping (HumanBodyBone <- Kinect bone parent(J) -> J): Hips <- SpineBase,
/// Spine <- SpineMid, Chest <- SpineShoulder, Neck <- Neck, Head <- Head,
/// {Left,Right}Shoulder <- Shoulder{Left,Right}, {L,R}UpperArm <- Elbow,
/// {L,R}LowerArm <- Wrist, {L,R}Hand <- Hand, {L,R}UpperLeg <- Knee,
/// {L,R}LowerLeg <- Ankle, {L,R}Foot <- Foot. Not sent: the Kinect hip bones
/// (inside Hips), hand tips and thumbs (no finger bones), UpperChest.

#include <lo/lo.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <presentpostures/error.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/skeleton.hpp>
#include <string>
#include <vector>

namespace presentpostures::adapters {

/// The port VMC receivers ("Marionette") commonly listen on.
inline constexpr std::uint16_t vmc_default_port = 39539;

inline constexpr std::size_t vmc_bone_count = 19;
inline constexpr std::size_t vmc_no_parent = vmc_bone_count;

/// One HumanBodyBone and the Kinect bone that drives it.
struct VmcBoneMapping {
  const char* unity_name;
  kinect_v2::JointType kinect_bone;  ///< bone parent(J) -> J
  std::size_t parent;                ///< index into vmc_bones, vmc_no_parent for Hips
};

inline constexpr std::array<VmcBoneMapping, vmc_bone_count> vmc_bones{{
    {"Hips", kinect_v2::JointType::SpineBase, vmc_no_parent},
    {"Spine", kinect_v2::JointType::SpineMid, 0},
    {"Chest", kinect_v2::JointType::SpineShoulder, 1},
    {"Neck", kinect_v2::JointType::Neck, 2},
    {"Head", kinect_v2::JointType::Head, 3},
    {"LeftShoulder", kinect_v2::JointType::ShoulderLeft, 2},
    {"LeftUpperArm", kinect_v2::JointType::ElbowLeft, 5},
    {"LeftLowerArm", kinect_v2::JointType::WristLeft, 6},
    {"LeftHand", kinect_v2::JointType::HandLeft, 7},
    {"RightShoulder", kinect_v2::JointType::ShoulderRight, 2},
    {"RightUpperArm", kinect_v2::JointType::ElbowRight, 9},
    {"RightLowerArm", kinect_v2::JointType::WristRight, 10},
    {"RightHand", kinect_v2::JointType::HandRight, 11},
    {"LeftUpperLeg", kinect_v2::JointType::KneeLeft, 0},
    {"LeftLowerLeg", kinect_v2::JointType::AnkleLeft, 13},
    {"LeftFoot", kinect_v2::JointType::FootLeft, 14},
    {"RightUpperLeg", kinect_v2::JointType::KneeRight, 0},
    {"RightLowerLeg", kinect_v2::JointType::AnkleRight, 16},
    {"RightFoot", kinect_v2::JointType::FootRight, 17},
}};

/// One bone transform as sent: Unity frame, local to the parent.
struct VmcBone {
  std::array<float, 3> position{};
  std::array<float, 4> rotation_xyzw{0, 0, 0, 1};
};

/// One frame of bone transforms, in vmc_bones order.
struct VmcFrame {
  std::array<VmcBone, vmc_bone_count> bones{};
};

/// Kinect camera space -> Unity: mirror z (see the file comment).
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> kinect_to_unity(const Eigen::Matrix<Scalar, 3, 1>& p) {
  return {p.x(), p.y(), -p.z()};
}
template <class Scalar>
Quaternion<Scalar> kinect_to_unity(const Quaternion<Scalar>& q) {
  return Quaternion<Scalar>(q.w(), -q.x(), -q.y(), q.z());
}

/// The Unity-frame world rotation D_X of every VMC bone (T-pose deltas).
template <class Scalar>
std::array<Quaternion<Scalar>, vmc_bone_count> vmc_world_rotations(
    const Skeleton<Scalar>& skeleton, const std::vector<Quaternion<Scalar>>& world_q_bone) {
  PRESENTPOSTURES_ASSERT(
      skeleton.size() == kinect_v2::joint_count && world_q_bone.size() == kinect_v2::joint_count,
      "vmc: the Kinect skeleton has 25 bones");
  std::array<Quaternion<Scalar>, vmc_bone_count> out;
  for (std::size_t b = 0; b < vmc_bone_count; ++b) {
    const std::size_t j = kinect_v2::index(vmc_bones[b].kinect_bone);
    out[b] = kinect_to_unity(
        Quaternion<Scalar>((world_q_bone[j] * skeleton.bone(j).world_q_bone_rest.conjugate()).normalized()));
  }
  return out;
}

/// The base joint of a VMC bone: the Kinect parent of its bone (SpineBase for Hips).
inline std::size_t vmc_base_joint(std::size_t b) {
  const std::size_t j = kinect_v2::index(vmc_bones[b].kinect_bone);
  const std::size_t parent = kinect_v2::parents[j];
  return parent == no_parent ? j : parent;
}

/// The VMC frame of a Kinect-skeleton pose: joint positions (camera space,
/// metres, JointType order) and bone orientations (world_q_bone, camera space).
template <class Scalar>
VmcFrame vmc_frame(const Skeleton<Scalar>& skeleton,
                   const std::vector<Eigen::Matrix<Scalar, 3, 1>>& positions,
                   const std::vector<Quaternion<Scalar>>& world_q_bone) {
  PRESENTPOSTURES_ASSERT(positions.size() == kinect_v2::joint_count, "vmc: 25 joint positions");
  const auto world = vmc_world_rotations(skeleton, world_q_bone);
  VmcFrame frame;
  for (std::size_t b = 0; b < vmc_bone_count; ++b) {
    const std::size_t parent = vmc_bones[b].parent;
    const Eigen::Matrix<Scalar, 3, 1> base = kinect_to_unity(positions[vmc_base_joint(b)]);
    Quaternion<Scalar> local = world[b];
    Eigen::Matrix<Scalar, 3, 1> offset = base;
    if (parent != vmc_no_parent) {
      local = Quaternion<Scalar>((world[parent].conjugate() * world[b]).normalized());
      offset = world[parent].conjugate() * (base - kinect_to_unity(positions[vmc_base_joint(parent)]));
    }
    VmcBone& bone = frame.bones[b];
    for (int c = 0; c < 3; ++c) bone.position[static_cast<std::size_t>(c)] = static_cast<float>(offset[c]);
    bone.rotation_xyzw = {static_cast<float>(local.x()), static_cast<float>(local.y()),
                          static_cast<float>(local.z()), static_cast<float>(local.w())};
  }
  return frame;
}

/// Sends VMC bundles to one receiver with liblo. Send failures are counted,
/// not thrown (a receiver that is not running must not stop a live session).
class VmcSender {
 public:
  /// `host`: an address or name liblo resolves; throws InputError when liblo
  /// cannot make an address of it.
  VmcSender(const std::string& host, std::uint16_t port)
      : address_(lo_address_new(host.c_str(), std::to_string(port).c_str())), host_(host), port_(port) {
    if (!address_)
      throw InputError({"VMC destination", std::nullopt, std::nullopt, std::nullopt},
                       "liblo cannot use '" + host + ":" + std::to_string(port) + "'");
  }

  /// One bundle: root, the bones, OK (with `calibrated`), T = time_s.
  /// Returns false (and counts it) when liblo could not send it.
  bool send(const VmcFrame& frame, float time_s, bool calibrated) {
    // Immediate: liblo's LO_TT_IMMEDIATE, which is a C99 compound literal, as a C++ aggregate.
    const std::unique_ptr<void, BundleDeleter> bundle(lo_bundle_new(lo_timetag{0U, 1U}));
    const auto add = [&](const char* path, lo_message m) { lo_bundle_add_message(bundle.get(), path, m); };
    lo_message root = lo_message_new();
    lo_message_add_string(root, "root");
    for (const float v : {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 1.0f}) lo_message_add_float(root, v);
    add("/VMC/Ext/Root/Pos", root);
    for (std::size_t b = 0; b < vmc_bone_count; ++b) {
      lo_message m = lo_message_new();
      lo_message_add_string(m, vmc_bones[b].unity_name);
      for (const float v : frame.bones[b].position) lo_message_add_float(m, v);
      for (const float v : frame.bones[b].rotation_xyzw) lo_message_add_float(m, v);
      add("/VMC/Ext/Bone/Pos", m);
    }
    lo_message ok = lo_message_new();
    lo_message_add_int32(ok, 1);
    lo_message_add_int32(ok, calibrated ? 3 : 0);
    lo_message_add_int32(ok, 0);
    add("/VMC/Ext/OK", ok);
    lo_message t = lo_message_new();
    lo_message_add_float(t, time_s);
    add("/VMC/Ext/T", t);
    const bool sent = lo_send_bundle(address_.get(), bundle.get()) >= 0;
    ++(sent ? sent_ : failed_);
    return sent;
  }

  std::uint64_t sent() const noexcept { return sent_; }
  std::uint64_t failed() const noexcept { return failed_; }
  std::string describe() const { return "VMC sender to " + host_ + ":" + std::to_string(port_); }

 private:
  struct AddressDeleter {
    void operator()(void* a) const noexcept { lo_address_free(static_cast<lo_address>(a)); }
  };
  struct BundleDeleter {
    void operator()(void* b) const noexcept { lo_bundle_free_recursive(static_cast<lo_bundle>(b)); }
  };

  std::unique_ptr<void, AddressDeleter> address_;
  std::string host_;
  std::uint16_t port_;
  std::uint64_t sent_ = 0;
  std::uint64_t failed_ = 0;
};

}  // namespace presentpostures::adapters
