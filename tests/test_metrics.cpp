#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <fstream>
#include <limits>
#include <presentpostures/metrics.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#ifdef PRESENTPOSTURES_TEST_NANOFLANN_1_5
// test_metrics_nanoflann_1_5_api must really go through the 1.5+ API (tests/nanoflann).
static_assert(NANOFLANN_VERSION >= 0x150, "test_metrics_nanoflann_1_5_api needs nanoflann 1.5 or later");
#endif

using namespace presentpostures;

namespace {

// The options structs can be passed as `{}` (as in test_api.cpp): copy-list-initialisation of a
// `const T&` from {} compiles.
template <class T>
int take_options(const T&);
static_assert(sizeof(take_options<NearestNeighbourOptions>({})) > 0);
static_assert(sizeof(take_options<StreamingShapeMetricsOptions>({})) > 0);
static_assert(sizeof(take_options<BoardMetricsOptions<double>>({})) > 0);
static_assert(sizeof(take_options<BoardMetricsOptions<float>>({})) > 0);

template <class Scalar, int Dim>
using Point = Eigen::Matrix<Scalar, Dim, 1>;

/// Squared distance in long double from the stored coordinates (the oracle's arithmetic).
template <class Scalar, int Dim>
long double squared_distance_ld(const Point<Scalar, Dim>& a, const Point<Scalar, Dim>& b) {
  long double sum = 0;
  for (int i = 0; i < Dim; ++i) {
    const long double d = static_cast<long double>(a[i]) - static_cast<long double>(b[i]);
    sum += d * d;
  }
  return sum;
}

/// O(N * M) oracle: for each query the smallest squared distance to any point.
template <class Scalar, int Dim>
std::vector<long double> brute_force_squared(const PointSet<Scalar, Dim>& queries,
                                             const PointSet<Scalar, Dim>& points) {
  std::vector<long double> result;
  for (const auto& q : queries) {
    long double best = std::numeric_limits<long double>::infinity();
    for (const auto& p : points) best = std::min(best, squared_distance_ld(q, p));
    result.push_back(best);
  }
  return result;
}

/// Summary oracle: full sort, long double sums, percentiles by their definition.
struct OracleSummary {
  long double mean, std_dev, median, p95, max;
};
OracleSummary oracle_summary(std::vector<long double> d) {
  std::sort(d.begin(), d.end());
  const auto n = static_cast<long double>(d.size());
  long double sum = 0;
  for (const auto x : d) sum += x;
  const long double mean = sum / n;
  long double squares = 0;
  for (const auto x : d) squares += (x - mean) * (x - mean);
  const auto percentile = [&](long double p) {
    const long double h = (n - 1) * p;
    const auto k = static_cast<std::size_t>(std::floor(h));
    if (k + 1 >= d.size()) return d.back();
    return d[k] + (h - static_cast<long double>(k)) * (d[k + 1] - d[k]);
  };
  return {mean, std::sqrt(squares / n), percentile(0.5L), percentile(0.95L), d.back()};
}

template <class Scalar, int Dim>
PointSet<Scalar, Dim> random_points(std::mt19937_64& rng, std::size_t n, double lattice = 0) {
  std::uniform_real_distribution<double> uniform(-1, 1);
  std::uniform_int_distribution<int> cell(-5, 5);
  PointSet<Scalar, Dim> points(n);
  for (auto& p : points)
    for (int i = 0; i < Dim; ++i)
      p[i] =
          static_cast<Scalar>(lattice > 0 ? lattice * cell(rng) : uniform(rng));  // lattice: many exact ties
  return points;
}

/// Tolerance for a squared distance the kd-tree computed in Scalar.
template <class Scalar>
long double squared_tolerance(long double squared) {
  return 16 * static_cast<long double>(std::numeric_limits<Scalar>::epsilon()) * (squared + 1e-30L);
}

template <class Scalar>
void check_summary(const DistanceSummary<Scalar>& got, const std::vector<long double>& distances) {
  const OracleSummary want = oracle_summary(distances);
  const double tol = 64 * static_cast<double>(std::numeric_limits<Scalar>::epsilon());
  CHECK(got.count == distances.size());
  CHECK(static_cast<double>(got.mean) == Approx(static_cast<double>(want.mean)).epsilon(tol).margin(tol));
  CHECK(static_cast<double>(got.std_dev) ==
        Approx(static_cast<double>(want.std_dev)).epsilon(1e3 * tol).margin(tol));
  CHECK(static_cast<double>(got.median) == Approx(static_cast<double>(want.median)).epsilon(tol).margin(tol));
  CHECK(static_cast<double>(got.p95) == Approx(static_cast<double>(want.p95)).epsilon(tol).margin(tol));
  CHECK(static_cast<double>(got.max) == Approx(static_cast<double>(want.max)).epsilon(tol).margin(tol));
}

template <class Scalar, int Dim>
void check_against_oracle(const PointSet<Scalar, Dim>& trace, const PointSet<Scalar, Dim>& truth) {
  const NearestNeighbourIndex<Scalar, Dim> index(truth);
  const auto want = brute_force_squared(trace, truth);
  std::vector<long double> want_distances;
  for (std::size_t i = 0; i < trace.size(); ++i) {
    const auto nearest = index.nearest(trace[i]);
    REQUIRE(nearest.index < truth.size());
    // The reported point really is at the reported distance, and no point is nearer.
    CHECK(std::abs(squared_distance_ld(trace[i], truth[nearest.index]) -
                   static_cast<long double>(nearest.squared_distance)) <= squared_tolerance<Scalar>(want[i]));
    CHECK(std::abs(static_cast<long double>(nearest.squared_distance) - want[i]) <=
          squared_tolerance<Scalar>(want[i]));
    want_distances.push_back(std::sqrt(want[i]));
  }
  const auto metrics = shape_metrics(trace, truth);
  REQUIRE(metrics);
  check_summary(metrics->shape_fit, want_distances);
  std::vector<long double> want_coverage;
  for (const auto d2 : brute_force_squared(truth, trace)) want_coverage.push_back(std::sqrt(d2));
  check_summary(metrics->shape_coverage, want_coverage);
  // The one-measure entry points agree with the pair.
  const auto fit = shape_fit(trace, truth);
  const auto coverage = shape_coverage(trace, truth);
  REQUIRE(fit);
  REQUIRE(coverage);
  CHECK(fit->mean == metrics->shape_fit.mean);
  CHECK(coverage->mean == metrics->shape_coverage.mean);
}

/// WristRight (Kinect JointType 10) of the Labanotation "draw lines" recording:
/// no header; timestamp, then 25 joints x (x, y, z, trackingState), trailing comma.
std::vector<Eigen::Vector3d> laban_wrist_right() {
  std::ifstream file(std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/laban_kinect_drawlines.csv");
  REQUIRE(file);
  std::vector<Eigen::Vector3d> wrist;
  std::string line;
  while (std::getline(file, line)) {
    std::vector<double> fields;
    std::stringstream row(line);
    std::string field;
    while (std::getline(row, field, ',')) fields.push_back(std::stod(field));
    REQUIRE(fields.size() == 1 + 25 * 4);
    constexpr std::size_t joint = 10;
    wrist.emplace_back(fields[1 + 4 * joint], fields[2 + 4 * joint], fields[3 + 4 * joint]);
  }
  return wrist;
}

}  // namespace

TEMPLATE_TEST_CASE("kd-tree nearest neighbours and summaries match the brute-force oracle (2-D)", "[metrics]",
                   float, double) {
  std::mt19937_64 rng(11);
  for (const auto& [n, m] : {std::pair{1, 1}, {1, 50}, {50, 1}, {300, 200}, {1000, 37}}) {
    INFO("n = " << n << ", m = " << m);
    check_against_oracle(random_points<TestType, 2>(rng, static_cast<std::size_t>(n)),
                         random_points<TestType, 2>(rng, static_cast<std::size_t>(m)));
  }
}

TEMPLATE_TEST_CASE("kd-tree nearest neighbours and summaries match the brute-force oracle (3-D)", "[metrics]",
                   float, double) {
  std::mt19937_64 rng(12);
  for (const auto& [n, m] : {std::pair{1, 1}, {2, 80}, {400, 250}, {1500, 3}}) {
    INFO("n = " << n << ", m = " << m);
    check_against_oracle(random_points<TestType, 3>(rng, static_cast<std::size_t>(n)),
                         random_points<TestType, 3>(rng, static_cast<std::size_t>(m)));
  }
}

TEMPLATE_TEST_CASE("ties and duplicate points: lattice sets with many equidistant neighbours", "[metrics]",
                   float, double) {
  std::mt19937_64 rng(13);
  // Points on a 0.25 lattice (exact in binary): every distance is exact and ties abound.
  auto truth2 = random_points<TestType, 2>(rng, 60, 0.25);
  truth2.insert(truth2.end(), truth2.begin(), truth2.end());  // every point twice
  check_against_oracle(random_points<TestType, 2>(rng, 500, 0.125), truth2);
  auto truth3 = random_points<TestType, 3>(rng, 80, 0.25);
  truth3.insert(truth3.end(), truth3.begin(), truth3.begin() + 40);
  check_against_oracle(random_points<TestType, 3>(rng, 500, 0.125), truth3);

  // A query exactly between two or four truth points: the distance is exact whichever wins.
  const PointSet<TestType, 2> square{{0, 0}, {1, 0}, {0, 1}, {1, 1}, {1, 1}};
  const NearestNeighbourIndex<TestType, 2> index(square);
  CHECK(index.nearest({TestType(0.5), TestType(0)}).distance() == TestType(0.5));
  CHECK(index.nearest({TestType(0.5), TestType(0.5)}).squared_distance == TestType(0.5));
  CHECK(index.nearest({TestType(1), TestType(1)}).squared_distance == 0);
}

TEST_CASE("known distances: definitions of mean, population std, median, p95, max", "[metrics]") {
  // Truth on the x axis, trace above it at heights 0.1 and 0.3 (plain, not squared, distances).
  const PointSet2d truth{{0, 0}, {1, 0}};
  const PointSet2d trace{{0, 0.1}, {1, 0.3}};
  const auto metrics = shape_metrics(trace, truth);
  REQUIRE(metrics);
  CHECK(metrics->shape_fit.mean == Approx(0.2));
  CHECK(metrics->shape_fit.std_dev == Approx(0.1));  // population: sqrt(((0.1)^2 + (0.1)^2) / 2)
  CHECK(metrics->shape_fit.median == Approx(0.2));
  CHECK(metrics->shape_fit.p95 == Approx(0.29));  // h = 0.95: 0.1 + 0.95 * (0.3 - 0.1)
  CHECK(metrics->shape_fit.max == Approx(0.3));
  CHECK(metrics->shape_coverage.mean == Approx(0.2));

  const auto summary = summarize_distances(std::vector<double>{4, 1, 3, 2});
  REQUIRE(summary);
  CHECK(summary->median == 2.5);
  CHECK(summary->p95 == Approx(3.85));  // h = 3 * 0.95 = 2.85
  CHECK(summary->std_dev == Approx(std::sqrt(1.25)));
  CHECK(summary->max == 4);

  // A single point: std 0, every percentile the point.
  const auto single = summarize_distances(std::vector<float>{0.25f});
  REQUIRE(single);
  CHECK(single->count == 1);
  CHECK(single->std_dev == 0);
  CHECK(single->median == 0.25f);
  CHECK(single->p95 == 0.25f);
  CHECK(std::string(distance_std_kind) == "population");
}

TEST_CASE("single points on either side", "[metrics]") {
  const PointSet3d one{{1, 2, 3}};
  const PointSet3d trace{{1, 2, 4}, {1, 2, 5}, {4, 6, 3}};
  const auto metrics = shape_metrics(trace, one);
  REQUIRE(metrics);
  CHECK(metrics->shape_fit.mean == Approx((1.0 + 2.0 + 5.0) / 3));
  CHECK(metrics->shape_fit.max == 5);
  CHECK(metrics->shape_coverage.count == 1);
  CHECK(metrics->shape_coverage.mean == 1);
  CHECK(metrics->shape_coverage.std_dev == 0);
  const auto reversed = shape_metrics(one, trace);
  REQUIRE(reversed);
  CHECK(reversed->shape_fit.mean == 1);
  CHECK(reversed->shape_coverage.mean == Approx(8.0 / 3));
}

TEMPLATE_TEST_CASE("empty sets are an error (nullopt), never NaN", "[metrics]", float, double) {
  const PointSet<TestType, 2> empty;
  const PointSet<TestType, 2> some{{0, 0}, {1, 1}};
  CHECK_FALSE(shape_fit(empty, some));
  CHECK_FALSE(shape_fit(some, empty));
  CHECK_FALSE(shape_coverage(empty, some));
  CHECK_FALSE(shape_coverage(some, empty));
  CHECK_FALSE(shape_metrics(empty, some));
  CHECK_FALSE(shape_metrics(some, empty));
  CHECK_FALSE(shape_metrics(empty, empty));
  CHECK_FALSE(shape_metrics(empty, NearestNeighbourIndex<TestType, 2>(some)));
  CHECK_FALSE(summarize_distances(std::vector<TestType>{}));
  CHECK(nearest_distances(empty, NearestNeighbourIndex<TestType, 2>(some)).empty());
}

TEST_CASE("index options and moves do not change results; distances are plain, squared named", "[metrics]") {
  std::mt19937_64 rng(14);
  const auto truth = random_points<double, 3>(rng, 2000);
  const auto trace = random_points<double, 3>(rng, 300);
  const NearestNeighbourIndex3d reference(truth);
  const auto reference_squared = nearest_squared_distances(trace, reference);
  const auto reference_plain = nearest_distances(trace, reference);
  for (std::size_t i = 0; i < trace.size(); ++i) CHECK(reference_plain[i] == std::sqrt(reference_squared[i]));
  for (const std::size_t leaf : {std::size_t{1}, std::size_t{3}, std::size_t{100}, std::size_t{5000}}) {
    NearestNeighbourOptions options;
    options.leaf_max_size = leaf;
    NearestNeighbourIndex3d built(truth, options);
    const NearestNeighbourIndex3d moved(std::move(built));
    CHECK(moved.size() == truth.size());
    CHECK(nearest_squared_distances(trace, moved) == reference_squared);
  }
}

TEST_CASE("real data: the Labanotation wrist path against itself and a shifted copy", "[metrics]") {
  const auto wrist = laban_wrist_right();
  REQUIRE(wrist.size() == 213);

  const auto self = shape_metrics(wrist, wrist);
  REQUIRE(self);
  CHECK(self->shape_fit.max == 0);
  CHECK(self->shape_fit.mean == 0);
  CHECK(self->shape_coverage.max == 0);

  // Every distance equals |shift| when |shift| is at most half the closest
  // pair's separation: |p - q - s| >= |p - q| - |s| >= |s| for q != p.
  double closest = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < wrist.size(); ++i)
    for (std::size_t j = i + 1; j < wrist.size(); ++j)
      closest = std::min(closest, (wrist[i] - wrist[j]).norm());
  REQUIRE(closest > 0);
  const Eigen::Vector3d shift = Eigen::Vector3d(0.6, -0.48, 0.64) * (0.5 * closest);  // |shift| = closest / 2
  auto shifted = wrist;
  for (auto& p : shifted) p += shift;
  const auto small = shape_metrics(wrist, shifted);
  REQUIRE(small);
  CHECK(small->shape_fit.mean == Approx(shift.norm()).epsilon(1e-9));
  CHECK(small->shape_fit.max == Approx(shift.norm()).epsilon(1e-9));
  CHECK(small->shape_fit.std_dev == Approx(0).margin(1e-12));
  CHECK(small->shape_coverage.mean == Approx(shift.norm()).epsilon(1e-9));

  // A larger shift (2 cm): no distance exceeds it, and the values are the oracle's.
  const Eigen::Vector3d big(0.02, 0, 0);
  for (auto& p : shifted) p = p - shift + big;
  const auto large = shape_metrics(wrist, shifted);
  REQUIRE(large);
  CHECK(large->shape_fit.max <= big.norm() + 1e-15);
  check_against_oracle(wrist, shifted);

  // The same in the board plane: the path projected to 2-D, shifted in-plane.
  const BoardPlacement<double> placement;
  const auto board = board_from_world(wrist, placement);
  auto board_shifted = board;
  for (auto& p : board_shifted) p += Eigen::Vector2d(0.001, 0);
  check_against_oracle(board, board_shifted);
}

namespace {
/// A world-frame trace that follows every shape's outline exactly, `height` above the board.
std::vector<Eigen::Vector3d> perfect_trace(const BoardPattern<double>& pattern,
                                           const BoardPlacement<double>& placement, double height,
                                           std::vector<Nanoseconds>* times = nullptr) {
  std::vector<Eigen::Vector3d> trace;
  const Eigen::Vector3d normal = placement.plane().unit_normal;
  std::int64_t t = 0;
  for (const auto& shape : pattern.shapes) {
    for (const auto& p : shape.board_points) {
      trace.push_back(placement.world_from_board(p) + height * normal);
      if (times) times->push_back(Nanoseconds(t++));
    }
    t += 1000;  // a pause between shapes
  }
  return trace;
}

BoardPlacement<double> tilted_placement() {
  BoardPlacement<double> placement;
  placement.world_q_board =
      Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.2, 1, 0.1).normalized()));
  placement.world_p_board = {0.3, 1.4, -2.0};
  return placement;
}
}  // namespace

TEST_CASE("board metrics: a perfect trace above the board scores zero per shape", "[metrics][board]") {
  const auto pattern = paper_board_pattern(0.004);
  const auto placement = tilted_placement();
  std::vector<Nanoseconds> times;
  const auto trace = perfect_trace(pattern, placement, 0.1, &times);

  const auto nearest = board_metrics_nearest_shape(trace, placement, pattern);
  REQUIRE(nearest.shapes.size() == board_shape_count);
  CHECK(nearest.unassigned_points == 0);
  for (const auto& entry : nearest.shapes) {
    INFO(to_string(entry.shape));
    CHECK(entry.trace_points == pattern.shape(entry.shape).board_points.size());
    REQUIRE(entry.metrics);
    CHECK(entry.metrics->shape_fit.max < 1e-12);
    CHECK(entry.metrics->shape_coverage.max < 1e-12);
  }
  REQUIRE(nearest.abs_height_above_board);
  CHECK(nearest.abs_height_above_board->mean == Approx(0.1));
  CHECK(nearest.abs_height_above_board->max == Approx(0.1));

  // By windows: one window per shape; the same result.
  std::vector<ShapeWindow> windows;
  std::size_t first = 0;
  for (const auto& shape : pattern.shapes) {
    const std::size_t last = first + shape.board_points.size() - 1;
    windows.push_back({shape.id, times[first], times[last] + Nanoseconds(1)});
    first = last + 1;
  }
  const auto by_windows = board_metrics_by_windows(times, trace, placement, pattern, windows);
  CHECK(by_windows.unassigned_points == 0);
  for (const auto& entry : by_windows.shapes) {
    CHECK(entry.trace_points == nearest.shape(entry.shape).trace_points);
    REQUIRE(entry.metrics);
    CHECK(entry.metrics->shape_fit.max < 1e-12);
  }

  // Only the large shapes drawn: the small ones have no metrics, their points are unassigned.
  const std::vector<ShapeWindow> large_only(windows.begin(), windows.begin() + 2);
  const auto partial = board_metrics_by_windows(times, trace, placement, pattern, large_only);
  CHECK_FALSE(partial.shape(BoardShapeId::small_circle).metrics);
  CHECK(partial.shape(BoardShapeId::small_circle).trace_points == 0);
  CHECK(partial.unassigned_points == pattern.shape(BoardShapeId::small_rectangle).board_points.size() +
                                         pattern.shape(BoardShapeId::small_circle).board_points.size());
  REQUIRE(partial.shape(BoardShapeId::large_circle).metrics);
  CHECK(partial.shape(BoardShapeId::large_circle).metrics->shape_coverage.max < 1e-12);

  // A pattern without shapes assigns nothing.
  const auto none = board_metrics_nearest_shape(trace, placement, BoardPattern<double>{});
  CHECK(none.shapes.empty());
  CHECK(none.unassigned_points == trace.size());
}

TEST_CASE("board metrics: noisy trace with moves between shapes, against a brute-force assignment",
          "[metrics][board]") {
  const auto pattern = paper_board_pattern(0.005);
  const auto placement = tilted_placement();
  std::mt19937_64 rng(15);
  std::normal_distribution<double> noise(0, 0.03);
  std::vector<Eigen::Vector3d> trace;
  for (const auto& shape : pattern.shapes)
    for (std::size_t i = 0; i < shape.board_points.size(); i += 3)
      trace.push_back(
          placement.world_from_board(shape.board_points[i] + Eigen::Vector2d(noise(rng), noise(rng))) +
          (0.08 + noise(rng)) * placement.plane().unit_normal);
  // Moves between the shapes, far from every outline.
  for (int i = 0; i < 20; ++i) trace.push_back(placement.world_from_board({-0.02 + 0.002 * i, 0.3}));

  // Oracle: assign by brute force, then the plain 2-D metrics per shape.
  const double cutoff = 0.12;
  std::vector<PointSet2d> groups(board_shape_count);
  std::size_t unassigned = 0;
  for (const auto& world_p : trace) {
    const Eigen::Vector2d b = placement.board_from_world(world_p);
    double best = std::numeric_limits<double>::infinity();
    std::size_t owner = 0;
    for (std::size_t s = 0; s < board_shape_count; ++s)
      for (const auto& q : pattern.shapes[s].board_points)
        if ((b - q).norm() < best) best = (b - q).norm(), owner = s;
    if (best <= cutoff)
      groups[owner].push_back(b);
    else
      ++unassigned;
  }
  BoardMetricsOptions<double> options;
  options.max_assignment_distance = cutoff;
  const auto result = board_metrics_nearest_shape(trace, placement, pattern, options);
  CHECK(result.unassigned_points == unassigned);
  CHECK(unassigned >= 20);
  for (std::size_t s = 0; s < board_shape_count; ++s) {
    const auto& entry = result.shapes[s];
    CHECK(entry.trace_points == groups[s].size());
    REQUIRE(entry.metrics);
    const auto want = shape_metrics(groups[s], pattern.shapes[s].board_points);
    REQUIRE(want);
    CHECK(entry.metrics->shape_fit.mean == Approx(want->shape_fit.mean).epsilon(1e-12));
    CHECK(entry.metrics->shape_coverage.p95 == Approx(want->shape_coverage.p95).epsilon(1e-12));
    // The noise is 3 cm per axis in the plane: a mean fit of a few cm, as in Table I.
    CHECK(entry.metrics->shape_fit.mean > 0.005);
    CHECK(entry.metrics->shape_fit.mean < 0.05);
  }
  const auto one = board_shape_metrics(trace, placement, pattern.shape(BoardShapeId::large_rectangle));
  REQUIRE(one);
  CHECK(one->shape_fit.count == trace.size());
  CHECK_FALSE(board_shape_metrics(std::vector<Eigen::Vector3d>{}, placement, pattern.shapes[0]));
}

namespace {
/// Streams `trace` into a StreamingShapeMetrics and compares it with the batch shape_metrics.
template <class Scalar, int Dim>
void check_streaming(const PointSet<Scalar, Dim>& trace, const PointSet<Scalar, Dim>& truth,
                     const StreamingShapeMetricsOptions& options = {}) {
  StreamingShapeMetrics<Scalar, Dim> streaming(truth, options);
  for (const auto& p : trace) streaming.add(p);
  CHECK(streaming.trace_points() == trace.size());
  const auto got = streaming.metrics();
  const auto want = shape_metrics(trace, truth);
  REQUIRE(got.has_value() == want.has_value());
  if (!want) return;
  const bool bucketed = trace.size() > options.exact_quantile_limit;
  CHECK(streaming.approximate_quantiles() == bucketed);
  const auto& f = got->shape_fit;
  const auto& w = want->shape_fit;
  CHECK(f.count == w.count);
  CHECK(f.mean == w.mean);  // the same sum in the same order
  CHECK(f.max == w.max);
  if (bucketed) {
    const double eps = 64 * static_cast<double>(std::numeric_limits<Scalar>::epsilon());
    CHECK(static_cast<double>(f.std_dev) ==
          Approx(static_cast<double>(w.std_dev)).epsilon(1e3 * eps).margin(eps));
    // The documented bound, plus float rounding of the interpolation.
    const auto within = [&](Scalar a, Scalar b) {
      const double bound = options.quantile_relative_accuracy * static_cast<double>(b) * (1 + 1e-6) +
                           options.quantile_zero_distance + eps * static_cast<double>(b);
      return std::abs(static_cast<double>(a) - static_cast<double>(b)) <= bound;
    };
    CHECK(within(f.median, w.median));
    CHECK(within(f.p95, w.p95));
  } else {
    CHECK(f.std_dev == w.std_dev);
    CHECK(f.median == w.median);
    CHECK(f.p95 == w.p95);
  }
  // Coverage: the same minima, summarised by the same function.
  const auto& c = got->shape_coverage;
  const auto& v = want->shape_coverage;
  CHECK(c.count == v.count);
  CHECK(c.mean == v.mean);
  CHECK(c.std_dev == v.std_dev);
  CHECK(c.median == v.median);
  CHECK(c.p95 == v.p95);
  CHECK(c.max == v.max);
}
}  // namespace

TEMPLATE_TEST_CASE("streaming shape metrics equal the batch ones on random sets", "[metrics][streaming]",
                   float, double) {
  std::mt19937_64 rng(4242);
  StreamingShapeMetricsOptions small_limit;
  small_limit.exact_quantile_limit = 100;
  for (const std::size_t n :
       {std::size_t(1), std::size_t(2), std::size_t(7), std::size_t(500), std::size_t(3000)})
    for (const std::size_t m : {std::size_t(1), std::size_t(3), std::size_t(40), std::size_t(2000)}) {
      INFO("trace " << n << ", truth " << m);
      const auto trace2 = random_points<TestType, 2>(rng, n);
      const auto truth2 = random_points<TestType, 2>(rng, m);
      check_streaming(trace2, truth2);
      check_streaming(trace2, truth2, small_limit);
      const auto trace3 = random_points<TestType, 3>(rng, n);
      const auto truth3 = random_points<TestType, 3>(rng, m);
      check_streaming(trace3, truth3, small_limit);
      // Lattice points: many exact ties and zero distances (the zero bucket).
      check_streaming(random_points<TestType, 2>(rng, n, 0.1), random_points<TestType, 2>(rng, m, 0.1),
                      small_limit);
    }
}

TEST_CASE("streaming shape metrics: empty trace or truth, and leaf sizes", "[metrics][streaming]") {
  std::mt19937_64 rng(7);
  const auto points = random_points<double, 2>(rng, 50);
  StreamingShapeMetrics<double, 2> no_trace(points);
  CHECK(!no_trace.metrics());
  StreamingShapeMetrics<double, 2> no_truth(PointSet2d{});
  no_truth.add(points[0]);
  CHECK(no_truth.trace_points() == 1);
  CHECK(!no_truth.metrics());
  // One trace point: coverage is every truth point's distance to it.
  check_streaming(PointSet2d{points[3]}, points);
  for (const std::size_t leaf : {std::size_t(1), std::size_t(2), std::size_t(1000)}) {
    StreamingShapeMetricsOptions options;
    options.coverage_leaf_size = leaf;
    options.exact_quantile_limit = 10;
    check_streaming(random_points<double, 2>(rng, 300), points, options);
  }
}

TEST_CASE("streaming shape metrics equal the batch ones on real data", "[metrics][streaming]") {
  // The Labanotation wrist path against a 2 cm shifted copy (3-D and on the board).
  const auto wrist = laban_wrist_right();
  auto shifted = wrist;
  for (auto& p : shifted) p += Eigen::Vector3d(0.02, 0, 0.01);
  StreamingShapeMetricsOptions small_limit;
  small_limit.exact_quantile_limit = 50;
  check_streaming(wrist, shifted);
  check_streaming(wrist, shifted, small_limit);
  const auto board = board_from_world(wrist, BoardPlacement<double>());
  check_streaming(board, paper_board_pattern<double>().shapes[0].board_points, small_limit);
  // A noisy trace around the paper's large circle, several rounds (a replay's Table I input).
  std::mt19937_64 rng(99);
  std::normal_distribution<double> noise(0, 0.02);
  const auto circle = paper_board_pattern<double>().shapes[1].board_points;
  PointSet2d trace;
  for (int round = 0; round < 5; ++round)
    for (std::size_t i = 0; i < circle.size(); i += 2)
      trace.push_back(circle[i] + Eigen::Vector2d(noise(rng), noise(rng)));
  check_streaming(trace, circle);
  check_streaming(trace, circle, small_limit);
}
