#pragma once

/// One integer time type for every stage: int64 nanoseconds. Instants are
/// durations since an origin the caller names (a session start, a sensor's
/// own clock zero, the host's steady clock). Times are never stored in
/// floating point; decimal milliseconds appear only at the CSV/CLI boundary.

#include <chrono>
#include <cstdint>

namespace presentpostures {

using Nanoseconds = std::chrono::duration<std::int64_t, std::nano>;
static_assert(sizeof(Nanoseconds::rep) == 8, "time must be 64-bit integer nanoseconds");

/// An instant on some clock, as nanoseconds since that clock's origin.
using TimeNs = Nanoseconds;

constexpr Nanoseconds from_milliseconds(std::int64_t ms) { return std::chrono::milliseconds(ms); }
constexpr Nanoseconds from_microseconds(std::int64_t us) { return std::chrono::microseconds(us); }

/// Kinect v2 RelativeTime ticks are 100 ns.
constexpr Nanoseconds from_kinect_ticks(std::int64_t ticks) { return Nanoseconds(ticks * 100); }

/// Milliseconds as double, for output only (exact for |t| < 2^53 ns, about 104 days).
constexpr double to_milliseconds(Nanoseconds t) { return static_cast<double>(t.count()) * 1e-6; }

}  // namespace presentpostures
