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

#include "magcal/attitude/alignment_result.hpp"
#include "magcal/attitude/gravity_track.hpp"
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

namespace detail {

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
  using Why = AlignmentReason<Scalar>;
  if (const InvalidOption<Scalar> bad = invalid_option(options)) {
    out.set(Status::InvalidOption, Why::make(AlignmentCode::InvalidOption).invalid(bad));
    return false;
  }
  if (up.cols() != mag.cols()) {
    out.set(Status::InvalidOption,
            Why::make(AlignmentCode::SizeMismatch).counts(mag.cols(), up.cols()));
    return false;
  }
  if (!calibration.hard_iron().allFinite() || !calibration.correction().allFinite()) {
    out.set(Status::NonFiniteInput, Why::make(AlignmentCode::CalibrationNotFinite));
    return false;
  }
  if (options.estimate_delay) {
    bool increasing = time.size() == mag.cols() && mag.cols() > 1;
    for (Eigen::Index k = 0; increasing && k < time.size(); ++k)
      increasing = std::isfinite(time(k)) && (k == 0 || time(k) > time(k - 1));
    if (!increasing) {
      out.set(Status::InvalidOption,
              Why::make(AlignmentCode::NoTime).counts(mag.cols(), time.size()));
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
    out.set(Status::Degenerate, AlignmentReason<Scalar>::make(AlignmentCode::Degenerate)
                                    .values(Scalar(0), options.min_excitation)
                                    .along(out.weakest));
    return false;
  }
  dinv = d.cwiseSqrt().cwiseInverse();
  const Info scaled = dinv.asDiagonal() * ev.h * dinv.asDiagonal();
  const SmallSymmetricEigen<Scalar> es(scaled, true);
  if (es.info() != Eigen::Success) {
    out.set(Status::NumericalFailure,
            AlignmentReason<Scalar>::make(AlignmentCode::NumericalFailure));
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
    out.set(Status::Degenerate, AlignmentReason<Scalar>::make(AlignmentCode::Degenerate)
                                    .values(out.excitation, options.min_excitation)
                                    .along(out.weakest));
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
  using Why = AlignmentReason<Scalar>;
  const Scalar variance = ev.cost / dof;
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
    const auto c3 = out.covariance.template topLeftCorner<3, 3>();
    Eigen::Index i = 0;
    c3.diagonal().maxCoeff(&i);
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<Scalar, 3, 3>> ec(c3);
    out.weakest.setZero();
    out.weakest.template head<3>() = ec.eigenvectors().col(2);
    if (out.weakest(i) < Scalar(0)) out.weakest = -out.weakest;
    out.set(Status::Degenerate, Why::make(AlignmentCode::Uncertain)
                                    .values(worst_sigma, options.max_angle_sigma_rad)
                                    .along(out.weakest));
    return;
  }
  if (!std::isnan(options.expected_dip_rad) &&
      !(std::abs(dip - options.expected_dip_rad) <= options.max_dip_error_rad)) {
    out.set(Status::Degenerate,
            Why::make(AlignmentCode::DipImplausible)
                .values(dip, options.expected_dip_rad, options.max_dip_error_rad));
    return;
  }
  if (std::isnan(options.expected_dip_rad) && !(std::abs(dip) <= options.max_dip_unreferenced_rad)) {
    out.set(Status::Degenerate,
            Why::make(AlignmentCode::NearPole).values(dip, options.max_dip_unreferenced_rad));
    return;
  }
  // Ok only at the minimum: the Gauss-Newton step left (above) within kAlignmentConvergedSigma.
  if (out.termination == Termination::MaxIterations ||
      !(out.newton_step_sigma <= kAlignmentConvergedSigma<Scalar>)) {
    out.set(Status::NotConverged, Why::make(AlignmentCode::NotConverged)
                                      .counts(out.iterations)
                                      .values(out.initial_cost, ev.cost, out.newton_step_sigma));
  } else {
    out.set(Status::Ok, Why::make(AlignmentCode::Ok).counts(out.iterations).values(out.excitation));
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
    out.set(Status::TooFewSamples,
            AlignmentReason<Scalar>::make(AlignmentCode::TooFewSamples).counts(ev.used, P + 2));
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
    const Eigen::Index other = accel.cols() != mag.cols()
                                   ? accel.cols()
                                   : (gyro.cols() != mag.cols() ? gyro.cols() : time.size());
    out.set(Status::InvalidOption,
            AlignmentReason<Scalar>::make(AlignmentCode::SizeMismatch).counts(mag.cols(), other));
    return out;
  }
  if (const InvalidOption<Scalar> bad = invalid_option(options)) {
    out.set(Status::InvalidOption,
            AlignmentReason<Scalar>::make(AlignmentCode::InvalidOption).invalid(bad));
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
