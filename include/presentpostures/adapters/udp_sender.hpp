#pragma once

/// Sends smartwatch packets as UDP datagrams in the original wire format,
/// at a schedule's pace (POSIX; batched with sendmmsg on Linux). For tests,
/// demos and replay: `presentpostures send`, the loopback tests, replaying
/// a recorded session.
///
/// Pacing (schedule_by_timestamps): each sensor keeps its own pace. A
/// sensor's first packet is due when the packet before it in the input was
/// due (0 for the very first), and each following one after the sensor's
/// timestamp step divided by `speed`; a step backwards (the watch restarted)
/// counts as 0. The schedule is ordered by due time, ties in input order,
/// so every sensor's packets keep their input order.
///
/// Thread-safety: one thread per sender. The stop predicate of
/// send_schedule is polled at least every 100 ms.

#include <sys/uio.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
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
#include <string_view>
#include <thread>
#include <unordered_map>
#include <vector>

namespace presentpostures::adapters {

/// An IPv4 address (host-order integer) and port.
struct UdpEndpoint {
  std::uint32_t address = 0;
  std::uint16_t port = 0;
};

/// Parses "ADDR:PORT" with a dotted-quad address and a port 1..65535;
/// nullopt for anything else.
inline std::optional<UdpEndpoint> parse_udp_endpoint(std::string_view text) {
  const std::size_t colon = text.rfind(':');
  if (colon == std::string_view::npos) return std::nullopt;
  const std::optional<std::uint32_t> address = parse_ipv4(text.substr(0, colon));
  const std::string_view port_text = text.substr(colon + 1);
  if (!address || port_text.empty() || port_text.size() > 5) return std::nullopt;
  std::uint32_t port = 0;
  for (const char c : port_text) {
    if (c < '0' || c > '9') return std::nullopt;
    port = port * 10 + static_cast<std::uint32_t>(c - '0');
  }
  if (port == 0 || port > 65535) return std::nullopt;
  return UdpEndpoint{*address, static_cast<std::uint16_t>(port)};
}

/// A packet and when to send it, relative to the start of sending.
struct ScheduledPacket {
  Nanoseconds due{};
  SmartwatchPacket packet;
};

/// The original pacing, `speed` times faster (see the file comment).
/// Precondition: speed > 0 and finite.
inline std::vector<ScheduledPacket> schedule_by_timestamps(const std::vector<SmartwatchPacket>& packets,
                                                           double speed) {
  PRESENTPOSTURES_ASSERT(speed > 0 && speed < std::numeric_limits<double>::infinity(),
                         "schedule_by_timestamps: speed must be positive and finite");
  struct Last {
    std::uint32_t timestamp_ms;
    Nanoseconds due;
  };
  std::unordered_map<std::uint32_t, Last> last_by_sensor;
  std::vector<ScheduledPacket> schedule;
  schedule.reserve(packets.size());
  Nanoseconds previous_due{};
  for (const SmartwatchPacket& packet : packets) {
    Nanoseconds due = previous_due;
    const auto found = last_by_sensor.find(packet.sensor_id);
    if (found != last_by_sensor.end()) {
      const std::int64_t step_ms = std::max<std::int64_t>(
          0, static_cast<std::int64_t>(packet.timestamp_ms) - found->second.timestamp_ms);
      due = found->second.due +
            Nanoseconds(static_cast<std::int64_t>(std::llround(static_cast<double>(step_ms) * 1e6 / speed)));
    }
    last_by_sensor[packet.sensor_id] = {packet.timestamp_ms, due};
    schedule.push_back({due, packet});
    previous_due = due;
  }
  std::stable_sort(schedule.begin(), schedule.end(),
                   [](const ScheduledPacket& a, const ScheduledPacket& b) { return a.due < b.due; });
  return schedule;
}

class UdpSender {
 public:
  /// A socket that sends to `destination` (broadcast addresses allowed).
  /// Throws std::system_error when the socket cannot be created.
  explicit UdpSender(UdpEndpoint destination)
      : socket_(detail::open_udp_socket()),
        destination_(detail::ipv4_socket_address(destination.address, destination.port)) {
    const int on = 1;
    (void)::setsockopt(socket_.get(), SOL_SOCKET, SO_BROADCAST, &on, sizeof on);
  }

  /// Sends one datagram of arbitrary bytes (tests send hostile ones). The
  /// caller decides what a failure means: returns false and leaves errno.
  bool send_datagram(const std::uint8_t* data, std::size_t size) noexcept {
    const ssize_t sent = ::sendto(socket_.get(), data, size, 0,
                                  reinterpret_cast<const sockaddr*>(&destination_), sizeof destination_);
    return sent == static_cast<ssize_t>(size);
  }

  /// Sends packets in order, batched. Throws std::system_error on a send
  /// error other than a full buffer (ENOBUFS, EAGAIN), which is retried.
  void send(const SmartwatchPacket* packets, std::size_t count) {
    constexpr std::size_t batch = 64;
    std::array<std::array<std::uint8_t, smartwatch_packet_size>, batch> wire;
    while (count > 0) {
      const std::size_t n = std::min(count, batch);
      for (std::size_t i = 0; i < n; ++i) wire[i] = encode_smartwatch_packet(packets[i]);
      std::size_t done = 0;
      while (done < n) {
        const std::size_t sent = send_encoded(wire.data() + done, n - done);
        done += sent;
        if (sent == 0) std::this_thread::sleep_for(std::chrono::microseconds(50));
      }
      sent_ += n;
      packets += n;
      count -= n;
    }
  }
  void send(const SmartwatchPacket& packet) { send(&packet, 1); }

  /// Sends `schedule` (ordered by due) at its pace, starting now; returns
  /// after the last packet or when stop() returns true (polled at least every
  /// 100 ms). Packets that are already due go out together in one batch.
  /// Returns the number of packets sent.
  template <class Stop>
  std::size_t send_schedule(const std::vector<ScheduledPacket>& schedule, Stop&& stop) {
    const Nanoseconds start = detail::steady_now();
    std::vector<SmartwatchPacket> due_now;
    std::size_t next = 0;
    while (next < schedule.size() && !stop()) {
      const Nanoseconds elapsed = detail::steady_now() - start;
      due_now.clear();
      while (next < schedule.size() && schedule[next].due <= elapsed && due_now.size() < 256) {
        PRESENTPOSTURES_ASSERT(next == 0 || schedule[next - 1].due <= schedule[next].due,
                               "send_schedule: schedule must be ordered by due time");
        due_now.push_back(schedule[next++].packet);
      }
      if (!due_now.empty()) {
        send(due_now.data(), due_now.size());
        continue;
      }
      std::this_thread::sleep_for(
          std::min<Nanoseconds>(schedule[next].due - elapsed, std::chrono::milliseconds(100)));
    }
    return next;
  }

  /// Packets sent so far.
  std::uint64_t sent() const noexcept { return sent_; }

 private:
  /// Sends up to `count` encoded packets; returns how many went out (0 when the buffer is full).
  std::size_t send_encoded(const std::array<std::uint8_t, smartwatch_packet_size>* wire, std::size_t count) {
#ifdef __linux__
    std::array<mmsghdr, 64> messages;
    std::array<iovec, 64> iovecs;
    const std::size_t n = std::min<std::size_t>(count, messages.size());
    for (std::size_t i = 0; i < n; ++i) {
      iovecs[i].iov_base = const_cast<std::uint8_t*>(wire[i].data());
      iovecs[i].iov_len = smartwatch_packet_size;
      std::memset(&messages[i], 0, sizeof messages[i]);
      messages[i].msg_hdr.msg_name = &destination_;
      messages[i].msg_hdr.msg_namelen = sizeof destination_;
      messages[i].msg_hdr.msg_iov = &iovecs[i];
      messages[i].msg_hdr.msg_iovlen = 1;
    }
    const int sent = ::sendmmsg(socket_.get(), messages.data(), static_cast<unsigned>(n), 0);
    if (sent >= 0) return static_cast<std::size_t>(sent);
#else
    if (send_datagram(wire[0].data(), smartwatch_packet_size)) return 1;
    (void)count;
#endif
    if (errno == ENOBUFS || errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) return 0;
    detail::throw_errno("send to " + format_ipv4(ntohl(destination_.sin_addr.s_addr)) + ":" +
                        std::to_string(ntohs(destination_.sin_port)));
  }

  detail::FileDescriptor socket_;
  sockaddr_in destination_;
  std::uint64_t sent_ = 0;
};

}  // namespace presentpostures::adapters
