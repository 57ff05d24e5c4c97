// presentpostures info SESSION.xdf [--gap-ms G] [--json]
//
// Summarises a session log (or any XDF file) in one streaming pass with
// memory bounded per stream: the file's state (chunks, clean end or where a
// truncated file stops, footers), per stream the sample count, duration,
// rate and receive-time gaps, for watch and Kinect streams the sensor clock
// (loss from sensor time stamp steps, backwards steps, restarts, and the
// clock diagnostics below), ClockOffset chunks, and every event. Text on
// stdout, or one JSON object with --json. A file corrupt in the middle
// prints what was read before the problem, then fails with the byte offset.
//
// Clock diagnostics come from the clock model (clock.hpp, issue 3), fed
// with (receive time, sensor time stamp) of every sample: per restart/wrap
// segment the paper's eq. (3) start time (minimum delay), the skew-aware
// lower-envelope line (offset, skew in ppm, fitted once the segment spans
// 2 s), the envelope width (the largest delay above that line: network
// jitter), reordered and duplicate packets, and the implausible-skew flag.
// Loss is estimated from sensor time stamp steps against the median period.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/clock.hpp>
#include <presentpostures/io/session_log.hpp>
#include <string>
#include <vector>

#include "commands.hpp"
#include "output.hpp"

namespace presentpostures::cli {
namespace {

struct InfoOptions {
  std::string input;
  double gap_ms = 100.0;
  bool json = false;
};

/// Segments analysed per stream (each costs a few hundred bytes); a file
/// with more restarts than that is reported as such.
constexpr std::size_t max_clock_segments = 256;

struct StreamStats {
  io::SessionStream stream;
  std::uint64_t samples = 0;
  std::uint64_t chunks = 0;
  double first_s = 0, last_s = 0;
  double max_gap_s = 0;
  std::uint64_t gaps_over = 0;
  std::uint64_t receive_backwards = 0;
  std::uint64_t clock_offsets = 0;
  std::optional<double> last_clock_offset;
  bool footer = false;
  std::optional<std::string> inexact_time_stamps;

  // Sensor clock (watch: timestamp_ms, Kinect: RelativeTime).
  std::optional<ClockEstimator> clock;
  bool clock_capped = false;
  std::optional<std::int64_t> last_sensor_ns;
  std::vector<std::int64_t> first_steps;  ///< the first positive steps, to find the period
  std::int64_t period_ns = 0;
  std::uint64_t lost = 0;

  void add_step(std::int64_t step) {
    if (period_ns == 0) {
      first_steps.push_back(step);
      if (first_steps.size() == 64) settle_period();
      return;
    }
    lost += missing(step);
  }
  void settle_period() {
    if (period_ns != 0 || first_steps.empty()) return;
    std::vector<std::int64_t> sorted = first_steps;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2),
                     sorted.end());
    period_ns = sorted[sorted.size() / 2];
    for (const std::int64_t step : first_steps) lost += missing(step);
    first_steps.clear();
  }
  std::uint64_t missing(std::int64_t step) const {
    const auto periods = std::llround(static_cast<double>(step) / static_cast<double>(period_ns));
    return periods > 1 ? static_cast<std::uint64_t>(periods - 1) : 0;
  }

  void add_sensor_time(std::int64_t sensor_ns, std::int64_t receive_ns, bool uint32_ms) {
    if (!clock) {
      ClockOptions options;
      if (uint32_ms) options.wrap_period = wrap_period_uint32_ms();
      clock.emplace(options);
    }
    if (last_sensor_ns && sensor_ns > *last_sensor_ns && sensor_ns - *last_sensor_ns <= 1'000'000'000)
      add_step(sensor_ns - *last_sensor_ns);
    last_sensor_ns = sensor_ns;
    if (clock->segment_count() >= max_clock_segments) clock_capped = true;
    if (!clock_capped) clock->add(Nanoseconds(receive_ns), Nanoseconds(sensor_ns));
  }
};

std::string kind_layout(const io::SessionStream& s) {
  return std::string(io::to_string(s.kind)) + ", " + std::string(io::xdf_format_name(s.info.format)) + " x" +
         std::to_string(s.info.channel_count);
}

/// The file's state in words: clean, truncated (where), or corrupt (where, why).
std::string end_state(const io::XdfReader& reader, const std::optional<InputError>& error) {
  if (error)
    return "CORRUPT: " + error->problem() + " at byte " +
           std::to_string(error->position().byte_offset.value_or(0)) +
           "; the report covers the chunks before it";
  if (reader.end() == io::XdfEnd::truncated)
    return "TRUNCATED: the last " + std::to_string(reader.file_size() - reader.stopped_at()) +
           " bytes (from byte " + std::to_string(reader.stopped_at()) + ") are an incomplete chunk";
  return "ends cleanly at byte " + std::to_string(reader.stopped_at());
}

void print_text(const std::string& path, const io::XdfReader& reader, const std::optional<InputError>& error,
                std::uint64_t chunks, const std::map<std::uint32_t, StreamStats>& stats,
                const std::vector<std::pair<double, std::string>>& events, double origin_s,
                const InfoOptions& options) {
  std::printf("%s: %llu bytes, %llu chunks, ", path.c_str(),
              static_cast<unsigned long long>(reader.file_size()), static_cast<unsigned long long>(chunks));
  std::size_t footers = 0;
  for (const auto& [id, s] : stats) footers += s.footer ? 1 : 0;
  std::printf("%s", end_state(reader, error).c_str());
  std::printf("; %zu of %zu stream footers%s\n", footers, stats.size(),
              footers < stats.size() ? " (recording did not finish: crash or kill)" : "");
  for (const auto& [name, text] : reader.file_header_fields())
    std::printf("  header %s: %s\n", name.c_str(), text.c_str());
  for (const auto& [id, s] : stats) {
    const double duration = s.last_s - s.first_s;
    std::printf("stream %u \"%s\" (%s): %llu samples in %llu chunks", id, s.stream.info.name.c_str(),
                kind_layout(s.stream).c_str(), static_cast<unsigned long long>(s.samples),
                static_cast<unsigned long long>(s.chunks));
    if (s.samples > 0)
      std::printf(", %.3f .. %.3f s (%.3f s)", s.first_s - origin_s, s.last_s - origin_s, duration);
    if (s.samples > 1 && duration > 0)
      std::printf(", %.2f samples/s", static_cast<double>(s.samples - 1) / duration);
    if (s.stream.info.nominal_srate > 0) std::printf(", nominal %.6g Hz", s.stream.info.nominal_srate);
    std::printf("\n");
    if (s.stream.kind != io::SessionStreamKind::events && s.samples > 1)
      std::printf("  receive gaps: max %.3f ms, %llu over %.6g ms, %llu backwards\n", s.max_gap_s * 1e3,
                  static_cast<unsigned long long>(s.gaps_over), options.gap_ms,
                  static_cast<unsigned long long>(s.receive_backwards));
    if (s.clock) {
      const ClockDiagnostics d = s.clock->diagnostics();
      std::printf(
          "  sensor clock: period %.3f ms, lost %llu (%.2f%%), reordered %zu, duplicates %zu, segments %zu "
          "(restarts %zu, wraps %zu)%s%s\n",
          static_cast<double>(s.period_ns) * 1e-6, static_cast<unsigned long long>(s.lost),
          s.samples + s.lost > 0
              ? 100.0 * static_cast<double>(s.lost) / static_cast<double>(s.samples + s.lost)
              : 0.0,
          d.reordered, d.duplicates, d.segments, d.restarts, d.wraps,
          d.implausible_skew ? ", IMPLAUSIBLE SKEW (unit mix-up?)" : "",
          s.clock_capped ? ", analysis stopped at the segment cap" : "");
      for (std::size_t k = 0; k < s.clock->segment_count(); ++k) {
        const ClockSegment g = s.clock->segment(k);
        std::printf("  clock segment %zu (%s at sample %zu, %zu samples): eq.3 start %.6f ms; skew model ", k,
                    to_string(g.opened_by), g.first_packet, g.packets, to_milliseconds(g.start_time));
        if (g.skew_fitted)
          std::printf("offset %.6f ms, skew %+.3f ppm, envelope width %.3f ms\n",
                      to_milliseconds(g.line.offset), g.line.skew_ppm(), to_milliseconds(g.envelope_width));
        else
          std::printf("not fitted (span < 2 s), envelope width %.3f ms\n", to_milliseconds(g.envelope_width));
      }
    }
    if (s.clock_offsets > 0)
      std::printf("  %llu ClockOffset chunks, last offset %.9g s\n",
                  static_cast<unsigned long long>(s.clock_offsets), *s.last_clock_offset);
    if (s.inexact_time_stamps)
      std::printf("  time stamps not exact to the ns: %s\n", s.inexact_time_stamps->c_str());
  }
  std::printf("events: %zu\n", events.size());
  for (const auto& [t, json] : events) std::printf("  %+.6f s  %s\n", t - origin_s, json.c_str());
}

nlohmann::json to_json(const std::string& path, const io::XdfReader& reader,
                       const std::optional<InputError>& error, std::uint64_t chunks,
                       const std::map<std::uint32_t, StreamStats>& stats,
                       const std::vector<std::pair<double, std::string>>& events, double origin_s) {
  nlohmann::json j;
  j["file"] = path;
  j["bytes"] = reader.file_size();
  j["chunks"] = chunks;
  j["end"] = error ? "corrupt" : (reader.end() == io::XdfEnd::truncated ? "truncated" : "clean");
  j["stopped_at"] = error ? error->position().byte_offset.value_or(0) : reader.stopped_at();
  if (error) j["error"] = error->problem();
  j["origin_s"] = origin_s;
  for (const auto& [name, text] : reader.file_header_fields()) j["header"][name] = text;
  j["streams"] = nlohmann::json::array();
  for (const auto& [id, s] : stats) {
    nlohmann::json js{{"stream_id", id},
                      {"name", s.stream.info.name},
                      {"kind", io::to_string(s.stream.kind)},
                      {"format", io::xdf_format_name(s.stream.info.format)},
                      {"channels", s.stream.info.channel_count},
                      {"nominal_srate", s.stream.info.nominal_srate},
                      {"samples", s.samples},
                      {"chunks", s.chunks},
                      {"footer", s.footer},
                      {"max_gap_ms", s.max_gap_s * 1e3},
                      {"gaps_over_threshold", s.gaps_over},
                      {"clock_offsets", s.clock_offsets}};
    if (s.samples > 0) {
      js["first_s"] = s.first_s - origin_s;
      js["last_s"] = s.last_s - origin_s;
    }
    if (s.stream.kind == io::SessionStreamKind::watch) {
      js["source"] = s.stream.source;
      js["sensor_id"] = s.stream.sensor_id;
    }
    if (s.clock) {
      const ClockDiagnostics d = s.clock->diagnostics();
      js["period_ms"] = static_cast<double>(s.period_ns) * 1e-6;
      js["lost"] = s.lost;
      js["reordered"] = d.reordered;
      js["duplicates"] = d.duplicates;
      js["restarts"] = d.restarts;
      js["wraps"] = d.wraps;
      js["implausible_skew"] = d.implausible_skew;
      js["segments"] = nlohmann::json::array();
      for (std::size_t k = 0; k < s.clock->segment_count(); ++k) {
        const ClockSegment g = s.clock->segment(k);
        nlohmann::json jg{{"opened_by", to_string(g.opened_by)},
                          {"first_sample", g.first_packet},
                          {"samples", g.packets},
                          {"start_ms", to_milliseconds(g.start_time)},
                          {"envelope_width_ms", to_milliseconds(g.envelope_width)}};
        if (g.skew_fitted) {
          jg["offset_ms"] = to_milliseconds(g.line.offset);
          jg["skew_ppm"] = g.line.skew_ppm();
        }
        js["segments"].push_back(jg);
      }
    }
    j["streams"].push_back(js);
  }
  j["events"] = nlohmann::json::array();
  for (const auto& [t, json] : events) j["events"].push_back({{"t_s", t - origin_s}, {"json", json}});
  return j;
}

void run(const InfoOptions& options) {
  std::ifstream file(options.input, std::ios::binary);
  if (!file) throw InputError({options.input, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::XdfReader reader(file, options.input);
  std::map<std::uint32_t, StreamStats> stats;
  std::vector<std::pair<double, std::string>> events;
  std::uint64_t chunks = 0;
  double origin_s = std::numeric_limits<double>::infinity();
  const double gap_s = options.gap_ms * 1e-3;
  std::optional<InputError> error;
  try {
    while (const io::XdfChunk* chunk = reader.next()) {
      ++chunks;
      if (chunk->tag == io::XdfTag::stream_header) {
        try {
          stats[chunk->stream_id].stream = io::classify_session_stream(chunk->stream_id, *chunk->stream);
        } catch (const InputError& e) {
          throw InputError({options.input, std::nullopt, std::nullopt, chunk->offset}, e.problem());
        }
      } else if (chunk->tag == io::XdfTag::stream_footer) {
        StreamStats& s = stats[chunk->stream_id];
        s.footer = true;
        for (const auto& [name, text] : chunk->fields)
          if (name == "inexact_time_stamps" && text != "0") s.inexact_time_stamps = text;
      } else if (chunk->tag == io::XdfTag::clock_offset) {
        StreamStats& s = stats[chunk->stream_id];
        ++s.clock_offsets;
        s.last_clock_offset = chunk->offset_value;
      } else if (chunk->tag == io::XdfTag::samples) {
        StreamStats& s = stats[chunk->stream_id];
        ++s.chunks;
        const std::uint32_t channels = s.stream.info.channel_count;
        for (std::size_t i = 0; i < chunk->sample_count; ++i) {
          const double t = chunk->timestamps[i];
          if (s.samples == 0) {
            s.first_s = t;
          } else {
            const double gap = t - s.last_s;
            if (gap < 0) ++s.receive_backwards;
            s.max_gap_s = std::max(s.max_gap_s, gap);
            if (gap > gap_s) ++s.gaps_over;
          }
          s.last_s = t;
          ++s.samples;
          origin_s = std::min(origin_s, t);
          const bool clocked = s.stream.kind == io::SessionStreamKind::watch ||
                               s.stream.kind == io::SessionStreamKind::kinect_body;
          if (clocked && std::isfinite(t) && std::fabs(t) < 9.2e9) {
            const double sensor = chunk->values[i * channels];
            const double unit_ns = s.stream.kind == io::SessionStreamKind::watch ? 1e6 : 100.0;
            if (std::isfinite(sensor) && std::fabs(sensor * unit_ns) < 9.2e18)
              s.add_sensor_time(static_cast<std::int64_t>(sensor * unit_ns), io::from_xdf_seconds(t).count(),
                                s.stream.kind == io::SessionStreamKind::watch);
          }
          if (s.stream.kind == io::SessionStreamKind::events) events.emplace_back(t, chunk->strings[i]);
        }
      }
    }
  } catch (const InputError& e) {
    error = e;
  }
  for (auto& [id, s] : stats) s.settle_period();
  if (!std::isfinite(origin_s)) origin_s = 0;
  if (options.json)
    std::cout << to_json(options.input, reader, error, chunks, stats, events, origin_s)
                     .dump(2, ' ', false, nlohmann::json::error_handler_t::replace)
              << '\n';
  else
    print_text(options.input, reader, error, chunks, stats, events, origin_s, options);
  std::fflush(stdout);
  if (error) throw *error;
}

}  // namespace

void register_info(CLI::App& app) {
  auto options = std::make_shared<InfoOptions>();
  CLI::App* command = app.add_subcommand(
      "info",
      "Summarise a session log (XDF): streams, sample counts, durations, rates, gaps, clocks, events");
  command->add_option("input", options->input, "SESSION.xdf")->required();
  command->add_option("--gap-ms", options->gap_ms, "count receive gaps longer than this")
      ->capture_default_str()
      ->check(FinitePositive());
  command->add_flag("--json", options->json, "print one JSON object instead of text");
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
