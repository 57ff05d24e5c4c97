#pragma once

/// slerp_block(): the slerp kernel the process runs (kernel.hpp), one
/// function for batch and streaming resampling.

#include <presentpostures/detail/slerp_kernel.hpp>
#include <presentpostures/detail/slerp_kernel_x86.hpp>
#include <presentpostures/kernel.hpp>

namespace presentpostures::detail {

/// Eq. (6) for every lane of `block` with active_resample_kernel().
template <class Scalar>
inline void slerp_block(SlerpBlock<Scalar>& block) {
  switch (active_resample_kernel()) {
#ifdef PRESENTPOSTURES_X86_KERNELS
    case ResampleKernel::avx512: return x86_avx512::slerp_block(block);
    case ResampleKernel::avx2: return x86_avx2::slerp_block(block);
#endif
    default: return slerp_block_portable(block);
  }
}

}  // namespace presentpostures::detail
