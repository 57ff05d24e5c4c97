#pragma once

/// The fast slerp kernel behind resample.hpp: eq. (6) for a block of
/// independent (a, b, t) triples in structure-of-arrays layout, branch-free,
/// written with Eigen fixed-size arrays so Eigen's packet math vectorises it
/// with whatever SIMD the build enables (SSE2 by default on x86-64; AVX2 or
/// AVX-512 with PRESENTPOSTURES_NATIVE). No libm call, no acos.
///
/// Math, for unit a and b with a.b >= 0 (else -b is used), theta the
/// 4-D angle between them (the half rotation angle), theta in [0, pi/2]:
///   s = |b - a| = 2 sin(theta/2),  c = |b + a| = 2 cos(theta/2),
///   tau = tan(theta/4) = s / (c + 2)            (half-angle formula, s^2 + c^2 = 4)
///   theta = 4 atan(tau),  tau in [0, tan(pi/8)]  (no range reduction needed)
///   sinc(theta) = sin(4 psi) / (4 psi) = (1 - tau^2) / ((1 + tau^2)^2 * atan(tau)/tau)
///   q(t) = (1-t) sinc((1-t) theta) / sinc(theta) * a + t sinc(t theta) / sinc(theta) * b.
/// |b - a| is formed from the differences, so identical and near-identical
/// inputs keep full relative precision (no 1 - dot cancellation), no quantity
/// is ever clamped, and nothing divides by sin(theta).
/// atan(tau)/tau and sinc are near-minimax polynomials (see SlerpSeries).
///
/// Every lane goes through the same instructions and the block function is
/// never inlined, so a frame gets bit-identical values whether it is computed
/// in a full block (batch) or alone in a block (streaming).

#include <Eigen/Core>
#include <cstddef>

namespace presentpostures::detail {

template <class Scalar>
struct SlerpKernelTraits;

template <>
struct SlerpKernelTraits<double> {
  static constexpr int lanes = 8;
};
template <>
struct SlerpKernelTraits<float> {
  static constexpr int lanes = 16;
};

/// One block of inputs and outputs. a and b must be unit (either hemisphere);
/// t = t_numerator / t_denominator in [0, 1].
/// Unused lanes must hold valid inputs too (the fillers copy lane 0 or use
/// the identity), so no lane ever computes NaN.
template <class Scalar>
struct SlerpBlock {
  static constexpr int lanes = SlerpKernelTraits<Scalar>::lanes;
  using Lane = Eigen::Array<Scalar, lanes, 1>;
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
EIGEN_STRONG_INLINE Lane horner(const Lane& u, const Scalar (&c)[N]) {
  Lane p = u * c[0] + c[1];
  for (std::size_t i = 2; i < N; ++i) p = p * u + c[i];
  return p;
}

/// sin(x)/x in u = x^2 on [0, (pi/2)^2] and atan(tau)/tau in z = tau^2 on
/// [0, tan(pi/8)^2]: near-minimax Chebyshev fits printed by
/// scripts/fit_slerp_kernel.py (mpmath, 40 digits). Fit errors: sinc 2.1e-19
/// (double) / 4.3e-9 (float), atan ratio 1.3e-18 / 1.9e-8.
template <class Scalar>
struct SlerpSeries;

template <>
struct SlerpSeries<double> {
  static constexpr double sinc[] = {2.7215749422983443e-15, -7.6430265579716325e-13, 1.605894087848656e-10,
                                    -2.505210689056952e-08, 2.7557319211229606e-06,  -0.00019841269841208676,
                                    0.0083333333333331858,  -0.16666666666666666,    1.0};
  static constexpr double atan_ratio[] = {-0.017805397205419446, 0.037965257453865933,  -0.05035102456601552,
                                          0.058468782973308722,  -0.066629518136291907, 0.076920453309022252,
                                          -0.090908968090640266, 0.11111110744919658,   -0.14285714279250245,
                                          0.19999999999940893,   -0.33333333333333121,  1.0};
};

template <>
struct SlerpSeries<float> {
  static constexpr float sinc[] = {2.60510764e-06f, -0.000198090174f, 0.00833305017f, -0.166666579f, 1.0f};
  static constexpr float atan_ratio[] = {0.0797629181f, -0.138484902f, 0.199740824f, -0.333327858f, 1.0f};
};

// GCC 12 reports -Wuninitialized inside its own AVX-512 intrinsics
// (_mm512_undefined_pd in min/max/sqrt, GCC bug 105593) when Eigen uses them.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

/// Eq. (6) for every lane of `block` (see the file comment for the math).
/// b is put on a's hemisphere here: |b - a| and |b + a| swap roles when
/// a.b < 0, and b's weight changes sign.
template <class Scalar>
EIGEN_DONT_INLINE void slerp_block(SlerpBlock<Scalar>& block) {
  using Lane = typename SlerpBlock<Scalar>::Lane;
  using Series = SlerpSeries<Scalar>;
  const Lane t = block.t_numerator / block.t_denominator;
  const Lane difference2 = (block.bw - block.aw).square() + (block.bx - block.ax).square() +
                           (block.by - block.ay).square() + (block.bz - block.az).square();
  const Lane sum2 = (block.bw + block.aw).square() + (block.bx + block.ax).square() +
                    (block.by + block.ay).square() + (block.bz + block.az).square();
  const Lane sign = (sum2 >= difference2).select(Lane::Constant(Scalar(1)), Lane::Constant(Scalar(-1)));
  const Lane s = difference2.min(sum2).sqrt();  // |b - a| after alignment
  const Lane c = difference2.max(sum2).sqrt();  // |b + a| after alignment
  const Lane tau = s / (c + Scalar(2));
  const Lane z = tau * tau;
  const Lane atan_ratio = horner(z, Series::atan_ratio);  // atan(tau) / tau
  const Lane theta = Scalar(4) * tau * atan_ratio;
  // 1 / sinc(theta) = (1 + z)^2 * (atan(tau)/tau) / (1 - z); 1 - z >= 0.82.
  const Lane inverse_sinc = (Scalar(1) + z).square() * atan_ratio / (Scalar(1) - z);
  const Lane one_minus_t = Scalar(1) - t;
  const Lane x_a = one_minus_t * theta;
  const Lane x_b = t * theta;
  const Lane weight_a = one_minus_t * horner(Lane(x_a * x_a), Series::sinc) * inverse_sinc;
  const Lane weight_b = sign * t * horner(Lane(x_b * x_b), Series::sinc) * inverse_sinc;
  block.qw = weight_a * block.aw + weight_b * block.bw;
  block.qx = weight_a * block.ax + weight_b * block.bx;
  block.qy = weight_a * block.ay + weight_b * block.by;
  block.qz = weight_a * block.az + weight_b * block.bz;
}

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

}  // namespace presentpostures::detail
