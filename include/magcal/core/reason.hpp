// magcal: why an estimator returned what it did, as a machine-readable code with its numbers.
//
// The algebra sets a ReasonCode and the numbers that go with it (the unexcited axis or
// direction, the spread ratio against its threshold, the sample count, the condition number);
// the text is written only when asked for (render_reason(), FitResult::reason()), so automatic
// model choice and the bindings act on codes, and a bare-metal build that never asks for the
// text links no printf.
#pragma once

#include "magcal/core/calibration.hpp"
#include "magcal/core/status.hpp"

#include <cstdarg>
#include <cstddef>
#include <cstdint>
#include <cstdio>

namespace magcal {

/// What a result's status rests on. The numbers each code carries are listed with it
/// (Reason::count, total, axis, value[0..2], direction[0..Dim-1]).
enum class ReasonCode : std::uint8_t {
  Ok = 0,                  ///< Ok
  OkEkf,                   ///< Ok from the EKF; count = readings processed
  NoSamples,               ///< no samples at all
  TooFewSamples,           ///< count = samples, total = the model's parameters
  ZeroWeight,              ///< the accumulated weight is zero
  NonFiniteSample,         ///< count = index of the first non-finite sample, total = samples
  NoFiniteSamples,         ///< count = samples rejected as non-finite
  InvalidFieldStrength,    ///< value[0] = the field strength given
  InvalidMinCoverage,      ///< value[0] = the min_coverage given (outside [0, 1))
  ReadingsOverflow,        ///< value[0] = the largest |reading|
  SumsOverflow,            ///< the accumulated sums are not finite
  IdenticalSamples,        ///< count = samples, value[0] = their largest spread
  Colinear,                ///< 3-D: direction = the line, value = {weakest, middle, minimum} ratios
  PlanarAxis,              ///< axis = the unexcited axis, direction = normal, value = {ratio, min}
  Planar,                  ///< direction = the plane's normal, value = {ratio, min}
  ColinearAxis,            ///< 2-D: axis = the unexcited axis, value = {ratio, min}
  CovarianceFailed,        ///< the sample covariance could not be decomposed
  ZeroRegressor,           ///< a regressor of the linear first step is identically zero
  IllConditioned,          ///< value[0] = the condition number of the equilibrated normal matrix
  FirstStepNotFinite,      ///< the first-step solution is not finite
  AxisRatioNotPositive,    ///< axis model, eq. 16: axis = i, value[0] = a_x^2 / a_i^2 <= 0
  AxisRadiusNotPositive,   ///< axis model, eq. 17: value[0] = a_x^2 R^2 <= 0
  SphereRadiusNotPositive, ///< sphere model: value[0] = the fitted squared radius <= 0
  QuadricIndefinite,       ///< full model: value = {smallest, largest eigenvalue} of M
  QuadricEmpty,            ///< full model: value[0] = the constant k of (x-b)' M (x-b) = k, <= 0
  StepTwoNotFinite,        ///< step two produced non-finite numbers
  FirstStepOverflow,       ///< value = {largest |b|, field}: their squares overflow
  ResidualsOverflow,       ///< the calibrated residuals overflow
  EkfOptionsInvalid,       ///< value[0] = the Status the EKF's reset returned
  EkfTooFewReadings,       ///< count = readings given, total = states
  EkfTooFewFinite,         ///< count = finite readings, total = readings, value[0] = states
  EkfDiverged,             ///< count = updates refused, total = readings
  OkRefined,               ///< Ok from the refinement; count = iterations, total = outliers
  RefineInvalidOption,     ///< option = its name, count = its row in the table, value[0] = its value
  RefineNotConverged,      ///< count = iterations, value = {initial, final cost}
  RefineSingular,          ///< value[0] = smallest/largest pivot of the scaled information
  RefineNoResiduals,       ///< count = samples with a defined residual, total = parameters
  AutoInvalidOption,       ///< option = its name, count = its row in the table, value[0] = its value
  NoiseCloud,              ///< count = samples, value = {residual / fitted radius, coverage}
  TwoStepInvalidOption,    ///< option = its name, count = its row in the table, value[0] = its value
};

/// Short machine-readable name of a code ("too_few_samples", "planar_axis", ...).
constexpr const char* to_string(ReasonCode c) noexcept {
  switch (c) {
    case ReasonCode::Ok: return "ok";
    case ReasonCode::OkEkf: return "ok_ekf";
    case ReasonCode::NoSamples: return "no_samples";
    case ReasonCode::TooFewSamples: return "too_few_samples";
    case ReasonCode::ZeroWeight: return "zero_weight";
    case ReasonCode::NonFiniteSample: return "non_finite_sample";
    case ReasonCode::NoFiniteSamples: return "no_finite_samples";
    case ReasonCode::InvalidFieldStrength: return "invalid_field_strength";
    case ReasonCode::InvalidMinCoverage: return "invalid_min_coverage";
    case ReasonCode::ReadingsOverflow: return "readings_overflow";
    case ReasonCode::SumsOverflow: return "sums_overflow";
    case ReasonCode::IdenticalSamples: return "identical_samples";
    case ReasonCode::Colinear: return "colinear";
    case ReasonCode::PlanarAxis: return "planar_axis";
    case ReasonCode::Planar: return "planar";
    case ReasonCode::ColinearAxis: return "colinear_axis";
    case ReasonCode::CovarianceFailed: return "covariance_failed";
    case ReasonCode::ZeroRegressor: return "zero_regressor";
    case ReasonCode::IllConditioned: return "ill_conditioned";
    case ReasonCode::FirstStepNotFinite: return "first_step_not_finite";
    case ReasonCode::AxisRatioNotPositive: return "axis_ratio_not_positive";
    case ReasonCode::AxisRadiusNotPositive: return "axis_radius_not_positive";
    case ReasonCode::SphereRadiusNotPositive: return "sphere_radius_not_positive";
    case ReasonCode::QuadricIndefinite: return "quadric_indefinite";
    case ReasonCode::QuadricEmpty: return "quadric_empty";
    case ReasonCode::StepTwoNotFinite: return "step_two_not_finite";
    case ReasonCode::FirstStepOverflow: return "first_step_overflow";
    case ReasonCode::ResidualsOverflow: return "residuals_overflow";
    case ReasonCode::EkfOptionsInvalid: return "ekf_options_invalid";
    case ReasonCode::EkfTooFewReadings: return "ekf_too_few_readings";
    case ReasonCode::EkfTooFewFinite: return "ekf_too_few_finite";
    case ReasonCode::EkfDiverged: return "ekf_diverged";
    case ReasonCode::OkRefined: return "ok_refined";
    case ReasonCode::RefineInvalidOption: return "refine_invalid_option";
    case ReasonCode::RefineNotConverged: return "refine_not_converged";
    case ReasonCode::RefineSingular: return "refine_singular";
    case ReasonCode::RefineNoResiduals: return "refine_no_residuals";
    case ReasonCode::AutoInvalidOption: return "auto_invalid_option";
    case ReasonCode::NoiseCloud: return "noise_cloud";
    case ReasonCode::TwoStepInvalidOption: return "two_step_invalid_option";
  }
  return "unknown";
}

/// The code a reason holds before an estimator sets one (ReasonCode: NoSamples).
template <typename Code>
inline constexpr Code kUnsetReason = Code{};
template <>
inline constexpr ReasonCode kUnsetReason<ReasonCode> = ReasonCode::NoSamples;

/// A reason code with its numbers, in the estimator's scalar type (no conversion to double in
/// the algebra): the one pattern of every result's account of itself. `Code` is the estimator's
/// code enum (ReasonCode for the fits; AlignmentCode, JointCode), `Directions` the length of
/// `direction`. Which fields a code uses is listed at its enum.
template <typename Scalar, typename Code, int Directions = 3>
struct BasicReason {
  Code code = kUnsetReason<Code>;
  std::int8_t axis = -1;          ///< an axis index (0 = x), or -1
  std::int64_t count = 0;         ///< a sample count or index
  std::int64_t total = 0;         ///< the count it is out of, or the parameters needed
  Scalar value[3] = {0, 0, 0};    ///< ratios, thresholds, condition numbers, values given
  Scalar direction[Directions] = {};  ///< a direction (unit), or a normal
  /// The option's name (static text) for an invalid-option code: its name in the options
  /// type's check table (option_check.hpp); nullptr otherwise.
  const char* option = nullptr;

  static BasicReason make(Code c) noexcept {
    BasicReason r;
    r.code = c;
    return r;
  }
  BasicReason& counts(std::int64_t c, std::int64_t t = 0) noexcept {
    count = c;
    total = t;
    return *this;
  }
  BasicReason& values(Scalar v0, Scalar v1 = Scalar(0), Scalar v2 = Scalar(0)) noexcept {
    value[0] = v0;
    value[1] = v1;
    value[2] = v2;
    return *this;
  }
  template <typename V>
  BasicReason& along(const V& d) noexcept {
    for (int i = 0; i < int(d.size()) && i < Directions; ++i) direction[i] = d(i);
    return *this;
  }
  BasicReason& on_axis(int i) noexcept {
    axis = static_cast<std::int8_t>(i);
    return *this;
  }
  /// The failing row of an options type's check table (option_check.hpp's InvalidOption):
  /// option = its name, count = its row, value[0] = its value.
  template <typename Invalid>
  BasicReason& invalid(const Invalid& bad) noexcept {
    option = bad.name;
    count = bad.index;
    total = 0;
    value[0] = bad.value;
    return *this;
  }
};

/// The fits' reason (two-step, refinement, model choice, EKF).
template <typename Scalar>
using Reason = BasicReason<Scalar, ReasonCode>;

namespace detail {
inline constexpr const char* axis_name(int i) noexcept {
  return i == 0 ? "x" : (i == 1 ? "y" : "z");
}

inline void print_to(char* out, std::size_t size, const char* format, ...) noexcept
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
inline void print_to(char* out, std::size_t size, const char* format, ...) noexcept {
  std::va_list args;
  va_start(args, format);
  std::vsnprintf(out, size, format, args);
  va_end(args);
}
}  // namespace detail

/// Writes the text of `reason` (at most `size` - 1 characters and a NUL) for a fit of the
/// `model` in `dim` dimensions in Scalar arithmetic (the text names float or double where an
/// overflow is meant).
template <typename Scalar>
void render_reason(const Reason<Scalar>& reason, int dim, Model model, char* out,
                   std::size_t size) noexcept {
  using detail::axis_name;
  using detail::print_to;
  const char* arith = sizeof(Scalar) == 4 ? "float" : "double";
  const char* shape = dim == 3 ? "ellipsoid" : "ellipse";
  const auto& v = reason.value;
  const auto& d = reason.direction;
  const auto c = static_cast<long long>(reason.count);
  const auto t = static_cast<long long>(reason.total);
  switch (reason.code) {
    case ReasonCode::Ok: print_to(out, size, "ok"); return;
    case ReasonCode::OkEkf: print_to(out, size, "EKF ran over %lld readings", c); return;
    case ReasonCode::NoSamples: print_to(out, size, "no samples"); return;
    case ReasonCode::TooFewSamples:
      print_to(out, size, "%lld sample%s; the %d-D %s model has %lld parameters", c,
               c == 1 ? "" : "s", dim, to_string(model), t);
      return;
    case ReasonCode::ZeroWeight: print_to(out, size, "the total weight is zero"); return;
    case ReasonCode::NonFiniteSample:
      print_to(out, size, "sample %lld of %lld has a non-finite component", c, t);
      return;
    case ReasonCode::NoFiniteSamples:
      print_to(out, size, "no finite samples (%lld rejected as non-finite)", c);
      return;
    case ReasonCode::InvalidFieldStrength:
      print_to(out, size, "the reference field strength must be positive and finite (got %.6g)",
               double(v[0]));
      return;
    case ReasonCode::InvalidMinCoverage:
      print_to(out, size, "min_coverage must lie in [0, 1) (got %.3g)", double(v[0]));
      return;
    case ReasonCode::ReadingsOverflow:
      print_to(out, size,
               "the readings overflow %s arithmetic (largest |value| %.3g): rescale the unit", arith,
               double(v[0]));
      return;
    case ReasonCode::SumsOverflow:
      print_to(out, size,
               "the accumulated sums overflow %s arithmetic: rescale the unit of the readings",
               arith);
      return;
    case ReasonCode::IdenticalSamples:
      print_to(out, size,
               "all %lld samples are identical (spread %.3g): the sensor was not rotated", c,
               double(v[0]));
      return;
    case ReasonCode::Colinear:
      print_to(out, size,
               "the samples lie along a line (direction %.2f %.2f %.2f; spread ratios %.3g, %.3g "
               "< %.3g): rotate the sensor about at least two axes",
               double(d[0]), double(d[1]), double(d[2]), double(v[0]), double(v[1]), double(v[2]));
      return;
    case ReasonCode::PlanarAxis:
      print_to(out, size,
               "the motion does not excite the %s axis: the samples lie close to a plane (normal "
               "%.2f %.2f %.2f, spread ratio %.3g < %.3g); a 3-D fit needs rotation about at "
               "least two axes (use a 2-D fit for level motion)",
               axis_name(reason.axis), double(d[0]), double(d[1]), double(d[2]), double(v[0]),
               double(v[1]));
      return;
    case ReasonCode::Planar:
      print_to(out, size,
               "the samples lie close to a plane with normal %.2f %.2f %.2f (spread ratio %.3g < "
               "%.3g): the motion does not excite that direction; rotate about a second axis",
               double(d[0]), double(d[1]), double(d[2]), double(v[0]), double(v[1]));
      return;
    case ReasonCode::ColinearAxis:
      print_to(out, size,
               "the motion does not excite the %s axis: the samples lie along a line (spread "
               "ratio %.3g < %.3g); swing the sensor through a wider arc of heading",
               axis_name(reason.axis), double(v[0]), double(v[1]));
      return;
    case ReasonCode::CovarianceFailed:
      print_to(out, size, "the sample covariance could not be decomposed");
      return;
    case ReasonCode::ZeroRegressor:
      print_to(out, size, "a regressor of the linear first step is identically zero");
      return;
    case ReasonCode::IllConditioned:
      print_to(out, size,
               "the step-one least-squares problem is numerically singular (condition number "
               "%.3g of the normal equations): the motion does not determine every parameter",
               double(v[0]));
      return;
    case ReasonCode::FirstStepNotFinite:
      print_to(out, size, "the first-step solution is not finite");
      return;
    case ReasonCode::AxisRatioNotPositive:
      print_to(out, size,
               "the fitted quadric is not an %s: a_x^2/a_%s^2 = %.3g <= 0 (eq. 16); the data do "
               "not trace a distorted %s",
               shape, axis_name(reason.axis), double(v[0]), dim == 3 ? "sphere" : "circle");
      return;
    case ReasonCode::AxisRadiusNotPositive:
      print_to(out, size, "the fitted quadric is not an %s: a_x^2 R^2 = %.3g <= 0 (eq. 17)", shape,
               double(v[0]));
      return;
    case ReasonCode::SphereRadiusNotPositive:
      print_to(out, size, "the fitted quadric is not a %s: its squared radius is %.3g <= 0",
               dim == 3 ? "sphere" : "circle", double(v[0]));
      return;
    case ReasonCode::QuadricIndefinite:
      print_to(out, size,
               "the fitted quadric is not an %s: its matrix has eigenvalues from %.3g to %.3g "
               "(not positive definite); the data do not trace a distorted %s",
               shape, double(v[0]), double(v[1]), dim == 3 ? "sphere" : "circle");
      return;
    case ReasonCode::QuadricEmpty:
      print_to(out, size,
               "the fitted quadric is not an %s: (x - b)' M (x - b) = %.3g <= 0 has no real "
               "points",
               shape, double(v[0]));
      return;
    case ReasonCode::StepTwoNotFinite:
      print_to(out, size, "step two produced non-finite scale factors or offsets");
      return;
    case ReasonCode::FirstStepOverflow:
      print_to(out, size,
               "the fitted offset or field (%.3g, %.3g) overflows %s arithmetic when squared: "
               "rescale the unit of the readings",
               double(v[0]), double(v[1]), arith);
      return;
    case ReasonCode::ResidualsOverflow:
      print_to(out, size,
               "the calibrated residuals overflow %s arithmetic: rescale the unit of the readings",
               arith);
      return;
    case ReasonCode::EkfOptionsInvalid:
      print_to(out, size, "EKF options invalid (%s)", to_string(static_cast<Status>(int(v[0]))));
      return;
    case ReasonCode::EkfTooFewReadings:
      print_to(out, size, "EKF given %lld readings; needs at least %lld", c, t);
      return;
    case ReasonCode::EkfTooFewFinite:
      print_to(out, size, "EKF accepted %lld finite readings of %lld; needs at least %d", c, t,
               int(v[0]));
      return;
    case ReasonCode::EkfDiverged:
      print_to(out, size, "EKF refused %lld of %lld updates (diverged or singular)", c, t);
      return;
    case ReasonCode::OkRefined:
      print_to(out, size, "ok (refined in %lld iterations; %lld outlier%s down-weighted)", c, t,
               t == 1 ? "" : "s");
      return;
    case ReasonCode::RefineInvalidOption:
      print_to(out, size, "refinement option %s out of range (got %.3g)",
               reason.option ? reason.option : "an option", double(v[0]));
      return;
    case ReasonCode::TwoStepInvalidOption:
      print_to(out, size, "two-step option %s out of range (got %.3g)",
               reason.option ? reason.option : "an option", double(v[0]));
      return;
    case ReasonCode::RefineNotConverged:
      print_to(out, size,
               "the refinement did not converge in %lld iterations (cost %.4g -> %.4g); the "
               "estimate is the best found",
               c, double(v[0]), double(v[1]));
      return;
    case ReasonCode::RefineSingular:
      print_to(out, size,
               "the information of the refined fit is singular (pivot ratio %.3g): the motion "
               "does not determine every parameter",
               double(v[0]));
      return;
    case ReasonCode::RefineNoResiduals:
      print_to(out, size, "%lld samples have a defined residual; the model has %lld parameters",
               c, t);
      return;
    case ReasonCode::AutoInvalidOption:
      print_to(out, size, "model choice option %s out of (0, 0.5] (got %.3g)",
               reason.option ? reason.option : "an option", double(v[0]));
      return;
    case ReasonCode::NoiseCloud:
      print_to(out, size,
               "the %lld samples form one cloud (the fit's residual is %.2f of its radius, the "
               "spread ratio %.2f): the sensor was not rotated, or its noise is a quarter of the "
               "field", c, double(v[0]), double(v[1]));
      return;
  }
  print_to(out, size, "unknown reason");
}

}  // namespace magcal
