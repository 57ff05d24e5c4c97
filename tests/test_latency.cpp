// latency.hpp against synthetic signals whose delay is known: a bone turning
// smoothly about changing axes, seen by a "watch" (its orientation times
// arbitrary coordinate and bone offsets, 0.3 degree noise, 50-100 Hz with
// jitter) and a "Kinect" (the bone direction, 30 Hz, 2 degrees of
// direction noise, `delay` late). The offsets cannot matter (|omega| is
// frame-invariant), the noise and the sampling must not bias the lag.

#include <catch2/catch.hpp>
#include <cmath>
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

}  // namespace

TEST_CASE(
    "latency: a known Kinect delay is recovered within 25 ms from speeds alone (coarse: the fallback without "
    "calibration)",
    "[latency]") {
  for (const double delay : {-20.0, 0.0, 12.5, 30.0, 47.3, 66.6, 80.0, 150.0}) {
    const auto estimate =
        estimate_kinect_latency<double>({make_pair(delay, 60, 7 + static_cast<std::uint64_t>(delay))});
    INFO("delay " << delay << " ms: " << estimate.reason << " correlation " << estimate.correlation);
    REQUIRE(estimate);
    CHECK(std::abs(to_milliseconds(*estimate.delay) - delay) < 25.0);
    CHECK(estimate.correlation > 0.5);
  }
}

TEST_CASE(
    "latency: calibrated watch directions give the delay within 2.5 ms (a 3-degree calibration error biases "
    "it by 1.6 ms)",
    "[latency]") {
  for (const double delay : {-20.0, 0.0, 30.0, 47.3, 80.0, 150.0}) {
    const auto speeds = make_pair(delay, 60, 11 + static_cast<std::uint64_t>(delay));
    // The same motion as calibrated directions: the watch's bone direction, a 3-degree calibration error.
    std::mt19937_64 rng(5);
    const Quaterniond calibration_error = noise(rng, 3.0 * M_PI / 180);
    DirectionPaird pair;
    pair.kinect = speeds.kinect;
    std::uniform_real_distribution<double> u(0, 1);
    for (double t = 0; t < 60; t += 0.01 * (0.9 + 0.2 * u(rng)))
      pair.watch.emplace_back(
          Nanoseconds(static_cast<std::int64_t>(t * 1e9)),
          (calibration_error * noise(rng, 0.3 * M_PI / 180) * bone_at(t, 0)) * Eigen::Vector3d::UnitY());
    // bone_at's phase must match make_pair's: rebuild the Kinect side with phase 0.
    pair.kinect.clear();
    for (double t = 0; t < 60; t += 1.0 / 30)
      pair.kinect.emplace_back(Nanoseconds(static_cast<std::int64_t>((t + delay * 1e-3) * 1e9)),
                               (noise(rng, 2.0 * M_PI / 180) * bone_at(t, 0)) * Eigen::Vector3d::UnitY());
    const auto estimate = estimate_kinect_latency<double>(std::vector<DirectionPaird>{pair});
    INFO("delay " << delay << " ms: " << estimate.reason << " contrast " << estimate.correlation);
    REQUIRE(estimate);
    CHECK(std::abs(to_milliseconds(*estimate.delay) - delay) < 2.5);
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
