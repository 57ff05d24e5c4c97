// Receives smartwatch packets live over UDP and prints resampled frames:
// each packet's receive time and sensor timestamp feed that sensor's clock
// estimate (eqs. 3-4, skew included), its orientation goes into a streaming
// slerp resampler (eqs. 5-6), and every frame all sensors have determined is
// printed as CSV: t_ms,channel,w,x,y,z (t_ms from the first frame; nan where
// a channel has no value).
//
//   live_watch [--bind ADDR] [--port P] [--duration-s S] [--packets K] [--frame-ms F] [--sensors N]
//
// Defaults: 0.0.0.0, port 5040 (0: the kernel picks one; the port is printed
// on stderr), 10 s or K accepted packets (0: no limit), 10 ms frames, 1 sensor (the first N sensors heard
// become channels 0..N-1; later ones are counted and ignored). Feed it with e.g.
//   presentpostures send PACKETS.csv --to 127.0.0.1:5040

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/clock.hpp>
#include <presentpostures/resample.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace pp = presentpostures;
using pp::Nanoseconds;

int main(int argc, char** argv) {
  pp::adapters::UdpReceiverOptions options;
  double duration_s = 10, frame_ms = 10;
  std::size_t sensors = 1, stop_after = 0;
  try {
    for (int i = 1; i < argc; i += 2) {
      const std::string flag = argv[i], value = i + 1 < argc ? argv[i + 1] : "";
      if (flag == "--bind")
        options.bind_address = value;
      else if (flag == "--port")
        options.port = static_cast<std::uint16_t>(std::stoul(value));
      else if (flag == "--duration-s")
        duration_s = std::stod(value);
      else if (flag == "--frame-ms")
        frame_ms = std::stod(value);
      else if (flag == "--sensors")
        sensors = std::stoul(value);
      else if (flag == "--packets")
        stop_after = std::stoul(value);
      else
        throw std::invalid_argument("unknown option " + flag);
    }
  } catch (const std::exception& error) {
    return std::fprintf(stderr, "live_watch: bad command line (%s)\n", error.what()), 2;
  }
  if (sensors == 0 || !(frame_ms > 0))
    return std::fprintf(stderr, "live_watch: need sensors >= 1, frame-ms > 0\n"), 2;

  std::optional<pp::adapters::UdpReceiver> receiver;
  try {
    receiver.emplace(options);
  } catch (const std::exception& error) {
    return std::fprintf(stderr, "live_watch: %s\n", error.what()), 2;
  }
  std::fprintf(stderr, "live_watch: listening on %s:%u\n", options.bind_address.c_str(), receiver->port());
  std::printf("t_ms,channel,w,x,y,z\n");

  const Nanoseconds frame(static_cast<std::int64_t>(frame_ms * 1e6));
  std::vector<pp::ClockEstimator> clocks(sensors);   // one per channel, on the host receive clock
  std::optional<pp::StreamingResamplerf> resampler;  // made when the first packet fixes the grid's start
  std::size_t ignored = 0, refused = 0, printed = 0;
  pp::Framef out;
  const auto print_ready = [&] {
    while (resampler && resampler->pull(out)) {
      for (std::size_t c = 0; c < sensors; ++c) {
        const auto& q = out.q[c];
        const auto since_start = out.time - resampler->grid().start();
        std::printf("%.3f,%zu,%.7g,%.7g,%.7g,%.7g\n", static_cast<double>(since_start.count()) * 1e-6, c,
                    q.w(), q.x(), q.y(), q.z());
      }
      ++printed;
    }
  };

  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(duration_s);
  while (std::chrono::steady_clock::now() < end &&
         (stop_after == 0 || receiver->counters().accepted < stop_after)) {
    receiver->poll_once([&](const pp::adapters::ReceivedPacket& packet) {
      if (packet.sensor_index >= sensors) return void(++ignored);
      pp::ClockEstimator& clock = clocks[packet.sensor_index];
      const Nanoseconds timestamp = std::chrono::milliseconds(packet.sample.packet.timestamp_ms);
      const pp::PacketResult result = clock.add(packet.receive_time, timestamp);
      const Nanoseconds t = clock.to_common(result.segment, timestamp);
      if (!resampler)
        resampler.emplace(pp::FrameGrid(t - t % frame, frame), sensors, pp::StreamingResamplerf::Options{});
      // The receiver normalised the quaternion; late or repeated samples are refused and counted.
      if (resampler->push(packet.sensor_index, t, packet.sample.earth_q_sensor) != pp::SampleStatus::accepted)
        ++refused;
      print_ready();
    });
  }
  if (resampler) {
    resampler->close_all();  // no more samples: the frames up to the last sample come out
    print_ready();
  }
  // Refusals by reason: a sample whose common time fell behind its predecessor's (eq. 3's
  // minimum delay dropped with a faster packet) is out of order.
  std::size_t out_of_order = 0;
  for (std::size_t c = 0; resampler && c < sensors; ++c)
    out_of_order += resampler->sample_counts(c).out_of_order;
  const auto& counters = receiver->counters();
  std::fprintf(
      stderr,
      "live_watch: %llu datagrams, %llu accepted, %zu samples refused (%zu out of order), %zu from other "
      "sensors, %zu frames\n",
      static_cast<unsigned long long>(counters.datagrams), static_cast<unsigned long long>(counters.accepted),
      refused, out_of_order, ignored, printed);
  return 0;
}
