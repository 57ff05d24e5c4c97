#pragma once

/// A small strict CSV reader for the command-line formats: comma separated,
/// one header line, no quoting (none of our formats needs it). Every problem
/// throws InputError naming the source, line and column (1-based). CsvWriter
/// writes the same dialect, fast (io/text_output.hpp).
///
/// Not thread-safe; one reader or writer per stream. Both borrow the stream,
/// which must outlive them.

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <istream>
#include <limits>
#include <ostream>
#include <presentpostures/error.hpp>
#include <presentpostures/io/text_output.hpp>
#include <presentpostures/io/validate.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

namespace presentpostures::io {

namespace detail {
inline std::string_view trim(std::string_view text) {
  while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) text.remove_prefix(1);
  while (!text.empty() && (text.back() == ' ' || text.back() == '\t' || text.back() == '\r'))
    text.remove_suffix(1);
  return text;
}
}  // namespace detail

/// Parses a whole field as a double ("nan" and "inf" accepted, as printed by %g).
/// Returns false for an empty field, trailing text, or a value out of range.
inline bool parse_double(std::string_view text, double& value) {
  text = detail::trim(text);
  if (text.empty()) return false;
  if (text.front() == '+') text.remove_prefix(1);
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  return error == std::errc() && end == text.data() + text.size();
}

/// Parses a decimal number of milliseconds ("12", "-3.5", "1001.000250")
/// exactly into integer nanoseconds, without passing through floating point.
/// Digits beyond the sixth decimal are rounded half away from zero. Returns
/// false for anything else (exponents, NaN, overflow of int64 nanoseconds).
inline bool parse_decimal_ms(std::string_view text, Nanoseconds& value) {
  text = detail::trim(text);
  bool negative = false;
  if (!text.empty() && (text.front() == '-' || text.front() == '+')) {
    negative = text.front() == '-';
    text.remove_prefix(1);
  }
  if (text.empty()) return false;
  constexpr std::int64_t limit = std::numeric_limits<std::int64_t>::max() / 10;
  std::int64_t nanoseconds = 0;
  int fraction_digits = -1;  // -1: before the decimal point
  bool any_digit = false;
  bool round_up = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (c == '.') {
      if (fraction_digits >= 0) return false;
      fraction_digits = 0;
      continue;
    }
    if (c < '0' || c > '9') return false;
    any_digit = true;
    if (fraction_digits >= 6) {
      if (fraction_digits == 6) round_up = c >= '5';
      ++fraction_digits;
      continue;
    }
    const int digit = c - '0';
    if (nanoseconds > (std::numeric_limits<std::int64_t>::max() - digit) / 10) return false;
    nanoseconds = nanoseconds * 10 + digit;
    if (fraction_digits >= 0) ++fraction_digits;
  }
  if (!any_digit) return false;
  for (int scale = fraction_digits < 0 ? 0 : std::min(fraction_digits, 6); scale < 6; ++scale) {
    if (nanoseconds > limit) return false;
    nanoseconds *= 10;
  }
  if (round_up) {
    if (nanoseconds == std::numeric_limits<std::int64_t>::max()) return false;
    ++nanoseconds;
  }
  value = Nanoseconds(negative ? -nanoseconds : nanoseconds);
  return true;
}

/// Appends integer nanoseconds as exact decimal milliseconds with six
/// decimals ("-12.000500"): the inverse of parse_decimal_ms, no rounding.
inline void append_decimal_ms(std::string& text, Nanoseconds t) {
  const std::int64_t ns = t.count();
  // Work in unsigned so that the most negative value has a magnitude.
  const std::uint64_t magnitude =
      ns < 0 ? 0 - static_cast<std::uint64_t>(ns) : static_cast<std::uint64_t>(ns);
  if (ns < 0) text += '-';
  append_integer(text, magnitude / 1000000);
  char fraction[7] = {'.', '0', '0', '0', '0', '0', '0'};
  std::uint64_t rest = magnitude % 1000000;
  for (int i = 6; i > 0; --i, rest /= 10) fraction[i] = static_cast<char>('0' + rest % 10);
  text.append(fraction, sizeof fraction);
}

/// append_decimal_ms as a string.
inline std::string format_decimal_ms(Nanoseconds t) {
  std::string text;
  append_decimal_ms(text, t);
  return text;
}

/// Writes rows in the reader's dialect (comma separated, no quoting) through
/// a ChunkedWriter: numbers in their shortest round-trip form, times as
/// exact decimal milliseconds. Fields go into the current row; end_row()
/// ends it. flush() (or the destructor) writes what is buffered.
class CsvWriter {
 public:
  explicit CsvWriter(std::ostream& out) : out_(out) {}

  /// A text field. Precondition: no comma, CR or LF (the dialect has no quoting).
  CsvWriter& field(std::string_view text) {
    PRESENTPOSTURES_ASSERT(text.find_first_of(",\r\n") == std::string_view::npos,
                           "CsvWriter::field: no commas or line breaks in a field");
    separate();
    out_.text() += text;
    return *this;
  }

  /// A number, shortest round trip ("0.1", "nan"); parse_double reads it back exactly.
  template <class Scalar>
  CsvWriter& number(Scalar value) {
    separate();
    append_shortest(out_.text(), value);
    return *this;
  }

  /// A time as exact decimal milliseconds (append_decimal_ms).
  CsvWriter& milliseconds(Nanoseconds t) {
    separate();
    append_decimal_ms(out_.text(), t);
    return *this;
  }

  void end_row() {
    out_.text() += '\n';
    row_started_ = false;
    out_.write_if_full();
  }

  void flush() { out_.flush(); }

 private:
  void separate() {
    if (row_started_) out_.text() += ',';
    row_started_ = true;
  }

  ChunkedWriter out_;
  bool row_started_ = false;
};

/// Reads a header line and then rows of fields.
class CsvReader {
 public:
  CsvReader(std::istream& stream, std::string source) : stream_(stream), source_(std::move(source)) {}

  /// Reads the header; throws if the stream is empty.
  const std::vector<std::string>& read_header() {
    if (!next_line()) throw InputError({source_, 1, std::nullopt, std::nullopt}, "missing header line");
    header_.assign(fields_.begin(), fields_.end());
    for (auto& name : header_) name = std::string(detail::trim(name));
    return header_;
  }

  /// Reads the header and requires it to be exactly `expected`.
  void expect_header(const std::vector<std::string>& expected) {
    read_header();
    if (header_ != expected) {
      std::string wanted;
      for (const auto& name : expected) wanted += (wanted.empty() ? "" : ",") + name;
      throw InputError(
          {source_, line_, std::nullopt, std::nullopt},
          "expected header '" + wanted + "', got '" + printable_excerpt(detail::trim(line_text_)) + "'");
    }
  }

  /// Column index of `name` in the header; throws naming the missing column.
  std::size_t column(const std::string& name) const {
    for (std::size_t i = 0; i < header_.size(); ++i)
      if (header_[i] == name) return i;
    throw InputError({source_, 1, std::nullopt, std::nullopt}, "header has no column '" + name + "'");
  }

  /// Advances to the next non-empty row; false at the end of the input.
  /// Rows must have as many fields as the header.
  bool next_row() {
    while (next_line()) {
      if (detail::trim(line_text_).empty()) continue;
      if (!header_.empty() && fields_.size() != header_.size())
        throw InputError(
            {source_, line_, std::nullopt, std::nullopt},
            "expected " + std::to_string(header_.size()) + " columns, got " + std::to_string(fields_.size()));
      return true;
    }
    return false;
  }

  std::size_t field_count() const { return fields_.size(); }
  std::string_view field(std::size_t index) const { return detail::trim(fields_.at(index)); }

  /// The field as a double; throws naming line and column when it is not a number.
  double number(std::size_t index) const {
    double value = 0;
    if (!parse_double(field(index), value))
      fail(index, "not a number: '" + printable_excerpt(field(index)) + "'");
    return value;
  }

  /// The field as a finite double.
  double finite_number(std::size_t index) const {
    const double value = number(index);
    if (!std::isfinite(value)) fail(index, "not a finite number: '" + printable_excerpt(field(index)) + "'");
    return value;
  }

  /// The field as a position coordinate in metres (check_position_m: finite, within +-1e6 m).
  double position_m(std::size_t index) const {
    return check_position_m(finite_number(index), {source_, line_, index + 1, std::nullopt},
                            "column " + std::to_string(index + 1));
  }

  /// Checks the row's quaternion, `values` read from the fields `indices`
  /// (w, x, y, z, in that order), as a rotation in float data: finite, norm
  /// within InputLimits::float_quaternion_norm_tolerance (1e-3) of 1
  /// (check_quaternion); an error names the w field and quotes the four.
  void check_unit_quaternion(const std::array<double, 4>& values,
                             const std::array<std::size_t, 4>& indices) const {
    constexpr double tolerance = InputLimits::float_quaternion_norm_tolerance;
    if (is_unit_quaternion(values[0], values[1], values[2], values[3], tolerance)) return;
    std::string what = "quaternion (";
    for (std::size_t i = 0; i < 4; ++i) what += (i > 0 ? "," : "") + printable_excerpt(field(indices[i]));
    check_quaternion(values[0], values[1], values[2], values[3],
                     {source_, line_, indices[0] + 1, std::nullopt}, what + ")", false,
                     tolerance);  // throws: not a unit quaternion
  }

  /// The field as exact integer nanoseconds from decimal milliseconds.
  Nanoseconds milliseconds(std::size_t index) const {
    Nanoseconds value{};
    if (!parse_decimal_ms(field(index), value))
      fail(index, "not a decimal number of milliseconds: '" + printable_excerpt(field(index)) + "'");
    return value;
  }

  /// The field as a time in decimal milliseconds within +-InputLimits::max_time_s (1e9 s), so that
  /// differences of two times (offsets, spans) cannot overflow int64 nanoseconds.
  Nanoseconds time_ms(std::size_t index) const {
    const Nanoseconds value = milliseconds(index);
    constexpr auto max_ns = static_cast<std::int64_t>(InputLimits::max_time_s * 1e9);
    if (value.count() > max_ns || value.count() < -max_ns)
      fail(index, "time " + printable_excerpt(field(index)) + " ms is beyond +-1e12 ms (1e9 s)");
    return value;
  }

  /// The field as an integer in [min, max].
  std::int64_t integer(std::size_t index, std::int64_t min, std::int64_t max) const {
    const std::string_view text = field(index);
    std::int64_t value = 0;
    const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (error != std::errc() || end != text.data() + text.size() || text.empty())
      fail(index, "not an integer: '" + printable_excerpt(text) + "'");
    if (value < min || value > max)
      fail(index, "integer out of range [" + std::to_string(min) + ", " + std::to_string(max) +
                      "]: " + printable_excerpt(text));
    return value;
  }

  /// Throws an InputError at this row and the 1-based column of field `index`.
  [[noreturn]] void fail(std::size_t index, const std::string& problem) const {
    throw InputError({source_, line_, index + 1, std::nullopt}, problem);
  }
  [[noreturn]] void fail_row(const std::string& problem) const {
    throw InputError({source_, line_, std::nullopt, std::nullopt}, problem);
  }

  std::uint64_t line() const { return line_; }
  const std::string& source() const { return source_; }

 private:
  bool next_line() {
    if (!std::getline(stream_, line_text_)) return false;
    ++line_;
    // A UTF-8 byte order mark (spreadsheet exports) is not part of the header.
    if (line_ == 1 && line_text_.compare(0, 3, "\xEF\xBB\xBF") == 0) line_text_.erase(0, 3);
    fields_.clear();
    std::string_view rest(line_text_);
    while (true) {
      const auto comma = rest.find(',');
      fields_.emplace_back(rest.substr(0, comma));
      if (comma == std::string_view::npos) break;
      rest.remove_prefix(comma + 1);
    }
    return true;
  }

  std::istream& stream_;
  std::string source_;
  std::string line_text_;
  std::vector<std::string_view> fields_;
  std::vector<std::string> header_;
  std::uint64_t line_ = 0;
};

}  // namespace presentpostures::io
