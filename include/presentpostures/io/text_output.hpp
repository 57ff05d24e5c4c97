#pragma once

/// Fast text output for the file writers (CSV, BVH, SVG): numbers formatted
/// with std::to_chars (no locale, no format string parsing; the shortest
/// form that reads back to the same value), appended to an in-memory buffer
/// that goes to the stream in large chunks, one write call per chunk instead
/// of one per field. Formatting was most of a replay's CPU time with
/// snprintf and per-field stream insertion (docs/kernels.md, "Output").

#include <charconv>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <ostream>
#include <presentpostures/error.hpp>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>

namespace presentpostures::io {

namespace detail {

#if defined(__SIZEOF_INT128__)
__extension__ typedef unsigned __int128 TextUint128;

/// 10^0 ... 10^19 (the uint64 range).
struct TextPowers10 {
  std::uint64_t value[20];
  constexpr TextPowers10() : value{} {
    value[0] = 1;
    for (int i = 1; i < 20; ++i) value[i] = value[i - 1] * 10;
  }
  constexpr std::uint64_t operator[](int i) const { return value[i]; }
};
inline constexpr TextPowers10 power10{};

/// Writes `value` < 10^8 as exactly 8 digits (leading zeros).
inline void write_8_digits(char* out, std::uint32_t value) {
  static constexpr char pairs[] =
      "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
      "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
      "8081828384858687888990919293949596979899";
  const std::uint32_t high = value / 10000, low = value % 10000;
  std::memcpy(out, pairs + 2 * (high / 100), 2);
  std::memcpy(out + 2, pairs + 2 * (high % 100), 2);
  std::memcpy(out + 4, pairs + 2 * (low / 100), 2);
  std::memcpy(out + 6, pairs + 2 * (low % 100), 2);
}

/// Writes the shortest round-trip form of `value` exactly as std::to_chars would, for
/// normal doubles with 1e-4 <= |value| < 2^52 (a BVH's angles and positions), and returns
/// the end (`out` needs 40 bytes); nullptr for every other value (then use std::to_chars).
/// libstdc++'s to_chars (Ryu) took 54-55 ns a number here, the largest part of a replay's
/// BVH output; this 41-43 ns (docs/kernels.md). The method: value = m * 2^e; with 10^k such
/// that value * 10^k has 18 or 19 integer digits, the value and its rounding interval (half
/// an ulp each side, a quarter below a power of two; the ends belong to it when m is even,
/// as strtod rounds to even) are exact 128-bit fixed-point numbers 4m * 10^k / 2^(2 - e).
/// Digits are removed while a number with fewer digits stays inside the interval (Ryu's
/// criterion, Adams 2018, PLDI); the last kept digits are rounded to nearest, ties to even,
/// and kept inside the interval. Then fixed or scientific notation, whichever is shorter,
/// fixed on a tie (C++17's rule for to_chars without a format). tests/test_csv.cpp checks
/// it against std::to_chars on 2 million values.
inline char* shortest_double_fast(char* out, double value) {
  std::uint64_t bits = 0;
  std::memcpy(&bits, &value, sizeof bits);
  const int biased = static_cast<int>((bits >> 52) & 0x7ff);
  const std::uint64_t fraction = bits & ((std::uint64_t(1) << 52) - 1);
  const int e = biased - 1075;                // |value| = m * 2^e
  if (biased == 0 || e > -1) return nullptr;  // zero, subnormal, >= 2^52, inf, nan
  const std::uint64_t m = fraction | (std::uint64_t(1) << 52);
  // floor(log10(2^(e+52))) <= floor(log10|value|) <= that + 1: 78913 / 2^18 ~ log10(2).
  const int log10_low = (e + 52) >= 0 ? ((e + 52) * 78913) >> 18 : -((-(e + 52) * 78913 + 262143) >> 18);
  const int k = 17 - log10_low;  // |value| * 10^k in [10^17, 10^19)
  if (k < 0 || k > 21) return nullptr;
  constexpr std::uint64_t e19 = 10000000000000000000u;
  const TextUint128 p10 = k <= 19 ? TextUint128(power10[k]) : TextUint128(power10[k - 19]) * e19;
  const int shift = 2 - e;  // the fixed point's fraction bits, 3 to 73 here
  const TextUint128 mask = (TextUint128(1) << shift) - 1;
  const TextUint128 mid = TextUint128(4 * m) * p10;
  const TextUint128 high = mid + 2 * p10;
  const TextUint128 low = mid - ((fraction == 0 && biased > 1) ? p10 : 2 * p10);
  const bool inclusive = (m & 1) == 0;
  std::uint64_t lo = static_cast<std::uint64_t>(low >> shift), hi = static_cast<std::uint64_t>(high >> shift);
  std::uint64_t x = static_cast<std::uint64_t>(mid >> shift);
  bool lo_exact = (low & mask) == 0, hi_exact = (high & mask) == 0, x_rest_zero = (mid & mask) == 0;
  // The smallest and largest candidate at the current number of digits.
  const auto first = [&](std::uint64_t t, bool exact) { return t + ((exact && inclusive) ? 0 : 1); };
  const auto last = [&](std::uint64_t t, bool exact) { return t - ((exact && !inclusive) ? 1 : 0); };
  int removed = 0;
  unsigned x_digit = 0;
  bool x_digit_valid = false;  // a digit of the value was removed (the rounding looks at it)
  while (true) {
    const std::uint64_t lo_next = lo / 10, hi_next = hi / 10;
    const bool lo_exact_next = lo_exact && lo % 10 == 0, hi_exact_next = hi_exact && hi % 10 == 0;
    if (first(lo_next, lo_exact_next) > last(hi_next, hi_exact_next)) break;
    lo = lo_next;
    hi = hi_next;
    lo_exact = lo_exact_next;
    hi_exact = hi_exact_next;
    if (x_digit_valid) x_rest_zero = x_rest_zero && x_digit == 0;
    x_digit = static_cast<unsigned>(x % 10);
    x_digit_valid = true;
    x /= 10;
    ++removed;
  }
  if (!x_digit_valid) return nullptr;  // 18+ digits needed: cannot happen for a double; be safe
  const bool round_up = x_digit > 5 || (x_digit == 5 && (!x_rest_zero || (x & 1) != 0));
  std::uint64_t digits = x + (round_up ? 1 : 0);
  const std::uint64_t lo_c = first(lo, lo_exact), hi_c = last(hi, hi_exact);
  if (digits < lo_c) digits = lo_c;
  if (digits > hi_c) digits = hi_c;
  // digits * 10^(removed - k): n significant digits, scientific exponent sci.
  // At most 17 digits (< 10^17): 1 + 8 + 8 of them, two at a time from a table, independent
  // halves; the buffer is padded so that fixed-size copies (no length-dependent loops) can read on.
  char buffer[40] = {};
  buffer[0] = static_cast<char>('0' + digits / 10000000000000000u);
  write_8_digits(buffer + 1, static_cast<std::uint32_t>(digits / 100000000 % 100000000));
  write_8_digits(buffer + 9, static_cast<std::uint32_t>(digits % 100000000));
  // The number of digits: from the bit length (log10(2) ~ 1233 / 4096), corrected by one compare.
  const int estimate = ((64 - __builtin_clzll(digits)) * 1233) >> 12;
  const int n = estimate + (digits >= power10[estimate] ? 1 : 0);
  const char* significant = buffer + 17 - n;
  const int sci = n - 1 + removed - k;  // value = d.ddd * 10^sci, -4 <= sci <= 15 here
  const int sci_length = n + (n > 1 ? 1 : 0) + 4;
  const int fixed_length = sci >= 0 ? (n <= sci + 1 ? sci + 1 : n + 1) : n + 1 - sci;
  if (bits >> 63) *out++ = '-';
  if (fixed_length <= sci_length) {
    if (sci >= 0 && n > sci + 1) {  // 12.5: the digits, then the fraction moved right by the point
      std::memcpy(out, significant, 17);
      std::memcpy(out + sci + 2, significant + sci + 1, 16);
      out[sci + 1] = '.';
      return out + n + 1;
    }
    if (sci < 0) {  // 0.0125
      std::memcpy(out, "0.000", 5);
      std::memcpy(out + 1 - sci, significant, 17);
      return out + n + 1 - sci;
    }
    for (int i = 0; i <= sci; ++i) *out++ = i < n ? significant[i] : '0';  // 1250
    return out;
  }
  *out++ = significant[0];  // 1e-04, 1.5e+15
  if (n > 1) {
    *out++ = '.';
    for (int i = 1; i < n; ++i) *out++ = significant[i];
  }
  *out++ = 'e';
  *out++ = sci < 0 ? '-' : '+';
  const int magnitude = sci < 0 ? -sci : sci;
  *out++ = static_cast<char>('0' + magnitude / 10);
  *out++ = static_cast<char>('0' + magnitude % 10);
  return out;
}
#else
inline char* shortest_double_fast(char*, double) { return nullptr; }
#endif

}  // namespace detail

/// Writes `value` in the shortest decimal form that std::from_chars (and
/// strtod) reads back to the same Scalar: "0.1", "1e-05", "-0", "nan", "inf"
/// (the characters of std::to_chars(first, last, value)) at `out`, which has
/// room for shortest_max_chars; returns the end.
inline constexpr std::size_t shortest_max_chars = 64;  // a double needs 24, the fast path 40
template <class Scalar>
char* write_shortest(char* out, Scalar value) {
  static_assert(std::is_floating_point_v<Scalar>, "write_shortest: floating-point values only");
  if constexpr (std::is_same_v<Scalar, double>)
    if (char* end = detail::shortest_double_fast(out, value)) return end;
  return std::to_chars(out, out + shortest_max_chars, value).ptr;
}

/// Appends write_shortest(value) to `text`.
template <class Scalar>
void append_shortest(std::string& text, Scalar value) {
  char buffer[shortest_max_chars];
  const char* end = write_shortest(buffer, value);
  text.append(buffer, static_cast<std::size_t>(end - buffer));  // (pointer, length): no replace()
}

/// Appends `value` with `decimals` digits after the point, exactly as
/// printf's "%.*f" (correctly rounded). Precondition: 0 <= decimals <= 17.
inline void append_fixed(std::string& text, double value, int decimals) {
  PRESENTPOSTURES_ASSERT(decimals >= 0 && decimals <= 17, "append_fixed: 0 to 17 decimals");
  char buffer[360];  // DBL_MAX has 309 integer digits
  const auto result =
      std::to_chars(buffer, buffer + sizeof buffer, value, std::chars_format::fixed, decimals);
  PRESENTPOSTURES_ASSERT(result.ec == std::errc(), "append_fixed: buffer too small");
  text.append(buffer, static_cast<std::size_t>(result.ptr - buffer));  // (pointer, length): no replace()
}

/// Appends an integer in decimal.
template <class Integer>
void append_integer(std::string& text, Integer value) {
  static_assert(std::is_integral_v<Integer>, "append_integer: integers only");
  char buffer[24];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  text.append(buffer, static_cast<std::size_t>(result.ptr - buffer));  // (pointer, length): no replace()
}

/// Text collected in memory and written to a borrowed stream in chunks of
/// at least `chunk_bytes` (default 1 MiB). Append to text(), then call
/// write_if_full(); flush() writes the rest and flushes the stream. Write
/// errors show in the stream's state, as with direct insertion.
class ChunkedWriter {
 public:
  static constexpr std::size_t default_chunk_bytes = std::size_t(1) << 20;

  explicit ChunkedWriter(std::ostream& out, std::size_t chunk_bytes = default_chunk_bytes)
      : out_(out), chunk_bytes_(chunk_bytes) {
    text_.reserve(chunk_bytes + 4096);
  }
  ChunkedWriter(const ChunkedWriter&) = delete;
  ChunkedWriter& operator=(const ChunkedWriter&) = delete;

  /// Writes what is left. A stream set to throw (exceptions()) cannot throw
  /// out of a destructor; its failure stays in its state for the owner.
  ~ChunkedWriter() {
    try {
      write_text();
    } catch (...) {  // NOLINT(bugprone-empty-catch): the stream's state records it
    }
  }

  std::string& text() { return text_; }

  void write_if_full() {
    if (text_.size() >= chunk_bytes_) write_text();
  }

  void flush() {
    write_text();
    out_.flush();
  }

 private:
  void write_text() {
    if (text_.empty()) return;
    out_.write(text_.data(), static_cast<std::streamsize>(text_.size()));
    text_.clear();
  }

  std::ostream& out_;
  std::size_t chunk_bytes_;
  std::string text_;
};

}  // namespace presentpostures::io
