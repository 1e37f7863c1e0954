// magcal: the rotation between the calibrated magnetometer frame and the accelerometer (body)
// frame, and the dip, from the dip invariant; docs/theory/alignment.md derives what follows.
//
// Model. A calibration (two-step or refine.hpp) gives the field in the magnetometer's own
// calibrated frame, m_k = W (h_k - b), |m_k| = R. Magnetometer data alone cannot see a rotation
// of that frame (W and Q W fit the same sphere), but the accelerometer can: with u_k the unit
// specific force in the body (accelerometer) frame, which points UP at rest (heading.hpp's sign:
// a level sensor at rest reads (0, 0, -g) in NED body axes), and the Earth field pointing down
// by the dip I (inclination, positive in the northern hemisphere; docs/theory/heading.md), every
// attitude gives
//     u_k . (R_am m_k / |m_k|) = -sin I                                   (1)
// (the "constant intersection angle" of Liu, Li, Zhang, Feng, "Novel calibration algorithm for a
// three-axis strapdown magnetometer", Sensors 14(5), 2014; Papafotis & Sotiriadis, "Accelerometer
// and magnetometer joint calibration and axes alignment", Technologies 8(1), 11, 2020; the
// magnetometer's own calibration as in Vasconcelos et al., "Geometric approach to strapdown
// magnetometer calibration in sensor frame", IEEE Trans. Aerosp. Electron. Syst. 47(2), 2011;
// docs/references.md). R_am maps calibrated-magnetometer vectors into the body frame. The
// estimate minimises
//     sum_k r_k^2,   r_k = u(t_k - delay) . v_k + sin I,   v_k = R_am m_k / |m_k|,
// over the rotation (left increments R_am <- exp([phi]x) R_am, phi a rotation vector in the body
// frame, radians), the dip I (radians) and, optionally, the magnetometer's delay (seconds: a
// reading stamped t is the field at t - delay; the gravity direction is interpolated there).
//
// Jacobian (exact; tests/test_alignment.cpp checks it against central differences):
//     dr/dphi = v_k x u_k,   dr/dI = cos I,   dr/d delay = -(du^/dt) . v_k,
// with du^/dt the slope of the normalised linear interpolant of the gravity track.
//
// Observability (docs/theory/alignment.md): row k of the Jacobian is cos I [e_k; 1] (and the delay
// term), e_k = (v_k x u_k) / |v_k x u_k| the body-frame magnetic east. The rotation and the dip
// are determined iff the e_k seen do not all lie in one plane a . e = c: a rotation by alpha
// about the body axis a with the dip changed by -c alpha leaves every residual unchanged. One
// attitude (e constant) determines one combination; rotations about the vertical only (one
// gravity direction, e on the great circle normal to it, c = 0) determine the two tilts and the
// dip but not the rotation about gravity; rotations about any one fixed body axis leave a
// rotation about that axis traded against the dip. Rotations about two different axes determine
// all four. The delay is seen only while the sensor rotates.
//
// Solver: detail/lm.hpp's Levenberg-Marquardt (x10 / /10 damping; a step is kept only when the
// cost falls), stopping on the scaled gradient (0.01 sqrt(epsilon)), on a step taken that was
// smaller than step_tolerance of its own standard deviations, on the relative decrease of the
// cost, or when no damped step lowers it. Start: the 24 right-angle rotations (signed axis
// permutations) are tried with the dip at its best value for each, and the cheapest starts the
// iteration, so a board mounted at a multiple of 90 degrees needs no hint. Covariance:
// sigma^2 (J'J)^-1, sigma^2 = cost / (N - P), the residuals' variance as refine.hpp scales it.
// Status Degenerate when the equilibrated information's smallest to largest eigenvalue ratio,
// square-rooted (the "excitation"), is below options.min_excitation; the result then names the
// weakest direction. Nothing in align() allocates; the samples are views the caller owns.
#pragma once

#include "magcal/attitude/heading.hpp"
#include "magcal/core/assert.hpp"
#include "magcal/core/calibration.hpp"
#include "magcal/core/constants.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/refine_summary.hpp"
#include "magcal/core/status.hpp"
#include "magcal/detail/gravity.hpp"
#include "magcal/detail/lm.hpp"
#include "magcal/detail/robust.hpp"
#include "magcal/detail/small_dense.hpp"
#include "magcal/detail/so3.hpp"
#include "magcal/detail/views.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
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

/// Why the alignment returned what it did (AlignmentResult::code; text by reason()).
enum class AlignmentCode : std::uint8_t {
  Ok,                  ///< count = iterations
  InvalidOption,       ///< count = which option (see check_alignment_options), value = its value
  SizeMismatch,        ///< count = magnetometer columns, total = gravity (or time) entries
  CalibrationNotFinite,///< the calibration has a non-finite entry
  TooFewSamples,       ///< count = usable samples (finite, non-zero field and gravity), total = needed
  NoTime,              ///< the delay was asked for without a time column, or time not increasing
  Degenerate,          ///< value[0] = excitation, value[1] = its minimum; weakest = direction
  NotConverged,        ///< count = iterations, value = {initial, final cost, Newton step sigma}
  NumericalFailure,    ///< the information could not be factored on finite input
  Uncertain,           ///< value = {largest angle sigma, its maximum} (rad); weakest = its direction
  DipImplausible,      ///< value = {dip, expected dip, largest difference} (rad)
  NearPole,            ///< value = {dip, max_dip_unreferenced_rad} (rad); no expected dip given
};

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
  AlignmentCode code = AlignmentCode::TooFewSamples;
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
  Scalar values[3] = {0, 0, 0};  ///< the code's numbers (see AlignmentCode)
  std::int64_t count = 0, total = 0;

  bool ok() const noexcept { return status == Status::Ok; }
  /// Rotation angle |rotation_vector|, rad.
  Scalar angle_rad() const noexcept { return rotation_vector.norm(); }
  /// 1-sigma of the small rotation about each body axis (rad); zero when unknown.
  Vector3 rotation_sigma_rad() const noexcept {
    return covariance.diagonal().template head<3>().cwiseMax(Scalar(0)).cwiseSqrt();
  }
  Scalar dip_sigma_rad() const noexcept { return std::sqrt(std::max(Scalar(0), covariance(3, 3))); }
  Scalar delay_sigma_s() const noexcept { return std::sqrt(std::max(Scalar(0), covariance(4, 4))); }

  /// The reason in words, written on the first call into the result's own buffer.
  const char* reason() const noexcept {
    if (!rendered_) {
      render();
      rendered_ = true;
    }
    return text_.data();
  }

  void set(Status s, AlignmentCode c) noexcept {
    status = s;
    code = c;
    rendered_ = false;
  }

 private:
  void render() const noexcept {
    using detail::print_to;
    char* out = text_.data();
    const std::size_t size = text_.size();
    const auto c = static_cast<long long>(count);
    const auto t = static_cast<long long>(total);
    const auto& v = values;
    switch (code) {
      case AlignmentCode::Ok:
        print_to(out, size, "ok (aligned in %lld iterations, excitation %.3g)", c, double(excitation));
        return;
      case AlignmentCode::InvalidOption: {
        static constexpr const char* names[] = {
            "gravity", "static_accel_tolerance", "static_rate_max", "anchor_gain", "max_carry_s",
            "max_iterations", "cost_tolerance", "step_tolerance", "initial_damping",
            "initial_rotation", "max_delay_s", "min_excitation", "max_angle_sigma_rad",
            "expected_dip_rad", "max_dip_error_rad", "max_dip_unreferenced_rad"};
        const char* name = (c >= 0 && c < 16) ? names[c] : "an option";
        print_to(out, size, "alignment option %s out of range (got %.3g)", name, double(v[0]));
        return;
      }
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
                 double(v[0]), double(v[1]), double(weakest(0)), double(weakest(1)),
                 double(weakest(2)), double(weakest(3)), double(weakest(4)));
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
                 rad_to_deg(double(v[0])), double(weakest(0)), double(weakest(1)),
                 double(weakest(2)), rad_to_deg(double(v[1])));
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

  mutable std::array<char, 256> text_{};
  mutable bool rendered_ = false;
};

/// What the quasi-static selection found.
template <typename Scalar>
struct StaticSelection {
  std::int64_t count = 0;     ///< samples selected
  Scalar gravity = Scalar(0); ///< the |g| used (accelerometer's unit)
};

namespace detail {

/// Which option is out of range (index as in AlignmentResult's names), or -1.
template <typename Scalar>
int check_alignment_options(const AlignmentOptions<Scalar>& o, Scalar& value) noexcept {
  auto bad = [&](bool ok, Scalar v) {
    value = v;
    return !ok;
  };
  auto fin = [](Scalar v) { return std::isfinite(v); };
  if (bad(fin(o.gravity) && o.gravity >= Scalar(0), o.gravity)) return 0;
  if (bad(fin(o.static_accel_tolerance) && o.static_accel_tolerance > Scalar(0),
          o.static_accel_tolerance))
    return 1;
  if (bad(fin(o.static_rate_max) && o.static_rate_max > Scalar(0), o.static_rate_max)) return 2;
  if (bad(fin(o.anchor_gain) && o.anchor_gain > Scalar(0) && o.anchor_gain <= Scalar(1),
          o.anchor_gain))
    return 3;
  if (bad(fin(o.max_carry_s) && o.max_carry_s >= Scalar(0), o.max_carry_s)) return 4;
  if (bad(o.max_iterations >= 1, Scalar(o.max_iterations))) return 5;
  if (bad(fin(o.cost_tolerance) && o.cost_tolerance >= Scalar(0), o.cost_tolerance)) return 6;
  if (bad(fin(o.step_tolerance) && o.step_tolerance >= Scalar(0), o.step_tolerance)) return 7;
  if (bad(fin(o.initial_damping) && o.initial_damping > Scalar(0), o.initial_damping)) return 8;
  const Eigen::Matrix<Scalar, 3, 3>& r = o.initial_rotation;
  const Scalar orth = (r.transpose() * r - Eigen::Matrix<Scalar, 3, 3>::Identity()).cwiseAbs().maxCoeff();
  if (bad(r.allFinite() && orth < Scalar(1e-3) && r.determinant() > Scalar(0), orth)) return 9;
  if (bad(fin(o.max_delay_s) && o.max_delay_s > Scalar(0), o.max_delay_s)) return 10;
  if (bad(fin(o.min_excitation) && o.min_excitation >= Scalar(0) && o.min_excitation < Scalar(1),
          o.min_excitation))
    return 11;
  if (bad(fin(o.max_angle_sigma_rad) && o.max_angle_sigma_rad > Scalar(0), o.max_angle_sigma_rad))
    return 12;
  if (bad(std::isnan(o.expected_dip_rad) ||
              (std::abs(o.expected_dip_rad) <= pi<Scalar> / Scalar(2)),
          o.expected_dip_rad))
    return 13;
  if (bad(fin(o.max_dip_error_rad) && o.max_dip_error_rad > Scalar(0), o.max_dip_error_rad))
    return 14;
  if (bad(fin(o.max_dip_unreferenced_rad) && o.max_dip_unreferenced_rad > Scalar(0) &&
              o.max_dip_unreferenced_rad <= pi<Scalar> / Scalar(2),
          o.max_dip_unreferenced_rad))
    return 15;
  return -1;
}

/// The alignment's residuals and Jacobian over the caller's views. Parameters
/// x = [phi (3); dip; delay]; the rotation is held as R and phi is a left increment about it.
template <typename Scalar>
struct AlignmentProblem {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Row = Eigen::Matrix<Scalar, 5, 1>;
  using Info = Eigen::Matrix<Scalar, 5, 5>;

  const Calibration<Scalar, 3>& cal;
  View3X<Scalar> mag;   // raw readings, sensor frame
  View3X<Scalar> up;    // gravity direction (specific force), body frame; zero = none
  ViewX<Scalar> time;   // s; used only with the delay
  bool with_delay;
  Scalar max_delay;

  /// Unit calibrated field of sample k, or false.
  bool field_dir(Eigen::Index k, Vector3& m) const noexcept {
    const auto h = mag.col(k);
    if (!h.allFinite()) return false;
    m = cal.apply(h);
    const Scalar n = m.norm();
    if (!(n > Scalar(0)) || !std::isfinite(n)) return false;
    m /= n;
    return true;
  }

  static bool unit_up(const Vector3& u, Vector3& out) noexcept {
    if (!u.allFinite()) return false;
    const Scalar n = u.norm();
    if (!(n > Scalar(0)) || !std::isfinite(n)) return false;
    out = u / n;
    return true;
  }

  /// Gravity direction at sample k's time minus `delay`, with its time derivative.
  bool up_at(Eigen::Index k, Scalar delay, Vector3& u, Vector3& du) const noexcept {
    du.setZero();
    if (!with_delay) return unit_up(up.col(k), u);
    const Eigen::Index n = up.cols();
    const Scalar tk = time(k);
    if (!(tk - max_delay >= time(0)) || !(tk + max_delay <= time(n - 1))) return false;
    const Scalar tau = tk - delay;
    Eigen::Index i = k;
    while (i > 0 && time(i) > tau) --i;
    while (i + 1 < n - 1 && time(i + 1) <= tau) ++i;
    if (i + 1 >= n) return false;
    Vector3 u0, u1;
    if (!unit_up(up.col(i), u0) || !unit_up(up.col(i + 1), u1)) return false;
    const Scalar dt = time(i + 1) - time(i);
    if (!(dt > Scalar(0))) return false;
    const Scalar a = (tau - time(i)) / dt;
    const Vector3 p = u0 + a * (u1 - u0);
    const Scalar pn = p.norm();
    if (!(pn > Scalar(0))) return false;
    u = p / pn;
    const Vector3 dp = (u1 - u0) / dt;
    du = (dp - u * u.dot(dp)) / pn;
    return true;
  }

  /// With the delay, whether sample k takes part: its time is at least max_delay from either
  /// end and every gravity column from the last at or before t_k - max_delay to the first at or
  /// after t_k + max_delay is valid, so its residual exists for every delay considered and the
  /// sample set does not change with the delay (a set that changed would make the cost jump as
  /// the delay moves an interpolation point into a gap of the gravity track, and stall the fit
  /// at tiny damped steps). Calls must come with increasing k; O(N) over a pass.
  struct WindowScan {
    const AlignmentProblem& p;
    Eigen::Index lo = 0, hi = -1, last_bad = -1;
    bool ok(Eigen::Index k) noexcept {
      if (!p.with_delay) return true;
      const Eigen::Index n = p.up.cols();
      const Scalar tk = p.time(k);
      if (!(tk - p.max_delay >= p.time(0)) || !(tk + p.max_delay <= p.time(n - 1))) return false;
      while (hi + 1 < n && (hi < 0 || p.time(hi) < tk + p.max_delay)) {
        ++hi;
        Vector3 u;
        if (!unit_up(p.up.col(hi), u)) last_bad = hi;
      }
      while (lo + 1 < n && p.time(lo + 1) <= tk - p.max_delay) ++lo;
      return last_bad < lo;
    }
  };

  /// r_k and, when `jac`, its gradient for rotation `r`, dip, delay.
  bool residual(Eigen::Index k, const Matrix3& r, Scalar dip, Scalar delay, Scalar& res,
                Row* jac) const noexcept {
    Vector3 m, u, du;
    if (!field_dir(k, m) || !up_at(k, delay, u, du)) return false;
    const Vector3 v = r * m;
    res = u.dot(v) + std::sin(dip);
    if (jac) {
      jac->template head<3>() = v.cross(u);
      (*jac)(3) = std::cos(dip);
      (*jac)(4) = with_delay ? -du.dot(v) : Scalar(0);
    }
    return std::isfinite(res);
  }

  struct Eval {
    bool valid = false;
    Scalar cost = Scalar(0);
    Info h = Info::Zero();
    Row g = Row::Zero();
    std::int64_t used = 0;
  };

  Eval evaluate(const Matrix3& r, Scalar dip, Scalar delay, bool jac) const noexcept {
    Eval e;
    Row j;
    Scalar res = Scalar(0);
    WindowScan window{*this};
    for (Eigen::Index k = 0; k < mag.cols(); ++k) {
      if (!window.ok(k) || !residual(k, r, dip, delay, res, jac ? &j : nullptr)) continue;
      e.cost += res * res;
      ++e.used;
      if (jac) {
        e.h.template selfadjointView<Eigen::Lower>().rankUpdate(j, Scalar(1));
        e.g.noalias() += res * j;
      }
    }
    if (jac) e.h = e.h.template selfadjointView<Eigen::Lower>();
    e.valid = std::isfinite(e.cost) && (!jac || (e.h.allFinite() && e.g.allFinite()));
    return e;
  }

  /// The best dip for rotation r (the mean of -u . v) and the cost there, at zero delay.
  Scalar profiled(const Matrix3& r, Scalar& dip) const noexcept {
    Scalar s1 = Scalar(0), s2 = Scalar(0);
    std::int64_t n = 0;
    Vector3 m, u, du;
    WindowScan window{*this};
    for (Eigen::Index k = 0; k < mag.cols(); ++k) {
      if (!window.ok(k) || !field_dir(k, m) || !up_at(k, Scalar(0), u, du)) continue;
      const Scalar c = u.dot(r * m);
      s1 += c;
      s2 += c * c;
      ++n;
    }
    if (n == 0) return std::numeric_limits<Scalar>::infinity();
    const Scalar mean = s1 / Scalar(n);
    dip = std::asin(std::min(Scalar(1), std::max(Scalar(-1), -mean)));
    return s2 - Scalar(n) * mean * mean;
  }
};

/// The 24 proper rotations that permute the axes with signs, index 0 the identity.
template <typename Scalar>
Eigen::Matrix<Scalar, 3, 3> right_angle_rotation(int index) noexcept {
  static constexpr int perms[6][3] = {{0, 1, 2}, {1, 2, 0}, {2, 0, 1},
                                      {0, 2, 1}, {2, 1, 0}, {1, 0, 2}};
  int found = 0;
  for (int p = 0; p < 6; ++p)
    for (int s = 0; s < 8; ++s) {
      Eigen::Matrix<Scalar, 3, 3> m = Eigen::Matrix<Scalar, 3, 3>::Zero();
      for (int i = 0; i < 3; ++i) m(i, perms[p][i]) = (s >> i) & 1 ? Scalar(-1) : Scalar(1);
      if (m.determinant() < Scalar(0)) continue;
      if (found++ == index) return m;
    }
  return Eigen::Matrix<Scalar, 3, 3>::Identity();
}

}  // namespace detail

/// Marks the quasi-static samples: writes into `up_out` (3 x N, the caller's) the unit specific
/// force a_k / |a_k| where | |a_k| / g - 1 | <= static_accel_tolerance and, when `gyro` has N
/// columns (rad/s; pass a 3 x 0 matrix for none), |omega_k| <= static_rate_max; zero elsewhere.
/// `accel`: 3 x N, body frame, any unit. Does not allocate. Sizes must agree (MAGCAL_ENSURE).
template <typename Scalar>
StaticSelection<Scalar> quasi_static_up(const detail::View3X<Scalar>& accel,
                                        const detail::View3X<Scalar>& gyro,
                                        const AlignmentOptions<Scalar>& options,
                                        detail::Out3X<Scalar> up_out) noexcept {
  MAGCAL_ENSURE(up_out.cols() == accel.cols(), "quasi_static_up: up_out must have N columns");
  StaticSelection<Scalar> s;
  s.gravity = detail::gravity_of(accel, gyro, options);
  for (Eigen::Index k = 0; k < accel.cols(); ++k) {
    if (s.gravity > Scalar(0) && detail::quasi_static_at(accel, gyro, k, s.gravity, options)) {
      up_out.col(k) = accel.col(k).normalized();
      ++s.count;
    } else {
      up_out.col(k).setZero();
    }
  }
  return s;
}

/// The gravity direction (unit specific force, body frame) at every sample, carried by the
/// gyroscope between quasi-static samples (quasi_static_up()'s test): a forward and a backward
/// pass integrate du/dt = -omega x u (omega the body rate, rad/s, the mean of two samples over
/// each interval) and pull towards each quasi-static accelerometer sample with weight
/// `anchor_gain`; the two passes are blended by the time since the last and until the next
/// quasi-static sample, so a gyroscope bias's drift is shared out linearly. Samples further than
/// max_carry_s from every quasi-static sample get a zero column (no gravity: align() skips them).
/// `time`: seconds, strictly increasing, N entries. Writes `up_out` (3 x N, the caller's); does
/// not allocate. Returns the quasi-static count and |g|; count 0 when time does not increase.
template <typename Scalar>
StaticSelection<Scalar> track_gravity(const detail::View3X<Scalar>& accel,
                                      const detail::View3X<Scalar>& gyro,
                                      const detail::ViewX<Scalar>& time,
                                      const AlignmentOptions<Scalar>& options,
                                      detail::Out3X<Scalar> up_out) noexcept {
  using V = Eigen::Matrix<Scalar, 3, 1>;
  const Eigen::Index n = accel.cols();
  MAGCAL_ENSURE(up_out.cols() == n, "track_gravity: up_out must have N columns");
  StaticSelection<Scalar> s;
  up_out.setZero();
  if (gyro.cols() != n || time.size() != n || n == 0) return s;
  for (Eigen::Index k = 0; k + 1 < n; ++k)
    if (!(time(k + 1) > time(k))) return s;
  s.gravity = detail::gravity_of(accel, gyro, options);
  if (!(s.gravity > Scalar(0))) return s;
  auto is_static = [&](Eigen::Index k) {
    return detail::quasi_static_at(accel, gyro, k, s.gravity, options);
  };
  auto rate = [&](Eigen::Index k) -> V {
    const V w = (gyro.col(k) + gyro.col(k + 1)) / Scalar(2);
    return w.allFinite() ? w : V::Zero();
  };
  const Scalar gain = options.anchor_gain, carry = options.max_carry_s;
  // Forward.
  V u = V::Zero();
  bool valid = false;
  Scalar t_anchor = Scalar(0);
  for (Eigen::Index k = 0; k < n; ++k) {
    if (k > 0 && valid) u = detail::so3_exp<Scalar>(-rate(k - 1) * (time(k) - time(k - 1))) * u;
    if (is_static(k)) {
      const V a = accel.col(k).normalized();
      u = valid ? ((Scalar(1) - gain) * u + gain * a).normalized() : a;
      valid = true;
      t_anchor = time(k);
      ++s.count;
    }
    if (valid && time(k) - t_anchor <= carry) up_out.col(k) = u;
  }
  // Backward, blended.
  valid = false;
  Eigen::Index prev = n - 1;  // the last quasi-static sample at or before k (or -1)
  while (prev >= 0 && !is_static(prev)) --prev;
  for (Eigen::Index k = n - 1; k >= 0; --k) {
    if (k < n - 1 && valid) u = detail::so3_exp<Scalar>(rate(k) * (time(k + 1) - time(k))) * u;
    if (is_static(k)) {
      const V a = accel.col(k).normalized();
      u = valid ? ((Scalar(1) - gain) * u + gain * a).normalized() : a;
      valid = true;
      t_anchor = time(k);
    }
    if (prev > k) {
      prev = k;
      while (prev >= 0 && !is_static(prev)) --prev;
    }
    const Scalar age_b = valid ? t_anchor - time(k) : std::numeric_limits<Scalar>::infinity();
    const Scalar age_f = prev >= 0 ? time(k) - time(prev) : std::numeric_limits<Scalar>::infinity();
    const bool fwd = up_out.col(k).squaredNorm() > Scalar(0);
    const bool bwd = valid && age_b <= carry;
    if (fwd && bwd) {
      const Scalar sum = age_f + age_b;
      const Scalar wf = sum > Scalar(0) ? age_b / sum : Scalar(0.5);
      const V b = wf * up_out.col(k) + (Scalar(1) - wf) * u;
      const Scalar bn = b.norm();
      if (bn > Scalar(0)) up_out.col(k) = b / bn;
    } else if (bwd) {
      up_out.col(k) = u;
    }
  }
  return s;
}

namespace detail {

/// The alignment as lm_minimise() sees it: x = (R_am, dip, delay), steps [phi; dip; delay] with
/// phi a left increment of the rotation. Without the delay its row and column of J'J are the
/// identity's and its step zero.
template <typename Scalar>
struct AlignmentLm {
  using Problem = AlignmentProblem<Scalar>;
  using Matrix3 = typename Problem::Matrix3;
  using Row = typename Problem::Row;
  using Eval = typename Problem::Eval;
  struct State {
    Matrix3 rot;
    Scalar dip, delay;
  };
  const Problem& prob;

  Eval evaluate(const State& x) const noexcept {
    Eval e = prob.evaluate(x.rot, x.dip, x.delay, true);
    if (!prob.with_delay) {  // a unit, unused pivot
      e.h.row(4).setZero();
      e.h.col(4).setZero();
      e.h(4, 4) = Scalar(1);
      e.g(4) = Scalar(0);
    }
    return e;
  }
  State plus(const State& x, const Row& step) const noexcept {
    return {so3_exp<Scalar>(step.template head<3>()) * x.rot, x.dip + step(3),
            prob.with_delay ? x.delay + step(4) : Scalar(0)};
  }
  /// The same samples, the delay and the dip within their ranges; the rotation kept is
  /// re-orthonormalised.
  bool accept(State& x, const Eval& trial, const Eval& current) const noexcept {
    if (!(trial.used == current.used && std::abs(x.delay) <= prob.max_delay &&
          std::abs(x.dip) <= pi<Scalar> / Scalar(2)))
      return false;
    x.rot = reorthonormalize<Scalar>(x.rot);
    return true;
  }
};

/// align()'s input checks: false with `out` set to the refusal (InvalidOption, SizeMismatch,
/// CalibrationNotFinite, NoTime).
template <typename Scalar>
bool check_align_inputs(const Calibration<Scalar, 3>& calibration, const View3X<Scalar>& mag,
                        const View3X<Scalar>& up, const AlignmentOptions<Scalar>& options,
                        const ViewX<Scalar>& time, AlignmentResult<Scalar>& out) noexcept {
  Scalar bad_value = Scalar(0);
  const int bad = check_alignment_options(options, bad_value);
  if (bad >= 0) {
    out.count = bad;
    out.values[0] = bad_value;
    out.set(Status::InvalidOption, AlignmentCode::InvalidOption);
    return false;
  }
  if (up.cols() != mag.cols()) {
    out.count = mag.cols();
    out.total = up.cols();
    out.set(Status::InvalidOption, AlignmentCode::SizeMismatch);
    return false;
  }
  if (!calibration.hard_iron().allFinite() || !calibration.correction().allFinite()) {
    out.set(Status::NonFiniteInput, AlignmentCode::CalibrationNotFinite);
    return false;
  }
  if (options.estimate_delay) {
    bool increasing = time.size() == mag.cols() && mag.cols() > 1;
    for (Eigen::Index k = 0; increasing && k < time.size(); ++k)
      increasing = std::isfinite(time(k)) && (k == 0 || time(k) > time(k - 1));
    if (!increasing) {
      out.count = mag.cols();
      out.total = time.size();
      out.set(Status::InvalidOption, AlignmentCode::NoTime);
      return false;
    }
  }
  return true;
}

/// The start of align(): the cheapest of the 24 right-angle rotations (options.search_start),
/// else options.initial_rotation re-orthonormalised; the dip profiled for it, the delay zero.
template <typename Scalar>
typename AlignmentLm<Scalar>::State align_start(const AlignmentProblem<Scalar>& prob,
                                                const AlignmentOptions<Scalar>& options) noexcept {
  typename AlignmentLm<Scalar>::State x{options.initial_rotation, Scalar(0), Scalar(0)};
  if (options.search_start) {
    Scalar best = std::numeric_limits<Scalar>::infinity();
    for (int i = 0; i < 24; ++i) {
      const Eigen::Matrix<Scalar, 3, 3> q = right_angle_rotation<Scalar>(i);
      Scalar d = Scalar(0);
      const Scalar c = prob.profiled(q, d);
      if (c < best) {
        best = c;
        x.rot = q;
        x.dip = d;
      }
    }
  } else {
    x.rot = reorthonormalize(options.initial_rotation);
    prob.profiled(x.rot, x.dip);
  }
  return x;
}

/// Observability and covariance of align()'s solution on the information `h` equilibrated by its
/// diagonal: sets out.excitation, out.weakest and (when determined) out.covariance; fills
/// `inv` (the equilibrated inverse) and `dinv` (D^-1/2) for the Newton step. False with `out`
/// refused (Degenerate, NumericalFailure) when the attitudes do not determine the estimate.
template <typename Scalar>
bool align_covariance(const typename AlignmentProblem<Scalar>::Eval& ev, int P, Scalar dof,
                      const AlignmentOptions<Scalar>& options, AlignmentResult<Scalar>& out,
                      typename AlignmentProblem<Scalar>::Info& inv,
                      typename AlignmentProblem<Scalar>::Row& dinv) noexcept {
  using Row = typename AlignmentProblem<Scalar>::Row;
  using Info = typename AlignmentProblem<Scalar>::Info;
  constexpr Scalar eps = std::numeric_limits<Scalar>::epsilon();
  const Row d = ev.h.diagonal();
  if (!(d.minCoeff() > Scalar(0)) || !d.allFinite()) {
    out.excitation = Scalar(0);
    out.weakest.setZero();
    for (int p = 0; p < P; ++p)
      if (!(d(p) > Scalar(0))) out.weakest(p) = Scalar(1);
    out.values[0] = Scalar(0);
    out.values[1] = options.min_excitation;
    out.set(Status::Degenerate, AlignmentCode::Degenerate);
    return false;
  }
  dinv = d.cwiseSqrt().cwiseInverse();
  const Info scaled = dinv.asDiagonal() * ev.h * dinv.asDiagonal();
  const SmallSymmetricEigen<Scalar> es(scaled, true);
  if (es.info() != Eigen::Success) {
    out.set(Status::NumericalFailure, AlignmentCode::NumericalFailure);
    return false;
  }
  constexpr int kP = Info::RowsAtCompileTime;
  const Row lambda = es.template eigenvalues<kP>();  // ascending
  const Info vectors = es.template eigenvectors<kP>();
  out.excitation = lambda(4) > Scalar(0) ? std::sqrt(std::max(Scalar(0), lambda(0)) / lambda(4))
                                         : Scalar(0);
  Row weak = dinv.asDiagonal() * vectors.col(0);
  if (weak.norm() > Scalar(0)) weak.normalize();
  const int big = [&] {
    int i = 0;
    weak.cwiseAbs().maxCoeff(&i);
    return i;
  }();
  if (weak(big) < Scalar(0)) weak = -weak;
  out.weakest = weak;
  if (!(out.excitation >= options.min_excitation) || !(lambda(0) > Scalar(P) * eps * Scalar(ev.used))) {
    out.values[0] = out.excitation;
    out.values[1] = options.min_excitation;
    out.set(Status::Degenerate, AlignmentCode::Degenerate);
    return false;
  }
  const Scalar variance = ev.cost / dof;
  inv = vectors * lambda.cwiseInverse().asDiagonal() * vectors.transpose();
  Info cov = variance * (dinv.asDiagonal() * inv * dinv.asDiagonal());
  if (P < 5) {
    cov.row(4).setZero();
    cov.col(4).setZero();
  }
  cov = (Scalar(0.5) * (cov + cov.transpose())).eval();
  out.covariance = cov;
  out.covariance_known = cov.allFinite();
  if (!out.covariance_known) out.covariance.setZero();
  return true;
}

/// align()'s verdict once the covariance is known: the Newton step left (out.newton_step_sigma),
/// then Degenerate (Uncertain, DipImplausible, NearPole), NotConverged or Ok.
template <typename Scalar>
void align_guards(const typename AlignmentProblem<Scalar>::Eval& ev,
                  const typename AlignmentProblem<Scalar>::Info& inv,
                  const typename AlignmentProblem<Scalar>::Row& dinv, Scalar dof,
                  const AlignmentOptions<Scalar>& options, AlignmentResult<Scalar>& out) noexcept {
  using Row = typename AlignmentProblem<Scalar>::Row;
  const Scalar variance = ev.cost / dof;
  out.count = out.iterations;
  // The Gauss-Newton step from the estimate in its own standard deviations: a fit that stopped
  // because no damped step lowered the cost, or because the last (heavily damped) step was tiny,
  // is not at a minimum unless it is small too.
  const Row newton = -(inv * (dinv.asDiagonal() * ev.g)).cwiseProduct(dinv);
  out.newton_step_sigma =
      variance > Scalar(0) ? std::sqrt(std::max(Scalar(0), newton.dot(ev.h * newton)) / variance)
                           : Scalar(0);
  const Scalar worst_sigma = out.rotation_sigma_rad().maxCoeff();
  const Scalar dip = out.dip_rad;
  if (out.covariance_known && !(worst_sigma <= options.max_angle_sigma_rad)) {
    out.values[0] = worst_sigma;
    out.values[1] = options.max_angle_sigma_rad;
    const auto c3 = out.covariance.template topLeftCorner<3, 3>();
    Eigen::Index i = 0;
    c3.diagonal().maxCoeff(&i);
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<Scalar, 3, 3>> ec(c3);
    out.weakest.setZero();
    out.weakest.template head<3>() = ec.eigenvectors().col(2);
    if (out.weakest(i) < Scalar(0)) out.weakest = -out.weakest;
    out.set(Status::Degenerate, AlignmentCode::Uncertain);
    return;
  }
  if (!std::isnan(options.expected_dip_rad) &&
      !(std::abs(dip - options.expected_dip_rad) <= options.max_dip_error_rad)) {
    out.values[0] = dip;
    out.values[1] = options.expected_dip_rad;
    out.values[2] = options.max_dip_error_rad;
    out.set(Status::Degenerate, AlignmentCode::DipImplausible);
    return;
  }
  if (std::isnan(options.expected_dip_rad) && !(std::abs(dip) <= options.max_dip_unreferenced_rad)) {
    out.values[0] = dip;
    out.values[1] = options.max_dip_unreferenced_rad;
    out.set(Status::Degenerate, AlignmentCode::NearPole);
    return;
  }
  // Ok only at the minimum: the Gauss-Newton step left (above) within kAlignmentConvergedSigma.
  if (out.termination == Termination::MaxIterations ||
      !(out.newton_step_sigma <= kAlignmentConvergedSigma<Scalar>)) {
    out.values[0] = out.initial_cost;
    out.values[1] = ev.cost;
    out.values[2] = out.newton_step_sigma;
    out.set(Status::NotConverged, AlignmentCode::NotConverged);
  } else {
    out.set(Status::Ok, AlignmentCode::Ok);
  }
}

}  // namespace detail

/// Estimates R_am, the dip and (options.estimate_delay) the magnetometer's delay from the dip
/// invariant (see the header comment).
///
/// `calibration`: the magnetometer's calibration (any model; its frame is the one aligned).
/// `mag`: 3 x N raw readings, sensor frame, the data's unit. `up`: 3 x N gravity directions in
/// the body frame, pointing up (unit specific force at rest), any length; a zero or non-finite
/// column marks a sample without one (quasi_static_up() or track_gravity() write such columns).
/// `time`: N times in seconds, needed only for the delay (the delay's gravity is interpolated
/// along `up`'s columns at t_k - delay). Returns the estimate with its covariance and a status:
/// Ok; InvalidOption (an option, or sizes that do not agree, code says which); TooFewSamples;
/// Degenerate (the attitudes do not determine it, or the estimate is uncertain or implausible;
/// the estimate is kept, with its covariance where it was formed: covariance_known);
/// NotConverged; NonFiniteInput (the calibration). Never NaN. Does not allocate.
template <typename Scalar>
AlignmentResult<Scalar> align(const Calibration<Scalar, 3>& calibration,
                              const detail::View3X<Scalar>& mag, const detail::View3X<Scalar>& up,
                              const AlignmentOptions<Scalar>& options = {},
                              const detail::ViewX<Scalar>& time =
                                  Eigen::Matrix<Scalar, Eigen::Dynamic, 1>()) {
  using Problem = detail::AlignmentProblem<Scalar>;
  using Lm = detail::AlignmentLm<Scalar>;

  AlignmentResult<Scalar> out;
  out.calibration = Calibration<Scalar, 3>(calibration.hard_iron(), calibration.correction(),
                                           calibration.model());
  if (!detail::check_align_inputs(calibration, mag, up, options, time, out)) return out;
  const bool with_delay = options.estimate_delay;
  const int P = with_delay ? 5 : 4;
  const Problem prob{calibration, mag, up, time, with_delay, options.max_delay_s};
  const Lm lm{prob};

  typename Lm::State x = detail::align_start(prob, options);
  auto ev = lm.evaluate(x);
  out.samples = ev.used;
  out.rejected = mag.cols() - ev.used;
  if (!ev.valid || ev.used <= P + 1) {
    out.count = ev.used;
    out.total = P + 2;
    out.set(Status::TooFewSamples, AlignmentCode::TooFewSamples);
    return out;
  }
  const Scalar dof = Scalar(ev.used - P);
  detail::LmOptions<Scalar> lo;
  lo.max_iterations = options.max_iterations;
  lo.gradient_tolerance = Scalar(0.01) * std::sqrt(std::numeric_limits<Scalar>::epsilon());
  lo.step_tolerance = options.step_tolerance;
  lo.cost_tolerance = options.cost_tolerance;
  lo.initial_damping = options.initial_damping;
  lo.damping = detail::Damping::Tenfold;
  lo.step_test = detail::StepTest::Taken;
  static_cast<LmSummary<Scalar>&>(out) = detail::lm_minimise<5>(lm, x, ev, lo, dof, P);
  out.residual_rms = std::sqrt(ev.cost / Scalar(ev.used));
  out.rotation = x.rot;
  const Eigen::AngleAxis<Scalar> aa(x.rot);
  out.rotation_vector = aa.angle() * aa.axis();
  if (!out.rotation_vector.allFinite()) out.rotation_vector.setZero();
  out.dip_rad = x.dip;
  out.delay_s = x.delay;
  out.calibration = Calibration<Scalar, 3>(calibration.hard_iron(), x.rot * calibration.correction(),
                                           Model::Aligned);

  typename Problem::Info inv;
  typename Problem::Row dinv;
  if (!detail::align_covariance(ev, P, dof, options, out, inv, dinv)) return out;
  detail::align_guards(ev, inv, dinv, dof, options, out);
  return out;
}

/// The whole chain for a log: the gravity direction from the accelerometer (carried by the
/// gyroscope with track_gravity() when `gyro` and `time` have N columns, else the quasi-static
/// samples alone, quasi_static_up()), then align(). `accel`: 3 x N specific force, body frame,
/// any unit; `gyro`: 3 x N body rates, rad/s, or 3 x 0; `time`: N seconds, or empty (then no
/// delay). Allocates one 3 x N buffer (the other functions do not).
template <typename Scalar>
AlignmentResult<Scalar> align_with_imu(const Calibration<Scalar, 3>& calibration,
                                       const detail::View3X<Scalar>& mag,
                                       const detail::View3X<Scalar>& accel,
                                       const detail::View3X<Scalar>& gyro,
                                       const detail::ViewX<Scalar>& time,
                                       const AlignmentOptions<Scalar>& options = {}) {
  AlignmentResult<Scalar> out;
  if (accel.cols() != mag.cols() || (gyro.cols() != 0 && gyro.cols() != mag.cols()) ||
      (time.size() != 0 && time.size() != mag.cols())) {
    out.count = mag.cols();
    out.total = accel.cols() != mag.cols() ? accel.cols()
                                           : (gyro.cols() != mag.cols() ? gyro.cols() : time.size());
    out.set(Status::InvalidOption, AlignmentCode::SizeMismatch);
    return out;
  }
  Scalar bad_value = Scalar(0);
  const int bad = detail::check_alignment_options(options, bad_value);
  if (bad >= 0) {
    out.count = bad;
    out.values[0] = bad_value;
    out.set(Status::InvalidOption, AlignmentCode::InvalidOption);
    return out;
  }
  detail::Mat3X<Scalar> up(3, mag.cols());
  const bool carried = gyro.cols() == mag.cols() && time.size() == mag.cols();
  if (carried) track_gravity<Scalar>(accel, gyro, time, options, up);
  else quasi_static_up<Scalar>(accel, gyro, options, up);
  AlignmentOptions<Scalar> o = options;
  o.estimate_delay = options.estimate_delay && carried;
  return align<Scalar>(calibration, mag, up, o, time);
}

using AlignmentResultf = AlignmentResult<float>;
using AlignmentResultd = AlignmentResult<double>;
using AlignmentOptionsf = AlignmentOptions<float>;
using AlignmentOptionsd = AlignmentOptions<double>;

}  // namespace magcal
