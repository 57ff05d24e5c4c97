#pragma once

/// The online fusion pipeline (docs/live.md): push watch packets, Kinect
/// bodies and session events as they arrive, each with its host receive
/// time; pull fused frames on the fixed grid (eq. 5) with a bounded latency.
///
/// Data path per input, all causal (nothing looks at a later input):
///   watch packet -> its clock (clock.hpp, fitted online; a restart opens a
///   new segment) -> common time -> the watch's sample buffer and any open
///   calibration window;
///   body -> the Kinect clock -> common time -> its body's frame buffer ->
///   the presenter rule.
/// Frames: frame k (t_k = k * frame on the common time scale) leaves once
/// every channel the pipeline waits for (the presenter and the watches with
/// a role; in a session without them, every watch and body) has a sample at
/// or after t_k + min_latency (default 0), or at the deadline: when the
/// newest receive time pushed (or given to advance()) reaches
/// t_k + max_latency. Each channel then gives,
/// at t_k:
///   - fresh:   samples bracket t_k (eq. 6 slerp, positions linearly);
///   - held:    its last sample is before t_k but at most max_hold old
///              (a late or silent channel): that sample's value;
///   - missing: nothing usable (before its first sample, silent longer than
///              max_hold, or a gap longer than the channel's max gap).
/// A frame is computed once, when it leaves, from what had arrived by then,
/// so the frames depend only on the sequence of calls (their arguments and
/// order), never on wall-clock time: the same arrival order gives the same
/// frames at full speed and at real pacing. A sample older than the last
/// frame out is late: counted, used for its clock and calibration windows,
/// not for frames.
///
/// Bounded memory: per channel the samples from one before the next frame
/// on (about rate * max_latency of them), at most max_watches watches and
/// max_bodies bodies (a body silent for body_timeout is forgotten), the
/// calibration windows' samples (max_window_samples per watch and step),
/// the presenter's first bone_length_frames tracked frames, and the output
/// queues (max_queued_frames frames, max_queued_reports reports; the oldest
/// are dropped and counted when the caller does not pull). buffered()
/// counts all of it.
///
/// Not thread-safe; one pipeline per thread. Throws InputError only from
/// push_event (a malformed event); bad samples are refused and counted.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <limits>
#include <memory>
#include <optional>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/adapters/smartwatch_udp.hpp>
#include <presentpostures/calibration.hpp>
#include <presentpostures/clock.hpp>
#include <presentpostures/fusion.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/pipeline/session_events.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/resample.hpp>
#include <presentpostures/setups.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace presentpostures::pipeline {

// ---------------------------------------------------------------------------
// Options

/// How the presenter is chosen among the bodies in view (docs/live.md).
struct PresenterRule {
  /// A body is a candidate once its SpineBase was Tracked in this many
  /// consecutive frames (30: one second at 30 Hz; a passer-by glimpsed for
  /// a few frames is not taken).
  std::size_t min_tracked_frames = 30;
  /// Among candidates the one nearest the camera (smallest SpineBase z)
  /// is taken. The presenter is kept while it is in view (no switching to a
  /// nearer body mid-sentence); when it is lost for body_timeout the rule
  /// runs again. set_presenter() overrides the rule.
};

/// The pose windows' limit of both pipelines (live and replay): 10 degrees,
/// the largest angle from a sample to the window mean. Chosen from real
/// recordings (tests/data; test_pose_limit, docs/calibration-fusion.md):
/// poses held still by people spread up to 5.7 degrees (KERAAL Vicon arms
/// in the exercise's holds, 1 s: 1.35-5.11; an Android phone held after a
/// stroke, 1-1.9 s: 2.3-5.7), every window of real motion 20 or more
/// (KERAAL arms 20.1-136, the phone drawing 34-44, CMU 79_32's writing arm
/// 19.7-116).
inline CalibrationOptionsd pipeline_calibration_options() {
  CalibrationOptionsd options;
  options.max_spread_deg = 10;
  return options;
}

/// Options with their defaults. The live pipeline calibrates from the pose
/// windows only: the replay's other limits (automatic calibration, the
/// latency estimate, the heading cross-check) belong to steps it does not
/// run; its Kinect delay is fixed (kinect_delay).
struct LiveOptions {
  /// Grid period (eq. 5); frame k lies at k * frame on the common time scale.
  Nanoseconds frame = std::chrono::milliseconds(10);
  /// The first frame index; default: the first frame at or after the first sample.
  std::optional<std::int64_t> first_frame;
  /// Deadline: frame t_k leaves at the latest when the newest receive time
  /// reaches t_k + max_latency. 100 ms covers the watches' usual network
  /// jitter (8 ms + 7 ms exponential in the simulator, bursts of 30-150 ms
  /// being held) and the Kinect's 33 ms frame period.
  Nanoseconds max_latency = std::chrono::milliseconds(100);
  /// A frame leaves before the deadline only once every waited-for channel
  /// has a sample min_latency after it: room for reordered packets (a
  /// sample older than the last frame out is late). Default 0: as soon as
  /// every channel has it. Replay uses its reorder horizon.
  Nanoseconds min_latency{0};
  /// Subtracted from every Kinect body time: the Kinect's delay after the
  /// watches (latency.hpp; the replay estimates it). Default 0.
  Nanoseconds kinect_delay{0};
  /// A channel whose last sample is at most this far before t_k is held;
  /// beyond it is missing.
  Nanoseconds max_hold = std::chrono::milliseconds(200);
  /// Watch samples further apart than this are not interpolated (the frames
  /// between are held up to max_hold after the earlier sample, then missing).
  /// nullopt: interpolate across any gap (Replay, as the paper).
  std::optional<Nanoseconds> watch_max_gap = std::chrono::milliseconds(500);
  /// Kinect frames are interpolated only between frames at most this far apart.
  Nanoseconds kinect_max_gap = std::chrono::milliseconds(200);
  std::vector<Setup> setups{Setup::K, Setup::KW, Setup::KWA, Setup::fused};
  FusionOptions fusion;
  KinectTraceMode kinect_mode = KinectTraceMode::forward_kinematics;
  ClockModel clock_model = ClockModel::skew;
  /// Watches send uint32 milliseconds: they wrap after 49.7 days.
  ClockOptions watch_clock{std::chrono::seconds(1), wrap_period_uint32_ms(), std::chrono::seconds(2), 1000.0};
  ClockOptions kinect_clock;
  /// Calibration limits: max spread of a pose window (default 10 degrees,
  /// pipeline_calibration_options()), world_q_sensor of the alignment pose.
  CalibrationOptionsd calibration = pipeline_calibration_options();
  /// A window with fewer samples than this is refused.
  std::size_t min_window_samples = 5;
  /// At most this many samples of a window are kept per watch (the rest are
  /// counted and refused with the window): 4096 is 40 s at 100 Hz.
  std::size_t max_window_samples = 4096;
  PresenterRule presenter;
  /// Bone lengths from the presenter's first tracked frames (median, as
  /// estimate_bone_lengths); until then the skeleton's default lengths.
  std::size_t bone_length_frames = 300;
  /// Fixed bone lengths (a skeleton known beforehand, or the offline
  /// refinement of Replay): no online estimate.
  std::optional<Skeleton<double>> skeleton;
  std::size_t max_watches = 16;
  std::size_t max_bodies = 6;  ///< the Kinect v2 tracks six
  /// A body not received for this long (receive time) is forgotten.
  Nanoseconds body_timeout = std::chrono::seconds(1);
  std::size_t max_queued_frames = 1024;
  std::size_t max_queued_reports = 256;
};

// ---------------------------------------------------------------------------
// Outputs

/// A channel's contribution to one frame (see the header comment).
enum class InputState : std::uint8_t { fresh, held, missing };

inline const char* to_string(InputState state) {
  switch (state) {
    case InputState::fresh: return "fresh";
    case InputState::held: return "held";
    case InputState::missing: return "missing";
  }
  return "unknown";
}

enum class CalibrationStep : std::uint8_t { alignment, default_pose };

inline const char* to_string(CalibrationStep step) {
  return step == CalibrationStep::alignment ? "alignment" : "default_pose";
}

/// A watch's calibration (eq. 1 needs both offsets).
enum class CalibrationState : std::uint8_t {
  uncalibrated,  ///< no coordinate offset
  aligned,       ///< coordinate offset (alignment pose) only
  calibrated,    ///< both offsets: the watch drives its bone
};

inline const char* to_string(CalibrationState state) {
  switch (state) {
    case CalibrationState::uncalibrated: return "uncalibrated";
    case CalibrationState::aligned: return "aligned";
    case CalibrationState::calibrated: return "calibrated";
  }
  return "unknown";
}

/// One calibration result or refusal, reported when its window is decided.
struct CalibrationReport {
  std::string sensor;  ///< "source-sensor_id"
  std::optional<OrientationSource> role;
  CalibrationStep step = CalibrationStep::alignment;
  Window window;
  Nanoseconds decided_at{0};        ///< the time of the first frame after the window
  OffsetEstimate<double> estimate;  ///< the offset, or the refusal and the window's quality
  CalibrationState state = CalibrationState::uncalibrated;  ///< the watch's state afterwards
  bool accepted() const { return estimate.offset.has_value(); }
};

/// One setup's output in a frame.
struct SetupOutput {
  Setup setup = Setup::K;
  /// The whole body: each bone from its source, else from the Kinect,
  /// leaves from their parent, else the previous frame's (nullopt until
  /// every bone had an orientation and a root position).
  std::optional<kinect_v2::BodyPose<double>> body;
  /// Joint positions (world, metres): the Kinect's, except below the
  /// setup's anchor on the dominant arm, where they follow the setup's
  /// chain (the wrist is `wrist`, the hand and its tips follow the wrist).
  std::array<std::optional<Eigen::Vector3d>, kinect_v2::joint_count> joint_position{};
  /// Per bone, the source whose orientation drove it (kinect where the
  /// setup's own source had nothing); `body->derived` tells derived bones.
  std::array<OrientationSource, kinect_v2::joint_count> bone_source{};
  TracePoint<double> wrist;                   ///< the pen point, world
  std::optional<Point2<double>> wrist_board;  ///< the pen point on the board (when a board is known)
};

/// Per-frame quality.
struct FrameQuality {
  InputState kinect = InputState::missing;  ///< the presenter's body
  /// Per watch role (wrist_watch, arm_watch): the assigned watch's state.
  std::array<InputState, 2> watch{InputState::missing, InputState::missing};
  /// Per watch role: the assigned watch is calibrated (drives its bone).
  std::array<bool, 2> calibrated{};
  /// The frame left at the deadline, not because every channel had it.
  bool deadline = false;
  /// Inputs held or missing in this frame (the presenter and the watches with a role).
  std::size_t stale_inputs = 0;
  bool bone_lengths_estimated = false;  ///< false: the skeleton's default lengths
  bool learning = false;                ///< the fused corrections learned (outside calibration windows)
};

/// One watch in a frame.
struct WatchOutput {
  std::string sensor;
  std::optional<OrientationSource> role;
  InputState state = InputState::missing;
  std::optional<Quaterniond> earth_q_sensor;  ///< resampled, as the watch reports it
  std::optional<Quaterniond> world_q_bone;    ///< eq. (1), when calibrated
  CalibrationState calibration = CalibrationState::uncalibrated;
};

/// One output frame.
struct LiveFrame {
  std::int64_t index = 0;
  Nanoseconds time{0};  ///< t_k, common time
  std::optional<std::uint64_t> presenter;
  /// The presenter's joints' tracking states (the worse of the bracketing frames).
  std::array<kinect_v2::TrackingState, kinect_v2::joint_count> joint_state{};
  std::vector<SetupOutput> setups;   ///< LiveOptions::setups order
  std::vector<WatchOutput> watches;  ///< every watch, in order of first appearance
  FrameQuality quality;
};

/// What a push did with its input.
enum class PushStatus : std::uint8_t {
  accepted,
  late,         ///< older than the last frame out: clock and calibration only
  duplicate,    ///< a timestamp its clock saw just before: dropped
  invalid,      ///< zero, NaN or infinite quaternion: dropped
  channel_cap,  ///< a new watch beyond max_watches or body beyond max_bodies: dropped
};

inline const char* to_string(PushStatus status) {
  switch (status) {
    case PushStatus::accepted: return "accepted";
    case PushStatus::late: return "late";
    case PushStatus::duplicate: return "duplicate";
    case PushStatus::invalid: return "invalid";
    case PushStatus::channel_cap: return "channel_cap";
  }
  return "unknown";
}

/// Totals since construction.
struct LiveCounters {
  std::uint64_t watch_packets = 0, body_samples = 0, events = 0;
  std::uint64_t late = 0, duplicate = 0, invalid = 0, channel_cap = 0;
  std::uint64_t frames = 0;           ///< frames out (queued)
  std::uint64_t deadline_frames = 0;  ///< of which left at the deadline
  std::uint64_t skipped_frames = 0;   ///< grid frames with no input at all: not emitted
  std::uint64_t dropped_frames = 0;   ///< queued frames dropped because the caller did not pull
  std::uint64_t dropped_reports = 0;
  std::uint64_t window_overflow = 0;   ///< calibration samples beyond max_window_samples
  std::uint64_t forgotten_bodies = 0;  ///< bodies silent for body_timeout
  std::uint64_t presenter_changes = 0;
};

/// Items held in memory (the O(channels) bound: none of it grows with the session).
struct BufferCounts {
  std::size_t watches = 0, bodies = 0;
  std::size_t watch_samples = 0;   ///< sample buffers of all watches
  std::size_t body_frames = 0;     ///< frame buffers of all bodies
  std::size_t window_samples = 0;  ///< calibration windows
  std::size_t bone_length_frames = 0;
  std::size_t queued_frames = 0, queued_reports = 0;
  std::size_t clock_segments = 0;  ///< one per watch start or restart
  std::size_t total() const {
    return watch_samples + body_frames + window_samples + bone_length_frames + queued_frames +
           queued_reports + clock_segments;
  }
};

/// A watch's state, for status displays.
struct WatchStatus {
  std::string sensor;
  std::optional<OrientationSource> role;
  CalibrationState calibration = CalibrationState::uncalibrated;
  std::optional<CalibratedSensord> sensor_calibration;
  std::uint64_t packets = 0;
  Nanoseconds last_receive{0};
  ClockDiagnostics clock;
};

namespace detail {

struct WatchSampleTQ {
  Nanoseconds time;
  Quaterniond q;  ///< earth_q_sensor, on the previous sample's hemisphere
};

struct BodySampleT {
  Nanoseconds time{0};
  std::array<Eigen::Vector3d, kinect_v2::joint_count> position;
  std::array<kinect_v2::TrackingState, kinect_v2::joint_count> state;
  std::array<std::optional<Quaterniond>, kinect_v2::joint_count> q;  ///< world_q_bone; nullopt at leaves
};

/// The samples bracketing t in a time-sorted buffer: the last at or before t and the first after.
template <class Buffer>
std::pair<const typename Buffer::value_type*, const typename Buffer::value_type*> bracket(
    const Buffer& buffer, Nanoseconds t) {
  const auto after = std::upper_bound(buffer.begin(), buffer.end(), t,
                                      [](Nanoseconds time, const auto& s) { return time < s.time; });
  const typename Buffer::value_type* before = after == buffer.begin() ? nullptr : &*std::prev(after);
  return {before, after == buffer.end() ? nullptr : &*after};
}

}  // namespace detail

// ---------------------------------------------------------------------------
// The pipeline

class LivePipeline {
 public:
  explicit LivePipeline(LiveOptions options = {})
      : options_(std::move(options)),
        grid_(Nanoseconds(0), options_.frame),
        kinect_clock_(options_.kinect_clock),
        skeleton_(options_.skeleton ? *options_.skeleton : kinect_v2::skeleton<double>()) {
    PRESENTPOSTURES_ASSERT(options_.frame.count() > 0, "LiveOptions::frame must be positive");
    PRESENTPOSTURES_ASSERT(options_.max_latency.count() >= 0,
                           "LiveOptions::max_latency must not be negative");
    PRESENTPOSTURES_ASSERT(options_.max_hold.count() >= 0, "LiveOptions::max_hold must not be negative");
    PRESENTPOSTURES_ASSERT(options_.max_queued_frames > 0 && options_.max_queued_reports > 0,
                           "LiveOptions: the output queues need room");
    PRESENTPOSTURES_ASSERT(
        options_.skeleton == std::nullopt || options_.skeleton->size() == kinect_v2::joint_count,
        "LiveOptions::skeleton must be the Kinect skeleton");
    bone_lengths_estimated_ = options_.skeleton.has_value();
    rebuild_setups();
  }

  LivePipeline(const LivePipeline&) = delete;
  LivePipeline& operator=(const LivePipeline&) = delete;

  // --- inputs --------------------------------------------------------------

  /// A watch packet: `sensor` names the watch ("source-sensor_id", as the
  /// session log and the bone_assignment event), `timestamp_ms` is its own
  /// clock, earth_q_sensor its orientation (any norm; normalised here).
  PushStatus push_watch(std::string_view sensor, Nanoseconds receive_time, std::uint32_t timestamp_ms,
                        const Quaterniond& earth_q_sensor) {
    ++counters_.watch_packets;
    WatchChannel* channel = find_watch(sensor);
    if (!channel) {
      if (watches_.size() >= options_.max_watches) return count(PushStatus::channel_cap);
      channel = &add_watch(sensor);
    }
    note_receive(receive_time);
    ++channel->packets;
    channel->last_receive = receive_time;
    const Nanoseconds timestamp = std::chrono::milliseconds(timestamp_ms);
    const PacketResult result = channel->clock.add(receive_time, timestamp);
    PushStatus status = PushStatus::accepted;
    if (result.kind == PacketKind::duplicate) {
      status = count(PushStatus::duplicate);
    } else if (const auto q = safe_normalized(earth_q_sensor)) {
      const Nanoseconds t =
          channel->fixed_clock && result.segment < channel->fixed_clock->segment_count()
              ? channel->fixed_clock->to_common(result.segment, timestamp, options_.clock_model)
              : channel->clock.to_common(result.segment, timestamp, options_.clock_model);
      collect_windows(*channel, t, *q);
      status = insert_watch_sample(*channel, t, *q);
    } else {
      status = count(PushStatus::invalid);
    }
    release();
    return status;
  }

  /// A watch packet from the UDP receiver (adapters/udp_receiver.hpp).
  PushStatus push_watch(Nanoseconds receive_time, const adapters::SensorKey& key,
                        const adapters::SmartwatchSample& sample) {
    return push_watch(adapters::to_string(key), receive_time, sample.packet.timestamp_ms,
                      sample.earth_q_sensor.cast<double>());
  }

  /// One body at one instant. `sensor_time`: the Kinect's RelativeTime
  /// (mapped through the Kinect clock); nullopt for sources without one
  /// (KinectV2-OSC): the receive time is the body's time.
  PushStatus push_body(Nanoseconds receive_time, std::optional<Nanoseconds> sensor_time,
                       const kinect_v2::Body& body) {
    ++counters_.body_samples;
    note_receive(receive_time);
    BodyChannel* channel = find_body(body.tracking_id);
    if (!channel) {
      if (bodies_.size() >= options_.max_bodies) return count(PushStatus::channel_cap);
      bodies_.push_back(BodyChannel{});
      channel = &bodies_.back();
      channel->tracking_id = body.tracking_id;
    }
    channel->last_receive = receive_time;
    Nanoseconds t = receive_time;
    if (sensor_time) {
      const PacketResult result = kinect_clock_.add(receive_time, *sensor_time);
      t = fixed_kinect_clock_ && result.segment < fixed_kinect_clock_->segment_count()
              ? fixed_kinect_clock_->to_common(result.segment, *sensor_time, options_.clock_model)
              : kinect_clock_.to_common(result.segment, *sensor_time, options_.clock_model);
    }
    detail::BodySampleT sample;
    sample.time = t - options_.kinect_delay;
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      const auto& joint = body.joints[j];
      sample.position[j] =
          Eigen::Vector3d(joint.camera_position_m[0], joint.camera_position_m[1], joint.camera_position_m[2]);
      sample.state[j] = joint.tracking_state;
      if (!sample.position[j].allFinite()) sample.state[j] = kinect_v2::TrackingState::NotTracked;
      if (!kinect_v2::is_leaf(static_cast<kinect_v2::JointType>(j)))
        sample.q[j] = kinect_v2::joint_orientation<double>(joint, static_cast<kinect_v2::JointType>(j)).first;
    }
    const auto spine = kinect_v2::index(kinect_v2::JointType::SpineBase);
    const bool spine_tracked = sample.state[spine] == kinect_v2::TrackingState::Tracked;
    channel->consecutive_tracked = spine_tracked ? channel->consecutive_tracked + 1 : 0;
    if (spine_tracked) channel->depth = sample.position[spine].z();
    select_presenter();
    if (presenter_ && *presenter_ == channel->tracking_id) collect_bone_lengths(body);
    const PushStatus status = insert_body_sample(*channel, std::move(sample));
    release();
    return status;
  }

  /// Every tracked body of one SDK body frame (RelativeTime as sensor time).
  void push_body_frame(Nanoseconds receive_time, const kinect_v2::BodyFrame& frame) {
    for (const kinect_v2::Body& body : frame.bodies)
      push_body(receive_time, kinect_v2::frame_time(frame), body);
  }

  /// A session event (docs/session-log.md): board, bone_assignment,
  /// alignment_pose, default_pose, ... Throws InputError for a malformed one.
  void push_event(const io::SessionEvent& event, const std::string& source = "event") {
    ++counters_.events;
    const auto alignment = events_.alignment;
    const auto default_pose = events_.default_pose;
    detail::read_event(events_, event, source);
    if (events_.board) board_ = events_.board;
    if (events_.world_q_sensor_aligned) world_q_sensor_aligned_ = *events_.world_q_sensor_aligned;
    world_q_rest_pose_ = events_.world_q_rest_pose;
    if (dominant_ != events_.dominant) set_dominant(events_.dominant);
    for (const auto& [sensor, role] : events_.roles) assign_role(sensor, role);
    const auto changed = [](const std::optional<Window>& a, const std::optional<Window>& b) {
      return b && (!a || a->begin != b->begin || a->end != b->end);
    };
    if (changed(alignment, events_.alignment))
      calibration_window(CalibrationStep::alignment, *events_.alignment);
    if (changed(default_pose, events_.default_pose))
      calibration_window(CalibrationStep::default_pose, *events_.default_pose);
  }

  /// Host time `now` has come (the same clock as the receive times): frames
  /// whose deadline passed leave even when nothing arrives.
  void advance(Nanoseconds now) {
    note_receive(now);
    release();
  }

  /// The end of the input: every frame up to the latest sample leaves.
  void finish() {
    finishing_ = true;
    release();
  }

  // --- calibration ---------------------------------------------------------

  /// A calibration window on the common time scale, for every watch (the
  /// presenter takes the pose with all watches on). Decided, and reported,
  /// when the first frame after `window.end` leaves. A new window of the
  /// same step replaces an undecided one (the old is refused as replaced).
  void calibration_window(CalibrationStep step, Window window) {
    PRESENTPOSTURES_ASSERT(window.end >= window.begin,
                           "calibration_window: the window ends before it begins");
    open_window(step, window.begin, window.end);
  }
  /// A window whose end is not known yet (the live command's countdown):
  /// begin now, end with end_calibration().
  void begin_calibration(CalibrationStep step, Nanoseconds begin) {
    open_window(step, begin, Nanoseconds(std::numeric_limits<std::int64_t>::max()));
  }
  void end_calibration(CalibrationStep step, Nanoseconds end) {
    auto& pending = windows_[static_cast<std::size_t>(step)];
    if (!pending) return;
    pending->window.end = std::max(end, pending->window.begin);
  }
  /// world_q_sensor in the alignment pose (default: options.calibration's).
  void set_alignment_pose(const Quaterniond& world_q_sensor_aligned) {
    world_q_sensor_aligned_ = world_q_sensor_aligned;
  }
  /// Turns the skeleton's rest pose into the default pose (facing the board).
  void set_rest_pose(const Quaterniond& world_q_rest_pose) { world_q_rest_pose_ = world_q_rest_pose; }
  /// A calibration known beforehand (an earlier session, or Replay's offline one).
  void set_calibration(std::string_view sensor, const CalibratedSensord& calibration) {
    WatchChannel* channel = find_watch(sensor);
    if (!channel) {
      if (watches_.size() >= options_.max_watches) return;
      channel = &add_watch(sensor);
    }
    channel->world_q_earth = calibration.world_q_earth();
    channel->sensor_q_bone = calibration.sensor_q_bone();
  }
  /// Which bone a watch drives (nullopt: none); replaces the watch that had the role.
  void assign_role(std::string_view sensor, std::optional<OrientationSource> role) {
    PRESENTPOSTURES_ASSERT(role != OrientationSource::kinect, "assign_role: a watch drives a watch role");
    WatchChannel* channel = find_watch(sensor);
    if (!channel) {
      if (watches_.size() >= options_.max_watches) return;
      channel = &add_watch(sensor);
    }
    if (role)
      for (auto& other : watches_)
        if (other.role == role && &other != channel) other.role.reset();
    channel->role = role;
  }
  void set_dominant(kinect_v2::Side dominant) {
    dominant_ = dominant;
    events_.dominant = dominant;
    rebuild_setups();
  }
  void set_board(const BoardPlacement<double>& board) { board_ = board; }

  // --- presenter -----------------------------------------------------------

  /// Pins the presenter to `tracking_id` (it need not be in view yet, and
  /// stays the presenter while out of view); nullopt returns to the rule.
  void set_presenter(std::optional<std::uint64_t> tracking_id) {
    pinned_ = tracking_id;
    if (tracking_id) change_presenter(tracking_id);
    select_presenter();
  }
  std::optional<std::uint64_t> presenter() const { return presenter_; }

  // --- outputs -------------------------------------------------------------

  /// The next frame out, if any (moved into `frame`).
  bool pull(LiveFrame& frame) {
    if (frames_.empty()) return false;
    frame = std::move(frames_.front());
    frames_.pop_front();
    return true;
  }
  std::size_t frames_ready() const { return frames_.size(); }

  /// The next calibration report, if any.
  std::optional<CalibrationReport> pull_report() {
    if (reports_.empty()) return std::nullopt;
    CalibrationReport report = std::move(reports_.front());
    reports_.pop_front();
    return report;
  }

  // --- state ---------------------------------------------------------------

  const LiveOptions& options() const { return options_; }
  const FrameGrid& grid() const { return grid_; }
  const LiveCounters& counters() const { return counters_; }
  /// The index of the next frame to leave (nullopt before the first sample).
  std::optional<std::int64_t> next_frame() const { return next_frame_; }
  const Skeleton<double>& skeleton() const { return skeleton_; }
  const SessionEvents& events() const { return events_; }
  kinect_v2::Side dominant() const { return dominant_; }
  std::vector<std::uint64_t> bodies() const {
    std::vector<std::uint64_t> out;
    for (const auto& body : bodies_) out.push_back(body.tracking_id);
    return out;
  }
  std::vector<WatchStatus> watches() const {
    std::vector<WatchStatus> out;
    for (const auto& w : watches_) {
      WatchStatus s;
      s.sensor = w.sensor;
      s.role = w.role;
      s.calibration = w.state();
      if (w.state() == CalibrationState::calibrated)
        s.sensor_calibration = CalibratedSensord(*w.world_q_earth, *w.sensor_q_bone);
      s.packets = w.packets;
      s.last_receive = w.last_receive;
      s.clock = w.clock.diagnostics();
      out.push_back(std::move(s));
    }
    return out;
  }
  BufferCounts buffered() const {
    BufferCounts b;
    b.watches = watches_.size();
    b.bodies = bodies_.size();
    for (const auto& w : watches_) {
      b.watch_samples += w.samples.size();
      b.window_samples += w.window_samples[0].size() + w.window_samples[1].size();
      b.clock_segments += w.clock.segment_count();
    }
    for (const auto& body : bodies_) b.body_frames += body.frames.size();
    b.clock_segments += kinect_clock_.segment_count();
    b.bone_length_frames = bone_length_samples_.size();
    b.queued_frames = frames_.size();
    b.queued_reports = reports_.size();
    return b;
  }

  // --- offline refinement (Replay) ----------------------------------------

  /// Maps this watch's timestamps with `clock` (e.g. the final fit of a
  /// first pass over a log) instead of the online fit; segments are still
  /// found online, so `clock` must come from the same packets.
  void set_watch_clock(std::string_view sensor, const ClockEstimator& clock) {
    WatchChannel* channel = find_watch(sensor);
    if (!channel) {
      if (watches_.size() >= options_.max_watches) return;
      channel = &add_watch(sensor);
    }
    channel->fixed_clock = clock;
  }
  void set_kinect_clock(const ClockEstimator& clock) { fixed_kinect_clock_ = clock; }
  /// The fused corrections do not learn before t (a replay knows where its
  /// calibration windows end before it reads them).
  void hold_learning_until(Nanoseconds t) { learn_after_ = std::max(learn_after_, t); }

 private:
  struct PendingWindow {
    Window window;
    Quaterniond reference;  ///< world_q_sensor_aligned, or world_q_rest_pose, when opened
  };

  struct WatchChannel {
    std::string sensor;
    std::optional<OrientationSource> role;
    ClockEstimator clock;
    std::optional<ClockEstimator> fixed_clock;
    std::deque<detail::WatchSampleTQ> samples;  ///< time-sorted
    std::array<std::vector<Quaterniond>, 2> window_samples;
    std::optional<Quaterniond> world_q_earth, sensor_q_bone;
    std::uint64_t packets = 0;
    Nanoseconds last_receive{0};
    CalibrationState state() const {
      if (!world_q_earth) return CalibrationState::uncalibrated;
      return sensor_q_bone ? CalibrationState::calibrated : CalibrationState::aligned;
    }
  };

  struct BodyChannel {
    std::uint64_t tracking_id = 0;
    std::deque<detail::BodySampleT> frames;  ///< time-sorted
    Nanoseconds last_receive{0};
    std::size_t consecutive_tracked = 0;
    double depth = std::numeric_limits<double>::infinity();
  };

  /// A setup's model, its fused arm (which refers to the model's skeleton:
  /// the struct never moves) and the previous body, for bones with nothing.
  struct SetupState {
    SetupModeld model;
    std::optional<FusedArm> fused;
    std::optional<kinect_v2::BodyPose<double>> last_body;
    std::vector<bool> below_anchor;  ///< per joint: follows the setup's chain
    SetupState(const Skeleton<double>& skeleton, Setup setup, kinect_v2::Side dominant, KinectTraceMode mode)
        : model(skeleton, setup, dominant, mode) {}
  };

  static constexpr Nanoseconds never{std::numeric_limits<std::int64_t>::min()};

  PushStatus count(PushStatus status) {
    switch (status) {
      case PushStatus::late: ++counters_.late; break;
      case PushStatus::duplicate: ++counters_.duplicate; break;
      case PushStatus::invalid: ++counters_.invalid; break;
      case PushStatus::channel_cap: ++counters_.channel_cap; break;
      case PushStatus::accepted: break;
    }
    return status;
  }

  void note_receive(Nanoseconds receive_time) {
    newest_receive_ = std::max(newest_receive_, receive_time);
    forget_silent_bodies(newest_receive_);
  }

  WatchChannel* find_watch(std::string_view sensor) {
    for (auto& w : watches_)
      if (w.sensor == sensor) return &w;
    return nullptr;
  }
  WatchChannel& add_watch(std::string_view sensor) {
    WatchChannel channel;
    channel.sensor = std::string(sensor);
    channel.clock = ClockEstimator(options_.watch_clock);
    const auto role = events_.roles.find(channel.sensor);
    if (role != events_.roles.end()) channel.role = role->second;
    watches_.push_back(std::move(channel));
    return watches_.back();
  }
  BodyChannel* find_body(std::uint64_t tracking_id) {
    for (auto& b : bodies_)
      if (b.tracking_id == tracking_id) return &b;
    return nullptr;
  }

  Nanoseconds last_out_time() const { return next_frame_ ? grid_.time(*next_frame_ - 1) : never; }

  PushStatus insert_watch_sample(WatchChannel& channel, Nanoseconds t, const Quaterniond& q) {
    if (next_frame_ && t <= last_out_time()) return count(PushStatus::late);
    auto& buffer = channel.samples;
    const auto at =
        std::upper_bound(buffer.begin(), buffer.end(), t,
                         [](Nanoseconds time, const detail::WatchSampleTQ& s) { return time < s.time; });
    if (at != buffer.begin() && std::prev(at)->time == t) return count(PushStatus::duplicate);
    // Each sample on its predecessor's hemisphere, so eq. (6) takes the short way.
    const Quaterniond aligned = at != buffer.begin() ? aligned_to(q, std::prev(at)->q) : q;
    const auto inserted = buffer.insert(at, {t, aligned});
    for (auto next = std::next(inserted), previous = inserted; next != buffer.end(); previous = next++)
      next->q = aligned_to(next->q, previous->q);
    note_first(t);
    return PushStatus::accepted;
  }

  PushStatus insert_body_sample(BodyChannel& channel, detail::BodySampleT sample) {
    if (next_frame_ && sample.time <= last_out_time()) return count(PushStatus::late);
    auto& buffer = channel.frames;
    const Nanoseconds t = sample.time;
    const auto at =
        std::upper_bound(buffer.begin(), buffer.end(), t,
                         [](Nanoseconds time, const detail::BodySampleT& s) { return time < s.time; });
    if (at != buffer.begin() && std::prev(at)->time == t) return count(PushStatus::duplicate);
    buffer.insert(at, std::move(sample));
    note_first(t);
    return PushStatus::accepted;
  }

  void note_first(Nanoseconds t) {
    if (next_frame_) return;
    first_sample_ = first_sample_ ? std::min(*first_sample_, t) : t;
  }

  // --- presenter and bodies --------------------------------------------------

  void forget_silent_bodies(Nanoseconds now) {
    for (auto it = bodies_.begin(); it != bodies_.end();) {
      if (now - it->last_receive > options_.body_timeout) {
        ++counters_.forgotten_bodies;
        if (presenter_ == it->tracking_id && !pinned_) change_presenter(std::nullopt);
        it = bodies_.erase(it);
      } else {
        ++it;
      }
    }
  }

  void select_presenter() {
    if (pinned_) {
      if (presenter_ != pinned_) change_presenter(pinned_);
      return;
    }
    if (presenter_ && find_body(*presenter_)) return;  // kept while in view
    const BodyChannel* best = nullptr;
    for (const auto& body : bodies_)
      if (body.consecutive_tracked >= options_.presenter.min_tracked_frames &&
          (!best || body.depth < best->depth))
        best = &body;
    if (best) change_presenter(best->tracking_id);
  }

  void change_presenter(std::optional<std::uint64_t> tracking_id) {
    if (presenter_ == tracking_id) return;
    if (presenter_ || tracking_id) ++counters_.presenter_changes;
    presenter_ = tracking_id;
    // A new person: new bone lengths, new fused corrections.
    if (!options_.skeleton) {
      bone_length_samples_.clear();
      if (bone_lengths_estimated_) {
        skeleton_ = kinect_v2::skeleton<double>();
        bone_lengths_estimated_ = false;
      }
    }
    rebuild_setups();
  }

  void collect_bone_lengths(const kinect_v2::Body& body) {
    if (bone_lengths_estimated_) return;
    bone_length_samples_.push_back(kinect_v2::tracked_positions<double>(body));
    if (bone_length_samples_.size() < std::max<std::size_t>(1, options_.bone_length_frames)) return;
    skeleton_ = kinect_v2::skeleton<double>();
    apply_bone_lengths(skeleton_, estimate_bone_lengths(skeleton_, bone_length_samples_));
    bone_length_samples_.clear();
    bone_length_samples_.shrink_to_fit();
    bone_lengths_estimated_ = true;
    rebuild_setups();
  }

  void rebuild_setups() {
    setups_.clear();
    for (const Setup setup : options_.setups) {
      auto state = std::make_unique<SetupState>(skeleton_, setup, dominant_, options_.kinect_mode);
      if (setup == Setup::fused) state->fused.emplace(state->model.skeleton(), dominant_, options_.fusion);
      // Joints below the chain's anchor follow the chain (the anchor itself is the Kinect's).
      const std::size_t anchor = setup == Setup::fused ? kinect_v2::index(kinect_v2::shoulder(dominant_))
                                                       : state->model.anchor_joint();
      state->below_anchor.assign(kinect_v2::joint_count, false);
      for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
        for (std::size_t b = skeleton_.bone(j).parent; b != no_parent; b = skeleton_.bone(b).parent)
          if (b == anchor) state->below_anchor[j] = true;
      setups_.push_back(std::move(state));
    }
  }

  // --- calibration -----------------------------------------------------------

  void open_window(CalibrationStep step, Nanoseconds begin, Nanoseconds end) {
    const std::size_t s = static_cast<std::size_t>(step);
    if (windows_[s]) decide(step, "replaced by a newer window before it was decided");
    const Quaterniond reference =
        step == CalibrationStep::alignment ? world_q_sensor_aligned_ : world_q_rest_pose_;
    windows_[s] = PendingWindow{{begin, end}, reference};
    for (auto& w : watches_) w.window_samples[s].clear();
  }

  void collect_windows(WatchChannel& channel, Nanoseconds t, const Quaterniond& q) {
    for (std::size_t s = 0; s < windows_.size(); ++s) {
      if (!windows_[s] || !windows_[s]->window.contains(t)) continue;
      if (channel.window_samples[s].size() >= options_.max_window_samples) {
        ++counters_.window_overflow;
        continue;
      }
      channel.window_samples[s].push_back(q);
    }
  }

  /// Decides a pending window for every watch and reports each result.
  /// `refusal`: refuse all (a replaced window) instead of estimating.
  void decide(CalibrationStep step, const char* refusal = nullptr) {
    const std::size_t s = static_cast<std::size_t>(step);
    const PendingWindow pending = *windows_[s];
    windows_[s].reset();
    learn_after_ = std::max(learn_after_, pending.window.end);
    CalibrationOptionsd calibration = options_.calibration;
    if (step == CalibrationStep::alignment) calibration.world_q_sensor_aligned = pending.reference;
    for (auto& w : watches_) {
      CalibrationReport report;
      report.sensor = w.sensor;
      report.role = w.role;
      report.step = step;
      report.window = pending.window;
      report.decided_at = next_frame_ ? grid_.time(*next_frame_) : Nanoseconds(0);
      auto& samples = w.window_samples[s];
      const std::string name = step == CalibrationStep::alignment ? "alignment pose" : "default pose";
      if (refusal) {
        report.estimate.refusal = name + ": " + refusal;
      } else if (samples.size() < options_.min_window_samples) {
        report.estimate.quality.sample_count = samples.size();
        report.estimate.refusal = name + ": " + std::to_string(samples.size()) +
                                  " samples in the window (at least " +
                                  std::to_string(options_.min_window_samples) + " needed)";
      } else if (step == CalibrationStep::alignment) {
        report.estimate = estimate_coordinate_offset(samples, calibration);
        if (report.estimate) w.world_q_earth = *report.estimate.offset;
      } else if (!w.world_q_earth) {
        report.estimate.refusal = name + ": no coordinate offset yet (take the alignment pose first)";
      } else if (!w.role) {
        report.estimate.refusal = name + ": the watch has no bone (bone_assignment / assign_role)";
      } else {
        const std::size_t bone = watch_bone(*w.role);
        const Quaterniond world_q_bone_default = pending.reference * skeleton_.bone(bone).world_q_bone_rest;
        report.estimate = estimate_bone_offset(*w.world_q_earth, samples, world_q_bone_default, calibration);
        if (report.estimate) w.sensor_q_bone = *report.estimate.offset;
      }
      samples.clear();
      samples.shrink_to_fit();
      report.state = w.state();
      if (reports_.size() >= options_.max_queued_reports) {
        reports_.pop_front();
        ++counters_.dropped_reports;
      }
      reports_.push_back(std::move(report));
    }
  }

  std::size_t watch_bone(OrientationSource role) const {
    return kinect_v2::index(role == OrientationSource::wrist_watch ? kinect_v2::wrist(dominant_)
                                                                   : kinect_v2::elbow(dominant_));
  }

  // --- frames ----------------------------------------------------------------

  /// The channels a frame waits for: the presenter and the watches with a
  /// role; with none of them, every watch known and every body in view.
  bool determined(Nanoseconds t) const {
    bool any = false, all = true;
    const auto check = [&](Nanoseconds newest) {
      any = true;
      all = all && newest >= t;
    };
    if (presenter_) {
      if (const BodyChannel* body = find_body_const(*presenter_); body && !body->frames.empty())
        check(body->frames.back().time);
      else
        check(never);
    }
    for (const auto& w : watches_)
      if (w.role) check(w.samples.empty() ? never : w.samples.back().time);
    if (any) return all;
    for (const auto& w : watches_) check(w.samples.empty() ? never : w.samples.back().time);
    for (const auto& body : bodies_)
      if (!body.frames.empty()) check(body.frames.back().time);
    return any && all;
  }

  const BodyChannel* find_body_const(std::uint64_t tracking_id) const {
    for (const auto& b : bodies_)
      if (b.tracking_id == tracking_id) return &b;
    return nullptr;
  }

  /// The latest sample time of any channel (the end for finish()).
  std::optional<Nanoseconds> latest_sample() const {
    std::optional<Nanoseconds> latest;
    const auto see = [&](Nanoseconds t) { latest = latest ? std::max(*latest, t) : t; };
    for (const auto& w : watches_)
      if (!w.samples.empty()) see(w.samples.back().time);
    for (const auto& body : bodies_)
      if (!body.frames.empty()) see(body.frames.back().time);
    return latest;
  }

  /// The earliest time at which some channel has something for a frame at or after t.
  std::optional<Nanoseconds> earliest_data_at_or_after(Nanoseconds t) const {
    std::optional<Nanoseconds> earliest;
    const auto see = [&](Nanoseconds sample_time, Nanoseconds last_time) {
      if (last_time + options_.max_hold < t) return;  // ends before t
      const Nanoseconds from = std::max(t, std::min(sample_time, last_time));
      earliest = earliest ? std::min(*earliest, from) : from;
    };
    for (const auto& w : watches_)
      if (!w.samples.empty()) see(w.samples.front().time, w.samples.back().time);
    for (const auto& body : bodies_)
      if (!body.frames.empty()) see(body.frames.front().time, body.frames.back().time);
    return earliest;
  }

  void release() {
    if (!next_frame_) {
      if (!first_sample_) return;
      next_frame_ = options_.first_frame ? *options_.first_frame : grid_.first_at_or_after(*first_sample_);
    }
    const Nanoseconds deadline = newest_receive_ == never ? never : newest_receive_ - options_.max_latency;
    // finish(): every frame up to the latest sample is due as well.
    const std::optional<Nanoseconds> end = finishing_ ? latest_sample() : std::nullopt;
    const Nanoseconds due_until = end ? std::max(deadline, *end) : deadline;
    for (;;) {
      const Nanoseconds t = grid_.time(*next_frame_);
      const bool due = t <= due_until;
      const bool ready = determined(t + options_.min_latency);
      if (!due && !ready) return;
      // Windows that ended before this frame are decided before it leaves.
      for (std::size_t s = 0; s < windows_.size(); ++s)
        if (windows_[s] && windows_[s]->window.end < t) decide(static_cast<CalibrationStep>(s));
      // Frames no channel has anything for are skipped, as far as they are due.
      if (const auto data = earliest_data_at_or_after(t); !data || *data > t) {
        std::int64_t to = data ? grid_.first_at_or_after(*data) : std::numeric_limits<std::int64_t>::max();
        if (due_until != never) to = std::min(to, grid_.last_at_or_before(due_until) + 1);
        if (to > *next_frame_) {
          counters_.skipped_frames += static_cast<std::uint64_t>(to - *next_frame_);
          next_frame_ = to;
          continue;
        }
      }
      emit(*next_frame_, t, !ready);
      ++*next_frame_;
      prune(t);
    }
  }

  /// Drops samples no later frame needs: all before the last one at or before t.
  void prune(Nanoseconds t) {
    for (auto& w : watches_)
      while (w.samples.size() >= 2 && w.samples[1].time <= t) w.samples.pop_front();
    for (auto& body : bodies_)
      while (body.frames.size() >= 2 && body.frames[1].time <= t) body.frames.pop_front();
  }

  struct WatchValue {
    InputState state = InputState::missing;
    std::optional<Quaterniond> q;
  };

  WatchValue watch_at(const WatchChannel& w, Nanoseconds t) const {
    WatchValue value;
    const auto [before, after] = detail::bracket(w.samples, t);
    if (!before) return value;
    if (before->time == t ||
        (after && (!options_.watch_max_gap || after->time - before->time <= *options_.watch_max_gap))) {
      value.state = InputState::fresh;
      value.q = before->time == t ? before->q
                                  : slerp(before->q, after->q,
                                          static_cast<double>((t - before->time).count()) /
                                              static_cast<double>((after->time - before->time).count()));
    } else if (t - before->time <= options_.max_hold) {
      value.state = InputState::held;
      value.q = before->q;
    }
    return value;
  }

  /// The presenter's body at t into setup_frame_ and states_; its state.
  InputState body_at(Nanoseconds t) {
    for (auto& p : setup_frame_.kinect_position) p.reset();
    auto& kinect_q = setup_frame_.world_q_bone[static_cast<std::size_t>(OrientationSource::kinect)];
    for (auto& q : kinect_q) q.reset();
    states_.fill(kinect_v2::TrackingState::NotTracked);
    const BodyChannel* body = presenter_ ? find_body_const(*presenter_) : nullptr;
    if (!body) return InputState::missing;
    const auto [before, after] = detail::bracket(body->frames, t);
    if (!before) return InputState::missing;
    if (before->time != t && after && after->time - before->time <= options_.kinect_max_gap) {
      const double s = static_cast<double>((t - before->time).count()) /
                       static_cast<double>((after->time - before->time).count());
      for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
        setup_frame_.kinect_position[j] = (1 - s) * before->position[j] + s * after->position[j];
        states_[j] = std::min(before->state[j], after->state[j]);
        if (before->q[j] && after->q[j]) kinect_q[j] = slerp(*before->q[j], *after->q[j], s);
      }
      return InputState::fresh;
    }
    const bool exact = before->time == t;
    if (!exact && t - before->time > options_.max_hold) return InputState::missing;
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      setup_frame_.kinect_position[j] = before->position[j];
      states_[j] = before->state[j];
      kinect_q[j] = before->q[j];
    }
    return exact ? InputState::fresh : InputState::held;
  }

  void emit(std::int64_t k, Nanoseconds t, bool at_deadline) {
    if (frames_.size() >= options_.max_queued_frames) {
      frames_.pop_front();
      ++counters_.dropped_frames;
    }
    frames_.emplace_back();
    LiveFrame& out = frames_.back();
    out.index = k;
    out.time = t;
    out.presenter = presenter_;
    out.quality.deadline = at_deadline;
    out.quality.bone_lengths_estimated = bone_lengths_estimated_;
    out.quality.kinect = body_at(t);
    out.joint_state = states_;
    for (const OrientationSource role : {OrientationSource::wrist_watch, OrientationSource::arm_watch})
      for (auto& q : setup_frame_.world_q_bone[static_cast<std::size_t>(role)]) q.reset();
    out.watches.resize(watches_.size());
    for (std::size_t i = 0; i < watches_.size(); ++i) {
      const WatchChannel& w = watches_[i];
      WatchOutput& o = out.watches[i];
      const WatchValue value = watch_at(w, t);
      o.sensor = w.sensor;
      o.role = w.role;
      o.state = value.state;
      o.earth_q_sensor = value.q;
      o.calibration = w.state();
      o.world_q_bone.reset();
      if (value.q && o.calibration == CalibrationState::calibrated)
        o.world_q_bone = CalibratedSensord(*w.world_q_earth, *w.sensor_q_bone).world_q_bone(*value.q);
      if (!w.role) continue;
      const std::size_t r = *w.role == OrientationSource::wrist_watch ? 0 : 1;
      out.quality.watch[r] = value.state;
      out.quality.calibrated[r] = o.calibration == CalibrationState::calibrated;
      setup_frame_.orientation(*w.role, watch_bone(*w.role)) = o.world_q_bone;
    }
    out.quality.stale_inputs = (presenter_ && out.quality.kinect != InputState::fresh ? 1u : 0u);
    for (const auto& w : watches_)
      if (w.role) {
        const std::size_t r = *w.role == OrientationSource::wrist_watch ? 0 : 1;
        out.quality.stale_inputs += out.quality.watch[r] != InputState::fresh ? 1u : 0u;
      }
    const bool in_window = std::any_of(windows_.begin(), windows_.end(),
                                       [&](const auto& w) { return w && t >= w->window.begin; });
    const bool learn = !in_window && t > learn_after_;
    out.quality.learning = learn;
    out.setups.resize(setups_.size());
    for (std::size_t s = 0; s < setups_.size(); ++s) emit_setup(*setups_[s], t, learn, out.setups[s]);
    ++counters_.frames;
    if (at_deadline) ++counters_.deadline_frames;
  }

  void emit_setup(SetupState& state, Nanoseconds t, bool learn, SetupOutput& out) {
    const SetupModeld& model = state.model;
    out.setup = model.setup();
    out.wrist =
        state.fused ? state.fused->update(t, setup_frame_, states_, learn) : model.trace(setup_frame_);
    out.wrist_board.reset();
    if (out.wrist.position && board_) out.wrist_board = board_->board_from_world(*out.wrist.position);
    out.body = body_pose(model, state.last_body);
    if (state.fused && out.body && out.wrist.position) {
      out.body->world_q_bone[state.fused->upper_arm_bone()] = state.fused->upper_arm();
      out.body->world_q_bone[state.fused->forearm_bone()] = state.fused->forearm();
    }
    state.last_body = out.body;
    // Sources and positions.
    const auto& sources = model.sources();
    const Skeleton<double>& skeleton = model.skeleton();
    for (std::size_t b = 0; b < kinect_v2::joint_count; ++b)
      out.bone_source[b] = setup_frame_.orientation(sources[b], b) ? sources[b] : OrientationSource::kinect;
    const std::size_t wrist = model.traced_joint();
    for (const std::size_t j : skeleton.evaluation_order()) {
      const std::size_t parent = skeleton.bone(j).parent;
      if (!state.below_anchor[j] || parent == no_parent) {
        out.joint_position[j] = setup_frame_.kinect_position[j];
      } else if (j == wrist) {
        out.joint_position[j] = out.wrist.position;
      } else if (out.joint_position[parent] && out.body) {
        out.joint_position[j] =
            *out.joint_position[parent] + skeleton.bone_vector(j, out.body->world_q_bone[j]);
      } else {
        out.joint_position[j].reset();
      }
    }
  }

  /// As Replay: each bone from its source, else the Kinect; leaves from
  /// their parent; a bone with nothing keeps the previous frame's.
  std::optional<kinect_v2::BodyPose<double>> body_pose(
      const SetupModeld& model, const std::optional<kinect_v2::BodyPose<double>>& previous) const {
    const std::size_t root = kinect_v2::index(kinect_v2::JointType::SpineBase);
    if (!setup_frame_.kinect_position[root] && !previous) return std::nullopt;
    kinect_v2::BodyPose<double> pose;
    pose.root_position =
        setup_frame_.kinect_position[root] ? *setup_frame_.kinect_position[root] : previous->root_position;
    pose.world_q_bone.resize(kinect_v2::joint_count);
    const auto resolved = model.orientations(setup_frame_);
    const Skeleton<double>& skeleton = model.skeleton();
    for (const std::size_t b : skeleton.evaluation_order()) {
      std::optional<Quaterniond> q = resolved[b];
      if (!q) q = setup_frame_.orientation(OrientationSource::kinect, b);
      if (!q && kinect_v2::is_leaf(static_cast<kinect_v2::JointType>(b)) &&
          skeleton.bone(b).parent != no_parent)
        q = pose.world_q_bone[skeleton.bone(b).parent];
      if (!q && previous) q = previous->world_q_bone[b];
      if (!q) return std::nullopt;
      pose.world_q_bone[b] = *q;
      pose.derived[b] = !resolved[b].has_value();
    }
    return pose;
  }

  LiveOptions options_;
  FrameGrid grid_;
  SessionEvents events_;
  std::deque<WatchChannel> watches_;  // deque: references stay valid as watches are added
  std::vector<BodyChannel> bodies_;
  ClockEstimator kinect_clock_;
  std::optional<ClockEstimator> fixed_kinect_clock_;
  Skeleton<double> skeleton_;
  bool bone_lengths_estimated_ = false;
  std::vector<std::vector<std::optional<Eigen::Vector3d>>> bone_length_samples_;
  kinect_v2::Side dominant_ = kinect_v2::Side::right;
  std::optional<BoardPlacement<double>> board_;
  Quaterniond world_q_sensor_aligned_ = options_.calibration.world_q_sensor_aligned;
  Quaterniond world_q_rest_pose_ = Quaterniond::Identity();
  std::array<std::optional<PendingWindow>, 2> windows_;
  Nanoseconds learn_after_ = never;
  std::optional<std::uint64_t> presenter_, pinned_;
  std::vector<std::unique_ptr<SetupState>> setups_;
  SetupFrame<double> setup_frame_{kinect_v2::joint_count};
  std::array<kinect_v2::TrackingState, kinect_v2::joint_count> states_{};
  std::optional<Nanoseconds> first_sample_;
  std::optional<std::int64_t> next_frame_;
  Nanoseconds newest_receive_ = never;
  bool finishing_ = false;
  std::deque<LiveFrame> frames_;
  std::deque<CalibrationReport> reports_;
  LiveCounters counters_;
};

}  // namespace presentpostures::pipeline
