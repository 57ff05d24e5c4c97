#pragma once

// `live --ink --out DIR`: DIR/ink.inkml (W3C InkML) and DIR/ink.svg, the
// live ink so far (docs/ink.md, "Live"). Both are written with no strokes at
// the start and rewritten as each stroke completes; every rewrite goes to a
// temporary file in DIR that is then renamed over the old one (rename(2)
// replaces atomically within one file system), so a reader sees either the
// previous complete file or the new one, never a part of one.

#include <Eigen/Core>
#include <presentpostures/ink.hpp>
#include <string>
#include <vector>

namespace presentpostures::cli {

class LiveInkFiles {
 public:
  /// Writes both files with no strokes; throws InputError when DIR cannot be written.
  LiveInkFiles(std::string directory, std::string setup, std::vector<std::vector<Eigen::Vector2d>> pattern);
  /// Appends a completed stroke and rewrites both files.
  void add(const InkStroked& stroke);
  std::size_t strokes() const { return strokes_.size(); }

 private:
  void write();
  std::string directory_, setup_;
  std::vector<std::vector<Eigen::Vector2d>> pattern_;
  std::vector<InkStroked> strokes_;
};

}  // namespace presentpostures::cli
