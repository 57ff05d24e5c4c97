#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdint>
#include <presentpostures/clock.hpp>
#include <random>
#include <vector>

using namespace presentpostures;
using namespace std::chrono_literals;

namespace {

struct SyntheticPacket {
  ClockPacket packet;
  Nanoseconds true_time;  // when the sample was taken, on the common (host) clock
};

struct StreamSpec {
  double skew_ppm = 0;
  Nanoseconds start = 5s;  // host time of the sensor's timestamp 0
  Nanoseconds duration = 3600s;
  Nanoseconds period = 20ms;   // 50 Hz
  double mean_delay_ms = 4.0;  // exponential network delay
  double loss = 0.05;
  double late_fraction = 0.02;  // extra 30..100 ms: reordering
  std::uint64_t seed = 1;
};

/// Packets in arrival order. The sensor's clock runs at (1 + skew): its
/// timestamp of a sample taken at host time T is (T - start) * (1 + skew),
/// truncated to whole milliseconds as watches send them.
std::vector<SyntheticPacket> synthetic_stream(const StreamSpec& spec) {
  std::mt19937_64 rng(spec.seed);
  std::exponential_distribution<double> delay(1.0 / spec.mean_delay_ms);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<SyntheticPacket> packets;
  for (Nanoseconds t = spec.start; t < spec.start + spec.duration; t += spec.period) {
    if (unit(rng) < spec.loss) continue;
    const long double sensor_ns =
        static_cast<long double>((t - spec.start).count()) * (1.0L + spec.skew_ppm * 1e-6L);
    const Nanoseconds timestamp = std::chrono::milliseconds(static_cast<std::int64_t>(sensor_ns / 1e6L));
    double delay_ms = delay(rng);
    if (unit(rng) < spec.late_fraction) delay_ms += 30 + 70 * unit(rng);
    const Nanoseconds receive = t + Nanoseconds(static_cast<std::int64_t>(delay_ms * 1e6));
    packets.push_back({{receive, timestamp}, t});
  }
  std::stable_sort(packets.begin(), packets.end(), [](const SyntheticPacket& a, const SyntheticPacket& b) {
    return a.packet.receive < b.packet.receive;
  });
  return packets;
}

/// Brute force: the line under all points (t, d) that is highest at the mean
/// t, over all lines through two points (the LP optimum is at a vertex).
ClockLine brute_force_line(const std::vector<ClockPacket>& packets) {
  long double mean = 0;
  for (const auto& p : packets) mean += static_cast<long double>(p.timestamp.count());
  mean /= static_cast<long double>(packets.size());
  long double best_value = -1e300L, best_slope = 0, best_intercept = 0;
  for (std::size_t i = 0; i < packets.size(); ++i)
    for (std::size_t j = 0; j < packets.size(); ++j) {
      const long double xi = static_cast<long double>(packets[i].timestamp.count());
      const long double xj = static_cast<long double>(packets[j].timestamp.count());
      if (!(xj > xi)) continue;
      const long double yi = static_cast<long double>((packets[i].receive - packets[i].timestamp).count());
      const long double yj = static_cast<long double>((packets[j].receive - packets[j].timestamp).count());
      const long double slope = (yj - yi) / (xj - xi);
      const long double intercept = yi - slope * xi;
      bool below_all = true;
      for (const auto& p : packets) {
        const long double y = static_cast<long double>((p.receive - p.timestamp).count());
        if (y < intercept + slope * static_cast<long double>(p.timestamp.count()) - 1e-3L) {
          below_all = false;
          break;
        }
      }
      if (below_all && intercept + slope * mean > best_value) {
        best_value = intercept + slope * mean;
        best_slope = slope;
        best_intercept = intercept;
      }
    }
  return {Nanoseconds(std::llround(best_intercept)), static_cast<double>(best_slope)};
}

/// The model's skew for a sensor clock running fast by `rate_ppm`: common
/// time advances 1 / (1 + rate) per unit of sensor time.
double model_skew_ppm(double rate_ppm) { return (1.0 / (1.0 + rate_ppm * 1e-6) - 1.0) * 1e6; }

}  // namespace

TEST_CASE("eq. (3) is the running minimum of receive - timestamp, online and batch alike", "[clock]") {
  const std::vector<ClockPacket> packets{{1000ms, 10ms}, {1012ms, 30ms}, {1003ms, 20ms}, {1100ms, 40ms}};
  StartTimeEstimator online;
  CHECK_FALSE(online.start());
  std::vector<Nanoseconds> starts;
  for (const auto& p : packets) {
    online.add(p.receive, p.timestamp);
    starts.push_back(*online.start());
  }
  CHECK(starts == std::vector<Nanoseconds>{990ms, 982ms, 982ms, 982ms});
  CHECK(estimate_start_time(packets) == online.start());
  CHECK(online.common_time(50ms) == 1032ms);  // eq. (4)
  CHECK(online.packets() == 4);
  CHECK_FALSE(estimate_start_time(std::vector<ClockPacket>{}));
}

TEST_CASE("the skew fit is the LP optimum: brute force over all point pairs agrees", "[clock]") {
  for (std::uint64_t seed = 1; seed <= 30; ++seed) {
    StreamSpec spec;
    spec.seed = seed;
    spec.skew_ppm = -80.0 + 160.0 * static_cast<double>(seed % 7) / 6.0;
    spec.duration = 10s;
    spec.period = 200ms;  // 50 packets: brute force is O(n^3)
    spec.mean_delay_ms = 3.0;
    std::vector<ClockPacket> packets;
    for (const auto& p : synthetic_stream(spec)) packets.push_back(p.packet);
    const ClockEstimator estimator = estimate_clock(packets);
    REQUIRE(estimator.segment_count() == 1);
    const ClockSegment segment = estimator.segment(0);
    REQUIRE(segment.skew_fitted);
    const ClockLine oracle = brute_force_line(packets);
    CHECK(segment.line.skew == Approx(oracle.skew).margin(1e-12));
    CHECK(std::abs((segment.line.offset - oracle.offset).count()) <= 2);
    // Every packet is on or above the line (a packet can only be late).
    for (const auto& p : packets) CHECK(p.receive >= estimator.to_common(0, p.timestamp) - 1ns);
  }
}

TEST_CASE("one hour at 50 Hz, skews -80..+80 ppm: skew model < 2 ms, eq. (3) drifts by skew * T", "[clock]") {
  for (const double skew_ppm : {-80.0, -40.0, 0.0, 25.0, 80.0}) {
    StreamSpec spec;
    spec.skew_ppm = skew_ppm;
    spec.seed = static_cast<std::uint64_t>(skew_ppm + 1000);
    const auto packets = synthetic_stream(spec);
    ClockEstimator online;
    double worst_online_ms = 0;
    for (std::size_t i = 0; i < packets.size(); ++i) {
      const auto result = online.add(packets[i].packet.receive, packets[i].packet.timestamp);
      // Usable online: once a minute, the fit so far maps the newest packet well.
      if (i % 3000 == 2999 && result.used)
        worst_online_ms =
            std::max(worst_online_ms,
                     std::abs(to_milliseconds(online.to_common(result.segment, packets[i].packet.timestamp) -
                                              packets[i].true_time)));
    }
    std::vector<ClockPacket> plain;
    for (const auto& p : packets) plain.push_back(p.packet);
    const ClockEstimator batch = estimate_clock(plain);
    const ClockDiagnostics diagnostics = batch.diagnostics();
    REQUIRE(diagnostics.segments == 1);
    CHECK(diagnostics.packets == packets.size());
    CHECK(diagnostics.reordered > 100);
    CHECK_FALSE(diagnostics.implausible_skew);
    const ClockSegment segment = batch.segment(0);
    CHECK(segment.line.offset == online.segment(0).line.offset);  // online ends where batch does
    CHECK(segment.line.skew == online.segment(0).line.skew);
    CHECK(segment.line.skew_ppm() == Approx(model_skew_ppm(skew_ppm)).margin(0.5));

    double worst_skew_ms = 0;
    // Eq. (3)'s error at the earliest and the latest sample that arrived.
    const auto [earliest, latest] = std::minmax_element(
        packets.begin(), packets.end(),
        [](const SyntheticPacket& a, const SyntheticPacket& b) { return a.true_time < b.true_time; });
    double eq3_first_ms = 0, eq3_last_ms = 0;
    for (const auto& p : packets) {
      const double skew_error =
          to_milliseconds(batch.to_common(0, p.packet.timestamp, ClockModel::skew) - p.true_time);
      worst_skew_ms = std::max(worst_skew_ms, std::abs(skew_error));
      const double eq3_error =
          to_milliseconds(batch.to_common(0, p.packet.timestamp, ClockModel::offset) - p.true_time);
      if (p.true_time == earliest->true_time) eq3_first_ms = eq3_error;
      if (p.true_time == latest->true_time) eq3_last_ms = eq3_error;
    }
    const double predicted_drift_ms =
        skew_ppm * 1e-6 * to_milliseconds(latest->true_time - earliest->true_time);
    WARN("sensor clock " << skew_ppm << " ppm fast: fitted skew " << segment.line.skew_ppm()
                         << " ppm, skew-model max |error| " << worst_skew_ms << " ms (online checkpoints "
                         << worst_online_ms << " ms), eq. (3) error drifts " << eq3_last_ms - eq3_first_ms
                         << " ms (skew predicts " << predicted_drift_ms << " ms), envelope width "
                         << to_milliseconds(segment.envelope_width) << " ms");
    CHECK(worst_skew_ms < 2.0);
    CHECK(worst_online_ms < 2.0);
    CHECK(eq3_last_ms - eq3_first_ms == Approx(predicted_drift_ms).margin(1.5));
  }
}

TEST_CASE("a device restart mid-stream opens a new segment with its own fit", "[clock]") {
  StreamSpec first;
  first.duration = 600s;
  first.skew_ppm = 40;
  StreamSpec second = first;
  second.start = first.start + first.duration + 3s;  // the watch reboots: timestamps restart at 0
  second.skew_ppm = -30;
  second.seed = 2;
  auto packets = synthetic_stream(first);
  const std::size_t restart_index = packets.size();
  for (const auto& p : synthetic_stream(second)) packets.push_back(p);
  ClockEstimator estimator;
  for (std::size_t i = 0; i < packets.size(); ++i) {
    const PacketResult result = estimator.add(packets[i].packet.receive, packets[i].packet.timestamp);
    if (i == restart_index) CHECK(result.kind == PacketKind::restart);
    CHECK(result.segment == (i < restart_index ? 0u : 1u));
  }
  REQUIRE(estimator.segment_count() == 2);
  const ClockDiagnostics diagnostics = estimator.diagnostics();
  CHECK(diagnostics.restarts == 1);
  CHECK(diagnostics.wraps == 0);
  CHECK(estimator.segment(1).first_packet == restart_index);
  CHECK(estimator.segment(1).opened_by == PacketKind::restart);
  CHECK(estimator.segment(0).line.skew_ppm() == Approx(model_skew_ppm(40)).margin(2));
  CHECK(estimator.segment(1).line.skew_ppm() == Approx(model_skew_ppm(-30)).margin(2));
  double worst_ms = 0;
  for (std::size_t i = 0; i < packets.size(); ++i)
    worst_ms = std::max(
        worst_ms,
        std::abs(to_milliseconds(estimator.to_common(i < restart_index ? 0 : 1, packets[i].packet.timestamp) -
                                 packets[i].true_time)));
  CHECK(worst_ms < 2.0);
  CHECK(estimator.start_time() == estimator.segment(0).start_time);
}

TEST_CASE("a uint32 millisecond counter wrap is a wrap with wrap_period, a restart without", "[clock]") {
  const std::int64_t period_ms = std::int64_t(1) << 32;
  std::vector<ClockPacket> packets;
  for (std::int64_t i = 0; i < 200; ++i) {
    const std::int64_t counter = (period_ms - 2000 + 20 * i) % period_ms;
    packets.push_back({Nanoseconds(1'000'000'000'000) + std::chrono::milliseconds(20 * i) + 3ms,
                       std::chrono::milliseconds(counter)});
  }
  ClockOptions options;
  options.wrap_period = wrap_period_uint32_ms();
  const ClockEstimator wrapped = estimate_clock(packets, options);
  CHECK(wrapped.segment_count() == 2);
  CHECK(wrapped.diagnostics().wraps == 1);
  CHECK(wrapped.segment(1).first_packet == 100);
  CHECK(wrapped.segment(1).opened_by == PacketKind::wrap);
  const ClockEstimator restarted = estimate_clock(packets);
  CHECK(restarted.diagnostics().restarts == 1);
  CHECK(restarted.diagnostics().wraps == 0);
  // Both segments map their timestamps to the same common times.
  CHECK(wrapped.to_common(1, 0ms, ClockModel::offset) == Nanoseconds(1'000'000'000'000) + 2000ms + 3ms);
}

TEST_CASE("duplicates and reordered packets are counted; duplicates stay out of the fit", "[clock]") {
  ClockEstimator estimator;
  CHECK_FALSE(estimator.to_common(0ms));
  CHECK(estimator.add(100ms, 0ms).kind == PacketKind::first);
  CHECK(estimator.add(130ms, 20ms).kind == PacketKind::in_order);
  const PacketResult duplicate = estimator.add(105ms, 20ms);  // earlier receive than its twin: still not used
  CHECK(duplicate.kind == PacketKind::duplicate);
  CHECK_FALSE(duplicate.used);
  CHECK(estimator.add(160ms, 60ms).kind == PacketKind::in_order);
  const PacketResult late = estimator.add(170ms, 40ms);
  CHECK(late.kind == PacketKind::reordered);
  CHECK(late.used);
  CHECK(estimator.add(90ms, 80ms).kind == PacketKind::in_order);
  const ClockSegment segment = estimator.segment(0);
  CHECK(segment.packets == 6);
  CHECK(segment.used == 5);
  CHECK(segment.duplicates == 1);
  CHECK(segment.reordered == 1);
  CHECK(segment.start_time == 10ms);  // min over used packets: 90 - 80
  CHECK_FALSE(segment.skew_fitted);   // 80 ms < min_skew_span
  CHECK(segment.line.skew == 0);
  CHECK(segment.line.offset == 10ms);
  CHECK(segment.envelope_width == 120ms);  // 170 - 40 = 130 ms delay, 120 ms above the minimum
  CHECK(*estimator.to_common(1000ms) == 1010ms);
}

TEST_CASE("an implausible skew (a unit mix-up) is flagged", "[clock]") {
  StreamSpec spec;
  spec.duration = 60s;
  spec.skew_ppm = 5000;
  std::vector<ClockPacket> packets;
  for (const auto& p : synthetic_stream(spec)) packets.push_back(p.packet);
  const ClockEstimator estimator = estimate_clock(packets);
  CHECK(estimator.segment(0).line.skew_ppm() == Approx(model_skew_ppm(5000)).margin(5));
  CHECK(estimator.segment(0).implausible_skew);
  CHECK(estimator.diagnostics().implausible_skew);
}

TEST_CASE("hull insertion in any order gives the same fit as in order", "[clock]") {
  std::mt19937_64 rng(99);
  StreamSpec spec;
  spec.duration = 20s;
  spec.period = 100ms;
  spec.late_fraction = 0;
  std::vector<ClockPacket> packets;
  for (const auto& p : synthetic_stream(spec)) packets.push_back(p.packet);
  std::sort(packets.begin(), packets.end(),
            [](const ClockPacket& a, const ClockPacket& b) { return a.timestamp < b.timestamp; });
  const ClockSegment sorted = estimate_clock(packets).segment(0);
  ClockOptions wide;
  wide.reorder_window = 3600s;  // a full shuffle is reordering, not restarts
  for (int round = 0; round < 20; ++round) {
    std::vector<ClockPacket> shuffled = packets;
    std::shuffle(shuffled.begin() + 1, shuffled.end(), rng);
    const ClockSegment segment = estimate_clock(shuffled, wide).segment(0);
    CHECK(segment.line.offset == sorted.line.offset);
    CHECK(segment.line.skew == sorted.line.skew);
    CHECK(segment.envelope_width == sorted.envelope_width);
    CHECK(segment.start_time == sorted.start_time);
  }
}
