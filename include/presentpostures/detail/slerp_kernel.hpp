#pragma once

/// The fast slerp kernel behind resample.hpp: eq. (6) for a block of
/// independent (a, b, t) triples in structure-of-arrays layout, branch-free,
/// no libm call, no acos. Three implementations of the same math, chosen at
/// run time (kernel.hpp, docs/kernels.md): slerp_block_portable below (Eigen
/// packet math for whatever the translation unit is compiled for, SSE2 by
/// default on x86-64) and the AVX2 + FMA and AVX-512 kernels of
/// slerp_kernel_x86.hpp, compiled with target attributes in every build.
///
/// Math, for unit a and b with a.b >= 0 (else -b is used), theta the
/// 4-D angle between them (the half rotation angle), theta in [0, pi/2]:
///   s = |b - a| = 2 sin(theta/2),  c = |b + a| = 2 cos(theta/2),
///   tau = tan(theta/4) = s / (c + 2)            (half-angle formula, s^2 + c^2 = 4)
///   theta = 4 atan(tau),  tau in [0, tan(pi/8)]  (no range reduction needed)
///   theta / sin(theta) = 8 (atan(tau)/tau) / (c (c + 2))   (sin theta = s c / 2)
///   q(t) = (1-t) sinc((1-t) theta) / sinc(theta) * a + t sinc(t theta) / sinc(theta) * b.
/// |b - a| is formed from the differences, so identical and near-identical
/// inputs keep full relative precision (no 1 - dot cancellation), no quantity
/// is ever clamped, and nothing divides by sin(theta).
/// atan(tau)/tau and sinc are near-minimax polynomials (see SlerpSeries).
///
/// Every lane goes through the same instructions and the block functions are
/// never inlined, so a frame gets bit-identical values whether it is computed
/// in a full block (batch) or alone in a block (streaming), for a given
/// kernel.
///
/// ABI: SlerpBlock's layout is the same whatever the instruction set
/// (128-byte columns, no Eigen alignment), so translation units built with
/// different -m flags agree on it.

#include <Eigen/Core>
#include <cstddef>
#include <presentpostures/detail/eigen_abi.hpp>
#include <presentpostures/kernel.hpp>

namespace presentpostures::detail {

/// Lanes per block: 128 bytes per column (16 double, 32 float), four
/// 256-bit or two 512-bit vectors, enough independent work to hide the
/// square root and division latencies. Fixed, not derived from the build's
/// SIMD width, so that the layout is one ABI.
template <class Scalar>
struct SlerpKernelTraits {
  static constexpr int lanes = static_cast<int>(128 / sizeof(Scalar));
};

/// One block of inputs and outputs. a and b must be unit (either hemisphere);
/// t = t_numerator / t_denominator in [0, 1].
/// Unused lanes must hold valid inputs too (the fillers copy lane 0 or use
/// the identity), so no lane ever computes NaN.
template <class Scalar>
struct alignas(64) SlerpBlock {
  static constexpr int lanes = SlerpKernelTraits<Scalar>::lanes;
  /// DontAlign: Eigen's alignment of fixed-size arrays depends on the
  /// instruction set (EIGEN_MAX_STATIC_ALIGN_BYTES); the struct's alignas
  /// aligns every column to 64 bytes in any build.
  using Lane = Eigen::Array<Scalar, lanes, 1, Eigen::DontAlign>;
  Lane aw, ax, ay, az;
  Lane bw, bx, by, bz;
  Lane t_numerator, t_denominator;
  Lane qw, qx, qy, qz;  ///< result

  /// Sets every lane to identity -> identity at t = 0.
  void clear() {
    aw.setOnes();
    ax.setZero();
    ay.setZero();
    az.setZero();
    bw.setOnes();
    bx.setZero();
    by.setZero();
    bz.setZero();
    t_numerator.setZero();
    t_denominator.setOnes();
  }
};

/// Horner evaluation, coefficients highest degree first.
template <class Lane, class Scalar, std::size_t N>
EIGEN_ALWAYS_INLINE Lane horner(const Lane& u, const Scalar (&c)[N]) {
  Lane p = u * c[0] + c[1];
  for (std::size_t i = 2; i < N; ++i) p = p * u + c[i];
  return p;
}

/// sin(x)/x in u = x^2 on [0, (pi/2)^2] and atan(tau)/tau in z = tau^2 on
/// [0, tan(pi/8)^2]: near-minimax Chebyshev fits printed by
/// scripts/fit_slerp_kernel.py (mpmath, 40 digits), with the constant term
/// exactly 1 (identical inputs give exactly their value). Fit errors: sinc
/// 4.6e-16 (double) / 1.7e-8 (float), atan ratio 1.5e-16 / 7.9e-8: the lowest
/// degrees that keep double at its rounding error (| |q| - 1 | < 10 epsilon).
template <class Scalar>
struct SlerpSeries;

template <>
struct SlerpSeries<double> {
  static constexpr double sinc[] = {
      -7.4080548895426104e-13, 1.6050972244135636e-10, -2.5051972921545551e-08, 2.7557318055685783e-06,
      -0.00019841269836469024, 0.0083333333333259329,  -0.16666666666666649,    1.0};
  static constexpr double atan_ratio[] = {0.022750526993361671,
                                          -0.044833346222728859,
                                          0.057363321659076427,
                                          -0.066496136952916687,
                                          0.076910551583931494,
                                          -0.09090852557176049,
                                          0.11111109636534361,
                                          -0.14285714266096619,
                                          0.19999999999898407,
                                          -0.33333333333333248,
                                          1.0};
};

template <>
struct SlerpSeries<float> {
  static constexpr float sinc[] = {2.63475639e-06f, -0.000198227395f, 0.00833324214f, -0.16666666f, 1.0f};
  static constexpr float atan_ratio[] = {0.0852049204f, -0.140241428f, 0.199912377f, -0.333332866f, 1.0f};
};

// GCC 12 reports -Wuninitialized inside its own AVX-512 intrinsics
// (_mm512_undefined_pd in min/max/sqrt, GCC bug 105593) when Eigen uses them.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

/// Eq. (6) for every lane of `block` (see the file comment for the math),
/// with Eigen's packet math.
/// b is put on a's hemisphere here: |b - a| and |b + a| swap roles when
/// a.b < 0, and b's weight changes sign. One square root and two divisions
/// per lane (they dominate the cost on narrow SIMD): 1 / (c + 2) and
/// theta / sin(theta) both come from 1 / (c (c + 2)).
template <class Scalar>
EIGEN_DONT_INLINE void slerp_block_portable(SlerpBlock<Scalar>& block) {
  using Lane = typename SlerpBlock<Scalar>::Lane;
  using Series = SlerpSeries<Scalar>;
  const Lane difference2 = (block.bw - block.aw).square() + (block.bx - block.ax).square() +
                           (block.by - block.ay).square() + (block.bz - block.az).square();
  const Lane sum2 = (block.bw + block.aw).square() + (block.bx + block.ax).square() +
                    (block.by + block.ay).square() + (block.bz + block.az).square();
  const Lane sign = (sum2 >= difference2).select(Lane::Constant(Scalar(1)), Lane::Constant(Scalar(-1)));
  const Lane s2 = difference2.min(sum2);        // |b - a|^2 after alignment
  const Lane c = difference2.max(sum2).sqrt();  // |b + a| after alignment, in [sqrt 2, 2]
  const Lane t = block.t_numerator / block.t_denominator;
  const Lane inverse_k = (c * (c + Scalar(2))).inverse();  // 1 / (c (c + 2))
  const Lane r = c * inverse_k;                            // 1 / (c + 2)
  const Lane z = s2 * r * r;                               // tau^2
  const Lane atan_ratio = horner(z, Series::atan_ratio);   // atan(tau) / tau
  const Lane theta2 = Scalar(16) * z * atan_ratio.square();
  // 1 / sinc(theta) = theta / sin(theta) = 8 (atan(tau)/tau) / (c (c + 2)).
  const Lane inverse_sinc = Scalar(8) * atan_ratio * inverse_k;
  const Lane one_minus_t = Scalar(1) - t;
  const Lane weight_a =
      one_minus_t * horner(Lane(one_minus_t.square() * theta2), Series::sinc) * inverse_sinc;
  const Lane weight_b = sign * t * horner(Lane(t.square() * theta2), Series::sinc) * inverse_sinc;
  block.qw = weight_a * block.aw + weight_b * block.bw;
  block.qx = weight_a * block.ax + weight_b * block.bx;
  block.qy = weight_a * block.ay + weight_b * block.by;
  block.qz = weight_a * block.az + weight_b * block.bz;
}

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

}  // namespace presentpostures::detail
