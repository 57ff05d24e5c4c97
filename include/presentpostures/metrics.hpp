#pragma once

/// The paper's Table I measures (Sec. IV, "quantitative analysis"), exact.
///
/// - Shape fit: for each trace point, the Euclidean distance (plain, not
///   squared) to its nearest ground-truth point.
/// - Shape coverage: for each ground-truth point, the Euclidean distance to
///   its nearest trace point.
///
/// Each set of distances is summarised by DistanceSummary: mean, population
/// standard deviation (divide by n, not n - 1), median, 95th percentile and
/// maximum. The paper reports mean and standard deviation.
///
/// Nearest neighbours come from a nanoflann kd-tree (exact search, eps = 0),
/// so this header needs nanoflann (Debian libnanoflann-dev; CMake target
/// presentpostures::metrics). Cost: building the tree on M points is
/// O(M log M), each query O(log M) expected, so shape fit of N trace points
/// against M truth points is O((N + M) log M) and shape coverage (a tree on
/// the trace) O((N + M) log N); the summaries are O(n) (nth_element).
/// "Expected" matters: a query visits every indexed point that is about as
/// close as its nearest one, so a truth outline quantised far finer than the
/// trace's distance from it (1e5 points 16 um apart, trace 3 cm off) costs
/// about 15x more per query than the paper's 1 mm quantisation (README, bench_metrics).
///
/// Names say which distance they hold: `squared_distance` is |p - q|^2,
/// `distance` is |p - q|. nanoflann's L2_Simple_Adaptor returns squared
/// distances; they are converted here and never leave this header unnamed.
///
/// Board-level evaluation (per shape of the paper's pattern, from a 3-D
/// wrist trace and the board placement) is at the end of this file.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <memory>
#include <nanoflann.hpp>
#include <optional>
#include <presentpostures/error.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/time.hpp>
#include <type_traits>
#include <vector>

namespace presentpostures {

/// A set of Dim-dimensional points (Dim = 2 or 3), metres.
template <class Scalar, int Dim>
using PointSet = std::vector<Eigen::Matrix<Scalar, Dim, 1>>;

using PointSet2d = PointSet<double, 2>;
using PointSet3d = PointSet<double, 3>;
using PointSet2f = PointSet<float, 2>;
using PointSet3f = PointSet<float, 3>;

/// Options of NearestNeighbourIndex (nanoflann style).
struct NearestNeighbourOptions {
  /// Most points in one kd-tree leaf (nanoflann's leaf_max_size). Default 10,
  /// nanoflann's own default; smaller leaves make a deeper tree (slower build,
  /// slightly faster queries). Must be >= 1. Results do not depend on it.
  std::size_t leaf_max_size = 10;
};

/// Exact nearest-neighbour queries on a fixed point set (kd-tree).
///
/// Lifetime: the index copies the points it is built from; it refers to
/// nothing of the caller's. It is movable (the tree lives behind a pointer,
/// so moving keeps nanoflann's internal reference to the data valid) and not
/// copyable.
///
/// Thread safety: after construction every member function is const and
/// reads only; any number of threads may query one index concurrently.
/// A moved-from index must not be queried.
template <class Scalar, int Dim>
class NearestNeighbourIndex {
  static_assert(std::is_floating_point_v<Scalar>, "Scalar must be a floating-point type");
  static_assert(Dim == 2 || Dim == 3, "2-D or 3-D points");

 public:
  using Point = Eigen::Matrix<Scalar, Dim, 1>;

  struct Nearest {
    std::size_t index;        ///< into points(); with ties, one of the nearest
    Scalar squared_distance;  ///< |query - points()[index]|^2
    Scalar distance() const { return std::sqrt(squared_distance); }
  };

  /// Precondition: points non-empty and finite; leaf_max_size >= 1.
  explicit NearestNeighbourIndex(PointSet<Scalar, Dim> points, const NearestNeighbourOptions& options = {}) {
    PRESENTPOSTURES_ASSERT(!points.empty(), "NearestNeighbourIndex: empty point set");
    PRESENTPOSTURES_ASSERT(options.leaf_max_size >= 1, "NearestNeighbourIndex: leaf_max_size must be >= 1");
    PRESENTPOSTURES_ASSERT(
        std::all_of(points.begin(), points.end(), [](const Point& p) { return p.allFinite(); }),
        "NearestNeighbourIndex: non-finite point");
    impl_ = std::make_unique<const Impl>(std::move(points), options);
  }

  std::size_t size() const { return impl_->points.size(); }
  const PointSet<Scalar, Dim>& points() const { return impl_->points; }

  /// The nearest indexed point to `query`. Precondition: query finite.
  Nearest nearest(const Point& query) const {
    PRESENTPOSTURES_ASSERT(query.allFinite(), "NearestNeighbourIndex::nearest: non-finite query");
    Nearest result{0, std::numeric_limits<Scalar>::infinity()};
    nanoflann::KNNResultSet<Scalar, std::size_t> found(1);
    found.init(&result.index, &result.squared_distance);
    impl_->tree.findNeighbors(found, query.data(), nanoflann::SearchParams(32, 0.0f));
    return result;
  }

 private:
  // nanoflann's dataset interface over our own copy of the points.
  struct Adaptor {
    const PointSet<Scalar, Dim>* points;
    std::size_t kdtree_get_point_count() const { return points->size(); }
    Scalar kdtree_get_pt(std::size_t index, int dim) const { return (*points)[index][dim]; }
    template <class BoundingBox>
    bool kdtree_get_bbox(BoundingBox&) const {
      return false;  // let nanoflann compute it
    }
  };
  using Tree =
      nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<Scalar, Adaptor, Scalar, std::size_t>,
                                          Adaptor, Dim, std::size_t>;
  struct Impl {
    Impl(PointSet<Scalar, Dim> p, const NearestNeighbourOptions& options)
        : points(std::move(p)),
          adaptor{&points},
          tree(Dim, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(options.leaf_max_size)) {}
    PointSet<Scalar, Dim> points;
    Adaptor adaptor;
    Tree tree;  // refers to adaptor, which refers to points: Impl never moves
  };
  std::unique_ptr<const Impl> impl_;
};

using NearestNeighbourIndex2d = NearestNeighbourIndex<double, 2>;
using NearestNeighbourIndex3d = NearestNeighbourIndex<double, 3>;
using NearestNeighbourIndex2f = NearestNeighbourIndex<float, 2>;
using NearestNeighbourIndex3f = NearestNeighbourIndex<float, 3>;

/// For each query, the squared Euclidean distance |q - p|^2 to its nearest indexed point.
template <class Scalar, int Dim>
std::vector<Scalar> nearest_squared_distances(const PointSet<Scalar, Dim>& queries,
                                              const NearestNeighbourIndex<Scalar, Dim>& index) {
  std::vector<Scalar> squared;
  squared.reserve(queries.size());
  for (const auto& q : queries) squared.push_back(index.nearest(q).squared_distance);
  return squared;
}

/// For each query, the Euclidean distance |q - p| (not squared) to its nearest indexed point.
template <class Scalar, int Dim>
std::vector<Scalar> nearest_distances(const PointSet<Scalar, Dim>& queries,
                                      const NearestNeighbourIndex<Scalar, Dim>& index) {
  std::vector<Scalar> distances = nearest_squared_distances(queries, index);
  for (Scalar& d : distances) d = std::sqrt(d);
  return distances;
}

// ---------------------------------------------------------------------------
// Summaries

/// Summary of n >= 1 distances d_1..d_n (metres, plain distances).
template <class Scalar>
struct DistanceSummary {
  std::size_t count;  ///< n
  Scalar mean;        ///< (1/n) sum d_i
  Scalar std_dev;     ///< population: sqrt((1/n) sum (d_i - mean)^2); 0 for n = 1
  Scalar median;      ///< percentile(0.5), the usual median (mean of the middle two for even n)
  Scalar p95;         ///< percentile(0.95)
  Scalar max;         ///< largest d_i
};

/// The name of DistanceSummary::std_dev's estimator, as the CLI reports it.
inline constexpr const char* distance_std_kind = "population";

namespace detail {
// Sums in at least double precision: a float sum of 1e6 distances would lose digits.
template <class Scalar>
using Accumulator = std::conditional_t<(sizeof(Scalar) < sizeof(double)), double, Scalar>;

/// Percentile p in [0, 1] by linear interpolation between order statistics
/// (Hyndman & Fan type 7, NumPy's default): with the sorted values
/// x_0 <= ... <= x_{n-1} and h = (n - 1) p, the result is
/// x_floor(h) + (h - floor(h)) (x_floor(h)+1 - x_floor(h)). Reorders `values`.
template <class Scalar>
Scalar percentile_type7(std::vector<Scalar>& values, double p) {
  const double h = static_cast<double>(values.size() - 1) * p;
  const auto lower = static_cast<std::size_t>(std::floor(h));
  const double fraction = h - static_cast<double>(lower);
  const auto lower_it = values.begin() + static_cast<std::ptrdiff_t>(lower);
  std::nth_element(values.begin(), lower_it, values.end());
  const Scalar x_lower = *lower_it;
  if (lower + 1 >= values.size() || fraction == 0) return x_lower;
  const Scalar x_upper = *std::min_element(lower_it + 1, values.end());
  return static_cast<Scalar>(
      static_cast<Accumulator<Scalar>>(x_lower) +
      static_cast<Accumulator<Scalar>>(fraction) *
          (static_cast<Accumulator<Scalar>>(x_upper) - static_cast<Accumulator<Scalar>>(x_lower)));
}
}  // namespace detail

/// Summary of the given distances; nullopt when there are none (an empty
/// trace or truth has no shape fit, and no NaN stands in for it).
/// Precondition: every distance finite and >= 0. Mean and std are two-pass,
/// accumulated in at least double precision.
template <class Scalar>
std::optional<DistanceSummary<Scalar>> summarize_distances(std::vector<Scalar> distances) {
  static_assert(std::is_floating_point_v<Scalar>, "Scalar must be a floating-point type");
  if (distances.empty()) return std::nullopt;
  using Acc = detail::Accumulator<Scalar>;
  Acc sum = 0;
  Scalar max = 0;
  for (const Scalar d : distances) {
    PRESENTPOSTURES_ASSERT(std::isfinite(d) && d >= 0, "summarize_distances: distance not finite and >= 0");
    sum += d;
    max = std::max(max, d);
  }
  const Acc n = static_cast<Acc>(distances.size());
  const Acc mean = sum / n;
  Acc sum_squares = 0;
  for (const Scalar d : distances) sum_squares += (static_cast<Acc>(d) - mean) * (static_cast<Acc>(d) - mean);
  DistanceSummary<Scalar> summary{};
  summary.count = distances.size();
  summary.mean = static_cast<Scalar>(mean);
  summary.std_dev = static_cast<Scalar>(std::sqrt(sum_squares / n));
  summary.max = max;
  summary.p95 = detail::percentile_type7(distances, 0.95);
  summary.median = detail::percentile_type7(distances, 0.5);
  return summary;
}

// ---------------------------------------------------------------------------
// Shape fit and shape coverage

template <class Scalar>
struct ShapeMetrics {
  DistanceSummary<Scalar> shape_fit;       ///< over trace points: distance to the nearest truth point
  DistanceSummary<Scalar> shape_coverage;  ///< over truth points: distance to the nearest trace point
};

using DistanceSummaryd = DistanceSummary<double>;
using DistanceSummaryf = DistanceSummary<float>;
using ShapeMetricsd = ShapeMetrics<double>;
using ShapeMetricsf = ShapeMetrics<float>;

/// Shape fit of `trace` against an index of the truth points; nullopt for an
/// empty trace. Reuse one truth index for many traces. Precondition: trace finite.
template <class Scalar, int Dim>
std::optional<DistanceSummary<Scalar>> shape_fit(const PointSet<Scalar, Dim>& trace,
                                                 const NearestNeighbourIndex<Scalar, Dim>& truth_index) {
  return summarize_distances(nearest_distances(trace, truth_index));
}

/// Shape fit; nullopt if trace or truth is empty. Precondition: points finite.
template <class Scalar, int Dim>
std::optional<DistanceSummary<Scalar>> shape_fit(const PointSet<Scalar, Dim>& trace,
                                                 const PointSet<Scalar, Dim>& truth,
                                                 const NearestNeighbourOptions& options = {}) {
  if (trace.empty() || truth.empty()) return std::nullopt;
  return shape_fit(trace, NearestNeighbourIndex<Scalar, Dim>(truth, options));
}

/// Shape coverage; nullopt if trace or truth is empty. Precondition: points finite.
template <class Scalar, int Dim>
std::optional<DistanceSummary<Scalar>> shape_coverage(const PointSet<Scalar, Dim>& trace,
                                                      const PointSet<Scalar, Dim>& truth,
                                                      const NearestNeighbourOptions& options = {}) {
  if (trace.empty() || truth.empty()) return std::nullopt;
  return summarize_distances(nearest_distances(truth, NearestNeighbourIndex<Scalar, Dim>(trace, options)));
}

/// Both measures, with a prebuilt truth index; nullopt for an empty trace.
template <class Scalar, int Dim>
std::optional<ShapeMetrics<Scalar>> shape_metrics(const PointSet<Scalar, Dim>& trace,
                                                  const NearestNeighbourIndex<Scalar, Dim>& truth_index,
                                                  const NearestNeighbourOptions& options = {}) {
  if (trace.empty()) return std::nullopt;
  const NearestNeighbourIndex<Scalar, Dim> trace_index(trace, options);
  return ShapeMetrics<Scalar>{*shape_fit(trace, truth_index),
                              *summarize_distances(nearest_distances(truth_index.points(), trace_index))};
}

/// Both measures; nullopt if trace or truth is empty. Precondition: points finite.
template <class Scalar, int Dim>
std::optional<ShapeMetrics<Scalar>> shape_metrics(const PointSet<Scalar, Dim>& trace,
                                                  const PointSet<Scalar, Dim>& truth,
                                                  const NearestNeighbourOptions& options = {}) {
  if (trace.empty() || truth.empty()) return std::nullopt;
  return shape_metrics(trace, NearestNeighbourIndex<Scalar, Dim>(truth, options), options);
}

// ---------------------------------------------------------------------------
// Board level: Table I per shape from a 3-D wrist trace
//
// The trace (world frame) is projected orthogonally onto the board plane
// (BoardPlacement::board_from_world) and compared in 2-D board coordinates
// with each shape's quantised outline; the wrist's height above the board
// is reported separately, not mixed into the distances.
//
// Which trace points belong to which shape is chosen by the caller:
// - board_metrics_by_windows: by the time windows in which each shape was
//   drawn (exact when the windows are known, as in a simulated session; the
//   hand's moves between shapes fall outside every window and are left out);
// - board_metrics_nearest_shape: each point goes to the shape whose outline
//   is nearest, optionally only within max_assignment_distance (for real
//   recordings without annotation; moves between shapes then count towards
//   the nearest shape unless the cut-off drops them).

/// Options of the board-level metrics.
template <class Scalar>
struct BoardMetricsOptions {
  /// Nearest-shape assignment only: trace points farther than this (in the
  /// board plane) from every shape's outline are left out. Default: none.
  Scalar max_assignment_distance = std::numeric_limits<Scalar>::infinity();
  NearestNeighbourOptions index;
};

template <class Scalar>
struct BoardShapeMetrics {
  BoardShapeId shape;
  std::size_t trace_points = 0;                 ///< trace points assigned to this shape
  std::optional<ShapeMetrics<Scalar>> metrics;  ///< nullopt when none was assigned
};

template <class Scalar>
struct BoardMetrics {
  std::vector<BoardShapeMetrics<Scalar>> shapes;  ///< one per pattern shape, in pattern order
  std::size_t unassigned_points = 0;              ///< in no window / beyond the cut-off
  /// Height of the trace above the board plane over all trace points (the
  /// wrist is not on the board); nullopt for an empty trace.
  std::optional<DistanceSummary<Scalar>> abs_height_above_board;

  const BoardShapeMetrics<Scalar>& shape(BoardShapeId id) const {
    for (const auto& entry : shapes)
      if (entry.shape == id) return entry;
    PRESENTPOSTURES_ASSERT(false, "BoardMetrics::shape: shape not in the pattern");
    return shapes.front();
  }
};

/// A time window [begin, end) in which `shape` was drawn.
struct ShapeWindow {
  BoardShapeId shape;
  Nanoseconds begin;
  Nanoseconds end;
};

namespace detail {
template <class Scalar>
BoardMetrics<Scalar> board_metrics_from_groups(const std::vector<Point3<Scalar>>& world_trace,
                                               const BoardPlacement<Scalar>& placement,
                                               const BoardPattern<Scalar>& pattern,
                                               const std::vector<PointSet<Scalar, 2>>& groups,
                                               std::size_t unassigned,
                                               const NearestNeighbourOptions& options) {
  BoardMetrics<Scalar> result;
  result.unassigned_points = unassigned;
  for (std::size_t i = 0; i < pattern.shapes.size(); ++i) {
    BoardShapeMetrics<Scalar> entry{pattern.shapes[i].id, groups[i].size(), std::nullopt};
    entry.metrics = shape_metrics(groups[i], pattern.shapes[i].board_points, options);
    result.shapes.push_back(std::move(entry));
  }
  std::vector<Scalar> heights;
  heights.reserve(world_trace.size());
  for (const auto& p : world_trace) heights.push_back(std::abs(placement.height_above_board(p)));
  result.abs_height_above_board = summarize_distances(std::move(heights));
  return result;
}

template <class Scalar>
void check_board_inputs(const std::vector<Point3<Scalar>>& world_trace, const BoardPattern<Scalar>& pattern) {
  PRESENTPOSTURES_ASSERT(std::all_of(world_trace.begin(), world_trace.end(),
                                     [](const Point3<Scalar>& p) { return p.allFinite(); }),
                         "board metrics: non-finite trace point (drop lost frames first)");
  PRESENTPOSTURES_ASSERT(std::all_of(pattern.shapes.begin(), pattern.shapes.end(),
                                     [](const BoardShape<Scalar>& s) { return !s.board_points.empty(); }),
                         "board metrics: a pattern shape has no points");
}
}  // namespace detail

/// Table I per shape, trace points assigned by time window. `times[i]` is
/// the time of world_trace[i]; a point inside several windows counts for
/// each of their shapes; windows of the same shape (repetitions) pool their
/// points. Preconditions: times.size() == world_trace.size(), trace finite,
/// every window's shape in the pattern, begin <= end.
template <class Scalar>
BoardMetrics<Scalar> board_metrics_by_windows(const std::vector<Nanoseconds>& times,
                                              const std::vector<Point3<Scalar>>& world_trace,
                                              const BoardPlacement<Scalar>& placement,
                                              const BoardPattern<Scalar>& pattern,
                                              const std::vector<ShapeWindow>& windows,
                                              const BoardMetricsOptions<Scalar>& options = {}) {
  PRESENTPOSTURES_ASSERT(times.size() == world_trace.size(),
                         "board_metrics_by_windows: one time per trace point");
  detail::check_board_inputs(world_trace, pattern);
  std::vector<std::size_t> window_group;
  for (const ShapeWindow& window : windows) {
    PRESENTPOSTURES_ASSERT(window.begin <= window.end,
                           "board_metrics_by_windows: window ends before it begins");
    const auto it = std::find_if(pattern.shapes.begin(), pattern.shapes.end(),
                                 [&](const BoardShape<Scalar>& s) { return s.id == window.shape; });
    PRESENTPOSTURES_ASSERT(it != pattern.shapes.end(),
                           "board_metrics_by_windows: window shape not in the pattern");
    window_group.push_back(static_cast<std::size_t>(it - pattern.shapes.begin()));
  }
  std::vector<PointSet<Scalar, 2>> groups(pattern.shapes.size());
  std::size_t unassigned = 0;
  std::vector<bool> in_group(pattern.shapes.size());
  for (std::size_t i = 0; i < world_trace.size(); ++i) {
    std::fill(in_group.begin(), in_group.end(), false);
    for (std::size_t w = 0; w < windows.size(); ++w)
      if (times[i] >= windows[w].begin && times[i] < windows[w].end) in_group[window_group[w]] = true;
    bool any = false;
    for (std::size_t g = 0; g < groups.size(); ++g)
      if (in_group[g]) {
        groups[g].push_back(placement.board_from_world(world_trace[i]));
        any = true;
      }
    if (!any) ++unassigned;
  }
  return detail::board_metrics_from_groups(world_trace, placement, pattern, groups, unassigned,
                                           options.index);
}

/// Table I per shape, each trace point assigned to the shape with the
/// nearest outline point (in the board plane), or left out when that is
/// farther than options.max_assignment_distance. With a tie between shapes
/// the point goes to one of them. Preconditions: trace finite, pattern shapes non-empty.
template <class Scalar>
BoardMetrics<Scalar> board_metrics_nearest_shape(const std::vector<Point3<Scalar>>& world_trace,
                                                 const BoardPlacement<Scalar>& placement,
                                                 const BoardPattern<Scalar>& pattern,
                                                 const BoardMetricsOptions<Scalar>& options = {}) {
  detail::check_board_inputs(world_trace, pattern);
  PRESENTPOSTURES_ASSERT(!(options.max_assignment_distance < 0),
                         "board_metrics_nearest_shape: negative cut-off");
  std::vector<Point2<Scalar>> all_points;
  std::vector<std::size_t> owner;
  for (std::size_t s = 0; s < pattern.shapes.size(); ++s)
    for (const auto& p : pattern.shapes[s].board_points) {
      all_points.push_back(p);
      owner.push_back(s);
    }
  std::vector<PointSet<Scalar, 2>> groups(pattern.shapes.size());
  std::size_t unassigned = all_points.empty() ? world_trace.size() : 0;  // a pattern without shapes
  if (!all_points.empty()) {
    const NearestNeighbourIndex<Scalar, 2> index(std::move(all_points), options.index);
    for (const auto& world_p : world_trace) {
      const Point2<Scalar> board_p = placement.board_from_world(world_p);
      const auto nearest = index.nearest(board_p);
      if (nearest.distance() <= options.max_assignment_distance)
        groups[owner[nearest.index]].push_back(board_p);
      else
        ++unassigned;
    }
  }
  return detail::board_metrics_from_groups(world_trace, placement, pattern, groups, unassigned,
                                           options.index);
}

/// Table I measures of one shape from the part of a world trace drawn for it
/// (for callers who cut the trace themselves); nullopt for an empty segment.
template <class Scalar>
std::optional<ShapeMetrics<Scalar>> board_shape_metrics(
    const std::vector<Point3<Scalar>>& world_trace_segment, const BoardPlacement<Scalar>& placement,
    const BoardShape<Scalar>& shape, const NearestNeighbourOptions& options = {}) {
  if (shape.board_points.empty()) return std::nullopt;
  return shape_metrics(board_from_world(world_trace_segment, placement), shape.board_points, options);
}

}  // namespace presentpostures
