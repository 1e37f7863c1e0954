// magcal: the options of the two-step fit, shared by the batch estimator (two_step.hpp) and the
// streaming accumulator (two_step_accumulator.hpp).
#pragma once

#include "magcal/core/reason.hpp"
#include "magcal/core/status.hpp"

#include <cmath>
#include <optional>

namespace magcal {

template <typename Scalar>
struct TwoStepOptions {
  /// Reference field strength R in the data's unit: the total intensity for a 3-D triad, the
  /// horizontal intensity for a level 2-D pair. When empty, the overall scale is fixed by
  /// det(W) = 1 and R is estimated (reported in the result with field_estimated = true).
  std::optional<Scalar> field_strength;
  /// Smallest accepted ratio of the samples' spread along their weakest principal direction to
  /// that along their strongest (see FitResult::coverage), in [0, 1). Below it the fit is
  /// refused as Degenerate: a level swing given to a 3-D fit, a sensor that hardly moved.
  Scalar min_coverage = Scalar(0.05);
};

namespace detail {
/// Checks the options: InvalidFieldStrength for a given field that is not positive and finite,
/// InvalidOption for a min_coverage outside [0, 1) (NaN included). Sets `r` and returns false
/// when one fails.
template <typename Scalar, typename Result>
bool check_options(const TwoStepOptions<Scalar>& options, Result& r) noexcept {
  const auto& field = options.field_strength;
  if (field && !(std::isfinite(*field) && *field > Scalar(0))) {
    r.set(Status::InvalidFieldStrength,
           Reason<Scalar>::make(ReasonCode::InvalidFieldStrength).values(*field));
    return false;
  }
  if (!(options.min_coverage >= Scalar(0) && options.min_coverage < Scalar(1))) {
    r.set(Status::InvalidOption,
           Reason<Scalar>::make(ReasonCode::InvalidMinCoverage).values(options.min_coverage));
    return false;
  }
  return true;
}
}  // namespace detail

}  // namespace magcal
