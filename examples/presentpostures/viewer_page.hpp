#pragma once

// The viewer page (viewer/viewer.html, docs/viewer.md) with three.js and a
// session's data inlined: used by replay (DIR/viewer.html) and by the live
// view server.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <presentpostures/pattern.hpp>
#include <string>

namespace presentpostures::cli {

/// The page with `data` inlined, or nullopt with the reason when three.js is
/// not installed (scripts/install-viewer.sh).
std::optional<std::string> viewer_page(const nlohmann::json& data, std::string& why_not);

/// `value` to a multiple of `step` (the page's numbers: short JSON).
inline double round_to(double value, double step) { return std::round(value / step) * step; }

/// The pattern's outlines for the page: per shape [x0, y0, x1, y1, ...] in
/// board metres to 0.1 mm, at most about 200 points per shape.
inline nlohmann::json pattern_outlines(const BoardPattern<double>& pattern) {
  nlohmann::json outlines = nlohmann::json::array();
  for (const auto& shape : pattern.shapes) {
    nlohmann::json xy = nlohmann::json::array();
    const std::size_t step = std::max<std::size_t>(1, shape.board_points.size() / 200);
    for (std::size_t i = 0; i < shape.board_points.size(); i += step) {
      xy.push_back(round_to(shape.board_points[i].x(), 1e-4));
      xy.push_back(round_to(shape.board_points[i].y(), 1e-4));
    }
    outlines.push_back(xy);
  }
  return outlines;
}

}  // namespace presentpostures::cli
