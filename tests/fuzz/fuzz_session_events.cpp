// Structure-aware libFuzzer target for session logs (io/session_log.hpp)
// and their events (pipeline/session_events.hpp). The fuzzer's bytes are not
// the file: they drive a generator that writes a well-formed XDF session
// (file header, events, watch and Kinect streams) whose *decoded values*
// are mutated: each event is one of the documented events with fields
// replaced by values of the wrong type, out-of-range numbers, invalid UTF-8
// or raw bytes; samples get time stamps, quaternions, positions and
// tracking states from a table of hostile doubles or from the raw bytes.
// Byte-level fuzzing (fuzz_xdf_reader) rarely gets past the chunk framing
// to these values. Every record then either decodes and is interpreted,
// or throws InputError naming the file; never a crash, UB or an nlohmann
// exception.

#include <fuzzer/FuzzedDataProvider.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/pipeline/session_events.hpp>
#include <sstream>
#include <string>
#include <vector>

namespace {

using namespace presentpostures;

double hostile_double(FuzzedDataProvider& in) {
  static const double table[] = {0.0,
                                 -0.0,
                                 1.0,
                                 -1.0,
                                 0.5,
                                 1e-300,
                                 1e200,
                                 -1e200,
                                 1e308,
                                 9.3e9,
                                 -9.3e9,
                                 2.0,
                                 1e6,
                                 1e6 + 1,
                                 4294967296.0,
                                 9007199254740993.0,
                                 std::numeric_limits<double>::quiet_NaN(),
                                 std::numeric_limits<double>::infinity(),
                                 -std::numeric_limits<double>::infinity(),
                                 std::numeric_limits<double>::denorm_min()};
  if (in.ConsumeBool()) return in.PickValueInArray(table);
  return in.ConsumeFloatingPoint<double>();
}

nlohmann::json hostile_json(FuzzedDataProvider& in, int depth = 0) {
  switch (in.ConsumeIntegralInRange<int>(0, depth > 2 ? 4 : 7)) {
    case 0: return nullptr;
    case 1: return in.ConsumeBool();
    case 2: {
      const double v = hostile_double(in);
      return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(in.ConsumeIntegral<std::int64_t>());
    }
    case 3: return in.ConsumeRandomLengthString(32);  // may be invalid UTF-8
    case 4: return in.ConsumeIntegral<std::uint64_t>();
    case 5: {
      nlohmann::json array = nlohmann::json::array();
      const int n = in.ConsumeIntegralInRange<int>(0, 5);
      for (int i = 0; i < n; ++i) array.push_back(hostile_json(in, depth + 1));
      return array;
    }
    case 6: {
      nlohmann::json array = nlohmann::json::array();
      const int n = in.ConsumeIntegralInRange<int>(0, 5);
      for (int i = 0; i < n; ++i) {
        const double v = hostile_double(in);
        array.push_back(std::isfinite(v) ? v : 0.0);
      }
      return array;
    }
    default: {
      nlohmann::json object = nlohmann::json::object();
      object[in.ConsumeRandomLengthString(8)] = hostile_json(in, depth + 1);
      return object;
    }
  }
}

/// One of the documented events, its fields then mutated.
std::string hostile_event(FuzzedDataProvider& in) {
  static const char* const templates[] = {
      R"({"event":"session","frame_ms":10})",
      R"({"event":"board","world_q_board_wxyz":[1,0,0,0],"world_p_board":[0,1,2],"pattern":"paper"})",
      R"({"event":"bone_assignment","dominant":"right","assignments":[{"role":"wrist_watch","sensor":"s-0"}]})",
      R"({"event":"alignment_pose","begin_s":1,"end_s":2,"world_q_sensor_aligned_wxyz":[1,0,0,0]})",
      R"({"event":"default_pose","begin_s":3,"end_s":4,"world_q_rest_pose_wxyz":[1,0,0,0]})",
      R"({"event":"shape","id":"large_circle","begin_s":5,"end_s":9})",
      R"({"event":"simulation_truth","watches":[{"sensor":"s-0","skew_ppm":3}]})"};
  if (in.ConsumeIntegralInRange<int>(0, 15) == 0) return in.ConsumeRandomLengthString(64);  // raw bytes
  nlohmann::json event = nlohmann::json::parse(in.PickValueInArray(templates));
  const int mutations = in.ConsumeIntegralInRange<int>(0, 3);
  for (int m = 0; m < mutations; ++m) {
    std::vector<std::string> keys;
    for (const auto& item : event.items()) keys.push_back(item.key());
    // An event whose keys were all erased has none to pick (keys.size() - 1 would wrap).
    const std::string key = in.ConsumeBool() && !keys.empty()
                                ? keys[in.ConsumeIntegralInRange<std::size_t>(0, keys.size() - 1)]
                                : in.ConsumeRandomLengthString(12);
    if (in.ConsumeIntegralInRange<int>(0, 7) == 0)
      event.erase(key);
    else
      event[key] = hostile_json(in);
  }
  // Invalid UTF-8 is kept as bytes, as a hostile writer would put it in the file.
  return event.dump(-1, ' ', false, nlohmann::json::error_handler_t::ignore);
}

void chunk(std::string& out, io::XdfTag tag, const std::uint32_t* stream_id, const std::string& content) {
  io::detail::append_varlen(out, 2 + (stream_id != nullptr ? 4 : 0) + content.size());
  io::detail::append_le(out, static_cast<std::uint16_t>(tag));
  if (stream_id != nullptr) io::detail::append_le(out, *stream_id);
  out += content;
}

void stream_header(std::string& out, std::uint32_t id, io::XdfStreamInfo info) {
  chunk(out, io::XdfTag::stream_header, &id, io::detail::stream_header_xml(info, 0.0));
}

/// A Samples chunk of `count` samples with `channels` doubles (or one string) each.
template <class Value>
void samples(std::string& out, std::uint32_t id, FuzzedDataProvider& in, std::size_t count, Value&& value) {
  std::string content;
  io::detail::append_varlen(content, count);
  for (std::size_t i = 0; i < count; ++i) {
    content += static_cast<char>(8);
    io::detail::append_f64(content, in.ConsumeBool() ? static_cast<double>(i) : hostile_double(in));
    value(content, i);
  }
  chunk(out, io::XdfTag::samples, &id, content);
}

std::string session(FuzzedDataProvider& in) {
  std::string out = "XDF:";
  chunk(out, io::XdfTag::file_header, nullptr,
        "<?xml version=\"1.0\"?>\n<info><version>1.0</version><presentpostures_session_log>1"
        "</presentpostures_session_log></info>\n");
  io::XdfStreamInfo events;
  events.name = "session events";
  events.format = io::XdfFormat::string;
  events.channel_count = 1;
  events.desc = {{"presentpostures_stream", "events"}};
  stream_header(out, 1, events);
  io::XdfStreamInfo watch;
  watch.name = "watch";
  watch.format = io::XdfFormat::double64;
  watch.channel_count = io::watch_channel_count;
  watch.desc = {{"presentpostures_stream", "watch"}, {"source", "s"}, {"sensor_id", "0"}};
  stream_header(out, 2, watch);
  io::XdfStreamInfo kinect;
  kinect.name = "kinect";
  kinect.format = io::XdfFormat::double64;
  kinect.channel_count = io::kinect_channel_count;
  kinect.desc = {{"presentpostures_stream", "kinect_body"}};
  stream_header(out, 3, kinect);

  while (in.remaining_bytes() > 0) {
    const std::size_t count = in.ConsumeIntegralInRange<std::size_t>(1, 4);
    switch (in.ConsumeIntegralInRange<int>(0, 2)) {
      case 0:
        samples(out, 1, in, count, [&](std::string& content, std::size_t) {
          const std::string text = hostile_event(in);
          io::detail::append_varlen(content, text.size());
          content += text;
        });
        break;
      case 1:
        samples(out, 2, in, count, [&](std::string& content, std::size_t i) {
          io::detail::append_f64(content,
                                 in.ConsumeBool() ? static_cast<double>(10 * i) : hostile_double(in));
          for (int c = 0; c < 4; ++c)
            io::detail::append_f64(content, in.ConsumeBool() ? (c == 0 ? 1.0 : 0.0)
                                                             : static_cast<double>(static_cast<float>(0.5)));
        });
        break;
      default:
        samples(out, 3, in, count, [&](std::string& content, std::size_t i) {
          io::detail::append_f64(content, static_cast<double>(333333 * i));
          io::detail::append_f64(content, 0);
          io::detail::append_f64(content, 1);
          // Mostly plausible joints; a few channels hostile.
          const std::size_t hostile = in.ConsumeIntegralInRange<std::size_t>(0, 3);
          std::vector<std::size_t> targets;
          for (std::size_t h = 0; h < hostile; ++h)
            targets.push_back(in.ConsumeIntegralInRange<std::size_t>(0, 25 * 8 - 1));
          for (std::size_t c = 0; c < 25 * 8; ++c) {
            static const double plausible[8] = {0.1, 0.2, 2.0, 1, 0, 0, 0, 2};
            double v = plausible[c % 8];
            for (const std::size_t t : targets)
              if (t == c) v = hostile_double(in);
            io::detail::append_f64(content, v);
          }
        });
        break;
    }
  }
  return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzedDataProvider in(data, size);
  const std::string bytes = session(in);
  std::istringstream stream(bytes, std::ios::binary);
  pipeline::SessionEvents events;
  try {
    io::SessionLogReader reader(stream, "fuzz");
    while (const auto record = reader.next()) {
      if (const auto* event = std::get_if<io::SessionEvent>(&record->data)) {
        try {
          pipeline::detail::read_event(events, *event, "fuzz");
        } catch (const InputError& e) {
          if (e.position().source.rfind("fuzz", 0) != 0) __builtin_trap();
        }
      } else if (const auto* body = std::get_if<io::KinectBodySample>(&record->data)) {
        // What the reader admits is finite and within range: squared distances cannot overflow.
        for (const auto& joint : body->joints)
          for (const double p : joint.position_m)
            if (!(std::fabs(p) <= io::InputLimits::max_position_m)) __builtin_trap();
      }
    }
  } catch (const InputError& e) {
    if (!e.position().byte_offset || *e.position().byte_offset > bytes.size()) __builtin_trap();
  }
  if (events.frame_ms && !(*events.frame_ms >= 0.1 && *events.frame_ms <= 10000)) __builtin_trap();
  return 0;
}
