// presentpostures metrics TRACE.csv --truth TRUTH.csv
//
// The paper's Table I measures for one trace against one ground truth:
// shape fit (each trace point's distance to the nearest truth point) and
// shape coverage (each truth point's distance to the nearest trace point),
// each as mean, population std, median, p95 (linear interpolation between
// order statistics) and max. Both files: header `x,y` or `x,y,z`, metres,
// finite numbers, at least one point, the same dimension. Stdout: one JSON
// object. Bad input: exit 2 with file, line and problem on stderr.

#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/metrics.hpp>
#include <string>
#include <vector>

#include "commands.hpp"

namespace presentpostures::cli {
namespace {

struct MetricsOptions {
  std::string trace;
  std::string truth;
};

struct PointFile {
  std::string name;
  int dimension = 0;
  PointSet2d points2;
  PointSet3d points3;
  std::size_t size() const { return dimension == 2 ? points2.size() : points3.size(); }
};

PointFile read_points(const std::string& name) {
  std::ifstream file(name);
  if (!file) throw InputError({name, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::CsvReader csv(file, name);
  PointFile result;
  result.name = name;
  const auto& header = csv.read_header();
  if (header == std::vector<std::string>{"x", "y"})
    result.dimension = 2;
  else if (header == std::vector<std::string>{"x", "y", "z"})
    result.dimension = 3;
  else
    csv.fail_row("expected header 'x,y' or 'x,y,z' (metres)");
  while (csv.next_row()) {
    if (result.dimension == 2)
      result.points2.emplace_back(csv.position_m(0), csv.position_m(1));
    else
      result.points3.emplace_back(csv.position_m(0), csv.position_m(1), csv.position_m(2));
  }
  if (result.size() == 0)
    throw InputError({name, csv.line() + 1, std::nullopt, std::nullopt},
                     "no points (the measures need at least one)");
  return result;
}

nlohmann::ordered_json summary_json(const DistanceSummaryd& summary) {
  return {{"mean", summary.mean},
          {"std", summary.std_dev},
          {"median", summary.median},
          {"p95", summary.p95},
          {"max", summary.max}};
}

void run(const MetricsOptions& options) {
  const PointFile trace = read_points(options.trace);
  const PointFile truth = read_points(options.truth);
  if (trace.dimension != truth.dimension)
    throw InputError({truth.name, 1, std::nullopt, std::nullopt},
                     "truth has " + std::to_string(truth.dimension) + "-D points but trace " + trace.name +
                         " has " + std::to_string(trace.dimension) + "-D points");
  const auto metrics = trace.dimension == 2 ? shape_metrics(trace.points2, truth.points2)
                                            : shape_metrics(trace.points3, truth.points3);
  if (!metrics) throw std::logic_error("metrics of non-empty point sets");
  nlohmann::ordered_json out;
  out["shape_fit"] = summary_json(metrics->shape_fit);
  out["shape_coverage"] = summary_json(metrics->shape_coverage);
  out["unit"] = "m";
  out["std_kind"] = distance_std_kind;
  std::cout << out.dump(2) << '\n';
}

}  // namespace

void register_metrics(CLI::App& app) {
  auto options = std::make_shared<MetricsOptions>();
  CLI::App* command = app.add_subcommand(
      "metrics",
      "Shape fit and shape coverage (the paper's Table I measures) of a trace against a ground truth");
  command->add_option("trace", options->trace, "trace CSV, header x,y or x,y,z (metres)")->required();
  command->add_option("--truth", options->truth, "ground-truth CSV, same header as the trace")->required();
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
