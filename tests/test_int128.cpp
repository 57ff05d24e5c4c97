// detail::PortableInt128 (the 128-bit arithmetic of FrameGrid and the clock
// hull where the compiler has no __int128) against the compiler's __int128
// as the oracle, on edge values and seeded random ones.
#include <catch2/catch.hpp>
#include <cstdint>
#include <limits>
#include <presentpostures/detail/int128.hpp>
#include <random>
#include <vector>

using presentpostures::detail::PortableInt128;

#ifdef __SIZEOF_INT128__
namespace {

__extension__ typedef __int128 Oracle;
__extension__ typedef unsigned __int128 OracleUnsigned;

bool equal(PortableInt128 value, Oracle expected) {
  const auto bits = static_cast<OracleUnsigned>(expected);
  return value.high_bits() == static_cast<std::uint64_t>(bits >> 64) &&
         value.low_bits() == static_cast<std::uint64_t>(bits);
}

PortableInt128 from_oracle(Oracle value) {
  // Rebuilt through the class's own arithmetic: high * 2^64 + low.
  const auto bits = static_cast<OracleUnsigned>(value);
  const auto high = static_cast<std::int64_t>(static_cast<std::uint64_t>(bits >> 64));
  const auto low = static_cast<std::uint64_t>(bits);
  const PortableInt128 two32 = PortableInt128(std::int64_t{1} << 32);
  const PortableInt128 low_part = PortableInt128(static_cast<std::int64_t>(low >> 32)) * two32 +
                                  PortableInt128(static_cast<std::int64_t>(low & 0xffffffffu));
  return PortableInt128(high) * two32 * two32 + low_part;
}

}  // namespace

TEST_CASE("PortableInt128 matches __int128 on edge and random operands", "[int128]") {
  constexpr std::int64_t max = std::numeric_limits<std::int64_t>::max();
  constexpr std::int64_t min = std::numeric_limits<std::int64_t>::min();
  std::vector<std::int64_t> values{0,
                                   1,
                                   -1,
                                   2,
                                   -2,
                                   3,
                                   7,
                                   -7,
                                   1'000'000'000,
                                   -1'000'000'000,
                                   max,
                                   min,
                                   max - 1,
                                   min + 1,
                                   std::int64_t{1} << 32,
                                   -(std::int64_t{1} << 32),
                                   (std::int64_t{1} << 32) - 1,
                                   std::int64_t{1} << 62};
  std::mt19937_64 rng(128);
  std::uniform_int_distribution<std::int64_t> any(min, max);
  std::uniform_int_distribution<int> bits(0, 63);
  for (int i = 0; i < 300; ++i) values.push_back(any(rng) >> bits(rng));  // all magnitudes
  std::size_t checked = 0;
  for (std::int64_t a : values) {
    for (std::int64_t b : values) {
      const Oracle product = Oracle(a) * b;
      const PortableInt128 p = PortableInt128(a) * PortableInt128(b);
      REQUIRE(equal(p, product));
      REQUIRE(equal(PortableInt128(a) + PortableInt128(b), Oracle(a) + b));
      REQUIRE(equal(PortableInt128(a) - PortableInt128(b), Oracle(a) - b));
      REQUIRE((PortableInt128(a) < PortableInt128(b)) == (a < b));
      // 128-bit dividends (products plus an offset) by every int64 divisor.
      const Oracle dividend = product + a;
      const PortableInt128 d = p + PortableInt128(a);
      REQUIRE(equal(d, dividend));
      REQUIRE(equal(from_oracle(dividend), dividend));
      REQUIRE((d < PortableInt128(0)) == (dividend < 0));
      REQUIRE((d <= PortableInt128(b)) == (dividend <= b));
      REQUIRE(static_cast<std::int64_t>(d) == static_cast<std::int64_t>(dividend));
      REQUIRE(static_cast<long double>(d) == static_cast<long double>(dividend));
      if (b != 0 && !(dividend == std::numeric_limits<Oracle>::min() && b == -1)) {
        REQUIRE(equal(d / PortableInt128(b), dividend / b));
        REQUIRE(equal(d % PortableInt128(b), dividend % b));
      }
      ++checked;
    }
  }
  // The extremes of the 128-bit range.
  const Oracle most = std::numeric_limits<Oracle>::max(), least = std::numeric_limits<Oracle>::min();
  REQUIRE(equal(from_oracle(most), most));
  REQUIRE(equal(from_oracle(least), least));
  REQUIRE(equal(from_oracle(least) / PortableInt128(max), least / max));
  REQUIRE(equal(from_oracle(least) % PortableInt128(min), least % min));
  REQUIRE(equal(from_oracle(most) / PortableInt128(min), most / min));
  REQUIRE(equal(-from_oracle(least), least));  // wraps like the built-in
  REQUIRE(from_oracle(least) < from_oracle(most));
  CHECK(checked == values.size() * values.size());
}
#else
TEST_CASE("PortableInt128: no __int128 oracle on this compiler", "[int128]") {
  // The grid and clock tests cover the portable path here.
  CHECK(PortableInt128(-7) / PortableInt128(2) == PortableInt128(-3));
  CHECK(PortableInt128(-7) % PortableInt128(2) == PortableInt128(-1));
}
#endif
