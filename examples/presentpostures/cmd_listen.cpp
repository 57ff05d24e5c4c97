// presentpostures listen [--bind ADDR] [--port P] [--duration-s S]
//
// Receives watch packets and prints each valid one as a CSV line on stdout:
//   receive_ns,source,sensor_id,timestamp_ms,w,x,y,z
// receive_ns is the receive time in ns on the host's steady clock
// (CLOCK_MONOTONIC), source the sender's IPv4 address, and w,x,y,z the
// quaternion exactly as received (%.9g round-trips a float; a non-unit
// quaternion is printed as sent and counted as off_unit on stderr). Rates,
// loss and rejections go to stderr once a second. Stops cleanly on SIGINT,
// SIGTERM or after --duration-s.

#include <cstdio>
#include <memory>
#include <optional>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <string>

#include "commands.hpp"
#include "live_udp.hpp"

namespace presentpostures::cli {
namespace {

struct ListenOptions {
  adapters::UdpReceiverOptions receiver;
  double duration_s = 0;
};

void run(const ListenOptions& options) {
  install_stop_signal_handlers();
  adapters::UdpReceiver receiver(options.receiver);
  // Fully buffered stdout, flushed once a second, keeps up with tens of
  // thousands of packets per second. Static: stdout uses it until exit.
  static char buffer[1 << 20];
  std::setvbuf(stdout, buffer, _IOFBF, sizeof buffer);
  std::fputs("receive_ns,source,sensor_id,timestamp_ms,w,x,y,z\n", stdout);
  const std::optional<Nanoseconds> duration = duration_from_seconds(options.duration_s);
  SourceText source_text;
  Nanoseconds last_flush = presentpostures::detail::steady_now();
  run_receiver_loop(
      receiver, duration,
      [&](const adapters::ReceivedPacket& packet) {
        const adapters::SmartwatchPacket& wire = packet.sample.packet;
        std::fprintf(stdout, "%lld,%s,%u,%u,%.9g,%.9g,%.9g,%.9g\n",
                     static_cast<long long>(packet.receive_time.count()),
                     source_text(packet.sensor.source_ipv4).c_str(), wire.sensor_id, wire.timestamp_ms,
                     static_cast<double>(wire.w), static_cast<double>(wire.x), static_cast<double>(wire.y),
                     static_cast<double>(wire.z));
      },
      [&](Nanoseconds now) {
        if (now - last_flush >= std::chrono::seconds(1)) {
          std::fflush(stdout);
          last_flush = now;
        }
      });
  std::fflush(stdout);
}

}  // namespace

void register_listen(CLI::App& app) {
  auto options = std::make_shared<ListenOptions>();
  CLI::App* command = app.add_subcommand(
      "listen",
      "Receive watch packets over UDP; print each as CSV on stdout, rates/loss/rejections on stderr");
  add_receiver_options(command, options->receiver, options->duration_s);
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
