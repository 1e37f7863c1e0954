// magcal: magnetic and true heading from a calibrated magnetometer: a level two-axis pair, or a
// three-axis triad tilt-compensated with roll and pitch or with an accelerometer at rest.
// Eigen only; docs/theory/heading.md derives the formulas below.
//
// Frames and signs:
//   * navigation frame n: local north-east-down (NED); for a magnetic heading "north" is magnetic
//     north, the direction of the horizontal part of the Earth field;
//   * body frame b: x forward (the nose), y right, z down. The calibrated magnetometer axes and
//     the accelerometer axes are the body axes (mount rotation, if any, is applied before);
//   * attitude: v_n = C_nb v_b with C_nb = Rz(psi) Ry(theta) Rx(phi) (z-y-x Euler angles, the
//     convention of bench/accuracy.cpp): yaw psi about down, positive from north towards east;
//     pitch theta, positive nose up; roll phi, positive right side down;
//   * heading: the yaw psi, in degrees east of north, in [0, 360) (magcal::heading_normalize_deg).
//
// Gebre-Egziabher et al., eq. 1: with the sensor level, psi = tan^-1(-B_y / B_x) from the body
// components; magcal evaluates it as atan2(-B_y, B_x), which resolves the quadrant. The minus
// sign is the body y axis pointing right: when magnetic north is to the right of the nose
// (B_y > 0), the nose points west of north, so the field along +y alone gives 270 degrees.
//
// Tilt compensation: the level-frame field is B_l = Ry(theta) Rx(phi) B_b = Rz(psi)' m_n, whose
// horizontal part is H (cos psi, -sin psi) for the Earth field m_n = (H, 0, Z): eq. 1 applies to
// (B_l,x, B_l,y).
//
// Failure: every heading comes back in a HeadingResult, every roll/pitch in a RollPitchResult,
// with a Status (status.hpp). A non-finite input gives NonFiniteInput; a zero vector, or a field
// whose horizontal part vanishes against its length (field along the vertical: near a magnetic
// pole, or a gravity vector parallel to the field), gives Degenerate. The numbers are then zero,
// never NaN. Inputs are scaled by their largest component first, so any finite magnitude works.
#pragma once

#include "magcal/core/constants.hpp"
#include "magcal/core/status.hpp"
#include "magcal/detail/views.hpp"

#include <Eigen/Core>

#include <cmath>
#include <limits>

namespace magcal {

/// Roll and pitch of the body frame, radians, in C_nb = Rz(psi) Ry(theta) Rx(phi).
template <typename Scalar>
struct RollPitch {
  Scalar roll_rad = Scalar(0);   ///< phi: about body x, positive right side down
  Scalar pitch_rad = Scalar(0);  ///< theta: about the once-yawed y axis, positive nose up
};

/// A heading, or why there is none.
template <typename Scalar>
struct HeadingResult {
  Status status = Status::Degenerate;
  /// Degrees east of north (magnetic north for the magnetic heading functions, true north after
  /// true_heading_deg), in [0, 360). Zero unless ok().
  Scalar heading_deg = Scalar(0);
  /// Length of the horizontal part of the field (the field's unit): with a noise of sigma per
  /// axis, the heading's noise is about sigma / horizontal radians. Set whenever the input was
  /// finite and non-zero, also when Degenerate.
  Scalar horizontal = Scalar(0);

  bool ok() const noexcept { return status == Status::Ok; }
};

/// Roll and pitch from an accelerometer, or why there are none.
template <typename Scalar>
struct RollPitchResult {
  Status status = Status::Degenerate;
  RollPitch<Scalar> attitude;  ///< radians; zero unless ok()
  /// |f_b| in the accelerometer's unit. Roll and pitch are right only if the sensor is at rest
  /// or moving at constant velocity: a magnitude that differs from g says it is not.
  Scalar magnitude = Scalar(0);

  bool ok() const noexcept { return status == Status::Ok; }
};

/// Default for the `min_horizontal_ratio` arguments: sqrt(epsilon) of Scalar (1.5e-8 for
/// double, 3.5e-4 for float). Below it, the rounding of the de-tilt alone (a few epsilon of the
/// field) could move the heading by more than about sqrt(epsilon) radians.
template <typename Scalar>
Scalar default_min_horizontal_ratio() noexcept {
  return std::sqrt(std::numeric_limits<Scalar>::epsilon());
}

namespace detail {
/// Heading of a horizontal pair (x towards the nose's level direction, y to its right), by
/// Gebre-Egziabher et al., eq. 1: degrees east of north in [0, 360).
template <typename Scalar>
Scalar heading_of_level_pair_deg(Scalar x, Scalar y) noexcept {
  return heading_normalize_deg(rad_to_deg(std::atan2(-y, x)));
}
}  // namespace detail

/// Magnetic heading of a level two-axis magnetometer (Gebre-Egziabher et al., eq. 1).
///
/// `level_field`: the calibrated field (Calibration<Scalar, 2>::apply), any unit, in the body
/// frame of a level sensor: x forward, y right. Returns the heading in degrees east of magnetic
/// north, in [0, 360): (1, 0) gives 0, (0, -1) gives 90, (-1, 0) 180, (0, 1) 270.
/// Status: NonFiniteInput if a component is NaN or infinite; Degenerate if both are zero.
/// There is no length to compare a short pair with; `horizontal` reports its length.
template <typename Scalar>
HeadingResult<Scalar> magnetic_heading_deg(const Eigen::Matrix<Scalar, 2, 1>& level_field) noexcept {
  HeadingResult<Scalar> r;
  if (!level_field.allFinite()) {
    r.status = Status::NonFiniteInput;
    return r;
  }
  const Scalar scale = level_field.cwiseAbs().maxCoeff();
  if (!(scale > Scalar(0))) return r;  // Degenerate
  const Eigen::Matrix<Scalar, 2, 1> u = level_field / scale;
  r.horizontal = u.norm() * scale;
  r.heading_deg = detail::heading_of_level_pair_deg(u.x(), u.y());
  r.status = Status::Ok;
  return r;
}

/// Tilt-compensated magnetic heading of a three-axis magnetometer with a known roll and pitch.
///
/// `field_b`: the calibrated field (Calibration<Scalar, 3>::apply), any unit, body frame (x
/// forward, y right, z down). `attitude`: roll phi and pitch theta in radians, as in
/// C_nb = Rz(psi) Ry(theta) Rx(phi). The field is de-tilted to the level frame,
///   B_l,x = cos(theta) B_x + sin(theta) (sin(phi) B_y + cos(phi) B_z),
///   B_l,y = cos(phi) B_y - sin(phi) B_z,
/// and eq. 1 gives psi = atan2(-B_l,y, B_l,x): degrees east of magnetic north, in [0, 360). For
/// |theta| > 90 degrees the result is still the psi of that (phi, theta, psi) triple.
/// `min_horizontal_ratio`: the smallest |(B_l,x, B_l,y)| / |B_b| accepted.
/// Status: NonFiniteInput (field, roll or pitch not finite); Degenerate (zero field, or the
/// horizontal part below min_horizontal_ratio of the field: the field is vertical).
template <typename Scalar>
HeadingResult<Scalar> tilt_compensated_heading_deg(
    const Eigen::Matrix<Scalar, 3, 1>& field_b, const RollPitch<Scalar>& attitude,
    detail::non_deduced_t<Scalar> min_horizontal_ratio =
        default_min_horizontal_ratio<Scalar>()) noexcept {
  HeadingResult<Scalar> r;
  if (!field_b.allFinite() || !std::isfinite(attitude.roll_rad) ||
      !std::isfinite(attitude.pitch_rad)) {
    r.status = Status::NonFiniteInput;
    return r;
  }
  const Scalar scale = field_b.cwiseAbs().maxCoeff();
  if (!(scale > Scalar(0))) return r;  // Degenerate
  const Eigen::Matrix<Scalar, 3, 1> u = field_b / scale;
  const Scalar sp = std::sin(attitude.roll_rad), cp = std::cos(attitude.roll_rad);
  const Scalar st = std::sin(attitude.pitch_rad), ct = std::cos(attitude.pitch_rad);
  const Scalar xl = ct * u.x() + st * (sp * u.y() + cp * u.z());  // B_l = Ry(theta) Rx(phi) B_b
  const Scalar yl = cp * u.y() - sp * u.z();
  const Scalar h = std::hypot(xl, yl);
  r.horizontal = h * scale;
  if (!(h > min_horizontal_ratio * u.norm())) return r;  // Degenerate: vertical field
  r.heading_deg = detail::heading_of_level_pair_deg(xl, yl);
  r.status = Status::Ok;
  return r;
}

/// Roll and pitch from the specific force measured by an accelerometer at rest.
///
/// `specific_force_b`: the accelerometer's reading, body frame (x forward, y right, z down), any
/// unit. Sign: an accelerometer measures f = a - g, so at rest it reads the reaction to gravity,
/// pointing UP: f_b = C_nb' (0, 0, -g) = g (sin theta, -cos theta sin phi, -cos theta cos phi).
/// A level sensor at rest reads (0, 0, -g). (If you hold the gravity vector instead, pointing
/// down, pass its negation.) Then
///   phi = atan2(-f_y, -f_z) in [-pi, pi],   theta = atan2(f_x, sqrt(f_y^2 + f_z^2)) in [-pi/2, pi/2].
/// The angles are right only while the sensor does not accelerate: the accelerometer cannot tell
/// acceleration from tilt.
/// `min_horizontal_ratio`: the smallest |(f_y, f_z)| / |f_b| accepted; below it the nose points
/// straight up or down (theta = +-90 degrees) and roll is not determined.
/// Status: NonFiniteInput; Degenerate (zero vector, or pitch +-90 degrees).
template <typename Scalar>
RollPitchResult<Scalar> roll_pitch_from_specific_force(
    const Eigen::Matrix<Scalar, 3, 1>& specific_force_b,
    detail::non_deduced_t<Scalar> min_horizontal_ratio =
        default_min_horizontal_ratio<Scalar>()) noexcept {
  RollPitchResult<Scalar> r;
  if (!specific_force_b.allFinite()) {
    r.status = Status::NonFiniteInput;
    return r;
  }
  const Scalar scale = specific_force_b.cwiseAbs().maxCoeff();
  if (!(scale > Scalar(0))) return r;  // Degenerate
  const Eigen::Matrix<Scalar, 3, 1> u = specific_force_b / scale;
  const Scalar n = u.norm();
  r.magnitude = n * scale;
  const Scalar yz = std::hypot(u.y(), u.z());
  if (!(yz > min_horizontal_ratio * n)) return r;  // Degenerate: pitch +-90 degrees
  r.attitude.roll_rad = std::atan2(-u.y(), -u.z());
  r.attitude.pitch_rad = std::atan2(u.x(), yz);
  r.status = Status::Ok;
  return r;
}

/// Tilt-compensated magnetic heading with roll and pitch from an accelerometer at rest:
/// roll_pitch_from_specific_force(specific_force_b), then the heading above.
///
/// `field_b`: calibrated field, body frame, any unit. `specific_force_b`: accelerometer reading,
/// body frame, any unit, pointing up at rest (a level sensor reads (0, 0, -g)). Returns degrees
/// east of magnetic north in [0, 360). Status: that of either step (NonFiniteInput, Degenerate
/// for a zero vector, pitch +-90 degrees, or a field parallel to the vertical).
template <typename Scalar>
HeadingResult<Scalar> tilt_compensated_heading_deg(
    const Eigen::Matrix<Scalar, 3, 1>& field_b, const Eigen::Matrix<Scalar, 3, 1>& specific_force_b,
    detail::non_deduced_t<Scalar> min_horizontal_ratio =
        default_min_horizontal_ratio<Scalar>()) noexcept {
  const RollPitchResult<Scalar> rp =
      roll_pitch_from_specific_force(specific_force_b, min_horizontal_ratio);
  if (!rp.ok()) {
    HeadingResult<Scalar> r;
    r.status = rp.status;
    return r;
  }
  return tilt_compensated_heading_deg(field_b, rp.attitude, min_horizontal_ratio);
}

/// True heading from a magnetic heading and the declination: true = magnetic + D, in [0, 360).
///
/// `magnetic_deg`: heading in degrees east of magnetic north (any range). `declination_deg`: the
/// declination D, degrees, positive when magnetic north lies east of true (geodetic) north, as
/// IGRF, WMM and magcal::ReferenceField::declination state it. Returns degrees east of true
/// north in [0, 360). Both inputs must be finite (a NaN comes back NaN); the HeadingResult
/// overload below checks.
template <typename Scalar>
Scalar true_heading_deg(Scalar magnetic_deg, Scalar declination_deg) noexcept {
  return heading_normalize_deg(magnetic_deg + declination_deg);
}

/// As above, for a magnetic heading result: a failed result is passed on unchanged; a
/// non-finite declination gives NonFiniteInput.
template <typename Scalar>
HeadingResult<Scalar> true_heading_deg(const HeadingResult<Scalar>& magnetic,
                                       detail::non_deduced_t<Scalar> declination_deg) noexcept {
  if (!magnetic.ok()) return magnetic;
  HeadingResult<Scalar> r = magnetic;
  if (!std::isfinite(declination_deg)) {
    r.status = Status::NonFiniteInput;
    r.heading_deg = Scalar(0);
    return r;
  }
  r.heading_deg = true_heading_deg(magnetic.heading_deg, declination_deg);
  return r;
}

using HeadingResultf = HeadingResult<float>;
using HeadingResultd = HeadingResult<double>;
using RollPitchf = RollPitch<float>;
using RollPitchd = RollPitch<double>;

}  // namespace magcal
