#pragma once

/// Fast text output for the file writers (CSV, BVH, SVG): numbers formatted
/// with std::to_chars (no locale, no format string parsing; the shortest
/// form that reads back to the same value), appended to an in-memory buffer
/// that goes to the stream in large chunks, one write call per chunk instead
/// of one per field. Formatting was most of a replay's CPU time with
/// snprintf and per-field stream insertion (docs/kernels.md, "Output").

#include <charconv>
#include <cstddef>
#include <ostream>
#include <presentpostures/error.hpp>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>

namespace presentpostures::io {

/// Appends `value` in the shortest decimal form that std::from_chars (and
/// strtod) reads back to the same Scalar: "0.1", "1e-05", "-0", "nan", "inf".
template <class Scalar>
void append_shortest(std::string& text, Scalar value) {
  static_assert(std::is_floating_point_v<Scalar>, "append_shortest: floating-point values only");
  char buffer[64];  // the longest shortest form of a double is 24 characters
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  text.append(buffer, static_cast<std::size_t>(result.ptr - buffer));  // (pointer, length): no replace()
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
