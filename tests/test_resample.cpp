#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/kernel.hpp>
#include <presentpostures/resample.hpp>
#include <random>
#include <string>
#include <vector>

#include "test_data_support.hpp"

using namespace presentpostures;
using namespace std::chrono_literals;

namespace {

using QuaternionL = Eigen::Quaternion<long double>;

/// The kernels the suite runs: the one PRESENTPOSTURES_KERNEL names (CI runs
/// the suite once per kernel the CPU has, so one that is missing fails),
/// else every kernel this CPU has.
std::vector<ResampleKernel> kernels_under_test() {
  const char* requested = std::getenv("PRESENTPOSTURES_KERNEL");
  if (requested == nullptr || *requested == '\0') return supported_resample_kernels();
  const auto kernel = parse_resample_kernel(requested);
  REQUIRE(kernel);
  REQUIRE(resample_kernel_supported(*kernel));
  return {*kernel};
}

}  // namespace

/// Runs the rest of the test case once per kernel under test (a Catch2
/// generator), with that kernel active.
#define EACH_KERNEL()                                                                  \
  const ResampleKernel kernel_under_test = GENERATE(from_range(kernels_under_test())); \
  REQUIRE(use_resample_kernel(kernel_under_test));                                     \
  REQUIRE(active_resample_kernel() == kernel_under_test);                              \
  INFO("kernel " << to_string(kernel_under_test))

namespace {

template <class Scalar>
QuaternionL to_long(const Quaternion<Scalar>& q) {
  return QuaternionL(q.w(), q.x(), q.y(), q.z());
}

Quaterniond random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  Eigen::Vector4d v(normal(rng), normal(rng), normal(rng), normal(rng));
  v.normalize();
  return Quaterniond(v(0), v(1), v(2), v(3));
}

/// q rotated by a random axis through `angle` (rad), renormalised in double.
Quaterniond perturbed(const Quaterniond& q, double angle, std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  const Eigen::Vector3d axis = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
  return Quaterniond(q * Quaterniond(Eigen::AngleAxisd(angle, axis))).normalized();
}

template <class Scalar>
Quaternion<Scalar> cast(const Quaterniond& q) {
  return Quaternion<Scalar>(Scalar(q.w()), Scalar(q.x()), Scalar(q.y()), Scalar(q.z()));
}

/// A pair (a, b) and a t drawn from one of the edge-case families.
struct Case {
  Quaterniond a, b;
  double t;
};

Case random_case(std::mt19937_64& rng, std::size_t i) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const Quaterniond a = random_unit(rng);
  Case c{a, a, unit(rng)};
  switch (i % 10) {
    case 0: c.b = random_unit(rng); break;          // any angle, either hemisphere
    case 1: c.b = a; break;                         // identical
    case 2: c.b = Quaterniond(-a.coeffs()); break;  // antipodal 4-vector, same rotation
    case 3: c.b = perturbed(a, std::pow(10.0, -16 + 13 * unit(rng)), rng); break;  // near-identical
    case 4: c.b = Quaterniond(-perturbed(a, std::pow(10.0, -12 + 9 * unit(rng)), rng).coeffs()); break;
    case 5:
      c.b = perturbed(a, M_PI * (1 - std::pow(10.0, -14 + 12 * unit(rng))), rng);
      break;                                       // near 180 deg
    case 6: c.b = perturbed(a, M_PI, rng); break;  // exactly 180 deg: dot ~ 0
    case 7: {                                      // |dot| rounds above 1
      c.b = Quaterniond(a.coeffs() * (1 + 2e-16));
      c.b.normalize();
      break;
    }
    case 8: c.b = perturbed(a, 2 * M_PI * unit(rng), rng); break;
    default: c.b = random_unit(rng); break;
  }
  switch (i % 7) {
    case 0: c.t = 0; break;
    case 1: c.t = 1; break;
    case 2: c.t = std::pow(10.0, -15 * unit(rng)); break;
    case 3: c.t = 1 - std::pow(10.0, -15 * unit(rng)); break;
    default: break;
  }
  return c;
}

/// Exact slerp in long double along the path from a to b as given. b is on
/// a's hemisphere in Scalar; at a 4-D angle of 90 degrees (a 180 degree
/// rotation) the long double dot may round to the other side, where
/// presentpostures::slerp would take the equally short other way round.
QuaternionL slerp_as_given(const QuaternionL& a, const QuaternionL& b, long double t) {
  if (a.coeffs().dot(b.coeffs()) >= 0) return slerp(a, b, t);
  const long double theta =
      2 * std::atan2((b.coeffs() - a.coeffs()).norm(), (b.coeffs() + a.coeffs()).norm());
  const long double wa = (1 - t) * detail::sinc((1 - t) * theta) / detail::sinc(theta);
  const long double wb = t * detail::sinc(t * theta) / detail::sinc(theta);
  return QuaternionL(wa * a.coeffs() + wb * b.coeffs());
}

/// Largest angle (rad) between the kernel's result and long double slerp, and
/// largest | |q| - 1 |, over `pairs` cases.
template <class Scalar>
std::pair<long double, long double> kernel_deviation(std::size_t pairs) {
  std::mt19937_64 rng(20261214);
  detail::SlerpBlock<Scalar> block;
  constexpr int lanes = detail::SlerpBlock<Scalar>::lanes;
  std::vector<Case> cases(lanes);
  long double worst_angle = 0, worst_norm = 0;
  for (std::size_t i = 0; i < pairs; i += lanes) {
    for (int lane = 0; lane < lanes; ++lane) {
      Case& c = cases[static_cast<std::size_t>(lane)];
      c = random_case(rng, i + static_cast<std::size_t>(lane));
      const Quaternion<Scalar> a = cast<Scalar>(c.a);
      const Quaternion<Scalar> b = cast<Scalar>(c.b);  // either hemisphere: the kernel aligns it
      c.a = a.template cast<double>();
      c.b = b.template cast<double>();
      block.aw(lane) = a.w(), block.ax(lane) = a.x(), block.ay(lane) = a.y(), block.az(lane) = a.z();
      block.bw(lane) = b.w(), block.bx(lane) = b.x(), block.by(lane) = b.y(), block.bz(lane) = b.z();
      block.t_numerator(lane) = Scalar(c.t);
      block.t_denominator(lane) = Scalar(1);
    }
    detail::slerp_block(block);
    for (int lane = 0; lane < lanes; ++lane) {
      const Case& c = cases[static_cast<std::size_t>(lane)];
      const QuaternionL fast(block.qw(lane), block.qx(lane), block.qy(lane), block.qz(lane));
      // The oracle sees exactly the Scalar inputs the kernel saw, widened.
      const QuaternionL a = to_long(c.a), b = to_long(c.b);
      const long double t = static_cast<long double>(Scalar(c.t));
      const long double dot = a.coeffs().dot(b.coeffs());
      const QuaternionL b_aligned = dot < 0 ? QuaternionL(-b.coeffs()) : b;
      long double dev = angular_distance(fast, slerp_as_given(a, b_aligned, t));
      // A 180 degree rotation apart (dot within rounding of 0) has two shortest paths.
      if (std::abs(dot) < 1e-6L)
        dev = std::min(dev, angular_distance(fast, slerp_as_given(a, QuaternionL(-b_aligned.coeffs()), t)));
      worst_angle = std::max(worst_angle, dev);
      worst_norm = std::max(worst_norm, std::abs(fast.coeffs().norm() - 1.0L));
    }
  }
  return {worst_angle, worst_norm};
}

}  // namespace

TEST_CASE("fast slerp kernel matches long double slerp on 1e6 pairs incl. edge cases", "[resample][kernel]") {
  EACH_KERNEL();
#ifdef NDEBUG
  constexpr std::size_t pairs = 1'000'000;
#else
  constexpr std::size_t pairs = 50'000;  // unoptimised sanitizer builds: keep CI fast; Release runs 1e6
#endif
  const auto [double_angle, double_norm] = kernel_deviation<double>(pairs);
  const auto [float_angle, float_norm] = kernel_deviation<float>(pairs);
  WARN(to_string(kernel_under_test) << " kernel: max deviation from long double slerp: double "
                                    << double(double_angle) << " rad (norm error " << double(double_norm)
                                    << "), float " << double(float_angle) << " rad (norm error "
                                    << double(float_norm) << ")");
  CHECK(double_angle < 1e-12L);
  CHECK(double_norm < 1e-14L);
  CHECK(float_angle < 2e-6L);
  CHECK(float_norm < 1e-6L);
}

TEST_CASE("kernels: names, selection, refusal of kernels the CPU lacks, agreement", "[resample][kernel]") {
  for (ResampleKernel kernel : {ResampleKernel::portable, ResampleKernel::avx2, ResampleKernel::avx512})
    CHECK(parse_resample_kernel(to_string(kernel)) == kernel);
  CHECK_FALSE(parse_resample_kernel("sse2"));
  CHECK_FALSE(parse_resample_kernel(""));
  const std::vector<ResampleKernel> supported = supported_resample_kernels();
  REQUIRE(supported.front() == ResampleKernel::portable);
  CHECK(best_resample_kernel() == supported.back());
  std::string names;
  for (ResampleKernel kernel : supported) names += std::string(" ") + to_string(kernel);
  WARN("kernels this CPU runs:" << names);
  for (ResampleKernel kernel : {ResampleKernel::avx2, ResampleKernel::avx512}) {
    if (resample_kernel_supported(kernel)) continue;
    const ResampleKernel before = active_resample_kernel();
    CHECK_FALSE(use_resample_kernel(kernel));
    CHECK(active_resample_kernel() == before);
  }
  // Every kernel computes the same math: on the same blocks, results agree
  // to within rounding. Not at a half turn (a.b within rounding of 0): there
  // the two shortest paths are both right, and which one a kernel takes
  // depends on the last bit of its |b - a| and |b + a| (with or without FMA).
  std::mt19937_64 rng(77);
  detail::SlerpBlock<double> portable_block, block;
  constexpr int lanes = detail::SlerpBlock<double>::lanes;
  std::size_t half_turns = 0;
  for (int round = 0; round < 200; ++round) {
    for (int lane = 0; lane < lanes; ++lane) {
      const Case c = random_case(rng, static_cast<std::size_t>(round * lanes + lane));
      detail::set_lane(portable_block, lane, c.a, c.b, static_cast<std::int64_t>(c.t * 1e9), 1'000'000'000);
    }
    REQUIRE(use_resample_kernel(ResampleKernel::portable));
    detail::slerp_block(portable_block);
    for (ResampleKernel kernel : supported) {
      INFO("kernel " << to_string(kernel));
      block = portable_block;
      REQUIRE(use_resample_kernel(kernel));
      detail::slerp_block(block);
      for (int lane = 0; lane < lanes; ++lane) {
        const double dot =
            detail::lane_input_a(block, lane)
                .coeffs()
                .dot(Quaterniond(block.bw(lane), block.bx(lane), block.by(lane), block.bz(lane)).coeffs());
        if (std::abs(dot) < 1e-9) {
          ++half_turns;
          continue;
        }
        CHECK(angular_distance(detail::lane_result(block, lane), detail::lane_result(portable_block, lane)) <
              1e-13);
      }
    }
  }
  // random_case's family 6 (exact half turns) and the closest of family 5: about 15% of the lanes.
  CHECK(half_turns < 200 * lanes / 5 * supported.size());
  REQUIRE(use_resample_kernel(best_resample_kernel()));
}

namespace {

/// Brute-force eq. (5): start + floor(k * numerator / denominator) in 128 bits.
Nanoseconds grid_oracle(Nanoseconds start, std::int64_t numerator, std::int64_t denominator, std::int64_t k) {
  __extension__ typedef __int128 int128;
  const int128 product = int128(k) * numerator;
  int128 q = product / denominator;
  if (product % denominator != 0 && product < 0) --q;
  return start + Nanoseconds(static_cast<std::int64_t>(q));
}

/// Independent eq. (6) oracle in long double: linear bracket search, exact
/// slerp (presentpostures::slerp<long double>), the documented edge rules.
struct OracleFrame {
  FrameStatus status;
  QuaternionL q;
};

OracleFrame oracle_frame(const std::vector<Nanoseconds>& times, const std::vector<Quaterniond>& samples,
                         Nanoseconds t, std::optional<Nanoseconds> max_gap) {
  if (times.empty()) return {FrameStatus::no_samples, {}};
  if (t < times.front()) return {FrameStatus::before_first, {}};
  if (t > times.back()) return {FrameStatus::after_last, {}};
  if (t == times.back()) return {FrameStatus::valid, to_long(samples.back())};
  const auto n = static_cast<std::size_t>(std::upper_bound(times.begin(), times.end(), t) - times.begin());
  if (max_gap && times[n] - times[n - 1] > *max_gap && t != times[n - 1]) return {FrameStatus::gap, {}};
  const long double fraction = static_cast<long double>((t - times[n - 1]).count()) /
                               static_cast<long double>((times[n] - times[n - 1]).count());
  return {FrameStatus::valid, slerp(to_long(samples[n - 1]), to_long(samples[n]), fraction)};
}

/// A random irregular stream: rate_hz with +-jitter, random steps up to
/// max_step_rad (beyond 90 degrees the hemisphere flips matter), random gaps.
struct RandomStream {
  std::vector<Nanoseconds> times;
  std::vector<Quaterniond> samples;
};

RandomStream random_stream(std::mt19937_64& rng, Nanoseconds first, double rate_hz, std::size_t count,
                           double max_step_rad) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  RandomStream s;
  Quaterniond q = random_unit(rng);
  Nanoseconds t = first;
  for (std::size_t i = 0; i < count; ++i) {
    s.times.push_back(t);
    // Random sign: the resampler must keep the hemisphere itself.
    s.samples.push_back(unit(rng) < 0.5 ? q : Quaterniond(-q.coeffs()));
    q = perturbed(q, max_step_rad * unit(rng), rng);
    double step = 1e9 / rate_hz * (0.5 + unit(rng));
    if (unit(rng) < 0.03) step *= 8;  // a dropout
    t += Nanoseconds(std::max<std::int64_t>(1, static_cast<std::int64_t>(step)));
  }
  return s;
}

template <class Scalar>
OrientationSeries<Scalar> to_series(const RandomStream& s) {
  OrientationSeries<Scalar> series;
  for (std::size_t i = 0; i < s.times.size(); ++i)
    REQUIRE(series.push(s.times[i], cast<Scalar>(s.samples[i])) == SampleStatus::accepted);
  return series;
}

template <class Scalar>
bool same_bits(const Quaternion<Scalar>& a, const Quaternion<Scalar>& b) {
  return a.coeffs() == b.coeffs();
}

}  // namespace

TEST_CASE("eq. (5): grid times are exact, also for rational frame times", "[resample][grid]") {
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<std::int64_t> start_ns(-1'000'000'000'000, 1'000'000'000'000);
  for (const auto& [numerator, denominator] : std::vector<std::pair<std::int64_t, std::int64_t>>{
           {3'500'000, 1}, {1'000'000'000, 30}, {1'000'000'000, 7}, {1, 3}}) {
    const Nanoseconds start(start_ns(rng));
    const FrameGrid grid(start, numerator, denominator);
    for (std::int64_t k :
         {std::int64_t(-1000), std::int64_t(-1), std::int64_t(0), std::int64_t(1), std::int64_t(29),
          std::int64_t(30), std::int64_t(1'000'000), std::int64_t(108'000'000)})
      CHECK(grid.time(k) == grid_oracle(start, numerator, denominator, k));
    // The cursor walks the same times without accumulating rounding.
    auto cursor = grid.cursor(-50);
    for (int i = 0; i < 10'000; ++i, cursor.next()) {
      REQUIRE(cursor.time() == grid_oracle(start, numerator, denominator, cursor.index()));
    }
    // advance(n) is n times next().
    for (const std::int64_t n :
         {std::int64_t(0), std::int64_t(1), std::int64_t(7), std::int64_t(64), std::int64_t(1'000'003)}) {
      auto jumped = grid.cursor(-3);
      jumped.advance(n);
      REQUIRE(jumped.index() == n - 3);
      CHECK(jumped.time() == grid_oracle(start, numerator, denominator, n - 3));
      jumped.next();
      CHECK(jumped.time() == grid_oracle(start, numerator, denominator, n - 2));
    }
    auto far = grid.cursor(107'999'000);
    for (int i = 0; i < 2000; ++i) far.next();
    CHECK(far.time() == grid_oracle(start, numerator, denominator, 108'001'000));
    // first_at_or_after / last_at_or_before against a search.
    std::uniform_int_distribution<std::int64_t> offset(-100'000'000, 100'000'000);
    for (int i = 0; i < 500; ++i) {
      const Nanoseconds t = start + Nanoseconds(offset(rng));
      const std::int64_t first = grid.first_at_or_after(t);
      CHECK(grid.time(first) >= t);
      CHECK(grid.time(first - 1) < t);
      const std::int64_t last = grid.last_at_or_before(t);
      CHECK(grid.time(last) <= t);
      CHECK(grid.time(last + 1) > t);
    }
  }
  // 30 Hz over an hour: frame 108000 is exactly one hour later (a rounded
  // 33333333 ns step would be 36 us short).
  const FrameGrid thirty = FrameGrid::from_rate(Nanoseconds(0), 30);
  CHECK(thirty.time(108'000) == std::chrono::hours(1));
  CHECK(thirty.time(1) == Nanoseconds(33'333'333));
  CHECK(thirty.time(2) == Nanoseconds(66'666'666));
  CHECK(thirty.time(3) == Nanoseconds(100'000'000));
}

TEMPLATE_TEST_CASE("batch resampling matches a long double oracle on random irregular streams", "[resample]",
                   double, float) {
  EACH_KERNEL();
  using Scalar = TestType;
  const long double tolerance = std::is_same_v<Scalar, double> ? 1e-12L : 2e-6L;
  std::mt19937_64 rng(77);
  long double worst = 0;
  for (int round = 0; round < 40; ++round) {
    const double max_step = round % 4 == 0 ? 3.0 : 0.3;  // some streams turn > 90 degrees per sample
    const RandomStream stream =
        random_stream(rng, Nanoseconds(1'000'000 * round), 20 + 10 * round, 300, max_step);
    const OrientationSeries<Scalar> series = to_series<Scalar>(stream);
    std::vector<Quaterniond>
        stored;  // what the resampler interpolates (normalised, aligned), as the oracle's input
    for (const auto& q : series.samples()) stored.push_back(q.template cast<double>());
    const std::optional<Nanoseconds> max_gap =
        round % 2
            ? std::optional<Nanoseconds>(Nanoseconds(static_cast<std::int64_t>(3e9 / (20 + 10 * round))))
            : std::nullopt;
    const FrameGrid grid(stream.times.front() - 7ms, 1'000'000'000, 25 + 3 * round);
    const std::int64_t first_frame = -3;
    const std::size_t frames =
        static_cast<std::size_t>(grid.last_at_or_before(stream.times.back()) + 5 - first_frame);
    std::vector<Quaternion<Scalar>> out(frames);
    std::vector<FrameStatus> status(frames);
    resample_channel(grid, first_frame, frames, series.times().data(), series.samples().data(), series.size(),
                     GapPolicy{max_gap}, out.data(), status.data());
    std::optional<Quaternion<Scalar>> previous;
    for (std::size_t i = 0; i < frames; ++i) {
      const Nanoseconds t = grid.time(first_frame + static_cast<std::int64_t>(i));
      const OracleFrame expected = oracle_frame(stream.times, stored, t, max_gap);
      REQUIRE(status[i] == expected.status);
      if (status[i] != FrameStatus::valid) {
        CHECK(std::isnan(out[i].w()));
        continue;
      }
      worst = std::max(worst, angular_distance(to_long(out[i]), expected.q));
      CHECK(std::abs(out[i].norm() - Scalar(1)) < 10 * std::numeric_limits<Scalar>::epsilon());
      if (previous)
        CHECK(out[i].coeffs().dot(previous->coeffs()) >= Scalar(0));  // output hemisphere continuity
      previous = out[i];
    }
  }
  WARN("max deviation of the " << (std::is_same_v<Scalar, double> ? "double" : "float")
                               << " resampler from long double slerp: " << double(worst) << " rad");
  CHECK(worst < tolerance);
}

TEMPLATE_TEST_CASE("streaming and batch give bit-identical frames, multi-rate and multi-channel",
                   "[resample]", double, float) {
  EACH_KERNEL();
  using Scalar = TestType;
  std::mt19937_64 rng(123);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int round = 0; round < 12; ++round) {
    const std::size_t channel_count = 1 + static_cast<std::size_t>(round % 4);
    std::vector<RandomStream> streams;
    std::vector<OrientationSeries<Scalar>> series;
    for (std::size_t c = 0; c < channel_count; ++c) {
      // Different rates (Kinect 30 Hz, watches 50-100 Hz) and start times.
      streams.push_back(random_stream(rng, Nanoseconds(static_cast<std::int64_t>(4e8 * unit(rng))),
                                      30.0 + 70.0 * unit(rng), 150 + 50 * c, 0.5));
      series.push_back(to_series<Scalar>(streams.back()));
    }
    const GapPolicy gap = round % 3 == 0 ? GapPolicy::invalid_beyond(60ms) : GapPolicy::interpolate_always();
    const FrameGrid grid =
        round % 2 ? FrameGrid::from_rate(Nanoseconds(0), 60) : FrameGrid(Nanoseconds(0), 8ms);
    const ResampledFrames<Scalar> batch = resample(grid, series, 0, gap);

    typename StreamingResampler<Scalar>::Options options;
    options.gap = gap;
    StreamingResampler<Scalar> streaming(grid, channel_count, options);
    // Interleave the channels by sample time (as arrival would), pulling at random moments.
    std::vector<std::size_t> next(channel_count, 0);
    std::vector<Frame<Scalar>> frames;
    Frame<Scalar> frame;
    while (true) {
      std::size_t best = channel_count;
      for (std::size_t c = 0; c < channel_count; ++c)
        if (next[c] < streams[c].times.size() &&
            (best == channel_count || streams[c].times[next[c]] < streams[best].times[next[best]]))
          best = c;
      if (best == channel_count) break;
      CHECK(streaming.push(best, streams[best].times[next[best]],
                           cast<Scalar>(streams[best].samples[next[best]])) == SampleStatus::accepted);
      if (++next[best] == streams[best].times.size()) streaming.close(best);
      if (unit(rng) < 0.3)
        while (streaming.pull(frame)) frames.push_back(frame);
    }
    streaming.close_all();
    while (streaming.pull(frame)) frames.push_back(frame);
    CHECK_FALSE(streaming.pull(frame));

    REQUIRE(frames.size() == batch.frame_count);
    CHECK(streaming.missing_frames() == 0);
    std::size_t valid = 0;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      REQUIRE(frames[i].index == static_cast<std::int64_t>(i));
      CHECK(frames[i].time == grid.time(static_cast<std::int64_t>(i)));
      for (std::size_t c = 0; c < channel_count; ++c) {
        REQUIRE(frames[i].status[c] == batch.status_at(i, c));
        if (frames[i].status[c] != FrameStatus::valid) continue;
        ++valid;
        CHECK(same_bits(frames[i].q[c], batch.at(i, c)));
      }
    }
    CHECK(valid > 100);
  }
}

// Streams that stress the batch staging (dense bursts, gaps on a rational
// grid, half turns whose hemisphere test is a dot of about 0): batch and
// streaming must still agree bit for bit, per kernel.
TEMPLATE_TEST_CASE("batch and streaming agree bit for bit on dense bursts, gaps and half turns", "[resample]",
                   double, float) {
  EACH_KERNEL();
  using Scalar = TestType;
  std::mt19937_64 rng(2024);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  struct Scenario {
    const char* name;
    RandomStream stream;
    FrameGrid grid;
    GapPolicy gap;
  };
  std::vector<Scenario> scenarios;
  // Dense bursts (400 Hz) inside a 50 Hz stream onto 60 Hz: the sample
  // window of a group of frames overflows in the bursts only.
  {
    RandomStream s;
    Quaterniond q = random_unit(rng);
    Nanoseconds t(5'000'000);
    for (int i = 0; i < 3000; ++i) {
      s.times.push_back(t);
      s.samples.push_back(q);
      q = perturbed(q, 0.2 * unit(rng), rng);
      const bool burst = (i / 200) % 2 == 1;
      t += Nanoseconds(static_cast<std::int64_t>((burst ? 2.5e6 : 2e7) * (0.7 + 0.6 * unit(rng))));
    }
    scenarios.push_back({"dense bursts", s, FrameGrid(Nanoseconds(0), Nanoseconds(16'666'667)),
                         GapPolicy::interpolate_always()});
  }
  // Gaps: 8x dropouts, marked beyond 45 ms, on a rational 60 Hz grid.
  scenarios.push_back({"gaps, rational grid", random_stream(rng, Nanoseconds(3'000'000), 50.0, 3000, 0.4),
                       FrameGrid::from_rate(Nanoseconds(0), 60), GapPolicy::invalid_beyond(45ms)});
  // Half turns: samples 10 ms apart, most turned by pi about z from the last
  // (90 degrees in 4-D; every fifth is at 0.3 i rad instead). Frames at the
  // samples have consecutive dots of 0 within rounding, so their groups fall
  // back; frames between them (a 5 ms grid starting 4 ms in) have clear
  // dots and go the vector way.
  {
    RandomStream s;
    const Quaterniond base = random_unit(rng);
    for (int i = 0; i < 2000; ++i) {
      s.times.push_back(Nanoseconds(10'000'000) * i);
      const double angle = (i % 5 == 4 ? 0.3 : 3.14159265358979323846) * i;
      s.samples.push_back(base * Quaterniond(Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ())));
    }
    scenarios.push_back(
        {"half turns, exact hits", s, FrameGrid(Nanoseconds(0), 10ms), GapPolicy::interpolate_always()});
    scenarios.push_back(
        {"half turns between", s, FrameGrid(Nanoseconds(4'000'000), 5ms), GapPolicy::interpolate_always()});
  }
  for (const Scenario& scenario : scenarios) {
    INFO(scenario.name);
    std::vector<OrientationSeries<Scalar>> series{to_series<Scalar>(scenario.stream)};
    const ResampledFrames<Scalar> batch = resample(scenario.grid, series, 0, scenario.gap);
    typename StreamingResampler<Scalar>::Options options;
    options.gap = scenario.gap;
    StreamingResampler<Scalar> streaming(scenario.grid, 1, options);
    std::vector<Frame<Scalar>> frames;
    Frame<Scalar> frame;
    for (std::size_t i = 0; i < scenario.stream.times.size(); ++i) {
      REQUIRE(streaming.push(0, scenario.stream.times[i], cast<Scalar>(scenario.stream.samples[i])) ==
              SampleStatus::accepted);
      while (streaming.pull(frame)) frames.push_back(frame);
    }
    streaming.close_all();
    while (streaming.pull(frame)) frames.push_back(frame);
    REQUIRE(frames.size() == batch.frame_count);
    std::size_t valid = 0, gaps = 0, mismatches = 0;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      REQUIRE(frames[i].status[0] == batch.status_at(i, 0));
      if (frames[i].status[0] == FrameStatus::gap) ++gaps;
      if (frames[i].status[0] != FrameStatus::valid) continue;
      ++valid;
      if (!same_bits(frames[i].q[0], batch.at(i, 0))) ++mismatches;
      if (i > 0 && batch.status_at(i - 1, 0) == FrameStatus::valid)
        CHECK(batch.at(i, 0).coeffs().dot(batch.at(i - 1, 0).coeffs()) >= Scalar(0));
    }
    CHECK(mismatches == 0);
    CHECK(valid > 1000);
    if (scenario.gap.max_gap) CHECK(gaps > 10);
  }
}

TEST_CASE("edges: no extrapolation, exact sample hits, one sample, gaps, refused samples", "[resample]") {
  EACH_KERNEL();
  const Quaterniond a = Quaterniond::Identity();
  const Quaterniond b(Eigen::AngleAxisd(1.0, Eigen::Vector3d::UnitZ()));
  const Quaterniond c(Eigen::AngleAxisd(2.0, Eigen::Vector3d::UnitZ()));
  OrientationSeriesd series;
  CHECK(series.push(100ms, a) == SampleStatus::accepted);
  CHECK(series.push(100ms, b) == SampleStatus::duplicate_time);
  CHECK(series.push(90ms, b) == SampleStatus::out_of_order);
  CHECK(series.push(110ms, Quaterniond(0, 0, 0, 0)) == SampleStatus::zero);
  CHECK(series.push(110ms, Quaterniond(std::nan(""), 0, 0, 0)) == SampleStatus::not_finite);
  CHECK(series.push(200ms, Quaterniond(-2 * b.coeffs())) ==
        SampleStatus::accepted);  // normalised, sign aligned
  CHECK(series.push(400ms, c) == SampleStatus::accepted);
  CHECK(series.counts().accepted == 3);
  CHECK(series.counts().refused() == 4);
  CHECK(series.samples()[1].coeffs().isApprox(b.coeffs()));

  const FrameGrid grid(Nanoseconds(0), 50ms);  // frames at 0, 50, ..., 400, 450
  const auto frames =
      resample(grid, std::vector<OrientationSeriesd>{series}, 0, 10, GapPolicy::invalid_beyond(150ms));
  const std::vector<FrameStatus> expected{
      FrameStatus::before_first, FrameStatus::before_first, FrameStatus::valid, FrameStatus::valid,
      FrameStatus::valid,        FrameStatus::gap,          FrameStatus::gap,   FrameStatus::gap,
      FrameStatus::valid,        FrameStatus::after_last};
  for (std::size_t i = 0; i < expected.size(); ++i) CHECK(frames.status_at(i, 0) == expected[i]);
  CHECK(angular_distance(frames.at(2, 0), a) < 1e-15);  // exactly the first sample (t = 0)
  CHECK(angular_distance(frames.at(3, 0), Quaterniond(Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()))) <
        1e-15);
  CHECK(angular_distance(frames.at(4, 0), b) < 1e-15);  // a sample time inside the gap is still that sample
  CHECK(angular_distance(frames.at(8, 0), c) < 1e-15);  // the last sample exactly
  CHECK(std::isnan(frames.at(9, 0).x()));

  // The paper's default interpolates across the gap.
  const auto paper = resample(grid, std::vector<OrientationSeriesd>{series}, 0, 10);
  CHECK(paper.status_at(6, 0) == FrameStatus::valid);
  CHECK(angular_distance(paper.at(6, 0), Quaterniond(Eigen::AngleAxisd(1.5, Eigen::Vector3d::UnitZ()))) <
        1e-14);

  // One sample: only a frame exactly on it is valid.
  OrientationSeriesd single;
  single.push(100ms, b);
  const auto one = resample(grid, std::vector<OrientationSeriesd>{single, OrientationSeriesd{}});
  REQUIRE(one.frame_count == 3);
  CHECK(one.status_at(2, 0) == FrameStatus::valid);
  CHECK(same_bits(one.at(2, 0), b));
  CHECK(one.status_at(1, 0) == FrameStatus::before_first);
  CHECK(one.status_at(2, 1) == FrameStatus::no_samples);

  // Streaming: the same statuses, and refused samples are counted.
  StreamingResamplerd streaming(grid, 1, {GapPolicy::invalid_beyond(150ms), 0, 1 << 16});
  CHECK(streaming.push(0, 100ms, a) == SampleStatus::accepted);
  CHECK(streaming.push(0, 100ms, a) == SampleStatus::duplicate_time);
  CHECK(streaming.push(0, 200ms, b) == SampleStatus::accepted);
  CHECK(streaming.push(0, 250ms, Quaterniond(0, 0, 0, 0)) == SampleStatus::zero);
  CHECK(streaming.push(0, 400ms, c) == SampleStatus::accepted);
  streaming.close(0);
  Frame<double> frame;
  std::vector<FrameStatus> statuses;
  while (streaming.pull(frame)) statuses.push_back(frame.status[0]);
  CHECK(statuses == std::vector<FrameStatus>(expected.begin(), expected.end() - 1));
  CHECK(streaming.sample_counts(0).refused() == 2);
}

TEST_CASE("antipodal and near-identical neighbours stay exact through the resampler", "[resample]") {
  EACH_KERNEL();
  OrientationSeriesd series;
  const Quaterniond q(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()));
  series.push(0ms, q);
  series.push(10ms, Quaterniond(-q.coeffs()));  // the same rotation, other sign
  series.push(20ms, Quaterniond(q * Quaterniond(Eigen::AngleAxisd(1e-13, Eigen::Vector3d::UnitX()))));
  series.push(30ms,
              Quaterniond(q * Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()))));  // 180 deg
  const auto frames = resample(FrameGrid(Nanoseconds(0), 1ms), std::vector<OrientationSeriesd>{series});
  REQUIRE(frames.frame_count == 31);
  for (std::size_t i = 0; i <= 20; ++i) CHECK(angular_distance(frames.at(i, 0), q) < 1e-12);
  CHECK(angular_distance(
            frames.at(25, 0),
            Quaterniond(q * Quaterniond(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY())))) < 1e-12);
  for (std::size_t i = 1; i < frames.frame_count; ++i)
    CHECK(frames.at(i, 0).coeffs().dot(frames.at(i - 1, 0).coeffs()) >= 0);
}

TEST_CASE("a lagging channel is bounded by max_pending_frames and marked missing", "[resample]") {
  EACH_KERNEL();
  StreamingResamplerd streaming(FrameGrid(Nanoseconds(0), 10ms), 2, {GapPolicy{}, 0, 50});
  for (int i = 0; i <= 200; ++i) streaming.push(0, std::chrono::milliseconds(5 * i), Quaterniond::Identity());
  CHECK(streaming.missing_frames() > 0);
  Frame<double> frame;
  std::size_t pulled = 0;
  while (streaming.pull(frame)) {
    CHECK(frame.status[0] == FrameStatus::valid);
    CHECK(frame.status[1] == FrameStatus::missing);
    ++pulled;
  }
  CHECK(pulled == streaming.missing_frames());
  CHECK(streaming.pending_frames() <= 50);
}

namespace {

struct Recording {
  std::vector<Nanoseconds> times;
  std::vector<Quaterniond> q;  // NaN where the tracker lost the target
};

Recording read_broad() {
  std::ifstream file(test::data_path("broad_07_fast_rotation_B.csv"));
  REQUIRE(file);
  io::CsvReader csv(file, "broad_07_fast_rotation_B.csv");
  csv.read_header();
  const std::size_t t = csv.column("t_ms"), w = csv.column("opt_qw"), x = csv.column("opt_qx"),
                    y = csv.column("opt_qy"), z = csv.column("opt_qz");
  Recording r;
  while (csv.next_row()) {
    r.times.push_back(csv.milliseconds(t));
    r.q.push_back(from_wxyz(csv.number(w), csv.number(x), csv.number(y), csv.number(z)));
  }
  return r;
}

double degrees(long double radians) {
  return static_cast<double>(radians * 180.0L / 3.14159265358979323846L);
}

}  // namespace

TEST_CASE("BROAD 285.7 Hz optical truth: downsample to irregular 30 Hz, resample back", "[resample][data]") {
  EACH_KERNEL();
  const Recording truth = read_broad();
  REQUIRE(truth.times.size() == 52518);
  // 3.5 ms per sample, exactly.
  CHECK(truth.times[1] - truth.times[0] == 3500us);
  std::size_t dropouts = 0;
  for (const auto& q : truth.q) dropouts += check_quaternion(q) != QuaternionProblem::none;
  CHECK(dropouts == 1594);

  // An irregular ~30 Hz stream: the truth sample nearest to 33.3 ms * i plus
  // up to +-8 ms of jitter; optical dropouts (nan rows) are simply missing.
  std::mt19937_64 rng(30);
  std::uniform_int_distribution<int> jitter(-2, 2);  // samples of 3.5 ms
  OrientationSeriesd stream;
  std::vector<std::size_t> kept;
  for (std::size_t i = 0;; ++i) {
    const long long index =
        static_cast<long long>(std::llround(static_cast<double>(i) * (1000.0 / 30.0) / 3.5)) + jitter(rng);
    if (index < 0) continue;
    if (static_cast<std::size_t>(index) >= truth.times.size()) break;
    const auto n = static_cast<std::size_t>(index);
    if (!kept.empty() && n <= kept.back()) continue;
    const SampleStatus status = stream.push(truth.times[n], truth.q[n]);
    if (status == SampleStatus::accepted)
      kept.push_back(n);
    else
      CHECK(status == SampleStatus::not_finite);
  }
  REQUIRE(stream.size() > 5000);

  // Resample back onto the 285.7 Hz grid.
  const FrameGrid grid(truth.times.front(), 3500us);
  const auto frames = resample(grid, std::vector<OrientationSeriesd>{stream});
  REQUIRE(frames.frame_count <= truth.times.size());
  std::vector<Quaterniond> stored(stream.samples().begin(), stream.samples().end());
  long double worst_vs_exact = 0, worst_on_kept = 0;
  std::vector<double> error_deg, hold_error_deg;
  std::size_t n = 0;
  for (std::size_t k = 0; k < frames.frame_count; ++k) {
    const Nanoseconds t = frames.time(grid, k);
    REQUIRE(t == truth.times[k]);
    const OracleFrame exact = oracle_frame(stream.times(), stored, t, std::nullopt);
    REQUIRE(frames.status_at(k, 0) == exact.status);
    if (exact.status != FrameStatus::valid) continue;
    worst_vs_exact = std::max(worst_vs_exact, angular_distance(to_long(frames.at(k, 0)), exact.q));
    while (n + 1 < stream.size() && stream.times()[n + 1] <= t) ++n;
    if (check_quaternion(truth.q[k]) != QuaternionProblem::none) continue;  // no truth in a dropout
    error_deg.push_back(degrees(angular_distance(to_long(frames.at(k, 0)), to_long(truth.q[k]))));
    hold_error_deg.push_back(degrees(angular_distance(to_long(stream.samples()[n]), to_long(truth.q[k]))));
    if (stream.times()[n] == t)
      worst_on_kept =
          std::max(worst_on_kept, angular_distance(to_long(frames.at(k, 0)), to_long(truth.q[k])));
  }
  const auto stats = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    double sum = 0;
    for (double e : v) sum += e;
    return std::array<double, 4>{sum / static_cast<double>(v.size()), v[v.size() / 2], v[v.size() * 95 / 100],
                                 v.back()};
  };
  const auto slerp_stats = stats(error_deg);
  const auto hold_stats = stats(hold_error_deg);
  WARN("BROAD 07: " << stream.size() << " samples at ~30 Hz resampled to " << error_deg.size()
                    << " truth frames at 285.7 Hz. Error vs optical truth (deg): mean " << slerp_stats[0]
                    << ", median " << slerp_stats[1] << ", p95 " << slerp_stats[2] << ", max "
                    << slerp_stats[3] << "; zero-order hold: mean " << hold_stats[0] << ", p95 "
                    << hold_stats[2] << ". Max deviation from exact slerp: " << double(worst_vs_exact)
                    << " rad");
  CHECK(worst_vs_exact < 1e-12L);
  CHECK(worst_on_kept < 1e-12L);                // at kept sample times the output is the truth itself
  CHECK(slerp_stats[0] < 0.5 * hold_stats[0]);  // interpolation beats holding the last sample
  CHECK(slerp_stats[2] < 0.5 * hold_stats[2]);

  // The optical dropouts are the first 791 and the last 803 rows: frames
  // there are before_first / not produced, never extrapolated.
  CHECK(stream.times().front() >= truth.times[791]);
  for (std::size_t k = 0; k < 791; ++k) REQUIRE(frames.status_at(k, 0) == FrameStatus::before_first);
  CHECK(frames.frame_count == kept.back() + 1);
  CHECK(kept.back() < truth.times.size() - 803);

  // A gap policy below the stream's longest steps (33.3 ms +- 2 samples of
  // jitter) invalidates exactly the frames between samples further apart.
  const auto strict =
      resample(grid, std::vector<OrientationSeriesd>{stream}, 0, GapPolicy::invalid_beyond(40ms));
  std::size_t gap_frames = 0, expected_gap_frames = 0;
  for (std::size_t k = 0; k < strict.frame_count; ++k) {
    gap_frames += strict.status_at(k, 0) == FrameStatus::gap;
    expected_gap_frames +=
        oracle_frame(stream.times(), stored, strict.time(grid, k), 40ms).status == FrameStatus::gap;
  }
  CHECK(gap_frames > 1000);
  CHECK(gap_frames == expected_gap_frames);
}

TEST_CASE("Kinect RelativeTime ticks (laban): a dropped frame, through the 30 Hz grid", "[resample][data]") {
  EACH_KERNEL();
  std::ifstream file(test::data_path("laban_kinect_drawlines.csv"));
  REQUIRE(file);
  std::vector<Nanoseconds> times;
  std::string line;
  while (std::getline(file, line))
    times.push_back(from_kinect_ticks(std::stoll(line.substr(0, line.find(',')))));
  REQUIRE(times.size() == 213);
  std::vector<Nanoseconds> long_steps;
  for (std::size_t i = 1; i < times.size(); ++i) {
    REQUIRE(times[i] > times[i - 1]);
    if (times[i] - times[i - 1] > 50ms) long_steps.push_back(times[i] - times[i - 1]);
  }
  // Five dropped frames (tests/data/README.md mentions one): steps of two frame periods.
  REQUIRE(long_steps.size() == 5);
  for (const Nanoseconds step : long_steps) CHECK(to_milliseconds(step) == Approx(66.7).margin(1.0));

  // A constant-rate rotation: slerp between its samples is exact, so the
  // resampled frames must equal the rotation at the frame times.
  const Eigen::Vector3d axis = Eigen::Vector3d(1, 1, 0).normalized();
  const auto rotation_at = [&](Nanoseconds t) {
    return Quaterniond(Eigen::AngleAxisd(1.3 * to_milliseconds(t - times.front()) * 1e-3, axis));
  };
  OrientationSeriesd series;
  for (const Nanoseconds t : times) REQUIRE(series.push(t, rotation_at(t)) == SampleStatus::accepted);
  const FrameGrid grid = FrameGrid::from_rate(times.front(), 30);
  const auto frames = resample(grid, std::vector<OrientationSeriesd>{series});
  CHECK(frames.frame_count == static_cast<std::size_t>(grid.last_at_or_before(times.back()) + 1));
  double worst = 0;
  for (std::size_t k = 0; k < frames.frame_count; ++k) {
    REQUIRE(frames.status_at(k, 0) == FrameStatus::valid);
    worst = std::max(worst, angular_distance(frames.at(k, 0), rotation_at(frames.time(grid, k))));
  }
  CHECK(worst < 1e-9);  // limited by double rounding of the angle-axis construction over 7 s
  // With max_gap 50 ms exactly the frames inside the dropped frames' 67 ms are invalid.
  const auto strict =
      resample(grid, std::vector<OrientationSeriesd>{series}, 0, GapPolicy::invalid_beyond(50ms));
  std::size_t gaps = 0;
  for (std::size_t k = 0; k < strict.frame_count; ++k)
    if (strict.status_at(k, 0) == FrameStatus::gap) {
      ++gaps;
      const Nanoseconds t = strict.time(grid, k);
      bool inside = false;
      for (std::size_t i = 1; i < times.size(); ++i)
        inside = inside || (times[i] - times[i - 1] > 50ms && t > times[i - 1] && t < times[i]);
      CHECK(inside);
    }
  CHECK(gaps >= 5);
  CHECK(gaps <= 3 * long_steps.size());  // at most 3 frames 33.3 ms apart fit in a 67.1 ms step
}

TEST_CASE("Android rotation-vector timestamps (epoch ms, jitter) through grid and resampler",
          "[resample][data]") {
  EACH_KERNEL();
  const test::AndroidRotationVector recording = test::read_android_rotation_vector();
  const std::vector<Nanoseconds>& times = recording.times;
  const std::vector<Quaterniond>& raw = recording.earth_q_sensor;
  OrientationSeriesd series;
  for (std::size_t i = 0; i < times.size(); ++i)
    CHECK(series.push(times[i], raw[i]) == SampleStatus::accepted);
  REQUIRE(series.size() == 267);
  Nanoseconds shortest = 1h, longest{};
  for (std::size_t i = 1; i < times.size(); ++i) {
    shortest = std::min(shortest, times[i] - times[i - 1]);
    longest = std::max(longest, times[i] - times[i - 1]);
  }
  CHECK(shortest == 15ms);
  CHECK(longest == 22ms);

  // 60 Hz frames from the first timestamp (1.76e18 ns since the epoch: int64 ns still exact).
  const FrameGrid grid = FrameGrid::from_rate(times.front(), 60);
  const auto frames = resample(grid, std::vector<OrientationSeriesd>{series});
  std::vector<Quaterniond> stored(series.samples().begin(), series.samples().end());
  long double worst = 0;
  for (std::size_t k = 0; k < frames.frame_count; ++k) {
    const OracleFrame exact = oracle_frame(times, stored, frames.time(grid, k), std::nullopt);
    REQUIRE(frames.status_at(k, 0) == exact.status);
    REQUIRE(exact.status == FrameStatus::valid);
    worst = std::max(worst, angular_distance(to_long(frames.at(k, 0)), exact.q));
  }
  CHECK(worst < 1e-12L);
  CHECK(frames.frame_count == static_cast<std::size_t>(grid.last_at_or_before(times.back()) + 1));

  StreamingResamplerd live(grid, 1);
  Frame<double> frame;
  std::size_t emitted = 0;
  for (std::size_t i = 0; i < times.size(); ++i) {
    live.push(0, times[i], raw[i]);
    while (live.pull(frame)) {
      CHECK(same_bits(frame.q[0], frames.at(emitted, 0)));
      ++emitted;
    }
  }
  live.close_all();
  while (live.pull(frame)) ++emitted;
  CHECK(emitted == frames.frame_count);
}
