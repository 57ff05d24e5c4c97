#pragma once

/// IMU calibration, paper eqs. (1) and (2).
///
/// Frames (variable names say which frame maps to which):
/// - sensor: the IMU's body axes.
/// - earth:  the frame the IMU reports its orientation in (AHRS, Android's
///           east-north-up, ...). The IMU reports earth_q_sensor.
/// - world:  the working frame, OpenGL style: +x right, +y up, +z towards
///           the viewer (out of the screen / board).
/// - bone:   the bone's local frame of the body model.
///
/// The paper's names map onto these as
///   q_sensor            = earth_q_sensor
///   q_coordinate_offset = world_q_earth
///   q_bone_offset       = sensor_q_bone
///   q_bone,def          = world_q_bone_default
///   q_bone,global       = world_q_bone
/// so eq. (1) is the frame chain world_q_bone = world_q_earth * earth_q_sensor * sensor_q_bone.

#include <cstddef>
#include <presentpostures/quaternion.hpp>
#include <string>
#include <vector>

namespace presentpostures {

namespace detail {
template <class Scalar>
constexpr Scalar pi() {
  return Scalar(3.141592653589793238462643383279502884L);
}
template <class Scalar>
constexpr Scalar degrees(Scalar radians) {
  return radians * Scalar(180) / pi<Scalar>();
}
}  // namespace detail

/// world_q_sensor while the user holds the sensor in the alignment pose.
/// The paper's pose: sensor +x along the screen's +x, sensor +z up, sensor +y
/// to the front (into the screen, i.e. world -z). In the OpenGL world frame
/// that is a rotation of -90 degrees about x. Watches with other axes, or a
/// different working frame, pass their own rotation instead; the identity
/// reproduces the paper's eq. literally (q_coordinate_offset = q_sensor^-1,
/// the working frame being the sensor's own axes at alignment).
template <class Scalar>
Quaternion<Scalar> paper_alignment_pose() {
  return Quaternion<Scalar>(
      Eigen::AngleAxis<Scalar>(-detail::pi<Scalar>() / Scalar(2), Eigen::Matrix<Scalar, 3, 1>::UnitX()));
}

/// Eq. (1): world_q_bone = world_q_earth * earth_q_sensor * sensor_q_bone.
template <class D1, class D2, class D3>
Quaternion<typename D1::Scalar> bone_orientation(const Eigen::QuaternionBase<D1>& world_q_earth,
                                                 const Eigen::QuaternionBase<D2>& earth_q_sensor,
                                                 const Eigen::QuaternionBase<D3>& sensor_q_bone) {
  return Quaternion<typename D1::Scalar>(world_q_earth * earth_q_sensor * sensor_q_bone);
}

/// The coordinate offset from one sample taken in the alignment pose:
/// world_q_earth = world_q_sensor_aligned * earth_q_sensor^-1. With
/// world_q_sensor_aligned = identity this is the paper's q_sensor^-1.
/// Inputs must be unit quaternions.
template <class D1, class D2>
Quaternion<typename D1::Scalar> coordinate_offset(const Eigen::QuaternionBase<D1>& earth_q_sensor_aligned,
                                                  const Eigen::QuaternionBase<D2>& world_q_sensor_aligned) {
  return Quaternion<typename D1::Scalar>(world_q_sensor_aligned * earth_q_sensor_aligned.conjugate());
}

/// Eq. (2): the bone offset from one sample taken in the default pose,
/// sensor_q_bone = (world_q_bone_default^-1 * world_q_earth * earth_q_sensor)^-1.
/// Inputs must be unit quaternions.
template <class D1, class D2, class D3>
Quaternion<typename D1::Scalar> bone_offset(const Eigen::QuaternionBase<D1>& world_q_earth,
                                            const Eigen::QuaternionBase<D2>& earth_q_sensor_default,
                                            const Eigen::QuaternionBase<D3>& world_q_bone_default) {
  return Quaternion<typename D1::Scalar>(
      (world_q_bone_default.conjugate() * world_q_earth * earth_q_sensor_default).conjugate());
}

/// Options of the windowed calibration steps.
template <class Scalar>
struct CalibrationOptions {
  /// A window whose samples lie further than this from their mean (degrees,
  /// largest single sample) is refused: the user moved. Default 2 degrees.
  Scalar max_spread_deg = Scalar(2);
  /// world_q_sensor in the alignment pose; default: the paper's pose.
  Quaternion<Scalar> world_q_sensor_aligned = paper_alignment_pose<Scalar>();
};

/// How good a calibration window was.
template <class Scalar>
struct WindowQuality {
  std::size_t sample_count = 0;
  Scalar max_spread_deg = 0;  ///< largest angle from a sample to the window mean
  Scalar rms_spread_deg = 0;  ///< RMS angle from the samples to the window mean
};

/// Why a calibration step was refused.
enum class CalibrationRefusal : std::uint8_t {
  none,
  no_usable_samples,  ///< the window is empty or holds a zero, NaN or infinite quaternion
  moved,              ///< the samples spread more than CalibrationOptions::max_spread_deg
};

inline const char* to_string(CalibrationRefusal reason) {
  switch (reason) {
    case CalibrationRefusal::none: return "none";
    case CalibrationRefusal::no_usable_samples: return "no usable samples";
    case CalibrationRefusal::moved: return "the sensor moved during the window";
  }
  return "unknown";
}

/// The result of one calibration step: the offset, or the reason it was refused.
template <class Scalar>
struct OffsetEstimate {
  std::optional<Quaternion<Scalar>> offset;  ///< unit, w >= 0; empty when refused
  WindowQuality<Scalar> quality;
  std::string refusal;  ///< why offset is empty, for people; empty when it is not
  CalibrationRefusal reason = CalibrationRefusal::none;  ///< why offset is empty, for code

  explicit operator bool() const { return offset.has_value(); }
};

namespace detail {
/// The window mean, or a refusal naming why there is none.
template <class QuaternionRange, class Scalar>
OffsetEstimate<Scalar> window_mean(const QuaternionRange& earth_q_sensor_window,
                                   const CalibrationOptions<Scalar>& options, const char* step) {
  OffsetEstimate<Scalar> estimate;
  const auto average = average_orientations(earth_q_sensor_window);
  if (!average) {
    estimate.refusal =
        std::string(step) + ": the window is empty or holds a zero, NaN or infinite quaternion";
    estimate.reason = CalibrationRefusal::no_usable_samples;
    return estimate;
  }
  estimate.quality.sample_count = average->sample_count;
  estimate.quality.max_spread_deg = degrees(average->max_spread_rad);
  estimate.quality.rms_spread_deg = degrees(average->rms_spread_rad);
  if (!(estimate.quality.max_spread_deg <= options.max_spread_deg)) {
    estimate.refusal = std::string(step) + ": the sensor moved during the window (spread " +
                       std::to_string(estimate.quality.max_spread_deg) + " deg > limit " +
                       std::to_string(options.max_spread_deg) + " deg)";
    estimate.reason = CalibrationRefusal::moved;
    return estimate;
  }
  estimate.offset = average->mean;
  return estimate;
}

template <class Scalar>
Quaternion<Scalar> positive_w(const Quaternion<Scalar>& q) {
  return q.w() < Scalar(0) ? Quaternion<Scalar>(-q.coeffs()) : q;
}
}  // namespace detail

/// Coordinate offset world_q_earth from a window of earth_q_sensor samples
/// recorded in the alignment pose (one sample is the paper's method). The
/// window is averaged (Markley) and refused if it spread more than
/// options.max_spread_deg.
/// The Scalar is the window's; `estimate_coordinate_offset(window, {})` uses the defaults.
template <class QuaternionRange, class Scalar = detail::range_scalar_t<QuaternionRange>>
OffsetEstimate<Scalar> estimate_coordinate_offset(
    const QuaternionRange& earth_q_sensor_window,
    const CalibrationOptions<detail::type_identity_t<Scalar>>& options = {}) {
  OffsetEstimate<Scalar> estimate = detail::window_mean(earth_q_sensor_window, options, "alignment pose");
  if (estimate.offset)
    estimate.offset = detail::positive_w(coordinate_offset(*estimate.offset, options.world_q_sensor_aligned));
  return estimate;
}

/// Bone offset sensor_q_bone (eq. 2) from a window of earth_q_sensor
/// samples recorded while the body holds the skeleton's default pose.
template <class QuaternionRange, class Scalar>
OffsetEstimate<Scalar> estimate_bone_offset(
    const Quaternion<Scalar>& world_q_earth, const QuaternionRange& earth_q_sensor_window,
    const Quaternion<Scalar>& world_q_bone_default,
    const CalibrationOptions<detail::type_identity_t<Scalar>>& options = {}) {
  OffsetEstimate<Scalar> estimate = detail::window_mean(earth_q_sensor_window, options, "default pose");
  if (estimate.offset)
    estimate.offset = detail::positive_w(bone_offset(world_q_earth, *estimate.offset, world_q_bone_default));
  return estimate;
}

/// A sensor with both offsets known: applies eq. (1) to its samples.
/// A value type; copying it is cheap and it holds no references.
template <class Scalar>
class CalibratedSensor {
 public:
  CalibratedSensor(const Quaternion<Scalar>& world_q_earth, const Quaternion<Scalar>& sensor_q_bone)
      : world_q_earth_(world_q_earth.normalized()), sensor_q_bone_(sensor_q_bone.normalized()) {}

  const Quaternion<Scalar>& world_q_earth() const { return world_q_earth_; }
  const Quaternion<Scalar>& sensor_q_bone() const { return sensor_q_bone_; }

  /// Eq. (1) for one unit sample.
  template <class Derived>
  Quaternion<Scalar> world_q_bone(const Eigen::QuaternionBase<Derived>& earth_q_sensor) const {
    return bone_orientation(world_q_earth_, earth_q_sensor, sensor_q_bone_);
  }

  /// Eq. (1) over a stream; each output is put on the previous output's
  /// hemisphere so the stream stays continuous.
  template <class QuaternionRange>
  std::vector<Quaternion<Scalar>> world_q_bone_stream(const QuaternionRange& earth_q_sensor_stream) const {
    std::vector<Quaternion<Scalar>> out;
    for (const auto& earth_q_sensor : earth_q_sensor_stream) {
      Quaternion<Scalar> world_q_bone_now = world_q_bone(earth_q_sensor);
      if (!out.empty()) world_q_bone_now = aligned_to(world_q_bone_now, out.back());
      out.push_back(world_q_bone_now);
    }
    return out;
  }

 private:
  Quaternion<Scalar> world_q_earth_;
  Quaternion<Scalar> sensor_q_bone_;
};

using CalibratedSensord = CalibratedSensor<double>;
using CalibratedSensorf = CalibratedSensor<float>;
using CalibrationOptionsd = CalibrationOptions<double>;
using CalibrationOptionsf = CalibrationOptions<float>;
using WindowQualityd = WindowQuality<double>;
using WindowQualityf = WindowQuality<float>;
using OffsetEstimated = OffsetEstimate<double>;
using OffsetEstimatef = OffsetEstimate<float>;

}  // namespace presentpostures
