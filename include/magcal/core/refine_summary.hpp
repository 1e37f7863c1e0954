// magcal: what the maximum-likelihood refinement (refine.hpp) reports besides the estimate, kept
// in every FitResult (`refinement`) so that the result type stays one type.
#pragma once

#include "magcal/core/summary.hpp"

#include <cstdint>

namespace magcal {

/// Loss of the refinement's residuals (standardised by the robust scale s):
/// None: r^2; Huber: r^2 for |r| <= k s, else 2 k s |r| - (k s)^2 (k = 1.345);
/// Cauchy: (c s)^2 log(1 + (r / (c s))^2) (c = 2.3849). The constants give 95 % efficiency
/// against the plain least squares on Gaussian noise (Holland & Welsch, 1977).
enum class Loss : std::uint8_t { None, Huber, Cauchy };

constexpr const char* to_string(Loss l) noexcept {
  switch (l) {
    case Loss::None: return "none";
    case Loss::Huber: return "huber";
    case Loss::Cauchy: return "cauchy";
  }
  return "unknown";
}

/// The spike test of model_fit() and auto_fit() (auto_fit.hpp, AutoOptions::spikes): the
/// plain fit's residuals r_k (|W (h_k - b)| - R) against the robust scale s = 1.4826 x their
/// median |r_k|; spikes are found when more than `critical` readings have |r_k| > threshold s,
/// `critical` being the count that clean Gaussian readings of that number exceed with
/// probability at most `level`.
template <typename Scalar>
struct SpikeTest {
  bool computed = false;
  std::int64_t readings = 0;  ///< residuals tested
  std::int64_t count = 0;     ///< of them beyond threshold x scale
  std::int64_t critical = 0;  ///< the largest count clean Gaussian readings reach (at `level`)
  Scalar threshold = Scalar(0);  ///< in robust scales
  Scalar level = Scalar(0);      ///< the test's false-alarm probability on clean readings
  Scalar scale = Scalar(0);      ///< s (data's unit)
  /// The fit was refitted with a robust loss because of it (RefineSummary::loss says which).
  bool refitted = false;
  bool found() const noexcept { return computed && count > critical; }
};

/// The refinement's account of itself: the solver's (LmSummary: iterations, termination,
/// initial_cost, final_cost) and its own. Costs are sums over the samples of the loss of the
/// residual in the sensor's own unit (see refine.hpp), so the data's unit squared.
template <typename Scalar>
struct RefineSummary : LmSummary<Scalar> {
  bool refined = false;  ///< the refinement ran (termination says how it ended)
  Loss loss = Loss::None;
  int start_reweightings = 0;    ///< reweighted two-step fits of a robust start (0: plain start)
  /// Starts refined: 1, or 2 when the second start was tried (refine.hpp, RefineOptions::
  /// restart_sigma); `second_start_kept` when its lower cost made it the result.
  int starts = 0;
  bool second_start_kept = false;
  /// Residual scale (data's unit): the robust one (1.4826 x the median absolute residual at the
  /// start) when a loss is used, else the residual standard deviation at the solution.
  Scalar scale = Scalar(0);
  /// Standard deviation of the noise per axis that the residuals imply at the solution (data's
  /// unit): sqrt(cost / (N - P)) for the plain loss, its robust equivalent otherwise.
  Scalar noise_sigma = Scalar(0);
  /// Samples whose residual exceeds 3 robust scales at the solution (their weight is below 0.45 under
  /// Huber, 0.39 under Cauchy). Zero without a loss.
  std::int64_t outliers = 0;
  /// The Gaussian prior of RefineOptions::prior took part (refine.hpp, "Prior"): the estimate
  /// is then the posterior's mode and `covariance` the posterior's; FitResult::data_covariance
  /// is the samples' part alone.
  bool prior = false;
  /// The noise variance the prior's terms were scaled by (data's unit squared; 0 without one).
  Scalar prior_variance = Scalar(0);
  /// The prior's term of final_cost (data's unit squared): prior_variance times its chi-square.
  Scalar prior_cost = Scalar(0);
  /// log det of the posterior covariance in the refinement's own parameters (the prior on and
  /// the covariance regular: `log_det_known`), taken before an estimated field's
  /// renormalisation, which fixes det A = 1 and leaves `covariance` singular along the scale:
  /// the Occam factor of auto_fit()'s evidence.
  Scalar log_det_posterior = Scalar(0);
  bool log_det_known = false;
  /// The largest share of the posterior information that the prior gives along any direction of
  /// the parameters, in [0, 1]: 0 without a prior, above 0.5 when along some direction the
  /// posterior variance is below half the data-only one (the prior, not the samples,
  /// determined it).
  Scalar prior_share = Scalar(0);
  /// prior_share > 0.5.
  bool prior_determined() const noexcept { return prior_share > Scalar(0.5); }
  /// The spike test that chose the loss (not computed when the loss was given, or without
  /// AutoOptions::spikes).
  SpikeTest<Scalar> spikes;
};

}  // namespace magcal
