// magcal: the batch two-step estimator of Gebre-Egziabher, Elkaim, Powell & Parkinson.
//
// Step one (eq. 14) is linear least squares in the first-step states; magcal solves it with
// Householder QR on Eigen matrices, which works on the regression matrix itself, so the
// condition number is not squared as it is with the normal equations. The rows are reduced a
// block at a time into the triangular factor (the R of [Phi | y] is updated with each block, a
// reflector per column applied only to the rows it changes), so memory stays O(1) and the fit
// never allocates; a conditioning check of the final R reports a rank deficiency instead of
// returning garbage. Step two (eq. 15-18) extracts hard iron and scale factors algebraically.
// See detail/axis_model.hpp for the algebra.
//
// Centring and scaling: the readings are centred on their mean and divided by their RMS spread
// s before the regressor is formed. Raw values in nT would put x^2 terms near 1e9 against a
// column of ones; after centring and scaling every column is O(1). The least-squares problem
// of eq. 14 is exactly invariant under this translation and scaling (the regressors and target
// map linearly onto themselves), so the result is undone exactly: b = mean + s b', R = s R'.
#pragma once

#include "magcal/detail/axis_model.hpp"
#include "magcal/fit_result.hpp"

#include <Eigen/Core>
#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <vector>

namespace magcal {

namespace detail {
template <typename Scalar, int Dim>
inline bool check_field_option(const std::optional<Scalar>& field, FitResult<Scalar, Dim>& r) {
  if (field && !(std::isfinite(*field) && *field > Scalar(0))) {
    r.set(Status::InvalidFieldStrength,
          "the reference field strength must be positive and finite (got %.6g)", double(*field));
    return false;
  }
  return true;
}
}  // namespace detail

template <typename Scalar>
struct TwoStepOptions {
  /// Reference field strength R in the data's unit: the total intensity for a 3-D triad, the
  /// horizontal intensity for a level 2-D pair. When empty, the overall scale is fixed by
  /// det(W) = 1 and R is estimated (reported in the result with field_estimated = true).
  std::optional<Scalar> field_strength;
  /// Smallest accepted ratio of the samples' spread along their weakest principal direction to
  /// that along their strongest (see FitResult::coverage). Below it the fit is refused as
  /// Degenerate: a level swing given to a 3-D fit, a sensor that hardly moved.
  Scalar min_coverage = Scalar(0.05);
};

/// The batch two-step estimator. It holds a small fixed-size workspace (a few kB) and allocates
/// nothing, whatever the number of samples.
template <typename Scalar_, int Dim_>
class TwoStep {
  static_assert(Dim_ == 2 || Dim_ == 3, "magcal: Dim must be 2 or 3");

 public:
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  static constexpr int P = detail::first_step_size<Dim>;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Samples = Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>;
  using Result = FitResult<Scalar, Dim>;
  using Options = TwoStepOptions<Scalar>;

  TwoStep() = default;

  /// Fits the axis-aligned model to `samples` (one reading per column, sensor frame, any unit;
  /// the field strength, if given, in the same unit).
  Result fit(const Eigen::Ref<const Samples>& samples, const Options& options = Options());

 private:
  static constexpr int C = P + 1;        // columns of the augmented regression [Phi | y]
  static constexpr int kBlock = 32;      // rows reduced per QR step
  Eigen::Matrix<Scalar, C, C> r_;        // upper triangular factor of [Phi | y] so far
  Eigen::Matrix<Scalar, kBlock, C> block_;  // the next rows, column-major

  /// One step of Householder QR of the stacked matrix [r_; block_], in place: afterwards r_
  /// holds the triangular factor of all rows seen so far (up to the signs of its rows) and
  /// block_ is spent. The reflector of column j touches only row j of r_ (the rows of r_ below
  /// it are zero in that column and stay so) and the rows of the block, so each is applied to
  /// those rows alone: about 2 C^2 flops per row of data. As stable as the unstructured Householder
  /// QR (same reflectors, same formulas as Eigen's makeHouseholder; tests/test_two_step.cpp
  /// compares the factor with Eigen::HouseholderQR of the whole regression).
  void householder_reduce() noexcept {
    for (int j = 0; j < C; ++j) {
      auto x = block_.col(j);
      const Scalar x0 = r_(j, j);
      const Scalar tail = x.squaredNorm();
      if (tail <= std::numeric_limits<Scalar>::min()) continue;  // nothing to annihilate
      Scalar beta = std::sqrt(x0 * x0 + tail);
      if (x0 >= Scalar(0)) beta = -beta;
      // H = I - tau v v^T with v = [1; x / (x0 - beta)] maps [x0; x] to [beta; 0].
      const Scalar inv = Scalar(1) / (x0 - beta);
      const Scalar tau = (beta - x0) / beta;
      for (int k = j + 1; k < C; ++k) {
        auto col = block_.col(k);
        const Scalar t = tau * (r_(j, k) + inv * x.dot(col));
        r_(j, k) -= t;
        col -= (t * inv) * x;
      }
      r_(j, j) = beta;
    }
  }
};


/// One-shot batch fit (allocates its workspace). `samples`: one reading per column.
template <typename Scalar, int Dim>
FitResult<Scalar, Dim> two_step_fit(const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>& samples,
                                    const TwoStepOptions<Scalar>& options = {}) {
  TwoStep<Scalar, Dim> solver;
  return solver.fit(samples, options);
}

/// One-shot batch fit of a std::vector of readings.
template <typename Scalar, int Dim>
FitResult<Scalar, Dim> two_step_fit(const std::vector<Eigen::Matrix<Scalar, Dim, 1>>& samples,
                                    const TwoStepOptions<Scalar>& options = {}) {
  const Eigen::Map<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> m(
      samples.empty() ? nullptr : samples.front().data(), Dim,
      static_cast<Eigen::Index>(samples.size()));
  TwoStep<Scalar, Dim> solver;
  return solver.fit(m, options);
}



template <typename Scalar_, int Dim_>
auto TwoStep<Scalar_, Dim_>::fit(const Eigen::Ref<const Samples>& samples, const Options& options) -> Result {
  Result r;
  const Eigen::Index n = samples.cols();
  r.samples = n;
  if (!detail::check_field_option(options.field_strength, r)) return r;
  if (!(options.min_coverage >= Scalar(0) && options.min_coverage < Scalar(1))) {
    r.set(Status::NonFiniteInput, "min_coverage must lie in [0, 1) (got %.3g)",
          double(options.min_coverage));
    return r;
  }
  if (n == 0) {
    r.set(Status::TooFewSamples, "no samples");
    return r;
  }
  // One pass for the mean, which is non-finite if any reading is (or if the sum overflows);
  // only then look for the culprit, to name it.
  const Vector mean = samples.rowwise().sum() / Scalar(n);
  if (!mean.allFinite()) {
    for (Eigen::Index k = 0; k < n; ++k) {
      if (!samples.col(k).allFinite()) {
        r.set(Status::NonFiniteInput, "sample %lld of %lld has a non-finite component",
              static_cast<long long>(k), static_cast<long long>(n));
        return r;
      }
    }
  }
  if (n < P) {
    r.set(Status::TooFewSamples, "%lld sample%s; the %d-D axis model has %d parameters",
          static_cast<long long>(n), n == 1 ? "" : "s", Dim, P);
    return r;
  }

  // Covariance about the mean (the second pass).
  Eigen::Matrix<Scalar, Dim, Dim> cov = Eigen::Matrix<Scalar, Dim, Dim>::Zero();
  for (Eigen::Index k = 0; k < n; ++k) {
    const Vector d = samples.col(k) - mean;
    cov.noalias() += d * d.transpose();
  }
  cov /= Scalar(n);
  if (!cov.allFinite() || !mean.allFinite()) {
    r.set(Status::NumericalFailure,
          "the readings overflow %s arithmetic (largest |value| %.3g): rescale the unit",
          sizeof(Scalar) == 4 ? "float" : "double", double(samples.cwiseAbs().maxCoeff()));
    return r;
  }
  if (!detail::check_coverage<Scalar, Dim>(cov, mean.norm() + std::sqrt(cov.trace()),
                                           options.min_coverage, r))
    return r;

  // Centre and scale, then form eq. 14 (target x_1^2, regressors of detail::paper_map) and
  // reduce it by Householder QR, a block of rows at a time: r_ holds the triangular factor R of
  // [Phi | y] so far, block_ the next rows. The workspace is fixed, so the whole fit needs O(1)
  // memory and no heap, and the R it ends with is that of the full regression (up to row signs).
  const Scalar s = std::sqrt(cov.trace() / Scalar(Dim));
  const Scalar inv_s = Scalar(1) / s;
  r_.setZero();
  for (Eigen::Index k = 0; k < n; k += kBlock) {
    const int m = static_cast<int>(std::min<Eigen::Index>(kBlock, n - k));
    for (int row = 0; row < m; ++row) {
      const Vector x = (samples.col(k + row) - mean) * inv_s;
      block_(row, 0) = Scalar(2) * x(0);
      for (int i = 1; i < Dim; ++i) {
        block_(row, 2 * i - 1) = -x(i) * x(i);
        block_(row, 2 * i) = Scalar(2) * x(i);
      }
      block_(row, P - 1) = Scalar(1);
      block_(row, P) = x(0) * x(0);  // the target, as the last column of the augmented matrix
    }
    if (m < kBlock) block_.bottomRows(kBlock - m).setZero();  // the last, partial block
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
    if (!detail::check_conditioning<Scalar, Dim>(llt, r)) return r;
  }
  Eigen::Matrix<Scalar, P, 1> theta = r_.template block<P, 1>(0, P);
  rp.template triangularView<Eigen::Upper>().solveInPlace(theta);

  Scalar field = options.field_strength ? *options.field_strength / s : Scalar(0);
  Vector b, a;
  if (!detail::extract<Scalar, Dim>(theta, field, b, a, r)) return r;
  b = mean + s * b;
  field *= s;
  r.calibration = Calibration<Scalar, Dim>::from_scale_factors(b, a);
  // A given field is reported as given: (R / s) * s need not round back to R.
  if (options.field_strength) field = *options.field_strength;
  r.field_strength = field;
  r.field_estimated = !options.field_strength.has_value();
  r.first_step = detail::first_step_states<Scalar, Dim>(b, a, field);
  if (!detail::first_step_finite(b, field, r)) return r;

  // Residuals of the calibrated magnitude, exact, a block at a time (so the square roots
  // vectorise); the block's first column is free again once the QR is done.
  Scalar sum2 = 0, worst = 0;
  const Vector w = a.cwiseInverse();
  auto e = block_.col(0).array();
  for (Eigen::Index k = 0; k < n; k += kBlock) {
    const int m = static_cast<int>(std::min<Eigen::Index>(kBlock, n - k));
    for (int j = 0; j < m; ++j) e(j) = w.cwiseProduct(samples.col(k + j) - b).squaredNorm();
    auto em = e.head(m);
    em = em.sqrt() - field;
    sum2 += em.square().sum();
    worst = std::max(worst, em.abs().maxCoeff());
  }
  r.residual_rms = std::sqrt(sum2 / Scalar(n));
  r.residual_max = worst;
  r.residual_max_known = true;
  detail::accept_if_finite(r);
  return r;
}

using TwoStep2f = TwoStep<float, 2>;
using TwoStep2d = TwoStep<double, 2>;
using TwoStep3f = TwoStep<float, 3>;
using TwoStep3d = TwoStep<double, 3>;

}  // namespace magcal
