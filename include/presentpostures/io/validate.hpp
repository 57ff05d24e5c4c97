#pragma once

/// Range checks for decoded values, one per value kind, shared by every
/// reader (CSV, Kinect files, BVH, session log, session events, command
/// line). Each check throws InputError at the position the caller names, so
/// a value that would overflow, abort a precondition or size an allocation
/// is refused where it enters (docs/robustness.md lists every limit).

#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <presentpostures/error.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <string_view>

namespace presentpostures::io {

/// The documented limits (docs/robustness.md).
struct InputLimits {
  /// |coordinate| of any position, metres: far beyond any room, and small
  /// enough that squared distances of two positions never overflow (even in float).
  static constexpr double max_position_m = 1e6;
  /// |norm - 1| a quaternion that must be a rotation may deviate by.
  static constexpr double quaternion_norm_tolerance = 0.1;
  /// |norm - 1| of a float32 orientation as sent (watch samples in session
  /// logs, the orientation CSVs of `calibrate` and `resample`): the library's
  /// tolerance for float data, Tolerance<float>::unit_norm, beyond which
  /// parse_smartwatch_packet flags a packet off_unit.
  static constexpr double float_quaternion_norm_tolerance = 1e-3;
  /// |time| of a decoded time stamp or event time, seconds (int64 ns holds 9.2e9 s).
  static constexpr double max_time_s = 1e9;
  /// Frame period of a frame grid (replay, resample, events), ns.
  static constexpr std::int64_t min_frame_ns = 100'000;         // 0.1 ms
  static constexpr std::int64_t max_frame_ns = 10'000'000'000;  // 10 s
  /// Frames a replay or resample produces (output lines and work; 5.5 h at 10 ms).
  static constexpr std::int64_t max_frames = 2'000'000;
  /// Duration of a simulated or listened session, seconds (a year).
  static constexpr double max_duration_s = 3.2e7;
};

namespace detail {
/// The shortest text that reads back as `value` ("1e+200", not "9.9999999999999997e+199").
inline std::string format_value(double value) {
  char buffer[40];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  return std::string(buffer, result.ptr);
}
}  // namespace detail

/// A finite position coordinate within +-InputLimits::max_position_m.
inline double check_position_m(double value, const InputPosition& where, std::string_view what) {
  if (!std::isfinite(value) || std::fabs(value) > InputLimits::max_position_m)
    throw InputError(where, std::string(what) + ": position " + detail::format_value(value) +
                                " m is not finite or beyond +-1e6 m");
  return value;
}

/// |(w, x, y, z)| of finite components, each scaled by the power of two of
/// the largest, so that huge and tiny values neither overflow nor underflow.
/// Scaling by a power of two is exact: when no square over- or underflows
/// (every float32 value), this is bit for bit sqrt(w*w + x*x + y*y + z*z).
inline double quaternion_norm(double w, double x, double y, double z) {
  const double largest =
      std::fmax(std::fmax(std::fabs(w), std::fabs(x)), std::fmax(std::fabs(y), std::fabs(z)));
  if (largest == 0) return 0;
  const int exponent = std::ilogb(largest);
  const double sw = std::ldexp(w, -exponent), sx = std::ldexp(x, -exponent), sy = std::ldexp(y, -exponent),
               sz = std::ldexp(z, -exponent);
  return std::ldexp(std::sqrt(sw * sw + sx * sx + sy * sy + sz * sz), exponent);
}

/// True when every component is finite and the norm is within `tolerance` of 1:
/// what check_quaternion accepts (without allow_zero). Writers that must not
/// write what the readers refuse (`receive`, `live --record`) use it too.
inline bool is_unit_quaternion(double w, double x, double y, double z, double tolerance) {
  return std::isfinite(w) && std::isfinite(x) && std::isfinite(y) && std::isfinite(z) &&
         std::fabs(quaternion_norm(w, x, y, z) - 1) <= tolerance;
}

/// A finite quaternion whose norm is within `tolerance` of 1 (or exactly
/// zero when `allow_zero`: the Kinect's "no orientation" for leaf joints).
inline void check_quaternion(double w, double x, double y, double z, const InputPosition& where,
                             std::string_view what, bool allow_zero,
                             double tolerance = InputLimits::quaternion_norm_tolerance) {
  if (!std::isfinite(w) || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z))
    throw InputError(where, std::string(what) + ": quaternion is not finite");
  if (allow_zero && w == 0 && x == 0 && y == 0 && z == 0) return;
  if (!is_unit_quaternion(w, x, y, z, tolerance))
    throw InputError(where, std::string(what) + ": quaternion norm " +
                                detail::format_value(quaternion_norm(w, x, y, z)) + " is not within " +
                                detail::format_value(tolerance) + " of 1");
}

/// A finite time in seconds within +-InputLimits::max_time_s, as nanoseconds.
inline Nanoseconds check_time_s(double seconds, const InputPosition& where, std::string_view what) {
  if (!std::isfinite(seconds) || std::fabs(seconds) > InputLimits::max_time_s)
    throw InputError(where, std::string(what) + ": time " + detail::format_value(seconds) +
                                " s is not finite or beyond +-1e9 s");
  return Nanoseconds(std::llround(seconds * 1e9));
}

/// A frame period (milliseconds, as a double) within the documented bounds, as nanoseconds.
inline Nanoseconds check_frame_ms(double ms, const InputPosition& where, std::string_view what) {
  if (!(ms * 1e6 >= static_cast<double>(InputLimits::min_frame_ns) &&
        ms * 1e6 <= static_cast<double>(InputLimits::max_frame_ns)))
    throw InputError(where, std::string(what) + ": frame period " + detail::format_value(ms) +
                                " ms is not within [0.1, 10000] ms");
  return Nanoseconds(std::llround(ms * 1e6));
}

/// A frame period in nanoseconds within the documented bounds.
inline Nanoseconds check_frame(Nanoseconds frame, const InputPosition& where, std::string_view what) {
  if (frame.count() < InputLimits::min_frame_ns || frame.count() > InputLimits::max_frame_ns)
    throw InputError(where, std::string(what) + ": frame period " + std::to_string(frame.count()) +
                                " ns is not within [0.1, 10000] ms");
  return frame;
}

/// A count (frames, streams, sensors) no larger than `max`.
inline std::uint64_t check_count(std::uint64_t count, std::uint64_t max, const InputPosition& where,
                                 std::string_view what) {
  if (count > max)
    throw InputError(where, std::string(what) + ": " + std::to_string(count) + " is more than the limit of " +
                                std::to_string(max));
  return count;
}

/// A finite duration in seconds in (0, InputLimits::max_duration_s].
inline double check_duration_s(double seconds, const InputPosition& where, std::string_view what) {
  if (!(seconds > 0 && seconds <= InputLimits::max_duration_s))
    throw InputError(where, std::string(what) + ": duration " + detail::format_value(seconds) +
                                " s is not within (0, 3.2e7] s");
  return seconds;
}

/// Text for a message: at most 80 bytes of `text`, control and non-ASCII
/// bytes as `\xNN`, so an error line stays one short line.
inline std::string printable_excerpt(std::string_view text) {
  std::string out;
  const std::size_t shown = text.size() > 80 ? 80 : text.size();
  for (std::size_t i = 0; i < shown; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      char buffer[8];
      std::snprintf(buffer, sizeof buffer, "\\x%02X", c);
      out += buffer;
    }
  }
  if (shown < text.size()) out += "... (" + std::to_string(text.size()) + " bytes)";
  return out;
}

/// The byte offset of the first invalid UTF-8 sequence in `text` (overlong
/// forms, surrogates and code points beyond U+10FFFF are invalid), or npos.
inline std::size_t invalid_utf8_offset(std::string_view text) {
  std::size_t i = 0;
  while (i < text.size()) {
    const auto c = static_cast<unsigned char>(text[i]);
    std::size_t length = 0;
    std::uint32_t code = 0, min = 0;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xE0) == 0xC0) {
      length = 2, code = c & 0x1Fu, min = 0x80;
    } else if ((c & 0xF0) == 0xE0) {
      length = 3, code = c & 0x0Fu, min = 0x800;
    } else if ((c & 0xF8) == 0xF0) {
      length = 4, code = c & 0x07u, min = 0x10000;
    } else {
      return i;
    }
    if (i + length > text.size()) return i;
    for (std::size_t k = 1; k < length; ++k) {
      const auto next = static_cast<unsigned char>(text[i + k]);
      if ((next & 0xC0) != 0x80) return i;
      code = (code << 6) | (next & 0x3Fu);
    }
    if (code < min || code > 0x10FFFF || (code >= 0xD800 && code <= 0xDFFF)) return i;
    i += length;
  }
  return std::string_view::npos;
}

/// Throws unless `text` is valid UTF-8 (JSON and XML text must be).
inline void check_utf8(std::string_view text, const InputPosition& where, std::string_view what) {
  const std::size_t bad = invalid_utf8_offset(text);
  if (bad != std::string_view::npos)
    throw InputError(where,
                     std::string(what) + ": invalid UTF-8 at byte " + std::to_string(bad) + " of the text");
}

}  // namespace presentpostures::io
