// magcal: automatic choice of the calibration model (sphere, axis or full) for the motion seen.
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
#include <cmath>
#include <limits>

namespace magcal {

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
  RefineOptions<Scalar> refinement;  ///< the refinement's options (loss, tolerances)
  QualityOptions<Scalar> quality;    ///< the limits of the chosen model's gates (quality.hpp)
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
  bool significant() const noexcept {
    return computed && (statistic > critical || (statistic > base_critical && shift_significant()));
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

}  // namespace detail

/// One model's fit as auto_fit() makes it: the two-step fit of `Model`, refined when
/// options.refine (from a robust start when options.refinement.loss is set). A refinement that
/// reached its iteration limit is kept (its estimate has the higher likelihood; the result is Ok
/// and refinement.termination says max_iterations); one that failed otherwise (a singular
/// information) gives the two-step fit with the refinement's summary (refinement.refined false).
template <typename Model, typename Scalar, int Dim>
FitResult<Scalar, Dim, Model> model_fit(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples,
    const AutoOptions<Scalar>& options) {
  auto start = TwoStep<Scalar, Dim, Model>().fit(samples, options.fit);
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
  out.sphere = model_fit<model::Sphere, Scalar, Dim>(samples, options);
  out.axis = model_fit<model::Axis, Scalar, Dim>(samples, options);
  out.full = model_fit<model::Full, Scalar, Dim>(samples, options);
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

  // The richest model that fits significantly better than the simpler ones that fit; a model is
  // also taken when every simpler one failed. When nothing fits, the axis model's refusal is the
  // one reported.
  const bool full_better = out.axis.ok() ? out.full_vs_axis.significant()
                                         : (!out.sphere.ok() || out.full_vs_sphere.significant());
  if (out.full.ok() && full_better)
    out.chosen = Model::Full;
  else if (out.axis.ok() && (out.axis_vs_sphere.significant() || !out.sphere.ok()))
    out.chosen = Model::AxisAligned;
  else if (out.sphere.ok()) out.chosen = Model::Sphere;
  else out.chosen = Model::AxisAligned;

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
