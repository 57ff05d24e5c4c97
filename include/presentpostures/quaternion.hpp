#pragma once

/// Quaternion core: explicit component order, checked normalisation,
/// hemisphere alignment, robust angles, exact slerp and window averaging.
///
/// Conventions (see docs/conventions.md):
/// - Rotations are Eigen::Quaternion<Scalar>, Hamilton convention, active,
///   composing right to left: `a_q_c = a_q_b * b_q_c` maps frame c
///   coordinates to frame a coordinates.
/// - Component order is never implicit. Eigen's constructor takes
///   (w, x, y, z) but its coeffs() storage is (x, y, z, w); at every boundary
///   use from_wxyz/to_wxyz or from_xyzw/to_xyzw, which say what they mean.
/// - q and -q are the same rotation. Functions that return a rotation say
///   which sign they return.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <iterator>
#include <limits>
#include <optional>
#include <presentpostures/detail/eigen_abi.hpp>
#include <presentpostures/detail/symmetric_eigen.hpp>
#include <presentpostures/error.hpp>
#include <type_traits>
#include <utility>

namespace presentpostures {

template <class Scalar>
using Quaternion = Eigen::Quaternion<Scalar>;
using Quaterniond = Quaternion<double>;
using Quaternionf = Quaternion<float>;

/// Per-Scalar tolerances, the one place they are defined.
template <class Scalar>
struct Tolerance;

/// The tolerance public functions accept for "unit" input (relative, the
/// same for every Scalar): | |q| - 1 | <= 1e-4. Float rounding of the four
/// components moves |q| by at most about 2.4e-7, and quaternions printed to 5
/// significant digits, as (0.70711, 0, 0, 0.70711), by up to 1e-5; a tenfold
/// margin on the latter. Within it, functions that need unit input normalise
/// the quaternion instead of refusing it (see is_near_unit, docs/api.md).
inline constexpr double input_unit_norm_tolerance = 1e-4;

template <>
struct Tolerance<float> {
  /// |q| may differ from 1 by this much before a sensor sample is flagged as non-unit.
  static constexpr float unit_norm = 1e-3f;
  /// Below this angle (rad) sinc uses its Taylor series.
  static constexpr float series_angle = 1e-3f;
};

template <>
struct Tolerance<double> {
  static constexpr double unit_norm = 1e-6;
  static constexpr double series_angle = 1e-4;
};

template <>
struct Tolerance<long double> {
  static constexpr long double unit_norm = 1e-9L;
  static constexpr long double series_angle = 1e-5L;
};

// ---------------------------------------------------------------------------
// Explicit component order

namespace detail {
/// The Scalar of from_wxyz(w, x, y, z) and from_xyzw: the one asked for, else
/// the common type of the components, double when they are all integers.
template <class Scalar, class... Components>
using component_scalar_t =
    std::conditional_t<!std::is_void_v<Scalar>, Scalar,
                       std::conditional_t<std::is_floating_point_v<std::common_type_t<Components...>>,
                                          std::common_type_t<Components...>, double>>;
}  // namespace detail

/// Builds a quaternion from components in scalar-first order. Mixed literal
/// types are fine: from_wxyz(1, 0, 0.0, 0) is a Quaterniond,
/// from_wxyz(1.0f, 0, 0, 0) a Quaternionf, from_wxyz<float>(...) always float.
template <class Scalar = void, class W, class X, class Y, class Z,
          class = std::enable_if_t<std::is_arithmetic_v<W> && std::is_arithmetic_v<X> &&
                                   std::is_arithmetic_v<Y> && std::is_arithmetic_v<Z>>>
Quaternion<detail::component_scalar_t<Scalar, W, X, Y, Z>> from_wxyz(W w, X x, Y y, Z z) {
  using S = detail::component_scalar_t<Scalar, W, X, Y, Z>;
  return Quaternion<S>(static_cast<S>(w), static_cast<S>(x), static_cast<S>(y), static_cast<S>(z));
}

/// Builds a quaternion from a 4-vector in scalar-first order (w, x, y, z).
template <class Derived>
Quaternion<typename Derived::Scalar> from_wxyz(const Eigen::MatrixBase<Derived>& wxyz) {
  EIGEN_STATIC_ASSERT_VECTOR_SPECIFIC_SIZE(Derived, 4);
  return Quaternion<typename Derived::Scalar>(wxyz(0), wxyz(1), wxyz(2), wxyz(3));
}

/// Builds a quaternion from components in scalar-last order (mixed literal
/// types as for from_wxyz).
template <class Scalar = void, class X, class Y, class Z, class W,
          class = std::enable_if_t<std::is_arithmetic_v<X> && std::is_arithmetic_v<Y> &&
                                   std::is_arithmetic_v<Z> && std::is_arithmetic_v<W>>>
Quaternion<detail::component_scalar_t<Scalar, X, Y, Z, W>> from_xyzw(X x, Y y, Z z, W w) {
  using S = detail::component_scalar_t<Scalar, X, Y, Z, W>;
  return Quaternion<S>(static_cast<S>(w), static_cast<S>(x), static_cast<S>(y), static_cast<S>(z));
}

/// Builds a quaternion from a 4-vector in scalar-last order (x, y, z, w).
template <class Derived>
Quaternion<typename Derived::Scalar> from_xyzw(const Eigen::MatrixBase<Derived>& xyzw) {
  EIGEN_STATIC_ASSERT_VECTOR_SPECIFIC_SIZE(Derived, 4);
  return Quaternion<typename Derived::Scalar>(xyzw(3), xyzw(0), xyzw(1), xyzw(2));
}

/// Components in scalar-first order (w, x, y, z).
template <class Scalar>
Eigen::Matrix<Scalar, 4, 1> to_wxyz(const Quaternion<Scalar>& q) {
  return {q.w(), q.x(), q.y(), q.z()};
}

/// Components in scalar-last order (x, y, z, w).
template <class Scalar>
Eigen::Matrix<Scalar, 4, 1> to_xyzw(const Quaternion<Scalar>& q) {
  return {q.x(), q.y(), q.z(), q.w()};
}

namespace detail {
/// T in a non-deduced context: options parameters use it so that `f(x, {})`
/// works (the Scalar comes from the data, the options from `{}`).
template <class T>
struct type_identity {
  using type = T;
};
template <class T>
using type_identity_t = typename type_identity<T>::type;

/// The Scalar of a range of quaternions (std::vector<Quaterniond>: double).
template <class QuaternionRange>
using range_scalar_t =
    typename std::decay_t<decltype(*std::begin(std::declval<const QuaternionRange&>()))>::Scalar;
}  // namespace detail

// ---------------------------------------------------------------------------
// Validation and normalisation

enum class QuaternionProblem {
  none,        ///< finite and non-zero: can be normalised
  not_finite,  ///< a component is NaN or infinite
  zero,        ///< all components zero (Kinect leaf joints, uninitialised data)
};

inline const char* to_string(QuaternionProblem problem) {
  switch (problem) {
    case QuaternionProblem::none: return "none";
    case QuaternionProblem::not_finite: return "NaN or infinite component";
    case QuaternionProblem::zero: return "zero quaternion";
  }
  return "unknown";
}

/// What, if anything, prevents q from being normalised. A norm that
/// underflows to zero counts as zero.
template <class Scalar>
QuaternionProblem check_quaternion(const Quaternion<Scalar>& q) {
  const auto& c = q.coeffs();
  if (!c.allFinite()) return QuaternionProblem::not_finite;
  if (!(c.norm() > std::numeric_limits<Scalar>::min())) return QuaternionProblem::zero;
  return QuaternionProblem::none;
}

/// Unit quaternion along q, or nullopt when q is zero, NaN or infinite
/// (check_quaternion says which). The sign is kept.
template <class Scalar>
std::optional<Quaternion<Scalar>> safe_normalized(const Quaternion<Scalar>& q) {
  if (check_quaternion(q) != QuaternionProblem::none) return std::nullopt;
  // stableNorm avoids overflow for huge finite components.
  const Scalar norm = q.coeffs().stableNorm();
  if (!(norm > Scalar(0)) || !std::isfinite(norm)) return std::nullopt;
  return Quaternion<Scalar>(q.coeffs() / norm);
}

/// True when | |q| - 1 | exceeds Tolerance<Scalar>::unit_norm.
template <class Scalar>
bool is_off_unit(const Quaternion<Scalar>& q) {
  return std::abs(q.coeffs().norm() - Scalar(1)) > Tolerance<Scalar>::unit_norm;
}

/// True when | |q| - 1 | is within input_unit_norm_tolerance: what public
/// functions accept as unit (and normalise) instead of refusing.
template <class Scalar>
bool is_near_unit(const Quaternion<Scalar>& q) {
  return std::abs(q.coeffs().norm() - Scalar(1)) <= static_cast<Scalar>(input_unit_norm_tolerance);
}

/// q itself when | |q| - 1 | <= 1e-6 (the bound FK asserted before: results
/// for such input stay bit for bit; bone lengths move by at most about 4e-6),
/// else q normalised. For inputs that passed is_near_unit.
template <class Scalar>
Quaternion<Scalar> unit_within_tolerance(const Quaternion<Scalar>& q) {
  const Scalar squared = q.coeffs().squaredNorm();
  if (std::abs(squared - Scalar(1)) <= Scalar(2e-6)) return q;
  return Quaternion<Scalar>(q.coeffs() / std::sqrt(squared));
}

// ---------------------------------------------------------------------------
// Hemisphere and angles

/// Radians to degrees, for printing and for the options whose names say `_deg`
/// (the API is in radians otherwise).
template <class Scalar>
constexpr Scalar to_degrees(Scalar radians) {
  static_assert(std::is_floating_point_v<Scalar>, "to_degrees: floating point only");
  return radians * Scalar(180) / Scalar(3.141592653589793238462643383279502884L);
}

/// Degrees to radians.
template <class Scalar>
constexpr Scalar to_radians(Scalar degrees) {
  static_assert(std::is_floating_point_v<Scalar>, "to_radians: floating point only");
  return degrees * Scalar(3.141592653589793238462643383279502884L) / Scalar(180);
}

/// q or -q, whichever has a non-negative 4-D dot product with reference.
/// Use it to keep a stream of samples continuous (sample to sample).
template <class Scalar>
Quaternion<Scalar> aligned_to(const Quaternion<Scalar>& q, const Quaternion<Scalar>& reference) {
  return q.coeffs().dot(reference.coeffs()) < Scalar(0) ? Quaternion<Scalar>(-q.coeffs()) : q;
}

/// Rotation angle of q in [0, pi] (rad), for unit or non-unit q:
/// 2 * atan2(|v|, |w|), accurate near 0 and near pi (acos is not).
template <class Scalar>
Scalar rotation_angle(const Quaternion<Scalar>& q) {
  return Scalar(2) * std::atan2(q.vec().norm(), std::abs(q.w()));
}

/// Angle (rad, in [0, pi]) of the rotation taking a to b, i.e. of a^-1 * b.
/// Insensitive to the sign of either input.
template <class Scalar>
Scalar angular_distance(const Quaternion<Scalar>& a, const Quaternion<Scalar>& b) {
  return rotation_angle(Quaternion<Scalar>(a.conjugate() * b));
}

/// The shortest-arc rotation taking the direction of `from` onto the direction
/// of `to` (both nonzero, any length), w >= 0. The same arithmetic as Eigen's
/// Quaternion::FromTwoVectors, bit for bit, except for nearly opposite
/// directions (dot of the unit vectors below -1 + dummy_precision). There the
/// axis is ill-conditioned and Eigen solves a 2x3 SVD and takes the angle from
/// the dot, which misses `to` by up to about sqrt(epsilon) rad; this turns by
/// the angle from |v0 + v1| and |v1 - v0| (v0, v1 the unit directions) about
/// v0 x v1 made perpendicular to v0 (or any perpendicular when that vanishes),
/// which misses by a few epsilon. Elsewhere the miss is that of Eigen's formula,
/// a few epsilon / (1 + c) for c the cosine of the angle between them.
/// Why not Eigen's: that SVD, instantiated per Scalar in every translation unit
/// that uses it, was the largest single compile-time cost in this library
/// (docs/measurements.md, "Build time").
template <class DerivedFrom, class DerivedTo>
Quaternion<typename DerivedFrom::Scalar> rotation_between(const Eigen::MatrixBase<DerivedFrom>& from,
                                                          const Eigen::MatrixBase<DerivedTo>& to) {
  using Scalar = typename DerivedFrom::Scalar;
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  EIGEN_STATIC_ASSERT_VECTOR_SPECIFIC_SIZE(DerivedFrom, 3);
  EIGEN_STATIC_ASSERT_VECTOR_SPECIFIC_SIZE(DerivedTo, 3);
  const Vector3 v0 = from.normalized();
  const Vector3 v1 = to.normalized();
  const Scalar c = v1.dot(v0);
  Quaternion<Scalar> q;
  if (c < Scalar(-1) + Eigen::NumTraits<Scalar>::dummy_precision()) {
    Vector3 axis = v0.cross(v1);
    axis -= axis.dot(v0) * v0;  // its rounding along v0 would tilt the image of v0
    const Scalar axis_norm = axis.norm();
    axis = axis_norm > std::numeric_limits<Scalar>::epsilon() ? Vector3(axis / axis_norm)
                                                              : Vector3(v0.unitOrthogonal());
    // |v0 + v1| and |v1 - v0| are 2 cos and 2 sin of the half angle, both accurate here.
    q.w() = (v0 + v1).norm();
    q.vec() = axis * (v1 - v0).norm();
    q.normalize();
    return q;
  }
  const Scalar s = std::sqrt((Scalar(1) + c) * Scalar(2));
  q.vec() = v0.cross(v1) * (Scalar(1) / s);
  q.w() = s * Scalar(0.5);
  return q;
}

namespace detail {
/// sin(x)/x, with its Taylor series where the quotient loses precision.
template <class Scalar>
Scalar sinc(Scalar x) {
  if (std::abs(x) < Tolerance<Scalar>::series_angle) {
    const Scalar x2 = x * x;
    return Scalar(1) - x2 / Scalar(6) + x2 * x2 / Scalar(120);
  }
  return std::sin(x) / x;
}
}  // namespace detail

/// Exact shortest-path slerp between unit quaternions a and b, t in [0, 1].
/// b is first put on a's hemisphere; the result is on a's hemisphere. The
/// half-angle between the 4-vectors is 2 * atan2(|b - a|, |b + a|) (never
/// acos of a dot that may round above 1), and the weights are written with
/// sinc so identical, near-identical and antipodal inputs are all exact.
template <class Scalar>
Quaternion<Scalar> slerp(const Quaternion<Scalar>& a, const Quaternion<Scalar>& b_in, Scalar t) {
  const Quaternion<Scalar> b = aligned_to(b_in, a);
  const Scalar theta =
      Scalar(2) * std::atan2((b.coeffs() - a.coeffs()).norm(), (b.coeffs() + a.coeffs()).norm());
  const Scalar denominator = detail::sinc(theta);  // >= 2/pi since theta <= pi/2
  const Scalar weight_a = (Scalar(1) - t) * detail::sinc((Scalar(1) - t) * theta) / denominator;
  const Scalar weight_b = t * detail::sinc(t * theta) / denominator;
  return Quaternion<Scalar>(weight_a * a.coeffs() + weight_b * b.coeffs());
}

// ---------------------------------------------------------------------------
// Averaging a window of samples

/// The mean of a window of orientations and how far the samples lie from it.
template <class Scalar>
struct OrientationAverage {
  Quaternion<Scalar> mean;    ///< unit, w >= 0
  Scalar max_spread_rad = 0;  ///< largest angle from a sample to the mean
  Scalar rms_spread_rad = 0;  ///< weighted RMS angle from the samples to the mean
  std::size_t sample_count = 0;
};

/// Weighted average rotation by Markley's method (Markley, Cheng, Crassidis,
/// Oshman, "Averaging Quaternions", JGCD 30(4), 2007): the eigenvector of
/// the largest eigenvalue of M = sum_i w_i q_i q_i^T. It minimises the
/// weighted sum of squared chordal distances, is insensitive to the signs of
/// the samples, and needs no iteration.
///
/// `quaternions` is any range of Quaternion<Scalar>; `weights` any range of
/// Scalar of the same length (or pass an empty range for equal weights).
/// Samples are normalised first. Returns nullopt for an empty window, a
/// sample that is zero/NaN/Inf, a negative or non-finite weight, or a total
/// weight of zero.
template <class QuaternionRange, class WeightRange>
auto average_orientations(const QuaternionRange& quaternions, const WeightRange& weights)
    -> std::optional<OrientationAverage<typename std::decay_t<decltype(*std::begin(quaternions))>::Scalar>> {
  using Q = std::decay_t<decltype(*std::begin(quaternions))>;
  using Scalar = typename Q::Scalar;
  const auto count = static_cast<std::size_t>(std::distance(std::begin(quaternions), std::end(quaternions)));
  const auto weight_count = static_cast<std::size_t>(std::distance(std::begin(weights), std::end(weights)));
  PRESENTPOSTURES_ASSERT(weight_count == 0 || weight_count == count,
                         "average_orientations: one weight per sample, or none");
  if (count == 0) return std::nullopt;

  Eigen::Matrix<Scalar, 4, 4> accumulated = Eigen::Matrix<Scalar, 4, 4>::Zero();
  Scalar total_weight = 0;
  auto weight_it = std::begin(weights);
  for (const Q& sample : quaternions) {
    const Scalar weight = weight_count == 0 ? Scalar(1) : static_cast<Scalar>(*weight_it++);
    if (!std::isfinite(weight) || weight < Scalar(0)) return std::nullopt;
    const auto unit = safe_normalized(sample);
    if (!unit) return std::nullopt;
    accumulated.noalias() += weight * unit->coeffs() * unit->coeffs().transpose();
    total_weight += weight;
  }
  if (!(total_weight > Scalar(0))) return std::nullopt;

  // Eigenvalues are sorted ascending: the last column is the mean. detail::symmetric_eigen,
  // not Eigen's 4x4 solver, for compile time (detail/symmetric_eigen.hpp).
  const auto eigen = detail::symmetric_eigen<Scalar, 4>(accumulated);
  Quaternion<Scalar> mean(Eigen::Matrix<Scalar, 4, 1>(eigen.vectors.col(3)));
  mean.normalize();
  if (mean.w() < Scalar(0)) mean.coeffs() = -mean.coeffs();

  OrientationAverage<Scalar> result;
  result.mean = mean;
  result.sample_count = count;
  Scalar squared_sum = 0;
  weight_it = std::begin(weights);
  for (const Q& sample : quaternions) {
    const Scalar weight = weight_count == 0 ? Scalar(1) : static_cast<Scalar>(*weight_it++);
    const Scalar angle = angular_distance(mean, sample);
    result.max_spread_rad = std::max(result.max_spread_rad, angle);
    squared_sum += weight * angle * angle;
  }
  result.rms_spread_rad = std::sqrt(squared_sum / total_weight);
  return result;
}

/// Unweighted average (see the weighted overload).
template <class QuaternionRange>
auto average_orientations(const QuaternionRange& quaternions) {
  using Q = std::decay_t<decltype(*std::begin(quaternions))>;
  using Scalar = typename Q::Scalar;
  struct NoWeights {
    const Scalar* begin() const { return nullptr; }
    const Scalar* end() const { return nullptr; }
  };
  return average_orientations(quaternions, NoWeights{});
}

using OrientationAveraged = OrientationAverage<double>;
using OrientationAveragef = OrientationAverage<float>;

}  // namespace presentpostures
