#pragma once

/// The library's one error policy (see README, "Errors", and docs/api.md):
///
/// 1. A violated precondition (a programming error in the caller) triggers
///    PRESENTPOSTURES_ASSERT. Define PRESENTPOSTURES_ASSERT(cond, msg) before
///    including any presentpostures header to replace it; the default aborts
///    with file, line and message, and is active even with NDEBUG because
///    the checks are cheap and sit outside hot loops.
/// 2. An expected "no result" (a zero quaternion, a window that moved, an
///    estimator with no data yet) is returned as std::optional, or as a
///    result struct carrying the reason.
/// 3. Malformed external input (packets, files, command-line text) throws
///    presentpostures::InputError, which names the source and the position
///    (line and column, or byte offset).

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <stdexcept>
#include <string>

#ifndef PRESENTPOSTURES_ASSERT
#define PRESENTPOSTURES_ASSERT(cond, msg)                                              \
  do {                                                                                 \
    if (!(cond)) ::presentpostures::detail::assert_fail(#cond, msg, __FILE__, __LINE__); \
  } while (false)
#endif

namespace presentpostures {

namespace detail {
[[noreturn]] inline void assert_fail(const char* cond, const char* msg, const char* file, int line) {
  std::fprintf(stderr, "presentpostures: precondition failed at %s:%d: %s (%s)\n", file, line, msg,
               cond);
  std::abort();
}
}  // namespace detail

/// Where in an external input a problem was found. Lines and columns count
/// from 1; a byte offset counts from 0. Unknown parts are empty.
struct InputPosition {
  std::string source;  ///< file name, "<stdin>", or "udp 1.2.3.4:5040"
  std::optional<std::uint64_t> line;
  std::optional<std::uint64_t> column;
  std::optional<std::uint64_t> byte_offset;

  std::string to_string() const {
    std::string text = source.empty() ? std::string("<input>") : source;
    if (line) text += ":" + std::to_string(*line);
    if (column) text += ":" + std::to_string(*column);
    if (byte_offset) text += " (byte " + std::to_string(*byte_offset) + ")";
    return text;
  }
};

/// Malformed external input. what() reads "source:line:column: problem".
class InputError : public std::runtime_error {
 public:
  InputError(InputPosition position, const std::string& problem)
      : std::runtime_error(position.to_string() + ": " + problem),
        position_(std::move(position)),
        problem_(problem) {}

  const InputPosition& position() const noexcept { return position_; }
  const std::string& problem() const noexcept { return problem_; }

 private:
  InputPosition position_;
  std::string problem_;
};

}  // namespace presentpostures
