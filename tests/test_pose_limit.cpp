// The pose windows' default limit (pipeline_calibration_options(), live and
// replay) against real recordings (tests/data/README.md): poses held still by
// people pass, real motion is refused. The statistic is the calibration's own
// (estimate_coordinate_offset: the largest angle from a sample to the window
// mean). docs/calibration-fusion.md has the numbers this prints.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cstdio>
#include <presentpostures/calibration.hpp>
#include <presentpostures/pipeline/live.hpp>
#include <presentpostures/quaternion.hpp>
#include <string>
#include <vector>

#include "test_data_support.hpp"

using namespace presentpostures;

namespace {

/// The range of spreads seen, for the printout.
struct Range {
  double low = 1e9, high = 0;
  std::size_t windows = 0;
  void add(double spread) {
    low = std::min(low, spread);
    high = std::max(high, spread);
    ++windows;
  }
};

/// One window through the calibration's own check with the default limit.
/// Returns whether it was accepted; adds its spread to `range`.
bool accepted(const std::vector<Quaterniond>& earth_q_sensor_window, Range& range) {
  const auto estimate =
      estimate_coordinate_offset(earth_q_sensor_window, pipeline::pipeline_calibration_options());
  REQUIRE(estimate.quality.sample_count == earth_q_sensor_window.size());
  range.add(estimate.quality.max_spread_deg);
  return estimate.offset.has_value();
}

std::vector<Quaterniond> slice(const std::vector<Quaterniond>& q, std::size_t begin, std::size_t end) {
  return {q.begin() + static_cast<std::ptrdiff_t>(begin), q.begin() + static_cast<std::ptrdiff_t>(end)};
}

/// KERAAL Vicon: 60 Hz, 17 rigid bodies x (x y z qx qy qz qw). The spread
/// does not depend on the component order (the same permutation of both
/// quaternions keeps their dot product), but the README's order is used.
std::vector<std::vector<Quaterniond>> keraal_vicon_orientations() {
  std::vector<std::vector<Quaterniond>> targets(17);
  for (const auto& row : test::read_number_rows("keraal_G3_vicon_ELK_P1T1.txt", 17 * 7)) {
    for (std::size_t t = 0; t < 17; ++t) {
      const double* c = &row[t * 7 + 3];
      targets[t].push_back(from_xyzw(c[0], c[1], c[2], c[3]).normalized());
    }
  }
  REQUIRE(targets[0].size() == 385);
  return targets;
}

}  // namespace

TEST_CASE("the default pose limit: KERAAL's held exercise positions pass, its movements are refused",
          "[calibration][data]") {
  const auto targets = keraal_vicon_orientations();
  // RightForearm, LeftForearm, RightArm, LeftArm, Chest: where watches sit.
  const std::size_t upper_body[] = {0, 1, 2, 3, 4};
  // The exercise holds its position twice (frames 76-133 and 254-315, about
  // 1 s each: every 1/6 s of them turns every upper-body target by less than
  // 3.5 degrees) and moves in between (frames 5-73, 134-251, 318-384).
  const std::pair<std::size_t, std::size_t> holds[] = {{76, 134}, {254, 316}};
  const std::pair<std::size_t, std::size_t> movements[] = {{5, 74}, {134, 252}, {318, 385}};
  Range still, moving;
  for (const std::size_t t : upper_body)
    for (const auto& [begin, end] : holds) CHECK(accepted(slice(targets[t], begin, end), still));
  // Movement windows of 1 s (60 frames) wholly inside a movement phase, for
  // the bones that move in all three (forearms and upper arms).
  for (const std::size_t t : {std::size_t{0}, std::size_t{1}, std::size_t{2}, std::size_t{3}})
    for (const auto& [begin, end] : movements)
      for (std::size_t first = begin; first + 60 <= end; first += 3)
        CHECK_FALSE(accepted(slice(targets[t], first, first + 60), moving));
  CHECK(moving.windows == 4 * 27);
  std::printf(
      "KERAAL Vicon: held 1 s windows %zu, spread %.2f-%.2f deg; movement 1 s windows %zu, %.2f-%.2f deg\n",
      still.windows, still.low, still.high, moving.windows, moving.low, moving.high);
}

TEST_CASE("the default pose limit: a phone held still after its stroke passes, the stroke is refused",
          "[calibration][data]") {
  const test::AndroidRotationVector recording = test::read_android_rotation_vector();
  std::vector<Nanoseconds> times;  // since the first sample
  std::vector<Quaterniond> earth_q_sensor;
  for (std::size_t i = 0; i < recording.times.size(); ++i) {
    times.push_back(recording.times[i] - recording.times.front());
    earth_q_sensor.push_back(recording.earth_q_sensor[i].normalized());
  }
  REQUIRE(times.size() == 267);
  // The hand draws the digit from 0.35 s to 2.65 s (gyroscope 0.7-2.4 rad/s)
  // and holds the phone from 2.9 s to the end, 5.08 s (0.1-0.3 rad/s).
  using std::chrono::milliseconds;
  const auto windows = [&](Nanoseconds from, Nanoseconds to, Nanoseconds length, auto&& each) {
    for (std::size_t first = 0; first < times.size(); ++first) {
      if (times[first] < from || times[first] + length > to + milliseconds(10)) continue;
      std::size_t end = first;
      while (end < times.size() && times[end] < times[first] + length) ++end;
      each(slice(earth_q_sensor, first, end));
    }
  };
  for (const auto length : {milliseconds(1000), milliseconds(1900)}) {
    Range still, moving;
    windows(milliseconds(2900), times.back(), length,
            [&](const std::vector<Quaterniond>& window) { CHECK(accepted(window, still)); });
    windows(milliseconds(350), milliseconds(2650), length,
            [&](const std::vector<Quaterniond>& window) { CHECK_FALSE(accepted(window, moving)); });
    CHECK(still.windows >= 10);
    CHECK(moving.windows >= 10);
    std::printf("Android phone, %.1f s windows: held %zu, spread %.2f-%.2f deg; drawing %zu, %.2f-%.2f deg\n",
                static_cast<double>(length.count()) * 1e-3, still.windows, still.low, still.high,
                moving.windows, moving.low, moving.high);
  }
}
