#pragma once

/// Body model: a tree of bones with lengths and rest orientations, forward
/// kinematics, bone lengths from recorded positions, and the Kinect v2
/// skeleton definition.
///
/// Model (frames as in docs/conventions.md; world is the Kinect camera
/// space unless a session says otherwise):
/// - Bone b has a parent bone (none for the root), a length L_b >= 0 and a
///   rest (default) orientation world_q_bone_rest. In its own frame the bone
///   runs along local +y from its base to its tip.
/// - The base of a bone is the tip of its parent; the base of the root is
///   the root position. A joint is the tip of a bone, so joint j and bone j
///   share an index. This is the Kinect v2 convention: the orientation
///   reported at joint J is that of the bone parent(J) -> J. The Kinect root
///   (SpineBase) is a bone of length 0, so joint 0 sits at the root position.
/// - Forward kinematics (world orientations):
///     p_root_tip = root_position + world_q_root * (0, L_root, 0)
///     p_b        = p_parent(b)   + world_q_b    * (0, L_b, 0)
///   Parent-relative orientations compose down the tree:
///     world_q_b = world_q_parent(b) * parent_q_b,  world_q_root = parent_q_root.
/// - Bone indices are the caller's (the Kinect's follow JointType, where
///   SpineShoulder = 20 is the parent of Neck = 2); the skeleton keeps a
///   parents-first evaluation order so one pass computes every joint.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <presentpostures/error.hpp>
#include <presentpostures/quaternion.hpp>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace presentpostures {

/// Parent index of a root bone.
inline constexpr std::size_t no_parent = std::numeric_limits<std::size_t>::max();

template <class Scalar>
struct Bone {
  std::string name;
  std::size_t parent = no_parent;
  Scalar length = 0;  ///< metres, base to tip
  Quaternion<Scalar> world_q_bone_rest = Quaternion<Scalar>::Identity();
};

/// Why forward kinematics refused a pose (Skeleton::checked_joint_positions).
enum class PoseProblem : std::uint8_t {
  none,
  wrong_count,  ///< not one orientation per bone
  not_finite,   ///< a bone's quaternion has a NaN or infinite component
  zero,         ///< a bone's quaternion is zero (Kinect leaf joints, uninitialised data)
  not_unit,     ///< | |q| - 1 | > input_unit_norm_tolerance: not a rotation, scaled
};

inline const char* to_string(PoseProblem problem) {
  switch (problem) {
    case PoseProblem::none: return "none";
    case PoseProblem::wrong_count: return "not one orientation per bone";
    case PoseProblem::not_finite: return "NaN or infinite quaternion";
    case PoseProblem::zero: return "zero quaternion";
    case PoseProblem::not_unit: return "quaternion far from unit norm";
  }
  return "unknown";
}

/// The joint positions of a pose, or why there are none (problem, and the
/// first bone that has it).
template <class Scalar>
struct PoseResult {
  std::optional<std::vector<Eigen::Matrix<Scalar, 3, 1>>> positions;
  PoseProblem problem = PoseProblem::none;
  std::size_t bone = 0;  ///< the offending bone's index (problems other than wrong_count)

  explicit operator bool() const { return positions.has_value(); }
  std::string message() const {
    if (problem == PoseProblem::none) return {};
    if (problem == PoseProblem::wrong_count) return to_string(problem);
    return std::string("bone ") + std::to_string(bone) + ": " + to_string(problem);
  }
};

template <class Scalar>
class Skeleton {
 public:
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Orientations = std::vector<Quaternion<Scalar>>;
  using Positions = std::vector<Vector3>;

  Skeleton() = default;

  /// A skeleton from a whole bone table, indices as given. Preconditions:
  /// parents are no_parent or valid indices, the parent links have no
  /// cycle, names are unique, lengths >= 0, rest orientations unit.
  explicit Skeleton(std::vector<Bone<Scalar>> bones) {
    for (auto& b : bones) append_bone(std::move(b.name), b.parent, b.length, b.world_q_bone_rest);
    rebuild_order();
  }

  /// Appends a bone and returns its index. `parent` is no_parent for a root
  /// or the index of an existing bone.
  std::size_t add_bone(std::string name, std::size_t parent, Scalar length,
                       const Quaternion<Scalar>& world_q_bone_rest) {
    PRESENTPOSTURES_ASSERT(parent == no_parent || parent < bones_.size(),
                           "Skeleton::add_bone: the parent must be added first");
    append_bone(std::move(name), parent, length, world_q_bone_rest);
    order_.push_back(bones_.size() - 1);
    return bones_.size() - 1;
  }

  std::size_t size() const { return bones_.size(); }
  const Bone<Scalar>& bone(std::size_t index) const { return bones_.at(index); }
  const std::vector<Bone<Scalar>>& bones() const { return bones_; }

  std::optional<std::size_t> find(std::string_view name) const {
    for (std::size_t i = 0; i < bones_.size(); ++i)
      if (bones_[i].name == name) return i;
    return std::nullopt;
  }

  void set_length(std::size_t index, Scalar length) {
    PRESENTPOSTURES_ASSERT(std::isfinite(length) && length >= Scalar(0), "Skeleton::set_length: length >= 0");
    bones_.at(index).length = length;
  }
  void set_rest_orientation(std::size_t index, const Quaternion<Scalar>& world_q_bone_rest) {
    PRESENTPOSTURES_ASSERT(is_near_unit(world_q_bone_rest), "Skeleton::set_rest_orientation: must be unit");
    bones_.at(index).world_q_bone_rest = unit_within_tolerance(world_q_bone_rest);
  }

  std::vector<std::size_t> children(std::size_t index) const {
    std::vector<std::size_t> out;
    for (std::size_t i = 0; i < bones_.size(); ++i)
      if (bones_[i].parent == index) out.push_back(i);
    return out;
  }
  bool is_leaf(std::size_t index) const { return children(index).empty(); }

  /// True when `ancestor` lies on the path from `bone` to the root
  /// (a bone is its own ancestor).
  bool is_ancestor(std::size_t ancestor, std::size_t bone_index) const {
    for (std::size_t b = bone_index; b != no_parent; b = bones_.at(b).parent)
      if (b == ancestor) return true;
    return false;
  }

  /// The bones whose vectors sum from joint `anchor` to joint `tip`, from the
  /// anchor down: tip, parent(tip), ... up to but excluding `anchor`, in
  /// root-to-tip order. Precondition: anchor is an ancestor of tip.
  std::vector<std::size_t> chain(std::size_t anchor, std::size_t tip) const {
    PRESENTPOSTURES_ASSERT(is_ancestor(anchor, tip), "Skeleton::chain: anchor must be an ancestor of tip");
    std::vector<std::size_t> out;
    for (std::size_t b = tip; b != anchor; b = bones_[b].parent) out.push_back(b);
    std::reverse(out.begin(), out.end());
    return out;
  }

  /// world_q_bone * (0, L, 0): the bone's base-to-tip vector in the world.
  Vector3 bone_vector(std::size_t index, const Quaternion<Scalar>& world_q_bone) const {
    return world_q_bone * Vector3(Scalar(0), bones_.at(index).length, Scalar(0));
  }

  /// The rest pose: every bone at its rest orientation.
  Orientations rest_pose() const {
    Orientations out;
    out.reserve(bones_.size());
    for (const auto& b : bones_) out.push_back(b.world_q_bone_rest);
    return out;
  }

  /// Forward kinematics from world orientations (one unit quaternion per
  /// bone): the position of every joint (bone tip). "Unit" within
  /// input_unit_norm_tolerance (float data, 5-digit text); such quaternions
  /// are normalised first. Precondition: a pose check_pose accepts (use
  /// checked_joint_positions for data not validated before).
  Positions joint_positions(const Vector3& root_position, const Orientations& world_q_bone) const {
    PRESENTPOSTURES_ASSERT(world_q_bone.size() == bones_.size(),
                           "Skeleton::joint_positions: one orientation per bone");
    Positions out(bones_.size());
    for (const std::size_t b : order_) {
      PRESENTPOSTURES_ASSERT(
          is_near_unit(world_q_bone[b]),
          "Skeleton::joint_positions: orientations must be unit (zero, NaN or |q| off by > 1e-4)");
      const Vector3& base = bones_[b].parent == no_parent ? root_position : out[bones_[b].parent];
      out[b] = base + bone_vector(b, unit_within_tolerance(world_q_bone[b]));
    }
    return out;
  }

  /// What, if anything, joint_positions would refuse in this pose: the first
  /// bone (in index order) with a NaN, zero or far-from-unit quaternion.
  PoseResult<Scalar> check_pose(const Orientations& world_q_bone) const {
    PoseResult<Scalar> result;
    if (world_q_bone.size() != bones_.size()) {
      result.problem = PoseProblem::wrong_count;
      return result;
    }
    for (std::size_t b = 0; b < bones_.size(); ++b) {
      const QuaternionProblem problem = check_quaternion(world_q_bone[b]);
      if (problem == QuaternionProblem::none && is_near_unit(world_q_bone[b])) continue;
      result.bone = b;
      result.problem = problem == QuaternionProblem::not_finite ? PoseProblem::not_finite
                       : problem == QuaternionProblem::zero     ? PoseProblem::zero
                                                                : PoseProblem::not_unit;
      return result;
    }
    return result;
  }

  /// joint_positions for unvalidated data: the positions, or the refusal
  /// (an enum and the bone) instead of a failed precondition.
  PoseResult<Scalar> checked_joint_positions(const Vector3& root_position,
                                             const Orientations& world_q_bone) const {
    PoseResult<Scalar> result = check_pose(world_q_bone);
    if (result.problem == PoseProblem::none) result.positions = joint_positions(root_position, world_q_bone);
    return result;
  }

  /// Parent-relative orientations (parent_q_bone; the root's is its world
  /// orientation) to world orientations.
  Orientations world_from_relative(const Orientations& parent_q_bone) const {
    PRESENTPOSTURES_ASSERT(parent_q_bone.size() == bones_.size(),
                           "Skeleton::world_from_relative: one per bone");
    Orientations out(bones_.size());
    for (const std::size_t b : order_)
      out[b] = bones_[b].parent == no_parent ? parent_q_bone[b]
                                             : Quaternion<Scalar>(out[bones_[b].parent] * parent_q_bone[b]);
    return out;
  }

  /// World orientations to parent-relative ones (the inverse of world_from_relative).
  Orientations relative_from_world(const Orientations& world_q_bone) const {
    PRESENTPOSTURES_ASSERT(world_q_bone.size() == bones_.size(),
                           "Skeleton::relative_from_world: one per bone");
    Orientations out(bones_.size());
    for (std::size_t b = 0; b < bones_.size(); ++b)
      out[b] = bones_[b].parent == no_parent
                   ? world_q_bone[b]
                   : Quaternion<Scalar>(world_q_bone[bones_[b].parent].conjugate() * world_q_bone[b]);
    return out;
  }

  /// Forward kinematics from parent-relative orientations.
  Positions joint_positions_from_relative(const Vector3& root_position,
                                          const Orientations& parent_q_bone) const {
    return joint_positions(root_position, world_from_relative(parent_q_bone));
  }

  /// Position of joint `tip` by forward kinematics from joint `anchor`
  /// placed at `anchor_position`, using only the bones between them.
  /// `world_q_bone` holds one orientation per bone; only the chain's are read.
  Vector3 chain_position(std::size_t anchor, const Vector3& anchor_position, std::size_t tip,
                         const Orientations& world_q_bone) const {
    PRESENTPOSTURES_ASSERT(world_q_bone.size() == bones_.size(),
                           "Skeleton::chain_position: one orientation per bone");
    Vector3 position = anchor_position;
    for (const std::size_t b : chain(anchor, tip)) {
      PRESENTPOSTURES_ASSERT(
          is_near_unit(world_q_bone[b]),
          "Skeleton::chain_position: orientations must be unit (zero, NaN or |q| off by > 1e-4)");
      position += bone_vector(b, unit_within_tolerance(world_q_bone[b]));
    }
    return position;
  }

  /// Bone indices, every parent before its children.
  const std::vector<std::size_t>& evaluation_order() const { return order_; }

 private:
  void append_bone(std::string name, std::size_t parent, Scalar length,
                   const Quaternion<Scalar>& world_q_bone_rest) {
    PRESENTPOSTURES_ASSERT(std::isfinite(length) && length >= Scalar(0), "Skeleton: bone length >= 0");
    PRESENTPOSTURES_ASSERT(!find(name), "Skeleton: duplicate bone name");
    PRESENTPOSTURES_ASSERT(is_near_unit(world_q_bone_rest), "Skeleton: rest orientation must be unit");
    bones_.push_back({std::move(name), parent, length, unit_within_tolerance(world_q_bone_rest)});
  }

  void rebuild_order() {
    const std::size_t n = bones_.size();
    for (const auto& b : bones_)
      PRESENTPOSTURES_ASSERT(b.parent == no_parent || b.parent < n, "Skeleton: parent index out of range");
    order_.clear();
    std::vector<bool> placed(n, false);
    while (order_.size() < n) {
      const std::size_t before = order_.size();
      for (std::size_t b = 0; b < n; ++b) {
        if (placed[b] || (bones_[b].parent != no_parent && !placed[bones_[b].parent])) continue;
        placed[b] = true;
        order_.push_back(b);
      }
      PRESENTPOSTURES_ASSERT(order_.size() > before, "Skeleton: the parent links contain a cycle");
    }
  }

  std::vector<Bone<Scalar>> bones_;
  std::vector<std::size_t> order_;
};

using Skeletond = Skeleton<double>;
using Skeletonf = Skeleton<float>;
using Boned = Bone<double>;
using Bonef = Bone<float>;
using PoseResultd = PoseResult<double>;
using PoseResultf = PoseResult<float>;

// ---------------------------------------------------------------------------
// Bone lengths from recorded positions

/// Per bone: the estimated length (nullopt where no frame had both ends
/// usable, and always for root bones, whose base is not a joint) and how
/// many frames it came from.
template <class Scalar>
struct BoneLengthEstimate {
  std::vector<std::optional<Scalar>> length;
  std::vector<std::size_t> frame_count;
};

/// Robust bone lengths: for each non-root bone, the median over frames of
/// |p_tip - p_base| where both joints are usable. `frames[k][j]` is joint j's
/// position in frame k, nullopt where the caller does not trust it (for the
/// Kinect: not Tracked). The median ignores the occasional frame in which
/// the tracker misplaces one end; the mean would not.
template <class Scalar>
BoneLengthEstimate<Scalar> estimate_bone_lengths(
    const Skeleton<Scalar>& skeleton,
    const std::vector<std::vector<std::optional<Eigen::Matrix<Scalar, 3, 1>>>>& frames) {
  const std::size_t n = skeleton.size();
  BoneLengthEstimate<Scalar> estimate;
  estimate.length.assign(n, std::nullopt);
  estimate.frame_count.assign(n, 0);
  std::vector<Scalar> lengths;
  for (std::size_t b = 0; b < n; ++b) {
    const std::size_t parent = skeleton.bone(b).parent;
    if (parent == no_parent) continue;
    lengths.clear();
    for (const auto& frame : frames) {
      PRESENTPOSTURES_ASSERT(frame.size() == n, "estimate_bone_lengths: one position per joint per frame");
      if (frame[b] && frame[parent]) lengths.push_back((*frame[b] - *frame[parent]).norm());
    }
    estimate.frame_count[b] = lengths.size();
    if (lengths.empty()) continue;
    const std::size_t mid = lengths.size() / 2;
    std::nth_element(lengths.begin(), lengths.begin() + static_cast<std::ptrdiff_t>(mid), lengths.end());
    Scalar median = lengths[mid];
    if (lengths.size() % 2 == 0) {
      const Scalar below =
          *std::max_element(lengths.begin(), lengths.begin() + static_cast<std::ptrdiff_t>(mid));
      median = (median + below) / Scalar(2);
    }
    estimate.length[b] = median;
  }
  return estimate;
}

using BoneLengthEstimated = BoneLengthEstimate<double>;
using BoneLengthEstimatef = BoneLengthEstimate<float>;

/// Sets every bone length the estimate has; others keep their value.
template <class Scalar>
void apply_bone_lengths(Skeleton<Scalar>& skeleton, const BoneLengthEstimate<Scalar>& estimate) {
  PRESENTPOSTURES_ASSERT(estimate.length.size() == skeleton.size(),
                         "apply_bone_lengths: one length per bone");
  for (std::size_t b = 0; b < skeleton.size(); ++b)
    if (estimate.length[b]) skeleton.set_length(b, *estimate.length[b]);
}

// ---------------------------------------------------------------------------
// Kinect v2

namespace kinect_v2 {

inline constexpr std::size_t joint_count = 25;

/// The SDK's JointType, same names and values.
enum class JointType : std::uint8_t {
  SpineBase = 0,
  SpineMid = 1,
  Neck = 2,
  Head = 3,
  ShoulderLeft = 4,
  ElbowLeft = 5,
  WristLeft = 6,
  HandLeft = 7,
  ShoulderRight = 8,
  ElbowRight = 9,
  WristRight = 10,
  HandRight = 11,
  HipLeft = 12,
  KneeLeft = 13,
  AnkleLeft = 14,
  FootLeft = 15,
  HipRight = 16,
  KneeRight = 17,
  AnkleRight = 18,
  FootRight = 19,
  SpineShoulder = 20,
  HandTipLeft = 21,
  ThumbLeft = 22,
  HandTipRight = 23,
  ThumbRight = 24,
};

/// The SDK's TrackingState, same values.
enum class TrackingState : std::uint8_t { NotTracked = 0, Inferred = 1, Tracked = 2 };

constexpr std::size_t index(JointType joint) { return static_cast<std::size_t>(joint); }

inline constexpr std::array<const char*, joint_count> joint_names = {
    "SpineBase",     "SpineMid",    "Neck",      "Head",          "ShoulderLeft",
    "ElbowLeft",     "WristLeft",   "HandLeft",  "ShoulderRight", "ElbowRight",
    "WristRight",    "HandRight",   "HipLeft",   "KneeLeft",      "AnkleLeft",
    "FootLeft",      "HipRight",    "KneeRight", "AnkleRight",    "FootRight",
    "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight",  "ThumbRight"};

inline const char* name(JointType joint) { return joint_names[index(joint)]; }

/// The JointType with this SDK name ("WristRight"), or nullopt.
inline std::optional<JointType> joint_from_name(std::string_view text) {
  for (std::size_t i = 0; i < joint_count; ++i)
    if (text == joint_names[i]) return static_cast<JointType>(i);
  return std::nullopt;
}

/// Parent of each joint (the base of the bone that ends at it); SpineBase
/// is the root. Public tables disagree on the thumbs; here they hang off
/// the WRIST, as in the SDK's BodyBasics sample (it draws WristLeft ->
/// ThumbLeft) and the Azure Kinect joint hierarchy. The KERAAL recording
/// does not decide it: wrist-thumb 9.2 cm (median; median absolute deviation
/// 18% of it), hand-thumb 5.3 cm (19%), left side. Thumbs are leaves either
/// way, so the choice only changes which point their bone starts from.
inline constexpr std::array<std::size_t, joint_count> parents = {
    no_parent,                        // SpineBase
    index(JointType::SpineBase),      // SpineMid
    index(JointType::SpineShoulder),  // Neck
    index(JointType::Neck),           // Head
    index(JointType::SpineShoulder),  // ShoulderLeft
    index(JointType::ShoulderLeft),   // ElbowLeft
    index(JointType::ElbowLeft),      // WristLeft
    index(JointType::WristLeft),      // HandLeft
    index(JointType::SpineShoulder),  // ShoulderRight
    index(JointType::ShoulderRight),  // ElbowRight
    index(JointType::ElbowRight),     // WristRight
    index(JointType::WristRight),     // HandRight
    index(JointType::SpineBase),      // HipLeft
    index(JointType::HipLeft),        // KneeLeft
    index(JointType::KneeLeft),       // AnkleLeft
    index(JointType::AnkleLeft),      // FootLeft
    index(JointType::SpineBase),      // HipRight
    index(JointType::HipRight),       // KneeRight
    index(JointType::KneeRight),      // AnkleRight
    index(JointType::AnkleRight),     // FootRight
    index(JointType::SpineMid),       // SpineShoulder
    index(JointType::HandLeft),       // HandTipLeft
    index(JointType::WristLeft),      // ThumbLeft
    index(JointType::HandRight),      // HandTipRight
    index(JointType::WristRight),     // ThumbRight
};

/// Joints whose orientation the SDK leaves all zero (nothing below them to orient against).
inline bool is_leaf(JointType joint) {
  switch (joint) {
    case JointType::Head:
    case JointType::FootLeft:
    case JointType::FootRight:
    case JointType::HandTipLeft:
    case JointType::HandTipRight:
    case JointType::ThumbLeft:
    case JointType::ThumbRight: return true;
    default: return false;
  }
}

enum class Side : std::uint8_t { left, right };

inline JointType shoulder(Side side) {
  return side == Side::left ? JointType::ShoulderLeft : JointType::ShoulderRight;
}
inline JointType elbow(Side side) {
  return side == Side::left ? JointType::ElbowLeft : JointType::ElbowRight;
}
inline JointType wrist(Side side) {
  return side == Side::left ? JointType::WristLeft : JointType::WristRight;
}

/// The side of an arm or leg joint; nullopt for the spine and head.
inline std::optional<Side> side_of(JointType joint) {
  const std::string_view text = name(joint);
  if (text.size() > 4 && text.substr(text.size() - 4) == "Left") return Side::left;
  if (text.size() > 5 && text.substr(text.size() - 5) == "Right") return Side::right;
  return std::nullopt;
}

/// The Kinect v2 skeleton: 25 bones in JointType order, bone J running from
/// parent(J) to J along local +y, with a default T-pose and typical adult
/// lengths (replace them with estimate_bone_lengths for the person in view).
///
/// T-pose, presenter facing the sensor. Camera space: +x is the presenter's
/// right, +y up, +z from the sensor into the room (the presenter faces -z).
/// Bone frames follow the Kinect's own body frame, measured on the KERAAL
/// recording (test_skeleton checks it): the spine's local x points to the
/// presenter's LEFT and local z to the front, i.e. the torso frame is
/// body = 180 deg about y in camera space. In that body frame the left
/// shoulder girdle, hip and whole left arm are rotated -90 deg about z (+y
/// onto the presenter's left), the right side +90 deg, the legs 180 deg
/// about z (down), the feet another +90 deg about x (forward, towards the
/// sensor). Arm and leg twists continue their girdle bone's frame; watch
/// calibration (eq. 2) uses these rest orientations as q_bone,def.
template <class Scalar>
Skeleton<Scalar> skeleton() {
  using Q = Quaternion<Scalar>;
  using AngleAxis = Eigen::AngleAxis<Scalar>;
  using V = Eigen::Matrix<Scalar, 3, 1>;
  const Scalar half_pi = Scalar(1.570796326794896619231321691639751442L);
  const Q body(AngleAxis(Scalar(2) * half_pi, V::UnitY()));
  const Q up = body;
  const Q left(body * Q(AngleAxis(-half_pi, V::UnitZ())));
  const Q right(body * Q(AngleAxis(half_pi, V::UnitZ())));
  const Q down(body * Q(AngleAxis(Scalar(2) * half_pi, V::UnitZ())));
  const Q forward(down * Q(AngleAxis(half_pi, V::UnitX())));

  struct Row {
    Scalar length;
    Q rest;
  };
  // Typical lengths (m) of an adult about 1.75 m tall.
  const std::array<Row, joint_count> rows = {{
      {Scalar(0), up},          // SpineBase (root, length 0)
      {Scalar(0.30), up},       // SpineMid
      {Scalar(0.08), up},       // Neck
      {Scalar(0.12), up},       // Head
      {Scalar(0.17), left},     // ShoulderLeft
      {Scalar(0.28), left},     // ElbowLeft
      {Scalar(0.25), left},     // WristLeft
      {Scalar(0.08), left},     // HandLeft
      {Scalar(0.17), right},    // ShoulderRight
      {Scalar(0.28), right},    // ElbowRight
      {Scalar(0.25), right},    // WristRight
      {Scalar(0.08), right},    // HandRight
      {Scalar(0.08), left},     // HipLeft
      {Scalar(0.42), down},     // KneeLeft
      {Scalar(0.40), down},     // AnkleLeft
      {Scalar(0.12), forward},  // FootLeft
      {Scalar(0.08), right},    // HipRight
      {Scalar(0.42), down},     // KneeRight
      {Scalar(0.40), down},     // AnkleRight
      {Scalar(0.12), forward},  // FootRight
      {Scalar(0.22), up},       // SpineShoulder
      {Scalar(0.07), left},     // HandTipLeft
      {Scalar(0.09), left},     // ThumbLeft
      {Scalar(0.07), right},    // HandTipRight
      {Scalar(0.09), right},    // ThumbRight
  }};
  std::vector<Bone<Scalar>> bones;
  bones.reserve(joint_count);
  for (std::size_t j = 0; j < joint_count; ++j)
    bones.push_back({joint_names[j], parents[j], rows[j].length, rows[j].rest});
  return Skeleton<Scalar>(std::move(bones));
}

}  // namespace kinect_v2
}  // namespace presentpostures
