// magcal: joint refinement of the calibration and the magnetometer-to-IMU alignment.
//
// The sequential pipeline fits the calibration (hard iron b, correction W) from the magnetometer
// alone (refine.hpp), then the rotation R_am and the dip I from the dip invariant with the
// calibration held (alignment.hpp). Both use the same readings; the second sees soft-iron and
// hard-iron errors that the first could not separate from noise. joint_refine() starts from the
// sequential estimate and minimises both costs together,
//     C = sum_k (r_m,k / sigma_m)^2 + lambda sum_k (r_d,k / sigma_d)^2,                     (1)
//     r_m,k = (|m_k| - F) / |W'^T v_k|        (refine.hpp's normal distance, data's unit)
//     r_d,k = u(t_k - delay) . v_k + sin I    (alignment.hpp's residual, unitless)
// with m_k = W' (h_k - b), v_k = m_k / |m_k|, over b (3), a general W' (9; W' = R_am W, so
// |W'^T v| = |W^T e^| and r_m is refine.hpp's residual unchanged) and I (1): 13 parameters.
// F (the refinement's field strength), sigma_m (its noise_sigma), sigma_d (the alignment's
// residual_rms) and the delay (the alignment's) are held. lambda = JointOptions::dip_weight.
// W' is parameterised by its nine entries, so apply() uses the result unchanged; the rotation
// reported is the polar factor of W' (W' = R S, S symmetric positive definite), which is the
// alignment's R_am when S is the symmetric W of the full model.
//
// Jacobian (exact; tests/test_joint.cpp checks it against central differences), with
// n = |m|, P = I - v v', d = h - b, c = W'^T v, nu = |c|, rho = n - F:
//     dr_d/dm = P u / n,   dr_d/dI = cos I,
//     dr_m/dm = v / nu - rho P W' c / (n nu^3),   dr_m/dW'_ij|_m = -rho v_i c_j / nu^3,
//     dr/db = -W'^T dr/dm,   dr/dW'_ij = (dr/dm)_i d_j (+ the direct term for r_m).
//
// Where it helps and where it breaks (BROAD, test_broad.cpp's windows): on disturbed trials the
// joint fit lowers the heading error a little, on an undisturbed one it can cost a little. With
// little rotation variety the dip term pulls the soft iron where the magnitude term cannot hold
// it (a window with low excitation: a singular value of W' and the dip move far, and the
// held-out heading error grows). Hence the guards of JointOptions: a refused joint estimate
// returns the sequential one, flagged (`joint` false; `why()` and `reason()` say which guard
// fired). Solver: detail/lm.hpp's Levenberg-Marquardt, x10 / /10 damping, stopping on the
// relative decrease of the cost (no gradient or step test).
//
// Uncertainty: the 1-sigma values are from the inverse information of (1) at the solution,
// scaled by cost / (N - 13). The residuals are correlated in time (a slow motion sampled fast,
// smoothed gravity), so they are optimistic: on BROAD the spread is well above the formal sigma. Exact as a covariance only for white noise, lambda = 1 and sigma_m, sigma_d
// right. Nothing here allocates; the samples are views the caller owns.
#pragma once

#include "magcal/attitude/alignment.hpp"
#include "magcal/core/calibration.hpp"
#include "magcal/core/constants.hpp"
#include "magcal/core/option_check.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/refine_summary.hpp"
#include "magcal/core/status.hpp"
#include "magcal/detail/lm.hpp"
#include "magcal/detail/small_dense.hpp"
#include "magcal/fit/fit_result.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

namespace magcal {

/// Options of joint_refine(): the weight of the dip term, the solver's limits and the guards
/// that refuse a joint estimate (each refusal returns the sequential estimate).
template <typename Scalar>
struct JointOptions {
  /// lambda of (1), >= 0: the dip term's weight against the magnitude term, each already
  /// standardised by its own noise (0 keeps the sequential estimate, up to the refinement's own
  /// minimum).
  Scalar dip_weight = Scalar(1);
  /// Levenberg-Marquardt iterations that may lower the cost (>= 1; 3-5 are typical).
  int max_iterations = 20;
  /// Stop when a step lowers the cost by less than this fraction of it (>= 0).
  Scalar cost_tolerance = Scalar(1e-10);
  /// Initial Marquardt damping, relative to the diagonal of J'J (> 0).
  Scalar initial_damping = Scalar(1e-4);
  /// With a time column: samples closer than this (s, > 0) to either end have no dip residual,
  /// as in align() with estimate_delay; use the AlignmentOptions::max_delay_s the sequential
  /// alignment used.
  Scalar max_delay_s = Scalar(0.1);
  /// Guard: the smallest excitation sqrt(lambda_min / lambda_max) of the dip term's
  /// equilibrated information over [rotation; dip] (alignment.hpp's measure without the delay),
  /// at the sequential estimate, in [0, 1). Below it the rotations seen do not pin the soft iron.
  Scalar min_excitation = Scalar(0.1);
  /// Guard: the largest |I_joint - I_sequential| (rad, > 0).
  Scalar max_dip_change_rad = deg_to_rad(Scalar(0.5));
  /// Guard: the largest relative change of any singular value of W' (> 0).
  Scalar max_singular_value_change = Scalar(0.03);
  /// Guard: the largest ratio of the standard deviation of |W'(h - b)| over the samples, joint
  /// over sequential (> 0): the joint fit may not make the calibrated magnitude much noisier.
  Scalar max_spread_ratio = Scalar(1.05);
};

/// The first JointOptions out of range (index -1: none), from the table of their checks.
template <typename Scalar>
InvalidOption<Scalar> invalid_option(const JointOptions<Scalar>& options) noexcept {
  using O = JointOptions<Scalar>;
  using detail::at_least_one;
  using detail::finite_non_negative;
  using detail::finite_positive;
  using detail::unit_fraction;
  // The guards' limits may be infinite (the guard is off), not NaN.
  static constexpr OptionCheck<O, Scalar> table[] = {
      {"dip_weight", finite_non_negative<O, Scalar, &O::dip_weight>},
      {"max_iterations", at_least_one<O, Scalar, &O::max_iterations>},
      {"cost_tolerance", finite_non_negative<O, Scalar, &O::cost_tolerance>},
      {"initial_damping", finite_positive<O, Scalar, &O::initial_damping>},
      {"max_delay_s", finite_positive<O, Scalar, &O::max_delay_s>},
      {"min_excitation",
       [](const O& o, Scalar& v) noexcept { return unit_fraction(v = o.min_excitation); }},
      {"max_dip_change_rad",
       [](const O& o, Scalar& v) noexcept { return (v = o.max_dip_change_rad) > Scalar(0); }},
      {"max_singular_value_change",
       [](const O& o, Scalar& v) noexcept {
         return (v = o.max_singular_value_change) > Scalar(0);
       }},
      {"max_spread_ratio",
       [](const O& o, Scalar& v) noexcept { return (v = o.max_spread_ratio) > Scalar(0); }},
  };
  return first_invalid_option(table, options);
}

/// Why joint_refine() returned what it did (JointResult::why().code; words by reason()), with
/// the numbers each code carries on its JointReason.
enum class JointCode : std::uint8_t {
  Ok,                 ///< the joint estimate is taken; count = iterations
  InvalidOption,      ///< option = its name, count = its row, value = {its value, the delay}
  SizeMismatch,       ///< count = mag columns, total = the up (or time) entries
  FitNotOk,           ///< the fit is not Ok, has no usable noise sigma or field, or a robust loss
  SequentialNotOk,    ///< the sequential alignment is not Ok
  NonFiniteInput,     ///< a non-finite calibration, rotation, dip, delay or residual RMS
  NoTime,             ///< the sequential delay is not zero but no strictly increasing time
  TooFewSamples,      ///< count = magnitude residuals, total = dip residuals
  LowExcitation,      ///< guard: value = {excitation, min_excitation}
  NoDescent,          ///< no step lowered the cost (the sequential estimate is the minimum)
  NotFinite,          ///< the joint estimate has a non-finite entry
  DipMoved,           ///< guard: value = {dip change, max_dip_change_rad} (rad)
  SingularValuesMoved,///< guard: value = {largest change, max_singular_value_change}
  SpreadIncreased,    ///< guard: value = {spread ratio, max_spread_ratio}
};

template <>
inline constexpr JointCode kUnsetReason<JointCode> = JointCode::TooFewSamples;

/// The joint refinement's reason.
template <typename Scalar>
using JointReason = BasicReason<Scalar, JointCode>;

constexpr const char* to_string(JointCode c) noexcept {
  switch (c) {
    case JointCode::Ok: return "ok";
    case JointCode::InvalidOption: return "invalid_option";
    case JointCode::SizeMismatch: return "size_mismatch";
    case JointCode::FitNotOk: return "fit_not_ok";
    case JointCode::SequentialNotOk: return "sequential_not_ok";
    case JointCode::NonFiniteInput: return "non_finite_input";
    case JointCode::NoTime: return "no_time";
    case JointCode::TooFewSamples: return "too_few_samples";
    case JointCode::LowExcitation: return "low_excitation";
    case JointCode::NoDescent: return "no_descent";
    case JointCode::NotFinite: return "not_finite";
    case JointCode::DipMoved: return "dip_moved";
    case JointCode::SingularValuesMoved: return "singular_values_moved";
    case JointCode::SpreadIncreased: return "spread_increased";
  }
  return "unknown";
}

/// Writes the text of joint_refine()'s `reason` (at most `size` - 1 characters and a NUL).
template <typename Scalar>
void render_reason(const JointReason<Scalar>& reason, char* out, std::size_t size) noexcept {
  using detail::print_to;
  const auto c = static_cast<long long>(reason.count);
  const auto t = static_cast<long long>(reason.total);
  const auto& v = reason.value;
  switch (reason.code) {
    case JointCode::Ok:
      print_to(out, size, "ok (joint estimate of calibration, alignment and dip, %lld iterations)",
               c);
      return;
    case JointCode::InvalidOption:
      if (reason.option == nullptr)
        print_to(out, size,
                 "sequential kept: max_delay_s (%.3g s) is below the alignment's delay (%.3g s)",
                 double(v[0]), double(v[1]));
      else
        print_to(out, size, "sequential kept: joint option %s out of range (got %.3g)",
                 reason.option, double(v[0]));
      return;
    case JointCode::SizeMismatch:
      print_to(out, size,
               "sequential kept: the magnetometer has %lld samples but the gravity (or time) "
               "data %lld",
               c, t);
      return;
    case JointCode::FitNotOk:
      print_to(out, size,
               "sequential kept: the calibration fit is not Ok, has no noise sigma or field, or "
               "used a robust loss (the joint fit is plain least squares)");
      return;
    case JointCode::SequentialNotOk:
      print_to(out, size,
               "no joint estimate: the sequential alignment is not Ok (see its own reason)");
      return;
    case JointCode::NonFiniteInput:
      print_to(out, size,
               "sequential kept: the calibration or the alignment has a non-finite entry");
      return;
    case JointCode::NoTime:
      print_to(out, size,
               "sequential kept: the alignment has a delay but no strictly increasing time "
               "column was given");
      return;
    case JointCode::TooFewSamples:
      print_to(out, size,
               "sequential kept: too few usable samples for the 13 joint parameters (%lld "
               "magnitude and %lld dip residuals)",
               c, t);
      return;
    case JointCode::LowExcitation:
      print_to(out, size,
               "sequential kept: too little rotation variety (excitation %.3g below "
               "min_excitation %.3g) for the dip term to pin the soft iron",
               double(v[0]), double(v[1]));
      return;
    case JointCode::NoDescent:
      print_to(out, size, "sequential kept: no joint step lowered the cost");
      return;
    case JointCode::NotFinite:
      print_to(out, size, "sequential kept: the joint estimate is not finite");
      return;
    case JointCode::DipMoved:
      print_to(out, size,
               "sequential kept: the joint fit moved the dip by %.3g deg, more than "
               "max_dip_change_rad (%.3g deg)",
               rad_to_deg(double(v[0])), rad_to_deg(double(v[1])));
      return;
    case JointCode::SingularValuesMoved:
      print_to(out, size,
               "sequential kept: the joint fit moved a singular value of the correction by %.3g, "
               "more than max_singular_value_change (%.3g)",
               double(v[0]), double(v[1]));
      return;
    case JointCode::SpreadIncreased:
      print_to(out, size,
               "sequential kept: the joint fit made the calibrated magnitude's spread grow by a "
               "factor %.3g, more than max_spread_ratio (%.3g)",
               double(v[0]), double(v[1]));
      return;
  }
  print_to(out, size, "unknown reason");
}

/// What joint_refine() returns. `joint` says which estimate it carries: true, the joint one
/// (status Ok); false, the sequential one unchanged (calibration = sequential.calibration,
/// rotation, dip and sigmas the alignment's), with `why()` / `reason()` naming the guard or input
/// problem. `sequential_ok` says whether that sequential estimate is itself usable.
template <typename Scalar>
struct JointResult : LmSummary<Scalar> {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  /// Parameters of the covariance: [b (3, data's unit); W' column-major (9, unitless); dip (rad)].
  using Covariance = Eigen::Matrix<Scalar, 13, 13>;

  /// Ok when the joint estimate is taken; otherwise why not: InvalidOption (options, sizes),
  /// NonFiniteInput, TooFewSamples, Degenerate (a guard: excitation, dip, singular values,
  /// spread, no descent), NumericalFailure, or the sequential alignment's own status.
  Status status = Status::TooFewSamples;
  bool joint = false;          ///< the estimate below is the joint one
  bool sequential_ok = false;  ///< the sequential alignment passed in was Ok
  /// The calibration apply() uses: b and W' (Model::Aligned), field in the body frame.
  Calibration<Scalar, 3> calibration;
  /// R_am (calibrated-magnetometer frame to body frame): the polar factor of W' when joint.
  Matrix3 rotation = Matrix3::Identity();
  Scalar dip_rad = Scalar(0);  ///< dip, rad, positive down
  Scalar delay_s = Scalar(0);  ///< the sequential delay, held (s)
  /// 1-sigma (see the header comment: optimistic for time-correlated residuals). When joint:
  /// from the joint information; otherwise the sequential alignment's, and the hard iron's
  /// the fit's (once the fit has passed its check).
  Vector3 rotation_sigma_rad = Vector3::Zero();  ///< small rotations about the body axes
  Scalar dip_sigma_rad = Scalar(0);
  Vector3 hard_iron_sigma = Vector3::Zero();     ///< data's unit
  Covariance covariance = Covariance::Zero();    ///< joint only (covariance_known)
  bool covariance_known = false;
  // iterations, termination, initial_cost, final_cost (LmSummary): C of (1), unitless, at the
  // sequential start and at the joint fit's end (after a guard's refusal: the refused fit's;
  // iterations and termination are the joint fit's too).
  std::int64_t magnitude_samples = 0, dip_samples = 0;     ///< residuals of each term
  std::int64_t rejected = 0;  ///< samples with neither residual (non-finite, zero, ends)
  // Guard statistics (zero when not reached).
  Scalar excitation = Scalar(0);                ///< at the sequential estimate
  Scalar dip_change_rad = Scalar(0);            ///< I_joint - I_sequential
  Scalar singular_value_change = Scalar(0);     ///< max_i |s_i' / s_i - 1| of W'
  Scalar spread_ratio = Scalar(0);              ///< sd |m| joint / sequential
  /// RMS of each term's residuals at the estimate returned (r_m data's unit, r_d unitless).
  Scalar magnitude_rms = Scalar(0), dip_rms = Scalar(0);

  bool ok() const noexcept { return status == Status::Ok; }
  /// The estimate carried is usable: the joint one, or an Ok sequential one.
  bool usable() const noexcept { return joint || sequential_ok; }
  /// The reason code and its numbers.
  const JointReason<Scalar>& why() const noexcept { return why_; }
  /// Which estimate this is and, if sequential, why: written on the first call into the
  /// result's own buffer. Not safe to call concurrently on one result object.
  const char* reason() const noexcept {
    if (!rendered_) {
      render_reason(why_, text_.data(), text_.size());
      rendered_ = true;
    }
    return text_.data();
  }
  /// Sets the status and its reason. Used by joint_refine().
  void set(Status s, const JointReason<Scalar>& why) noexcept {
    status = s;
    why_ = why;
    rendered_ = false;
  }

 private:
  JointReason<Scalar> why_ = JointReason<Scalar>::make(JointCode::TooFewSamples);
  mutable std::array<char, 224> text_{};
  mutable bool rendered_ = false;
};

namespace detail {

/// The joint problem's residuals and Jacobian. x = [b; vec(W') column-major; dip].
template <typename Scalar>
struct JointProblem {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Row = Eigen::Matrix<Scalar, 13, 1>;
  using Info = Eigen::Matrix<Scalar, 13, 13>;

  const AlignmentProblem<Scalar>& align;  // gravity at t_k - delay, the delay's window
  Scalar field, delay;
  Scalar wm, wd;  // 1 / sigma_m, sqrt(lambda) / sigma_d

  /// Magnitude residual of reading h (unweighted, data's unit) and its gradient.
  static bool magnitude(const Vector3& h, const Vector3& b, const Matrix3& w, Scalar field,
                        Scalar& r, Row* jac) noexcept {
    if (!h.allFinite()) return false;
    const Vector3 d = h - b;
    const Vector3 m = w * d;
    const Scalar n = m.norm();
    if (!(n > Scalar(0)) || !std::isfinite(n)) return false;
    const Vector3 v = m / n;
    const Vector3 c = w.transpose() * v;
    const Scalar nu = c.norm();
    if (!(nu > Scalar(0))) return false;
    const Scalar rho = n - field;
    r = rho / nu;
    if (jac) {
      const Vector3 wc = w * c;
      const Vector3 pwc = wc - v * v.dot(wc);
      const Scalar nu3 = nu * nu * nu;
      const Vector3 gm = v / nu - (rho / (n * nu3)) * pwc;  // dr/dm
      jac->template head<3>() = -(w.transpose() * gm);
      for (int j = 0; j < 3; ++j)
        for (int i = 0; i < 3; ++i)
          (*jac)(3 + 3 * j + i) = gm(i) * d(j) - rho * v(i) * c(j) / nu3;
      (*jac)(12) = Scalar(0);
    }
    return std::isfinite(r);
  }

  /// Dip residual for reading h and gravity direction u (unit), and its gradient.
  static bool dip_residual(const Vector3& h, const Vector3& u, const Vector3& b, const Matrix3& w,
                           Scalar dip, Scalar& r, Row* jac) noexcept {
    if (!h.allFinite()) return false;
    const Vector3 d = h - b;
    const Vector3 m = w * d;
    const Scalar n = m.norm();
    if (!(n > Scalar(0)) || !std::isfinite(n)) return false;
    const Vector3 v = m / n;
    r = u.dot(v) + std::sin(dip);
    if (jac) {
      const Vector3 gm = (u - v * v.dot(u)) / n;  // dr/dm
      jac->template head<3>() = -(w.transpose() * gm);
      for (int j = 0; j < 3; ++j)
        for (int i = 0; i < 3; ++i) (*jac)(3 + 3 * j + i) = gm(i) * d(j);
      (*jac)(12) = std::cos(dip);
    }
    return std::isfinite(r);
  }

  struct Eval {
    bool valid = false;
    Scalar cost = Scalar(0);        // C of (1)
    Scalar ss_m = Scalar(0), ss_d = Scalar(0);  // unweighted sums of squares
    // Of |m| - F over the magnitude samples (shifted by the field held: no cancellation in
    // float, where sd |m| / |m| is ~1e-2).
    Scalar sum_n = Scalar(0), sum_n2 = Scalar(0);
    Info h = Info::Zero();
    Row g = Row::Zero();
    std::int64_t used_m = 0, used_d = 0, used_any = 0;
  };

  Eval evaluate(const Vector3& b, const Matrix3& w, Scalar dip, bool jac) const noexcept {
    Eval e;
    Row j;
    Scalar r = Scalar(0);
    typename AlignmentProblem<Scalar>::WindowScan window{align};
    const auto& mag = align.mag;
    for (Eigen::Index k = 0; k < mag.cols(); ++k) {
      const Vector3 h = mag.col(k);
      bool any = false;
      if (magnitude(h, b, w, field, r, jac ? &j : nullptr)) {
        any = true;
        e.ss_m += r * r;
        const Scalar n = (w * (h - b)).norm() - field;
        e.sum_n += n;
        e.sum_n2 += n * n;
        ++e.used_m;
        if (jac) {
          e.h.template selfadjointView<Eigen::Lower>().rankUpdate(j, wm * wm);
          e.g.noalias() += (wm * wm * r) * j;
        }
      }
      Vector3 u, du;
      const bool in_window = window.ok(k);
      if (wd > Scalar(0) && in_window && align.up_at(k, delay, u, du) &&
          dip_residual(h, u, b, w, dip, r, jac ? &j : nullptr)) {
        any = true;
        e.ss_d += r * r;
        ++e.used_d;
        if (jac) {
          e.h.template selfadjointView<Eigen::Lower>().rankUpdate(j, wd * wd);
          e.g.noalias() += (wd * wd * r) * j;
        }
      }
      if (any) ++e.used_any;
    }
    if (jac) e.h = e.h.template selfadjointView<Eigen::Lower>();
    e.cost = wm * wm * e.ss_m + wd * wd * e.ss_d;
    e.valid = std::isfinite(e.cost) && (!jac || (e.h.allFinite() && e.g.allFinite()));
    return e;
  }

  /// The excitation of the dip term over [rotation; dip] at (b, w) (alignment.hpp's measure).
  Scalar excitation(const Vector3& b, const Matrix3& w) const noexcept {
    using M4 = Eigen::Matrix<Scalar, 4, 4>;
    M4 h = M4::Zero();
    typename AlignmentProblem<Scalar>::WindowScan window{align};
    Eigen::Matrix<Scalar, 4, 1> j;
    for (Eigen::Index k = 0; k < align.mag.cols(); ++k) {
      const Vector3 hk = align.mag.col(k);
      Vector3 u, du;
      if (!window.ok(k) || !hk.allFinite() || !align.up_at(k, delay, u, du)) continue;
      const Vector3 m = w * (hk - b);
      const Scalar n = m.norm();
      if (!(n > Scalar(0)) || !std::isfinite(n)) continue;
      j.template head<3>() = (m / n).cross(u);
      j(3) = Scalar(1);
      h.template selfadjointView<Eigen::Lower>().rankUpdate(j, Scalar(1));
    }
    h = h.template selfadjointView<Eigen::Lower>();
    const Eigen::Matrix<Scalar, 4, 1> d = h.diagonal();
    if (!(d.minCoeff() > Scalar(0)) || !d.allFinite()) return Scalar(0);
    const Eigen::Matrix<Scalar, 4, 1> s = d.cwiseSqrt().cwiseInverse();
    const detail::SmallSymmetricEigen<Scalar> es(s.asDiagonal() * h * s.asDiagonal(), false);
    if (es.info() != Eigen::Success) return Scalar(0);
    const Eigen::Matrix<Scalar, 4, 1> l = es.template eigenvalues<4>();
    return l(3) > Scalar(0) ? std::sqrt(std::max(Scalar(0), l(0)) / l(3)) : Scalar(0);
  }
};

/// The polar decomposition W' = R S (R a rotation, S symmetric), and d phi / d vec(W') (3 x 9,
/// column-major vec; phi a left increment R <- exp([phi]x) R): from R' dW' = [psi]x S + dS,
/// psi = (tr(S) I - S)^-1 vex(R' dW' - dW'^T R), phi = R psi.
template <typename Scalar>
bool polar_rotation(const Eigen::Matrix<Scalar, 3, 3>& w, Eigen::Matrix<Scalar, 3, 3>& r,
                    Eigen::Matrix<Scalar, 3, 9>* jac) noexcept {
  using M = Eigen::Matrix<Scalar, 3, 3>;
  Eigen::JacobiSVD<M> svd(w, Eigen::ComputeFullU | Eigen::ComputeFullV);
  M u = svd.matrixU(), v = svd.matrixV();
  if (u.determinant() * v.determinant() < Scalar(0)) return false;  // reflection
  r = u * v.transpose();
  if (!r.allFinite()) return false;
  if (jac) {
    const M s = r.transpose() * w;
    const M t = s.trace() * M::Identity() - s;
    Eigen::FullPivLU<M> lu(t);
    if (!lu.isInvertible()) return false;
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 3; ++i) {
        M dw = M::Zero();
        dw(i, j) = Scalar(1);
        const M x = r.transpose() * dw;
        const M a = x - x.transpose();
        const Eigen::Matrix<Scalar, 3, 1> vex(a(2, 1), a(0, 2), a(1, 0));
        jac->col(3 * j + i) = r * lu.solve(vex);
      }
  }
  return true;
}

/// The joint problem as lm_minimise() sees it: x = (b, W', dip), steps [b; vec(W'); dip].
template <typename Scalar>
struct JointLm {
  using Problem = JointProblem<Scalar>;
  using Vector3 = typename Problem::Vector3;
  using Matrix3 = typename Problem::Matrix3;
  using Row = typename Problem::Row;
  using Eval = typename Problem::Eval;
  struct State {
    Vector3 b;
    Matrix3 w;
    Scalar dip;
  };
  const Problem& prob;

  Eval evaluate(const State& x) const noexcept { return prob.evaluate(x.b, x.w, x.dip, true); }
  static State plus(const State& x, const Row& step) noexcept {
    State y;
    y.b = x.b + step.template head<3>();
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 3; ++i) y.w(i, j) = x.w(i, j) + step(3 + 3 * j + i);
    y.dip = x.dip + step(12);
    return y;
  }
  /// The same samples in each term, the dip within [-pi/2, pi/2].
  static bool accept(State& x, const Eval& trial, const Eval& current) noexcept {
    return trial.used_m == current.used_m && trial.used_d == current.used_d &&
           std::abs(x.dip) <= pi<Scalar> / Scalar(2);
  }
};

/// joint_refine()'s checks of the request: the options, the sequential alignment, the sizes and
/// the fit. The refusal's reason (InvalidOption, SequentialNotOk, SizeMismatch, FitNotOk) or Ok.
template <typename Scalar, typename FitModel>
JointReason<Scalar> check_joint_request(const FitResult<Scalar, 3, FitModel>& fit,
                                        const AlignmentResult<Scalar>& sequential,
                                        const View3X<Scalar>& mag, const View3X<Scalar>& up,
                                        const JointOptions<Scalar>& o,
                                        const ViewX<Scalar>& time) noexcept {
  using Why = JointReason<Scalar>;
  auto fin = [](Scalar v) { return std::isfinite(v); };
  if (const InvalidOption<Scalar> bad = invalid_option(o))
    return Why::make(JointCode::InvalidOption).invalid(bad);
  if (!sequential.ok()) return Why::make(JointCode::SequentialNotOk);
  if (up.cols() != mag.cols() || (time.size() != 0 && time.size() != mag.cols()))
    return Why::make(JointCode::SizeMismatch)
        .counts(mag.cols(), up.cols() != mag.cols() ? up.cols() : time.size());
  // The magnitude term is the plain least-squares one: a robust fit's scale is not a noise
  // sigma and its outliers would enter unweighted.
  if (!fit.ok() || !(fit.refinement.noise_sigma > Scalar(0)) || !fin(fit.refinement.noise_sigma) ||
      !(fit.field_strength > Scalar(0)) || !fin(fit.field_strength) ||
      fit.refinement.loss != Loss::None)
    return Why::make(JointCode::FitNotOk);
  return Why::make(JointCode::Ok);
}

/// joint_refine()'s checks of the start: the sequential estimate finite, the time column and
/// the delay. The refusal's reason (NonFiniteInput, NoTime, InvalidOption) or Ok.
template <typename Scalar>
JointReason<Scalar> check_joint_start(const AlignmentResult<Scalar>& sequential,
                                      const View3X<Scalar>& mag, const JointOptions<Scalar>& o,
                                      const ViewX<Scalar>& time) noexcept {
  using Why = JointReason<Scalar>;
  auto fin = [](Scalar v) { return std::isfinite(v); };
  if (!sequential.calibration.hard_iron().allFinite() ||
      !sequential.calibration.correction().allFinite() || !fin(sequential.dip_rad) ||
      !fin(sequential.delay_s) || !(sequential.residual_rms > Scalar(0)) ||
      !fin(sequential.residual_rms))
    return Why::make(JointCode::NonFiniteInput);
  const bool with_time = time.size() == mag.cols() && mag.cols() > 0;
  if (with_time) {
    bool increasing = mag.cols() > 1;
    for (Eigen::Index k = 0; increasing && k < time.size(); ++k)
      increasing = fin(time(k)) && (k == 0 || time(k) > time(k - 1));
    if (!increasing) return Why::make(JointCode::NoTime);
  } else if (sequential.delay_s != Scalar(0)) {
    return Why::make(JointCode::NoTime);
  }
  // Gravity is interpolated at t_k - delay within the samples kept max_delay_s from the ends:
  // a larger delay would extrapolate it.
  if (with_time && !(std::abs(sequential.delay_s) <= o.max_delay_s))
    return Why::make(JointCode::InvalidOption).values(o.max_delay_s, sequential.delay_s);
  return Why::make(JointCode::Ok);
}

/// What joint_refine() returns unless the joint estimate is taken: the sequential estimate
/// (calibration, rotation, dip, delay, and its sigmas when its covariance is known), not joint.
template <typename Scalar>
JointResult<Scalar> sequential_joint_result(const AlignmentResult<Scalar>& sequential) noexcept {
  JointResult<Scalar> out;
  out.sequential_ok = sequential.ok();
  out.calibration = sequential.calibration;
  out.rotation = sequential.rotation;
  out.dip_rad = sequential.dip_rad;
  out.delay_s = sequential.delay_s;
  if (sequential.covariance_known && sequential.covariance.allFinite()) {
    out.rotation_sigma_rad = sequential.rotation_sigma_rad();
    out.dip_sigma_rad = sequential.dip_sigma_rad();
  }
  return out;
}

/// The guards of joint_refine() on the joint estimate x (evaluated as `ev`) against the
/// sequential (b0, w0, dip0): its statistics into `out`, the polar factor of x.w into `rot` and
/// its derivative into `drot`; the reason of the guard that refuses it (NotFinite, DipMoved,
/// SingularValuesMoved, SpreadIncreased) or Ok.
template <typename Scalar>
JointReason<Scalar> joint_guards(const JointProblem<Scalar>& prob, const typename JointLm<Scalar>::State& x,
                       const typename JointProblem<Scalar>::Eval& ev,
                                 const typename JointLm<Scalar>::State& x0,
                                 const JointOptions<Scalar>& o, JointResult<Scalar>& out,
                                 Eigen::Matrix<Scalar, 3, 3>& rot,
                                 Eigen::Matrix<Scalar, 3, 9>& drot) noexcept {
  using Why = JointReason<Scalar>;
  using Vector3 = typename JointProblem<Scalar>::Vector3;
  using Matrix3 = typename JointProblem<Scalar>::Matrix3;
  auto fin = [](Scalar v) { return std::isfinite(v); };
  if (!x.b.allFinite() || !x.w.allFinite() || !fin(x.dip) || !(ev.cost < out.initial_cost) ||
      !polar_rotation<Scalar>(x.w, rot, &drot))
    return Why::make(JointCode::NotFinite);
  const Vector3 s0 = Eigen::JacobiSVD<Matrix3>(x0.w).singularValues();
  const Vector3 s1 = Eigen::JacobiSVD<Matrix3>(x.w).singularValues();
  out.singular_value_change = (s1.cwiseQuotient(s0) - Vector3::Ones()).cwiseAbs().maxCoeff();
  out.dip_change_rad = x.dip - x0.dip;
  const auto seq = prob.evaluate(x0.b, x0.w, x0.dip, false);
  auto spread = [](const typename JointProblem<Scalar>::Eval& e) {
    const Scalar n = Scalar(e.used_m);
    const Scalar mean = e.sum_n / n;
    return std::sqrt(std::max(Scalar(0), e.sum_n2 / n - mean * mean));
  };
  const Scalar sd0 = spread(seq), sd1 = spread(ev);
  out.spread_ratio = sd0 > Scalar(0) ? sd1 / sd0 : (sd1 > Scalar(0) ? pi<Scalar> : Scalar(1));
  if (!fin(out.singular_value_change) || !fin(out.spread_ratio)) {
    out.singular_value_change = out.spread_ratio = Scalar(0);
    return Why::make(JointCode::NotFinite);
  }
  if (!(std::abs(out.dip_change_rad) <= o.max_dip_change_rad))
    return Why::make(JointCode::DipMoved).values(out.dip_change_rad, o.max_dip_change_rad);
  if (!(out.singular_value_change <= o.max_singular_value_change))
    return Why::make(JointCode::SingularValuesMoved)
        .values(out.singular_value_change, o.max_singular_value_change);
  if (!(out.spread_ratio <= o.max_spread_ratio))
    return Why::make(JointCode::SpreadIncreased).values(out.spread_ratio, o.max_spread_ratio);
  return Why::make(JointCode::Ok);
}

/// The joint estimate's covariance and 1-sigma values into `out` (covariance_known when the
/// equilibrated information is positive definite), scaled by cost / (N - 13).
template <typename Scalar>
void joint_covariance(const typename JointProblem<Scalar>::Eval& ev,
                      const Eigen::Matrix<Scalar, 3, 9>& drot, JointResult<Scalar>& out) noexcept {
  using Info = typename JointProblem<Scalar>::Info;
  out.rotation_sigma_rad.setZero();
  out.dip_sigma_rad = Scalar(0);
  out.hard_iron_sigma.setZero();
  const Scalar dof = Scalar(ev.used_m + ev.used_d - 13);
  if (!(dof > Scalar(0))) return;
  const auto inv = equilibrated_inverse<Scalar, 13>(ev.h);
  if (!(inv.factored && inv.positive)) return;
  Info cov = (ev.cost / dof) * inv.inverse;
  cov = (Scalar(0.5) * (cov + cov.transpose())).eval();
  if (!(cov.allFinite() && cov.diagonal().minCoeff() > Scalar(0))) return;
  out.covariance = cov;
  out.covariance_known = true;
  const Eigen::Matrix<Scalar, 3, 3> crot = drot * cov.template block<9, 9>(3, 3) * drot.transpose();
  out.rotation_sigma_rad = crot.diagonal().cwiseMax(Scalar(0)).cwiseSqrt();
  out.dip_sigma_rad = std::sqrt(cov(12, 12));
  out.hard_iron_sigma = cov.diagonal().template head<3>().cwiseSqrt();
}

}  // namespace detail

/// Refines the calibration and the alignment jointly (see the header comment), starting from
/// the sequential estimate, and returns the joint estimate when every guard passes, else the
/// sequential one flagged (JointResult::joint false).
///
/// `fit`: the magnetometer's calibration fit (refine.hpp's refined_fit() or refine(), any 3-D
/// model, Ok, refinement.noise_sigma > 0: sigma_m; field_strength: F). `sequential`: align()'s
/// result for fit.calibration on the same `mag`, `up` and `time` (its calibration, rotation, dip
/// start the fit; its residual_rms is sigma_d and its delay is held). `mag`: 3 x N raw readings,
/// sensor frame, the data's unit. `up`: 3 x N gravity directions in the body frame, pointing up,
/// any length, a zero or non-finite column for none (as align() takes). `time`: N seconds,
/// strictly increasing, or empty; with it the dip residuals use the gravity interpolated at
/// t_k - delay and skip the ends (options.max_delay_s), as align() with estimate_delay does.
/// Non-finite readings are skipped (counted in `rejected`). Never NaN, never throws.
template <typename Scalar, typename FitModel>
JointResult<Scalar> joint_refine(const FitResult<Scalar, 3, FitModel>& fit,
                                 const AlignmentResult<Scalar>& sequential,
                                 const detail::View3X<Scalar>& mag,
                                 const detail::View3X<Scalar>& up,
                                 const JointOptions<Scalar>& options = {},
                                 const detail::ViewX<Scalar>& time =
                                     Eigen::Matrix<Scalar, Eigen::Dynamic, 1>()) {
  using Problem = detail::JointProblem<Scalar>;
  using Lm = detail::JointLm<Scalar>;
  using Vector3 = typename Problem::Vector3;
  constexpr int P = 13;

  JointResult<Scalar> out = detail::sequential_joint_result(sequential);
  using Why = JointReason<Scalar>;
  auto refuse = [&](Status s, const Why& why) {
    out.set(s, why);
    out.joint = false;
    return out;
  };
  const JointOptions<Scalar>& o = options;
  const Why request = detail::check_joint_request(fit, sequential, mag, up, o, time);
  if (request.code == JointCode::SequentialNotOk) {
    out.set(sequential.status, request);
    return out;
  }
  if (request.code != JointCode::Ok) return refuse(Status::InvalidOption, request);
  {  // the sequential hard iron is the fit's: its sigma, until a joint estimate replaces it
    const Vector3 hs = fit.hard_iron_sigma();
    if (hs.allFinite()) out.hard_iron_sigma = hs;
  }
  const Why start = detail::check_joint_start(sequential, mag, o, time);
  if (start.code != JointCode::Ok)
    return refuse(
        start.code == JointCode::NonFiniteInput ? Status::NonFiniteInput : Status::InvalidOption,
        start);

  const bool with_time = time.size() == mag.cols() && mag.cols() > 0;
  const detail::AlignmentProblem<Scalar> ap{sequential.calibration, mag, up, time, with_time,
                                            o.max_delay_s};
  const Problem prob{ap, fit.field_strength, with_time ? sequential.delay_s : Scalar(0),
                     Scalar(1) / fit.refinement.noise_sigma,
                     std::sqrt(o.dip_weight) / sequential.residual_rms};
  const Lm lm{prob};
  const typename Lm::State x0{sequential.calibration.hard_iron(), sequential.calibration.correction(),
                              sequential.dip_rad};

  auto ev = lm.evaluate(x0);
  out.magnitude_samples = ev.used_m;
  out.dip_samples = ev.used_d;
  out.rejected = mag.cols() - ev.used_any;
  if (!ev.valid) return refuse(Status::NumericalFailure, Why::make(JointCode::NotFinite));
  if (ev.used_m <= P || (o.dip_weight > Scalar(0) && ev.used_d <= 4))
    return refuse(Status::TooFewSamples,
                  Why::make(JointCode::TooFewSamples).counts(ev.used_m, ev.used_d));
  out.initial_cost = out.final_cost = ev.cost;
  out.magnitude_rms = std::sqrt(ev.ss_m / Scalar(ev.used_m));
  out.dip_rms = ev.used_d > 0 ? std::sqrt(ev.ss_d / Scalar(ev.used_d)) : Scalar(0);
  out.excitation = prob.excitation(x0.b, x0.w);
  if (!(out.excitation >= o.min_excitation))
    return refuse(Status::Degenerate, Why::make(JointCode::LowExcitation)
                                          .values(out.excitation, o.min_excitation));

  // A step is kept only when the cost falls; no gradient or step test (the cost's).
  detail::LmOptions<Scalar> lo;
  lo.max_iterations = o.max_iterations;
  lo.cost_tolerance = o.cost_tolerance;
  lo.initial_damping = o.initial_damping;
  lo.damping = detail::Damping::Tenfold;
  typename Lm::State x = x0;
  static_cast<LmSummary<Scalar>&>(out) =
      detail::lm_minimise<P>(lm, x, ev, lo, Scalar(ev.used_m + ev.used_d - P));
  if (out.iterations == 0) return refuse(Status::Degenerate, Why::make(JointCode::NoDescent));

  Eigen::Matrix<Scalar, 3, 3> rot;
  Eigen::Matrix<Scalar, 3, 9> drot;
  const Why guard = detail::joint_guards(prob, x, ev, x0, o, out, rot, drot);
  if (guard.code != JointCode::Ok)
    return refuse(
        guard.code == JointCode::NotFinite ? Status::NumericalFailure : Status::Degenerate, guard);

  // Taken: the joint estimate and its covariance.
  out.calibration = Calibration<Scalar, 3>(x.b, x.w, Model::Aligned);
  out.rotation = rot;
  out.dip_rad = x.dip;
  out.magnitude_rms = std::sqrt(ev.ss_m / Scalar(ev.used_m));
  out.dip_rms = ev.used_d > 0 ? std::sqrt(ev.ss_d / Scalar(ev.used_d)) : Scalar(0);
  detail::joint_covariance(ev, drot, out);
  out.set(Status::Ok, Why::make(JointCode::Ok).counts(out.iterations));
  out.joint = true;
  return out;
}

using JointOptionsf = JointOptions<float>;
using JointOptionsd = JointOptions<double>;
using JointResultf = JointResult<float>;
using JointResultd = JointResult<double>;

}  // namespace magcal
