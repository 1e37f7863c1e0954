// magcal: the batch two-step estimator of Gebre-Egziabher, Elkaim, Powell & Parkinson, over any
// calibration model (models/tags.hpp: model::Axis, the paper's, by default; model::Sphere;
// model::Full).
//
// Step one (the paper's eq. 14 for the axis model; each model's linear first step in
// models/*.hpp) is linear least squares in the first-step states, solved as
// TwoStepOptions::solver says. By default (Auto) from its normal equations: the model's
// distinct moments summed by the accumulator's block kernel (detail/moments.hpp) about the mean
// of a few samples spread through the data, scaled by the RMS spread, equilibrated and factored,
// then, where their condition number calls for it, one step of iterative refinement against the
// residual of the samples themselves; and by the QR below where that condition number says the
// normal equations would lose more digits than the step restores (past 1 / sqrt(eps)), or where
// they refuse the data (docs/theory/numerics.md has the thresholds and what they were measured
// against). The QR (solver QR) is Householder QR on Eigen matrices, which works on the
// regression matrix itself, so the condition number is not squared as it is with the normal
// equations. The rows are reduced a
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
#include "magcal/detail/moments.hpp"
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
  using Theta = typename Algebra::Theta;
  using Sums = detail::MomentSums<Algebra>;
  static constexpr int C = Algebra::C;   // columns of the augmented regression [Phi | y]
  static constexpr int kBlock = 128;     // rows reduced per QR step
  static constexpr int L = Eigen::internal::packet_traits<Scalar>::size;  // SIMD lanes
  static_assert(kBlock % L == 0, "magcal: the QR block must be whole SIMD packets");
  /// The checks of the samples themselves before a fit (non-finite, overflow, coverage), with
  /// their mean and covariance; false with `r` set when one refuses.
  static bool check_samples(const Eigen::Ref<const Samples>& samples, const Options& options, Result& r,
                            Vector& mean, Eigen::Matrix<Scalar, Dim, Dim>& cov);
  /// The QR solve (solver QR, and Auto's fallback).
  Result fit_qr(const Eigen::Ref<const Samples>& samples, const Options& options, Result r);
  /// The normal-equations solve (solver Normal and Auto). True when `r` holds the answer; false
  /// (Auto only) when the QR is to be taken instead: the normal equations refused or would
  /// lose digits, or the samples need the QR path's checks to say what is wrong with them.
  static bool fit_normal(const Eigen::Ref<const Samples>& samples, const Options& options, Result& r);
  /// One pass over the samples: sum over k of phi_k (y_k - phi_k' theta), phi_k and y_k the
  /// first step's regressors and target of x_k = (h_k - origin) * inv_scale.
  static Theta residual_gradient(const Eigen::Ref<const Samples>& samples, const Vector& origin,
                                 Scalar inv_scale, const Theta& theta) noexcept;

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
  if (const InvalidOption<Scalar> bad = invalid_option(options)) {
    r.set(Status::InvalidOption, R::make(ReasonCode::TwoStepInvalidOption).invalid(bad));
    return r;
  }
  if (n == 0) {
    r.set(Status::TooFewSamples, R::make(ReasonCode::NoSamples));
    return r;
  }
  if (options.solver != TwoStepSolver::QR && n >= P && fit_normal(samples, options, r)) return r;
  return fit_qr(samples, options, r);
}

template <typename Scalar_, int Dim_, typename Model_>
bool TwoStep<Scalar_, Dim_, Model_>::check_samples(const Eigen::Ref<const Samples>& samples,
                                                   const Options& options, Result& r, Vector& mean,
                                                   Eigen::Matrix<Scalar, Dim, Dim>& cov) {
  using R = Reason<Scalar>;
  const Eigen::Index n = samples.cols();
  const auto m = detail::sample_mean<Scalar, Dim>(samples);
  if (m.first_bad >= 0) {
    r.set(Status::NonFiniteInput, R::make(ReasonCode::NonFiniteSample).counts(m.first_bad, n));
    return false;
  }
  if (n < P) {
    r.set(Status::TooFewSamples, R::make(ReasonCode::TooFewSamples).counts(n, P));
    return false;
  }
  mean = m.mean;
  cov = detail::sample_covariance<Scalar, Dim>(samples, m);
  if (!cov.allFinite() || !mean.allFinite()) {
    r.set(Status::NumericalFailure,
          R::make(ReasonCode::ReadingsOverflow).values(samples.cwiseAbs().maxCoeff()));
    return false;
  }
  return detail::check_coverage<Scalar, Dim>(cov, mean.norm() + std::sqrt(cov.trace()),
                                             options.min_coverage, r);
}

template <typename Scalar_, int Dim_, typename Model_>
auto TwoStep<Scalar_, Dim_, Model_>::fit_qr(const Eigen::Ref<const Samples>& samples,
                                            const Options& options, Result r) -> Result {
  const Eigen::Index n = samples.cols();
  Vector mean;
  Eigen::Matrix<Scalar, Dim, Dim> cov;
  if (!check_samples(samples, options, r, mean, cov)) return r;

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
  Theta theta = r_.template block<P, 1>(0, P);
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

template <typename Scalar_, int Dim_, typename Model_>
bool TwoStep<Scalar_, Dim_, Model_>::fit_normal(const Eigen::Ref<const Samples>& samples,
                                                const Options& options, Result& out) {
  using R = Reason<Scalar>;
  const bool forced = options.solver == TwoStepSolver::Normal;
  const Eigen::Index n = samples.cols();
  Result r = out;
  // Auto hands every refusal to the QR path, which words it from the samples themselves; Normal
  // keeps its own, but for bad samples, which the QR path's checks name.
  auto refuse_samples = [&]() {
    if (!forced) return false;
    Vector mean;
    Eigen::Matrix<Scalar, Dim, Dim> cov;
    if (check_samples(samples, options, r, mean, cov))
      r.set(Status::NumericalFailure, R::make(ReasonCode::SumsOverflow));
    out = r;
    return true;
  };

  // The reference the moments are summed about: the mean of about kProbe samples spread
  // evenly through the data. Close to the mean of all (a few % of their spread), so the columns
  // x and x^2 of the basis are nearly orthogonal, whatever the order of the samples.
  constexpr Eigen::Index kProbe = 64;
  const Eigen::Index stride = std::max<Eigen::Index>(1, n / kProbe);
  Vector origin = Vector::Zero();
  Eigen::Index probed = 0;
  for (Eigen::Index k = 0; k < n; k += stride) {
    if (!samples.col(k).allFinite()) continue;
    origin += samples.col(k);
    ++probed;
  }
  if (probed == 0) return refuse_samples();
  origin /= Scalar(probed);
  if (!origin.allFinite()) return refuse_samples();

  // The moments of x = h - origin, by the accumulator's block kernel (the same sums, in the
  // same blocks, as TwoStepAccumulator::add() of the whole matrix).
  Sums sums;
  constexpr int Chunk = Sums::Chunk;
  static_assert(L == Sums::L, "magcal: the block kernel's lanes are the SIMD width");
  Eigen::Index k = 0;
  while (n - k >= L) {
    const int c = int(std::min<Eigen::Index>(Chunk, (n - k) / L * L));
    sums.add_sums(Sums::chunk_sums(samples, k, c, origin, nullptr), c, c);
    k += c;
  }
  for (; k < n; ++k) {
    std::array<Scalar, Dim> x;
    if (!Sums::centred(samples.col(k), origin, x)) return refuse_samples();
    sums.add(x, Scalar(1));
  }
  Eigen::Matrix<Scalar, Algebra::K, Algebra::K> g = sums.gram();
  if (!g.allFinite()) return refuse_samples();  // a reading not finite, or the sums overflow

  // Mean and covariance from the moments; the checks of the motion.
  const auto m = detail::moments_from_gram<Algebra>(g);
  if (!detail::check_coverage<Scalar, Dim>(
          m.covariance, (origin + m.mean).norm() + std::sqrt(std::max(m.covariance.trace(), Scalar(0))),
          options.min_coverage, r)) {
    if (!forced) return false;
    out = r;
    return true;
  }

  // Scaled by the RMS spread s, as the QR path scales (x / s): the entry of basis terms a and b
  // by s^-(deg a + deg b). Exact but for the rounding of each product.
  const Scalar s = std::sqrt(m.covariance.trace() / Scalar(Dim));
  const Scalar inv_s = Scalar(1) / s;
  {
    std::array<Scalar, Algebra::K> f;
    for (int a = 0; a < Algebra::K; ++a) {
      const detail::Monomial mono = Algebra::basis_terms[std::size_t(a)].m[0];
      f[std::size_t(a)] = mono.i < 0 ? Scalar(1) : (mono.j < 0 ? inv_s : inv_s * inv_s);
    }
    for (int a = 0; a < Algebra::K; ++a)
      for (int b = 0; b < Algebra::K; ++b) g(a, b) *= f[std::size_t(a)] * f[std::size_t(b)];
  }

  // The normal equations of step one, equilibrated to unit diagonal (as the accumulator's).
  const Eigen::Matrix<Scalar, C, Algebra::K> t = detail::dense_map<Algebra>();
  const Eigen::Matrix<Scalar, C, Algebra::K> tg = t.lazyProduct(g);
  const Eigen::Matrix<Scalar, C, C> gv = tg.lazyProduct(t.transpose());
  Eigen::Matrix<Scalar, P, 1> d;
  for (int j = 0; j < P; ++j) {
    if (!(gv(j, j) > Scalar(0))) {
      if (!forced) return false;
      r.set(Status::Degenerate, R::make(ReasonCode::ZeroRegressor));
      out = r;
      return true;
    }
    d(j) = Scalar(1) / std::sqrt(gv(j, j));
  }
  const Eigen::Matrix<Scalar, P, P> ne = d.asDiagonal() * gv.template topLeftCorner<P, P>() * d.asDiagonal();
  const Eigen::LLT<Eigen::Matrix<Scalar, P, P>> llt(ne);
  const Scalar rc = detail::inverse_condition<P, Scalar>(ne, llt);
  // Auto's limit: a condition number past 1 / sqrt(eps) (6.7e7 in double, 2.9e3 in float),
  // where the normal equations keep under half the digits; one step of refinement then no
  // longer brings the solution to the QR's (its error after the step is about (kappa eps)^2
  // of the solution's size, eps at the limit).
  if (!forced && !(rc * std::sqrt(Scalar(1) / std::numeric_limits<Scalar>::epsilon()) > Scalar(1)))
    return false;
  if (!detail::check_inverse_condition<P>(rc, r)) {
    out = r;
    return true;
  }
  const Eigen::Matrix<Scalar, P, 1> rhs = gv.template topRightCorner<P, 1>();
  Theta theta = d.asDiagonal() * llt.solve(d.asDiagonal() * rhs);

  // One step of iterative refinement: the residual of the samples themselves (not of the
  // moments) against theta, and the correction the same factor gives for it. In float always;
  // in double past a condition number of 1e-14 / eps (45), below which the normal equations'
  // own error is already that of the QR.
  if (sizeof(Scalar) < 8 || !(rc * Scalar(1e-14) > std::numeric_limits<Scalar>::epsilon())) {
    const Theta grad = residual_gradient(samples, origin, inv_s, theta);
    theta += d.asDiagonal() * llt.solve(d.asDiagonal() * grad);
  }

  typename Algebra::Solution sol;
  if (!detail::finish_step_two<Algebra>(theta, options, origin, s, r, sol)) {
    if (!forced) return false;
    out = r;
    return true;
  }
  const auto res = detail::magnitude_residuals<Scalar, Dim>(
      samples, r.field_strength, Algebra::corrected_norm2(r.calibration), false);
  r.residual_rms = res.rms;
  r.residual_max = res.max;
  r.residual_max_known = true;
  detail::accept_if_finite(r);
  if (!forced && !r.ok()) return false;
  out = r;
  return true;
}

template <typename Scalar_, int Dim_, typename Model_>
auto TwoStep<Scalar_, Dim_, Model_>::residual_gradient(const Eigen::Ref<const Samples>& samples,
                                                       const Vector& origin, Scalar inv_scale,
                                                       const Theta& theta) noexcept -> Theta {
  constexpr int Chunk = Sums::Chunk, K = Algebra::K;
  using Lane = Eigen::Array<Scalar, L, 1>;
  const Eigen::Index n = samples.cols();
  Theta total = Theta::Zero();
  Eigen::Array<Scalar, Chunk, Dim> xt;
  Eigen::Index k = 0;
  // A chunk at a time (centred, scaled and transposed: a row per axis), the lanes summed into
  // the total after each, so that no lane sums more than Chunk / L samples.
  while (n - k >= L) {
    const int c = int(std::min<Eigen::Index>(Chunk, (n - k) / L * L));
    for (int j = 0; j < c; ++j)
      for (int a = 0; a < Dim; ++a) xt(j, a) = (samples(a, k + j) - origin(a)) * inv_scale;
    std::array<Lane, P> acc;
    for (auto& v : acc) v.setZero();
    for (int q = 0; q < c; q += L) {
      std::array<Lane, Dim> x;
      for (int a = 0; a < Dim; ++a) x[std::size_t(a)] = xt.col(a).template segment<L>(q);
      std::array<Lane, K> z;
      for (int a = 0; a < K; ++a) {
        const detail::BasisTerm& bt = Algebra::basis_terms[std::size_t(a)];
        Lane v = Lane::Zero();
        for (int u = 0; u < bt.count; ++u) {
          const detail::Monomial mono = bt.m[std::size_t(u)];
          if (mono.i < 0) v += Scalar(1);
          else if (mono.j < 0) v += x[std::size_t(mono.i)];
          else v += x[std::size_t(mono.i)] * x[std::size_t(mono.j)];
        }
        z[std::size_t(a)] = v;
      }
      std::array<Lane, C> row;
      for (const detail::Term& e : Algebra::terms) {
        if (e.assign) row[std::size_t(e.row)] = Scalar(e.coef) * z[std::size_t(e.col)];
        else row[std::size_t(e.row)] += Scalar(e.coef) * z[std::size_t(e.col)];
      }
      Lane e = row[std::size_t(P)];
      for (int p = 0; p < P; ++p) e -= theta(p) * row[std::size_t(p)];
      for (int p = 0; p < P; ++p) acc[std::size_t(p)] += row[std::size_t(p)] * e;
    }
    for (int p = 0; p < P; ++p) total(p) += acc[std::size_t(p)].sum();
    k += c;
  }
  for (; k < n; ++k) {
    const Vector x = (samples.col(k) - origin) * inv_scale;
    Eigen::Matrix<Scalar, C, 1> row;
    detail::regression_row<Algebra>(Algebra::basis(x), row);
    const Scalar e = row(P) - row.template head<P>().dot(theta);
    total += e * row.template head<P>();
  }
  return total;
}

using TwoStep2f = TwoStep<float, 2>;
using TwoStep2d = TwoStep<double, 2>;
using TwoStep3f = TwoStep<float, 3>;
using TwoStep3d = TwoStep<double, 3>;

}  // namespace magcal
