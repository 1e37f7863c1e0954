// magcal: synthetic magnetometer data with a known truth, for tests, the demo and the benchmark.
//
// The motion is described by the set of field directions the sensor sees in its own frame:
// - 3-D: directions uniform (by area) on a spherical cap of half-angle `cap_deg` about `pole`;
//   cap_deg = 180 is the full sphere, 90 a hemisphere, 45 a cap of directions within 45 degrees
//   of the pole ("a 90-degree cap" in magcal's docs and benchmark means half-angle 90 degrees).
// - 2-D: a level sensor swung through `arc_deg` degrees of heading (360: a full circle).
// Samples: h = A (R u) + b + n, n ~ N(0, sigma^2 I) per axis, A the truth's distortion
// (diagonal for an axis truth, symmetric for a soft-iron truth).
#pragma once

#include "magcal/core/calibration.hpp"
#include "magcal/core/constants.hpp"

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>

#include <cmath>
#include <algorithm>
#include <cstdint>
#include <random>

namespace magcal::sim {

namespace detail {
/// The shortest-arc rotation taking +z onto the direction of `pole`: the quaternion
/// (w, v) = (s / 2, (z x p) / s), s = sqrt(2 (1 + c)), c = z . p, the same arithmetic, operation
/// for operation, as Eigen's Quaternion::FromTwoVectors(UnitZ(), pole), so the same bits. Written
/// out because that function's branch for opposite vectors instantiates a 2x3 JacobiSVD in every
/// translation unit that includes this header, seconds of compile time each. Opposite vectors (c within 1e-12 of -1,
/// Eigen's threshold): the half turn about the unit vector along z x p (Eigen's choice up to
/// sign), about -x when p is exactly on -z (Eigen's choice there).
inline Eigen::Matrix3d rotation_from_z(const Eigen::Vector3d& pole) {
  const Eigen::Vector3d v0 = Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d v1 = pole.normalized();
  double c = v1.dot(v0);
  Eigen::Quaterniond q;
  if (c < -1.0 + 1e-12) {
    c = std::max(c, -1.0);
    Eigen::Vector3d axis = v0.cross(v1);
    const double n = axis.norm();
    axis = n > 0.0 ? Eigen::Vector3d(axis / n) : Eigen::Vector3d(-1.0, 0.0, 0.0);
    const double w2 = (1.0 + c) * 0.5;
    q.w() = std::sqrt(w2);
    q.vec() = axis * std::sqrt(1.0 - w2);
  } else {
    const Eigen::Vector3d axis = v0.cross(v1);
    const double s = std::sqrt((1.0 + c) * 2.0);
    const double invs = 1.0 / s;
    q.vec() = axis * invs;
    q.w() = s * 0.5;
  }
  return q.toRotationMatrix();
}
}  // namespace detail

/// Unit vectors uniform by area on the cap of half-angle cap_deg (degrees, in (0, 180]) about
/// +z, then rotated so that +z maps onto `pole` (need not be unit). One column per direction.
inline Eigen::Matrix<double, 3, Eigen::Dynamic> cap_directions(
    Eigen::Index n, double cap_deg, std::mt19937_64& rng,
    const Eigen::Vector3d& pole = Eigen::Vector3d::UnitZ()) {
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const double cmin = std::cos(deg_to_rad(cap_deg));
  const Eigen::Matrix3d rot = detail::rotation_from_z(pole);
  Eigen::Matrix<double, 3, Eigen::Dynamic> u(3, n);
  for (Eigen::Index k = 0; k < n; ++k) {
    const double c = 1.0 - uni(rng) * (1.0 - cmin);  // cos(polar angle), uniform => uniform area
    const double s = std::sqrt(std::max(0.0, 1.0 - c * c));
    const double phi = 2.0 * pi<double> * uni(rng);
    u.col(k) = rot * Eigen::Vector3d(s * std::cos(phi), s * std::sin(phi), c);
  }
  return u;
}

/// Level (2-D) directions: headings uniform in [start_deg, start_deg + arc_deg), as unit vectors
/// (cos psi, sin psi) of the horizontal field in a sensor with x forward and y right.
inline Eigen::Matrix<double, 2, Eigen::Dynamic> arc_directions(Eigen::Index n, double arc_deg,
                                                                std::mt19937_64& rng,
                                                                double start_deg = 0.0) {
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  Eigen::Matrix<double, 2, Eigen::Dynamic> u(2, n);
  for (Eigen::Index k = 0; k < n; ++k) {
    const double psi = deg_to_rad(start_deg + arc_deg * uni(rng));
    u.col(k) = Eigen::Vector2d(std::cos(psi), std::sin(psi));
  }
  return u;
}

/// Distorted, noisy readings h = A (R u) + b + n for the true calibration `truth` (A = its
/// distortion matrix, b its hard iron), field strength `field` and noise `sigma` (standard
/// deviation per axis), both in the data's unit. One column per sample, in Scalar.
template <typename Scalar, int Dim>
Eigen::Matrix<Scalar, Dim, Eigen::Dynamic> readings(
    const Calibration<double, Dim>& truth, double field, double sigma,
    const Eigen::Matrix<double, Dim, Eigen::Dynamic>& directions, std::mt19937_64& rng) {
  std::normal_distribution<double> noise(0.0, 1.0);
  const Eigen::Matrix<double, Dim, Dim> a = truth.distortion();
  Eigen::Matrix<Scalar, Dim, Eigen::Dynamic> h(Dim, directions.cols());
  for (Eigen::Index k = 0; k < directions.cols(); ++k) {
    Eigen::Matrix<double, Dim, 1> n;
    for (int i = 0; i < Dim; ++i) n(i) = sigma * noise(rng);
    h.col(k) = (a * (field * directions.col(k)) + truth.hard_iron() + n).template cast<Scalar>();
  }
  return h;
}

/// A random axis-aligned truth: hard iron with each component uniform in
/// [-hard_iron_max, hard_iron_max] (data's unit) and scale factors uniform in [sf_min, sf_max].
template <int Dim>
Calibration<double, Dim> random_axis_truth(double hard_iron_max, double sf_min, double sf_max,
                                            std::mt19937_64& rng) {
  std::uniform_real_distribution<double> b(-hard_iron_max, hard_iron_max);
  std::uniform_real_distribution<double> s(sf_min, sf_max);
  Eigen::Matrix<double, Dim, 1> hi, sf;
  for (int i = 0; i < Dim; ++i) {
    hi(i) = b(rng);
    sf(i) = s(rng);
  }
  return Calibration<double, Dim>::from_scale_factors(hi, sf);
}

/// A random soft-iron truth: hard iron with each component uniform in
/// [-hard_iron_max, hard_iron_max], and a symmetric A with diagonal entries uniform in
/// [eig_min, eig_max], off-diagonal entries uniform in [-offdiag_max, offdiag_max], drawn again
/// until every eigenvalue of A lies in [eig_min, eig_max]. W = A^-1 (symmetric), labelled Full.
template <int Dim>
Calibration<double, Dim> random_soft_iron_truth(double hard_iron_max, double offdiag_max,
                                                double eig_min, double eig_max,
                                                std::mt19937_64& rng) {
  std::uniform_real_distribution<double> b(-hard_iron_max, hard_iron_max);
  std::uniform_real_distribution<double> diag(eig_min, eig_max);
  std::uniform_real_distribution<double> off(-offdiag_max, offdiag_max);
  Eigen::Matrix<double, Dim, 1> hi;
  for (int i = 0; i < Dim; ++i) hi(i) = b(rng);
  Eigen::Matrix<double, Dim, Dim> a;
  for (int attempt = 0;; ++attempt) {
    for (int i = 0; i < Dim; ++i) {
      a(i, i) = diag(rng);
      for (int j = i + 1; j < Dim; ++j) a(i, j) = a(j, i) = off(rng);
    }
    const Eigen::Matrix<double, Dim, 1> ev =
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, Dim, Dim>>(a, Eigen::EigenvaluesOnly)
            .eigenvalues();
    if ((ev(0) >= eig_min && ev(Dim - 1) <= eig_max) || attempt > 1000) break;
  }
  Eigen::Matrix<double, Dim, Dim> w = a.inverse();
  w = 0.5 * (w + w.transpose()).eval();
  return Calibration<double, Dim>(hi, w, Model::Full);
}

/// A unit vector uniform on the sphere (a random pole for a cap of directions).
inline Eigen::Vector3d random_unit_vector(std::mt19937_64& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  for (;;) {
    const Eigen::Vector3d v(g(rng), g(rng), g(rng));
    const double n = v.norm();
    if (n > 1e-6) return v / n;
  }
}

}  // namespace magcal::sim
