// Replays a recorded session log through the whole pipeline (clocks, eqs. 1-6,
// the setups K, K W, K W A and fused) and prints Table I of the paper.
//
//   replay_table [SESSION.xdf]      (default: examples/data/session_setting2.xdf)
//
// Public API used: pipeline::Replay (pipeline/replay.hpp), its options and
// Table I; InputError for a malformed log (exit 2, like the CLI).

#include <cstdio>
#include <presentpostures/pipeline/replay.hpp>
#include <string>

namespace pp = presentpostures;

int main(int argc, char** argv) {
  const std::string path = argc > 1 ? argv[1] : "examples/data/session_setting2.xdf";

  pp::pipeline::ReplayOptions options;  // documented defaults; only the setups change
  options.setups = {pp::Setup::K, pp::Setup::KW, pp::Setup::KWA, pp::Setup::fused};
  pp::pipeline::Replay replay(path, options);

  std::size_t frames = 0, traced = 0;
  try {
    replay.prepare();  // pass 1 (events, clock fits) and pass 2 (calibration)
    replay.run([&](const pp::pipeline::ReplayFrame& frame) {
      ++frames;
      if (frame.trace.back().position) ++traced;  // the fused setup's wrist point
    });
  } catch (const pp::InputError& error) {
    std::fprintf(stderr, "replay_table: %s\n", error.what());
    return 2;
  }
  std::printf("%s: %zu frames, %zu with a fused wrist point\n", path.c_str(), frames, traced);
  if (replay.table().empty() || replay.table().front().empty()) {
    std::fprintf(stderr, "replay_table: the session has no board pattern, so no Table I\n");
    return 1;
  }

  std::printf("Table I [cm]: shape fit and shape coverage, mean (population std)\n");
  std::printf("%-6s %-16s %15s %15s %7s\n", "setup", "shape", "fit", "coverage", "points");
  for (std::size_t s = 0; s < options.setups.size(); ++s)
    for (const auto& [shape, entry] : replay.table()[s]) {
      if (!entry.metrics) {
        std::printf("%-6s %-16s %15s %15s %7zu\n", pp::to_string(options.setups[s]), pp::to_string(shape),
                    "-", "-", entry.trace_points);
        continue;
      }
      const pp::ShapeMetricsd& m = *entry.metrics;
      std::printf("%-6s %-16s %7.2f (%5.2f) %7.2f (%5.2f) %7zu\n", pp::to_string(options.setups[s]),
                  pp::to_string(shape), 100 * m.shape_fit.mean, 100 * m.shape_fit.std_dev,
                  100 * m.shape_coverage.mean, 100 * m.shape_coverage.std_dev, entry.trace_points);
    }
  return 0;
}
