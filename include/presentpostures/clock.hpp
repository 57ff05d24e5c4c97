#pragma once

/// Sensor clocks onto the common time scale: paper eq. (3) and a skew-aware
/// one-way model, with restart/wrap segmentation and per-sensor diagnostics.
///
/// A packet n carries the sensor's timestamp t_timestamp,n and is received at
/// host time t_receive,n. Its delay d_n = t_receive,n - t_timestamp,n is the
/// true offset between the clocks plus a non-negative network delay.
///
/// - Eq. (3): t_start = min_n d_n, so eq. (4) puts packet n at
///   t_start + t_timestamp,n (StartTimeEstimator; ClockModel::offset).
/// - Skew (beyond the paper): sensor clocks run fast or slow by tens of ppm,
///   which makes d_n drift linearly. The points (t_timestamp, d) lie on or
///   above the line offset + skew * t_timestamp (a packet can only be late),
///   so we fit the supporting line of their lower convex hull that maximises
///   the line at the mean timestamp: the linear programme of Moon, Skelly and
///   Towsley ("Estimation and removal of clock skew from network delay
///   measurements", INFOCOM 1999), which minimises the summed delay above
///   the line. Common time is then offset + t_timestamp * (1 + skew)
///   (ClockModel::skew). Online: the hull grows by Andrew's monotone chain,
///   O(1) amortised per in-order packet; a reordered packet is inserted in
///   O(h), h the hull size (tens of points: the hull of noisy samples of a
///   line is small). Reading the fit (to_common) is a binary search over
///   the hull, O(log h); segment() diagnostics are O(h).
/// - Segments: a timestamp that jumps backwards by more than reorder_window
///   is a device restart (or, with wrap_period set, a wrap of the sensor's
///   counter, e.g. uint32 milliseconds) and opens a new segment with its own
///   fit. A smaller step backwards is reordering: counted, and still used
///   (a late packet is as good a bound as any). A timestamp equal to one of
///   the last 64 of its segment is a duplicate: counted, not used.
///   Limitation: a packet of an old segment that arrives after the restart
///   was detected is taken as part of the new one.
///
/// All times are integer nanoseconds; the skew is a dimensionless rate and
/// the only floating-point quantity (evaluated in long double).

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <presentpostures/detail/int128.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/time.hpp>
#include <vector>

namespace presentpostures {

// ---------------------------------------------------------------------------
// Eq. (3)

/// Eq. (3): t_start = min(t_receive - t_timestamp), streaming, O(1) per packet.
class StartTimeEstimator {
 public:
  void add(Nanoseconds receive, Nanoseconds timestamp) {
    const Nanoseconds delay = receive - timestamp;
    if (!start_ || delay < *start_) start_ = delay;
    ++packets_;
  }
  /// The estimate so far; nullopt before the first packet.
  std::optional<Nanoseconds> start() const { return start_; }
  std::size_t packets() const { return packets_; }
  /// Eq. (4): t_data = t_start + t_timestamp. Precondition: a packet was added.
  Nanoseconds common_time(Nanoseconds timestamp) const {
    PRESENTPOSTURES_ASSERT(start_.has_value(), "StartTimeEstimator::common_time before any packet");
    return *start_ + timestamp;
  }

 private:
  std::optional<Nanoseconds> start_;
  std::size_t packets_ = 0;
};

/// One received packet: host receive time and the sensor's own timestamp.
struct ClockPacket {
  Nanoseconds receive;
  Nanoseconds timestamp;
};

/// Eq. (3) over a range of ClockPacket, with the very same code as online.
template <class PacketRange>
std::optional<Nanoseconds> estimate_start_time(const PacketRange& packets) {
  StartTimeEstimator estimator;
  for (const ClockPacket& packet : packets) estimator.add(packet.receive, packet.timestamp);
  return estimator.start();
}

// ---------------------------------------------------------------------------
// The skew-aware estimator

enum class ClockModel {
  offset,  ///< eq. (3)/(4): common = t_start + timestamp, per segment
  skew,    ///< common = offset + timestamp * (1 + skew), per segment
};

struct ClockOptions {
  /// A timestamp at most this much behind the segment's latest is reordering;
  /// further back is a restart (or a wrap).
  Nanoseconds reorder_window = std::chrono::seconds(1);
  /// Period of the sensor's timestamp counter, e.g. 2^32 ms for uint32
  /// milliseconds (wrap_period_uint32_ms()). nullopt: the counter never wraps.
  std::optional<Nanoseconds> wrap_period;
  /// The skew is only fitted once a segment's timestamps span this much;
  /// before that the skew model is the offset model (skew 0).
  Nanoseconds min_skew_span = std::chrono::seconds(2);
  /// |skew| above this (ppm) is flagged: usually a unit mix-up, not a clock.
  double implausible_skew_ppm = 1000.0;
};

/// 2^32 milliseconds, the wrap period of a uint32 millisecond counter.
inline Nanoseconds wrap_period_uint32_ms() { return std::chrono::milliseconds(std::int64_t(1) << 32); }

enum class PacketKind : std::uint8_t {
  first,      ///< the first packet: opens segment 0
  in_order,   ///< a later timestamp than any before in its segment
  reordered,  ///< slightly earlier than the latest: counted, used
  duplicate,  ///< a timestamp seen just before: counted, not used
  restart,    ///< a big jump backwards: opens a new segment
  wrap,       ///< the counter wrapped (wrap_period): opens a new segment
};

inline const char* to_string(PacketKind kind) {
  switch (kind) {
    case PacketKind::first: return "first";
    case PacketKind::in_order: return "in_order";
    case PacketKind::reordered: return "reordered";
    case PacketKind::duplicate: return "duplicate";
    case PacketKind::restart: return "restart";
    case PacketKind::wrap: return "wrap";
  }
  return "unknown";
}

/// What add() did with a packet.
struct PacketResult {
  PacketKind kind = PacketKind::first;
  std::size_t segment = 0;  ///< the segment the packet belongs to
  bool used = false;        ///< entered eq. (3) and the fit (false for duplicates)
};

/// common = offset + timestamp * (1 + skew). The skew is the slope of the
/// delay over sensor time: a sensor clock that runs fast by r has
/// skew = 1 / (1 + r) - 1, about -r.
struct ClockLine {
  Nanoseconds offset{};
  double skew = 0;  ///< dimensionless (1e-6 = 1 ppm)
  double skew_ppm() const { return skew * 1e6; }
};

/// Everything known about one segment.
struct ClockSegment {
  std::size_t first_packet = 0;  ///< index (0-based, arrival order) of the packet that opened it
  PacketKind opened_by = PacketKind::first;
  std::size_t packets = 0;  ///< packets of this segment, duplicates included
  std::size_t used = 0;     ///< packets in the fit
  std::size_t reordered = 0;
  std::size_t duplicates = 0;
  Nanoseconds first_timestamp{}, latest_timestamp{};
  Nanoseconds start_time{};  ///< eq. (3) over the segment: the offset model
  ClockLine line;            ///< the skew model (skew 0 until min_skew_span)
  bool skew_fitted = false;  ///< the span reached min_skew_span and the hull has an edge
  /// Envelope width: the largest delay above the skew model's line (the
  /// spread of network delays once the drift is removed).
  Nanoseconds envelope_width{};
  bool implausible_skew = false;
};

/// Totals over a sensor's segments.
struct ClockDiagnostics {
  std::size_t packets = 0;
  std::size_t segments = 0;
  std::size_t restarts = 0;
  std::size_t wraps = 0;
  std::size_t reordered = 0;
  std::size_t duplicates = 0;
  bool implausible_skew = false;
};

namespace detail {
using clock_int128 = Int128;

struct HullPoint {
  std::int64_t x, y;  // relative to the segment origin, ns
};

/// z-component of (a - o) x (b - o), exact.
inline clock_int128 cross(const HullPoint& o, const HullPoint& a, const HullPoint& b) {
  return clock_int128(a.x - o.x) * (b.y - o.y) - clock_int128(a.y - o.y) * (b.x - o.x);
}

/// The lower convex hull of points sorted by x (upper hull: pass negated y).
class LowerHull {
 public:
  void add(HullPoint p) {
    if (points_.empty() || p.x > points_.back().x) {  // in order: monotone chain
      while (points_.size() >= 2 && cross(points_[points_.size() - 2], points_.back(), p) <= 0)
        points_.pop_back();
      points_.push_back(p);
      return;
    }
    auto it = std::lower_bound(points_.begin(), points_.end(), p.x,
                               [](const HullPoint& q, std::int64_t x) { return q.x < x; });
    auto pos = static_cast<std::size_t>(it - points_.begin());
    if (it != points_.end() && it->x == p.x) {
      if (it->y <= p.y) return;
      points_.erase(it);
    } else if (pos > 0 && pos < points_.size() && cross(points_[pos - 1], points_[pos], p) >= 0) {
      return;  // on or above the hull
    }
    points_.insert(points_.begin() + static_cast<std::ptrdiff_t>(pos), p);
    while (pos >= 2 && cross(points_[pos - 2], points_[pos - 1], points_[pos]) <= 0) {
      points_.erase(points_.begin() + static_cast<std::ptrdiff_t>(pos - 1));
      --pos;
    }
    while (pos + 2 < points_.size() && cross(points_[pos], points_[pos + 1], points_[pos + 2]) <= 0)
      points_.erase(points_.begin() + static_cast<std::ptrdiff_t>(pos + 1));
  }
  const std::vector<HullPoint>& points() const { return points_; }

 private:
  std::vector<HullPoint> points_;
};
}  // namespace detail

/// One sensor's clock: feed packets in arrival order with add(), map sensor
/// timestamps to common time with to_common(). Results are the same whether
/// packets are added live or replayed from a file (estimate_clock()).
class ClockEstimator {
 public:
  explicit ClockEstimator(ClockOptions options = {}) : options_(options) {
    PRESENTPOSTURES_ASSERT(options.reorder_window.count() >= 0, "reorder_window must not be negative");
    PRESENTPOSTURES_ASSERT(!options.wrap_period || options.wrap_period->count() > 0,
                           "wrap_period must be positive");
  }

  PacketResult add(Nanoseconds receive, Nanoseconds timestamp) {
    const std::size_t index = packets_++;
    PacketResult result;
    if (segments_.empty()) {
      open_segment(index, PacketKind::first, timestamp);
      result.kind = PacketKind::first;
    } else {
      State& state = segments_.back();
      const Nanoseconds latest = state.info.latest_timestamp;
      if (timestamp > latest) {
        result.kind = PacketKind::in_order;
      } else if (state.seen_recently(timestamp)) {
        result.kind = PacketKind::duplicate;
      } else if (timestamp >= latest - options_.reorder_window) {
        result.kind = PacketKind::reordered;
      } else {
        result.kind = is_wrap(timestamp, latest) ? PacketKind::wrap : PacketKind::restart;
        open_segment(index, result.kind, timestamp);
      }
    }
    result.segment = segments_.size() - 1;
    State& state = segments_.back();
    ++state.info.packets;
    if (result.kind == PacketKind::duplicate) {
      ++state.info.duplicates;
      return result;
    }
    if (result.kind == PacketKind::reordered) ++state.info.reordered;
    result.used = true;
    state.use(receive, timestamp);
    return result;
  }

  /// Common time of a timestamp of segment `segment` under `model`, with the
  /// segment's fit so far.
  Nanoseconds to_common(std::size_t segment, Nanoseconds timestamp,
                        ClockModel model = ClockModel::skew) const {
    PRESENTPOSTURES_ASSERT(segment < segments_.size(), "ClockEstimator::to_common: no such segment");
    const ClockSegment& info = segments_[segment].info;
    if (model == ClockModel::offset) return info.start_time + timestamp;
    return segments_[segment].map(timestamp, options_);
  }

  /// Common time of a timestamp of the latest segment; nullopt before any packet.
  std::optional<Nanoseconds> to_common(Nanoseconds timestamp, ClockModel model = ClockModel::skew) const {
    if (segments_.empty()) return std::nullopt;
    return to_common(segments_.size() - 1, timestamp, model);
  }

  /// Eq. (3) over the first segment; nullopt before any packet.
  std::optional<Nanoseconds> start_time() const {
    if (segments_.empty()) return std::nullopt;
    return segments_.front().info.start_time;
  }

  std::size_t segment_count() const { return segments_.size(); }
  /// The segment's parameters and diagnostics with the fit so far, O(h).
  ClockSegment segment(std::size_t i) const {
    PRESENTPOSTURES_ASSERT(i < segments_.size(), "ClockEstimator::segment: no such segment");
    return segments_[i].summary(options_);
  }

  ClockDiagnostics diagnostics() const {
    ClockDiagnostics d;
    d.packets = packets_;
    d.segments = segments_.size();
    for (const State& state : segments_) {
      d.restarts += state.info.opened_by == PacketKind::restart;
      d.wraps += state.info.opened_by == PacketKind::wrap;
      d.reordered += state.info.reordered;
      d.duplicates += state.info.duplicates;
      d.implausible_skew = d.implausible_skew || state.summary(options_).implausible_skew;
    }
    return d;
  }

  const ClockOptions& options() const { return options_; }

 private:
  struct State {
    ClockSegment info;
    std::int64_t origin_x = 0;  // first timestamp, ns
    std::int64_t origin_y = 0;  // first delay, ns
    detail::LowerHull lower;    // of (x, y)
    detail::LowerHull upper;    // of (x, -y)
    detail::clock_int128 sum_x = 0;
    std::int64_t min_x = 0, max_x = 0;
    std::array<std::int64_t, 64> recent{};
    std::size_t recent_count = 0;

    bool seen_recently(Nanoseconds timestamp) const {
      const std::size_t n = std::min(recent_count, recent.size());
      for (std::size_t i = 0; i < n; ++i)
        if (recent[i] == timestamp.count()) return true;
      return false;
    }

    void use(Nanoseconds receive, Nanoseconds timestamp) {
      recent[recent_count++ % recent.size()] = timestamp.count();
      const Nanoseconds delay = receive - timestamp;
      if (info.used == 0) {
        origin_x = timestamp.count();
        origin_y = delay.count();
        info.first_timestamp = info.latest_timestamp = timestamp;
        info.start_time = delay;
        min_x = max_x = 0;
      }
      ++info.used;
      info.latest_timestamp = std::max(info.latest_timestamp, timestamp);
      info.start_time = std::min(info.start_time, delay);
      const detail::HullPoint p{timestamp.count() - origin_x, delay.count() - origin_y};
      lower.add(p);
      upper.add({p.x, -p.y});
      sum_x += p.x;
      min_x = std::min(min_x, p.x);
      max_x = std::max(max_x, p.x);
    }

    /// The line y = y0 + slope * (x - x0), relative coordinates.
    struct Fit {
      std::int64_t x0 = 0, y0 = 0;
      long double slope = 0;
      bool skew_fitted = false;
    };

    /// The supporting line of the lower hull at the mean timestamp, O(log h).
    Fit fit(const ClockOptions& options) const {
      const auto& hull = lower.points();
      Fit f;
      f.skew_fitted = hull.size() >= 2 && max_x - min_x >= options.min_skew_span.count();
      if (!f.skew_fitted) {
        f.y0 = info.start_time.count() - origin_y;
      } else {
        const long double mean_x = static_cast<long double>(sum_x) / static_cast<long double>(info.used);
        auto it = std::upper_bound(
            hull.begin(), hull.end(), mean_x,
            [](long double x, const detail::HullPoint& q) { return x < static_cast<long double>(q.x); });
        std::size_t right = static_cast<std::size_t>(it - hull.begin());
        right = std::clamp<std::size_t>(right, 1, hull.size() - 1);
        const detail::HullPoint& a = hull[right - 1];
        const detail::HullPoint& b = hull[right];
        f.x0 = a.x;
        f.y0 = a.y;
        f.slope = static_cast<long double>(b.y - a.y) / static_cast<long double>(b.x - a.x);
      }
      return f;
    }

    /// The counters plus the fit and its diagnostics, O(h).
    ClockSegment summary(const ClockOptions& options) const {
      ClockSegment out = info;
      const Fit f = fit(options);
      // common = ts + origin_y + y0 + slope * (ts - origin_x - x0)
      //        = [origin_y + y0 - slope * (origin_x + x0)] + ts * (1 + slope)
      const long double offset =
          static_cast<long double>(origin_y + f.y0) - f.slope * static_cast<long double>(origin_x + f.x0);
      out.line.offset = Nanoseconds(std::llround(offset));
      out.line.skew = static_cast<double>(f.slope);
      out.skew_fitted = f.skew_fitted;
      out.implausible_skew = std::abs(out.line.skew_ppm()) > options.implausible_skew_ppm;
      // Largest delay above the line: attained at a vertex of the upper hull.
      long double width = 0;
      for (const detail::HullPoint& q : upper.points())
        width = std::max(
            width, static_cast<long double>(-q.y - f.y0) - f.slope * static_cast<long double>(q.x - f.x0));
      out.envelope_width = Nanoseconds(std::llround(width));
      return out;
    }

    Nanoseconds map(Nanoseconds timestamp, const ClockOptions& options) const {
      const Fit f = fit(options);
      const long double delay = static_cast<long double>(f.y0) +
                                f.slope * static_cast<long double>(timestamp.count() - origin_x - f.x0);
      return timestamp + Nanoseconds(origin_y + std::llround(delay));
    }
  };

  bool is_wrap(Nanoseconds timestamp, Nanoseconds latest) const {
    if (!options_.wrap_period) return false;
    const Nanoseconds unwrapped = timestamp + *options_.wrap_period;
    return unwrapped >= latest - options_.reorder_window && unwrapped - latest <= *options_.wrap_period / 2;
  }

  void open_segment(std::size_t index, PacketKind kind, Nanoseconds timestamp) {
    State state;
    state.info.first_packet = index;
    state.info.opened_by = kind;
    state.info.first_timestamp = state.info.latest_timestamp = timestamp;
    segments_.push_back(std::move(state));
  }

  ClockOptions options_;
  std::vector<State> segments_;
  std::size_t packets_ = 0;
};

/// The estimator after all of `packets` (a range of ClockPacket, arrival
/// order): exactly what the online estimator ends with.
template <class PacketRange>
ClockEstimator estimate_clock(const PacketRange& packets, ClockOptions options = {}) {
  ClockEstimator estimator(options);
  for (const ClockPacket& packet : packets) estimator.add(packet.receive, packet.timestamp);
  return estimator;
}

}  // namespace presentpostures
