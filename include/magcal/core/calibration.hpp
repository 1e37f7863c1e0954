// magcal: the calibration model, h = A B + b + n, corrected as W (h - b) with W = A^-1.
#pragma once

#include <Eigen/Core>
#include <Eigen/LU>

#include <type_traits>

namespace magcal {

/// Which distortion model a calibration was fitted with.
enum class Model {
  /// Gebre-Egziabher et al.'s model: hard iron b and one scale factor per axis,
  /// A = diag(1 + sf); W is diagonal.
  AxisAligned,
  /// Hard iron b and one common scale, A = s I; W is a multiple of the identity.
  Sphere,
  /// Hard iron b and a symmetric positive definite A (soft iron, non-orthogonality); W is
  /// symmetric. The rotation part of a general A is not observable from magnetometer data alone.
  Full,
  /// A calibration rotated into another sensor's axes (alignment.hpp): W' = R W with R a
  /// rotation and W any of the above, so W' is in general not symmetric.
  Aligned,
};

constexpr const char* to_string(Model m) noexcept {
  switch (m) {
    case Model::AxisAligned: return "axis";
    case Model::Sphere: return "sphere";
    case Model::Full: return "full";
    case Model::Aligned: return "aligned";
  }
  return "unknown";
}

/// A magnetometer calibration: hard-iron offset b and correction matrix W.
///
/// Measurement model (sensor frame): h = A B + b + n, where B is the true field in the sensor
/// frame, A the distortion (scale factors; later soft iron and misalignment), b the hard iron,
/// n white noise. The correction is B_hat = W (h - b) with W = A^-1. W is held as a full Dim x Dim
/// matrix so that models beyond the axis-aligned one need no new type.
///
/// `Scalar` is float or double; `Dim` is 2 (a level two-axis pair, x forward and y right) or 3.
template <typename Scalar_, int Dim_>
class Calibration {
  static_assert(Dim_ == 2 || Dim_ == 3, "magcal: Dim must be 2 or 3");
  static_assert(std::is_floating_point<Scalar_>::value, "magcal: Scalar must be floating point");

 public:
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;

  /// The identity calibration: no offset, W = I.
  Calibration() : hard_iron_(Vector::Zero()), correction_(Matrix::Identity()) {}

  /// From a hard iron b (sensor frame, the data's unit) and a correction matrix W (unitless).
  Calibration(const Vector& hard_iron, const Matrix& correction, Model model = Model::AxisAligned)
      : hard_iron_(hard_iron), correction_(correction), model_(model) {}

  /// From the paper's parameters: hard iron b and the scale factors 1 + sf (diagonal of A).
  /// Each scale factor must be non-zero.
  static Calibration from_scale_factors(const Vector& hard_iron, const Vector& scale_factors) {
    return Calibration(hard_iron, Matrix(scale_factors.cwiseInverse().asDiagonal()),
                       Model::AxisAligned);
  }

  /// Calibrated field W (h - b), in the unit of the reference field strength.
  /// `raw`: a reading in the sensor frame, the data's unit.
  Vector apply(const Vector& raw) const { return correction_ * (raw - hard_iron_); }

  /// Hard-iron offset b: sensor frame, the data's unit.
  const Vector& hard_iron() const { return hard_iron_; }
  /// Correction matrix W (unitless when the field strength is in the data's unit).
  const Matrix& correction() const { return correction_; }
  /// The distortion matrix A = W^-1 of the measurement model.
  Matrix distortion() const { return correction_.inverse(); }
  /// Scale factors 1 + sf: the diagonal of A = W^-1 (for the axis model, A itself).
  Vector scale_factors() const { return distortion().diagonal(); }
  Model model() const { return model_; }

  template <typename NewScalar>
  Calibration<NewScalar, Dim> cast() const {
    return Calibration<NewScalar, Dim>(hard_iron_.template cast<NewScalar>(),
                                       correction_.template cast<NewScalar>(), model_);
  }

 private:
  Vector hard_iron_;
  Matrix correction_;
  Model model_ = Model::AxisAligned;
};

using Calibration2f = Calibration<float, 2>;
using Calibration2d = Calibration<double, 2>;
using Calibration3f = Calibration<float, 3>;
using Calibration3d = Calibration<double, 3>;

}  // namespace magcal
