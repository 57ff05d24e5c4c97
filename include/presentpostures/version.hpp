#pragma once

// The single place the version is defined; CMakeLists.txt reads it from here.
//
// Compatibility rule (semantic versioning as it applies to 0.x, docs/api.md):
// - 0.MINOR.PATCH: a PATCH release never breaks a caller (source or
//   behaviour beyond bug fixes); a MINOR release may, and says how in its
//   notes; what it can, it deprecates first ([[deprecated]], kept one MINOR).
// - From 1.0: MAJOR breaks, MINOR adds, PATCH fixes.
// - The CLI's commands, options and file formats are a contract at every
//   version: extended, never broken.
// So find_package(presentpostures 0.1) accepts 0.1.x only (SameMinorVersion),
// and compatible_with() below states the same rule in code.
#define PRESENTPOSTURES_VERSION_MAJOR 0
#define PRESENTPOSTURES_VERSION_MINOR 1
#define PRESENTPOSTURES_VERSION_PATCH 0

namespace presentpostures {

struct Version {
  int major;
  int minor;
  int patch;
};

inline constexpr Version version{PRESENTPOSTURES_VERSION_MAJOR, PRESENTPOSTURES_VERSION_MINOR,
                                 PRESENTPOSTURES_VERSION_PATCH};
#define PRESENTPOSTURES_DETAIL_STR(x) #x
#define PRESENTPOSTURES_DETAIL_XSTR(x) PRESENTPOSTURES_DETAIL_STR(x)
/// True when code written against `required` builds and behaves the same
/// with this version, by the rule above.
constexpr bool compatible_with(Version required) {
  if (version.major != required.major) return false;
  if (version.major == 0) return version.minor == required.minor && version.patch >= required.patch;
  return version.minor > required.minor ||
         (version.minor == required.minor && version.patch >= required.patch);
}

/// "MAJOR.MINOR.PATCH", built from the macros above.
inline constexpr const char* version_string = PRESENTPOSTURES_DETAIL_XSTR(PRESENTPOSTURES_VERSION_MAJOR) "." PRESENTPOSTURES_DETAIL_XSTR(
    PRESENTPOSTURES_VERSION_MINOR) "." PRESENTPOSTURES_DETAIL_XSTR(PRESENTPOSTURES_VERSION_PATCH);

}  // namespace presentpostures
