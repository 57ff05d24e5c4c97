#pragma once

/// The smartwatch wire format of the original PresentPostures tool and watch
/// app, parsed and written byte by byte, and the sensor identity used by the
/// receiver. No sockets here (see udp_receiver.hpp, udp_sender.hpp).
///
/// Wire layout, little-endian, no padding, 24 bytes:
///
///   offset  type     field
///   0       uint32   sensor_id     the watch's sensor number
///   4       uint32   timestamp_ms  ms since the sensor's first measurement (its own clock)
///   8       float32  w             earth_q_sensor, scalar first (Android rotation
///   12      float32  x               vector: device frame to east-north-up)
///   16      float32  y
///   20      float32  z
///
/// Datagrams of 25..36 bytes are accepted and the bytes after offset 24 are
/// ignored, as the original tool did. Integers are assembled from bytes with
/// shifts and floats from their IEEE 754 bit patterns with memcpy, so the
/// code gives the same result on any host byte order and never type-puns.
///
/// Validation (parse_smartwatch_packet) rejects a packet with a reason: a
/// wrong size, a NaN or infinite component, or a zero quaternion (the
/// classes of check_quaternion). Any other quaternion is normalised (in
/// double, so huge or subnormal floats neither overflow nor underflow) and
/// flagged `off_unit` when its norm differs from
/// 1 by more than smartwatch_unit_norm_tolerance. Rejections are expected
/// outcomes on a network anyone can send to: they are results, not
/// exceptions; parse_smartwatch_packet_or_throw is the throwing variant.

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <optional>
#include <presentpostures/error.hpp>
#include <presentpostures/quaternion.hpp>
#include <string>
#include <string_view>

namespace presentpostures::adapters {

/// Bytes of one packet on the wire.
inline constexpr std::size_t smartwatch_packet_size = 24;
/// Largest datagram accepted (bytes 24.. are ignored).
inline constexpr std::size_t smartwatch_max_datagram_size = 36;
/// UDP port of the original tool and the watch app.
inline constexpr std::uint16_t smartwatch_default_port = 5040;
/// A received quaternion whose norm differs from 1 by more than this is
/// flagged off_unit (it is normalised either way). Android computes the
/// rotation vector in float, whose rounding stays far below this.
inline constexpr double smartwatch_unit_norm_tolerance = Tolerance<float>::unit_norm;

/// One packet, fields exactly as on the wire.
struct SmartwatchPacket {
  std::uint32_t sensor_id = 0;
  std::uint32_t timestamp_ms = 0;
  float w = 1;  ///< earth_q_sensor, scalar first
  float x = 0;
  float y = 0;
  float z = 0;
};

/// Why a datagram is not a valid packet.
enum class PacketRejection : std::uint8_t {
  wrong_size,       ///< not 24..36 bytes
  not_finite,       ///< a quaternion component is NaN or infinite
  zero_quaternion,  ///< all four components are (+/-) zero
};
inline constexpr std::size_t packet_rejection_count = 3;

inline const char* to_string(PacketRejection rejection) {
  switch (rejection) {
    case PacketRejection::wrong_size: return "wrong_size";
    case PacketRejection::not_finite: return "not_finite";
    case PacketRejection::zero_quaternion: return "zero_quaternion";
  }
  return "unknown";
}

/// A validated packet.
struct SmartwatchSample {
  SmartwatchPacket packet;     ///< as received, bit for bit
  Quaternionf earth_q_sensor;  ///< packet's (w, x, y, z) normalised, sign kept
  double wire_norm = 1;        ///< norm of the quaternion as received
  bool off_unit = false;       ///< |wire_norm - 1| > smartwatch_unit_norm_tolerance
};

/// The outcome of parse_smartwatch_packet: a sample, or the reason and the
/// byte offset of the problem (the datagram size for wrong_size, the
/// offending component for not_finite, 8 for zero_quaternion).
struct SmartwatchParseResult {
  std::optional<SmartwatchSample> sample;
  PacketRejection rejection = PacketRejection::wrong_size;  ///< meaningful when !sample
  std::size_t byte_offset = 0;                              ///< meaningful when !sample

  explicit operator bool() const noexcept { return sample.has_value(); }
};

}  // namespace presentpostures::adapters

namespace presentpostures::detail {

using adapters::PacketRejection;
using adapters::SmartwatchPacket;
using adapters::SmartwatchParseResult;

enum class ByteOrder { little, big };

/// Reads 4 bytes as an unsigned integer in the given byte order. Pure
/// arithmetic on byte values: the host's own order never enters.
inline std::uint32_t load_u32(const std::uint8_t* bytes, ByteOrder order) noexcept {
  const auto b = [bytes](int i) { return static_cast<std::uint32_t>(bytes[i]); };
  if (order == ByteOrder::little) return b(0) | b(1) << 8 | b(2) << 16 | b(3) << 24;
  return b(3) | b(2) << 8 | b(1) << 16 | b(0) << 24;
}

inline void store_u32(std::uint32_t value, std::uint8_t* bytes, ByteOrder order) noexcept {
  for (int i = 0; i < 4; ++i) {
    const int shift = 8 * (order == ByteOrder::little ? i : 3 - i);
    bytes[i] = static_cast<std::uint8_t>(value >> shift);
  }
}

static_assert(std::numeric_limits<float>::is_iec559 && sizeof(float) == sizeof(std::uint32_t),
              "the wire format carries IEEE 754 binary32 floats");

/// The float with this IEEE 754 bit pattern (hosts store float and uint32 in
/// the same byte order, so memcpy maps value to value).
inline float float_from_bits(std::uint32_t bits) noexcept {
  float value;
  std::memcpy(&value, &bits, sizeof value);
  return value;
}

inline std::uint32_t bits_from_float(float value) noexcept {
  std::uint32_t bits;
  std::memcpy(&bits, &value, sizeof bits);
  return bits;
}

/// Writes the 24 bytes in the given byte order. The wire is little-endian;
/// `big` exists so tests can check the codec against a byte-swapped layout.
inline void encode_fields(const SmartwatchPacket& packet, std::uint8_t* out, ByteOrder order) noexcept {
  store_u32(packet.sensor_id, out + 0, order);
  store_u32(packet.timestamp_ms, out + 4, order);
  store_u32(bits_from_float(packet.w), out + 8, order);
  store_u32(bits_from_float(packet.x), out + 12, order);
  store_u32(bits_from_float(packet.y), out + 16, order);
  store_u32(bits_from_float(packet.z), out + 20, order);
}

/// Reads the first 24 bytes in the given byte order. Precondition: 24 bytes readable.
inline SmartwatchPacket decode_fields(const std::uint8_t* in, ByteOrder order) noexcept {
  SmartwatchPacket packet;
  packet.sensor_id = load_u32(in + 0, order);
  packet.timestamp_ms = load_u32(in + 4, order);
  packet.w = float_from_bits(load_u32(in + 8, order));
  packet.x = float_from_bits(load_u32(in + 12, order));
  packet.y = float_from_bits(load_u32(in + 16, order));
  packet.z = float_from_bits(load_u32(in + 20, order));
  return packet;
}

inline SmartwatchParseResult rejected(PacketRejection rejection, std::size_t byte_offset) {
  SmartwatchParseResult result;
  result.rejection = rejection;
  result.byte_offset = byte_offset;
  return result;
}

}  // namespace presentpostures::detail

namespace presentpostures::adapters {

/// True for the datagram sizes the format accepts (24..36 bytes).
constexpr bool is_smartwatch_datagram_size(std::size_t size) noexcept {
  return size >= smartwatch_packet_size && size <= smartwatch_max_datagram_size;
}

/// The packet's 24 wire bytes (little-endian).
inline std::array<std::uint8_t, smartwatch_packet_size> encode_smartwatch_packet(
    const SmartwatchPacket& packet) noexcept {
  std::array<std::uint8_t, smartwatch_packet_size> bytes{};
  detail::encode_fields(packet, bytes.data(), detail::ByteOrder::little);
  return bytes;
}

/// The fields of a datagram, bit for bit, without validating the quaternion;
/// nullopt when the size is not 24..36. `data` may be null when size is 0.
inline std::optional<SmartwatchPacket> decode_smartwatch_packet(const std::uint8_t* data,
                                                                std::size_t size) noexcept {
  if (!is_smartwatch_datagram_size(size)) return std::nullopt;
  return detail::decode_fields(data, detail::ByteOrder::little);
}

/// Checks a packet's quaternion and normalises it (see the file comment).
inline SmartwatchParseResult validate_smartwatch_packet(const SmartwatchPacket& packet) {
  const std::array<double, 4> wxyz{packet.w, packet.x, packet.y, packet.z};
  for (std::size_t i = 0; i < wxyz.size(); ++i)
    if (!std::isfinite(wxyz[i])) return detail::rejected(PacketRejection::not_finite, 8 + 4 * i);
  // Squares of floats neither overflow nor underflow to zero in double
  // (1.4e-45 <= |v| <= 3.4e38), so the plain norm is exact to rounding and
  // zero only for a zero quaternion. This is the receive path: cheaper than
  // safe_normalized's stableNorm, which finite floats do not need.
  const double norm =
      std::sqrt(wxyz[0] * wxyz[0] + wxyz[1] * wxyz[1] + wxyz[2] * wxyz[2] + wxyz[3] * wxyz[3]);
  if (!(norm > 0)) return detail::rejected(PacketRejection::zero_quaternion, 8);
  SmartwatchSample sample;
  sample.packet = packet;
  sample.earth_q_sensor = from_wxyz(static_cast<float>(wxyz[0] / norm), static_cast<float>(wxyz[1] / norm),
                                    static_cast<float>(wxyz[2] / norm), static_cast<float>(wxyz[3] / norm));
  sample.wire_norm = norm;
  sample.off_unit = std::abs(norm - 1.0) > smartwatch_unit_norm_tolerance;
  SmartwatchParseResult result;
  result.sample = sample;
  return result;
}

/// Decodes and validates one datagram. Never throws on any input; `data`
/// may be null when size is 0.
inline SmartwatchParseResult parse_smartwatch_packet(const std::uint8_t* data, std::size_t size) {
  const std::optional<SmartwatchPacket> packet = decode_smartwatch_packet(data, size);
  if (!packet) return detail::rejected(PacketRejection::wrong_size, size);
  return validate_smartwatch_packet(*packet);
}

/// As parse_smartwatch_packet, but throws InputError naming `source` and the
/// byte offset of the problem. For files and tools, not the receive path.
inline SmartwatchSample parse_smartwatch_packet_or_throw(const std::uint8_t* data, std::size_t size,
                                                         const std::string& source) {
  SmartwatchParseResult result = parse_smartwatch_packet(data, size);
  if (result.sample) return *result.sample;
  std::string problem = to_string(result.rejection);
  if (result.rejection == PacketRejection::wrong_size)
    problem += ": " + std::to_string(size) + " bytes, expected 24..36";
  throw InputError({source, std::nullopt, std::nullopt, result.byte_offset}, problem);
}

// ---------------------------------------------------------------------------
// Sensor identity

/// Dotted-quad text of an IPv4 address given as a host-order integer
/// (192.168.0.105 is 0xC0A80069).
inline std::string format_ipv4(std::uint32_t address) {
  std::string text;
  for (int shift = 24; shift >= 0; shift -= 8) {
    if (shift != 24) text += '.';
    text += std::to_string((address >> shift) & 0xFFu);
  }
  return text;
}

/// Parses strict dotted-quad IPv4 text ("127.0.0.1"; no leading zeros, no
/// shorthand) into a host-order integer.
inline std::optional<std::uint32_t> parse_ipv4(std::string_view text) {
  std::uint32_t address = 0;
  for (int part = 0; part < 4; ++part) {
    if (part > 0) {
      if (text.empty() || text.front() != '.') return std::nullopt;
      text.remove_prefix(1);
    }
    std::size_t digits = 0;
    std::uint32_t octet = 0;
    while (digits < text.size() && text[digits] >= '0' && text[digits] <= '9' && digits < 3)
      octet = octet * 10 + static_cast<std::uint32_t>(text[digits++] - '0');
    if (digits == 0 || octet > 255 || (digits > 1 && text.front() == '0')) return std::nullopt;
    text.remove_prefix(digits);
    address = address << 8 | octet;
  }
  if (!text.empty()) return std::nullopt;
  return address;
}

/// A sensor is its source address together with its sensor_id, as in the
/// original tool: two watches may both call themselves sensor 0.
struct SensorKey {
  std::uint32_t source_ipv4 = 0;  ///< host-order integer
  std::uint32_t sensor_id = 0;

  /// One 64-bit value, for hashing and ordering.
  constexpr std::uint64_t packed() const noexcept {
    return static_cast<std::uint64_t>(source_ipv4) << 32 | sensor_id;
  }
  friend constexpr bool operator==(const SensorKey& a, const SensorKey& b) noexcept {
    return a.packed() == b.packed();
  }
  friend constexpr bool operator!=(const SensorKey& a, const SensorKey& b) noexcept { return !(a == b); }
  friend constexpr bool operator<(const SensorKey& a, const SensorKey& b) noexcept {
    return a.packed() < b.packed();
  }
};

/// "192.168.0.105-0", the original tool's sensor name.
inline std::string to_string(const SensorKey& key) {
  return format_ipv4(key.source_ipv4) + "-" + std::to_string(key.sensor_id);
}

struct SensorKeyHash {
  std::size_t operator()(const SensorKey& key) const noexcept {
    return std::hash<std::uint64_t>{}(key.packed());
  }
};

}  // namespace presentpostures::adapters
