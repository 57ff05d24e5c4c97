// Smartwatch packets: parse/encode throughput of the codec, and the loopback
// receive path end to end (127.0.0.1 only): 200,000 packets from 4 sensors
// sent at a given rate, counting what the receiver lost. The highest rate
// with lost == 0 is the loss-free rate reported in docs/smartwatch-udp.md.
//
//   bench_smartwatch_udp --benchmark_filter=Parse
//   bench_smartwatch_udp --benchmark_filter=Loopback
#include <benchmark/benchmark.h>

#include <atomic>
#include <cmath>
#include <presentpostures/adapters/smartwatch_udp.hpp>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <random>
#include <thread>
#include <vector>

namespace {

using namespace presentpostures;
using namespace presentpostures::adapters;

std::vector<SmartwatchPacket> random_unit_packets(std::size_t count) {
  std::mt19937 rng(42);
  std::normal_distribution<float> normal;
  std::vector<SmartwatchPacket> packets(count);
  for (std::size_t i = 0; i < count; ++i) {
    const Quaternionf q = Quaternionf(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
    packets[i] = {
        static_cast<std::uint32_t>(i % 4), static_cast<std::uint32_t>(i * 20), q.w(), q.x(), q.y(), q.z()};
  }
  return packets;
}

void BM_ParseValid(benchmark::State& state) {
  const auto packets = random_unit_packets(4096);
  std::vector<std::array<std::uint8_t, smartwatch_packet_size>> wire;
  for (const auto& packet : packets) wire.push_back(encode_smartwatch_packet(packet));
  std::size_t i = 0;
  for (auto _ : state) {
    const auto& bytes = wire[i++ & 4095];
    benchmark::DoNotOptimize(parse_smartwatch_packet(bytes.data(), bytes.size()));
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * smartwatch_packet_size));
}
BENCHMARK(BM_ParseValid);

// Random sizes 0..64 and random bytes: mostly rejections.
void BM_ParseHostile(benchmark::State& state) {
  std::mt19937 rng(7);
  std::vector<std::vector<std::uint8_t>> datagrams(4096);
  for (auto& datagram : datagrams) {
    datagram.resize(rng() % 65);
    for (auto& byte : datagram) byte = static_cast<std::uint8_t>(rng());
  }
  std::size_t i = 0;
  for (auto _ : state) {
    const auto& bytes = datagrams[i++ & 4095];
    benchmark::DoNotOptimize(parse_smartwatch_packet(bytes.data(), bytes.size()));
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_ParseHostile);

void BM_Encode(benchmark::State& state) {
  const auto packets = random_unit_packets(4096);
  std::size_t i = 0;
  for (auto _ : state) benchmark::DoNotOptimize(encode_smartwatch_packet(packets[i++ & 4095]));
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_Encode);

// Arguments: scheduled packets/s (0: as fast as the sender can), SO_RCVBUF request in bytes.
void BM_Loopback(benchmark::State& state) {
  constexpr std::size_t total = 200000;
  const auto rate = static_cast<double>(state.range(0));
  const auto packets = random_unit_packets(total);
  std::vector<ScheduledPacket> schedule(total);
  for (std::size_t i = 0; i < total; ++i) {
    schedule[i].packet = packets[i];
    schedule[i].packet.timestamp_ms = static_cast<std::uint32_t>(i / 4);
    schedule[i].due = rate > 0 ? Nanoseconds(static_cast<std::int64_t>(static_cast<double>(i) * 1e9 / rate))
                               : Nanoseconds(0);
  }
  double achieved_rate = 0;
  std::uint64_t lost = 0;
  for (auto _ : state) {
    UdpReceiverOptions options;
    options.bind_address = "127.0.0.1";
    options.port = 0;
    options.receive_buffer_bytes = static_cast<int>(state.range(1));
    options.poll_timeout = std::chrono::milliseconds(10);
    UdpReceiver receiver(options);
    std::atomic<bool> done{false};
    std::atomic<std::int64_t> send_ns{0};
    std::thread sender_thread([&] {
      UdpSender sender({0x7F000001u, receiver.port()});
      const Nanoseconds start = presentpostures::detail::steady_now();
      sender.send_schedule(schedule, [] { return false; });
      send_ns = (presentpostures::detail::steady_now() - start).count();
      done = true;
    });
    Nanoseconds quiet_since = presentpostures::detail::steady_now();
    while (receiver.counters().accepted < total) {
      if (receiver.poll_once([](const ReceivedPacket&) {}) > 0) {
        quiet_since = presentpostures::detail::steady_now();
      } else if (done &&
                 presentpostures::detail::steady_now() - quiet_since > std::chrono::milliseconds(300)) {
        break;
      }
    }
    sender_thread.join();
    achieved_rate = static_cast<double>(total) / (static_cast<double>(send_ns.load()) * 1e-9);
    lost = total - receiver.counters().accepted;
    state.counters["rcvbuf_effective"] = receiver.receive_buffer_bytes();
  }
  state.counters["sent_per_s"] = achieved_rate;
  state.counters["lost"] = static_cast<double>(lost);
}
BENCHMARK(BM_Loopback)
    ->ArgNames({"rate", "rcvbuf"})
    ->Args({20000, 212992})
    ->Args({50000, 212992})
    ->Args({20000, 32 << 20})
    ->Args({50000, 32 << 20})
    ->Args({100000, 32 << 20})
    ->Args({200000, 32 << 20})
    ->Args({400000, 32 << 20})
    ->Args({0, 32 << 20})
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
