#include "replay_outputs_ink.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <presentpostures/io/inkml.hpp>
#include <presentpostures/io/svg.hpp>
#include <presentpostures/metrics.hpp>
#include <sstream>

#include "output.hpp"
#include "viewer_page.hpp"

namespace presentpostures::cli {
namespace {

/// The viewer's frame rate: frames are decimated to about this.
constexpr double viewer_fps = 30;
/// At most this many viewer frames (20 minutes at 30 fps); longer sessions are decimated more.
constexpr std::int64_t viewer_max_frames = 36000;
constexpr std::int16_t missing_mm = std::numeric_limits<std::int16_t>::min();

std::string base64(const std::vector<std::uint8_t>& bytes) {
  static const char alphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const std::uint32_t a = bytes[i], b = i + 1 < bytes.size() ? bytes[i + 1] : 0u,
                        c = i + 2 < bytes.size() ? bytes[i + 2] : 0u;
    const std::uint32_t v = (a << 16) | (b << 8) | c;
    out += alphabet[(v >> 18) & 63];
    out += alphabet[(v >> 12) & 63];
    out += i + 1 < bytes.size() ? alphabet[(v >> 6) & 63] : '=';
    out += i + 2 < bytes.size() ? alphabet[v & 63] : '=';
  }
  return out;
}

/// Millimetres as int16, little endian; non-finite or out of range: missing_mm.
void push_mm(std::vector<std::uint8_t>& bytes, double metres) {
  std::int16_t mm = missing_mm;
  if (std::isfinite(metres) && std::abs(metres) < 32.7)
    mm = static_cast<std::int16_t>(std::lround(metres * 1000));
  const auto u = static_cast<std::uint16_t>(mm);
  bytes.push_back(static_cast<std::uint8_t>(u & 0xFF));
  bytes.push_back(static_cast<std::uint8_t>(u >> 8));
}

nlohmann::json table_json(const pipeline::Replay& replay, const std::vector<Setup>& setups) {
  nlohmann::json rows = nlohmann::json::array();
  for (std::size_t s = 0; s < setups.size() && s < replay.table().size(); ++s)
    for (const auto& [shape, value] : replay.table()[s]) {
      if (!value.metrics) continue;
      const auto& m = *value.metrics;
      rows.push_back({{"setup", to_string(setups[s])},
                      {"shape", replay.events().shape_name(shape)},
                      {"fit_mean_cm", round_to(100 * m.shape_fit.mean, 0.01)},
                      {"fit_std_cm", round_to(100 * m.shape_fit.std_dev, 0.01)},
                      {"coverage_mean_cm", round_to(100 * m.shape_coverage.mean, 0.01)},
                      {"coverage_std_cm", round_to(100 * m.shape_coverage.std_dev, 0.01)},
                      {"points", value.trace_points}});
    }
  return rows;
}

/// One setup's ink and how it compares with the session's drawing windows and pattern.
nlohmann::json ink_measures(const pipeline::Replay& replay, const std::vector<Nanoseconds>& times,
                            const std::vector<std::optional<Eigen::Vector3d>>& points,
                            double given_pen_offset_m, std::vector<InkStroked>& strokes) {
  const auto& events = replay.events();
  nlohmann::json ink = nlohmann::json::object();
  if (!events.board) {
    std::fprintf(stderr, "replay --ink: the session has no board placement, so no ink\n");
    ink["refusal"] = "the session has no board placement";
    return ink;
  }
  InkOptionsd options;
  const bool given = given_pen_offset_m >= 0;
  const auto offset =
      given ? std::optional<double>(given_pen_offset_m) : estimate_pen_offset(times, points, *events.board);
  if (offset)
    options.pen_offset_m = *offset;
  else
    std::fprintf(
        stderr, "replay --ink: too few slow frames near the board to estimate the pen offset; using %.3f m\n",
        options.pen_offset_m);
  InkStatistics statistics;
  strokes = recognize_ink(times, points, *events.board, options, &statistics);
  ink["pen_offset_m"] = options.pen_offset_m;
  ink["pen_offset"] = given ? "given" : offset ? "estimated" : "default";
  ink["strokes"] = strokes.size();
  ink["statistics"] = {{"points", statistics.points},
                       {"missing", statistics.missing},
                       {"down_points", statistics.down_points},
                       {"short_strokes", statistics.short_strokes},
                       {"gaps", statistics.gaps}};
  // Per frame against the session's shape windows (the simulator's drawing windows).
  if (!events.shape_windows.empty()) {
    std::size_t tp = 0, fp = 0, fn = 0, k = 0;
    for (const Nanoseconds t : times) {
      while (k < strokes.size() && strokes[k].end() < t) ++k;
      const bool down = k < strokes.size() && t >= strokes[k].begin();
      bool truth = false;
      for (const auto& w : events.shape_windows) truth = truth || (t >= w.begin && t < w.end);
      tp += down && truth;
      fp += down && !truth;
      fn += !down && truth;
    }
    ink["pen_down_precision"] = tp + fp > 0 ? static_cast<double>(tp) / static_cast<double>(tp + fp) : 0.0;
    ink["pen_down_recall"] = tp + fn > 0 ? static_cast<double>(tp) / static_cast<double>(tp + fn) : 0.0;
    ink["true_strokes"] = events.shape_windows.size();
  }
  // Table I measures of the ink alone, each ink point assigned to the nearest shape.
  if (events.pattern && !strokes.empty()) {
    std::vector<Eigen::Vector3d> world;
    for (const auto& stroke : strokes)
      for (const auto& p : stroke.points) world.push_back(events.board->world_from_board(p.board));
    const auto metrics = board_metrics_nearest_shape(world, *events.board, *events.pattern);
    nlohmann::json shapes = nlohmann::json::object();
    for (const auto& entry : metrics.shapes)
      if (entry.metrics)
        shapes[events.shape_name(entry.shape)] = {
            {"fit_mean_cm", 100 * entry.metrics->shape_fit.mean},
            {"coverage_mean_cm", 100 * entry.metrics->shape_coverage.mean},
            {"points", entry.trace_points}};
    ink["shapes"] = shapes;
  }
  return ink;
}

}  // namespace

struct ReplayExtras::State {
  std::vector<Setup> setups;
  ReplayExtrasOptions options;
  std::size_t ink_setup = 0;
  std::vector<Nanoseconds> times;
  std::vector<std::vector<std::optional<Eigen::Vector3d>>> ink_points;  // per setup
  // Viewer frames.
  std::int64_t stride = 1;
  std::int64_t seen = 0;
  std::vector<double> viewer_times_ms;
  std::vector<std::vector<std::uint8_t>> positions;  // per setup
  std::vector<std::uint8_t> states;
  const Skeleton<double>* skeleton = nullptr;
  // Written by finish(), renamed into place by commit().
  std::vector<std::unique_ptr<OutputStream>> outputs;
  std::string printed;
};

ReplayExtras::ReplayExtras(const pipeline::Replay& replay, std::vector<Setup> setups,
                           ReplayExtrasOptions options)
    : state_(std::make_unique<State>()) {
  State& st = *state_;
  st.setups = std::move(setups);
  st.options = std::move(options);
  st.skeleton = &replay.skeleton();
  const auto fused = std::find(st.setups.begin(), st.setups.end(), Setup::fused);
  st.ink_setup = fused != st.setups.end() ? static_cast<std::size_t>(fused - st.setups.begin()) : 0;
  if (!st.options.ink_setup.empty()) {
    const auto wanted = setup_from_string(st.options.ink_setup);
    const auto it = wanted ? std::find(st.setups.begin(), st.setups.end(), *wanted) : st.setups.end();
    if (it == st.setups.end())
      throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                       "--ink-setup: '" + st.options.ink_setup + "' is not among the replayed setups");
    st.ink_setup = static_cast<std::size_t>(it - st.setups.begin());
  }
  const double frame_s = static_cast<double>(replay.frame().count()) * 1e-9;
  st.stride = std::max<std::int64_t>(1, std::llround(1 / (viewer_fps * frame_s)));
  st.stride = std::max(st.stride, (replay.frame_count() + viewer_max_frames - 1) / viewer_max_frames);
  st.positions.resize(st.setups.size());
  st.ink_points.resize(st.setups.size());
}

ReplayExtras::~ReplayExtras() = default;

void ReplayExtras::frame(const pipeline::ReplayFrame& frame) {
  State& st = *state_;
  if (st.options.ink) {
    st.times.push_back(frame.time);
    for (std::size_t s = 0; s < st.setups.size(); ++s) st.ink_points[s].push_back(frame.trace[s].position);
  }
  if (!st.options.viewer || st.seen++ % st.stride != 0) return;
  st.viewer_times_ms.push_back(to_milliseconds(frame.time));
  for (const auto state : frame.joint_state) st.states.push_back(static_cast<std::uint8_t>(state));
  for (std::size_t s = 0; s < st.setups.size(); ++s) {
    auto& bytes = st.positions[s];
    if (frame.body[s]) {
      const auto joints =
          st.skeleton->joint_positions(frame.body[s]->root_position, frame.body[s]->world_q_bone);
      for (const auto& p : joints)
        for (int a = 0; a < 3; ++a) push_mm(bytes, p(a));
    } else {
      for (std::size_t j = 0; j < 3 * st.skeleton->size(); ++j) push_mm(bytes, std::nan(""));
    }
    const auto& trace = frame.trace[s].position;
    for (int a = 0; a < 3; ++a) push_mm(bytes, trace ? (*trace)(a) : std::nan(""));
  }
}

nlohmann::json ReplayExtras::finish(const pipeline::Replay& replay) {
  State& st = *state_;
  nlohmann::json report = nlohmann::json::object();
  const auto& events = replay.events();
  std::vector<InkStroked> strokes;
  if (st.options.ink) {
    nlohmann::json by_setup = nlohmann::json::object();
    for (std::size_t s = 0; s < st.setups.size(); ++s) {
      std::vector<InkStroked> setup_strokes;
      by_setup[to_string(st.setups[s])] =
          ink_measures(replay, st.times, st.ink_points[s], st.options.pen_offset_m, setup_strokes);
      if (s == st.ink_setup) strokes = std::move(setup_strokes);
    }
    nlohmann::json ink = by_setup[to_string(st.setups[st.ink_setup])];
    ink["setup"] = to_string(st.setups[st.ink_setup]);
    ink["by_setup"] = by_setup;
    if (events.board) {
      std::vector<std::vector<Eigen::Vector2d>> pattern;
      if (events.pattern)
        for (const auto& shape : events.pattern->shapes) pattern.push_back(shape.board_points);
      const std::string name = to_string(st.setups[st.ink_setup]);
      st.outputs.push_back(std::make_unique<OutputStream>(st.options.out + "/ink.inkml"));
      io::write_inkml(st.outputs.back()->stream(), strokes, "presentpostures replay, setup " + name);
      st.outputs.push_back(std::make_unique<OutputStream>(st.options.out + "/ink.svg"));
      io::write_svg_ink(st.outputs.back()->stream(), pattern, strokes, "ink (setup " + name + ")");
      append_printf(st.printed, "ink (setup %s): %zu strokes", name.c_str(), strokes.size());
      if (ink.contains("pen_down_precision"))
        append_printf(st.printed, " (%zu drawing windows), pen-down precision %.3f recall %.3f",
                      events.shape_windows.size(), ink["pen_down_precision"].get<double>(),
                      ink["pen_down_recall"].get<double>());
      append_printf(st.printed, "; ink.inkml, ink.svg\n");
    }
    report["ink"] = ink;
  }
  if (!st.options.viewer) return report;

  nlohmann::json data;
  data["version"] = 1;
  data["mode"] = "replay";
  data["frame_ms"] = to_milliseconds(replay.frame()) * static_cast<double>(st.stride);
  nlohmann::json names = nlohmann::json::array(), parents = nlohmann::json::array();
  for (std::size_t b = 0; b < st.skeleton->size(); ++b) {
    names.push_back(st.skeleton->bone(b).name);
    parents.push_back(
        st.skeleton->bone(b).parent == no_parent ? -1 : static_cast<long long>(st.skeleton->bone(b).parent));
  }
  data["joints"] = names;
  data["parents"] = parents;
  nlohmann::json setups = nlohmann::json::array();
  for (const Setup s : st.setups) setups.push_back(to_string(s));
  data["setups"] = setups;
  data["times_ms"] = st.viewer_times_ms;
  nlohmann::json positions = nlohmann::json::object();
  for (std::size_t s = 0; s < st.setups.size(); ++s)
    positions[to_string(st.setups[s])] = base64(st.positions[s]);
  data["positions_mm_int16le"] = positions;
  data["states_uint8"] = base64(st.states);
  if (events.board) {
    const auto& q = events.board->world_q_board;
    data["board"] = {{"world_q_board_wxyz", {q.w(), q.x(), q.y(), q.z()}},
                     {"world_p_board",
                      {events.board->world_p_board.x(), events.board->world_p_board.y(),
                       events.board->world_p_board.z()}}};
    if (events.pattern) {
      data["board"]["pattern"] = pattern_outlines(*events.pattern);
    }
  }
  nlohmann::json ink_strokes = nlohmann::json::array();
  for (const auto& stroke : strokes) {
    nlohmann::json t = nlohmann::json::array(), xy = nlohmann::json::array();
    for (const auto& p : stroke.points) {
      t.push_back(round_to(to_milliseconds(p.time), 0.001));
      xy.push_back(round_to(p.board.x(), 1e-4));
      xy.push_back(round_to(p.board.y(), 1e-4));
    }
    ink_strokes.push_back({{"t_ms", t}, {"xy_m", xy}});
  }
  data["ink"] = {{"setup", st.options.ink ? to_string(st.setups[st.ink_setup]) : ""},
                 {"strokes", ink_strokes}};
  data["table1"] = table_json(replay, st.setups);
  std::string why_not;
  const auto page = viewer_page(data, why_not);
  if (!page) {
    std::fprintf(stderr, "replay: viewer.html not written: %s\n", why_not.c_str());
    report["viewer"] = {{"written", false}, {"reason", why_not}};
    return report;
  }
  st.outputs.push_back(std::make_unique<OutputStream>(st.options.out + "/viewer.html"));
  st.outputs.back()->stream() << *page;
  report["viewer"] = {{"written", true},
                      {"file", "viewer.html"},
                      {"bytes", page->size()},
                      {"frames", st.viewer_times_ms.size()},
                      {"frame_ms", data["frame_ms"]}};
  return report;
}

void ReplayExtras::commit() {
  for (auto& output : state_->outputs) output->commit();
}

const std::string& ReplayExtras::printed() const { return state_->printed; }

}  // namespace presentpostures::cli
