// Shape fit and shape coverage (Table I measures) at the size:
// 1e6 trace points against 1e5 ground-truth points, kd-tree against brute force.
//
// Arguments: trace points, truth points, distribution.
// - distribution 0, "uniform": trace and truth uniform in a 1 m square (cube);
// - distribution 1, "curve": the truth is the paper's large circle (diameter
//   0.5 m) quantised into `truth points` points, the trace follows it with
//   N(0, 3 cm) noise per axis, about the paper's shape-fit error. With 1e5
//   truth points (16 um apart) this is a hard case for a kd-tree: the thin
//   cells along the circle make every query visit the ~2 * 3 cm / 16 um truth
//   points within its distance of the curve. At the paper's 1 mm
//   quantisation (1571 points) it is cheap.
// - distribution 2, "duplicates": trace and truth are the same point repeated
//   (issue 22: 40,000 identical points took 11.6 s, every query visiting every
//   leaf at distance 0; the index now holds each distinct point once).
// Every benchmark is single-threaded and times the whole computation, tree
// construction included. Brute force is measured, never extrapolated:
// BM_ShapeFitBruteForce/10000/100000/d is 1e4 trace x 1e5 truth points,
// BM_ShapeFitBruteForce/1000000/100000/0 the full size (about 1.5 min of
// CPU; skip it with --benchmark_filter='-BruteForce.*/1000000/').
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <presentpostures/metrics.hpp>
#include <random>
#include <vector>

namespace {

using namespace presentpostures;

template <class Scalar, int Dim>
struct Data {
  std::size_t trace_points = 0, truth_points = 0;
  int distribution = -1;
  PointSet<Scalar, Dim> trace, truth;
};

template <class Scalar, int Dim>
const Data<Scalar, Dim>& data(const benchmark::State& state) {
  static Data<Scalar, Dim> cached;
  const auto trace_points = static_cast<std::size_t>(state.range(0));
  const auto truth_points = static_cast<std::size_t>(state.range(1));
  const auto distribution = static_cast<int>(state.range(2));
  if (cached.trace_points == trace_points && cached.truth_points == truth_points &&
      cached.distribution == distribution)
    return cached;
  cached = {trace_points, truth_points, distribution, {}, {}};
  std::mt19937_64 rng(42);
  std::normal_distribution<double> noise(0, 0.03);
  std::uniform_real_distribution<double> uniform(0, 1);
  const double two_pi = 2 * static_cast<double>(EIGEN_PI);
  const auto on_circle = [](double a) {
    Eigen::Matrix<Scalar, Dim, 1> p = Eigen::Matrix<Scalar, Dim, 1>::Zero();
    p[0] = static_cast<Scalar>(0.25 * std::cos(a));
    p[1] = static_cast<Scalar>(0.25 * std::sin(a));
    return p;
  };
  const auto random_point = [&] {
    Eigen::Matrix<Scalar, Dim, 1> p;
    for (int k = 0; k < Dim; ++k) p[k] = static_cast<Scalar>(uniform(rng));
    return p;
  };
  if (distribution == 2) {
    cached.truth.assign(truth_points, Eigen::Matrix<Scalar, Dim, 1>::Constant(Scalar(0.5)));
    cached.trace.assign(trace_points, Eigen::Matrix<Scalar, Dim, 1>::Constant(Scalar(0.5)));
    return cached;
  }
  for (std::size_t j = 0; j < truth_points; ++j)
    cached.truth.push_back(
        distribution == 0 ? random_point()
                          : on_circle(two_pi * static_cast<double>(j) / static_cast<double>(truth_points)));
  for (std::size_t i = 0; i < trace_points; ++i) {
    if (distribution == 0) {
      cached.trace.push_back(random_point());
      continue;
    }
    auto p = on_circle(two_pi * uniform(rng));
    for (int k = 0; k < Dim; ++k) p[k] += static_cast<Scalar>(noise(rng));
    cached.trace.push_back(p);
  }
  return cached;
}

/// The O(N * M) reference: every trace point against every truth point.
template <class Scalar, int Dim>
std::optional<DistanceSummary<Scalar>> brute_force_shape_fit(const PointSet<Scalar, Dim>& trace,
                                                             const PointSet<Scalar, Dim>& truth) {
  std::vector<Scalar> distances;
  distances.reserve(trace.size());
  for (const auto& q : trace) {
    Scalar best = std::numeric_limits<Scalar>::infinity();
    for (const auto& p : truth) {
      const Scalar d2 = (q - p).squaredNorm();
      best = d2 < best ? d2 : best;
    }
    distances.push_back(std::sqrt(best));
  }
  return summarize_distances(std::move(distances));
}

template <class Scalar, int Dim>
void BM_ShapeFitKdTree(benchmark::State& state) {
  const auto& d = data<Scalar, Dim>(state);
  for (auto _ : state) benchmark::DoNotOptimize(shape_fit(d.trace, d.truth));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

template <class Scalar, int Dim>
void BM_ShapeMetricsKdTree(benchmark::State& state) {
  const auto& d = data<Scalar, Dim>(state);
  for (auto _ : state) benchmark::DoNotOptimize(shape_metrics(d.trace, d.truth));
  state.SetItemsProcessed(state.iterations() * (state.range(0) + state.range(1)));
}

template <class Scalar, int Dim>
void BM_ShapeFitBruteForce(benchmark::State& state) {
  const auto& d = data<Scalar, Dim>(state);
  // The kd-tree must agree with the brute force it is timed against.
  const auto tree = shape_fit(d.trace, d.truth);
  std::optional<DistanceSummary<Scalar>> brute;
  for (auto _ : state) {
    brute = brute_force_shape_fit(d.trace, d.truth);
    benchmark::DoNotOptimize(brute);
  }
  const auto close = [](Scalar a, Scalar b) {
    return std::abs(a - b) <= 16 * std::numeric_limits<Scalar>::epsilon() * std::max(a, b);
  };
  if (!tree || !brute || !close(tree->mean, brute->mean) || !close(tree->max, brute->max))
    state.SkipWithError("kd-tree and brute force disagree");
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

}  // namespace

constexpr std::int64_t uniform = 0, curve = 1, duplicates = 2;

BENCHMARK_TEMPLATE(BM_ShapeFitKdTree, double, 2)
    ->Args({1'000'000, 100'000, uniform})
    ->Args({1'000'000, 100'000, curve})
    ->Args({10'000, 100'000, uniform})
    ->Args({10'000, 100'000, curve})
    ->Args({1'000'000, 1571, curve})
    ->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_ShapeFitKdTree, float, 2)
    ->Args({1'000'000, 100'000, uniform})
    ->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_ShapeFitKdTree, double, 3)
    ->Args({1'000'000, 100'000, uniform})
    ->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_ShapeMetricsKdTree, double, 2)
    ->Args({1'000'000, 100'000, uniform})
    ->Args({1'000'000, 100'000, curve})
    ->Args({1'000'000, 1571, curve})
    ->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_ShapeMetricsKdTree, double, 2)
    ->Args({40'000, 40'000, duplicates})
    ->Args({40'000, 40'000, uniform})
    ->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_ShapeMetricsKdTree, double, 3)
    ->Args({1'000'000, 100'000, uniform})
    ->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_ShapeFitBruteForce, double, 2)
    ->Args({10'000, 100'000, uniform})
    ->Args({10'000, 100'000, curve})
    ->Args({1'000'000, 100'000, uniform})
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();
