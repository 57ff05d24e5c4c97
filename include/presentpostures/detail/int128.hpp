#pragma once

/// Exact signed 128-bit integers for FrameGrid (resample.hpp) and the clock
/// hull (clock.hpp): products of two int64 and their sums, divided by an
/// int64. detail::Int128 is the compiler's __int128 where it has one (GCC,
/// Clang) and PortableInt128 otherwise (MSVC) or when
/// PRESENTPOSTURES_PORTABLE_INT128 is defined (CI builds that way to test
/// this path). PortableInt128 is standard C++: two's complement in two
/// 64-bit words, truncating division like the built-in types.

#include <cstdint>
#include <limits>
#include <presentpostures/error.hpp>

namespace presentpostures::detail {

class PortableInt128 {
 public:
  constexpr PortableInt128() = default;
  /// Implicit, like a built-in integer conversion (sign-extended).
  constexpr PortableInt128(std::int64_t value)  // NOLINT(google-explicit-constructor)
      : high_(value < 0 ? ~std::uint64_t{0} : 0), low_(static_cast<std::uint64_t>(value)) {}

  /// The low 64 bits as int64 (the value when it fits, as static_cast of an __int128).
  explicit operator std::int64_t() const {
    // Two's complement reinterpretation without implementation-defined casts.
    return low_ <= static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())
               ? static_cast<std::int64_t>(low_)
               : -static_cast<std::int64_t>(~low_) - 1;
  }
  explicit operator long double() const {
    const PortableInt128 magnitude = negative() ? -*this : *this;
    const long double value = static_cast<long double>(magnitude.high_) * 18446744073709551616.0L +
                              static_cast<long double>(magnitude.low_);
    return negative() ? -value : value;
  }

  friend PortableInt128 operator+(PortableInt128 a, PortableInt128 b) {
    const std::uint64_t low = a.low_ + b.low_;
    return PortableInt128(a.high_ + b.high_ + std::uint64_t{low < a.low_}, low);
  }
  friend PortableInt128 operator-(PortableInt128 a) { return PortableInt128(~a.high_, ~a.low_) + 1; }
  friend PortableInt128 operator-(PortableInt128 a, PortableInt128 b) { return a + -b; }
  /// The product modulo 2^128, as the built-in wraps (exact when it fits).
  friend PortableInt128 operator*(PortableInt128 a, PortableInt128 b) {
    PortableInt128 product = multiply(a.low_, b.low_);
    product.high_ += a.high_ * b.low_ + a.low_ * b.high_;
    return product;
  }
  /// Truncating division; the divisor must be nonzero and fit in int64
  /// (every use here divides by an int64).
  friend PortableInt128 operator/(PortableInt128 a, PortableInt128 b) {
    PortableInt128 quotient, remainder;
    divide(a, b, quotient, remainder);
    return quotient;
  }
  friend PortableInt128 operator%(PortableInt128 a, PortableInt128 b) {
    PortableInt128 quotient, remainder;
    divide(a, b, quotient, remainder);
    return remainder;
  }
  PortableInt128& operator+=(PortableInt128 b) { return *this = *this + b; }

  friend bool operator==(PortableInt128 a, PortableInt128 b) {
    return a.high_ == b.high_ && a.low_ == b.low_;
  }
  friend bool operator!=(PortableInt128 a, PortableInt128 b) { return !(a == b); }
  friend bool operator<(PortableInt128 a, PortableInt128 b) {
    if (a.high_ != b.high_) return a.negative() != b.negative() ? a.negative() : a.high_ < b.high_;
    return a.low_ < b.low_;
  }
  friend bool operator>(PortableInt128 a, PortableInt128 b) { return b < a; }
  friend bool operator<=(PortableInt128 a, PortableInt128 b) { return !(b < a); }
  friend bool operator>=(PortableInt128 a, PortableInt128 b) { return !(a < b); }

  std::uint64_t high_bits() const { return high_; }
  std::uint64_t low_bits() const { return low_; }

 private:
  constexpr PortableInt128(std::uint64_t high, std::uint64_t low) : high_(high), low_(low) {}
  bool negative() const { return (high_ >> 63) != 0; }

  /// a * b exactly, from 32-bit halves.
  static PortableInt128 multiply(std::uint64_t a, std::uint64_t b) {
    const std::uint64_t mask = 0xffffffffu;
    const std::uint64_t a_low = a & mask, a_high = a >> 32, b_low = b & mask, b_high = b >> 32;
    const std::uint64_t low_low = a_low * b_low, low_high = a_low * b_high, high_low = a_high * b_low;
    const std::uint64_t middle = (low_low >> 32) + (low_high & mask) + (high_low & mask);
    const std::uint64_t low = (middle << 32) | (low_low & mask);
    const std::uint64_t high = a_high * b_high + (low_high >> 32) + (high_low >> 32) + (middle >> 32);
    return PortableInt128(high, low);
  }

  static void divide(PortableInt128 a, PortableInt128 b, PortableInt128& quotient,
                     PortableInt128& remainder) {
    PRESENTPOSTURES_ASSERT(b != 0 && b >= std::numeric_limits<std::int64_t>::min() &&
                               b <= std::numeric_limits<std::int64_t>::max(),
                           "PortableInt128: divisor zero or beyond int64");
    const PortableInt128 magnitude = a.negative() ? -a : a;  // 2^127 stays right as unsigned
    const std::uint64_t divisor = b.negative() ? 0 - b.low_ : b.low_;
    // Schoolbook in base 2^64: the high word, then the low word bit by bit
    // with a remainder that stays below the divisor.
    const std::uint64_t quotient_high = magnitude.high_ / divisor;
    std::uint64_t rest = magnitude.high_ % divisor;
    std::uint64_t quotient_low = 0;
    for (int bit = 63; bit >= 0; --bit) {
      const bool carry = (rest >> 63) != 0;
      rest = (rest << 1) | ((magnitude.low_ >> bit) & 1);
      quotient_low <<= 1;
      if (carry || rest >= divisor) {
        rest -= divisor;
        quotient_low |= 1;
      }
    }
    quotient = PortableInt128(quotient_high, quotient_low);
    remainder = PortableInt128(0, rest);
    if (a.negative() != b.negative()) quotient = -quotient;
    if (a.negative()) remainder = -remainder;  // the sign of the dividend, as the built-in
  }

  std::uint64_t high_ = 0;
  std::uint64_t low_ = 0;
};

#if defined(__SIZEOF_INT128__) && !defined(PRESENTPOSTURES_PORTABLE_INT128)
__extension__ typedef __int128 Int128;
#else
using Int128 = PortableInt128;
#endif

}  // namespace presentpostures::detail
