// magcal internals: one Eigen decomposition type per scalar for the parameter-sized matrices of
// the cold paths (the refinements' damped steps and covariances, the Cramer-Rao bound, the
// diagnostics' and alignments' excitation, the compass swing, the model choice).
//
// Why: Eigen compiles a decomposition once per fixed size, and each fixed size costs seconds of
// compile time (SelfAdjointEigenSolver + LDLT of one size: seconds at -O3); magcal needs them at
// 3, 4, 5, 6, 9 and 13 rows in every scalar and dimension, so they were a large part of every
// translation unit of instances/.
// Here each is one instantiation per scalar, on a matrix of dynamic size and fixed capacity
// (Eigen::Matrix<Scalar, Dynamic, Dynamic, ColMajor, kMaxParams, kMaxParams>): no heap, the
// storage is in the object. The fixed-size types stay where speed or exact reproducibility
// matters: the first step's Cholesky (two_step.hpp, two_step_accumulator.hpp) and the Dim x Dim
// eigen-decompositions of the fits' step two and coverage check.
//
// The results are Eigen's algorithms on the same entries; they differ from the fixed-size ones
// only in the last bits (the kernels sum in another order).
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>

namespace magcal::detail {

/// The most rows of a matrix the helpers below take: the joint refinement's 13 parameters.
inline constexpr int kMaxParams = 13;

template <typename Scalar>
using SmallMatrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor,
                                  kMaxParams, kMaxParams>;

/// Eigen's LDLT (with diagonal pivoting) of a symmetric matrix of at most kMaxParams rows; the
/// lower triangle is read. solve() returns the plain fixed-size type of its right-hand side.
template <typename Scalar>
class SmallLdlt {
 public:
  template <typename Derived>
  explicit SmallLdlt(const Eigen::MatrixBase<Derived>& a) {
    static_assert(Derived::RowsAtCompileTime <= kMaxParams &&
                      Derived::ColsAtCompileTime <= kMaxParams,
                  "SmallLdlt: at most kMaxParams rows");
    compute(SmallMatrix<Scalar>(a));
  }

  /// Eigen's info(): Success unless the factorisation met a non-finite entry.
  Eigen::ComputationInfo info() const noexcept { return ldlt_.info(); }
  /// True when the matrix is positive semi-definite (LDLT::isPositive()).
  bool isPositive() const noexcept { return ldlt_.isPositive(); }

  /// The diagonal D of the factorisation, as a vector of N entries.
  template <int N>
  Eigen::Matrix<Scalar, N, 1> vectorD() const {
    return ldlt_.vectorD();
  }

  /// The solution x of A x = b (b of fixed size).
  template <typename Derived>
  Eigen::Matrix<Scalar, Derived::RowsAtCompileTime, Derived::ColsAtCompileTime> solve(
      const Eigen::MatrixBase<Derived>& b) const {
    static_assert(Derived::RowsAtCompileTime <= kMaxParams &&
                      Derived::ColsAtCompileTime <= kMaxParams,
                  "SmallLdlt::solve: at most kMaxParams rows and columns");
    SmallMatrix<Scalar> x = b;
    solve_in_place(x);
    return x;
  }

 private:
  void compute(const SmallMatrix<Scalar>& a);
  void solve_in_place(SmallMatrix<Scalar>& x) const;

  Eigen::LDLT<SmallMatrix<Scalar>> ldlt_;
};

// Out of the class body, so not inline: a translation unit that sees an explicit instantiation
// declaration (instances/magcal_instances.hpp) compiles none of Eigen's factorisation.
template <typename Scalar>
void SmallLdlt<Scalar>::compute(const SmallMatrix<Scalar>& a) {
  ldlt_.compute(a);
}

template <typename Scalar>
void SmallLdlt<Scalar>::solve_in_place(SmallMatrix<Scalar>& x) const {
  ldlt_.solveInPlace(x);
}

/// Eigen's SelfAdjointEigenSolver of a symmetric matrix of at most kMaxParams rows (the lower
/// triangle is read): eigenvalues ascending, eigenvectors (when asked) as columns.
template <typename Scalar>
class SmallSymmetricEigen {
 public:
  template <typename Derived>
  SmallSymmetricEigen(const Eigen::MatrixBase<Derived>& a, bool vectors) {
    static_assert(Derived::RowsAtCompileTime <= kMaxParams &&
                      Derived::ColsAtCompileTime <= kMaxParams,
                  "SmallSymmetricEigen: at most kMaxParams rows");
    compute(SmallMatrix<Scalar>(a), vectors);
  }

  Eigen::ComputationInfo info() const noexcept { return es_.info(); }

  /// The eigenvalues, ascending, as a vector of N entries.
  template <int N>
  Eigen::Matrix<Scalar, N, 1> eigenvalues() const {
    return es_.eigenvalues();
  }
  /// The unit eigenvectors (column k for eigenvalue k); only when constructed with vectors.
  template <int N>
  Eigen::Matrix<Scalar, N, N> eigenvectors() const {
    return es_.eigenvectors();
  }

 private:
  void compute(const SmallMatrix<Scalar>& a, bool vectors);

  Eigen::SelfAdjointEigenSolver<SmallMatrix<Scalar>> es_;
};

template <typename Scalar>
void SmallSymmetricEigen<Scalar>::compute(const SmallMatrix<Scalar>& a, bool vectors) {
  es_.compute(a, vectors ? Eigen::ComputeEigenvectors : Eigen::EigenvaluesOnly);
}

}  // namespace magcal::detail
