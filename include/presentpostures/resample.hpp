#pragma once

/// Fixed-frame resampling, paper eqs. (4)-(6).
///
/// - Eq. (4), t_data,n = t_start + t_timestamp,n, is clock.hpp's job: the
///   times handed to this header are already on the common time scale.
/// - Eq. (5), t_k = t_start_recording + k * t_frame: FrameGrid, exact integer
///   nanoseconds. The frame time may be a rational number of nanoseconds
///   (1e9/30 for 30 Hz); t_k = start + floor(k * numerator / denominator) is
///   evaluated exactly, never by accumulating a rounded step.
/// - Eq. (6), q_k = slerp(q_{n-1}, q_n, (t_k - t_{n-1}) / (t_n - t_{n-1}))
///   with t_{n-1} <= t_k < t_n: per channel, shortest path, every sample put
///   on its predecessor's hemisphere when it is added, computed by the
///   branch-free SIMD kernel in detail/slerp_kernel.hpp (within 1e-12 rad of
///   exact slerp for double, 2e-6 rad for float; tests/test_resample.cpp),
///   in the version for the CPU's instruction set chosen at run time
///   (kernel.hpp, docs/kernels.md).
///
/// Edges, stated once for every entry point:
/// - A frame exactly at a sample time is that sample (bit for bit). Frames
///   after a channel's last sample are FrameStatus::after_last, frames
///   before its first sample before_first: nothing is ever extrapolated.
/// - Gap policy: by default every interval is interpolated, however long (the
///   paper's behaviour). With GapPolicy::max_gap set, a frame whose bracketing
///   samples are more than max_gap apart is FrameStatus::gap, unless it falls
///   exactly on a sample time.
/// - Frames that are not valid carry a NaN quaternion.
/// - Output frames are unit and, per channel, on the hemisphere of the
///   channel's previous valid output frame.
///
/// Streaming (StreamingResampler) and batch (resample, resample_channel)
/// give bit-identical frames.

#include <Eigen/Core>
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <limits>
#include <numeric>
#include <optional>
#include <presentpostures/detail/int128.hpp>
#include <presentpostures/detail/slerp_dispatch.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/time.hpp>
#include <vector>

namespace presentpostures {

namespace detail {
using int128 = Int128;

inline std::int64_t floor_div(int128 numerator, std::int64_t denominator) {
  constexpr std::int64_t small = std::numeric_limits<std::int64_t>::max();
  if (numerator <= small && numerator >= -small) {
    // The common case in 64-bit arithmetic (a 128-bit division is a library call).
    const auto n = static_cast<std::int64_t>(numerator);
    const std::int64_t d = denominator;
    std::int64_t q = n / d;
    if ((n % d != 0) && ((n < 0) != (d < 0))) --q;
    return q;
  }
  int128 quotient = numerator / denominator;
  if ((numerator % denominator != 0) && ((numerator < 0) != (denominator < 0))) quotient = quotient - 1;
  PRESENTPOSTURES_ASSERT(quotient >= std::numeric_limits<std::int64_t>::min() &&
                             quotient <= std::numeric_limits<std::int64_t>::max(),
                         "frame index or time out of int64 range");
  return static_cast<std::int64_t>(quotient);
}
inline std::int64_t ceil_div(int128 numerator, std::int64_t denominator) {
  return -floor_div(-numerator, denominator);
}
}  // namespace detail

// ---------------------------------------------------------------------------
// Eq. (5): the frame grid

/// t_k = start + floor(k * period_numerator / period_denominator) nanoseconds,
/// k any integer. The period is period_numerator / period_denominator ns > 0.
class FrameGrid {
 public:
  /// A whole number of nanoseconds per frame.
  FrameGrid(Nanoseconds start, Nanoseconds frame) : FrameGrid(start, frame.count(), 1) {}

  /// A rational number of nanoseconds per frame (e.g. 1'000'000'000 / 30).
  FrameGrid(Nanoseconds start, std::int64_t period_numerator_ns, std::int64_t period_denominator)
      : start_(start) {
    PRESENTPOSTURES_ASSERT(period_numerator_ns > 0 && period_denominator > 0,
                           "frame period must be positive");
    const std::int64_t divisor = std::gcd(period_numerator_ns, period_denominator);
    numerator_ = period_numerator_ns / divisor;
    denominator_ = period_denominator / divisor;
  }

  /// frames_per_second frames per second, starting at start.
  static FrameGrid from_rate(Nanoseconds start, std::int64_t frames_per_second) {
    return FrameGrid(start, 1'000'000'000, frames_per_second);
  }

  Nanoseconds start() const { return start_; }
  std::int64_t period_numerator_ns() const { return numerator_; }
  std::int64_t period_denominator() const { return denominator_; }

  /// Eq. (5), exact.
  Nanoseconds time(std::int64_t k) const {
    return start_ + Nanoseconds(detail::floor_div(detail::int128(k) * numerator_, denominator_));
  }
  /// The smallest k with time(k) >= t.
  std::int64_t first_at_or_after(Nanoseconds t) const {
    const detail::int128 offset = detail::int128(t.count()) - start_.count();
    return detail::ceil_div(offset * denominator_, numerator_);
  }
  /// The largest k with time(k) <= t.
  std::int64_t last_at_or_before(Nanoseconds t) const {
    const detail::int128 offset = detail::int128(t.count()) - start_.count();
    return detail::floor_div((offset + 1) * denominator_ - 1, numerator_);
  }

  /// Walks t_k for k, k+1, ... with integer remainders: as exact as time(k), cheaper.
  class Cursor {
   public:
    Cursor(const FrameGrid& grid, std::int64_t k) : k_(k), denominator_(grid.denominator_) {
      const detail::int128 product = detail::int128(k) * grid.numerator_;
      const std::int64_t quotient = detail::floor_div(product, grid.denominator_);
      remainder_ = static_cast<std::int64_t>(product - detail::int128(quotient) * grid.denominator_);
      time_ = grid.start_.count() + quotient;
      step_quotient_ = grid.numerator_ / grid.denominator_;
      step_remainder_ = grid.numerator_ % grid.denominator_;
    }
    std::int64_t index() const { return k_; }
    Nanoseconds time() const { return Nanoseconds(time_); }
    /// next(), `frames` times (frames >= 0).
    void advance(std::int64_t frames) {
      k_ += frames;
      time_ += step_quotient_ * frames;
      if (step_remainder_ == 0) return;  // the remainder stays; no division
      const detail::int128 remainder = detail::int128(remainder_) + detail::int128(step_remainder_) * frames;
      time_ += static_cast<std::int64_t>(remainder / denominator_);
      remainder_ = static_cast<std::int64_t>(remainder % denominator_);
    }
    void next() {
      ++k_;
      time_ += step_quotient_;
      remainder_ += step_remainder_;
      if (remainder_ >= denominator_) {
        remainder_ -= denominator_;
        ++time_;
      }
    }

   private:
    std::int64_t k_;
    std::int64_t denominator_;
    std::int64_t remainder_ = 0;
    std::int64_t time_ = 0;
    std::int64_t step_quotient_ = 0;
    std::int64_t step_remainder_ = 0;
  };

  Cursor cursor(std::int64_t k) const { return Cursor(*this, k); }

 private:
  Nanoseconds start_;
  std::int64_t numerator_ = 1;
  std::int64_t denominator_ = 1;
};

// ---------------------------------------------------------------------------
// Policies and statuses

/// What to do when the samples bracketing a frame are far apart.
struct GapPolicy {
  /// nullopt: interpolate across any gap (the paper's behaviour, default).
  /// Otherwise frames whose bracketing samples are more than max_gap apart
  /// are FrameStatus::gap.
  std::optional<Nanoseconds> max_gap;

  static GapPolicy interpolate_always() { return {}; }
  static GapPolicy invalid_beyond(Nanoseconds max_gap) {
    PRESENTPOSTURES_ASSERT(max_gap.count() >= 0, "max_gap must not be negative");
    return {max_gap};
  }
};

enum class FrameStatus : std::uint8_t {
  valid,         ///< interpolated by eq. (6), or exactly a sample
  before_first,  ///< before the channel's first sample (never extrapolated)
  after_last,    ///< after the channel's last sample (never extrapolated)
  gap,           ///< bracketing samples further apart than GapPolicy::max_gap
  no_samples,    ///< the channel ended without any sample
  missing,       ///< streaming only: emitted before this channel caught up (max_pending_frames)
};

inline const char* to_string(FrameStatus status) {
  switch (status) {
    case FrameStatus::valid: return "valid";
    case FrameStatus::before_first: return "before_first";
    case FrameStatus::after_last: return "after_last";
    case FrameStatus::gap: return "gap";
    case FrameStatus::no_samples: return "no_samples";
    case FrameStatus::missing: return "missing";
  }
  return "unknown";
}

/// What happened to a sample handed to OrientationSeries or StreamingResampler.
enum class SampleStatus : std::uint8_t {
  accepted,
  not_finite,      ///< a NaN or infinite component: dropped, counted
  zero,            ///< a zero quaternion: dropped, counted
  duplicate_time,  ///< same time as the previous sample: dropped, counted
  out_of_order,    ///< earlier than the previous sample: dropped, counted
};

inline const char* to_string(SampleStatus status) {
  switch (status) {
    case SampleStatus::accepted: return "accepted";
    case SampleStatus::not_finite: return "NaN or infinite quaternion";
    case SampleStatus::zero: return "zero quaternion";
    case SampleStatus::duplicate_time: return "duplicate time";
    case SampleStatus::out_of_order: return "time earlier than the previous sample";
  }
  return "unknown";
}

/// Counts of the samples a channel refused.
struct SampleCounts {
  std::size_t accepted = 0;
  std::size_t not_finite = 0;
  std::size_t zero = 0;
  std::size_t duplicate_time = 0;
  std::size_t out_of_order = 0;

  void count(SampleStatus status) {
    switch (status) {
      case SampleStatus::accepted: ++accepted; break;
      case SampleStatus::not_finite: ++not_finite; break;
      case SampleStatus::zero: ++zero; break;
      case SampleStatus::duplicate_time: ++duplicate_time; break;
      case SampleStatus::out_of_order: ++out_of_order; break;
    }
  }
  std::size_t refused() const { return not_finite + zero + duplicate_time + out_of_order; }
};

namespace detail {
/// The one place a sample is checked, normalised and put on the previous
/// sample's hemisphere, shared by OrientationSeries and StreamingResampler.
template <class Scalar>
SampleStatus admit_sample(Nanoseconds t, const Quaternion<Scalar>& q, const Nanoseconds* previous_time,
                          const Quaternion<Scalar>* previous_q, Quaternion<Scalar>& admitted) {
  switch (check_quaternion(q)) {
    case QuaternionProblem::not_finite: return SampleStatus::not_finite;
    case QuaternionProblem::zero: return SampleStatus::zero;
    case QuaternionProblem::none: break;
  }
  if (previous_time != nullptr) {
    if (t == *previous_time) return SampleStatus::duplicate_time;
    if (t < *previous_time) return SampleStatus::out_of_order;
  }
  const auto unit = safe_normalized(q);
  if (!unit) return SampleStatus::zero;
  admitted = previous_q != nullptr ? aligned_to(*unit, *previous_q) : *unit;
  return SampleStatus::accepted;
}

template <class Scalar>
Quaternion<Scalar> nan_quaternion() {
  const Scalar nan = std::numeric_limits<Scalar>::quiet_NaN();
  return Quaternion<Scalar>(nan, nan, nan, nan);
}

template <class Scalar>
void set_lane(SlerpBlock<Scalar>& block, int lane, const Quaternion<Scalar>& a, const Quaternion<Scalar>& b,
              std::int64_t t_numerator, std::int64_t t_denominator) {
  block.aw(lane) = a.w();
  block.ax(lane) = a.x();
  block.ay(lane) = a.y();
  block.az(lane) = a.z();
  block.bw(lane) = b.w();
  block.bx(lane) = b.x();
  block.by(lane) = b.y();
  block.bz(lane) = b.z();
  block.t_numerator(lane) = static_cast<Scalar>(t_numerator);
  block.t_denominator(lane) = static_cast<Scalar>(t_denominator);
}

template <class Scalar>
Quaternion<Scalar> lane_input_a(const SlerpBlock<Scalar>& block, int lane) {
  return Quaternion<Scalar>(block.aw(lane), block.ax(lane), block.ay(lane), block.az(lane));
}

template <class Scalar>
Quaternion<Scalar> lane_result(const SlerpBlock<Scalar>& block, int lane) {
  return Quaternion<Scalar>(block.qw(lane), block.qx(lane), block.qy(lane), block.qz(lane));
}

/// Collects (a, b, t) jobs for the SIMD kernel and writes each result to its
/// destination when the block is full or flushed.
template <class Scalar>
class SlerpBatcher {
 public:
  using Block = SlerpBlock<Scalar>;
  static constexpr int lanes = Block::lanes;

  SlerpBatcher() { block_.clear(); }

  void add(const Quaternion<Scalar>& a, const Quaternion<Scalar>& b, std::int64_t t_numerator,
           std::int64_t t_denominator, Quaternion<Scalar>* destination) {
    set_lane(block_, used_, a, b, t_numerator, t_denominator);
    destinations_[used_] = destination;
    if (++used_ == lanes) flush();
  }

  void flush() {
    if (used_ == 0) return;
    slerp_block(block_);
    for (int i = 0; i < used_; ++i) *destinations_[i] = lane_result(block_, i);
    // Stale inputs in unused lanes are valid unit pairs, so they cannot produce NaN.
    used_ = 0;
  }

  bool empty() const { return used_ == 0; }

 private:
  Block block_;
  Quaternion<Scalar>* destinations_[static_cast<std::size_t>(lanes)] = {};
  int used_ = 0;
};

/// Advances n to the first sample with time > t (n only ever grows: frames
/// come in time order). The number of samples between frames is a coin toss
/// that defeats branch prediction, so the common advances (0, 1 or 2) are
/// counted branch-free from three independent loads: the next frame's search
/// waits for one load latency, not a chain of them. The loop finishes the
/// rare remainder.
inline void advance_bracket(const Nanoseconds* times, std::size_t count, std::size_t& n, std::int64_t t) {
  if (n + 3 <= count) {
    const std::size_t step = static_cast<std::size_t>(times[n].count() <= t) +
                             static_cast<std::size_t>(times[n + 1].count() <= t) +
                             static_cast<std::size_t>(times[n + 2].count() <= t);
    n += step;
    if (step < 3) return;
  }
  while (n < count && times[n].count() <= t) ++n;
}

/// The times of up to `lanes` consecutive frames of a grid. A whole number
/// of nanoseconds per frame needs no table: t(lane) = t(0) + lane * period.
template <int lanes>
class BlockTimes {
 public:
  explicit BlockTimes(const FrameGrid& grid)
      : step_(grid.period_denominator() == 1 ? grid.period_numerator_ns() : 0) {}
  /// The next `count` frames of cursor, which moves past them.
  void take(FrameGrid::Cursor& cursor, int count) {
    first_ = cursor.time().count();
    if (step_ != 0) return cursor.advance(count);
    for (int lane = 0; lane < count; ++lane, cursor.next()) table_[lane] = cursor.time().count();
  }
  std::int64_t operator[](int lane) const { return step_ != 0 ? first_ + lane * step_ : table_[lane]; }

 private:
  std::int64_t step_;
  std::int64_t first_ = 0;
  std::int64_t table_[static_cast<std::size_t>(lanes)];
};

/// Output hemisphere continuity: each valid frame is put on the previous
/// valid output frame's hemisphere. The sign test uses the dot of the
/// unaligned (raw) frames and a running sign, which gives the same hemisphere
/// (negation is exact) without a floating-point dependency from frame to
/// frame, so consecutive frames overlap in the pipeline.
template <class Scalar>
class HemisphereChain {
 public:
  Quaternion<Scalar> next(const Quaternion<Scalar>& raw) {
    // A sign factor instead of a branch on the output: x * -1 is exact.
    if (raw.coeffs().dot(last_raw_.coeffs()) < Scalar(0)) sign_ = -sign_;
    last_raw_ = raw;
    return Quaternion<Scalar>(raw.coeffs() * sign_);
  }
  /// The state, for code that applies the same rule to several frames at once.
  Quaternion<Scalar>& last_raw() { return last_raw_; }
  Scalar& sign() { return sign_; }

 private:
  // Zero before the first frame: its dot is 0, it keeps its sign.
  Quaternion<Scalar> last_raw_ = Quaternion<Scalar>(Scalar(0), Scalar(0), Scalar(0), Scalar(0));
  Scalar sign_ = Scalar(1);
};
}  // namespace detail

// ---------------------------------------------------------------------------
// Samples of one channel

/// One channel's samples on the common time scale: strictly increasing
/// times, unit quaternions, each on its predecessor's hemisphere. push()
/// refuses (and counts) anything else instead of mixing it in.
template <class Scalar>
class OrientationSeries {
 public:
  SampleStatus push(Nanoseconds t, const Quaternion<Scalar>& q) {
    Quaternion<Scalar> admitted;
    const bool has_previous = !times_.empty();
    const SampleStatus status = detail::admit_sample(t, q, has_previous ? &times_.back() : nullptr,
                                                     has_previous ? &samples_.back() : nullptr, admitted);
    counts_.count(status);
    if (status == SampleStatus::accepted) {
      times_.push_back(t);
      samples_.push_back(admitted);
    }
    return status;
  }

  void reserve(std::size_t n) {
    times_.reserve(n);
    samples_.reserve(n);
  }

  std::size_t size() const { return times_.size(); }
  bool empty() const { return times_.empty(); }
  const std::vector<Nanoseconds>& times() const { return times_; }
  const std::vector<Quaternion<Scalar>>& samples() const { return samples_; }
  const SampleCounts& counts() const { return counts_; }

 private:
  std::vector<Nanoseconds> times_;
  std::vector<Quaternion<Scalar>> samples_;
  SampleCounts counts_;
};

using OrientationSeriesd = OrientationSeries<double>;
using OrientationSeriesf = OrientationSeries<float>;

// ---------------------------------------------------------------------------
// Batch resampling

/// Eq. (6) for frames first_frame .. first_frame + frame_count - 1 of `grid`
/// from one channel's samples, written to out[i * out_stride] and
/// status[i * out_stride].
///
/// Preconditions: sample times strictly increasing, samples unit. Samples
/// need not be on one hemisphere (each interval is aligned locally), but
/// OrientationSeries keeps them so, which makes the output signs identical to
/// StreamingResampler's.
template <class Scalar>
void resample_channel(const FrameGrid& grid, std::int64_t first_frame, std::size_t frame_count,
                      const Nanoseconds* times, const Quaternion<Scalar>* samples, std::size_t sample_count,
                      const GapPolicy& gap, Quaternion<Scalar>* out, FrameStatus* status,
                      std::size_t out_stride = 1) {
  using Block = detail::SlerpBlock<Scalar>;
  constexpr int lanes = Block::lanes;
  // A batch of several kernel blocks: the kernel runs on each block as soon
  // as it is staged, the output pass after the whole batch.
  constexpr int blocks = 4;
  constexpr int batch = blocks * lanes;
  const Quaternion<Scalar> nan = detail::nan_quaternion<Scalar>();
  const auto set_invalid = [&](std::size_t from, std::size_t to, FrameStatus why) {
    for (std::size_t i = from; i < to; ++i) {
      status[i * out_stride] = why;
      out[i * out_stride] = nan;
    }
  };
  if (sample_count == 0) return set_invalid(0, frame_count, FrameStatus::no_samples);
  // Three ranges of frames: before the first sample, inside [t_first, t_last)
  // (bracketed, the only place the kernel runs), at or after the last sample.
  const auto local = [&](Nanoseconds t) {
    const std::int64_t k = grid.first_at_or_after(t) - first_frame;
    return static_cast<std::size_t>(std::clamp<std::int64_t>(k, 0, static_cast<std::int64_t>(frame_count)));
  };
  const std::size_t inside_begin = local(times[0]);
  const std::size_t inside_end = local(times[sample_count - 1]);
  set_invalid(0, inside_begin, FrameStatus::before_first);

  const std::int64_t max_gap = gap.max_gap ? gap.max_gap->count() : std::numeric_limits<std::int64_t>::max();
  // Bit flags; an exact sample time inside a gap is still that sample.
  constexpr std::uint8_t exact = 1, too_far = 2;
  Block staged[blocks];
  for (Block& block : staged) block.clear();
  std::uint8_t kind[static_cast<std::size_t>(batch)];
  detail::HemisphereChain<Scalar> chain;
  auto cursor = grid.cursor(first_frame + static_cast<std::int64_t>(inside_begin));
  // First sample with time > t_k; inside, 1 <= n < sample_count.
  std::size_t n =
      static_cast<std::size_t>(std::upper_bound(times, times + sample_count, cursor.time()) - times);
  detail::BlockTimes<lanes> frame_time(grid);
  for (std::size_t base = inside_begin; base < inside_end; base += batch) {
    const int count = static_cast<int>(std::min<std::size_t>(batch, inside_end - base));
    // Phase 1: merge walk of frames and samples, every frame staged (no
    // branch on its kind; exact and too_far lanes are overwritten below).
    for (int first = 0; first < count; first += lanes) {
      Block& block = staged[first / lanes];
      const int used = std::min(lanes, count - first);
      frame_time.take(cursor, used);
      for (int lane = 0; lane < used; ++lane) {
        const std::int64_t t = frame_time[lane];
        detail::advance_bracket(times, sample_count, n, t);
        const std::int64_t t0 = times[n - 1].count();
        const std::int64_t span = times[n].count() - t0;
        PRESENTPOSTURES_ASSERT(span > 0, "resample_channel: sample times must increase");
        detail::set_lane(block, lane, samples[n - 1], samples[n], t - t0, span);
        kind[first + lane] = static_cast<std::uint8_t>((t == t0) | ((span > max_gap) << 1));
      }
      detail::slerp_block(block);
    }
    // Phase 2: statuses, exact samples, hemisphere continuity, stores.
    for (int first = 0; first < count; first += lanes) {
      const Block& block = staged[first / lanes];
      const int used = std::min(lanes, count - first);
      for (int lane = 0; lane < used; ++lane) {
        const int i = first + lane;
        const std::size_t frame = (base + static_cast<std::size_t>(i)) * out_stride;
        if (kind[i] == too_far) {
          status[frame] = FrameStatus::gap;
          out[frame] = nan;
          continue;
        }
        status[frame] = FrameStatus::valid;
        // An exact frame is its lane's input a, samples[n - 1] bit for bit.
        out[frame] = chain.next(kind[i] & exact ? detail::lane_input_a(block, lane)
                                                : detail::lane_result(block, lane));
      }
    }
  }

  // A frame exactly at the last sample is that sample; later ones are after_last.
  std::size_t after = inside_end;
  if (after < frame_count &&
      grid.time(first_frame + static_cast<std::int64_t>(after)) == times[sample_count - 1]) {
    status[after * out_stride] = FrameStatus::valid;
    out[after * out_stride] = chain.next(samples[sample_count - 1]);
    ++after;
  }
  set_invalid(after, frame_count, FrameStatus::after_last);
}

/// Frames of several channels on one grid, frame-major:
/// q[frame * channel_count + channel].
template <class Scalar>
struct ResampledFrames {
  std::int64_t first_frame = 0;
  std::size_t frame_count = 0;
  std::size_t channel_count = 0;
  std::vector<Quaternion<Scalar>> q;
  std::vector<FrameStatus> status;
  FrameGrid grid{Nanoseconds(0), Nanoseconds(1)};  ///< the grid the frames are on (set by resample)

  /// Eq. (5): the time of the frame-th frame held here.
  Nanoseconds time(std::size_t frame) const {
    return grid.time(first_frame + static_cast<std::int64_t>(frame));
  }
  Nanoseconds time(const FrameGrid& on_grid, std::size_t frame) const {
    return on_grid.time(first_frame + static_cast<std::int64_t>(frame));
  }
  const Quaternion<Scalar>& at(std::size_t frame, std::size_t channel) const {
    return q[frame * channel_count + channel];
  }
  FrameStatus status_at(std::size_t frame, std::size_t channel) const {
    return status[frame * channel_count + channel];
  }
};

/// The last frame index a set of channels determines: the last frame at or
/// before the latest last sample. nullopt when no channel has a sample.
template <class Scalar>
std::optional<std::int64_t> last_frame(const FrameGrid& grid,
                                       const std::vector<OrientationSeries<Scalar>>& channels) {
  std::optional<Nanoseconds> latest;
  for (const auto& channel : channels)
    if (!channel.empty())
      latest = latest ? std::max(*latest, channel.times().back()) : channel.times().back();
  if (!latest) return std::nullopt;
  return grid.last_at_or_before(*latest);
}

/// Multi-rate, multi-channel batch resampling of the frames from first_frame
/// to first_frame + frame_count - 1.
template <class Scalar>
ResampledFrames<Scalar> resample(const FrameGrid& grid,
                                 const std::vector<OrientationSeries<Scalar>>& channels,
                                 std::int64_t first_frame, std::size_t frame_count,
                                 const GapPolicy& gap = GapPolicy::interpolate_always()) {
  ResampledFrames<Scalar> result;
  result.grid = grid;
  result.first_frame = first_frame;
  result.frame_count = frame_count;
  result.channel_count = channels.size();
  result.q.resize(frame_count * channels.size());
  result.status.resize(frame_count * channels.size());
  for (std::size_t c = 0; c < channels.size(); ++c)
    resample_channel(grid, first_frame, frame_count, channels[c].times().data(), channels[c].samples().data(),
                     channels[c].size(), gap, result.q.data() + c, result.status.data() + c, channels.size());
  return result;
}

/// The frames a StreamingResampler starting at first_frame emits once every
/// channel is closed: first_frame .. last_frame(grid, channels).
template <class Scalar>
ResampledFrames<Scalar> resample(const FrameGrid& grid,
                                 const std::vector<OrientationSeries<Scalar>>& channels,
                                 std::int64_t first_frame = 0,
                                 const GapPolicy& gap = GapPolicy::interpolate_always()) {
  const auto last = last_frame(grid, channels);
  const std::size_t count =
      last && *last >= first_frame ? static_cast<std::size_t>(*last - first_frame + 1) : 0;
  return resample(grid, channels, first_frame, count, gap);
}

/// One channel: its frames from first_frame up to the last frame at or before
/// its last sample (channel_count 1; at(frame, 0), time(frame)).
template <class Scalar>
ResampledFrames<Scalar> resample(const FrameGrid& grid, const OrientationSeries<Scalar>& channel,
                                 std::int64_t first_frame = 0,
                                 const GapPolicy& gap = GapPolicy::interpolate_always()) {
  ResampledFrames<Scalar> result;
  result.grid = grid;
  result.first_frame = first_frame;
  result.channel_count = 1;
  const std::int64_t last =
      channel.empty() ? first_frame - 1 : grid.last_at_or_before(channel.times().back());
  result.frame_count = last >= first_frame ? static_cast<std::size_t>(last - first_frame + 1) : 0;
  result.q.resize(result.frame_count);
  result.status.resize(result.frame_count);
  resample_channel(grid, first_frame, result.frame_count, channel.times().data(), channel.samples().data(),
                   channel.size(), gap, result.q.data(), result.status.data());
  return result;
}

// ---------------------------------------------------------------------------
// Streaming resampling

/// One emitted frame of every channel.
template <class Scalar>
struct Frame {
  std::int64_t index = 0;
  Nanoseconds time{};
  std::vector<Quaternion<Scalar>> q;  ///< per channel; NaN unless status is valid
  std::vector<FrameStatus> status;
};

/// Push samples as they arrive (per channel, in time order), pull frames as
/// soon as every channel has determined them. State per channel is O(1) (its
/// last sample); frames wait in a queue only while a slower channel has
/// not reached them, at most max_pending_frames of them (then the laggard is
/// marked FrameStatus::missing for the oldest frame), plus frames ready but
/// not yet pulled. Interpolation work is batched through the SIMD kernel and
/// done at the latest when pull() needs it. Frames equal resample()'s
/// bit for bit (for channels with no `missing` frames).
///
/// A silent channel holds frames back until max_pending_frames (65536: 11
/// minutes at 100 Hz); a caller that knows the time says so with
/// advance_to(t), which lets every frame before t leave with the laggards
/// `missing` (pipeline/live.hpp does this at its deadline). A sample pushed
/// after close() reopens the channel from the first frame not yet pending.
template <class Scalar>
class StreamingResampler {
 public:
  struct Options {
    GapPolicy gap;
    std::int64_t first_frame = 0;
    std::size_t max_pending_frames = 1 << 16;
  };

  StreamingResampler(FrameGrid grid, std::size_t channel_count, Options options = {})
      : grid_(grid), options_(options), channels_(channel_count), next_emit_(options.first_frame) {
    PRESENTPOSTURES_ASSERT(channel_count > 0, "StreamingResampler needs at least one channel");
    PRESENTPOSTURES_ASSERT(options.max_pending_frames > 0, "max_pending_frames must be positive");
    for (auto& channel : channels_) channel.next_frame = options.first_frame;
  }

  std::size_t channel_count() const { return channels_.size(); }
  const FrameGrid& grid() const { return grid_; }

  /// Adds a sample of `channel` at common time t. Refused samples (NaN,
  /// zero, duplicate or earlier time, or a closed channel's) are counted
  /// and returned, never mixed in.
  SampleStatus push(std::size_t channel_index, Nanoseconds t, const Quaternion<Scalar>& q) {
    PRESENTPOSTURES_ASSERT(channel_index < channels_.size(), "channel index out of range");
    Channel& channel = channels_[channel_index];
    if (channel.closed) reopen(channel);
    Quaternion<Scalar> admitted;
    const SampleStatus status = detail::admit_sample(t, q, channel.count > 0 ? &channel.last_t : nullptr,
                                                     channel.count > 0 ? &channel.last_q : nullptr, admitted);
    channel.counts.count(status);
    if (status != SampleStatus::accepted) return status;

    const std::int64_t end = grid_.first_at_or_after(t);  // frames k < end have t_k < t
    // Frames before forced_until_ were given up on (`missing`) for laggards.
    const std::int64_t begin = std::max({channel.next_frame, next_emit_, forced_until_});
    if (begin < end) {
      // The frames up to the sample are queued as one span and written into the
      // pending frames only as pull() reaches them: a gap of any length costs O(1).
      Span span;
      span.next = begin;
      span.end = end;
      span.kind = channel.count == 0 ? Span::before_first : Span::between;
      span.t0 = channel.last_t;
      span.t1 = t;
      span.q0 = channel.last_q;
      span.q1 = admitted;
      channel.spans.push_back(span);
    }
    channel.next_frame = std::max(channel.next_frame, end);
    channel.last_t = t;
    channel.last_q = admitted;
    ++channel.count;
    materialise(channel_index);
    enforce_capacity();
    return status;
  }

  /// No more samples for `channel`: a frame exactly at its last sample is
  /// that sample, later frames are after_last (or no_samples).
  void close(std::size_t channel_index) {
    PRESENTPOSTURES_ASSERT(channel_index < channels_.size(), "channel index out of range");
    Channel& channel = channels_[channel_index];
    if (channel.closed) return;
    channel.closed = true;
    if (channel.count > 0) {
      const std::int64_t k = grid_.first_at_or_after(channel.last_t);
      if (k >= channel.next_frame && k >= std::max(next_emit_, forced_until_) &&
          grid_.time(k) == channel.last_t) {
        Span span;
        span.next = k;
        span.end = k + 1;
        span.kind = Span::exact;
        span.q0 = channel.last_q;
        channel.spans.push_back(span);
        channel.next_frame = k + 1;
        materialise(channel_index);
      }
    }
    const FrameStatus after = channel.count > 0 ? FrameStatus::after_last : FrameStatus::no_samples;
    for (std::int64_t k = std::max(channel.next_frame, next_emit_);
         k < next_emit_ + static_cast<std::int64_t>(pending_frames()); ++k)
      pending_status(k, channel_index) = after;
    channel.next_frame = std::numeric_limits<std::int64_t>::max();
  }

  void close_all() {
    for (std::size_t c = 0; c < channels_.size(); ++c) close(c);
  }

  /// The next frame, once every channel has determined it; false otherwise
  /// (and, after close_all(), when the last frame with data was pulled).
  bool pull(Frame<Scalar>& frame) {
    for (std::size_t c = 0; c < channels_.size(); ++c) materialise(c);
    if (pending_frames() == 0 || !determined(next_emit_)) return false;
    batcher_.flush();
    frame.index = next_emit_;
    frame.time = grid_.time(next_emit_);
    frame.q.resize(channels_.size());
    frame.status.resize(channels_.size());
    for (std::size_t c = 0; c < channels_.size(); ++c) {
      frame.status[c] = pending_status(next_emit_, c);
      frame.q[c] = frame.status[c] == FrameStatus::valid
                       ? channels_[c].output_chain.next(pending_q(next_emit_, c))
                       : nan_;
    }
    pending_q_.erase(pending_q_.begin(), pending_q_.begin() + static_cast<std::ptrdiff_t>(channels_.size()));
    pending_status_.erase(pending_status_.begin(),
                          pending_status_.begin() + static_cast<std::ptrdiff_t>(channels_.size()));
    ++next_emit_;
    return true;
  }

  /// Counts of accepted and refused samples of a channel.
  const SampleCounts& sample_counts(std::size_t channel_index) const {
    return channels_.at(channel_index).counts;
  }
  /// Every channel is taken to have determined the frames before t: the
  /// ones a channel has not (it is silent) leave with it `missing` (counted
  /// in missing_frames()), so pull() never waits for a frame before t.
  void advance_to(Nanoseconds t) {
    const std::int64_t end = grid_.first_at_or_after(t);  // frames k < end have t_k < t
    const std::int64_t from = std::max(forced_until_, next_emit_);
    if (end <= from) return;
    ensure_pending(end - 1);
    for (std::int64_t k = from; k < end; ++k)
      if (!channels_determined(k)) ++missing_frames_;
    forced_until_ = end;
  }
  /// Frames emitted with a `missing` channel because it lagged too far.
  std::size_t missing_frames() const { return missing_frames_; }
  /// Frames waiting to be pulled or determined.
  std::size_t pending_frames() const { return pending_status_.size() / channels_.size(); }

 private:
  /// Frames [next, end) of one channel, determined by its samples (t0, q0) and (t1, q1).
  struct Span {
    enum Kind { before_first, between, exact } kind = between;
    std::int64_t next = 0, end = 0;
    Nanoseconds t0{}, t1{};
    Quaternion<Scalar> q0 = Quaternion<Scalar>::Identity(), q1 = Quaternion<Scalar>::Identity();
  };

  struct Channel {
    std::int64_t next_frame = 0;  // first frame this channel has not determined
    std::size_t count = 0;
    Nanoseconds last_t{};
    Quaternion<Scalar> last_q = Quaternion<Scalar>::Identity();
    detail::HemisphereChain<Scalar> output_chain;
    SampleCounts counts;
    bool closed = false;
    std::deque<Span> spans;  // frames determined but not yet written into the pending frames
  };

  /// Writes the channel's queued spans into the pending frames, up to
  /// max_pending_frames past the next frame to emit (frames already emitted are skipped).
  void materialise(std::size_t channel_index) {
    Channel& channel = channels_[channel_index];
    const std::int64_t limit = next_emit_ + static_cast<std::int64_t>(options_.max_pending_frames);
    const std::int64_t max_gap =
        options_.gap.max_gap ? options_.gap.max_gap->count() : std::numeric_limits<std::int64_t>::max();
    while (!channel.spans.empty()) {
      Span& span = channel.spans.front();
      span.next = std::max(span.next, next_emit_);
      for (; span.next < span.end && span.next < limit; ++span.next) {
        const std::int64_t k = span.next;
        ensure_pending(k);
        Quaternion<Scalar>& slot = pending_q(k, channel_index);
        FrameStatus& slot_status = pending_status(k, channel_index);
        const std::int64_t time = grid_.time(k).count();
        if (span.kind == Span::before_first) {
          slot_status = FrameStatus::before_first;
        } else if (span.kind == Span::exact || time == span.t0.count()) {  // exactly a sample
          slot_status = FrameStatus::valid;
          slot = span.q0;
        } else if (span.t1.count() - span.t0.count() > max_gap) {
          slot_status = FrameStatus::gap;
        } else {
          slot_status = FrameStatus::valid;
          batcher_.add(span.q0, span.q1, time - span.t0.count(), span.t1.count() - span.t0.count(), &slot);
        }
      }
      if (span.next < span.end) return;
      channel.spans.pop_front();
    }
  }

  bool channels_determined(std::int64_t k) const {
    for (const Channel& channel : channels_)
      if (channel.next_frame <= k) return false;
    return true;
  }
  bool determined(std::int64_t k) const { return k < forced_until_ || channels_determined(k); }

  void ensure_pending(std::int64_t k) {
    while (next_emit_ + static_cast<std::int64_t>(pending_frames()) <= k) {
      for (const Channel& channel : channels_) {
        pending_q_.push_back(nan_);
        // `missing` is a placeholder until the channel determines the frame.
        pending_status_.push_back(
            channel.closed ? (channel.count > 0 ? FrameStatus::after_last : FrameStatus::no_samples)
                           : FrameStatus::missing);
      }
    }
  }

  // Bounds the frames a lagging channel holds back: beyond max_pending_frames
  // undetermined frames, the oldest is given up on for the laggards. Batcher
  // destinations point into the deques: push_back keeps references to
  // existing elements valid, and frames are only erased after a flush.
  // Determined frames count whether written or still queued as spans; the
  // undetermined ones among the frames given up on are counted in O(channels).
  void enforce_capacity() {
    std::int64_t end = next_emit_ + static_cast<std::int64_t>(pending_frames());
    std::int64_t least_determined = std::numeric_limits<std::int64_t>::max();
    for (const Channel& channel : channels_) {
      least_determined = std::min(least_determined, channel.next_frame);
      if (!channel.closed) end = std::max(end, channel.next_frame);
    }
    forced_until_ = std::max(forced_until_, next_emit_);
    const std::int64_t target = end - static_cast<std::int64_t>(options_.max_pending_frames);
    if (target <= forced_until_) return;
    // Frame k is undetermined for some channel exactly when k >= least_determined.
    if (target > std::max(forced_until_, least_determined))
      missing_frames_ += static_cast<std::size_t>(target - std::max(forced_until_, least_determined));
    forced_until_ = target;
  }

  Quaternion<Scalar>& pending_q(std::int64_t k, std::size_t c) {
    return pending_q_[static_cast<std::size_t>(k - next_emit_) * channels_.size() + c];
  }
  FrameStatus& pending_status(std::int64_t k, std::size_t c) {
    return pending_status_[static_cast<std::size_t>(k - next_emit_) * channels_.size() + c];
  }

  // A sample after close(): the frames already pending stay after_last; the
  // channel determines the ones after them again.
  void reopen(Channel& channel) {
    channel.closed = false;
    channel.next_frame = std::max(next_emit_ + static_cast<std::int64_t>(pending_frames()), forced_until_);
  }

  FrameGrid grid_;
  Options options_;
  std::vector<Channel> channels_;
  std::int64_t next_emit_;
  std::int64_t forced_until_ = std::numeric_limits<std::int64_t>::min();
  std::deque<Quaternion<Scalar>> pending_q_;
  std::deque<FrameStatus> pending_status_;
  detail::SlerpBatcher<Scalar> batcher_;
  std::size_t missing_frames_ = 0;
  Quaternion<Scalar> nan_ = detail::nan_quaternion<Scalar>();
};

using StreamingResamplerd = StreamingResampler<double>;
using StreamingResamplerf = StreamingResampler<float>;
using ResampledFramesd = ResampledFrames<double>;
using ResampledFramesf = ResampledFrames<float>;
using Framed = Frame<double>;
using Framef = Frame<float>;

}  // namespace presentpostures
