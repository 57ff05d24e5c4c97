#include <catch2/catch.hpp>
#include <cmath>
#include <fstream>
#include <presentpostures/calibration.hpp>
#include <presentpostures/io/csv.hpp>
#include <random>
#include <vector>

using namespace presentpostures;

namespace {

Quaterniond random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  return Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
}

/// A rotation by a random small vector with N(0, sigma^2) per axis (rad).
Quaterniond noise_rotation(std::mt19937_64& rng, double sigma) {
  std::normal_distribution<double> normal(0, sigma);
  const Eigen::Vector3d v(normal(rng), normal(rng), normal(rng));
  return Quaterniond(
      Eigen::AngleAxisd(v.norm(), v.norm() > 0 ? Eigen::Vector3d(v.normalized()) : Eigen::Vector3d::UnitX()));
}

template <class Scalar>
Quaternion<Scalar> cast(const Quaterniond& q) {
  return q.cast<Scalar>();
}

/// The readings a sensor gives when the world truth is known: from eq. (1),
/// earth_q_sensor = world_q_earth^-1 * world_q_bone * sensor_q_bone^-1.
Quaterniond reading(const Quaterniond& world_q_earth, const Quaterniond& world_q_bone,
                    const Quaterniond& sensor_q_bone) {
  return world_q_earth.conjugate() * world_q_bone * sensor_q_bone.conjugate();
}

}  // namespace

TEMPLATE_TEST_CASE("calibration round trip reproduces the true bone orientation", "[calibration]", float,
                   double) {
  using Scalar = TestType;
  const Scalar tolerance = std::is_same_v<Scalar, float> ? Scalar(1e-5) : Scalar(1e-12);
  std::mt19937_64 rng(2024);
  const Quaterniond aligned = paper_alignment_pose<double>();
  Scalar worst = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    const Quaterniond true_world_q_earth = random_rotation(rng);
    const Quaterniond true_sensor_q_bone = random_rotation(rng);
    const Quaterniond world_q_bone_default = random_rotation(rng);
    // world_q_sensor = aligned in the alignment pose.
    const Quaterniond earth_q_sensor_aligned = true_world_q_earth.conjugate() * aligned;
    const Quaterniond earth_q_sensor_default =
        reading(true_world_q_earth, world_q_bone_default, true_sensor_q_bone);

    const Quaternion<Scalar> world_q_earth =
        coordinate_offset(cast<Scalar>(earth_q_sensor_aligned), cast<Scalar>(aligned));
    const Quaternion<Scalar> sensor_q_bone =
        bone_offset(world_q_earth, cast<Scalar>(earth_q_sensor_default), cast<Scalar>(world_q_bone_default));
    const CalibratedSensor<Scalar> sensor(world_q_earth, sensor_q_bone);
    for (int k = 0; k < 5; ++k) {
      const Quaterniond world_q_bone = random_rotation(rng);
      const auto earth_q_sensor = cast<Scalar>(reading(true_world_q_earth, world_q_bone, true_sensor_q_bone));
      worst =
          std::max(worst, angular_distance(sensor.world_q_bone(earth_q_sensor), cast<Scalar>(world_q_bone)));
    }
  }
  CHECK(worst < tolerance);
}

TEST_CASE("eq. 1 and eq. 2 agree with a plain rotation-matrix chain", "[calibration]") {
  std::mt19937_64 rng(99);
  for (int trial = 0; trial < 1000; ++trial) {
    const Quaterniond c = random_rotation(rng), s = random_rotation(rng), b = random_rotation(rng),
                      d = random_rotation(rng);
    const Eigen::Matrix3d chain = c.toRotationMatrix() * s.toRotationMatrix() * b.toRotationMatrix();
    CHECK((bone_orientation(c, s, b).toRotationMatrix() - chain).norm() < 1e-14);
    // Eq. 2 as matrices: (D^T C S)^T.
    const Eigen::Matrix3d offset =
        (d.toRotationMatrix().transpose() * c.toRotationMatrix() * s.toRotationMatrix()).transpose();
    CHECK((bone_offset(c, s, d).toRotationMatrix() - offset).norm() < 1e-14);
  }
}

TEST_CASE("windowed calibration error shrinks like 1/sqrt(N)", "[calibration][noise]") {
  std::mt19937_64 rng(5);
  const double sigma = 0.3 * M_PI / 180;  // per axis
  CalibrationOptionsd options;
  options.max_spread_deg = 10;  // noise, not movement, in this test
  const auto mean_error = [&](int window_size) {
    double sum = 0;
    const int trials = 1000;
    for (int trial = 0; trial < trials; ++trial) {
      const Quaterniond true_world_q_earth = random_rotation(rng);
      const Quaterniond earth_q_sensor_aligned =
          true_world_q_earth.conjugate() * options.world_q_sensor_aligned;
      std::vector<Quaterniond> window;
      for (int i = 0; i < window_size; ++i)
        window.push_back(earth_q_sensor_aligned * noise_rotation(rng, sigma));
      const auto estimate = estimate_coordinate_offset(window, options);
      REQUIRE(estimate);
      sum += angular_distance(*estimate.offset, true_world_q_earth);
    }
    return sum / trials;
  };
  const double error_1 = mean_error(1);
  const double error_100 = mean_error(100);
  // Expected ratio sqrt(100) = 10; the relative standard error of each mean
  // over 1000 trials is about 1.3%, so [9, 11] is more than 3 sigma wide.
  CHECK(error_1 / error_100 > 9.0);
  CHECK(error_1 / error_100 < 11.0);
  // And the single-sample error has the size of the noise (chi with 3 dof: 1.596 sigma).
  CHECK(error_1 == Approx(1.596 * sigma).epsilon(0.05));
}

TEST_CASE("calibration edge cases", "[calibration]") {
  std::mt19937_64 rng(17);
  const CalibrationOptionsd options;
  const Quaterniond sample = random_rotation(rng);

  SECTION("q and -q give the same offsets") {
    const auto plus = estimate_coordinate_offset(std::vector<Quaterniond>{sample}, options);
    const auto minus =
        estimate_coordinate_offset(std::vector<Quaterniond>{Quaterniond(-sample.coeffs())}, options);
    REQUIRE(plus);
    REQUIRE(minus);
    CHECK(plus.offset->coeffs().isApprox(minus.offset->coeffs(), 1e-15));
    const auto mixed = estimate_coordinate_offset(
        std::vector<Quaterniond>{sample, Quaterniond(-sample.coeffs()), sample}, options);
    REQUIRE(mixed);
    CHECK(mixed.quality.max_spread_deg < 1e-6);
    const auto bone_plus = estimate_bone_offset(*plus.offset, std::vector<Quaterniond>{sample},
                                                Quaterniond::Identity(), options);
    const auto bone_minus =
        estimate_bone_offset(*plus.offset, std::vector<Quaterniond>{Quaterniond(-sample.coeffs())},
                             Quaterniond::Identity(), options);
    CHECK(bone_plus.offset->coeffs().isApprox(bone_minus.offset->coeffs(), 1e-15));
  }
  SECTION("zero, NaN and empty windows are refused with a reason") {
    for (const auto& window : {std::vector<Quaterniond>{}, std::vector<Quaterniond>{Quaterniond(0, 0, 0, 0)},
                               std::vector<Quaterniond>{sample, Quaterniond(NAN, 0, 0, 0)}}) {
      const auto estimate = estimate_coordinate_offset(window, options);
      CHECK_FALSE(estimate);
      CHECK(estimate.refusal.find("zero, NaN") != std::string::npos);
    }
  }
  SECTION("non-unit samples are normalised") {
    const auto unit = estimate_coordinate_offset(std::vector<Quaterniond>{sample}, options);
    const auto scaled =
        estimate_coordinate_offset(std::vector<Quaterniond>{Quaterniond(2.5 * sample.coeffs())}, options);
    CHECK(scaled.offset->coeffs().isApprox(unit.offset->coeffs(), 1e-15));
  }
  SECTION("a window with movement is refused") {
    std::vector<Quaterniond> window;
    for (int i = 0; i < 50; ++i)
      window.push_back(sample * Quaterniond(Eigen::AngleAxisd(i * 0.002, Eigen::Vector3d::UnitZ())));
    // 0.1 rad of sweep: 2.8 degrees to either side of the mean.
    const auto estimate = estimate_coordinate_offset(window, options);
    CHECK_FALSE(estimate);
    CHECK(estimate.quality.max_spread_deg > 2.0);
    CHECK(estimate.refusal.find("moved") != std::string::npos);
    CalibrationOptionsd lenient;
    lenient.max_spread_deg = 5;
    CHECK(estimate_coordinate_offset(window, lenient));
  }
  SECTION("identity and 180-degree offsets") {
    for (const Quaterniond& true_world_q_earth :
         {Quaterniond::Identity(), Quaterniond(0, 1, 0, 0), Quaterniond(0, 0, 0, 1),
          Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d(1, 1, 0).normalized()))}) {
      for (const Quaterniond& true_sensor_q_bone : {Quaterniond::Identity(), Quaterniond(0, 0, 1, 0)}) {
        const Quaterniond aligned = options.world_q_sensor_aligned;
        const auto c = estimate_coordinate_offset(
            std::vector<Quaterniond>{true_world_q_earth.conjugate() * aligned}, options);
        REQUIRE(c);
        CHECK(angular_distance(*c.offset, true_world_q_earth) < 1e-15);
        const Quaterniond d = Quaterniond::Identity();
        const auto b = estimate_bone_offset(
            *c.offset, std::vector<Quaterniond>{reading(true_world_q_earth, d, true_sensor_q_bone)}, d,
            options);
        REQUIRE(b);
        CHECK(angular_distance(*b.offset, true_sensor_q_bone) < 1e-15);
      }
    }
  }
  SECTION("the identity alignment is the paper's eq. literally: q_coordinate_offset = q_sensor^-1") {
    CHECK(coordinate_offset(sample, Quaterniond::Identity())
              .coeffs()
              .isApprox(sample.conjugate().coeffs(), 1e-15));
  }
}

TEST_CASE("paper alignment pose maps sensor axes to the OpenGL working frame", "[calibration]") {
  const Eigen::Matrix3d world_R_sensor = paper_alignment_pose<double>().toRotationMatrix();
  // sensor +x -> world +x (right), sensor +z -> world +y (up), sensor +y -> world -z (into the screen).
  CHECK((world_R_sensor * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitX()).norm() < 1e-15);
  CHECK((world_R_sensor * Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitY()).norm() < 1e-15);
  CHECK((world_R_sensor * Eigen::Vector3d::UnitY() + Eigen::Vector3d::UnitZ()).norm() < 1e-15);
}

TEST_CASE("real data: BROAD optical orientations, calibrated on their still windows", "[calibration][real]") {
  // BROAD trial 07 (CC BY 4.0, see data/README.md): still at the start and at
  // the end, fast rotation in between ('movement' column).
  const std::string path = std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/broad_07_fast_rotation_B.csv";
  std::ifstream file(path);
  REQUIRE(file);
  io::CsvReader csv(file, path);
  csv.read_header();
  const std::size_t t_col = csv.column("t_ms"), w_col = csv.column("opt_qw"),
                    moving_col = csv.column("movement");
  struct Sample {
    Nanoseconds t;
    Quaterniond q;
    bool moving;
  };
  std::vector<Sample> samples;
  while (csv.next_row()) {
    const Quaterniond q =
        from_wxyz(csv.number(w_col), csv.number(w_col + 1), csv.number(w_col + 2), csv.number(w_col + 3));
    if (check_quaternion(q) != QuaternionProblem::none) continue;  // optical dropout
    samples.push_back({csv.milliseconds(t_col), q.normalized(), csv.number(moving_col) != 0});
  }
  REQUIRE(samples.size() > 50000);

  // Alignment window: the first 2 s of valid, still samples; default pose:
  // the last 2 s (still again). The default bone orientation is arbitrary.
  std::vector<Quaterniond> first_window, last_window, moving_window;
  for (const auto& s : samples) {
    if (!s.moving && s.t < samples.front().t + std::chrono::seconds(2)) first_window.push_back(s.q);
    if (!s.moving && s.t > samples.back().t - std::chrono::seconds(2)) last_window.push_back(s.q);
  }
  const auto first_moving =
      std::find_if(samples.begin(), samples.end(), [](const Sample& s) { return s.moving; });
  REQUIRE(first_moving != samples.end());
  for (auto it = first_moving; it != samples.end() && it->t < first_moving->t + std::chrono::seconds(2); ++it)
    moving_window.push_back(it->q);

  const CalibrationOptionsd options;
  const auto coordinate = estimate_coordinate_offset(first_window, options);
  REQUIRE(coordinate);
  CHECK(coordinate.quality.sample_count == first_window.size());
  CHECK(coordinate.quality.max_spread_deg < 2.0);
  const Quaterniond world_q_bone_default(Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitY()));
  const auto bone = estimate_bone_offset(*coordinate.offset, last_window, world_q_bone_default, options);
  REQUIRE(bone);
  CHECK(bone.quality.max_spread_deg < 2.0);

  const CalibratedSensord sensor(*coordinate.offset, *bone.offset);
  const auto first_mean = average_orientations(first_window);
  const auto last_mean = average_orientations(last_window);
  // The alignment window's mean sensor orientation lands on the alignment pose...
  CHECK(angular_distance(Quaterniond(*coordinate.offset * first_mean->mean), options.world_q_sensor_aligned) <
        1e-12);
  // ...and the default-pose window's mean bone on the default bone.
  CHECK(angular_distance(sensor.world_q_bone(last_mean->mean), world_q_bone_default) < 1e-12);
  // Eq. (1) is a rigid re-framing: the rotation between any two real samples is kept.
  for (std::size_t i = 1; i < samples.size(); i += 97) {
    const double sensor_angle = angular_distance(samples[i - 1].q, samples[i].q);
    const double bone_angle =
        angular_distance(sensor.world_q_bone(samples[i - 1].q), sensor.world_q_bone(samples[i].q));
    CHECK(std::abs(sensor_angle - bone_angle) < 1e-12);
  }
  // The first 2 s of real movement are refused as a calibration window.
  const auto refused = estimate_coordinate_offset(moving_window, options);
  CHECK_FALSE(refused);
  CHECK(refused.quality.max_spread_deg > 2.0);
}
