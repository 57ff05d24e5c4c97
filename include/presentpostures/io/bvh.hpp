#pragma once

/// BVH (Biovision hierarchy) output of a skeleton and its poses.
///
/// Layout written:
/// - One BVH joint per bone, named after the bone, placed at the bone's
///   BASE; its rotation channels turn that bone. For the Kinect skeleton
///   the BVH joint "ElbowRight" therefore sits at ShoulderRight and spans
///   the upper arm, exactly the bone whose orientation the Kinect reports at
///   ElbowRight. A child's OFFSET is its parent bone's rest vector; a bone
///   without children ends in an End Site at its own rest vector.
/// - ROOT: the root bone, OFFSET 0 0 0, channels `Xposition Yposition
///   Zposition Zrotation Yrotation Xrotation`; every other joint
///   `Zrotation Yrotation Xrotation`. Rotation order: the channels apply in
///   the order listed, R = Rz(z) * Ry(y) * Rx(x) (intrinsic), in degrees,
///   unwrapped frame to frame so no channel jumps by 360.
/// - Rest pose: the skeleton's rest orientations, with every joint frame
///   aligned with the world. A joint's rotation is parent-relative:
///   R_b = G_parent^-1 * G_b with G_b = world_q_bone_b * world_q_bone_rest_b^-1,
///   so forward kinematics over the channels gives back every joint position
///   and each bone's full orientation is G_b * world_q_bone_rest_b.
/// - Units and axes: metres, the skeleton's world frame (Kinect camera space:
///   +y up, right-handed). Blender's BVH importer with its defaults (scale
///   1.0, forward -Z, up Y) shows the body upright in metres; a presenter
///   facing the Kinect faces Blender's front view.
///
/// A BVH reader, the inverse of this writer, belongs in this header too.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <limits>
#include <ostream>
#include <presentpostures/error.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <vector>

namespace presentpostures::io {

/// Angles (z, y, x) in radians with R = Rz(z) * Ry(y) * Rx(x); y in
/// [-pi/2, pi/2], z and x in (-pi, pi]. At gimbal lock (|y| = pi/2) z is 0.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> zyx_angles(const Quaternion<Scalar>& q) {
  const Eigen::Matrix<Scalar, 3, 3> m = q.normalized().toRotationMatrix();
  const Scalar cos_y = std::hypot(m(0, 0), m(1, 0));
  const Scalar y = std::atan2(-m(2, 0), cos_y);
  if (cos_y > Scalar(16) * std::numeric_limits<Scalar>::epsilon())
    return {std::atan2(m(1, 0), m(0, 0)), y, std::atan2(m(2, 1), m(2, 2))};
  // Only z - x (y = +pi/2) or z + x (y = -pi/2) is determined.
  const Scalar x = y > 0 ? std::atan2(m(0, 1), m(1, 1)) : std::atan2(-m(0, 1), m(1, 1));
  return {Scalar(0), y, x};
}

/// The rotation Rz(z) * Ry(y) * Rx(x) (radians).
template <class Scalar>
Quaternion<Scalar> from_zyx_angles(const Eigen::Matrix<Scalar, 3, 1>& zyx) {
  using V = Eigen::Matrix<Scalar, 3, 1>;
  return Quaternion<Scalar>(Eigen::AngleAxis<Scalar>(zyx(0), V::UnitZ()) *
                            Eigen::AngleAxis<Scalar>(zyx(1), V::UnitY()) *
                            Eigen::AngleAxis<Scalar>(zyx(2), V::UnitX()));
}

/// Writes a BVH file frame by frame (streaming: memory does not grow with
/// the number of frames). The frame count goes into the header, so it is
/// given up front; finish() checks it. The writer borrows the stream and the
/// skeleton, which must outlive it.
template <class Scalar>
class BvhWriter {
 public:
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;

  /// Writes the HIERARCHY and the MOTION header. Preconditions: exactly one
  /// root bone; frame_time > 0.
  BvhWriter(std::ostream& out, const Skeleton<Scalar>& skeleton, std::size_t frame_count,
            Nanoseconds frame_time)
      : out_(out), skeleton_(skeleton), frame_count_(frame_count) {
    PRESENTPOSTURES_ASSERT(frame_time.count() > 0, "BvhWriter: frame_time must be positive");
    std::size_t roots = 0;
    for (std::size_t b = 0; b < skeleton.size(); ++b)
      if (skeleton.bone(b).parent == no_parent) {
        root_ = b;
        ++roots;
      }
    PRESENTPOSTURES_ASSERT(roots == 1, "BvhWriter: BVH needs exactly one root bone");
    for (std::size_t b = 0; b < skeleton.size(); ++b) children_.push_back(skeleton.children(b));
    out_ << "HIERARCHY\n";
    write_joint(root_, 0);
    out_ << "MOTION\nFrames: " << frame_count_
         << "\nFrame Time: " << number(static_cast<double>(frame_time.count()) * 1e-9) << "\n";
    previous_.assign(skeleton.size(), Vector3::Zero());
  }

  /// One frame: the root bone's base position (metres) and one unit world
  /// orientation per bone.
  void write_frame(const Vector3& root_position, const std::vector<Quaternion<Scalar>>& world_q_bone) {
    PRESENTPOSTURES_ASSERT(written_ < frame_count_, "BvhWriter::write_frame: more frames than announced");
    PRESENTPOSTURES_ASSERT(world_q_bone.size() == skeleton_.size(),
                           "BvhWriter::write_frame: one orientation per bone");
    global_.resize(skeleton_.size());
    for (std::size_t b = 0; b < skeleton_.size(); ++b)
      global_[b] = world_q_bone[b].normalized() * skeleton_.bone(b).world_q_bone_rest.conjugate();
    line_.clear();
    for (std::size_t i = 0; i < 3; ++i) append(root_position(static_cast<Eigen::Index>(i)));
    write_rotations(root_);
    line_.back() = '\n';
    out_ << line_;
    ++written_;
  }

  std::size_t frames_written() const { return written_; }

  /// Precondition: every announced frame was written. Flushes.
  void finish() {
    PRESENTPOSTURES_ASSERT(written_ == frame_count_, "BvhWriter::finish: fewer frames than announced");
    out_.flush();
  }

 private:
  static std::string number(double value) {
    char buffer[32];
    std::snprintf(buffer, sizeof buffer, "%.9g", value);
    return buffer;
  }

  void append(Scalar value) {
    line_ += number(static_cast<double>(value));
    line_ += ' ';
  }

  Vector3 rest_vector(std::size_t b) const {
    return skeleton_.bone_vector(b, skeleton_.bone(b).world_q_bone_rest);
  }

  void write_offset(const Vector3& offset, const std::string& indent) {
    out_ << indent << "OFFSET " << number(static_cast<double>(offset.x())) << ' '
         << number(static_cast<double>(offset.y())) << ' ' << number(static_cast<double>(offset.z())) << '\n';
  }

  void write_joint(std::size_t b, std::size_t depth) {
    const std::string indent(depth * 2, ' ');
    const std::string inner = indent + "  ";
    out_ << indent << (b == root_ ? "ROOT " : "JOINT ") << skeleton_.bone(b).name << '\n' << indent << "{\n";
    const std::size_t parent = skeleton_.bone(b).parent;
    write_offset(parent == no_parent ? Vector3::Zero() : rest_vector(parent), inner);
    out_ << inner
         << (b == root_ ? "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
                        : "CHANNELS 3 Zrotation Yrotation Xrotation\n");
    if (children_[b].empty()) {
      out_ << inner << "End Site\n" << inner << "{\n";
      write_offset(rest_vector(b), inner + "  ");
      out_ << inner << "}\n";
    }
    for (const std::size_t child : children_[b]) write_joint(child, depth + 1);
    out_ << indent << "}\n";
  }

  void write_rotations(std::size_t b) {
    const std::size_t parent = skeleton_.bone(b).parent;
    const Quaternion<Scalar> local =
        parent == no_parent ? global_[b] : Quaternion<Scalar>(global_[parent].conjugate() * global_[b]);
    Vector3 angles = zyx_angles(local) * (Scalar(180) / Scalar(3.141592653589793238462643383279502884L));
    if (written_ > 0)
      for (Eigen::Index i = 0; i < 3; ++i)
        angles(i) -= Scalar(360) * std::round((angles(i) - previous_[b](i)) / Scalar(360));
    previous_[b] = angles;
    for (Eigen::Index i = 0; i < 3; ++i) append(angles(i));
    for (const std::size_t child : children_[b]) write_rotations(child);
  }

  std::ostream& out_;
  const Skeleton<Scalar>& skeleton_;
  std::size_t frame_count_;
  std::size_t root_ = 0;
  std::size_t written_ = 0;
  std::vector<std::vector<std::size_t>> children_;
  std::vector<Quaternion<Scalar>> global_;
  std::vector<Vector3> previous_;
  std::string line_;
};

/// One pose for write_bvh.
template <class Scalar>
struct BvhPose {
  Eigen::Matrix<Scalar, 3, 1> root_position;
  std::vector<Quaternion<Scalar>> world_q_bone;
};

/// Writes a whole BVH file (see BvhWriter).
template <class Scalar>
void write_bvh(std::ostream& out, const Skeleton<Scalar>& skeleton, const std::vector<BvhPose<Scalar>>& poses,
               Nanoseconds frame_time) {
  BvhWriter<Scalar> writer(out, skeleton, poses.size(), frame_time);
  for (const auto& pose : poses) writer.write_frame(pose.root_position, pose.world_q_bone);
  writer.finish();
}

}  // namespace presentpostures::io
