#pragma once

/// A seeded, deterministic synthetic capture session with exact ground
/// truth: a presenter (sim/presenter.hpp) seen by a simulated Kinect v2 and
/// wearing two simulated smartwatches, written as a session log
/// (io/session_log.hpp, docs/session-log.md) plus the true wrist path.
///
/// Sensor models (all parameters in SimulationOptions, with defaults):
/// - Kinect: 30 Hz on its own clock (offset, skew), capture jitter, dropped
///   frames, a per-session latency (drawn from a range) plus exponential
///   jitter to the host.
///   Positions: per-joint constant bias plus white noise while Tracked.
///   Occlusion: a joint is Inferred while the line of sight from the sensor
///   passes through the torso (a vertical cylinder) or while it belongs to
///   the far-side arm of a body seen from the side, the Kinect's known weak
///   case (paper, Sec. II, refs. 15-16); such episodes start and end at
///   random (Markov chain per joint). Inferred joints carry an episode bias
///   that grows down the arm (elbow, wrist, hand) and jump from frame to
///   frame. Orientations are derived from the reported positions, as the
///   SDK does, with twist noise that is large for the forearm (the paper:
///   the forearm twist cannot be determined from depth). Leaf joints
///   report the zero quaternion, as the SDK does.
/// - Watches (dominant wrist and upper arm): unknown mounting (bone
///   offset), unknown coordinate offset (heading) of their east-north-up
///   earth frame, heading drift (linear plus random walk), white
///   orientation noise, 50-100 Hz on their own clocks (offset and skew in
///   ppm, uint32 milliseconds), delivered over a lossy link: base delay plus
///   exponential jitter plus rare bursts, loss, hence reordering.
///
/// Everything is deterministic given the seed: randomness comes from
/// sim::Random (platform independent), and each model draws from its own
/// fork so that models do not disturb each other's numbers.

#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <presentpostures/calibration.hpp>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/sim/presenter.hpp>
#include <presentpostures/sim/random.hpp>
#include <queue>
#include <string>
#include <vector>

namespace presentpostures::sim {

struct KinectModel {
  double rate_hz = 30;
  double skew_ppm = 15;            ///< Kinect clock vs host clock
  double capture_jitter_ms = 0.5;  ///< sigma of the capture instant
  double drop_probability = 0.01;
  /// Host receive = capture + latency + exponential jitter. The latency is
  /// drawn once per session, uniformly in [latency_min_ms, latency_max_ms]
  /// (the Kinect v2's processing plus USB and SDK delivery: tens of
  /// milliseconds, varying with the host's load); equal bounds fix it.
  double latency_min_ms = 30;
  double latency_max_ms = 80;
  double latency_jitter_ms = 2;     ///< mean of the exponential part
  double position_noise_m = 0.008;  ///< white, per axis, tracked joints
  double position_bias_m = 0.012;   ///< constant per joint, per axis (sigma)
  double arm_wander_m = 0.015;      ///< slow wander of arm joints (AR(1), per axis sigma); other joints half
  double wander_time_constant_s = 0.4;
  double twist_noise_deg = 5;  ///< about the bone
  double forearm_twist_noise_deg = 25;
  double torso_radius_m = 0.17;  ///< occluding cylinder around the spine
  double glitch_rate_hz = 0.05;  ///< short Inferred blips while in full view
};

struct WatchModel {
  double rate_min_hz = 50, rate_max_hz = 100;
  double skew_max_ppm = 80;  ///< |skew| drawn uniformly below this
  double noise_deg = 0.3;    ///< white, per axis
  double drift_max_deg_per_min = 1.5;
  double drift_walk_deg_per_sqrt_s = 0.05;
  double base_delay_ms = 8;
  double delay_jitter_ms = 7;        ///< mean of the exponential part
  double burst_probability = 0.015;  ///< extra 30-150 ms
  double loss_probability = 0.03;
  double alignment_error_deg = 1.5;  ///< how well the user aligned the watch (per axis sigma)
  /// The user holds the watches aligned by hand: each sways (0.3 degrees
  /// peak per axis, 0.2-0.6 Hz) and trembles (0.1 degrees, 8-12 Hz) during
  /// the alignment pose (per watch frequencies and phases).
  WobbleOptions alignment_wobble{0.3, 0.2, 0.6, 0.1, 8, 12};
};

struct SimulationOptions {
  std::uint64_t seed = 1;
  int setting = 1;
  int rounds = 5;
  double duration_s =
      0;  ///< 0: as long as `rounds` take; otherwise rounds are added to fill it and the session is cut there
  double frame_ms = 10;  ///< the frame time the session's settings propose for replay
  double pen_speed = 0;  ///< m/s; 0: drawn from [0.25, 0.35] by the seed
  /// How the scripted presenter holds the default pose (PresenterOptions::default_pose_wobble).
  WobbleOptions default_pose_wobble = PresenterOptions().default_pose_wobble;
  /// false: the log has no alignment_pose and default_pose events (the poses
  /// are still performed), as a session calibrated from motion only would.
  bool mark_calibration_poses = true;
  KinectModel kinect;
  WatchModel watch;
};

/// What the simulator knows and a replay should recover.
struct WatchTruth {
  std::string source;
  std::uint32_t sensor_id = 0;
  std::size_t bone = 0;               ///< Kinect JointType index of the bone it is on
  Quaterniond sensor_q_bone;          ///< bone offset (eq. 2)
  Quaterniond world_q_earth_initial;  ///< coordinate offset at t = 0, before drift
  double rate_hz = 0;
  double skew_ppm = 0;                    ///< the watch clock runs fast by this (ppm of host time)
  std::int64_t timestamp_at_zero_ms = 0;  ///< the watch clock at host time 0
  double drift_deg_per_min = 0;
};

namespace detail {

inline Quaterniond small_rotation(Random& random, double sigma_rad) {
  const Vector3 v = random.normal_vector(sigma_rad);
  return v.norm() > 0 ? Quaterniond(Eigen::AngleAxisd(v.norm(), v.normalized())) : Quaterniond::Identity();
}

inline nlohmann::json wxyz(const Quaterniond& q) { return {q.w(), q.x(), q.y(), q.z()}; }
inline nlohmann::json xyz(const Vector3& v) { return {v.x(), v.y(), v.z()}; }

constexpr double degrees_to_radians = M_PI / 180;

/// A record waiting for its receive time (the recorder writes in arrival order).
struct Pending {
  Nanoseconds receive;
  std::uint64_t sequence;
  int watch;  ///< -1: Kinect
  io::WatchSample watch_sample;
  io::KinectBodySample kinect_sample;
  bool operator>(const Pending& other) const {
    return receive != other.receive ? receive > other.receive : sequence > other.sequence;
  }
};

}  // namespace detail

/// One simulated session. Construct, then run() writes the log and calls
/// `truth` with every instant the simulator evaluated (time, true dominant
/// wrist position), in time order.
class Simulator {
 public:
  using TruthSink = std::function<void(Nanoseconds, const Vector3&)>;

  /// A session of `presenter`; by default the scripted presenter tracing the
  /// paper's pattern for options.rounds rounds (more to fill options.duration_s).
  explicit Simulator(const SimulationOptions& options, std::unique_ptr<Presenter> presenter = nullptr)
      : options_(options), random_(options.seed), presenter_(std::move(presenter)) {
    if (!presenter_) presenter_ = scripted(options);
    Random watch_random = random_.fork(2);
    const std::array<std::size_t, 2> bones{presenter_->wrist_index(), presenter_->elbow_index()};
    for (std::size_t w = 0; w < 2; ++w) {
      WatchTruth truth;
      truth.source = w == 0 ? "192.168.0.105" : "192.168.0.106";
      truth.sensor_id = 0;
      truth.bone = bones[w];
      // Strapped on the bone: screen (+z) outwards at a random angle around
      // the bone, +y along it, tilted by a few degrees.
      const Quaterniond around(Eigen::AngleAxisd(watch_random.uniform(0, 2 * M_PI), Vector3::UnitY()));
      const Quaterniond bone_q_sensor =
          around * detail::small_rotation(watch_random, 6 * detail::degrees_to_radians);
      truth.sensor_q_bone = bone_q_sensor.conjugate();
      // Earth (east-north-up, z up) vs world (y up): up to up, random heading.
      const Quaterniond earth_q_world =
          Quaterniond(Eigen::AngleAxisd(watch_random.uniform(0, 2 * M_PI), Vector3::UnitZ())) *
          Quaterniond(Eigen::AngleAxisd(M_PI / 2, Vector3::UnitX()));
      truth.world_q_earth_initial = earth_q_world.conjugate();
      truth.rate_hz = watch_random.uniform(options.watch.rate_min_hz, options.watch.rate_max_hz);
      truth.skew_ppm = watch_random.uniform(-options.watch.skew_max_ppm, options.watch.skew_max_ppm);
      truth.timestamp_at_zero_ms = static_cast<std::int64_t>(watch_random.uniform(1e5, 5e7));
      truth.drift_deg_per_min =
          watch_random.uniform(-options.watch.drift_max_deg_per_min, options.watch.drift_max_deg_per_min);
      alignment_error_[w] = detail::small_rotation(
          watch_random, options.watch.alignment_error_deg * detail::degrees_to_radians);
      watches_.push_back(truth);
    }
    // Its own fork, so drawing it leaves every other model's numbers as they were.
    PRESENTPOSTURES_ASSERT(options.kinect.latency_min_ms <= options.kinect.latency_max_ms,
                           "Simulator: latency_min_ms > latency_max_ms");
    kinect_latency_ms_ =
        Random(options.seed).fork(12).uniform(options.kinect.latency_min_ms, options.kinect.latency_max_ms);
    Random wobble_random = Random(options.seed).fork(13);
    for (auto& wobble : alignment_wobble_)
      wobble = Wobble::draw(wobble_random, options.watch.alignment_wobble);
    double duration = presenter_->duration_s();
    if (options.duration_s > 0) duration = options.duration_s;
    duration_ = Nanoseconds(static_cast<std::int64_t>(duration * 1e9));
  }

  const Presenter& presenter() const { return *presenter_; }
  const std::vector<WatchTruth>& watches() const { return watches_; }
  Nanoseconds duration() const { return duration_; }
  /// This session's Kinect latency (capture to host receive, before the jitter), ms.
  double kinect_latency_ms() const { return kinect_latency_ms_; }

  /// The true earth_q_sensor of watch w at host time t (seconds).
  Quaterniond earth_q_sensor(std::size_t w, double t, const BodyPose& pose) const {
    const Quaterniond world_q_sensor = world_q_sensor_at(w, t, pose);
    return Quaterniond(world_q_earth(w, t).conjugate() * world_q_sensor).normalized();
  }

  /// The watch's coordinate offset at time t, drift included.
  Quaterniond world_q_earth(std::size_t w, double t) const {
    const double heading =
        watches_[w].drift_deg_per_min * detail::degrees_to_radians * t / 60 + drift_walk(w, t);
    const Quaterniond earth_q_world = Quaterniond(Eigen::AngleAxisd(heading, Vector3::UnitZ())) *
                                      watches_[w].world_q_earth_initial.conjugate();
    return earth_q_world.conjugate();
  }

  /// The session's settings and ground truth as events, then every sample.
  void run(io::SessionLogWriter& log, const TruthSink& truth) {
    Random kinect_random = random_.fork(3);
    init_kinect_state(kinect_random);  // before the events: the truth event lists the joint biases
    std::array<Random, 2> watch_random{random_.fork(4), random_.fork(5)};
    std::array<Random, 2> link_random{random_.fork(6), random_.fork(7)};
    write_events(log);

    std::priority_queue<detail::Pending, std::vector<detail::Pending>, std::greater<>> pending;
    std::uint64_t sequence = 0;
    const double end_s = static_cast<double>(duration_.count()) * 1e-9;
    // Next capture instant of each source (host seconds).
    double next_kinect = kinect_random.uniform(0, 1 / options_.kinect.rate_hz);
    std::int64_t kinect_frame = 0;
    std::array<double, 2> next_watch{watch_random[0].uniform(0, 0.02), watch_random[1].uniform(0, 0.02)};
    const Nanoseconds flush_horizon = std::chrono::milliseconds(400);
    double next_flush = 0.1;
    while (true) {
      const double t = std::min({next_kinect, next_watch[0], next_watch[1]});
      if (t >= end_s) break;
      const BodyPose pose = presenter_->pose(t);
      const Nanoseconds t_ns(static_cast<std::int64_t>(std::llround(t * 1e9)));
      truth(t_ns, pose.position[presenter_->wrist_index()]);
      if (t == next_kinect) {
        kinect_sample(kinect_random, t, pose, pending, sequence);
        ++kinect_frame;
        next_kinect = kinect_capture_time(kinect_frame, kinect_random);
      } else {
        const std::size_t w = t == next_watch[0] ? 0 : 1;
        watch_sample(w, t, pose, watch_random[w], link_random[w], pending, sequence);
        const double period = 1 / (watches_[w].rate_hz * (1 + watches_[w].skew_ppm * 1e-6));
        next_watch[w] = t + period * (1 + 0.04 * watch_random[w].normal());
      }
      while (!pending.empty() && pending.top().receive < t_ns - flush_horizon) {
        write(log, pending.top());
        pending.pop();
      }
      // Chunks as a live recorder writes them: one per stream every 100 ms of session time.
      if (t >= next_flush) {
        log.flush();
        next_flush += 0.1;
      }
    }
    while (!pending.empty()) {
      write(log, pending.top());
      pending.pop();
    }
  }

 private:
  /// The scripted presenter of `options`, with enough rounds to fill options.duration_s.
  static std::unique_ptr<Presenter> scripted(const SimulationOptions& options) {
    PresenterOptions p;
    p.setting = options.setting;
    p.rounds = options.rounds;
    p.default_pose_wobble = options.default_pose_wobble;
    Random r = Random(options.seed).fork(11);
    p.height_m = r.uniform(1.79, 1.98);
    p.pen_speed = r.uniform(0.25, 0.35);
    if (options.pen_speed > 0) p.pen_speed = options.pen_speed;
    const std::uint64_t seed = Random(options.seed).fork(1).bits();
    auto presenter = std::make_unique<ScriptedPresenter>(p, seed);
    while (options.duration_s > presenter->duration_s()) {
      p.rounds += std::max(1, static_cast<int>((options.duration_s - presenter->duration_s()) / 15.0));
      presenter = std::make_unique<ScriptedPresenter>(p, seed);
    }
    return presenter;
  }

  /// Where watch w is: on the table aligned with the board, being strapped
  /// on, or on its bone.
  Quaterniond world_q_sensor_at(std::size_t w, double t, const BodyPose& pose) const {
    const Quaterniond aligned =
        presenter_->board().world_q_board * paper_alignment_pose<double>() * alignment_error_[w];
    const Quaterniond worn = pose.world_q_bone[watches_[w].bone] * watches_[w].sensor_q_bone.conjugate();
    const Phase& phase = presenter_->phase_at(t);
    if (phase.kind == PhaseKind::idle && phase.begin_s == 0) return aligned;
    if (phase.kind == PhaseKind::alignment) return alignment_wobble_[w].at(t) * aligned;
    if (phase.kind == PhaseKind::put_on)
      return slerp(aligned, worn, detail::smoothstep((t - phase.begin_s) / (phase.end_s - phase.begin_s)));
    return worn;
  }

  /// A deterministic random walk of the heading (rad) as a function of t:
  /// a sum of slow sinusoids whose amplitude grows like sqrt(t).
  double drift_walk(std::size_t w, double t) const {
    const double sigma = options_.watch.drift_walk_deg_per_sqrt_s * detail::degrees_to_radians;
    return sigma * std::sqrt(std::max(t, 0.0)) * std::sin(0.013 * t + 1.7 * static_cast<double>(w) + 0.3);
  }

  double kinect_capture_time(std::int64_t frame, Random& random) const {
    const double nominal =
        (static_cast<double>(frame) + 0.5) / options_.kinect.rate_hz / (1 + options_.kinect.skew_ppm * 1e-6);
    return nominal + random.normal(0, options_.kinect.capture_jitter_ms * 1e-3);
  }

  void watch_sample(
      std::size_t w, double t, const BodyPose& pose, Random& random, Random& link,
      std::priority_queue<detail::Pending, std::vector<detail::Pending>, std::greater<>>& pending,
      std::uint64_t& sequence) {
    const WatchTruth& truth = watches_[w];
    const Quaterniond measured =
        earth_q_sensor(w, t, pose) *
        detail::small_rotation(random, options_.watch.noise_deg * detail::degrees_to_radians);
    const double watch_ms =
        static_cast<double>(truth.timestamp_at_zero_ms) + t * 1e3 * (1 + truth.skew_ppm * 1e-6);
    if (link.chance(options_.watch.loss_probability)) return;
    double delay_ms = options_.watch.base_delay_ms + link.exponential(options_.watch.delay_jitter_ms);
    if (link.chance(options_.watch.burst_probability)) delay_ms += link.uniform(30, 150);
    detail::Pending p;
    p.receive = Nanoseconds(static_cast<std::int64_t>(std::llround((t + delay_ms * 1e-3) * 1e9)));
    p.sequence = sequence++;
    p.watch = static_cast<int>(w);
    p.watch_sample.receive_time = p.receive;
    p.watch_sample.timestamp_ms =
        static_cast<std::uint32_t>(static_cast<std::int64_t>(std::floor(watch_ms)) & 0xFFFFFFFF);
    const Quaternionf q = measured.cast<float>();
    p.watch_sample.wxyz = {q.w(), q.x(), q.y(), q.z()};
    pending.push(p);
  }

  // --- Kinect -------------------------------------------------------------

  struct JointTrackState {
    bool inferred = false;
    Vector3 bias = Vector3::Zero();  ///< constant tracking bias
    Vector3 episode_bias = Vector3::Zero();
    Vector3 wander = Vector3::Zero();
  };

  void init_kinect_state(Random& random) {
    for (auto& joint : joint_state_) joint.bias = random.normal_vector(options_.kinect.position_bias_m);
  }

  /// How far down the dominant arm joint j is: 0 not on it, 1 elbow, 2 wrist, 3 hand and beyond.
  int arm_depth(std::size_t j) const {
    const auto side = kinect_v2::side_of(static_cast<JointType>(j));
    if (!side || *side != presenter_->dominant()) return 0;
    switch (static_cast<JointType>(j)) {
      case JointType::ElbowLeft:
      case JointType::ElbowRight: return 1;
      case JointType::WristLeft:
      case JointType::WristRight: return 2;
      case JointType::HandLeft:
      case JointType::HandRight:
      case JointType::HandTipLeft:
      case JointType::HandTipRight:
      case JointType::ThumbLeft:
      case JointType::ThumbRight: return 3;
      default: return 0;
    }
  }

  /// True when the segment sensor -> joint passes through the torso cylinder in front of the joint.
  bool behind_torso(const BodyPose& pose, const Vector3& joint) const {
    const Vector3 base = pose.position[kinect_v2::index(JointType::SpineBase)];
    const Vector3 top = pose.position[kinect_v2::index(JointType::SpineShoulder)];
    // Horizontal distance from the ray to the spine axis, at heights within the torso.
    const int steps = 24;
    for (int i = 1; i < steps; ++i) {
      const Vector3 p = joint * (static_cast<double>(i) / steps);
      if (p.y() < base.y() || p.y() > top.y() + 0.05) continue;
      const double s = (p.y() - base.y()) / std::max(1e-9, top.y() - base.y());
      const Vector3 axis = base + s * (top - base);
      const Vector2 d(p.x() - axis.x(), p.z() - axis.z());
      const double joint_to_axis = Vector2(joint.x() - axis.x(), joint.z() - axis.z()).norm();
      if (d.norm() < options_.kinect.torso_radius_m && joint_to_axis > options_.kinect.torso_radius_m)
        return true;
    }
    return false;
  }

  /// 0 seen from the front, 1 seen exactly from the side: sin^2 of the angle
  /// between the body's facing direction and the direction to the sensor.
  double side_view(const BodyPose& pose) const {
    const Vector3 spine = pose.position[kinect_v2::index(JointType::SpineMid)];
    const Vector3 facing = pose.world_q_bone[kinect_v2::index(JointType::SpineMid)] * Vector3::UnitZ();
    Vector2 f(facing.x(), facing.z()), to_sensor(-spine.x(), -spine.z());
    if (f.norm() < 1e-9 || to_sensor.norm() < 1e-9) return 0;
    const double c = f.normalized().dot(to_sensor.normalized());
    return 1 - c * c;
  }

  void kinect_sample(
      Random& random, double t, const BodyPose& pose,
      std::priority_queue<detail::Pending, std::vector<detail::Pending>, std::greater<>>& pending,
      std::uint64_t& sequence) {
    const KinectModel& model = options_.kinect;
    const double dt = 1 / model.rate_hz;
    const double side = side_view(pose);
    const Vector3 dominant_shoulder = pose.position[presenter_->shoulder_index()];
    const Vector3 other_shoulder = pose.position[kinect_v2::index(
        presenter_->dominant() == kinect_v2::Side::right ? JointType::ShoulderLeft
                                                         : JointType::ShoulderRight)];
    const bool far_side = dominant_shoulder.norm() > other_shoulder.norm();

    io::KinectBodySample body;
    body.tracking_id = 72057594037928000ull + options_.seed;
    std::array<Vector3, kinect_v2::joint_count> reported;
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      JointTrackState& state = joint_state_[j];
      const int depth = arm_depth(j);
      // The hazard of losing the joint: occluded by the torso, or the far arm in a side view.
      double hazard_on = model.glitch_rate_hz * (depth > 0 ? 1 : 0.2);
      bool forced = false;
      if (depth > 0) {
        if (behind_torso(pose, pose.position[j])) forced = true;
        if (far_side) hazard_on += 6.0 * side * side;
      }
      const double hazard_off = (depth > 0 && far_side) ? 1.5 + 6.0 * (1 - side) : 8.0;
      const bool was = state.inferred;
      if (forced)
        state.inferred = true;
      else if (state.inferred)
        state.inferred = !random.chance(1 - std::exp(-hazard_off * dt));
      else
        state.inferred = random.chance(1 - std::exp(-hazard_on * dt));
      if (state.inferred && !was) {
        const double magnitude = 0.03 + 0.04 * depth;
        const Vector3 direction = random.normal_vector(1);
        state.episode_bias = magnitude * direction.normalized() * random.uniform(0.5, 1.5);
      }
      const double keep = std::exp(-dt / model.wander_time_constant_s);
      const double wander_sigma = model.arm_wander_m * (depth > 0 ? 1.0 : 0.5) * std::sqrt(1 - keep * keep);
      state.wander = keep * state.wander + random.normal_vector(wander_sigma);
      Vector3 p = pose.position[j] + state.bias + state.wander + random.normal_vector(model.position_noise_m);
      if (state.inferred) {
        const double jump = 0.01 + 0.012 * depth;
        p += state.episode_bias + random.normal_vector(jump);
      }
      reported[j] = p;
      body.joints[j].position_m = {p.x(), p.y(), p.z()};
      body.joints[j].tracking_state = state.inferred ? 1 : 2;
    }
    // Orientations from the reported positions, as the SDK derives them.
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      auto& joint = body.joints[j];
      if (kinect_v2::is_leaf(static_cast<JointType>(j))) {
        joint.orientation_wxyz = {0, 0, 0, 0};
        continue;
      }
      Quaterniond q = pose.world_q_bone[j];
      const std::size_t parent = kinect_v2::parents[j];
      if (parent != no_parent && presenter_->skeleton().bone(j).length > 0) {
        const Vector3 reported_direction = (reported[j] - reported[parent]).normalized();
        q = detail::swing(q * Vector3::UnitY(), reported_direction) * q;
      }
      const bool forearm =
          j == kinect_v2::index(JointType::WristLeft) || j == kinect_v2::index(JointType::WristRight);
      const double twist_sigma =
          (forearm ? model.forearm_twist_noise_deg : model.twist_noise_deg) * detail::degrees_to_radians;
      q = q * Quaterniond(Eigen::AngleAxisd(random.normal(0, twist_sigma), Vector3::UnitY()));
      q.normalize();
      joint.orientation_wxyz = {q.w(), q.x(), q.y(), q.z()};
    }
    const double kinect_clock_s = t * (1 + model.skew_ppm * 1e-6);
    body.relative_time_ticks = static_cast<std::int64_t>(std::llround(kinect_clock_s * 1e7)) + 12'345'678'900;
    if (random.chance(model.drop_probability)) return;
    detail::Pending p;
    const double receive_s = t + (kinect_latency_ms_ + random.exponential(model.latency_jitter_ms)) * 1e-3;
    p.receive = Nanoseconds(static_cast<std::int64_t>(std::llround(receive_s * 1e9)));
    p.sequence = sequence++;
    p.watch = -1;
    body.receive_time = p.receive;
    p.kinect_sample = body;
    pending.push(p);
  }

  void write(io::SessionLogWriter& log, const detail::Pending& p) {
    if (p.watch < 0) {
      log.write_kinect(p.kinect_sample);
      return;
    }
    const WatchTruth& truth = watches_[static_cast<std::size_t>(p.watch)];
    log.write_watch(truth.source, truth.sensor_id, p.watch_sample);
  }

  void write_events(io::SessionLogWriter& log) {
    using nlohmann::json;
    const Presenter& presenter = *presenter_;
    const auto dominant = presenter.dominant();
    json session = {{"event", "session"},
                    {"generator", "presentpostures simulate"},
                    {"seed", options_.seed},
                    {"setting", options_.setting},
                    {"frame_ms", options_.frame_ms},
                    {"world", "Kinect camera space"},
                    {"duration_s", static_cast<double>(duration_.count()) * 1e-9}};
    log.write_event(Nanoseconds(0), session.dump());
    json shapes = json::array();
    json board = {{"event", "board"},
                  {"world_q_board_wxyz", detail::wxyz(presenter.board().world_q_board)},
                  {"world_p_board", detail::xyz(presenter.board().world_p_board)}};
    if (const BoardPattern<double>* pattern = presenter.pattern()) {
      for (const auto& shape : pattern->shapes)
        shapes.push_back({{"id", to_string(shape.id)},
                          {"kind", to_string(shape.kind)},
                          {"size_m", shape.size},
                          {"board_centre", {shape.board_centre.x(), shape.board_centre.y()}}});
      board["pattern"] = "paper";
      board["shapes"] = shapes;
    }
    log.write_event(Nanoseconds(0), board.dump());
    json assignment = json::array();
    for (const auto& watch : watches_)
      assignment.push_back({{"sensor", watch.source + "-" + std::to_string(watch.sensor_id)},
                            {"bone", kinect_v2::joint_names[watch.bone]},
                            {"role", watch.bone == presenter.wrist_index() ? "wrist_watch" : "arm_watch"}});
    log.write_event(Nanoseconds(0), json({{"event", "bone_assignment"},
                                          {"dominant", dominant == kinect_v2::Side::right ? "right" : "left"},
                                          {"assignments", assignment}})
                                        .dump());
    for (const Phase& phase : presenter.phases()) {
      const auto at = Nanoseconds(static_cast<std::int64_t>(phase.begin_s * 1e9));
      // The operator marks a window inside the pose, away from its blends.
      if (phase.kind == PhaseKind::alignment && options_.mark_calibration_poses)
        log.write_event(
            at, json({{"event", "alignment_pose"},
                      {"begin_s", phase.begin_s + 0.8},
                      {"end_s", phase.end_s - 0.2},
                      {"world_q_sensor_aligned_wxyz",
                       detail::wxyz(presenter.board().world_q_board * paper_alignment_pose<double>())}})
                    .dump());
      if (phase.kind == PhaseKind::default_pose && options_.mark_calibration_poses)
        log.write_event(at, json({{"event", "default_pose"},
                                  {"begin_s", phase.begin_s + 0.9},
                                  {"end_s", phase.end_s - 0.2},
                                  {"facing", "board"},
                                  {"world_q_rest_pose_wxyz", detail::wxyz(presenter.world_q_rest_pose())}})
                                .dump());
      if (phase.kind == PhaseKind::draw && phase.end_s * 1e9 <= static_cast<double>(duration_.count()))
        log.write_event(at, json({{"event", "shape"},
                                  {"id", to_string(static_cast<BoardShapeId>(phase.shape))},
                                  {"round", phase.round},
                                  {"begin_s", phase.begin_s},
                                  {"end_s", phase.end_s}})
                                .dump());
    }
    json watches = json::array();
    for (const auto& watch : watches_)
      watches.push_back({{"sensor", watch.source + "-" + std::to_string(watch.sensor_id)},
                         {"sensor_q_bone_wxyz", detail::wxyz(watch.sensor_q_bone)},
                         {"world_q_earth_at_zero_wxyz", detail::wxyz(watch.world_q_earth_initial)},
                         {"drift_deg_per_min", watch.drift_deg_per_min},
                         {"rate_hz", watch.rate_hz},
                         {"skew_ppm", watch.skew_ppm},
                         {"host_per_sensor_skew_ppm", (1 / (1 + watch.skew_ppm * 1e-6) - 1) * 1e6},
                         {"timestamp_at_zero_ms", watch.timestamp_at_zero_ms}});
    json joint_bias = json::object();
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
      joint_bias[kinect_v2::joint_names[j]] = detail::xyz(joint_state_[j].bias);
    log.write_event(Nanoseconds(0), json({{"event", "simulation_truth"},
                                          {"height_m", presenter.height_m()},
                                          {"kinect_skew_ppm", options_.kinect.skew_ppm},
                                          {"kinect_latency_ms", kinect_latency_ms_},
                                          {"watch_base_delay_ms", options_.watch.base_delay_ms},
                                          {"kinect_joint_bias_m", joint_bias},
                                          {"watches", watches}})
                                        .dump());
  }

  SimulationOptions options_;
  Random random_;
  std::unique_ptr<Presenter> presenter_;
  std::vector<WatchTruth> watches_;
  std::array<Quaterniond, 2> alignment_error_{Quaterniond::Identity(), Quaterniond::Identity()};
  std::array<JointTrackState, kinect_v2::joint_count> joint_state_{};
  Nanoseconds duration_{0};
  double kinect_latency_ms_ = 0;
  std::array<Wobble, 2> alignment_wobble_{};
};

}  // namespace presentpostures::sim
