// libFuzzer target for the BVH reader (io/bvh.hpp): any text either parses
// or throws InputError with line, column and byte; what parses is posed
// (forward kinematics) at its first and last frame, so the values the reader
// admits (OFFSETs, channels, frame count and time) are ones the poses take
// without overflow, UB or a failed precondition, in float and double.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <presentpostures/io/bvh.hpp>
#include <string_view>

namespace {

template <class Scalar>
void parse_and_pose(std::string_view text) {
  using namespace presentpostures;
  try {
    const io::BvhMotion<Scalar> motion = io::parse_bvh<Scalar>(text, "fuzz");
    if (motion.frame_time().count() <= 0) __builtin_trap();
    if (motion.frame_count * motion.channel_count != motion.values.size()) __builtin_trap();
    for (const std::size_t frame : {std::size_t{0}, motion.frame_count - 1}) {
      if (frame >= motion.frame_count) continue;
      const auto pose = motion.pose(frame);
      for (const auto& p : pose.position)
        if (!p.allFinite()) __builtin_trap();  // values within +-1e6: positions stay finite
    }
  } catch (const InputError& e) {
    if (!e.position().line || !e.position().byte_offset) __builtin_trap();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  parse_and_pose<double>(text);
  parse_and_pose<float>(text);
  return 0;
}
