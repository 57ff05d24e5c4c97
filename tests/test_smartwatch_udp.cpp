#include <catch2/catch.hpp>

#include <array>
#include <cmath>
#include <fstream>
#include <limits>
#include <presentpostures/adapters/smartwatch_udp.hpp>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <presentpostures/io/csv.hpp>
#include <random>
#include <vector>

using namespace presentpostures;
using namespace presentpostures::adapters;

namespace {

std::uint32_t bits(float value) { return presentpostures::detail::bits_from_float(value); }
float from_bits(std::uint32_t value) { return presentpostures::detail::float_from_bits(value); }

bool same_bits(const SmartwatchPacket& a, const SmartwatchPacket& b) {
  return a.sensor_id == b.sensor_id && a.timestamp_ms == b.timestamp_ms && bits(a.w) == bits(b.w) &&
         bits(a.x) == bits(b.x) && bits(a.y) == bits(b.y) && bits(a.z) == bits(b.z);
}

std::uint32_t next32(std::mt19937& rng) { return static_cast<std::uint32_t>(rng()); }

// Any 32-bit patterns, NaN payloads and subnormals included.
SmartwatchPacket random_packet(std::mt19937& rng) {
  SmartwatchPacket packet;
  packet.sensor_id = next32(rng);
  packet.timestamp_ms = next32(rng);
  packet.w = from_bits(next32(rng));
  packet.x = from_bits(next32(rng));
  packet.y = from_bits(next32(rng));
  packet.z = from_bits(next32(rng));
  return packet;
}

// The oracle for a big-endian layout: every 4-byte field reversed.
std::array<std::uint8_t, 24> reverse_each_field(const std::array<std::uint8_t, 24>& bytes) {
  std::array<std::uint8_t, 24> out{};
  for (std::size_t field = 0; field < 6; ++field)
    for (std::size_t i = 0; i < 4; ++i) out[4 * field + i] = bytes[4 * field + 3 - i];
  return out;
}

struct AndroidRow {
  std::int64_t epoch_ms;
  Quaterniond earth_q_device;
};

std::vector<AndroidRow> read_android_recording() {
  const std::string path = std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/android_rotvec_digit0.csv";
  std::ifstream file(path);
  REQUIRE(file);
  io::CsvReader csv(file, path);
  csv.read_header();
  const std::size_t t = csv.column("timestamp");
  const std::size_t w = csv.column("quaternion_w"), x = csv.column("quaternion_x"),
                    y = csv.column("quaternion_y"), z = csv.column("quaternion_z");
  std::vector<AndroidRow> rows;
  while (csv.next_row())
    rows.push_back({csv.integer(t, 0, std::numeric_limits<std::int64_t>::max()),
                    from_wxyz(csv.number(w), csv.number(x), csv.number(y), csv.number(z))});
  return rows;
}

}  // namespace

TEST_CASE("wire bytes are little-endian, field by field, as the original format", "[smartwatch_udp]") {
  SmartwatchPacket packet;
  packet.sensor_id = 0x01020304u;
  packet.timestamp_ms = 0xA0B0C0D0u;
  packet.w = 1.0f;   // 0x3F800000
  packet.x = -2.0f;  // 0xC0000000
  packet.y = 0.5f;   // 0x3F000000
  packet.z = -0.0f;  // 0x80000000
  const std::array<std::uint8_t, 24> expected{0x04, 0x03, 0x02, 0x01, 0xD0, 0xC0, 0xB0, 0xA0,
                                              0x00, 0x00, 0x80, 0x3F, 0x00, 0x00, 0x00, 0xC0,
                                              0x00, 0x00, 0x00, 0x3F, 0x00, 0x00, 0x00, 0x80};
  CHECK(encode_smartwatch_packet(packet) == expected);
  const auto decoded = decode_smartwatch_packet(expected.data(), expected.size());
  REQUIRE(decoded);
  CHECK(same_bits(*decoded, packet));
}

TEST_CASE("serialise then parse reproduces every field bit for bit", "[smartwatch_udp]") {
  std::mt19937 rng(5040);
  for (int i = 0; i < 20000; ++i) {
    const SmartwatchPacket packet = random_packet(rng);
    const auto wire = encode_smartwatch_packet(packet);
    const auto decoded = decode_smartwatch_packet(wire.data(), wire.size());
    REQUIRE(decoded);
    REQUIRE(same_bits(*decoded, packet));
    const SmartwatchParseResult parsed = parse_smartwatch_packet(wire.data(), wire.size());
    if (parsed) REQUIRE(same_bits(parsed.sample->packet, packet));
  }
}

TEST_CASE("simulated big-endian host: byte-swapped buffers round trip and never alias the wire",
          "[smartwatch_udp]") {
  // The codec assembles integers from byte values with shifts, so its
  // result does not depend on the host's byte order. The byte-order
  // parameter lets us run the same code against a big-endian layout: a
  // big-endian encoding must be exactly the wire bytes with each field
  // reversed, decode back bit for bit, and read as little-endian it must
  // give the byte-swapped values (what type punning on a big-endian host
  // would have produced).
  using presentpostures::detail::ByteOrder;
  std::mt19937 rng(7);
  const auto swap32 = [](std::uint32_t v) {
    return (v >> 24) | ((v >> 8) & 0xFF00u) | ((v << 8) & 0xFF0000u) | (v << 24);
  };
  for (int i = 0; i < 5000; ++i) {
    const SmartwatchPacket packet = random_packet(rng);
    const auto little = encode_smartwatch_packet(packet);
    std::array<std::uint8_t, 24> big{};
    presentpostures::detail::encode_fields(packet, big.data(), ByteOrder::big);
    REQUIRE(big == reverse_each_field(little));
    REQUIRE(same_bits(presentpostures::detail::decode_fields(big.data(), ByteOrder::big), packet));
    const SmartwatchPacket misread = presentpostures::detail::decode_fields(big.data(), ByteOrder::little);
    REQUIRE(misread.sensor_id == swap32(packet.sensor_id));
    REQUIRE(misread.timestamp_ms == swap32(packet.timestamp_ms));
    REQUIRE(bits(misread.w) == swap32(bits(packet.w)));
    REQUIRE(bits(misread.z) == swap32(bits(packet.z)));
  }
}

TEST_CASE("datagram sizes: 24..36 accepted with the extra bytes ignored, all others rejected",
          "[smartwatch_udp]") {
  SmartwatchPacket packet;
  packet.sensor_id = 3;
  packet.timestamp_ms = 1234;
  packet.w = 0.5f;
  packet.x = 0.5f;
  packet.y = -0.5f;
  packet.z = 0.5f;
  std::vector<std::uint8_t> datagram(1501, 0xEE);
  const auto wire = encode_smartwatch_packet(packet);
  std::copy(wire.begin(), wire.end(), datagram.begin());
  CHECK(parse_smartwatch_packet(nullptr, 0).rejection == PacketRejection::wrong_size);
  for (std::size_t size = 0; size <= 1500; ++size) {
    const SmartwatchParseResult parsed = parse_smartwatch_packet(datagram.data(), size);
    if (size >= 24 && size <= 36) {
      REQUIRE(parsed);
      REQUIRE(same_bits(parsed.sample->packet, packet));
      REQUIRE_FALSE(parsed.sample->off_unit);
    } else {
      REQUIRE_FALSE(parsed);
      REQUIRE(parsed.rejection == PacketRejection::wrong_size);
      REQUIRE(parsed.byte_offset == size);
    }
  }
}

TEST_CASE("NaN, infinity and zero quaternions are rejected with a reason and offset", "[smartwatch_udp]") {
  const float specials[] = {std::numeric_limits<float>::quiet_NaN(), -std::numeric_limits<float>::quiet_NaN(),
                            std::numeric_limits<float>::signaling_NaN(),
                            std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()};
  for (std::size_t component = 0; component < 4; ++component) {
    for (const float special : specials) {
      std::array<float, 4> wxyz{1, 0, 0, 0};
      wxyz[component] = special;
      const SmartwatchPacket packet{1, 2, wxyz[0], wxyz[1], wxyz[2], wxyz[3]};
      const auto wire = encode_smartwatch_packet(packet);
      const SmartwatchParseResult parsed = parse_smartwatch_packet(wire.data(), wire.size());
      REQUIRE_FALSE(parsed);
      CHECK(parsed.rejection == PacketRejection::not_finite);
      CHECK(parsed.byte_offset == 8 + 4 * component);
    }
  }
  for (const float sign : {1.0f, -1.0f}) {
    const SmartwatchPacket zero{1, 2, 0.0f * sign, -0.0f, 0.0f, 0.0f * sign};
    const auto wire = encode_smartwatch_packet(zero);
    const SmartwatchParseResult parsed = parse_smartwatch_packet(wire.data(), wire.size());
    REQUIRE_FALSE(parsed);
    CHECK(parsed.rejection == PacketRejection::zero_quaternion);
    CHECK(parsed.byte_offset == 8);
  }
}

TEST_CASE("non-unit quaternions are normalised, flagged beyond the stated tolerance, sign kept",
          "[smartwatch_udp]") {
  const auto parse = [](float w, float x, float y, float z) {
    const auto wire = encode_smartwatch_packet({0, 0, w, x, y, z});
    const SmartwatchParseResult parsed = parse_smartwatch_packet(wire.data(), wire.size());
    REQUIRE(parsed);
    return *parsed.sample;
  };
  const float denormal = std::numeric_limits<float>::denorm_min();
  const float huge = std::numeric_limits<float>::max();
  struct Case {
    std::array<float, 4> wxyz;
    bool off_unit;
  };
  const Case cases[] = {
      {{1.0005f, 0, 0, 0}, false},        // within 1e-3
      {{-1.002f, 0, 0, 0}, true},         // beyond
      {{0, 0, 0, denormal}, true},        // the smallest non-zero float
      {{huge, huge, -huge, huge}, true},  // |q|^2 overflows float, not double
      {{0.5f, 0.5f, 0.5f, 0.5f}, false}, {{-0.36605206f, 0.39644709f, 0.64380455f, 0.54254150f}, false},
  };
  for (const Case& c : cases) {
    const SmartwatchSample sample = parse(c.wxyz[0], c.wxyz[1], c.wxyz[2], c.wxyz[3]);
    CHECK(sample.off_unit == c.off_unit);
    CHECK(std::abs(sample.earth_q_sensor.norm() - 1.0f) < 1e-6f);
    // Same direction in 4-D as the input (in long double), same sign.
    long double norm = 0;
    for (const float v : c.wxyz) norm += static_cast<long double>(v) * static_cast<long double>(v);
    norm = std::sqrt(norm);
    const auto out = to_wxyz(sample.earth_q_sensor);
    for (int i = 0; i < 4; ++i)
      CHECK(std::abs(static_cast<long double>(out[i]) -
                     static_cast<long double>(c.wxyz[static_cast<std::size_t>(i)]) / norm) < 1e-7L);
    CHECK(std::abs(sample.wire_norm - static_cast<double>(norm)) <= 1e-12 * static_cast<double>(norm));
  }
}

TEST_CASE("a real Android rotation-vector recording passes through unflagged", "[smartwatch_udp]") {
  const std::vector<AndroidRow> rows = read_android_recording();
  REQUIRE(rows.size() > 200);
  for (const AndroidRow& row : rows) {
    const Quaternionf earth_q_device = row.earth_q_device.cast<float>();
    const SmartwatchPacket packet{0,
                                  static_cast<std::uint32_t>(row.epoch_ms - rows.front().epoch_ms),
                                  earth_q_device.w(),
                                  earth_q_device.x(),
                                  earth_q_device.y(),
                                  earth_q_device.z()};
    const auto wire = encode_smartwatch_packet(packet);
    const SmartwatchParseResult parsed = parse_smartwatch_packet(wire.data(), wire.size());
    REQUIRE(parsed);
    CHECK_FALSE(parsed.sample->off_unit);
    CHECK(angular_distance(parsed.sample->earth_q_sensor.cast<double>(), row.earth_q_device) < 1e-6);
  }
}

TEST_CASE("the throwing variant names the source and the byte offset", "[smartwatch_udp]") {
  const auto wire = encode_smartwatch_packet({0, 0, 1, std::numeric_limits<float>::quiet_NaN(), 0, 0});
  try {
    (void)parse_smartwatch_packet_or_throw(wire.data(), wire.size(), "udp 127.0.0.1:5040");
    FAIL("expected an InputError");
  } catch (const InputError& e) {
    CHECK(std::string(e.what()) == "udp 127.0.0.1:5040 (byte 12): not_finite");
    CHECK(*e.position().byte_offset == 12);
  }
  CHECK_THROWS_WITH(parse_smartwatch_packet_or_throw(wire.data(), 7, "f.bin"),
                    "f.bin (byte 7): wrong_size: 7 bytes, expected 24..36");
  const auto good = encode_smartwatch_packet({9, 10, 0, 1, 0, 0});
  CHECK(parse_smartwatch_packet_or_throw(good.data(), good.size(), "x").packet.sensor_id == 9);
}

TEST_CASE("sensor identity is source address and sensor id, as the original tool", "[smartwatch_udp]") {
  CHECK(to_string(SensorKey{0xC0A80069u, 0}) == "192.168.0.105-0");
  CHECK(to_string(SensorKey{0x7F000001u, 4294967295u}) == "127.0.0.1-4294967295");
  CHECK(SensorKey{1, 2} != SensorKey{2, 1});
  CHECK(parse_ipv4("192.168.0.105") == 0xC0A80069u);
  CHECK(parse_ipv4("0.0.0.0") == 0u);
  CHECK(parse_ipv4("255.255.255.255") == 0xFFFFFFFFu);
  for (const char* bad : {"", "1.2.3", "1.2.3.4.5", "256.0.0.1", "01.2.3.4", "1.2.3.4 ", " 1.2.3.4", "1..2.3",
                          "a.b.c.d", "1.2.3.1000", "-1.2.3.4", "localhost"})
    CHECK_FALSE(parse_ipv4(bad));
  std::mt19937 rng(1);
  for (int i = 0; i < 1000; ++i) {
    const std::uint32_t address = next32(rng);
    REQUIRE(parse_ipv4(format_ipv4(address)) == address);
  }
}

TEST_CASE("loss is estimated from timestamp gaps on a real Android stream", "[smartwatch_udp]") {
  const std::vector<AndroidRow> rows = read_android_recording();
  const auto count_loss = [&](auto keep) {
    SensorCounters counters(SensorKey{0x7F000001u, 0});
    for (std::size_t i = 0; i < rows.size(); ++i)
      if (keep(i))
        counters.record(static_cast<std::uint32_t>(rows[i].epoch_ms - rows.front().epoch_ms), false,
                        Nanoseconds(static_cast<std::int64_t>(i)), 2000);
    return counters;
  };
  // 15-22 ms jitter is not loss.
  const SensorCounters complete = count_loss([](std::size_t) { return true; });
  CHECK(complete.estimated_lost() == 0);
  CHECK(complete.period_ms() >= 18);
  CHECK(complete.period_ms() <= 20);
  CHECK(complete.packets() == rows.size());
  // Every 10th packet lost (after the first 20), then a burst of 3.
  std::size_t dropped = 0;
  const SensorCounters lossy = count_loss([&](std::size_t i) {
    const bool drop = (i > 20 && i % 10 == 0) || (i >= 200 && i < 203);
    dropped += drop ? 1 : 0;
    return !drop;
  });
  CHECK(lossy.estimated_lost() == dropped);

  SensorCounters restarts(SensorKey{});
  for (const std::uint32_t t : {100u, 120u, 120u, 10u, 30u, 50000u, 50020u})
    restarts.record(t, false, Nanoseconds(0), 2000);
  CHECK(restarts.timestamp_repeats() == 1);
  CHECK(restarts.timestamp_backwards() == 1);
  CHECK(restarts.long_gaps() == 1);
  CHECK(restarts.estimated_lost() == 0);
}

TEST_CASE("send pacing keeps each sensor's own pace and order", "[smartwatch_udp]") {
  // Sensor 1 starts at 0 with 20 ms steps; sensor 2 appears after sensor 1's
  // second packet with 10 ms steps; sensor 1 restarts (timestamp goes back).
  const std::vector<SmartwatchPacket> packets{{1, 0, 1, 0, 0, 0},   {1, 20, 1, 0, 0, 0}, {2, 500, 1, 0, 0, 0},
                                              {2, 510, 1, 0, 0, 0}, {1, 40, 1, 0, 0, 0}, {2, 520, 1, 0, 0, 0},
                                              {1, 5, 1, 0, 0, 0}};
  const auto schedule = schedule_by_timestamps(packets, 2.0);
  std::vector<std::pair<std::uint32_t, std::int64_t>> got;
  for (const auto& entry : schedule) got.emplace_back(entry.packet.timestamp_ms, entry.due.count());
  const std::vector<std::pair<std::uint32_t, std::int64_t>> expected{
      {0, 0},         {20, 10000000},  {500, 10000000}, {510, 15000000},
      {40, 20000000}, {520, 20000000}, {5, 20000000}};
  CHECK(got == expected);

  CHECK(parse_udp_endpoint("127.0.0.1:5040")->port == 5040);
  CHECK(parse_udp_endpoint("127.0.0.1:5040")->address == 0x7F000001u);
  for (const char* bad : {"127.0.0.1", "127.0.0.1:", "127.0.0.1:0", "127.0.0.1:65536", ":5040",
                          "127.0.0.1:50a", "host:5040", "127.0.0.1:123456"})
    CHECK_FALSE(parse_udp_endpoint(bad));
}
