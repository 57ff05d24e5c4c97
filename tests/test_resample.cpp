#include <catch2/catch.hpp>
#include <cmath>
#include <fstream>
#include <limits>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/resample.hpp>
#include <random>
#include <string>
#include <vector>

using namespace presentpostures;
using namespace std::chrono_literals;

namespace {

using QuaternionL = Eigen::Quaternion<long double>;

template <class Scalar>
QuaternionL to_long(const Quaternion<Scalar>& q) {
  return QuaternionL(q.w(), q.x(), q.y(), q.z());
}

Quaterniond random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  Eigen::Vector4d v(normal(rng), normal(rng), normal(rng), normal(rng));
  v.normalize();
  return Quaterniond(v(0), v(1), v(2), v(3));
}

/// q rotated by a random axis through `angle` (rad), renormalised in double.
Quaterniond perturbed(const Quaterniond& q, double angle, std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  const Eigen::Vector3d axis = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
  return Quaterniond(q * Quaterniond(Eigen::AngleAxisd(angle, axis))).normalized();
}

template <class Scalar>
Quaternion<Scalar> cast(const Quaterniond& q) {
  return Quaternion<Scalar>(Scalar(q.w()), Scalar(q.x()), Scalar(q.y()), Scalar(q.z()));
}

/// A pair (a, b) and a t drawn from one of the edge-case families.
struct Case {
  Quaterniond a, b;
  double t;
};

Case random_case(std::mt19937_64& rng, std::size_t i) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const Quaterniond a = random_unit(rng);
  Case c{a, a, unit(rng)};
  switch (i % 10) {
    case 0: c.b = random_unit(rng); break;          // any angle, either hemisphere
    case 1: c.b = a; break;                         // identical
    case 2: c.b = Quaterniond(-a.coeffs()); break;  // antipodal 4-vector, same rotation
    case 3: c.b = perturbed(a, std::pow(10.0, -16 + 13 * unit(rng)), rng); break;  // near-identical
    case 4: c.b = Quaterniond(-perturbed(a, std::pow(10.0, -12 + 9 * unit(rng)), rng).coeffs()); break;
    case 5:
      c.b = perturbed(a, M_PI * (1 - std::pow(10.0, -14 + 12 * unit(rng))), rng);
      break;                                       // near 180 deg
    case 6: c.b = perturbed(a, M_PI, rng); break;  // exactly 180 deg: dot ~ 0
    case 7: {                                      // |dot| rounds above 1
      c.b = Quaterniond(a.coeffs() * (1 + 2e-16));
      c.b.normalize();
      break;
    }
    case 8: c.b = perturbed(a, 2 * M_PI * unit(rng), rng); break;
    default: c.b = random_unit(rng); break;
  }
  switch (i % 7) {
    case 0: c.t = 0; break;
    case 1: c.t = 1; break;
    case 2: c.t = std::pow(10.0, -15 * unit(rng)); break;
    case 3: c.t = 1 - std::pow(10.0, -15 * unit(rng)); break;
    default: break;
  }
  return c;
}

/// Exact slerp in long double along the path from a to b as given. b is on
/// a's hemisphere in Scalar; at a 4-D angle of 90 degrees (a 180 degree
/// rotation) the long double dot may round to the other side, where
/// presentpostures::slerp would take the equally short other way round.
QuaternionL slerp_as_given(const QuaternionL& a, const QuaternionL& b, long double t) {
  if (a.coeffs().dot(b.coeffs()) >= 0) return slerp(a, b, t);
  const long double theta =
      2 * std::atan2((b.coeffs() - a.coeffs()).norm(), (b.coeffs() + a.coeffs()).norm());
  const long double wa = (1 - t) * detail::sinc((1 - t) * theta) / detail::sinc(theta);
  const long double wb = t * detail::sinc(t * theta) / detail::sinc(theta);
  return QuaternionL(wa * a.coeffs() + wb * b.coeffs());
}

/// Largest angle (rad) between the kernel's result and long double slerp, and
/// largest | |q| - 1 |, over `pairs` cases.
template <class Scalar>
std::pair<long double, long double> kernel_deviation(std::size_t pairs) {
  std::mt19937_64 rng(20261214);
  detail::SlerpBlock<Scalar> block;
  constexpr int lanes = detail::SlerpBlock<Scalar>::lanes;
  std::vector<Case> cases(lanes);
  long double worst_angle = 0, worst_norm = 0;
  for (std::size_t i = 0; i < pairs; i += lanes) {
    for (int lane = 0; lane < lanes; ++lane) {
      Case& c = cases[static_cast<std::size_t>(lane)];
      c = random_case(rng, i + static_cast<std::size_t>(lane));
      const Quaternion<Scalar> a = cast<Scalar>(c.a);
      const Quaternion<Scalar> b = cast<Scalar>(c.b);  // either hemisphere: the kernel aligns it
      c.a = a.template cast<double>();
      c.b = b.template cast<double>();
      block.aw(lane) = a.w(), block.ax(lane) = a.x(), block.ay(lane) = a.y(), block.az(lane) = a.z();
      block.bw(lane) = b.w(), block.bx(lane) = b.x(), block.by(lane) = b.y(), block.bz(lane) = b.z();
      block.t_numerator(lane) = Scalar(c.t);
      block.t_denominator(lane) = Scalar(1);
    }
    detail::slerp_block(block);
    for (int lane = 0; lane < lanes; ++lane) {
      const Case& c = cases[static_cast<std::size_t>(lane)];
      const QuaternionL fast(block.qw(lane), block.qx(lane), block.qy(lane), block.qz(lane));
      // The oracle sees exactly the Scalar inputs the kernel saw, widened.
      const QuaternionL a = to_long(c.a), b = to_long(c.b);
      const long double t = static_cast<long double>(Scalar(c.t));
      const long double dot = a.coeffs().dot(b.coeffs());
      const QuaternionL b_aligned = dot < 0 ? QuaternionL(-b.coeffs()) : b;
      long double dev = angular_distance(fast, slerp_as_given(a, b_aligned, t));
      // A 180 degree rotation apart (dot within rounding of 0) has two shortest paths.
      if (std::abs(dot) < 1e-6L)
        dev = std::min(dev, angular_distance(fast, slerp_as_given(a, QuaternionL(-b_aligned.coeffs()), t)));
      worst_angle = std::max(worst_angle, dev);
      worst_norm = std::max(worst_norm, std::abs(fast.coeffs().norm() - 1.0L));
    }
  }
  return {worst_angle, worst_norm};
}

}  // namespace

TEST_CASE("fast slerp kernel matches long double slerp on 1e6 pairs incl. edge cases", "[resample][kernel]") {
  constexpr std::size_t pairs = 1'000'000;
  const auto [double_angle, double_norm] = kernel_deviation<double>(pairs);
  const auto [float_angle, float_norm] = kernel_deviation<float>(pairs);
  WARN("max deviation from long double slerp: double "
       << double(double_angle) << " rad (norm error " << double(double_norm) << "), float "
       << double(float_angle) << " rad (norm error " << double(float_norm) << ")");
  CHECK(double_angle < 1e-12L);
  CHECK(double_norm < 1e-14L);
  CHECK(float_angle < 2e-6L);
  CHECK(float_norm < 1e-6L);
}
