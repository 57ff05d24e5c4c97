#pragma once

// The single place the version is defined; CMakeLists.txt reads it from here.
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
/// "MAJOR.MINOR.PATCH", built from the macros above.
inline constexpr const char* version_string = PRESENTPOSTURES_DETAIL_XSTR(PRESENTPOSTURES_VERSION_MAJOR) "." PRESENTPOSTURES_DETAIL_XSTR(
    PRESENTPOSTURES_VERSION_MINOR) "." PRESENTPOSTURES_DETAIL_XSTR(PRESENTPOSTURES_VERSION_PATCH);

}  // namespace presentpostures
