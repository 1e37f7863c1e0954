// magcal: small SO(3) helpers: the exponential map (Rodrigues) and the nearest rotation.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cmath>
#include <limits>

namespace magcal::detail {

/// exp([phi]x) by Rodrigues' formula (series near zero).
template <typename Scalar>
Eigen::Matrix<Scalar, 3, 3> so3_exp(const Eigen::Matrix<Scalar, 3, 1>& phi) noexcept {
  using M = Eigen::Matrix<Scalar, 3, 3>;
  const Scalar a2 = phi.squaredNorm();
  M k;
  k << Scalar(0), -phi.z(), phi.y(), phi.z(), Scalar(0), -phi.x(), -phi.y(), phi.x(), Scalar(0);
  Scalar s, c;  // sin(a) / a, (1 - cos a) / a^2
  if (a2 < Scalar(16) * std::sqrt(std::numeric_limits<Scalar>::epsilon())) {
    s = Scalar(1) - a2 / Scalar(6);
    c = Scalar(0.5) - a2 / Scalar(24);
  } else {
    const Scalar a = std::sqrt(a2);
    s = std::sin(a) / a;
    c = (Scalar(1) - std::cos(a)) / a2;
  }
  return M::Identity() + s * k + c * (k * k);
}

/// The nearest rotation to `m` (polar factor), via the quaternion of Eigen's conversion.
template <typename Scalar>
Eigen::Matrix<Scalar, 3, 3> reorthonormalize(const Eigen::Matrix<Scalar, 3, 3>& m) noexcept {
  Eigen::Quaternion<Scalar> q(m);
  q.normalize();
  return q.toRotationMatrix();
}

}  // namespace magcal::detail
