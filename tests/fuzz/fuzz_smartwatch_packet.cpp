// libFuzzer target for the smartwatch packet codec (adapters/smartwatch_udp.hpp):
// any datagram is either a valid sample that re-encodes to its own first 24
// bytes with a unit quaternion, or a rejection with a reason and an offset
// inside the datagram; the same bytes as text never break the IPv4 and
// endpoint parsers, and the per-sensor loss estimator stays consistent.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <presentpostures/adapters/smartwatch_udp.hpp>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <string_view>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace presentpostures::adapters;
  const SmartwatchParseResult parsed = parse_smartwatch_packet(data, size);
  const auto decoded = decode_smartwatch_packet(data, size);
  if (decoded.has_value() != is_smartwatch_datagram_size(size)) __builtin_trap();
  if (parsed) {
    if (!decoded) __builtin_trap();
    const auto wire = encode_smartwatch_packet(parsed.sample->packet);
    if (std::memcmp(wire.data(), data, wire.size()) != 0) __builtin_trap();
    if (!(std::abs(parsed.sample->earth_q_sensor.norm() - 1.0f) < 1e-5f)) __builtin_trap();
    if (!std::isfinite(parsed.sample->wire_norm) || !(parsed.sample->wire_norm > 0)) __builtin_trap();
  } else {
    if (parsed.rejection == PacketRejection::wrong_size) {
      if (decoded || parsed.byte_offset != size) __builtin_trap();
    } else if (!decoded || parsed.byte_offset < 8 || parsed.byte_offset + 4 > smartwatch_packet_size) {
      __builtin_trap();
    }
  }

  const std::string_view text(reinterpret_cast<const char*>(data), size);
  if (const auto address = parse_ipv4(text))
    if (format_ipv4(*address) != text) __builtin_trap();
  if (const auto endpoint = parse_udp_endpoint(text))
    if (endpoint->port == 0) __builtin_trap();

  // The input as a stream of 32-bit timestamps of one sensor.
  SensorCounters counters(SensorKey{0x7F000001u, 0});
  for (std::size_t offset = 0; offset + 4 <= size; offset += 4) {
    std::uint32_t timestamp_ms = 0;
    std::memcpy(&timestamp_ms, data + offset, sizeof timestamp_ms);
    counters.record(timestamp_ms, false, presentpostures::Nanoseconds(0), 2000);
  }
  if (counters.packets() != size / 4) __builtin_trap();
  if (counters.period_ms() > 2000) __builtin_trap();
  return 0;
}
