// magcal: the options (and the table of their checks), the reason codes and the result of the
// magnetometer-to-IMU alignment (alignment.hpp) and of its sample selection (gravity_track.hpp).
#pragma once

#include "magcal/core/calibration.hpp"
#include "magcal/core/constants.hpp"
#include "magcal/core/option_check.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/status.hpp"
#include "magcal/core/summary.hpp"

#include <Eigen/Core>

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <limits>

namespace magcal {

/// Options of the alignment and of its sample selection. Units: the accelerometer's for
/// `gravity`, rad/s for rates, seconds for times.
template <typename Scalar>
struct AlignmentOptions {
  /// |g| in the accelerometer's unit; 0 takes the median |a| of the samples whose rate is at
  /// most static_rate_max (all samples when there is no gyroscope, or none is that slow).
  Scalar gravity = Scalar(0);
  /// Quasi-static: | |a| / g - 1 | <= this (unitless).
  Scalar static_accel_tolerance = Scalar(0.02);
  /// Quasi-static: |omega| <= this (rad/s), when a gyroscope is given.
  Scalar static_rate_max = Scalar(0.3);
  /// track_gravity(): weight of a quasi-static accelerometer sample against the gravity carried
  /// by the gyroscope, in (0, 1] (1 resets to each sample; smaller averages the accelerometer's
  /// noise over about 1 / gain samples).
  Scalar anchor_gain = Scalar(0.05);
  /// track_gravity(): longest time the gyroscope carries gravity from a quasi-static sample (s).
  Scalar max_carry_s = Scalar(3);
  /// Iterations that may lower the cost (>= 1).
  int max_iterations = 50;
  /// Stop when a step lowers the cost by less than this fraction of it.
  Scalar cost_tolerance = Scalar(16) * std::numeric_limits<Scalar>::epsilon();
  /// Stop when a step is smaller than this many of its own standard deviations.
  Scalar step_tolerance = Scalar(100) * std::sqrt(std::numeric_limits<Scalar>::epsilon());
  /// Initial Marquardt damping, relative to the diagonal of J'J (> 0).
  Scalar initial_damping = Scalar(1e-4);
  /// Try the 24 right-angle rotations as starts (else start at `initial_rotation`).
  bool search_start = true;
  /// Start when !search_start: calibrated-magnetometer frame to body frame (a rotation).
  Eigen::Matrix<Scalar, 3, 3> initial_rotation = Eigen::Matrix<Scalar, 3, 3>::Identity();
  /// Estimate the magnetometer's delay against the inertial stream (needs a time column, and a
  /// gravity track that moves: track_gravity()).
  bool estimate_delay = false;
  /// Largest |delay| considered (s, > 0); samples closer than this to either end are not used
  /// when the delay is estimated, so the sample set does not change with it.
  Scalar max_delay_s = Scalar(0.1);
  /// Smallest excitation sqrt(lambda_min / lambda_max) of the equilibrated information accepted,
  /// in [0, 1): below it the attitudes seen do not determine the rotation and the dip (Degenerate).
  Scalar min_excitation = Scalar(0.05);
  /// Largest 1-sigma of any rotation angle accepted (rad, > 0): above it the estimate is kept
  /// with its covariance but the status is Degenerate (code Uncertain): the attitudes are too few
  /// or too alike, or the field too close to the vertical, for the angles to mean anything.
  Scalar max_angle_sigma_rad = deg_to_rad(Scalar(1));
  /// The dip expected where the data were taken (rad, positive down; e.g. the inclination
  /// magcal::geomag gives for the place and date), and how far the estimate may lie from it
  /// (rad, > 0): a larger difference is refused (Degenerate, code DipImplausible). A wrong
  /// minimum gives itself away by its dip: with few attitudes near the pole, a rotation that
  /// makes the field nearly parallel to gravity fits them all (dr/dphi ~ cos I -> 0). The local
  /// field indoors can differ from the model by a few degrees, hence the default 5. NaN (the
  /// default): not checked.
  Scalar expected_dip_rad = std::numeric_limits<Scalar>::quiet_NaN();
  Scalar max_dip_error_rad = deg_to_rad(Scalar(5));
  /// Steepest |dip| accepted when no expected dip is given (rad, in (0, pi/2]); a steeper one is
  /// refused (Degenerate, code NearPole). Rotations about one body axis only leave a valley of
  /// rotations traded against the dip (see the file comment); with noise the cost falls along it
  /// towards the vertical (the residual's noise scales with cos I) and ends near the pole, where
  /// the magnetic east of each sample is mostly noise, so the excitation and the covariance look
  /// healthy and the rotation is wrong. A dip that steep is rare on Earth (for a dipole,
  /// tan I = 2 tan(magnetic latitude): |I| > 85 deg only within about 10 deg of the dip pole);
  /// there, give expected_dip_rad. pi/2 turns the check off.
  Scalar max_dip_unreferenced_rad = deg_to_rad(Scalar(85));
};

/// The largest Gauss-Newton step from the estimate, in its own standard deviations, that an Ok
/// alignment may leave (AlignmentResult::newton_step_sigma): 0.1 sigma adds 1 % to the
/// estimate's mean squared error.
template <typename Scalar>
constexpr Scalar kAlignmentConvergedSigma = Scalar(0.1);

/// Why the alignment returned what it did (AlignmentResult::why().code; text by reason()), with
/// the numbers each code carries on its AlignmentReason.
enum class AlignmentCode : std::uint8_t {
  Ok,                  ///< count = iterations, value[0] = excitation
  InvalidOption,       ///< option = its name, count = its row, value[0] = its value
  SizeMismatch,        ///< count = magnetometer columns, total = gravity (or time) entries
  CalibrationNotFinite,///< the calibration has a non-finite entry
  TooFewSamples,       ///< count = usable samples (finite, non-zero field and gravity), total = needed
  NoTime,              ///< the delay was asked for without a time column, or time not increasing
  Degenerate,          ///< value = {excitation, its minimum}; direction = the weakest combination
  NotConverged,        ///< count = iterations, value = {initial, final cost, Newton step sigma}
  NumericalFailure,    ///< the information could not be factored on finite input
  Uncertain,           ///< value = {largest angle sigma, its maximum} (rad); direction = its axis
  DipImplausible,      ///< value = {dip, expected dip, largest difference} (rad)
  NearPole,            ///< value = {dip, max_dip_unreferenced_rad} (rad); no expected dip given
};

template <>
inline constexpr AlignmentCode kUnsetReason<AlignmentCode> = AlignmentCode::TooFewSamples;

/// The alignment's reason: direction has the five components of [phi; dip; delay].
template <typename Scalar>
using AlignmentReason = BasicReason<Scalar, AlignmentCode, 5>;

constexpr const char* to_string(AlignmentCode c) noexcept {
  switch (c) {
    case AlignmentCode::Ok: return "ok";
    case AlignmentCode::InvalidOption: return "invalid_option";
    case AlignmentCode::SizeMismatch: return "size_mismatch";
    case AlignmentCode::CalibrationNotFinite: return "calibration_not_finite";
    case AlignmentCode::TooFewSamples: return "too_few_samples";
    case AlignmentCode::NoTime: return "no_time";
    case AlignmentCode::Degenerate: return "degenerate";
    case AlignmentCode::NotConverged: return "not_converged";
    case AlignmentCode::NumericalFailure: return "numerical_failure";
    case AlignmentCode::Uncertain: return "uncertain";
    case AlignmentCode::DipImplausible: return "dip_implausible";
    case AlignmentCode::NearPole: return "near_pole";
  }
  return "unknown";
}

/// Writes the text of the alignment's `reason` (at most `size` - 1 characters and a NUL).
template <typename Scalar>
void render_reason(const AlignmentReason<Scalar>& reason, char* out, std::size_t size) noexcept {
  using detail::print_to;
  const auto c = static_cast<long long>(reason.count);
  const auto t = static_cast<long long>(reason.total);
  const auto& v = reason.value;
  const auto& d = reason.direction;
  switch (reason.code) {
    case AlignmentCode::Ok:
      print_to(out, size, "ok (aligned in %lld iterations, excitation %.3g)", c, double(v[0]));
      return;
    case AlignmentCode::InvalidOption:
      print_to(out, size, "alignment option %s out of range (got %.3g)",
               reason.option ? reason.option : "an option", double(v[0]));
      return;
    case AlignmentCode::SizeMismatch:
      print_to(out, size,
               "the magnetometer has %lld samples but the inertial data (or time) has %lld", c, t);
      return;
    case AlignmentCode::CalibrationNotFinite:
      print_to(out, size, "the calibration has a non-finite entry");
      return;
    case AlignmentCode::TooFewSamples:
      print_to(out, size,
               "%lld samples have a finite, non-zero field and gravity direction; the alignment "
               "needs at least %lld",
               c, t);
      return;
    case AlignmentCode::NoTime:
      print_to(out, size,
               "the delay needs a strictly increasing time column of one entry per sample");
      return;
    case AlignmentCode::Degenerate:
      print_to(out, size,
               "the attitudes seen do not determine the alignment (excitation %.3g < %.3g): the "
               "weakest combination is a rotation about body axis %.2f %.2f %.2f with dip %.2f "
               "(delay %.2f); rotate about a second axis, not only about gravity",
               double(v[0]), double(v[1]), double(d[0]), double(d[1]),
               double(d[2]), double(d[3]), double(d[4]));
      return;
    case AlignmentCode::NotConverged:
      print_to(out, size,
               "the alignment did not converge in %lld iterations (cost %.4g -> %.4g; the "
               "Gauss-Newton step left is %.3g of its sigma); the estimate is the best found",
               c, double(v[0]), double(v[1]), double(v[2]));
      return;
    case AlignmentCode::NumericalFailure:
      print_to(out, size, "the alignment's information could not be factored");
      return;
    case AlignmentCode::Uncertain:
      print_to(out, size,
               "the alignment is determined only to %.3g deg (1-sigma, about body axis %.2f "
               "%.2f %.2f) > %.3g deg: too few or too alike attitudes, or a near-vertical field",
               rad_to_deg(double(v[0])), double(d[0]), double(d[1]),
               double(d[2]), rad_to_deg(double(v[1])));
      return;
    case AlignmentCode::DipImplausible:
      print_to(out, size,
               "the alignment's dip %.2f deg is %.2f deg from the %.2f deg expected (more than "
               "%.2f): a wrong minimum, e.g. few attitudes near the pole, or the wrong place",
               rad_to_deg(double(v[0])), rad_to_deg(std::abs(double(v[0] - v[1]))),
               rad_to_deg(double(v[1])), rad_to_deg(double(v[2])));
      return;
    case AlignmentCode::NearPole:
      print_to(out, size,
               "the alignment's dip %.2f deg is steeper than %.2f deg with no expected dip to "
               "check: near the vertical a spin about one axis fits a wrong rotation; give "
               "expected_dip_rad (CLI: --location) or rotate about a second axis",
               rad_to_deg(double(v[0])), rad_to_deg(double(v[1])));
      return;
  }
  print_to(out, size, "unknown reason");
}

/// The alignment's estimate, its uncertainty and its account of itself. Numbers are meaningful
/// only when ok() (NotConverged keeps the best estimate found; Degenerate keeps the estimate,
/// with its covariance for codes Uncertain, DipImplausible and NearPole, without it for
/// Degenerate; covariance_known says which). The solver's account (LmSummary): iterations,
/// termination, initial_cost and final_cost (sums of r_k^2, unitless).
template <typename Scalar>
struct AlignmentResult : LmSummary<Scalar> {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  /// Parameters of the covariance: [phi_x, phi_y, phi_z (rad, body frame), dip (rad), delay (s)].
  using Covariance = Eigen::Matrix<Scalar, 5, 5>;

  Status status = Status::TooFewSamples;
  /// R_am: calibrated-magnetometer frame to accelerometer (body) frame.
  Matrix3 rotation = Matrix3::Identity();
  /// R_am as a rotation vector (axis times angle, rad, |.| <= pi).
  Vector3 rotation_vector = Vector3::Zero();
  /// Dip (inclination) I, rad, positive when the field points below the horizontal.
  Scalar dip_rad = Scalar(0);
  /// Magnetometer delay against the inertial stream (s; 0 unless estimated).
  Scalar delay_s = Scalar(0);
  /// 1-sigma covariance of [phi; dip; delay] (phi a small rotation about the body axes applied
  /// after R_am). The delay's row and column are zero unless it was estimated.
  Covariance covariance = Covariance::Zero();
  bool covariance_known = false;
  /// The calibration with the rotation applied: b unchanged, W' = R_am W (not symmetric), so
  /// apply() gives the field in the body frame. Model::Aligned.
  Calibration<Scalar, 3> calibration;
  std::int64_t samples = 0;   ///< samples with a residual
  std::int64_t rejected = 0;  ///< samples skipped (non-finite, zero field or gravity, ends)
  /// The Gauss-Newton step from the estimate, in its own standard deviations (sqrt(d' H d /
  /// sigma^2)): how far the estimate may be from the cost's minimum. Ok needs it <=
  /// kAlignmentConvergedSigma (0.1); 0 when the information was not factored (Degenerate by
  /// excitation, TooFewSamples, ...).
  Scalar newton_step_sigma = Scalar(0);
  /// RMS of r_k at the solution (unitless: a cosine; about the angular noise in radians).
  Scalar residual_rms = Scalar(0);
  /// sqrt(lambda_min / lambda_max) of the equilibrated information (0: undetermined, 1: ideal).
  Scalar excitation = Scalar(0);
  /// The least determined direction of [phi; dip; delay] (unit, in the parameters' own units).
  Eigen::Matrix<Scalar, 5, 1> weakest = Eigen::Matrix<Scalar, 5, 1>::Zero();

  bool ok() const noexcept { return status == Status::Ok; }
  /// Rotation angle |rotation_vector|, rad.
  Scalar angle_rad() const noexcept { return rotation_vector.norm(); }
  /// 1-sigma of the small rotation about each body axis (rad); zero when unknown.
  Vector3 rotation_sigma_rad() const noexcept {
    return covariance.diagonal().template head<3>().cwiseMax(Scalar(0)).cwiseSqrt();
  }
  Scalar dip_sigma_rad() const noexcept { return std::sqrt(std::max(Scalar(0), covariance(3, 3))); }
  Scalar delay_sigma_s() const noexcept { return std::sqrt(std::max(Scalar(0), covariance(4, 4))); }

  /// The reason code and its numbers.
  const AlignmentReason<Scalar>& why() const noexcept { return why_; }
  /// The reason in words, written on the first call into the result's own buffer (so the
  /// algebra never formats text). Not safe to call concurrently on one result object.
  const char* reason() const noexcept {
    if (!rendered_) {
      render_reason(why_, text_.data(), text_.size());
      rendered_ = true;
    }
    return text_.data();
  }

  /// Sets the status and its reason. Used by align().
  void set(Status s, const AlignmentReason<Scalar>& why) noexcept {
    status = s;
    why_ = why;
    rendered_ = false;
  }

 private:
  AlignmentReason<Scalar> why_ = AlignmentReason<Scalar>::make(AlignmentCode::TooFewSamples);
  mutable std::array<char, 256> text_{};
  mutable bool rendered_ = false;
};

/// The first AlignmentOptions out of range (index -1: none), from the table of their checks.
template <typename Scalar>
InvalidOption<Scalar> invalid_option(const AlignmentOptions<Scalar>& options) noexcept {
  using O = AlignmentOptions<Scalar>;
  using detail::at_least_one;
  using detail::finite_above;
  using detail::finite_non_negative;
  using detail::finite_positive;
  using detail::unit_fraction;
  static constexpr OptionCheck<O, Scalar> table[] = {
      {"gravity", finite_non_negative<O, Scalar, &O::gravity>},
      {"static_accel_tolerance", finite_positive<O, Scalar, &O::static_accel_tolerance>},
      {"static_rate_max", finite_positive<O, Scalar, &O::static_rate_max>},
      {"anchor_gain",
       [](const O& o, Scalar& v) noexcept {
         return finite_above(v = o.anchor_gain, Scalar(0)) && v <= Scalar(1);
       }},
      {"max_carry_s", finite_non_negative<O, Scalar, &O::max_carry_s>},
      {"max_iterations", at_least_one<O, Scalar, &O::max_iterations>},
      {"cost_tolerance", finite_non_negative<O, Scalar, &O::cost_tolerance>},
      {"step_tolerance", finite_non_negative<O, Scalar, &O::step_tolerance>},
      {"initial_damping", finite_positive<O, Scalar, &O::initial_damping>},
      // value: the largest |entry| of R'R - I.
      {"initial_rotation",
       [](const O& o, Scalar& v) noexcept {
         const Eigen::Matrix<Scalar, 3, 3>& r = o.initial_rotation;
         v = (r.transpose() * r - Eigen::Matrix<Scalar, 3, 3>::Identity()).cwiseAbs().maxCoeff();
         return r.allFinite() && v < Scalar(1e-3) && r.determinant() > Scalar(0);
       }},
      {"max_delay_s", finite_positive<O, Scalar, &O::max_delay_s>},
      {"min_excitation",
       [](const O& o, Scalar& v) noexcept { return unit_fraction(v = o.min_excitation); }},
      {"max_angle_sigma_rad", finite_positive<O, Scalar, &O::max_angle_sigma_rad>},
      {"expected_dip_rad",
       [](const O& o, Scalar& v) noexcept {
         v = o.expected_dip_rad;
         return std::isnan(v) || std::abs(v) <= pi<Scalar> / Scalar(2);
       }},
      {"max_dip_error_rad", finite_positive<O, Scalar, &O::max_dip_error_rad>},
      {"max_dip_unreferenced_rad",
       [](const O& o, Scalar& v) noexcept {
         return finite_above(v = o.max_dip_unreferenced_rad, Scalar(0)) &&
                v <= pi<Scalar> / Scalar(2);
       }},
  };
  return first_invalid_option(table, options);
}

}  // namespace magcal
