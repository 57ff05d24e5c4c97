#pragma once

/// One ABI whatever the instruction set (docs/kernels.md): Eigen aligns its
/// fixed-size types (Quaternion<double>, Vector4d, ...) to
/// EIGEN_MAX_STATIC_ALIGN_BYTES, which it derives from the -m flags (16 with
/// SSE2, 32 with AVX, 64 with AVX-512). Library types that hold them
/// (OrientationSeries, StreamingResampler, ...) would change layout between
/// translation units built with different flags, and code from one would
/// crash on objects of the other. Eigen's documented remedy is
/// EIGEN_MAX_ALIGN_BYTES=16 in every translation unit; the presentpostures
/// CMake target and pkg-config file define it, and this check turns a
/// translation unit that missed it into a compile error instead of a crash.

#include <Eigen/Core>

static_assert(EIGEN_MAX_STATIC_ALIGN_BYTES <= 16,
              "presentpostures: compile every translation unit with -DEIGEN_MAX_ALIGN_BYTES=16 (the "
              "presentpostures CMake target and pkg-config file add it) so that Eigen's alignment, and "
              "with it the layout of the library's types, does not depend on -m flags");
