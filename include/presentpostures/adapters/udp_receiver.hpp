#pragma once

/// Live receiver for smartwatch packets (POSIX; batched and kernel-timestamped
/// on Linux).
///
/// What it does per datagram, in this order, each datagram ending in exactly
/// one outcome (so counters().datagrams == accepted + rejected_total() + held):
///  1. source not in the allowlist (when one is set)  -> rejected source_not_allowed
///  2. parse_smartwatch_packet fails                  -> rejected wrong_size / not_finite / zero_quaternion
///  3. a new (source, sensor_id) is on probation until admission_packets
///     consecutive plausible packets (unit quaternion, timestamp 1 ..
///     admission_max_step_ms after the previous): its packets are held and
///     handed on at admission; a broken run or an evicted candidate drops
///     them                                            -> rejected not_admitted
///     (held packets are counted in counters().held until then)
///  4. a new (source, sensor_id) beyond max_sensors   -> rejected sensor_cap_reached
///  5. otherwise the packet is handed to the callback at once, with its
///     receive time. There is no reorder buffer: ordering and clock
///     estimation are the clock model's job.
///
/// Receive time. Linux stamps a datagram when it is queued on the socket
/// (SO_TIMESTAMPNS), but only on CLOCK_REALTIME: SO_TIMESTAMPING's software
/// receive stamp is CLOCK_REALTIME too, and there is no monotonic option for
/// UDP. The receiver therefore measures offset = realtime - steady after every
/// batch (the tightest of three steady/realtime/steady brackets, a few tens
/// of ns wide) and reports kernel_realtime - offset. This is exact unless
/// CLOCK_REALTIME is stepped while a datagram waits in the queue; NTP slewing
/// (<= 500 ppm) adds at most 0.5 us per ms of queueing. A mapped time that
/// lies after the batch was read, or more than max_queue_age before, can
/// only come from such a step: it is replaced by the read time and counted
/// in counters().clamped_timestamps. Without SO_TIMESTAMPNS (option off,
/// setsockopt refused, or a datagram without the control message) the
/// receive time is steady_clock read right after the batch returned, and
/// counted in counters().steady_timestamps. Receive times are nanoseconds
/// since steady_clock's origin, comparable with std::chrono::steady_clock::now().
///
/// Bounded resources: the batch buffers are allocated once (batch_size slots
/// of 64 bytes; anything longer is truncated by the kernel and rejected as
/// wrong_size with its real length), at most max_sensors sensors are
/// tracked, and the allowlist is fixed at construction.
///
/// Thread-safety and lifetime: one thread drives a receiver (poll_once or
/// run) and reads its counters and sensors between polls or from inside the
/// callback. request_stop() may be called from any thread and from a signal
/// handler (a lock-free atomic store). The callback runs on the polling
/// thread, must not call poll_once/run itself, and the packet reference it
/// gets is valid only during the call. The socket lives as long as the
/// receiver (neither copyable nor movable; hold it in a std::optional or
/// std::unique_ptr to choose its lifetime). poll_once returns after at most
/// options.poll_timeout when nothing arrives, and at once on a signal
/// (EINTR), so a loop that checks a stop flag stops promptly.
///
/// Errors: an unparsable bind address or allowlist entry throws InputError;
/// socket failures (address in use, no permission) throw std::system_error.

#include <poll.h>
#include <sys/uio.h>
#include <time.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <presentpostures/adapters/smartwatch_udp.hpp>
#include <presentpostures/detail/posix_socket.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <unordered_map>
#include <vector>

namespace presentpostures::adapters {

/// Why the receiver dropped a datagram. The first three mirror PacketRejection.
enum class ReceiveRejection : std::uint8_t {
  wrong_size,
  not_finite,
  zero_quaternion,
  source_not_allowed,  ///< source address not in the allowlist
  sensor_cap_reached,  ///< a new sensor when max_sensors are already tracked
  not_admitted,        ///< a new sensor's packets that did not make a plausible run (probation)
};
inline constexpr std::size_t receive_rejection_count = 6;

inline const char* to_string(ReceiveRejection rejection) {
  switch (rejection) {
    case ReceiveRejection::wrong_size: return "wrong_size";
    case ReceiveRejection::not_finite: return "not_finite";
    case ReceiveRejection::zero_quaternion: return "zero_quaternion";
    case ReceiveRejection::source_not_allowed: return "source_not_allowed";
    case ReceiveRejection::sensor_cap_reached: return "sensor_cap_reached";
    case ReceiveRejection::not_admitted: return "not_admitted";
  }
  return "unknown";
}

inline ReceiveRejection to_receive_rejection(PacketRejection rejection) {
  switch (rejection) {
    case PacketRejection::wrong_size: return ReceiveRejection::wrong_size;
    case PacketRejection::not_finite: return ReceiveRejection::not_finite;
    case PacketRejection::zero_quaternion: return ReceiveRejection::zero_quaternion;
  }
  return ReceiveRejection::wrong_size;
}

/// Where receive times come from.
enum class ReceiveClock {
  kernel_timestamp,  ///< SO_TIMESTAMPNS (CLOCK_REALTIME) mapped onto steady_clock
  steady_clock,      ///< steady_clock read after each batch
};

inline const char* to_string(ReceiveClock clock) {
  switch (clock) {
    case ReceiveClock::kernel_timestamp:
      return "kernel SO_TIMESTAMPNS (CLOCK_REALTIME mapped to steady_clock)";
    case ReceiveClock::steady_clock: return "steady_clock after each receive call";
  }
  return "unknown";
}

struct UdpReceiverOptions {
  /// IPv4 address to bind. "0.0.0.0" receives unicast and broadcast on every
  /// interface; a unicast interface address receives only datagrams sent to
  /// it (Linux delivers broadcasts only to sockets bound to the wildcard or
  /// the broadcast address).
  std::string bind_address = "0.0.0.0";
  /// 0 lets the kernel choose a free port (read it back with port()).
  std::uint16_t port = smartwatch_default_port;
  /// SO_RCVBUF request in bytes (0 keeps the system default). When
  /// net.core.rmem_max is lower, SO_RCVBUFFORCE is tried (needs CAP_NET_ADMIN).
  /// A 24-byte datagram costs about 1 KiB of buffer on Linux loopback.
  int receive_buffer_bytes = 8 << 20;
  /// Most distinct (source address, sensor_id) pairs tracked.
  std::size_t max_sensors = 64;
  /// IPv4 source addresses to accept; empty accepts any source.
  std::vector<std::string> allowed_sources;
  /// Datagrams per recvmmsg call.
  std::size_t batch_size = 64;
  /// Longest wait in poll_once when nothing arrives.
  Nanoseconds poll_timeout = std::chrono::milliseconds(100);
  /// Ask the kernel for receive timestamps (SO_TIMESTAMPNS).
  bool kernel_timestamps = true;
  /// A kernel timestamp older than this when read is taken as a clock step.
  Nanoseconds max_queue_age = std::chrono::seconds(10);
  /// Timestamp gaps longer than this (ms) are a pause, not packet loss.
  std::uint32_t max_loss_gap_ms = 2000;
  /// A new sensor is tracked after this many consecutive plausible packets
  /// (0 or 1: at once), so random datagrams cannot fill the max_sensors slots.
  std::size_t admission_packets = 3;
  /// Plausible: the timestamp advances by 1 .. this many ms, and the quaternion is unit (not off_unit).
  std::uint32_t admission_max_step_ms = 1000;
  /// Most sensors on probation at once; a new one evicts the least recent.
  std::size_t max_candidates = 64;
};

/// Per-sensor bookkeeping: packets, loss estimated from timestamp gaps,
/// timestamps that went backwards or repeated.
///
/// Loss: the sensor's period is the median of its last 15 positive timestamp
/// steps (robust to the 15-22 ms jitter of Android sensor delivery and to
/// the gaps themselves). A step d > 1.5 period counts round(d / period) - 1
/// lost packets; a step longer than max_loss_gap_ms counts as a long gap
/// (the watch paused) and no loss. Nothing is estimated before 5 steps.
class SensorCounters {
 public:
  explicit SensorCounters(SensorKey key) : key_(key) {}

  const SensorKey& key() const noexcept { return key_; }
  std::uint64_t packets() const noexcept { return packets_; }
  std::uint64_t off_unit() const noexcept { return off_unit_; }
  std::uint64_t estimated_lost() const noexcept { return estimated_lost_; }
  /// Timestamp smaller than the previous one: reordered, or the watch restarted.
  std::uint64_t timestamp_backwards() const noexcept { return timestamp_backwards_; }
  std::uint64_t timestamp_repeats() const noexcept { return timestamp_repeats_; }
  std::uint64_t long_gaps() const noexcept { return long_gaps_; }
  /// Median recent timestamp step (ms); 0 until 5 steps were seen.
  std::uint32_t period_ms() const noexcept { return period_ms_; }
  std::uint32_t last_timestamp_ms() const noexcept { return last_timestamp_ms_; }
  Nanoseconds first_receive_time() const noexcept { return first_receive_time_; }
  Nanoseconds last_receive_time() const noexcept { return last_receive_time_; }

  /// Accounts one valid packet.
  void record(std::uint32_t timestamp_ms, bool off_unit, Nanoseconds receive_time,
              std::uint32_t max_loss_gap_ms) {
    if (packets_ == 0) first_receive_time_ = receive_time;
    last_receive_time_ = receive_time;
    off_unit_ += off_unit ? 1 : 0;
    if (packets_++ == 0) {
      last_timestamp_ms_ = timestamp_ms;
      return;
    }
    const std::int64_t step = static_cast<std::int64_t>(timestamp_ms) - last_timestamp_ms_;
    last_timestamp_ms_ = timestamp_ms;
    if (step < 0) {
      ++timestamp_backwards_;
      return;
    }
    if (step == 0) {
      ++timestamp_repeats_;
      return;
    }
    if (step > max_loss_gap_ms) {
      ++long_gaps_;
      return;
    }
    const auto step_ms = static_cast<std::uint32_t>(step);
    if (period_ms_ > 0 && 2 * step_ms > 3 * period_ms_)
      estimated_lost_ += (2 * step_ms + period_ms_) / (2 * period_ms_) - 1;
    recent_steps_[step_count_ % recent_steps_.size()] = step_ms;
    ++step_count_;
    const std::size_t filled = std::min(step_count_, recent_steps_.size());
    if (filled >= 5) {
      std::array<std::uint32_t, 15> sorted = recent_steps_;
      std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(filled / 2),
                       sorted.begin() + static_cast<std::ptrdiff_t>(filled));
      period_ms_ = sorted[filled / 2];
    }
  }

 private:
  SensorKey key_;
  std::uint64_t packets_ = 0;
  std::uint64_t off_unit_ = 0;
  std::uint64_t estimated_lost_ = 0;
  std::uint64_t timestamp_backwards_ = 0;
  std::uint64_t timestamp_repeats_ = 0;
  std::uint64_t long_gaps_ = 0;
  std::uint32_t last_timestamp_ms_ = 0;
  std::uint32_t period_ms_ = 0;
  Nanoseconds first_receive_time_{};
  Nanoseconds last_receive_time_{};
  std::array<std::uint32_t, 15> recent_steps_{};
  std::size_t step_count_ = 0;
};

/// Totals since the receiver was created.
struct ReceiverCounters {
  std::uint64_t datagrams = 0;                                    ///< read from the socket
  std::uint64_t accepted = 0;                                     ///< handed to the callback
  std::array<std::uint64_t, receive_rejection_count> rejected{};  ///< indexed by ReceiveRejection
  std::uint64_t off_unit = 0;                                     ///< accepted, but flagged off_unit
  std::uint64_t kernel_timestamps = 0;                            ///< accepted with a kernel receive time
  std::uint64_t steady_timestamps = 0;                            ///< accepted with the steady_clock fallback
  std::uint64_t clamped_timestamps = 0;  ///< kernel times replaced after a realtime step
  std::uint64_t abandoned = 0;           ///< left unprocessed in a batch when the callback threw
  std::uint64_t held = 0;                ///< packets of sensors on probation, not yet handed on

  std::uint64_t rejected_count(ReceiveRejection rejection) const {
    return rejected[static_cast<std::size_t>(rejection)];
  }
  std::uint64_t rejected_total() const {
    std::uint64_t total = 0;
    for (const std::uint64_t count : rejected) total += count;
    return total;
  }
};

/// One valid packet as handed to the callback.
struct ReceivedPacket {
  Nanoseconds receive_time{};  ///< since steady_clock's origin
  SensorKey sensor;            ///< (source address, sensor_id)
  std::uint16_t source_port = 0;
  std::size_t sensor_index = 0;  ///< dense, in order of first appearance; index into sensors()
  std::size_t datagram_size = 0;
  bool kernel_timestamp = false;  ///< receive_time came from the kernel
  SmartwatchSample sample;
};

class UdpReceiver {
 public:
  /// Opens, configures and binds the socket. Throws InputError for an
  /// unparsable address in the options, std::system_error for socket errors.
  explicit UdpReceiver(const UdpReceiverOptions& options = {}) : options_(options) {
    PRESENTPOSTURES_ASSERT(options.batch_size > 0, "UdpReceiverOptions::batch_size must be positive");
    PRESENTPOSTURES_ASSERT(options.receive_buffer_bytes >= 0,
                           "UdpReceiverOptions::receive_buffer_bytes >= 0");
    PRESENTPOSTURES_ASSERT(options.poll_timeout >= Nanoseconds(0), "UdpReceiverOptions::poll_timeout >= 0");
    const std::optional<std::uint32_t> bind_ipv4 = parse_ipv4(options.bind_address);
    if (!bind_ipv4)
      throw InputError({"bind address", std::nullopt, std::nullopt, std::nullopt},
                       "not an IPv4 address: '" + options.bind_address + "'");
    for (const std::string& text : options.allowed_sources) {
      const std::optional<std::uint32_t> address = parse_ipv4(text);
      if (!address)
        throw InputError({"allowed source", std::nullopt, std::nullopt, std::nullopt},
                         "not an IPv4 address: '" + text + "'");
      allowed_sources_.push_back(*address);
    }
    std::sort(allowed_sources_.begin(), allowed_sources_.end());

    socket_ = detail::open_udp_socket();
    const int fd = socket_.get();
    if (options.receive_buffer_bytes > 0) {
      const int requested = options.receive_buffer_bytes;
      // Best effort: the effective size is read back and reported.
      (void)::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &requested, sizeof requested);
#ifdef SO_RCVBUFFORCE
      if (read_receive_buffer() < requested)
        (void)::setsockopt(fd, SOL_SOCKET, SO_RCVBUFFORCE, &requested, sizeof requested);
#endif
    }
    receive_buffer_bytes_ = read_receive_buffer();
#ifdef SO_TIMESTAMPNS
    if (options.kernel_timestamps) {
      const int on = 1;
      if (::setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) == 0)
        clock_ = ReceiveClock::kernel_timestamp;
    }
#endif
    const sockaddr_in local = detail::ipv4_socket_address(*bind_ipv4, options.port);
    if (::bind(fd, reinterpret_cast<const sockaddr*>(&local), sizeof local) != 0)
      detail::throw_errno("bind " + options.bind_address + ":" + std::to_string(options.port));
    sockaddr_in bound;
    socklen_t bound_size = sizeof bound;
    if (::getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &bound_size) != 0)
      detail::throw_errno("getsockname");
    port_ = ntohs(bound.sin_port);

    const std::size_t slots = options.batch_size;
    buffers_.resize(slots);
    controls_.resize(slots);
    sources_.resize(slots);
    iovecs_.resize(slots);
    messages_.resize(slots);
    sensors_.reserve(std::min<std::size_t>(options.max_sensors, 1024));
    sensor_index_.reserve(std::min<std::size_t>(options.max_sensors, 1024));
  }

  UdpReceiver(const UdpReceiver&) = delete;
  UdpReceiver& operator=(const UdpReceiver&) = delete;
  UdpReceiver(UdpReceiver&&) = delete;
  UdpReceiver& operator=(UdpReceiver&&) = delete;
  ~UdpReceiver() = default;

  /// Waits up to options.poll_timeout for datagrams, then reads what is
  /// queued (up to 16 batches) and calls on_packet(const ReceivedPacket&)
  /// for each valid one, in arrival order. Returns the number of datagrams
  /// read (0 on timeout, on a signal, or after request_stop()).
  template <class OnPacket>
  std::size_t poll_once(OnPacket&& on_packet) {
    if (stop_requested()) return 0;
    pollfd descriptor{socket_.get(), POLLIN, 0};
    const auto timeout_ms = std::chrono::ceil<std::chrono::milliseconds>(options_.poll_timeout).count();
    const int ready =
        ::poll(&descriptor, 1,
               static_cast<int>(std::min<std::int64_t>(timeout_ms, std::numeric_limits<int>::max())));
    if (ready < 0) {
      if (errno == EINTR) return 0;
      detail::throw_errno("poll");
    }
    if (ready == 0) return 0;
    std::size_t total = 0;
    for (int round = 0; round < 16 && !stop_requested(); ++round) {
      const std::size_t count = receive_batch(on_packet);
      total += count;
      if (count < buffers_.size()) break;
    }
    return total;
  }

  /// Polls until request_stop().
  template <class OnPacket>
  void run(OnPacket&& on_packet) {
    while (!stop_requested()) poll_once(on_packet);
  }

  /// Makes run() return and poll_once() return 0 within one poll_timeout.
  /// Any thread; async-signal-safe.
  void request_stop() noexcept { stop_.store(true, std::memory_order_relaxed); }
  bool stop_requested() const noexcept { return stop_.load(std::memory_order_relaxed); }

  /// The bound port (the kernel's choice when options.port was 0).
  std::uint16_t port() const noexcept { return port_; }
  const UdpReceiverOptions& options() const noexcept { return options_; }
  /// Where receive times come from (see the file comment).
  ReceiveClock clock() const noexcept { return clock_; }
  /// True when datagrams are read in batches with recvmmsg.
  static constexpr bool batched() noexcept {
#ifdef __linux__
    return true;
#else
    return false;
#endif
  }
  /// SO_RCVBUF as the kernel reports it (Linux reports twice the request:
  /// the buffer plus its bookkeeping).
  int receive_buffer_bytes() const noexcept { return receive_buffer_bytes_; }
  /// True when the kernel granted less than options.receive_buffer_bytes
  /// (net.core.rmem_max is lower and SO_RCVBUFFORCE was refused): bursts may
  /// then overflow the queue. Raise it with `sysctl -w net.core.rmem_max=BYTES`.
  bool receive_buffer_capped() const noexcept {
#ifdef __linux__
    const int granted = receive_buffer_bytes_ / 2;  // Linux reports the request doubled
#else
    const int granted = receive_buffer_bytes_;
#endif
    return options_.receive_buffer_bytes > 0 && granted < options_.receive_buffer_bytes;
  }
  const ReceiverCounters& counters() const noexcept { return counters_; }
  /// Every sensor seen, in order of first appearance (at most max_sensors).
  const std::vector<SensorCounters>& sensors() const noexcept { return sensors_; }
  int native_handle() const noexcept { return socket_.get(); }

  /// One line for a log: address, clock, batching, buffer, caps.
  std::string describe() const {
    std::string text =
        "udp receiver on " + options_.bind_address + ":" + std::to_string(port_) +
        ", receive time: " + to_string(clock_) + ", " +
        (batched() ? "recvmmsg batches of " + std::to_string(buffers_.size()) : std::string("recvmsg")) +
        ", SO_RCVBUF " + std::to_string(receive_buffer_bytes_) + " bytes, at most " +
        std::to_string(options_.max_sensors) + " sensors, ";
    if (allowed_sources_.empty()) return text + "any source";
    text += "sources";
    for (const std::uint32_t address : allowed_sources_) text += " " + format_ipv4(address);
    return text;
  }

 private:
  static constexpr std::size_t slot_bytes = 64;  // > smartwatch_max_datagram_size
  struct alignas(cmsghdr) Control {
    unsigned char bytes[128];
  };

  int read_receive_buffer() const {
    int size = 0;
    socklen_t length = sizeof size;
    if (::getsockopt(socket_.get(), SOL_SOCKET, SO_RCVBUF, &size, &length) != 0) return 0;
    return size;
  }

  void prepare_slot(std::size_t i, msghdr& header) {
    iovecs_[i].iov_base = buffers_[i].data();
    iovecs_[i].iov_len = slot_bytes;
    std::memset(&header, 0, sizeof header);
    header.msg_name = &sources_[i];
    header.msg_namelen = sizeof(sockaddr_in);
    header.msg_iov = &iovecs_[i];
    header.msg_iovlen = 1;
    header.msg_control = controls_[i].bytes;
    header.msg_controllen = sizeof controls_[i].bytes;
  }

  /// realtime - steady, from the narrowest of three brackets.
  static Nanoseconds realtime_minus_steady() noexcept {
    Nanoseconds best_width = Nanoseconds::max();
    Nanoseconds offset{};
    for (int i = 0; i < 3; ++i) {
      const Nanoseconds before = detail::steady_now();
      timespec realtime{};
      ::clock_gettime(CLOCK_REALTIME, &realtime);
      const Nanoseconds after = detail::steady_now();
      if (after - before < best_width) {
        best_width = after - before;
        offset = Nanoseconds(static_cast<std::int64_t>(realtime.tv_sec) * 1000000000 + realtime.tv_nsec) -
                 (before + (after - before) / 2);
      }
    }
    return offset;
  }

  /// The kernel's SCM_TIMESTAMPNS (CLOCK_REALTIME, ns), if the message has one.
  static std::optional<Nanoseconds> kernel_realtime(msghdr& header) {
#ifdef SO_TIMESTAMPNS
    if (header.msg_flags & MSG_CTRUNC) return std::nullopt;
    for (cmsghdr* message = CMSG_FIRSTHDR(&header); message != nullptr;
         message = CMSG_NXTHDR(&header, message)) {
      if (message->cmsg_level == SOL_SOCKET && message->cmsg_type == SCM_TIMESTAMPNS) {
        timespec stamp{};
        std::memcpy(&stamp, CMSG_DATA(message), sizeof stamp);
        return Nanoseconds(static_cast<std::int64_t>(stamp.tv_sec) * 1000000000 + stamp.tv_nsec);
      }
    }
#else
    (void)header;
#endif
    return std::nullopt;
  }

  template <class OnPacket>
  std::size_t receive_batch(OnPacket& on_packet) {
    std::size_t count = 0;
#ifdef __linux__
    for (std::size_t i = 0; i < messages_.size(); ++i) prepare_slot(i, messages_[i].msg_hdr);
    // MSG_TRUNC makes msg_len the datagram's real length even when it is longer than the slot.
    const int received = ::recvmmsg(socket_.get(), messages_.data(), static_cast<unsigned>(messages_.size()),
                                    MSG_DONTWAIT | MSG_TRUNC, nullptr);
    if (received < 0) {
      if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) return 0;
      detail::throw_errno("recvmmsg");
    }
    count = static_cast<std::size_t>(received);
#else
    for (; count < messages_.size(); ++count) {
      prepare_slot(count, messages_[count].msg_hdr);
      const ssize_t length = ::recvmsg(socket_.get(), &messages_[count].msg_hdr, MSG_DONTWAIT);
      if (length < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) break;
        detail::throw_errno("recvmsg");
      }
      messages_[count].msg_len = static_cast<unsigned>(length);
    }
#endif
    if (count == 0) return 0;
    const Nanoseconds read_time = detail::steady_now();
    const Nanoseconds offset =
        clock_ == ReceiveClock::kernel_timestamp ? realtime_minus_steady() : Nanoseconds(0);
    std::size_t i = 0;
    try {
      for (; i < count; ++i) handle(i, read_time, offset, on_packet);
    } catch (...) {
      counters_.abandoned += count - i - 1;
      throw;
    }
    return count;
  }

  void reject(ReceiveRejection rejection) { ++counters_.rejected[static_cast<std::size_t>(rejection)]; }

  template <class OnPacket>
  void handle(std::size_t i, Nanoseconds read_time, Nanoseconds offset, OnPacket& on_packet) {
    ++counters_.datagrams;
    msghdr& header = messages_[i].msg_hdr;
    const std::uint32_t source = ntohl(sources_[i].sin_addr.s_addr);
    if (!allowed_sources_.empty() &&
        !std::binary_search(allowed_sources_.begin(), allowed_sources_.end(), source)) {
      reject(ReceiveRejection::source_not_allowed);
      return;
    }
    const std::size_t size = messages_[i].msg_len;
    const bool truncated = (header.msg_flags & MSG_TRUNC) != 0 || size > slot_bytes;
    const SmartwatchParseResult parsed = truncated ? detail::rejected(PacketRejection::wrong_size, size)
                                                   : parse_smartwatch_packet(buffers_[i].data(), size);
    if (!parsed) {
      reject(to_receive_rejection(parsed.rejection));
      return;
    }
    const SensorKey key{source, parsed.sample->packet.sensor_id};
    ReceivedPacket& packet = packet_;
    packet.receive_time = read_time;
    packet.kernel_timestamp = false;
    if (clock_ == ReceiveClock::kernel_timestamp) {
      if (const std::optional<Nanoseconds> realtime = kernel_realtime(header)) {
        const Nanoseconds mapped = *realtime - offset;
        if (mapped > read_time || mapped < read_time - options_.max_queue_age) {
          ++counters_.clamped_timestamps;
        } else {
          packet.receive_time = mapped;
          packet.kernel_timestamp = true;
        }
      }
    }
    packet.sensor = key;
    packet.source_port = ntohs(sources_[i].sin_port);
    packet.datagram_size = size;
    packet.sample = *parsed.sample;

    const auto found = sensor_index_.find(key);
    if (found != sensor_index_.end()) {
      packet.sensor_index = found->second;
      deliver(packet, on_packet);
      return;
    }
    std::vector<ReceivedPacket> run;
    if (options_.admission_packets > 1 && !on_probation(packet, run)) return;
    if (sensors_.size() >= options_.max_sensors) {
      counters_.rejected[static_cast<std::size_t>(ReceiveRejection::sensor_cap_reached)] += run.size() + 1;
      return;
    }
    const std::size_t index = sensors_.size();
    sensors_.emplace_back(key);
    sensor_index_.emplace(key, index);
    for (ReceivedPacket& held : run) {
      held.sensor_index = index;
      deliver(held, on_packet);
    }
    packet.sensor_index = index;
    deliver(packet, on_packet);
  }

  template <class OnPacket>
  void deliver(const ReceivedPacket& packet, OnPacket& on_packet) {
    ++(packet.kernel_timestamp ? counters_.kernel_timestamps : counters_.steady_timestamps);
    ++counters_.accepted;
    counters_.off_unit += packet.sample.off_unit ? 1 : 0;
    sensors_[packet.sensor_index].record(packet.sample.packet.timestamp_ms, packet.sample.off_unit,
                                         packet.receive_time, options_.max_loss_gap_ms);
    on_packet(packet);
  }

  /// A packet of an unknown sensor: true when it completes a plausible run
  /// (then `run` holds the run's earlier packets, in order), false when it
  /// is held or dropped.
  bool on_probation(const ReceivedPacket& packet, std::vector<ReceivedPacket>& run) {
    auto it = std::find_if(candidates_.begin(), candidates_.end(),
                           [&](const Candidate& c) { return c.key == packet.sensor; });
    const auto drop = [&](Candidate& c) {
      counters_.rejected[static_cast<std::size_t>(ReceiveRejection::not_admitted)] += c.held.size();
      counters_.held -= c.held.size();
      c.held.clear();
    };
    if (it == candidates_.end()) {
      if (packet.sample.off_unit) {
        reject(ReceiveRejection::not_admitted);
        return false;
      }
      if (candidates_.size() >= std::max<std::size_t>(1, options_.max_candidates)) {
        // Evict the candidate heard from least recently.
        it = std::min_element(
            candidates_.begin(), candidates_.end(),
            [](const Candidate& a, const Candidate& b) { return a.last_seen < b.last_seen; });
        drop(*it);
        it->key = packet.sensor;
      } else {
        it = candidates_.insert(candidates_.end(), Candidate{packet.sensor, {}, 0});
      }
    } else {
      const std::uint32_t step =
          packet.sample.packet.timestamp_ms - it->held.back().sample.packet.timestamp_ms;
      if (packet.sample.off_unit || step == 0 || step > options_.admission_max_step_ms) {
        drop(*it);
        if (packet.sample.off_unit) {
          reject(ReceiveRejection::not_admitted);
          candidates_.erase(it);
          return false;
        }
      }
    }
    it->last_seen = ++probation_clock_;
    if (it->held.size() + 1 < options_.admission_packets) {
      it->held.push_back(packet);
      ++counters_.held;
      return false;
    }
    run = std::move(it->held);
    counters_.held -= run.size();
    candidates_.erase(it);
    return true;
  }

  UdpReceiverOptions options_;
  detail::FileDescriptor socket_;
  std::uint16_t port_ = 0;
  int receive_buffer_bytes_ = 0;
  ReceiveClock clock_ = ReceiveClock::steady_clock;
  std::atomic<bool> stop_{false};
  std::vector<std::uint32_t> allowed_sources_;

  std::vector<std::array<std::uint8_t, slot_bytes>> buffers_;
  std::vector<Control> controls_;
  std::vector<sockaddr_in> sources_;
  std::vector<iovec> iovecs_;
#ifdef __linux__
  std::vector<mmsghdr> messages_;
#else
  struct Message {
    msghdr msg_hdr;
    unsigned msg_len;
  };
  std::vector<Message> messages_;
#endif

  ReceiverCounters counters_;
  std::vector<SensorCounters> sensors_;
  std::unordered_map<SensorKey, std::size_t, SensorKeyHash> sensor_index_;
  ReceivedPacket packet_;
  struct Candidate {
    SensorKey key;
    std::vector<ReceivedPacket> held;  // non-empty, at most admission_packets - 1
    std::uint64_t last_seen = 0;
  };
  std::vector<Candidate> candidates_;  // at most max_candidates
  std::uint64_t probation_clock_ = 0;
};

}  // namespace presentpostures::adapters
