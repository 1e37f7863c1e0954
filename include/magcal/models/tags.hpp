// magcal: the calibration models, as tag types that estimators, results and bounds are
// templated on (TwoStep<Scalar, Dim, model::Full>, CramerRao<Scalar, Dim, model::Full>, ...).
//
// Measurement model of every one (sensor frame): h = A B + b + n, B the true field in the sensor
// frame (|B| = R), A the distortion, b the hard iron, n white noise; corrected as W (h - b) with
// W = A^-1. The models differ in what A may be:
// - Sphere: A = s I, one common scale (offset-only calibration when R is estimated);
// - Axis:   A = diag(s), Gebre-Egziabher et al.'s model (one scale factor per axis);
// - Full:   A symmetric positive definite (soft iron and non-orthogonality; the rotation part of
//           a general A is not observable from magnetometer data alone, so A is taken symmetric).
//
// Parameter layout, shared by covariances and bounds (theta, Parameters<Dim> entries):
// - Sphere: [b; s]                                    Dim + 1
// - Axis:   [b; A_11 .. A_DD]                         2 Dim
// - Full:   3-D [b; A_11, A_22, A_33, A_12, A_13, A_23]; 2-D [b; A_11, A_22, A_12]
//                                                     Dim + Dim (Dim + 1) / 2
// (indices 1-based here; b first, then the diagonal of A, then its upper off-diagonal row by row).
#pragma once

#include "magcal/core/calibration.hpp"

namespace magcal::model {

/// Each tag gives, per dimension: `parameters` (the calibration's, as laid out above),
/// `first_step` (the states of the linear first step) and `basis` (the terms the streaming
/// accumulator sums). The algebra is in models/sphere.hpp, axis.hpp, full.hpp.
struct Sphere {
  static constexpr Model kind = Model::Sphere;
  template <int Dim>
  static constexpr int parameters = Dim + 1;
  template <int Dim>
  static constexpr int first_step = Dim + 1;  ///< [b; r^2 - |b|^2]
  template <int Dim>
  static constexpr int basis = Dim + 2;       ///< [|x|^2, x, 1]
};

struct Axis {
  static constexpr Model kind = Model::AxisAligned;
  template <int Dim>
  static constexpr int parameters = 2 * Dim;
  template <int Dim>
  static constexpr int first_step = 2 * Dim;  ///< Gebre-Egziabher et al., eq. 14
  template <int Dim>
  static constexpr int basis = 2 * Dim + 1;   ///< [x_i^2, x_i, 1]
};

struct Full {
  static constexpr Model kind = Model::Full;
  template <int Dim>
  static constexpr int parameters = Dim + Dim * (Dim + 1) / 2;
  template <int Dim>
  static constexpr int first_step = Dim * (Dim + 1) / 2 + Dim;  ///< quadric, trace normalised
  template <int Dim>
  static constexpr int basis = Dim * (Dim + 1) / 2 + Dim + 1;   ///< [x_i x_j (i <= j), x_i, 1]
};

}  // namespace magcal::model
