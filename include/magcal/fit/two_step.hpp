// magcal: the batch two-step estimator of Gebre-Egziabher, Elkaim, Powell & Parkinson, over any
// calibration model (models/tags.hpp: model::Axis, the paper's, by default; model::Sphere;
// model::Full).
//
// Step one (the paper's eq. 14 for the axis model; each model's linear first step in
// models/*.hpp) is linear least squares in the first-step states; magcal solves it with
// Householder QR on Eigen matrices, which works on the regression matrix itself, so the
// condition number is not squared as it is with the normal equations. The rows are reduced a
// block at a time into the triangular factor (the R of [Phi | y] is updated with each block, a
// reflector per column applied only to the rows it changes), so memory stays O(1) and the fit
// never allocates; a conditioning check of the final R reports a rank deficiency instead of
// returning garbage. Step two (eq. 15-18 for the axis model) extracts the calibration
// algebraically.
//
// Centring and scaling: the readings are centred on their mean and divided by their RMS spread
// s before the regressor is formed. Raw values in nT would put x^2 terms near 1e9 against a
// column of ones; after centring and scaling every column is O(1). The least-squares problem
// of every model is exactly invariant under this translation and scaling (the regressors and
// target map linearly onto themselves), so the result is undone exactly: b = mean + s b',
// R = s R', W unchanged.
#pragma once

#include "magcal/core/options.hpp"
#include "magcal/detail/linear_model.hpp"
#include "magcal/fit/fit_result.hpp"
#include "magcal/models/axis.hpp"
#include "magcal/models/full.hpp"
#include "magcal/models/sphere.hpp"

#include <Eigen/Core>
#include <Eigen/Cholesky>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

namespace magcal {

/// The batch two-step estimator of `Model`. It holds a fixed-size workspace (128 rows of the
/// regression: 2 to 11 kB, `magcal_sizes` prints them) and allocates nothing, whatever the
/// number of samples.
template <typename Scalar_, int Dim_, typename Model_ = model::Axis>
class TwoStep {
  static_assert(Dim_ == 2 || Dim_ == 3, "magcal: Dim must be 2 or 3");

 public:
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  using Model = Model_;
  using Algebra = detail::Algebra<Model, Scalar, Dim>;
  static constexpr int P = Algebra::P;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Samples = Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>;
  using Result = FitResult<Scalar, Dim, Model>;
  using Options = TwoStepOptions<Scalar>;

  TwoStep() = default;

  /// Fits the model to `samples` (one reading per column, sensor frame, any unit; the field
  /// strength, if given, in the same unit).
  Result fit(const Eigen::Ref<const Samples>& samples, const Options& options = Options());

 private:
  static constexpr int C = Algebra::C;   // columns of the augmented regression [Phi | y]
  static constexpr int kBlock = 128;     // rows reduced per QR step
  static constexpr int L = Eigen::internal::packet_traits<Scalar>::size;  // SIMD lanes
  static_assert(kBlock % L == 0, "magcal: the QR block must be whole SIMD packets");
  Eigen::Matrix<Scalar, C, C> r_;        // upper triangular factor of [Phi | y] so far
  Eigen::Matrix<Scalar, kBlock, C> block_;  // the next rows, column-major

  /// One step of Householder QR of the stacked matrix [r_; block_], in place: afterwards r_
  /// holds the triangular factor of all rows seen so far (up to the signs of its rows) and
  /// block_ is spent. The reflector of column j touches only row j of r_ (the rows of r_ below
  /// it are zero in that column and stay so) and the rows of the block, so each is applied to
  /// those rows alone: about 2 C^2 flops per row of data. As stable as the unstructured Householder
  /// QR (same reflectors, same formulas as Eigen's makeHouseholder; tests/test_two_step.cpp
  /// compares the factor with Eigen::HouseholderQR of the whole regression).
  void householder_reduce() noexcept { reduce_column<0>(); }

  /// The reflector of column j, applied to the columns right of it in two passes over the
  /// block: one forms the dot products of column j with each of them and with itself, in SIMD
  /// lanes side by side, and one subtracts the multiples of column j. (A dot product and an
  /// update per column, one column at a time, read column j twice per column and wait on each
  /// reduction: measured slower.) The blocks are 128 rows: the reflector's square root,
  /// divisions and horizontal sums wait on each other, once per column per block, which
  /// shorter blocks pay more often.
  template <int j>
  void reduce_column() noexcept {
    if constexpr (j < C) {
      using Lane = Eigen::Array<Scalar, L, 1>;
      constexpr int W = C - 1 - j;  // columns right of j
      auto x = block_.col(j);
      std::array<Lane, W + 1> acc;  // x . col(j + 1 + k) for k < W, then x . x
      for (auto& v : acc) v.setZero();
      for (int p = 0; p < kBlock; p += L) {
        const Lane xp = x.array().template segment<L>(p);
        for (int k = 0; k < W; ++k)
          acc[std::size_t(k)] += xp * block_.col(j + 1 + k).array().template segment<L>(p);
        acc[std::size_t(W)] += xp * xp;
      }
      const Scalar x0 = r_(j, j);
      const Scalar tail = acc[std::size_t(W)].sum();
      if (!(tail <= std::numeric_limits<Scalar>::min())) {  // else nothing to annihilate (NaN goes on)
        Scalar beta = std::sqrt(x0 * x0 + tail);
        if (x0 >= Scalar(0)) beta = -beta;
        // H = I - tau v v^T with v = [1; x / (x0 - beta)] maps [x0; x] to [beta; 0].
        const Scalar inv = Scalar(1) / (x0 - beta);
        const Scalar tau = (beta - x0) / beta;
        if constexpr (W > 0) {
          std::array<Scalar, W> step;
          for (int k = 0; k < W; ++k) {
            const Scalar t = tau * (r_(j, j + 1 + k) + inv * acc[std::size_t(k)].sum());
            r_(j, j + 1 + k) -= t;
            step[std::size_t(k)] = t * inv;
          }
          for (int p = 0; p < kBlock; p += L) {
            const Lane xp = x.array().template segment<L>(p);
            for (int k = 0; k < W; ++k)
              block_.col(j + 1 + k).array().template segment<L>(p) -= step[std::size_t(k)] * xp;
          }
        }
        r_(j, j) = beta;
      }
      reduce_column<j + 1>();
    }
  }
};

/// One-shot batch fit (allocates its workspace). `samples`: one reading per column.
template <typename Scalar, int Dim, typename Model = model::Axis>
FitResult<Scalar, Dim, Model> two_step_fit(
    const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>& samples,
    const TwoStepOptions<Scalar>& options = {}) {
  TwoStep<Scalar, Dim, Model> solver;
  return solver.fit(samples, options);
}

/// One-shot batch fit of a std::vector of readings.
template <typename Scalar, int Dim, typename Model = model::Axis>
FitResult<Scalar, Dim, Model> two_step_fit(
    const std::vector<Eigen::Matrix<Scalar, Dim, 1>>& samples,
    const TwoStepOptions<Scalar>& options = {}) {
  const Eigen::Map<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> m(
      samples.empty() ? nullptr : samples.front().data(), Dim,
      static_cast<Eigen::Index>(samples.size()));
  TwoStep<Scalar, Dim, Model> solver;
  return solver.fit(m, options);
}

template <typename Scalar_, int Dim_, typename Model_>
auto TwoStep<Scalar_, Dim_, Model_>::fit(const Eigen::Ref<const Samples>& samples,
                                         const Options& options) -> Result {
  using R = Reason<Scalar>;
  Result r;
  const Eigen::Index n = samples.cols();
  r.samples = n;
  if (!detail::check_options(options, r)) return r;
  if (n == 0) {
    r.set(Status::TooFewSamples, R::make(ReasonCode::NoSamples));
    return r;
  }
  const auto m = detail::sample_mean<Scalar, Dim>(samples);
  if (m.first_bad >= 0) {
    r.set(Status::NonFiniteInput, R::make(ReasonCode::NonFiniteSample).counts(m.first_bad, n));
    return r;
  }
  if (n < P) {
    r.set(Status::TooFewSamples, R::make(ReasonCode::TooFewSamples).counts(n, P));
    return r;
  }
  const Vector mean = m.mean;
  const Eigen::Matrix<Scalar, Dim, Dim> cov = detail::sample_covariance<Scalar, Dim>(samples, m);
  if (!cov.allFinite() || !mean.allFinite()) {
    r.set(Status::NumericalFailure,
          R::make(ReasonCode::ReadingsOverflow).values(samples.cwiseAbs().maxCoeff()));
    return r;
  }
  if (!detail::check_coverage<Scalar, Dim>(cov, mean.norm() + std::sqrt(cov.trace()),
                                           options.min_coverage, r))
    return r;

  // Centre and scale, then form the model's regression (the target as the last column) and
  // reduce it by Householder QR, a block of rows at a time: r_ holds the triangular factor R of
  // [Phi | y] so far, block_ the next rows. The workspace is fixed, so the whole fit needs O(1)
  // memory and no heap, and the R it ends with is that of the full regression (up to row signs).
  const Scalar s = std::sqrt(cov.trace() / Scalar(Dim));
  const Scalar inv_s = Scalar(1) / s;
  r_.setZero();
  for (Eigen::Index k = 0; k < n; k += kBlock) {
    const int rows = static_cast<int>(std::min<Eigen::Index>(kBlock, n - k));
    for (int row = 0; row < rows; ++row) {
      const Vector x = (samples.col(k + row) - mean) * inv_s;
      detail::regression_row<Algebra>(Algebra::basis(x), block_.row(row));
    }
    if (rows < kBlock) block_.bottomRows(kBlock - rows).setZero();  // the last, partial block
    householder_reduce();
  }
  // Rank: the conditioning of R^T R, equilibrated, by the test the accumulator applies to its
  // normal equations (so that batch and streaming fits refuse the same data).
  const Eigen::Matrix<Scalar, P, P> rp = r_.template topLeftCorner<P, P>();
  {
    Eigen::Matrix<Scalar, P, P> rtr = rp.transpose() * rp;
    const Eigen::Matrix<Scalar, P, 1> d = rtr.diagonal().cwiseMax(std::numeric_limits<Scalar>::min()).cwiseSqrt().cwiseInverse();
    rtr = d.asDiagonal() * rtr * d.asDiagonal();
    const Eigen::LLT<Eigen::Matrix<Scalar, P, P>> llt(rtr);
    if (!detail::check_conditioning<P, Scalar>(rtr, llt, r)) return r;
  }
  typename Algebra::Theta theta = r_.template block<P, 1>(0, P);
  rp.template triangularView<Eigen::Upper>().solveInPlace(theta);

  typename Algebra::Solution sol;
  if (!detail::finish_step_two<Algebra>(theta, options, mean, s, r, sol)) return r;

  // Residuals of the calibrated magnitude, exact.
  const auto res = detail::magnitude_residuals<Scalar, Dim>(
      samples, r.field_strength, Algebra::corrected_norm2(r.calibration), false);
  r.residual_rms = res.rms;
  r.residual_max = res.max;
  r.residual_max_known = true;
  detail::accept_if_finite(r);
  return r;
}

using TwoStep2f = TwoStep<float, 2>;
using TwoStep2d = TwoStep<double, 2>;
using TwoStep3f = TwoStep<float, 3>;
using TwoStep3d = TwoStep<double, 3>;

}  // namespace magcal
