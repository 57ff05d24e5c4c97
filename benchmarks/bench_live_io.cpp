// End-to-end latency on loopback, the `live` command's data path: two
// watches at 100 Hz (smartwatch UDP) and a Kinect body at 30 Hz
// (KinectV2-OSC, 27 datagrams per frame, positions from the real Labanotation
// recording) are sent in real time; one thread receives both sockets, pushes
// into the online pipeline (all four setups), and sends each frame out as a
// VMC bundle (liblo); a third thread receives the bundles.
//
// Latency of a frame: the VMC bundle's arrival minus the send time of the
// datagram whose push let the frame leave (the pipeline is pulled after
// every push, so that datagram is known: a watch packet by its sensor and
// timestamp, a body by its order). Counters p50_us, p99_us, max_us over
// every frame a datagram completed (frames let out by the deadline are not
// counted); late_bundles (sent, never received) should be 0.
//
// Run: build-*/benchmarks/bench_live_io

#include <benchmark/benchmark.h>
#include <poll.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <presentpostures/adapters/kinect_osc.hpp>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <presentpostures/adapters/vmc.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <presentpostures/pipeline/live.hpp>
#include <string>
#include <thread>
#include <vector>

#ifndef PRESENTPOSTURES_TEST_DATA_DIR
#error "PRESENTPOSTURES_TEST_DATA_DIR must name tests/data"
#endif

using namespace presentpostures;

namespace {

using presentpostures::detail::steady_now;

std::uint16_t bound_port(int fd) {
  sockaddr_in bound;
  socklen_t size = sizeof bound;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &size);
  return ntohs(bound.sin_port);
}

void BM_LiveLoopbackLatency(benchmark::State& state) {
  const auto recording =
      io::read_laban_csv_file(std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/laban_kinect_drawlines.csv");
  const auto duration = std::chrono::seconds(state.range(0));
  for (auto _ : state) {
    adapters::UdpReceiverOptions watch_options;
    watch_options.bind_address = "127.0.0.1";
    watch_options.port = 0;
    watch_options.poll_timeout = Nanoseconds(0);
    adapters::UdpReceiver watches(watch_options);
    adapters::KinectOscReceiverOptions kinect_options;
    kinect_options.bind_address = "127.0.0.1";
    kinect_options.port = 0;
    adapters::KinectOscReceiver kinect(kinect_options);
    presentpostures::detail::FileDescriptor vmc_in = presentpostures::detail::open_udp_socket();
    const sockaddr_in vmc_local = presentpostures::detail::ipv4_socket_address(0x7F000001u, 0);
    ::bind(vmc_in.get(), reinterpret_cast<const sockaddr*>(&vmc_local), sizeof vmc_local);
    adapters::VmcSender vmc("127.0.0.1", bound_port(vmc_in.get()));
    pipeline::LivePipeline live;

    // Send times: watches by (sensor_id, timestamp_ms), bodies by order.
    std::mutex mutex;
    std::map<std::pair<std::uint32_t, std::uint32_t>, Nanoseconds> watch_sent;
    std::vector<Nanoseconds> body_sent;
    std::atomic<bool> sending{true}, receiving{true};
    std::thread sender([&] {
      adapters::UdpSender watch_sender({0x7F000001u, watches.port()});
      presentpostures::detail::FileDescriptor socket = presentpostures::detail::open_udp_socket();
      const sockaddr_in to = presentpostures::detail::ipv4_socket_address(0x7F000001u, kinect.port());
      const Nanoseconds start = steady_now();
      std::size_t tick = 0, body = 0;
      for (; steady_now() - start < duration; ++tick) {
        const Nanoseconds due = start + std::chrono::milliseconds(10) * static_cast<std::int64_t>(tick);
        while (steady_now() < due) std::this_thread::sleep_for(std::chrono::microseconds(200));
        for (std::uint32_t id = 0; id < 2; ++id) {
          adapters::SmartwatchPacket packet{id, static_cast<std::uint32_t>(tick * 10), 1, 0, 0, 0};
          {
            std::lock_guard<std::mutex> lock(mutex);
            watch_sent[{id, packet.timestamp_ms}] = steady_now();
          }
          watch_sender.send(packet);
        }
        if (tick * 10 >= body * 100 / 3) {
          const auto datagrams =
              adapters::kinect_osc_datagrams(recording.frames[body % recording.frames.size()].bodies[0]);
          for (std::size_t d = 0; d < datagrams.size(); ++d) {
            if (d + 1 == datagrams.size()) {
              std::lock_guard<std::mutex> lock(mutex);
              body_sent.push_back(steady_now());
            }
            ::sendto(socket.get(), datagrams[d].data(), datagrams[d].size(), 0,
                     reinterpret_cast<const sockaddr*>(&to), sizeof to);
          }
          ++body;
        }
      }
      sending = false;
    });
    // Bundle arrivals, by frame (T is the frame's time since the first frame, in seconds).
    std::vector<std::pair<float, Nanoseconds>> arrivals;
    std::thread receiver([&] {
      std::vector<std::uint8_t> buffer(65536);
      while (receiving) {
        pollfd descriptor{vmc_in.get(), POLLIN, 0};
        if (::poll(&descriptor, 1, 20) <= 0) continue;
        const ssize_t n = ::recv(vmc_in.get(), buffer.data(), buffer.size(), 0);
        const Nanoseconds at = steady_now();
        if (n < 4) continue;
        std::uint32_t bits = 0;
        for (int i = 0; i < 4; ++i) bits = (bits << 8) | buffer[static_cast<std::size_t>(n - 4 + i)];
        float t = 0;
        std::memcpy(&t, &bits, sizeof t);
        arrivals.emplace_back(t, at);
      }
    });

    // The live loop: push, then pull and send at once.
    std::optional<Nanoseconds> first_frame;
    std::int64_t first_index = 0;
    std::map<std::int64_t, Nanoseconds> completed_by;  // frame index -> send time of the completing datagram
    const Skeleton<double>& skeleton = live.skeleton();
    const auto drain = [&](Nanoseconds sent) {
      pipeline::LiveFrame frame;
      while (live.pull(frame)) {
        if (!first_frame) {
          first_frame = frame.time;
          first_index = frame.index;
        }
        const auto& out = frame.setups.back();  // fused
        if (!out.body) continue;
        const auto fk = skeleton.joint_positions(out.body->root_position, out.body->world_q_bone);
        std::vector<Eigen::Vector3d> positions(kinect_v2::joint_count);
        for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
          positions[j] = out.joint_position[j].value_or(fk[j]);
        completed_by[frame.index] = sent;
        vmc.send(adapters::vmc_frame(skeleton, positions, out.body->world_q_bone),
                 static_cast<float>(static_cast<double>((frame.time - *first_frame).count()) * 1e-9), false);
      }
    };
    std::size_t bodies = 0;
    const auto on_packet = [&](const adapters::ReceivedPacket& packet) {
      live.push_watch(packet.receive_time, packet.sensor, packet.sample);
      Nanoseconds sent{0};
      {
        std::lock_guard<std::mutex> lock(mutex);
        sent = watch_sent[{packet.sample.packet.sensor_id, packet.sample.packet.timestamp_ms}];
      }
      drain(sent);
    };
    const auto on_body = [&](const adapters::OscBodyFrame& body) {
      kinect_v2::Body with_orientations = body.body;
      adapters::derive_orientations(with_orientations);
      live.push_body(body.receive_time, std::nullopt, with_orientations);
      Nanoseconds sent{0};
      {
        std::lock_guard<std::mutex> lock(mutex);
        sent = bodies < body_sent.size() ? body_sent[bodies] : Nanoseconds(0);
      }
      ++bodies;
      drain(sent);
    };
    while (sending) {
      pollfd descriptors[2] = {{watches.native_handle(), POLLIN, 0}, {kinect.native_handle(), POLLIN, 0}};
      ::poll(descriptors, 2, 5);
      watches.poll_once(on_packet);
      kinect.receive_available(on_body);
      live.advance(steady_now());
      drain(Nanoseconds(0));  // frames let out by the deadline: no completing datagram
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    receiving = false;
    sender.join();
    receiver.join();

    std::vector<double> latency_us;
    for (const auto& [t, at] : arrivals) {
      const std::int64_t index =
          first_index +
          std::llround(static_cast<double>(t) * 1e9 / static_cast<double>(live.options().frame.count()));
      const auto found = completed_by.find(index);
      if (found != completed_by.end() && found->second.count() > 0)
        latency_us.push_back(static_cast<double>((at - found->second).count()) * 1e-3);
    }
    std::size_t by_push = 0;
    for (const auto& entry : completed_by) by_push += entry.second.count() > 0 ? 1 : 0;
    state.counters["frames_by_push"] = static_cast<double>(by_push);
    state.counters["deadline_frames"] = static_cast<double>(live.counters().deadline_frames);
    if (const char* debug = std::getenv("BENCH_LIVE_IO_DEBUG"); debug != nullptr) {
      std::size_t shown = 0;
      for (const auto& [t, at] : arrivals)
        if (shown++ < 5) std::fprintf(stderr, "arrival T=%.6f\n", static_cast<double>(t));
      shown = 0;
      for (const auto& [index, sent] : completed_by)
        if (shown++ < 5)
          std::fprintf(stderr, "frame %lld first %lld sent %lld\n", static_cast<long long>(index),
                       static_cast<long long>(first_index), static_cast<long long>(sent.count()));
    }
    std::sort(latency_us.begin(), latency_us.end());
    state.counters["frames_out"] = static_cast<double>(live.counters().frames);
    state.counters["bundles_sent"] = static_cast<double>(vmc.sent() + vmc.failed());
    state.counters["bundles_received"] = static_cast<double>(arrivals.size());
    state.counters["bodies"] = static_cast<double>(bodies);
    state.counters["watch_packets"] = static_cast<double>(watches.counters().accepted);
    if (latency_us.empty()) {
      state.SkipWithError("no VMC bundle of a datagram-completed frame arrived");
      return;
    }
    const auto at = [&](double q) {
      return latency_us[std::min(latency_us.size() - 1,
                                 static_cast<std::size_t>(q * static_cast<double>(latency_us.size())))];
    };
    state.counters["p50_us"] = at(0.5);
    state.counters["p99_us"] = at(0.99);
    state.counters["max_us"] = latency_us.back();
    state.counters["frames"] = static_cast<double>(latency_us.size());
    state.counters["late_bundles"] = static_cast<double>(completed_by.size() - arrivals.size());
  }
}
BENCHMARK(BM_LiveLoopbackLatency)->Arg(10)->Unit(benchmark::kSecond)->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
