#pragma once

/// The session log: everything a capture session received (Kinect body
/// frames, watch packets) plus its events and settings, in one XDF file
/// (io/xdf.hpp), so that the session can be replayed later as if live. The
/// exact stream and channel layout is in docs/session-log.md.
///
/// Time stamps: XDF stores seconds as double. The writer takes the receive
/// time as integer nanoseconds on the recorder's monotonic clock and stores
/// t_ns / 1e9 correctly rounded; the reader returns llround(t_s * 1e9). That
/// round trip is exact for |t| < 2^22 s (48 days): the two roundings add at
/// most 1e9 * ulp(t_s)/2 + ulp(t_ns)/2 < 0.5 ns there. Beyond it a time stamp
/// may come back 1 ns off; the writer counts such samples and puts the count
/// in the stream footer (`<inexact_time_stamps>`), so nothing is lost silently.
/// Sensor time stamps (watch milliseconds, Kinect 100 ns ticks) are integers
/// stored in double channels, exact below 2^53.

#include <array>
#include <cmath>
#include <cstdint>
#include <istream>
#include <limits>
#include <map>
#include <optional>
#include <presentpostures/io/validate.hpp>
#include <presentpostures/io/xdf.hpp>
#include <presentpostures/time.hpp>
#include <presentpostures/version.hpp>
#include <string>
#include <string_view>
#include <tuple>
#include <variant>
#include <vector>

namespace presentpostures::io {

/// Kinect v2 joints in the SDK's JointType order (the channel order).
inline constexpr std::array<std::string_view, 25> kinect_joint_names{
    "SpineBase",     "SpineMid",    "Neck",      "Head",          "ShoulderLeft",
    "ElbowLeft",     "WristLeft",   "HandLeft",  "ShoulderRight", "ElbowRight",
    "WristRight",    "HandRight",   "HipLeft",   "KneeLeft",      "AnkleLeft",
    "FootLeft",      "HipRight",    "KneeRight", "AnkleRight",    "FootRight",
    "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight",  "ThumbRight"};

inline constexpr std::uint32_t watch_channel_count = 5;        ///< timestamp_ms, w, x, y, z
inline constexpr std::uint32_t kinect_channels_per_joint = 8;  ///< px py pz qw qx qy qz state
inline constexpr std::uint32_t kinect_channel_count = 3 + 25 * kinect_channels_per_joint;  ///< 203

/// Converts a receive time to XDF seconds (t_ns / 1e9, correctly rounded).
inline double to_xdf_seconds(Nanoseconds t) { return static_cast<double>(t.count()) / 1e9; }

/// Converts XDF seconds back to nanoseconds (nearest). Precondition: finite
/// and within the int64 nanosecond range.
inline Nanoseconds from_xdf_seconds(double seconds) {
  PRESENTPOSTURES_ASSERT(std::isfinite(seconds) && std::fabs(seconds) < 9.2e9, "time stamp out of range");
  return Nanoseconds(std::llround(seconds * 1e9));
}

/// One watch packet as received (the wire format's fields, unchanged).
struct WatchSample {
  Nanoseconds receive_time{0};
  std::uint32_t timestamp_ms = 0;         ///< the watch's own clock
  std::array<float, 4> wxyz{1, 0, 0, 0};  ///< earth_q_sensor, as sent (not normalised)
};

struct KinectJointSample {
  std::array<double, 3> position_m{0, 0, 0};           ///< Kinect camera space
  std::array<double, 4> orientation_wxyz{1, 0, 0, 0};  ///< camera_q_joint as the SDK reports it
  std::uint8_t tracking_state = 0;                     ///< 0 not tracked, 1 inferred, 2 tracked
};

/// One tracked body of one Kinect body frame.
struct KinectBodySample {
  Nanoseconds receive_time{0};
  std::int64_t relative_time_ticks = 0;  ///< the frame's RelativeTime, 100 ns ticks
  std::uint64_t tracking_id = 0;
  std::array<KinectJointSample, 25> joints{};
};

/// A session event or setting: a JSON object as text (see docs/session-log.md
/// for the names used), at a time on the receive clock.
struct SessionEvent {
  Nanoseconds time{0};
  std::string json;
};

enum class SessionStreamKind { watch, kinect_body, events, other };

inline const char* to_string(SessionStreamKind kind) {
  switch (kind) {
    case SessionStreamKind::watch: return "watch";
    case SessionStreamKind::kinect_body: return "kinect_body";
    case SessionStreamKind::events: return "events";
    case SessionStreamKind::other: return "other";
  }
  return "other";
}

struct SessionStream {
  std::uint32_t stream_id = 0;
  SessionStreamKind kind = SessionStreamKind::other;
  std::string source;           ///< watch: source address ("192.168.0.105")
  std::uint32_t sensor_id = 0;  ///< watch: the packet's sensor_id
  XdfStreamInfo info;
};

namespace detail {

inline std::vector<std::string> kinect_channel_labels() {
  std::vector<std::string> labels{"relative_time_ticks", "tracking_id_hi", "tracking_id_lo"};
  for (const auto name : kinect_joint_names)
    for (const char* suffix : {"_px", "_py", "_pz", "_qw", "_qx", "_qy", "_qz", "_state"})
      labels.push_back(std::string(name) + suffix);
  return labels;
}

inline std::optional<std::string_view> field(const XmlFields& fields, std::string_view name) {
  for (const auto& [key, text] : fields)
    if (key == name) return std::string_view(text);
  return std::nullopt;
}

}  // namespace detail

/// Which of our stream kinds a stream header describes (by the
/// `<presentpostures_stream>` element of its `<desc>` and its layout); anything
/// else is `other`. Throws InputError (no position) for a watch stream
/// without a valid sensor_id.
inline SessionStream classify_session_stream(std::uint32_t stream_id, const XdfStreamInfo& info) {
  SessionStream s;
  s.stream_id = stream_id;
  s.info = info;
  const std::string_view kind = detail::field(info.desc, "presentpostures_stream").value_or("");
  const auto numeric = [&](std::uint32_t channels) {
    return info.format == XdfFormat::double64 && info.channel_count == channels;
  };
  if (kind == "watch" && numeric(watch_channel_count)) {
    s.kind = SessionStreamKind::watch;
    s.source = std::string(detail::field(info.desc, "source").value_or(""));
    const auto id = detail::parse_uint_text(detail::field(info.desc, "sensor_id").value_or(""));
    if (!id || *id > 0xFFFFFFFFu) throw InputError({}, "watch stream without a valid sensor_id");
    s.sensor_id = static_cast<std::uint32_t>(*id);
  } else if (kind == "kinect_body" && numeric(kinect_channel_count)) {
    s.kind = SessionStreamKind::kinect_body;
  } else if (kind == "events" && info.format == XdfFormat::string && info.channel_count == 1) {
    s.kind = SessionStreamKind::events;
  }
  return s;
}

/// Writes a session log. Streams are created on first use: one per watch
/// (source, sensor_id), one for Kinect bodies, and the event stream at once.
/// `receive_clock` names the clock of all receive times (for example
/// "steady_clock" or "SO_TIMESTAMPNS"); it goes into the file header.
class SessionLogWriter {
 public:
  SessionLogWriter(const std::string& path, std::string_view receive_clock, XdfWriterOptions options = {})
      : xdf_(path, options,
             {{"presentpostures_session_log", "1"},
              {"writer", std::string("presentpostures ") + version_string},
              {"receive_clock", std::string(receive_clock)}}) {
    XdfStreamInfo info;
    info.name = "session events";
    info.type = "Markers";
    info.source_id = "presentpostures-events";
    info.format = XdfFormat::string;
    info.channel_count = 1;
    info.channel_labels = {"json"};
    info.desc = {{"presentpostures_stream", "events"}};
    events_ = add(info);
  }

  /// The stream of a watch; created (StreamHeader written) on first use.
  std::uint32_t watch_stream(std::string_view source, std::uint32_t sensor_id) {
    const auto key = std::make_pair(std::string(source), sensor_id);
    const auto it = watches_.find(key);
    if (it != watches_.end()) return it->second;
    const std::string identity = std::string(source) + "-" + std::to_string(sensor_id);
    XdfStreamInfo info;
    info.name = "watch " + identity;
    info.type = "Orientation";
    info.source_id = identity;
    info.format = XdfFormat::double64;
    info.channel_count = watch_channel_count;
    info.channel_labels = {"timestamp_ms", "w", "x", "y", "z"};
    info.desc = {{"presentpostures_stream", "watch"},
                 {"source", std::string(source)},
                 {"sensor_id", std::to_string(sensor_id)},
                 {"quaternion", "earth_q_sensor w,x,y,z as sent (float32)"},
                 {"timestamp_unit", "ms"}};
    const std::uint32_t id = add(info);
    watches_.emplace(key, id);
    return id;
  }

  void write_watch(std::string_view source, std::uint32_t sensor_id, const WatchSample& sample) {
    const std::uint32_t id = watch_stream(source, sensor_id);
    const std::array<double, watch_channel_count> values{static_cast<double>(sample.timestamp_ms),
                                                         sample.wxyz[0], sample.wxyz[1], sample.wxyz[2],
                                                         sample.wxyz[3]};
    xdf_.push_sample(id, seconds(id, sample.receive_time), values.data(), values.size());
  }

  std::uint32_t kinect_stream() {
    if (kinect_ != 0) return kinect_;
    XdfStreamInfo info;
    info.name = "kinect_v2 bodies";
    info.type = "MoCap";
    info.source_id = "kinect_v2";
    info.format = XdfFormat::double64;
    info.channel_count = kinect_channel_count;
    info.nominal_srate = 30.0;
    info.channel_labels = detail::kinect_channel_labels();
    info.desc = {{"presentpostures_stream", "kinect_body"},
                 {"relative_time_unit", "100ns"},
                 {"position_unit", "m"},
                 {"frame", "Kinect camera space"},
                 {"quaternion", "camera_q_joint w,x,y,z"},
                 {"tracking_state", "0 not tracked, 1 inferred, 2 tracked"},
                 {"tracking_id", "hi * 2^32 + lo"}};
    kinect_ = add(info);
    return kinect_;
  }

  /// Precondition: tracking_state in 0..2, relative_time_ticks below 2^53.
  void write_kinect(const KinectBodySample& body) {
    const std::uint32_t id = kinect_stream();
    PRESENTPOSTURES_ASSERT(std::llabs(body.relative_time_ticks) < (std::int64_t{1} << 53),
                           "RelativeTime must be exact in a double");
    std::array<double, kinect_channel_count> values{};
    values[0] = static_cast<double>(body.relative_time_ticks);
    values[1] = static_cast<double>(body.tracking_id >> 32);
    values[2] = static_cast<double>(body.tracking_id & 0xFFFFFFFFu);
    std::size_t c = 3;
    for (const auto& joint : body.joints) {
      PRESENTPOSTURES_ASSERT(joint.tracking_state <= 2, "tracking state must be 0, 1 or 2");
      for (const double v : joint.position_m) values[c++] = v;
      for (const double v : joint.orientation_wxyz) values[c++] = v;
      values[c++] = joint.tracking_state;
    }
    xdf_.push_sample(id, seconds(id, body.receive_time), values.data(), values.size());
  }

  /// Precondition: `json` is one JSON object (not checked here).
  void write_event(Nanoseconds time, std::string_view json) {
    xdf_.push_string(events_, seconds(events_, time), json);
  }

  void flush_if_due() { xdf_.flush_if_due(); }
  void flush() { xdf_.flush(); }
  void close() {
    for (const auto& [id, count] : inexact_)
      xdf_.set_footer_fields(id, {{"inexact_time_stamps", std::to_string(count)}});
    xdf_.close();
  }

  XdfWriter& xdf() { return xdf_; }
  std::uint32_t events_stream() const { return events_; }

 private:
  std::uint32_t add(const XdfStreamInfo& info) { return xdf_.add_stream(info); }

  double seconds(std::uint32_t id, Nanoseconds t) {
    const double s = to_xdf_seconds(t);
    if (std::fabs(s) >= 9.2e9 || from_xdf_seconds(s) != t) ++inexact_[id];
    return s;
  }

  XdfWriter xdf_;
  std::uint32_t events_ = 0;
  std::uint32_t kinect_ = 0;
  std::map<std::pair<std::string, std::uint32_t>, std::uint32_t> watches_;
  std::map<std::uint32_t, std::uint64_t> inexact_;
};

/// One record of a session log, in file order.
struct SessionRecord {
  const SessionStream* stream = nullptr;
  std::variant<WatchSample, KinectBodySample, SessionEvent> data;
};

/// Streams through a session log sample by sample (bounded memory: one chunk
/// at a time). Streams that are not ours (for example other LSL streams in
/// a LabRecorder file) are listed in streams() and their samples skipped.
/// Malformed content throws InputError with the chunk's byte offset; a file
/// cut by a crash ends with end() == XdfEnd::truncated after every complete
/// chunk.
class SessionLogReader {
 public:
  SessionLogReader(std::istream& in, std::string source, XdfReaderLimits limits = {})
      : reader_(in, std::move(source), limits) {}

  std::optional<SessionRecord> next() {
    for (;;) {
      if (chunk_ != nullptr && index_ < chunk_->sample_count) return decode(index_++);
      chunk_ = nullptr;
      const XdfChunk* chunk = reader_.next();
      if (chunk == nullptr) return std::nullopt;
      if (chunk->tag == XdfTag::stream_header) classify(*chunk);
      if (chunk->tag == XdfTag::samples) {
        const SessionStream& s = streams_.at(chunk->stream_id);
        if (s.kind == SessionStreamKind::other) {
          skipped_samples_ += chunk->sample_count;
          continue;
        }
        chunk_ = chunk;
        index_ = 0;
      }
    }
  }

  const std::map<std::uint32_t, SessionStream>& streams() const { return streams_; }
  std::uint64_t skipped_samples() const { return skipped_samples_; }
  XdfReader& xdf() { return reader_; }

 private:
  [[noreturn]] void fail(const std::string& problem) const {
    throw InputError({reader_.source(), std::nullopt, std::nullopt, chunk_->offset}, problem);
  }

  void classify(const XdfChunk& chunk) {
    try {
      streams_[chunk.stream_id] = classify_session_stream(chunk.stream_id, *chunk.stream);
    } catch (const InputError& e) {
      throw InputError({reader_.source(), std::nullopt, std::nullopt, chunk.offset}, e.problem());
    }
  }

  template <typename Int>
  Int integer(double v, const char* what) const {
    if (!(v >= static_cast<double>(std::numeric_limits<Int>::min()) &&
          v <= static_cast<double>(std::numeric_limits<Int>::max()) && std::trunc(v) == v))
      fail(std::string(what) + " is not an integer in range");
    return static_cast<Int>(v);
  }

  SessionRecord decode(std::size_t i) {
    const SessionStream& s = streams_.at(chunk_->stream_id);
    const double t_s = chunk_->timestamps[i];
    // Within +-1e9 s (io::InputLimits), so that spans between two time stamps fit int64 nanoseconds.
    if (!std::isfinite(t_s) || std::fabs(t_s) > InputLimits::max_time_s)
      fail("time stamp " + detail::format_double(t_s) + " s of sample " + std::to_string(i) +
           " is not finite or beyond +-1e9 s");
    const Nanoseconds t = from_xdf_seconds(t_s);
    SessionRecord record;
    record.stream = &s;
    if (s.kind == SessionStreamKind::events) {
      check_utf8(chunk_->strings[i], {reader_.source(), std::nullopt, std::nullopt, chunk_->offset},
                 "event " + std::to_string(i) + " of the chunk");
      record.data = SessionEvent{t, chunk_->strings[i]};
      return record;
    }
    const double* v = chunk_->values.data() + i * s.info.channel_count;
    if (s.kind == SessionStreamKind::watch) {
      WatchSample w;
      w.receive_time = t;
      w.timestamp_ms = integer<std::uint32_t>(v[0], "watch timestamp_ms");
      for (std::size_t k = 0; k < 4; ++k) {
        const double value = v[1 + k];
        // Range first: converting a finite double beyond the float range is UB.
        if (std::isfinite(value) && std::fabs(value) > static_cast<double>(std::numeric_limits<float>::max()))
          fail("watch quaternion value is not a float32");
        const auto f = static_cast<float>(value);
        if (!(static_cast<double>(f) == value) && !std::isnan(value))
          fail("watch quaternion value is not a float32");
        w.wxyz[k] = f;
      }
      // A rotation, as the packet parser flags it (receive and live --record write only these).
      check_quaternion(v[1], v[2], v[3], v[4], {reader_.source(), std::nullopt, std::nullopt, chunk_->offset},
                       "watch sample " + std::to_string(i) + " of the chunk (" + printable_excerpt(s.source) +
                           "-" + std::to_string(s.sensor_id) + ")",
                       false, InputLimits::float_quaternion_norm_tolerance);
      record.data = w;
      return record;
    }
    KinectBodySample b;
    b.receive_time = t;
    if (!(std::fabs(v[0]) < 9007199254740992.0)) fail("relative_time_ticks out of range");
    b.relative_time_ticks = integer<std::int64_t>(v[0], "relative_time_ticks");
    b.tracking_id = (std::uint64_t{integer<std::uint32_t>(v[1], "tracking_id_hi")} << 32) |
                    integer<std::uint32_t>(v[2], "tracking_id_lo");
    for (std::size_t j = 0; j < 25; ++j) {
      const double* jv = v + 3 + j * kinect_channels_per_joint;
      auto& joint = b.joints[j];
      const InputPosition where{reader_.source(), std::nullopt, std::nullopt, chunk_->offset};
      const std::string what =
          "Kinect sample " + std::to_string(i) + " of the chunk, " + std::string(kinect_joint_names[j]);
      for (std::size_t c = 0; c < 3; ++c) check_position_m(jv[c], where, what);
      joint.position_m = {jv[0], jv[1], jv[2]};
      check_quaternion(jv[3], jv[4], jv[5], jv[6], where, what, true);
      joint.orientation_wxyz = {jv[3], jv[4], jv[5], jv[6]};
      joint.tracking_state = integer<std::uint8_t>(jv[7], "tracking state");
      if (joint.tracking_state > 2) fail("tracking state is not 0, 1 or 2");
    }
    record.data = b;
    return record;
  }

  XdfReader reader_;
  std::map<std::uint32_t, SessionStream> streams_;
  const XdfChunk* chunk_ = nullptr;
  std::size_t index_ = 0;
  std::uint64_t skipped_samples_ = 0;
};

}  // namespace presentpostures::io
