// presentpostures send PACKETS.csv --to ADDR:PORT [--speed X]
//
// Sends a watch stream as UDP datagrams in the original wire format, at the
// original pacing or X times faster (see adapters/udp_sender.hpp for how
// each sensor keeps its own pace). PACKETS.csv has the header
// sensor_id,timestamp_ms,w,x,y,z: integers 0..4294967295 for the first two,
// decimal numbers for the quaternion (scalar first). nan and inf are sent as
// they are, so hostile streams can be replayed; a finite number outside the
// float range is malformed input. Stops cleanly on SIGINT/SIGTERM.
//
// Structure: each input kind turns its file into a send schedule
// (load_schedule dispatches on the file name), and send_schedule_to sends
// any schedule, so another kind of input only adds a loader.

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <memory>
#include <presentpostures/adapters/udp_sender.hpp>
#include <presentpostures/io/csv.hpp>
#include <string>
#include <vector>

#include "commands.hpp"
#include "live_udp.hpp"
#include "session_schedule.hpp"

namespace presentpostures::cli {
namespace {

struct SendOptions {
  std::string input;
  std::string to;
  double speed = 1.0;
};

const InputPosition command_line{"command line", std::nullopt, std::nullopt, std::nullopt};

bool ends_with(const std::string& text, const std::string& suffix) {
  return text.size() >= suffix.size() &&
         text.compare(text.size() - suffix.size(), suffix.size(), suffix) == 0;
}

/// The packets of PACKETS.csv, in file order.
std::vector<adapters::SmartwatchPacket> read_packets_csv(const std::string& path) {
  std::ifstream file(path);
  if (!file) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::CsvReader csv(file, path);
  csv.expect_header({"sensor_id", "timestamp_ms", "w", "x", "y", "z"});
  constexpr std::int64_t max_u32 = std::numeric_limits<std::uint32_t>::max();
  const auto component = [&csv](std::size_t index) {
    const double value = csv.number(index);
    if (std::isfinite(value) && std::abs(value) > static_cast<double>(std::numeric_limits<float>::max()))
      csv.fail(index, "outside the float range: '" + std::string(csv.field(index)) + "'");
    return static_cast<float>(value);
  };
  std::vector<adapters::SmartwatchPacket> packets;
  while (csv.next_row()) {
    adapters::SmartwatchPacket packet;
    packet.sensor_id = static_cast<std::uint32_t>(csv.integer(0, 0, max_u32));
    packet.timestamp_ms = static_cast<std::uint32_t>(csv.integer(1, 0, max_u32));
    packet.w = component(2);
    packet.x = component(3);
    packet.y = component(4);
    packet.z = component(5);
    packets.push_back(packet);
  }
  return packets;
}

/// The send schedule for one input file, by its kind.
std::vector<adapters::ScheduledPacket> load_schedule(const std::string& path, double speed) {
  if (is_session_log(path)) return schedule_from_session_log(path, speed);
  if (ends_with(path, ".csv")) return adapters::schedule_by_timestamps(read_packets_csv(path), speed);
  throw InputError({path, std::nullopt, std::nullopt, std::nullopt},
                   "unknown input kind (expected PACKETS.csv or SESSION.xdf)");
}

/// Sends a schedule to `destination` at its pace until done or SIGINT/SIGTERM;
/// reports on stderr.
void send_schedule_to(const std::vector<adapters::ScheduledPacket>& schedule,
                      const adapters::UdpEndpoint& destination) {
  install_stop_signal_handlers();
  adapters::UdpSender sender(destination);
  const Nanoseconds start = presentpostures::detail::steady_now();
  const std::size_t sent = sender.send_schedule(schedule, [] { return stop_signal_received(); });
  const double seconds = to_milliseconds(presentpostures::detail::steady_now() - start) * 1e-3;
  std::fprintf(stderr, "presentpostures: sent %zu of %zu packets to %s:%u in %.3f s (%.0f packets/s)%s\n",
               sent, schedule.size(), adapters::format_ipv4(destination.address).c_str(), destination.port,
               seconds, seconds > 0 ? static_cast<double>(sent) / seconds : 0.0,
               sent < schedule.size() ? ", stopped by signal" : "");
}

void run(const SendOptions& options) {
  const std::optional<adapters::UdpEndpoint> destination = adapters::parse_udp_endpoint(options.to);
  if (!destination) throw InputError(command_line, "--to: expected IPv4ADDR:PORT, got '" + options.to + "'");
  if (!(options.speed > 0) || !std::isfinite(options.speed))
    throw InputError(command_line, "--speed: must be a positive number");
  send_schedule_to(load_schedule(options.input, options.speed), *destination);
}

}  // namespace

void register_send(CLI::App& app) {
  auto options = std::make_shared<SendOptions>();
  CLI::App* command = app.add_subcommand(
      "send", "Send a watch stream as UDP packets in the original wire format, at original pacing");
  command
      ->add_option("input", options->input,
                   "PACKETS.csv with header sensor_id,timestamp_ms,w,x,y,z, or SESSION.xdf (a session log)")
      ->required();
  command->add_option("--to", options->to, "destination IPv4ADDR:PORT (broadcast addresses allowed)")
      ->required();
  command->add_option("--speed", options->speed, "send X times faster than recorded")->capture_default_str();
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
