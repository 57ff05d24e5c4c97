// presentpostures send-kinect FILE --format keraal|laban|xdf --to ADDR:PORT [--speed X] [--rate-hz R]
//
// Replays a recorded Kinect v2 body stream as KinectV2-OSC traffic
// (adapters/kinect_osc.hpp; docs/live-io.md): per body of every frame, 25
// joint messages and 2 hand messages, one UDP datagram each, at the
// recording's pacing or X times faster. Frame k is due at
// (t_k - t_0) / speed, t_k being the frame's RelativeTime (laban), k /
// rate-hz (keraal, which has no time stamps) or its receive time (xdf: the
// session log's kinect_body samples; several bodies of one frame share it).
// Only positions and tracking states go out: the format has no orientation
// and no time stamp. Hands are sent as Unknown/Low (no recording has them).
// Stops cleanly on SIGINT/SIGTERM.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <presentpostures/adapters/kinect_osc.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <presentpostures/io/session_log.hpp>
#include <string>
#include <thread>
#include <vector>

#include "commands.hpp"
#include "live_udp.hpp"

namespace presentpostures::cli {
namespace {

struct SendKinectOptions {
  std::string input;
  std::string format;
  std::string to;
  double speed = 1.0;
  double rate_hz = 30.0;
};

const InputPosition command_line{"command line", std::nullopt, std::nullopt, std::nullopt};

struct ScheduledBody {
  Nanoseconds time{0};  ///< the recording's time of the body
  kinect_v2::Body body;
};

std::vector<ScheduledBody> from_frames(const std::vector<kinect_v2::BodyFrame>& frames) {
  std::vector<ScheduledBody> out;
  for (const auto& frame : frames)
    for (const auto& body : frame.bodies) out.push_back({kinect_v2::frame_time(frame), body});
  return out;
}

std::vector<ScheduledBody> from_session_log(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::SessionLogReader reader(file, path);
  std::vector<ScheduledBody> out;
  while (const auto record = reader.next()) {
    const auto* sample = std::get_if<io::KinectBodySample>(&record->data);
    if (sample == nullptr) continue;
    ScheduledBody scheduled;
    scheduled.time = sample->receive_time;
    scheduled.body.tracking_id = sample->tracking_id;
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      scheduled.body.joints[j].camera_position_m = sample->joints[j].position_m;
      scheduled.body.joints[j].tracking_state =
          static_cast<kinect_v2::TrackingState>(sample->joints[j].tracking_state);
    }
    out.push_back(scheduled);
  }
  if (reader.xdf().end() == io::XdfEnd::truncated)
    std::fprintf(
        stderr,
        "presentpostures: %s is truncated (a recording that did not finish); sending its %zu bodies\n",
        path.c_str(), out.size());
  if (out.empty())
    throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "no Kinect bodies in the log");
  std::stable_sort(out.begin(), out.end(),
                   [](const ScheduledBody& a, const ScheduledBody& b) { return a.time < b.time; });
  return out;
}

void run(const SendKinectOptions& options) {
  const std::optional<adapters::UdpEndpoint> destination = adapters::parse_udp_endpoint(options.to);
  if (!destination) throw InputError(command_line, "--to: expected IPv4ADDR:PORT, got '" + options.to + "'");
  if (!(options.speed > 0) || !std::isfinite(options.speed))
    throw InputError(command_line, "--speed: must be a positive number");
  std::vector<ScheduledBody> schedule;
  if (options.format == "keraal") {
    if (!(options.rate_hz >= 0.01 && options.rate_hz <= 1e9))
      throw InputError(command_line, "--rate-hz: must lie in [0.01, 1e9]");
    schedule = from_frames(io::read_keraal_file(options.input, options.rate_hz).frames);
  } else if (options.format == "laban") {
    schedule = from_frames(io::read_laban_csv_file(options.input).frames);
  } else {
    schedule = from_session_log(options.input);
  }
  for (const ScheduledBody& scheduled : schedule)
    for (const auto& joint : scheduled.body.joints)
      for (const double v : joint.camera_position_m)
        if (!std::isfinite(v) || std::fabs(v) > 1e30)
          throw InputError({options.input, std::nullopt, std::nullopt, std::nullopt},
                           "a joint position is not a finite float");

  install_stop_signal_handlers();
  presentpostures::detail::FileDescriptor socket = presentpostures::detail::open_udp_socket();
  const sockaddr_in to =
      presentpostures::detail::ipv4_socket_address(destination->address, destination->port);
  const Nanoseconds start = presentpostures::detail::steady_now();
  const Nanoseconds first = schedule.front().time;
  std::size_t bodies = 0, datagrams = 0, failed = 0;
  for (const ScheduledBody& scheduled : schedule) {
    if (stop_signal_received()) break;
    const Nanoseconds due =
        start +
        Nanoseconds(std::llround(static_cast<double>((scheduled.time - first).count()) / options.speed));
    while (!stop_signal_received()) {
      const Nanoseconds now = presentpostures::detail::steady_now();
      if (now >= due) break;
      std::this_thread::sleep_for(std::min<Nanoseconds>(due - now, std::chrono::milliseconds(50)));
    }
    if (stop_signal_received()) break;
    for (const auto& datagram : adapters::kinect_osc_datagrams(scheduled.body)) {
      const ssize_t sent = ::sendto(socket.get(), datagram.data(), datagram.size(), 0,
                                    reinterpret_cast<const sockaddr*>(&to), sizeof to);
      ++(sent == static_cast<ssize_t>(datagram.size()) ? datagrams : failed);
    }
    ++bodies;
  }
  const double seconds = to_milliseconds(presentpostures::detail::steady_now() - start) * 1e-3;
  std::fprintf(
      stderr, "presentpostures: sent %zu of %zu bodies (%zu datagrams, %zu failed) to %s:%u in %.3f s%s\n",
      bodies, schedule.size(), datagrams, failed, adapters::format_ipv4(destination->address).c_str(),
      destination->port, seconds, bodies < schedule.size() ? ", stopped by signal" : "");
}

}  // namespace

void register_send_kinect(CLI::App& app) {
  auto options = std::make_shared<SendKinectOptions>();
  CLI::App* command = app.add_subcommand(
      "send-kinect",
      "Send a recorded Kinect v2 body stream as KinectV2-OSC messages (OSC/UDP), at recorded pacing");
  command->add_option("input", options->input, "the recording")->required()->check(CLI::ExistingFile);
  command
      ->add_option("--format", options->format,
                   "keraal (KERAAL .txt), laban (Labanotation CSV) or xdf (session log)")
      ->required()
      ->check(CLI::IsMember({"keraal", "laban", "xdf"}));
  command->add_option("--to", options->to, "destination IPv4ADDR:PORT (KinectV2-OSC's default port is 12345)")
      ->required();
  command->add_option("--speed", options->speed, "send X times faster than recorded")->capture_default_str();
  command->add_option("--rate-hz", options->rate_hz, "frame rate of a keraal file (it has no time stamps)")
      ->capture_default_str();
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
