#pragma once

// Shared by the commands that receive live watch packets (listen; receive
// records the same stream into a session log): the receiver options on the
// command line, SIGINT/SIGTERM handling, and the poll loop with its
// once-a-second report on stderr.

#include <CLI/CLI.hpp>

#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <optional>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/io/validate.hpp>
#include <string>
#include <vector>

#include "output.hpp"

namespace presentpostures::cli {

namespace detail {
inline volatile std::sig_atomic_t stop_signal = 0;
inline void on_stop_signal(int) { stop_signal = 1; }
}  // namespace detail

/// SIGINT and SIGTERM set a flag (no SA_RESTART, so a blocking poll returns
/// with EINTR at once); the loops below stop at the next check.
inline void install_stop_signal_handlers() {
  struct sigaction action {};
  action.sa_handler = detail::on_stop_signal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = 0;
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

inline bool stop_signal_received() { return detail::stop_signal != 0; }

/// The largest --max-sensors.
inline constexpr std::size_t max_sensors_limit = 4094;

/// --bind, --port, --max-sensors, --allow and --duration-s, into `options` and `duration_s`.
inline void add_receiver_options(CLI::App* command, adapters::UdpReceiverOptions& options,
                                 double& duration_s) {
  command->add_option("--bind", options.bind_address, "IPv4 address to bind (0.0.0.0: unicast and broadcast)")
      ->capture_default_str();
  command->add_option("--port", options.port, "UDP port (0: any free port, printed on stderr)")
      ->capture_default_str();
  // receive writes one XDF stream per sensor: the readers accept 4096 streams, two are the events and Kinect.
  command->add_option("--max-sensors", options.max_sensors, "most distinct (source, sensor_id) pairs tracked")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{1}, max_sensors_limit));
  command->add_option("--allow", options.allowed_sources, "accept only these source addresses (repeatable)");
  command
      ->add_option("--admit-after", options.admission_packets,
                   "track a new sensor after this many consecutive plausible packets (0: at once)")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{0}, std::size_t{100}));
  command
      ->add_option("--receive-buffer-bytes", options.receive_buffer_bytes,
                   "SO_RCVBUF request (0: system default)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  command
      ->add_option("--duration-s", duration_s, "stop after this many seconds (default: until SIGINT/SIGTERM)")
      ->check(FiniteRange(1e-6, io::InputLimits::max_duration_s));
}

/// Prints, once a second, the rejection counts and the rate and loss of the
/// first report_max_sensors sensors (then one line for the rest), from the
/// receiver's counters: a report stays a few kB whatever the senders do.
class ReceiverReport {
 public:
  explicit ReceiverReport(const adapters::UdpReceiver& receiver) : receiver_(receiver) {}

  void print(Nanoseconds since_start, Nanoseconds interval) {
    const double seconds = static_cast<double>(interval.count()) * 1e-9;
    const adapters::ReceiverCounters& counters = receiver_.counters();
    std::fprintf(stderr,
                 "[%.1f s] %zu sensors, %llu packets, rejected %llu:", to_milliseconds(since_start) * 1e-3,
                 receiver_.sensors().size(), static_cast<unsigned long long>(counters.accepted),
                 static_cast<unsigned long long>(counters.rejected_total()));
    for (std::size_t reason = 0; reason < adapters::receive_rejection_count; ++reason)
      std::fprintf(stderr, " %s %llu", adapters::to_string(static_cast<adapters::ReceiveRejection>(reason)),
                   static_cast<unsigned long long>(counters.rejected[reason]));
    std::fprintf(stderr, ", off_unit %llu, held %llu\n", static_cast<unsigned long long>(counters.off_unit),
                 static_cast<unsigned long long>(counters.held));
    const auto& sensors = receiver_.sensors();
    last_packets_.resize(sensors.size(), 0);
    for (std::size_t i = 0; i < sensors.size(); ++i) {
      const adapters::SensorCounters& sensor = sensors[i];
      if (i >= report_max_sensors) {
        last_packets_[i] = sensor.packets();
        continue;
      }
      const std::uint64_t packets = sensor.packets();
      const double rate = seconds > 0 ? static_cast<double>(packets - last_packets_[i]) / seconds : 0.0;
      const std::uint64_t lost = sensor.estimated_lost();
      const double lost_percent = 100.0 * static_cast<double>(lost) / static_cast<double>(packets + lost);
      std::fprintf(stderr,
                   "  %s: %.1f packets/s, %llu packets, lost %llu (%.2f%%), backwards %llu, period %u ms\n",
                   adapters::to_string(sensor.key()).c_str(), rate, static_cast<unsigned long long>(packets),
                   static_cast<unsigned long long>(lost), lost_percent,
                   static_cast<unsigned long long>(sensor.timestamp_backwards()), sensor.period_ms());
      last_packets_[i] = packets;
    }
    if (sensors.size() > report_max_sensors)
      std::fprintf(stderr, "  ... and %zu more sensors\n", sensors.size() - report_max_sensors);
  }

  static constexpr std::size_t report_max_sensors = 16;

 private:
  const adapters::UdpReceiver& receiver_;
  std::vector<std::uint64_t> last_packets_;
};

/// Polls `receiver` until SIGINT/SIGTERM (install_stop_signal_handlers
/// first) or, when given, `duration`; calls on_packet for every valid
/// packet, on_tick(now) after every poll (at most options.poll_timeout
/// apart: time to flush a file), and prints the report once a second and
/// once at the end. Returns the time it ran.
template <class OnPacket>
Nanoseconds run_receiver_loop(adapters::UdpReceiver& receiver, std::optional<Nanoseconds> duration,
                              OnPacket&& on_packet, const std::function<void(Nanoseconds)>& on_tick = {}) {
  std::fprintf(stderr, "presentpostures: %s\n", receiver.describe().c_str());
  if (receiver.receive_buffer_capped())
    std::fprintf(
        stderr,
        "presentpostures: warning: SO_RCVBUF capped at %d bytes (requested %d): bursts may be lost; raise "
        "net.core.rmem_max (sysctl -w net.core.rmem_max=%d)\n",
        receiver.receive_buffer_bytes(), receiver.options().receive_buffer_bytes,
        receiver.options().receive_buffer_bytes);
  ReceiverReport report(receiver);
  const Nanoseconds start = presentpostures::detail::steady_now();
  Nanoseconds last_report = start;
  Nanoseconds now = start;
  while (!stop_signal_received() && !(duration && now - start >= *duration)) {
    receiver.poll_once(on_packet);
    now = presentpostures::detail::steady_now();
    if (on_tick) on_tick(now);
    if (now - last_report >= std::chrono::seconds(1)) {
      report.print(now - start, now - last_report);
      last_report = now;
    }
  }
  if (now > last_report) report.print(now - start, now - last_report);
  const adapters::ReceiverCounters& counters = receiver.counters();
  std::fprintf(
      stderr,
      "presentpostures: stopped after %.3f s: %llu datagrams, %llu accepted, %llu rejected, receive times "
      "%llu kernel / %llu steady_clock / %llu clamped\n",
      to_milliseconds(now - start) * 1e-3, static_cast<unsigned long long>(counters.datagrams),
      static_cast<unsigned long long>(counters.accepted),
      static_cast<unsigned long long>(counters.rejected_total()),
      static_cast<unsigned long long>(counters.kernel_timestamps),
      static_cast<unsigned long long>(counters.steady_timestamps),
      static_cast<unsigned long long>(counters.clamped_timestamps));
  return now - start;
}

/// --duration-s as a duration; nullopt (run until a signal) for 0.
inline std::optional<Nanoseconds> duration_from_seconds(double seconds) {
  if (!(seconds > 0)) return std::nullopt;
  return Nanoseconds(static_cast<std::int64_t>(std::llround(seconds * 1e9)));  // at most 3.2e16 ns
}

/// The dotted text of a packet's source address, formatted again only
/// when the source changes (packets come in runs from one watch).
class SourceText {
 public:
  const std::string& operator()(std::uint32_t source_ipv4) {
    if (source_ipv4 != source_ || text_.empty()) {
      source_ = source_ipv4;
      text_ = adapters::format_ipv4(source_ipv4);
    }
    return text_;
  }

 private:
  std::uint32_t source_ = 0;
  std::string text_;
};

}  // namespace presentpostures::cli
