// presentpostures sync PACKETS.csv [--model offset|skew]
//
// One sensor's clock onto the host's (eq. 3 and the skew-aware model of
// clock.hpp). INPUT: header receive_ms,timestamp_ms, one packet per line in
// arrival order. OUTPUT (stdout): one JSON object
//   {"start_ms": <eq. 3 over the first segment>,
//    "segments": [{"first_packet": i, "packets": n, "offset_ms": a, "skew_ppm": s}, ...]}
// where a packet of a segment has common time offset_ms + timestamp_ms * (1 + skew_ppm * 1e-6).
// first_packet counts data lines from 0; packets counts every packet of the
// segment, duplicates included. --model offset (the paper) gives skew_ppm 0
// and the segment's eq. (3) minimum as offset_ms; --model skew (default)
// the lower-envelope fit. start_ms is null for a file without packets.

#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <presentpostures/clock.hpp>
#include <presentpostures/io/csv.hpp>
#include <string>

#include "commands.hpp"

namespace presentpostures::cli {
namespace {

struct SyncOptions {
  std::string input;
  std::string model = "skew";
};

void run(const SyncOptions& options) {
  std::ifstream file(options.input);
  if (!file) throw InputError({options.input, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::CsvReader csv(file, options.input);
  csv.expect_header({"receive_ms", "timestamp_ms"});
  ClockEstimator estimator;
  while (csv.next_row()) {
    const Nanoseconds receive = csv.time_ms(0);  // in column order, so the first bad field is named
    const Nanoseconds timestamp = csv.time_ms(1);
    estimator.add(receive, timestamp);
  }

  const bool skew = options.model == "skew";
  nlohmann::json out;
  const auto start = estimator.start_time();
  out["start_ms"] = start ? nlohmann::json(to_milliseconds(*start)) : nlohmann::json(nullptr);
  out["segments"] = nlohmann::json::array();
  for (std::size_t i = 0; i < estimator.segment_count(); ++i) {
    const ClockSegment segment = estimator.segment(i);
    out["segments"].push_back(
        {{"first_packet", segment.first_packet},
         {"packets", segment.packets},
         {"offset_ms", to_milliseconds(skew ? segment.line.offset : segment.start_time)},
         {"skew_ppm", skew ? segment.line.skew_ppm() : 0.0}});
  }
  std::cout << out.dump() << '\n' << std::flush;
}

}  // namespace

void register_sync(CLI::App& app) {
  auto options = std::make_shared<SyncOptions>();
  CLI::App* command = app.add_subcommand(
      "sync", "Estimate a sensor's clock from packets: eq. (3) start time and per-segment offset and skew");
  command->add_option("input", options->input, "CSV with header receive_ms,timestamp_ms, in arrival order")
      ->required();
  command->add_option("--model", options->model, "offset (eq. 3) or skew (lower-envelope fit)")
      ->check(CLI::IsMember({"offset", "skew"}))
      ->capture_default_str();
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
