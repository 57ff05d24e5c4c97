#pragma once

/// Automatic calibration: both offsets of eq. (1) from motion, without the
/// paper's alignment and default poses.
///
/// Problem. While the arm moves, a reference (the Kinect) reports the bone
/// orientation world_q_bone_i and the watch reports earth_q_sensor_i at the
/// same instants i. Eq. (1) says, for every i,
///
///   A_i = X * B_i * Y,   A_i = world_q_bone_i,  B_i = earth_q_sensor_i,
///                        X = world_q_earth (coordinate offset),
///                        Y = sensor_q_bone (bone offset),
///
/// i.e. A_i * Y^-1 = X * B_i: a rotation-only AX = YB problem whose unknown
/// on the right of A is bone_q_sensor = Y^-1 and on the left of B is X.
///
/// Solution (auto_calibrate), three steps:
/// 1. Y from relative motions. Between two instants i, j the frame chain
///    gives A_i^-1 A_j = Y^-1 (B_i^-1 B_j) Y: the same rotation, seen in the
///    bone frame and in the sensor frame. Its axis therefore maps as
///    axis_sensor = R(Y) axis_bone. Each pair contributes the feature
///    f = sin(theta) * axis, computed as 2 w v of the relative quaternion
///    (w, v); f is the same for q and -q, so no hemisphere has to be chosen,
///    and it fades out for tiny (noisy axis) and half-turn (ambiguous axis)
///    motions. R(Y) solves Wahba's problem
///    min sum w_ij |f_sensor,ij - R f_bone,ij|^2 in closed form from
///    H = sum w_ij f_sensor f_bone^T (Markley 1988): the proper rotation, as
///    Horn's (1987) top eigenvector of a 4x4 symmetric matrix built from H
///    (detail::nearest_rotation; the same as the SVD solution with det +1).
/// 2. X as the weighted Markley average of X_i = A_i Y^-1 B_i^-1
///    (average_orientations; insensitive to the signs of the inputs).
/// 3. Gauss-Newton on SO(3) x SO(3) for the maximum-likelihood fit under
///    isotropic angle noise: minimise sum w_i |log(A_i^-1 X B_i Y)|^2 over
///    X <- exp(dx) X, Y <- Y exp(dy). The Jacobians of log are replaced by
///    the identity; since J^-T(e) e = e for both SO(3) Jacobians, the
///    gradient is still exact, so the fixed point is the true least-squares
///    minimum and only the convergence rate (linear, ratio about the squared
///    residual) is affected. A step is kept only if it lowers the cost.
///
/// Degenerate motion. If the watch only turns about one axis n (in the
/// sensor frame), the rotation of Y about n is unobservable. The solver
/// measures this on the sensor side: S = sum w_ij f_ij f_ij^T with
/// eigenvalues l1 >= l2 >= l3; axis_spread = sqrt(l2 / l1) is about the RMS
/// angle (rad) by which the motion axes leave the dominant axis (0 for a
/// single-axis motion, 1 for axes spread evenly over a plane or more). A
/// window with axis_spread below AutoCalibrationOptions::min_axis_spread is
/// refused.
///
/// Axis mode (AutoCalibrationOptions::reference_axis). A Kinect v2 bone
/// orientation is exact in its direction (local +y along the bone) but not
/// in its twist about it. Then only d_i = A_i * axis is used: the fit is
/// d_i = R(X) R(B_i) u with u = Y * axis, the bone axis in the sensor frame
/// (5 unknowns), in chordal least squares |d_i - R(X) R(B_i) u|^2 (see
/// detail::solve_bone_axis), and the residual is the angle between the
/// predicted and the reference bone directions. The same motion checks
/// apply (a single-axis motion leaves X and u underdetermined too).
///
/// Outliers (optional). With a finite outlier_threshold_rad, the samples
/// whose residual under the latest fit exceeds it are left out and the whole
/// solve (refusal checks included) is repeated on the others, until the set
/// of inliers no longer changes or max_outlier_rounds is reached. Every
/// round classifies all samples, so one dropped early can return.
///
/// Cost. The pair step is O(m^2) over m <= max_pair_samples evenly spaced
/// samples; the other steps are O(n) per iteration.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <iterator>
#include <limits>
#include <optional>
#include <presentpostures/calibration.hpp>
#include <presentpostures/detail/symmetric_eigen.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/quaternion.hpp>
#include <string>
#include <type_traits>
#include <vector>

namespace presentpostures {

/// Options of auto_calibrate. Angles in radians.
template <class Scalar>
struct AutoCalibrationOptions {
  /// Fewer samples with positive weight than this are refused. Three
  /// samples with two independent motions determine the offsets; the
  /// default of 10 asks for some redundancy against noise.
  std::size_t min_samples = 10;
  /// The watch must rotate by at least this much between some two samples
  /// (largest relative rotation angle). Default 0.35 rad (about 20 degrees):
  /// below that, sensor noise of a degree dominates the motion axes.
  Scalar min_motion_rad = Scalar(0.35);
  /// Refuse when the relative-rotation axes stay within about this angle
  /// (rad, RMS) of a single axis; see "Degenerate motion" above. Default
  /// 0.1 (about 6 degrees). The offset error grows like 1 / axis_spread:
  /// measured on a hinge plus a small second axis (60 samples, reference
  /// noise 0.5 degrees per axis, 50 windows), worst error 11.6 degrees at
  /// spread 0.03, 3.5 at 0.09, 1.8 at 0.18.
  Scalar min_axis_spread = Scalar(0.1);
  /// Gauss-Newton iterations after the closed form (0: closed form only).
  std::size_t max_iterations = 50;
  /// Stop iterating when the step (rad, both offsets together) is below this.
  Scalar step_tolerance = std::sqrt(std::numeric_limits<Scalar>::epsilon()) * Scalar(1e-3);
  /// Samples whose residual angle exceeds this after a fit are dropped and
  /// the fit is repeated. Default: infinity (no rejection).
  Scalar outlier_threshold_rad = std::numeric_limits<Scalar>::infinity();
  /// At most this many rejection rounds.
  std::size_t max_outlier_rounds = 5;
  /// Axis mode. When set (a unit vector in the bone frame), the reference
  /// is trusted only for the direction world_R_bone * reference_axis, not
  /// for the rotation about it. Use (0, 1, 0) for Kinect v2 bones: the bone
  /// direction is exact, the twist about it is not (measured on the KERAAL
  /// recording: the forearm orientation jumps by up to 180 degrees between
  /// frames while the arm rests). Default: empty, the whole reference orientation is used.
  std::optional<Eigen::Matrix<Scalar, 3, 1>> reference_axis;
  /// The closed-form step uses all pairs of at most this many evenly spaced
  /// samples (1024 samples: about 520 000 pairs). At least 2.
  std::size_t max_pair_samples = 1024;
};

/// Residual of a calibration against a reference: the angle between the
/// predicted world_q_earth * earth_q_sensor_i * sensor_q_bone and the
/// reference world_q_bone_i, over the samples with positive weight.
template <class Scalar>
struct CalibrationResidual {
  Scalar rms_rad = 0;  ///< weighted RMS angle
  Scalar max_rad = 0;  ///< largest angle
  std::size_t sample_count = 0;
};

/// How the motion window looked and how well the fit explains it.
template <class Scalar>
struct AutoCalibrationQuality {
  std::size_t sample_count = 0;          ///< samples given
  std::size_t used_count = 0;            ///< samples with positive weight that were kept
  std::size_t outlier_count = 0;         ///< samples left out by outlier rejection (last round)
  std::size_t pair_count = 0;            ///< pairs in the closed-form step
  Scalar motion_rad = 0;                 ///< largest watch rotation between two used samples
  Scalar axis_spread = 0;                ///< sqrt(l2 / l1) of the axis scatter (see header)
  std::size_t iterations = 0;            ///< Gauss-Newton steps taken in the last round
  CalibrationResidual<Scalar> initial;   ///< residual before Gauss-Newton (closed form / alternation)
  CalibrationResidual<Scalar> residual;  ///< residual of the returned offsets
};

/// Why auto_calibrate refused.
enum class AutoCalibrationRefusal : std::uint8_t {
  none,
  bad_weight,          ///< a weight is negative or not finite
  bad_reference,       ///< a used reference quaternion is zero, NaN or infinite
  bad_sensor,          ///< a used sensor quaternion is zero, NaN or infinite
  too_few_samples,     ///< fewer than AutoCalibrationOptions::min_samples with positive weight
  too_little_motion,   ///< the watch turned less than min_motion_rad
  single_axis_motion,  ///< axis spread below min_axis_spread
};

inline const char* to_string(AutoCalibrationRefusal reason) {
  switch (reason) {
    case AutoCalibrationRefusal::none: return "none";
    case AutoCalibrationRefusal::bad_weight: return "weight negative or not finite";
    case AutoCalibrationRefusal::bad_reference: return "unusable reference orientation";
    case AutoCalibrationRefusal::bad_sensor: return "unusable sensor orientation";
    case AutoCalibrationRefusal::too_few_samples: return "too few samples";
    case AutoCalibrationRefusal::too_little_motion: return "too little motion";
    case AutoCalibrationRefusal::single_axis_motion: return "motion about a single axis";
  }
  return "unknown";
}

/// The result of auto_calibrate: the calibrated sensor, or the reason it was
/// refused. Quality fields are filled as far as the solve got.
template <class Scalar>
struct AutoCalibrationEstimate {
  /// world_q_earth and sensor_q_bone, both unit with w >= 0; empty when refused.
  std::optional<CalibratedSensor<Scalar>> sensor;
  AutoCalibrationQuality<Scalar> quality;
  std::string refusal;  ///< why sensor is empty, for people; empty when it is not
  AutoCalibrationRefusal reason = AutoCalibrationRefusal::none;  ///< why sensor is empty, for code

  explicit operator bool() const { return sensor.has_value(); }
};

namespace detail {

template <class Scalar>
using Vector3 = Eigen::Matrix<Scalar, 3, 1>;

/// Rotation vector (axis * angle, angle in [0, pi]) of q; q need not be unit
/// and may have either sign.
template <class Scalar>
Vector3<Scalar> rotation_vector(const Quaternion<Scalar>& q_in) {
  const Quaternion<Scalar> q = q_in.w() < Scalar(0) ? Quaternion<Scalar>(-q_in.coeffs()) : q_in;
  const Scalar n = q.vec().norm();
  const Scalar w = q.w();
  // Near the identity atan2(n, w) / n loses precision; use its series.
  if (n < Tolerance<Scalar>::series_angle * w) {
    const Scalar ratio = n / w;
    return q.vec() * (Scalar(2) / w * (Scalar(1) - ratio * ratio / Scalar(3)));
  }
  return q.vec() * (Scalar(2) * std::atan2(n, w) / n);
}

/// The rotation exp(v) for a rotation vector v.
template <class Scalar>
Quaternion<Scalar> rotation_from_vector(const Vector3<Scalar>& v) {
  const Scalar half = v.norm() / Scalar(2);
  Quaternion<Scalar> q;
  q.w() = std::cos(half);
  q.vec() = v * (sinc(half) / Scalar(2));
  return q;
}

/// The sign-invariant motion feature sin(theta) * axis of q, as 2 w v.
template <class Scalar>
Vector3<Scalar> motion_feature(const Quaternion<Scalar>& q) {
  return Scalar(2) * q.w() * q.vec();
}

template <class Scalar>
struct AutoCalibrationSamples {
  std::vector<Quaternion<Scalar>> world_q_bone;
  std::vector<Quaternion<Scalar>> earth_q_sensor;
  std::vector<Scalar> weight;
};

/// Angle (rad, [0, pi]) between two unit vectors, accurate near 0 and pi.
template <class Scalar>
Scalar vector_angle(const Vector3<Scalar>& a, const Vector3<Scalar>& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

/// Residual angles of (world_q_earth, sensor_q_bone) on the samples: whole
/// orientations, or in axis mode (axis != nullptr) the bone axis directions.
template <class Scalar>
CalibrationResidual<Scalar> residual_of(const AutoCalibrationSamples<Scalar>& samples,
                                        const Quaternion<Scalar>& world_q_earth,
                                        const Quaternion<Scalar>& sensor_q_bone, const Vector3<Scalar>* axis,
                                        std::vector<Scalar>* angles = nullptr) {
  CalibrationResidual<Scalar> result;
  Scalar squared = 0, total = 0;
  if (angles) angles->clear();
  for (std::size_t i = 0; i < samples.weight.size(); ++i) {
    const Quaternion<Scalar> predicted(world_q_earth * samples.earth_q_sensor[i] * sensor_q_bone);
    const Scalar angle = axis ? vector_angle<Scalar>(predicted * *axis, samples.world_q_bone[i] * *axis)
                              : angular_distance(predicted, samples.world_q_bone[i]);
    if (angles) angles->push_back(angle);
    squared += samples.weight[i] * angle * angle;
    total += samples.weight[i];
    result.max_rad = std::max(result.max_rad, angle);
  }
  result.sample_count = samples.weight.size();
  result.rms_rad = total > Scalar(0) ? std::sqrt(squared / total) : Scalar(0);
  return result;
}

/// The rotation R maximising trace(R^T H), H = sum w s b^T (Wahba's problem), as a unit
/// quaternion: Horn's (1987) eigenvector of the largest eigenvalue of a symmetric 4x4 matrix
/// built from H. It equals the SVD solution with det +1 enforced (test_auto_calibration), and it
/// reuses the 4x4 solver of average_orientations instead of compiling Eigen's JacobiSVD.
template <class Scalar>
Quaternion<Scalar> nearest_rotation(const Eigen::Matrix<Scalar, 3, 3>& correlation) {
  // Horn's S = sum b s^T = H^T, so S_xy = H(y, x).
  const auto s = [&](int row, int col) { return correlation(col, row); };
  Eigen::Matrix<Scalar, 4, 4> horn;
  horn(0, 0) = s(0, 0) + s(1, 1) + s(2, 2);
  horn(0, 1) = s(1, 2) - s(2, 1);
  horn(0, 2) = s(2, 0) - s(0, 2);
  horn(0, 3) = s(0, 1) - s(1, 0);
  horn(1, 1) = s(0, 0) - s(1, 1) - s(2, 2);
  horn(1, 2) = s(0, 1) + s(1, 0);
  horn(1, 3) = s(2, 0) + s(0, 2);
  horn(2, 2) = -s(0, 0) + s(1, 1) - s(2, 2);
  horn(2, 3) = s(1, 2) + s(2, 1);
  horn(3, 3) = -s(0, 0) - s(1, 1) + s(2, 2);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < i; ++j) horn(i, j) = horn(j, i);
  const auto eigen = symmetric_eigen<Scalar, 4>(horn);  // ascending: column 3 is the largest
  const Eigen::Matrix<Scalar, 4, 4>& v = eigen.vectors;
  return Quaternion<Scalar>(v(0, 3), v(1, 3), v(2, 3), v(3, 3)).normalized();
}

template <class Scalar>
using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;

template <class Scalar>
Matrix3<Scalar> skew(const Vector3<Scalar>& v) {
  Matrix3<Scalar> m;
  m << Scalar(0), -v.z(), v.y(), v.z(), Scalar(0), -v.x(), -v.y(), v.x(), Scalar(0);
  return m;
}

// The solvers' small products are written as loops over coefficients. Each Eigen
// expression (every combination of products, blocks and scalar factors) is a template
// instantiation of its own, and the solvers' dozens of them cost seconds of compile time
// in every translation unit (docs/build.md, "Compile time"); these few functions are
// instantiated once per Scalar.

/// m v
template <class Scalar>
Vector3<Scalar> times(const Matrix3<Scalar>& m, const Vector3<Scalar>& v) {
  Vector3<Scalar> result;
  for (int i = 0; i < 3; ++i) result(i) = m(i, 0) * v(0) + m(i, 1) * v(1) + m(i, 2) * v(2);
  return result;
}

/// m^T v
template <class Scalar>
Vector3<Scalar> transpose_times(const Matrix3<Scalar>& m, const Vector3<Scalar>& v) {
  Vector3<Scalar> result;
  for (int i = 0; i < 3; ++i) result(i) = m(0, i) * v(0) + m(1, i) * v(1) + m(2, i) * v(2);
  return result;
}

/// a b
template <class Scalar>
Matrix3<Scalar> times(const Matrix3<Scalar>& a, const Matrix3<Scalar>& b) {
  Matrix3<Scalar> result;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) result(i, j) = a(i, 0) * b(0, j) + a(i, 1) * b(1, j) + a(i, 2) * b(2, j);
  return result;
}

/// m += w a b^T
template <class Scalar>
void add_outer(Matrix3<Scalar>& m, Scalar w, const Vector3<Scalar>& a, const Vector3<Scalar>& b) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m(i, j) += w * a(i) * b(j);
}

/// |a - b|^2
template <class Scalar>
Scalar squared_distance(const Vector3<Scalar>& a, const Vector3<Scalar>& b) {
  const Scalar x = a(0) - b(0), y = a(1) - b(1), z = a(2) - b(2);
  return x * x + y * y + z * z;
}

/// normal += w J^T J and gradient += w J^T r for the Gauss-Newton normal equations.
template <class Scalar, int N>
void add_normal_equations(Eigen::Matrix<Scalar, N, N>& normal, Eigen::Matrix<Scalar, N, 1>& gradient,
                          Scalar w, const Eigen::Matrix<Scalar, 3, N>& jacobian, const Vector3<Scalar>& r) {
  for (int i = 0; i < N; ++i) {
    for (int j = 0; j < N; ++j)
      normal(i, j) += w * (jacobian(0, i) * jacobian(0, j) + jacobian(1, i) * jacobian(1, j) +
                           jacobian(2, i) * jacobian(2, j));
    gradient(i) += w * (jacobian(0, i) * r(0) + jacobian(1, i) * r(1) + jacobian(2, i) * r(2));
  }
}

/// Components first..first+2 of v.
template <class Scalar, int N>
Vector3<Scalar> part3(const Eigen::Matrix<Scalar, N, 1>& v, int first) {
  return Vector3<Scalar>(v(first), v(first + 1), v(first + 2));
}

/// |v|
template <class Scalar, int N>
Scalar vector_norm(const Eigen::Matrix<Scalar, N, 1>& v) {
  Scalar squared = 0;
  for (int i = 0; i < N; ++i) squared += v(i) * v(i);
  return std::sqrt(squared);
}

/// x with normal * x = rhs for a symmetric positive definite `normal` (the
/// Gauss-Newton normal equations below), by Cholesky; nullopt when a pivot is
/// not positive or not finite (the samples do not determine every parameter)
/// or x is not finite. Written out because Eigen's LDLT for each fixed size and Scalar
/// cost seconds of compile time in every translation unit (docs/measurements.md, "Build time").
template <class Scalar, int N>
std::optional<Eigen::Matrix<Scalar, N, 1>> solve_positive_definite(Eigen::Matrix<Scalar, N, N> normal,
                                                                   Eigen::Matrix<Scalar, N, 1> rhs) {
  // normal's lower triangle becomes L with L L^T = normal.
  for (int j = 0; j < N; ++j) {
    Scalar pivot = normal(j, j);
    for (int k = 0; k < j; ++k) pivot -= normal(j, k) * normal(j, k);
    if (!(pivot > Scalar(0)) || !std::isfinite(pivot)) return std::nullopt;
    normal(j, j) = std::sqrt(pivot);
    for (int i = j + 1; i < N; ++i) {
      Scalar sum = normal(i, j);
      for (int k = 0; k < j; ++k) sum -= normal(i, k) * normal(j, k);
      normal(i, j) = sum / normal(j, j);
    }
  }
  for (int i = 0; i < N; ++i) {  // L y = rhs
    for (int k = 0; k < i; ++k) rhs(i) -= normal(i, k) * rhs(k);
    rhs(i) /= normal(i, i);
  }
  for (int i = N - 1; i >= 0; --i) {  // L^T x = y
    for (int k = i + 1; k < N; ++k) rhs(i) -= normal(k, i) * rhs(k);
    rhs(i) /= normal(i, i);
  }
  if (!rhs.allFinite()) return std::nullopt;
  return rhs;
}

/// Normalises the samples with positive weight; returns a reason when a
/// weight or a used quaternion is unusable.
template <class Scalar, class ReferenceRange, class SensorRange, class WeightRange>
std::string collect_samples(const ReferenceRange& world_q_bone, const SensorRange& earth_q_sensor,
                            const WeightRange& weights, AutoCalibrationSamples<Scalar>& samples,
                            std::size_t& given, AutoCalibrationRefusal& reason) {
  const auto count =
      static_cast<std::size_t>(std::distance(std::begin(world_q_bone), std::end(world_q_bone)));
  const auto sensor_count =
      static_cast<std::size_t>(std::distance(std::begin(earth_q_sensor), std::end(earth_q_sensor)));
  const auto weight_count = static_cast<std::size_t>(std::distance(std::begin(weights), std::end(weights)));
  PRESENTPOSTURES_ASSERT(count == sensor_count, "auto_calibrate: one sensor sample per reference sample");
  PRESENTPOSTURES_ASSERT(weight_count == 0 || weight_count == count,
                         "auto_calibrate: one weight per sample, or none");
  given = count;
  auto reference_it = std::begin(world_q_bone);
  auto sensor_it = std::begin(earth_q_sensor);
  auto weight_it = std::begin(weights);
  for (std::size_t i = 0; i < count; ++i, ++reference_it, ++sensor_it) {
    const Scalar weight = weight_count == 0 ? Scalar(1) : static_cast<Scalar>(*weight_it++);
    reason = AutoCalibrationRefusal::bad_weight;
    if (!std::isfinite(weight) || weight < Scalar(0))
      return "sample " + std::to_string(i) + ": weight is negative or not finite";
    if (weight == Scalar(0)) continue;  // ignored entirely, even if its quaternions are unusable
    const Quaternion<Scalar> reference(*reference_it);
    const Quaternion<Scalar> sensor(*sensor_it);
    const auto unit_reference = safe_normalized(reference);
    reason = AutoCalibrationRefusal::bad_reference;
    if (!unit_reference)
      return "sample " + std::to_string(i) + ": reference orientation is a " +
             to_string(check_quaternion(reference));
    const auto unit_sensor = safe_normalized(sensor);
    reason = AutoCalibrationRefusal::bad_sensor;
    if (!unit_sensor)
      return "sample " + std::to_string(i) + ": sensor orientation is a " +
             to_string(check_quaternion(sensor));
    samples.world_q_bone.push_back(*unit_reference);
    samples.earth_q_sensor.push_back(*unit_sensor);
    samples.weight.push_back(weight);
  }
  reason = AutoCalibrationRefusal::none;
  return {};
}

/// Whole-orientation mode, steps 1 (given the pair correlation) to 3.
template <class Scalar>
void solve_whole_orientation(const AutoCalibrationSamples<Scalar>& samples,
                             const AutoCalibrationOptions<Scalar>& options,
                             const Eigen::Matrix<Scalar, 3, 3>& correlation,
                             AutoCalibrationQuality<Scalar>& quality, Quaternion<Scalar>& world_q_earth,
                             Quaternion<Scalar>& sensor_q_bone) {
  const std::size_t n = samples.weight.size();
  sensor_q_bone = nearest_rotation(correlation);

  // Step 2: X_i = A_i Y^-1 B_i^-1, averaged.
  std::vector<Quaternion<Scalar>> world_q_earth_samples(n);
  for (std::size_t i = 0; i < n; ++i)
    world_q_earth_samples[i] =
        samples.world_q_bone[i] * sensor_q_bone.conjugate() * samples.earth_q_sensor[i].conjugate();
  const auto average = average_orientations(world_q_earth_samples, samples.weight);
  PRESENTPOSTURES_ASSERT(average.has_value(), "auto_calibrate: inputs were checked");
  world_q_earth = average->mean;
  quality.initial = residual_of<Scalar>(samples, world_q_earth, sensor_q_bone, nullptr);

  // Step 3: Gauss-Newton, residual e_i = log(A_i^-1 X B_i Y), J_i = [R(A_i)^T, I]: the normal
  // matrix is [sum w I, sum w R(A_i); sum w R(A_i)^T, sum w I].
  const auto cost_of = [&](const Quaternion<Scalar>& x, const Quaternion<Scalar>& y) {
    Scalar cost = 0;
    for (std::size_t i = 0; i < n; ++i)
      cost += samples.weight[i] * rotation_vector(Quaternion<Scalar>(samples.world_q_bone[i].conjugate() * x *
                                                                     samples.earth_q_sensor[i] * y))
                                      .squaredNorm();
    return cost;
  };
  Scalar cost = cost_of(world_q_earth, sensor_q_bone);
  for (std::size_t iteration = 0; iteration < options.max_iterations; ++iteration) {
    Eigen::Matrix<Scalar, 6, 6> normal = Eigen::Matrix<Scalar, 6, 6>::Zero();
    Eigen::Matrix<Scalar, 6, 1> gradient = Eigen::Matrix<Scalar, 6, 1>::Zero();
    for (std::size_t i = 0; i < n; ++i) {
      const Scalar w = samples.weight[i];
      const Matrix3<Scalar> world_r_bone = samples.world_q_bone[i].toRotationMatrix();
      const Vector3<Scalar> e = rotation_vector(Quaternion<Scalar>(
          samples.world_q_bone[i].conjugate() * world_q_earth * samples.earth_q_sensor[i] * sensor_q_bone));
      const Vector3<Scalar> rotated_e = times(world_r_bone, e);
      for (int k = 0; k < 3; ++k) {
        normal(k, k) += w;
        normal(k + 3, k + 3) += w;
        for (int j = 0; j < 3; ++j) normal(k, j + 3) += w * world_r_bone(k, j);
        gradient(k) += w * rotated_e(k);
        gradient(k + 3) += w * e(k);
      }
    }
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 3; ++j) normal(j + 3, k) = normal(k, j + 3);
    const auto solved = solve_positive_definite<Scalar, 6>(normal, gradient);
    if (!solved) break;
    const Eigen::Matrix<Scalar, 6, 1> step = -*solved;
    const Quaternion<Scalar> next_x =
        Quaternion<Scalar>(rotation_from_vector<Scalar>(part3(step, 0)) * world_q_earth).normalized();
    const Quaternion<Scalar> next_y =
        Quaternion<Scalar>(sensor_q_bone * rotation_from_vector<Scalar>(part3(step, 3))).normalized();
    const Scalar next_cost = cost_of(next_x, next_y);
    if (!(next_cost <= cost)) break;
    world_q_earth = next_x;
    sensor_q_bone = next_y;
    cost = next_cost;
    ++quality.iterations;
    if (vector_norm(step) < options.step_tolerance) break;
  }
}

/// Axis mode: fit d_i = R(X) R(B_i) u (d_i the reference bone axis in the
/// world, u the bone axis in the sensor frame) in chordal least squares by
/// alternating Wahba solves for X and closed-form updates of u from the six
/// starts u = +-x, +-y, +-z, then Gauss-Newton on (X, u) from the best.
/// The twist of Y about the axis, which the directions cannot tell, is taken
/// from the reference orientations (Markley average of B_i^-1 X^-1 A_i,
/// then turned so that Y maps the axis exactly onto u).
template <class Scalar>
void solve_bone_axis(const AutoCalibrationSamples<Scalar>& samples,
                     const AutoCalibrationOptions<Scalar>& options, const Vector3<Scalar>& axis,
                     AutoCalibrationQuality<Scalar>& quality, Quaternion<Scalar>& world_q_earth,
                     Quaternion<Scalar>& sensor_q_bone) {
  using Matrix3 = detail::Matrix3<Scalar>;
  const std::size_t n = samples.weight.size();
  std::vector<Vector3<Scalar>> world_axis(n);
  std::vector<Matrix3> earth_r_sensor(n);
  for (std::size_t i = 0; i < n; ++i) {
    world_axis[i] = samples.world_q_bone[i] * axis;
    earth_r_sensor[i] = samples.earth_q_sensor[i].toRotationMatrix();
  }
  const auto cost_of = [&](const Matrix3& world_r_earth, const Vector3<Scalar>& sensor_axis) {
    Scalar cost = 0;
    for (std::size_t i = 0; i < n; ++i)
      cost += samples.weight[i] *
              squared_distance(world_axis[i], times(times(world_r_earth, earth_r_sensor[i]), sensor_axis));
    return cost;
  };

  Scalar best_cost = std::numeric_limits<Scalar>::infinity();
  Matrix3 world_r_earth = Matrix3::Identity();
  Vector3<Scalar> sensor_axis = Vector3<Scalar>::UnitY();
  for (int start = 0; start < 6; ++start) {
    Vector3<Scalar> u = Vector3<Scalar>::Zero();
    u(start / 2) = start % 2 == 0 ? Scalar(1) : Scalar(-1);
    Matrix3 x = Matrix3::Identity();
    for (std::size_t iteration = 0; iteration < options.max_iterations; ++iteration) {
      Matrix3 correlation = Matrix3::Zero();
      for (std::size_t i = 0; i < n; ++i)
        add_outer(correlation, samples.weight[i], world_axis[i], times(earth_r_sensor[i], u));
      x = nearest_rotation(correlation).toRotationMatrix();
      Vector3<Scalar> sum = Vector3<Scalar>::Zero();
      for (std::size_t i = 0; i < n; ++i) {
        const Vector3<Scalar> sensor_side =
            transpose_times(earth_r_sensor[i], transpose_times(x, world_axis[i]));
        for (int k = 0; k < 3; ++k) sum(k) += samples.weight[i] * sensor_side(k);
      }
      if (!(sum.norm() > Scalar(0))) break;
      const Vector3<Scalar> next = sum.normalized();
      const Scalar change = std::sqrt(squared_distance(next, u));
      u = next;
      if (change < options.step_tolerance) break;
    }
    const Scalar cost = cost_of(x, u);
    if (cost < best_cost) {
      best_cost = cost;
      world_r_earth = x;
      sensor_axis = u;
    }
  }
  world_q_earth = Quaternion<Scalar>(world_r_earth).normalized();
  const auto bone_from = [&](const Quaternion<Scalar>& x, const Vector3<Scalar>& u) {
    std::vector<Quaternion<Scalar>> sensor_q_bone_samples(n);
    for (std::size_t i = 0; i < n; ++i)
      sensor_q_bone_samples[i] =
          samples.earth_q_sensor[i].conjugate() * x.conjugate() * samples.world_q_bone[i];
    const auto average = average_orientations(sensor_q_bone_samples, samples.weight);
    PRESENTPOSTURES_ASSERT(average.has_value(), "auto_calibrate: inputs were checked");
    return Quaternion<Scalar>(rotation_between(average->mean * axis, u) * average->mean).normalized();
  };
  quality.initial = residual_of<Scalar>(samples, world_q_earth, bone_from(world_q_earth, sensor_axis), &axis);

  // Gauss-Newton on r_i = d_i - R(X) R(B_i) u: X <- exp(dx) X, u <- exp(T dt) u, T spanning u's tangent
  // plane.
  for (std::size_t iteration = 0; iteration < options.max_iterations; ++iteration) {
    const Vector3<Scalar> tangent0 = sensor_axis.unitOrthogonal();
    const Vector3<Scalar> tangent1 = sensor_axis.cross(tangent0);
    const Matrix3 skew_axis = skew(sensor_axis);
    Eigen::Matrix<Scalar, 5, 5> normal = Eigen::Matrix<Scalar, 5, 5>::Zero();
    Eigen::Matrix<Scalar, 5, 1> gradient = Eigen::Matrix<Scalar, 5, 1>::Zero();
    for (std::size_t i = 0; i < n; ++i) {
      const Matrix3 world_r_sensor = times(world_r_earth, earth_r_sensor[i]);
      const Vector3<Scalar> predicted = times(world_r_sensor, sensor_axis);
      const Matrix3 left = skew(predicted);
      const Matrix3 turn = times(world_r_sensor, skew_axis);
      const Vector3<Scalar> right0 = times(turn, tangent0);
      const Vector3<Scalar> right1 = times(turn, tangent1);
      Eigen::Matrix<Scalar, 3, 5> jacobian;
      for (int k = 0; k < 3; ++k) {
        for (int j = 0; j < 3; ++j) jacobian(k, j) = left(k, j);
        jacobian(k, 3) = right0(k);
        jacobian(k, 4) = right1(k);
      }
      const Vector3<Scalar> r = world_axis[i] - predicted;
      add_normal_equations<Scalar, 5>(normal, gradient, samples.weight[i], jacobian, r);
    }
    const auto solved = solve_positive_definite<Scalar, 5>(normal, gradient);
    if (!solved) break;
    const Eigen::Matrix<Scalar, 5, 1> step = -*solved;
    const Matrix3 next_x =
        times(rotation_from_vector<Scalar>(part3(step, 0)).toRotationMatrix(), world_r_earth);
    Vector3<Scalar> tangent_step;
    for (int k = 0; k < 3; ++k) tangent_step(k) = tangent0(k) * step(3) + tangent1(k) * step(4);
    const Vector3<Scalar> next_u = (rotation_from_vector<Scalar>(tangent_step) * sensor_axis).normalized();
    const Scalar next_cost = cost_of(next_x, next_u);
    if (!(next_cost <= best_cost)) break;
    world_r_earth = next_x;
    sensor_axis = next_u;
    best_cost = next_cost;
    ++quality.iterations;
    if (vector_norm(step) < options.step_tolerance) break;
  }
  world_q_earth = Quaternion<Scalar>(world_r_earth).normalized();
  sensor_q_bone = bone_from(world_q_earth, sensor_axis);
}

/// One complete solve on the given samples: the refusal checks, then the
/// whole-orientation or the axis mode; fills estimate.
template <class Scalar>
void solve_auto_calibration(const AutoCalibrationSamples<Scalar>& samples,
                            const AutoCalibrationOptions<Scalar>& options,
                            AutoCalibrationEstimate<Scalar>& estimate) {
  using Matrix3 = detail::Matrix3<Scalar>;
  auto& quality = estimate.quality;
  const std::size_t n = samples.weight.size();
  quality.used_count = n;
  quality.iterations = 0;
  const std::size_t needed = std::max<std::size_t>(options.min_samples, 3);
  if (n < needed) {
    estimate.refusal =
        "too few samples: " + std::to_string(n) + " with positive weight, need " + std::to_string(needed);
    estimate.reason = AutoCalibrationRefusal::too_few_samples;
    return;
  }

  // Step 1: pair features over at most max_pair_samples evenly spaced samples.
  const std::size_t m = std::min(n, std::max<std::size_t>(options.max_pair_samples, 2));
  std::vector<std::size_t> pick(m);
  for (std::size_t k = 0; k < m; ++k) pick[k] = m == n ? k : k * (n - 1) / (m - 1);
  Matrix3 scatter = Matrix3::Zero();
  Matrix3 correlation = Matrix3::Zero();
  Scalar motion = 0;
  std::size_t pairs = 0;
  for (std::size_t a = 0; a < m; ++a) {
    const std::size_t i = pick[a];
    const Quaternion<Scalar> sensor_inverse = samples.earth_q_sensor[i].conjugate();
    const Quaternion<Scalar> bone_inverse = samples.world_q_bone[i].conjugate();
    for (std::size_t b = a + 1; b < m; ++b) {
      const std::size_t j = pick[b];
      const Quaternion<Scalar> sensor_motion = sensor_inverse * samples.earth_q_sensor[j];
      const Quaternion<Scalar> bone_motion = bone_inverse * samples.world_q_bone[j];
      // Inverse-variance weight of a difference of two samples.
      const Scalar weight = samples.weight[i] * samples.weight[j] / (samples.weight[i] + samples.weight[j]);
      const Vector3<Scalar> f_sensor = motion_feature(sensor_motion);
      add_outer(scatter, weight, f_sensor, f_sensor);
      add_outer(correlation, weight, f_sensor, motion_feature(bone_motion));
      motion = std::max(motion, rotation_angle(sensor_motion));
      ++pairs;
    }
  }
  quality.pair_count = pairs;
  quality.motion_rad = motion;
  // detail::symmetric_eigen, not Eigen's solver, for compile time (detail/symmetric_eigen.hpp).
  const auto axes = symmetric_eigen<Scalar, 3>(scatter);  // ascending
  const Scalar largest = axes.values(2);
  const Scalar second = std::max(axes.values(1), Scalar(0));
  quality.axis_spread = largest > Scalar(0) ? std::sqrt(second / largest) : Scalar(0);
  if (!(motion >= options.min_motion_rad)) {
    estimate.refusal = "too little motion: the watch turned at most " + std::to_string(degrees(motion)) +
                       " deg between two samples, need " + std::to_string(degrees(options.min_motion_rad)) +
                       " deg";
    estimate.reason = AutoCalibrationRefusal::too_little_motion;
    return;
  }
  if (!(quality.axis_spread >= options.min_axis_spread)) {
    estimate.refusal = "degenerate motion: the watch turned about a single axis (axis spread " +
                       std::to_string(quality.axis_spread) + " < " + std::to_string(options.min_axis_spread) +
                       "); turn the forearm about a second axis";
    estimate.reason = AutoCalibrationRefusal::single_axis_motion;
    return;
  }

  Quaternion<Scalar> world_q_earth, sensor_q_bone;
  if (options.reference_axis) {
    const Vector3<Scalar> axis = options.reference_axis->normalized();
    solve_bone_axis(samples, options, axis, quality, world_q_earth, sensor_q_bone);
    quality.residual = residual_of<Scalar>(samples, world_q_earth, sensor_q_bone, &axis);
  } else {
    solve_whole_orientation(samples, options, correlation, quality, world_q_earth, sensor_q_bone);
    quality.residual = residual_of<Scalar>(samples, world_q_earth, sensor_q_bone, nullptr);
  }
  estimate.sensor = CalibratedSensor<Scalar>(positive_w(world_q_earth), positive_w(sensor_q_bone));
  estimate.refusal.clear();
  estimate.reason = AutoCalibrationRefusal::none;
}

}  // namespace detail

/// Residual of a calibrated sensor against reference bone orientations:
/// angles between sensor.world_q_bone(earth_q_sensor_i) and world_q_bone_i
/// over the samples with positive weight (weights: empty range for equal
/// weights), or with a reference_axis (axis mode) the angles between the
/// predicted and the reference directions of that bone-frame axis. nullopt
/// when a weight is negative or not finite, or a used quaternion is zero or
/// not finite. Ranges must have equal lengths.
template <class ReferenceRange, class SensorRange, class WeightRange, class Scalar>
std::optional<CalibrationResidual<Scalar>> calibration_residual(
    const CalibratedSensor<Scalar>& sensor, const ReferenceRange& world_q_bone,
    const SensorRange& earth_q_sensor, const WeightRange& weights,
    const std::optional<Eigen::Matrix<Scalar, 3, 1>>& reference_axis = std::nullopt) {
  detail::AutoCalibrationSamples<Scalar> samples;
  std::size_t given = 0;
  AutoCalibrationRefusal reason{};
  if (!detail::collect_samples<Scalar>(world_q_bone, earth_q_sensor, weights, samples, given, reason).empty())
    return std::nullopt;
  if (!reference_axis)
    return detail::residual_of<Scalar>(samples, sensor.world_q_earth(), sensor.sensor_q_bone(), nullptr);
  const detail::Vector3<Scalar> axis = reference_axis->normalized();
  return detail::residual_of<Scalar>(samples, sensor.world_q_earth(), sensor.sensor_q_bone(), &axis);
}

/// calibration_residual of whole orientations with equal weights.
template <class ReferenceRange, class SensorRange, class Scalar>
std::optional<CalibrationResidual<Scalar>> calibration_residual(const CalibratedSensor<Scalar>& sensor,
                                                                const ReferenceRange& world_q_bone,
                                                                const SensorRange& earth_q_sensor) {
  return calibration_residual(sensor, world_q_bone, earth_q_sensor, std::vector<Scalar>{});
}

/// Solves eq. (1) for world_q_earth and sensor_q_bone from simultaneous
/// reference bone orientations world_q_bone_i (e.g. the Kinect forearm) and
/// watch readings earth_q_sensor_i (see the header comment for the method).
///
/// `world_q_bone` and `earth_q_sensor` are ranges of Quaternion<Scalar> of
/// equal length (precondition), either sign, normalised here. `weights` is a
/// range of non-negative weights of the same length, or empty for equal
/// weights; a weight is an inverse variance of the sample's angle error, and
/// 0 drops the sample entirely (use it for Kinect frames whose joints are
/// not Tracked; such samples may even hold zero quaternions).
///
/// Refused, with a reason: a negative or non-finite weight, a zero or
/// non-finite quaternion in a used sample, fewer than options.min_samples
/// used samples, too little motion, degenerate (single-axis) motion.
/// Precondition: options.reference_axis, if set, is finite and non-zero.
/// The Scalar is the reference's; `auto_calibrate(a, b, weights, {})` uses the defaults.
template <class ReferenceRange, class SensorRange, class WeightRange,
          class Scalar = detail::range_scalar_t<ReferenceRange>>
AutoCalibrationEstimate<Scalar> auto_calibrate(
    const ReferenceRange& world_q_bone, const SensorRange& earth_q_sensor, const WeightRange& weights,
    const AutoCalibrationOptions<detail::type_identity_t<Scalar>>& options) {
  AutoCalibrationEstimate<Scalar> estimate;
  detail::AutoCalibrationSamples<Scalar> samples;
  estimate.refusal = detail::collect_samples<Scalar>(world_q_bone, earth_q_sensor, weights, samples,
                                                     estimate.quality.sample_count, estimate.reason);
  if (!estimate.refusal.empty()) return estimate;
  PRESENTPOSTURES_ASSERT(!options.reference_axis || (options.reference_axis->allFinite() &&
                                                     options.reference_axis->norm() > Scalar(0)),
                         "auto_calibrate: reference_axis must be finite and non-zero");
  detail::solve_auto_calibration(samples, options, estimate);
  if (!(options.outlier_threshold_rad < std::numeric_limits<Scalar>::infinity())) return estimate;

  // Each round classifies every sample against the latest fit, so a sample
  // dropped while outliers still pulled the fit can come back.
  std::vector<bool> kept(samples.weight.size(), true);
  const detail::Vector3<Scalar> axis = options.reference_axis
                                           ? detail::Vector3<Scalar>(options.reference_axis->normalized())
                                           : detail::Vector3<Scalar>::UnitY();
  for (std::size_t round = 0; round < options.max_outlier_rounds && estimate.sensor; ++round) {
    std::vector<Scalar> angles;
    detail::residual_of<Scalar>(samples, estimate.sensor->world_q_earth(), estimate.sensor->sensor_q_bone(),
                                options.reference_axis ? &axis : nullptr, &angles);
    std::vector<bool> inlier(angles.size());
    detail::AutoCalibrationSamples<Scalar> inliers;
    for (std::size_t i = 0; i < angles.size(); ++i) {
      inlier[i] = angles[i] <= options.outlier_threshold_rad;
      if (!inlier[i]) continue;
      inliers.world_q_bone.push_back(samples.world_q_bone[i]);
      inliers.earth_q_sensor.push_back(samples.earth_q_sensor[i]);
      inliers.weight.push_back(samples.weight[i]);
    }
    if (inlier == kept) break;
    kept = inlier;
    estimate.sensor.reset();
    estimate.quality.outlier_count = samples.weight.size() - inliers.weight.size();
    detail::solve_auto_calibration(inliers, options, estimate);
  }
  return estimate;
}

/// auto_calibrate with equal weights.
template <class ReferenceRange, class SensorRange, class Scalar = detail::range_scalar_t<ReferenceRange>>
AutoCalibrationEstimate<Scalar> auto_calibrate(
    const ReferenceRange& world_q_bone, const SensorRange& earth_q_sensor,
    const AutoCalibrationOptions<detail::type_identity_t<Scalar>>& options = {}) {
  return auto_calibrate<ReferenceRange, SensorRange, std::vector<Scalar>, Scalar>(
      world_q_bone, earth_q_sensor, std::vector<Scalar>{}, options);
}

using AutoCalibrationOptionsd = AutoCalibrationOptions<double>;
using AutoCalibrationOptionsf = AutoCalibrationOptions<float>;
using AutoCalibrationEstimated = AutoCalibrationEstimate<double>;
using AutoCalibrationEstimatef = AutoCalibrationEstimate<float>;
using CalibrationResiduald = CalibrationResidual<double>;
using CalibrationResidualf = CalibrationResidual<float>;
using AutoCalibrationQualityd = AutoCalibrationQuality<double>;
using AutoCalibrationQualityf = AutoCalibrationQuality<float>;

}  // namespace presentpostures
