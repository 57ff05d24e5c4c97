// latency.hpp against synthetic signals whose delay is known: a bone turning
// smoothly about changing axes, seen by a "watch" (its orientation times
// arbitrary coordinate and bone offsets, 0.3 degree noise, 50-100 Hz with
// jitter) and a "Kinect" (the bone direction, 30 Hz, 2 degrees of
// direction noise, `delay` late). The offsets cannot matter (|omega| is
// frame-invariant), the noise and the sampling must not bias the lag.

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdint>
#include <presentpostures/latency.hpp>
#include <random>
#include <vector>

using namespace presentpostures;

namespace {

Quaterniond bone_at(double t, double phase) {
  const Eigen::Vector3d v(0.6 * std::sin(0.9 * t + phase) + 0.3 * std::sin(2.3 * t),
                          0.1 * std::sin(1.3 * t + 2 * phase),
                          0.4 * std::cos(0.7 * t + phase) * std::sin(1.9 * t));
  return Quaterniond(Eigen::AngleAxisd(v.norm(), v.normalized()));
}

Quaterniond noise(std::mt19937_64& rng, double sigma_rad) {
  std::normal_distribution<double> n(0, sigma_rad);  // test-only randomness: no cross-compiler contract
  const Eigen::Vector3d v(n(rng), n(rng), n(rng));
  return v.norm() > 0 ? Quaterniond(Eigen::AngleAxisd(v.norm(), v.normalized())) : Quaterniond::Identity();
}

LatencyPaird make_pair(double delay_ms, double seconds, std::uint64_t seed, double motion = 1.0) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  const Quaterniond world_q_earth = noise(rng, 2.0), sensor_q_bone = noise(rng, 2.0);
  const double phase = u(rng) * 6;
  LatencyPaird pair;
  const double rate = 50 + 50 * u(rng);
  for (double t = 0; t < seconds; t += (1 / rate) * (0.9 + 0.2 * u(rng))) {
    const Quaterniond bone = bone_at(motion * t, phase);
    const Quaterniond earth_q_sensor =
        world_q_earth.conjugate() * bone * sensor_q_bone.conjugate() * noise(rng, 0.3 * M_PI / 180);
    pair.watch.emplace_back(Nanoseconds(static_cast<std::int64_t>(t * 1e9)), earth_q_sensor.normalized());
  }
  for (double t = 0; t < seconds; t += 1.0 / 30) {
    const Eigen::Vector3d d =
        (noise(rng, 2.0 * M_PI / 180) * bone_at(motion * t, phase)) * Eigen::Vector3d::UnitY();
    pair.kinect.emplace_back(Nanoseconds(static_cast<std::int64_t>((t + delay_ms * 1e-3) * 1e9)), d);
  }
  return pair;
}

// The error's median and maximum over several seeds per delay: one seed's error says little
// (the coarse method's spread over seeds is larger than its median).
struct ErrorSpread {
  double median_ms = 0, max_ms = 0;
};

ErrorSpread spread(std::vector<double> errors_ms) {
  std::sort(errors_ms.begin(), errors_ms.end());
  return {errors_ms[errors_ms.size() / 2], errors_ms.back()};
}

constexpr std::uint64_t seeds_per_delay = 5;

}  // namespace

TEST_CASE(
    "latency: a known Kinect delay is recovered from speeds alone, median error under 25 ms, none over 50 ms "
    "(coarse: the fallback without calibration)",
    "[latency]") {
  std::uint64_t seed = 7000;
  for (const double delay : {-20.0, 0.0, 30.0, 47.3, 80.0, 150.0}) {
    std::vector<double> errors;
    for (std::uint64_t k = 0; k < seeds_per_delay; ++k) {
      const auto estimate = estimate_kinect_latency<double>({make_pair(delay, 60, ++seed)});
      INFO("delay " << delay << " ms, seed " << seed << ": " << estimate.reason << " correlation "
                    << estimate.correlation);
      REQUIRE(estimate);
      CHECK(estimate.correlation > 0.5);
      errors.push_back(std::abs(to_milliseconds(*estimate.delay) - delay));
    }
    const ErrorSpread e = spread(errors);
    INFO("delay " << delay << " ms: median error " << e.median_ms << " ms, max " << e.max_ms << " ms");
    CHECK(e.median_ms < 25.0);
    CHECK(e.max_ms < 50.0);
  }
}

TEST_CASE(
    "latency: calibrated watch directions give the delay, median error under 2.5 ms, none over 6 ms (a "
    "3-degree-per-axis calibration error biases it by about 1.6 ms)",
    "[latency]") {
  std::uint64_t seed = 9000;
  for (const double delay : {-20.0, 30.0, 80.0, 150.0}) {
    std::vector<double> errors;
    for (std::uint64_t k = 0; k < seeds_per_delay; ++k) {
      // The watch's calibrated bone direction with a calibration error, and the Kinect's, delayed.
      std::mt19937_64 rng(++seed);
      const Quaterniond calibration_error = noise(rng, 3.0 * M_PI / 180);
      const double phase = std::uniform_real_distribution<double>(0, 6)(rng);
      DirectionPaird pair;
      std::uniform_real_distribution<double> u(0, 1);
      for (double t = 0; t < 60; t += 0.01 * (0.9 + 0.2 * u(rng)))
        pair.watch.emplace_back(Nanoseconds(static_cast<std::int64_t>(t * 1e9)),
                                (calibration_error * noise(rng, 0.3 * M_PI / 180) * bone_at(t, phase)) *
                                    Eigen::Vector3d::UnitY());
      for (double t = 0; t < 60; t += 1.0 / 30)
        pair.kinect.emplace_back(
            Nanoseconds(static_cast<std::int64_t>((t + delay * 1e-3) * 1e9)),
            (noise(rng, 2.0 * M_PI / 180) * bone_at(t, phase)) * Eigen::Vector3d::UnitY());
      const auto estimate = estimate_kinect_latency<double>(std::vector<DirectionPaird>{pair});
      INFO("delay " << delay << " ms, seed " << seed << ": " << estimate.reason << " contrast "
                    << estimate.correlation);
      REQUIRE(estimate);
      errors.push_back(std::abs(to_milliseconds(*estimate.delay) - delay));
    }
    const ErrorSpread e = spread(errors);
    INFO("delay " << delay << " ms: median error " << e.median_ms << " ms, max " << e.max_ms << " ms");
    CHECK(e.median_ms < 2.5);
    CHECK(e.max_ms < 6.0);
  }
}

TEST_CASE("latency: two bones pool their pairs", "[latency]") {
  const auto estimate = estimate_kinect_latency<double>({make_pair(41, 20, 3), make_pair(41, 20, 4)});
  REQUIRE(estimate);
  CHECK(estimate.pairs > estimate_kinect_latency<double>({make_pair(41, 20, 3)}).pairs);
  CHECK(std::abs(to_milliseconds(*estimate.delay) - 41) < 25.0);
}

TEST_CASE("latency: refusals name their reason", "[latency]") {
  // Too short: fewer pairs than min_pairs.
  auto estimate = estimate_kinect_latency<double>({make_pair(40, 5, 1)});
  CHECK_FALSE(estimate);
  CHECK(estimate.refusal == LatencyRefusal::too_few_pairs);
  CHECK_FALSE(estimate.reason.empty());
  // A still arm: nothing to align.
  estimate = estimate_kinect_latency<double>({make_pair(40, 60, 1, 0.0)});
  CHECK_FALSE(estimate);
  CHECK(estimate.refusal == LatencyRefusal::too_little_motion);
  // The delay outside the scanned range: the best lag sits at its edge.
  LatencyOptionsd options;
  options.max_lag = std::chrono::milliseconds(0);
  options.min_lag = std::chrono::milliseconds(-100);
  estimate = estimate_kinect_latency<double>(std::vector<LatencyPaird>{make_pair(150, 60, 2)}, options);
  CHECK_FALSE(estimate);
  CHECK(estimate.refusal == LatencyRefusal::at_scan_edge);
  // Unrelated motions: no correlation.
  auto unrelated = make_pair(40, 60, 5);
  unrelated.kinect = make_pair(40, 60, 6, 1.7).kinect;
  estimate = estimate_kinect_latency<double>({unrelated});
  CHECK_FALSE(estimate);
  CHECK(estimate.refusal == LatencyRefusal::weak_correlation);
  // Nothing at all.
  estimate = estimate_kinect_latency<double>(std::vector<LatencyPaird>{});
  CHECK_FALSE(estimate);
  CHECK(estimate.refusal == LatencyRefusal::too_few_pairs);
}
