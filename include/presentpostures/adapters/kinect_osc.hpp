#pragma once

/// Kinect v2 bodies over OSC/UDP, in the format of the public KinectV2-OSC
/// sender (github.com/microcosm/KinectV2-OSC, Model/Network/MessageBuilder.cs
/// and BodySender.cs; default destination port 12345). Needs liblo (Debian
/// liblo-dev, pkg-config `liblo`); the core headers never include this one.
///
/// Wire format (one OSC message per UDP datagram, no bundles, sent for every
/// tracked body of every body frame, 30 Hz):
///   /bodies/{TrackingId}/joints/{JointType}  ,fffs  x y z trackingState
///   /bodies/{TrackingId}/hands/{Left|Right}  ,ss    handState handConfidence
/// TrackingId is the SDK's 64-bit id in decimal, JointType the SDK's joint
/// name ("SpineBase" ... "ThumbRight"), x y z CameraSpacePoint in metres,
/// trackingState "Tracked", "Inferred" or "NotTracked", handState "Unknown",
/// "NotTracked", "Open", "Closed" or "Lasso", handConfidence "Low" or "High".
/// The sender emits a body's 25 joints in JointType order, then its left and
/// right hand. There is no frame time stamp and no joint orientation.
///
/// Frame assembly (KinectOscAssembler), per tracking id; a body's open frame
/// is emitted
///  - complete: as soon as all 25 joints and both hands have arrived;
///  - repeated: when a joint or hand arrives that the open frame already has
///    (the next frame started: the open one is emitted as it is, then the
///    message opens the next frame);
///  - quiet_gap: from flush(now), once no message for that body has arrived
///    for options.frame_gap (the sender's frames are 33 ms apart and its 27
///    datagrams leave back to back, so a gap of a few ms ends a frame).
/// An emitted frame carries the receive time of its FIRST message (closest to
/// when the sender read the frame), which joints arrived, and NotTracked with
/// zero position for the joints that did not. Several bodies are assembled
/// independently; at most options.max_bodies frames are open at once.
///
/// Parsing: each datagram goes to liblo's lo_message_deserialise (address,
/// type tags, padding and arguments are checked there). liblo 0.31 has no
/// public bundle deserialiser and its server dispatcher queues bundles with a
/// future time tag without bound, so a bundle's framing (the "#bundle" header,
/// a time tag, size-prefixed elements) is split here and each element again
/// given to liblo; time tags are ignored (receive times are what counts).
/// Every datagram and message ends in exactly one counted outcome; malformed
/// input is rejected and counted, never a crash (tests/fuzz/fuzz_kinect_osc).

#include <lo/lo_lowlevel.h>
#include <poll.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <optional>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/adapters/smartwatch_udp.hpp>
#include <presentpostures/detail/posix_socket.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <string_view>
#include <vector>

namespace presentpostures::adapters {

using kinect_v2::joint_count;
using kinect_v2::JointType;
using kinect_v2::TrackingState;

/// KinectV2-OSC's default destination port.
inline constexpr std::uint16_t kinect_osc_default_port = 12345;

/// Why a datagram or message was rejected.
enum class OscRejection : std::uint8_t {
  not_osc,                 ///< liblo cannot deserialise it (truncated, bad padding or type tags), or empty
  oversized,               ///< datagram too long, bundle with too many elements or nested too deep
  unknown_address,         ///< neither /bodies/{id}/joints/{joint} nor /bodies/{id}/hands/{Left|Right}
  bad_tracking_id,         ///< not a decimal 64-bit integer
  unknown_joint,           ///< not one of the SDK's 25 joint names
  wrong_types,             ///< joints must be ,fffs and hands ,ss
  not_finite,              ///< NaN or infinite coordinate
  out_of_range,            ///< |coordinate| above options.max_abs_position_m
  unknown_tracking_state,  ///< not Tracked, Inferred or NotTracked
  unknown_hand_state,      ///< hand state or confidence not one of the SDK's names
  body_cap_reached,        ///< a new body while options.max_bodies frames are open
};
inline constexpr std::size_t osc_rejection_count = 11;

inline const char* to_string(OscRejection rejection) {
  switch (rejection) {
    case OscRejection::not_osc: return "not_osc";
    case OscRejection::oversized: return "oversized";
    case OscRejection::unknown_address: return "unknown_address";
    case OscRejection::bad_tracking_id: return "bad_tracking_id";
    case OscRejection::unknown_joint: return "unknown_joint";
    case OscRejection::wrong_types: return "wrong_types";
    case OscRejection::not_finite: return "not_finite";
    case OscRejection::out_of_range: return "out_of_range";
    case OscRejection::unknown_tracking_state: return "unknown_tracking_state";
    case OscRejection::unknown_hand_state: return "unknown_hand_state";
    case OscRejection::body_cap_reached: return "body_cap_reached";
  }
  return "unknown";
}

/// The SDK's HandState and TrackingConfidence, same names and values.
enum class HandState : std::uint8_t { Unknown = 0, NotTracked = 1, Open = 2, Closed = 3, Lasso = 4 };
enum class TrackingConfidence : std::uint8_t { Low = 0, High = 1 };

inline constexpr std::array<const char*, 5> hand_state_names{"Unknown", "NotTracked", "Open", "Closed",
                                                             "Lasso"};
inline constexpr std::array<const char*, 3> tracking_state_names{"NotTracked", "Inferred", "Tracked"};

struct KinectOscOptions {
  /// Most bodies with an open frame at once (the SDK tracks at most six).
  std::size_t max_bodies = 6;
  /// A body's open frame is emitted after this long without a message for it.
  Nanoseconds frame_gap = std::chrono::milliseconds(8);
  /// Longer datagrams are rejected as oversized (a KinectV2-OSC joint
  /// message is about 60 bytes).
  std::size_t max_datagram_bytes = 16384;
  /// Bundles with more elements (over all nesting levels) are rejected whole.
  std::size_t max_bundle_elements = 256;
  /// Deeper bundle nesting is rejected whole.
  std::size_t max_bundle_depth = 4;
  /// Coordinates beyond this are rejected (the sensor sees 0.5 to 8 m).
  double max_abs_position_m = 100;
};

/// Why a frame was emitted (see the file comment).
enum class FrameEnd : std::uint8_t { complete, repeated, quiet_gap };

inline const char* to_string(FrameEnd end) {
  switch (end) {
    case FrameEnd::complete: return "complete";
    case FrameEnd::repeated: return "repeated";
    case FrameEnd::quiet_gap: return "quiet_gap";
  }
  return "unknown";
}

struct HandData {
  bool received = false;
  HandState state = HandState::Unknown;
  TrackingConfidence confidence = TrackingConfidence::Low;
};

/// One body's frame as assembled from its messages.
struct OscBodyFrame {
  Nanoseconds receive_time{};       ///< of the frame's first message
  Nanoseconds last_receive_time{};  ///< of its last message
  /// Positions and tracking states as sent; orientation_xyzw is nullopt for
  /// every joint (the format has none; derive_orientations below fills them
  /// from the positions). Joints that did not arrive are NotTracked at 0.
  kinect_v2::Body body;
  std::uint32_t joints_received = 0;  ///< bit j: joint j arrived
  std::array<HandData, 2> hands{};    ///< left, right
  FrameEnd end = FrameEnd::complete;

  bool has_joint(JointType joint) const { return (joints_received >> kinect_v2::index(joint)) & 1u; }
  std::size_t joint_count_received() const {
    std::size_t n = 0;
    for (std::uint32_t m = joints_received; m != 0; m &= m - 1) ++n;
    return n;
  }
};

struct KinectOscCounters {
  std::uint64_t datagrams = 0;
  /// OSC messages found (a bundle holds several; a datagram or bundle
  /// rejected whole counts as one): messages == accepted + rejected_total().
  std::uint64_t messages = 0;
  std::uint64_t accepted = 0;                                 ///< messages taken into a frame
  std::array<std::uint64_t, osc_rejection_count> rejected{};  ///< by OscRejection
  std::array<std::uint64_t, 3> frames{};                      ///< emitted, by FrameEnd
  std::uint64_t missing_joints = 0;                           ///< over all emitted frames

  std::uint64_t rejected_count(OscRejection r) const { return rejected[static_cast<std::size_t>(r)]; }
  std::uint64_t rejected_total() const {
    std::uint64_t total = 0;
    for (const std::uint64_t n : rejected) total += n;
    return total;
  }
  std::uint64_t frames_total() const { return frames[0] + frames[1] + frames[2]; }
};

namespace kinect_osc_detail {

struct LoMessageDeleter {
  void operator()(void* message) const noexcept { lo_message_free(static_cast<lo_message>(message)); }
};

inline std::optional<std::uint64_t> parse_tracking_id(std::string_view text) {
  if (text.empty() || text.size() > 20) return std::nullopt;
  std::uint64_t value = 0;
  for (const char c : text) {
    if (c < '0' || c > '9') return std::nullopt;
    const auto digit = static_cast<std::uint64_t>(c - '0');
    if (value > (std::numeric_limits<std::uint64_t>::max() - digit) / 10) return std::nullopt;
    value = value * 10 + digit;
  }
  return value;
}

template <std::size_t N>
std::optional<std::size_t> name_index(const std::array<const char*, N>& names, std::string_view text) {
  for (std::size_t i = 0; i < N; ++i)
    if (text == names[i]) return i;
  return std::nullopt;
}

// liblo's argument pointers are only 4-byte aligned (OSC's padding) while
// lo_arg has 8-byte members: read them by copy, never through the union.
inline float arg_float(const lo_arg* arg) {
  float value = 0;
  std::memcpy(&value, static_cast<const void*>(arg), sizeof value);
  return value;
}
inline const char* arg_string(const lo_arg* arg) { return reinterpret_cast<const char*>(arg); }

inline std::uint32_t read_be32(const std::uint8_t* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}

}  // namespace kinect_osc_detail

/// Parses datagrams and assembles body frames; no sockets (the receiver
/// below and the fuzz target feed it). One thread.
class KinectOscAssembler {
 public:
  explicit KinectOscAssembler(const KinectOscOptions& options = {}) : options_(options) {
    PRESENTPOSTURES_ASSERT(options.max_bodies > 0, "KinectOscOptions::max_bodies must be positive");
    open_.reserve(options.max_bodies);
    scratch_.reserve(options.max_datagram_bytes);
  }

  /// Parses one datagram received at `receive_time`; calls on_frame(const
  /// OscBodyFrame&) for every frame it completes.
  template <class OnFrame>
  void handle_datagram(const std::uint8_t* data, std::size_t size, Nanoseconds receive_time,
                       OnFrame&& on_frame) {
    ++counters_.datagrams;
    if (size > options_.max_datagram_bytes) {
      ++counters_.messages;  // a datagram rejected whole counts as one message
      return reject(OscRejection::oversized);
    }
    if (is_bundle(data, size)) {
      std::size_t elements = 0;
      if (!bundle_fits(data, size, 0, elements)) {
        ++counters_.messages;
        return reject(OscRejection::oversized);
      }
      handle_bundle(data, size, receive_time, on_frame);
      return;
    }
    ++counters_.messages;
    handle_message(data, size, receive_time, on_frame);
  }

  /// Emits every open frame whose last message is older than options.frame_gap at `now`.
  template <class OnFrame>
  void flush(Nanoseconds now, OnFrame&& on_frame) {
    for (std::size_t i = 0; i < open_.size();) {
      if (now - open_[i].last_receive_time >= options_.frame_gap) {
        emit(i, FrameEnd::quiet_gap, on_frame);
      } else {
        ++i;
      }
    }
  }

  /// Emits every open frame (end of input).
  template <class OnFrame>
  void flush_all(OnFrame&& on_frame) {
    while (!open_.empty()) emit(0, FrameEnd::quiet_gap, on_frame);
  }

  /// The earliest time at which flush() would emit a frame; nullopt when none is open.
  std::optional<Nanoseconds> next_deadline() const {
    std::optional<Nanoseconds> earliest;
    for (const OscBodyFrame& frame : open_)
      if (!earliest || frame.last_receive_time + options_.frame_gap < *earliest)
        earliest = frame.last_receive_time + options_.frame_gap;
    return earliest;
  }

  std::size_t open_frames() const noexcept { return open_.size(); }
  const KinectOscCounters& counters() const noexcept { return counters_; }
  const KinectOscOptions& options() const noexcept { return options_; }

 private:
  static constexpr std::uint32_t all_joints = (1u << joint_count) - 1;

  static bool is_bundle(const std::uint8_t* data, std::size_t size) {
    return size >= 8 && std::memcmp(data, "#bundle", 8) == 0;
  }

  /// Checks a bundle's framing, its depth and its element count (over all
  /// levels) before anything is taken from it, so an oversized bundle is
  /// rejected whole. Element contents are checked by liblo later.
  bool bundle_fits(const std::uint8_t* data, std::size_t size, std::size_t depth,
                   std::size_t& elements) const {
    if (depth >= options_.max_bundle_depth) return false;
    for (std::size_t offset = 16; offset + 4 <= size;) {
      const std::uint32_t length = kinect_osc_detail::read_be32(data + offset);
      offset += 4;
      if (length > size - offset) return true;  // truncated: its elements are rejected as not_osc later
      if (++elements > options_.max_bundle_elements) return false;
      if (is_bundle(data + offset, length) && !bundle_fits(data + offset, length, depth + 1, elements))
        return false;
      offset += length;
    }
    return true;
  }

  template <class OnFrame>
  void handle_bundle(const std::uint8_t* data, std::size_t size, Nanoseconds receive_time,
                     OnFrame& on_frame) {
    if (size < 16 || size % 4 != 0) {
      ++counters_.messages;
      return reject(OscRejection::not_osc);
    }
    for (std::size_t offset = 16; offset < size;) {
      if (size - offset < 4) {
        ++counters_.messages;
        return reject(OscRejection::not_osc);
      }
      const std::uint32_t length = kinect_osc_detail::read_be32(data + offset);
      offset += 4;
      if (length > size - offset) {
        ++counters_.messages;
        return reject(OscRejection::not_osc);
      }
      if (is_bundle(data + offset, length)) {
        handle_bundle(data + offset, length, receive_time, on_frame);
      } else {
        ++counters_.messages;
        handle_message(data + offset, length, receive_time, on_frame);
      }
      offset += length;
    }
  }

  void reject(OscRejection rejection) { ++counters_.rejected[static_cast<std::size_t>(rejection)]; }

  template <class OnFrame>
  void handle_message(const std::uint8_t* data, std::size_t size, Nanoseconds receive_time,
                      OnFrame& on_frame) {
    if (size == 0 || data[0] != '/') return reject(OscRejection::not_osc);
    // liblo takes a mutable buffer; it is given a copy.
    scratch_.assign(data, data + size);
    int result = 0;
    const std::unique_ptr<void, kinect_osc_detail::LoMessageDeleter> message(
        lo_message_deserialise(scratch_.data(), scratch_.size(), &result));
    if (!message || result != 0) return reject(OscRejection::not_osc);
    const char* path_text = lo_get_path(scratch_.data(), static_cast<ssize_t>(scratch_.size()));
    if (path_text == nullptr) return reject(OscRejection::not_osc);
    const lo_message m = message.get();
    const std::string_view path(path_text);
    const char* types_text = lo_message_get_types(m);
    const std::string_view types(types_text != nullptr ? types_text : "");
    lo_arg** argv = lo_message_get_argv(m);

    constexpr std::string_view prefix = "/bodies/";
    if (path.substr(0, prefix.size()) != prefix) return reject(OscRejection::unknown_address);
    std::string_view rest = path.substr(prefix.size());
    const std::size_t slash = rest.find('/');
    if (slash == std::string_view::npos) return reject(OscRejection::unknown_address);
    const std::string_view id_text = rest.substr(0, slash);
    rest.remove_prefix(slash + 1);
    bool is_joint = false;
    std::string_view name;
    if (rest.substr(0, 7) == "joints/") {
      is_joint = true;
      name = rest.substr(7);
    } else if (rest.substr(0, 6) == "hands/") {
      name = rest.substr(6);
    } else {
      return reject(OscRejection::unknown_address);
    }
    const std::optional<std::uint64_t> tracking_id = kinect_osc_detail::parse_tracking_id(id_text);
    if (!tracking_id) return reject(OscRejection::bad_tracking_id);

    if (is_joint) {
      const std::optional<JointType> joint = kinect_v2::joint_from_name(name);
      if (!joint) return reject(OscRejection::unknown_joint);
      if (types != "fffs") return reject(OscRejection::wrong_types);
      std::array<double, 3> position{};
      for (std::size_t c = 0; c < 3; ++c) {
        position[c] = static_cast<double>(kinect_osc_detail::arg_float(argv[c]));
        if (!std::isfinite(position[c])) return reject(OscRejection::not_finite);
        if (std::fabs(position[c]) > options_.max_abs_position_m) return reject(OscRejection::out_of_range);
      }
      const auto state =
          kinect_osc_detail::name_index(tracking_state_names, kinect_osc_detail::arg_string(argv[3]));
      if (!state) return reject(OscRejection::unknown_tracking_state);
      OscBodyFrame* frame = open_frame(*tracking_id, receive_time, bit(*joint), false, 0, on_frame);
      if (frame == nullptr) return reject(OscRejection::body_cap_reached);
      kinect_v2::JointData& data_out = frame->body.joints[kinect_v2::index(*joint)];
      data_out.camera_position_m = position;
      data_out.tracking_state = static_cast<TrackingState>(*state);
      frame->joints_received |= bit(*joint);
    } else {
      std::size_t hand = 0;
      if (name == "Left") {
        hand = 0;
      } else if (name == "Right") {
        hand = 1;
      } else {
        return reject(OscRejection::unknown_address);
      }
      if (types != "ss") return reject(OscRejection::wrong_types);
      const auto state =
          kinect_osc_detail::name_index(hand_state_names, kinect_osc_detail::arg_string(argv[0]));
      const std::string_view confidence(kinect_osc_detail::arg_string(argv[1]));
      if (!state || (confidence != "Low" && confidence != "High"))
        return reject(OscRejection::unknown_hand_state);
      OscBodyFrame* frame = open_frame(*tracking_id, receive_time, 0, true, hand, on_frame);
      if (frame == nullptr) return reject(OscRejection::body_cap_reached);
      frame->hands[hand] = {true, static_cast<HandState>(*state),
                            confidence == "High" ? TrackingConfidence::High : TrackingConfidence::Low};
    }
    ++counters_.accepted;
    const std::size_t i = find(*tracking_id);
    if (open_[i].joints_received == all_joints && open_[i].hands[0].received && open_[i].hands[1].received)
      emit(i, FrameEnd::complete, on_frame);
  }

  static std::uint32_t bit(JointType joint) { return 1u << kinect_v2::index(joint); }

  std::size_t find(std::uint64_t tracking_id) const {
    for (std::size_t i = 0; i < open_.size(); ++i)
      if (open_[i].body.tracking_id == tracking_id) return i;
    return open_.size();
  }

  /// The open frame of `tracking_id` ready to take the part (a joint bit, or
  /// a hand): a repeated part first emits the open frame. nullptr at the body cap.
  template <class OnFrame>
  OscBodyFrame* open_frame(std::uint64_t tracking_id, Nanoseconds receive_time, std::uint32_t joint_bit,
                           bool is_hand, std::size_t hand, OnFrame& on_frame) {
    std::size_t i = find(tracking_id);
    if (i < open_.size()) {
      const bool repeated =
          is_hand ? open_[i].hands[hand].received : (open_[i].joints_received & joint_bit) != 0;
      if (repeated) {
        emit(i, FrameEnd::repeated, on_frame);
        i = open_.size();
      }
    }
    if (i == open_.size()) {
      if (open_.size() >= options_.max_bodies) return nullptr;
      open_.emplace_back();
      open_.back().body.tracking_id = tracking_id;
      open_.back().receive_time = receive_time;
    }
    open_[i].last_receive_time = receive_time;
    return &open_[i];
  }

  template <class OnFrame>
  void emit(std::size_t i, FrameEnd end, OnFrame& on_frame) {
    OscBodyFrame frame = std::move(open_[i]);
    open_.erase(open_.begin() + static_cast<std::ptrdiff_t>(i));
    frame.end = end;
    ++counters_.frames[static_cast<std::size_t>(end)];
    counters_.missing_joints += joint_count - frame.joint_count_received();
    on_frame(static_cast<const OscBodyFrame&>(frame));
  }

  KinectOscOptions options_;
  KinectOscCounters counters_;
  std::vector<OscBodyFrame> open_;
  std::vector<std::uint8_t> scratch_;
};

struct KinectOscReceiverOptions {
  /// IPv4 address to bind ("0.0.0.0": every interface).
  std::string bind_address = "0.0.0.0";
  /// 0 lets the kernel choose (read it back with port()).
  std::uint16_t port = kinect_osc_default_port;
  KinectOscOptions assembly;
};

/// A UDP socket that feeds a KinectOscAssembler; receive times are
/// steady_clock read right after each datagram is read. Poll it with
/// poll_once, or poll native_handle() yourself and call receive_available.
/// Throws InputError for an unparsable bind address, std::system_error for
/// socket errors. Not copyable or movable.
class KinectOscReceiver {
 public:
  explicit KinectOscReceiver(const KinectOscReceiverOptions& options = {})
      : options_(options), assembler_(options.assembly) {
    const std::optional<std::uint32_t> bind_ipv4 = parse_ipv4(options.bind_address);
    if (!bind_ipv4)
      throw InputError({"bind address", std::nullopt, std::nullopt, std::nullopt},
                       "not an IPv4 address: '" + options.bind_address + "'");
    socket_ = presentpostures::detail::open_udp_socket();
    const sockaddr_in local = presentpostures::detail::ipv4_socket_address(*bind_ipv4, options.port);
    if (::bind(socket_.get(), reinterpret_cast<const sockaddr*>(&local), sizeof local) != 0)
      presentpostures::detail::throw_errno("bind " + options.bind_address + ":" +
                                           std::to_string(options.port));
    sockaddr_in bound;
    socklen_t bound_size = sizeof bound;
    if (::getsockname(socket_.get(), reinterpret_cast<sockaddr*>(&bound), &bound_size) != 0)
      presentpostures::detail::throw_errno("getsockname");
    port_ = ntohs(bound.sin_port);
    // One byte more than accepted, so an oversized datagram is seen as such.
    buffer_.resize(options.assembly.max_datagram_bytes + 1);
  }

  KinectOscReceiver(const KinectOscReceiver&) = delete;
  KinectOscReceiver& operator=(const KinectOscReceiver&) = delete;

  /// Reads every queued datagram without waiting, then flushes quiet frames;
  /// returns the number of datagrams read.
  template <class OnFrame>
  std::size_t receive_available(OnFrame&& on_frame) {
    std::size_t count = 0;
    for (;;) {
      const ssize_t length = ::recv(socket_.get(), buffer_.data(), buffer_.size(), MSG_DONTWAIT | MSG_TRUNC);
      if (length < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) break;
        presentpostures::detail::throw_errno("recv");
      }
      ++count;
      assembler_.handle_datagram(buffer_.data(), static_cast<std::size_t>(length),
                                 presentpostures::detail::steady_now(), on_frame);
    }
    assembler_.flush(presentpostures::detail::steady_now(), on_frame);
    return count;
  }

  /// Waits up to `timeout` for a datagram, then receive_available.
  template <class OnFrame>
  std::size_t poll_once(Nanoseconds timeout, OnFrame&& on_frame) {
    pollfd descriptor{socket_.get(), POLLIN, 0};
    const auto ms = std::chrono::ceil<std::chrono::milliseconds>(timeout).count();
    if (::poll(&descriptor, 1, static_cast<int>(ms)) < 0 && errno != EINTR)
      presentpostures::detail::throw_errno("poll");
    return receive_available(on_frame);
  }

  std::uint16_t port() const noexcept { return port_; }
  int native_handle() const noexcept { return socket_.get(); }
  KinectOscAssembler& assembler() noexcept { return assembler_; }
  const KinectOscAssembler& assembler() const noexcept { return assembler_; }
  const KinectOscCounters& counters() const noexcept { return assembler_.counters(); }

  std::string describe() const {
    return "KinectV2-OSC receiver on " + options_.bind_address + ":" + std::to_string(port_) +
           ", receive time: steady_clock after each datagram, frame gap " +
           std::to_string(to_milliseconds(options_.assembly.frame_gap)) + " ms, at most " +
           std::to_string(options_.assembly.max_bodies) + " bodies";
  }

 private:
  KinectOscReceiverOptions options_;
  KinectOscAssembler assembler_;
  presentpostures::detail::FileDescriptor socket_;
  std::uint16_t port_ = 0;
  std::vector<std::uint8_t> buffer_;
};

// ---------------------------------------------------------------------------
// Orientations from positions

/// Fills joint orientations from the positions, for sources without any
/// (KinectV2-OSC): the pipeline, like the SDK stream, then has an
/// orientation for every non-leaf bone. Rule (docs/live-io.md):
///  - root (SpineBase): local y along SpineBase -> SpineMid, local x towards
///    the presenter's left along HipRight -> HipLeft (made orthogonal to y),
///    z = x cross y; this is the skeleton's rest frame for a presenter facing
///    the sensor;
///  - every other non-leaf bone J: the parent's rotation from its rest
///    applied to J's rest orientation (so twist is inherited down the chain),
///    then swung by the shortest arc onto parent(J) -> J.
/// Leaves keep no orientation (as the SDK's zero quaternions); so does a
/// bone with a non-finite or coincident end, and every bone below it.
inline void derive_orientations(kinect_v2::Body& body) {
  static const Skeleton<double> skeleton = kinect_v2::skeleton<double>();
  using V = Eigen::Vector3d;
  std::array<std::optional<Quaterniond>, joint_count> world;
  const auto position = [&](JointType j) -> std::optional<V> {
    const auto& p = body.joints[kinect_v2::index(j)].camera_position_m;
    const V v(p[0], p[1], p[2]);
    if (!v.allFinite()) return std::nullopt;
    return v;
  };
  for (const std::size_t j : skeleton.evaluation_order()) {
    const auto joint = static_cast<JointType>(j);
    body.joints[j].orientation_xyzw.reset();
    if (kinect_v2::is_leaf(joint)) continue;
    const std::size_t parent = skeleton.bone(j).parent;
    if (parent == no_parent) {
      const auto base = position(JointType::SpineBase), up = position(JointType::SpineMid);
      const auto left = position(JointType::HipLeft), right = position(JointType::HipRight);
      if (!base || !up || !left || !right) continue;
      const V y = *up - *base;
      V x = *left - *right;
      if (!(y.norm() > 1e-6)) continue;
      const V y_unit = y.normalized();
      x -= x.dot(y_unit) * y_unit;
      if (!(x.norm() > 1e-6)) continue;
      Eigen::Matrix3d frame;
      frame.col(0) = x.normalized();
      frame.col(1) = y_unit;
      frame.col(2) = frame.col(0).cross(frame.col(1));
      world[j] = Quaterniond(frame).normalized();
    } else {
      const auto from = position(static_cast<JointType>(parent)), to = position(joint);
      if (!world[parent] || !from || !to || !((*to - *from).norm() > 1e-6)) continue;
      const Quaterniond reference((*world[parent] * skeleton.bone(parent).world_q_bone_rest.conjugate() *
                                   skeleton.bone(j).world_q_bone_rest)
                                      .normalized());
      world[j] = kinect_v2::orientation_towards(reference, V(*to - *from));
    }
    const Quaterniond& q = *world[j];
    body.joints[j].orientation_xyzw = std::array<double, 4>{q.x(), q.y(), q.z(), q.w()};
  }
}

// ---------------------------------------------------------------------------
// Sending (the same format, for tests, demos and `presentpostures send-kinect`)

/// The messages KinectV2-OSC sends for one body: 25 joints in JointType
/// order, then the left and right hand (`hands` unknown when not given).
/// Each is one datagram; serialised with liblo.
inline std::vector<std::vector<std::uint8_t>> kinect_osc_datagrams(
    const kinect_v2::Body& body, const std::array<HandData, 2>& hands = {}) {
  std::vector<std::vector<std::uint8_t>> out;
  out.reserve(joint_count + 2);
  const std::string prefix = "/bodies/" + std::to_string(body.tracking_id);
  const auto serialise = [&out](lo_message m, const std::string& path) {
    std::size_t size = 0;
    void* bytes = lo_message_serialise(m, path.c_str(), nullptr, &size);
    const auto* begin = static_cast<const std::uint8_t*>(bytes);
    out.emplace_back(begin, begin + size);
    std::free(bytes);
    lo_message_free(m);
  };
  for (std::size_t j = 0; j < joint_count; ++j) {
    const kinect_v2::JointData& joint = body.joints[j];
    lo_message m = lo_message_new();
    for (const double v : joint.camera_position_m) lo_message_add_float(m, static_cast<float>(v));
    lo_message_add_string(m, tracking_state_names[static_cast<std::size_t>(joint.tracking_state)]);
    serialise(m, prefix + "/joints/" + kinect_v2::joint_names[j]);
  }
  for (std::size_t h = 0; h < 2; ++h) {
    lo_message m = lo_message_new();
    lo_message_add_string(m, hand_state_names[static_cast<std::size_t>(hands[h].state)]);
    lo_message_add_string(m, hands[h].confidence == TrackingConfidence::High ? "High" : "Low");
    serialise(m, prefix + (h == 0 ? "/hands/Left" : "/hands/Right"));
  }
  return out;
}

}  // namespace presentpostures::adapters
