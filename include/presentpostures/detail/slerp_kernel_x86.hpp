#pragma once

/// The AVX2 + FMA and AVX-512 versions of slerp_kernel.hpp's kernel, for
/// run-time dispatch (kernel.hpp). Each function carries the compiler's
/// target attribute, so it is compiled for its instruction set in every
/// translation unit whatever the -m flags, and is only called when the CPU
/// has that instruction set. The kernel body is written once, in
/// slerp_kernel_simd.inl, and included here once per instruction set with
/// its vector type's operations (GCC and Clang vector types support + - * /
/// directly; square root, min, max and select are intrinsics).
///
/// Same math, same operation order as slerp_block_portable; a different
/// kernel may round differently in the last bit (FMA), which is why batch and
/// streaming always use the same one.

#include <presentpostures/detail/slerp_kernel.hpp>
#include <presentpostures/kernel.hpp>

#ifdef PRESENTPOSTURES_X86_KERNELS

#include <immintrin.h>

// GCC 12 reports -Wuninitialized inside its own AVX-512 intrinsics
// (_mm512_undefined_pd, GCC bug 105593); the vector types' ABI note
// (-Wpsabi) is about passing them by value between translation units with
// different flags, which no function here does (all are inlined into the
// block functions, whose arguments are references).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wpsabi"
#endif

namespace presentpostures::detail {

namespace x86_avx2 {
#define PRESENTPOSTURES_KERNEL_TARGET __attribute__((target("avx2,fma"), always_inline)) inline
PRESENTPOSTURES_KERNEL_TARGET __m256d load(const double* p) { return _mm256_loadu_pd(p); }
PRESENTPOSTURES_KERNEL_TARGET __m256 load(const float* p) { return _mm256_loadu_ps(p); }
PRESENTPOSTURES_KERNEL_TARGET void store(double* p, __m256d v) { _mm256_storeu_pd(p, v); }
PRESENTPOSTURES_KERNEL_TARGET void store(float* p, __m256 v) { _mm256_storeu_ps(p, v); }
PRESENTPOSTURES_KERNEL_TARGET __m256d broadcast(__m256d, double x) { return _mm256_set1_pd(x); }
PRESENTPOSTURES_KERNEL_TARGET __m256 broadcast(__m256, float x) { return _mm256_set1_ps(x); }
PRESENTPOSTURES_KERNEL_TARGET __m256d fma(__m256d a, __m256d b, __m256d c) {
  return _mm256_fmadd_pd(a, b, c);
}
PRESENTPOSTURES_KERNEL_TARGET __m256 fma(__m256 a, __m256 b, __m256 c) { return _mm256_fmadd_ps(a, b, c); }
PRESENTPOSTURES_KERNEL_TARGET __m256d sqrt(__m256d a) { return _mm256_sqrt_pd(a); }
PRESENTPOSTURES_KERNEL_TARGET __m256 sqrt(__m256 a) { return _mm256_sqrt_ps(a); }
PRESENTPOSTURES_KERNEL_TARGET __m256d min(__m256d a, __m256d b) { return _mm256_min_pd(a, b); }
PRESENTPOSTURES_KERNEL_TARGET __m256 min(__m256 a, __m256 b) { return _mm256_min_ps(a, b); }
PRESENTPOSTURES_KERNEL_TARGET __m256d max(__m256d a, __m256d b) { return _mm256_max_pd(a, b); }
PRESENTPOSTURES_KERNEL_TARGET __m256 max(__m256 a, __m256 b) { return _mm256_max_ps(a, b); }
/// a >= b ? x : y per lane.
PRESENTPOSTURES_KERNEL_TARGET __m256d select_ge(__m256d a, __m256d b, __m256d x, __m256d y) {
  return _mm256_blendv_pd(y, x, _mm256_cmp_pd(a, b, _CMP_GE_OQ));
}
PRESENTPOSTURES_KERNEL_TARGET __m256 select_ge(__m256 a, __m256 b, __m256 x, __m256 y) {
  return _mm256_blendv_ps(y, x, _mm256_cmp_ps(a, b, _CMP_GE_OQ));
}
#undef PRESENTPOSTURES_KERNEL_TARGET
#define PRESENTPOSTURES_KERNEL_TARGET __attribute__((target("avx2,fma")))
using VectorDouble = __m256d;
using VectorFloat = __m256;
#include <presentpostures/detail/slerp_kernel_simd.inl>
#undef PRESENTPOSTURES_KERNEL_TARGET
}  // namespace x86_avx2

namespace x86_avx512 {
#define PRESENTPOSTURES_KERNEL_TARGET \
  __attribute__((target("avx512f,avx512dq,avx512vl,fma"), always_inline)) inline
PRESENTPOSTURES_KERNEL_TARGET __m512d load(const double* p) { return _mm512_loadu_pd(p); }
PRESENTPOSTURES_KERNEL_TARGET __m512 load(const float* p) { return _mm512_loadu_ps(p); }
PRESENTPOSTURES_KERNEL_TARGET void store(double* p, __m512d v) { _mm512_storeu_pd(p, v); }
PRESENTPOSTURES_KERNEL_TARGET void store(float* p, __m512 v) { _mm512_storeu_ps(p, v); }
PRESENTPOSTURES_KERNEL_TARGET __m512d broadcast(__m512d, double x) { return _mm512_set1_pd(x); }
PRESENTPOSTURES_KERNEL_TARGET __m512 broadcast(__m512, float x) { return _mm512_set1_ps(x); }
PRESENTPOSTURES_KERNEL_TARGET __m512d fma(__m512d a, __m512d b, __m512d c) {
  return _mm512_fmadd_pd(a, b, c);
}
PRESENTPOSTURES_KERNEL_TARGET __m512 fma(__m512 a, __m512 b, __m512 c) { return _mm512_fmadd_ps(a, b, c); }
PRESENTPOSTURES_KERNEL_TARGET __m512d sqrt(__m512d a) { return _mm512_sqrt_pd(a); }
PRESENTPOSTURES_KERNEL_TARGET __m512 sqrt(__m512 a) { return _mm512_sqrt_ps(a); }
PRESENTPOSTURES_KERNEL_TARGET __m512d min(__m512d a, __m512d b) { return _mm512_min_pd(a, b); }
PRESENTPOSTURES_KERNEL_TARGET __m512 min(__m512 a, __m512 b) { return _mm512_min_ps(a, b); }
PRESENTPOSTURES_KERNEL_TARGET __m512d max(__m512d a, __m512d b) { return _mm512_max_pd(a, b); }
PRESENTPOSTURES_KERNEL_TARGET __m512 max(__m512 a, __m512 b) { return _mm512_max_ps(a, b); }
PRESENTPOSTURES_KERNEL_TARGET __m512d select_ge(__m512d a, __m512d b, __m512d x, __m512d y) {
  return _mm512_mask_blend_pd(_mm512_cmp_pd_mask(a, b, _CMP_GE_OQ), y, x);
}
PRESENTPOSTURES_KERNEL_TARGET __m512 select_ge(__m512 a, __m512 b, __m512 x, __m512 y) {
  return _mm512_mask_blend_ps(_mm512_cmp_ps_mask(a, b, _CMP_GE_OQ), y, x);
}
#undef PRESENTPOSTURES_KERNEL_TARGET
#define PRESENTPOSTURES_KERNEL_TARGET __attribute__((target("avx512f,avx512dq,avx512vl,fma")))
using VectorDouble = __m512d;
using VectorFloat = __m512;
#include <presentpostures/detail/slerp_kernel_simd.inl>
#undef PRESENTPOSTURES_KERNEL_TARGET
}  // namespace x86_avx512

}  // namespace presentpostures::detail

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

#endif  // PRESENTPOSTURES_X86_KERNELS
