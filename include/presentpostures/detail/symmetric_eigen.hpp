#pragma once

/// Eigenvalues and eigenvectors of a small fixed-size symmetric matrix by the
/// cyclic Jacobi method (Golub and Van Loan, Matrix Computations, 4th ed.,
/// Sec. 8.5.2-8.5.3: each rotation zeroes one off-diagonal pair, with the
/// smaller of the two rotation angles; sweeps until the off-diagonal part is
/// below epsilon times the matrix norm).
///
/// Why not Eigen::SelfAdjointEigenSolver: for a 4x4 matrix its
/// tridiagonalisation runs through Eigen's dynamic-size blocked Householder
/// and matrix-product kernels, about 11 s of g++ -O2 per Scalar and
/// translation unit (docs/build.md, "Compile time"); this is a few loops over
/// fixed-size matrices. Accuracy is the same kind: eigenvalues to a few
/// epsilon times the norm, eigenvectors to that over the eigenvalue gap
/// (tests/test_symmetric_eigen.cpp checks it against Eigen's solver).

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

namespace presentpostures::detail {

template <class Scalar, int N>
struct SymmetricEigen {
  Eigen::Matrix<Scalar, N, 1> values;   ///< ascending
  Eigen::Matrix<Scalar, N, N> vectors;  ///< column i: unit eigenvector of values[i]
};

/// Precondition: `matrix` symmetric and finite (only its upper triangle is read).
template <class Scalar, int N>
SymmetricEigen<Scalar, N> symmetric_eigen(const Eigen::Matrix<Scalar, N, N>& matrix) {
  static_assert(std::is_floating_point_v<Scalar> && N >= 1, "a floating-point matrix of fixed size");
  Eigen::Matrix<Scalar, N, N> a = matrix.template selfadjointView<Eigen::Upper>();
  Eigen::Matrix<Scalar, N, N> v = Eigen::Matrix<Scalar, N, N>::Identity();
  const Scalar tolerance = std::numeric_limits<Scalar>::epsilon() * a.norm();
  // Convergence is quadratic: 4x4 double matrices take 4 to 6 sweeps; the cap only
  // bounds the loop.
  for (int sweep = 0; sweep < 64; ++sweep) {
    Scalar off_diagonal = 0;
    for (int p = 0; p < N; ++p)
      for (int q = p + 1; q < N; ++q) off_diagonal += a(p, q) * a(p, q);
    if (!(std::sqrt(off_diagonal) > tolerance)) break;
    for (int p = 0; p < N - 1; ++p) {
      for (int q = p + 1; q < N; ++q) {
        if (a(p, q) == Scalar(0)) continue;
        // J = [c s; -s c] in rows and columns p, q; J^T A J has a zero at (p, q).
        const Scalar tau = (a(q, q) - a(p, p)) / (Scalar(2) * a(p, q));
        const Scalar t =
            (tau >= Scalar(0) ? Scalar(1) : Scalar(-1)) / (std::abs(tau) + std::hypot(Scalar(1), tau));
        const Scalar c = Scalar(1) / std::hypot(Scalar(1), t);
        const Scalar s = t * c;
        for (int k = 0; k < N; ++k) {
          const Scalar akp = a(k, p);
          const Scalar akq = a(k, q);
          a(k, p) = c * akp - s * akq;
          a(k, q) = s * akp + c * akq;
        }
        for (int k = 0; k < N; ++k) {
          const Scalar apk = a(p, k);
          const Scalar aqk = a(q, k);
          a(p, k) = c * apk - s * aqk;
          a(q, k) = s * apk + c * aqk;
        }
        a(p, q) = a(q, p) = Scalar(0);
        for (int k = 0; k < N; ++k) {
          const Scalar vkp = v(k, p);
          const Scalar vkq = v(k, q);
          v(k, p) = c * vkp - s * vkq;
          v(k, q) = s * vkp + c * vkq;
        }
      }
    }
  }
  // Ascending order, as Eigen's solver returns them (selection sort: N is tiny).
  SymmetricEigen<Scalar, N> result{a.diagonal(), v};
  for (int i = 0; i < N - 1; ++i) {
    int smallest = i;
    for (int j = i + 1; j < N; ++j)
      if (result.values[j] < result.values[smallest]) smallest = j;
    if (smallest == i) continue;
    std::swap(result.values[i], result.values[smallest]);
    result.vectors.col(i).swap(result.vectors.col(smallest));
  }
  return result;
}

}  // namespace presentpostures::detail
