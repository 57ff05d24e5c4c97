#pragma once

/// A presenter driven by a recorded BVH motion (io/bvh.hpp), retargeted
/// onto the Kinect v2 skeleton, so the simulated sensors see real human
/// movement. Made for the CMU skeleton (tests/data/cmu_79_32_chalkboard_writing.bvh:
/// Y up, first frame a T-pose, the right hand writing on a chalkboard).
///
/// Retargeting. Each Kinect joint is one point of the BVH body (a joint's
/// origin or an End Site), and each Kinect bone takes its frame from one
/// BVH joint whose rotation moves that segment:
///
///   Kinect joint   BVH point               frame from
///   SpineBase      Hips                    Hips
///   SpineMid       Spine                   LowerBack
///   SpineShoulder  Spine1                  Spine
///   Neck           Neck1                   Neck
///   Head           Head                    Neck1
///   ShoulderX      XArm                    XShoulder
///   ElbowX         XForeArm                XArm       (humeral rotation)
///   WristX         XHand                   XHand      (forearm twist, see below)
///   HandX          XHandIndex1             XFingerBase
///   HandTipX       End Site of XHandIndex1 XHandIndex1
///   ThumbX         End Site of XThumb      XThumb     (LThumb / RThumb)
///   HipX           XUpLeg                  XHipJoint  (LHipJoint / RHipJoint)
///   KneeX          XLeg                    XUpLeg
///   AnkleX         XFoot                   XLeg
///   FootX          XToeBase                XFoot
///
/// (X = Left / Right.) Every chosen point is rigidly attached to its Kinect
/// parent's point in the BVH, so the bone lengths (the frame-0 distances,
/// scaled) are constant and forward kinematics on the Kinect skeleton gives
/// the BVH points back exactly. Bone orientations: the BVH joint's global
/// rotation times a constant per-bone correction C_b, swung onto the bone
/// direction (kinect_v2::orientation_towards). C_b is fixed at frame 0 (the
/// T-pose): there the bone frame is the Kinect rest orientation turned by
/// world_q_rest_pose, swung onto the recorded T-pose's bone direction, so
/// the twist about each bone in later frames is the BVH's own. The forearm
/// (bone WristX) takes its frame from XHand: the CMU skeleton puts the
/// pronation at the wrist (a rotation of XHand about the forearm axis),
/// and a watch on the distal forearm turns with it; the swing onto the
/// forearm direction removes the wrist's flexion and keeps that twist.
///
/// Units and placement. The BVH is assumed Y up (CMU and most BVH files).
/// The scale takes the frame-0 height (Head's End Site above the lowest
/// foot point) to options.height_m. A yaw about +y turns the mean facing
/// over the motion (from the hips: left x up) towards the sensor (setting 1,
/// facing -z) or to world +x (setting 2, the sensor sees the left side and
/// the writing arm is on the far side). The mean hip position goes to
/// options.distance_m from the sensor along +z, the frame-0 floor to
/// options.floor_y.
///
/// Board: a vertical plane (chalkboards hang vertically) fitted to the
/// writing fingertip path (HandTip of the dominant right hand) over the
/// frames in which it is at least 80% as far in front of the hips as its
/// 95th percentile (this excludes the arm hanging and the pauses with the
/// hand lowered): the normal is the path's least horizontal spread,
/// towards the presenter; the plane lies at the path's 90th percentile
/// depth (the strokes touching the board; the chalk beyond the fingertip
/// is not modelled); board +y up, origin below the path's centroid. With setting 1 the board stands between
/// the presenter and the sensor; the simulated Kinect does not model the board occluding.
///
/// Timeline (seconds): 0 - 0.5 idle, 0.5 - 3.5 alignment (the watches lie
/// aligned with the board), 3.5 - 6.5 put_on, 6.5 - 9.5 default pose; the
/// body holds the frame-0 T-pose throughout. From 9.5 s (an idle phase) a
/// 1 s smooth blend from the T-pose to frame 1 (the CMU T-pose is a
/// separate calibration frame: frame 1 has the arms down), then frames 1 to
/// N-1 at the file's frame time (slerp between frames for the bone
/// orientations, lerp for the root), then 0.5 s holding the last frame.
/// The motion has no board pattern (pattern() is nullptr), so a replay
/// prints no Table I.

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/io/bvh.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/sim/presenter.hpp>
#include <string>
#include <vector>

namespace presentpostures::sim {

struct BvhPresenterOptions {
  int setting = 1;          ///< 1: facing the sensor, 2: the sensor sees the left side
  double height_m = 1.85;   ///< body height the frame-0 T-pose is scaled to
  double distance_m = 2.5;  ///< mean hip position's distance from the sensor (along +z)
  double floor_y = -1.0;    ///< the sensor stands 1 m above the floor
};

namespace detail {

/// Where a Kinect joint comes from in a CMU-named BVH (see the table above).
struct BvhSource {
  const char* point;  ///< BVH joint whose origin (or End Site) is the Kinect joint
  bool end_site;      ///< the point is that joint's End Site
  const char* frame;  ///< BVH joint whose global rotation orients the Kinect bone
};

inline const std::array<BvhSource, kinect_v2::joint_count>& cmu_sources() {
  static const std::array<BvhSource, kinect_v2::joint_count> table = {{
      {"Hips", false, "Hips"},                        // SpineBase
      {"Spine", false, "LowerBack"},                  // SpineMid
      {"Neck1", false, "Neck"},                       // Neck
      {"Head", false, "Neck1"},                       // Head
      {"LeftArm", false, "LeftShoulder"},             // ShoulderLeft
      {"LeftForeArm", false, "LeftArm"},              // ElbowLeft
      {"LeftHand", false, "LeftHand"},                // WristLeft
      {"LeftHandIndex1", false, "LeftFingerBase"},    // HandLeft
      {"RightArm", false, "RightShoulder"},           // ShoulderRight
      {"RightForeArm", false, "RightArm"},            // ElbowRight
      {"RightHand", false, "RightHand"},              // WristRight
      {"RightHandIndex1", false, "RightFingerBase"},  // HandRight
      {"LeftUpLeg", false, "LHipJoint"},              // HipLeft
      {"LeftLeg", false, "LeftUpLeg"},                // KneeLeft
      {"LeftFoot", false, "LeftLeg"},                 // AnkleLeft
      {"LeftToeBase", false, "LeftFoot"},             // FootLeft
      {"RightUpLeg", false, "RHipJoint"},             // HipRight
      {"RightLeg", false, "RightUpLeg"},              // KneeRight
      {"RightFoot", false, "RightLeg"},               // AnkleRight
      {"RightToeBase", false, "RightFoot"},           // FootRight
      {"Spine1", false, "Spine"},                     // SpineShoulder
      {"LeftHandIndex1", true, "LeftHandIndex1"},     // HandTipLeft
      {"LThumb", true, "LThumb"},                     // ThumbLeft
      {"RightHandIndex1", true, "RightHandIndex1"},   // HandTipRight
      {"RThumb", true, "RThumb"},                     // ThumbRight
  }};
  return table;
}

}  // namespace detail

class BvhPresenter final : public Presenter {
 public:
  /// Retargets `motion` (CMU joint names, Y up, frame 0 a T-pose). Throws
  /// InputError (naming `source`) when a needed joint or End Site is
  /// missing, the motion has no frames, or the T-pose has no height.
  BvhPresenter(const io::BvhMotion<double>& motion, const BvhPresenterOptions& options,
               const std::string& source = "BVH")
      : options_(options), skeleton_(kinect_v2::skeleton<double>()) {
    PRESENTPOSTURES_ASSERT(options.setting == 1 || options.setting == 2, "setting must be 1 or 2");
    PRESENTPOSTURES_ASSERT(options.height_m > 0 && options.distance_m > 0,
                           "height and distance must be positive");
    const auto fail = [&](const std::string& problem) {
      throw InputError({source, std::nullopt, std::nullopt, std::nullopt}, problem);
    };
    if (motion.frame_count == 0) fail("the BVH motion has no frames");
    frame_time_s_ = motion.frame_time_s;
    const auto& sources = detail::cmu_sources();
    std::array<std::size_t, kinect_v2::joint_count> point{}, frame{};
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      const auto p = motion.find(sources[j].point);
      const auto f = motion.find(sources[j].frame);
      if (!p || !f)
        fail(std::string("the BVH has no joint '") + (p ? sources[j].frame : sources[j].point) +
             "' (retargeting needs the CMU skeleton's joint names)");
      if (sources[j].end_site && !motion.joints[*p].end_site)
        fail(std::string("the BVH joint '") + sources[j].point + "' has no End Site");
      point[j] = *p;
      frame[j] = *f;
    }
    const auto head = motion.find("Head");
    if (!motion.joints[*head].end_site) fail("the BVH joint 'Head' has no End Site (needed for the height)");

    // Frame-0 geometry in file units: height, facing, floor.
    std::vector<io::BvhFramePose<double>> poses;
    poses.reserve(motion.frame_count);
    for (std::size_t f = 0; f < motion.frame_count; ++f) poses.push_back(motion.pose(f));
    const auto& first = poses.front();
    double lowest = std::numeric_limits<double>::infinity();
    for (std::size_t j = 0; j < motion.joints.size(); ++j) {
      lowest = std::min(lowest, first.position[j].y());
      if (first.end_site[j]) lowest = std::min(lowest, first.end_site[j]->y());
    }
    const double height_units = first.end_site[*head]->y() - lowest;
    if (!(height_units > 0))
      fail("the BVH's first frame has no height (Head's End Site is not above the feet)");
    scale_ = options.height_m / height_units;

    const auto at = [&](const io::BvhFramePose<double>& pose, std::size_t j) -> Vector3 {
      return sources[j].end_site ? *pose.end_site[point[j]] : pose.position[point[j]];
    };
    const std::size_t hip_left = kinect_v2::index(JointType::HipLeft),
                      hip_right = kinect_v2::index(JointType::HipRight);
    const auto facing_of = [&](const io::BvhFramePose<double>& pose) {
      Vector3 f = (at(pose, hip_left) - at(pose, hip_right)).cross(Vector3::UnitY());
      f.y() = 0;
      return f.norm() > 0 ? Vector3(f.normalized()) : Vector3(Vector3::UnitZ());
    };
    Vector3 facing_sum = Vector3::Zero(), hips_sum = Vector3::Zero();
    for (const auto& pose : poses) {
      facing_sum += facing_of(pose);
      hips_sum += pose.position[point[0]];
    }
    const Vector3 mean_facing =
        facing_sum.norm() > 0 ? Vector3(facing_sum.normalized()) : Vector3(Vector3::UnitZ());
    const Vector3 wanted = options.setting == 1 ? Vector3(0, 0, -1) : Vector3(1, 0, 0);
    world_q_file_ = rotation_between(mean_facing, wanted).normalized();
    const Vector3 mean_hips = hips_sum / static_cast<double>(poses.size());
    Vector3 anchor = mean_hips;
    anchor.y() = lowest;
    place_ = Vector3(0, options.floor_y, options.distance_m);
    anchor_ = anchor;

    // The default pose: the rest pose yawed onto frame 0's facing.
    const Vector3 facing0 = world_q_file_ * facing_of(first);
    world_q_rest_pose_ = rotation_between(Vector3(0, 0, -1), facing0).normalized();

    // Bone lengths (frame 0, scaled) and the constant frame corrections.
    std::array<Vector3, kinect_v2::joint_count> p0{};
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) p0[j] = to_world(at(first, j));
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      const std::size_t parent = kinect_v2::parents[j];
      const Vector3 d = parent == no_parent ? Vector3::Zero() : Vector3(p0[j] - p0[parent]);
      skeleton_.set_length(j, d.norm());
      const Quaterniond target = kinect_v2::orientation_towards(
          Quaterniond(world_q_rest_pose_ * skeleton_.bone(j).world_q_bone_rest), d);
      correction_[j] =
          Quaterniond((world_q_file_ * first.world_q_joint[frame[j]]).conjugate() * target).normalized();
    }

    // Every frame on the Kinect skeleton.
    frames_.reserve(poses.size());
    roots_.reserve(poses.size());
    std::vector<Vector3> writing;
    std::vector<double> reach;
    const std::size_t tip = kinect_v2::index(JointType::HandTipRight);
    for (const auto& pose : poses) {
      std::array<Vector3, kinect_v2::joint_count> p{};
      for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) p[j] = to_world(at(pose, j));
      std::vector<Quaterniond> world_q_bone(kinect_v2::joint_count);
      for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
        const std::size_t parent = kinect_v2::parents[j];
        const Quaterniond reference(
            (world_q_file_ * pose.world_q_joint[frame[j]] * correction_[j]).normalized());
        world_q_bone[j] = parent == no_parent
                              ? reference
                              : kinect_v2::orientation_towards(reference, Vector3(p[j] - p[parent]));
      }
      frames_.push_back(std::move(world_q_bone));
      roots_.push_back(p[0]);
      writing.push_back(p[tip]);
      const Vector3 facing = world_q_file_ * facing_of(pose);
      reach.push_back((p[tip] - p[0]).dot(facing));
    }
    fit_board(writing, reach, fail);
    build_timeline(
        motion.frame_count > 1 ? blend_s + static_cast<double>(motion.frame_count - 2) * frame_time_s_ : 0.0);
  }

  const Skeleton<double>& skeleton() const override { return skeleton_; }
  const BoardPlacement<double>& board() const override { return placement_; }
  const BoardPattern<double>* pattern() const override { return nullptr; }
  const std::vector<Phase>& phases() const override { return phases_; }
  double duration_s() const override { return phases_.back().end_s; }
  kinect_v2::Side dominant() const override { return kinect_v2::Side::right; }
  double height_m() const override { return options_.height_m; }
  Quaterniond world_q_rest_pose() const override { return world_q_rest_pose_; }

  /// Start of the recorded motion (seconds since the session start).
  double motion_begin_s() const { return motion_begin_s_; }
  /// Metres per BVH unit.
  double scale() const { return scale_; }
  /// The board fit: frames used and RMS distance of their fingertip points from the plane (m).
  std::size_t board_frames() const { return board_frames_; }
  double board_rms_m() const { return board_rms_m_; }

  /// A BVH point (file units and frame) in the world.
  Vector3 to_world(const Vector3& file_p) const {
    return scale_ * (world_q_file_ * (file_p - anchor_)) + place_;
  }

  /// The body at recorded frame f exactly (f < frame count).
  BodyPose frame_pose(std::size_t f) const { return evaluate(roots_.at(f), frames_.at(f)); }

  /// Session time (seconds) of recorded frame f >= 1 (frame 0 is the T-pose before the blend).
  double frame_time(std::size_t f) const {
    return motion_begin_s_ + blend_s + static_cast<double>(f - 1) * frame_time_s_;
  }

  BodyPose pose(double t) const override {
    const double since = t - motion_begin_s_;
    if (!(since > 0) || frames_.size() == 1) return frame_pose(0);
    if (since < blend_s) return mix(0, 1, detail::smoothstep(since / blend_s));
    const double s = 1 + (since - blend_s) / frame_time_s_;
    const std::size_t last = frames_.size() - 1;
    if (s >= static_cast<double>(last)) return frame_pose(last);
    const auto f = static_cast<std::size_t>(s);
    return mix(f, f + 1, s - static_cast<double>(f));
  }

 private:
  /// From the T-pose to the first moving frame (the CMU T-pose frame is a
  /// separate calibration pose, not continuous with frame 1).
  static constexpr double blend_s = 1.0;

  /// Recorded frames a and b mixed at u in [0, 1]: slerp per bone, lerp for the root.
  BodyPose mix(std::size_t a, std::size_t b, double u) const {
    std::vector<Quaterniond> world_q_bone(kinect_v2::joint_count);
    for (std::size_t j = 0; j < world_q_bone.size(); ++j)
      world_q_bone[j] = slerp(frames_[a][j], frames_[b][j], u);
    return evaluate((1 - u) * roots_[a] + u * roots_[b], world_q_bone);
  }

  BodyPose evaluate(const Vector3& root, const std::vector<Quaterniond>& world_q_bone) const {
    return detail::evaluate_pose(skeleton_, root, world_q_bone);
  }

  /// The vertical plane fitted to the fingertip path while writing (see
  /// the header comment), through the path's 90th percentile depth.
  template <class Fail>
  void fit_board(const std::vector<Vector3>& tip, const std::vector<double>& reach, const Fail& fail) {
    std::vector<double> sorted = reach;
    const auto k = static_cast<std::ptrdiff_t>(0.95 * static_cast<double>(sorted.size() - 1));
    std::nth_element(sorted.begin(), sorted.begin() + k, sorted.end());
    const double threshold = 0.8 * sorted[static_cast<std::size_t>(k)];
    std::vector<Vector3> path;
    for (std::size_t f = 0; f < tip.size(); ++f)
      if (reach[f] >= threshold && reach[f] > 0) path.push_back(tip[f]);
    if (path.size() < 3) fail("the right hand never reaches forward in the BVH (no board to fit)");
    Vector3 centroid = Vector3::Zero();
    for (const auto& p : path) centroid += p;
    centroid /= static_cast<double>(path.size());
    // Horizontal scatter: the board normal is its least-spread direction.
    Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
    for (const auto& p : path) {
      const Eigen::Vector2d r(p.x() - centroid.x(), p.z() - centroid.z());
      scatter += r * r.transpose();
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver;
    solver.computeDirect(scatter);  // closed form for 2x2: exact enough, and cheap to compile
    const Eigen::Vector2d n2 = solver.eigenvectors().col(0);
    Vector3 normal(n2.x(), 0, n2.y());
    if (!(normal.norm() > 0.5) || !(solver.eigenvalues()(1) > 0))
      fail("the right hand's path in the BVH does not span a board");
    normal.normalize();
    Vector3 into_room = roots_.front() - centroid;
    into_room.y() = 0;
    if (normal.dot(into_room) < 0) normal = -normal;
    // The board surface: the path's deepest decile lies on it (depth against the normal).
    std::vector<double> depth;
    for (const auto& p : path) depth.push_back(-normal.dot(p - centroid));
    const auto d90 = static_cast<std::ptrdiff_t>(0.9 * static_cast<double>(depth.size() - 1));
    std::nth_element(depth.begin(), depth.begin() + d90, depth.end());
    const Vector3 on_board = centroid - depth[static_cast<std::size_t>(d90)] * normal;
    double sum_squares = 0;
    for (const auto& p : path) sum_squares += std::pow(normal.dot(p - on_board), 2);
    const auto placement = board_placement_on_plane(Plane<double>{on_board, normal},
                                                    Vector3(Vector3::UnitY()), into_room, on_board);
    if (!placement) fail("no board placement for the right hand's path");
    placement_ = *placement;
    board_frames_ = path.size();
    board_rms_m_ = std::sqrt(sum_squares / static_cast<double>(path.size()));
  }

  void build_timeline(double motion_length_s) {
    double t = 0;
    const auto add = [&](PhaseKind kind, double length) {
      Phase p;
      p.kind = kind;
      p.begin_s = t;
      p.end_s = t + length;
      t = p.end_s;
      phases_.push_back(p);
    };
    add(PhaseKind::idle, 0.5);
    add(PhaseKind::alignment, 3.0);
    add(PhaseKind::put_on, 3.0);
    add(PhaseKind::default_pose, 3.0);
    motion_begin_s_ = t;
    add(PhaseKind::idle, motion_length_s);
    add(PhaseKind::idle, 0.5);
  }

  BvhPresenterOptions options_;
  Skeleton<double> skeleton_;
  BoardPlacement<double> placement_;
  std::vector<Phase> phases_;
  std::vector<std::vector<Quaterniond>> frames_;
  std::vector<Vector3> roots_;
  std::array<Quaterniond, kinect_v2::joint_count> correction_{};
  Quaterniond world_q_file_ = Quaterniond::Identity();
  Quaterniond world_q_rest_pose_ = Quaterniond::Identity();
  Vector3 anchor_ = Vector3::Zero(), place_ = Vector3::Zero();
  double scale_ = 1, frame_time_s_ = 1, motion_begin_s_ = 0;
  std::size_t board_frames_ = 0;
  double board_rms_m_ = 0;
};

}  // namespace presentpostures::sim
