// magcal: the heading-domain baseline, "compass swinging" (Gebre-Egziabher et al., section 2).
//
// Before magnetometer calibration in the field domain, a compass was calibrated in the heading
// domain: the vehicle is turned ("swung") through a set of known headings, and the deviation of
// the compass from each is fitted by the five-coefficient model (their eq. 2)
//
//   dpsi(psi) = A + B sin psi + C cos psi + D sin 2 psi + E cos 2 psi,
//
// A the misalignment, B and C the hard iron's first-harmonic error, D and E the soft iron's
// second. Here dpsi = psi_measured - psi_true, in radians, written as a function of the
// *measured* heading, so that the correction psi = psi_measured - dpsi(psi_measured) needs nothing
// the compass does not give; the paper writes the model at the heading itself, and the two
// differ by terms of second order in the deviation, which the least-squares fit absorbs.
//
// What it needs and what it cannot do (the paper's argument; bench/swing.cpp measures it): the
// swing needs a heading reference for every point (a compass rose, a surveyed line, a second
// compass), which the field-domain calibration (two_step.hpp) does not; and its coefficients
// hold only for the field they were swung in. Hard iron b moves the heading by about |b| / H,
// the horizontal intensity H changes with the place, and a tilted or soft-iron-coupled vertical
// field Z enters in proportion to Z / H, which grows with the inclination. Coefficients swung at
// one place lose accuracy at another; a field-domain calibration is of the sensor itself and
// holds anywhere.
//
// No heap for the fit (a 5 x 5 normal matrix summed over the samples, solved by LDLT); the
// inputs are Eigen vectors the caller owns. Bad input gives a Status, never NaN.
#pragma once

#include "magcal/core/constants.hpp"
#include "magcal/core/status.hpp"
#include "magcal/detail/small_dense.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include <cmath>
#include <cstdint>
#include <type_traits>

namespace magcal {

/// The five swing coefficients, radians.
template <typename Scalar>
struct SwingModel {
  /// A, B, C, D, E of dpsi = A + B sin psi + C cos psi + D sin 2psi + E cos 2psi.
  Eigen::Matrix<Scalar, 5, 1> coefficients = Eigen::Matrix<Scalar, 5, 1>::Zero();

  /// The deviation dpsi, radians, at the measured heading `measured_rad`.
  Scalar deviation_rad(Scalar measured_rad) const noexcept {
    const Scalar s = std::sin(measured_rad), c = std::cos(measured_rad);
    return coefficients(0) + coefficients(1) * s + coefficients(2) * c +
           coefficients(3) * (Scalar(2) * s * c) + coefficients(4) * (c * c - s * s);
  }

  /// The corrected heading, degrees in [0, 360): measured - dpsi(measured).
  Scalar correct_deg(Scalar measured_deg) const noexcept {
    return heading_normalize_deg(measured_deg -
                                 rad_to_deg(deviation_rad(deg_to_rad(measured_deg))));
  }
};

/// A swing fit, or why there is none.
template <typename Scalar>
struct SwingFit {
  Status status = Status::TooFewSamples;
  SwingModel<Scalar> model;  ///< zero coefficients unless ok()
  /// RMS of the deviations left after the fit, degrees (its own fit; not a validation).
  Scalar residual_rms_deg = Scalar(0);
  /// Largest gap between the swing's measured headings, degrees: the model interpolates across
  /// gaps (five coefficients from a few headings), it does not know what happens there.
  Scalar largest_gap_deg = Scalar(360);
  std::int64_t samples = 0;

  bool ok() const noexcept { return status == Status::Ok; }
};

/// Least-squares fit of the five swing coefficients from headings measured by the compass
/// (`measured_deg`) and the true ones of the same instants (`reference_deg`), degrees, any range
/// (differences are wrapped to [-180, 180)).
///
/// Status: TooFewSamples (fewer than 5 pairs, or the vectors' sizes differ); NonFiniteInput (a
/// heading is NaN or infinite); Degenerate (the measured headings do not determine the five
/// coefficients: fewer than five distinct headings, or all within an arc of less than about 80
/// degrees; the smallest eigenvalue of the normal matrix scaled to unit diagonal below 1e-6 of
/// its largest); NumericalFailure when the solution is not finite.
template <typename Derived1, typename Derived2>
SwingFit<typename Derived1::Scalar> fit_swing(const Eigen::MatrixBase<Derived1>& measured_deg,
                                              const Eigen::MatrixBase<Derived2>& reference_deg) noexcept {
  using Scalar = typename Derived1::Scalar;
  using V5 = Eigen::Matrix<Scalar, 5, 1>;
  using M5 = Eigen::Matrix<Scalar, 5, 5>;
  static_assert(std::is_same<Scalar, typename Derived2::Scalar>::value,
                "magcal: fit_swing needs headings of one scalar type");
  SwingFit<Scalar> out;
  const Eigen::Index n = measured_deg.size();
  out.samples = std::int64_t(n);
  if (n != reference_deg.size() || n < 5) {
    out.status = Status::TooFewSamples;
    return out;
  }
  M5 a = M5::Zero();
  V5 y = V5::Zero();
  for (Eigen::Index k = 0; k < n; ++k) {
    const Scalar m = measured_deg(k), r = reference_deg(k);
    if (!std::isfinite(m) || !std::isfinite(r)) {
      out.status = Status::NonFiniteInput;
      return out;
    }
    const Scalar psi = deg_to_rad(m);
    const Scalar s = std::sin(psi), c = std::cos(psi);
    V5 z;
    z << Scalar(1), s, c, Scalar(2) * s * c, c * c - s * s;
    const Scalar d = deg_to_rad(angle_diff_deg(r, m));
    a.noalias() += z * z.transpose();
    y += z * d;
  }
  // Largest gap between the measured headings, to a degree (a 1-degree histogram: sorting
  // would need a copy of the headings).
  {
    bool seen[360] = {};
    for (Eigen::Index k = 0; k < n; ++k) {
      int bin = int(heading_normalize_deg(measured_deg(k)));
      seen[bin < 0 ? 0 : (bin > 359 ? 359 : bin)] = true;
    }
    int first = -1, last = -1, gap = 0;
    for (int b = 0; b < 360; ++b) {
      if (!seen[b]) continue;
      if (first < 0) first = b;
      if (last >= 0 && b - last > gap) gap = b - last;
      last = b;
    }
    const int wrap = first + 360 - last;
    out.largest_gap_deg = Scalar(wrap > gap ? wrap : gap);
  }
  // Scaled to unit diagonal, the normal matrix's spread of eigenvalues says whether the
  // headings seen determine the five coefficients.
  const V5 d = a.diagonal().cwiseSqrt();
  if (!(d.minCoeff() > Scalar(0))) {
    out.status = Status::Degenerate;
    return out;
  }
  const M5 as = d.cwiseInverse().asDiagonal() * a * d.cwiseInverse().asDiagonal();
  const detail::SmallSymmetricEigen<Scalar> eig(as, false);
  if (eig.info() != Eigen::Success) {
    out.status = Status::NumericalFailure;
    return out;
  }
  const V5 lambda = eig.template eigenvalues<5>();
  if (!(lambda(0) > Scalar(1e-6) * lambda(4))) {
    out.status = Status::Degenerate;
    return out;
  }
  const V5 x = d.cwiseInverse().asDiagonal() *
               detail::SmallLdlt<Scalar>(as).solve(d.cwiseInverse().asDiagonal() * y);
  if (!x.allFinite()) {
    out.status = Status::NumericalFailure;
    return out;
  }
  out.model.coefficients = x;
  Scalar ss = Scalar(0);
  for (Eigen::Index k = 0; k < n; ++k) {
    const Scalar e = angle_diff_deg(out.model.correct_deg(measured_deg(k)), reference_deg(k));
    ss += e * e;
  }
  out.residual_rms_deg = std::sqrt(ss / Scalar(n));
  out.status = Status::Ok;
  return out;
}

}  // namespace magcal
