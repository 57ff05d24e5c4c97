#pragma once

// replay's digital ink (--ink: DIR/ink.inkml, DIR/ink.svg, ink measures in
// report.json) and DIR/viewer.html (docs/ink.md, docs/viewer.md). Kept out
// of cmd_replay.cpp so the two grow apart without conflicts: cmd_replay
// calls frame() per replayed frame and finish() at the end.

#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/ink.hpp>
#include <presentpostures/pipeline/replay.hpp>
#include <presentpostures/setups.hpp>
#include <string>
#include <vector>

namespace presentpostures::cli {

struct ReplayExtrasOptions {
  bool ink = false;
  std::string ink_setup;     ///< empty: fused if replayed, else the first setup
  double pen_offset_m = -1;  ///< --pen-offset-m; negative: estimated per setup (estimate_pen_offset)
  bool viewer = true;
  std::string out;
};

class ReplayExtras {
 public:
  /// After replay.prepare(). Throws InputError for an --ink-setup that is not replayed.
  ReplayExtras(const pipeline::Replay& replay, std::vector<Setup> setups, ReplayExtrasOptions options);
  ~ReplayExtras();
  void frame(const pipeline::ReplayFrame& frame);
  /// After replay.run(): writes the files, staged (output.hpp) until commit(); returns what goes
  /// into report.json ("ink", "viewer").
  nlohmann::json finish(const pipeline::Replay& replay);
  /// Renames the files finish() wrote into place (after every other output is complete).
  void commit();
  /// The lines for stdout (the ink summary), to print once the outputs are committed.
  const std::string& printed() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace presentpostures::cli
