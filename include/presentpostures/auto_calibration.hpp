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
///    min sum w_ij |f_sensor,ij - R f_bone,ij|^2 in closed form by the SVD
///    of H = sum w_ij f_sensor f_bone^T (Markley 1988; Horn 1987), with
///    det(R) = +1 enforced.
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

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <iterator>
#include <limits>
#include <optional>
#include <presentpostures/calibration.hpp>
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

/// The rotation R maximising trace(R^T H) (Wahba's problem by SVD, det +1).
template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> nearest_rotation(const Eigen::Matrix<Scalar, 3, 3>& correlation) {
  const Eigen::JacobiSVD<Eigen::Matrix<Scalar, 3, 3>> svd(correlation,
                                                          Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix<Scalar, 3, 3> reflection = Eigen::Matrix<Scalar, 3, 3>::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < Scalar(0)) reflection(2, 2) = Scalar(-1);
  return svd.matrixU() * reflection * svd.matrixV().transpose();
}

template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> skew(const Vector3<Scalar>& v) {
  Eigen::Matrix<Scalar, 3, 3> m;
  m << Scalar(0), -v.z(), v.y(), v.z(), Scalar(0), -v.x(), -v.y(), v.x(), Scalar(0);
  return m;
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
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  const std::size_t n = samples.weight.size();
  sensor_q_bone = Quaternion<Scalar>(nearest_rotation(correlation)).normalized();

  // Step 2: X_i = A_i Y^-1 B_i^-1, averaged.
  std::vector<Quaternion<Scalar>> world_q_earth_samples(n);
  for (std::size_t i = 0; i < n; ++i)
    world_q_earth_samples[i] =
        samples.world_q_bone[i] * sensor_q_bone.conjugate() * samples.earth_q_sensor[i].conjugate();
  const auto average = average_orientations(world_q_earth_samples, samples.weight);
  PRESENTPOSTURES_ASSERT(average.has_value(), "auto_calibrate: inputs were checked");
  world_q_earth = average->mean;
  quality.initial = residual_of<Scalar>(samples, world_q_earth, sensor_q_bone, nullptr);

  // Step 3: Gauss-Newton, residual e_i = log(A_i^-1 X B_i Y), J_i = [R(A_i)^T, I].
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
      const Matrix3 world_r_bone = samples.world_q_bone[i].toRotationMatrix();
      const Vector3<Scalar> e = rotation_vector(Quaternion<Scalar>(
          samples.world_q_bone[i].conjugate() * world_q_earth * samples.earth_q_sensor[i] * sensor_q_bone));
      normal.template topLeftCorner<3, 3>().diagonal().array() += w;
      normal.template topRightCorner<3, 3>() += w * world_r_bone;
      normal.template bottomRightCorner<3, 3>().diagonal().array() += w;
      gradient.template head<3>() += w * (world_r_bone * e);
      gradient.template tail<3>() += w * e;
    }
    normal.template bottomLeftCorner<3, 3>() = normal.template topRightCorner<3, 3>().transpose();
    const auto solved = solve_positive_definite<Scalar, 6>(normal, gradient);
    if (!solved) break;
    const Eigen::Matrix<Scalar, 6, 1> step = -*solved;
    const Quaternion<Scalar> next_x =
        Quaternion<Scalar>(rotation_from_vector<Scalar>(step.template head<3>()) * world_q_earth)
            .normalized();
    const Quaternion<Scalar> next_y =
        Quaternion<Scalar>(sensor_q_bone * rotation_from_vector<Scalar>(step.template tail<3>()))
            .normalized();
    const Scalar next_cost = cost_of(next_x, next_y);
    if (!(next_cost <= cost)) break;
    world_q_earth = next_x;
    sensor_q_bone = next_y;
    cost = next_cost;
    ++quality.iterations;
    if (step.norm() < options.step_tolerance) break;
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
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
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
      cost +=
          samples.weight[i] * (world_axis[i] - world_r_earth * earth_r_sensor[i] * sensor_axis).squaredNorm();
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
        correlation.noalias() += samples.weight[i] * world_axis[i] * (earth_r_sensor[i] * u).transpose();
      x = nearest_rotation(correlation);
      Vector3<Scalar> sum = Vector3<Scalar>::Zero();
      for (std::size_t i = 0; i < n; ++i)
        sum.noalias() +=
            samples.weight[i] * (earth_r_sensor[i].transpose() * (x.transpose() * world_axis[i]));
      if (!(sum.norm() > Scalar(0))) break;
      const Vector3<Scalar> next = sum.normalized();
      const Scalar change = (next - u).norm();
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
    Eigen::Matrix<Scalar, 3, 2> tangent;
    tangent.col(0) = sensor_axis.unitOrthogonal();
    tangent.col(1) = sensor_axis.cross(tangent.col(0));
    Eigen::Matrix<Scalar, 5, 5> normal = Eigen::Matrix<Scalar, 5, 5>::Zero();
    Eigen::Matrix<Scalar, 5, 1> gradient = Eigen::Matrix<Scalar, 5, 1>::Zero();
    for (std::size_t i = 0; i < n; ++i) {
      const Matrix3 world_r_sensor = world_r_earth * earth_r_sensor[i];
      const Vector3<Scalar> predicted = world_r_sensor * sensor_axis;
      Eigen::Matrix<Scalar, 3, 5> jacobian;
      jacobian.template leftCols<3>() = skew(predicted);
      jacobian.template rightCols<2>() = world_r_sensor * skew(sensor_axis) * tangent;
      normal.noalias() += samples.weight[i] * jacobian.transpose() * jacobian;
      gradient.noalias() += samples.weight[i] * jacobian.transpose() * (world_axis[i] - predicted);
    }
    const auto solved = solve_positive_definite<Scalar, 5>(normal, gradient);
    if (!solved) break;
    const Eigen::Matrix<Scalar, 5, 1> step = -*solved;
    const Matrix3 next_x =
        rotation_from_vector<Scalar>(step.template head<3>()).toRotationMatrix() * world_r_earth;
    const Vector3<Scalar> next_u =
        (rotation_from_vector<Scalar>(tangent * step.template tail<2>()) * sensor_axis).normalized();
    const Scalar next_cost = cost_of(next_x, next_u);
    if (!(next_cost <= best_cost)) break;
    world_r_earth = next_x;
    sensor_axis = next_u;
    best_cost = next_cost;
    ++quality.iterations;
    if (step.norm() < options.step_tolerance) break;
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
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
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
      scatter.noalias() += weight * f_sensor * f_sensor.transpose();
      correlation.noalias() += weight * f_sensor * motion_feature(bone_motion).transpose();
      motion = std::max(motion, rotation_angle(sensor_motion));
      ++pairs;
    }
  }
  quality.pair_count = pairs;
  quality.motion_rad = motion;
  // Closed form (computeDirect): only the eigenvalues' ratio is needed, and the
  // iterative solver costs seconds of compile time per Scalar.
  Eigen::SelfAdjointEigenSolver<Matrix3> axes;
  axes.computeDirect(scatter, Eigen::EigenvaluesOnly);
  const Scalar largest = axes.eigenvalues()(2);
  const Scalar second = std::max(axes.eigenvalues()(1), Scalar(0));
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
