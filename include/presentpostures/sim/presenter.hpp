#pragma once

/// The simulated presenter: a Kinect v2 body that calibrates two watches and
/// traces the paper's board pattern with the dominant hand (Sec. IV).
///
/// World frame: Kinect camera space (metres; +y up, +z from the sensor into
/// the room, +x the left of the sensor, i.e. the right of a person facing
/// it). The board stands to the side of the sensor: its plane is x = 0.6 m,
/// its normal (into the room) is world -x and board +x runs along world +z,
/// away from the sensor. Setting 1: the presenter faces the sensor and
/// reaches sideways to the board (the arm stays in view). Setting 2: the
/// presenter faces the board, so the sensor sees the body from the left and
/// the right arm is behind the torso (self-occlusion).
///
/// Timeline (seconds from the session start):
///   0.5 - 3.5  alignment pose: the watches lie aligned with the board axes
///              (paper: sensor +x to the board's +x, +z up, +y into the board)
///   3.5 - 6.5  the watches are strapped on (wrist and upper arm)
///   6.5 - 9.5  default pose: T-pose facing the board (skeleton rest pose)
///   9.5 -      `rounds` rounds of large rectangle, large circle, small
///              rectangle, small circle at a constant pen speed, the pen
///              lifted between shapes, the presenter stepping along the board.
/// Each phase starts with a smooth 0.7 s blend from the previous pose.

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <presentpostures/calibration.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/sim/random.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/time.hpp>
#include <vector>

namespace presentpostures::sim {

using Vector2 = Eigen::Vector2d;
using Vector3 = Eigen::Vector3d;
using kinect_v2::JointType;

/// One instant of the body: bone orientations, root and joint positions (world).
struct BodyPose {
  std::array<Quaterniond, kinect_v2::joint_count> world_q_bone;
  std::array<Vector3, kinect_v2::joint_count> position;
};

enum class PhaseKind { idle, alignment, put_on, default_pose, travel, draw };

struct Phase {
  PhaseKind kind = PhaseKind::idle;
  double begin_s = 0, end_s = 0;
  int shape = -1;  ///< BoardShapeId index while drawing or travelling to it
  int round = -1;
  Vector2 from = Vector2::Zero(), to = Vector2::Zero();  ///< travel: board points
};

namespace detail {
inline double smoothstep(double s) {
  s = std::clamp(s, 0.0, 1.0);
  return s * s * (3 - 2 * s);
}

/// The rotation taking unit vector `from` to unit vector `to` by the shortest arc.
inline Quaterniond swing(const Vector3& from, const Vector3& to) {
  return rotation_between(from, to).normalized();
}

inline Quaterniond yaw(double angle) { return Quaterniond(Eigen::AngleAxisd(angle, Vector3::UnitY())); }

/// Point at arc-length fraction s in [0, 1] along a shape's outline, drawn
/// clockwise from the top-left corner (rectangle) or the top (circle).
inline Vector2 outline_point(ShapeKind kind, double size, const Vector2& centre, double s) {
  s = std::clamp(s, 0.0, 1.0);
  if (kind == ShapeKind::circle) {
    const double angle = M_PI / 2 - 2 * M_PI * s;
    return centre + 0.5 * size * Vector2(std::cos(angle), std::sin(angle));
  }
  const double h = 0.5 * size;
  const std::array<Vector2, 5> corners{Vector2(-h, h), Vector2(h, h), Vector2(h, -h), Vector2(-h, -h),
                                       Vector2(-h, h)};
  const double edge = std::min(3.999999, 4 * s);
  const int i = static_cast<int>(edge);
  return centre + corners[static_cast<std::size_t>(i)] +
         (edge - i) * (corners[static_cast<std::size_t>(i) + 1] - corners[static_cast<std::size_t>(i)]);
}

/// The body with these bone orientations and root: forward kinematics on `skeleton`.
inline BodyPose evaluate_pose(const Skeleton<double>& skeleton, const Vector3& root,
                              const std::vector<Quaterniond>& world_q_bone) {
  const auto positions = skeleton.joint_positions(root, world_q_bone);
  BodyPose pose;
  for (std::size_t b = 0; b < kinect_v2::joint_count; ++b) {
    pose.world_q_bone[b] = world_q_bone[b];
    pose.position[b] = positions[b];
  }
  return pose;
}

inline double outline_length(ShapeKind kind, double size) {
  return kind == ShapeKind::circle ? M_PI * size : 4 * size;
}
}  // namespace detail

/// How a person holds a pose that should be still: a slow sway and a
/// physiological tremor about each axis, each a sinusoid of the given peak
/// amplitude at a per-session frequency and phase (Wobble::draw).
struct WobbleOptions {
  double sway_deg = 0;  ///< peak, per axis
  double sway_min_hz = 0.2, sway_max_hz = 0.6;
  double tremor_deg = 0;  ///< peak, per axis
  double tremor_min_hz = 8, tremor_max_hz = 12;
};

/// A deterministic wobble: its frequencies and phases are drawn once.
class Wobble {
 public:
  Wobble() = default;
  /// 12 draws in a fixed order (per axis: sway frequency, sway phase, tremor frequency, tremor phase).
  static Wobble draw(Random& random, const WobbleOptions& options) {
    Wobble w;
    w.options_ = options;
    for (std::size_t axis = 0; axis < 3; ++axis) {
      w.sway_hz_[axis] = random.uniform(options.sway_min_hz, options.sway_max_hz);
      w.sway_phase_[axis] = random.uniform(0, 2 * M_PI);
      w.tremor_hz_[axis] = random.uniform(options.tremor_min_hz, options.tremor_max_hz);
      w.tremor_phase_[axis] = random.uniform(0, 2 * M_PI);
    }
    return w;
  }
  /// The rotation at t (seconds); identity for zero amplitudes.
  Quaterniond at(double t) const {
    constexpr double deg = M_PI / 180;
    Vector3 v;
    for (std::size_t axis = 0; axis < 3; ++axis)
      v[static_cast<Eigen::Index>(axis)] =
          options_.sway_deg * deg * std::sin(2 * M_PI * sway_hz_[axis] * t + sway_phase_[axis]) +
          options_.tremor_deg * deg * std::sin(2 * M_PI * tremor_hz_[axis] * t + tremor_phase_[axis]);
    return v.norm() > 0 ? Quaterniond(Eigen::AngleAxisd(v.norm(), v.normalized())) : Quaterniond::Identity();
  }

 private:
  WobbleOptions options_;
  std::array<double, 3> sway_hz_{}, sway_phase_{}, tremor_hz_{}, tremor_phase_{};
};

/// What the simulator needs of a presenter: the motion, the calibration
/// phases, and where the board is. ScriptedPresenter traces the paper's
/// pattern; other implementations (a recorded BVH, sim/bvh_presenter.hpp)
/// drive the same sensors.
class Presenter {
 public:
  virtual ~Presenter() = default;
  /// The body at time t (seconds since the session start).
  virtual BodyPose pose(double t) const = 0;
  /// Calibration phases (alignment, put_on, default_pose) and the rest; in time order.
  virtual const std::vector<Phase>& phases() const = 0;
  virtual double duration_s() const = 0;
  virtual const Skeleton<double>& skeleton() const = 0;
  virtual const BoardPlacement<double>& board() const = 0;
  /// The pattern drawn on the board, if the motion traces one.
  virtual const BoardPattern<double>* pattern() const = 0;
  /// Turns the skeleton's rest pose into the default pose.
  virtual Quaterniond world_q_rest_pose() const = 0;
  virtual kinect_v2::Side dominant() const = 0;
  virtual double height_m() const = 0;

  /// The phase active at t (the first before the start, the last after the end).
  const Phase& phase_at(double t) const {
    const auto& all = phases();
    const auto it = std::upper_bound(all.begin(), all.end(), t,
                                     [](double time, const Phase& p) { return time < p.begin_s; });
    return it == all.begin() ? all.front() : *(it - 1);
  }
  std::size_t shoulder_index() const { return kinect_v2::index(kinect_v2::shoulder(dominant())); }
  std::size_t elbow_index() const { return kinect_v2::index(kinect_v2::elbow(dominant())); }
  std::size_t wrist_index() const { return kinect_v2::index(kinect_v2::wrist(dominant())); }
};

/// Options of the scripted presenter (defaults documented per field).
struct PresenterOptions {
  int setting = 1;         ///< 1: facing the sensor, 2: facing the board
  int rounds = 5;          ///< rounds of the four shapes (the paper asked for at least five)
  double pen_speed = 0.3;  ///< m/s along the outline
  double height_m = 1.85;  ///< body height; bone lengths scale with it
  kinect_v2::Side dominant = kinect_v2::Side::right;
  double drawing_wobble = 0.003;  ///< m, smooth deviation of the drawn line from the pattern
  /// The default pose is not held still: each arm bone of the dominant arm
  /// sways (1.5 degrees peak per axis, 0.2-0.6 Hz) and trembles (0.3
  /// degrees, 8-12 Hz), each bone with its own frequencies and phases. The
  /// watches see it; so does the Kinect.
  WobbleOptions default_pose_wobble{1.5, 0.2, 0.6, 0.3, 8, 12};
};

/// A deterministic presenter: the same options and seed give the same motion.
class ScriptedPresenter final : public Presenter {
 public:
  ScriptedPresenter(const PresenterOptions& options, std::uint64_t seed)
      : options_(options), skeleton_(kinect_v2::skeleton<double>()) {
    PRESENTPOSTURES_ASSERT(options.setting == 1 || options.setting == 2, "setting must be 1 or 2");
    PRESENTPOSTURES_ASSERT(options.rounds >= 1 && options.pen_speed > 0, "rounds >= 1, pen_speed > 0");
    PRESENTPOSTURES_ASSERT(options.dominant == kinect_v2::Side::right,
                           "the scripted presenter is right-handed (as the paper's participants)");
    Random random(seed);
    const double scale = options.height_m / 1.75;
    for (std::size_t b = 0; b < skeleton_.size(); ++b)
      skeleton_.set_length(b, skeleton_.bone(b).length * scale * random.uniform(0.97, 1.03));
    pattern_ = paper_board_pattern<double>(0.001);
    for (int k = 0; k < 6; ++k) wobble_phase_[static_cast<std::size_t>(k)] = random.uniform(0, 2 * M_PI);
    forearm_twist_phase_ = random.uniform(0, 2 * M_PI);
    default_pose_error_ = random_rotation(random, 3.0 * M_PI / 180);
    upper_default_error_ = random_rotation(random, 3.0 * M_PI / 180);
    // Drawn after everything else, so the rest of a seed's presenter stays as it was.
    upper_wobble_ = Wobble::draw(random, options.default_pose_wobble);
    forearm_wobble_ = Wobble::draw(random, options.default_pose_wobble);

    // Standing geometry: the rest pose's dominant shoulder height above the
    // feet sets the board height so every shape is within reach.
    const BodyPose rest = evaluate(Vector3::Zero(), skeleton_.rest_pose());
    const double feet = std::min(rest.position[kinect_v2::index(JointType::FootLeft)].y(),
                                 rest.position[kinect_v2::index(JointType::AnkleLeft)].y());
    floor_y_ = -1.0;  // the sensor stands 1 m above the floor
    root_height_ = floor_y_ - feet;
    const double shoulder_y = root_height_ + rest.position[shoulder_index()].y();
    placement_.world_q_board = Quaterniond(Eigen::AngleAxisd(-M_PI / 2, Vector3::UnitY()));
    placement_.world_p_board = Vector3(0.6, shoulder_y - 0.1, 2.8);
    build_timeline();
  }

  const Skeleton<double>& skeleton() const override { return skeleton_; }
  const BoardPlacement<double>& board() const override { return placement_; }
  const BoardPattern<double>* pattern() const override { return &pattern_; }
  const std::vector<Phase>& phases() const override { return phases_; }
  const PresenterOptions& options() const { return options_; }
  double duration_s() const override { return phases_.back().end_s; }
  kinect_v2::Side dominant() const override { return options_.dominant; }
  double height_m() const override { return options_.height_m; }

  /// The rotation that turns the skeleton's rest pose (facing the sensor)
  /// into the default pose (facing the board): world_q_bone_default = it * rest.
  Quaterniond world_q_rest_pose() const override { return board_yaw(); }

  BodyPose pose(double t) const override {
    const Phase& phase = phase_at(t);
    const double blend = detail::smoothstep((t - phase.begin_s) / 0.7);
    BodyPose now = phase_pose(phase, t);
    const auto index = static_cast<std::size_t>(&phase - phases_.data());
    if (blend >= 1 || index == 0 || (is_pen_phase(phase) && is_pen_phase(phases_[index - 1]))) return now;
    const BodyPose before = phase_pose(phases_[index - 1], phases_[index - 1].end_s);
    std::vector<Quaterniond> world_q_bone(kinect_v2::joint_count);
    for (std::size_t b = 0; b < world_q_bone.size(); ++b)
      world_q_bone[b] = slerp(before.world_q_bone[b], now.world_q_bone[b], blend);
    const Vector3 root = (1 - blend) * before.position[0] + blend * now.position[0];
    return evaluate(root, world_q_bone);
  }

  /// The forearm twist about the bone (rad), slowly varying (pronation).
  double forearm_twist(double t) const { return 0.5 + 0.35 * std::sin(0.6 * t + forearm_twist_phase_); }

 private:
  /// Travel and drawing join without a jump, so they need no blend (a blend
  /// would drag the pen behind the pattern).
  static bool is_pen_phase(const Phase& phase) {
    return phase.kind == PhaseKind::travel || phase.kind == PhaseKind::draw;
  }

  static kinect_v2::Side other_side(kinect_v2::Side side) {
    return side == kinect_v2::Side::left ? kinect_v2::Side::right : kinect_v2::Side::left;
  }

  static Quaterniond random_rotation(Random& random, double sigma) {
    const Vector3 v = random.normal_vector(sigma);
    return v.norm() > 0 ? Quaterniond(Eigen::AngleAxisd(v.norm(), v.normalized())) : Quaterniond::Identity();
  }

  /// Facing the board: the rest pose faces -z (towards the sensor), the
  /// board's writing surface is seen facing world +x.
  Quaterniond board_yaw() const { return detail::yaw(-M_PI / 2); }
  Quaterniond drawing_yaw() const { return options_.setting == 1 ? Quaterniond::Identity() : board_yaw(); }

  BodyPose evaluate(const Vector3& root, const std::vector<Quaterniond>& world_q_bone) const {
    return detail::evaluate_pose(skeleton_, root, world_q_bone);
  }

  std::vector<Quaterniond> torso(const Quaterniond& yaw) const {
    std::vector<Quaterniond> out(kinect_v2::joint_count);
    for (std::size_t b = 0; b < out.size(); ++b) out[b] = yaw * skeleton_.bone(b).world_q_bone_rest;
    return out;
  }

  /// Points bone b (and the rest of its arm below it) along `direction`,
  /// keeping the rest frame's twist, then twisting by `twist` about the bone.
  void aim(std::vector<Quaterniond>& world_q_bone, std::size_t b, const Vector3& direction,
           double twist) const {
    const Quaterniond base = world_q_bone[b];
    const Quaterniond aimed = detail::swing(base * Vector3::UnitY(), direction.normalized()) * base;
    world_q_bone[b] = Quaterniond(Eigen::AngleAxisd(twist, direction.normalized())) * aimed;
  }

  void hang_arm(std::vector<Quaterniond>& world_q_bone, kinect_v2::Side side, const Quaterniond& yaw) const {
    const double outward = side == kinect_v2::Side::left ? -1 : 1;
    const Vector3 down = yaw * Vector3(0.12 * outward, -1, 0.05).normalized();
    for (const JointType j : {kinect_v2::elbow(side), kinect_v2::wrist(side)})
      aim(world_q_bone, kinect_v2::index(j), down, 0);
    finish_hand(world_q_bone, side);
  }

  /// Hand, hand tip and thumb follow the forearm.
  void finish_hand(std::vector<Quaterniond>& world_q_bone, kinect_v2::Side side) const {
    const bool left = side == kinect_v2::Side::left;
    const Quaterniond forearm = world_q_bone[kinect_v2::index(kinect_v2::wrist(side))];
    world_q_bone[kinect_v2::index(left ? JointType::HandLeft : JointType::HandRight)] = forearm;
    world_q_bone[kinect_v2::index(left ? JointType::HandTipLeft : JointType::HandTipRight)] = forearm;
    world_q_bone[kinect_v2::index(left ? JointType::ThumbLeft : JointType::ThumbRight)] =
        forearm * Quaterniond(Eigen::AngleAxisd(left ? -0.6 : 0.6, Vector3::UnitZ()));
  }

  /// Root position that puts the dominant shoulder at `shoulder` with the torso turned by `yaw`.
  Vector3 root_for_shoulder(const Vector3& shoulder, const Quaterniond& yaw) const {
    const BodyPose at_origin = evaluate(Vector3::Zero(), torso(yaw));
    return shoulder - at_origin.position[shoulder_index()];
  }

  /// Where the dominant shoulder stands while drawing shape `shape`.
  Vector3 stand_shoulder(int shape) const {
    const auto& s = pattern_.shape(static_cast<BoardShapeId>(shape));
    const double depth = s.size > 0.3 ? 0.30 : 0.20;
    const BodyPose rest = evaluate(Vector3::Zero(), skeleton_.rest_pose());
    const double shoulder_y = root_height_ + rest.position[shoulder_index()].y();
    Vector3 p =
        placement_.world_from_board(Vector2(s.board_centre.x(), 0)) + depth * placement_.plane().unit_normal;
    p.y() = shoulder_y;
    return p;
  }

  Vector3 stand_root_idle() const {
    // Two metres from the sensor, a metre from the board, facing per the setting.
    return Vector3(-0.1, root_height_, 2.6);
  }

  /// The pen's board point at time t of a drawing or travel phase.
  Vector2 pen_point(const Phase& phase, double t) const {
    const double s = (t - phase.begin_s) / (phase.end_s - phase.begin_s);
    if (phase.kind == PhaseKind::travel) return phase.from + detail::smoothstep(s) * (phase.to - phase.from);
    const auto& shape = pattern_.shape(static_cast<BoardShapeId>(phase.shape));
    Vector2 p = detail::outline_point(shape.kind, shape.size, shape.board_centre, s);
    const double w = options_.drawing_wobble;
    p += Vector2(w * std::sin(7.1 * t + wobble_phase_[0]) * std::cos(2.3 * t + wobble_phase_[1]),
                 w * std::sin(5.3 * t + wobble_phase_[2]) * std::cos(1.7 * t + wobble_phase_[3]));
    return p;
  }

  BodyPose phase_pose(const Phase& phase, double t) const {
    switch (phase.kind) {
      case PhaseKind::default_pose: {
        std::vector<Quaterniond> world_q_bone = torso(board_yaw());
        world_q_bone[elbow_index()] =
            upper_wobble_.at(t) * world_q_bone[elbow_index()] * upper_default_error_;
        world_q_bone[wrist_index()] =
            forearm_wobble_.at(t) * world_q_bone[wrist_index()] * default_pose_error_;
        const Vector3 root(0.6 - 0.75, root_height_, placement_.world_p_board.z());
        return evaluate(root, world_q_bone);
      }
      case PhaseKind::travel:
      case PhaseKind::draw: return drawing_pose(phase, t);
      case PhaseKind::idle:
      case PhaseKind::alignment:
      case PhaseKind::put_on: {
        const Quaterniond yaw = drawing_yaw();
        std::vector<Quaterniond> world_q_bone = torso(yaw);
        hang_arm(world_q_bone, kinect_v2::Side::left, yaw);
        hang_arm(world_q_bone, kinect_v2::Side::right, yaw);
        return evaluate(stand_root_idle(), world_q_bone);
      }
    }
    return evaluate(stand_root_idle(), torso(Quaterniond::Identity()));
  }

  BodyPose drawing_pose(const Phase& phase, double t) const {
    const Quaterniond yaw = drawing_yaw();
    // Step along the board: the shoulder moves from the previous shape's
    // stand point to this one's during travel, then stays.
    Vector3 shoulder = stand_shoulder(phase.shape);
    if (phase.kind == PhaseKind::travel && phase.round >= 0) {
      const int previous = phase.shape == 0 ? 3 : phase.shape - 1;
      const double s = detail::smoothstep((t - phase.begin_s) / (phase.end_s - phase.begin_s));
      shoulder = (1 - s) * stand_shoulder(previous) + s * shoulder;
    }
    const Vector2 pen = pen_point(phase, t);
    double lift = 0;
    if (phase.kind == PhaseKind::travel)
      lift =
          0.06 * std::sin(M_PI * std::clamp((t - phase.begin_s) / (phase.end_s - phase.begin_s), 0.0, 1.0));
    const Vector3 wrist =
        placement_.world_from_board(pen) + (wrist_gap + lift) * placement_.plane().unit_normal;

    std::vector<Quaterniond> world_q_bone = torso(yaw);
    hang_arm(world_q_bone, other_side(options_.dominant), yaw);
    const double upper = skeleton_.bone(elbow_index()).length;
    const double fore = skeleton_.bone(wrist_index()).length;
    // Lean towards targets beyond a comfortable reach.
    const double reach = 0.95 * (upper + fore);
    const double distance = (wrist - shoulder).norm();
    if (distance > reach) shoulder += (distance - reach) * (wrist - shoulder).normalized();
    const Vector3 root = root_for_shoulder(shoulder, yaw);

    // Two-link inverse kinematics, the elbow swung down (gravity) and away from the board.
    const Vector3 to_wrist = wrist - shoulder;
    const double d = to_wrist.norm();
    const Vector3 u = to_wrist / d;
    const double a = (upper * upper - fore * fore + d * d) / (2 * d);
    const double r = std::sqrt(std::max(0.0, upper * upper - a * a));
    const Vector3 hint = Vector3(0, -1, 0) + 0.5 * placement_.plane().unit_normal;
    const Vector3 swivel = (hint - hint.dot(u) * u).normalized();
    const Vector3 elbow = shoulder + a * u + r * swivel;
    aim(world_q_bone, elbow_index(), elbow - shoulder, 0);
    aim(world_q_bone, wrist_index(), wrist - elbow, forearm_twist(t));
    finish_hand(world_q_bone, options_.dominant);
    return evaluate(root, world_q_bone);
  }

  void build_timeline() {
    double t = 0;
    const auto add = [&](PhaseKind kind, double length) -> Phase& {
      Phase p;
      p.kind = kind;
      p.begin_s = t;
      p.end_s = t + length;
      t = p.end_s;
      phases_.push_back(p);
      return phases_.back();
    };
    add(PhaseKind::idle, 0.5);
    add(PhaseKind::alignment, 3.0);
    add(PhaseKind::put_on, 3.0);
    add(PhaseKind::default_pose, 3.0);
    Vector2 pen = pattern_.shape(BoardShapeId::large_rectangle).board_centre;
    for (int round = 0; round < options_.rounds; ++round) {
      for (int shape = 0; shape < static_cast<int>(board_shape_count); ++shape) {
        const auto& s = pattern_.shape(static_cast<BoardShapeId>(shape));
        const Vector2 start = detail::outline_point(s.kind, s.size, s.board_centre, 0);
        const double travel = std::max(0.8, (start - pen).norm() / 0.8);
        Phase& move = add(PhaseKind::travel, round == 0 && shape == 0 ? 1.5 : travel);
        move.shape = shape;
        move.round = round == 0 && shape == 0 ? -1 : round;
        move.from = pen;
        move.to = start;
        Phase& draw = add(PhaseKind::draw, detail::outline_length(s.kind, s.size) / options_.pen_speed);
        draw.shape = shape;
        draw.round = round;
        pen = detail::outline_point(s.kind, s.size, s.board_centre, 1);
      }
    }
    add(PhaseKind::idle, 0.5);
  }

  static constexpr double wrist_gap = 0.06;  ///< wrist to board while the pen touches it (m)

  PresenterOptions options_;
  Skeleton<double> skeleton_;
  BoardPattern<double> pattern_;
  BoardPlacement<double> placement_;
  std::vector<Phase> phases_;
  std::array<double, 6> wobble_phase_{};
  double forearm_twist_phase_ = 0;
  Quaterniond default_pose_error_ = Quaterniond::Identity();
  Quaterniond upper_default_error_ = Quaterniond::Identity();
  Wobble upper_wobble_, forearm_wobble_;
  double floor_y_ = -1;
  double root_height_ = 0;
};

}  // namespace presentpostures::sim
