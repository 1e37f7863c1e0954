// magcal internals: what every calibration model's linear first step shares, written once over
// the models' algebra (models/sphere.hpp, axis.hpp, full.hpp).
//
// A model's algebra, detail::Algebra<Model, Scalar, Dim>, provides:
// - K basis terms z(x) of a centred reading x (monomials of degree <= 2 and 1), with the index
//   of x_1 (kLinear) and of the constant (kConstant) in z, and the matrix S(d) with
//   z(x + d) = S(d) z(x) (re-centring the streaming sums);
// - the regression row of its linear first step as a sparse map of z: v = T z, where v holds
//   the P regressors and, last, the target: the first step is the least-squares solution theta
//   of v_target = v_regressors . theta (the batch fit forms v row by row, the accumulator
//   T G T' from the Gram G of z: one definition serves both);
// - extract(): step two, from theta to the calibration (a Solution in the fit's coordinates),
//   with its own checks; calibration(), first_step_states() (theta in the data's unit about the
//   sensor origin), residual_denominator() (turns the algebraic residual into |W (h-b)| - R to
//   first order) and corrected_norm2() (|W (h - b)|^2).
#pragma once

#include "magcal/core/calibration.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/status.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

namespace magcal::detail {

/// The algebra of a model; specialised in models/*.hpp.
template <typename Model, typename Scalar, int Dim>
struct Algebra;

/// One entry of the sparse map v = T z: v(row) (+)= coef * z(col). Entries are sorted by row;
/// `assign` marks the first entry of its row.
struct Term {
  int row = 0;
  int col = 0;
  int coef = 0;
  bool assign = false;
};

/// Marks the first term of each row (terms sorted by row).
template <std::size_t N>
constexpr std::array<Term, N> mark_rows(std::array<Term, N> t) {
  for (std::size_t i = 0; i < N; ++i) t[i].assign = i == 0 || t[i].row != t[i - 1].row;
  return t;
}

/// The dense map T (C x K) of an algebra's terms.
template <typename Alg>
Eigen::Matrix<typename Alg::Scalar, Alg::C, Alg::K> dense_map() {
  using Scalar = typename Alg::Scalar;
  Eigen::Matrix<Scalar, Alg::C, Alg::K> t = Eigen::Matrix<Scalar, Alg::C, Alg::K>::Zero();
  for (const Term& e : Alg::terms) t(e.row, e.col) += Scalar(e.coef);
  return t;
}

/// The regression row v = T z of the basis z, written into `out` (any writable vector
/// expression of C entries).
template <typename Alg, typename Out>
inline void regression_row(const typename Alg::BasisVector& z, Out&& out) {
  using Scalar = typename Alg::Scalar;
  for (const Term& e : Alg::terms) {
    if (e.assign) out(e.row) = Scalar(e.coef) * z(e.col);
    else out(e.row) += Scalar(e.coef) * z(e.col);
  }
}

// ---------------------------------------------------------------------------------------------
// Moments of the samples

/// Mean of the samples (one per column) and where the non-finite ones are: `first_bad` is the
/// index of the first column with a NaN or infinity (-1 if none), `finite` the number of
/// finite columns, and `mean` the mean over those. One vectorised pass when every sample is
/// finite; a second, to find the culprits, only when the first sum is not.
template <typename Scalar, int Dim>
struct SampleMean {
  Eigen::Index finite = 0;
  Eigen::Index first_bad = -1;
  Eigen::Matrix<Scalar, Dim, 1> mean = Eigen::Matrix<Scalar, Dim, 1>::Zero();
};

template <typename Scalar, int Dim>
SampleMean<Scalar, Dim> sample_mean(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples) noexcept {
  SampleMean<Scalar, Dim> m;
  const Eigen::Index n = samples.cols();
  if (n == 0) return m;
  m.mean = samples.rowwise().sum() / Scalar(n);
  m.finite = n;
  if (m.mean.allFinite()) return m;
  // Either a reading is not finite or the sum overflowed; only the first is a bad sample.
  Eigen::Matrix<Scalar, Dim, 1> sum = Eigen::Matrix<Scalar, Dim, 1>::Zero();
  m.finite = 0;
  for (Eigen::Index k = 0; k < n; ++k) {
    if (!samples.col(k).allFinite()) {
      if (m.first_bad < 0) m.first_bad = k;
      continue;
    }
    sum += samples.col(k);
    ++m.finite;
  }
  if (m.first_bad < 0) return m;  // an overflow: the caller reports it from the covariance
  m.mean = m.finite > 0 ? Eigen::Matrix<Scalar, Dim, 1>(sum / Scalar(m.finite))
                        : Eigen::Matrix<Scalar, Dim, 1>::Zero();
  return m;
}

/// Covariance of the finite samples about `m.mean` (divided by their count).
template <typename Scalar, int Dim>
Eigen::Matrix<Scalar, Dim, Dim> sample_covariance(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples,
    const SampleMean<Scalar, Dim>& m) noexcept {
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  Eigen::Matrix<Scalar, Dim, Dim> cov = Eigen::Matrix<Scalar, Dim, Dim>::Zero();
  if (m.finite == 0) return cov;
  if (m.first_bad < 0) {
    for (Eigen::Index k = 0; k < samples.cols(); ++k) {
      const Vector d = samples.col(k) - m.mean;
      cov.noalias() += d * d.transpose();
    }
  } else {
    for (Eigen::Index k = 0; k < samples.cols(); ++k) {
      if (!samples.col(k).allFinite()) continue;
      const Vector d = samples.col(k) - m.mean;
      cov.noalias() += d * d.transpose();
    }
  }
  cov /= Scalar(m.finite);
  return cov;
}

/// Sample mean and covariance (data's unit, about the centring reference) recovered from the
/// weighted Gram matrix of a model's basis.
template <typename Scalar, int Dim>
struct Moments {
  Scalar weight = Scalar(0);
  Eigen::Matrix<Scalar, Dim, 1> mean = Eigen::Matrix<Scalar, Dim, 1>::Zero();
  Eigen::Matrix<Scalar, Dim, Dim> covariance = Eigen::Matrix<Scalar, Dim, Dim>::Zero();
};

template <typename Alg, typename Gram>
Moments<typename Alg::Scalar, Alg::Dim> moments_from_gram(const Gram& g) {
  using Scalar = typename Alg::Scalar;
  constexpr int Dim = Alg::Dim, L = Alg::kLinear, O = Alg::kConstant;
  Moments<Scalar, Dim> m;
  m.weight = g(O, O);
  if (!(m.weight > Scalar(0))) return m;
  for (int i = 0; i < Dim; ++i) m.mean(i) = g(L + i, O) / m.weight;
  for (int i = 0; i < Dim; ++i)
    for (int j = 0; j < Dim; ++j)
      m.covariance(i, j) = g(L + i, L + j) / m.weight - m.mean(i) * m.mean(j);
  return m;
}

// ---------------------------------------------------------------------------------------------
// Checks shared by every model and estimator

/// Checks that the motion excites every axis: the samples' spread along their weakest principal
/// direction must be at least `min_ratio` times that along their strongest. `magnitude` is the
/// typical size of the readings (for the "all identical" test). Sets r.coverage, and `r`'s
/// status and reason when the data cannot determine a calibration (returns false then).
template <typename Scalar, int Dim, typename Result>
bool check_coverage(const Eigen::Matrix<Scalar, Dim, Dim>& covariance, Scalar magnitude,
                    Scalar min_ratio, Result& r) {
  using R = Reason<Scalar>;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<Scalar, Dim, Dim>> es(covariance);
  if (es.info() != Eigen::Success) {
    r.set(Status::NumericalFailure, R::make(ReasonCode::CovarianceFailed));
    return false;
  }
  const auto& lambda = es.eigenvalues();  // ascending
  const Scalar top = std::sqrt(std::max(lambda(Dim - 1), Scalar(0)));
  const Scalar tiny = Scalar(64) * std::numeric_limits<Scalar>::epsilon() *
                      std::max(magnitude, std::numeric_limits<Scalar>::min());
  if (!(top > tiny)) {
    r.coverage = Scalar(0);
    r.set(Status::Degenerate, R::make(ReasonCode::IdenticalSamples).counts(r.samples).values(top));
    return false;
  }
  const Scalar weakest = std::sqrt(std::max(lambda(0), Scalar(0)));
  r.coverage = weakest / top;
  if (r.coverage >= min_ratio) return true;

  const auto n = es.eigenvectors().col(0);
  int axis = 0;
  n.cwiseAbs().maxCoeff(&axis);
  if constexpr (Dim == 3) {
    const Scalar middle = std::sqrt(std::max(lambda(1), Scalar(0)));
    if (middle / top < min_ratio) {
      r.set(Status::Degenerate, R::make(ReasonCode::Colinear)
                                    .along(es.eigenvectors().col(2))
                                    .values(r.coverage, middle / top, min_ratio));
    } else if (std::abs(n(axis)) > Scalar(0.9)) {
      r.set(Status::Degenerate, R::make(ReasonCode::PlanarAxis)
                                    .on_axis(axis)
                                    .along(n)
                                    .values(r.coverage, min_ratio));
    } else {
      r.set(Status::Degenerate,
            R::make(ReasonCode::Planar).along(n).values(r.coverage, min_ratio));
    }
  } else {
    r.set(Status::Degenerate,
          R::make(ReasonCode::ColinearAxis).on_axis(axis).values(r.coverage, min_ratio));
  }
  return false;
}

/// The reciprocal condition number in the 1-norm, 1 / (|ne|_1 |ne^-1|_1), of the step-one
/// normal matrix `ne`, equilibrated to unit diagonal and factored (`llt`); 0 when the factor
/// failed. |ne^-1|_1 is computed from the factor exactly (P <= 9, so the P solves cost
/// nothing), which Eigen's LLT::rcond() only estimates (and whose estimator GCC 12 warns about
/// at P = 9). The inverse is formed one column at a time with the same vector solve step one
/// uses: a solve with the identity as a matrix right-hand side links Eigen's blocked
/// triangular-matrix solver and its heap-capable blocking (about 3 kB of a Cortex-M image;
/// scripts/baremetal.sh).
template <int P, typename Scalar, typename Llt>
Scalar inverse_condition(const Eigen::Matrix<Scalar, P, P>& ne, const Llt& llt) {
  Scalar rc = Scalar(0);
  if (llt.info() == Eigen::Success) {
    const Scalar norm = ne.cwiseAbs().colwise().sum().maxCoeff();
    Scalar inv_norm = Scalar(0);
    for (int j = 0; j < P; ++j) {
      Eigen::Matrix<Scalar, P, 1> col = Eigen::Matrix<Scalar, P, 1>::Unit(j);
      llt.solveInPlace(col);
      const Scalar c = col.cwiseAbs().sum();
      inv_norm = c > inv_norm || !std::isfinite(c) ? c : inv_norm;
    }
    rc = norm > Scalar(0) && inv_norm > Scalar(0) ? Scalar(1) / (norm * inv_norm) : Scalar(0);
    if (!std::isfinite(rc)) rc = Scalar(0);
  }
  return rc;
}

/// The normal matrix must be well conditioned: its reciprocal condition number `rc`
/// (inverse_condition()) above 100 P eps. In double that refuses a condition number past
/// ~1e12 (the regression's own past ~1e6); in float past ~1e4, where normal equations in float
/// keep no correct digit. Sets `r` (Degenerate, IllConditioned) and returns false otherwise.
template <int P, typename Scalar, typename Result>
bool check_inverse_condition(Scalar rc, Result& r) {
  const Scalar tol = Scalar(100 * P) * std::numeric_limits<Scalar>::epsilon();
  if (!(rc > tol)) {
    r.set(Status::Degenerate,
          Reason<Scalar>::make(ReasonCode::IllConditioned)
              .values(rc > Scalar(0) ? Scalar(1) / rc : std::numeric_limits<Scalar>::infinity()));
    return false;
  }
  return true;
}

/// inverse_condition() and check_inverse_condition() in one.
template <int P, typename Scalar, typename Llt, typename Result>
bool check_conditioning(const Eigen::Matrix<Scalar, P, P>& ne, const Llt& llt, Result& r) {
  return check_inverse_condition<P>(inverse_condition<P, Scalar>(ne, llt), r);
}

/// Step two and the result's calibration, field and first-step states, shared by the batch and
/// streaming solves. `theta` is the first-step solution in coordinates x = (h - origin) / scale;
/// the calibration is mapped back exactly (b = origin + scale b', R = scale R'; W is unchanged).
/// Returns false, with `r` set, when step two fails or the first-step states overflow.
template <typename Alg, typename Options, typename Result>
bool finish_step_two(const typename Alg::Theta& theta, const Options& options,
                     const typename Alg::Vector& origin, typename Alg::Scalar scale, Result& r,
                     typename Alg::Solution& sol) {
  using Scalar = typename Alg::Scalar;
  using R = Reason<Scalar>;
  if (!theta.allFinite()) {
    r.set(Status::NumericalFailure, R::make(ReasonCode::FirstStepNotFinite));
    return false;
  }
  Scalar field = options.field_strength ? *options.field_strength / scale : Scalar(0);
  if (!Alg::extract(theta, field, sol, r)) return false;
  sol.b = origin + scale * sol.b;
  field *= scale;
  r.calibration = Alg::calibration(sol);
  // A given field is reported as given: (R / s) * s need not round back to R.
  if (options.field_strength) field = *options.field_strength;
  r.field_strength = field;
  r.field_estimated = !options.field_strength.has_value();
  r.first_step = Alg::first_step_states(sol, field);
  if (r.first_step.allFinite()) return true;
  r.calibration = Calibration<Scalar, Alg::Dim>();
  r.set(Status::NumericalFailure, R::make(ReasonCode::FirstStepOverflow)
                                      .values(sol.b.cwiseAbs().maxCoeff(), field));
  return false;
}

/// Marks a finished fit Ok if every number it reports is finite; otherwise NumericalFailure
/// with the identity calibration. Shared by the batch and streaming solves.
///
/// And refuses a cloud of readings about one point (a sensor at rest, or spinning so little
/// that noise is all there is): an ellipsoid of the noise's own size fits such a cloud, leaving
/// a residual of about 0.40 of its radius (0.5 in 2-D) for a Gaussian cloud, which the checks
/// of the motion pass (the cloud is isotropic). A rotated sensor leaves its noise, a few % of
/// the field at most (measured: 0.34 at worst on 45-degree caps at 2 % noise, where the spread
/// ratio is under 0.4). Degenerate, NoiseCloud, when the spread ratio is over 0.5 and the
/// residual over a quarter of the radius.
template <typename Result>
void accept_if_finite(Result& r) {
  using Scalar = decltype(r.field_strength);
  if (std::isfinite(r.residual_rms) && std::isfinite(r.residual_max) &&
      r.calibration.correction().allFinite() && r.calibration.hard_iron().allFinite()) {
    if (r.coverage > Scalar(0.5) && r.residual_rms > Scalar(0.25) * r.field_strength) {
      r.calibration = Calibration<Scalar, std::decay_t<decltype(r.calibration)>::Dim>();
      r.set(Status::Degenerate, Reason<Scalar>::make(ReasonCode::NoiseCloud)
                                    .counts(r.samples)
                                    .values(r.residual_rms / r.field_strength, r.coverage));
      return;
    }
    r.set(Status::Ok, Reason<Scalar>::make(ReasonCode::Ok));
    return;
  }
  r.calibration = Calibration<Scalar, std::decay_t<decltype(r.calibration)>::Dim>();
  r.set(Status::NumericalFailure, Reason<Scalar>::make(ReasonCode::ResidualsOverflow));
}

/// RMS and largest |W (h - b)| - R over the samples (data's unit), a block of 32 at a time so
/// that the square roots vectorise. `norm2(h)` is |W (h - b)|^2 of one reading. With
/// `skip_non_finite`, columns with a NaN or infinity are left out (and not counted).
template <typename Scalar>
struct ResidualStats {
  Scalar rms = Scalar(0);
  Scalar max = Scalar(0);
  Eigen::Index count = 0;
};

template <typename Scalar, int Dim, typename Norm2>
ResidualStats<Scalar> magnitude_residuals(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples, Scalar field,
    const Norm2& norm2, bool skip_non_finite) noexcept {
  constexpr int kBlock = 32;
  Eigen::Array<Scalar, kBlock, 1> e;
  Scalar sum2 = 0, worst = 0;
  int m = 0;
  ResidualStats<Scalar> out;
  auto flush = [&]() {
    auto em = e.head(m);
    em = em.sqrt() - field;
    sum2 += em.square().sum();
    worst = std::max(worst, em.abs().maxCoeff());
    m = 0;
  };
  for (Eigen::Index k = 0; k < samples.cols(); ++k) {
    if (skip_non_finite && !samples.col(k).allFinite()) continue;
    e(m++) = norm2(samples.col(k));
    ++out.count;
    if (m == kBlock) flush();
  }
  if (m > 0) flush();
  out.rms = std::sqrt(sum2 / Scalar(std::max<Eigen::Index>(out.count, 1)));
  out.max = worst;
  return out;
}

}  // namespace magcal::detail
