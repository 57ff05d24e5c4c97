// detail::symmetric_eigen (cyclic Jacobi) against Eigen's SelfAdjointEigenSolver and against
// the definition (A v = lambda v, V orthonormal), on seeded random matrices and edge cases.
#include <Eigen/Eigenvalues>
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <presentpostures/detail/symmetric_eigen.hpp>
#include <random>

using presentpostures::detail::symmetric_eigen;

namespace {

template <class Scalar, int N>
Eigen::Matrix<Scalar, N, N> random_symmetric(std::mt19937_64& rng, Scalar scale) {
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  Eigen::Matrix<Scalar, N, N> m;
  for (int i = 0; i < N; ++i)
    for (int j = i; j < N; ++j) m(i, j) = m(j, i) = static_cast<Scalar>(uniform(rng)) * scale;
  return m;
}

// A v_i = lambda_i v_i, V^T V = I and ascending values, to `tolerance` relative to |A|.
template <class Scalar, int N>
void check_decomposition(const Eigen::Matrix<Scalar, N, N>& m, Scalar tolerance) {
  const auto eigen = symmetric_eigen<Scalar, N>(m);
  const Scalar norm = std::max(m.norm(), std::numeric_limits<Scalar>::min());
  for (int i = 0; i < N; ++i) {
    const Eigen::Matrix<Scalar, N, 1> v = eigen.vectors.col(i);
    CHECK((m * v - eigen.values[i] * v).norm() <= tolerance * norm);
    if (i > 0) CHECK(eigen.values[i - 1] <= eigen.values[i]);
  }
  CHECK((eigen.vectors.transpose() * eigen.vectors - Eigen::Matrix<Scalar, N, N>::Identity()).norm() <=
        tolerance);
}

template <class Scalar, int N>
void check_against_eigen(std::mt19937_64& rng, Scalar scale, Scalar tolerance) {
  const auto m = random_symmetric<Scalar, N>(rng, scale);
  check_decomposition<Scalar, N>(m, tolerance);
  const auto ours = symmetric_eigen<Scalar, N>(m);
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<Scalar, N, N>> theirs(m);
  CHECK((ours.values - theirs.eigenvalues()).norm() <= tolerance * m.norm());
  // Random matrices have distinct eigenvalues: each vector matches up to its sign.
  for (int i = 0; i < N; ++i) {
    const Scalar dot = std::abs(ours.vectors.col(i).dot(theirs.eigenvectors().col(i)));
    CHECK(std::abs(dot - Scalar(1)) <= Scalar(1e3) * tolerance);
  }
}

}  // namespace

TEST_CASE("symmetric_eigen matches Eigen's solver on random matrices", "[symmetric_eigen]") {
  std::mt19937_64 rng(20261221);
  for (int trial = 0; trial < 500; ++trial) {
    check_against_eigen<double, 2>(rng, 1.0, 1e-14);
    check_against_eigen<double, 3>(rng, 1.0, 1e-14);
    check_against_eigen<double, 4>(rng, 1.0, 1e-14);
    check_against_eigen<double, 4>(rng, 1e150, 1e-14);
    check_against_eigen<double, 4>(rng, 1e-150, 1e-14);
    check_against_eigen<float, 4>(rng, 1.0f, 1e-5f);
  }
}

TEST_CASE("symmetric_eigen: the Markley matrix of nearly equal quaternions", "[symmetric_eigen]") {
  // sum q_i q_i^T for quaternions within 1e-6 rad of one q: one eigenvalue near n, three near 0.
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 1e-6);
  const Eigen::Vector4d q = Eigen::Vector4d(0.1, -0.7, 0.3, 0.6).normalized();
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector4d qi =
        (q + Eigen::Vector4d(noise(rng), noise(rng), noise(rng), noise(rng))).normalized();
    m += qi * qi.transpose();
  }
  check_decomposition<double, 4>(m, 1e-14);
  const auto eigen = symmetric_eigen<double, 4>(m);
  CHECK(std::abs(std::abs(eigen.vectors.col(3).dot(q)) - 1.0) < 1e-10);
  // Long double oracle for the same matrix.
  const auto reference = symmetric_eigen<long double, 4>(m.cast<long double>());
  CHECK(std::abs(static_cast<double>(
                     std::abs(reference.vectors.col(3).dot(eigen.vectors.col(3).cast<long double>()))) -
                 1.0) < 1e-14);
}

TEST_CASE("symmetric_eigen edge cases", "[symmetric_eigen]") {
  SECTION("zero matrix") {
    const auto eigen = symmetric_eigen<double, 4>(Eigen::Matrix4d::Zero());
    CHECK(eigen.values.isZero(0.0));
    CHECK(eigen.vectors.isIdentity(0.0));
  }
  SECTION("diagonal, unsorted") {
    const Eigen::Vector4d diagonal(3, -1, 2, 0.5);
    const auto eigen = symmetric_eigen<double, 4>(Eigen::Matrix4d(diagonal.asDiagonal()));
    CHECK(eigen.values == Eigen::Vector4d(-1, 0.5, 2, 3));
    CHECK(std::abs(eigen.vectors(1, 0)) == 1.0);
    CHECK(std::abs(eigen.vectors(0, 3)) == 1.0);
  }
  SECTION("repeated eigenvalues: identity plus a rank-one term") {
    const Eigen::Vector4d u = Eigen::Vector4d(1, 2, -2, 4).normalized();
    const Eigen::Matrix4d m = Eigen::Matrix4d::Identity() + 5.0 * u * u.transpose();
    check_decomposition<double, 4>(m, 1e-14);
    const auto eigen = symmetric_eigen<double, 4>(m);
    CHECK(eigen.values.head<3>().isApprox(Eigen::Vector3d::Ones(), 1e-14));
    CHECK(std::abs(eigen.values[3] - 6.0) < 1e-14);
    CHECK(std::abs(std::abs(eigen.vectors.col(3).dot(u)) - 1.0) < 1e-14);
  }
  SECTION("off-diagonal far below the diagonal gap (the rotation angle underflows safely)") {
    Eigen::Matrix3d m = Eigen::Matrix3d::Zero();
    m.diagonal() << 1.0, 2.0, 1e300;
    m(0, 1) = m(1, 0) = 1e-300;
    m(1, 2) = m(2, 1) = 1e-10;
    const auto eigen = symmetric_eigen<double, 3>(m);
    CHECK(eigen.values.allFinite());
    CHECK(eigen.vectors.allFinite());
    check_decomposition<double, 3>(m, 1e-15);
  }
  SECTION("only the upper triangle is read") {
    Eigen::Matrix2d m;
    m << 2, 1, 1000, 2;  // lower triangle ignored: [2 1; 1 2], eigenvalues 1 and 3
    const auto eigen = symmetric_eigen<double, 2>(m);
    CHECK(std::abs(eigen.values[0] - 1.0) < 1e-15);
    CHECK(std::abs(eigen.values[1] - 3.0) < 1e-15);
  }
}
