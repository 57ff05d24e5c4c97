#include <Eigen/SVD>
#include <catch2/catch.hpp>
#include <cmath>
#include <iostream>
#include <limits>
#include <presentpostures/auto_calibration.hpp>
#include <random>
#include <string>
#include <vector>

#include "test_data_support.hpp"

using namespace presentpostures;

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

Quaterniond random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  return Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
}

/// A rotation by a random vector with N(0, sigma^2) per axis (rad).
Quaterniond noise_rotation(std::mt19937_64& rng, double sigma) {
  std::normal_distribution<double> normal(0, sigma);
  return detail::rotation_from_vector<double>(Eigen::Vector3d(normal(rng), normal(rng), normal(rng)));
}

/// A synthetic window: random watch orientations B_i, reference
/// A_i = X B_i Y, optionally with angle noise on the reference.
struct Window {
  Quaterniond world_q_earth, sensor_q_bone;
  std::vector<Quaterniond> world_q_bone, earth_q_sensor;
};

Window random_window(std::mt19937_64& rng, std::size_t count, double noise_sigma = 0) {
  Window window{random_rotation(rng), random_rotation(rng), {}, {}};
  for (std::size_t i = 0; i < count; ++i) {
    const Quaterniond earth_q_sensor = random_rotation(rng);
    Quaterniond world_q_bone = window.world_q_earth * earth_q_sensor * window.sensor_q_bone;
    if (noise_sigma > 0) world_q_bone = world_q_bone * noise_rotation(rng, noise_sigma);
    window.earth_q_sensor.push_back(earth_q_sensor);
    window.world_q_bone.push_back(world_q_bone);
  }
  return window;
}

template <class Scalar>
std::vector<Quaternion<Scalar>> cast_all(const std::vector<Quaterniond>& in) {
  std::vector<Quaternion<Scalar>> out;
  for (const auto& q : in) out.push_back(q.cast<Scalar>());
  return out;
}

/// Sum of squared residual angles, computed independently of the library
/// (rotation matrices, angle from the trace).
double matrix_cost(const Window& window, const Quaterniond& world_q_earth, const Quaterniond& sensor_q_bone) {
  double cost = 0;
  for (std::size_t i = 0; i < window.world_q_bone.size(); ++i) {
    const Eigen::Matrix3d error =
        window.world_q_bone[i].toRotationMatrix().transpose() * world_q_earth.toRotationMatrix() *
        window.earth_q_sensor[i].toRotationMatrix() * sensor_q_bone.toRotationMatrix();
    const double angle = std::acos(std::clamp((error.trace() - 1) / 2, -1.0, 1.0));
    cost += angle * angle;
  }
  return cost;
}

// --- KERAAL recording (tests/data/README.md) ---------------------------------

struct Keraal {
  // Kinect: 25 joints x (x y z qw qx qy qz), scalar first (docs/skeleton-setups.md).
  std::vector<std::vector<double>> kinect = test::read_number_rows("keraal_G3_kinect_ELK_P1T1.txt", 25 * 7);
  // Vicon: 17 targets x (x y z then four quaternion numbers), mm, Z up.
  std::vector<std::vector<double>> vicon = test::read_number_rows("keraal_G3_vicon_ELK_P1T1.txt", 17 * 7);

  static constexpr int kWristLeft = 6;
  static constexpr int kLeftForearm = 1, kChest = 4, kLeftShoulder = 8;

  Quaterniond kinect_orientation(std::size_t frame, int joint) const {
    const double* c = &kinect[frame][static_cast<std::size_t>(joint) * 7 + 3];
    return from_wxyz(c[0], c[1], c[2], c[3]);
  }
  Quaterniond vicon_orientation(std::size_t frame, int target, bool scalar_last = true) const {
    const double* c = &vicon[frame][static_cast<std::size_t>(target) * 7 + 3];
    return scalar_last ? from_xyzw(c[0], c[1], c[2], c[3]) : from_wxyz(c[0], c[1], c[2], c[3]);
  }
  Eigen::Vector3d vicon_position(std::size_t frame, int target) const {
    const double* c = &vicon[frame][static_cast<std::size_t>(target) * 7];
    return {c[0], c[1], c[2]};
  }

  /// Kinect frame k paired with Vicon frame 2k + lag (Vicon runs at twice the rate).
  void pairs(long lag, std::vector<Quaterniond>& world_q_bone,
             std::vector<Quaterniond>& earth_q_sensor) const {
    world_q_bone.clear();
    earth_q_sensor.clear();
    for (std::size_t k = 0; k < kinect.size(); ++k) {
      const long frame = 2 * static_cast<long>(k) + lag;
      if (frame < 0 || frame >= static_cast<long>(vicon.size())) continue;
      world_q_bone.push_back(kinect_orientation(k, kWristLeft));
      earth_q_sensor.push_back(vicon_orientation(static_cast<std::size_t>(frame), kLeftForearm));
    }
  }
};

/// RMS angle (rad) by which one target's direction to another, seen in the
/// first target's frame, wanders over the recording: near 0 for targets on
/// one rigid segment when the quaternion order is right.
double local_direction_spread(const Keraal& data, int from, int to, bool scalar_last) {
  std::vector<Eigen::Vector3d> directions;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (std::size_t f = 0; f < data.vicon.size(); ++f) {
    const Eigen::Vector3d local = (data.vicon_orientation(f, from, scalar_last).normalized().conjugate() *
                                   (data.vicon_position(f, to) - data.vicon_position(f, from)))
                                      .normalized();
    directions.push_back(local);
    mean += local;
  }
  mean.normalize();
  double squared = 0;
  for (const auto& d : directions) squared += std::pow(detail::vector_angle<double>(d, mean), 2);
  return std::sqrt(squared / static_cast<double>(directions.size()));
}

}  // namespace

TEMPLATE_TEST_CASE("auto calibration recovers exact offsets without noise", "[auto_calibration]", float,
                   double) {
  using Scalar = TestType;
  // Measured worst errors over 200 windows: double 4e-16 rad (residual 9e-16),
  // float 2.1e-7 rad (residual 4e-7).
  const double bound = std::is_same_v<Scalar, float> ? 2e-6 : 1e-10;
  std::mt19937_64 rng(20261214);
  double worst = 0, worst_residual = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const Window window = random_window(rng, 20);
    const auto estimate =
        auto_calibrate(cast_all<Scalar>(window.world_q_bone), cast_all<Scalar>(window.earth_q_sensor),
                       AutoCalibrationOptions<Scalar>{});
    REQUIRE(estimate);
    CHECK(estimate.refusal.empty());
    CHECK(estimate.sensor->world_q_earth().w() >= 0);
    CHECK(estimate.sensor->sensor_q_bone().w() >= 0);
    worst = std::max(
        {worst,
         double(angular_distance(estimate.sensor->world_q_earth(), window.world_q_earth.cast<Scalar>())),
         double(angular_distance(estimate.sensor->sensor_q_bone(), window.sensor_q_bone.cast<Scalar>()))});
    worst_residual = std::max(worst_residual, double(estimate.quality.residual.max_rad));
  }
  std::cout << "exact offsets (" << (std::is_same_v<Scalar, float> ? "float" : "double")
            << "): worst offset error " << worst << " rad, worst residual " << worst_residual << " rad\n";
  CHECK(worst < bound);
  CHECK(worst_residual < bound);
}

TEST_CASE("auto calibration with reference noise: errors shrink like sigma / sqrt(n)", "[auto_calibration]") {
  // Reference angle noise: N(0, sigma^2) per axis, sigma = 1 degree (RMS angle
  // sqrt(3) sigma = 1.73 degrees). Each offset is fixed by n samples, so its
  // error is about sqrt(3) sigma / sqrt(n) per offset (more for X and Y
  // together, which share the information): for n = 100, 0.17 degrees
  // RMS. Measured over 100 windows: RMS error X 0.166, Y 0.163 degrees,
  // worst 0.40 degrees; the bounds below leave room for other seeds.
  std::mt19937_64 rng(7);
  const double sigma = 1 * kDeg;
  double squared_x = 0, squared_y = 0, worst = 0, rms_residual = 0;
  const int trials = 100;
  for (int trial = 0; trial < trials; ++trial) {
    const Window window = random_window(rng, 100, sigma);
    const auto estimate =
        auto_calibrate(window.world_q_bone, window.earth_q_sensor, AutoCalibrationOptionsd{});
    REQUIRE(estimate);
    const double error_x = angular_distance(estimate.sensor->world_q_earth(), window.world_q_earth);
    const double error_y = angular_distance(estimate.sensor->sensor_q_bone(), window.sensor_q_bone);
    squared_x += error_x * error_x;
    squared_y += error_y * error_y;
    worst = std::max({worst, error_x, error_y});
    rms_residual += estimate.quality.residual.rms_rad / trials;

    // Independent oracle: the estimate is the least-squares minimum, so no
    // nearby pair (nor the truth) has a lower cost, evaluated with matrices.
    if (trial < 10) {
      const double cost =
          matrix_cost(window, estimate.sensor->world_q_earth(), estimate.sensor->sensor_q_bone());
      CHECK(cost <= matrix_cost(window, window.world_q_earth, window.sensor_q_bone) + 1e-12);
      for (int probe = 0; probe < 20; ++probe) {
        const Quaterniond x = noise_rotation(rng, 0.2 * kDeg) * estimate.sensor->world_q_earth();
        const Quaterniond y = estimate.sensor->sensor_q_bone() * noise_rotation(rng, 0.2 * kDeg);
        CHECK(cost <= matrix_cost(window, x, y) + 1e-12);
      }
    }
  }
  std::cout << "1 deg noise, n = 100, " << trials << " windows: RMS error X "
            << std::sqrt(squared_x / trials) / kDeg << " deg, Y " << std::sqrt(squared_y / trials) / kDeg
            << " deg, worst " << worst / kDeg << " deg, mean residual RMS " << rms_residual / kDeg
            << " deg\n";
  CHECK(std::sqrt(squared_x / trials) < 0.25 * kDeg);
  CHECK(std::sqrt(squared_y / trials) < 0.25 * kDeg);
  CHECK(worst < 0.6 * kDeg);
  // The fit explains everything but the noise: residual RMS close to sqrt(3) sigma.
  CHECK(rms_residual > 1.5 * kDeg);
  CHECK(rms_residual < 1.8 * kDeg);
}

TEST_CASE("Wahba's problem by Horn's quaternion equals the SVD solution with det +1", "[auto_calibration]") {
  // Oracle: R = U diag(1, 1, det(U V^T)) V^T from Eigen's JacobiSVD of H (Markley 1988), which
  // maximises trace(R^T H) over proper rotations. Random H of full rank, rank 2 (features in a
  // plane), and with det(H) < 0 (the reflection the SVD solution must not return).
  std::mt19937 rng(11);
  std::normal_distribution<double> normal(0, 1);
  int negative_determinants = 0;
  for (int trial = 0; trial < 300; ++trial) {
    Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
    const int kind = trial % 3;
    for (int k = 0; k < 6; ++k) {
      Eigen::Vector3d bone(normal(rng), normal(rng), kind == 1 ? 0.0 : normal(rng));
      Eigen::Vector3d sensor(normal(rng), normal(rng), normal(rng));
      h += sensor * bone.transpose();
    }
    if (kind == 2 && h.determinant() > 0) h.col(0) = -h.col(0);
    if (h.determinant() < 0) ++negative_determinants;
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d fix = Eigen::Matrix3d::Identity();
    fix(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant();
    const Eigen::Matrix3d expected = svd.matrixU() * fix * svd.matrixV().transpose();
    // The solution is as well determined as sigma2 + det * sigma3 is far from 0 (it is the gap
    // between Horn's two largest eigenvalues, over 2); both methods lose accuracy like 1 / gap.
    const Eigen::Vector3d sigma = svd.singularValues();
    const double gap = sigma(1) + fix(2, 2) * sigma(2);
    const double tolerance = 1e-14 * sigma(0) / gap;
    const Eigen::Matrix3d got = detail::nearest_rotation(h).toRotationMatrix();
    CHECK((got - expected).cwiseAbs().maxCoeff() < tolerance);
    CHECK(std::abs(got.determinant() - 1) < 1e-14);
    // The defining property, well conditioned even when the rotation is not: the maximum trace.
    CHECK((got.transpose() * h).trace() >= (expected.transpose() * h).trace() - 1e-14 * sigma(0));
    const Eigen::Matrix3f got_f =
        detail::nearest_rotation(Eigen::Matrix3f(h.cast<float>())).toRotationMatrix();
    CHECK((got_f.cast<double>() - expected).cwiseAbs().maxCoeff() < 1e-5 * sigma(0) / gap);
  }
  CHECK(negative_determinants >= 100);
}

TEST_CASE("auto calibration ignores the signs of its inputs", "[auto_calibration]") {
  std::mt19937_64 rng(11);
  std::bernoulli_distribution flip(0.5);
  for (int trial = 0; trial < 20; ++trial) {
    Window window = random_window(rng, 30, 0.5 * kDeg);
    const auto reference =
        auto_calibrate(window.world_q_bone, window.earth_q_sensor, AutoCalibrationOptionsd{});
    for (auto& q : window.world_q_bone)
      if (flip(rng)) q.coeffs() = -q.coeffs();
    for (auto& q : window.earth_q_sensor)
      if (flip(rng)) q.coeffs() = -q.coeffs();
    const auto flipped =
        auto_calibrate(window.world_q_bone, window.earth_q_sensor, AutoCalibrationOptionsd{});
    REQUIRE(reference);
    REQUIRE(flipped);
    CHECK((flipped.sensor->world_q_earth().coeffs() - reference.sensor->world_q_earth().coeffs()).norm() <
          1e-9);
    CHECK((flipped.sensor->sensor_q_bone().coeffs() - reference.sensor->sensor_q_bone().coeffs()).norm() <
          1e-9);
  }
}

TEST_CASE("auto calibration refuses motion about a single axis", "[auto_calibration]") {
  std::mt19937_64 rng(3);
  const Quaterniond world_q_earth = random_rotation(rng), sensor_q_bone = random_rotation(rng);
  const Quaterniond earth_q_start = random_rotation(rng);
  const Eigen::Vector3d axis = Eigen::Vector3d(0.3, -0.5, 0.8).normalized();
  std::uniform_real_distribution<double> angle(-1.5, 1.5);
  std::vector<Quaterniond> world_q_bone, earth_q_sensor;
  for (int i = 0; i < 60; ++i) {
    // A hinge: the watch turns about one axis of its own frame; the
    // reference has 0.5 degree noise, so the scatter is not exactly rank 1.
    const Quaterniond sensor = earth_q_start * Quaterniond(Eigen::AngleAxisd(angle(rng), axis));
    earth_q_sensor.push_back(sensor);
    world_q_bone.push_back(world_q_earth * sensor * sensor_q_bone * noise_rotation(rng, 0.5 * kDeg));
  }
  const auto estimate = auto_calibrate(world_q_bone, earth_q_sensor, AutoCalibrationOptionsd{});
  CHECK_FALSE(estimate);
  CHECK(estimate.refusal.find("degenerate motion") != std::string::npos);
  CHECK(estimate.quality.axis_spread < 1e-6);  // measured on the noise-free watch side: 1e-8 (rounding)
  CHECK(estimate.quality.motion_rad > 2.0);

  // The same hinge plus a second axis of 20 degrees is accepted and accurate.
  const Eigen::Vector3d second = axis.unitOrthogonal();
  std::uniform_real_distribution<double> small(-0.35, 0.35);
  for (std::size_t i = 0; i < earth_q_sensor.size(); ++i) {
    earth_q_sensor[i] = earth_q_sensor[i] * Quaterniond(Eigen::AngleAxisd(small(rng), second));
    world_q_bone[i] = world_q_earth * earth_q_sensor[i] * sensor_q_bone * noise_rotation(rng, 0.5 * kDeg);
  }
  const auto accepted = auto_calibrate(world_q_bone, earth_q_sensor, AutoCalibrationOptionsd{});
  REQUIRE(accepted);
  CHECK(accepted.quality.axis_spread > 0.1);
  std::cout << "hinge + 20 deg second axis: axis spread " << accepted.quality.axis_spread << ", error X "
            << angular_distance(accepted.sensor->world_q_earth(), world_q_earth) / kDeg << " deg, Y "
            << angular_distance(accepted.sensor->sensor_q_bone(), sensor_q_bone) / kDeg << " deg\n";
  // Measured: axis spread 0.32, errors X 0.19, Y 0.17 degrees.
  CHECK(angular_distance(accepted.sensor->sensor_q_bone(), sensor_q_bone) < 1 * kDeg);
  CHECK(angular_distance(accepted.sensor->world_q_earth(), world_q_earth) < 1 * kDeg);
}

TEST_CASE("auto calibration refuses too few samples, too little motion and bad input", "[auto_calibration]") {
  std::mt19937_64 rng(5);
  Window window = random_window(rng, 12);
  AutoCalibrationOptionsd options;

  SECTION("too few samples") {
    const std::vector<Quaterniond> a(window.world_q_bone.begin(), window.world_q_bone.begin() + 9);
    const std::vector<Quaterniond> b(window.earth_q_sensor.begin(), window.earth_q_sensor.begin() + 9);
    const auto estimate = auto_calibrate(a, b, options);
    CHECK_FALSE(estimate);
    CHECK(estimate.refusal.find("too few samples: 9") != std::string::npos);
    const auto empty = auto_calibrate(std::vector<Quaterniond>{}, std::vector<Quaterniond>{}, options);
    CHECK_FALSE(empty);
    // Zero weights do not count.
    std::vector<double> weights(12, 1.0);
    weights[0] = weights[1] = weights[2] = 0;
    const auto weighted = auto_calibrate(window.world_q_bone, window.earth_q_sensor, weights, options);
    CHECK_FALSE(weighted);
    CHECK(weighted.refusal.find("too few samples: 9") != std::string::npos);
  }
  SECTION("too little motion") {
    std::vector<Quaterniond> a, b;
    for (int i = 0; i < 30; ++i) {
      const Quaterniond sensor = window.earth_q_sensor[0] * noise_rotation(rng, 3 * kDeg);
      b.push_back(sensor);
      a.push_back(window.world_q_earth * sensor * window.sensor_q_bone);
    }
    const auto estimate = auto_calibrate(a, b, options);
    CHECK_FALSE(estimate);
    CHECK(estimate.refusal.find("too little motion") != std::string::npos);
    CHECK(estimate.quality.motion_rad < options.min_motion_rad);
  }
  SECTION("NaN, infinite and zero quaternions") {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    window.world_q_bone[4] = Quaterniond(nan, 0, 0, 1);
    auto estimate = auto_calibrate(window.world_q_bone, window.earth_q_sensor, options);
    CHECK_FALSE(estimate);
    CHECK(estimate.refusal == "sample 4: reference orientation is a NaN or infinite component");
    window.world_q_bone[4] = Quaterniond(1, 0, 0, 0);
    window.earth_q_sensor[7] = Quaterniond(0, 0, 0, 0);
    estimate = auto_calibrate(window.world_q_bone, window.earth_q_sensor, options);
    CHECK_FALSE(estimate);
    CHECK(estimate.refusal == "sample 7: sensor orientation is a zero quaternion");
    window.earth_q_sensor[7] = Quaterniond(0, std::numeric_limits<double>::infinity(), 0, 0);
    estimate = auto_calibrate(window.world_q_bone, window.earth_q_sensor, options);
    CHECK(estimate.refusal == "sample 7: sensor orientation is a NaN or infinite component");
    CHECK_FALSE(calibration_residual(CalibratedSensord(window.world_q_earth, window.sensor_q_bone),
                                     window.world_q_bone, window.earth_q_sensor));
  }
  SECTION("bad weights") {
    std::vector<double> weights(12, 1.0);
    weights[3] = -1;
    CHECK(auto_calibrate(window.world_q_bone, window.earth_q_sensor, weights, options).refusal ==
          "sample 3: weight is negative or not finite");
    weights[3] = std::numeric_limits<double>::quiet_NaN();
    CHECK(auto_calibrate(window.world_q_bone, window.earth_q_sensor, weights, options).refusal ==
          "sample 3: weight is negative or not finite");
  }
}

TEST_CASE("auto calibration: zero weights drop samples, outlier rejection drops gross errors",
          "[auto_calibration]") {
  std::mt19937_64 rng(17);
  Window window = random_window(rng, 80, 1 * kDeg);
  std::vector<double> weights(window.world_q_bone.size(), 1.0);
  for (std::size_t i = 0; i < window.world_q_bone.size(); i += 8) {
    window.world_q_bone[i] = random_rotation(rng);  // a Kinect glitch
    weights[i] = 0;
  }
  window.world_q_bone[16] = Quaterniond(0, 0, 0, 0);  // unusable but weighted 0: ignored
  const auto weighted =
      auto_calibrate(window.world_q_bone, window.earth_q_sensor, weights, AutoCalibrationOptionsd{});
  REQUIRE(weighted);
  CHECK(weighted.quality.used_count == 70);
  std::cout << "70 weighted samples, 1 deg noise: error X "
            << angular_distance(weighted.sensor->world_q_earth(), window.world_q_earth) / kDeg << " deg, Y "
            << angular_distance(weighted.sensor->sensor_q_bone(), window.sensor_q_bone) / kDeg << " deg\n";
  // Measured: errors X 0.13, Y 0.16 degrees.
  CHECK(angular_distance(weighted.sensor->world_q_earth(), window.world_q_earth) < 0.5 * kDeg);
  CHECK(angular_distance(weighted.sensor->sensor_q_bone(), window.sensor_q_bone) < 0.5 * kDeg);

  // Without weights the glitches (10 of 80, one zero replaced) pull the fit away ...
  window.world_q_bone[16] = random_rotation(rng);
  const auto plain = auto_calibrate(window.world_q_bone, window.earth_q_sensor, AutoCalibrationOptionsd{});
  REQUIRE(plain);
  CHECK(plain.quality.residual.max_rad > 60 * kDeg);
  // ... and rejection above 10 degrees finds them again.
  AutoCalibrationOptionsd robust;
  robust.outlier_threshold_rad = 10 * kDeg;
  const auto rejected = auto_calibrate(window.world_q_bone, window.earth_q_sensor, robust);
  REQUIRE(rejected);
  CHECK(rejected.quality.outlier_count == 10);
  CHECK(rejected.quality.used_count == 70);
  CHECK(rejected.quality.residual.max_rad < 10 * kDeg);
  CHECK(angular_distance(rejected.sensor->world_q_earth(), weighted.sensor->world_q_earth()) < 1e-9);
  CHECK(angular_distance(rejected.sensor->sensor_q_bone(), weighted.sensor->sensor_q_bone()) < 1e-9);
}

TEMPLATE_TEST_CASE("axis mode ignores the reference twist about the bone", "[auto_calibration]", float,
                   double) {
  using Scalar = TestType;
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> twist(-3.1, 3.1);
  // Measured worst errors over 50 windows: double 1.9e-15, float 8.1e-7 rad.
  const double bound = std::is_same_v<Scalar, float> ? 1e-5 : 1e-10;
  double worst = 0;
  for (int trial = 0; trial < 50; ++trial) {
    Window window = random_window(rng, 40);
    // A Kinect-like reference: the bone direction (+y) is right, the twist about it random.
    for (auto& q : window.world_q_bone)
      q = q * Quaterniond(Eigen::AngleAxisd(twist(rng), Eigen::Vector3d::UnitY()));
    AutoCalibrationOptions<Scalar> options;
    options.reference_axis = Eigen::Matrix<Scalar, 3, 1>::UnitY();
    const auto estimate = auto_calibrate(cast_all<Scalar>(window.world_q_bone),
                                         cast_all<Scalar>(window.earth_q_sensor), options);
    REQUIRE(estimate);
    worst = std::max(worst, double(angular_distance(estimate.sensor->world_q_earth(),
                                                    window.world_q_earth.cast<Scalar>())));
    const Eigen::Vector3d sensor_axis =
        estimate.sensor->sensor_q_bone().template cast<double>() * Eigen::Vector3d::UnitY();
    worst = std::max(
        worst, detail::vector_angle<double>(sensor_axis, window.sensor_q_bone * Eigen::Vector3d::UnitY()));
    worst = std::max(worst, double(estimate.quality.residual.max_rad));
    if (trial == 0 && std::is_same_v<Scalar, double>) {
      // The whole-orientation mode cannot explain a random twist.
      const auto whole =
          auto_calibrate(window.world_q_bone, window.earth_q_sensor, AutoCalibrationOptionsd{});
      REQUIRE(whole);
      CHECK(whole.quality.residual.rms_rad > 30 * kDeg);
    }
  }
  std::cout << "axis mode (" << (std::is_same_v<Scalar, float> ? "float" : "double") << "): worst error "
            << worst << " rad\n";
  CHECK(worst < bound);
}

TEST_CASE("the Gauss-Newton solve: small backward error, and no answer without positive definiteness",
          "[auto_calibration]") {
  std::mt19937_64 rng(41);
  std::normal_distribution<double> normal;
  using Matrix6 = Eigen::Matrix<double, 6, 6>;
  using Vector6 = Eigen::Matrix<double, 6, 1>;
  using Matrix6L = Eigen::Matrix<long double, 6, 6>;
  double worst = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    Matrix6 m;
    for (int i = 0; i < 36; ++i) m(i) = normal(rng);
    // Condition numbers up to about 1e6, like nearly degenerate motion.
    const Matrix6 a =
        m * m.transpose() + std::pow(10.0, -4.0 * (trial % 5) / 4.0) * 1e-2 * Matrix6::Identity();
    Vector6 b;
    for (int i = 0; i < 6; ++i) b(i) = normal(rng);
    const auto x = detail::solve_positive_definite<double, 6>(a, b);
    REQUIRE(x.has_value());
    // Backward error in long double: |A x - b| / (|A| |x|), a few epsilon for a stable solver.
    const Matrix6L a_l = a.cast<long double>();
    const long double residual = (a_l * x->cast<long double>() - b.cast<long double>()).norm();
    worst = std::max(worst, static_cast<double>(residual / (a_l.norm() * x->cast<long double>().norm())));
    // The 5x5 solve as the top-left block.
    const auto x5 = detail::solve_positive_definite<double, 5>(a.topLeftCorner<5, 5>(), b.head<5>());
    REQUIRE(x5.has_value());
    CHECK((a.topLeftCorner<5, 5>() * *x5 - b.head<5>()).norm() < 1e-12 * a.norm() * x5->norm());
  }
  CHECK(worst < 16 * std::numeric_limits<double>::epsilon());

  Matrix6 indefinite = Matrix6::Identity();
  indefinite(4, 4) = -1;
  CHECK_FALSE(detail::solve_positive_definite<double, 6>(indefinite, Vector6::Ones()));
  Matrix6 singular = Matrix6::Identity();
  singular(2, 2) = 0;
  CHECK_FALSE(detail::solve_positive_definite<double, 6>(singular, Vector6::Ones()));
  Matrix6 not_finite = Matrix6::Identity();
  not_finite(3, 1) = not_finite(1, 3) = std::numeric_limits<double>::quiet_NaN();
  CHECK_FALSE(detail::solve_positive_definite<double, 6>(not_finite, Vector6::Ones()));
  CHECK_FALSE(detail::solve_positive_definite<double, 6>(Matrix6::Zero(), Vector6::Ones()));
  Vector6 nan_rhs = Vector6::Ones();
  nan_rhs(5) = std::numeric_limits<double>::quiet_NaN();
  CHECK_FALSE(detail::solve_positive_definite<double, 6>(Matrix6::Identity(), nan_rhs));
}

TEST_CASE("calibration_residual agrees with a direct computation", "[auto_calibration]") {
  std::mt19937_64 rng(29);
  const Window window = random_window(rng, 25, 2 * kDeg);
  const CalibratedSensord sensor(random_rotation(rng), random_rotation(rng));
  const std::vector<double> weights(25, 2.0);
  const auto residual = calibration_residual(sensor, window.world_q_bone, window.earth_q_sensor, weights);
  REQUIRE(residual);
  const double cost = matrix_cost(window, sensor.world_q_earth(), sensor.sensor_q_bone());
  CHECK(residual->rms_rad == Approx(std::sqrt(cost / 25)).epsilon(1e-9));
  CHECK(residual->sample_count == 25);
  double largest = 0;
  for (std::size_t i = 0; i < 25; ++i)
    largest = std::max(
        largest, angular_distance(sensor.world_q_bone(window.earth_q_sensor[i]), window.world_q_bone[i]));
  CHECK(residual->max_rad == Approx(largest).epsilon(1e-12));
}

TEST_CASE("KERAAL: Vicon quaternions are scalar last", "[auto_calibration][keraal]") {
  const Keraal data;
  REQUIRE(data.kinect.size() == 193);
  REQUIRE(data.vicon.size() == 385);
  // Chest -> LeftShoulder target, seen from the chest target: nearly rigid.
  // Measured: 4.35 degrees RMS read as x y z w, 50.9 degrees read as w x y z.
  const double scalar_last = local_direction_spread(data, Keraal::kChest, Keraal::kLeftShoulder, true);
  const double scalar_first = local_direction_spread(data, Keraal::kChest, Keraal::kLeftShoulder, false);
  std::cout << "KERAAL Vicon chest->left shoulder spread: x y z w " << scalar_last / kDeg << " deg, w x y z "
            << scalar_first / kDeg << " deg\n";
  CHECK(scalar_last < 6 * kDeg);
  CHECK(scalar_first > 40 * kDeg);
}

TEST_CASE("KERAAL: calibrating the Vicon forearm target against the Kinect forearm bone",
          "[auto_calibration][keraal]") {
  const Keraal data;
  std::vector<Quaterniond> world_q_bone, earth_q_sensor;

  // The Kinect forearm twist is unusable: the orientation at WristLeft jumps
  // by up to 178 degrees from one frame to the next while its bone
  // direction barely moves. Measured largest step 179.6 degrees.
  double largest_step = 0;
  for (std::size_t k = 1; k < data.kinect.size(); ++k)
    largest_step =
        std::max(largest_step, angular_distance(data.kinect_orientation(k, Keraal::kWristLeft),
                                                data.kinect_orientation(k - 1, Keraal::kWristLeft)));
  CHECK(largest_step > 150 * kDeg);
  // ... so the whole-orientation fit leaves a large residual (measured 84 degrees RMS at lag -2).
  data.pairs(-2, world_q_bone, earth_q_sensor);
  const auto whole = auto_calibrate(world_q_bone, earth_q_sensor, AutoCalibrationOptionsd{});
  REQUIRE(whole);
  std::cout << "KERAAL Kinect WristLeft largest frame-to-frame step " << largest_step / kDeg
            << " deg; whole-orientation fit residual RMS " << whole.quality.residual.rms_rad / kDeg
            << " deg\n";
  CHECK(whole.quality.residual.rms_rad > 60 * kDeg);

  // Axis mode: the Kinect bone direction (+y of the WristLeft orientation,
  // which points from ElbowLeft to WristLeft) is the reference.
  AutoCalibrationOptionsd options;
  options.reference_axis = Eigen::Vector3d::UnitY();
  long best_lag = 0;
  double best_rms = std::numeric_limits<double>::infinity();
  std::cout << "KERAAL auto calibration, Vicon LeftForearm vs Kinect ElbowLeft->WristLeft (axis mode)\n";
  for (long lag = -8; lag <= 8; ++lag) {
    data.pairs(lag, world_q_bone, earth_q_sensor);
    const auto estimate = auto_calibrate(world_q_bone, earth_q_sensor, options);
    REQUIRE(estimate);
    std::cout << "  lag " << lag << " Vicon frames: residual RMS "
              << detail::degrees(estimate.quality.residual.rms_rad) << " deg, max "
              << detail::degrees(estimate.quality.residual.max_rad) << " deg\n";
    if (estimate.quality.residual.rms_rad < best_rms) {
      best_rms = estimate.quality.residual.rms_rad;
      best_lag = lag;
    }
  }
  // Measured: Kinect frame k matches Vicon frame 2k - 2 best (the Vicon
  // stream leads by one Kinect frame); the residual rises on both sides.
  CHECK(best_lag == -2);

  data.pairs(best_lag, world_q_bone, earth_q_sensor);
  const auto estimate = auto_calibrate(world_q_bone, earth_q_sensor, options);
  REQUIRE(estimate);
  const auto& quality = estimate.quality;
  CHECK(quality.used_count == 192);
  CHECK(quality.axis_spread > 0.4);  // measured 0.49: the arm moves about several axes

  // Before: (a) identity offsets; (b) the best coordinate offset alone with
  // the bone offset left at identity (Wahba between the Kinect bone
  // directions and the target's +y axis, an SVD written out here).
  std::vector<Eigen::Vector3d> bone_directions;
  for (const auto& q : world_q_bone) bone_directions.push_back(q * Eigen::Vector3d::UnitY());
  const auto identity =
      calibration_residual(CalibratedSensord(Quaterniond::Identity(), Quaterniond::Identity()), world_q_bone,
                           earth_q_sensor, std::vector<double>{}, options.reference_axis);
  REQUIRE(identity);
  Eigen::Matrix3d correlation = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < world_q_bone.size(); ++i)
    correlation += bone_directions[i] * (earth_q_sensor[i] * Eigen::Vector3d::UnitY()).transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(correlation, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d fix = Eigen::Matrix3d::Identity();
  fix(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant();
  const Quaterniond one_sided(Eigen::Matrix3d(svd.matrixU() * fix * svd.matrixV().transpose()));
  const auto coordinate_only =
      calibration_residual(CalibratedSensord(one_sided, Quaterniond::Identity()), world_q_bone,
                           earth_q_sensor, std::vector<double>{}, options.reference_axis);
  REQUIRE(coordinate_only);

  std::cout << "  before, identity offsets:        RMS " << detail::degrees(identity->rms_rad) << " deg, max "
            << detail::degrees(identity->max_rad) << " deg\n"
            << "  before, coordinate offset only:  RMS " << detail::degrees(coordinate_only->rms_rad)
            << " deg, max " << detail::degrees(coordinate_only->max_rad) << " deg\n"
            << "  after auto calibration (lag " << best_lag << "): RMS "
            << detail::degrees(quality.residual.rms_rad) << " deg, max "
            << detail::degrees(quality.residual.max_rad) << " deg, axis spread " << quality.axis_spread
            << ", sensor bone axis "
            << (estimate.sensor->sensor_q_bone() * Eigen::Vector3d::UnitY()).transpose() << "\n";
  // Measured RMS (max): identity 47.2 (125.7) deg, coordinate offset only
  // 32.2 (84.4) deg, after 22.9 (52.5) deg. What remains is the Kinect's
  // own error: about 10 degrees with the arm down, 25-30 with it raised,
  // systematic rather than a few outliers (see docs/calibration.md).
  CHECK(quality.residual.rms_rad < 24 * kDeg);
  CHECK(quality.residual.max_rad < 55 * kDeg);
  CHECK(identity->rms_rad > 45 * kDeg);
  CHECK(coordinate_only->rms_rad > 30 * kDeg);
  CHECK(quality.residual.rms_rad < 0.5 * identity->rms_rad);
  CHECK(quality.residual.rms_rad < 0.75 * coordinate_only->rms_rad);
  CHECK(quality.residual.max_rad < 0.65 * coordinate_only->max_rad);
}
