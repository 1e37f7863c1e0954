// magcal: the quasi-static samples of an accelerometer log and the gravity direction tracked
// through the motion with the gyroscope between rests: the `up` input of align().
#pragma once

#include "magcal/attitude/alignment_result.hpp"
#include "magcal/core/assert.hpp"
#include "magcal/detail/gravity.hpp"
#include "magcal/detail/so3.hpp"
#include "magcal/detail/views.hpp"

#include <Eigen/Core>

#include <cmath>
#include <cstdint>

namespace magcal {

/// What the quasi-static selection found.
template <typename Scalar>
struct StaticSelection {
  std::int64_t count = 0;     ///< samples selected
  Scalar gravity = Scalar(0); ///< the |g| used (accelerometer's unit)
};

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

}  // namespace magcal
