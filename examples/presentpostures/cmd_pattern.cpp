// presentpostures pattern --shape rectangle|circle --size-m S [--spacing-mm D] [-o FILE]
//
// Writes a ground-truth CSV (header `x,y`, metres) of one quantised shape
// centred on the origin: a square of side S, or a circle of diameter S,
// with neighbouring points at most D millimetres apart along the outline
// (see pattern.hpp for the exact quantisation). Coordinates are printed in
// the shortest form that reads back to the same double.

#include <charconv>
#include <fstream>
#include <iostream>
#include <presentpostures/error.hpp>
#include <presentpostures/pattern.hpp>
#include <sstream>
#include <stdexcept>
#include <string>

#include "commands.hpp"
#include "output.hpp"

namespace presentpostures::cli {
namespace {

struct PatternOptions {
  std::string shape;
  double size_m = 0;
  double spacing_mm = 1;
  std::string output;
};

void write_number(std::ostream& out, double value) {
  char buffer[64];
  const auto [end, error] = std::to_chars(buffer, buffer + sizeof buffer, value);
  if (error != std::errc()) throw std::runtime_error("cannot format a coordinate");
  out.write(buffer, end - buffer);
}

void run(const PatternOptions& options) {
  const ShapeKind kind = options.shape == "rectangle" ? ShapeKind::rectangle : ShapeKind::circle;
  const double spacing = options.spacing_mm * 1e-3;
  const double outline_length =
      kind == ShapeKind::rectangle ? options.size_m : static_cast<double>(EIGEN_PI) * options.size_m;
  if (!detail::valid_outline_request(outline_length, spacing))
    throw InputError(
        {"command line", std::nullopt, std::nullopt, std::nullopt},
        "--size-m / --spacing-mm would need more than " + std::to_string(max_outline_points) + " points");
  const auto points = shape_outline(kind, options.size_m, spacing);

  std::ostringstream file;
  std::ostream& out = options.output.empty() ? std::cout : file;
  out << "x,y\n";
  for (const auto& p : points) {
    write_number(out, p.x());
    out << ',';
    write_number(out, p.y());
    out << '\n';
  }
  if (options.output.empty())
    check_stdout();
  else
    write_output_file(options.output, file.str());
}

}  // namespace

void register_pattern(CLI::App& app) {
  auto options = std::make_shared<PatternOptions>();
  CLI::App* command =
      app.add_subcommand("pattern", "Write a quantised ground-truth shape (square or circle) as a CSV x,y");
  command->add_option("--shape", options->shape, "rectangle (a square of side S) or circle (diameter S)")
      ->required()
      ->check(CLI::IsMember({"rectangle", "circle"}));
  command->add_option("--size-m", options->size_m, "side or diameter S in metres")
      ->required()
      ->check(FinitePositive());
  command->add_option("--spacing-mm", options->spacing_mm, "largest spacing between neighbouring points, mm")
      ->capture_default_str()
      ->check(FinitePositive());
  command->add_option("-o,--output", options->output, "write to this file instead of stdout");
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
