// magcal: how well the motion determined a calibration, and the checks the flight stacks make
// before they accept one, reported as numbers and warnings rather than silent acceptance.
//
// For an Ok fit of any model and the samples it was fitted to:
// - coverage: the fraction of equal-area cells of the sphere (3-D: 6 bands of equal height in
//   z times 12 sectors of longitude, 72 cells of 4 pi / 72 sr each, by Archimedes' hat-box
//   theorem; 2-D: 36 sectors of 10 degrees of the circle) that the calibrated field directions
//   u_k = W (h_k - b) / |W (h_k - b)| visit, and the faces of the cube (3-D: +-x, +-y, +-z; 2-D:
//   +-x, +-y) that they point through;
// - noise: the per-axis sensor noise the residuals imply, sigma^2 = RSS / ((N - p) mean |n_k|^2),
//   n_k = W' u_k (the residual |W (h - b)| - R moves by n_k' noise to first order, see crlb.hpp);
// - the Cramer-Rao bound at the estimate (crlb.hpp, the estimate taken as the truth, the
//   directions u_k, that sigma): the predicted 1-sigma of the hard iron per axis, the condition
//   number of the model's (unit-diagonal) Fisher information, the direction along which the hard
//   iron is least determined, and the rotation that would excite it;
// - acceptance checks as warnings, each with its number: ArduPilot's CompassCalibrator
//   (fit_acceptable(): field radius 150-950 mGauss, |offset| below COMPASS_OFFS_MAX (default
//   1800 mGauss), correction diagonal in (0.2, 5), |off-diagonal| < 1, RMS residual below
//   COMPASS_CAL_FIT (default 16 mGauss)) and PX4's mag calibration (offsets beyond 1.3 gauss
//   "saturate", data on all six sides). magcal does not know the data's unit, so the
//   thresholds in gauss are taken relative to the field strength R (a 500 mGauss field: offset
//   3.6 R, residual 0.032 R); an absolute radius range in the data's unit can be given.
// - a unit check: a given field R that is not the data's own radius (det(W)^(-1/Dim) far from 1)
//   usually means a unit mismatch (readings in uT against a field in nT).
#pragma once

#include "magcal/core/calibration.hpp"
#include "magcal/core/constants.hpp"
#include "magcal/detail/small_dense.hpp"
#include "magcal/fit/crlb.hpp"
#include "magcal/fit/fit_result.hpp"

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <type_traits>

namespace magcal {

/// Warnings of the acceptance checks, a bit each in Diagnostics::warnings.
enum class Warning : std::uint32_t {
  FieldRadius = 1u << 0,        ///< radius outside DiagnosticOptions::radius_range
  OffsetLarge = 1u << 1,        ///< |b_i| > offset_max_ratio R (ArduPilot, PX4)
  DiagonalOutOfRange = 1u << 2, ///< a diagonal entry of W outside (0.2, 5) (ArduPilot)
  OffDiagonalLarge = 1u << 3,   ///< |W_ij| >= 1 off the diagonal (ArduPilot)
  ResidualLarge = 1u << 4,      ///< RMS residual > residual_max_ratio R (ArduPilot)
  UnitMismatch = 1u << 5,       ///< the data's radius is far from the given field
  SidesMissing = 1u << 6,       ///< a face of the cube never visited (PX4's six sides)
  LowCoverage = 1u << 7,        ///< fewer cells visited than min_cell_fraction
  WeakDirection = 1u << 8,      ///< predicted hard-iron 1-sigma > max_sigma_ratio R
};

constexpr const char* to_string(Warning w) noexcept {
  switch (w) {
    case Warning::FieldRadius: return "field_radius";
    case Warning::OffsetLarge: return "offset_large";
    case Warning::DiagonalOutOfRange: return "diagonal_out_of_range";
    case Warning::OffDiagonalLarge: return "off_diagonal_large";
    case Warning::ResidualLarge: return "residual_large";
    case Warning::UnitMismatch: return "unit_mismatch";
    case Warning::SidesMissing: return "sides_missing";
    case Warning::LowCoverage: return "low_coverage";
    case Warning::WeakDirection: return "weak_direction";
  }
  return "unknown";
}

/// Every warning, in bit order (to iterate over Diagnostics::warnings).
inline constexpr std::array<Warning, 9> kAllWarnings{
    {Warning::FieldRadius, Warning::OffsetLarge, Warning::DiagonalOutOfRange,
     Warning::OffDiagonalLarge, Warning::ResidualLarge, Warning::UnitMismatch,
     Warning::SidesMissing, Warning::LowCoverage, Warning::WeakDirection}};

template <typename Scalar>
struct DiagnosticOptions {
  /// Largest accepted |b_i| / R: ArduPilot's default COMPASS_OFFS_MAX of 1800 mGauss over a
  /// 500 mGauss field.
  Scalar offset_max_ratio = Scalar(3.6);
  /// Accepted range of the diagonal of W, and the bound on its off-diagonal (ArduPilot).
  Scalar diagonal_min = Scalar(0.2), diagonal_max = Scalar(5.0), off_diagonal_max = Scalar(1.0);
  /// Largest accepted RMS residual / R: ArduPilot's COMPASS_CAL_FIT default of 16 mGauss over a
  /// 500 mGauss field.
  Scalar residual_max_ratio = Scalar(0.032);
  /// The data's radius over the given field (det W^(-1/Dim)) accepted as the same unit.
  Scalar unit_ratio_min = Scalar(1.0 / 3.0), unit_ratio_max = Scalar(3.0);
  /// Smallest fraction of the equal-area cells the directions should visit.
  Scalar min_cell_fraction = Scalar(0.5);
  /// Largest predicted hard-iron 1-sigma (along the weakest direction) / R.
  Scalar max_sigma_ratio = Scalar(0.01);
  /// When set, the accepted range of the data's own radius (the field the readings trace, in
  /// the data's unit), e.g. ArduPilot's 150-950 mGauss converted to the data's unit.
  std::optional<Scalar> radius_min, radius_max;
};

template <typename Scalar, int Dim>
struct Diagnostics {
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  static constexpr int kCells = Dim == 3 ? 72 : 36;
  static constexpr int kSides = 2 * Dim;

  bool valid = false;  ///< false when the fit was not Ok (nothing below is meaningful)
  int cells_visited = 0;
  int cells_total = kCells;
  Scalar cell_fraction = Scalar(0);
  /// Faces of the cube visited, bit 2i for +axis i and bit 2i+1 for -axis i.
  std::uint8_t sides_mask = 0;
  int sides_visited = 0;
  Scalar residual_rms = Scalar(0);  ///< RMS |W (h - b)| - R (data's unit)
  Scalar noise_sigma = Scalar(0);   ///< per-axis sensor noise the residuals imply (data's unit)
  Scalar radius = Scalar(0);        ///< the data's own radius, R det(W)^(-1/Dim) (data's unit)
  Scalar unit_ratio = Scalar(1);    ///< radius / R
  /// From the Cramer-Rao bound at the estimate (bound_ok false when the information is
  /// singular or the noise is zero).
  bool bound_ok = false;
  Vector hard_iron_sigma = Vector::Zero();       ///< predicted 1-sigma per axis (data's unit)
  Scalar information_condition = Scalar(0);      ///< of the unit-diagonal Fisher information
  Vector weakest_direction = Vector::Zero();     ///< sensor frame, unit
  Scalar weakest_sigma = Scalar(0);              ///< hard-iron 1-sigma along it (data's unit)
  int weakest_axis = -1;                         ///< the sensor axis nearest to it
  int rotate_about_axis = -1;                    ///< the sensor axis to rotate about to excite it
  std::uint32_t warnings = 0;                    ///< Warning bits

  bool has(Warning w) const noexcept { return (warnings & static_cast<std::uint32_t>(w)) != 0; }
};

namespace detail {
/// The cell of a unit direction `u` by its definition: 6 bands of equal height in z times 12
/// sectors of longitude (3-D), 36 sectors (2-D), longitude from atan2 in Scalar.
template <typename Scalar, int Dim>
int cell_of_exact(const Eigen::Matrix<Scalar, Dim, 1>& u) {
  const Scalar turn = (std::atan2(u(1), u(0)) + pi<Scalar>) / (Scalar(2) * pi<Scalar>);
  if constexpr (Dim == 3) {
    const int band = std::min(5, std::max(0, int(std::floor((u(2) + Scalar(1)) * Scalar(3)))));
    const int sector = std::min(11, std::max(0, int(std::floor(turn * Scalar(12)))));
    return band * 12 + sector;
  } else {
    return std::min(35, std::max(0, int(std::floor(turn * Scalar(36)))));
  }
}

/// cos and sin of 10, 20, ..., 80 degrees: the sector boundaries within a quadrant.
inline constexpr double kBoundaryCos[8] = {0.984807753012208,   0.9396926207859084,
                                           0.8660254037844387,  0.766044443118978,
                                           0.6427876096865394,  0.5000000000000001,
                                           0.3420201433256688,  0.17364817766693041};
inline constexpr double kBoundarySin[8] = {0.17364817766693033, 0.3420201433256687,
                                           0.49999999999999994, 0.6427876096865393,
                                           0.766044443118978,   0.8660254037844386,
                                           0.9396926207859083,  0.984807753012208};

/// cell_of_exact(u) without the atan2: the quadrant from the signs of u_x and u_y, the sector
/// within it from the sides of the boundary lines it lies on (|u_y| cos a - |u_x| sin a, a
/// multiple of 30 degrees in 3-D, of 10 in 2-D). Where u lies within `margin` of any boundary
/// (the axes included), farther than the exact formula's own rounding in Scalar, the exact
/// formula decides: the same cell for every u, at a fraction of the cost.
template <typename Scalar, int Dim>
int cell_of(const Eigen::Matrix<Scalar, Dim, 1>& u) {
  constexpr int sectors = Dim == 3 ? 12 : 36;
  constexpr int per_quadrant = sectors / 4;
  constexpr double margin = std::is_same_v<Scalar, float> ? 1e-4 : 1e-7;
  const double x = double(u(0)), y = double(u(1));
  const double ax = std::abs(x), ay = std::abs(y);
  bool near = !(ax > margin && ay > margin);
  int k = 0;
  for (int j = 1; j < per_quadrant; ++j) {
    const int i = j * (9 / per_quadrant) - 1;
    const double d = ay * kBoundaryCos[i] - ax * kBoundarySin[i];
    k += d > 0.0 ? 1 : 0;
    near = near || !(std::abs(d) > margin);
  }
  if (near) return cell_of_exact<Scalar, Dim>(u);
  // By quadrant (x > 0, y > 0 as bits 0 and 1): k, S/2 - 1 - k, S - 1 - k, S/2 + k; table
  // lookups, not branches, which random directions would mispredict.
  constexpr int offset[4] = {0, sectors / 2 - 1, sectors - 1, sectors / 2};
  constexpr int sign[4] = {1, -1, -1, 1};
  const int quadrant = (x > 0.0 ? 1 : 0) + (y > 0.0 ? 2 : 0);
  const int sector = offset[quadrant] + sign[quadrant] * k;
  if constexpr (Dim == 3) {
    const int band = std::min(5, std::max(0, int(std::floor((u(2) + Scalar(1)) * Scalar(3)))));
    return band * 12 + sector;
  } else {
    return sector;
  }
}
}  // namespace detail

/// Diagnoses an Ok fit `r` of `Model` on the `samples` it was fitted to (one reading per column,
/// sensor frame, data's unit). Fixed-size types only (not yet under the no-malloc test). A fit
/// that is not Ok gives `valid` false.
template <typename Model, typename Scalar, int Dim, typename Derived>
Diagnostics<Scalar, Dim> diagnose(const FitResult<Scalar, Dim, Model>& r,
                                  const Eigen::MatrixBase<Derived>& samples,
                                  const DiagnosticOptions<Scalar>& options = {}) {
  static_assert(Derived::RowsAtCompileTime == Dim, "magcal: samples must have Dim rows");
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;
  Diagnostics<Scalar, Dim> d;
  if (!r.ok() || !(r.field_strength > Scalar(0))) return d;
  d.valid = true;
  const Matrix w = r.calibration.correction();
  const Vector b = r.calibration.hard_iron();
  const Scalar field = r.field_strength;
  constexpr int p = Model::template parameters<Dim>;

  // Directions, cells, sides, residuals, the mean |n_k|^2, and the Fisher information at unit
  // noise (the noise scales it by 1 / sigma^2, applied below once sigma is known).
  std::array<bool, Diagnostics<Scalar, Dim>::kCells> visited{};
  // CramerRao needs a symmetric A for the full model (its constructor checks it, to the same
  // tolerance): without one the bound is left out, not the check failed.
  bool bound_possible = true;
  if constexpr (std::is_same_v<Model, model::Full>) {
    const Matrix a = r.calibration.distortion();
    bound_possible = (a - a.transpose()).cwiseAbs().maxCoeff() <=
                     std::sqrt(std::numeric_limits<Scalar>::epsilon()) * a.cwiseAbs().maxCoeff();
  }
  std::optional<CramerRao<Scalar, Dim, Model>> unit_bound;
  if (bound_possible) unit_bound.emplace(r.calibration, field, Scalar(1));
  Vector mean_u = Vector::Zero();
  Scalar rss = 0, n2 = 0;
  Eigen::Index n = 0;
  for (Eigen::Index k = 0; k < samples.cols(); ++k) {
    if (!samples.col(k).allFinite()) continue;
    const Vector m = w * (samples.col(k) - b);
    const Scalar len = m.norm();
    if (!(len > Scalar(0)) || !std::isfinite(len)) continue;
    const Vector u = m / len;
    visited[std::size_t(detail::cell_of<Scalar, Dim>(u))] = true;
    int axis = 0;
    u.cwiseAbs().maxCoeff(&axis);
    d.sides_mask |= std::uint8_t(1u << (2 * axis + (u(axis) < 0 ? 1 : 0)));
    mean_u += u;
    rss += (len - field) * (len - field);
    n2 += (w.transpose() * u).squaredNorm();
    if (unit_bound) unit_bound->add(m);
    ++n;
  }
  if (n == 0) {
    d.valid = false;
    return d;
  }
  for (bool v : visited) d.cells_visited += v ? 1 : 0;
  d.cell_fraction = Scalar(d.cells_visited) / Scalar(d.cells_total);
  for (int i = 0; i < d.kSides; ++i) d.sides_visited += (d.sides_mask >> i) & 1u;
  d.residual_rms = std::sqrt(rss / Scalar(n));
  const Scalar dof = Scalar(std::max<Eigen::Index>(n - p, 1));
  d.noise_sigma = std::sqrt(rss / (dof * (n2 / Scalar(n))));
  const Scalar det = w.determinant();
  d.radius = det > Scalar(0) ? field / std::pow(det, Scalar(1) / Scalar(Dim)) : Scalar(0);
  d.unit_ratio = d.radius / field;

  // The bound at the estimate.
  if (d.noise_sigma > Scalar(0) && std::isfinite(d.noise_sigma)) {
    auto cr = unit_bound ? unit_bound->bound() : CrlbResult<Scalar, Dim, Model>{};
    const Scalar s2 = d.noise_sigma * d.noise_sigma;
    cr.covariance *= s2;
    cr.information /= s2;
    if (cr.ok() && cr.covariance.allFinite() && cr.information.allFinite()) {
      d.bound_ok = true;
      d.hard_iron_sigma = cr.hard_iron_sd();
      const auto info = cr.information;
      const Eigen::Matrix<Scalar, p, 1> s = info.diagonal().cwiseSqrt().cwiseInverse();
      const Eigen::Matrix<Scalar, p, p> unit = s.asDiagonal() * info * s.asDiagonal();
      const Eigen::Matrix<Scalar, p, 1> ev =
          detail::SmallSymmetricEigen<Scalar>(unit, false).template eigenvalues<p>();
      d.information_condition =
          ev(0) > Scalar(0) ? ev(p - 1) / ev(0) : std::numeric_limits<Scalar>::infinity();
      Eigen::SelfAdjointEigenSolver<Matrix> eb(cr.covariance.template topLeftCorner<Dim, Dim>());
      d.weakest_direction = eb.eigenvectors().col(Dim - 1);
      d.weakest_sigma = std::sqrt(std::max(eb.eigenvalues()(Dim - 1), Scalar(0)));
      d.weakest_direction.cwiseAbs().maxCoeff(&d.weakest_axis);
      if (d.weakest_direction(d.weakest_axis) < 0) d.weakest_direction = -d.weakest_direction;
      if constexpr (Dim == 3) {
        // Swing the mean field direction towards the weak one: rotate about their normal (or,
        // when they are parallel, about the sensor axis most orthogonal to the weak direction).
        const Eigen::Matrix<Scalar, 3, 1> v = d.weakest_direction;
        Eigen::Matrix<Scalar, 3, 1> about = v.cross(mean_u.normalized());
        if (!(about.norm() > Scalar(0.3)) || !about.allFinite()) {
          int least = 0;
          v.cwiseAbs().minCoeff(&least);
          about = v.cross(Eigen::Matrix<Scalar, 3, 1>::Unit(least));
        }
        about.cwiseAbs().maxCoeff(&d.rotate_about_axis);
      } else {
        d.rotate_about_axis = 2;  // a level pair turns about z only
      }
    }
  }

  // The acceptance checks.
  auto warn = [&d](Warning x) { d.warnings |= static_cast<std::uint32_t>(x); };
  if (options.radius_min && d.radius < *options.radius_min) warn(Warning::FieldRadius);
  if (options.radius_max && d.radius > *options.radius_max) warn(Warning::FieldRadius);
  if (b.cwiseAbs().maxCoeff() > options.offset_max_ratio * field) warn(Warning::OffsetLarge);
  for (int i = 0; i < Dim; ++i) {
    if (!(w(i, i) > options.diagonal_min && w(i, i) < options.diagonal_max))
      warn(Warning::DiagonalOutOfRange);
    for (int j = 0; j < Dim; ++j)
      if (i != j && !(std::abs(w(i, j)) < options.off_diagonal_max))
        warn(Warning::OffDiagonalLarge);
  }
  if (d.residual_rms > options.residual_max_ratio * field) warn(Warning::ResidualLarge);
  if (!(d.unit_ratio >= options.unit_ratio_min && d.unit_ratio <= options.unit_ratio_max))
    warn(Warning::UnitMismatch);
  if (d.sides_visited < d.kSides) warn(Warning::SidesMissing);
  if (d.cell_fraction < options.min_cell_fraction) warn(Warning::LowCoverage);
  if (d.bound_ok && d.weakest_sigma > options.max_sigma_ratio * field) warn(Warning::WeakDirection);
  return d;
}

}  // namespace magcal
