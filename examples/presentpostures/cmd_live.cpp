// presentpostures live [--watch-port 5040] [--kinect-port 12345] [--vmc HOST:PORT] [--record S.xdf]
//                      [--setup fused|K|KW|KWA] [--frame-ms 10] [--max-latency-ms 100] [--duration-s D]
//                      [--out DIR] [--bind ADDR] [--wrist-watch SENSOR] [--arm-watch SENSOR]
//                      [--dominant right|left] [--countdown-s 3] [--pose-s 2] [--no-calibration]
//                      [--board SESSION.xdf] [--ink] [--pen-offset-m 0.06] [--view-port PORT]
//                      [--max-pose-spread-deg 10] [--kinect-latency off|MS]
//
// Live capture (docs/live-io.md): watch packets (the smartwatch UDP format,
// adapters/udp_receiver.hpp) and Kinect v2 bodies (KinectV2-OSC,
// adapters/kinect_osc.hpp) go into the online pipeline (pipeline/live.hpp) as
// they arrive; its frames go to the sinks: VMC bundles (--vmc,
// adapters/vmc.hpp) for the chosen setup, and per setup DIR/trace_<setup>.csv
// (--out; the wrist path, the same columns as `replay`). --record writes a
// session log (io/session_log.hpp, docs/session-log.md) with every watch
// packet, every Kinect body as assembled, and the session's events (the
// frame period, bone assignment, calibration windows and results, receiver
// statistics), so `presentpostures replay S.xdf` replays the session.
//
// --board takes the board placement (and pattern) from a session log's
// board event; it goes into the pipeline and the recording. With it, the
// live ink (ink.hpp's InkRecognizer on the --setup's wrist point, as
// `replay --ink`) goes to DIR/ink.inkml and DIR/ink.svg (--ink, rewritten
// as each stroke completes, live_ink.hpp) and to the viewer (--view-port).
//
// Calibration is guided on stderr: once the presenter and a watch with a
// role are in, the alignment pose and then the default pose are each
// announced with a countdown, held for --pose-s, and reported as accepted or
// refused with the reason. Watches get their roles by --wrist-watch /
// --arm-watch ("source-sensor_id", e.g. 192.168.0.105-0) or, without them,
// by order of appearance (first wrist, second arm).
//
// Once a second on stderr: watch rates and loss, Kinect messages, frames
// and rejections, frames out, deadline frames, the latency of the frames
// out (send time minus the frame's time, p50/p99/max over the second), and
// each watch's calibration state. SIGINT, SIGTERM or --duration-s end the
// session cleanly: the remaining frames leave, the recording is closed.
//
// Structure: inputs are polled in one loop; every frame goes to each
// FrameSink in `sinks` (add a sink class to add an output).

#include <poll.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/adapters/kinect_osc.hpp>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <presentpostures/adapters/vmc.hpp>
#include <presentpostures/ink.hpp>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/pipeline/live.hpp>
#include <string>
#include <variant>
#include <vector>

#include "commands.hpp"
#include "live_ink.hpp"
#include "live_udp.hpp"
#ifdef PRESENTPOSTURES_HAVE_LIVE_VIEW
#include "live_view.hpp"
#endif

namespace presentpostures::cli {
namespace {

struct LiveCommandOptions {
  std::string bind = "0.0.0.0";
  std::uint16_t watch_port = adapters::smartwatch_default_port;
  std::uint16_t kinect_port = adapters::kinect_osc_default_port;
  std::string vmc;
  std::string record;
  std::string out;
  std::string setup = "fused";
  double frame_ms = 10;
  double max_latency_ms = 100;
  double duration_s = 0;
  std::string wrist_watch, arm_watch;
  std::string dominant = "right";
  double countdown_s = 3;
  double pose_s = 2;
  bool no_calibration = false;
  double max_pose_spread_deg = pipeline::pipeline_calibration_options().max_spread_deg;
  std::string kinect_latency = "off";
  int view_port = -1;  ///< --view-port: serve the viewer (docs/viewer.md); -1: off
  std::string board;   ///< --board: a session log whose board event places the board
  bool ink = false;    ///< --ink: DIR/ink.inkml, DIR/ink.svg (needs --out and --board)
  double pen_offset_m = InkOptionsd{}.pen_offset_m;
};

const InputPosition command_line{"command line", std::nullopt, std::nullopt, std::nullopt};

Nanoseconds from_ms(double ms) { return Nanoseconds(std::llround(ms * 1e6)); }
double seconds_of(Nanoseconds t) { return static_cast<double>(t.count()) * 1e-9; }

/// --kinect-latency: off or milliseconds, as replay's; the live pipeline
/// cannot estimate it (replay the recording: it prints the estimate).
Nanoseconds parse_kinect_latency(const std::string& text) {
  if (text == "off") return Nanoseconds(0);
  char* end = nullptr;
  const double ms = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || !std::isfinite(ms) || std::abs(ms) > 1000)
    throw InputError(command_line,
                     "--kinect-latency: 'off' or milliseconds in [-1000, 1000], not '" + text +
                         "' (live cannot estimate it: replay the recording, it prints the estimate)");
  return from_ms(ms);
}

Setup parse_setup(const std::string& text) {
  for (const Setup s : {Setup::K, Setup::KW, Setup::KWA, Setup::fused})
    if (text == to_string(s)) return s;
  throw InputError(command_line, "--setup: expected K, KW, KWA or fused, got '" + text + "'");
}

/// Percentiles of a second's latencies (ms).
struct LatencyWindow {
  std::vector<double> ms;
  std::string summary() {
    if (ms.empty()) return "no frames";
    std::sort(ms.begin(), ms.end());
    const auto at = [&](double q) {
      return ms[std::min(ms.size() - 1, static_cast<std::size_t>(q * static_cast<double>(ms.size())))];
    };
    char text[96];
    std::snprintf(text, sizeof text, "p50 %.1f ms, p99 %.1f ms, max %.1f ms", at(0.5), at(0.99), ms.back());
    ms.clear();
    return text;
  }
};

/// An output of the live frames.
class FrameSink {
 public:
  virtual ~FrameSink() = default;
  /// Called for every frame, in order, right after it left the pipeline (`now`).
  virtual void on_frame(const pipeline::LiveFrame& frame, const pipeline::LivePipeline& live,
                        Nanoseconds now) = 0;
  /// One line for the once-a-second status (empty: nothing to say).
  virtual std::string status() { return {}; }
  /// End of the session.
  virtual void close() {}
};

/// VMC bundles of one setup's skeleton (adapters/vmc.hpp).
class VmcSink : public FrameSink {
 public:
  VmcSink(const adapters::UdpEndpoint& to, std::size_t setup_index)
      : sender_(adapters::format_ipv4(to.address), to.port), setup_(setup_index) {
    std::fprintf(stderr, "presentpostures: %s\n", sender_.describe().c_str());
  }

  void on_frame(const pipeline::LiveFrame& frame, const pipeline::LivePipeline& live, Nanoseconds) override {
    if (!first_) first_ = frame.time;
    const pipeline::SetupOutput& out = frame.setups[setup_];
    if (!out.body) {
      ++no_pose_;
      return;
    }
    const Skeleton<double>& skeleton = live.skeleton();
    const auto fk = skeleton.joint_positions(out.body->root_position, out.body->world_q_bone);
    std::vector<Eigen::Vector3d> positions(kinect_v2::joint_count);
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
      positions[j] = out.joint_position[j].value_or(fk[j]);
    const bool calibrated = frame.quality.calibrated[0] || frame.quality.calibrated[1];
    sender_.send(adapters::vmc_frame(skeleton, positions, out.body->world_q_bone),
                 static_cast<float>(seconds_of(frame.time - *first_)), calibrated);
  }

  std::string status() override {
    return "vmc: " + std::to_string(sender_.sent()) + " bundles, " + std::to_string(sender_.failed()) +
           " failed, " + std::to_string(no_pose_) + " frames without a pose yet";
  }

 private:
  adapters::VmcSender sender_;
  std::size_t setup_;
  std::optional<Nanoseconds> first_;  ///< /VMC/Ext/T: the frame's time since the first frame out
  std::uint64_t no_pose_ = 0;
};

/// The live ink: ink.hpp's streaming InkRecognizer (the segmentation `replay --ink`
/// runs in batch) on one setup's wrist point; each stroke, as it completes,
/// goes to every listener (the ink files, the viewer).
class InkSink : public FrameSink {
 public:
  InkSink(const BoardPlacement<double>& board, std::size_t setup, const InkOptionsd& options)
      : ink_(board, options), setup_(setup) {}
  void on_frame(const pipeline::LiveFrame& frame, const pipeline::LivePipeline&, Nanoseconds) override {
    deliver(ink_.push(frame.time, frame.setups[setup_].wrist.position));
  }
  std::string status() override { return "ink: " + std::to_string(strokes_) + " strokes"; }
  void close() override { deliver(ink_.finish()); }
  std::vector<std::function<void(const InkStroked&)>> listeners;

 private:
  void deliver(const std::vector<InkStroked>& strokes) {
    for (const auto& stroke : strokes) {
      for (const auto& listener : listeners) listener(stroke);
      ++strokes_;
    }
  }
  InkRecognizer<double> ink_;
  std::size_t setup_;
  std::uint64_t strokes_ = 0;
};

/// The board event of a session log (the last one), as JSON text.
std::string board_event_of(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::SessionLogReader reader(in, path);
  std::string board;
  while (const auto record = reader.next())
    if (const auto* event = std::get_if<io::SessionEvent>(&record->data)) {
      const auto json = nlohmann::json::parse(event->json, nullptr, false);
      if (json.is_object() && json.value("event", "") == "board") board = event->json;
    }
  if (board.empty())
    throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "--board: no board event");
  return board;
}

#ifdef PRESENTPOSTURES_HAVE_LIVE_VIEW
/// --view-port: the viewer page over HTTP, frames and ink strokes over WebSocket (live_view.hpp).
class ViewSink : public FrameSink {
 public:
  ViewSink(const LiveViewOptions& options, const pipeline::LivePipeline& live,
           const std::vector<Setup>& setups, std::size_t ink_setup)
      : view_(names(setups), live.skeleton(), live.events().board,
              live.events().pattern ? &*live.events().pattern : nullptr, ink_setup, options) {
    std::fprintf(stderr, "presentpostures: viewer at http://%s:%u/\n",
                 options.any_interface ? "HOST" : "127.0.0.1", static_cast<unsigned>(view_.port()));
  }
  void on_frame(const pipeline::LiveFrame& frame, const pipeline::LivePipeline& live, Nanoseconds) override {
    std::vector<std::optional<std::vector<Eigen::Vector3d>>> joints;
    std::vector<std::optional<Eigen::Vector3d>> trace;
    for (const pipeline::SetupOutput& out : frame.setups) {
      // As VmcSink: a joint the frame has no position for is the pose's forward kinematics.
      std::optional<std::vector<Eigen::Vector3d>> positions;
      if (out.body) {
        const auto fk = live.skeleton().joint_positions(out.body->root_position, out.body->world_q_bone);
        positions.emplace();
        for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
          positions->push_back(out.joint_position[j].value_or(fk[j]));
      }
      joints.push_back(std::move(positions));
      trace.push_back(out.wrist.position);
    }
    view_.frame(frame.time, joints, trace, frame.joint_state);
  }
  std::string status() override {
    return "viewer: " + std::to_string(view_.clients()) + " clients, " + std::to_string(view_.frames_sent()) +
           " frames, " + std::to_string(view_.strokes_sent()) + " strokes sent";
  }
  LiveView& view() { return view_; }

 private:
  static std::vector<std::string> names(const std::vector<Setup>& setups) {
    std::vector<std::string> out;
    for (const Setup s : setups) out.push_back(to_string(s));
    return out;
  }
  LiveView view_;
};
#endif

/// DIR/trace_<setup>.csv per setup: t_ms,x,y,z (the wrist; nan without a trace point).
class TraceSink : public FrameSink {
 public:
  TraceSink(const std::string& directory, const std::vector<Setup>& setups) {
    std::filesystem::create_directories(directory);
    for (const Setup s : setups) {
      const std::string path = directory + "/trace_" + to_string(s) + ".csv";
      files_.push_back(std::make_unique<std::ofstream>(path));
      if (!*files_.back()) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot write");
      *files_.back() << "t_ms,x,y,z\n";
    }
  }

  void on_frame(const pipeline::LiveFrame& frame, const pipeline::LivePipeline&, Nanoseconds) override {
    const std::string t = io::format_decimal_ms(frame.time);
    char line[96];
    for (std::size_t s = 0; s < files_.size(); ++s) {
      const auto& p = frame.setups[s].wrist.position;
      if (p)
        std::snprintf(line, sizeof line, ",%.17g,%.17g,%.17g\n", p->x(), p->y(), p->z());
      else
        std::snprintf(line, sizeof line, ",nan,nan,nan\n");
      *files_[s] << t << line;
    }
  }

  void close() override {
    for (auto& file : files_) file->close();
  }

 private:
  std::vector<std::unique_ptr<std::ofstream>> files_;
};

/// The guided calibration: the alignment pose, then the default pose.
class CalibrationGuide {
 public:
  CalibrationGuide(Nanoseconds countdown, Nanoseconds hold, bool enabled)
      : countdown_(countdown), hold_(hold), phase_(enabled ? Phase::waiting : Phase::done) {}

  /// Advances the guide; `ready`: the presenter and a watch with a role are in.
  template <class OnWindow>
  void step(Nanoseconds now, bool ready, pipeline::LivePipeline& live, OnWindow&& on_window) {
    switch (phase_) {
      case Phase::waiting:
        if (!announced_waiting_) {
          std::fprintf(stderr, "calibration: waiting for the presenter (Kinect) and a watch...\n");
          announced_waiting_ = true;
        }
        if (ready) start(Phase::alignment_countdown, now);
        break;
      case Phase::alignment_countdown:
      case Phase::default_countdown: countdown(now, live); break;
      case Phase::alignment_hold:
      case Phase::default_hold:
        if (now - since_ >= hold_) {
          const auto step = phase_ == Phase::alignment_hold ? pipeline::CalibrationStep::alignment
                                                            : pipeline::CalibrationStep::default_pose;
          live.end_calibration(step, now);
          on_window(step, pipeline::Window{since_, now});
          std::fprintf(stderr, "calibration: %s pose done (%.1f s), deciding when the next frame leaves\n",
                       to_string(step), seconds_of(now - since_));
          if (phase_ == Phase::alignment_hold)
            start(Phase::default_countdown, now);
          else
            phase_ = Phase::done;
        }
        break;
      case Phase::done: break;
    }
  }

  std::string state() const {
    switch (phase_) {
      case Phase::waiting: return "waiting for inputs";
      case Phase::alignment_countdown: return "alignment pose countdown";
      case Phase::alignment_hold: return "holding the alignment pose";
      case Phase::default_countdown: return "default pose countdown";
      case Phase::default_hold: return "holding the default pose";
      case Phase::done: return "poses done";
    }
    return "";
  }

 private:
  enum class Phase { waiting, alignment_countdown, alignment_hold, default_countdown, default_hold, done };

  void start(Phase phase, Nanoseconds now) {
    phase_ = phase;
    since_ = now;
    last_second_ = -1;
    const bool alignment = phase == Phase::alignment_countdown;
    std::fprintf(stderr, "calibration: next, the %s pose: %s\n", alignment ? "ALIGNMENT" : "DEFAULT",
                 alignment ? "hold the watch flat, screen up, its x axis along the board, its top "
                             "pointing into the board, and keep still"
                           : "stand facing the board in a T-pose (arms straight out to the sides, "
                             "palms down) and keep still");
  }

  void countdown(Nanoseconds now, pipeline::LivePipeline& live) {
    const Nanoseconds left = countdown_ - (now - since_);
    const auto seconds = static_cast<int>(std::ceil(seconds_of(left)));
    if (left > Nanoseconds(0)) {
      if (seconds != last_second_) std::fprintf(stderr, "calibration: %d...\n", seconds);
      last_second_ = seconds;
      return;
    }
    const bool alignment = phase_ == Phase::alignment_countdown;
    live.begin_calibration(
        alignment ? pipeline::CalibrationStep::alignment : pipeline::CalibrationStep::default_pose, now);
    std::fprintf(stderr, "calibration: hold it now, %.1f s\n", seconds_of(hold_));
    phase_ = alignment ? Phase::alignment_hold : Phase::default_hold;
    since_ = now;
  }

  Nanoseconds countdown_, hold_;
  Phase phase_;
  Nanoseconds since_{0};
  int last_second_ = -1;
  bool announced_waiting_ = false;
};

nlohmann::json receiver_counts(const adapters::UdpReceiver& watches,
                               const adapters::KinectOscReceiver& kinect, std::uint64_t not_recorded) {
  nlohmann::json watch_rejected, kinect_rejected;
  for (std::size_t r = 0; r < adapters::receive_rejection_count; ++r)
    watch_rejected[adapters::to_string(static_cast<adapters::ReceiveRejection>(r))] =
        watches.counters().rejected[r];
  for (std::size_t r = 0; r < adapters::osc_rejection_count; ++r)
    kinect_rejected[adapters::to_string(static_cast<adapters::OscRejection>(r))] =
        kinect.counters().rejected[r];
  const adapters::KinectOscCounters& k = kinect.counters();
  return {{"event", "receiver_stats"},
          {"datagrams", watches.counters().datagrams},
          {"accepted", watches.counters().accepted},
          {"rejected", watch_rejected},
          {"not_recorded", not_recorded},
          {"kinect_osc",
           {{"datagrams", k.datagrams},
            {"messages", k.messages},
            {"accepted", k.accepted},
            {"rejected", kinect_rejected},
            {"frames_complete", k.frames[0]},
            {"frames_repeated", k.frames[1]},
            {"frames_quiet_gap", k.frames[2]},
            {"missing_joints", k.missing_joints}}}};
}

void run(const LiveCommandOptions& options) {
  const Setup chosen = parse_setup(options.setup);
  const Nanoseconds kinect_delay = parse_kinect_latency(options.kinect_latency);
  if (!(options.frame_ms >= 1 && options.frame_ms <= 1000))
    throw InputError(command_line, "--frame-ms: 1 to 1000");
  if (!(options.max_latency_ms >= 0 && options.max_latency_ms <= 10000))
    throw InputError(command_line, "--max-latency-ms: 0 to 10000");
  if (!(options.countdown_s >= 0 && options.pose_s > 0))
    throw InputError(command_line, "--countdown-s >= 0, --pose-s > 0");
  if (options.ink && (options.out.empty() || options.board.empty()))
    throw InputError(command_line, "--ink needs --out DIR and --board SESSION.xdf (the board placement)");
  if (!(options.pen_offset_m >= 0 && options.pen_offset_m <= 0.5))
    throw InputError(command_line, "--pen-offset-m: 0 to 0.5");
  const std::string board_event = options.board.empty() ? std::string() : board_event_of(options.board);
  std::optional<adapters::UdpEndpoint> vmc_to;
  if (!options.vmc.empty()) {
    vmc_to = adapters::parse_udp_endpoint(options.vmc);
    if (!vmc_to) throw InputError(command_line, "--vmc: expected IPv4ADDR:PORT, got '" + options.vmc + "'");
  }
  install_stop_signal_handlers();

  adapters::UdpReceiverOptions watch_options;
  watch_options.bind_address = options.bind;
  watch_options.port = options.watch_port;
  watch_options.poll_timeout = Nanoseconds(0);  // the loop below waits on both sockets
  adapters::UdpReceiver watches(watch_options);
  adapters::KinectOscReceiverOptions kinect_options;
  kinect_options.bind_address = options.bind;
  kinect_options.port = options.kinect_port;
  adapters::KinectOscReceiver kinect(kinect_options);
  std::fprintf(stderr, "presentpostures: %s\n", watches.describe().c_str());
  std::fprintf(stderr, "presentpostures: %s\n", kinect.describe().c_str());

  pipeline::LiveOptions live_options;
  live_options.frame = from_ms(options.frame_ms);
  live_options.max_latency = from_ms(options.max_latency_ms);
  live_options.calibration.max_spread_deg = options.max_pose_spread_deg;
  live_options.kinect_delay = kinect_delay;
  pipeline::LivePipeline live(live_options);
  const Nanoseconds start = presentpostures::detail::steady_now();
  if (!board_event.empty()) {  // before set_dominant: an event sets the pipeline's dominant side
    live.push_event(io::SessionEvent{start, board_event}, options.board);
    for (const auto& problem : live.events().problems)
      std::fprintf(stderr, "presentpostures: %s\n", problem.c_str());
  }
  const auto& setups = live_options.setups;
  const std::size_t chosen_index =
      static_cast<std::size_t>(std::find(setups.begin(), setups.end(), chosen) - setups.begin());
  live.set_dominant(options.dominant == "left" ? kinect_v2::Side::left : kinect_v2::Side::right);

  std::optional<io::SessionLogWriter> log;
  const auto write_event = [&](Nanoseconds t, const nlohmann::json& event) {
    if (log) log->write_event(t, event.dump());
  };
  if (!options.record.empty()) {
    refuse_directory_output(options.record, "--record");
    log.emplace(options.record, "steady_clock after each receive call (watches: " +
                                    std::string(adapters::to_string(watches.clock())) + ")");
    write_event(start, {{"event", "session_start"},
                        {"receiver", watches.describe()},
                        {"kinect_receiver", kinect.describe()},
                        {"receive_clock", adapters::to_string(watches.clock())}});
    write_event(start, {{"event", "session"}, {"frame_ms", options.frame_ms}});
    if (!board_event.empty()) log->write_event(start, board_event);
  }

  std::vector<std::unique_ptr<FrameSink>> sinks;
  if (vmc_to) sinks.push_back(std::make_unique<VmcSink>(*vmc_to, chosen_index));
  if (!options.out.empty()) sinks.push_back(std::make_unique<TraceSink>(options.out, setups));
  std::unique_ptr<InkSink> ink;
  if (live.events().board) {
    InkOptionsd ink_options;
    ink_options.pen_offset_m = options.pen_offset_m;
    ink = std::make_unique<InkSink>(*live.events().board, chosen_index, ink_options);
  }
  std::shared_ptr<LiveInkFiles> ink_files;
  if (options.ink) {
    std::vector<std::vector<Eigen::Vector2d>> pattern;
    if (live.events().pattern)
      for (const auto& shape : live.events().pattern->shapes) pattern.push_back(shape.board_points);
    ink_files = std::make_shared<LiveInkFiles>(options.out, options.setup, pattern);
    ink->listeners.push_back([ink_files](const InkStroked& stroke) { ink_files->add(stroke); });
    std::fprintf(stderr, "presentpostures: ink to %s/ink.inkml and ink.svg as each stroke completes\n",
                 options.out.c_str());
  }
#ifdef PRESENTPOSTURES_HAVE_LIVE_VIEW
  if (options.view_port >= 0) {
    LiveViewOptions view;
    view.port = static_cast<std::uint16_t>(options.view_port);
    view.any_interface = options.bind == "0.0.0.0";
    auto sink = std::make_unique<ViewSink>(view, live, setups, chosen_index);
    if (ink)
      ink->listeners.push_back([&view = sink->view()](const InkStroked& stroke) { view.stroke(stroke); });
    sinks.push_back(std::move(sink));
  }
#endif
  if (ink && ink->listeners.empty()) ink.reset();  // nobody to hand the strokes to
  if (ink) sinks.push_back(std::move(ink));

  // Roles: given, or by order of appearance.
  std::vector<std::string> role_of(2);
  role_of[0] = options.wrist_watch;
  role_of[1] = options.arm_watch;
  const auto assign_roles = [&](Nanoseconds now) {
    nlohmann::json assignments = nlohmann::json::array();
    for (std::size_t r = 0; r < 2; ++r)
      if (!role_of[r].empty()) {
        live.assign_role(role_of[r], r == 0 ? OrientationSource::wrist_watch : OrientationSource::arm_watch);
        assignments.push_back({{"role", r == 0 ? "wrist_watch" : "arm_watch"}, {"sensor", role_of[r]}});
      }
    write_event(now,
                {{"event", "bone_assignment"}, {"dominant", options.dominant}, {"assignments", assignments}});
  };
  if (!role_of[0].empty() || !role_of[1].empty()) assign_roles(start);
  const bool auto_roles = role_of[0].empty() && role_of[1].empty();

  CalibrationGuide guide(from_ms(options.countdown_s * 1e3), from_ms(options.pose_s * 1e3),
                         !options.no_calibration);
  LatencyWindow latency;
  std::uint64_t frames_out = 0, last_frames_out = 0, kinect_frames = 0, last_kinect_frames = 0;
  const auto drain = [&](Nanoseconds now) {
    pipeline::LiveFrame frame;
    while (live.pull(frame)) {
      const Nanoseconds sent = presentpostures::detail::steady_now();
      for (auto& sink : sinks) sink->on_frame(frame, live, sent);
      latency.ms.push_back(to_milliseconds(sent - frame.time));
      ++frames_out;
    }
    while (const auto report = live.pull_report()) {
      const bool accepted = report->accepted();
      std::fprintf(stderr, "calibration: %s %s pose: %s%s (watch now %s)\n", report->sensor.c_str(),
                   to_string(report->step),
                   accepted ? "accepted" : "REFUSED: ", accepted ? "" : report->estimate.refusal.c_str(),
                   to_string(report->state));
      write_event(now, {{"event", "calibration_result"},
                        {"sensor", report->sensor},
                        {"step", to_string(report->step)},
                        {"accepted", accepted},
                        {"reason", report->estimate.refusal},
                        {"state", to_string(report->state)}});
    }
  };

  SourceText source_text;
  std::uint64_t not_recorded = 0;  // watch packets not written to --record (not unit)
  const auto on_packet = [&](const adapters::ReceivedPacket& packet) {
    live.push_watch(packet.receive_time, packet.sensor, packet.sample);
    if (auto_roles) {
      const std::string name = adapters::to_string(packet.sensor);
      if (std::find(role_of.begin(), role_of.end(), name) == role_of.end())
        for (std::size_t r = 0; r < 2; ++r)
          if (role_of[r].empty()) {
            role_of[r] = name;
            std::fprintf(stderr, "presentpostures: watch %s drives the %s\n", name.c_str(),
                         r == 0 ? "forearm (wrist watch)" : "upper arm (arm watch)");
            assign_roles(packet.receive_time);
            break;
          }
    }
    // Recorded only when the session log reader accepts it (within 1e-3 of unit, as receive).
    if (log &&
        !io::is_unit_quaternion(packet.sample.packet.w, packet.sample.packet.x, packet.sample.packet.y,
                                packet.sample.packet.z, io::InputLimits::float_quaternion_norm_tolerance)) {
      ++not_recorded;
    } else if (log) {
      const adapters::SmartwatchPacket& wire = packet.sample.packet;
      io::WatchSample sample;
      sample.receive_time = packet.receive_time;
      sample.timestamp_ms = wire.timestamp_ms;
      sample.wxyz = {wire.w, wire.x, wire.y, wire.z};
      log->write_watch(source_text(packet.sensor.source_ipv4), wire.sensor_id, sample);
    }
  };
  std::map<std::uint64_t, std::array<std::array<double, 3>, kinect_v2::joint_count>> last_position;
  const auto on_body = [&](const adapters::OscBodyFrame& osc) {
    kinect_v2::Body body = osc.body;
    // Joints that did not arrive: not finite, so the pipeline takes them as not tracked.
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
      if (!((osc.joints_received >> j) & 1u))
        body.joints[j].camera_position_m.fill(std::numeric_limits<double>::quiet_NaN());
    adapters::derive_orientations(body);
    live.push_body(osc.receive_time, std::nullopt, body);
    ++kinect_frames;
    if (log) {
      io::KinectBodySample sample;
      sample.receive_time = osc.receive_time;
      sample.relative_time_ticks = osc.receive_time.count() / 100;  // no sensor time: the receive time
      sample.tracking_id = body.tracking_id;
      // A joint that did not arrive (NaN here) or lies out of range: the log reader refuses such a
      // position and live --record never writes a file its reader refuses, so it gets the joint's
      // last recorded position (zero before any), NotTracked, without orientation.
      auto& last = last_position[body.tracking_id];
      for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
        const auto& p = body.joints[j].camera_position_m;
        const auto in_range = [](double v) { return std::fabs(v) <= io::InputLimits::max_position_m; };
        const bool usable =
            ((osc.joints_received >> j) & 1u) && in_range(p[0]) && in_range(p[1]) && in_range(p[2]);
        if (usable) last[j] = p;
        sample.joints[j].position_m = last[j];
        if (!usable) {
          sample.joints[j].orientation_wxyz = {0, 0, 0, 0};
          sample.joints[j].tracking_state = 0;
          continue;
        }
        // Derived from the positions (the format has none); zero where there is none.
        const auto& q = body.joints[j].orientation_xyzw;
        const bool rotation = q && io::is_unit_quaternion((*q)[3], (*q)[0], (*q)[1], (*q)[2],
                                                          io::InputLimits::quaternion_norm_tolerance);
        sample.joints[j].orientation_wxyz = rotation
                                                ? std::array<double, 4>{(*q)[3], (*q)[0], (*q)[1], (*q)[2]}
                                                : std::array<double, 4>{0, 0, 0, 0};
        sample.joints[j].tracking_state = static_cast<std::uint8_t>(body.joints[j].tracking_state);
      }
      log->write_kinect(sample);
    }
  };

  const std::optional<Nanoseconds> duration = duration_from_seconds(options.duration_s);
  ReceiverReport watch_report(watches);
  Nanoseconds now = start, last_status = start;
  while (!stop_signal_received() && !(duration && now - start >= *duration)) {
    pollfd descriptors[2] = {{watches.native_handle(), POLLIN, 0}, {kinect.native_handle(), POLLIN, 0}};
    Nanoseconds wait = std::chrono::milliseconds(5);
    if (const auto deadline = kinect.assembler().next_deadline())
      wait = std::clamp<Nanoseconds>(*deadline - now, Nanoseconds(0), wait);
    ::poll(descriptors, 2, static_cast<int>(std::chrono::ceil<std::chrono::milliseconds>(wait).count()));
    watches.poll_once(on_packet);
    kinect.receive_available(on_body);
    now = presentpostures::detail::steady_now();
    live.advance(now);
    drain(now);
    const bool ready = !live.bodies().empty() && std::any_of(role_of.begin(), role_of.end(),
                                                             [](const std::string& s) { return !s.empty(); });
    guide.step(now, ready, live, [&](pipeline::CalibrationStep step, pipeline::Window window) {
      write_event(
          now, {{"event", step == pipeline::CalibrationStep::alignment ? "alignment_pose" : "default_pose"},
                {"begin_s", seconds_of(window.begin)},
                {"end_s", seconds_of(window.end)}});
    });
    if (now - last_status >= std::chrono::seconds(1)) {
      watch_report.print(now - start, now - last_status);
      const adapters::KinectOscCounters& k = kinect.counters();
      const double interval = seconds_of(now - last_status);
      std::fprintf(
          stderr,
          "  kinect: %.1f bodies/s, %llu messages, rejected %llu, frames complete %llu / repeated %llu / "
          "quiet gap %llu, missing joints %llu\n",
          static_cast<double>(kinect_frames - last_kinect_frames) / interval,
          static_cast<unsigned long long>(k.messages), static_cast<unsigned long long>(k.rejected_total()),
          static_cast<unsigned long long>(k.frames[0]), static_cast<unsigned long long>(k.frames[1]),
          static_cast<unsigned long long>(k.frames[2]), static_cast<unsigned long long>(k.missing_joints));
      std::fprintf(stderr, "  frames: %.1f/s, %llu out, %llu at the deadline; latency %s\n",
                   static_cast<double>(frames_out - last_frames_out) / interval,
                   static_cast<unsigned long long>(frames_out),
                   static_cast<unsigned long long>(live.counters().deadline_frames),
                   latency.summary().c_str());
      std::string calibration = "  calibration: " + guide.state();
      for (const auto& w : live.watches()) calibration += "; " + w.sensor + " " + to_string(w.calibration);
      std::fprintf(stderr, "%s\n", calibration.c_str());
      for (auto& sink : sinks)
        if (const std::string s = sink->status(); !s.empty()) std::fprintf(stderr, "  %s\n", s.c_str());
      write_event(now, receiver_counts(watches, kinect, not_recorded));
      last_status = now;
      last_frames_out = frames_out;
      last_kinect_frames = kinect_frames;
    }
    if (log) log->flush_if_due();
  }
  kinect.assembler().flush_all(on_body);
  live.finish();
  now = presentpostures::detail::steady_now();
  drain(now);
  for (auto& sink : sinks) sink->close();
  std::fprintf(stderr,
               "presentpostures: stopped after %.3f s: %llu frames out (%llu at the deadline), %llu bodies, "
               "%llu watch packets\n",
               seconds_of(now - start), static_cast<unsigned long long>(frames_out),
               static_cast<unsigned long long>(live.counters().deadline_frames),
               static_cast<unsigned long long>(kinect_frames),
               static_cast<unsigned long long>(watches.counters().accepted));
  for (auto& sink : sinks)
    if (const std::string s = sink->status(); !s.empty()) std::fprintf(stderr, "  %s\n", s.c_str());
  if (log) {
    write_event(now, receiver_counts(watches, kinect, not_recorded));
    write_event(now, {{"event", "session_end"}});
    log->close();
    std::fprintf(stderr, "presentpostures: wrote %s (%llu bytes)\n", options.record.c_str(),
                 static_cast<unsigned long long>(log->xdf().bytes_written()));
    if (not_recorded > 0)
      std::fprintf(
          stderr, "presentpostures: %llu watch packets not recorded: quaternion norm not within 0.001 of 1\n",
          static_cast<unsigned long long>(not_recorded));
  }
}

}  // namespace

void register_live(CLI::App& app) {
  auto options = std::make_shared<LiveCommandOptions>();
  CLI::App* command = app.add_subcommand(
      "live",
      "Live capture: watches (UDP) and Kinect bodies (KinectV2-OSC) in, fused frames out (VMC, traces, log)");
  command->add_option("--bind", options->bind, "IPv4 address to bind both receivers to")
      ->capture_default_str();
  command->add_option("--watch-port", options->watch_port, "UDP port for watch packets (0: any, printed)")
      ->capture_default_str();
  command->add_option("--kinect-port", options->kinect_port, "UDP port for KinectV2-OSC (0: any, printed)")
      ->capture_default_str();
  command->add_option("--vmc", options->vmc, "send VMC bundles to IPv4ADDR:PORT (receivers listen on 39539)");
  command->add_option("--record", options->record, "write a session log (XDF) of the session");
  command->add_option("--out", options->out, "write DIR/trace_<setup>.csv (t_ms,x,y,z), as replay does");
  command->add_option("--setup", options->setup, "the setup sent over VMC: fused, K, KW or KWA")
      ->capture_default_str();
  command->add_option("--frame-ms", options->frame_ms, "frame period")->capture_default_str();
  command
      ->add_option("--max-latency-ms", options->max_latency_ms,
                   "a frame leaves at the latest this long after its time")
      ->capture_default_str();
  command
      ->add_option("--duration-s", options->duration_s,
                   "stop after this many seconds (default: until SIGINT/SIGTERM)")
      ->check(CLI::PositiveNumber);
  command->add_option("--wrist-watch", options->wrist_watch, "the watch on the forearm (source-sensor_id)");
  command->add_option("--arm-watch", options->arm_watch, "the watch on the upper arm (source-sensor_id)");
  command->add_option("--dominant", options->dominant, "the writing arm")
      ->capture_default_str()
      ->check(CLI::IsMember({"right", "left"}));
  command->add_option("--countdown-s", options->countdown_s, "countdown before each calibration pose")
      ->capture_default_str();
  command->add_option("--pose-s", options->pose_s, "how long each calibration pose is held")
      ->capture_default_str();
  command->add_flag("--no-calibration", options->no_calibration, "skip the guided calibration poses");
  command->add_option(
      "--board", options->board,
      "take the board placement and pattern from this session log's board event (for the ink)");
  command->add_flag("--ink", options->ink,
                    "the --setup's digital ink: DIR/ink.inkml (W3C InkML), DIR/ink.svg, rewritten as each "
                    "stroke completes (needs --out, --board; docs/ink.md)");
  command->add_option("--pen-offset-m", options->pen_offset_m, "the live ink's pen offset from the wrist")
      ->capture_default_str();
  command
      ->add_option("--max-pose-spread-deg", options->max_pose_spread_deg,
                   "alignment and default pose: refuse a window whose samples lie further from their mean")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command
      ->add_option(
          "--kinect-latency", options->kinect_latency,
          "the Kinect's delay after the watches, subtracted from every body time: off or milliseconds")
      ->capture_default_str();
#ifdef PRESENTPOSTURES_HAVE_LIVE_VIEW
  command
      ->add_option(
          "--view-port", options->view_port,
          "serve the 3-D viewer on this TCP port (0: any, printed) and stream frames and the --setup's "
          "ink to it (docs/viewer.md)")
      ->check(CLI::Range(0, 65535));
#endif
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
