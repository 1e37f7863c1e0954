// magcal: the options of the two-step fit, shared by the batch estimator (two_step.hpp) and the
// streaming accumulator (two_step_accumulator.hpp).
#pragma once

#include "magcal/core/option_check.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/status.hpp"

#include <cmath>
#include <cstdint>
#include <optional>

namespace magcal {

/// How the batch two-step (two_step.hpp) solves its linear first step. The streaming
/// accumulator has only its normal equations and ignores the choice.
enum class TwoStepSolver : std::uint8_t {
  /// The normal equations of the centred, scaled samples, summed by the accumulator's block
  /// kernel, refined once against the samples' residual where their conditioning calls for it,
  /// and the QR instead where the normal equations would lose more digits than that step
  /// restores, or refuse (docs/theory/numerics.md). The default.
  Auto,
  /// The normal equations always (refined as for Auto), refused only where the accumulator
  /// refuses them (IllConditioned).
  Normal,
  /// Householder QR of the regression itself: about 5x slower, the conditioning not squared.
  QR,
};

constexpr const char* to_string(TwoStepSolver s) noexcept {
  switch (s) {
    case TwoStepSolver::Auto: return "auto";
    case TwoStepSolver::Normal: return "normal";
    case TwoStepSolver::QR: return "qr";
  }
  return "unknown";
}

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
  /// The batch fit's solver of its first step (TwoStepSolver); the accumulator ignores it.
  TwoStepSolver solver = TwoStepSolver::Auto;
};

/// The first TwoStepOptions out of range that has no reason code of its own (field_strength and
/// min_coverage have theirs: detail::check_options), from the table of their checks; index -1:
/// none. The batch fit refuses with TwoStepInvalidOption.
template <typename Scalar>
InvalidOption<Scalar> invalid_option(const TwoStepOptions<Scalar>& options) noexcept {
  using O = TwoStepOptions<Scalar>;
  static constexpr OptionCheck<O, Scalar> table[] = {
      {"solver",
       [](const O& o, Scalar& v) noexcept {
         v = Scalar(static_cast<int>(o.solver));
         return o.solver == TwoStepSolver::Auto || o.solver == TwoStepSolver::Normal ||
                o.solver == TwoStepSolver::QR;
       }},
  };
  return first_invalid_option(table, options);
}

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
