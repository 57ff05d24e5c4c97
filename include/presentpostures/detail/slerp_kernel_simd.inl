// The body of the x86 slerp kernels (slerp_kernel_x86.hpp includes it once
// per instruction set, inside that set's namespace, with
// PRESENTPOSTURES_KERNEL_TARGET, VectorDouble, VectorFloat and the vector
// operations load, store, broadcast, fma, sqrt, min, max, select_ge
// declared). The same steps as slerp_block_portable (slerp_kernel.hpp), one
// vector of lanes after another: the vectors are independent, so the CPU
// overlaps their square roots and divisions.

/// Horner evaluation, coefficients highest degree first, with FMA.
template <class Vector, class Scalar, std::size_t N>
PRESENTPOSTURES_KERNEL_TARGET inline Vector horner(Vector u, const Scalar (&c)[N]) {
  Vector p = fma(u, broadcast(u, c[0]), broadcast(u, c[1]));
  for (std::size_t i = 2; i < N; ++i) p = fma(p, u, broadcast(u, c[i]));
  return p;
}

template <class Vector, class Scalar>
PRESENTPOSTURES_KERNEL_TARGET inline void slerp_vectors(SlerpBlock<Scalar>& block) {
  using Series = SlerpSeries<Scalar>;
  constexpr int width = static_cast<int>(sizeof(Vector) / sizeof(Scalar));
  static_assert(SlerpBlock<Scalar>::lanes % width == 0, "whole vectors per block");
  for (int i = 0; i < SlerpBlock<Scalar>::lanes; i += width) {
    const Vector aw = load(block.aw.data() + i), ax = load(block.ax.data() + i),
                 ay = load(block.ay.data() + i), az = load(block.az.data() + i);
    const Vector bw = load(block.bw.data() + i), bx = load(block.bx.data() + i),
                 by = load(block.by.data() + i), bz = load(block.bz.data() + i);
    const Vector one = broadcast(aw, Scalar(1)), two = broadcast(aw, Scalar(2));
    const Vector dw = bw - aw, dx = bx - ax, dy = by - ay, dz = bz - az;
    const Vector sw = bw + aw, sx = bx + ax, sy = by + ay, sz = bz + az;
    const Vector difference2 = fma(dz, dz, fma(dy, dy, fma(dx, dx, dw * dw)));
    const Vector sum2 = fma(sz, sz, fma(sy, sy, fma(sx, sx, sw * sw)));
    const Vector sign = select_ge(sum2, difference2, one, broadcast(aw, Scalar(-1)));
    const Vector s2 = min(difference2, sum2);       // |b - a|^2 after alignment
    const Vector c = sqrt(max(difference2, sum2));  // |b + a| after alignment, in [sqrt 2, 2]
    const Vector t = load(block.t_numerator.data() + i) / load(block.t_denominator.data() + i);
    const Vector inverse_k = one / (c * (c + two));  // 1 / (c (c + 2))
    const Vector r = c * inverse_k;                  // 1 / (c + 2)
    const Vector z = s2 * r * r;                     // tau^2
    const Vector atan_ratio = horner(z, Series::atan_ratio);
    const Vector theta2 = broadcast(aw, Scalar(16)) * z * (atan_ratio * atan_ratio);
    const Vector inverse_sinc = broadcast(aw, Scalar(8)) * atan_ratio * inverse_k;
    const Vector one_minus_t = one - t;
    const Vector weight_a =
        one_minus_t * horner(one_minus_t * one_minus_t * theta2, Series::sinc) * inverse_sinc;
    const Vector weight_b = sign * t * horner(t * t * theta2, Series::sinc) * inverse_sinc;
    store(block.qw.data() + i, fma(weight_b, bw, weight_a * aw));
    store(block.qx.data() + i, fma(weight_b, bx, weight_a * ax));
    store(block.qy.data() + i, fma(weight_b, by, weight_a * ay));
    store(block.qz.data() + i, fma(weight_b, bz, weight_a * az));
  }
}

/// The kernel for one block; never inlined, so batch and streaming run the
/// same instructions.
PRESENTPOSTURES_KERNEL_TARGET __attribute__((noinline)) inline void slerp_block(SlerpBlock<double>& block) {
  slerp_vectors<VectorDouble>(block);
}
PRESENTPOSTURES_KERNEL_TARGET __attribute__((noinline)) inline void slerp_block(SlerpBlock<float>& block) {
  slerp_vectors<VectorFloat>(block);
}
