// presentpostures receive [--bind ADDR] [--port P] [--duration-s S] -o SESSION.xdf
//
// Records live watch packets into a session log (io/session_log.hpp, layout
// in docs/session-log.md): one XDF stream per (source, sensor_id), each
// valid packet a sample stamped with its receive time, fields exactly as on
// the wire. Rejected datagrams are not samples; the receiver's counters go
// into the event stream once a second and at the end ("receiver_stats").
// Rates, loss and rejections go to stderr once a second. SIGINT, SIGTERM or
// --duration-s stop it with the file complete (footers written, fsynced).
//
// A packet whose quaternion is not within 1e-3 of unit (off_unit, the
// tolerance of io::InputLimits::float_quaternion_norm_tolerance) is not
// recorded: the session log reader refuses such a sample, and receive never
// writes a file its own reader refuses. Such packets are counted
// ("not_recorded" in receiver_stats, one line on stderr at the end).
//
// Crash safety: the receiver polls at most every 10 ms, and every poll calls
// flush_if_due(), which writes and fflushes samples older than 50 ms. A
// SIGKILL therefore loses at most the packets of the last ~60 ms (the kill
// test in tests/test_session_log.cpp checks "nothing older than 100 ms").

#include <algorithm>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/io/session_log.hpp>
#include <string>

#include "commands.hpp"
#include "live_udp.hpp"

namespace presentpostures::cli {
namespace {

struct ReceiveOptions {
  adapters::UdpReceiverOptions receiver;
  double duration_s = 0;
  std::string output;
};

nlohmann::json receiver_stats(const adapters::UdpReceiver& receiver, std::uint64_t not_recorded) {
  const adapters::ReceiverCounters& c = receiver.counters();
  nlohmann::json rejected;
  for (std::size_t reason = 0; reason < adapters::receive_rejection_count; ++reason)
    rejected[adapters::to_string(static_cast<adapters::ReceiveRejection>(reason))] = c.rejected[reason];
  nlohmann::json sensors = nlohmann::json::array();
  for (const adapters::SensorCounters& s : receiver.sensors())
    sensors.push_back({{"sensor", adapters::to_string(s.key())},
                       {"packets", s.packets()},
                       {"estimated_lost", s.estimated_lost()},
                       {"timestamp_backwards", s.timestamp_backwards()},
                       {"off_unit", s.off_unit()}});
  return {{"event", "receiver_stats"},
          {"datagrams", c.datagrams},
          {"accepted", c.accepted},
          {"rejected", rejected},
          {"off_unit", c.off_unit},
          {"not_recorded", not_recorded},
          {"held", c.held},
          {"kernel_timestamps", c.kernel_timestamps},
          {"steady_timestamps", c.steady_timestamps},
          {"clamped_timestamps", c.clamped_timestamps},
          {"sensors", sensors}};
}

void run(const ReceiveOptions& options) {
  // Written as it is received, not staged (crash safety above): a directory is refused, a symlink,
  // device or FIFO written through (never replaced), an existing file truncated.
  refuse_directory_output(options.output, "-o");
  install_stop_signal_handlers();
  adapters::UdpReceiverOptions receiver_options = options.receiver;
  receiver_options.poll_timeout =
      std::min<Nanoseconds>(receiver_options.poll_timeout, std::chrono::milliseconds(10));
  adapters::UdpReceiver receiver(receiver_options);
  io::SessionLogWriter log(options.output, adapters::to_string(receiver.clock()));
  log.write_event(presentpostures::detail::steady_now(),
                  nlohmann::json{{"event", "session_start"},
                                 {"receiver", receiver.describe()},
                                 {"receive_clock", adapters::to_string(receiver.clock())}}
                      .dump());

  const std::optional<Nanoseconds> duration = duration_from_seconds(options.duration_s);
  SourceText source_text;
  Nanoseconds last_stats = presentpostures::detail::steady_now();
  std::uint64_t not_recorded = 0;
  run_receiver_loop(
      receiver, duration,
      [&](const adapters::ReceivedPacket& packet) {
        const adapters::SmartwatchPacket& wire = packet.sample.packet;
        if (!io::is_unit_quaternion(wire.w, wire.x, wire.y, wire.z,
                                    io::InputLimits::float_quaternion_norm_tolerance)) {
          ++not_recorded;
          return;
        }
        io::WatchSample sample;
        sample.receive_time = packet.receive_time;
        sample.timestamp_ms = wire.timestamp_ms;
        sample.wxyz = {wire.w, wire.x, wire.y, wire.z};
        log.write_watch(source_text(packet.sensor.source_ipv4), wire.sensor_id, sample);
      },
      [&](Nanoseconds now) {
        if (now - last_stats >= std::chrono::seconds(1)) {
          log.write_event(now, receiver_stats(receiver, not_recorded).dump());
          last_stats = now;
        }
        log.flush_if_due();
      });
  const Nanoseconds end = presentpostures::detail::steady_now();
  log.write_event(end, receiver_stats(receiver, not_recorded).dump());
  log.write_event(end, nlohmann::json{{"event", "session_end"}}.dump());
  log.close();
  std::fprintf(stderr, "presentpostures: wrote %s (%llu bytes)\n", options.output.c_str(),
               static_cast<unsigned long long>(log.xdf().bytes_written()));
  if (not_recorded > 0)
    std::fprintf(stderr,
                 "presentpostures: %llu packets not recorded: quaternion norm not within 0.001 of 1\n",
                 static_cast<unsigned long long>(not_recorded));
}

}  // namespace

void register_receive(CLI::App& app) {
  auto options = std::make_shared<ReceiveOptions>();
  CLI::App* command = app.add_subcommand(
      "receive", "Record live watch packets into a session log (XDF); rates, loss and rejections on stderr");
  add_receiver_options(command, options->receiver, options->duration_s);
  command
      ->add_option("-o,--output", options->output,
                   "SESSION.xdf to write as packets arrive (an existing file is truncated)")
      ->required();
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
