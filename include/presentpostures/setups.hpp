#pragma once

/// The paper's setups (Sec. IV): which sensor drives which bone, and the
/// wrist trace they produce.
///
/// - K:   every bone from the Kinect.
/// - K W: the dominant forearm (bone elbow -> wrist, Kinect joint Wrist*)
///        from the wrist watch, the rest from the Kinect.
/// - K W A: also the dominant upper arm (shoulder -> elbow, joint Elbow*)
///        from the upper-arm watch.
///
/// Per frame the caller (the replay) supplies, for each orientation source,
/// the resampled world_q_bone of every bone that source drives (a SetupFrame),
/// plus the Kinect-reported joint positions. A per-bone source table (from
/// bone_sources(), or any table, possibly changing frame by frame: a fused
/// setup picks per frame) says which orientation each bone takes.
///
/// The trace of joint T (the dominant wrist): forward kinematics down the
/// chain to T, anchored at the Kinect-reported position of the joint at the
/// top of the first (closest to the root) watch-driven bone of that chain
/// (K W: the elbow; K W A: the shoulder). Where no bone of the chain is
/// watch-driven (K), the trace is either
///   - KinectTraceMode::forward_kinematics: the same chain from the
///     Kinect orientations and the estimated bone lengths, anchored at
///     TraceOptions::kinect_fk_anchor (default the dominant shoulder, so K
///     and K W A use the same chain and differ only in the sources). This
///     is what the paper's K numbers correspond to: its tool fed every
///     Kinect joint to the body model as a virtual IMU and ignored the
///     Kinect positions, so its wrist came from forward kinematics; or
///   - KinectTraceMode::reported: the Kinect's own wrist position.

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/skeleton.hpp>
#include <string_view>
#include <utility>
#include <vector>

namespace presentpostures {

/// Where a bone's orientation comes from.
enum class OrientationSource : std::uint8_t {
  kinect = 0,       ///< the Kinect joint's orientation (its virtual IMU stream)
  wrist_watch = 1,  ///< the calibrated watch on the dominant wrist (eq. 1)
  arm_watch = 2,    ///< the calibrated watch on the dominant upper arm (eq. 1)
};
inline constexpr std::size_t orientation_source_count = 3;

inline const char* to_string(OrientationSource source) {
  switch (source) {
    case OrientationSource::kinect: return "kinect";
    case OrientationSource::wrist_watch: return "wrist_watch";
    case OrientationSource::arm_watch: return "arm_watch";
  }
  return "unknown";
}

/// The paper's three setups, and the fused one of fusion.hpp (beyond the
/// paper; its per-bone choice changes frame by frame, so its nominal source
/// table is K W A's, the bones a watch may drive).
enum class Setup : std::uint8_t { K, KW, KWA, fused };

inline const char* to_string(Setup setup) {
  switch (setup) {
    case Setup::K: return "K";
    case Setup::KW: return "KW";
    case Setup::KWA: return "KWA";
    case Setup::fused: return "fused";
  }
  return "unknown";
}

/// "K", "KW", "KWA" or "fused" (as on the command line), or nullopt.
inline std::optional<Setup> setup_from_string(std::string_view text) {
  if (text == "K") return Setup::K;
  if (text == "KW") return Setup::KW;
  if (text == "KWA") return Setup::KWA;
  if (text == "fused") return Setup::fused;
  return std::nullopt;
}

/// The per-bone source table of `setup` on the Kinect skeleton (JointType
/// order) for a presenter whose dominant hand is on `dominant`.
inline std::vector<OrientationSource> bone_sources(Setup setup, kinect_v2::Side dominant) {
  std::vector<OrientationSource> sources(kinect_v2::joint_count, OrientationSource::kinect);
  if (setup == Setup::KW || setup == Setup::KWA || setup == Setup::fused)
    sources[kinect_v2::index(kinect_v2::wrist(dominant))] = OrientationSource::wrist_watch;
  if (setup == Setup::KWA || setup == Setup::fused)
    sources[kinect_v2::index(kinect_v2::elbow(dominant))] = OrientationSource::arm_watch;
  return sources;
}

/// One frame of the common grid, as the body model consumes it.
template <class Scalar>
struct SetupFrame {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  /// world_q_bone[source][bone]: unit orientation of `bone` from `source`
  /// in this frame; nullopt where that source has no valid value (it does
  /// not drive the bone, a gap, a leaf joint, an invalid frame).
  std::array<std::vector<std::optional<Quaternion<Scalar>>>, orientation_source_count> world_q_bone;
  /// Kinect-reported joint positions (world, metres); nullopt where not usable.
  std::vector<std::optional<Vector3>> kinect_position;

  /// A frame for `bone_count` bones with nothing set.
  explicit SetupFrame(std::size_t bone_count = kinect_v2::joint_count) : kinect_position(bone_count) {
    for (auto& per_source : world_q_bone) per_source.assign(bone_count, std::nullopt);
  }

  std::size_t bone_count() const { return kinect_position.size(); }

  std::optional<Quaternion<Scalar>>& orientation(OrientationSource source, std::size_t bone) {
    return world_q_bone[static_cast<std::size_t>(source)].at(bone);
  }
  const std::optional<Quaternion<Scalar>>& orientation(OrientationSource source, std::size_t bone) const {
    return world_q_bone[static_cast<std::size_t>(source)].at(bone);
  }
};

/// Per bone, the orientation its source gives in `frame` (nullopt where it has none).
template <class Scalar>
std::vector<std::optional<Quaternion<Scalar>>> resolve_orientations(
    const std::vector<OrientationSource>& sources, const SetupFrame<Scalar>& frame) {
  PRESENTPOSTURES_ASSERT(sources.size() == frame.bone_count(), "resolve_orientations: one source per bone");
  std::vector<std::optional<Quaternion<Scalar>>> out(sources.size());
  for (std::size_t b = 0; b < sources.size(); ++b) out[b] = frame.orientation(sources[b], b);
  return out;
}

enum class KinectTraceMode : std::uint8_t { forward_kinematics, reported };

struct TraceOptions {
  KinectTraceMode kinect_mode = KinectTraceMode::forward_kinematics;
  /// Anchor joint of the Kinect-only chain (forward_kinematics mode).
  std::size_t kinect_fk_anchor = kinect_v2::index(kinect_v2::JointType::ShoulderRight);
};

/// Why a frame has no trace point.
enum class TraceProblem : std::uint8_t {
  none,
  anchor_position_missing,  ///< the anchor joint's (or, in reported mode, the joint's) Kinect position
  orientation_missing,      ///< a chain bone's source had no orientation (see TracePoint::bone)
};

template <class Scalar>
struct TracePoint {
  std::optional<Eigen::Matrix<Scalar, 3, 1>> position;  ///< world, metres
  std::size_t anchor = no_parent;                       ///< the joint the chain started from
  TraceProblem problem = TraceProblem::none;
  std::size_t bone = no_parent;  ///< the bone whose orientation was missing
};

/// The root-most bone on the path from `traced` to the root whose source
/// is not the Kinect (the first watch-driven bone), or nullopt.
/// Precondition: the root bone is Kinect-driven (its base is not a joint).
template <class Scalar>
std::optional<std::size_t> first_watch_bone(const Skeleton<Scalar>& skeleton,
                                            const std::vector<OrientationSource>& sources,
                                            std::size_t traced) {
  PRESENTPOSTURES_ASSERT(sources.size() == skeleton.size(), "first_watch_bone: one source per bone");
  std::optional<std::size_t> first;
  for (std::size_t b = traced; b != no_parent; b = skeleton.bone(b).parent)
    if (sources[b] != OrientationSource::kinect) first = b;
  PRESENTPOSTURES_ASSERT(!first || skeleton.bone(*first).parent != no_parent,
                         "first_watch_bone: the root bone cannot be watch-driven");
  return first;
}

/// One trace point of joint `traced` in `frame` (see the header comment).
/// Precondition: in forward-kinematics mode, options.kinect_fk_anchor is an
/// ancestor of `traced`.
template <class Scalar>
TracePoint<Scalar> trace_joint(const Skeleton<Scalar>& skeleton,
                               const std::vector<OrientationSource>& sources, const SetupFrame<Scalar>& frame,
                               std::size_t traced, const TraceOptions& options = {}) {
  PRESENTPOSTURES_ASSERT(frame.bone_count() == skeleton.size(),
                         "trace_joint: frame and skeleton differ in size");
  TracePoint<Scalar> point;
  const auto watch_bone = first_watch_bone(skeleton, sources, traced);
  if (!watch_bone && options.kinect_mode == KinectTraceMode::reported) {
    point.anchor = traced;
    if (!frame.kinect_position[traced]) {
      point.problem = TraceProblem::anchor_position_missing;
      return point;
    }
    point.position = *frame.kinect_position[traced];
    return point;
  }
  point.anchor = watch_bone ? skeleton.bone(*watch_bone).parent : options.kinect_fk_anchor;
  if (!frame.kinect_position[point.anchor]) {
    point.problem = TraceProblem::anchor_position_missing;
    return point;
  }
  Eigen::Matrix<Scalar, 3, 1> position = *frame.kinect_position[point.anchor];
  for (const std::size_t b : skeleton.chain(point.anchor, traced)) {
    const auto& world_q_bone = frame.orientation(sources[b], b);
    if (!world_q_bone) {
      point.problem = TraceProblem::orientation_missing;
      point.bone = b;
      return point;
    }
    position += skeleton.bone_vector(b, *world_q_bone);
  }
  point.position = position;
  return point;
}

/// A configured setup on the Kinect skeleton: the paper's K / K W / K W A
/// for a left- or right-handed presenter, tracing the dominant wrist.
template <class Scalar>
class SetupModel {
 public:
  SetupModel(Skeleton<Scalar> skeleton, Setup setup, kinect_v2::Side dominant,
             KinectTraceMode kinect_mode = KinectTraceMode::forward_kinematics)
      : skeleton_(std::move(skeleton)), setup_(setup), sources_(bone_sources(setup, dominant)) {
    PRESENTPOSTURES_ASSERT(skeleton_.size() == kinect_v2::joint_count,
                           "SetupModel: needs the Kinect skeleton");
    traced_ = kinect_v2::index(kinect_v2::wrist(dominant));
    options_.kinect_mode = kinect_mode;
    options_.kinect_fk_anchor = kinect_v2::index(kinect_v2::shoulder(dominant));
  }

  const Skeleton<Scalar>& skeleton() const { return skeleton_; }
  Setup setup() const { return setup_; }
  const std::vector<OrientationSource>& sources() const { return sources_; }
  std::size_t traced_joint() const { return traced_; }
  const TraceOptions& options() const { return options_; }

  /// The joint the wrist chain starts from (K W: elbow, K W A: shoulder,
  /// K: the shoulder in forward-kinematics mode, the wrist itself in reported mode).
  std::size_t anchor_joint() const {
    const auto watch_bone = first_watch_bone(skeleton_, sources_, traced_);
    if (watch_bone) return skeleton_.bone(*watch_bone).parent;
    return options_.kinect_mode == KinectTraceMode::reported ? traced_ : options_.kinect_fk_anchor;
  }

  TracePoint<Scalar> trace(const SetupFrame<Scalar>& frame) const {
    return trace_joint(skeleton_, sources_, frame, traced_, options_);
  }

  /// Per bone, the orientation this setup takes from `frame`.
  std::vector<std::optional<Quaternion<Scalar>>> orientations(const SetupFrame<Scalar>& frame) const {
    return resolve_orientations(sources_, frame);
  }

 private:
  Skeleton<Scalar> skeleton_;
  Setup setup_;
  std::vector<OrientationSource> sources_;
  std::size_t traced_ = 0;
  TraceOptions options_;
};

using SetupModeld = SetupModel<double>;
using SetupModelf = SetupModel<float>;

using SetupFramed = SetupFrame<double>;
using SetupFramef = SetupFrame<float>;
using TracePointd = TracePoint<double>;
using TracePointf = TracePoint<float>;

}  // namespace presentpostures
