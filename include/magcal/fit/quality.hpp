// magcal: acceptance gates, each with its value, its limit and whether it is hard, and one
// verdict (Accept, Warn, Reject) over them: whether a fit is a calibration to use.
//
// The flight stacks refuse a calibration that no magnetometer could have, and say which check
// failed. The limits here come from them where they have one:
// - ArduPilot, libraries/AP_Compass/CompassCalibrator.cpp, fit_acceptable() (ArduPilot/ardupilot
//   at 32c5e6bc): fitted radius 150-950 mGauss (FIELD_RADIUS_MIN/MAX), every |offset| below
//   COMPASS_OFFS_MAX (default 1800 mGauss; 1000 in the earlier fit_acceptable()), every diagonal
//   of the correction in (0.2, 5), every |off-diagonal| < 1, RMS fitness below COMPASS_CAL_FIT
//   (default 16 mGauss); CompassCalibrator.h, COMPASS_MAX_SCALE_FACTOR 1.5 (its minimum 1/1.5),
//   the scale it accepts between the fitted and the expected field.
// - MotionCal (PaulStoffregen/MotionCal, quality.c at 0aff5bef, gui.cpp MyFrame::OnTimer): a
//   calibration is offered when gaps < 15 %, magnitude variance < 4.5 %, wobble < 4 % and fit
//   error < 5 %. Its variance (standard deviation of the calibrated magnitudes over their mean)
//   is the residual gate below at a looser limit; its gaps and wobble measure how much of the
//   sphere was visited, which a 90-degree cap fails by design while it determines every
//   parameter: magcal gates what coverage does to the estimate (the hard-iron sigma) instead.
// magcal knows the data's unit only when told (QualityOptions::milligauss_per_unit): then the
// limits in milligauss are used as they are; otherwise they are taken relative to the field
// strength R of the fit, at a field of `reference_field_mg` (500 mGauss: offsets 3.6 R, the
// residual 0.032 R), and the radius range, which is absolute by nature, is not evaluated.
//
// Gates magcal adds, for what a log can look like and still fit "Ok":
// - determined, samples_per_parameter: N samples against the model's p parameters. With N <= p
//   the fit passes through the samples (residual zero, no noise estimate, no uncertainty): not a
//   calibration. The margin (10 samples per parameter) is what leaves the noise estimate and
//   the covariance a few tens of degrees of freedom per parameter.
// - magnitude_spread: the relative standard deviation of the raw |h|. A sensor with noise,
//   hard iron or scale errors shows at least the noise (1e-3 of the field for a good sensor); a
//   driver that normalises every reading gives rounding (1e-16 to 1e-7): the fit then returns
//   "no distortion" from data that cannot show one.
// - single_axis (3-D): the motion turned the sensor about one axis only when the calibrated
//   field directions u_k lie on one cone about an axis a: u_k . a constant. The statistic is the
//   RMS angular distance of the directions from their best-fit cone, in degrees: the axis is the
//   normal of the directions' best-fit plane (the eigenvector of their scatter matrix with the
//   smallest eigenvalue), the cone's half-angle their mean polar angle about it. Tilt wobble of
//   RMS delta degrees about a yaw-only swing gives about delta, whatever the dip, while the raw
//   spread ratio (FitResult::coverage) also scales with sin(dip) and the distortion. A cap of
//   half-angle c about the axis gives its own polar spread (c = 45: 10.7 degrees; 90: 21.6;
//   the full sphere: 39.2). The default limit sits between a swing with a few degrees of wobble
//   and a 45-degree cap; data near it carry little information on the axis's direction, and
//   the hard-iron sigma gates judge what is left.
// - hard_iron_sigma: the 1-sigma hard-iron uncertainty along its least-determined direction
//   (the fit's covariance, else the Cramer-Rao bound at the estimate), relative to R: above
//   3 % never an unqualified Accept, above 10 % a Reject (a hard-iron error e R turns a
//   heading by up to atan(e) where the field is horizontal, more at high dip: 1.7 and 5.7
//   degrees). Unknown (no covariance, no bound): a Warn. 3 % rather than the diagnostics' 1 %
//   (Warning::WeakDirection): a clean 90-degree cap at 2 % noise and N = 300 determines the
//   hard iron to about 2 % of the field, and is a calibration.
// - correction_eigenvalues, scale_factor: the singular values of W (its eigenvalues for the
//   symmetric models); ArduPilot's diagonal check misses a W that is singular along a direction
//   off the axes (a diagonal of 0.7 with an eigenvalue of 0.05).
// - converged: the refinement stopped at its iteration limit (model_fit() keeps that estimate as
//   Ok). Soft: the estimate has at least the start's likelihood, and whether its parameters are
//   determined is what the sigma and bound gates judge; a hard gate would refuse an estimate
//   better than the one it started from.
#pragma once

#include "magcal/core/constants.hpp"
#include "magcal/fit/diagnostics.hpp"
#include "magcal/fit/fit_result.hpp"

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <optional>

namespace magcal {

/// The gates, in the order Quality::gates holds them.
enum class Gate : std::uint8_t {
  Fit,                    ///< the fit's status is Ok
  Determined,             ///< N - p >= 1 (hard)
  SamplesPerParameter,    ///< N / p >= min_samples_per_parameter (hard)
  MagnitudeSpread,        ///< relative std of raw |h| >= min_magnitude_spread (hard)
  SingleAxis,             ///< 3-D: RMS distance of the directions from one cone, degrees (hard)
  FieldRange,             ///< 3-D, unit known: the data's radius in [radius_min, radius_max] mG (hard)
  HardIron,               ///< max |b_i| <= offset_warn (soft)
  HardIronMax,            ///< max |b_i| <= offset_max, ArduPilot's COMPASS_OFFS_MAX (hard)
  CorrectionDiagonal,     ///< every W_ii in (diagonal_min, diagonal_max), ArduPilot (hard)
  CorrectionOffDiagonal,  ///< every |W_ij| < off_diagonal_max, ArduPilot (hard)
  CorrectionEigenvalues,  ///< singular values of W in [eigen_min, eigen_max] (hard)
  ScaleFactor,            ///< singular values of W in [scale_min, scale_max] (soft)
  Residual,               ///< RMS residual (robust fit: its noise sigma) <= residual_max (hard)
  HardIronSigma,          ///< hard-iron 1-sigma (weakest direction) <= sigma_warn_ratio R (soft)
  HardIronSigmaMax,       ///< the same <= sigma_max_ratio R (hard)
  Converged,              ///< the refinement met its tolerances (soft)
};

inline constexpr int kGateCount = 16;

constexpr const char* to_string(Gate g) noexcept {
  switch (g) {
    case Gate::Fit: return "fit";
    case Gate::Determined: return "determined";
    case Gate::SamplesPerParameter: return "samples_per_parameter";
    case Gate::MagnitudeSpread: return "magnitude_spread";
    case Gate::SingleAxis: return "single_axis";
    case Gate::FieldRange: return "field_range";
    case Gate::HardIron: return "hard_iron";
    case Gate::HardIronMax: return "hard_iron_max";
    case Gate::CorrectionDiagonal: return "correction_diagonal";
    case Gate::CorrectionOffDiagonal: return "correction_off_diagonal";
    case Gate::CorrectionEigenvalues: return "correction_eigenvalues";
    case Gate::ScaleFactor: return "scale_factor";
    case Gate::Residual: return "residual";
    case Gate::HardIronSigma: return "hard_iron_sigma";
    case Gate::HardIronSigmaMax: return "hard_iron_sigma_max";
    case Gate::Converged: return "converged";
  }
  return "unknown";
}

/// What a failed gate means, in a sentence (for messages).
constexpr const char* describe_failure(Gate g) noexcept {
  switch (g) {
    case Gate::Fit: return "the fit is not Ok (see its status and reason)";
    case Gate::Determined:
      return "no more samples than parameters: the fit passes through them, not a calibration";
    case Gate::SamplesPerParameter: return "too few samples per parameter for a noise estimate";
    case Gate::MagnitudeSpread:
      return "the field magnitude never varies: the readings look normalised by the driver";
    case Gate::SingleAxis:
      return "the field directions lie on one cone: the sensor turned about one axis only "
             "(or over a narrow cap); rotate it about a second axis";
    case Gate::FieldRange: return "the data's field strength is not one the Earth gives";
    case Gate::HardIron: return "a hard-iron offset larger than is usual";
    case Gate::HardIronMax: return "a hard-iron offset beyond what a compass mount allows";
    case Gate::CorrectionDiagonal: return "a diagonal entry of the correction out of range";
    case Gate::CorrectionOffDiagonal: return "an off-diagonal entry of the correction too large";
    case Gate::CorrectionEigenvalues:
      return "the correction stretches or squeezes a direction beyond any sensor's scale error";
    case Gate::ScaleFactor: return "a scale factor far from 1";
    case Gate::Residual: return "the residuals are larger than a magnetometer's noise";
    case Gate::HardIronSigma: return "the hard iron is poorly determined by the motion";
    case Gate::HardIronSigmaMax: return "the hard iron is not determined by the motion";
    case Gate::Converged: return "the refinement stopped at its iteration limit";
  }
  return "";
}

/// The unit of a gate's value and limits.
enum class GateUnit : std::uint8_t {
  None,       ///< a pure number (a flag 0/1, a ratio, an entry of W)
  Samples,    ///< a sample count, or samples per parameter
  Field,      ///< a fraction of the fit's field strength R
  Milligauss, ///< mGauss (only when the data's unit is known)
  Degrees,
};

constexpr const char* to_string(GateUnit u) noexcept {
  switch (u) {
    case GateUnit::None: return "";
    case GateUnit::Samples: return "samples";
    case GateUnit::Field: return "R";
    case GateUnit::Milligauss: return "mG";
    case GateUnit::Degrees: return "deg";
  }
  return "";
}

enum class Verdict : std::uint8_t {
  Accept,  ///< every evaluated gate passed
  Warn,    ///< a soft gate failed, no hard one
  Reject,  ///< a hard gate failed
};

constexpr const char* to_string(Verdict v) noexcept {
  switch (v) {
    case Verdict::Accept: return "accept";
    case Verdict::Warn: return "warn";
    case Verdict::Reject: return "reject";
  }
  return "unknown";
}

/// One gate's outcome: the value against [lower, upper] (a side absent is infinite).
template <typename Scalar>
struct GateResult {
  Gate id = Gate::Fit;
  bool hard = true;
  bool evaluated = false;  ///< false when it does not apply (unit unknown, 2-D, fit not Ok)
  bool pass = true;        ///< true when not evaluated
  Scalar value = Scalar(0);  ///< NaN when unknown (then the gate fails)
  Scalar lower = -std::numeric_limits<Scalar>::infinity();
  Scalar upper = std::numeric_limits<Scalar>::infinity();
  GateUnit unit = GateUnit::None;
  const char* name() const noexcept { return to_string(id); }
  bool has_lower() const noexcept { return std::isfinite(lower); }
  bool has_upper() const noexcept { return std::isfinite(upper); }
  /// Which sides bound it, as the tools write it: "range" (both), "min" or "max".
  const char* bound() const noexcept {
    return has_lower() && has_upper() ? "range" : (has_lower() ? "min" : "max");
  }
};

/// Limits of the gates (header comment: where each comes from). Limits in milligauss apply as
/// such when `milligauss_per_unit` is set, else relative to R at `reference_field_mg`.
template <typename Scalar>
struct QualityOptions {
  /// mGauss per unit of the data (nT: 0.01, uT: 10, G: 1000, mG: 1, T: 1e7); unset when the
  /// unit is not known.
  std::optional<Scalar> milligauss_per_unit;
  /// The field at which the limits in mGauss become ratios when the unit is unknown.
  Scalar reference_field_mg = Scalar(500);
  Scalar min_samples_per_parameter = Scalar(10);
  /// Smallest accepted std(|h|) / mean(|h|) of the raw readings.
  Scalar min_magnitude_spread = Scalar(1e-4);
  /// Smallest accepted RMS angular distance of the directions from one cone (degrees, 3-D).
  Scalar min_axis_spread_deg = Scalar(8);
  /// ArduPilot's FIELD_RADIUS_MIN/MAX (mGauss), for the data's own radius (3-D, unit known).
  Scalar radius_min_mg = Scalar(150), radius_max_mg = Scalar(950);
  /// Largest |b_i| (mGauss): soft (ArduPilot's earlier 1000) and hard (COMPASS_OFFS_MAX 1800).
  Scalar offset_warn_mg = Scalar(1000), offset_max_mg = Scalar(1800);
  /// ArduPilot's bounds on the correction's diagonal and off-diagonal entries.
  Scalar diagonal_min = Scalar(0.2), diagonal_max = Scalar(5), off_diagonal_max = Scalar(1);
  /// Bounds on the singular values of W: hard (ArduPilot's diagonal range) and soft
  /// (COMPASS_MAX_SCALE_FACTOR 1.5 and its inverse).
  Scalar eigen_min = Scalar(0.2), eigen_max = Scalar(5);
  Scalar scale_min = Scalar(1.0 / 1.5), scale_max = Scalar(1.5);
  /// Largest RMS residual (mGauss): ArduPilot's COMPASS_CAL_FIT default.
  Scalar residual_max_mg = Scalar(16);
  /// Largest hard-iron 1-sigma along the weakest direction / R: soft and hard.
  Scalar sigma_warn_ratio = Scalar(0.03), sigma_max_ratio = Scalar(0.1);
};

/// The verdict and every gate (indexed by Gate). No heap.
template <typename Scalar>
struct Quality {
  std::array<GateResult<Scalar>, kGateCount> gates{};
  Verdict verdict = Verdict::Reject;

  const GateResult<Scalar>& operator[](Gate g) const noexcept {
    return gates[static_cast<std::size_t>(g)];
  }
  bool failed(Gate g) const noexcept { return !(*this)[g].pass; }
  bool accepted() const noexcept { return verdict == Verdict::Accept; }
  int failures(bool hard) const noexcept {
    int n = 0;
    for (const auto& g : gates) n += (!g.pass && g.hard == hard) ? 1 : 0;
    return n;
  }
};

namespace detail {

/// Relative standard deviation of |h| over the finite columns (Welford's update, so a
/// normalising driver's 1e-16 is resolved).
template <typename Scalar, typename Derived>
Scalar magnitude_spread(const Eigen::MatrixBase<Derived>& samples) noexcept {
  Scalar mean = 0, m2 = 0;
  Eigen::Index n = 0;
  for (Eigen::Index k = 0; k < samples.cols(); ++k) {
    if (!samples.col(k).allFinite()) continue;
    const Scalar m = samples.col(k).norm();
    ++n;
    const Scalar delta = m - mean;
    mean += delta / Scalar(n);
    m2 += delta * (m - mean);
  }
  if (n < 2 || !(mean > Scalar(0))) return Scalar(0);
  return std::sqrt(m2 / Scalar(n)) / mean;
}

/// RMS angular distance (degrees) of the calibrated directions u_k = W (h_k - b) / |.| from
/// their best-fit cone (header comment); NaN without two usable samples.
template <typename Scalar, typename Derived>
Scalar axis_spread_deg(const Calibration<Scalar, 3>& cal,
                       const Eigen::MatrixBase<Derived>& samples) noexcept {
  using V = Eigen::Matrix<Scalar, 3, 1>;
  using M = Eigen::Matrix<Scalar, 3, 3>;
  const M& w = cal.correction();
  const V& b = cal.hard_iron();
  Eigen::Index n = 0;
  auto direction = [&](Eigen::Index k, V& u) {
    if (!samples.col(k).allFinite()) return false;
    u = w * (samples.col(k) - b);
    const Scalar len = u.norm();
    if (!(len > Scalar(0)) || !std::isfinite(len)) return false;
    u /= len;
    return true;
  };
  // The mean and the scatter about it in one pass, from the offsets d = u - u0 from the first
  // direction u0: sum d d' - n m_d m_d', whose cancellation scales with the spread of the
  // directions (small where the gate matters), not with |u| = 1.
  V u, u0 = V::Zero(), sum_d = V::Zero();
  M moment = M::Zero();
  for (Eigen::Index k = 0; k < samples.cols(); ++k)
    if (direction(k, u)) {
      if (n == 0) u0 = u;
      const V d = u - u0;
      sum_d += d;
      moment.noalias() += d * d.transpose();
      ++n;
    }
  if (n < 2) return std::numeric_limits<Scalar>::quiet_NaN();
  const V mean_d = sum_d / Scalar(n);
  const M scatter = moment - Scalar(n) * (mean_d * mean_d.transpose());
  const Eigen::SelfAdjointEigenSolver<M> es(scatter);
  if (es.info() != Eigen::Success) return std::numeric_limits<Scalar>::quiet_NaN();
  const V axis = es.eigenvectors().col(0);
  Scalar sum = 0, sum2 = 0;
  for (Eigen::Index k = 0; k < samples.cols(); ++k)
    if (direction(k, u)) {
      const Scalar polar = std::acos(std::min(Scalar(1), std::max(Scalar(-1), u.dot(axis))));
      sum += polar;
      sum2 += polar * polar;
    }
  const Scalar m = sum / Scalar(n);
  return rad_to_deg(std::sqrt(std::max(Scalar(0), sum2 / Scalar(n) - m * m)));
}

}  // namespace detail

/// The gates of a fit `r` of `Model` on the `samples` it was fitted to (one reading per column,
/// sensor frame, data's unit), with its diagnostics `d` (diagnose(), for the Cramer-Rao bound
/// when the fit has no covariance). A fit that is not Ok gives a Reject on the `fit` gate with
/// the others not evaluated. Fixed-size types only, no heap.
template <typename Model, typename Scalar, int Dim, typename Derived>
Quality<Scalar> assess(const FitResult<Scalar, Dim, Model>& r, const Diagnostics<Scalar, Dim>& d,
                       const Eigen::MatrixBase<Derived>& samples,
                       const QualityOptions<Scalar>& o = {}) noexcept {
  static_assert(Derived::RowsAtCompileTime == Dim, "magcal: samples must have Dim rows");
  using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  constexpr Scalar inf = std::numeric_limits<Scalar>::infinity();
  constexpr Scalar nan = std::numeric_limits<Scalar>::quiet_NaN();
  Quality<Scalar> q;
  for (int i = 0; i < kGateCount; ++i) q.gates[std::size_t(i)].id = static_cast<Gate>(i);
  auto set = [&q](Gate g, bool hard, Scalar value, Scalar lower, Scalar upper, GateUnit unit) {
    auto& x = q.gates[static_cast<std::size_t>(g)];
    x.hard = hard;
    x.evaluated = true;
    x.value = value;
    x.lower = lower;
    x.upper = upper;
    x.unit = unit;
    x.pass = value >= lower && value <= upper;  // false for NaN
  };
  // The soft gates keep their kind when not evaluated.
  for (Gate g : {Gate::HardIron, Gate::ScaleFactor, Gate::HardIronSigma, Gate::Converged})
    q.gates[static_cast<std::size_t>(g)].hard = false;

  set(Gate::Fit, true, r.ok() ? Scalar(1) : Scalar(0), Scalar(1), inf, GateUnit::None);
  const Scalar field = r.field_strength;
  if (!r.ok() || !(field > Scalar(0)) || !std::isfinite(field)) {
    q.verdict = Verdict::Reject;
    return q;
  }

  const bool known = o.milligauss_per_unit.has_value() && *o.milligauss_per_unit > Scalar(0);
  const Scalar to_mg = known ? *o.milligauss_per_unit : Scalar(0);
  // A limit in mGauss: as is when the unit is known, else relative to R at the reference field.
  auto mg_value = [&](Scalar v) { return known ? v * to_mg : v / field; };
  auto mg_limit = [&](Scalar mg) { return known ? mg : mg / o.reference_field_mg; };
  const GateUnit mg_unit = known ? GateUnit::Milligauss : GateUnit::Field;

  constexpr int p = Model::template parameters<Dim>;
  const Scalar n = Scalar(r.samples);
  set(Gate::Determined, true, n - Scalar(p), Scalar(1), inf, GateUnit::Samples);
  set(Gate::SamplesPerParameter, true, n / Scalar(p), o.min_samples_per_parameter, inf,
      GateUnit::Samples);
  set(Gate::MagnitudeSpread, true, detail::magnitude_spread<Scalar>(samples),
      o.min_magnitude_spread, inf, GateUnit::None);
  if constexpr (Dim == 3)
    set(Gate::SingleAxis, true, detail::axis_spread_deg<Scalar>(r.calibration, samples),
        o.min_axis_spread_deg, inf, GateUnit::Degrees);
  if (Dim == 3 && known && d.valid)
    set(Gate::FieldRange, true, d.radius * to_mg, o.radius_min_mg, o.radius_max_mg,
        GateUnit::Milligauss);

  const Vector b = r.calibration.hard_iron();
  const Matrix w = r.calibration.correction();
  const Scalar b_max = mg_value(b.cwiseAbs().maxCoeff());
  set(Gate::HardIron, false, b_max, -inf, mg_limit(o.offset_warn_mg), mg_unit);
  set(Gate::HardIronMax, true, b_max, -inf, mg_limit(o.offset_max_mg), mg_unit);

  // The diagonal entry farthest outside (or nearest the edge of) the range, by ratio.
  Scalar diag = w(0, 0), worst = -inf, off = 0;
  for (int i = 0; i < Dim; ++i) {
    const Scalar v = w(i, i);
    const Scalar out = v > Scalar(0) ? std::max(o.diagonal_min / v, v / o.diagonal_max) : inf;
    if (!(out <= worst)) {
      worst = out;
      diag = v;
    }
    for (int j = 0; j < Dim; ++j)
      if (i != j) off = std::max(off, std::abs(w(i, j)));
  }
  set(Gate::CorrectionDiagonal, true, diag, o.diagonal_min, o.diagonal_max, GateUnit::None);
  set(Gate::CorrectionOffDiagonal, true, w.allFinite() ? off : nan, -inf, o.off_diagonal_max,
      GateUnit::None);
  // Singular values of W, from the eigenvalues of W' W.
  const Eigen::SelfAdjointEigenSolver<Matrix> es(w.transpose() * w, Eigen::EigenvaluesOnly);
  const bool es_ok = w.allFinite() && es.info() == Eigen::Success;
  const Scalar s_min = es_ok ? std::sqrt(std::max(Scalar(0), es.eigenvalues()(0))) : nan;
  const Scalar s_max = es_ok ? std::sqrt(std::max(Scalar(0), es.eigenvalues()(Dim - 1))) : nan;
  auto extreme = [&](Scalar lo, Scalar hi) {  // the singular value farther out, by ratio
    if (!es_ok) return nan;
    if (!(s_min > Scalar(0))) return s_min;
    return lo / s_min >= s_max / hi ? s_min : s_max;
  };
  set(Gate::CorrectionEigenvalues, true, extreme(o.eigen_min, o.eigen_max), o.eigen_min,
      o.eigen_max, GateUnit::None);
  set(Gate::ScaleFactor, false, extreme(o.scale_min, o.scale_max), o.scale_min, o.scale_max,
      GateUnit::None);

  // With a robust loss, the noise its residuals imply (the M-estimator's scale): the spikes it
  // set aside are not the sensor's noise, and the spike test reports them.
  const auto& rs = r.refinement;
  const bool robust = rs.refined && rs.loss != Loss::None && rs.noise_sigma > Scalar(0);
  set(Gate::Residual, true, mg_value(robust ? rs.noise_sigma : r.residual_rms), -inf,
      mg_limit(o.residual_max_mg), mg_unit);

  // The hard-iron 1-sigma along its weakest direction: the fit's covariance, else the bound.
  Scalar sigma = nan;
  if (r.covariance_known && r.covariance.allFinite()) {
    const Eigen::SelfAdjointEigenSolver<Matrix> cb(
        Matrix(r.covariance.template topLeftCorner<Dim, Dim>()), Eigen::EigenvaluesOnly);
    if (cb.info() == Eigen::Success) sigma = std::sqrt(std::max(Scalar(0), cb.eigenvalues()(Dim - 1)));
  } else if (d.valid && d.bound_ok) {
    sigma = d.weakest_sigma;
  }
  set(Gate::HardIronSigma, false, sigma / field, -inf, o.sigma_warn_ratio, GateUnit::Field);
  if (std::isfinite(sigma))
    set(Gate::HardIronSigmaMax, true, sigma / field, -inf, o.sigma_max_ratio, GateUnit::Field);

  if (r.refinement.refined)
    set(Gate::Converged, false,
        r.refinement.termination == Termination::MaxIterations ? Scalar(0) : Scalar(1), Scalar(1),
        inf, GateUnit::None);

  q.verdict = q.failures(true) > 0 ? Verdict::Reject
              : q.failures(false) > 0 ? Verdict::Warn
                                      : Verdict::Accept;
  return q;
}

}  // namespace magcal
