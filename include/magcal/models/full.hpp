// magcal: the full model: hard iron b and a symmetric positive definite distortion A (soft
// iron, scale factors and non-orthogonality); W = A^-1 is symmetric.
//
// Why symmetric: any A factors as A = Q S (polar decomposition, Q a rotation, S symmetric
// positive definite), and the readings' magnitudes |A^-1 (h - b)| do not change if Q is
// replaced by another rotation; magnetometer data alone therefore determine S and b but not Q.
// The rotation between the magnetometer's axes and the body's needs another sensor (the
// accelerometer, through the dip angle). magcal returns W = S^-1.
//
// First step: the general quadric x' M x - 2 v' x - j = 0 through the centred (and, in the
// batch fit, scaled) readings x, normalised by tr(M) = Dim: with M = I - N, N symmetric and
// traceless, the quadric reads
//     3-D: |x|^2 = [x^2+y^2-2z^2, x^2-2y^2+z^2, 2xy, 2xz, 2yz, 2x, 2y, 2z, 1] . theta,
//          N = [[t1+t2, t3, t4], [t3, t1-2t2, t5], [t4, t5, t2-2t1]], v = t6..t8, j = t9;
//     2-D: |x|^2 = [x^2-y^2, 2xy, 2x, 2y, 1] . theta,
//          N = [[t1, t2], [t2, -t1]], v = t3..t4, j = t5,
// linear least squares with the target |x|^2, as eq. 14 of Gebre-Egziabher et al. is with the
// target x_1^2. The trace normalisation does not depend on the orientation of the axes, never
// vanishes for an ellipsoid (M positive definite has a positive trace) and makes the problem
// invariant under translation and scaling of x, so the batch fit may centre and scale.
// Basis of the accumulator: z(x) = [x_1^2 .. x_D^2, x_i x_j (i < j), x_1 .. x_D, 1].
// Step two: M must be positive definite (else NotAnEllipsoid); b = M^-1 v; k = j + v'b > 0;
// on the locus (x - b)' (M / k) (x - b) = 1, so W = R (M / k)^(1/2) (the symmetric square
// root); with R unknown, det W = 1 fixes R.
#pragma once

#include "magcal/detail/linear_model.hpp"
#include "magcal/detail/moments.hpp"
#include "magcal/detail/roots.hpp"
#include "magcal/models/tags.hpp"

namespace magcal::detail {

template <typename Scalar_, int Dim_>
struct Algebra<model::Full, Scalar_, Dim_> {
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  static constexpr int K = model::Full::basis<Dim>;
  static constexpr int P = model::Full::first_step<Dim>;
  static constexpr int C = P + 1;
  static constexpr int kOff = Dim;                    ///< first x_i x_j (i < j) in z
  static constexpr int kLinear = Dim * (Dim + 1) / 2; ///< x_1 in z
  static constexpr int kConstant = K - 1;
  static constexpr int kTraceless = Dim - 1;          ///< traceless diagonal regressors
  static constexpr int kV = kTraceless + Dim * (Dim - 1) / 2;  ///< v_1 in theta
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;
  using BasisVector = Eigen::Matrix<Scalar, K, 1>;
  using Theta = Eigen::Matrix<Scalar, P, 1>;

  static constexpr std::array<Term, Dim == 3 ? 16 : 8> make_terms() {
    std::array<Term, Dim == 3 ? 16 : 8> t{};
    int k = 0;
    if constexpr (Dim == 3) {
      t[k++] = Term{0, 0, 1};  // x^2 + y^2 - 2 z^2
      t[k++] = Term{0, 1, 1};
      t[k++] = Term{0, 2, -2};
      t[k++] = Term{1, 0, 1};  // x^2 - 2 y^2 + z^2
      t[k++] = Term{1, 1, -2};
      t[k++] = Term{1, 2, 1};
    } else {
      t[k++] = Term{0, 0, 1};  // x^2 - y^2
      t[k++] = Term{0, 1, -1};
    }
    int row = kTraceless;
    for (int m = 0; m < Dim * (Dim - 1) / 2; ++m) t[k++] = Term{row++, kOff + m, 2};  // 2 x_i x_j
    for (int i = 0; i < Dim; ++i) t[k++] = Term{row++, kLinear + i, 2};             // 2 x_i
    t[k++] = Term{row++, kConstant, 1};                                              // 1
    for (int i = 0; i < Dim; ++i) t[k++] = Term{row, i, 1};                          // |x|^2
    return mark_rows(t);
  }
  static constexpr auto terms = make_terms();

  static BasisVector basis(const Vector& x) {
    BasisVector z;
    z.template head<Dim>() = x.cwiseAbs2();
    int m = kOff;
    for (int i = 0; i < Dim; ++i)
      for (int j = i + 1; j < Dim; ++j) z(m++) = x(i) * x(j);
    z.template segment<Dim>(kLinear) = x;
    z(kConstant) = Scalar(1);
    return z;
  }

  /// The basis as polynomials in x (the accumulator's moment layout, detail/moments.hpp).
  static constexpr std::array<BasisTerm, K> make_basis_terms() {
    std::array<BasisTerm, K> t{};
    for (int i = 0; i < Dim; ++i) t[std::size_t(i)] = monomial_term(i, i);
    int m = kOff;
    for (int i = 0; i < Dim; ++i)
      for (int j = i + 1; j < Dim; ++j) t[std::size_t(m++)] = monomial_term(i, j);
    for (int i = 0; i < Dim; ++i) t[std::size_t(kLinear + i)] = monomial_term(i);
    t[std::size_t(kConstant)] = monomial_term();
    return t;
  }
  static constexpr std::array<BasisTerm, K> basis_terms = make_basis_terms();

  /// z(x + d) = S z(x): (x_i + d_i)(x_j + d_j) = x_i x_j + d_j x_i + d_i x_j + d_i d_j.
  static Eigen::Matrix<Scalar, K, K> shift(const Vector& d) {
    Eigen::Matrix<Scalar, K, K> s = Eigen::Matrix<Scalar, K, K>::Identity();
    for (int i = 0; i < Dim; ++i) {
      s(i, kLinear + i) = Scalar(2) * d(i);
      s(i, kConstant) = d(i) * d(i);
      s(kLinear + i, kConstant) = d(i);
    }
    int m = kOff;
    for (int i = 0; i < Dim; ++i)
      for (int j = i + 1; j < Dim; ++j, ++m) {
        s(m, kLinear + i) = d(j);
        s(m, kLinear + j) = d(i);
        s(m, kConstant) = d(i) * d(j);
      }
    return s;
  }

  struct Solution {
    Vector b;
    Matrix w;  ///< symmetric positive definite correction W
  };

  /// N (symmetric, traceless) of theta.
  static Matrix traceless(const Theta& t) {
    Matrix n;
    if constexpr (Dim == 3) {
      n(0, 0) = t(0) + t(1);
      n(1, 1) = t(0) - Scalar(2) * t(1);
      n(2, 2) = t(1) - Scalar(2) * t(0);
    } else {
      n(0, 0) = t(0);
      n(1, 1) = -t(0);
    }
    int m = kTraceless;
    for (int i = 0; i < Dim; ++i)
      for (int j = i + 1; j < Dim; ++j) n(i, j) = n(j, i) = t(m++);
    return n;
  }

  template <typename Result>
  static bool extract(const Theta& theta, Scalar& field, Solution& sol, Result& r) {
    using R = Reason<Scalar>;
    const Matrix m = Matrix::Identity() - traceless(theta);
    const Vector v = theta.template segment<Dim>(kV);
    const Scalar j = theta(P - 1);
    Eigen::SelfAdjointEigenSolver<Matrix> es(m);
    if (es.info() != Eigen::Success) {
      r.set(Status::NumericalFailure, R::make(ReasonCode::StepTwoNotFinite));
      return false;
    }
    const Vector lambda = es.eigenvalues();  // ascending
    if (!(lambda(0) > Scalar(0)) || !lambda.allFinite()) {
      r.set(Status::NotAnEllipsoid,
            R::make(ReasonCode::QuadricIndefinite).values(lambda(0), lambda(Dim - 1)));
      return false;
    }
    const Matrix& q = es.eigenvectors();
    sol.b = q * (q.transpose() * v).cwiseQuotient(lambda);  // M^-1 v
    const Scalar k = j + v.dot(sol.b);                       // (x-b)' M (x-b) = k
    if (!(k > Scalar(0)) || !std::isfinite(k)) {
      r.set(Status::NotAnEllipsoid, R::make(ReasonCode::QuadricEmpty).values(k));
      return false;
    }
    Vector root = (lambda / k).cwiseSqrt();  // eigenvalues of (M / k)^(1/2)
    if (field > Scalar(0)) {
      root *= field;
    } else {
      const Scalar g = detail::positive_root<Dim>(root.prod());  // det W = 1
      root /= g;
      field = Scalar(1) / g;
    }
    sol.w = q * root.asDiagonal() * q.transpose();
    sol.w = Scalar(0.5) * (sol.w + sol.w.transpose()).eval();
    if (!sol.w.allFinite() || !sol.b.allFinite() || !std::isfinite(field)) {
      r.set(Status::NumericalFailure, R::make(ReasonCode::StepTwoNotFinite));
      return false;
    }
    return true;
  }

  static Calibration<Scalar, Dim> calibration(const Solution& s) {
    return Calibration<Scalar, Dim>(s.b, s.w, Model::Full);
  }

  /// theta in the data's unit about the sensor origin: M = c W'W with c = Dim / tr(W'W),
  /// v = M b, j = c R^2 - b' M b.
  static Theta first_step_states(const Solution& s, Scalar field) {
    const Matrix ww = s.w.transpose() * s.w;
    const Scalar c = Scalar(Dim) / ww.trace();
    const Matrix m = c * ww;
    const Matrix n = Matrix::Identity() - m;
    Theta t;
    if constexpr (Dim == 3) {
      t(1) = (n(0, 0) - n(1, 1)) / Scalar(3);
      t(0) = n(0, 0) - t(1);
    } else {
      t(0) = n(0, 0);
    }
    int k = kTraceless;
    for (int i = 0; i < Dim; ++i)
      for (int j = i + 1; j < Dim; ++j) t(k++) = n(i, j);
    const Vector v = m * s.b;
    t.template segment<Dim>(kV) = v;
    t(P - 1) = c * field * field - s.b.dot(v);
    return t;
  }

  /// e = (x-b)' M (x-b) - k = c (|m|^2 - R^2), c = Dim / tr(W'W).
  static Scalar residual_denominator(const Solution& s, Scalar field) {
    return Scalar(2) * field * Scalar(Dim) / (s.w.transpose() * s.w).trace();
  }

  /// h -> |W (h - b)|^2 for the calibration `c`.
  static auto corrected_norm2(const Calibration<Scalar, Dim>& c) {
    return [w = c.correction(), b = c.hard_iron()](const auto& h) {
      return (w * (h - b)).squaredNorm();
    };
  }
};

}  // namespace magcal::detail
