// magcal: the vector fit. With each reading's attitude R_k (body to NED) and the model field B
// (NED), fit
//     h_k = M R_k' B + b + c i_k + d (T_k - T_0) + n_k                         (1)
// M (3 x 3, general): soft iron, scale and the mount's rotation together; b the hard iron; c the
// field per unit of current i_k; d per kelvin of temperature T_k (both optional, sensor frame).
// The model is linear in its parameters, and each axis j has the same regressors
// x_k = [u_k; 1; i_k; T_k - T_0], u_k = R_k' B, so row j of Theta = [M | b | c | d] is a
// weighted linear least-squares fit of h_kj on x_k (docs/theory/vector-fit.md). With Gaussian
// noise in h the least-squares estimate is the maximum-likelihood one, its covariance
// sigma^2 (X'WX)^-1 is the Cramer-Rao bound of the model, and no iterative refinement changes
// it. An error in the logged attitude is another matter: it enters through the regressors u_k
// (errors in variables) and shrinks M along each body axis by about sigma_theta^2 / s^2, s the
// RMS spread of u_k / |B| along that axis (3e-3 for 0.3 deg on a hovering multirotor, s ~ 0.09),
// which moves b by that fraction of M e_axis mean(u); VectorFitOptions::attitude_sigma_rad
// corrects the normal equations for it (VectorAccumulator::solve()).
//
// Two forms: vector_fit() over a batch (coverage weights from MAGFit's direction bins; the
// solution by column-pivoting Householder QR on the weighted design), and VectorAccumulator, the
// streaming form: fixed memory (one 9 x 9 moment matrix and a 6 x 6 one), add() and merge()
// without heap or exceptions, solve() by the equilibrated normal equations with a stated
// condition check. The accumulator centres on its first sample (its field in the body frame, its
// reading, current and temperature), so the moments keep the digits that vary in float.
//
// Coverage weights (ArduPilot WebTools, MAGFit/magfit.js at 04aa88d3941e3091acb125213a2a02f03ca95efe,
// calculate_bins() and get_weights()): 80 bin centres on a Fibonacci lattice of the unit sphere;
// each sample goes to the bin nearest the direction of its expected body-frame field R_k' B; its
// weight is (samples / occupied bins) / (samples in its bin), so the weights average 1 and every
// occupied direction counts alike; coverage = occupied / 80. MAGFit fits the inverse model (the
// expected field from the corrected reading); (1) is the forward model, whose residual is in the
// reading's noise.
#pragma once

#include "magcal/core/calibration.hpp"
#include "magcal/core/constants.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/status.hpp"
#include "magcal/detail/small_dense.hpp"

#include <Eigen/Core>
#include <Eigen/LU>
#include <Eigen/QR>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace magcal {

/// Why the vector fit returned what it did (VectorFitResult::why().code).
enum class VectorCode : std::uint8_t {
  Ok,                    ///< count = samples used, total = samples rejected (accumulator)
  NoSamples,             ///< no samples at all
  TooFewSamples,         ///< count = samples, total = parameters per axis
  InvalidField,          ///< value[0] = |B| (zero, or not finite)
  NonFiniteSample,       ///< count = index of the sample, total = samples (reading, current,
                         ///< temperature or weight not finite, weight negative)
  NonFiniteAttitude,     ///< count = index of the sample, total = samples
  NotARotation,          ///< count = index, value[0] = max |R'R - I|, value[1] = det R
  ZeroWeight,            ///< the weights sum to zero
  AttitudeUnexcited,     ///< direction = body axis v, value = {spread of R'B along v / |B|, min}
  CurrentUnexcited,      ///< value = {fraction of the current's variance independent of the
                         ///< other regressors, min}
  TemperatureUnexcited,  ///< value = {fraction of the temperature's independent variance, min}
  IllConditioned,        ///< value = {condition of the equilibrated normal matrix, max}
  NumericalFailure,      ///< a factorisation failed on finite input
  InvalidOption,         ///< option = its name, value[0] = its value
  Reflection,            ///< value[0] = det M <= 0: a mirrored M, which no sensor's scale, soft
                         ///< iron and mount give (the motion does not determine M, or an axis
                         ///< is wired reversed); the result keeps the fit for the diagnosis
};

template <>
inline constexpr VectorCode kUnsetReason<VectorCode> = VectorCode::NoSamples;

template <typename Scalar>
using VectorReason = BasicReason<Scalar, VectorCode, 3>;

constexpr const char* to_string(VectorCode c) noexcept {
  switch (c) {
    case VectorCode::Ok: return "ok";
    case VectorCode::NoSamples: return "no_samples";
    case VectorCode::TooFewSamples: return "too_few_samples";
    case VectorCode::InvalidField: return "invalid_field";
    case VectorCode::NonFiniteSample: return "non_finite_sample";
    case VectorCode::NonFiniteAttitude: return "non_finite_attitude";
    case VectorCode::NotARotation: return "not_a_rotation";
    case VectorCode::ZeroWeight: return "zero_weight";
    case VectorCode::AttitudeUnexcited: return "attitude_unexcited";
    case VectorCode::CurrentUnexcited: return "current_unexcited";
    case VectorCode::TemperatureUnexcited: return "temperature_unexcited";
    case VectorCode::IllConditioned: return "ill_conditioned";
    case VectorCode::NumericalFailure: return "numerical_failure";
    case VectorCode::InvalidOption: return "invalid_option";
    case VectorCode::Reflection: return "reflection";
  }
  return "unknown";
}

/// Writes the text of the vector fit's `reason` (at most `size` - 1 characters and a NUL).
template <typename Scalar>
void render_reason(const VectorReason<Scalar>& reason, char* out, std::size_t size) noexcept {
  using detail::print_to;
  const auto c = static_cast<long long>(reason.count);
  const auto t = static_cast<long long>(reason.total);
  const auto& v = reason.value;
  const auto& d = reason.direction;
  switch (reason.code) {
    case VectorCode::Ok:
      print_to(out, size, "ok (%lld samples, %lld rejected)", c, t);
      return;
    case VectorCode::NoSamples: print_to(out, size, "no samples"); return;
    case VectorCode::TooFewSamples:
      print_to(out, size, "%lld samples; the vector fit has %lld parameters per axis", c, t);
      return;
    case VectorCode::InvalidField:
      print_to(out, size, "the model field must be finite and non-zero (|B| = %.6g)", double(v[0]));
      return;
    case VectorCode::NonFiniteSample:
      print_to(out, size,
               "sample %lld of %lld has a non-finite reading, current, temperature or weight "
               "(or a negative weight)", c, t);
      return;
    case VectorCode::NonFiniteAttitude:
      print_to(out, size, "sample %lld of %lld has a non-finite attitude", c, t);
      return;
    case VectorCode::NotARotation:
      print_to(out, size,
               "the attitude of sample %lld is not a rotation (max |R'R - I| = %.3g, det %.3g)", c,
               double(v[0]), double(v[1]));
      return;
    case VectorCode::ZeroWeight: print_to(out, size, "the weights sum to zero"); return;
    case VectorCode::AttitudeUnexcited:
      print_to(out, size,
               "the field in the body frame does not vary along body axis %.2f %.2f %.2f (spread "
               "%.3g of |B| < %.3g): the column M v of that axis and the hard iron b are not "
               "separable (level flight turns about z only: bank or pitch the vehicle)",
               double(d[0]), double(d[1]), double(d[2]), double(v[0]), double(v[1]));
      return;
    case VectorCode::CurrentUnexcited:
      print_to(out, size,
               "the current does not vary apart from the attitude (%.3g of its variance is its "
               "own, < %.3g): the current coefficient c and the hard iron b are not separable; "
               "fit without the current term or fly at several throttles",
               double(v[0]), double(v[1]));
      return;
    case VectorCode::TemperatureUnexcited:
      print_to(out, size,
               "the temperature does not vary apart from the other regressors (%.3g of its "
               "variance is its own, < %.3g): the temperature coefficient d and the hard iron b "
               "are not separable; fit without the temperature term",
               double(v[0]), double(v[1]));
      return;
    case VectorCode::IllConditioned:
      print_to(out, size,
               "the normal equations are numerically singular (condition %.3g > %.3g after "
               "equilibration)", double(v[0]), double(v[1]));
      return;
    case VectorCode::NumericalFailure:
      print_to(out, size, "a factorisation failed on finite input");
      return;
    case VectorCode::InvalidOption:
      print_to(out, size, "vector fit option %s out of range (got %.3g)",
               reason.option ? reason.option : "an option", double(v[0]));
      return;
    case VectorCode::Reflection:
      print_to(out, size,
               "the fitted M has determinant %.3g <= 0, a reflection no sensor gives: the motion "
               "does not determine M (bank and pitch the vehicle), or an axis is wired reversed",
               double(v[0]));
      return;
  }
  print_to(out, size, "unknown reason");
}

template <typename Scalar>
struct VectorFitOptions {
  bool current = true;      ///< fit c (the current or throttle term)
  bool temperature = true;  ///< fit d (the temperature term)
  /// T_0 (the temperature's unit); NaN: the first sample's temperature.
  Scalar reference_temperature = std::numeric_limits<Scalar>::quiet_NaN();
  /// vector_fit() only: multiply each sample's weight by MAGFit's coverage weight.
  bool coverage_weights = true;
  /// Smallest RMS spread of R_k' B along any body axis, as a fraction of |B| (in [0, 1)).
  Scalar min_spread = Scalar(0.02);
  /// Smallest fraction of the current's (temperature's) variance not explained by the other
  /// regressors (in [0, 1)).
  Scalar min_independence = Scalar(1e-3);
  /// The logged attitude's error, rad per axis (independent per sample; 0: not corrected). When
  /// positive, the normal equations are corrected for the errors in the regressors u_k = R_k' B
  /// (VectorAccumulator::solve()), and vector_fit() returns the normal equations' solution.
  Scalar attitude_sigma_rad = Scalar(0);
  /// Largest condition number of the equilibrated normal matrix (> 1).
  Scalar max_condition = Scalar(1) / (Scalar(1e3) * std::numeric_limits<Scalar>::epsilon());
};

/// One reading with what the log holds beside it.
template <typename Scalar>
struct VectorSample {
  Eigen::Matrix<Scalar, 3, 1> reading = Eigen::Matrix<Scalar, 3, 1>::Zero();  ///< sensor frame
  Eigen::Matrix<Scalar, 3, 3> attitude = Eigen::Matrix<Scalar, 3, 3>::Identity();  ///< body to NED
  Scalar current = Scalar(0);      ///< current or throttle (any unit; c is per that unit)
  Scalar temperature = Scalar(0);  ///< any unit; d is per that unit
  Scalar weight = Scalar(1);       ///< >= 0
};

/// The vector fit's estimate. Parameters of the covariance, per axis j (row j of Theta):
/// [M(j,0), M(j,1), M(j,2), b(j), c(j), d(j)] at index 6 j + 0..5 (the rows and columns of a term
/// not fitted are zero). Numbers are meaningful only when ok().
template <typename Scalar>
struct VectorFitResult {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Covariance = Eigen::Matrix<Scalar, 18, 18>;

  Status status = Status::TooFewSamples;
  Matrix3 m = Matrix3::Identity();  ///< M (reading per unit of body-frame field)
  Vector3 hard_iron = Vector3::Zero();    ///< b, the reading's unit
  Vector3 current = Vector3::Zero();      ///< c, reading per unit of current
  Vector3 temperature = Vector3::Zero();  ///< d, reading per unit of temperature
  Scalar reference_temperature = Scalar(0);  ///< T_0
  bool current_fitted = false, temperature_fitted = false;
  Covariance covariance = Covariance::Zero();
  /// Residual covariance per sample (3 x 3, the reading's unit squared): the weighted mean of
  /// r r' times n / (n - p).
  Matrix3 residual_covariance = Matrix3::Zero();
  Scalar cost = Scalar(0);   ///< sum_k w_k |r_k|^2
  Scalar weight_sum = Scalar(0);
  std::int64_t samples = 0;
  std::int64_t rejected = 0;
  Scalar coverage = Scalar(0);   ///< occupied MAGFit bins / 80 (vector_fit(); 0 from solve())
  Scalar spread = Scalar(0);     ///< smallest RMS spread of R'B along a body axis / |B|
  Scalar condition = Scalar(0);  ///< of the equilibrated normal matrix

  bool ok() const noexcept { return status == Status::Ok; }
  /// The 1-sigma of a parameter (index as in the covariance).
  Scalar sigma(int index) const noexcept {
    return std::sqrt(std::max(Scalar(0), covariance(index, index)));
  }
  Vector3 hard_iron_sigma() const noexcept { return Vector3(sigma(3), sigma(9), sigma(15)); }
  Vector3 current_sigma() const noexcept { return Vector3(sigma(4), sigma(10), sigma(16)); }
  Vector3 temperature_sigma() const noexcept { return Vector3(sigma(5), sigma(11), sigma(17)); }
  Scalar residual_rms() const noexcept { return std::sqrt(std::max(Scalar(0), residual_covariance.trace())); }

  /// The calibration for the user: W = M^-1 and b, so W (h - b - c i - d (T - T_0)) is the
  /// field in the vehicle's body frame, in B's unit (M carries the mount: W is not symmetric).
  Calibration<Scalar, 3> calibration() const noexcept {
    return Calibration<Scalar, 3>(hard_iron, m.inverse(), Model::Aligned);
  }
  /// W (h - b - c i - d (T - T_0)): the body-frame field of a reading.
  Vector3 correct(const Vector3& h, Scalar i = Scalar(0), Scalar temp = Scalar(0)) const noexcept {
    Vector3 x = h - hard_iron;
    if (current_fitted) x -= current * i;
    if (temperature_fitted) x -= temperature * (temp - reference_temperature);
    return m.inverse() * x;
  }

  const VectorReason<Scalar>& why() const noexcept { return why_; }
  const char* reason() const noexcept {
    if (!rendered_) {
      render_reason(why_, text_.data(), text_.size());
      rendered_ = true;
    }
    return text_.data();
  }
  void set(Status s, const VectorReason<Scalar>& why) noexcept {
    status = s;
    why_ = why;
    rendered_ = false;
  }

 private:
  VectorReason<Scalar> why_ = VectorReason<Scalar>::make(VectorCode::NoSamples);
  mutable std::array<char, 320> text_{};
  mutable bool rendered_ = false;
};

namespace detail {
/// Max |R'R - I| and det R: a rotation within 1e-3 (float attitudes from a log pass).
template <typename Scalar>
bool is_rotation(const Eigen::Matrix<Scalar, 3, 3>& r, Scalar& off, Scalar& det) noexcept {
  off = (r.transpose() * r - Eigen::Matrix<Scalar, 3, 3>::Identity()).cwiseAbs().maxCoeff();
  det = r.determinant();
  return off < Scalar(1e-3) && det > Scalar(0);
}

template <typename Scalar>
VectorReason<Scalar> invalid_vector_option(const VectorFitOptions<Scalar>& o) noexcept {
  auto bad = [](const char* name, Scalar v) noexcept {
    VectorReason<Scalar> r = VectorReason<Scalar>::make(VectorCode::InvalidOption).values(v);
    r.option = name;
    return r;
  };
  if (!(o.min_spread >= Scalar(0) && o.min_spread < Scalar(1))) return bad("min_spread", o.min_spread);
  if (!(o.min_independence >= Scalar(0) && o.min_independence < Scalar(1)))
    return bad("min_independence", o.min_independence);
  if (!(o.max_condition > Scalar(1)) || !std::isfinite(o.max_condition))
    return bad("max_condition", o.max_condition);
  if (std::isinf(o.reference_temperature)) return bad("reference_temperature", o.reference_temperature);
  if (!(o.attitude_sigma_rad >= Scalar(0) && o.attitude_sigma_rad < Scalar(0.1)))
    return bad("attitude_sigma_rad", o.attitude_sigma_rad);
  return VectorReason<Scalar>::make(VectorCode::Ok);
}
}  // namespace detail

/// The streaming vector fit: the moments of z = [u - u0; 1; i - i0; T - T0'; h - h0] (u = R'B)
/// summed with the weights (9 x 9) and with their squares (the 6 x 6 regressor block, for the
/// covariance of a weighted fit), centred on the first sample added. add() and merge() neither
/// allocate nor throw; solve() factors 6 x 6 matrices on the stack.
template <typename Scalar>
class VectorAccumulator {
 public:
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Vector9 = Eigen::Matrix<Scalar, 9, 1>;
  using Matrix9 = Eigen::Matrix<Scalar, 9, 9>;
  using Matrix6 = Eigen::Matrix<Scalar, 6, 6>;

  /// `field_ned`: the model field B (NED, the unit the calibrated field is to have).
  explicit VectorAccumulator(const Vector3& field_ned,
                             const VectorFitOptions<Scalar>& options = {}) noexcept
      : field_(field_ned), options_(options) {}

  /// Adds a reading h (sensor frame) with its attitude R (body to NED), current and
  /// temperature (ignored when the term is off) and weight. Returns false, and counts the sample
  /// as rejected, when an input it uses is not finite, the weight is negative, or |R'B| differs
  /// from |B| by more than 1e-3 of |B|^2 (the hot path's rotation test; vector_fit() checks
  /// R'R = I and det R > 0 in full).
  bool add(const Vector3& h, const Matrix3& r, Scalar current = Scalar(0),
           Scalar temperature = Scalar(0), Scalar weight = Scalar(1)) noexcept {
    const Scalar i = options_.current ? current : Scalar(0);
    const Scalar t = options_.temperature ? temperature : Scalar(0);
    // u = R' B and z written out: g++ 12 -O3 warns (-Warray-bounds) that a 4-wide packet of the
    // product and comma-initialiser expressions reads past a float Vector3.
    Scalar u[3];
    for (int j = 0; j < 3; ++j) u[j] = r(0, j) * field_(0) + r(1, j) * field_(1) + r(2, j) * field_(2);
    // The rotation test of the hot path: |R'B| = |B| (the property the fit rests on), to 1e-3.
    const Scalar uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    // One finiteness test: every entry of R enters u (a NaN or Inf times any field component
    // is not finite), so the sum is finite only when every input is.
    const Scalar sum = h(0) + h(1) + h(2) + i + t + weight + uu;
    if (!std::isfinite(sum) || weight < Scalar(0) ||
        !(std::abs(uu - field2_) <= Scalar(2e-3) * field2_)) {
      ++rejected_;
      return false;
    }
    Scalar z[9] = {u[0], u[1], u[2], Scalar(1), i, t, h(0), h(1), h(2)};
    if (count_ == 0) {
      for (int a = 0; a < 9; ++a) ref_(a) = z[a];
      ref_(3) = Scalar(0);
    }
    for (int a = 0; a < 9; ++a) z[a] -= ref_(a);
    // The lower triangle (mirrored when read).
    if (weight == Scalar(1)) {
      for (int b = 0; b < 9; ++b)
        for (int a = b; a < 9; ++a) moments_(a, b) += z[a] * z[b];
    } else {
      const Scalar w2 = weight * weight;
      for (int b = 0; b < 9; ++b) {
        const Scalar wz = weight * z[b];
        for (int a = b; a < 9; ++a) moments_(a, b) += z[a] * wz;
      }
      // Samples of weight other than 1: their weighted and squared-weight regressor moments, so
      // that X'W^2X = (unit samples' X'X) + squared_.
      for (int b = 0; b < 6; ++b)
        for (int a = b; a < 6; ++a) {
          weighted_(a, b) += weight * z[a] * z[b];
          squared_(a, b) += w2 * z[a] * z[b];
        }
    }
    ++count_;
    if (std::abs(i) > max_current_) max_current_ = std::abs(i);
    return true;
  }

  /// Adds another accumulator's samples (the same field and options): its moments moved to this
  /// one's centre, z_here = P z_there with P = I + (ref_there - ref_here) e_3'.
  void merge(const VectorAccumulator& other) noexcept {
    if (other.count_ == 0) return;
    if (count_ == 0) {
      *this = other;
      return;
    }
    Matrix9 p = Matrix9::Identity();
    p.col(3) += other.ref_ - ref_;
    p(3, 3) = Scalar(1);
    moments_ = mirrored(moments_) + p * other.moments() * p.transpose();
    const Matrix6 p6 = p.template topLeftCorner<6, 6>();
    weighted_ = mirrored(weighted_) + p6 * mirrored(other.weighted_) * p6.transpose();
    squared_ = mirrored(squared_) + p6 * mirrored(other.squared_) * p6.transpose();
    count_ += other.count_;
    rejected_ += other.rejected_;
    max_current_ = std::max(max_current_, other.max_current_);
  }

  /// The fit from the normal equations (VectorFitResult; coverage stays 0).
  VectorFitResult<Scalar> solve() const noexcept;

  std::int64_t count() const noexcept { return count_; }
  std::int64_t rejected() const noexcept { return rejected_; }
  const Vector3& field() const noexcept { return field_; }
  const VectorFitOptions<Scalar>& options() const noexcept { return options_; }
  /// The moments (z as above; sum w z z') and the centre: z's first sample, with 0 at index 3.
  Matrix9 moments() const noexcept { return mirrored(moments_); }
  const Vector9& reference() const noexcept { return ref_; }
  /// The largest |current| added.
  Scalar max_current() const noexcept { return max_current_; }

  /// The terms fitted: always u (3) and the constant; the current and temperature when on.
  bool active(int index) const noexcept {
    return index < 4 || (index == 4 && options_.current) || (index == 5 && options_.temperature);
  }
  int parameters_per_axis() const noexcept {
    return 4 + (options_.current ? 1 : 0) + (options_.temperature ? 1 : 0);
  }

  /// Checks what the moments determine (VectorCode: AttitudeUnexcited, CurrentUnexcited,
  /// TemperatureUnexcited, IllConditioned); Ok when all is determined. Sets spread and condition.
  VectorReason<Scalar> check(Scalar& spread, Scalar& condition) const noexcept;

 private:
  template <typename M>
  static M mirrored(const M& lower) noexcept {
    M out = lower.template triangularView<Eigen::Lower>();
    out.template triangularView<Eigen::StrictlyUpper>() = lower.transpose().template triangularView<Eigen::StrictlyUpper>();
    return out;
  }

  Vector3 field_;
  VectorFitOptions<Scalar> options_;
  Scalar field2_ = field_.squaredNorm();
  Matrix9 moments_ = Matrix9::Zero();   // lower triangle (moments() mirrors it)
  Matrix6 weighted_ = Matrix6::Zero();  // lower triangles, samples of weight != 1
  Matrix6 squared_ = Matrix6::Zero();
  Vector9 ref_ = Vector9::Zero();
  std::int64_t count_ = 0;
  std::int64_t rejected_ = 0;
  Scalar max_current_ = Scalar(0);
};

template <typename Scalar>
VectorReason<Scalar> VectorAccumulator<Scalar>::check(Scalar& spread, Scalar& condition) const noexcept {
  using Matrix5 = Eigen::Matrix<Scalar, 5, 5>;
  using R = VectorReason<Scalar>;
  const Matrix9 mom = moments();
  spread = Scalar(0);
  condition = Scalar(0);
  const Scalar w = mom(3, 3);
  // Covariance of the non-constant regressors [u; i; T] (5 x 5).
  const Eigen::Matrix<Scalar, 6, 1> mean = mom.template block<6, 1>(0, 3) / w;
  Matrix5 cov;
  const int idx[5] = {0, 1, 2, 4, 5};
  for (int a = 0; a < 5; ++a)
    for (int b = 0; b < 5; ++b)
      cov(a, b) = mom(idx[a], idx[b]) / w - mean(idx[a]) * mean(idx[b]);
  const Scalar f2 = field_.squaredNorm();
  const detail::SmallSymmetricEigen<Scalar> eu(Matrix3(cov.template topLeftCorner<3, 3>() / f2), true);
  const Vector3 ev = eu.template eigenvalues<3>();
  spread = std::sqrt(std::max(Scalar(0), ev(0)));
  if (spread < options_.min_spread)
    return R::make(VectorCode::AttitudeUnexcited)
        .values(spread, options_.min_spread)
        .along(Vector3(eu.template eigenvectors<3>().col(0)));
  // The share of the current's (temperature's) variance that the other regressors leave.
  auto independent = [&](int k) noexcept {
    const Scalar var = cov(k, k);
    if (!(var > Scalar(0))) return Scalar(0);
    Matrix5 others = cov;
    Eigen::Matrix<Scalar, 5, 1> cross = cov.col(k);
    for (int a = 0; a < 5; ++a) {
      const bool on = a < 3 || (a == 3 && options_.current) || (a == 4 && options_.temperature);
      if (a == k || !on) {
        others.row(a).setZero();
        others.col(a).setZero();
        others(a, a) = Scalar(1);
        cross(a) = Scalar(0);
      }
    }
    const detail::SmallLdlt<Scalar> ldlt(others);
    const Eigen::Matrix<Scalar, 5, 1> beta = ldlt.solve(cross);
    return std::max(Scalar(0), (var - cross.dot(beta)) / var);
  };
  if (options_.current) {
    const Scalar f = independent(3);
    if (f < options_.min_independence)
      return R::make(VectorCode::CurrentUnexcited).values(f, options_.min_independence);
  }
  if (options_.temperature) {
    const Scalar f = independent(4);
    if (f < options_.min_independence)
      return R::make(VectorCode::TemperatureUnexcited).values(f, options_.min_independence);
  }
  // Condition of the equilibrated 6 x 6 normal matrix (terms off: identity rows).
  Matrix6 a = mom.template topLeftCorner<6, 6>();
  for (int k = 4; k < 6; ++k)
    if (!active(k)) {
      a.row(k).setZero();
      a.col(k).setZero();
      a(k, k) = Scalar(1);
    }
  const Eigen::Matrix<Scalar, 6, 1> dinv = a.diagonal().cwiseMax(std::numeric_limits<Scalar>::min()).cwiseSqrt().cwiseInverse();
  const Matrix6 s = dinv.asDiagonal() * a * dinv.asDiagonal();
  const detail::SmallSymmetricEigen<Scalar> es(s, false);
  const Eigen::Matrix<Scalar, 6, 1> e6 = es.template eigenvalues<6>();
  condition = e6(0) > Scalar(0) ? e6(5) / e6(0) : std::numeric_limits<Scalar>::infinity();
  if (!(condition <= options_.max_condition))
    return R::make(VectorCode::IllConditioned).values(condition, options_.max_condition);
  return R::make(VectorCode::Ok);
}

namespace detail {
/// Fills the result's covariance from the 6 x 6 A^-1 B A^-1 (centred parameters), the residual
/// covariance, and the centre (u0, i0, T0' - T_0): b = b' + h0 - M u0 - c i0 - d (T0' - T_0).
template <typename Scalar>
void vector_covariance(VectorFitResult<Scalar>& out, const Eigen::Matrix<Scalar, 6, 6>& sandwich,
                       const Eigen::Matrix<Scalar, 6, 1>& centre) noexcept {
  // Per axis, theta = J theta' with J the identity but row 3 = [-u0', 1, -i0, -dT0].
  Eigen::Matrix<Scalar, 6, 6> j = Eigen::Matrix<Scalar, 6, 6>::Identity();
  j(3, 0) = -centre(0);
  j(3, 1) = -centre(1);
  j(3, 2) = -centre(2);
  j(3, 4) = -centre(4);
  j(3, 5) = -centre(5);
  const Eigen::Matrix<Scalar, 6, 6> per = j * sandwich * j.transpose();
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b)
      out.covariance.template block<6, 6>(6 * a, 6 * b) = out.residual_covariance(a, b) * per;
}
}  // namespace detail

template <typename Scalar>
VectorFitResult<Scalar> VectorAccumulator<Scalar>::solve() const noexcept {
  using R = VectorReason<Scalar>;
  VectorFitResult<Scalar> out;
  const Matrix9 mom = moments();
  out.samples = count_;
  out.rejected = rejected_;
  out.current_fitted = options_.current;
  out.temperature_fitted = options_.temperature;
  const R opt = detail::invalid_vector_option(options_);
  if (opt.code != VectorCode::Ok) {
    out.set(Status::InvalidOption, opt);
    return out;
  }
  const Scalar fn = field_.norm();
  if (!(fn > Scalar(0)) || !std::isfinite(fn)) {
    out.set(Status::InvalidFieldStrength, R::make(VectorCode::InvalidField).values(fn));
    return out;
  }
  const int p = parameters_per_axis();
  if (count_ == 0) {
    out.set(Status::TooFewSamples, R::make(VectorCode::NoSamples).counts(0, p));
    return out;
  }
  if (count_ <= p) {
    out.set(Status::TooFewSamples, R::make(VectorCode::TooFewSamples).counts(count_, p));
    return out;
  }
  if (!(mom(3, 3) > Scalar(0))) {
    out.set(Status::TooFewSamples, R::make(VectorCode::ZeroWeight));
    return out;
  }
  if (!mom.allFinite()) {
    out.set(Status::NumericalFailure, R::make(VectorCode::NumericalFailure));
    return out;
  }
  const R checked = check(out.spread, out.condition);
  if (checked.code != VectorCode::Ok) {
    out.set(checked.code == VectorCode::IllConditioned ? Status::NumericalFailure : Status::Degenerate,
            checked);
    return out;
  }
  // Equilibrated normal equations A Theta' = C' (terms off: identity rows, zero right side).
  Matrix6 a = mom.template topLeftCorner<6, 6>();
  const Matrix6 a_raw = a;
  Eigen::Matrix<Scalar, 6, 3> rhs = mom.template block<6, 3>(0, 6);
  // X'W^2X: the unit-weight samples' X'X and the others' squared-weight moments.
  Matrix6 b2 = a - mirrored(weighted_) + mirrored(squared_);
  const Scalar w = mom(3, 3);
  if (options_.attitude_sigma_rad > Scalar(0)) {
    // Errors in variables: a logged attitude off by a small rotation dtheta (independent per
    // sample, sigma^2 per axis) gives u_logged = u - dtheta x u, so E[du du'] =
    // sigma^2 (|B|^2 I - u u'), and the u block of X'WX exceeds the true one by its weighted
    // sum; subtracting it makes the estimate consistent (the corrected least squares of
    // Fuller, "Measurement Error Models", Wiley 1987, section 2.2). u u' summed uncentred:
    // S + u0 s' + s u0' + W u0 u0' with s = sum w (u - u0).
    const Scalar s2 = options_.attitude_sigma_rad * options_.attitude_sigma_rad;
    const Vector3 u0 = ref_.template head<3>();
    const Vector3 su = mom.template block<3, 1>(0, 3);
    const Matrix3 uu = mom.template topLeftCorner<3, 3>() + u0 * su.transpose() +
                       su * u0.transpose() + w * u0 * u0.transpose();
    a.template topLeftCorner<3, 3>() -= s2 * (w * field2_ * Matrix3::Identity() - uu);
  }
  for (int k = 4; k < 6; ++k)
    if (!active(k)) {
      a.row(k).setZero();
      a.col(k).setZero();
      a(k, k) = Scalar(1);
      b2.row(k).setZero();
      b2.col(k).setZero();
      rhs.row(k).setZero();
    }
  const Eigen::Matrix<Scalar, 6, 1> dinv = a.diagonal().cwiseSqrt().cwiseInverse();
  const Matrix6 s = dinv.asDiagonal() * a * dinv.asDiagonal();
  const detail::SmallLdlt<Scalar> ldlt(s);
  if (ldlt.info() != Eigen::Success) {
    out.set(Status::NumericalFailure, R::make(VectorCode::NumericalFailure));
    return out;
  }
  const Eigen::Matrix<Scalar, 6, 3> theta =
      dinv.asDiagonal() * ldlt.solve(Eigen::Matrix<Scalar, 6, 3>(dinv.asDiagonal() * rhs));
  Matrix6 ainv = dinv.asDiagonal() * ldlt.solve(Matrix6::Identity()) * dinv.asDiagonal();
  for (int k = 4; k < 6; ++k)
    if (!active(k)) {
      ainv.row(k).setZero();
      ainv.col(k).setZero();
    }
  // Residual moments: sum w r r' = Zhh - Theta C' - C Theta' + Theta A Theta' (A uncorrected).
  const Matrix3 rr = mom.template bottomRightCorner<3, 3>() - rhs.transpose() * theta -
                     theta.transpose() * rhs + theta.transpose() * a_raw * theta;
  const Scalar n = Scalar(count_);
  out.weight_sum = w;
  out.cost = std::max(Scalar(0), rr.trace());
  out.residual_covariance = rr / w * (n / (n - Scalar(p)));
  // Un-centre: h - h0 = M (u - u0) + b' + c (i - i0) + d (T - T0').
  const Eigen::Matrix<Scalar, 3, 6> th = theta.transpose();
  out.m = th.template leftCols<3>();
  out.current = th.col(4);
  out.temperature = th.col(5);
  out.reference_temperature =
      std::isnan(options_.reference_temperature) ? ref_(5) : options_.reference_temperature;
  Eigen::Matrix<Scalar, 6, 1> centre = ref_.template head<6>();
  centre(5) = ref_(5) - out.reference_temperature;
  out.hard_iron = th.col(3) + ref_.template tail<3>() - out.m * ref_.template head<3>() -
                  out.current * ref_(4) - out.temperature * centre(5);
  detail::vector_covariance(out, Matrix6(ainv * b2 * ainv), centre);
  if (!out.m.allFinite() || !out.hard_iron.allFinite() || !out.covariance.allFinite()) {
    out.set(Status::NumericalFailure, R::make(VectorCode::NumericalFailure));
    return out;
  }
  const Scalar det = out.m.determinant();
  if (!(det > Scalar(0))) {
    out.set(Status::Degenerate, R::make(VectorCode::Reflection).values(det));
    return out;
  }
  out.set(Status::Ok, R::make(VectorCode::Ok).counts(count_, rejected_));
  return out;
}

/// MAGFit's 80 coverage bins (see the file comment): the bin of each sample's R_k' B, the
/// weights mean_bin_size / count (averaging 1), and the coverage (occupied / 80).
template <typename Scalar>
Scalar coverage_weights(const VectorSample<Scalar>* samples, std::size_t n,
                        const Eigen::Matrix<Scalar, 3, 1>& field_ned, std::vector<Scalar>& weights) {
  constexpr int kBins = 80;
  Eigen::Matrix<Scalar, 3, kBins> centres;
  for (int i = 0; i < kBins; ++i) {
    const Scalar k = Scalar(i) + Scalar(0.5);
    const Scalar phi = std::acos(Scalar(1) - Scalar(2) * k / Scalar(kBins));
    const Scalar theta = pi<Scalar> * (Scalar(1) + std::sqrt(Scalar(5))) * k;
    centres.col(i) << std::cos(theta) * std::sin(phi), std::sin(theta) * std::sin(phi), std::cos(phi);
  }
  std::vector<int> bin(n, 0);
  std::array<std::size_t, kBins> count{};
  const Eigen::Matrix<Scalar, 3, 1> unit = field_ned.normalized();
  for (std::size_t k = 0; k < n; ++k) {
    const Eigen::Matrix<Scalar, 3, 1> d = samples[k].attitude.transpose() * unit;
    Eigen::Index best = 0;
    (centres.transpose() * d).maxCoeff(&best);  // nearest centre = largest dot product
    bin[k] = int(best);
    ++count[std::size_t(best)];
  }
  std::size_t occupied = 0;
  for (std::size_t c : count) occupied += c > 0 ? 1 : 0;
  const Scalar mean = occupied > 0 ? Scalar(n) / Scalar(occupied) : Scalar(0);
  weights.assign(n, Scalar(1));
  for (std::size_t k = 0; k < n; ++k) weights[k] = mean / Scalar(count[std::size_t(bin[k])]);
  return Scalar(occupied) / Scalar(kBins);
}

/// The batch vector fit of (1) over `n` samples against the model field `field_ned` (NED; its
/// unit is the calibrated field's): input checks (a non-finite reading, attitude, used current
/// or temperature, a negative weight, an attitude that is not a rotation: refused, naming the
/// sample), MAGFit's coverage weights (options.coverage_weights), the moments' checks of what
/// the motion determines (VectorAccumulator::check), then column-pivoting Householder QR on the
/// weighted design [u_k', 1, i_k, T_k - T_0] and the covariance from its R factor. Allocates.
template <typename Scalar>
VectorFitResult<Scalar> vector_fit(const VectorSample<Scalar>* samples, std::size_t n,
                                   const Eigen::Matrix<Scalar, 3, 1>& field_ned,
                                   const VectorFitOptions<Scalar>& options = {}) {
  using R = VectorReason<Scalar>;
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  VectorFitResult<Scalar> out;
  out.current_fitted = options.current;
  out.temperature_fitted = options.temperature;
  const R opt = detail::invalid_vector_option(options);
  if (opt.code != VectorCode::Ok) {
    out.set(Status::InvalidOption, opt);
    return out;
  }
  const Scalar fn = field_ned.norm();
  if (!(fn > Scalar(0)) || !std::isfinite(fn)) {
    out.set(Status::InvalidFieldStrength, R::make(VectorCode::InvalidField).values(fn));
    return out;
  }
  const auto total = static_cast<std::int64_t>(n);
  for (std::size_t k = 0; k < n; ++k) {
    const VectorSample<Scalar>& s = samples[k];
    const auto idx = static_cast<std::int64_t>(k);
    if (!s.reading.allFinite() || (options.current && !std::isfinite(s.current)) ||
        (options.temperature && !std::isfinite(s.temperature)) || !std::isfinite(s.weight) ||
        s.weight < Scalar(0)) {
      out.set(Status::NonFiniteInput, R::make(VectorCode::NonFiniteSample).counts(idx, total));
      return out;
    }
    if (!s.attitude.allFinite()) {
      out.set(Status::NonFiniteInput, R::make(VectorCode::NonFiniteAttitude).counts(idx, total));
      return out;
    }
    Scalar off, det;
    if (!detail::is_rotation(s.attitude, off, det)) {
      out.set(Status::NonFiniteInput, R::make(VectorCode::NotARotation).counts(idx, total).values(off, det));
      return out;
    }
  }
  std::vector<Scalar> w(n, Scalar(1));
  if (options.coverage_weights && n > 0) out.coverage = coverage_weights(samples, n, field_ned, w);
  for (std::size_t k = 0; k < n; ++k) w[k] *= samples[k].weight;
  VectorAccumulator<Scalar> acc(field_ned, options);
  for (std::size_t k = 0; k < n; ++k)
    acc.add(samples[k].reading, samples[k].attitude, samples[k].current, samples[k].temperature, w[k]);
  const Scalar coverage = out.coverage;
  out = acc.solve();  // the checks (and the answer, when corrected for the attitude's error)
  out.coverage = coverage;
  if (!out.ok() || options.attitude_sigma_rad > Scalar(0)) return out;

  // QR on the weighted design, uncentred: columns u (3), 1, then i and T - T_0 when fitted.
  const int p = acc.parameters_per_axis();
  const Scalar t0 = out.reference_temperature;
  Matrix x(Eigen::Index(n), p), y(Eigen::Index(n), 3);
  for (std::size_t k = 0; k < n; ++k) {
    const Scalar sw = std::sqrt(w[k]);
    const Eigen::Index row = Eigen::Index(k);
    x.row(row).template head<3>() = sw * (samples[k].attitude.transpose() * field_ned).transpose();
    x(row, 3) = sw;
    int col = 4;
    if (options.current) x(row, col++) = sw * samples[k].current;
    if (options.temperature) x(row, col++) = sw * (samples[k].temperature - t0);
    y.row(row) = sw * samples[k].reading.transpose();
  }
  const Eigen::ColPivHouseholderQR<Matrix> qr(x);
  if (qr.rank() < p) {
    out.set(Status::NumericalFailure, R::make(VectorCode::NumericalFailure));
    return out;
  }
  const Matrix theta = qr.solve(y);  // p x 3
  const Matrix resid = y - x * theta;
  // (X'WX)^-1 = P R^-1 R^-T P'; the sandwich with X'W^2X for weights that are not 1 / sigma^2.
  const Matrix rfac = qr.matrixR().topLeftCorner(p, p).template triangularView<Eigen::Upper>();
  const Matrix rinv = rfac.template triangularView<Eigen::Upper>().solve(Matrix::Identity(p, p));
  const Matrix ainv = qr.colsPermutation() * (rinv * rinv.transpose()) * qr.colsPermutation().transpose();
  Matrix xw = x;
  for (std::size_t k = 0; k < n; ++k) xw.row(Eigen::Index(k)) *= std::sqrt(w[k]);
  const Matrix sandwich = ainv * (xw.transpose() * xw) * ainv;
  const Scalar nn = Scalar(n);
  Scalar wsum = Scalar(0);
  for (Scalar v : w) wsum += v;
  const Eigen::Matrix<Scalar, 3, 3> rr = resid.transpose() * resid;
  out.cost = rr.trace();
  out.residual_covariance = rr / wsum * (nn / (nn - Scalar(p)));
  out.weight_sum = wsum;
  // Back to the fixed layout [u, 1, i, T].
  Eigen::Matrix<Scalar, 6, 6> sand6 = Eigen::Matrix<Scalar, 6, 6>::Zero();
  int map[6] = {0, 1, 2, 3, -1, -1};
  int col = 4;
  if (options.current) map[4] = col++;
  if (options.temperature) map[5] = col++;
  for (int a = 0; a < 6; ++a)
    for (int b = 0; b < 6; ++b)
      if (map[a] >= 0 && map[b] >= 0) sand6(a, b) = sandwich(map[a], map[b]);
  out.m = theta.topRows(3).transpose();
  out.hard_iron = theta.row(3).transpose();
  out.current.setZero();
  out.temperature.setZero();
  if (map[4] >= 0) out.current = theta.row(map[4]).transpose();
  if (map[5] >= 0) out.temperature = theta.row(map[5]).transpose();
  out.covariance.setZero();
  detail::vector_covariance(out, sand6, Eigen::Matrix<Scalar, 6, 1>(Eigen::Matrix<Scalar, 6, 1>::Zero()));
  const Scalar det = out.m.determinant();
  if (!out.m.allFinite() || !out.hard_iron.allFinite() || !out.covariance.allFinite())
    out.set(Status::NumericalFailure, R::make(VectorCode::NumericalFailure));
  else if (!(det > Scalar(0)))
    out.set(Status::Degenerate, R::make(VectorCode::Reflection).values(det));
  return out;
}

/// A constant error in the logged yaw (logged minus true, degrees), fitted with the vector fit:
/// R_true = Rz(-delta) R_logged, so u_k = R_logged' Rz(delta) B. For each delta the linear fit is
/// solved exactly (variable projection); the cost is minimised over delta by a scan at 2 deg
/// then golden-section search to 1e-4 deg (about 55 passes over the samples for +-30 deg). Needs attitudes that are not turns about the vertical
/// only (a yaw offset is a declination error: with tilt it leaves residuals M cannot absorb).
template <typename Scalar>
struct YawOffsetFit {
  Scalar offset_deg = Scalar(0);
  VectorFitResult<Scalar> fit;
};

template <typename Scalar>
YawOffsetFit<Scalar> fit_yaw_offset(const VectorSample<Scalar>* samples, std::size_t n,
                                    const Eigen::Matrix<Scalar, 3, 1>& field_ned,
                                    const VectorFitOptions<Scalar>& options = {},
                                    Scalar max_offset_deg = Scalar(30)) {
  auto rotated = [&](Scalar deg) {
    const Scalar a = deg_to_rad(deg);
    Eigen::Matrix<Scalar, 3, 3> rz;
    rz << std::cos(a), -std::sin(a), Scalar(0), std::sin(a), std::cos(a), Scalar(0), Scalar(0),
        Scalar(0), Scalar(1);
    return Eigen::Matrix<Scalar, 3, 1>(rz * field_ned);
  };
  // The search runs on the normal equations with the coverage weights of delta = 0 held fixed
  // (so the cost is a smooth function of delta); the answer is the batch fit at the minimum.
  std::vector<Scalar> w(n, Scalar(1));
  if (options.coverage_weights && n > 0) coverage_weights(samples, n, field_ned, w);
  auto cost = [&](Scalar deg) {
    VectorAccumulator<Scalar> acc(rotated(deg), options);
    for (std::size_t k = 0; k < n; ++k)
      acc.add(samples[k].reading, samples[k].attitude, samples[k].current, samples[k].temperature,
              w[k] * samples[k].weight);
    const VectorFitResult<Scalar> r = acc.solve();
    // A mirrored M's cost too, so that the cost stays a smooth function of delta.
    return r.ok() || r.why().code == VectorCode::Reflection ? r.cost : std::numeric_limits<Scalar>::infinity();
  };
  Scalar best = Scalar(0), best_cost = cost(Scalar(0));
  for (Scalar d = -max_offset_deg; d <= max_offset_deg; d += Scalar(2)) {
    const Scalar c = cost(d);
    if (c < best_cost) best_cost = c, best = d;
  }
  Scalar lo = best - Scalar(2), hi = best + Scalar(2);
  const Scalar g = (std::sqrt(Scalar(5)) - Scalar(1)) / Scalar(2);
  Scalar x1 = hi - g * (hi - lo), x2 = lo + g * (hi - lo);
  Scalar f1 = cost(x1), f2 = cost(x2);
  while (hi - lo > Scalar(1e-4)) {
    if (f1 < f2) {
      hi = x2, x2 = x1, f2 = f1;
      x1 = hi - g * (hi - lo);
      f1 = cost(x1);
    } else {
      lo = x1, x1 = x2, f1 = f2;
      x2 = lo + g * (hi - lo);
      f2 = cost(x2);
    }
  }
  YawOffsetFit<Scalar> out;
  out.offset_deg = (lo + hi) / Scalar(2);
  out.fit = vector_fit(samples, n, rotated(out.offset_deg), options);
  return out;
}

/// ArduPilot's compassmot bands for the field at full current as a share of the Earth field:
/// under 30 % fine, 30-60 % grey, over 60 % bad (move the compass).
enum class InterferenceBand : std::uint8_t { Fine, Grey, Bad };

constexpr const char* to_string(InterferenceBand b) noexcept {
  return b == InterferenceBand::Fine ? "fine" : (b == InterferenceBand::Grey ? "grey" : "bad");
}

/// The interference the vector fit found: the current's field at the largest current seen, as
/// a percentage of |B| (the reading's field per unit of the calibrated one: |M^-1 c i_max| /
/// |B|), and the temperature coefficient per axis (the reading's unit per kelvin: nT/K for
/// readings in nT).
template <typename Scalar>
struct InterferenceReport {
  Eigen::Matrix<Scalar, 3, 1> field_at_max_current = Eigen::Matrix<Scalar, 3, 1>::Zero();  ///< c i_max
  Scalar max_current = Scalar(0);
  Scalar current_percent = Scalar(0);
  InterferenceBand band = InterferenceBand::Fine;
  Eigen::Matrix<Scalar, 3, 1> temperature_coefficient = Eigen::Matrix<Scalar, 3, 1>::Zero();
  Eigen::Matrix<Scalar, 3, 1> temperature_sigma = Eigen::Matrix<Scalar, 3, 1>::Zero();
};

template <typename Scalar>
InterferenceReport<Scalar> interference_report(const VectorFitResult<Scalar>& fit, Scalar max_current,
                                               Scalar field_strength) noexcept {
  InterferenceReport<Scalar> r;
  r.max_current = max_current;
  if (fit.current_fitted) {
    r.field_at_max_current = fit.current * max_current;
    const Scalar body = (fit.m.inverse() * r.field_at_max_current).norm();
    r.current_percent = field_strength > Scalar(0) ? Scalar(100) * body / field_strength : Scalar(0);
    r.band = r.current_percent < Scalar(30)
                 ? InterferenceBand::Fine
                 : (r.current_percent <= Scalar(60) ? InterferenceBand::Grey : InterferenceBand::Bad);
  }
  if (fit.temperature_fitted) {
    r.temperature_coefficient = fit.temperature;
    r.temperature_sigma = fit.temperature_sigma();
  }
  return r;
}

}  // namespace magcal
