#pragma once

/// The Kinect's delay against the watches, estimated from the data.
///
/// Eq. 3 maps every sensor onto the host clock plus its minimum delay, so a
/// Kinect frame lands on common time later than a watch sample of the same
/// instant by the difference of their latencies (the Kinect's 30-80 ms of
/// processing and delivery against the watch link's few milliseconds). No
/// clock fit can see it (one-way delays are not observable); the motion
/// can. The angular speed of a bone is the same whatever frame it is seen
/// in (|omega| does not depend on the coordinate or the bone offset), so
///
///   watch:  s_w(t) = angle(q(t - h), q(t + h)) / 2h  (its own orientation),
///   Kinect: s_k(t) = angle(d(t - h), d(t + h)) / 2h  (the bone direction
///           from its two joint positions, the twist being noise),
///
/// and the delay is the lag tau maximising the Pearson correlation of
/// s_w(t) with s_k(t + tau) over the instants where both are defined
/// (several bones pool their pairs). The scan runs in steps of
/// `scan_step`, then a parabola through the best step and its two
/// neighbours gives the sub-step (sub-frame) lag.
///
/// The watch's speed includes the forearm's twist, the Kinect direction's
/// does not: the peak still sits at the delay as long as the swing carries
/// most of the motion (drawing), but the correlation is below 1.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <presentpostures/error.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <utility>
#include <vector>

namespace presentpostures {

template <class Scalar>
struct LatencyOptions {
  /// Half the baseline of the angular speeds. Default 67 ms (two Kinect
  /// frames): shorter and the Kinect's position noise (about 1 cm on a
  /// 25 cm forearm, 2 degrees) swamps the speed, longer and the peak blurs.
  Nanoseconds half_baseline = std::chrono::milliseconds(67);
  /// The watch speed is sampled every `grid`.
  Nanoseconds grid = std::chrono::milliseconds(10);
  /// Lags scanned: [min_lag, max_lag] in steps of scan_step (positive: the Kinect is late).
  Nanoseconds min_lag = std::chrono::milliseconds(-100);
  Nanoseconds max_lag = std::chrono::milliseconds(250);
  Nanoseconds scan_step = std::chrono::milliseconds(1);
  /// Samples further apart than this are a gap: no speed across it.
  Nanoseconds max_gap = std::chrono::milliseconds(100);
  /// Refuse with fewer paired instants than this (default: 5 s at 10 ms;
  /// in setting 2 the Kinect tracks the drawing arm in 13-16% of the frames).
  std::size_t min_pairs = 500;
  /// Refuse when the best correlation is below this.
  Scalar min_correlation = Scalar(0.3);
  /// Refuse when the watch's RMS angular speed is below this (rad/s): no motion to align.
  Scalar min_rms_speed = Scalar(0.1);
};
using LatencyOptionsd = LatencyOptions<double>;
using LatencyOptionsf = LatencyOptions<float>;

enum class LatencyRefusal : std::uint8_t {
  none,
  too_few_pairs,
  too_little_motion,
  weak_correlation,
  at_scan_edge
};

inline const char* to_string(LatencyRefusal r) {
  switch (r) {
    case LatencyRefusal::none: return "none";
    case LatencyRefusal::too_few_pairs: return "too_few_pairs";
    case LatencyRefusal::too_little_motion: return "too_little_motion";
    case LatencyRefusal::weak_correlation: return "weak_correlation";
    case LatencyRefusal::at_scan_edge: return "at_scan_edge";
  }
  return "none";
}

template <class Scalar>
struct LatencyEstimate {
  std::optional<Nanoseconds> delay;  ///< the Kinect's delay after the watches; empty when refused
  LatencyRefusal refusal = LatencyRefusal::none;
  std::string reason;            ///< the refusal with its measured value and limit
  Scalar correlation = 0;        ///< at the best scanned lag
  Nanoseconds best_scan_lag{0};  ///< the best scanned lag, before the sub-step refinement
  std::size_t pairs = 0;         ///< paired instants at the best lag
  Scalar watch_rms_speed = 0;    ///< rad/s
  explicit operator bool() const { return delay.has_value(); }
};

/// One watch on one bone: its samples (common time, earth_q_sensor) and the
/// bone's Kinect directions (common time, unit parent-to-joint direction),
/// each in time order, each only where it is valid (worn; both joints Tracked).
template <class Scalar>
struct LatencyPair {
  std::vector<std::pair<Nanoseconds, Quaternion<Scalar>>> watch;
  std::vector<std::pair<Nanoseconds, Eigen::Matrix<Scalar, 3, 1>>> kinect;
};
using LatencyPaird = LatencyPair<double>;
using LatencyPairf = LatencyPair<float>;

namespace detail {

/// The two samples around t no more than max_gap apart, and the fraction; nullopt otherwise.
template <class T>
std::optional<std::pair<std::size_t, double>> bracket_from(
    const std::vector<std::pair<Nanoseconds, T>>& samples,
    typename std::vector<std::pair<Nanoseconds, T>>::const_iterator after, Nanoseconds t,
    Nanoseconds max_gap) {
  if (after == samples.end()) return std::nullopt;
  if (after->first == t) return std::pair{static_cast<std::size_t>(after - samples.begin()), 0.0};
  if (after == samples.begin()) return std::nullopt;
  const auto before = std::prev(after);
  const Nanoseconds span = after->first - before->first;
  if (span > max_gap || span.count() <= 0) return std::nullopt;
  return std::pair{static_cast<std::size_t>(before - samples.begin()),
                   static_cast<double>((t - before->first).count()) / static_cast<double>(span.count())};
}

/// The two samples around t no more than max_gap apart, and the fraction; nullopt otherwise.
template <class T>
std::optional<std::pair<std::size_t, double>> bracket(const std::vector<std::pair<Nanoseconds, T>>& samples,
                                                      Nanoseconds t, Nanoseconds max_gap) {
  return bracket_from(samples,
                      std::lower_bound(samples.begin(), samples.end(), t,
                                       [](const auto& s, Nanoseconds time) { return s.first < time; }),
                      t, max_gap);
}

template <class Scalar>
std::optional<Quaternion<Scalar>> orientation_at(
    const std::vector<std::pair<Nanoseconds, Quaternion<Scalar>>>& s, Nanoseconds t, Nanoseconds max_gap) {
  const auto b = bracket(s, t, max_gap);
  if (!b) return std::nullopt;
  if (b->second == 0.0) return s[b->first].second;
  return slerp(s[b->first].second, s[b->first + 1].second, static_cast<Scalar>(b->second));
}

/// The unit direction at t, linear between the bracketing samples (`b`, from bracket or bracket_from).
template <class Scalar>
std::optional<Eigen::Matrix<Scalar, 3, 1>> direction_in(
    const std::vector<std::pair<Nanoseconds, Eigen::Matrix<Scalar, 3, 1>>>& s,
    const std::optional<std::pair<std::size_t, double>>& b) {
  if (!b) return std::nullopt;
  if (b->second == 0.0) return s[b->first].second;
  const auto f = static_cast<Scalar>(b->second);
  const Eigen::Matrix<Scalar, 3, 1> d = (1 - f) * s[b->first].second + f * s[b->first + 1].second;
  if (!(d.norm() > Scalar(1e-9))) return std::nullopt;
  return d.normalized();
}

template <class Scalar>
std::optional<Eigen::Matrix<Scalar, 3, 1>> direction_at(
    const std::vector<std::pair<Nanoseconds, Eigen::Matrix<Scalar, 3, 1>>>& s, Nanoseconds t,
    Nanoseconds max_gap) {
  return direction_in(s, bracket(s, t, max_gap));
}

template <class Scalar>
Scalar direction_angle(const Eigen::Matrix<Scalar, 3, 1>& a, const Eigen::Matrix<Scalar, 3, 1>& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

/// `estimate` refused for `why`, with `reason` (its measured value and limit).
template <class Scalar>
LatencyEstimate<Scalar> refuse(LatencyEstimate<Scalar> estimate, LatencyRefusal why, std::string reason) {
  estimate.refusal = why;
  estimate.reason = std::move(reason);
  return estimate;
}

/// The refusals both estimators check first: too few paired instants, too
/// little watch motion (`speed` names the speed measured, e.g. "angular").
/// nullopt when neither applies.
template <class Scalar>
std::optional<LatencyEstimate<Scalar>> refuse_pairs_or_motion(const LatencyEstimate<Scalar>& estimate,
                                                              const LatencyOptions<Scalar>& options,
                                                              const std::string& speed) {
  if (estimate.pairs < options.min_pairs)
    return refuse(estimate, LatencyRefusal::too_few_pairs,
                  "Kinect latency: " + std::to_string(estimate.pairs) + " paired instants < minimum " +
                      std::to_string(options.min_pairs));
  if (!(estimate.watch_rms_speed >= options.min_rms_speed))
    return refuse(estimate, LatencyRefusal::too_little_motion,
                  "Kinect latency: watch RMS " + speed + " speed " +
                      std::to_string(estimate.watch_rms_speed) + " rad/s < minimum " +
                      std::to_string(options.min_rms_speed));
  return std::nullopt;
}

}  // namespace detail

/// Estimates the Kinect's delay after the watches from one or more bones (see the file comment).
template <class Scalar>
LatencyEstimate<Scalar> estimate_kinect_latency(const std::vector<LatencyPair<Scalar>>& bones,
                                                const LatencyOptions<Scalar>& options = {}) {
  PRESENTPOSTURES_ASSERT(
      options.grid.count() > 0 && options.scan_step.count() > 0 && options.half_baseline.count() > 0 &&
          options.min_lag <= options.max_lag,
      "estimate_kinect_latency: grid, scan_step, half_baseline > 0 and min_lag <= max_lag");
  const Nanoseconds h = options.half_baseline;
  const Scalar two_h = static_cast<Scalar>(2 * h.count()) * Scalar(1e-9);
  // The Kinect speed on the scan step's grid, per bone, over the span the lags can reach.
  struct Signal {
    std::vector<Scalar> watch;  // s_w at watch_time[i]
    std::vector<Nanoseconds> watch_time;
    Nanoseconds kinect_first{0};
    std::vector<std::optional<Scalar>> kinect;  // s_k every scan_step from kinect_first
  };
  std::vector<Signal> signals;
  Scalar speed_sum2 = 0;
  std::size_t speed_count = 0;
  for (const auto& bone : bones) {
    Signal signal;
    if (bone.watch.size() < 2 || bone.kinect.size() < 2) continue;
    const Nanoseconds begin = std::max(bone.watch.front().first, bone.kinect.front().first - options.min_lag);
    const Nanoseconds end = std::min(bone.watch.back().first, bone.kinect.back().first - options.max_lag);
    for (Nanoseconds t = begin + h; t + h <= end; t += options.grid) {
      const auto a = detail::orientation_at(bone.watch, t - h, options.max_gap);
      const auto b = detail::orientation_at(bone.watch, t + h, options.max_gap);
      if (!a || !b) continue;
      const Scalar s = angular_distance(*a, *b) / two_h;
      signal.watch.push_back(s);
      signal.watch_time.push_back(t);
      speed_sum2 += s * s;
      ++speed_count;
    }
    if (signal.watch.empty()) continue;
    signal.kinect_first = signal.watch_time.front() + options.min_lag;
    const Nanoseconds kinect_last = signal.watch_time.back() + options.max_lag;
    for (Nanoseconds t = signal.kinect_first; t <= kinect_last; t += options.scan_step) {
      const auto a = detail::direction_at(bone.kinect, t - h, options.max_gap);
      const auto b = detail::direction_at(bone.kinect, t + h, options.max_gap);
      signal.kinect.push_back(a && b ? std::optional<Scalar>(detail::direction_angle<Scalar>(*a, *b) / two_h)
                                     : std::nullopt);
    }
    signals.push_back(std::move(signal));
  }
  LatencyEstimate<Scalar> estimate;
  estimate.watch_rms_speed =
      speed_count ? std::sqrt(speed_sum2 / static_cast<Scalar>(speed_count)) : Scalar(0);
  // Pearson correlation at one lag, pooled over the bones.
  const auto correlate = [&](Nanoseconds lag, std::size_t& pairs) -> Scalar {
    double n = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
    for (const auto& signal : signals)
      for (std::size_t i = 0; i < signal.watch.size(); ++i) {
        const std::int64_t k =
            (signal.watch_time[i] + lag - signal.kinect_first).count() / options.scan_step.count();
        if (k < 0 || static_cast<std::size_t>(k) >= signal.kinect.size()) continue;
        const auto& y = signal.kinect[static_cast<std::size_t>(k)];
        if (!y) continue;
        const double x = static_cast<double>(signal.watch[i]), yv = static_cast<double>(*y);
        n += 1;
        sx += x;
        sy += yv;
        sxx += x * x;
        syy += yv * yv;
        sxy += x * yv;
      }
    pairs = static_cast<std::size_t>(n);
    if (n < 2) return Scalar(0);
    const double cov = sxy - sx * sy / n, vx = sxx - sx * sx / n, vy = syy - sy * sy / n;
    return vx > 0 && vy > 0 ? static_cast<Scalar>(cov / std::sqrt(vx * vy)) : Scalar(0);
  };
  std::vector<Scalar> scan;
  std::size_t best = 0, best_pairs = 0;
  for (Nanoseconds lag = options.min_lag; lag <= options.max_lag; lag += options.scan_step) {
    std::size_t pairs = 0;
    scan.push_back(correlate(lag, pairs));
    if (scan.size() == 1 || scan.back() > scan[best]) {
      best = scan.size() - 1;
      best_pairs = pairs;
    }
  }
  estimate.correlation = scan[best];
  estimate.pairs = best_pairs;
  estimate.best_scan_lag = options.min_lag + static_cast<std::int64_t>(best) * options.scan_step;
  if (auto refused = detail::refuse_pairs_or_motion(estimate, options, "angular")) return *refused;
  if (!(estimate.correlation >= options.min_correlation))
    return detail::refuse(estimate, LatencyRefusal::weak_correlation,
                          "Kinect latency: best correlation " + std::to_string(estimate.correlation) +
                              " < minimum " + std::to_string(options.min_correlation));
  if (best == 0 || best + 1 == scan.size())
    return detail::refuse(estimate, LatencyRefusal::at_scan_edge,
                          "Kinect latency: the best lag " +
                              std::to_string(to_milliseconds(estimate.best_scan_lag)) +
                              " ms is at the edge of the scanned range");
  // Sub-step: the vertex of the parabola through the best step and its neighbours.
  const double y0 = scan[best - 1], y1 = scan[best], y2 = scan[best + 1];
  const double curvature = y0 - 2 * y1 + y2;
  const double offset = curvature < 0 ? std::clamp(0.5 * (y0 - y2) / curvature, -0.5, 0.5) : 0.0;
  estimate.delay = estimate.best_scan_lag + Nanoseconds(static_cast<std::int64_t>(std::llround(
                                                offset * static_cast<double>(options.scan_step.count()))));
  return estimate;
}

/// One calibrated watch on one bone: the bone direction the watch gives
/// (world_q_bone * +y, common time) and the Kinect's, each in time order.
template <class Scalar>
struct DirectionPair {
  std::vector<std::pair<Nanoseconds, Eigen::Matrix<Scalar, 3, 1>>> watch;
  std::vector<std::pair<Nanoseconds, Eigen::Matrix<Scalar, 3, 1>>> kinect;
};
using DirectionPaird = DirectionPair<double>;
using DirectionPairf = DirectionPair<float>;

/// The delay from calibrated watches: the lag tau minimising the mean
/// squared angle between the watch's bone direction at t and the Kinect's
/// at t + tau (linear between Kinect frames), scanned, then the parabola's
/// vertex. Sharper than the speed correlation (the cost grows with
/// tau * |d'|, no derivative of the Kinect's noise is taken), but it needs
/// the calibration; a constant calibration error adds to the cost without
/// moving its minimum much. `correlation` reports the contrast instead:
/// 1 - cost(best) / mean cost over the scan.
template <class Scalar>
LatencyEstimate<Scalar> estimate_kinect_latency(const std::vector<DirectionPair<Scalar>>& bones,
                                                const LatencyOptions<Scalar>& options = {}) {
  PRESENTPOSTURES_ASSERT(
      options.grid.count() > 0 && options.scan_step.count() > 0 && options.min_lag <= options.max_lag,
      "estimate_kinect_latency: grid, scan_step > 0 and min_lag <= max_lag");
  LatencyEstimate<Scalar> estimate;
  // Watch instants on the grid (the watch direction there), per bone.
  std::vector<std::vector<std::pair<Nanoseconds, Eigen::Matrix<Scalar, 3, 1>>>> instants(bones.size());
  Scalar speed_sum2 = 0;
  std::size_t speed_count = 0;
  for (std::size_t b = 0; b < bones.size(); ++b) {
    const auto& bone = bones[b];
    if (bone.watch.size() < 2) continue;
    Eigen::Matrix<Scalar, 3, 1> previous = Eigen::Matrix<Scalar, 3, 1>::Zero();
    bool has_previous = false;
    for (Nanoseconds t = bone.watch.front().first; t <= bone.watch.back().first; t += options.grid) {
      const auto d = detail::direction_at(bone.watch, t, options.max_gap);
      if (d && has_previous) {
        const Scalar speed = detail::direction_angle<Scalar>(previous, *d) /
                             (static_cast<Scalar>(options.grid.count()) * Scalar(1e-9));
        speed_sum2 += speed * speed;
        ++speed_count;
      }
      has_previous = d.has_value();
      if (d) {
        previous = *d;
        instants[b].emplace_back(t, *d);
      }
    }
  }
  estimate.watch_rms_speed =
      speed_count ? std::sqrt(speed_sum2 / static_cast<Scalar>(speed_count)) : Scalar(0);
  // The cost at each lag from + l * scan_step (l < lags) over the instants of `use` (all, or
  // those valid at every lag of a range), and the pairs at each. Instants outside, lags inside:
  // the Kinect bracket then moves forward instead of being searched for at every lag (that
  // search was most of a replay's latency estimate); each lag still adds its instants in the
  // same order, so every sum, and the estimate, is the same to the bit.
  const auto costs_at = [&](Nanoseconds from, std::size_t lags,
                            const std::vector<std::vector<std::size_t>>* use,
                            std::vector<std::size_t>& pairs) {
    std::vector<double> sum(lags, 0.0);
    pairs.assign(lags, 0);
    const auto earlier = [](const auto& sample, Nanoseconds time) { return sample.first < time; };
    for (std::size_t b = 0; b < bones.size(); ++b) {
      const auto& kinect = bones[b].kinect;
      const std::size_t count = use ? (*use)[b].size() : instants[b].size();
      for (std::size_t j = 0; j < count; ++j) {
        const std::size_t i = use ? (*use)[b][j] : j;
        const Nanoseconds start = instants[b][i].first + from;
        auto after = std::lower_bound(kinect.begin(), kinect.end(), start, earlier);
        for (std::size_t l = 0; l < lags; ++l) {
          const Nanoseconds t = start + static_cast<std::int64_t>(l) * options.scan_step;
          while (after != kinect.end() && after->first < t) ++after;
          const auto k =
              detail::direction_in(kinect, detail::bracket_from(kinect, after, t, options.max_gap));
          if (!k) continue;
          const double angle =
              static_cast<double>(detail::direction_angle<Scalar>(instants[b][i].second, *k));
          sum[l] += angle * angle;
          ++pairs[l];
        }
      }
    }
    std::vector<double> cost(lags);
    for (std::size_t l = 0; l < lags; ++l)
      cost[l] = pairs[l] ? sum[l] / static_cast<double>(pairs[l]) : std::numeric_limits<double>::infinity();
    return cost;
  };
  const auto lag_count = [&](Nanoseconds from, Nanoseconds to) {
    return static_cast<std::size_t>((to - from) / options.scan_step) + 1;
  };
  // Stage 1: the whole range, each lag over the instants it can pair (where
  // the Kinect tracks the bone in short runs, few instants pair at every lag).
  std::vector<std::size_t> pairs;
  const std::vector<double> cost =
      costs_at(options.min_lag, lag_count(options.min_lag, options.max_lag), nullptr, pairs);
  std::size_t best = 0;
  for (std::size_t l = 1; l < cost.size(); ++l)
    if (cost[l] < cost[best]) best = l;
  double mean_cost = 0;
  std::size_t finite = 0;
  for (const double c : cost)
    if (std::isfinite(c)) {
      mean_cost += c;
      ++finite;
    }
  mean_cost = finite ? mean_cost / static_cast<double>(finite) : 0;
  const Nanoseconds coarse = options.min_lag + static_cast<std::int64_t>(best) * options.scan_step;
  // Stage 2: +-refine_span around it, over the instants valid at every lag there,
  // so that the parabola sees one cost function, not instants entering and leaving.
  const Nanoseconds span = std::chrono::milliseconds(30);
  const Nanoseconds from = std::max(options.min_lag, coarse - span),
                    to = std::min(options.max_lag, coarse + span);
  std::vector<std::vector<std::size_t>> valid(bones.size());
  for (std::size_t b = 0; b < bones.size(); ++b)
    for (std::size_t i = 0; i < instants[b].size(); ++i) {
      bool all = true;
      for (Nanoseconds lag = from; lag <= to && all; lag += std::chrono::milliseconds(10))
        all = detail::direction_at(bones[b].kinect, instants[b][i].first + lag, options.max_gap).has_value();
      if (all && detail::direction_at(bones[b].kinect, instants[b][i].first + to, options.max_gap))
        valid[b].push_back(i);
    }
  const std::vector<double> fine = costs_at(from, lag_count(from, to), &valid, pairs);
  std::size_t fine_best = 0;
  for (std::size_t l = 1; l < fine.size(); ++l)
    if (fine[l] < fine[fine_best]) fine_best = l;
  const std::size_t best_pairs = pairs[fine_best];
  estimate.correlation = mean_cost > 0 && std::isfinite(fine[fine_best])
                             ? static_cast<Scalar>(1 - fine[fine_best] / mean_cost)
                             : Scalar(0);
  estimate.pairs = best_pairs;
  estimate.best_scan_lag = from + static_cast<std::int64_t>(fine_best) * options.scan_step;
  if (auto refused = detail::refuse_pairs_or_motion(estimate, options, "direction")) return *refused;
  if (best == 0 || best + 1 == cost.size() || fine_best == 0 || fine_best + 1 == fine.size())
    return detail::refuse(estimate, LatencyRefusal::at_scan_edge,
                          "Kinect latency: the best lag " +
                              std::to_string(to_milliseconds(estimate.best_scan_lag)) +
                              " ms is at the edge of the scanned range");
  const double y0 = fine[fine_best - 1], y1 = fine[fine_best], y2 = fine[fine_best + 1];
  const double curvature = y0 - 2 * y1 + y2;
  const double offset = curvature > 0 ? std::clamp(0.5 * (y0 - y2) / curvature, -0.5, 0.5) : 0.0;
  estimate.delay = estimate.best_scan_lag + Nanoseconds(static_cast<std::int64_t>(std::llround(
                                                offset * static_cast<double>(options.scan_step.count()))));
  return estimate;
}

}  // namespace presentpostures
