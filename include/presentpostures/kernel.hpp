#pragma once

/// Which SIMD kernel the resampler runs (docs/kernels.md).
///
/// The slerp kernel of resample.hpp exists in three versions: portable (the
/// instruction set the translation unit is compiled for, SSE2 by default on
/// x86-64), AVX2 + FMA and AVX-512 (F, DQ, VL). The x86 versions are compiled
/// in every translation unit with the compiler's target attributes, so no
/// -m flag is needed, and one of them is chosen once per process at run time
/// from the CPU's features: the fastest the CPU has, unless the environment
/// variable PRESENTPOSTURES_KERNEL (portable, avx2 or avx512) or
/// use_resample_kernel() says otherwise. Batch and streaming resampling use
/// the same kernel, so their frames stay bit-identical.
///
/// The x86 kernels need GCC or Clang on x86; elsewhere (MSVC, ARM) only the
/// portable kernel exists.

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string_view>
#include <vector>

#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__)) && \
    !defined(PRESENTPOSTURES_PORTABLE_KERNEL_ONLY)
/// Set when the AVX2 and AVX-512 kernels are compiled in (define
/// PRESENTPOSTURES_PORTABLE_KERNEL_ONLY to leave them out).
#define PRESENTPOSTURES_X86_KERNELS 1
#endif

namespace presentpostures {

/// The resampler's slerp kernels, slowest first.
enum class ResampleKernel : std::uint8_t {
  portable,  ///< Eigen packet math for the translation unit's instruction set
  avx2,      ///< AVX2 + FMA, 256-bit vectors
  avx512,    ///< AVX-512 F/DQ/VL, 512-bit vectors
};

inline const char* to_string(ResampleKernel kernel) {
  switch (kernel) {
    case ResampleKernel::portable: return "portable";
    case ResampleKernel::avx2: return "avx2";
    case ResampleKernel::avx512: return "avx512";
  }
  return "unknown";
}

/// "portable", "avx2" or "avx512"; nullopt for anything else.
inline std::optional<ResampleKernel> parse_resample_kernel(std::string_view name) {
  for (ResampleKernel kernel : {ResampleKernel::portable, ResampleKernel::avx2, ResampleKernel::avx512})
    if (name == to_string(kernel)) return kernel;
  return std::nullopt;
}

/// Whether this build has the kernel and this CPU (and OS) can run it.
inline bool resample_kernel_supported(ResampleKernel kernel) {
  switch (kernel) {
    case ResampleKernel::portable: return true;
#ifdef PRESENTPOSTURES_X86_KERNELS
    case ResampleKernel::avx2:
      __builtin_cpu_init();
      return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    case ResampleKernel::avx512:
      __builtin_cpu_init();
      return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
             __builtin_cpu_supports("avx512vl");
#else
    case ResampleKernel::avx2:
    case ResampleKernel::avx512: return false;
#endif
  }
  return false;
}

/// The kernels this CPU can run, slowest first (portable always).
inline std::vector<ResampleKernel> supported_resample_kernels() {
  std::vector<ResampleKernel> kernels;
  for (ResampleKernel kernel : {ResampleKernel::portable, ResampleKernel::avx2, ResampleKernel::avx512})
    if (resample_kernel_supported(kernel)) kernels.push_back(kernel);
  return kernels;
}

/// The fastest kernel this CPU can run.
inline ResampleKernel best_resample_kernel() { return supported_resample_kernels().back(); }

namespace detail {
/// The kernel at start-up: PRESENTPOSTURES_KERNEL if it names one this CPU
/// runs, else the best. A name that is unknown or not runnable here is
/// reported on stderr (once), never ignored silently.
inline ResampleKernel initial_resample_kernel() {
  const ResampleKernel best = best_resample_kernel();
  const char* requested = std::getenv("PRESENTPOSTURES_KERNEL");
  if (requested == nullptr || *requested == '\0') return best;
  const auto kernel = parse_resample_kernel(requested);
  if (!kernel) {
    std::fprintf(stderr,
                 "presentpostures: PRESENTPOSTURES_KERNEL=%s is not portable, avx2 or avx512; using %s\n",
                 requested, to_string(best));
    return best;
  }
  if (!resample_kernel_supported(*kernel)) {
    std::fprintf(stderr, "presentpostures: PRESENTPOSTURES_KERNEL=%s: this CPU or build lacks it; using %s\n",
                 requested, to_string(best));
    return best;
  }
  return *kernel;
}

/// One per process (an inline function's static is shared by every
/// translation unit).
inline std::atomic<ResampleKernel>& resample_kernel_state() {
  static std::atomic<ResampleKernel> kernel{initial_resample_kernel()};
  return kernel;
}
}  // namespace detail

/// The kernel resampling runs now.
inline ResampleKernel active_resample_kernel() {
  return detail::resample_kernel_state().load(std::memory_order_relaxed);
}

/// Forces a kernel for the whole process (tests, benchmarks). Returns false,
/// and changes nothing, when resample_kernel_supported(kernel) is false.
/// Switch only while no resampling runs: a StreamingResampler whose frames
/// are computed partly with one kernel and partly with another is no longer
/// bit-identical to the batch resampler.
inline bool use_resample_kernel(ResampleKernel kernel) {
  if (!resample_kernel_supported(kernel)) return false;
  detail::resample_kernel_state().store(kernel, std::memory_order_relaxed);
  return true;
}

}  // namespace presentpostures
