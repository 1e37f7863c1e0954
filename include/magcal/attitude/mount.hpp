// magcal: the mounting rotation of a magnetometer among the autopilots' standard rotations, from
// the vector fit's moments (fit/vector_fit.hpp).
//
// For each standard rotation R_c (attitude/rotations.hpp: sensor to vehicle) the vector fit is
// solved with M constrained to A R_c', A symmetric positive semi-definite (soft iron in the
// sensor frame; see constrained_mount_cost()), b, c and d free; its cost per unit weight ranks the candidates. The best is accepted when the runner-up's
// cost is more than `min_ratio` (2) times its own, the rule of ArduPilot's MAGFit
// (WebTools MAGFit/magfit.js at 04aa88d3941e3091acb125213a2a02f03ca95efe, check_orientation():
// "best error must be half that of next best"), and of the COMPASS_AUTO_ROT /
// CAL_MAG_ROT_AUTO; otherwise the answer is Ambiguous.
//
// The constrained fit needs no pass over the samples: with z = [1; i; T] profiled out of the
// moments (Schur complements S_uu, S_hu, S_hh of the body-frame field u = R'B and the reading h),
// v = R_c' u gives S_vv = R_c' S_uu R_c and S_hv = S_hu R_c, and the cost of h = A v is
//     tr S_hh - 2 tr(A S_vh) + tr(A S_vv A),
// quadratic in the 6 entries a of A: H_pq = tr(E_p S_vv E_q), g_p = tr(E_p S_vh), cost =
// tr S_hh - g' H^-1 g (E_p the symmetric basis). A second, independent reading: the general fit's M
// = A R_s' with A symmetric positive definite has the polar decomposition M = U P with U = R_s'
// (P = R_s A R_s'), so U' is the mount itself, standard rotation and extra tilt together; the
// detection reports it and its nearest standard rotation, and accepts only when the two agree.
#pragma once

#include "magcal/attitude/rotations.hpp"
#include "magcal/fit/vector_fit.hpp"

#include <Eigen/Core>
#include <Eigen/LU>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

namespace magcal {

enum class MountCode : std::uint8_t {
  Found,      ///< the best beats the runner-up by more than min_ratio, and the polar factor agrees
  Ambiguous,  ///< it does not (see cost_ratio, and polar for the polar factor's choice)
  FitFailed,  ///< the general vector fit is not Ok (see fit.reason())
  Reflection, ///< det M < 0: a mirrored axis, no rotation explains it
};

constexpr const char* to_string(MountCode c) noexcept {
  switch (c) {
    case MountCode::Found: return "found";
    case MountCode::Ambiguous: return "ambiguous";
    case MountCode::FitFailed: return "fit_failed";
    case MountCode::Reflection: return "reflection";
  }
  return "unknown";
}

template <typename Scalar>
struct MountDetection {
  MountCode code = MountCode::FitFailed;
  Autopilot list = Autopilot::ArduPilot;
  const StandardRotation* best = nullptr;       ///< lowest constrained cost
  /// Second lowest (a value naming the same rotation as `best` is skipped: the first in enum
  /// order stands for it).
  const StandardRotation* runner_up = nullptr;
  Scalar best_cost = Scalar(0);        ///< per unit weight (the reading's unit squared)
  Scalar runner_up_cost = Scalar(0);
  Scalar cost_ratio = Scalar(0);       ///< runner_up_cost / best_cost
  Scalar general_cost = Scalar(0);     ///< the unconstrained fit's, per unit weight
  /// U' of the polar decomposition M = U P: the mount (sensor to vehicle), extra tilt included.
  Eigen::Matrix<Scalar, 3, 3> polar_mount = Eigen::Matrix<Scalar, 3, 3>::Identity();
  NearestRotation polar;               ///< the standard rotations nearest polar_mount
  /// The angle from the best standard rotation to polar_mount (deg): what the standard leaves.
  Scalar extra_deg = Scalar(0);
  VectorFitResult<Scalar> fit;         ///< the general fit

  bool found() const noexcept { return code == MountCode::Found; }
};

namespace detail {
/// The orthogonal polar factor of a non-singular 3 x 3 matrix by Newton's iteration
/// X <- (X + X^-T) / 2 (Higham, "Computing the polar decomposition", SIAM J. Sci. Stat. Comput.
/// 7(4), 1986, eq. 3.1), quadratically convergent; det keeps its sign.
template <typename Scalar>
Eigen::Matrix<Scalar, 3, 3> polar_factor(const Eigen::Matrix<Scalar, 3, 3>& m) noexcept {
  Eigen::Matrix<Scalar, 3, 3> x = m;
  for (int it = 0; it < 50; ++it) {
    const Eigen::Matrix<Scalar, 3, 3> next = (x + x.inverse().transpose()) / Scalar(2);
    const Scalar change = (next - x).cwiseAbs().maxCoeff();
    x = next;
    if (change < Scalar(16) * std::numeric_limits<Scalar>::epsilon()) break;
  }
  return x;
}

/// The symmetric basis E_p: (0,0) (1,1) (2,2) (0,1) (0,2) (1,2).
template <typename Scalar>
Eigen::Matrix<Scalar, 3, 3> symmetric_basis(int p) noexcept {
  static constexpr int r[6] = {0, 1, 2, 0, 0, 1}, c[6] = {0, 1, 2, 1, 2, 2};
  Eigen::Matrix<Scalar, 3, 3> e = Eigen::Matrix<Scalar, 3, 3>::Zero();
  e(r[p], c[p]) = Scalar(1);
  e(c[p], r[p]) = Scalar(1);
  return e;
}
}  // namespace detail

/// The cost per unit weight of the vector fit in `acc` with M = A R' (A symmetric, R sensor to
/// vehicle), b and the fitted current and temperature terms free. Infinity when the moments do
/// not determine it.
template <typename Scalar>
Scalar constrained_mount_cost(const VectorAccumulator<Scalar>& acc,
                              const Eigen::Matrix<Scalar, 3, 3>& rotation) noexcept {
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Matrix6 = Eigen::Matrix<Scalar, 6, 6>;
  const Eigen::Matrix<Scalar, 9, 9>& z = acc.moments();
  // Profile out [1; i; T] (the terms fitted): S = Z_yy - Z_yz Z_zz^-1 Z_zy over y = [u; h].
  const int yi[6] = {0, 1, 2, 6, 7, 8};
  Matrix3 zz = Matrix3::Identity();
  Eigen::Matrix<Scalar, 6, 3> yz = Eigen::Matrix<Scalar, 6, 3>::Zero();
  const int zi[3] = {3, 4, 5};
  for (int a = 0; a < 3; ++a) {
    if (!acc.active(zi[a])) continue;
    for (int b = 0; b < 3; ++b)
      if (acc.active(zi[b])) zz(a, b) = z(zi[a], zi[b]);
    for (int y = 0; y < 6; ++y) yz(y, a) = z(yi[y], zi[a]);
  }
  Matrix6 yy;
  for (int a = 0; a < 6; ++a)
    for (int b = 0; b < 6; ++b) yy(a, b) = z(yi[a], yi[b]);
  const Matrix6 s = yy - yz * zz.inverse() * yz.transpose();
  const Matrix3 svv = rotation.transpose() * s.template topLeftCorner<3, 3>() * rotation;
  const Matrix3 shv = s.template bottomLeftCorner<3, 3>() * rotation;
  Matrix6 h;
  Eigen::Matrix<Scalar, 6, 1> g;
  for (int p = 0; p < 6; ++p) {
    const Matrix3 ep = detail::symmetric_basis<Scalar>(p);
    g(p) = (ep * shv.transpose()).trace();
    for (int q = 0; q < 6; ++q) h(p, q) = (ep * svv * detail::symmetric_basis<Scalar>(q)).trace();
  }
  const detail::SmallLdlt<Scalar> ldlt(h);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return std::numeric_limits<Scalar>::infinity();
  Eigen::Matrix<Scalar, 6, 1> a = ldlt.solve(g);
  // A symmetric A may have negative eigenvalues: diag(-1, -1, 1) R_c' is the half turn about z
  // away from R_c, so a symmetric fit cannot tell the two apart. A soft iron is positive
  // definite: the optimum is projected onto the positive semi-definite cone (negative
  // eigenvalues set to 0) and the cost taken there, exact when the optimum lies inside the cone
  // (the true mount's) and an upper bound otherwise.
  Matrix3 am;
  am << a(0), a(3), a(4), a(3), a(1), a(5), a(4), a(5), a(2);
  const detail::SmallSymmetricEigen<Scalar> es(am, true);
  const Eigen::Matrix<Scalar, 3, 1> lambda = es.template eigenvalues<3>();
  if (lambda(0) < Scalar(0)) {
    const Matrix3 q = es.template eigenvectors<3>();
    am = q * lambda.cwiseMax(Scalar(0)).asDiagonal() * q.transpose();
    a << am(0, 0), am(1, 1), am(2, 2), am(0, 1), am(0, 2), am(1, 2);
  }
  const Scalar cost = s.template bottomRightCorner<3, 3>().trace() - Scalar(2) * g.dot(a) + a.dot(h * a);
  return std::max(Scalar(0), cost) / z(3, 3);
}

/// The standard rotation (of `list`) that best explains the vector fit's moments
/// (MountDetection; the file comment). No allocation.
template <typename Scalar>
MountDetection<Scalar> detect_mount(const VectorAccumulator<Scalar>& acc,
                                    Autopilot list = Autopilot::ArduPilot,
                                    Scalar min_ratio = Scalar(2)) noexcept {
  MountDetection<Scalar> out;
  out.list = list;
  out.fit = acc.solve();
  if (out.fit.why().code == VectorCode::Reflection) out.code = MountCode::Reflection;
  if (!out.fit.ok()) return out;
  out.general_cost = out.fit.cost / out.fit.weight_sum;
  out.polar_mount = detail::polar_factor(out.fit.m).transpose();
  out.polar = nearest_standard_rotation(list, out.polar_mount);
  std::size_t n = 0;
  const StandardRotation* rows = standard_rotations(list, n);
  Scalar best = std::numeric_limits<Scalar>::infinity(), second = best;
  for (std::size_t k = 0; k < n; ++k) {
    // Two values of a list can name one rotation (ROTATION_ROLL_180_YAW_90 and
    // ROTATION_PITCH_180_YAW_270): the first in enum order stands for both.
    bool alias = false;
    for (std::size_t j = 0; j < k && !alias; ++j)
      alias = rotation_distance_deg<Scalar>(rotation_matrix<Scalar>(rows[j]),
                                            rotation_matrix<Scalar>(rows[k])) < Scalar(1e-3);
    if (alias) continue;
    const Scalar c = constrained_mount_cost(acc, rotation_matrix<Scalar>(rows[k]));
    if (c < best) {
      second = best;
      out.runner_up = out.best;
      best = c;
      out.best = &rows[k];
    } else if (c < second) {
      second = c;
      out.runner_up = &rows[k];
    }
  }
  out.best_cost = best;
  out.runner_up_cost = second;
  out.cost_ratio = best > Scalar(0) ? second / best : std::numeric_limits<Scalar>::infinity();
  if (out.best != nullptr)
    out.extra_deg = rotation_distance_deg<Scalar>(rotation_matrix<Scalar>(*out.best), out.polar_mount);
  const bool agree = out.best != nullptr && out.polar.best != nullptr &&
                     rotation_distance_deg<Scalar>(rotation_matrix<Scalar>(*out.best),
                                                   rotation_matrix<Scalar>(*out.polar.best)) < Scalar(1e-3);
  out.code = agree && out.cost_ratio > min_ratio
                 ? MountCode::Found
                 : MountCode::Ambiguous;
  return out;
}

}  // namespace magcal
