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
/// presentpostures::metrics): 1.4 (Debian 12) or 1.5 and later, whose
/// SearchParams became SearchParameters (docs/build.md, "Dependencies").
/// Cost: building the tree on M points is O(M log M), each query O(log M)
/// expected, so shape fit of N trace points against M truth points is
/// O((N + M) log M) and shape coverage (a tree on the trace) O((N + M) log N);
/// the summaries are O(n) (nth_element).
/// "Expected" matters: a query visits every indexed point that is about as
/// close as its nearest one, so a truth outline quantised far finer than the
/// trace's distance from it (1e5 points 16 um apart, trace 3 cm off) costs
/// about 15x more per query than the paper's 1 mm quantisation (docs/metrics.md, bench_metrics).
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
#include <cstdint>
#include <limits>
#include <memory>
#include <nanoflann.hpp>
#include <optional>
#include <presentpostures/error.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/time.hpp>
#include <type_traits>
#include <vector>

#if !defined(NANOFLANN_VERSION) || NANOFLANN_VERSION < 0x140
#error "presentpostures/metrics.hpp needs nanoflann 1.4 or later"
#endif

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
    impl_->tree.findNeighbors(found, query.data(), exact_search());
    result.index = impl_->original[result.index];
    return result;
  }

 private:
  // eps = 0: exact search. nanoflann 1.5 renamed SearchParams (whose first, ignored,
  // argument was FLANN's "checks") to SearchParameters(eps, sorted).
#if NANOFLANN_VERSION < 0x150
  static nanoflann::SearchParams exact_search() { return nanoflann::SearchParams(32, 0.0f); }
#else
  static nanoflann::SearchParameters exact_search() { return nanoflann::SearchParameters(0.0f); }
#endif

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
  // The tree holds each distinct point once: nanoflann visits every subtree
  // whose distance bound equals the best distance so far, so n copies of a
  // point made each query O(n) (40,000 duplicates: 11.6 s instead of 0.3 s).
  struct Impl {
    Impl(PointSet<Scalar, Dim> p, const NearestNeighbourOptions& options)
        : points(std::move(p)),
          original(distinct(points)),
          unique(gather(points, original)),
          adaptor{&unique},
          tree(Dim, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(options.leaf_max_size)) {}
    static std::vector<std::size_t> distinct(const PointSet<Scalar, Dim>& points) {
      std::vector<std::size_t> order(points.size());
      for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
      const auto less = [&](std::size_t a, std::size_t b) {
        for (int d = 0; d < Dim; ++d)
          if (points[a][d] != points[b][d]) return points[a][d] < points[b][d];
        return a < b;
      };
      std::sort(order.begin(), order.end(), less);
      // The first (lowest) index of each run of equal points.
      order.erase(std::unique(order.begin(), order.end(),
                              [&](std::size_t a, std::size_t b) { return points[a] == points[b]; }),
                  order.end());
      return order;
    }
    static PointSet<Scalar, Dim> gather(const PointSet<Scalar, Dim>& points,
                                        const std::vector<std::size_t>& index) {
      PointSet<Scalar, Dim> out;
      out.reserve(index.size());
      for (const std::size_t i : index) out.push_back(points[i]);
      return out;
    }
    PointSet<Scalar, Dim> points;
    std::vector<std::size_t> original;  // unique[i] is points[original[i]]
    PointSet<Scalar, Dim> unique;
    Adaptor adaptor;
    Tree tree;  // refers to adaptor, which refers to unique: Impl never moves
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
// Streaming shape fit and shape coverage

/// Options of StreamingShapeMetrics.
struct StreamingShapeMetricsOptions {
  /// Shape-fit distances are kept for an exact median and p95 up to this
  /// many trace points; beyond it they are counted in logarithmic buckets
  /// and the kept values are freed, so memory stops growing.
  std::size_t exact_quantile_limit = 4096;
  /// Bucket mode: the fit's median and p95 are within this relative error
  /// of the exact ones (buckets (g^(i-1), g^i], g = (1 + a) / (1 - a), as in
  /// DDSketch), or within quantile_zero_distance for smaller distances.
  /// Must be in (0, 0.1].
  double quantile_relative_accuracy = 1e-4;
  /// Bucket mode: distances below this (metres) count as 0. Must be > 0.
  double quantile_zero_distance = 1e-5;
  /// Bucket mode: the buckets end here (metres); larger distances share the
  /// last bucket, so quantiles above it are only bounded by the exact max.
  /// Must exceed quantile_zero_distance.
  double quantile_max_distance = 10;
  /// Most truth points in one leaf of the coverage tree. Must be >= 1;
  /// results do not depend on it.
  std::size_t coverage_leaf_size = 16;
};

/// Shape fit and shape coverage of a trace that arrives one point at a
/// time, against a fixed truth set, in memory that does not grow with the
/// trace (the batch functions above keep the whole trace).
///
/// - Fit: each point's distance to the nearest truth point (the shared
///   kd-tree). Count, mean (the batch shape_fit's sum, in the same order)
///   and max are exact; std by Welford's update (the batch two-pass std up
///   to rounding). Up to options.exact_quantile_limit points the whole fit
///   summary is the batch one, bit for bit; beyond it median and p95 are
///   within options.quantile_relative_accuracy.
/// - Coverage: every truth point keeps the squared distance to its nearest
///   trace point so far. A tree over the truth points (median splits) keeps
///   per node the largest of its points' minima, and a new trace point
///   skips every node whose bounding box is at least that far away, so it
///   visits only the truth points it may be nearer to. The result is the
///   batch shape_coverage (the same squared-distance arithmetic).
///
/// Memory: O(M) for M truth points; in bucket mode plus a fixed
/// ln(quantile_max_distance / quantile_zero_distance) / (2 a) 4-byte
/// counters (276 kB by default), allocated once: independent of the trace
/// length (at most 2^32 - 1 trace points). Cost per add: one
/// nearest-neighbour query plus the coverage tree's nodes near the point
/// (the first point visits every truth point).
///
/// Lifetime: shares ownership of the truth index and copies the truth
/// points for the coverage; refers to nothing of the caller's. Copyable and
/// movable. Thread safety: add() mutates, const members only read; use one
/// accumulator per thread. Accumulators on any threads may share one index.
template <class Scalar, int Dim>
class StreamingShapeMetrics {
  static_assert(std::is_floating_point_v<Scalar>, "Scalar must be a floating-point type");

 public:
  using Index = NearestNeighbourIndex<Scalar, Dim>;
  using Point = typename Index::Point;

  /// Against the points of `truth_index`. Preconditions: truth_index not null, options valid.
  explicit StreamingShapeMetrics(std::shared_ptr<const Index> truth_index,
                                 const StreamingShapeMetricsOptions& options = {})
      : truth_(std::move(truth_index)), options_(options) {
    PRESENTPOSTURES_ASSERT(truth_ != nullptr, "StreamingShapeMetrics: null truth index");
    initialise();
  }

  /// Against `truth`; an empty truth gives metrics() == nullopt, as the
  /// batch functions do. Preconditions: truth finite, options valid.
  explicit StreamingShapeMetrics(const PointSet<Scalar, Dim>& truth,
                                 const StreamingShapeMetricsOptions& options = {},
                                 const NearestNeighbourOptions& index_options = {})
      : truth_(truth.empty() ? nullptr : std::make_shared<const Index>(truth, index_options)),
        options_(options) {
    initialise();
  }

  /// Adds one trace point. Precondition: point finite.
  void add(const Point& point) {
    PRESENTPOSTURES_ASSERT(point.allFinite(), "StreamingShapeMetrics::add: non-finite point");
    ++count_;
    if (!truth_) return;
    add_fit(truth_->nearest(point).distance());
    update_coverage(0, point);
  }

  std::size_t trace_points() const { return count_; }
  /// True once the fit's median and p95 come from buckets (more than exact_quantile_limit points).
  bool approximate_quantiles() const { return bucketed_; }

  /// Both measures so far; nullopt with no trace point or an empty truth. O(M + bucket range).
  std::optional<ShapeMetrics<Scalar>> metrics() const {
    if (count_ == 0 || !truth_) return std::nullopt;
    std::vector<Scalar> coverage(min_squared_.size());
    for (std::size_t k = 0; k < order_.size(); ++k) coverage[order_[k]] = std::sqrt(min_squared_[k]);
    return ShapeMetrics<Scalar>{fit_summary(), *summarize_distances(std::move(coverage))};
  }

 private:
  using Acc = detail::Accumulator<Scalar>;

  // A node of the coverage tree: points_[begin, end), leaf when left == 0 (the root is node 0).
  struct Node {
    Point low, high;
    Scalar max_min_squared_distance;
    std::size_t begin, end, left = 0, right = 0;
  };

  void initialise() {
    PRESENTPOSTURES_ASSERT(options_.coverage_leaf_size >= 1, "StreamingShapeMetrics: coverage_leaf_size < 1");
    PRESENTPOSTURES_ASSERT(
        options_.quantile_relative_accuracy > 0 && options_.quantile_relative_accuracy <= 0.1,
        "StreamingShapeMetrics: quantile_relative_accuracy not in (0, 0.1]");
    PRESENTPOSTURES_ASSERT(options_.quantile_zero_distance > 0 &&
                               options_.quantile_max_distance > options_.quantile_zero_distance,
                           "StreamingShapeMetrics: need 0 < quantile_zero_distance < quantile_max_distance");
    const double a = options_.quantile_relative_accuracy;
    log_gamma_ = std::log((1 + a) / (1 - a));
    if (!truth_) return;
    const auto& truth = truth_->points();
    order_.resize(truth.size());
    for (std::size_t k = 0; k < order_.size(); ++k) order_[k] = k;
    build(0, order_.size());
    points_.reserve(truth.size());
    for (const std::size_t k : order_) points_.push_back(truth[k]);
    min_squared_.assign(truth.size(), std::numeric_limits<Scalar>::infinity());
  }

  // Median split on the widest axis; order_ is permuted so each node's points are contiguous.
  std::size_t build(std::size_t begin, std::size_t end) {
    const auto& truth = truth_->points();
    Node node;
    node.begin = begin;
    node.end = end;
    node.max_min_squared_distance = std::numeric_limits<Scalar>::infinity();
    node.low = node.high = truth[order_[begin]];
    for (std::size_t k = begin + 1; k < end; ++k) {
      node.low = node.low.cwiseMin(truth[order_[k]]);
      node.high = node.high.cwiseMax(truth[order_[k]]);
    }
    const std::size_t n = nodes_.size();
    nodes_.push_back(node);
    if (end - begin <= options_.coverage_leaf_size) return n;
    int axis = 0;
    (node.high - node.low).maxCoeff(&axis);
    const std::size_t middle = begin + (end - begin) / 2;
    const auto first = order_.begin();
    std::nth_element(first + static_cast<std::ptrdiff_t>(begin), first + static_cast<std::ptrdiff_t>(middle),
                     first + static_cast<std::ptrdiff_t>(end),
                     [&](std::size_t a, std::size_t b) { return truth[a][axis] < truth[b][axis]; });
    const std::size_t left = build(begin, middle);
    const std::size_t right = build(middle, end);
    nodes_[n].left = left;
    nodes_[n].right = right;
    return n;
  }

  // Lowers the minima of node n's points that `p` is nearer to; returns the node's new largest minimum.
  Scalar update_coverage(std::size_t n, const Point& p) {
    Node& node = nodes_[n];
    Scalar box_squared_distance = 0;
    for (int i = 0; i < Dim; ++i) {
      const Scalar outside = std::max({node.low[i] - p[i], p[i] - node.high[i], Scalar(0)});
      box_squared_distance += outside * outside;
    }
    // Every point inside is at least that far from p, so no minimum there can drop.
    if (box_squared_distance >= node.max_min_squared_distance) return node.max_min_squared_distance;
    Scalar largest = 0;
    if (node.left == 0) {
      for (std::size_t k = node.begin; k < node.end; ++k) {
        // As nanoflann's L2_Simple_Adaptor sums it, so the minima equal the batch coverage's.
        Scalar squared_distance = 0;
        for (int i = 0; i < Dim; ++i) {
          const Scalar diff = points_[k][i] - p[i];
          squared_distance += diff * diff;
        }
        min_squared_[k] = std::min(min_squared_[k], squared_distance);
        largest = std::max(largest, min_squared_[k]);
      }
    } else {
      const std::size_t left = node.left, right = node.right;
      largest = update_coverage(left, p);
      largest = std::max(largest, update_coverage(right, p));
    }
    nodes_[n].max_min_squared_distance = largest;
    return largest;
  }

  void add_fit(Scalar distance) {
    sum_ += distance;
    const Acc delta = static_cast<Acc>(distance) - welford_mean_;
    welford_mean_ += delta / static_cast<Acc>(count_);
    welford_m2_ += delta * (static_cast<Acc>(distance) - welford_mean_);
    max_ = std::max(max_, distance);
    min_ = count_ == 1 ? distance : std::min(min_, distance);
    if (bucketed_) {
      count_in_bucket(distance);
      return;
    }
    exact_.push_back(distance);
    if (exact_.size() <= options_.exact_quantile_limit) return;
    first_bucket_ = bucket_index(options_.quantile_zero_distance);
    buckets_.assign(
        static_cast<std::size_t>(bucket_index(options_.quantile_max_distance) - first_bucket_ + 1), 0);
    for (const Scalar d : exact_) count_in_bucket(d);
    std::vector<Scalar>().swap(exact_);
    bucketed_ = true;
  }

  std::int64_t bucket_index(double distance) const {
    return static_cast<std::int64_t>(std::ceil(std::log(distance) / log_gamma_));
  }

  void count_in_bucket(Scalar distance) {
    PRESENTPOSTURES_ASSERT(count_ < std::numeric_limits<std::uint32_t>::max(),
                           "StreamingShapeMetrics: more than 2^32 - 1 trace points");
    if (distance < options_.quantile_zero_distance) {
      ++zero_bucket_;
      return;
    }
    const std::int64_t i = std::max(first_bucket_, bucket_index(static_cast<double>(distance)));
    ++buckets_[std::min(buckets_.size() - 1, static_cast<std::size_t>(i - first_bucket_))];
  }

  // The rank-th smallest fit distance (0-based) from the buckets, clamped to the exact min and max.
  Acc bucket_value(std::size_t rank) const {
    if (rank < zero_bucket_) return 0;
    std::size_t seen = zero_bucket_;
    for (std::size_t slot = 0; slot < buckets_.size(); ++slot) {
      seen += static_cast<std::size_t>(buckets_[slot]);
      if (rank < seen) {
        const double i = static_cast<double>(first_bucket_ + static_cast<std::int64_t>(slot));
        const double value = 2 * std::exp(i * log_gamma_) / (std::exp(log_gamma_) + 1);
        return std::clamp(static_cast<Acc>(value), static_cast<Acc>(min_), static_cast<Acc>(max_));
      }
    }
    return max_;
  }

  // Type 7 percentile (detail::percentile_type7) over the bucketed values.
  Scalar bucket_percentile(double p) const {
    const double h = static_cast<double>(count_ - 1) * p;
    const auto lower = static_cast<std::size_t>(std::floor(h));
    const double fraction = h - static_cast<double>(lower);
    const Acc x_lower = bucket_value(lower);
    if (lower + 1 >= count_ || fraction == 0) return static_cast<Scalar>(x_lower);
    return static_cast<Scalar>(x_lower + static_cast<Acc>(fraction) * (bucket_value(lower + 1) - x_lower));
  }

  DistanceSummary<Scalar> fit_summary() const {
    if (!bucketed_) return *summarize_distances(exact_);
    DistanceSummary<Scalar> summary{};
    summary.count = count_;
    summary.mean = static_cast<Scalar>(sum_ / static_cast<Acc>(count_));
    summary.std_dev = static_cast<Scalar>(std::sqrt(welford_m2_ / static_cast<Acc>(count_)));
    summary.median = bucket_percentile(0.5);
    summary.p95 = bucket_percentile(0.95);
    summary.max = max_;
    return summary;
  }

  std::shared_ptr<const Index> truth_;
  StreamingShapeMetricsOptions options_;
  std::size_t count_ = 0;
  // Fit.
  Acc sum_ = 0, welford_mean_ = 0, welford_m2_ = 0;
  Scalar max_ = 0, min_ = 0;
  std::vector<Scalar> exact_;
  bool bucketed_ = false;
  double log_gamma_ = 0;
  std::size_t zero_bucket_ = 0;
  std::int64_t first_bucket_ = 0;
  std::vector<std::uint32_t> buckets_;  // counts of buckets first_bucket_, first_bucket_ + 1, ...
  // Coverage: truth points in tree order, order_[k] their index in the truth set.
  PointSet<Scalar, Dim> points_;
  std::vector<std::size_t> order_;
  std::vector<Scalar> min_squared_;
  std::vector<Node> nodes_;
};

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

using StreamingShapeMetrics2d = StreamingShapeMetrics<double, 2>;
using StreamingShapeMetrics3d = StreamingShapeMetrics<double, 3>;
using StreamingShapeMetrics2f = StreamingShapeMetrics<float, 2>;
using StreamingShapeMetrics3f = StreamingShapeMetrics<float, 3>;
using BoardMetricsOptionsd = BoardMetricsOptions<double>;
using BoardMetricsOptionsf = BoardMetricsOptions<float>;
using BoardShapeMetricsd = BoardShapeMetrics<double>;
using BoardShapeMetricsf = BoardShapeMetrics<float>;
using BoardMetricsd = BoardMetrics<double>;
using BoardMetricsf = BoardMetrics<float>;

}  // namespace presentpostures
