// magcal: the gravity direction at every sample of a log, from the accelerometer and the
// gyroscope, by a forward-backward complementary smoother; the input align() wants when rests
// are rare (hand-held motion), where track_gravity() leaves most samples without gravity.
//
// Principle: the complementary filter. The gyroscope is right at short periods and drifts; the
// accelerometer's direction is right on average and wrong at every instant the body accelerates.
// Carrying the direction with the gyroscope and pulling it towards the accelerometer with a
// first-order gain dt / tau splits the two at the period tau: errors of the gyroscope (its bias,
// its noise integrated) are corrected over tau, linear acceleration is averaged over tau (it is
// zero-mean over seconds for a hand moving about a place). This is the passive complementary
// filter of Mahony, Hamel, Pflimlin, "Nonlinear complementary filters on the special orthogonal
// group", IEEE Trans. Automatic Control 53(5), 1203-1218, 2008 (k_P = 1 / tau, no
// integral term: the gyro bias comes from the initial rest instead), restricted to the one
// direction it needs (the reduced attitude, S^2). Run forward and backward over a recorded log
// and averaged, the filter's lag (a first-order filter is late by about tau for a slowly
// varying acceleration) cancels to first order, as in a Rauch-Tung-Striebel smoother
// (docs/theory/alignment.md, "The tilt smoother").
//
// Algorithm (smooth_gravity):
//   1. Gyro bias b_g: the mean rate over the initial rest, the first run of consecutive
//      quasi-static samples (quasi_static_up()'s test) lasting at least min_rest_s after
//      rest_trim_s is cut from either end (the onset of the motion passes the test for a moment
//      and would bias the mean); no such run: b_g = 0 (TiltResult::rest_found false).
//   2. Forward: u_0 = the normalised mean specific force of the leading quasi-static samples (or
//      the first usable sample); for k = 1..N-1, dt = t_k - t_{k-1},
//      w = (omega_{k-1} + omega_k) / 2 - b_g, u <- exp([-w dt]x) u (the up vector in the body
//      frame turns opposite to the body: du/dt = -omega x u, as track_gravity() integrates it),
//      u <- normalise(u + min(1, dt / tau) (a_k / |a_k| - u)): every sample corrects equally.
//   3. Backward: the same from the trailing quasi-static samples (or the last usable sample),
//      with u <- exp([+w dt]x) u over (k, k+1).
//   4. up_k = normalise(u_forward + u_backward) (smooth), or u_forward (forward only).
// The output convention is align()'s `up` and track_gravity()'s `up_out`: the unit specific
// force in the body (accelerometer) frame, pointing UP at rest (a level NED-body sensor at rest
// reads (0, 0, -g), so up = (0, 0, -1)); a zero column marks a sample without one (only when the
// result is not Ok: then every column is zero).
//
// What breaks it: sustained linear acceleration (centripetal acceleration in a turning vehicle,
// a long push in one direction) pulls the estimate by atan(a_lin / g) over tau; a gyroscope bias
// that changes after the rest leaves an error of about |delta b| tau; a gyroscope scale error
// is corrected only over tau. Without a rest the bias is not removed (b_g = 0).
#pragma once

#include "magcal/core/status.hpp"
#include "magcal/detail/gravity.hpp"
#include "magcal/detail/robust.hpp"
#include "magcal/detail/so3.hpp"
#include "magcal/detail/views.hpp"

#include <Eigen/Core>

#include <cmath>
#include <cstdint>
#include <limits>

namespace magcal {

/// Options of smooth_gravity(). Units: seconds, rad/s, the accelerometer's unit for `gravity`.
template <typename Scalar>
struct TiltOptions {
  /// Time constant of the accelerometer's correction (s, > 0): the gain per sample is
  /// min(1, dt / tau_s). Shorter follows the accelerometer (and its linear acceleration); longer
  /// trusts the gyroscope (and its bias and noise) for longer.
  Scalar tau_s = Scalar(2);
  /// Forward and backward pass averaged (true; the lag cancels) or the forward pass alone (a
  /// causal filter, as a real-time one would be).
  bool smooth = true;
  /// Subtract the mean rate over the initial rest from the gyroscope (else b_g = 0).
  bool estimate_bias = true;
  /// The rest for the bias: the first run of consecutive quasi-static samples that is at least
  /// min_rest_s long (s, >= 0) once rest_trim_s (s, >= 0) is cut from either end; the cut keeps
  /// the start and end of the motion (slow enough for the quasi-static test, but turning) out of
  /// the bias.
  Scalar min_rest_s = Scalar(0.5);
  Scalar rest_trim_s = Scalar(0.5);
  /// The quasi-static test (as AlignmentOptions): |g| in the accelerometer's unit (0: the median
  /// |a| of the samples with |omega| <= static_rate_max), | |a| / g - 1 | <= static_accel_tolerance,
  /// |omega| <= static_rate_max (rad/s).
  Scalar gravity = Scalar(0);
  Scalar static_accel_tolerance = Scalar(0.02);
  Scalar static_rate_max = Scalar(0.3);
};

/// What smooth_gravity() did. `reason` is static text (never null).
template <typename Scalar>
struct TiltResult {
  Status status = Status::TooFewSamples;
  const char* reason = "not run";
  /// Gyroscope bias subtracted (rad/s, body frame); zero when !rest_found or !estimate_bias.
  Eigen::Matrix<Scalar, 3, 1> gyro_bias = Eigen::Matrix<Scalar, 3, 1>::Zero();
  bool rest_found = false;            ///< an initial rest of min_rest_s was found
  Eigen::Index rest_begin = -1;       ///< that rest, trimmed: samples [rest_begin, rest_end)
  Eigen::Index rest_end = -1;
  Scalar gravity = Scalar(0);         ///< median |a| over the rest (else the |g| of the test)
  std::int64_t samples = 0;           ///< N
  std::int64_t corrections = 0;       ///< samples 1..N-1 whose accelerometer corrected it (forward)
  std::int64_t skipped = 0;           ///< samples whose accelerometer was non-finite or zero
  std::int64_t rate_gaps = 0;         ///< intervals with a non-finite rate (the estimate held)
  bool ok() const noexcept { return status == Status::Ok; }
};

/// The gravity direction (unit specific force, body frame, pointing up; align()'s `up`) at every
/// sample, by the forward-backward complementary smoother of the header comment.
///
/// `accel`: 3 x N specific force, body frame, any unit. `gyro`: 3 x N body rates (rad/s), same
/// frame. `time`: N sample times (s), finite and strictly increasing. `up_out`: 3 x N, the
/// caller's (MAGCAL_ENSURE); every column is written: unit vectors when Ok, zero otherwise.
///
/// Returns Ok (also without a rest: then the bias is 0 and the reason says so); TooFewSamples
/// (N < 2, or fewer than 2 samples with a finite, non-zero specific force); InvalidOption (sizes
/// that do not agree, tau_s or min_rest_s out of range, time not strictly increasing);
/// NonFiniteInput (a time that is not finite). A non-finite or zero accelerometer sample skips
/// its correction (the estimate is propagated through it; `skipped`); a non-finite rate holds
/// the estimate over its intervals (`rate_gaps`). Never NaN. Does not allocate (the forward pass
/// is kept in `up_out`).
template <typename Scalar>
TiltResult<Scalar> smooth_gravity(const detail::View3X<Scalar>& accel,
                                  const detail::View3X<Scalar>& gyro,
                                  const detail::ViewX<Scalar>& time,
                                  const TiltOptions<Scalar>& options,
                                  detail::Out3X<Scalar> up_out) noexcept {
  using V = Eigen::Matrix<Scalar, 3, 1>;
  const Eigen::Index n = accel.cols();
  MAGCAL_ENSURE(up_out.cols() == n, "smooth_gravity: up_out must have N columns");
  TiltResult<Scalar> r;
  r.samples = static_cast<std::int64_t>(n);
  up_out.setZero();
  auto fail = [&](Status s, const char* why) {
    r.status = s;
    r.reason = why;
    return r;
  };
  if (gyro.cols() != n || time.size() != n)
    return fail(Status::InvalidOption, "accel, gyro and time must have the same number of samples");
  if (n < 2) return fail(Status::TooFewSamples, "fewer than 2 samples");
  const Scalar tau = options.tau_s;
  if (!(std::isfinite(tau) && tau > Scalar(0)))
    return fail(Status::InvalidOption, "tau_s must be finite and > 0");
  if (!(std::isfinite(options.min_rest_s) && options.min_rest_s >= Scalar(0) &&
        std::isfinite(options.rest_trim_s) && options.rest_trim_s >= Scalar(0)))
    return fail(Status::InvalidOption, "min_rest_s and rest_trim_s must be finite and >= 0");
  if (!(std::isfinite(options.gravity) && options.gravity >= Scalar(0)) ||
      !(std::isfinite(options.static_accel_tolerance) && options.static_accel_tolerance > Scalar(0)) ||
      !(std::isfinite(options.static_rate_max) && options.static_rate_max > Scalar(0)))
    return fail(Status::InvalidOption,
                "gravity must be >= 0, static_accel_tolerance and static_rate_max > 0 (finite)");
  for (Eigen::Index k = 0; k < n; ++k)
    if (!std::isfinite(time(k))) return fail(Status::NonFiniteInput, "a time is not finite");
  for (Eigen::Index k = 0; k + 1 < n; ++k)
    if (!(time(k + 1) > time(k)))
      return fail(Status::InvalidOption, "the time does not increase strictly");

  // The unit specific force of sample k, if it has one.
  auto direction = [&](Eigen::Index k, V& e) {
    const V a = accel.col(k);
    if (!a.allFinite()) return false;
    const Scalar an = a.norm();
    if (!(an > Scalar(0)) || !std::isfinite(an)) return false;
    e = a / an;
    return true;
  };
  std::int64_t usable = 0;
  for (Eigen::Index k = 0; k < n; ++k) {
    V e;
    usable += direction(k, e) ? 1 : 0;
  }
  if (usable < 2)
    return fail(Status::TooFewSamples,
                "fewer than 2 samples with a finite, non-zero specific force");

  // 1. The quasi-static test and the initial rest.
  detail::QuasiStaticTest<Scalar> qo;
  qo.gravity = options.gravity;
  qo.static_accel_tolerance = options.static_accel_tolerance;
  qo.static_rate_max = options.static_rate_max;
  r.gravity = detail::gravity_of<Scalar>(accel, gyro, qo);
  const Scalar g = r.gravity;
  auto is_static = [&](Eigen::Index k) {
    return g > Scalar(0) && detail::quasi_static_at<Scalar>(accel, gyro, k, g, qo);
  };
  for (Eigen::Index k = 0; k < n && !r.rest_found;) {
    if (!is_static(k)) {
      ++k;
      continue;
    }
    Eigen::Index e = k;
    while (e < n && is_static(e)) ++e;
    Eigen::Index b = k, f = e;  // the run [k, e) trimmed to [b, f)
    while (b < f && time(b) - time(k) < options.rest_trim_s) ++b;
    while (f > b && time(e - 1) - time(f - 1) < options.rest_trim_s) --f;
    if (f - b >= 2 && time(f - 1) - time(b) >= options.min_rest_s) {
      r.rest_found = true;
      r.rest_begin = b;
      r.rest_end = f;
    }
    k = e;
  }
  if (r.rest_found) {
    V sum = V::Zero();
    for (Eigen::Index k = r.rest_begin; k < r.rest_end; ++k) sum += gyro.col(k);
    if (options.estimate_bias) r.gyro_bias = sum / Scalar(r.rest_end - r.rest_begin);
    r.gravity = detail::median_abs<Scalar>(r.rest_end - r.rest_begin, [&](Eigen::Index i, Scalar& v) {
      v = accel.col(r.rest_begin + i).norm();
      return true;
    });
  }

  // The start of a pass: the mean direction of the quasi-static samples at that end (a run
  // from the first or last sample), else the first usable sample from that end.
  auto start = [&](Eigen::Index from, Eigen::Index step) -> V {
    V sum = V::Zero(), e;
    for (Eigen::Index k = from; k >= 0 && k < n && is_static(k); k += step)
      if (direction(k, e)) sum += e;
    const Scalar s = sum.norm();
    if (s > Scalar(0)) return sum / s;
    for (Eigen::Index k = from; k >= 0 && k < n; k += step)
      if (direction(k, e)) return e;
    return V::Zero();  // not reached: usable >= 2
  };
  // The mean rate over (k, k + 1), bias removed; non-finite: none (the estimate held).
  std::int64_t gaps = 0;
  auto rate = [&](Eigen::Index k) -> V {
    const V w = (gyro.col(k) + gyro.col(k + 1)) / Scalar(2);
    if (!w.allFinite()) {
      ++gaps;
      return V::Zero();
    }
    return w - r.gyro_bias;
  };
  // The correction towards sample k's direction (skipped when it has none).
  std::int64_t corrections = 0;
  auto correct = [&](V& u, Eigen::Index k, Scalar dt) {
    V e;
    if (!direction(k, e)) return;
    ++corrections;
    const Scalar gain = dt >= tau ? Scalar(1) : dt / tau;
    const V c = u + gain * (e - u);
    const Scalar cn = c.norm();
    if (cn > Scalar(0)) u = c / cn;  // 0 only for gain 1/2 and e = -u: keep u
  };

  // 2. Forward, kept in up_out.
  V u = start(0, 1);
  for (Eigen::Index k = 0; k < n; ++k) {
    if (k > 0) {
      const Scalar dt = time(k) - time(k - 1);
      u = detail::so3_exp<Scalar>(-rate(k - 1) * dt) * u;
      correct(u, k, dt);
      u.normalize();
    }
    up_out.col(k) = u;
  }
  r.corrections = corrections;
  r.skipped = static_cast<std::int64_t>(n) - usable;
  r.rate_gaps = gaps;

  // 3-4. Backward, averaged with the forward pass.
  if (options.smooth) {
    u = start(n - 1, -1);
    for (Eigen::Index k = n - 1; k >= 0; --k) {
      if (k < n - 1) {
        const Scalar dt = time(k + 1) - time(k);
        u = detail::so3_exp<Scalar>(rate(k) * dt) * u;
        correct(u, k, dt);
        u.normalize();
      }
      const V b = up_out.col(k) + u;
      const Scalar bn = b.norm();
      if (bn > Scalar(0)) up_out.col(k) = b / bn;  // 0 only if the passes are opposite
    }
  }
  r.status = Status::Ok;
  r.reason = !r.rest_found ? "ok; no initial rest found: the gyroscope's bias is not removed"
                           : (options.estimate_bias ? "ok; gyroscope bias from the initial rest"
                                                    : "ok; gyroscope bias estimation off");
  return r;
}

using TiltOptionsf = TiltOptions<float>;
using TiltOptionsd = TiltOptions<double>;
using TiltResultf = TiltResult<float>;
using TiltResultd = TiltResult<double>;

}  // namespace magcal
