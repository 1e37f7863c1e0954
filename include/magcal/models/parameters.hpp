// magcal (internal): the parameter vector theta of each model (layout of models/tags.hpp) and
// the distortion A it stands for. Every distortion parameter moves A by a fixed symmetric matrix
// E_p (Sphere: E_s = I; Axis: E_ii = e_i e_i'; Full: those and E_ij = e_i e_j' + e_j e_i', i < j
// row by row), so A = sum_p theta_p E_p and x' E_p y is the bilinear form the Jacobians need.
#pragma once

#include "magcal/models/tags.hpp"

#include <Eigen/Core>

#include <type_traits>

namespace magcal::detail {

template <typename Model, typename Scalar, int Dim>
struct Parameters {
  static constexpr int P = Model::template parameters<Dim>;
  static constexpr int Q = P - Dim;  // distortion parameters
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;
  using Theta = Eigen::Matrix<Scalar, P, 1>;
  using Forms = Eigen::Matrix<Scalar, Q, 1>;

  /// x' E_p y for every distortion parameter p.
  static Forms forms(const Vector& x, const Vector& y) noexcept {
    Forms f;
    forms_into(x, y, f);
    return f;
  }

  /// The same for any indexable x, y and f: Eigen vectors, or arrays of SIMD lanes (one
  /// sample per lane, refine.hpp).
  template <typename V, typename F>
  static void forms_into(const V& x, const V& y, F& f) noexcept {
    if constexpr (std::is_same_v<Model, model::Sphere>) {
      std::decay_t<decltype(f[0])> d = x[0] * y[0];
      for (int i = 1; i < Dim; ++i) d += x[i] * y[i];
      f[0] = d;
    } else {
      for (int i = 0; i < Dim; ++i) f[i] = x[i] * y[i];
      if constexpr (std::is_same_v<Model, model::Full>) {
        int p = Dim;
        for (int i = 0; i < Dim; ++i)
          for (int j = i + 1; j < Dim; ++j) f[p++] = x[i] * y[j] + x[j] * y[i];
      }
    }
  }

  /// A = sum_p theta_p E_p (the distortion tail of theta).
  static Matrix distortion(const Theta& theta) noexcept {
    Matrix a = Matrix::Zero();
    if constexpr (std::is_same_v<Model, model::Sphere>) {
      a.diagonal().setConstant(theta(Dim));
    } else {
      a.diagonal() = theta.template segment<Dim>(Dim);
      if constexpr (std::is_same_v<Model, model::Full>) {
        int p = 2 * Dim;
        for (int i = 0; i < Dim; ++i)
          for (int j = i + 1; j < Dim; ++j) a(i, j) = a(j, i) = theta(p++);
      }
    }
    return a;
  }

  /// The parameters of the model nearest to a distortion `a` (the model's projection: the mean
  /// of the diagonal for Sphere, the diagonal for Axis, the symmetric part for Full).
  static Forms distortion_parameters(const Matrix& a) noexcept {
    Forms f;
    if constexpr (std::is_same_v<Model, model::Sphere>) {
      f(0) = a.diagonal().mean();
    } else {
      f.template head<Dim>() = a.diagonal();
      if constexpr (std::is_same_v<Model, model::Full>) {
        int p = Dim;
        for (int i = 0; i < Dim; ++i)
          for (int j = i + 1; j < Dim; ++j) f(p++) = Scalar(0.5) * (a(i, j) + a(j, i));
      }
    }
    return f;
  }

  static Theta theta(const Vector& b, const Matrix& a) noexcept {
    Theta t;
    t.template head<Dim>() = b;
    t.template tail<Q>() = distortion_parameters(a);
    return t;
  }

  /// E_p as a matrix (p counts distortion parameters from 0).
  static Matrix direction(int p) noexcept {
    Theta t = Theta::Zero();
    t(Dim + p) = Scalar(1);
    return distortion(t);
  }
};

}  // namespace magcal::detail
