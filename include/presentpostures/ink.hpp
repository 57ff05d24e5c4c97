#pragma once

/// Digital ink from a wrist (or pen) trace and the board placement: which
/// frames the pen touches the board, the strokes it wrote in board
/// coordinates with their times, smoothed without rounding the corners.
///
/// Pen model: the pen tip is the traced point moved by a constant offset
/// along the board normal, towards the board (InkOptions::pen_offset_m). A
/// wrist is a few centimetres in front of the board while its pen touches
/// it (the scripted presenter: 6 cm); estimate_pen_offset() measures the
/// offset from a session (the writing phases are the frames nearest the
/// board where the point moves slowly). Board coordinates of the pen tip are
/// those of the traced point, since the offset is along the normal.
///
/// Pen-down detection, per input point, after a local linear fit of the
/// board-frame position over +-fit_half_window (it smooths the height and
/// gives the velocity): the pen goes down when its height above the board
/// is below down_height_m and its in-plane speed below down_speed; it goes up
/// when the height exceeds up_height_m, or the speed exceeds up_speed, or
/// it moves away from the board faster than lift_speed while above half
/// down_height_m (a lift is seen before the height crosses up_height_m;
/// hysteresis: down < up for height and speed). Pen-up runs shorter than min_up are
/// bridged; strokes shorter than min_stroke are dropped (counted).
///
/// Streaming: InkRecognizer::push() one point per frame in time order; it
/// returns the strokes that completed. The decision for a point needs the
/// points up to fit_half_window after it, so a stroke completes about
/// fit_half_window + min_up after the pen lifts. recognize_ink() is the
/// batch convenience.
///
/// Smoothing (per finished stroke, smooth_stroke): corners are found where
/// the direction turns by more than corner_angle_deg between the chords
/// corner_scale_m before and after a point (local maxima only); the points
/// between two corners are averaged with a Gaussian of arc-length sigma
/// smoothing_sigma_m whose window does not cross a corner, and the corners
/// themselves stay where they are.

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <deque>
#include <optional>
#include <presentpostures/error.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/time.hpp>
#include <vector>

namespace presentpostures {

template <class Scalar>
struct InkOptions {
  Scalar pen_offset_m = Scalar(0.06);    ///< pen tip to traced point along the board normal
  Scalar down_height_m = Scalar(0.025);  ///< pen tip height below which the pen may go down
  Scalar up_height_m = Scalar(0.04);     ///< pen tip height above which the pen goes up
  Scalar down_speed = Scalar(0.6);       ///< m/s in the board plane below which the pen may go down
  Scalar up_speed = Scalar(0.9);         ///< m/s above which the pen goes up
  Scalar lift_speed = Scalar(0.15);      ///< m/s away from the board above which a pen off the board goes up
  Nanoseconds fit_half_window = std::chrono::milliseconds(60);  ///< local linear fit, each side
  Nanoseconds min_up = std::chrono::milliseconds(120);          ///< shorter pen-up runs are bridged
  Nanoseconds min_stroke = std::chrono::milliseconds(200);      ///< shorter strokes are dropped
  Nanoseconds max_gap = std::chrono::milliseconds(250);         ///< a longer gap between points ends a stroke
  Scalar corner_scale_m = Scalar(0.03);                         ///< chord length for the turning angle
  Scalar corner_angle_deg = Scalar(50);                         ///< turning above this is a corner
  Scalar smoothing_sigma_m = Scalar(0.008);                     ///< Gaussian sigma in arc length
};

using InkOptionsd = InkOptions<double>;
using InkOptionsf = InkOptions<float>;

template <class Scalar>
struct InkPoint {
  Nanoseconds time{0};
  Point2<Scalar> board = Point2<Scalar>::Zero();  ///< board coordinates, metres
};

template <class Scalar>
struct InkStroke {
  std::vector<InkPoint<Scalar>> points;  ///< smoothed, in time order (at least 2)
  Nanoseconds begin() const { return points.front().time; }
  Nanoseconds end() const { return points.back().time; }
};

using InkStroked = InkStroke<double>;
using InkStrokef = InkStroke<float>;

/// What the recognizer did with its input, for reports.
struct InkStatistics {
  std::size_t points = 0;         ///< points pushed with a position
  std::size_t missing = 0;        ///< points pushed without one
  std::size_t down_points = 0;    ///< points in emitted strokes
  std::size_t strokes = 0;        ///< strokes emitted
  std::size_t short_strokes = 0;  ///< strokes dropped as shorter than min_stroke
  std::size_t gaps = 0;           ///< strokes ended by a gap longer than max_gap
};

namespace detail {

/// Indices of the corners of a polyline (see the file comment), in order.
template <class Scalar>
std::vector<std::size_t> ink_corners(const std::vector<Point2<Scalar>>& p, const std::vector<double>& arc,
                                     double scale, double angle_rad) {
  const std::size_t n = p.size();
  std::vector<double> turn(n, 0);
  std::size_t back = 0, ahead = 0;
  for (std::size_t i = 0; i < n; ++i) {
    while (back + 1 < i && arc[i] - arc[back + 1] >= scale) ++back;
    ahead = std::max(ahead, i);
    while (ahead < n && arc[ahead] - arc[i] < scale) ++ahead;
    if (ahead >= n || arc[i] - arc[back] < scale) continue;
    const Eigen::Vector2d before = (p[i] - p[back]).template cast<double>();
    const Eigen::Vector2d after = (p[ahead] - p[i]).template cast<double>();
    if (!(before.norm() > 0) || !(after.norm() > 0)) continue;
    const double c = std::clamp(before.dot(after) / (before.norm() * after.norm()), -1.0, 1.0);
    turn[i] = std::acos(c);
  }
  std::vector<std::size_t> corners;
  for (std::size_t i = 0; i < n; ++i) {
    if (turn[i] <= angle_rad) continue;
    // A local maximum within the scale (ties: the first).
    bool maximum = true;
    for (std::size_t j = i; j-- > 0 && arc[i] - arc[j] < scale;)
      if (turn[j] >= turn[i]) maximum = false;
    for (std::size_t j = i + 1; j < n && arc[j] - arc[i] < scale; ++j)
      if (turn[j] > turn[i]) maximum = false;
    if (maximum) corners.push_back(i);
  }
  return corners;
}

}  // namespace detail

/// Smooths a stroke keeping its corners (file comment). Times are kept.
template <class Scalar>
InkStroke<Scalar> smooth_stroke(const InkStroke<Scalar>& stroke, const InkOptions<Scalar>& options = {}) {
  const std::size_t n = stroke.points.size();
  if (n < 3 || !(options.smoothing_sigma_m > 0)) return stroke;
  std::vector<Point2<Scalar>> p(n);
  std::vector<double> arc(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    p[i] = stroke.points[i].board;
    if (i > 0) arc[i] = arc[i - 1] + (p[i] - p[i - 1]).template cast<double>().norm();
  }
  std::vector<std::size_t> breaks{0};
  for (const std::size_t c : detail::ink_corners(p, arc, static_cast<double>(options.corner_scale_m),
                                                 to_radians(static_cast<double>(options.corner_angle_deg))))
    if (c > breaks.back()) breaks.push_back(c);
  if (breaks.back() != n - 1) breaks.push_back(n - 1);
  const double sigma = static_cast<double>(options.smoothing_sigma_m);
  InkStroke<Scalar> out = stroke;
  for (std::size_t b = 0; b + 1 < breaks.size(); ++b) {
    const std::size_t first = breaks[b], last = breaks[b + 1];
    for (std::size_t i = first + 1; i < last; ++i) {
      // Window of 3 sigma each side, but never past the segment's ends; symmetric in
      // arc length so that the end points pull nothing towards them.
      const double reach = std::min({3 * sigma, arc[i] - arc[first], arc[last] - arc[i]});
      Eigen::Vector2d sum = Eigen::Vector2d::Zero();
      double weight = 0;
      for (std::size_t j = i; j-- > first && arc[i] - arc[j] <= reach;) {
        const double d = (arc[i] - arc[j]) / sigma, w = std::exp(-0.5 * d * d);
        sum += w * p[j].template cast<double>();
        weight += w;
      }
      for (std::size_t j = i; j <= last && arc[j] - arc[i] <= reach; ++j) {
        const double d = (arc[j] - arc[i]) / sigma, w = std::exp(-0.5 * d * d);
        sum += w * p[j].template cast<double>();
        weight += w;
      }
      out.points[i].board = (sum / weight).template cast<Scalar>();
    }
  }
  return out;
}

/// Streaming pen-down detection and stroke segmentation (file comment).
template <class Scalar>
class InkRecognizer {
 public:
  /// Precondition: the options' thresholds are finite with down < up, windows positive.
  InkRecognizer(const BoardPlacement<Scalar>& placement, const InkOptions<Scalar>& options = {})
      : placement_(placement), options_(options) {
    PRESENTPOSTURES_ASSERT(
        options.down_height_m < options.up_height_m && options.down_speed < options.up_speed,
        "InkOptions: down thresholds below up thresholds");
    PRESENTPOSTURES_ASSERT(options.fit_half_window.count() > 0 && options.max_gap.count() > 0,
                           "InkOptions: positive windows");
  }

  /// One frame: its time (increasing) and the traced point in the world, or
  /// nullopt when the frame has none. Returns the strokes that completed.
  std::vector<InkStroke<Scalar>> push(Nanoseconds time, const std::optional<Point3<Scalar>>& world_point) {
    PRESENTPOSTURES_ASSERT(!last_time_ || time > *last_time_, "InkRecognizer::push: times must increase");
    last_time_ = time;
    std::vector<InkStroke<Scalar>> done;
    if (!world_point || !world_point->allFinite()) {
      ++statistics_.missing;
      return done;
    }
    ++statistics_.points;
    if (!window_.empty() && time - window_.back().time > options_.max_gap) {
      drain(done);
      if (in_stroke_) ++statistics_.gaps;
      close(done);
      window_.clear();
      next_ = 0;
    }
    const Point3<Scalar> local =
        placement_.world_q_board.conjugate() * (*world_point - placement_.world_p_board);
    window_.push_back({time, local.template cast<double>()});
    while (next_ < window_.size() && window_[next_].time + options_.fit_half_window <= time)
      decide(next_++, done);
    // Keep the decided points within a half window of the next point to decide.
    const Nanoseconds reference = next_ < window_.size() ? window_[next_].time : window_.back().time;
    while (next_ > 0 && window_.front().time + options_.fit_half_window < reference) {
      window_.pop_front();
      --next_;
    }
    return done;
  }

  /// End of input: decides the remaining points and returns the last strokes.
  std::vector<InkStroke<Scalar>> finish() {
    std::vector<InkStroke<Scalar>> done;
    drain(done);
    close(done);
    window_.clear();
    next_ = 0;
    return done;
  }

  /// Whether the pen is down at the newest decided point.
  bool pen_down() const { return down_; }
  const InkStatistics& statistics() const { return statistics_; }
  const InkOptions<Scalar>& options() const { return options_; }

 private:
  struct Sample {
    Nanoseconds time;
    Eigen::Vector3d board;  ///< board frame: x, y on the board, z height of the traced point
  };

  void drain(std::vector<InkStroke<Scalar>>& done) {
    while (next_ < window_.size()) decide(next_++, done);
  }

  /// Local linear fit around window_[i]: position at its time and velocity.
  void fit(std::size_t i, Eigen::Vector3d& position, Eigen::Vector3d& velocity) const {
    const Nanoseconds t0 = window_[i].time;
    double s0 = 0, s1 = 0, s2 = 0;
    Eigen::Vector3d m0 = Eigen::Vector3d::Zero(), m1 = Eigen::Vector3d::Zero();
    for (const Sample& s : window_) {
      const Nanoseconds d = s.time - t0;
      if (d < -options_.fit_half_window || d > options_.fit_half_window) continue;
      const double x = static_cast<double>(d.count()) * 1e-9;
      s0 += 1;
      s1 += x;
      s2 += x * x;
      m0 += s.board;
      m1 += x * s.board;
    }
    const double det = s0 * s2 - s1 * s1;
    if (s0 < 3 || !(det > 1e-12 * s0 * s2)) {
      position = m0 / s0;
      velocity = Eigen::Vector3d::Zero();
      return;
    }
    velocity = (s0 * m1 - s1 * m0) / det;
    position = (m0 - s1 * velocity) / s0;
  }

  void decide(std::size_t i, std::vector<InkStroke<Scalar>>& done) {
    Eigen::Vector3d position, velocity;
    fit(i, position, velocity);
    const double height = position.z() - static_cast<double>(options_.pen_offset_m);
    const double speed = velocity.head<2>().norm();
    if (down_)
      down_ = !(height > static_cast<double>(options_.up_height_m) ||
                speed > static_cast<double>(options_.up_speed) ||
                (velocity.z() > static_cast<double>(options_.lift_speed) &&
                 height > static_cast<double>(options_.down_height_m) / 2));
    else
      down_ = height < static_cast<double>(options_.down_height_m) &&
              speed < static_cast<double>(options_.down_speed);
    const InkPoint<Scalar> point{window_[i].time, position.head<2>().cast<Scalar>()};
    if (down_) {
      if (!in_stroke_) {
        in_stroke_ = true;
        current_.points.clear();
      }
      for (const auto& p : pending_up_) current_.points.push_back(p);
      pending_up_.clear();
      current_.points.push_back(point);
      return;
    }
    if (!in_stroke_) return;
    pending_up_.push_back(point);
    if (point.time - pending_up_.front().time >= options_.min_up) close(done);
  }

  void close(std::vector<InkStroke<Scalar>>& done) {
    pending_up_.clear();
    if (!in_stroke_) return;
    in_stroke_ = false;
    down_ = false;
    if (current_.points.size() < 2 || current_.end() - current_.begin() < options_.min_stroke) {
      ++statistics_.short_strokes;
      return;
    }
    statistics_.down_points += current_.points.size();
    ++statistics_.strokes;
    done.push_back(smooth_stroke(current_, options_));
  }

  BoardPlacement<Scalar> placement_;
  InkOptions<Scalar> options_;
  std::deque<Sample> window_;
  std::size_t next_ = 0;  ///< first point of window_ not decided yet
  std::optional<Nanoseconds> last_time_;
  bool down_ = false, in_stroke_ = false;
  InkStroke<Scalar> current_;
  std::vector<InkPoint<Scalar>> pending_up_;
  InkStatistics statistics_;
};

/// The pen offset of a session (see the file comment): the median height
/// above the board of the points within max_height_m of it whose in-plane
/// speed (between consecutive points at most max_gap apart) is below
/// max_speed. nullopt with fewer than min_points such points.
template <class Scalar>
std::optional<Scalar> estimate_pen_offset(const std::vector<Nanoseconds>& times,
                                          const std::vector<std::optional<Point3<Scalar>>>& world_points,
                                          const BoardPlacement<Scalar>& placement,
                                          Scalar max_height_m = Scalar(0.2), Scalar max_speed = Scalar(0.6),
                                          std::size_t min_points = 30,
                                          Nanoseconds max_gap = std::chrono::milliseconds(100)) {
  PRESENTPOSTURES_ASSERT(times.size() == world_points.size(), "estimate_pen_offset: one time per point");
  std::vector<double> heights;
  for (std::size_t i = 1; i < times.size(); ++i) {
    const auto& a = world_points[i - 1];
    const auto& b = world_points[i];
    if (!a || !b || !a->allFinite() || !b->allFinite()) continue;
    const Nanoseconds dt = times[i] - times[i - 1];
    if (dt.count() <= 0 || dt > max_gap) continue;
    const Point2<Scalar> step = placement.board_from_world(*b) - placement.board_from_world(*a);
    const double speed = step.template cast<double>().norm() / (static_cast<double>(dt.count()) * 1e-9);
    const double height = static_cast<double>(placement.height_above_board(*b));
    if (speed < static_cast<double>(max_speed) && height >= 0 && height <= static_cast<double>(max_height_m))
      heights.push_back(height);
  }
  if (heights.size() < std::max<std::size_t>(min_points, 1)) return std::nullopt;
  const auto middle = heights.begin() + static_cast<std::ptrdiff_t>(heights.size() / 2);
  std::nth_element(heights.begin(), middle, heights.end());
  return static_cast<Scalar>(*middle);
}

/// Batch convenience: every point through an InkRecognizer.
template <class Scalar>
std::vector<InkStroke<Scalar>> recognize_ink(const std::vector<Nanoseconds>& times,
                                             const std::vector<std::optional<Point3<Scalar>>>& world_points,
                                             const BoardPlacement<Scalar>& placement,
                                             const InkOptions<Scalar>& options = {},
                                             InkStatistics* statistics = nullptr) {
  PRESENTPOSTURES_ASSERT(times.size() == world_points.size(), "recognize_ink: one time per point");
  InkRecognizer<Scalar> recognizer(placement, options);
  std::vector<InkStroke<Scalar>> strokes;
  for (std::size_t i = 0; i < times.size(); ++i)
    for (auto& s : recognizer.push(times[i], world_points[i])) strokes.push_back(std::move(s));
  for (auto& s : recognizer.finish()) strokes.push_back(std::move(s));
  if (statistics) *statistics = recognizer.statistics();
  return strokes;
}

}  // namespace presentpostures
