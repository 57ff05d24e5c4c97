#pragma once

/// Replay of a session log (io/session_log.hpp) through the whole data
/// path: clocks (eqs. 3-4) -> calibration (eqs. 1-2) -> frame grid and
/// slerp (eqs. 5-6) -> body model and setups -> wrist traces and Table I.
///
/// The log is streamed three times, so memory does not depend on its
/// length (except for the Table I trace points, see below):
///   1. scan:      events, every sensor's clock fit, frame counts per body;
///   2. calibrate: the watches' offsets from the alignment and default-pose
///                 windows; bone lengths from the presenter's first tracked
///                 frames (ReplayOptions::bone_length_frames);
///   3. frames:    the online pipeline (pipeline/live.hpp, docs/live.md)
///                 fed from the log in file order, with the offline
///                 refinement of passes 1-2 installed: every sample mapped
///                 to common time with its clock's final fit, the
///                 calibration, the presenter and its bone lengths; frames
///                 leave when every channel is reorder_horizon past them (or
///                 65536 frames behind the newest receive time), traced
///                 per setup.
///
/// Frames and times: the world is the Kinect camera space; frame k lies at
/// t_k = k * frame on the common time scale (the host receive clock plus
/// eq. 3's minimum delay), the first frame being the first at or after the
/// earliest sample. Watches are calibrated in that world: the alignment
/// pose is world_q_sensor_aligned from the alignment event (the board's
/// axes in the paper's pose), the default pose is the Kinect skeleton's
/// rest pose turned by the default-pose event's rotation (facing the board).
///
/// Table I: per setup and shape, the trace points inside the shape's
/// windows go, in board coordinates, into a StreamingShapeMetrics
/// (metrics.hpp) as the frames pass, so no trace is kept: the fit's median
/// and p95 are exact up to 4096 points per shape and within 1e-4 (relative)
/// beyond; everything else is the batch board_metrics_by_windows' result.
///
/// Not thread-safe; one Replay per thread. The sink callbacks run on the
/// caller's thread, in frame order.

#include <algorithm>
#include <array>
#include <cstdint>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/auto_calibration.hpp>
#include <presentpostures/calibration.hpp>
#include <presentpostures/clock.hpp>
#include <presentpostures/fusion.hpp>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/latency.hpp>
#include <presentpostures/metrics.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/pipeline/live.hpp>
#include <presentpostures/pipeline/session_events.hpp>
#include <presentpostures/resample.hpp>
#include <presentpostures/setups.hpp>
#include <presentpostures/skeleton.hpp>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

namespace presentpostures::pipeline {

using Vector3 = Eigen::Vector3d;

/// How the watches are calibrated (`presentpostures replay --calibration`).
enum class CalibrationMode : std::uint8_t {
  poses_if_present,  ///< poses where the session has both pose windows, else automatic (default)
  poses,             ///< the paper's: eqs. 1-2 from the alignment and default-pose windows
  automatic,         ///< auto_calibration.hpp against the Kinect bone, from motion (no poses)
};

inline AutoCalibrationOptionsd kinect_auto_calibration_options() {
  AutoCalibrationOptionsd options;
  options.reference_axis = Eigen::Vector3d::UnitY();  // a Kinect bone's twist is noise
  options.outlier_threshold_rad = 0.35;               // Kinect frames Tracked in name only
  return options;
}

/// Options with their defaults.
struct ReplayOptions {
  std::vector<Setup> setups{Setup::K, Setup::KW, Setup::KWA};
  FusionOptions fusion;  ///< for Setup::fused (its corrections learn after the calibration windows)
  std::optional<Nanoseconds> frame;  ///< default: the session's frame_ms, else 10 ms
  ClockModel clock_model = ClockModel::skew;
  /// Kinect positions are interpolated only between frames at most this far apart.
  Nanoseconds kinect_max_gap = std::chrono::milliseconds(200);
  /// Gap policy of the orientation channels (default: the paper's, interpolate always).
  GapPolicy gap = GapPolicy::interpolate_always();
  KinectTraceMode kinect_mode = KinectTraceMode::forward_kinematics;
  /// Samples are put in order within this horizon (common time): a frame
  /// leaves once every channel is this far past it (LiveOptions::min_latency).
  Nanoseconds reorder_horizon = std::chrono::milliseconds(500);
  std::size_t bone_length_frames = 3000;  ///< tracked presenter frames used for bone lengths
  CalibrationOptionsd calibration = pipeline_calibration_options();  ///< live.hpp: 10 degrees, measured
  CalibrationMode calibration_mode = CalibrationMode::poses_if_present;
  /// Automatic calibration pairs each watch with the presenter's Kinect bone
  /// (both joints Tracked) in this first part of the session...
  Nanoseconds auto_calibration_window = std::chrono::seconds(120);
  /// ...using at most this many pairs, evenly spaced.
  std::size_t auto_calibration_pairs = 600;
  AutoCalibrationOptionsd auto_calibration = kinect_auto_calibration_options();
  /// Automatic calibration uses only instants where the watch turns at
  /// least this fast (rad/s, over +-250 ms): a watch lying on the table or
  /// an arm at rest tells nothing and, off its bone, spoils the solve.
  double auto_min_speed = 0.2;
  /// ...refuses a solve whose residual RMS exceeds this (degrees)...
  double auto_max_residual_deg = 15;
  /// ...and one whose halves (first and second half of its pairs in time),
  /// solved alone, give coordinate offsets further apart than this (degrees).
  double auto_max_split_deg = 20;
  /// The Kinect's delay after the watches (latency.hpp): estimated from the
  /// first `latency_window` after the calibration poses and subtracted from
  /// every Kinect time, in every setup. A fixed value skips the estimate.
  bool compensate_latency = true;
  std::optional<Nanoseconds> kinect_latency;
  Nanoseconds latency_window = std::chrono::seconds(120);
  LatencyOptionsd latency;
  /// The default pose's heading: the Kinect's (shoulder and hip lines in the
  /// window) is used where the event gives none or the two disagree by
  /// more than this (degrees); both are reported.
  double max_heading_disagreement_deg = 10;
};

/// A refused or doubtful step, for stderr and report.json: which sensor,
/// which step, the measured value and its limit.
struct CalibrationDiagnostic {
  std::string sensor;  ///< watch identity, "kinect" or a setup name
  std::string
      step;  ///< "coordinate_offset", "bone_offset", "auto_calibration", "latency", "heading", "setup"
  std::string severity;  ///< "refused" or "doubtful"
  double measured = NAN, limit = NAN;
  std::string message;
};

/// One watch as the replay sees it.
struct WatchChannel {
  std::uint32_t stream_id = 0;
  std::string identity;  ///< "source-sensor_id"
  std::optional<OrientationSource> role;
  ClockEstimator clock{
      ClockOptions{std::chrono::seconds(1), wrap_period_uint32_ms(), std::chrono::seconds(2), 1000.0}};
  std::uint64_t packets = 0;
  Nanoseconds first_common{0}, last_common{0};
  OffsetEstimate<double> coordinate, bone;                   ///< calibration from the poses
  std::optional<AutoCalibrationEstimate<double>> automatic;  ///< calibration from motion, when tried
  std::optional<double> automatic_split_deg;  ///< the halves' disagreement, when both halves solved
  std::optional<CalibratedSensord> sensor;    ///< the calibration in use
};

struct KinectChannel {
  std::optional<std::uint32_t> stream_id;
  ClockEstimator clock;
  std::map<std::uint64_t, std::uint64_t> frames_per_body;
  std::optional<std::uint64_t> presenter;
  Nanoseconds first_common{0}, last_common{0};
  std::uint64_t frames = 0;
};

/// Table I entry for one shape: mean and std (population) in metres.
struct TableEntry {
  std::size_t trace_points = 0;
  std::optional<ShapeMetrics<double>> metrics;
};

/// One output frame.
struct ReplayFrame {
  std::int64_t index = 0;
  Nanoseconds time{0};
  /// Per requested setup (ReplayOptions::setups order): the wrist trace point.
  std::vector<TracePoint<double>> trace;
  /// Per requested setup: the whole body (nullopt until every bone has had an orientation).
  std::vector<std::optional<kinect_v2::BodyPose<double>>> body;
  /// Kinect tracking state of the dominant wrist at this frame (the worse of the bracketing frames).
  kinect_v2::TrackingState wrist_state = kinect_v2::TrackingState::NotTracked;
  /// Every joint's tracking state, the same way (JointType order).
  std::array<kinect_v2::TrackingState, kinect_v2::joint_count> joint_state{};
  /// Watch-only sessions (Replay::watch_only()): per watch (Replay::watches() order)
  /// its own orientation earth_q_sensor, resampled; nullopt outside its samples.
  std::vector<std::optional<Quaterniond>> watch_orientation;
};

namespace detail {

inline kinect_v2::Body to_body(const io::KinectBodySample& sample) {
  kinect_v2::Body body;
  body.tracking_id = sample.tracking_id;
  for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
    const auto& in = sample.joints[j];
    auto& out = body.joints[j];
    out.camera_position_m = in.position_m;
    out.orientation_xyzw = std::array<double, 4>{in.orientation_wxyz[1], in.orientation_wxyz[2],
                                                 in.orientation_wxyz[3], in.orientation_wxyz[0]};
    out.tracking_state = static_cast<kinect_v2::TrackingState>(in.tracking_state);
  }
  return body;
}

}  // namespace detail

/// A replay of one session log file.
class Replay {
 public:
  using FrameSink = std::function<void(const ReplayFrame&)>;

  Replay(std::string path, ReplayOptions options) : path_(std::move(path)), options_(std::move(options)) {}

  /// Passes 1 and 2 (scan, calibrate). Throws InputError for a malformed log.
  void prepare() {
    scan();
    for (const auto& problem : events_.problems) diagnose("board", "event", "refused", NAN, NAN, problem);
    if (!events_.board && (events_.pattern || !events_.shape_windows.empty()))
      diagnose("board", "event", "refused", NAN, NAN, "no board event: no Table I");
    calibrate();
    prepared_ = true;
  }

  /// Pass 3: calls `sink` for every frame of the grid, in order, then computes Table I.
  void run(const FrameSink& sink) {
    PRESENTPOSTURES_ASSERT(prepared_, "Replay::run: call prepare() first");
    frames_pass(sink);
  }

  const SessionEvents& events() const { return events_; }
  const std::vector<WatchChannel>& watches() const { return watches_; }
  const KinectChannel& kinect() const { return kinect_; }
  const Skeleton<double>& skeleton() const { return skeleton_; }
  const BoneLengthEstimate<double>& bone_lengths() const { return bone_lengths_; }
  const FrameGrid& grid() const { return *grid_; }
  Nanoseconds frame() const { return frame_; }
  std::int64_t first_frame() const { return first_frame_; }
  std::int64_t frame_count() const { return frame_count_; }
  bool io_truncated() const { return truncated_; }
  /// No Kinect body: frames carry the watches' own orientations, no traces.
  bool watch_only() const { return !kinect_.presenter; }
  std::uint64_t late_samples() const { return late_samples_; }
  /// The Kinect latency estimate (prepare()); kinect_shift() is what was subtracted from Kinect times.
  const LatencyEstimate<double>& latency() const { return latency_; }
  Nanoseconds kinect_shift() const { return kinect_shift_; }
  /// "bone_direction" (calibrated watches), "angular_speed" (none calibrated) or "none".
  const std::string& latency_method() const { return latency_method_; }
  /// The default pose's heading (rad about world +y): from the Kinect skeleton, and the one in use.
  std::optional<double> kinect_heading() const { return kinect_heading_; }
  std::optional<double> event_heading() const { return event_heading_; }
  /// The rotation of the rest pose the default pose was calibrated with.
  const Quaterniond& world_q_rest_pose() const { return rest_pose_in_use_; }
  /// Every refused or doubtful step so far (prepare(), then run() adds the setups without a trace).
  const std::vector<CalibrationDiagnostic>& diagnostics() const { return diagnostics_; }

  /// Table I after run(): table()[setup index][shape] for the pattern's shapes.
  const std::vector<std::vector<std::pair<BoardShapeId, TableEntry>>>& table() const { return table_; }
  /// Per setup: frames without a trace point, and why.
  const std::vector<std::map<std::string, std::uint64_t>>& missing() const { return missing_; }

 private:
  template <class Visitor>
  void stream(const Visitor& visit) {
    std::ifstream file(path_, std::ios::binary);
    if (!file) throw InputError({path_, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
    io::SessionLogReader reader(file, path_);
    while (auto record = reader.next())
      if (!visit(*record)) return;
    truncated_ = reader.xdf().end() == io::XdfEnd::truncated;
  }

  WatchChannel& watch(const io::SessionStream& s) {
    for (auto& w : watches_)
      if (w.stream_id == s.stream_id) return w;
    WatchChannel channel;
    channel.stream_id = s.stream_id;
    channel.identity = s.source + "-" + std::to_string(s.sensor_id);
    watches_.push_back(std::move(channel));
    return watches_.back();
  }

  void scan() {
    // Per watch and segment: the latest timestamp, for the session's end.
    std::map<std::uint32_t, std::map<std::size_t, std::pair<Nanoseconds, Nanoseconds>>> extent;
    std::map<std::size_t, std::pair<Nanoseconds, Nanoseconds>> kinect_extent;
    stream([&](const io::SessionRecord& record) {
      if (const auto* event = std::get_if<io::SessionEvent>(&record.data)) {
        detail::read_event(events_, *event, path_);
      } else if (const auto* w = std::get_if<io::WatchSample>(&record.data)) {
        WatchChannel& channel = watch(*record.stream);
        ++channel.packets;
        const Nanoseconds timestamp = std::chrono::milliseconds(w->timestamp_ms);
        const PacketResult result = channel.clock.add(w->receive_time, timestamp);
        auto [it, fresh] = extent[channel.stream_id].try_emplace(result.segment, timestamp, timestamp);
        if (!fresh)
          it->second = {std::min(it->second.first, timestamp), std::max(it->second.second, timestamp)};
      } else if (const auto* k = std::get_if<io::KinectBodySample>(&record.data)) {
        if (kinect_.stream_id && *kinect_.stream_id != record.stream->stream_id) return true;
        kinect_.stream_id = record.stream->stream_id;
        ++kinect_.frames_per_body[k->tracking_id];
        ++kinect_.frames;
        const Nanoseconds ticks = from_kinect_ticks(k->relative_time_ticks);
        const PacketResult result = kinect_.clock.add(k->receive_time, ticks);
        auto [it, fresh] = kinect_extent.try_emplace(result.segment, ticks, ticks);
        if (!fresh) it->second = {std::min(it->second.first, ticks), std::max(it->second.second, ticks)};
      }
      return true;
    });
    for (auto& channel : watches_) {
      const auto role = events_.roles.find(channel.identity);
      if (role != events_.roles.end()) channel.role = role->second;
      bool any = false;
      for (const auto& [segment, range] : extent[channel.stream_id]) {
        const Nanoseconds first = channel.clock.to_common(segment, range.first, options_.clock_model);
        const Nanoseconds last = channel.clock.to_common(segment, range.second, options_.clock_model);
        channel.first_common = any ? std::min(channel.first_common, first) : first;
        channel.last_common = any ? std::max(channel.last_common, last) : last;
        any = true;
      }
    }
    for (const auto& [segment, range] : kinect_extent) {
      const bool any = segment > 0;
      const Nanoseconds first = kinect_.clock.to_common(segment, range.first, options_.clock_model);
      const Nanoseconds last = kinect_.clock.to_common(segment, range.second, options_.clock_model);
      kinect_.first_common = any ? std::min(kinect_.first_common, first) : first;
      kinect_.last_common = any ? std::max(kinect_.last_common, last) : last;
    }
    std::uint64_t best = 0;
    for (const auto& [id, frames] : kinect_.frames_per_body)
      if (frames > best) {
        best = frames;
        kinect_.presenter = id;
      }

    frame_ =
        options_.frame
            ? *options_.frame
            : Nanoseconds(static_cast<std::int64_t>(std::llround(events_.frame_ms.value_or(10.0) * 1e6)));
    io::check_frame(frame_, {path_, std::nullopt, std::nullopt, std::nullopt}, "frame time");
    grid_ = FrameGrid(Nanoseconds(0), frame_);
    std::optional<Nanoseconds> first, last;
    const auto extend = [&](Nanoseconds a, Nanoseconds b) {
      first = first ? std::min(*first, a) : a;
      last = last ? std::max(*last, b) : b;
    };
    if (kinect_.presenter) extend(kinect_.first_common, kinect_.last_common);
    for (const auto& channel : watches_)
      if ((channel.role || watch_only()) && channel.packets > 0)
        extend(channel.first_common, channel.last_common);
    if (!first)
      throw InputError({path_, std::nullopt, std::nullopt, std::nullopt},
                       "the session has no Kinect body and no watch samples");
    first_frame_ = grid_->first_at_or_after(*first);
    frame_count_ = std::max<std::int64_t>(0, grid_->last_at_or_before(*last) - first_frame_ + 1);
    io::check_count(static_cast<std::uint64_t>(frame_count_), io::InputLimits::max_frames,
                    {path_, std::nullopt, std::nullopt, std::nullopt}, "frames the samples' time span needs");
  }

  Nanoseconds watch_common(WatchChannel& channel, ClockEstimator& replayed,
                           const io::WatchSample& sample) const {
    const Nanoseconds timestamp = std::chrono::milliseconds(sample.timestamp_ms);
    const PacketResult result = replayed.add(sample.receive_time, timestamp);
    return channel.clock.to_common(result.segment, timestamp, options_.clock_model);
  }

  /// The Kinect bone a watch role drives: the forearm (joint Wrist*) or the upper arm (Elbow*).
  std::size_t watch_bone(OrientationSource role) const {
    return kinect_v2::index(role == OrientationSource::wrist_watch ? kinect_v2::wrist(events_.dominant)
                                                                   : kinect_v2::elbow(events_.dominant));
  }

  bool use_poses() const {
    switch (options_.calibration_mode) {
      case CalibrationMode::poses: return true;
      case CalibrationMode::automatic: return false;
      case CalibrationMode::poses_if_present: return events_.alignment && events_.default_pose;
    }
    return true;
  }

  /// After the calibration poses (a watch on the table, or being strapped on, is not on its bone).
  Nanoseconds watches_worn_from() const {
    Nanoseconds from{std::numeric_limits<std::int64_t>::min()};
    for (const auto& window : {events_.alignment, events_.default_pose})
      if (window) from = std::max(from, window->end);
    return from;
  }

  void diagnose(std::string sensor, std::string step, std::string severity, double measured, double limit,
                std::string message) {
    diagnostics_.push_back(
        {std::move(sensor), std::move(step), std::move(severity), measured, limit, std::move(message)});
  }

  /// The horizontal heading (rad about +y) of the body in the frames: the
  /// shoulder and hip lines (right minus left), averaged, against the rest
  /// pose's (+x: the rest pose faces the sensor).
  static std::optional<double> heading_of(const std::vector<std::array<Vector3, 4>>& frames) {
    Vector3 line = Vector3::Zero();
    for (const auto& f : frames) line += (f[0] - f[1]) + (f[2] - f[3]);
    line.y() = 0;
    if (frames.size() < 5 || !(line.norm() > 1e-6)) return std::nullopt;
    // The rotation about +y taking +x to `line`: x' = cos a, z' = -sin a.
    return std::atan2(-line.z(), line.x());
  }

  void calibrate() {
    skeleton_ = kinect_v2::skeleton<double>();
    std::map<std::uint32_t, ClockEstimator> replayed;
    std::map<std::uint32_t, std::pair<std::vector<Quaterniond>, std::vector<Quaterniond>>> windows;
    std::vector<std::vector<std::optional<Vector3>>> tracked;
    ClockEstimator kinect_replayed(kinect_.clock.options());
    const Nanoseconds start = std::max(watches_worn_from(), grid_->time(first_frame_));
    // Automatic calibration: watch samples and tracked Kinect bones in the window, by common time.
    const bool automatic = !use_poses() && kinect_.presenter;
    const Nanoseconds auto_begin = start;
    const Nanoseconds auto_end = auto_begin + options_.auto_calibration_window;
    std::map<std::uint32_t, std::vector<std::pair<Nanoseconds, Quaterniond>>> auto_watch;
    std::map<std::size_t, std::vector<std::pair<Nanoseconds, Quaterniond>>> auto_kinect;
    // Latency: per role (0 wrist, 1 arm) the watch's samples and the Kinect bone's directions.
    const bool estimate_latency =
        options_.compensate_latency && !options_.kinect_latency && kinect_.presenter;
    const Nanoseconds latency_end = start + options_.latency_window;
    std::array<LatencyPair<double>, 2> latency_pairs;
    // Default-pose heading: shoulder and hip positions (right, left) of the Kinect frames in the window.
    std::vector<std::array<Vector3, 4>> heading_frames;
    Nanoseconds calibration_end =
        automatic ? auto_end
                  : std::max(events_.alignment ? events_.alignment->end : Nanoseconds(0),
                             events_.default_pose ? events_.default_pose->end : Nanoseconds(0));
    if (estimate_latency) calibration_end = std::max(calibration_end, latency_end + options_.latency.max_lag);
    calibration_end += options_.reorder_horizon + std::chrono::seconds(1);
    const auto role_index = [](OrientationSource role) -> std::size_t {
      return role == OrientationSource::wrist_watch ? 0 : 1;
    };
    stream([&](const io::SessionRecord& record) {
      if (const auto* w = std::get_if<io::WatchSample>(&record.data)) {
        WatchChannel& channel = watch(*record.stream);
        auto [it, fresh] = replayed.try_emplace(channel.stream_id, channel.clock.options());
        const Nanoseconds t = watch_common(channel, it->second, *w);
        const auto q = safe_normalized(from_wxyz<double>(w->wxyz[0], w->wxyz[1], w->wxyz[2], w->wxyz[3]));
        if (q && events_.alignment && events_.alignment->contains(t))
          windows[channel.stream_id].first.push_back(*q);
        if (q && events_.default_pose && events_.default_pose->contains(t))
          windows[channel.stream_id].second.push_back(*q);
        if (q && automatic && channel.role && t >= auto_begin && t <= auto_end)
          auto_watch[channel.stream_id].emplace_back(t, *q);
        if (q && estimate_latency && channel.role && t >= start && t <= latency_end)
          latency_pairs[role_index(*channel.role)].watch.emplace_back(t, *q);
      } else if (const auto* k = std::get_if<io::KinectBodySample>(&record.data)) {
        if (!kinect_.presenter || k->tracking_id != *kinect_.presenter) return true;
        const Nanoseconds ticks = from_kinect_ticks(k->relative_time_ticks);
        const PacketResult result = kinect_replayed.add(k->receive_time, ticks);
        const Nanoseconds t = kinect_.clock.to_common(result.segment, ticks, options_.clock_model);
        const auto position = [&](std::size_t j) {
          return Vector3(k->joints[j].position_m[0], k->joints[j].position_m[1], k->joints[j].position_m[2]);
        };
        const auto both_tracked = [&](std::size_t bone) {
          return k->joints[bone].tracking_state == 2 &&
                 k->joints[kinect_v2::parents[bone]].tracking_state == 2;
        };
        if (automatic && t >= auto_begin && t <= auto_end)
          for (const OrientationSource role :
               {OrientationSource::wrist_watch, OrientationSource::arm_watch}) {
            const std::size_t bone = watch_bone(role);
            const auto& joint = k->joints[bone];
            if (!both_tracked(bone)) continue;
            const auto q = safe_normalized(from_wxyz(joint.orientation_wxyz[0], joint.orientation_wxyz[1],
                                                     joint.orientation_wxyz[2], joint.orientation_wxyz[3]));
            if (q) auto_kinect[bone].emplace_back(t, *q);
          }
        if (estimate_latency && t >= start + options_.latency.min_lag &&
            t <= latency_end + options_.latency.max_lag)
          for (const OrientationSource role :
               {OrientationSource::wrist_watch, OrientationSource::arm_watch}) {
            const std::size_t bone = watch_bone(role);
            if (!both_tracked(bone)) continue;
            const Vector3 d = position(bone) - position(kinect_v2::parents[bone]);
            if (d.norm() > 1e-6) latency_pairs[role_index(role)].kinect.emplace_back(t, d.normalized());
          }
        if (events_.default_pose && events_.default_pose->contains(t)) {
          using kinect_v2::JointType;
          const std::array<std::size_t, 4> joints{
              kinect_v2::index(JointType::ShoulderRight), kinect_v2::index(JointType::ShoulderLeft),
              kinect_v2::index(JointType::HipRight), kinect_v2::index(JointType::HipLeft)};
          if (std::all_of(joints.begin(), joints.end(),
                          [&](std::size_t j) { return k->joints[j].tracking_state == 2; }))
            heading_frames.push_back(
                {position(joints[0]), position(joints[1]), position(joints[2]), position(joints[3])});
        }
        if (tracked.size() >= options_.bone_length_frames) return true;
        std::vector<std::optional<Vector3>> frame(kinect_v2::joint_count);
        for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
          if (k->joints[j].tracking_state == 2) frame[j] = position(j);
        tracked.push_back(std::move(frame));
      }
      if (record.stream->kind != io::SessionStreamKind::events) {
        const Nanoseconds receive = std::visit(
            [](const auto& d) -> Nanoseconds {
              if constexpr (std::is_same_v<std::decay_t<decltype(d)>, io::SessionEvent>)
                return d.time;
              else
                return d.receive_time;
            },
            record.data);
        if (receive > calibration_end && tracked.size() >= options_.bone_length_frames) return false;
      }
      return true;
    });
    bone_lengths_ = estimate_bone_lengths(skeleton_, tracked);
    apply_bone_lengths(skeleton_, bone_lengths_);

    // The default pose's heading: the Kinect's, cross-checked with the event's.
    kinect_heading_ = heading_of(heading_frames);
    Quaterniond world_q_rest_pose = events_.world_q_rest_pose;
    if (events_.has_world_q_rest_pose) {
      const Vector3 x = events_.world_q_rest_pose * Vector3::UnitX();
      event_heading_ = std::atan2(-x.z(), x.x());
    }
    if (events_.default_pose && use_poses()) {
      const auto kinect_rotation = [&] {
        return Quaterniond(Eigen::AngleAxisd(*kinect_heading_, Vector3::UnitY()));
      };
      if (!kinect_heading_ && !event_heading_) {
        diagnose(
            "kinect", "heading", "doubtful", NAN, NAN,
            "default pose: neither the event nor the Kinect (shoulders and hips Tracked) gives a heading; "
            "the skeleton's rest pose (facing the Kinect) is used");
      } else if (!event_heading_) {
        world_q_rest_pose = kinect_rotation();
        diagnose("kinect", "heading", "doubtful", presentpostures::detail::degrees(*kinect_heading_), NAN,
                 "default pose: the event has no world_q_rest_pose_wxyz; the Kinect's heading (" +
                     std::to_string(presentpostures::detail::degrees(*kinect_heading_)) + " deg) is used");
      } else if (kinect_heading_) {
        const double difference = presentpostures::detail::degrees(
            std::abs(std::remainder(*kinect_heading_ - *event_heading_, 2 * M_PI)));
        if (difference > options_.max_heading_disagreement_deg) {
          world_q_rest_pose = kinect_rotation();
          diagnose("kinect", "heading", "doubtful", difference, options_.max_heading_disagreement_deg,
                   "default pose: the event's heading (" +
                       std::to_string(presentpostures::detail::degrees(*event_heading_)) +
                       " deg) and the Kinect's (" +
                       std::to_string(presentpostures::detail::degrees(*kinect_heading_)) +
                       " deg) differ by " + std::to_string(difference) + " deg > limit " +
                       std::to_string(options_.max_heading_disagreement_deg) + " deg; the Kinect's is used");
        }
      }
    }
    rest_pose_in_use_ = world_q_rest_pose;

    const std::size_t diagnostics_before_auto = diagnostics_.size();
    CalibrationOptionsd calibration = options_.calibration;
    if (events_.world_q_sensor_aligned) calibration.world_q_sensor_aligned = *events_.world_q_sensor_aligned;
    for (auto& channel : watches_) {
      if (!channel.role) continue;
      const std::size_t bone = watch_bone(*channel.role);
      if (!use_poses()) {
        auto_calibrate_checked(channel, auto_watch[channel.stream_id], auto_kinect[bone]);
        continue;
      }
      const auto& [alignment, pose] = windows[channel.stream_id];
      channel.coordinate = estimate_coordinate_offset(alignment, calibration);
      if (!channel.coordinate) {
        diagnose(channel.identity, "coordinate_offset", "refused", channel.coordinate.quality.max_spread_deg,
                 calibration.max_spread_deg, channel.coordinate.refusal);
        continue;
      }
      const Quaterniond world_q_bone_default = world_q_rest_pose * skeleton_.bone(bone).world_q_bone_rest;
      channel.bone =
          estimate_bone_offset(*channel.coordinate.offset, pose, world_q_bone_default, calibration);
      if (channel.bone)
        channel.sensor = CalibratedSensord(*channel.coordinate.offset, *channel.bone.offset);
      else
        diagnose(channel.identity, "bone_offset", "refused", channel.bone.quality.max_spread_deg,
                 calibration.max_spread_deg, channel.bone.refusal);
    }
    // The Kinect's delay after the watches (latency.hpp), subtracted from every
    // Kinect time from here on: from the calibrated watches' bone directions,
    // else from the angular speeds alone. Automatic calibration is solved
    // again with the shifted Kinect times.
    if (options_.kinect_latency) {
      kinect_shift_ = *options_.kinect_latency;
    } else if (estimate_latency) {
      const auto by_time = [](const auto& x, const auto& y) { return x.first < y.first; };
      std::vector<LatencyPair<double>> speed_bones;
      std::vector<DirectionPair<double>> direction_bones;
      for (const OrientationSource role : {OrientationSource::wrist_watch, OrientationSource::arm_watch}) {
        auto& pair = latency_pairs[static_cast<std::size_t>(role_index(role))];
        std::sort(pair.watch.begin(), pair.watch.end(), by_time);
        std::sort(pair.kinect.begin(), pair.kinect.end(), by_time);
        if (pair.watch.empty() || pair.kinect.empty()) continue;
        const auto channel = std::find_if(watches_.begin(), watches_.end(),
                                          [&](const WatchChannel& w) { return w.role == role && w.sensor; });
        if (channel != watches_.end()) {
          DirectionPair<double> directions;
          directions.kinect = pair.kinect;
          for (const auto& [t, q] : pair.watch)
            directions.watch.emplace_back(t, channel->sensor->world_q_bone(q) * Vector3::UnitY());
          direction_bones.push_back(std::move(directions));
        }
        speed_bones.push_back(std::move(pair));
      }
      latency_method_ = direction_bones.empty() ? "angular_speed" : "bone_direction";
      latency_ = direction_bones.empty() ? estimate_kinect_latency(speed_bones, options_.latency)
                                         : estimate_kinect_latency(direction_bones, options_.latency);
      if (latency_.delay)
        kinect_shift_ = *latency_.delay;
      else
        diagnose("kinect", "latency", "refused", static_cast<double>(latency_.pairs),
                 static_cast<double>(options_.latency.min_pairs),
                 latency_.reason + "; Kinect times are not shifted");
    }
    if (kinect_shift_.count() != 0 && !use_poses()) {
      for (auto& [bone, samples] : auto_kinect)
        for (auto& sample : samples) sample.first -= kinect_shift_;
      diagnostics_.resize(diagnostics_before_auto);
      for (auto& channel : watches_) {
        if (!channel.role) continue;
        channel.sensor.reset();
        channel.automatic.reset();
        channel.automatic_split_deg.reset();
        auto_calibrate_checked(channel, auto_watch[channel.stream_id],
                               auto_kinect[watch_bone(*channel.role)]);
      }
    }
    for (const OrientationSource role : {OrientationSource::wrist_watch, OrientationSource::arm_watch})
      if (std::none_of(watches_.begin(), watches_.end(),
                       [&](const WatchChannel& w) { return w.role == role; }))
        diagnose(to_string(role), "bone_assignment", "refused", NAN, NAN,
                 std::string("no watch is assigned the role ") + to_string(role));
  }

  /// auto_calibrate_watch, then its own checks: the residual, and the two
  /// halves of its pairs solved alone must agree (a window that holds time
  /// off the bone gives halves that do not).
  void auto_calibrate_checked(WatchChannel& channel, std::vector<std::pair<Nanoseconds, Quaterniond>>& watch,
                              const std::vector<std::pair<Nanoseconds, Quaterniond>>& kinect) {
    std::vector<Quaterniond> reference, sensor;
    auto_calibration_pairs(watch, kinect, reference, sensor);
    channel.automatic = auto_calibrate(reference, sensor, options_.auto_calibration);
    auto& estimate = *channel.automatic;
    if (!estimate.sensor) {
      diagnose(channel.identity, "auto_calibration", "refused", static_cast<double>(reference.size()), NAN,
               "automatic calibration: " + estimate.refusal);
      return;
    }
    const double residual = presentpostures::detail::degrees(estimate.quality.residual.rms_rad);
    if (!(residual <= options_.auto_max_residual_deg)) {
      estimate.refusal = "residual RMS " + std::to_string(residual) + " deg > limit " +
                         std::to_string(options_.auto_max_residual_deg) + " deg";
      diagnose(channel.identity, "auto_calibration", "refused", residual, options_.auto_max_residual_deg,
               "automatic calibration: " + estimate.refusal);
      estimate.sensor.reset();
      return;
    }
    const auto half = static_cast<std::ptrdiff_t>(reference.size() / 2);
    const auto first = auto_calibrate(std::vector<Quaterniond>(reference.begin(), reference.begin() + half),
                                      std::vector<Quaterniond>(sensor.begin(), sensor.begin() + half),
                                      options_.auto_calibration);
    const auto second = auto_calibrate(std::vector<Quaterniond>(reference.begin() + half, reference.end()),
                                       std::vector<Quaterniond>(sensor.begin() + half, sensor.end()),
                                       options_.auto_calibration);
    if (first.sensor && second.sensor) {
      const double split = presentpostures::detail::degrees(
          angular_distance(first.sensor->world_q_earth(), second.sensor->world_q_earth()));
      channel.automatic_split_deg = split;
      if (split > options_.auto_max_split_deg) {
        estimate.refusal = "the halves of the window give coordinate offsets " + std::to_string(split) +
                           " deg apart > limit " + std::to_string(options_.auto_max_split_deg) + " deg";
        diagnose(channel.identity, "auto_calibration", "refused", split, options_.auto_max_split_deg,
                 "automatic calibration: " + estimate.refusal);
        estimate.sensor.reset();
        return;
      }
    } else {
      diagnose(channel.identity, "auto_calibration", "doubtful", NAN, options_.auto_max_split_deg,
               "automatic calibration: a half of the window alone was refused (" +
                   (first.sensor ? second.refusal : first.refusal) + "), so the answer is not cross-checked");
    }
    channel.sensor = estimate.sensor;
  }

  /// Pairs each tracked Kinect bone sample with the watch slerped to its
  /// time (bracketing samples at most 50 ms apart) while the watch turns at
  /// least auto_min_speed, at most auto_calibration_pairs evenly spaced, in time order.
  void auto_calibration_pairs(std::vector<std::pair<Nanoseconds, Quaterniond>>& watch,
                              const std::vector<std::pair<Nanoseconds, Quaterniond>>& kinect,
                              std::vector<Quaterniond>& reference, std::vector<Quaterniond>& sensor) const {
    std::sort(watch.begin(), watch.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    const Nanoseconds half_baseline = std::chrono::milliseconds(250);
    std::vector<Quaterniond> world_q_bone, earth_q_sensor;
    for (const auto& [t, q] : kinect) {
      const auto now =
          presentpostures::detail::orientation_at(watch, t, Nanoseconds(std::chrono::milliseconds(50)));
      if (!now) continue;
      const auto before = presentpostures::detail::orientation_at(
          watch, t - half_baseline, Nanoseconds(std::chrono::milliseconds(100)));
      const auto after = presentpostures::detail::orientation_at(watch, t + half_baseline,
                                                                 Nanoseconds(std::chrono::milliseconds(100)));
      if (!before || !after) continue;
      const double speed =
          angular_distance(*before, *after) / (2 * 1e-9 * static_cast<double>(half_baseline.count()));
      if (!(speed >= options_.auto_min_speed)) continue;
      world_q_bone.push_back(q);
      earth_q_sensor.push_back(*now);
    }
    const std::size_t pairs =
        std::min(world_q_bone.size(), std::max<std::size_t>(1, options_.auto_calibration_pairs));
    for (std::size_t i = 0; i < pairs; ++i) {
      const std::size_t k = i * world_q_bone.size() / pairs;
      reference.push_back(world_q_bone[k]);
      sensor.push_back(earth_q_sensor[k]);
    }
  }

  /// Pass 3 is the online pipeline (pipeline/live.hpp) fed from the log,
  /// with the offline refinement of passes 1 and 2 installed: every clock's
  /// final fit, the calibration, the presenter and its bone lengths, and
  /// where the calibration windows end (the fused corrections learn after).
  void frames_pass(const FrameSink& sink) {
    LiveOptions live_options;
    live_options.frame = frame_;
    live_options.first_frame = first_frame_;
    // A log interleaves its streams chunk by chunk, not in arrival order, so
    // frames wait for every channel as long as the streaming resampler did
    // (65536 frames), and each channel's reordered packets are put in order
    // within the reorder horizon; nothing is held.
    live_options.max_latency = frame_ * 65536;
    live_options.min_latency = options_.reorder_horizon;
    live_options.body_timeout = live_options.max_latency;  // the presenter is pinned, never forgotten
    live_options.max_hold = Nanoseconds(0);
    live_options.watch_max_gap = options_.gap.max_gap;
    live_options.kinect_max_gap = options_.kinect_max_gap;
    live_options.setups = options_.setups;
    live_options.fusion = options_.fusion;
    live_options.kinect_mode = options_.kinect_mode;
    live_options.clock_model = options_.clock_model;
    live_options.skeleton = skeleton_;
    live_options.kinect_delay = kinect_shift_;
    LivePipeline live(live_options);
    live.set_dominant(events_.dominant);
    if (kinect_.presenter) live.set_presenter(*kinect_.presenter);
    live.set_kinect_clock(kinect_.clock);
    for (const auto& window : {events_.alignment, events_.default_pose})
      if (window) live.hold_learning_until(window->end);
    // The watches that take part: each calibrated watch on its bone, or in a
    // watch-only session every watch (registered in watches_ order, the frames' order).
    std::vector<bool> used(watches_.size(), false);
    for (std::size_t w = 0; w < watches_.size(); ++w) {
      const WatchChannel& channel = watches_[w];
      used[w] = watch_only() || (channel.role && channel.sensor);
      if (!used[w]) continue;
      live.set_watch_clock(channel.identity, channel.clock);
      if (channel.role && channel.sensor) {
        live.set_calibration(channel.identity, *channel.sensor);
        live.assign_role(channel.identity, channel.role);
      }
    }

    const std::size_t setups = options_.setups.size();
    const bool table = events_.board && events_.pattern;
    std::vector<std::vector<StreamingShapeMetrics<double, 2>>> table_accumulators(setups);
    std::vector<std::size_t> window_shape;  // per shape window: its shape's index in the pattern
    std::vector<bool> in_shape;             // per pattern shape: the frame lies in one of its windows
    if (table) {
      const auto& shapes = events_.pattern->shapes;
      for (const auto& shape : shapes) {
        const auto truth = std::make_shared<const NearestNeighbourIndex<double, 2>>(shape.board_points);
        for (auto& accumulators : table_accumulators) accumulators.emplace_back(truth);
      }
      std::map<BoardShapeId, std::size_t> unlisted;
      for (const auto& w : events_.shape_windows) {
        const auto it =
            std::find_if(shapes.begin(), shapes.end(), [&](const auto& s) { return s.id == w.shape; });
        if (it == shapes.end()) ++unlisted[w.shape];
        // An index past the shapes marks a window of a shape the board does not list.
        window_shape.push_back(static_cast<std::size_t>(it - shapes.begin()));
      }
      for (const auto& [shape, count] : unlisted)
        diagnose("board", "shape", "refused", static_cast<double>(count), NAN,
                 std::to_string(count) + " shape windows of '" +
                     io::printable_excerpt(events_.shape_name(shape)) +
                     "', a shape the board event does not list, are left out of Table I");
      in_shape.resize(shapes.size());
    }
    missing_.assign(setups, {});
    const std::size_t wrist = kinect_v2::index(kinect_v2::wrist(events_.dominant));
    std::int64_t next_frame = first_frame_;
    const std::int64_t end_frame = first_frame_ + frame_count_;
    ReplayFrame out;
    out.trace.resize(setups);
    out.body.resize(setups);

    // As board_metrics_by_windows: a point counts once for each shape with a window [begin, end) around it.
    const auto find_shapes = [&](Nanoseconds t) {
      bool any = false;
      std::fill(in_shape.begin(), in_shape.end(), false);
      for (std::size_t w = 0; w < events_.shape_windows.size(); ++w)
        if (t >= events_.shape_windows[w].begin && t < events_.shape_windows[w].end) {
          if (window_shape[w] >= in_shape.size()) continue;
          in_shape[window_shape[w]] = true;
          any = true;
        }
      return any;
    };
    const auto emit = [&](std::int64_t k) {
      out.index = k;
      out.time = grid_->time(k);
      const bool keep = table && find_shapes(out.time);
      for (std::size_t s = 0; s < setups; ++s) {
        if (!out.trace[s].position)
          ++missing_[s][out.trace[s].problem == TraceProblem::anchor_position_missing
                            ? "kinect_position_missing"
                            : "orientation_missing"];
        else if (keep) {
          const Point2<double> board_point = events_.board->board_from_world(*out.trace[s].position);
          for (std::size_t shape = 0; shape < in_shape.size(); ++shape)
            if (in_shape[shape]) table_accumulators[s][shape].add(board_point);
        }
      }
      sink(out);
    };
    // A grid frame no channel had anything for: no trace, the body as it was.
    const auto emit_empty = [&](std::int64_t k) {
      for (std::size_t s = 0; s < setups; ++s)
        out.trace[s] = {std::nullopt, no_parent, TraceProblem::anchor_position_missing, no_parent};
      out.wrist_state = kinect_v2::TrackingState::NotTracked;
      out.joint_state.fill(kinect_v2::TrackingState::NotTracked);
      out.watch_orientation.assign(watch_only() ? watches_.size() : 0, std::nullopt);
      emit(k);
    };
    LiveFrame frame;
    const auto pull_frames = [&] {
      while (live.pull(frame)) {
        if (frame.index >= end_frame) continue;
        for (; next_frame < frame.index; ++next_frame) emit_empty(next_frame);
        for (std::size_t s = 0; s < setups; ++s) {
          out.trace[s] = frame.setups[s].wrist;
          out.body[s] = std::move(frame.setups[s].body);
        }
        out.wrist_state = frame.presenter ? frame.joint_state[wrist] : kinect_v2::TrackingState::NotTracked;
        if (frame.presenter)
          out.joint_state = frame.joint_state;
        else
          out.joint_state.fill(kinect_v2::TrackingState::NotTracked);
        out.watch_orientation.clear();
        if (watch_only())
          for (const auto& watch : frame.watches) out.watch_orientation.push_back(watch.earth_q_sensor);
        emit(next_frame++);
      }
    };

    stream([&](const io::SessionRecord& record) {
      if (const auto* w = std::get_if<io::WatchSample>(&record.data)) {
        const WatchChannel& channel = watch(*record.stream);
        if (!used[static_cast<std::size_t>(&channel - watches_.data())]) return true;
        live.push_watch(channel.identity, w->receive_time, w->timestamp_ms,
                        from_wxyz<double>(w->wxyz[0], w->wxyz[1], w->wxyz[2], w->wxyz[3]));
      } else if (const auto* k = std::get_if<io::KinectBodySample>(&record.data)) {
        if (!kinect_.presenter || k->tracking_id != *kinect_.presenter) return true;
        live.push_body(k->receive_time, from_kinect_ticks(k->relative_time_ticks), detail::to_body(*k));
      }
      pull_frames();
      return true;
    });
    live.finish();
    pull_frames();
    // Frames the channels never determined (the grid outlasts every sample) are still emitted, empty.
    for (; next_frame < end_frame; ++next_frame) emit_empty(next_frame);
    late_samples_ = live.counters().late + live.counters().duplicate + live.counters().invalid;
    // Setups left without a trace, or silently reduced, are said so.
    const auto calibrated = [&](OrientationSource role) {
      return std::any_of(watches_.begin(), watches_.end(),
                         [&](const WatchChannel& w) { return w.role == role && w.sensor; });
    };
    for (std::size_t s = 0; s < setups; ++s) {
      std::uint64_t without = 0;
      std::string why;
      for (const auto& [reason, count] : missing_[s]) {
        without += count;
        why += (why.empty() ? "" : ", ") + reason + " " + std::to_string(count);
      }
      const std::string name = to_string(options_.setups[s]);
      if (frame_count_ > 0 && without >= static_cast<std::uint64_t>(frame_count_)) {
        std::string cause;
        if ((options_.setups[s] == Setup::KW || options_.setups[s] == Setup::KWA) &&
            !calibrated(OrientationSource::wrist_watch))
          cause = "; the wrist watch is not calibrated";
        if (options_.setups[s] == Setup::KWA && !calibrated(OrientationSource::arm_watch))
          cause += "; the arm watch is not calibrated";
        diagnose(name, "setup", "refused", 0, NAN, "setup " + name + " has no trace (" + why + ")" + cause);
      }
      if (options_.setups[s] == Setup::fused && !calibrated(OrientationSource::wrist_watch) &&
          !calibrated(OrientationSource::arm_watch))
        diagnose(name, "setup", "doubtful", 0, NAN,
                 "setup fused has no calibrated watch: it is the Kinect alone");
    }
    table_.assign(setups, {});
    for (std::size_t s = 0; s < setups; ++s)
      for (std::size_t shape = 0; shape < table_accumulators[s].size(); ++shape)
        table_[s].push_back(
            {events_.pattern->shapes[shape].id,
             {table_accumulators[s][shape].trace_points(), table_accumulators[s][shape].metrics()}});
  }

  std::string path_;
  ReplayOptions options_;
  SessionEvents events_;
  std::vector<WatchChannel> watches_;
  KinectChannel kinect_;
  Skeleton<double> skeleton_;
  BoneLengthEstimate<double> bone_lengths_;
  std::optional<FrameGrid> grid_;
  Nanoseconds frame_{0};
  std::int64_t first_frame_ = 0;
  std::int64_t frame_count_ = 0;
  bool prepared_ = false;
  bool truncated_ = false;
  std::uint64_t late_samples_ = 0;
  std::vector<std::vector<std::pair<BoardShapeId, TableEntry>>> table_;
  std::vector<std::map<std::string, std::uint64_t>> missing_;
  LatencyEstimate<double> latency_;
  Nanoseconds kinect_shift_{0};
  std::string latency_method_ = "none";
  std::optional<double> kinect_heading_, event_heading_;
  Quaterniond rest_pose_in_use_ = Quaterniond::Identity();
  std::vector<CalibrationDiagnostic> diagnostics_;
};

}  // namespace presentpostures::pipeline
