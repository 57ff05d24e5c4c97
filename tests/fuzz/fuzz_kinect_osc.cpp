// libFuzzer target for the KinectV2-OSC adapter (adapters/kinect_osc.hpp):
// the input is cut into datagrams (a 2-byte big-endian length before each,
// the rest of the input when it runs short) fed at increasing receive times,
// with flushes in between. Every message ends in exactly one counted
// outcome, at most max_bodies frames are open, and every frame emitted holds
// finite, in-range positions of known tracking states.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <presentpostures/adapters/kinect_osc.hpp>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace presentpostures;
  using namespace presentpostures::adapters;
  KinectOscOptions options;
  options.max_bodies = 3;
  options.max_bundle_elements = 64;
  KinectOscAssembler assembler(options);
  std::uint64_t emitted = 0;
  const auto on_frame = [&](const OscBodyFrame& frame) {
    ++emitted;
    if (frame.joints_received >> kinect_v2::joint_count) __builtin_trap();
    if (frame.last_receive_time < frame.receive_time) __builtin_trap();
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      const auto& joint = frame.body.joints[j];
      if (static_cast<unsigned>(joint.tracking_state) > 2 || joint.orientation_xyzw) __builtin_trap();
      for (const double v : joint.camera_position_m)
        if (!std::isfinite(v) || std::fabs(v) > options.max_abs_position_m) __builtin_trap();
    }
  };
  Nanoseconds t{0};
  std::size_t offset = 0;
  while (offset < size) {
    std::size_t length = size - offset;
    if (length >= 2) {
      const std::size_t wanted = (std::size_t{data[offset]} << 8) | data[offset + 1];
      offset += 2;
      length = std::min(wanted, size - offset);
    }
    assembler.handle_datagram(data + offset, length, t, on_frame);
    offset += length;
    t += std::chrono::milliseconds(1);
    if (assembler.open_frames() > options.max_bodies) __builtin_trap();
    if (length % 7 == 0) assembler.flush(t, on_frame);
  }
  assembler.flush_all(on_frame);
  const KinectOscCounters& c = assembler.counters();
  if (c.messages != c.accepted + c.rejected_total()) __builtin_trap();
  if (c.frames_total() != emitted || assembler.open_frames() != 0) __builtin_trap();
  return 0;
}
