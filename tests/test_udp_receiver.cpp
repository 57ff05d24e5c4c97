// The receiver over loopback only (127.0.0.1): sustained load, hostile
// datagrams, caps, allowlist, receive-time mapping, stopping.
#include <catch2/catch.hpp>

#include <array>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <random>
#include <set>
#include <stdexcept>
#include <system_error>
#include <thread>
#include <vector>

using namespace presentpostures;
using namespace presentpostures::adapters;

namespace {

constexpr std::uint32_t loopback = 0x7F000001u;

UdpReceiverOptions loopback_options() {
  UdpReceiverOptions options;
  options.bind_address = "127.0.0.1";
  options.port = 0;
  // About 1 KiB of buffer per queued 24-byte datagram on loopback: room for
  // tens of thousands of packets while the receiving thread is descheduled.
  options.receive_buffer_bytes = 64 << 20;
  options.poll_timeout = std::chrono::milliseconds(20);
  // These tests count single and repeated packets; admission has its own tests (test_input_validation).
  options.admission_packets = 0;
  return options;
}

// Polls until `expected` datagrams were read or nothing arrived for `quiet`.
template <class OnPacket>
void receive_until(UdpReceiver& receiver, std::uint64_t expected, OnPacket&& on_packet,
                   Nanoseconds quiet = std::chrono::seconds(3)) {
  Nanoseconds last_arrival = presentpostures::detail::steady_now();
  while (receiver.counters().datagrams < expected) {
    if (receiver.poll_once(on_packet) > 0)
      last_arrival = presentpostures::detail::steady_now();
    else if (presentpostures::detail::steady_now() - last_arrival > quiet)
      break;
  }
}

}  // namespace

TEST_CASE("loopback load: 200,000 packets from 4 sensors at >= 20,000/s, no loss, order kept",
          "[udp_receiver]") {
  UdpReceiver receiver(loopback_options());
  INFO(receiver.describe());
  if (receiver.receive_buffer_capped())
    WARN("SO_RCVBUF capped at " << receiver.receive_buffer_bytes() << " bytes; raise net.core.rmem_max");
  constexpr std::size_t total = 200000;
  constexpr std::uint32_t sensors = 4;
  constexpr std::int64_t interval_ns = 20000;  // 50,000 packets/s scheduled
  std::vector<ScheduledPacket> schedule(total);
  for (std::size_t i = 0; i < total; ++i) {
    const auto sensor = static_cast<std::uint32_t>(i % sensors);
    const auto sequence = static_cast<std::uint32_t>(i / sensors);
    const float angle = 1e-3f * static_cast<float>(sequence);
    schedule[i] = {Nanoseconds(static_cast<std::int64_t>(i) * interval_ns),
                   {sensor, sequence, std::cos(angle), std::sin(angle), 0.0f, 0.0f}};
  }

  std::atomic<std::int64_t> send_ns{0};
  std::thread sender_thread([&] {
    UdpSender sender({loopback, receiver.port()});
    const Nanoseconds start = presentpostures::detail::steady_now();
    sender.send_schedule(schedule, [] { return false; });
    send_ns = (presentpostures::detail::steady_now() - start).count();
  });

  std::array<std::int64_t, sensors> next_sequence{};
  std::uint64_t out_of_order = 0;
  std::uint64_t foreign = 0;
  receive_until(receiver, total, [&](const ReceivedPacket& packet) {
    const std::uint32_t id = packet.sample.packet.sensor_id;
    if (packet.sensor.source_ipv4 != loopback || id >= sensors) {
      ++foreign;
      return;
    }
    if (packet.sample.packet.timestamp_ms != next_sequence[id]) ++out_of_order;
    next_sequence[id] = static_cast<std::int64_t>(packet.sample.packet.timestamp_ms) + 1;
  });
  sender_thread.join();

  const double rate = static_cast<double>(total) / (static_cast<double>(send_ns.load()) * 1e-9);
  INFO("sent at " << rate << " packets/s");
  CHECK(rate >= 20000.0);
  CHECK(receiver.counters().datagrams == total);
  CHECK(receiver.counters().accepted == total);
  CHECK(receiver.counters().rejected_total() == 0);
  CHECK(out_of_order == 0);
  CHECK(foreign == 0);
  for (std::uint32_t id = 0; id < sensors; ++id)
    CHECK(next_sequence[id] == static_cast<std::int64_t>(total / sensors));
  REQUIRE(receiver.sensors().size() == sensors);
  for (const SensorCounters& sensor : receiver.sensors()) {
    CHECK(sensor.packets() == total / sensors);
    CHECK(sensor.estimated_lost() == 0);
    CHECK(sensor.timestamp_backwards() == 0);
  }
}

TEST_CASE("hostile datagrams of every size 0..1500: caps hold and every rejection is counted",
          "[udp_receiver]") {
  UdpReceiverOptions options = loopback_options();
  options.max_sensors = 16;
  UdpReceiver receiver(options);

  // The test's own classification of each datagram, written independently of the codec.
  std::mt19937 rng(1500);
  std::vector<std::vector<std::uint8_t>> datagrams;
  for (int round = 0; round < 2; ++round)
    for (std::size_t size = 0; size <= 1500; ++size) {
      std::vector<std::uint8_t> bytes(size);
      for (auto& byte : bytes) byte = static_cast<std::uint8_t>(rng());
      datagrams.push_back(std::move(bytes));
    }
  // Valid packets with random sensor ids, many more ids than the cap.
  std::uniform_real_distribution<float> component(-1.0f, 1.0f);
  for (int i = 0; i < 3000; ++i) {
    const SmartwatchPacket packet{static_cast<std::uint32_t>(rng() % 200),
                                  static_cast<std::uint32_t>(i),
                                  component(rng),
                                  component(rng),
                                  component(rng),
                                  1.0f};
    const auto wire = encode_smartwatch_packet(packet);
    datagrams.emplace_back(wire.begin(), wire.end());
  }
  std::shuffle(datagrams.begin(), datagrams.end(), rng);

  std::array<std::uint64_t, receive_rejection_count> expected{};
  std::uint64_t expected_accepted = 0;
  std::set<std::uint32_t> tracked;
  for (const auto& bytes : datagrams) {
    if (bytes.size() < 24 || bytes.size() > 36) {
      ++expected[static_cast<std::size_t>(ReceiveRejection::wrong_size)];
      continue;
    }
    float wxyz[4];
    std::memcpy(wxyz, bytes.data() + 8, sizeof wxyz);  // little-endian host, checked below
    bool finite = true, zero = true;
    for (const float v : wxyz) {
      finite = finite && std::isfinite(v);
      zero = zero && v == 0.0f;
    }
    if (!finite) {
      ++expected[static_cast<std::size_t>(ReceiveRejection::not_finite)];
      continue;
    }
    if (zero) {
      ++expected[static_cast<std::size_t>(ReceiveRejection::zero_quaternion)];
      continue;
    }
    std::uint32_t id;
    std::memcpy(&id, bytes.data(), sizeof id);
    if (tracked.count(id) == 0 && tracked.size() >= options.max_sensors) {
      ++expected[static_cast<std::size_t>(ReceiveRejection::sensor_cap_reached)];
      continue;
    }
    tracked.insert(id);
    ++expected_accepted;
  }
  const std::uint16_t probe = 1;
  std::uint8_t first_byte;
  std::memcpy(&first_byte, &probe, 1);
  REQUIRE(first_byte == 1);  // the oracle above reads fields with memcpy

  std::atomic<std::size_t> send_failures{0};
  std::thread sender_thread([&] {
    UdpSender sender({loopback, receiver.port()});
    for (const auto& bytes : datagrams)
      if (!sender.send_datagram(bytes.data(), bytes.size())) ++send_failures;
  });
  std::uint64_t handed_on = 0;
  receive_until(receiver, datagrams.size(), [&](const ReceivedPacket& packet) {
    ++handed_on;
    CHECK(packet.sensor_index < options.max_sensors);
  });
  sender_thread.join();
  REQUIRE(send_failures == 0);

  const ReceiverCounters& counters = receiver.counters();
  CHECK(counters.datagrams == datagrams.size());
  CHECK(counters.accepted == expected_accepted);
  CHECK(handed_on == expected_accepted);
  CHECK(counters.accepted + counters.rejected_total() == counters.datagrams);
  for (std::size_t reason = 0; reason < receive_rejection_count; ++reason) {
    INFO(to_string(static_cast<ReceiveRejection>(reason)));
    CHECK(counters.rejected[reason] == expected[reason]);
  }
  CHECK(expected[static_cast<std::size_t>(ReceiveRejection::sensor_cap_reached)] > 0);
  CHECK(receiver.sensors().size() == options.max_sensors);
}

TEST_CASE("allowlist: sources outside it are rejected and counted", "[udp_receiver]") {
  for (const bool allowed : {true, false}) {
    UdpReceiverOptions options = loopback_options();
    options.allowed_sources = {allowed ? "127.0.0.1" : "10.1.2.3", "192.168.0.105"};
    UdpReceiver receiver(options);
    UdpSender sender({loopback, receiver.port()});
    const std::vector<SmartwatchPacket> packets(50, SmartwatchPacket{7, 1, 1, 0, 0, 0});
    sender.send(packets.data(), packets.size());
    receive_until(receiver, packets.size(), [](const ReceivedPacket&) {});
    CHECK(receiver.counters().datagrams == packets.size());
    CHECK(receiver.counters().accepted == (allowed ? packets.size() : 0));
    CHECK(receiver.counters().rejected_count(ReceiveRejection::source_not_allowed) ==
          (allowed ? 0 : packets.size()));
    CHECK(receiver.sensors().size() == (allowed ? 1u : 0u));
  }
  UdpReceiverOptions bad = loopback_options();
  bad.allowed_sources = {"10.0.0.256"};
  CHECK_THROWS_AS(UdpReceiver(bad), InputError);
}

TEST_CASE("receive times lie between the send and the callback, on steady_clock", "[udp_receiver]") {
  UdpReceiver receiver(loopback_options());
#ifdef __linux__
  CHECK(receiver.clock() == ReceiveClock::kernel_timestamp);
#endif
  UdpSender sender({loopback, receiver.port()});
  for (std::uint32_t i = 0; i < 200; ++i) {
    const Nanoseconds before_send = presentpostures::detail::steady_now();
    sender.send(SmartwatchPacket{0, i, 1, 0, 0, 0});
    std::size_t got = 0;
    while (got == 0) {
      receiver.poll_once([&](const ReceivedPacket& packet) {
        const Nanoseconds in_callback = presentpostures::detail::steady_now();
        ++got;
        CHECK(packet.sensor == SensorKey{loopback, 0});
        CHECK(packet.sample.packet.timestamp_ms == i);
        CHECK(packet.receive_time >= before_send);
        CHECK(packet.receive_time <= in_callback);
      });
    }
  }
  CHECK(receiver.counters().kernel_timestamps + receiver.counters().steady_timestamps == 200);
  if (receiver.clock() == ReceiveClock::kernel_timestamp) CHECK(receiver.counters().kernel_timestamps == 200);

  UdpReceiverOptions steady = loopback_options();
  steady.kernel_timestamps = false;
  UdpReceiver fallback(steady);
  CHECK(fallback.clock() == ReceiveClock::steady_clock);
  UdpSender to_fallback({loopback, fallback.port()});
  to_fallback.send(SmartwatchPacket{0, 0, 1, 0, 0, 0});
  receive_until(fallback, 1, [](const ReceivedPacket& packet) { CHECK_FALSE(packet.kernel_timestamp); });
  CHECK(fallback.counters().steady_timestamps == 1);
}

TEST_CASE("run() stops on request from another thread; a throwing callback loses nothing silently",
          "[udp_receiver]") {
  UdpReceiver receiver(loopback_options());
  std::thread runner([&] { receiver.run([](const ReceivedPacket&) {}); });
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  receiver.request_stop();
  runner.join();
  CHECK(receiver.stop_requested());
  CHECK(receiver.poll_once([](const ReceivedPacket&) {}) == 0);

  UdpReceiver throwing(loopback_options());
  UdpSender sender({loopback, throwing.port()});
  const std::vector<SmartwatchPacket> packets(10, SmartwatchPacket{1, 1, 1, 0, 0, 0});
  sender.send(packets.data(), packets.size());
  std::this_thread::sleep_for(std::chrono::milliseconds(50));  // let all ten queue up for one batch
  std::size_t calls = 0;
  CHECK_THROWS_AS(throwing.poll_once([&](const ReceivedPacket&) {
    if (++calls == 3) throw std::runtime_error("consumer failed");
  }),
                  std::runtime_error);
  receive_until(throwing, packets.size() - throwing.counters().abandoned,
                [&](const ReceivedPacket&) { ++calls; });
  CHECK(throwing.counters().accepted + throwing.counters().abandoned == packets.size());
  CHECK(calls == throwing.counters().accepted);
}

TEST_CASE("bind errors: a malformed address is an InputError, a taken port a system_error",
          "[udp_receiver]") {
  UdpReceiverOptions options = loopback_options();
  options.bind_address = "127.0.0";
  CHECK_THROWS_AS(UdpReceiver(options), InputError);
  UdpReceiver first(loopback_options());
  UdpReceiverOptions same = loopback_options();
  same.port = first.port();
  CHECK_THROWS_AS(UdpReceiver(same), std::system_error);
  CHECK(first.describe().find("127.0.0.1:" + std::to_string(first.port())) != std::string::npos);
  CHECK(first.receive_buffer_bytes() > 0);
}
