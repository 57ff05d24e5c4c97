#pragma once

/// A figure like the paper's Fig. 5: panels side by side, each showing the
/// board pattern (grey) and one trace (coloured) in board coordinates
/// (metres, +x right, +y up). Plain SVG 1.1, no scripts, no fonts needed
/// beyond a generic sans-serif for the panel titles.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <ostream>
#include <presentpostures/ink.hpp>
#include <presentpostures/io/text_output.hpp>
#include <string>
#include <utility>
#include <vector>

namespace presentpostures::io {

struct SvgPanel {
  std::string title;
  /// Polylines of one trace; a break between polylines is a pen lift or a gap.
  std::vector<std::vector<Eigen::Vector2d>> polylines;
  std::string colour = "#1f77b4";
};

struct SvgFigureOptions {
  double panel_width_px = 420;  ///< width of one panel
  double margin_m = 0.08;       ///< board margin around the pattern
  double stroke_px = 1.0;
  /// The pattern's outlines are closed shapes (a board pattern); false draws
  /// them as open paths (a recorded truth path).
  bool closed_pattern = true;
  /// Board area shown (lowest, highest corner) before the margin; default:
  /// the pattern's bounding box.
  std::optional<std::pair<Eigen::Vector2d, Eigen::Vector2d>> view;
};

/// Writes the figure. `pattern` holds the pattern's outlines (board
/// coordinates), drawn under every panel; the view box is the pattern's
/// bounding box plus the margin, so traces that stray far are clipped.
inline void write_svg_figure(std::ostream& out, const std::vector<std::vector<Eigen::Vector2d>>& pattern,
                             const std::vector<SvgPanel>& panels, const SvgFigureOptions& options = {}) {
  Eigen::Vector2d low = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d high = -low;
  for (const auto& outline : pattern)
    for (const auto& p : outline) {
      low = low.cwiseMin(p);
      high = high.cwiseMax(p);
    }
  if (options.view) {
    low = options.view->first;
    high = options.view->second;
  }
  if (!low.allFinite() || !high.allFinite()) {
    low = Eigen::Vector2d(-1, -1);
    high = Eigen::Vector2d(1, 1);
  }
  low.array() -= options.margin_m;
  high.array() += options.margin_m;
  const Eigen::Vector2d size = high - low;
  const double scale = options.panel_width_px / size.x();
  const double panel_height = size.y() * scale;
  const double title_height = 24;
  const double width = options.panel_width_px * static_cast<double>(std::max<std::size_t>(1, panels.size()));
  const double height = panel_height + title_height;

  // The document is built in memory and written at once (io/text_output.hpp).
  std::string text;
  const auto point = [&](const Eigen::Vector2d& p, double x_offset) {
    append_fixed(text, x_offset + (p.x() - low.x()) * scale, 2);
    text += ',';
    append_fixed(text, title_height + (high.y() - p.y()) * scale, 2);
    text += ' ';
  };
  const auto polyline = [&](const std::vector<Eigen::Vector2d>& line, double x_offset,
                            const std::string& colour, double stroke, bool closed) {
    if (line.size() < 2) return;
    text += closed ? "<polygon" : "<polyline";
    text += " fill=\"none\" stroke=\"" + colour + "\" stroke-width=\"";
    append_shortest(text, stroke);
    text += "\" points=\"";
    for (const auto& p : line)
      if (p.allFinite()) point(p, x_offset);
    text += "\"/>\n";
  };

  text +=
      "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" "
      "width=\"";
  append_fixed(text, width, 0);
  text += "\" height=\"";
  append_fixed(text, height, 0);
  text += "\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  for (std::size_t i = 0; i < panels.size(); ++i) {
    const double x_offset = options.panel_width_px * static_cast<double>(i);
    text += "<text x=\"";
    append_fixed(text, x_offset + options.panel_width_px / 2, 2);
    text += "\" y=\"17\" text-anchor=\"middle\" font-family=\"sans-serif\" font-size=\"14\">";
    for (const char c : panels[i].title) {
      if (c == '<')
        text += "&lt;";
      else if (c == '>')
        text += "&gt;";
      else if (c == '&')
        text += "&amp;";
      else
        text += c;
    }
    text += "</text>\n<g>\n";
    for (const auto& outline : pattern) polyline(outline, x_offset, "#b0b0b0", 2.5, options.closed_pattern);
    for (const auto& line : panels[i].polylines)
      polyline(line, x_offset, panels[i].colour, options.stroke_px, false);
    text += "</g>\n";
    if (i > 0) {
      std::string x;
      append_fixed(x, x_offset, 2);
      text += "<line x1=\"" + x + "\" y1=\"0\" x2=\"" + x + "\" y2=\"";
      append_shortest(text, height);
      text += "\" stroke=\"#dddddd\"/>\n";
    }
  }
  text += "</svg>\n";
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
}

/// Digital ink (ink.hpp strokes) over the board pattern: one panel, one
/// polyline per stroke; `pattern` as in write_svg_figure (empty: the view
/// is the strokes' bounding box plus the margin).
template <class Scalar>
void write_svg_ink(std::ostream& out, const std::vector<std::vector<Eigen::Vector2d>>& pattern,
                   const std::vector<InkStroke<Scalar>>& strokes, const std::string& title = "ink",
                   SvgFigureOptions options = {}) {
  SvgPanel panel{title, {}, "#1f3a93"};
  for (const auto& stroke : strokes) {
    panel.polylines.emplace_back();
    for (const auto& p : stroke.points) panel.polylines.back().push_back(p.board.template cast<double>());
  }
  options.stroke_px = std::max(options.stroke_px, 1.5);
  if (pattern.empty()) {
    Eigen::Vector2d low = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity()), high = -low;
    for (const auto& line : panel.polylines)
      for (const auto& p : line)
        if (p.allFinite()) {
          low = low.cwiseMin(p);
          high = high.cwiseMax(p);
        }
    if (low.allFinite()) options.view = std::pair{low, high};
  }
  write_svg_figure(out, pattern, {panel}, options);
}

}  // namespace presentpostures::io
