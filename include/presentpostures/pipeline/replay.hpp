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
///   3. frames:    every sample mapped to common time with the final clock
///                 fit, put in time order by a bounded reorder buffer,
///                 resampled onto the grid, traced per setup.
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
#include <deque>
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
#include <presentpostures/metrics.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/pipeline/session_events.hpp>
#include <presentpostures/resample.hpp>
#include <presentpostures/setups.hpp>
#include <presentpostures/skeleton.hpp>
#include <queue>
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
  /// Samples are held this long (common time) to be put in order.
  Nanoseconds reorder_horizon = std::chrono::milliseconds(500);
  std::size_t bone_length_frames = 3000;  ///< tracked presenter frames used for bone lengths
  CalibrationOptionsd calibration;
  CalibrationMode calibration_mode = CalibrationMode::poses_if_present;
  /// Automatic calibration pairs each watch with the presenter's Kinect bone
  /// (both joints Tracked) in this first part of the session...
  Nanoseconds auto_calibration_window = std::chrono::seconds(120);
  /// ...using at most this many pairs, evenly spaced.
  std::size_t auto_calibration_pairs = 600;
  AutoCalibrationOptionsd auto_calibration = kinect_auto_calibration_options();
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
  std::optional<CalibratedSensord> sensor;                   ///< the calibration in use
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
  /// Watch-only sessions (Replay::watch_only()): per watch (Replay::watches() order)
  /// its own orientation earth_q_sensor, resampled; nullopt outside its samples.
  std::vector<std::optional<Quaterniond>> watch_orientation;
};

namespace detail {

/// Positions and states of the presenter's Kinect frames, for linear
/// interpolation at frame times (orientations go through the resampler).
struct KinectPositions {
  Nanoseconds time{0};
  std::array<Vector3, kinect_v2::joint_count> position;
  std::array<kinect_v2::TrackingState, kinect_v2::joint_count> state;
};

template <class T>
struct TimeOrdered {
  Nanoseconds time;
  std::uint64_t sequence;
  T value;
  bool operator>(const TimeOrdered& other) const {
    return time != other.time ? time > other.time : sequence > other.sequence;
  }
};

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

  void calibrate() {
    skeleton_ = kinect_v2::skeleton<double>();
    std::map<std::uint32_t, ClockEstimator> replayed;
    std::map<std::uint32_t, std::pair<std::vector<Quaterniond>, std::vector<Quaterniond>>> windows;
    std::vector<std::vector<std::optional<Vector3>>> tracked;
    ClockEstimator kinect_replayed(kinect_.clock.options());
    // Automatic calibration: watch samples and tracked Kinect bones in the window, by common time.
    const bool automatic = !use_poses() && kinect_.presenter;
    const Nanoseconds auto_begin = grid_->time(first_frame_);
    const Nanoseconds auto_end = auto_begin + options_.auto_calibration_window;
    std::map<std::uint32_t, std::vector<std::pair<Nanoseconds, Quaterniond>>> auto_watch;
    std::map<std::size_t, std::vector<std::pair<Nanoseconds, Quaterniond>>> auto_kinect;
    const Nanoseconds calibration_end =
        (automatic ? auto_end
                   : std::max(events_.alignment ? events_.alignment->end : Nanoseconds(0),
                              events_.default_pose ? events_.default_pose->end : Nanoseconds(0))) +
        options_.reorder_horizon + std::chrono::seconds(1);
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
      } else if (const auto* k = std::get_if<io::KinectBodySample>(&record.data)) {
        if (!kinect_.presenter || k->tracking_id != *kinect_.presenter) return true;
        const Nanoseconds ticks = from_kinect_ticks(k->relative_time_ticks);
        const PacketResult result = kinect_replayed.add(k->receive_time, ticks);
        const Nanoseconds t = kinect_.clock.to_common(result.segment, ticks, options_.clock_model);
        if (automatic && t >= auto_begin && t <= auto_end)
          for (const OrientationSource role :
               {OrientationSource::wrist_watch, OrientationSource::arm_watch}) {
            const std::size_t bone = watch_bone(role);
            const auto& joint = k->joints[bone];
            if (joint.tracking_state != 2 || k->joints[kinect_v2::parents[bone]].tracking_state != 2)
              continue;
            const auto q = safe_normalized(from_wxyz(joint.orientation_wxyz[0], joint.orientation_wxyz[1],
                                                     joint.orientation_wxyz[2], joint.orientation_wxyz[3]));
            if (q) auto_kinect[bone].emplace_back(t, *q);
          }
        if (tracked.size() >= options_.bone_length_frames) return true;
        std::vector<std::optional<Vector3>> frame(kinect_v2::joint_count);
        for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
          if (k->joints[j].tracking_state == 2)
            frame[j] =
                Vector3(k->joints[j].position_m[0], k->joints[j].position_m[1], k->joints[j].position_m[2]);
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

    CalibrationOptionsd calibration = options_.calibration;
    if (events_.world_q_sensor_aligned) calibration.world_q_sensor_aligned = *events_.world_q_sensor_aligned;
    for (auto& channel : watches_) {
      if (!channel.role) continue;
      const std::size_t bone = watch_bone(*channel.role);
      if (!use_poses()) {
        channel.automatic = auto_calibrate_watch(auto_watch[channel.stream_id], auto_kinect[bone]);
        if (channel.automatic->sensor) channel.sensor = channel.automatic->sensor;
        continue;
      }
      const auto& [alignment, pose] = windows[channel.stream_id];
      channel.coordinate = estimate_coordinate_offset(alignment, calibration);
      if (!channel.coordinate) continue;
      const Quaterniond world_q_bone_default =
          events_.world_q_rest_pose * skeleton_.bone(bone).world_q_bone_rest;
      channel.bone =
          estimate_bone_offset(*channel.coordinate.offset, pose, world_q_bone_default, calibration);
      if (channel.bone) channel.sensor = CalibratedSensord(*channel.coordinate.offset, *channel.bone.offset);
    }
  }

  /// Pairs each tracked Kinect bone sample with the watch slerped to its
  /// time (bracketing samples at most 50 ms apart) and solves eq. 1 for both
  /// offsets (auto_calibration.hpp).
  AutoCalibrationEstimate<double> auto_calibrate_watch(
      std::vector<std::pair<Nanoseconds, Quaterniond>>& watch,
      const std::vector<std::pair<Nanoseconds, Quaterniond>>& kinect) const {
    std::sort(watch.begin(), watch.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    std::vector<Quaterniond> world_q_bone, earth_q_sensor;
    for (const auto& [t, q] : kinect) {
      const auto after =
          std::lower_bound(watch.begin(), watch.end(), t,
                           [](const auto& sample, Nanoseconds time) { return sample.first < time; });
      if (after == watch.end() || after == watch.begin()) continue;
      const auto before = std::prev(after);
      const Nanoseconds span = after->first - before->first;
      if (span > std::chrono::milliseconds(50) || span.count() <= 0) continue;
      const double s = static_cast<double>((t - before->first).count()) / static_cast<double>(span.count());
      world_q_bone.push_back(q);
      earth_q_sensor.push_back(slerp(before->second, after->second, s));
    }
    const std::size_t pairs =
        std::min(world_q_bone.size(), std::max<std::size_t>(1, options_.auto_calibration_pairs));
    std::vector<Quaterniond> reference, sensor;
    for (std::size_t i = 0; i < pairs; ++i) {
      const std::size_t k = i * world_q_bone.size() / pairs;
      reference.push_back(world_q_bone[k]);
      sensor.push_back(earth_q_sensor[k]);
    }
    return auto_calibrate(reference, sensor, options_.auto_calibration);
  }

  /// The channel index of a watch role in the resampler: 25 wrist, 26 arm.
  static std::size_t watch_channel_index(OrientationSource role) {
    return role == OrientationSource::wrist_watch ? kinect_v2::joint_count : kinect_v2::joint_count + 1;
  }

  void frames_pass(const FrameSink& sink) {
    // Channels: 25 Kinect joints, the two watch roles, and in a watch-only session every watch as it is.
    const std::size_t raw_watch_channel = kinect_v2::joint_count + 2;
    const std::size_t channel_count = raw_watch_channel + (watch_only() ? watches_.size() : 0);
    typename StreamingResampler<double>::Options resampler_options;
    resampler_options.gap = options_.gap;
    resampler_options.first_frame = first_frame_;
    StreamingResampler<double> resampler(*grid_, channel_count, resampler_options);
    // A channel that gets no sample holds every frame back until max_pending_frames
    // (65536 frames, about 60 MB): close those now (leaves have no orientation of their own).
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
      if (!kinect_.presenter || kinect_v2::is_leaf(static_cast<kinect_v2::JointType>(j))) resampler.close(j);
    for (const OrientationSource role : {OrientationSource::wrist_watch, OrientationSource::arm_watch})
      if (std::none_of(watches_.begin(), watches_.end(),
                       [&](const WatchChannel& w) { return w.role == role && w.sensor; }))
        resampler.close(watch_channel_index(role));

    std::map<std::uint32_t, ClockEstimator> replayed;
    ClockEstimator kinect_replayed(kinect_.clock.options());
    // XDF interleaves streams chunk by chunk, so only each stream is in
    // (receive) order: every channel has its own reorder buffer and horizon.
    using OrientationQueue =
        std::priority_queue<detail::TimeOrdered<Quaterniond>, std::vector<detail::TimeOrdered<Quaterniond>>,
                            std::greater<>>;
    std::vector<OrientationQueue> orientation_queue(channel_count);
    std::vector<Nanoseconds> channel_newest(channel_count,
                                            Nanoseconds(std::numeric_limits<std::int64_t>::min()));
    std::vector<Nanoseconds> channel_last = channel_newest;
    std::priority_queue<detail::TimeOrdered<detail::KinectPositions>,
                        std::vector<detail::TimeOrdered<detail::KinectPositions>>, std::greater<>>
        position_queue;
    Nanoseconds position_newest{std::numeric_limits<std::int64_t>::min()};
    std::deque<detail::KinectPositions> positions;  // in time order, for interpolation
    std::uint64_t sequence = 0;
    std::int64_t next_frame = first_frame_;
    const std::int64_t end_frame = first_frame_ + frame_count_;

    const std::size_t setups = options_.setups.size();
    std::vector<SetupModeld> models;
    models.reserve(setups);  // FusedArm keeps a reference to its model's skeleton
    std::vector<std::optional<FusedArm>> fused(setups);
    for (std::size_t s = 0; s < setups; ++s) {
      models.emplace_back(skeleton_, options_.setups[s], events_.dominant, options_.kinect_mode);
      if (options_.setups[s] == Setup::fused)
        fused[s].emplace(models[s].skeleton(), events_.dominant, options_.fusion);
    }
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
      for (const auto& w : events_.shape_windows) {
        const auto it =
            std::find_if(shapes.begin(), shapes.end(), [&](const auto& s) { return s.id == w.shape; });
        PRESENTPOSTURES_ASSERT(it != shapes.end(), "Replay: shape window not in the pattern");
        window_shape.push_back(static_cast<std::size_t>(it - shapes.begin()));
      }
      in_shape.resize(shapes.size());
    }
    missing_.assign(setups, {});
    std::vector<std::optional<kinect_v2::BodyPose<double>>> last_body(setups);
    ReplayFrame out;
    out.trace.resize(setups);
    out.body.resize(setups);
    SetupFrame<double> setup_frame(kinect_v2::joint_count);
    Frame<double> frame;
    const std::size_t wrist = kinect_v2::index(kinect_v2::wrist(events_.dominant));
    std::array<kinect_v2::TrackingState, kinect_v2::joint_count> states{};
    // In the calibration windows a watch lies on the table or is being strapped
    // on: the fused corrections learn only after them, whatever the calibration mode.
    Nanoseconds watches_worn_from{std::numeric_limits<std::int64_t>::min()};
    for (const auto& window : {events_.alignment, events_.default_pose})
      if (window) watches_worn_from = std::max(watches_worn_from, window->end);

    // As board_metrics_by_windows: a point counts once for each shape with a window [begin, end) around it.
    const auto find_shapes = [&](Nanoseconds t) {
      bool any = false;
      std::fill(in_shape.begin(), in_shape.end(), false);
      for (std::size_t w = 0; w < events_.shape_windows.size(); ++w)
        if (t >= events_.shape_windows[w].begin && t < events_.shape_windows[w].end) {
          in_shape[window_shape[w]] = true;
          any = true;
        }
      return any;
    };

    const auto emit = [&](const Frame<double>& f) {
      // Kinect positions: drop frames no longer needed, interpolate.
      while (positions.size() >= 2 && positions[1].time <= f.time) positions.pop_front();
      for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) setup_frame.kinect_position[j].reset();
      states.fill(kinect_v2::TrackingState::NotTracked);
      if (positions.size() >= 2 && positions[0].time <= f.time && f.time <= positions[1].time &&
          positions[1].time - positions[0].time <= options_.kinect_max_gap) {
        const double s =
            static_cast<double>((f.time - positions[0].time).count()) /
            static_cast<double>(std::max<std::int64_t>(1, (positions[1].time - positions[0].time).count()));
        for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
          setup_frame.kinect_position[j] = (1 - s) * positions[0].position[j] + s * positions[1].position[j];
          states[j] = std::min(positions[0].state[j], positions[1].state[j]);
        }
      } else if (!positions.empty() && positions[0].time == f.time) {
        for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
          setup_frame.kinect_position[j] = positions[0].position[j];
          states[j] = positions[0].state[j];
        }
      }
      for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
        setup_frame.orientation(OrientationSource::kinect, j) =
            f.status[j] == FrameStatus::valid ? std::optional<Quaterniond>(f.q[j]) : std::nullopt;
      for (const OrientationSource role : {OrientationSource::wrist_watch, OrientationSource::arm_watch}) {
        const std::size_t c = watch_channel_index(role);
        const std::size_t bone =
            kinect_v2::index(role == OrientationSource::wrist_watch ? kinect_v2::wrist(events_.dominant)
                                                                    : kinect_v2::elbow(events_.dominant));
        setup_frame.orientation(role, bone) =
            f.status[c] == FrameStatus::valid ? std::optional<Quaterniond>(f.q[c]) : std::nullopt;
      }
      out.index = f.index;
      out.time = f.time;
      out.watch_orientation.resize(channel_count - raw_watch_channel);
      for (std::size_t w = 0; w < out.watch_orientation.size(); ++w)
        out.watch_orientation[w] = f.status[raw_watch_channel + w] == FrameStatus::valid
                                       ? std::optional<Quaterniond>(f.q[raw_watch_channel + w])
                                       : std::nullopt;
      out.wrist_state = states[wrist];
      const bool keep = table && find_shapes(f.time);
      const bool watches_worn = f.time > watches_worn_from;
      for (std::size_t s = 0; s < setups; ++s) {
        out.trace[s] = fused[s] ? fused[s]->update(f.time, setup_frame, states, watches_worn)
                                : models[s].trace(setup_frame);
        if (!out.trace[s].position)
          ++missing_[s][out.trace[s].problem == TraceProblem::anchor_position_missing
                            ? "kinect_position_missing"
                            : "orientation_missing"];
        else if (keep) {
          const Point2<double> board_point = events_.board->board_from_world(*out.trace[s].position);
          for (std::size_t shape = 0; shape < in_shape.size(); ++shape)
            if (in_shape[shape]) table_accumulators[s][shape].add(board_point);
        }
        out.body[s] = body_pose(models[s], setup_frame, last_body[s]);
        if (fused[s] && out.body[s] && out.trace[s].position) {
          out.body[s]->world_q_bone[fused[s]->upper_arm_bone()] = fused[s]->upper_arm();
          out.body[s]->world_q_bone[fused[s]->forearm_bone()] = fused[s]->forearm();
        }
        last_body[s] = out.body[s];
      }
      sink(out);
    };

    const auto release = [&](std::size_t c, Nanoseconds until) {
      auto& queue = orientation_queue[c];
      while (!queue.empty() && queue.top().time < until) {
        const auto& item = queue.top();
        if (item.time <= channel_last[c])
          ++late_samples_;  // later than the reorder horizon, or a repeated time
        else if (resampler.push(c, item.time, item.value) == SampleStatus::accepted)
          channel_last[c] = item.time;
        queue.pop();
      }
    };
    const auto add_orientation = [&](std::size_t c, Nanoseconds t, const Quaterniond& q) {
      orientation_queue[c].push({t, sequence++, q});
      channel_newest[c] = std::max(channel_newest[c], t);
      release(c, channel_newest[c] - options_.reorder_horizon);
    };
    const auto release_positions = [&](Nanoseconds until) {
      while (!position_queue.empty() && position_queue.top().time < until) {
        if (positions.empty() || position_queue.top().time > positions.back().time)
          positions.push_back(position_queue.top().value);
        position_queue.pop();
      }
    };
    const auto pull_frames = [&] {
      // A frame is emitted once the Kinect positions around it are known too.
      while (next_frame < end_frame &&
             (watch_only() || (!positions.empty() && positions.back().time > grid_->time(next_frame))) &&
             resampler.pull(frame)) {
        emit(frame);
        ++next_frame;
      }
    };

    stream([&](const io::SessionRecord& record) {
      if (const auto* w = std::get_if<io::WatchSample>(&record.data)) {
        WatchChannel& channel = watch(*record.stream);
        auto [it, fresh] = replayed.try_emplace(channel.stream_id, channel.clock.options());
        const Nanoseconds t = watch_common(channel, it->second, *w);
        const auto q = safe_normalized(from_wxyz<double>(w->wxyz[0], w->wxyz[1], w->wxyz[2], w->wxyz[3]));
        if (q && watch_only())
          add_orientation(raw_watch_channel + static_cast<std::size_t>(&channel - watches_.data()), t, *q);
        if (!channel.role || !channel.sensor) return true;
        if (!q) {
          ++late_samples_;
          return true;
        }
        add_orientation(watch_channel_index(*channel.role), t, channel.sensor->world_q_bone(*q));
      } else if (const auto* k = std::get_if<io::KinectBodySample>(&record.data)) {
        if (!kinect_.presenter || k->tracking_id != *kinect_.presenter) return true;
        const Nanoseconds ticks = from_kinect_ticks(k->relative_time_ticks);
        const PacketResult result = kinect_replayed.add(k->receive_time, ticks);
        const Nanoseconds t = kinect_.clock.to_common(result.segment, ticks, options_.clock_model);
        detail::KinectPositions p;
        p.time = t;
        for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
          const auto& joint = k->joints[j];
          p.position[j] = Vector3(joint.position_m[0], joint.position_m[1], joint.position_m[2]);
          p.state[j] = static_cast<kinect_v2::TrackingState>(joint.tracking_state);
          if (kinect_v2::is_leaf(static_cast<kinect_v2::JointType>(j))) continue;
          const auto q = safe_normalized(from_wxyz(joint.orientation_wxyz[0], joint.orientation_wxyz[1],
                                                   joint.orientation_wxyz[2], joint.orientation_wxyz[3]));
          if (q) add_orientation(j, t, *q);
        }
        position_queue.push({t, sequence++, p});
        position_newest = std::max(position_newest, t);
        release_positions(position_newest - options_.reorder_horizon);
      }
      pull_frames();
      return true;
    });
    const Nanoseconds everything(std::numeric_limits<std::int64_t>::max());
    for (std::size_t c = 0; c < channel_count; ++c) release(c, everything);
    release_positions(everything);
    resampler.close_all();
    while (next_frame < end_frame && resampler.pull(frame)) {
      emit(frame);
      ++next_frame;
    }
    // Frames the channels never determined (the grid outlasts every sample) are still emitted, empty.
    for (; next_frame < end_frame; ++next_frame) {
      frame.index = next_frame;
      frame.time = grid_->time(next_frame);
      frame.q.assign(channel_count, Quaterniond(NAN, NAN, NAN, NAN));
      frame.status.assign(channel_count, FrameStatus::after_last);
      emit(frame);
    }
    table_.assign(setups, {});
    for (std::size_t s = 0; s < setups; ++s)
      for (std::size_t shape = 0; shape < table_accumulators[s].size(); ++shape)
        table_[s].push_back(
            {events_.pattern->shapes[shape].id,
             {table_accumulators[s][shape].trace_points(), table_accumulators[s][shape].metrics()}});
  }

  /// The whole body of a setup: each bone from its source, else from the
  /// Kinect; leaves (no orientation of their own) follow their parent; a
  /// bone with nothing keeps the previous frame's orientation.
  std::optional<kinect_v2::BodyPose<double>> body_pose(
      const SetupModeld& model, const SetupFrame<double>& frame,
      const std::optional<kinect_v2::BodyPose<double>>& previous) const {
    const std::size_t root = kinect_v2::index(kinect_v2::JointType::SpineBase);
    if (!frame.kinect_position[root] && !previous) return std::nullopt;
    kinect_v2::BodyPose<double> pose;
    pose.root_position = frame.kinect_position[root] ? *frame.kinect_position[root] : previous->root_position;
    pose.world_q_bone.resize(kinect_v2::joint_count);
    const auto resolved = model.orientations(frame);
    for (const std::size_t b : skeleton_.evaluation_order()) {
      std::optional<Quaterniond> q = resolved[b];
      if (!q) q = frame.orientation(OrientationSource::kinect, b);
      if (!q && kinect_v2::is_leaf(static_cast<kinect_v2::JointType>(b)) &&
          skeleton_.bone(b).parent != no_parent)
        q = pose.world_q_bone[skeleton_.bone(b).parent];
      if (!q && previous) q = previous->world_q_bone[b];
      if (!q) return std::nullopt;
      pose.world_q_bone[b] = *q;
      pose.derived[b] = !resolved[b].has_value();
    }
    return pose;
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
};

}  // namespace presentpostures::pipeline
