#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <presentpostures/quaternion.hpp>
#include <random>
#include <vector>

using namespace presentpostures;

namespace {

template <class Scalar>
Quaternion<Scalar> random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  Eigen::Vector4d v(normal(rng), normal(rng), normal(rng), normal(rng));
  v.normalize();
  return Quaternion<Scalar>(Scalar(v(0)), Scalar(v(1)), Scalar(v(2)), Scalar(v(3)));
}

using QuaternionL = Eigen::Quaternion<long double>;

/// Oracle: slerp as a * exp(t * log(a^-1 b)) in long double, via axis and angle.
QuaternionL reference_slerp(const QuaternionL& a, QuaternionL b, long double t) {
  if (a.coeffs().dot(b.coeffs()) < 0) b.coeffs() = -b.coeffs();
  const QuaternionL delta = a.conjugate() * b;
  const long double vec_norm = delta.vec().norm();
  const long double half_angle = std::atan2(vec_norm, delta.w());
  if (vec_norm == 0) return a;
  const Eigen::Matrix<long double, 3, 1> axis = delta.vec() / vec_norm;
  QuaternionL step;
  step.w() = std::cos(t * half_angle);
  step.vec() = axis * std::sin(t * half_angle);
  return a * step;
}

template <class Scalar>
QuaternionL to_long(const Quaternion<Scalar>& q) {
  return QuaternionL(q.w(), q.x(), q.y(), q.z());
}

long double angle_between(const QuaternionL& a, const QuaternionL& b) {
  const QuaternionL d = a.conjugate() * b;
  return 2 * std::atan2(d.vec().norm(), std::abs(d.w()));
}

}  // namespace

TEST_CASE("component order is explicit at every boundary", "[quaternion]") {
  const Eigen::Vector4d wxyz(0.5, 0.1, 0.2, 0.3);
  const Quaterniond a = from_wxyz(wxyz);
  CHECK(a.w() == 0.5);
  CHECK(a.x() == 0.1);
  CHECK(a.z() == 0.3);
  const Quaterniond b = from_xyzw(Eigen::Vector4d(0.1, 0.2, 0.3, 0.5));
  CHECK(b.coeffs() == a.coeffs());
  CHECK(to_wxyz(a) == wxyz);
  CHECK(to_xyzw(a) == Eigen::Vector4d(0.1, 0.2, 0.3, 0.5));
  CHECK(from_wxyz(1.0, 2.0, 3.0, 4.0).coeffs() == from_xyzw(2.0, 3.0, 4.0, 1.0).coeffs());
}

TEMPLATE_TEST_CASE("safe normalisation refuses zero, NaN and Inf", "[quaternion]", float, double) {
  using Q = Quaternion<TestType>;
  const TestType nan = std::numeric_limits<TestType>::quiet_NaN();
  const TestType inf = std::numeric_limits<TestType>::infinity();
  CHECK(check_quaternion(Q(0, 0, 0, 0)) == QuaternionProblem::zero);
  CHECK_FALSE(safe_normalized(Q(0, 0, 0, 0)));
  CHECK(check_quaternion(Q(nan, 0, 0, 1)) == QuaternionProblem::not_finite);
  CHECK_FALSE(safe_normalized(Q(1, nan, 0, 0)));
  CHECK(check_quaternion(Q(inf, 0, 0, 0)) == QuaternionProblem::not_finite);
  CHECK_FALSE(safe_normalized(Q(0, 0, -inf, 0)));
  const TestType tiny = std::numeric_limits<TestType>::denorm_min();
  CHECK(check_quaternion(Q(tiny, 0, 0, 0)) == QuaternionProblem::zero);
  // A huge but finite quaternion normalises without overflow.
  const TestType huge = std::numeric_limits<TestType>::max() / 2;
  const auto big = safe_normalized(Q(huge, huge, 0, 0));
  REQUIRE(big);
  CHECK(big->norm() == Approx(1).epsilon(1e-6));
  const auto scaled = safe_normalized(Q(-2, 0, 0, 0));
  REQUIRE(scaled);
  CHECK(scaled->w() == TestType(-1));  // sign kept
  CHECK(is_off_unit(Q(TestType(1.01), 0, 0, 0)));
  CHECK_FALSE(is_off_unit(Q(1, 0, 0, 0)));
}

TEMPLATE_TEST_CASE("angular distance is robust near 0 and pi and ignores signs", "[quaternion]", float,
                   double) {
  using Q = Quaternion<TestType>;
  std::mt19937_64 rng(7);
  const TestType tolerance = std::is_same_v<TestType, float> ? TestType(2e-6) : TestType(1e-14);
  for (int i = 0; i < 20000; ++i) {
    const Q a = random_unit<TestType>(rng);
    const Q b = random_unit<TestType>(rng);
    const long double oracle = angle_between(to_long(a), to_long(b));
    CHECK(std::abs(angular_distance(a, b) - oracle) < tolerance * 4);
    CHECK(angular_distance(a, Q(-b.coeffs())) == angular_distance(a, b));
  }
  // Tiny angles: acos(dot) would return 0 or lose half the digits.
  const double tiny = 1e-9;
  const Quaterniond a = Quaterniond::Identity();
  const Quaterniond b(Eigen::AngleAxisd(tiny, Eigen::Vector3d::UnitZ()));
  CHECK(angular_distance(a, b) == Approx(tiny).epsilon(1e-9));
  // Near pi.
  const Quaterniond c(Eigen::AngleAxisd(M_PI - 1e-9, Eigen::Vector3d::UnitX()));
  CHECK(angular_distance(a, c) == Approx(M_PI - 1e-9).epsilon(1e-15));
  CHECK(angular_distance(a, a) == 0.0);
}

TEMPLATE_TEST_CASE("slerp matches a long double reference at every edge", "[quaternion][slerp]", float,
                   double) {
  using Q = Quaternion<TestType>;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> unit_interval(0, 1);
  const long double tolerance = std::is_same_v<TestType, float> ? 2e-6L : 1e-14L;
  long double worst = 0;
  const auto check_pair = [&](const Q& a, const Q& b, TestType t) {
    const Q result = slerp(a, b, t);
    const QuaternionL oracle = reference_slerp(to_long(a), to_long(b), static_cast<long double>(t));
    worst = std::max(worst, angle_between(to_long(result), oracle));
    CHECK(result.coeffs().dot(a.coeffs()) >= 0);  // on a's hemisphere
    CHECK(std::abs(result.norm() - 1) < tolerance * 4);
  };
  for (int i = 0; i < 20000; ++i) {
    const Q a = random_unit<TestType>(rng);
    const Q b = random_unit<TestType>(rng);
    const auto t = static_cast<TestType>(unit_interval(rng));
    check_pair(a, b, t);
    check_pair(a, Q(-b.coeffs()), t);  // q vs -q
    check_pair(a, a, t);               // identical
    check_pair(a, Q(-a.coeffs()), t);  // antipodal: same rotation
    // Near-identical: a rotated by a tiny angle.
    const auto tiny = static_cast<TestType>(std::pow(10.0, -1.0 - 8.0 * unit_interval(rng)));
    const Q near(a * Q(Eigen::AngleAxis<TestType>(tiny, Eigen::Matrix<TestType, 3, 1>::UnitY())));
    check_pair(a, near, t);
    // Inputs whose dot rounds above 1.
    Q above(a.coeffs() * (TestType(1) + std::numeric_limits<TestType>::epsilon()));
    check_pair(a, above, t);
  }
  CHECK(worst < tolerance);
  // End points are returned exactly in value.
  const Q a = random_unit<TestType>(rng);
  const Q b = random_unit<TestType>(rng);
  CHECK(angular_distance(slerp(a, b, TestType(0)), a) < tolerance);
  CHECK(angular_distance(slerp(a, b, TestType(1)), b) < tolerance * 4);
}

TEMPLATE_TEST_CASE("rotation_between is Eigen's FromTwoVectors, and exact at opposite directions",
                   "[quaternion]", float, double) {
  using Scalar = TestType;
  using Q = Quaternion<Scalar>;
  using V = Eigen::Matrix<Scalar, 3, 1>;
  std::mt19937_64 rng(29);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> unit_interval(0, 1);
  const auto random_vector = [&] {
    const Eigen::Vector3d v(normal(rng), normal(rng), normal(rng));
    return V(v.cast<Scalar>() * Scalar(std::pow(10.0, 4.0 * unit_interval(rng) - 2.0)));
  };
  // The doc comment's promise: a miss of a few epsilon in the opposite-direction branch, and of a few
  // epsilon / (1 + c) in Eigen's formula elsewhere. Norm and image are measured in long double.
  const Scalar epsilon = std::numeric_limits<Scalar>::epsilon();
  std::size_t opposite_count = 0;
  const auto check_maps = [&](const V& from, const V& to) {
    const Q q = rotation_between(from, to);
    const Eigen::Matrix<long double, 3, 1> from_l = from.template cast<long double>().normalized();
    const Eigen::Matrix<long double, 3, 1> to_l = to.template cast<long double>().normalized();
    const long double c = from_l.dot(to_l);
    const bool opposite =
        from.normalized().dot(to.normalized()) < Scalar(-1) + Eigen::NumTraits<Scalar>::dummy_precision();
    const long double bound = (opposite ? 1 : 1 / (1 + c)) * 16 * epsilon;
    const QuaternionL q_l = to_long(q);
    CHECK(std::abs(q_l.norm() - 1) < bound);
    CHECK(q.w() >= Scalar(0));
    const long double miss = (q_l.normalized() * from_l - to_l).norm();
    CHECK(miss < bound);
    opposite_count += opposite;
    return opposite ? miss : 0.0L;
  };
  // Away from opposite directions: Eigen's result, bit for bit.
  std::size_t compared = 0;
  for (int i = 0; i < 20000; ++i) {
    const V from = random_vector();
    const V to = random_vector();
    if (from.normalized().dot(to.normalized()) < Scalar(-1) + Eigen::NumTraits<Scalar>::dummy_precision())
      continue;
    CHECK(rotation_between(from, to).coeffs() == Q::FromTwoVectors(from, to).coeffs());
    check_maps(from, to);
    ++compared;
  }
  CHECK(compared > 19000);
  CHECK(rotation_angle(rotation_between(V(1, 2, 3), V(2, 4, 6))) <
        4 * std::numeric_limits<Scalar>::epsilon());

  // Opposite and nearly opposite: `to` is -from turned by delta about a perpendicular axis.
  long double worst = 0;
  for (int i = 0; i < 20000; ++i) {
    const V from = random_vector();
    const V axis = from.unitOrthogonal();
    const auto delta =
        static_cast<Scalar>(i % 10 == 0 ? 0.0 : std::pow(10.0, -1.0 - 15.0 * unit_interval(rng)));
    const V to = Eigen::AngleAxis<Scalar>(delta, axis) * V(-from * Scalar(1 + 3 * unit_interval(rng)));
    worst = std::max(worst, check_maps(from, to));
  }
  for (int axis = 0; axis < 3; ++axis) {
    const V unit = V::Unit(axis);
    worst = std::max(worst, check_maps(unit, V(-unit)));
    CHECK(rotation_angle(rotation_between(unit, V(-unit))) == Approx(M_PI));
  }
  // Eigen's SVD branch misses by up to about sqrt(epsilon) here.
  CHECK(worst < 16 * epsilon);
  CHECK(opposite_count > 5000);
}

TEST_CASE("hemisphere alignment keeps the rotation and picks the near sign", "[quaternion]") {
  const Quaterniond reference(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()));
  const Quaterniond far(-reference.coeffs());
  const Quaterniond aligned = aligned_to(far, reference);
  CHECK(aligned.coeffs().dot(reference.coeffs()) > 0);
  CHECK(angular_distance(aligned, far) == 0.0);
}

TEMPLATE_TEST_CASE("Markley average against exact constructions", "[quaternion][average]", float, double) {
  using Q = Quaternion<TestType>;
  using V = Eigen::Matrix<TestType, 3, 1>;
  std::mt19937_64 rng(3);
  const TestType tolerance = std::is_same_v<TestType, float> ? TestType(1e-5) : TestType(1e-12);
  for (int trial = 0; trial < 500; ++trial) {
    const Q center = random_unit<TestType>(rng);
    // Pairs of samples center * exp(+-v): the mean is center exactly, and the
    // signs of the samples must not matter.
    std::vector<Q> window;
    std::normal_distribution<TestType> normal(0, TestType(0.05));
    for (int k = 0; k < 5; ++k) {
      const V v(normal(rng), normal(rng), normal(rng));
      const Q plus(center * Q(Eigen::AngleAxis<TestType>(v.norm(), v.normalized())));
      const Q minus(center * Q(Eigen::AngleAxis<TestType>(-v.norm(), v.normalized())));
      window.push_back(k % 2 ? Q(-plus.coeffs()) : plus);
      window.push_back(minus);
    }
    const auto average = average_orientations(window);
    REQUIRE(average);
    CHECK(angular_distance(average->mean, center) < tolerance);
    CHECK(average->mean.w() >= 0);
    CHECK(average->sample_count == 10);
    // Spread oracle: brute force over the window.
    TestType max_angle = 0;
    for (const Q& q : window) max_angle = std::max(max_angle, angular_distance(q, center));
    CHECK(std::abs(average->max_spread_rad - max_angle) < tolerance * 10);
    CHECK(average->rms_spread_rad <= average->max_spread_rad);
  }
}

TEST_CASE("weighted average and invalid windows", "[quaternion][average]") {
  const Quaterniond a = Quaterniond::Identity();
  const Quaterniond b(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()));
  const std::vector<Quaterniond> window{a, b};
  // Zero weight on b: the mean is a.
  const auto only_a = average_orientations(window, std::vector<double>{1.0, 0.0});
  REQUIRE(only_a);
  CHECK(angular_distance(only_a->mean, a) < 1e-14);
  // Equal weights on two rotations about one axis: the half-way rotation.
  const auto half = average_orientations(window);
  REQUIRE(half);
  CHECK(angular_distance(half->mean, Quaterniond(Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ()))) < 1e-14);
  CHECK(half->max_spread_rad == Approx(0.1).epsilon(1e-12));
  CHECK_FALSE(average_orientations(std::vector<Quaterniond>{}));
  CHECK_FALSE(average_orientations(std::vector<Quaterniond>{a, Quaterniond(0, 0, 0, 0)}));
  CHECK_FALSE(average_orientations(std::vector<Quaterniond>{a, Quaterniond(NAN, 0, 0, 0)}));
  CHECK_FALSE(average_orientations(window, std::vector<double>{0.0, 0.0}));
  CHECK_FALSE(average_orientations(window, std::vector<double>{1.0, -1.0}));
  // Non-unit samples are normalised first.
  const auto scaled = average_orientations(std::vector<Quaterniond>{Quaterniond(3 * b.coeffs())});
  REQUIRE(scaled);
  CHECK(angular_distance(scaled->mean, b) < 1e-15);
}
