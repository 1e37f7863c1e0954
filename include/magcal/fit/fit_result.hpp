// magcal: what an estimator returns.
#pragma once

#include "magcal/core/calibration.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/refine_summary.hpp"
#include "magcal/core/status.hpp"
#include "magcal/models/parameters.hpp"
#include "magcal/models/tags.hpp"

#include <Eigen/Core>

#include <array>
#include <cstdint>

namespace magcal {

/// Result of a calibration fit of `Model` (model::Axis, the paper's, by default). The numbers
/// are meaningful only when `ok()`; otherwise `status` says why, `why()` carries the reason
/// code with its numbers, and `reason()` explains it in words (the unexcited axis, the sample
/// count). Holds no heap memory, so solving never allocates.
template <typename Scalar, int Dim, typename Model = model::Axis>
struct FitResult {
  static constexpr int FirstStepSize = Model::template first_step<Dim>;
  static constexpr int Parameters = Model::template parameters<Dim>;
  /// States of the linear first step, in the data's unit about the sensor origin. Axis model:
  /// Gebre-Egziabher et al., eq. 14 (3-D: [b_x, k_y, k_y b_y, k_z, k_z b_z, k_0] with
  /// k_i = a_x^2 / a_i^2 and k_0 = a_x^2 R^2 - b_x^2 - k_y b_y^2 - k_z b_z^2; 2-D: [b_x, k_y,
  /// k_y b_y, k_0]). Sphere and full models: see models/sphere.hpp and models/full.hpp.
  using FirstStep = Eigen::Matrix<Scalar, FirstStepSize, 1>;
  /// Covariance of the calibration's parameters, laid out as in models/tags.hpp.
  using Covariance = Eigen::Matrix<Scalar, Parameters, Parameters>;

  Status status = Status::TooFewSamples;
  Calibration<Scalar, Dim> calibration;  ///< the estimate (identity unless ok())
  /// Reference field strength R of the calibrated data (data's unit): the one given, or, when
  /// none was given, the one implied by fixing det(W) = 1 (then `field_estimated` is true).
  Scalar field_strength = Scalar(0);
  bool field_estimated = false;
  std::int64_t samples = 0;  ///< samples used (finite, non-zero weight)
  std::int64_t rejected = 0; ///< samples refused as non-finite (streaming) or skipped
  /// RMS and max of |W (h - b)| - R over the samples (data's unit). The batch fit computes them
  /// exactly; the streaming solve knows only the sum of squared algebraic residuals and reports
  /// the first-order RMS (|m|^2 - R^2) / (2R), with `residual_max_known` false.
  Scalar residual_rms = Scalar(0);
  Scalar residual_max = Scalar(0);
  bool residual_max_known = false;
  /// Spread of the samples along their weakest principal direction over that along their
  /// strongest (sqrt of the eigenvalue ratio of the sample covariance): 0 for planar (3-D) or
  /// colinear data, about 1 for a full sphere or circle.
  Scalar coverage = Scalar(0);
  FirstStep first_step = FirstStep::Zero();
  /// Covariance of the parameters [b; distortion A] (layout of models/tags.hpp; the data's unit
  /// for b, unitless for A), when an estimator computes one (`covariance_known`): the
  /// refinement does (refine.hpp: the inverse information at the solution, scaled by the
  /// residuals' variance); the linear two-step does not (zero and false there). With the field
  /// strength estimated, the covariance is of the parameters normalised to det(A) = 1.
  Covariance covariance = Covariance::Zero();
  bool covariance_known = false;
  /// The samples' part of `covariance` alone (the inverse of their information, scaled as
  /// `covariance` is: the Cramer-Rao part), when the refinement has a prior
  /// (refinement.prior) and that information is resolvable (`data_covariance_known`); equal
  /// to `covariance` without a prior.
  Covariance data_covariance = Covariance::Zero();
  bool data_covariance_known = false;
  /// What the maximum-likelihood refinement did (refinement.refined is false for a plain fit).
  RefineSummary<Scalar> refinement;

  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;
  /// 1-sigma of the hard iron per axis (data's unit), from `covariance`; zero when unknown.
  Vector hard_iron_sigma() const noexcept {
    return covariance.diagonal().template head<Dim>().cwiseMax(Scalar(0)).cwiseSqrt();
  }
  /// 1-sigma of each entry of the correction W = A^-1 (unitless), from `covariance` to first
  /// order (dW = -W dA W); zero when unknown.
  Matrix correction_sigma() const noexcept {
    using Par = detail::Parameters<Model, Scalar, Dim>;
    constexpr int Q = Par::Q;
    const Matrix& w = calibration.correction();
    Eigen::Matrix<Scalar, Dim * Dim, Q> jac;
    for (int p = 0; p < Q; ++p) {
      const Matrix d = -(w * Par::direction(p) * w);
      jac.col(p) = Eigen::Map<const Eigen::Matrix<Scalar, Dim * Dim, 1>>(d.data());
    }
    const Eigen::Matrix<Scalar, Q, Q> c = covariance.template bottomRightCorner<Q, Q>();
    Eigen::Matrix<Scalar, Dim * Dim, 1> var = (jac * c * jac.transpose()).diagonal();
    Matrix out;
    Eigen::Map<Eigen::Matrix<Scalar, Dim * Dim, 1>>(out.data()) = var.cwiseMax(Scalar(0)).cwiseSqrt();
    return out;
  }

  bool ok() const noexcept { return status == Status::Ok; }
  /// The reason code and its numbers.
  const Reason<Scalar>& why() const noexcept { return why_; }
  /// The reason in words, written on the first call into the result's own buffer (so the
  /// algebra never formats text). Not safe to call concurrently on one result object.
  const char* reason() const noexcept {
    if (!rendered_) {
      render_reason(why_, Dim, Model::kind, text_.data(), text_.size());
      rendered_ = true;
    }
    return text_.data();
  }

  /// Sets the status and its reason (Ok with ReasonCode::Ok on success). Used by estimators.
  void set(Status s, const Reason<Scalar>& why) noexcept {
    status = s;
    why_ = why;
    rendered_ = false;
  }

 private:
  Reason<Scalar> why_{};
  mutable std::array<char, 224> text_{};
  mutable bool rendered_ = false;
};

}  // namespace magcal
