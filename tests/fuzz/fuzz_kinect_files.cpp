// libFuzzer target for the Kinect file readers (io/kinect_files.hpp): the
// first byte picks the reader (and KERAAL's frame rate), the rest is the
// file. A file either reads or throws InputError naming a line; what reads
// goes on through the presenter's stream and the bone-length estimate (the
// path where a joint at 1e200 m once aborted), so every decoded value that
// passes the readers is one the rest of the library accepts.

#include <cstddef>
#include <cstdint>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <presentpostures/skeleton.hpp>
#include <sstream>
#include <string>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace presentpostures;
  if (size == 0) return 0;
  const std::uint8_t selector = data[0];
  std::istringstream in(std::string(reinterpret_cast<const char*>(data) + 1, size - 1), std::ios::binary);
  try {
    static constexpr double rates[] = {0.01, 1, 30, 1e6};
    const io::KinectRecording recording = (selector & 1) != 0
                                              ? io::read_laban_csv(in, "fuzz")
                                              : io::read_keraal(in, "fuzz", rates[(selector >> 1) & 3]);
    kinect_v2::BodyStreams streams;
    for (const auto& frame : recording.frames) streams.push(frame);
    const auto presenter = streams.presenter();
    if (!presenter) return 0;
    Skeletond skeleton = kinect_v2::skeleton<double>();
    const auto lengths = kinect_v2::estimate_bone_lengths(skeleton, streams.stream(*presenter));
    apply_bone_lengths(skeleton, lengths);
    const auto& body = streams.stream(*presenter).bodies.front();
    (void)kinect_v2::body_pose(skeleton, body);
  } catch (const InputError& e) {
    if (!e.position().line) __builtin_trap();  // every reader error names its line
  }
  return 0;
}
