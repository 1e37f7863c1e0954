// magcal: constants and the angle helpers used everywhere (no M_PI).
#pragma once

#include <cmath>

namespace magcal {

template <typename Scalar>
inline constexpr Scalar pi = Scalar(3.141592653589793238462643383279502884L);

template <typename Scalar>
constexpr Scalar deg_to_rad(Scalar deg) noexcept {
  return deg * (pi<Scalar> / Scalar(180));
}
template <typename Scalar>
constexpr Scalar rad_to_deg(Scalar rad) noexcept {
  return rad * (Scalar(180) / pi<Scalar>);
}

/// An angle in degrees reduced to [-180, 180). (The pattern of GeographicLib's AngNormalize.)
template <typename Scalar>
Scalar angle_normalize_deg(Scalar deg) noexcept {
  Scalar r = std::remainder(deg, Scalar(360));  // in [-180, 180]
  return r >= Scalar(180) ? r - Scalar(360) : r;
}

/// Signed difference b - a of two angles in degrees, in [-180, 180). (Cf. GeographicLib's AngDiff.)
template <typename Scalar>
Scalar angle_diff_deg(Scalar a, Scalar b) noexcept {
  return angle_normalize_deg(b - a);
}

/// A heading in degrees reduced to [0, 360). A tiny negative angle (|deg| below half a unit in
/// the last place of 360) would round to exactly 360 when 360 is added; it maps to 0, as does
/// -0 (to +0). NaN stays NaN.
template <typename Scalar>
Scalar heading_normalize_deg(Scalar deg) noexcept {
  Scalar r = angle_normalize_deg(deg);  // [-180, 180)
  if (r < Scalar(0)) r += Scalar(360);
  return r >= Scalar(360) ? Scalar(0) : r + Scalar(0);  // + 0 turns -0 into +0
}

}  // namespace magcal
