// magcal: the sphere model: hard iron b and one common scale s, A = s I (W = I / s). With the
// field strength estimated it is the offset-only calibration of many flight stacks.
//
// First step, in centred (and, in the batch fit, scaled) coordinates x: the locus |x - b| = r
// (r = s R) reads
//     |x|^2 = [2 x_1 .. 2 x_D, 1] . theta,   theta = [b; r^2 - |b|^2],
// linear least squares like eq. 14 of Gebre-Egziabher et al. with the target |x|^2.
// Basis of the accumulator: z(x) = [|x|^2, x_1 .. x_D, 1].
// Step two: b = theta_1..D, r^2 = theta_{D+1} + |b|^2 (> 0), s = r / R; with R unknown, s = 1
// (det W = 1) and R = r.
#pragma once

#include "magcal/detail/linear_model.hpp"
#include "magcal/detail/moments.hpp"
#include "magcal/models/tags.hpp"

namespace magcal::detail {

template <typename Scalar_, int Dim_>
struct Algebra<model::Sphere, Scalar_, Dim_> {
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  static constexpr int K = model::Sphere::basis<Dim>;
  static constexpr int P = model::Sphere::first_step<Dim>;
  static constexpr int C = P + 1;
  static constexpr int kLinear = 1;
  static constexpr int kConstant = Dim + 1;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using BasisVector = Eigen::Matrix<Scalar, K, 1>;
  using Theta = Eigen::Matrix<Scalar, P, 1>;

  /// v = [2 x_1 .. 2 x_D, 1 | |x|^2].
  static constexpr std::array<Term, C> make_terms() {
    std::array<Term, C> t{};
    for (int i = 0; i < Dim; ++i) t[i] = Term{i, 1 + i, 2};
    t[Dim] = Term{Dim, Dim + 1, 1};
    t[Dim + 1] = Term{Dim + 1, 0, 1};
    return mark_rows(t);
  }
  static constexpr std::array<Term, C> terms = make_terms();

  static BasisVector basis(const Vector& x) {
    BasisVector z;
    z(0) = x.squaredNorm();
    z.template segment<Dim>(1) = x;
    z(Dim + 1) = Scalar(1);
    return z;
  }

  /// The basis as polynomials in x (the accumulator's moment layout, detail/moments.hpp).
  static constexpr std::array<BasisTerm, K> make_basis_terms() {
    std::array<BasisTerm, K> t{};
    t[0] = squared_norm_term(Dim);
    for (int i = 0; i < Dim; ++i) t[std::size_t(1 + i)] = monomial_term(i);
    t[std::size_t(Dim + 1)] = monomial_term();
    return t;
  }
  static constexpr std::array<BasisTerm, K> basis_terms = make_basis_terms();

  /// z(x + d) = S z(x): |x + d|^2 = |x|^2 + 2 d'x + |d|^2.
  static Eigen::Matrix<Scalar, K, K> shift(const Vector& d) {
    Eigen::Matrix<Scalar, K, K> s = Eigen::Matrix<Scalar, K, K>::Identity();
    for (int i = 0; i < Dim; ++i) {
      s(0, 1 + i) = Scalar(2) * d(i);
      s(1 + i, Dim + 1) = d(i);
    }
    s(0, Dim + 1) = d.squaredNorm();
    return s;
  }

  struct Solution {
    Vector b;
    Scalar s = Scalar(1);  ///< the common scale, A = s I
  };

  template <typename Result>
  static bool extract(const Theta& theta, Scalar& field, Solution& sol, Result& r) {
    sol.b = theta.template head<Dim>();
    const Scalar r2 = theta(Dim) + sol.b.squaredNorm();
    if (!(r2 > Scalar(0)) || !std::isfinite(r2)) {
      r.set(Status::NotAnEllipsoid,
            Reason<Scalar>::make(ReasonCode::SphereRadiusNotPositive).values(r2));
      return false;
    }
    const Scalar radius = std::sqrt(r2);
    if (field > Scalar(0)) {
      sol.s = radius / field;
    } else {
      sol.s = Scalar(1);
      field = radius;
    }
    if (!sol.b.allFinite() || !std::isfinite(sol.s) || !(sol.s > Scalar(0))) {
      r.set(Status::NumericalFailure, Reason<Scalar>::make(ReasonCode::StepTwoNotFinite));
      return false;
    }
    return true;
  }

  static Calibration<Scalar, Dim> calibration(const Solution& s) {
    using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;
    return Calibration<Scalar, Dim>(s.b, Matrix(Matrix::Identity() / s.s), Model::Sphere);
  }

  /// [b; (s R)^2 - |b|^2] in the data's unit about the sensor origin.
  static Theta first_step_states(const Solution& s, Scalar field) {
    Theta x;
    x.template head<Dim>() = s.b;
    const Scalar radius = s.s * field;
    x(Dim) = radius * radius - s.b.squaredNorm();
    return x;
  }

  /// e = |x - b|^2 - r^2 = s^2 (|m|^2 - R^2).
  static Scalar residual_denominator(const Solution& s, Scalar field) {
    return Scalar(2) * field * s.s * s.s;
  }

  /// h -> |W (h - b)|^2 for the calibration `c` (a diagonal W).
  static auto corrected_norm2(const Calibration<Scalar, Dim>& c) {
    return [w = Vector(c.correction().diagonal()), b = c.hard_iron()](const auto& h) {
      return w.cwiseProduct(h - b).squaredNorm();
    };
  }
};

}  // namespace magcal::detail
