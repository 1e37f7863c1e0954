// magcal: the Cramer-Rao lower bound for the calibration parameters of each model (model::Sphere,
// model::Axis, model::Full of models/tags.hpp), the floor every estimator (two-step, EKF, ...) is
// measured against.
//
// Model (sensor frame): h_k = A R u_k + b + n_k, n_k ~ N(0, sigma^2 I), with A the distortion of a
// known truth (A = W^-1 of a Calibration), R the known field strength and u_k the unknown unit
// direction of the field in the sensor frame, a nuisance parameter (two angles in 3-D, one in
// 2-D). The parameters of interest theta follow the layout of models/tags.hpp, and each moves A
// by a fixed matrix E_p = dA/dtheta_p (e_i the i-th unit vector):
//   Sphere [b; s]                              E_s = I                        Dim + 1
//   Axis   [b; A_11 .. A_DD]                   E_ii = e_i e_i'                2 Dim
//   Full   [b; A_11 .. A_DD; A_12, (A_13, A_23)]
//                                              E_ii = e_i e_i',
//                                              E_ij = e_i e_j' + e_j e_i'     Dim (Dim + 3) / 2
// (Full: A symmetric, so the off-diagonal parameter a_ij moves both A_ij and A_ji.) Whatever a
// model does not parametrise is taken as known at the truth: the off-diagonal part of A for Axis,
// everything but a common change of scale for Sphere (A itself is s I when the truth is a sphere).
//
// Derivation. Per sample, with t_1..t_{Dim-1} a basis of the tangent plane of the sphere at u_k
// (the derivative of u_k with respect to its angles spans it, whatever the parametrisation):
//     dh/dtheta = J_k = [I, R E_1 u_k, R E_2 u_k, ...],   dh/dangles = A T_k  (T_k = [t_1 ..]).
// The Fisher information of (theta, angles_k) from one sample is [J, A T_k]' [J, A T_k] / sigma^2.
// Projecting the nuisance angles out (Schur complement) leaves
//     F_k = J' (I - P_k) J / sigma^2,   P_k the orthogonal projector onto span(A T_k).
// The orthogonal complement of span(A T_k) is one-dimensional, spanned by n_k = A^-T u_k (since
// (A^-T u)' A t = u' t = 0), so I - P_k = n_k n_k' / |n_k|^2 and
//     F_k = g_k g_k' / (sigma^2 |n_k|^2),   g_k = J' n_k = [n_k; R n_k' E_p u_k ...].
// Per model (u = u_k, n = n_k, o: elementwise product):
//   Sphere: dh/ds = R u,                                g = [n; R u'n]
//   Axis:   dh/dA_ii = R u_i e_i,                       g = [n; R u o n]
//   Full:   dh/dA_ii = R u_i e_i,                       g = [n; R u o n;
//           dh/da_ij = R (u_j e_i + u_i e_j),                R (u_j n_i + u_i n_j), i < j in order]
// Geometrically: only the noise normal to the ellipsoid informs theta; the tangential part is
// absorbed by the unknown direction. The samples are independent, so F = sum_k F_k and the bound
// is cov(theta_hat) >= F^-1 for any unbiased estimator. The models nest (Sphere's E_s is the sum
// of Axis' E_ii, Axis' parameters are Full's diagonal), so on a common truth the Sphere bound on b
// is below the Axis bound, itself below the Full bound (tested).
//
// Identifiability, R known. Axis: all 2 Dim parameters when the directions excite every axis.
// Full: all Dim (Dim + 3) / 2 (9 in 3-D, 5 in 2-D) on full coverage and on a 90-degree cap
// (tested); in 3-D, directions in one plane (a level turn, any great or small circle) put the
// samples on a planar ellipse that a 4-parameter family of ellipsoids passes through: F is then
// singular and bound() says Degenerate (tested). Sphere: b and s trade off when all directions lie
// on one cone (for A = I: u'v constant for some v). A narrow cap makes F ill-conditioned and the
// bound large, which is the point of the benchmark.
//
// Numerics, honestly: the information is accumulated in Scalar. In float the bound of an
// ill-conditioned set is coarse (a 45-degree cap: float and double bounds differ by 8 % at 300
// samples), and bound() calls such a set Degenerate once the samples' rounding can no longer be
// told from its weakest direction (see bound(); from a few hundred samples on, for that cap).
// Double resolves every coverage of the benchmark.
//
// Checks (derived by hand, tested in tests/test_crlb.cpp): A = I, N directions uniform on the
// sphere (moments E[u_i^2] = 1/3, E[u_i^4] = 1/5, E[u_i^2 u_j^2] = 1/15, odd moments 0):
//   every model: F_bb = N/(3 sigma^2) I, F_b,distortion = 0 -> var(b_i) >= 3 sigma^2 / N;
//   Axis, and Full's diagonal: F = N R^2/(15 sigma^2) (2 I + 1 1')
//     -> var(A_ii) >= 6 sigma^2 / (N R^2), cov(A_ii, A_jj) >= -1.5 sigma^2 / (N R^2);
//   Full's off-diagonal: g = 2 R u_i u_j, F = 4 N R^2 / (15 sigma^2), uncorrelated with the rest
//     (E[u_k^2 u_i u_j] = 0 for i != j) -> var(a_ij) >= 15 sigma^2 / (4 N R^2);
//   Sphere: g_s = R u'u = R, F_ss = N R^2 / sigma^2 -> var(s) >= sigma^2 / (N R^2).
// In 2-D on the full circle (E[u_i^2] = 1/2, E[u_i^4] = 3/8, E[u_1^2 u_2^2] = 1/8):
//   var(b_i) >= 2 sigma^2 / N, var(A_ii) >= 3 sigma^2 / (N R^2),
//   cov(A_11, A_22) >= -sigma^2 / (N R^2), var(a_12) >= 2 sigma^2 / (N R^2) (g = 2 R u_1 u_2,
//   F = N R^2 / (2 sigma^2)), var(s) >= sigma^2 / (N R^2).
#pragma once

#include "magcal/core/assert.hpp"
#include "magcal/core/calibration.hpp"
#include "magcal/core/status.hpp"
#include "magcal/detail/small_dense.hpp"
#include "magcal/models/tags.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/LU>

#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>

namespace magcal {

namespace detail {

template <typename ModelTag>
inline constexpr bool is_crlb_model = std::is_same_v<ModelTag, model::Sphere> ||
                                      std::is_same_v<ModelTag, model::Axis> ||
                                      std::is_same_v<ModelTag, model::Full>;

/// The distortion part of g_k = J_k' n_k (header comment): entry p is R n' E_p u, in the layout
/// of models/tags.hpp. `u`: unit field direction, `n` = A^-T u (both sensor frame, unitless);
/// `field`: R, in the data's unit.
template <typename ModelTag, typename Scalar, int Dim>
Eigen::Matrix<Scalar, ModelTag::template parameters<Dim> - Dim, 1> crlb_distortion_gradient(
    const Eigen::Matrix<Scalar, Dim, 1>& u, const Eigen::Matrix<Scalar, Dim, 1>& n, Scalar field) {
  Eigen::Matrix<Scalar, ModelTag::template parameters<Dim> - Dim, 1> g;
  if constexpr (std::is_same_v<ModelTag, model::Sphere>) {
    g(0) = field * u.dot(n);  // E_s = I
  } else {
    g.template head<Dim>() = field * u.cwiseProduct(n);  // E_ii = e_i e_i'
    if constexpr (std::is_same_v<ModelTag, model::Full>) {
      int p = Dim;  // E_ij = e_i e_j' + e_j e_i', i < j row by row
      for (int i = 0; i < Dim; ++i)
        for (int j = i + 1; j < Dim; ++j) g(p++) = field * (u(j) * n(i) + u(i) * n(j));
    }
  }
  return g;
}

}  // namespace detail

/// The bound: covariance of theta in the layout of models/tags.hpp (Sphere [b; s], Axis
/// [b; diag(A)], Full [b; diag(A); upper off-diagonal of A]); the data's unit squared for b,
/// unitless squared for the distortion. Meaningful only when `status` is Ok (Degenerate: the
/// information is singular).
template <typename Scalar, int Dim, typename Model = model::Axis>
struct CrlbResult {
  static_assert(detail::is_crlb_model<Model>,
                "magcal: Model must be model::Sphere, model::Axis or model::Full");
  static constexpr int Params = Model::template parameters<Dim>;
  static constexpr int DistortionParams = Params - Dim;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using DistortionVector = Eigen::Matrix<Scalar, DistortionParams, 1>;
  using ParamMatrix = Eigen::Matrix<Scalar, Params, Params>;

  Status status = Status::TooFewSamples;
  ParamMatrix covariance = ParamMatrix::Zero();
  ParamMatrix information = ParamMatrix::Zero();
  std::int64_t samples = 0;

  bool ok() const noexcept { return status == Status::Ok; }
  /// Standard deviation bound per hard-iron axis (sensor frame, data's unit).
  Vector hard_iron_sd() const { return covariance.diagonal().template head<Dim>().cwiseSqrt(); }
  /// Standard deviation bound per diagonal entry of A, the scale factors (unitless). For Sphere,
  /// whose diagonal is s 1, every entry is the bound on the common scale s.
  Vector scale_sd() const {
    if constexpr (std::is_same_v<Model, model::Sphere>) {
      return Vector::Constant(std::sqrt(covariance(Dim, Dim)));
    } else {
      return covariance.diagonal().template segment<Dim>(Dim).cwiseSqrt();
    }
  }
  /// Standard deviation bound per distortion parameter, every entry of theta after b (unitless):
  /// [s] for Sphere, diag(A) for Axis, [diag(A); upper off-diagonal of A] for Full.
  DistortionVector distortion_sd() const {
    return covariance.diagonal().template tail<DistortionParams>().cwiseSqrt();
  }
  /// Bound on the mean squared error summed over axes: trace of the b block (data's unit
  /// squared), and of the covariance of diag(A) (unitless; for Sphere Dim var(s), since every
  /// diagonal entry of A is s).
  Scalar hard_iron_trace() const { return covariance.diagonal().template head<Dim>().sum(); }
  Scalar scale_trace() const {
    if constexpr (std::is_same_v<Model, model::Sphere>) {
      return Scalar(Dim) * covariance(Dim, Dim);
    } else {
      return covariance.diagonal().template segment<Dim>(Dim).sum();
    }
  }
};

/// Accumulates the Fisher information of theta (the parameters of `Model_`, layout of
/// models/tags.hpp), sample by sample, for a known truth. Fixed-size; `add()` does not allocate.
template <typename Scalar_, int Dim_, typename Model_ = model::Axis>
class CramerRao {
  static_assert(Dim_ == 2 || Dim_ == 3, "magcal: Dim must be 2 or 3");
  static_assert(std::is_floating_point<Scalar_>::value, "magcal: Scalar must be floating point");
  static_assert(detail::is_crlb_model<Model_>,
                "magcal: Model must be model::Sphere, model::Axis or model::Full");

 public:
  using Model = Model_;
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  static constexpr int Params = Model::template parameters<Dim>;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;
  using ParamVector = Eigen::Matrix<Scalar, Params, 1>;
  using ParamMatrix = Eigen::Matrix<Scalar, Params, Params>;
  using Result = CrlbResult<Scalar, Dim, Model>;

  /// `truth`: the true calibration (its distortion A = W^-1 enters); `field_strength` R and
  /// `noise_sigma` (standard deviation per axis) in the data's unit, both > 0. For model::Full the
  /// truth's A must be symmetric: max |A - A'| <= sqrt(epsilon) max |A| (3.5e-4 in float, 1.5e-8
  /// in double) is checked. For Axis and Sphere any A is accepted (what the model does not
  /// parametrise is taken as known, see the header comment).
  CramerRao(const Calibration<Scalar, Dim>& truth, Scalar field_strength, Scalar noise_sigma)
      : a_inv_t_(truth.correction().transpose()),
        field_(field_strength),
        inv_sigma2_(Scalar(1) / (noise_sigma * noise_sigma)) {
    MAGCAL_ENSURE(field_strength > Scalar(0) && noise_sigma > Scalar(0),
                  "CramerRao needs a positive field strength and noise");
    if constexpr (std::is_same_v<Model, model::Full>) {
      const Matrix a = truth.distortion();
      MAGCAL_ENSURE((a - a.transpose()).cwiseAbs().maxCoeff() <=
                        std::sqrt(std::numeric_limits<Scalar>::epsilon()) *
                            a.cwiseAbs().maxCoeff(),
                    "CramerRao<..., model::Full> needs a symmetric distortion A = W^-1");
    }
  }

  /// Adds the information of one sample whose true field direction (sensor frame, before the
  /// distortion; unitless) is `direction` (normalised here; must be non-zero).
  void add(const Vector& direction) {
    const Vector u = direction.normalized();
    const Vector n = a_inv_t_ * u;  // normal of the ellipsoid at the sample
    ParamVector g;
    g.template head<Dim>() = n;
    g.template tail<Params - Dim>() = detail::crlb_distortion_gradient<Model>(u, n, field_);
    info_.noalias() += (inv_sigma2_ / n.squaredNorm()) * (g * g.transpose());
    ++samples_;
  }

  /// Adds every column of `directions` (one direction per column).
  template <typename Derived>
  void add_all(const Eigen::MatrixBase<Derived>& directions) {
    for (Eigen::Index k = 0; k < directions.cols(); ++k)
      add(directions.col(k).template cast<Scalar>());
  }

  /// Information from another accumulator over the same truth (samples are independent).
  void merge(const CramerRao& other) {
    info_ += other.info_;
    samples_ += other.samples_;
  }
  void reset() {
    info_.setZero();
    samples_ = 0;
  }

  const ParamMatrix& information() const { return info_; }
  std::int64_t samples() const { return samples_; }

  /// Inverts the information. Degenerate if it is singular to working precision (an axis the
  /// directions never excite, or for Full a planar set of directions; the smallest LDLT pivot of
  /// the unit-diagonal information below Params sqrt(N) epsilon of the largest), TooFewSamples
  /// with fewer samples than parameters.
  Result bound() const {
    Result out;
    out.information = info_;
    out.samples = samples_;
    if (samples_ < Params) {
      out.status = Status::TooFewSamples;
      return out;
    }
    // Scale to unit diagonal before factoring: b and the distortion have very different units.
    const ParamVector d = info_.diagonal();
    if (!d.allFinite() || !(d.minCoeff() > Scalar(0))) {
      out.status = Status::Degenerate;
      return out;
    }
    const ParamVector dinv = d.cwiseSqrt().cwiseInverse();
    const ParamMatrix scaled = dinv.asDiagonal() * info_ * dinv.asDiagonal();
    const detail::SmallLdlt<Scalar> ldlt(scaled);
    const ParamVector pivots = ldlt.template vectorD<Params>();
    // Singular to working precision: the information is a sum of N rounded rank-one terms, whose
    // rounding grows like sqrt(N) eps for varied directions, so a pivot below Params sqrt(N) eps
    // of the largest is not resolved. Measured on exactly singular sets (Full: directions on a
    // tilted great or small circle; Axis: a cone about z), N = 100 .. 100000, 300 sets each: the
    // spurious pivots stayed below 0.6 sqrt(N) eps in double, 8.4 in float (Axis, N = 100000,
    // above its threshold of 6); with the threshold Params eps alone, 2.5 % (Full) and 11 % (Axis)
    // of the sets came out Ok in double at N = 20000. Not a proof: many repeats of a handful of
    // directions round more coherently (up to N eps). In float the test also refuses near-singular
    // sets whose bound float cannot resolve (a 45-degree cap from a few hundred samples on, where
    // float and double bounds differ by 8 % at N = 300 and 120 % at N = 20000).
    const Scalar resolvable = Scalar(Params) * std::numeric_limits<Scalar>::epsilon() *
                              std::sqrt(static_cast<Scalar>(samples_));
    if (ldlt.info() != Eigen::Success || !(pivots.minCoeff() > resolvable * pivots.maxCoeff())) {
      out.status = Status::Degenerate;
      return out;
    }
    const ParamMatrix inv = ldlt.solve(ParamMatrix::Identity());
    out.covariance = dinv.asDiagonal() * inv * dinv.asDiagonal();
    out.covariance = Scalar(0.5) * (out.covariance + out.covariance.transpose()).eval();
    out.status = out.covariance.allFinite() ? Status::Ok : Status::NumericalFailure;
    return out;
  }

 private:
  Matrix a_inv_t_;  // A^-T = W'
  Scalar field_;
  Scalar inv_sigma2_;
  ParamMatrix info_ = ParamMatrix::Zero();
  std::int64_t samples_ = 0;
};

/// The bound for a set of true directions (one unit vector per column, sensor frame): the axis
/// model by default, crlb<model::Full>(truth, ...) or crlb<model::Sphere>(truth, ...) for another.
template <typename Model = model::Axis, typename Scalar, int Dim, typename Derived>
CrlbResult<Scalar, Dim, Model> crlb(const Calibration<Scalar, Dim>& truth, Scalar field_strength,
                                    Scalar noise_sigma,
                                    const Eigen::MatrixBase<Derived>& directions) {
  CramerRao<Scalar, Dim, Model> acc(truth, field_strength, noise_sigma);
  acc.add_all(directions);
  return acc.bound();
}

using CramerRao2f = CramerRao<float, 2>;
using CramerRao2d = CramerRao<double, 2>;
using CramerRao3f = CramerRao<float, 3>;
using CramerRao3d = CramerRao<double, 3>;

}  // namespace magcal
