#include <catch2/catch.hpp>
#include <cstdint>
#include <presentpostures/io/inkml.hpp>
#include <presentpostures/io/svg.hpp>
#include <pugixml.hpp>
#include <sstream>
#include <string>
#include <vector>

using namespace presentpostures;

namespace {

std::vector<InkStroked> sample_strokes() {
  std::vector<InkStroked> strokes(3);
  for (std::size_t k = 0; k < strokes.size(); ++k)
    for (int i = 0; i < 5 + static_cast<int>(k); ++i)
      strokes[k].points.push_back(
          {Nanoseconds(1'000'000'000LL * static_cast<std::int64_t>(k) + 10'000'123LL * i -
                       (k == 0 ? 5'000'000'000LL : 0)),
           Eigen::Vector2d(0.123456789 * i - 0.5 * static_cast<double>(k), -0.25 + 1e-7 * i)});
  return strokes;
}

/// "12.000123" or "-4.989877" milliseconds to nanoseconds, exactly (an independent parser).
std::int64_t parse_ms(const std::string& text) {
  const bool negative = text[0] == '-';
  const std::string digits = negative ? text.substr(1) : text;
  const auto dot = digits.find('.');
  REQUIRE(dot != std::string::npos);
  std::string fraction = digits.substr(dot + 1);
  REQUIRE(fraction.size() == 6);
  const std::int64_t value = std::stoll(digits.substr(0, dot)) * 1'000'000 + std::stoll(fraction);
  return negative ? -value : value;
}

}  // namespace

TEST_CASE("InkML: channels X, Y, T and one trace per stroke that read back", "[ink_io]") {
  const auto strokes = sample_strokes();
  std::ostringstream out;
  io::write_inkml(out, strokes, "setup KW <wrist> & pen");
  pugi::xml_document document;
  REQUIRE(document.load_string(out.str().c_str()));
  const pugi::xml_node ink = document.child("ink");
  REQUIRE(ink);
  CHECK(std::string(ink.attribute("xmlns").value()) == "http://www.w3.org/2003/InkML");
  CHECK(std::string(ink.child("annotation").text().get()) == "setup KW <wrist> & pen");
  const pugi::xml_node format = ink.child("definitions").child("context").child("traceFormat");
  std::vector<std::string> names;
  for (const pugi::xml_node channel : format.children("channel"))
    names.push_back(channel.attribute("name").value());
  CHECK(names == std::vector<std::string>{"X", "Y", "T"});
  std::size_t k = 0;
  for (const pugi::xml_node trace : ink.children("trace")) {
    REQUIRE(k < strokes.size());
    CHECK(std::string(trace.attribute("contextRef").value()) == "#board");
    std::istringstream text(trace.text().get());
    std::string point;
    std::size_t i = 0;
    while (std::getline(text, point, ',')) {
      std::istringstream fields(point);
      double x = 0, y = 0;
      std::string t;
      REQUIRE(fields >> x >> y >> t);
      REQUIRE(i < strokes[k].points.size());
      CHECK(std::abs(x - strokes[k].points[i].board.x()) < 1e-8);
      CHECK(std::abs(y - strokes[k].points[i].board.y()) < 1e-8);
      CHECK(parse_ms(t) == strokes[k].points[i].time.count());
      ++i;
    }
    CHECK(i == strokes[k].points.size());
    ++k;
  }
  CHECK(k == strokes.size());
  // No strokes: a valid document without traces.
  std::ostringstream empty;
  io::write_inkml(empty, std::vector<InkStroked>{});
  pugi::xml_document none;
  REQUIRE(none.load_string(empty.str().c_str()));
  CHECK(none.child("ink").child("definitions"));
  CHECK_FALSE(none.child("ink").child("trace"));
}

TEST_CASE("SVG ink: well-formed, one polyline per stroke over the pattern", "[ink_io]") {
  const auto strokes = sample_strokes();
  const std::vector<std::vector<Eigen::Vector2d>> pattern{{{-1, -1}, {1, -1}, {1, 1}, {-1, 1}}};
  for (const bool with_pattern : {true, false}) {
    std::ostringstream out;
    io::write_svg_ink(out, with_pattern ? pattern : std::vector<std::vector<Eigen::Vector2d>>{}, strokes);
    pugi::xml_document document;
    REQUIRE(document.load_string(out.str().c_str()));
    const pugi::xml_node group = document.child("svg").child("g");
    std::size_t polylines = 0, polygons = 0;
    for (const pugi::xml_node node : group.children()) {
      polylines += std::string(node.name()) == "polyline";
      polygons += std::string(node.name()) == "polygon";
    }
    CHECK(polylines == strokes.size());
    CHECK(polygons == (with_pattern ? 1u : 0u));
  }
}
