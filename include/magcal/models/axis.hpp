// magcal: the axis-aligned model of Gebre-Egziabher, Elkaim, Powell & Parkinson: hard iron b and
// one scale factor per axis, A = diag(a), a = 1 + sf.
//
// Reference: D. Gebre-Egziabher, G. H. Elkaim, J. D. Powell, B. W. Parkinson, "A non-linear,
// two-step estimation algorithm for calibrating solid-state strapdown magnetometers" (see
// docs/references.md for the version used). Equation numbers below are that paper's.
//
// First step (eq. 14), in coordinates x centred (and, in the batch fit, scaled):
//     x_1^2 = [2 x_1, -x_2^2, 2 x_2, (-x_3^2, 2 x_3,) 1] . theta,
//     theta = [b_1, k_2, k_2 b_2, (k_3, k_3 b_3,) k_0],  k_i = a_1^2 / a_i^2,
//     k_0 = a_1^2 R^2 - b_1^2 - sum_i k_i b_i^2;
// the normalisation is that of the paper: the coefficient of x_1^2 is 1.
// Basis of the accumulator: z(x) = [x_1^2 .. x_D^2, x_1 .. x_D, 1].
// Step two (eq. 15-18): b_1 = theta_1, b_i = (k_i b_i) / k_i, a_1^2 R^2 = k_0 + b_1^2 +
// sum k_i b_i^2, a_i = a_1 / sqrt(k_i); with R unknown, prod a_i = 1 (det W = 1) fixes a_1.
#pragma once

#include "magcal/detail/linear_model.hpp"
#include "magcal/detail/moments.hpp"
#include "magcal/detail/roots.hpp"
#include "magcal/models/tags.hpp"

namespace magcal::detail {

template <typename Scalar_, int Dim_>
struct Algebra<model::Axis, Scalar_, Dim_> {
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  static constexpr int K = model::Axis::basis<Dim>;
  static constexpr int P = model::Axis::first_step<Dim>;
  static constexpr int C = P + 1;
  static constexpr int kLinear = Dim;
  static constexpr int kConstant = 2 * Dim;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using BasisVector = Eigen::Matrix<Scalar, K, 1>;
  using Theta = Eigen::Matrix<Scalar, P, 1>;

  /// v = [2x_1, -x_2^2, 2x_2, (-x_3^2, 2x_3,) 1 | x_1^2] as a map of z (eq. 14).
  static constexpr std::array<Term, C> make_terms() {
    std::array<Term, C> t{};
    int k = 0;
    t[k++] = Term{0, Dim, 2};                 // 2 x_1
    for (int i = 1; i < Dim; ++i) {
      t[k++] = Term{2 * i - 1, i, -1};        // -x_i^2
      t[k++] = Term{2 * i, Dim + i, 2};       // 2 x_i
    }
    t[k++] = Term{2 * Dim - 1, 2 * Dim, 1};   // 1
    t[k++] = Term{2 * Dim, 0, 1};             // target x_1^2
    return mark_rows(t);
  }
  static constexpr std::array<Term, C> terms = make_terms();

  static BasisVector basis(const Vector& x) {
    BasisVector z;
    z.template head<Dim>() = x.cwiseAbs2();
    z.template segment<Dim>(Dim) = x;
    z(2 * Dim) = Scalar(1);
    return z;
  }

  /// The basis as polynomials in x (the accumulator's moment layout, detail/moments.hpp).
  static constexpr std::array<BasisTerm, K> make_basis_terms() {
    std::array<BasisTerm, K> t{};
    for (int i = 0; i < Dim; ++i) {
      t[std::size_t(i)] = monomial_term(i, i);
      t[std::size_t(Dim + i)] = monomial_term(i);
    }
    t[std::size_t(2 * Dim)] = monomial_term();
    return t;
  }
  static constexpr std::array<BasisTerm, K> basis_terms = make_basis_terms();

  /// z(x + d) = S z(x).
  static Eigen::Matrix<Scalar, K, K> shift(const Vector& d) {
    Eigen::Matrix<Scalar, K, K> s = Eigen::Matrix<Scalar, K, K>::Identity();
    for (int i = 0; i < Dim; ++i) {
      s(i, Dim + i) = Scalar(2) * d(i);
      s(i, 2 * Dim) = d(i) * d(i);
      s(Dim + i, 2 * Dim) = d(i);
    }
    return s;
  }

  /// The parameters of step two: hard iron b and scale factors a (diagonal of A).
  struct Solution {
    Vector b;
    Vector a;
  };

  /// Step two (eq. 15-18) in the fit's coordinates. `field` > 0 is R in those coordinates;
  /// field <= 0 means unknown, and det(diag(a))^-1 = 1 fixes the scale (then `field` is set to
  /// the implied R). Returns false, with `r` set, when theta is not an ellipsoid (ellipse).
  template <typename Result>
  static bool extract(const Theta& theta, Scalar& field, Solution& sol, Result& r) {
    using R = Reason<Scalar>;
    Vector& b = sol.b;
    Vector& a = sol.a;
    Vector k;  // k_i = a_1^2 / a_i^2 (k_1 = 1)
    k(0) = Scalar(1);
    b(0) = theta(0);  // eq. 15: b_x is a state
    for (int i = 1; i < Dim; ++i) {
      k(i) = theta(2 * i - 1);
      if (!(k(i) > Scalar(0))) {
        r.set(Status::NotAnEllipsoid,
              R::make(ReasonCode::AxisRatioNotPositive).on_axis(i).values(k(i)));
        return false;
      }
      b(i) = theta(2 * i) / k(i);  // eq. 16
    }
    // a_1^2 R^2 = k_0 + b_1^2 + sum k_i b_i^2 (eq. 17)
    Scalar big_k = theta(2 * Dim - 1);
    for (int i = 0; i < Dim; ++i) big_k += k(i) * b(i) * b(i);
    if (!(big_k > Scalar(0)) || !std::isfinite(big_k)) {
      r.set(Status::NotAnEllipsoid, R::make(ReasonCode::AxisRadiusNotPositive).values(big_k));
      return false;
    }
    Scalar a1;
    if (field > Scalar(0)) {
      a1 = std::sqrt(big_k) / field;  // eq. 17-18 with R known
    } else {
      a1 = detail::positive_root<2 * Dim>(k.prod());  // prod a_i = 1
      field = std::sqrt(big_k) / a1;
    }
    for (int i = 0; i < Dim; ++i) a(i) = a1 / std::sqrt(k(i));  // eq. 18
    if (!a.allFinite() || !b.allFinite() || !(a.minCoeff() > Scalar(0))) {
      r.set(Status::NumericalFailure, R::make(ReasonCode::StepTwoNotFinite));
      return false;
    }
    return true;
  }

  static Calibration<Scalar, Dim> calibration(const Solution& s) {
    return Calibration<Scalar, Dim>::from_scale_factors(s.b, s.a);
  }

  /// First-step states (eq. 14) in the data's unit about the sensor origin.
  static Theta first_step_states(const Solution& s, Scalar field) {
    const Vector& b = s.b;
    const Vector& a = s.a;
    Theta x;
    x(0) = b(0);
    Scalar k0 = a(0) * a(0) * field * field - b(0) * b(0);
    for (int i = 1; i < Dim; ++i) {
      const Scalar k = a(0) * a(0) / (a(i) * a(i));
      x(2 * i - 1) = k;
      x(2 * i) = k * b(i);
      k0 -= k * b(i) * b(i);
    }
    x(2 * Dim - 1) = k0;
    return x;
  }

  /// The algebraic residual is e = a_1^2 (|m|^2 - R^2), m = W (h - b); |m| - R ~ e / this.
  static Scalar residual_denominator(const Solution& s, Scalar field) {
    return Scalar(2) * field * s.a(0) * s.a(0);
  }

  /// h -> |W (h - b)|^2 for the calibration `c` (a diagonal W).
  static auto corrected_norm2(const Calibration<Scalar, Dim>& c) {
    return [w = Vector(c.correction().diagonal()), b = c.hard_iron()](const auto& h) {
      return w.cwiseProduct(h - b).squaredNorm();
    };
  }
};

}  // namespace magcal::detail
