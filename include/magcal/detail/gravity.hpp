// magcal: the quasi-static test of an accelerometer (and gyroscope) sample and the |g| it is
// judged against, shared by the alignment and the gravity smoother. `Options` has the fields
// `gravity` (|g| in the accelerometer's unit; 0: the median of the slow samples' magnitudes),
// `static_accel_tolerance` (relative) and `static_rate_max` (rad/s): AlignmentOptions<Scalar>,
// or QuasiStaticTest<Scalar> below.
#pragma once

#include "magcal/detail/robust.hpp"
#include "magcal/detail/views.hpp"

#include <Eigen/Core>

#include <cmath>

namespace magcal::detail {

/// The three fields of the quasi-static test, for callers without an AlignmentOptions.
template <typename Scalar>
struct QuasiStaticTest {
  Scalar gravity = Scalar(0);
  Scalar static_accel_tolerance = Scalar(0);
  Scalar static_rate_max = Scalar(0);
};

/// True when sample k is quasi-static: a finite specific force within the relative tolerance of
/// |g| (`g`, the accelerometer's unit) and, where rates are given, a rate under the limit.
template <typename Scalar, template <typename> class Options>
bool quasi_static_at(const View3X<Scalar>& accel, const View3X<Scalar>& gyro, Eigen::Index k,
                     Scalar g, const Options<Scalar>& o) noexcept {
  const auto a = accel.col(k);
  if (!a.allFinite()) return false;
  const Scalar n = a.norm();
  if (!(std::abs(n / g - Scalar(1)) <= o.static_accel_tolerance)) return false;
  if (gyro.cols() == accel.cols()) {
    const auto w = gyro.col(k);
    if (!w.allFinite() || !(w.norm() <= o.static_rate_max)) return false;
  }
  return true;
}

/// |g| in the accelerometer's unit: `o.gravity` when positive, else the median magnitude of the
/// slow samples (all finite samples when none is slow); 0 when no sample is usable.
template <typename Scalar, template <typename> class Options>
Scalar gravity_of(const View3X<Scalar>& accel, const View3X<Scalar>& gyro,
                  const Options<Scalar>& o) noexcept {
  if (o.gravity > Scalar(0)) return o.gravity;
  const bool rates = gyro.cols() == accel.cols();
  auto magnitude = [&](bool slow_only) {
    return median_abs<Scalar>(accel.cols(), [&, slow_only](Eigen::Index k, Scalar& v) {
      if (!accel.col(k).allFinite()) return false;
      if (slow_only && !(gyro.col(k).allFinite() && gyro.col(k).norm() <= o.static_rate_max))
        return false;
      v = accel.col(k).norm();
      return v > Scalar(0) && std::isfinite(v);
    });
  };
  const Scalar slow = rates ? magnitude(true) : Scalar(0);
  return slow > Scalar(0) ? slow : magnitude(false);
}

}  // namespace magcal::detail
