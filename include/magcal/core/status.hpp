// magcal: the outcome of a fit, as a value.
#pragma once

namespace magcal {

/// Outcome of an estimator. Every result carries one, with a human-readable reason; a result's
/// numbers are meaningful only when it is Ok.
enum class Status {
  Ok = 0,
  TooFewSamples,         ///< fewer samples than the model has parameters
  NonFiniteInput,        ///< a sample or weight is NaN or infinite
  InvalidFieldStrength,  ///< the reference field strength is zero, negative or not finite
  Degenerate,            ///< the motion does not determine the calibration (planar, colinear,
                         ///< identical samples); the reason names the unexcited axis
  NotAnEllipsoid,        ///< step two impossible: the fitted quadric is not an ellipse/ellipsoid
  NumericalFailure,      ///< overflow or a factorisation that failed on finite input
  Diverged,              ///< an iterative estimator (EKF, refinement) left its valid region
  InvalidOption,         ///< an option is out of its range (e.g. min_coverage outside [0, 1))
  NotConverged,          ///< an iterative estimator stopped at its iteration limit before its
                         ///< tolerances were met (the refinement keeps its best estimate)
};

/// Short machine-readable code for a status ("ok", "too_few_samples", ...), as the CLI prints it.
constexpr const char* to_string(Status s) noexcept {
  switch (s) {
    case Status::Ok: return "ok";
    case Status::TooFewSamples: return "too_few_samples";
    case Status::NonFiniteInput: return "non_finite_input";
    case Status::InvalidFieldStrength: return "invalid_field_strength";
    case Status::Degenerate: return "degenerate";
    case Status::NotAnEllipsoid: return "not_an_ellipsoid";
    case Status::NumericalFailure: return "numerical_failure";
    case Status::Diverged: return "diverged";
    case Status::InvalidOption: return "invalid_option";
    case Status::NotConverged: return "not_converged";
  }
  return "unknown";
}

}  // namespace magcal
