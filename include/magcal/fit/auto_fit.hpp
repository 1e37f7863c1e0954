// magcal: automatic choice of the calibration model (sphere, axis or full) for the motion seen.
//
// Default criterion (ModelCriterion::Evidence, with the refinement's prior on): the candidates
// are maximum a posteriori fits, compared by their Laplace-approximated evidence
//     log E = -C_data / (2 sigma^2) - chi2_prior / 2 + (log det C_post - log det C_prior) / 2
// (MacKay 1992, eq. 2.12; sigma^2 the richest Ok candidate's noise variance, common to all; the
// last term the Occam factor of the parameters the samples determine). The simplest Ok model is
// kept unless a richer one's log E exceeds it by evidence_margin; an Ok candidate whose
// refinement did not end in a MAP fit (its two-step fit kept) has no evidence and is not
// chosen. The weights w_m = E_m / sum E
// widen the chosen hard iron's covariance by the positive part of sum_m w_m (C_b,m + d_m d_m' -
// C_b) over the other candidates (d_m = b_m - b): the expected squared error of the chosen b
// under the weighted models, so a close choice reports what it left out
// (docs/theory/model-choice.md). Without a prior, or with ModelCriterion::FTest, the F tests
// below decide.
//
// Every candidate is fitted by the two-step and, by default, refined by maximum likelihood
// (refine.hpp). Criterion: an F test of each richer model's fit against the simpler one's. The
// three models are nested (sphere: A = s I; axis: A diagonal; full: A symmetric); with C the
// cost of a fit, N samples and p parameters,
//     F = ((C_simple - C_rich) / q) / (C_rich / (N - p_rich)),   q = p_rich - p_simple,
// is about F(q, N - p_rich) distributed when the simpler model is right, and the richer model
// is chosen when F exceeds the (1 - level) quantile (for the sample sizes of a calibration,
// N - p in the hundreds or more, the quantile is chi2_q(1 - level) / q, which is what magcal
// uses; it is slightly liberal below N ~ 100). Full against axis has q = Dim (Dim - 1) / 2 (the
// off-diagonal of A), axis against sphere q = Dim - 1. The order is full first, then axis, then
// sphere: the richest model that fits significantly better, and whose fit is Ok.
//
// The levels weigh what each wrong choice costs (measured on the benchmark's random-pole grid,
// bench/models.cpp; docs/results/):
// - Full against axis (and against sphere): a full model chosen for an axis-aligned truth costs
//   the variance of its extra parameters, which on a narrow cap is many times the axis model's
//   (an order of magnitude more hard-iron variance on a 45-degree cap): a few chance choices at
//   the 1 % level there double the RMS error. So, when both refinements report a covariance, the level is
//   alpha / sqrt(inflation), inflation = tr C_b(full) / tr C_b(simple) >= 1 (the ratio of the
//   hard irons' variances; 1 on a full sphere, where the test is the plain one). The stricter
//   level would miss real soft iron whose fit moves the hard iron: the full model is also taken
//   when the F test passes at alpha itself and the two hard irons differ by more than the full
//   model's uncertainty, (b_simple - b_full)' C_b(full)^-1 (b_simple - b_full) > chi2_Dim(1 -
//   alpha) (a Hausman-type test; C_b(full) alone, not the difference of the covariances, so it
//   errs towards the simpler model).
// - Axis against sphere, at alpha_scales (5 % by default): equal scale factors are rare in a real
//   sensor and a sphere chosen for an axis truth carries the scale-factor differences into the
//   hard iron, while the axis model's extra Dim - 1 scale factors cost little; at 1 % the sphere
//   was chosen for 41 % of the axis truths on 120-degree arcs at 2 % noise.
//
// The cost C: when both fits of a pair are refined, the refinement's final cost (the sum of
// squared residuals in the sensor's unit, normal to the ellipsoid: the likelihood, so the test
// is the likelihood-ratio test; with a robust loss, the sum of the loss, an approximation);
// otherwise the sum of the squared geometric residuals |W (h_k - b)| - R of the two-step fits
// (and no covariance: the plain levels).
//
// Why not the two-step's parameters against their uncertainty: the two-step full model's
// algebraic fit is biased on partial coverage, by far more than its variance (measured on
// 45-degree caps about random poles at 0.5 % noise, N = 600: hard-iron errors of ~0.4 R against a
// first-order standard deviation of ~0.02 R, with off-diagonal terms of 0.03-0.1 for a truth
// that has none); a Wald test of those terms took that bias for signal. The refinement removes
// the bias, and its F test on the likelihood is the test of the extra parameters against their
// uncertainty, to first order.
//
// Spikes (AutoOptions::spikes, on by default when the refinement's loss is None): a least-squares
// fit is pulled by a few gross readings, a robust loss costs efficiency on partial coverage, so
// the robust loss is used where the data ask for it. The plain fit's residuals r_k = |W (h_k -
// b)| - R are standardised by s = 1.4826 median |r_k| (consistent for Gaussian noise, and a
// model error, smooth over the directions, does not reach many s) and counted beyond
// threshold x s (6 by default: spikes are gross errors; a real recording's tail of model error
// reaches 4-6 s, BROAD trials 32 and 33 having 21 and 6 of 16,000 residuals beyond 4 s and none
// beyond 6). Clean Gaussian residuals exceed it with probability p = erfc(threshold / sqrt 2)
// each (2.0e-9 at 6), so their count is about Poisson(N p); spikes are found when the count
// passes the largest one that distribution reaches with probability above `level` (1e-3: at 6 s
// one residual below N = 5e5, two at 10^6 and 10^7, four at 10^8). Then the
// fit is made again with `loss` (Cauchy by default: a robust start, then the loss; its weights
// fall to nothing for gross errors, where Huber's keep a bounded pull that a narrow cap's weakly
// determined directions follow: docs/theory/refinement.md); auto_fit() tests the richest Ok
// candidate and refits all three at the richest refit's robust scale, so that the choice
// compares fits of one loss (the evidence then takes the noise variance from the robust fit's
// scale, not from its cost, which the spikes inflate). The test and whether it refitted are kept
// in refinement.spikes (and AutoFitResult::spikes).
#pragma once

#include "magcal/core/option_check.hpp"
#include "magcal/detail/small_dense.hpp"
#include "magcal/fit/diagnostics.hpp"
#include "magcal/fit/fit_result.hpp"
#include "magcal/fit/quality.hpp"
#include "magcal/fit/refine.hpp"
#include "magcal/fit/two_step.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

namespace magcal {

/// How auto_fit() compares the candidates (header comment).
enum class ModelCriterion : std::uint8_t {
  /// The Laplace-approximated evidence of each model with the refinement's prior, when every
  /// compared fit is refined with a prior and a covariance; otherwise the F tests.
  Evidence,
  /// The F tests of the likelihoods (inflation-weighted levels and the shift test).
  FTest,
};

constexpr const char* to_string(ModelCriterion c) noexcept {
  return c == ModelCriterion::Evidence ? "evidence" : "f_test";
}

/// Robust where the data ask for it (header comment, "Spikes"): when the refinement's loss is
/// None, the plain fit's residuals are tested for spikes and, when they are found, the fit is
/// made again with `loss` (a robust start, then the loss).
template <typename Scalar>
struct SpikeOptions {
  bool detect = true;
  /// A residual beyond `threshold` robust scales (1.4826 x the median |r_k|) counts (>= 2).
  Scalar threshold = Scalar(6);
  /// The test's false-alarm probability on clean Gaussian readings, in (0, 0.5].
  Scalar level = Scalar(1e-3);
  Loss loss = Loss::Cauchy;  ///< of the refit: Cauchy or Huber
};

template <typename Scalar>
struct AutoOptions {
  TwoStepOptions<Scalar> fit;             ///< the options every candidate is fitted with
  DiagnosticOptions<Scalar> diagnostics;  ///< for the chosen model's diagnostics
  /// Significance level of the soft-iron tests (full against axis, full against sphere), in
  /// (0, 0.5]; divided by the square root of the hard-iron variance inflation when the
  /// candidates are refined (header comment). Out of range: Status::InvalidOption.
  Scalar alpha = Scalar(0.01);
  /// Significance level of the scale-factor test (axis against sphere), in (0, 0.5].
  Scalar alpha_scales = Scalar(0.05);
  /// Weigh the soft-iron tests' level by the hard-iron variance inflation and add the
  /// hard-iron shift test (header comment); false gives the plain F test at `alpha`.
  bool weigh_inflation = true;
  /// Refine every candidate by maximum likelihood (refine.hpp) before the tests. A candidate
  /// whose refinement is not Ok keeps its two-step fit (its `refinement` says what happened).
  bool refine = true;
  /// The refinement's options (loss, tolerances); its prior on (the physical defaults), so the
  /// candidates are maximum a posteriori fits and the evidence can compare them.
  RefineOptions<Scalar> refinement = RefineOptions<Scalar>::maximum_a_posteriori();
  ModelCriterion criterion = ModelCriterion::Evidence;
  /// The log Bayes factor a richer model needs over the chosen simpler one (> 0 favours the
  /// simpler model; >= 0).
  Scalar evidence_margin = Scalar(1);
  /// Carry the model choice's uncertainty into the chosen fit's hard-iron covariance (the
  /// candidates' evidence weights; header comment).
  bool model_uncertainty = true;
  QualityOptions<Scalar> quality;    ///< the limits of the chosen model's gates (quality.hpp)
  /// The spike test and the robust refit it may ask for (refine only; refinement.loss None).
  SpikeOptions<Scalar> spikes;
};

/// The first of AutoOptions' own levels out of (0, 0.5] (index -1: none), from the table of
/// their checks (the refinement's options have their own: invalid_option(RefineOptions)).
template <typename Scalar>
InvalidOption<Scalar> invalid_option(const AutoOptions<Scalar>& options) noexcept {
  using O = AutoOptions<Scalar>;
  static constexpr OptionCheck<O, Scalar> table[] = {
      {"alpha",
       [](const O& o, Scalar& v) noexcept {
         return (v = o.alpha) > Scalar(0) && v <= Scalar(0.5);
       }},
      {"alpha_scales",
       [](const O& o, Scalar& v) noexcept {
         return (v = o.alpha_scales) > Scalar(0) && v <= Scalar(0.5);
       }},
      {"evidence_margin",
       [](const O& o, Scalar& v) noexcept {
         return detail::finite_at_least(v = o.evidence_margin, Scalar(0));
       }},
      {"criterion",
       [](const O& o, Scalar& v) noexcept {
         v = Scalar(static_cast<int>(o.criterion));
         return o.criterion == ModelCriterion::Evidence || o.criterion == ModelCriterion::FTest;
       }},
      {"spikes.threshold",
       [](const O& o, Scalar& v) noexcept {
         return detail::finite_at_least(v = o.spikes.threshold, Scalar(2));
       }},
      {"spikes.level",
       [](const O& o, Scalar& v) noexcept {
         return (v = o.spikes.level) > Scalar(0) && v <= Scalar(0.5);
       }},
      {"spikes.loss",
       [](const O& o, Scalar& v) noexcept {
         v = Scalar(static_cast<int>(o.spikes.loss));
         return o.spikes.loss == Loss::Huber || o.spikes.loss == Loss::Cauchy;
       }},
  };
  return first_invalid_option(table, options);
}

/// One test of a richer model against a simpler one: the F statistic, its critical value at
/// `level`, the extra parameters q, and whether it was computed (both fits Ok). For the
/// soft-iron tests with refined candidates, also the hard-iron variance inflation that set
/// `level`, and the hard-iron shift test (header comment).
template <typename Scalar>
struct ModelTest {
  bool computed = false;
  Scalar statistic = Scalar(0);
  Scalar critical = Scalar(0);       ///< chi2_q(1 - level) / q
  int extra_parameters = 0;
  Scalar level = Scalar(0);          ///< the significance level of `critical`
  Scalar inflation = Scalar(1);      ///< tr C_b(rich) / tr C_b(simple), at least 1; 1 if unknown
  Scalar base_critical = Scalar(0);  ///< the critical value at the unweighted alpha
  bool shift_computed = false;
  Scalar shift = Scalar(0);          ///< (b_simple - b_rich)' C_b(rich)^-1 (b_simple - b_rich)
  Scalar shift_critical = Scalar(0); ///< chi2_Dim(1 - alpha)
  bool shift_significant() const noexcept { return shift_computed && shift > shift_critical; }
  /// The F test's verdict (whatever the criterion).
  bool f_significant() const noexcept {
    return computed && (statistic > critical || (statistic > base_critical && shift_significant()));
  }
  /// log E_rich - log E_simple, the Laplace-approximated evidences (header comment), when both
  /// fits have one (`evidence_computed`).
  bool evidence_computed = false;
  Scalar log_bayes_factor = Scalar(0);
  Scalar evidence_margin = Scalar(0);  ///< the margin it was compared with
  /// The verdict of the criterion used: the Bayes factor beyond the margin when it was
  /// computed, else the F test.
  bool significant() const noexcept {
    return evidence_computed ? log_bayes_factor > evidence_margin : f_significant();
  }
};

template <typename Scalar, int Dim>
struct AutoFitResult {
  FitResult<Scalar, Dim, model::Sphere> sphere;
  FitResult<Scalar, Dim, model::Axis> axis;
  FitResult<Scalar, Dim, model::Full> full;
  Model chosen = Model::AxisAligned;
  ModelTest<Scalar> axis_vs_sphere;  ///< unequal scale factors
  ModelTest<Scalar> full_vs_axis;    ///< soft iron (off-diagonal distortion)
  /// Full against sphere, computed only when the axis candidate failed (nested as well).
  ModelTest<Scalar> full_vs_sphere;
  Diagnostics<Scalar, Dim> diagnostics;  ///< of the chosen model
  Quality<Scalar> quality;               ///< the chosen model's gates and verdict (quality.hpp)
  /// The criterion that made the choice (Evidence only when every Ok candidate had one).
  ModelCriterion criterion = ModelCriterion::FTest;
  /// Laplace-approximated log evidence of sphere, axis, full (criterion Evidence; a candidate
  /// not Ok has -infinity), and their normalised weights exp(log E) / sum.
  std::array<Scalar, 3> log_evidence{{Scalar(0), Scalar(0), Scalar(0)}};
  std::array<Scalar, 3> model_weight{{Scalar(0), Scalar(0), Scalar(0)}};
  /// The chosen fit's hard-iron covariance was widened by what the choice left out (header
  /// comment): the other candidates' weights times their covariance and offset from it.
  bool hard_iron_widened = false;
  /// The spike test on the richest Ok candidate (AutoOptions::spikes; not computed when the
  /// loss was given): when it found spikes, every candidate was fitted with the robust loss.
  SpikeTest<Scalar> spikes;

  Status status() const noexcept { return visit([](const auto& r) { return r.status; }); }
  bool ok() const noexcept { return status() == Status::Ok; }
  const char* reason() const noexcept { return visit([](const auto& r) { return r.reason(); }); }
  const Calibration<Scalar, Dim>& calibration() const noexcept {
    return visit([](const auto& r) -> const Calibration<Scalar, Dim>& { return r.calibration; });
  }
  /// Calls f with the chosen model's FitResult.
  template <typename F>
  decltype(auto) visit(F&& f) const {
    if (chosen == Model::Full) return f(full);
    if (chosen == Model::Sphere) return f(sphere);
    return f(axis);
  }
};

namespace detail {
/// Upper tail of chi-square with k = 1..9 degrees of freedom at x (Abramowitz & Stegun 26.4.4,
/// 26.4.5: the finite sums for integer k), in double.
inline double chi2_upper_tail(double x, int k) {
  if (!(x > 0)) return 1.0;
  const double h = 0.5 * x;
  double term, sum;
  if (k % 2 == 0) {
    term = 1.0;
    sum = 1.0;
    for (int i = 1; i < k / 2; ++i) sum += (term *= h / i);
    return std::exp(-h) * sum;
  }
  term = std::sqrt(h) / 0.886226925452758014;  // h^(1/2) / Gamma(3/2)
  sum = 0.0;
  for (int i = 1; i <= (k - 1) / 2; ++i) {
    sum += term;
    term *= h / (i + 0.5);
  }
  return std::erfc(std::sqrt(h)) + std::exp(-h) * sum;
}

/// The (1 - alpha) quantile of chi-square with dof (1..9) degrees of freedom, by bisection of
/// its tail (to 1e-9 relative; A & S Table 26.8 gives 6.635 for dof 1 at 1 %, 11.345 for 3).
template <typename Scalar>
Scalar chi2_critical(int dof, Scalar alpha) {
  const int k = std::min(std::max(dof, 1), 9);
  const double a = std::min(std::max(double(alpha), 1e-300), 0.5);
  double lo = 0.0, hi = 16.0;
  while (chi2_upper_tail(hi, k) > a && hi < 1e4) hi *= 2.0;
  for (int it = 0; it < 200 && hi - lo > 1e-9 * hi; ++it) {
    const double mid = 0.5 * (lo + hi);
    (chi2_upper_tail(mid, k) > a ? lo : hi) = mid;
  }
  return Scalar(0.5 * (lo + hi));
}

template <typename Scalar, int Dim, typename Model>
Scalar hard_iron_variance(const FitResult<Scalar, Dim, Model>& r) {
  return r.covariance.diagonal().template head<Dim>().sum();
}

/// The F test of the Ok fits `rich` (p_rich parameters) against `simple` at level alpha; with
/// `weigh` and both covariances known, the level weighed by the hard-iron variance inflation
/// and the shift test added (header comment).
template <typename Scalar, int Dim, typename Rich, typename Simple>
ModelTest<Scalar> f_test(const FitResult<Scalar, Dim, Rich>& rich,
                         const FitResult<Scalar, Dim, Simple>& simple, int q, int p_rich,
                         Scalar alpha, bool weigh) {
  ModelTest<Scalar> t;
  t.extra_parameters = q;
  t.level = alpha;
  if (!rich.ok() || !simple.ok() || rich.samples <= p_rich) return t;
  const Scalar n = Scalar(rich.samples);
  const bool refined = rich.refinement.refined && simple.refinement.refined;
  const Scalar rss_rich =
      refined ? rich.refinement.final_cost : rich.residual_rms * rich.residual_rms * n;
  const Scalar rss_simple =
      refined ? simple.refinement.final_cost : simple.residual_rms * simple.residual_rms * n;
  const Scalar noise = rss_rich / (n - Scalar(p_rich));
  t.statistic = noise > Scalar(0) ? ((rss_simple - rss_rich) / Scalar(q)) / noise
                                  : (rss_simple > rss_rich ? std::numeric_limits<Scalar>::max()
                                                           : Scalar(0));
  t.base_critical = chi2_critical<Scalar>(q, alpha) / Scalar(q);
  t.critical = t.base_critical;
  t.computed = std::isfinite(t.statistic);
  if (!weigh || !refined || !rich.covariance_known || !simple.covariance_known) return t;
  const Scalar v_rich = hard_iron_variance(rich), v_simple = hard_iron_variance(simple);
  if (!(v_rich > Scalar(0)) || !(v_simple > Scalar(0)) || !std::isfinite(v_rich) ||
      !std::isfinite(v_simple))
    return t;
  t.inflation = std::max(Scalar(1), v_rich / v_simple);
  t.level = alpha / std::sqrt(t.inflation);
  t.critical = chi2_critical<Scalar>(q, t.level) / Scalar(q);
  const Eigen::Matrix<Scalar, Dim, Dim> cb = rich.covariance.template topLeftCorner<Dim, Dim>();
  const detail::SmallLdlt<Scalar> ldlt(cb);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return t;
  const Eigen::Matrix<Scalar, Dim, 1> d =
      simple.calibration.hard_iron() - rich.calibration.hard_iron();
  const Scalar shift = d.dot(ldlt.solve(d));
  if (!std::isfinite(shift)) return t;
  t.shift = shift;
  t.shift_critical = chi2_critical<Scalar>(Dim, alpha);
  t.shift_computed = true;
  return t;
}

/// The Laplace-approximated log evidence of a refined MAP fit `r` (header comment) at the noise
/// variance `variance` common to the compared models, with the prior `prior` it was refined
/// under; false when `r` is not Ok, or has no prior or no covariance.
template <typename Scalar, int Dim, typename Model>
bool log_evidence(const FitResult<Scalar, Dim, Model>& r, Scalar variance,
                  const RefinePrior<Scalar>& prior, Scalar& out) {
  constexpr int P = Model::template parameters<Dim>;
  constexpr int Q = P - Dim;
  const auto& s = r.refinement;
  if (!r.ok() || !s.refined || !s.prior || !r.covariance_known || !s.log_det_known ||
      !(s.prior_variance > Scalar(0)) || !(variance > Scalar(0)))
    return false;
  // In the refinement's own parameters: with the field estimated, `covariance` is singular
  // along the scale that the renormalisation fixed (RefineSummary::log_det_posterior).
  const Scalar log_det_post = s.log_det_posterior;
  const Scalar sb = prior.hard_iron * r.field_strength;
  Scalar log_det_prior = Scalar(Dim) * std::log(sb * sb);
  if constexpr (std::is_same_v<Model, model::Full>)
    log_det_prior += Scalar(Dim) * std::log(prior.scale * prior.scale) +
                     Scalar(Q - Dim) * std::log(prior.cross * prior.cross);
  else
    log_det_prior += Scalar(Q) * std::log(prior.scale * prior.scale);
  const Scalar data_cost = s.final_cost - s.prior_cost;
  const Scalar chi2_prior = s.prior_cost / s.prior_variance;
  out = -data_cost / (Scalar(2) * variance) - Scalar(0.5) * chi2_prior +
        Scalar(0.5) * (log_det_post - log_det_prior);
  return std::isfinite(out);
}

/// Widens the hard-iron block of `chosen`'s covariance by the positive part of `delta` (the
/// symmetric Dim x Dim matrix of auto_fit(): what the model choice left out). Returns whether
/// it changed.
template <typename Scalar, int Dim, typename Model>
bool widen_hard_iron(FitResult<Scalar, Dim, Model>& chosen,
                     const Eigen::Matrix<Scalar, Dim, Dim>& delta) {
  using M = Eigen::Matrix<Scalar, Dim, Dim>;
  const M sym = Scalar(0.5) * (delta + delta.transpose());
  if (!sym.allFinite()) return false;
  const SmallSymmetricEigen<Scalar> es(sym, true);
  if (es.info() != Eigen::Success) return false;
  const Eigen::Matrix<Scalar, Dim, 1> ev = es.template eigenvalues<Dim>().cwiseMax(Scalar(0));
  if (!(ev.maxCoeff() > Scalar(0))) return false;
  const M v = es.template eigenvectors<Dim>();
  chosen.covariance.template topLeftCorner<Dim, Dim>() += v * ev.asDiagonal() * v.transpose();
  return true;
}

/// The largest count c of `n` clean Gaussian residuals beyond `threshold` standard deviations
/// that is reached with probability above `level` (P(X > c) <= level), X Poisson with mean
/// n erfc(threshold / sqrt 2) (the binomial's limit for so small a probability); in double.
inline std::int64_t spike_critical(std::int64_t n, double threshold, double level) noexcept {
  const double lambda = double(n) * std::erfc(threshold / std::sqrt(2.0));
  if (!(lambda > 0.0)) return 0;
  // The upper tail summed from far above the mean down (no cancellation), then the cumulative
  // sum from the top until it passes `level`.
  const double top = lambda + 40.0 * std::sqrt(lambda) + 60.0;
  const std::int64_t cmax = static_cast<std::int64_t>(top);
  double tail = 0.0;
  for (std::int64_t c = cmax; c >= 0; --c) {
    const double log_pmf = -lambda + double(c) * std::log(lambda) - std::lgamma(double(c) + 1.0);
    tail += std::exp(log_pmf);  // P(X >= c)
    if (tail > level) return c;  // P(X > c) = P(X >= c + 1) <= level
  }
  return 0;
}

/// The spike test (SpikeTest) of `fit` on `samples`.
template <typename Scalar, int Dim, typename Model>
SpikeTest<Scalar> spike_test(const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples,
                             const FitResult<Scalar, Dim, Model>& fit,
                             const SpikeOptions<Scalar>& options) noexcept {
  SpikeTest<Scalar> t;
  t.threshold = options.threshold;
  t.level = options.level;
  if (!fit.ok()) return t;
  const auto& cal = fit.calibration;
  const Scalar field = fit.field_strength;
  auto resid = [&](Eigen::Index k, Scalar& v) {
    const Eigen::Matrix<Scalar, Dim, 1> h = samples.col(k);
    if (!h.allFinite()) return false;
    v = cal.apply(h).norm() - field;
    return std::isfinite(v);
  };
  t.scale = Scalar(1.4826) * median_abs<Scalar>(samples.cols(), resid);
  if (!(t.scale > Scalar(0)) || !std::isfinite(t.scale)) return t;
  const Scalar limit = t.threshold * t.scale;
  Scalar v = Scalar(0);
  for (Eigen::Index k = 0; k < samples.cols(); ++k) {
    if (!resid(k, v)) continue;
    ++t.readings;
    if (std::abs(v) > limit) ++t.count;
  }
  t.critical = spike_critical(t.readings, double(t.threshold), double(t.level));
  t.computed = true;
  return t;
}

/// The spike test applies: asked for, the refinement on, its loss plain.
template <typename Scalar>
bool spikes_apply(const AutoOptions<Scalar>& options) noexcept {
  return options.spikes.detect && options.refine && options.refinement.loss == Loss::None;
}

/// `options` with the refit's robust loss.
template <typename Scalar>
AutoOptions<Scalar> robust_options(const AutoOptions<Scalar>& options) noexcept {
  AutoOptions<Scalar> robust = options;
  robust.refinement.loss = options.spikes.loss;
  return robust;
}

/// model_fit() without the spike test (what auto_fit() fits each candidate with): the
/// two-step fit of `Model`, refined when options.refine (from a robust start when
/// options.refinement.loss is set). A refinement that reached its iteration limit is kept (its
/// estimate has the higher likelihood; the result is Ok and refinement.termination says
/// max_iterations); one that failed otherwise (a singular information) gives the two-step fit
/// with the refinement's summary (refinement.refined false).
template <typename Model, typename Scalar, int Dim>
FitResult<Scalar, Dim, Model> model_fit_once(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples,
    const AutoOptions<Scalar>& options) {
  auto start = TwoStep<Scalar, Dim, Model>().fit(samples, options.fit);
  if constexpr (!std::is_same_v<Model, model::Sphere>) {
    // On a narrow cap the linear step of the axis and full models can fit a quadric that is
    // not an ellipsoid where the sphere model's is one; with a prior the refinement can start
    // from the sphere's offset and common scale instead (as refine()'s second start does).
    if (!start.ok() && start.status == Status::NotAnEllipsoid && options.refine &&
        options.refinement.prior.enabled) {
      const auto sphere = TwoStep<Scalar, Dim, model::Sphere>().fit(samples, options.fit);
      if (sphere.ok() && sphere.field_strength > Scalar(0)) {
        FitResult<Scalar, Dim, Model> s;
        s.status = Status::Ok;
        s.samples = sphere.samples;
        s.rejected = sphere.rejected;
        s.coverage = sphere.coverage;
        s.field_strength = sphere.field_strength;
        s.field_estimated = sphere.field_estimated;
        s.residual_rms = sphere.residual_rms;
        s.calibration = Calibration<Scalar, Dim>(sphere.calibration.hard_iron(),
                                                 sphere.calibration.correction(), Model::kind);
        const auto summary = start.refinement;
        auto refined = refine<Model>(samples, s, options.refinement);
        if (refined.ok() || refined.status == Status::NotConverged) {
          refined.set(Status::Ok, Reason<Scalar>::make(ReasonCode::OkRefined)
                                      .counts(refined.refinement.iterations,
                                              refined.refinement.outliers));
          return refined;
        }
        start.refinement = summary;
      }
    }
  }
  if (!options.refine || !start.ok()) return start;
  const auto& ro = options.refinement;
  if (ro.loss != Loss::None && ro.robust_start_iterations > 0)
    start = robust_two_step<Model>(samples, start, options.fit, ro.robust_start_iterations);
  auto refined = refine<Model>(samples, start, ro);
  refined.refinement.start_reweightings = start.refinement.start_reweightings;
  if (refined.ok()) return refined;
  if (refined.status == Status::NotConverged) {
    refined.set(Status::Ok, Reason<Scalar>::make(ReasonCode::OkRefined)
                                .counts(refined.refinement.iterations, refined.refinement.outliers));
    return refined;
  }
  const auto summary = refined.refinement;
  start.refinement = summary;
  start.refinement.refined = false;
  return start;
}

}  // namespace detail

/// One model's fit as auto_fit() makes it (detail::model_fit_once()), tested for spikes when
/// the refinement's loss is plain (AutoOptions::spikes: the test is kept in
/// refinement.spikes) and, when they are found, fitted again with options.spikes.loss; should
/// that refit fail, the plain fit is kept (its spike test says it was found).
template <typename Model, typename Scalar, int Dim>
FitResult<Scalar, Dim, Model> model_fit(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples,
    const AutoOptions<Scalar>& options) {
  auto plain = detail::model_fit_once<Model, Scalar, Dim>(samples, options);
  if (!detail::spikes_apply(options) || !plain.ok()) return plain;
  const SpikeTest<Scalar> test = detail::spike_test(samples, plain, options.spikes);
  plain.refinement.spikes = test;
  if (!test.found()) return plain;
  auto robust = detail::model_fit_once<Model, Scalar, Dim>(samples, detail::robust_options(options));
  if (!robust.ok()) return plain;
  robust.refinement.spikes = test;
  robust.refinement.spikes.refitted = true;
  return robust;
}

/// Fits the sphere, axis and full models to `samples` (one reading per column, sensor frame,
/// data's unit) and chooses one by the F tests of the header comment. Uses fixed-size Eigen
/// types only; no heap (tests/test_no_malloc.cpp runs it under Eigen's allocation guard). An
/// `alpha` or `alpha_scales` outside (0, 0.5] gives Status::InvalidOption (AutoInvalidOption),
/// and so does a refinement option out of its range when options.refine (RefineInvalidOption).
template <typename Scalar, int Dim>
AutoFitResult<Scalar, Dim> auto_fit(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples,
    const AutoOptions<Scalar>& options = {}) {
  AutoFitResult<Scalar, Dim> out;
  auto refuse = [&out, &samples, &options](const Reason<Scalar>& why) {
    out.sphere.set(Status::InvalidOption, why);
    out.axis.set(Status::InvalidOption, why);
    out.full.set(Status::InvalidOption, why);
    out.chosen = Model::AxisAligned;
    out.quality = assess(out.axis, out.diagnostics, samples, options.quality);
    return out;
  };
  if (const InvalidOption<Scalar> bad = invalid_option(options))
    return refuse(Reason<Scalar>::make(ReasonCode::AutoInvalidOption).invalid(bad));
  if (options.refine) {  // else every candidate would keep its two-step fit, silently
    if (const InvalidOption<Scalar> bad = invalid_option(options.refinement))
      return refuse(Reason<Scalar>::make(ReasonCode::RefineInvalidOption).invalid(bad));
  }
  out.sphere = detail::model_fit_once<model::Sphere, Scalar, Dim>(samples, options);
  out.axis = detail::model_fit_once<model::Axis, Scalar, Dim>(samples, options);
  out.full = detail::model_fit_once<model::Full, Scalar, Dim>(samples, options);
  if (detail::spikes_apply(options)) {
    // One test for all three, on the richest Ok candidate's residuals (the least of them model
    // error); when it finds spikes every candidate is fitted again with the robust loss, so the
    // choice compares like with like.
    SpikeTest<Scalar> test;
    if (out.full.ok()) test = detail::spike_test(samples, out.full, options.spikes);
    else if (out.axis.ok()) test = detail::spike_test(samples, out.axis, options.spikes);
    else if (out.sphere.ok()) test = detail::spike_test(samples, out.sphere, options.spikes);
    if (test.found()) {
      // At one robust scale, the richest Ok refit's (unless given): the candidates' losses
      // are then one loss, and their costs compare in the evidence.
      AutoOptions<Scalar> robust = detail::robust_options(options);
      auto adopt_scale = [&robust](const auto& r) {
        Scalar& scale = robust.refinement.loss_scale;
        if (!(scale > Scalar(0)) && r.ok() && r.refinement.refined && r.refinement.scale > Scalar(0))
          scale = r.refinement.scale;
      };
      auto full = detail::model_fit_once<model::Full, Scalar, Dim>(samples, robust);
      adopt_scale(full);
      auto axis = detail::model_fit_once<model::Axis, Scalar, Dim>(samples, robust);
      adopt_scale(axis);
      auto sphere = detail::model_fit_once<model::Sphere, Scalar, Dim>(samples, robust);
      if (sphere.ok() || axis.ok() || full.ok()) {  // else the plain fits stay
        out.sphere = sphere;
        out.axis = axis;
        out.full = full;
        test.refitted = true;
      }
    }
    out.sphere.refinement.spikes = test;
    out.axis.refinement.spikes = test;
    out.full.refinement.spikes = test;
    out.spikes = test;
  }
  constexpr int p_sphere = model::Sphere::parameters<Dim>;
  constexpr int p_axis = model::Axis::parameters<Dim>;
  constexpr int p_full = model::Full::parameters<Dim>;
  const bool weigh = options.weigh_inflation;
  out.full_vs_axis =
      detail::f_test(out.full, out.axis, p_full - p_axis, p_full, options.alpha, weigh);
  out.axis_vs_sphere = detail::f_test(out.axis, out.sphere, p_axis - p_sphere, p_axis,
                                      options.alpha_scales, false);

  if (!out.axis.ok())
    out.full_vs_sphere =
        detail::f_test(out.full, out.sphere, p_full - p_sphere, p_full, options.alpha, weigh);

  // The evidence of each Ok candidate, at the noise variance of the richest Ok one.
  bool evidence = options.criterion == ModelCriterion::Evidence && options.refine &&
                  options.refinement.prior.enabled;
  if (evidence) {
    // With a robust loss, the noise variance its residuals imply (the M-estimator's), not the
    // cost per degree of freedom: the spikes' share of the cost would inflate it and discount
    // the data against the Occam factors, keeping too simple a model.
    auto noise_of = [](const auto& r) {
      constexpr int p = std::decay_t<decltype(r)>::Parameters;
      const auto& s = r.refinement;
      if (s.loss != Loss::None) return s.noise_sigma * s.noise_sigma;
      return r.samples > p ? (s.final_cost - s.prior_cost) / Scalar(r.samples - p) : Scalar(0);
    };
    Scalar variance = Scalar(0);
    if (out.full.ok()) variance = noise_of(out.full);
    else if (out.axis.ok()) variance = noise_of(out.axis);
    else if (out.sphere.ok()) variance = noise_of(out.sphere);
    const auto& pr = options.refinement.prior;
    constexpr Scalar none = -std::numeric_limits<Scalar>::infinity();
    out.log_evidence = {{none, none, none}};
    // An Ok candidate without evidence takes no part: its refinement did not end in a MAP fit
    // (its two-step fit kept), the prior was skipped (a start whose scale factors lie outside
    // [0.2, 5]) or its posterior is singular. Such a fit once sent the whole choice to the F
    // tests below, which took it with a hard iron 275 field strengths off (bench/trust.hpp: a
    // soft truth, 45-degree cap, N = 1000), and again on a spiked log (tests/test_auto.cpp).
    auto refined = [](const auto& r) { return r.ok() && r.refinement.refined; };
    int have = 0;
    have += refined(out.sphere) && detail::log_evidence(out.sphere, variance, pr, out.log_evidence[0]);
    have += refined(out.axis) && detail::log_evidence(out.axis, variance, pr, out.log_evidence[1]);
    have += refined(out.full) && detail::log_evidence(out.full, variance, pr, out.log_evidence[2]);
    evidence = have > 0;
  }
  if (evidence) {
    out.criterion = ModelCriterion::Evidence;
    const Scalar top = *std::max_element(out.log_evidence.begin(), out.log_evidence.end());
    Scalar total = Scalar(0);
    for (int m = 0; m < 3; ++m) total += (out.model_weight[m] = std::exp(out.log_evidence[m] - top));
    for (auto& w : out.model_weight) w /= total;
    auto bayes = [&](ModelTest<Scalar>& t, int rich, int simple) {
      if (!std::isfinite(out.log_evidence[rich]) || !std::isfinite(out.log_evidence[simple])) return;
      t.evidence_computed = true;
      t.log_bayes_factor = out.log_evidence[rich] - out.log_evidence[simple];
      t.evidence_margin = options.evidence_margin;
    };
    bayes(out.full_vs_axis, 2, 1);
    bayes(out.axis_vs_sphere, 1, 0);
    if (!out.axis.ok()) bayes(out.full_vs_sphere, 2, 0);
    // The simplest Ok model, replaced by each richer one whose evidence exceeds the kept one's
    // by the margin.
    int best = -1;
    for (int m = 0; m < 3; ++m)
      if (std::isfinite(out.log_evidence[m]) &&
          (best < 0 || out.log_evidence[m] > out.log_evidence[best] + options.evidence_margin))
        best = m;
    out.chosen = best == 0 ? Model::Sphere : (best == 1 ? Model::AxisAligned : Model::Full);
    if (options.model_uncertainty) {
      // What the choice left out: sum over the other candidates m of w_m (C_b,m + d_m d_m' -
      // C_b), d_m = b_m - b (header comment).
      using M = Eigen::Matrix<Scalar, Dim, Dim>;
      const Eigen::Matrix<Scalar, Dim, 1> b = out.calibration().hard_iron();
      const M cb = out.visit(
          [](const auto& r) -> M { return r.covariance.template topLeftCorner<Dim, Dim>(); });
      M delta = M::Zero();
      auto add = [&](const auto& r, int m) {
        if (m == best || !r.ok() || !(out.model_weight[m] > Scalar(0))) return;
        const Eigen::Matrix<Scalar, Dim, 1> d = r.calibration.hard_iron() - b;
        delta += out.model_weight[m] *
                 (M(r.covariance.template topLeftCorner<Dim, Dim>()) + d * d.transpose() - cb);
      };
      add(out.sphere, 0);
      add(out.axis, 1);
      add(out.full, 2);
      if (best == 0) out.hard_iron_widened = detail::widen_hard_iron(out.sphere, delta);
      else if (best == 1) out.hard_iron_widened = detail::widen_hard_iron(out.axis, delta);
      else out.hard_iron_widened = detail::widen_hard_iron(out.full, delta);
    }
  } else {
    // The richest model that fits significantly better than the simpler ones that fit; a model
    // is also taken when every simpler one failed. When nothing fits, the axis model's refusal
    // is the one reported.
    out.criterion = ModelCriterion::FTest;
    const bool full_better = out.axis.ok() ? out.full_vs_axis.significant()
                                           : (!out.sphere.ok() || out.full_vs_sphere.significant());
    if (out.full.ok() && full_better)
      out.chosen = Model::Full;
    else if (out.axis.ok() && (out.axis_vs_sphere.significant() || !out.sphere.ok()))
      out.chosen = Model::AxisAligned;
    else if (out.sphere.ok()) out.chosen = Model::Sphere;
    else out.chosen = Model::AxisAligned;
  }

  if (out.chosen == Model::Full)
    out.diagnostics = diagnose<model::Full>(out.full, samples, options.diagnostics);
  else if (out.chosen == Model::Sphere)
    out.diagnostics = diagnose<model::Sphere>(out.sphere, samples, options.diagnostics);
  else out.diagnostics = diagnose<model::Axis>(out.axis, samples, options.diagnostics);
  out.quality = out.visit([&](const auto& r) {
    return assess(r, out.diagnostics, samples, options.quality);
  });
  return out;
}

}  // namespace magcal
