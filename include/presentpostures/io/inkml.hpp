#pragma once

/// Digital ink (ink.hpp strokes) as W3C InkML (Ink Markup Language,
/// W3C Recommendation 20 September 2011, https://www.w3.org/TR/InkML/),
/// written with pugixml (Debian libpugixml-dev; link pugixml::pugixml).
///
/// The document: `<ink xmlns="http://www.w3.org/2003/InkML">` with one
/// `<context>` in `<definitions>` whose `<traceFormat>` has three regular
/// channels, X and Y (decimal, units "m": board coordinates, ink.hpp's board
/// frame, +y up) and T (decimal, units "ms": the session's common time,
/// exact to the nanosecond); then one `<trace contextRef="#board">` per stroke,
/// its points "x y t" separated by commas. Coordinates are printed with
/// enough digits (%.9g, well below a micrometre) to read them back.

#include <cstdio>
#include <ostream>
#include <presentpostures/ink.hpp>
#include <presentpostures/io/csv.hpp>
#include <pugixml.hpp>
#include <string>
#include <vector>

namespace presentpostures::io {

/// Writes the strokes as an InkML document. `source` names what they were
/// traced from (an `<annotation type="source">`); empty: none.
template <class Scalar>
void write_inkml(std::ostream& out, const std::vector<InkStroke<Scalar>>& strokes,
                 const std::string& source = "") {
  pugi::xml_document document;
  pugi::xml_node declaration = document.append_child(pugi::node_declaration);
  declaration.append_attribute("version") = "1.0";
  declaration.append_attribute("encoding") = "UTF-8";
  pugi::xml_node ink = document.append_child("ink");
  ink.append_attribute("xmlns") = "http://www.w3.org/2003/InkML";
  if (!source.empty()) {
    pugi::xml_node annotation = ink.append_child("annotation");
    annotation.append_attribute("type") = "source";
    annotation.text().set(source.c_str());
  }
  pugi::xml_node context = ink.append_child("definitions").append_child("context");
  context.append_attribute("xml:id") = "board";
  pugi::xml_node format = context.append_child("traceFormat");
  format.append_attribute("xml:id") = "board_xyt";
  for (const char* name : {"X", "Y", "T"}) {
    pugi::xml_node channel = format.append_child("channel");
    channel.append_attribute("name") = name;
    channel.append_attribute("type") = "decimal";
    channel.append_attribute("units") = name[0] == 'T' ? "ms" : "m";
  }
  std::string points;
  char buffer[64];
  for (std::size_t k = 0; k < strokes.size(); ++k) {
    points.clear();
    for (const auto& p : strokes[k].points) {
      if (!points.empty()) points += ", ";
      std::snprintf(buffer, sizeof buffer, "%.9g %.9g ", static_cast<double>(p.board.x()),
                    static_cast<double>(p.board.y()));
      points += buffer;
      points += format_decimal_ms(p.time);
    }
    pugi::xml_node trace = ink.append_child("trace");
    trace.append_attribute("xml:id") = ("stroke" + std::to_string(k)).c_str();
    trace.append_attribute("contextRef") = "#board";
    trace.text().set(points.c_str());
  }
  document.save(out, "  ", pugi::format_default, pugi::encoding_utf8);
}

}  // namespace presentpostures::io
