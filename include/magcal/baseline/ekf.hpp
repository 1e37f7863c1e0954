// magcal: an Extended Kalman Filter for the axis-aligned calibration, the baseline that
// Gebre-Egziabher et al. compare their two-step estimator against.
//
// State (2 Dim): x = [b; s], b the hard iron (sensor frame, the data's unit) and s = 1 + sf the
// scale factor per axis (unitless), i.e. the diagonal of A in h = A B + b + n. W = A^-1 = diag(1/s).
// The parameters are constant: the time update only adds an optional random-walk process noise.
//
// Measurement: the pseudo-measurement that the calibrated magnitude equals the reference,
//
//     z = |W (h - b)|^2 - R^2 - beta(x) = 0,        beta(x) = tr(W Sigma W') = sigma^2 sum 1/s_i^2,
//
// linearised at the current estimate. It is the squared-magnitude form of Gebre-Egziabher et al.,
// eq. 6-8, written as a Kalman measurement (their Section 4 EKF; Crassidis, Lai & Harman 2005
// use the same "attitude-independent" scalar). beta removes the noise bias:
// E|W (h - b)|^2 = R^2 + tr(W Sigma W') at the true parameters (switch off with
// `EkfOptions::bias_correction = false`).
//
// Measurement variance (derivation). With h = h0 + n, n ~ N(0, Sigma), Sigma = sigma^2 I, and
// e = W (h0 - b):
//     |W (h - b)|^2 = |e|^2 + 2 e' W n + n' W'W n.
// The linear term has variance 4 e' W Sigma W' e = 4 (h0-b)' W'W Sigma W'W (h0-b); the quadratic
// term has mean tr(W'W Sigma) (= beta) and, n Gaussian, variance 2 tr((W'W Sigma)^2); the two are
// uncorrelated (odd moments of n vanish). Hence, evaluated at the estimate with h0 ~ h:
//     r = 4 sigma^2 sum_i (h_i - b_i)^2 / s_i^4 + 2 sigma^4 sum_i 1 / s_i^4.
// This is exact for the quadratic form, except that h replaces the noise-free h0 (first order).
//
// Jacobian of z with respect to x (e_i = (h_i - b_i) / s_i):
//     dz/db_i = -2 e_i / s_i,     dz/ds_i = -2 e_i^2 / s_i + 2 sigma^2 / s_i^3,
// the last term from beta (absent when the bias correction is off).
//
// Covariance update in Joseph form P+ = (I - K H) P (I - K H)' + K r K', symmetrised.
//
// Limits, honestly: the pseudo-measurement is quadratic in the state, so far from the truth the
// linearisation is poor and the filter can lock onto a wrong ellipse or drive a scale factor
// through zero; that is exactly what the benchmark measures against the two-step estimator. A
// first-order EKF also under-reports its own covariance when the initial error is large.
#pragma once

#include "magcal/core/calibration.hpp"
#include "magcal/core/status.hpp"
#include "magcal/detail/linear_model.hpp"
#include "magcal/fit/fit_result.hpp"
#include "magcal/models/axis.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <type_traits>

namespace magcal {

/// Settings of the EKF. All vectors are in the sensor frame.
template <typename Scalar, int Dim>
struct EkfOptions {
  static_assert(Dim == 2 || Dim == 3, "magcal: Dim must be 2 or 3");
  static constexpr int States = 2 * Dim;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using StateMatrix = Eigen::Matrix<Scalar, States, States>;

  /// Reference field strength R (data's unit); must be positive and finite.
  Scalar field_strength = Scalar(1);
  /// Sensor noise, standard deviation per axis (data's unit), >= 0. The measurement variance
  /// follows from it (see the header comment).
  Scalar noise_sigma = Scalar(0.005);
  /// Initial guess: hard iron (data's unit) and scale factors 1 + sf (unitless, > 0).
  Vector initial_hard_iron = Vector::Zero();
  Vector initial_scale_factors = Vector::Ones();
  /// Initial covariance of [b; s] (data's unit squared, unitless squared).
  /// Default: b with a standard deviation of R per axis, s with 0.2: an "I know nothing" guess.
  StateMatrix initial_covariance = default_covariance(Scalar(1), Scalar(0.2));
  /// Random-walk process noise added per update, variance per axis: b (data's unit^2) and s.
  /// Zero (the default) for constant parameters.
  Scalar process_noise_hard_iron = Scalar(0);
  Scalar process_noise_scale = Scalar(0);
  /// Subtract the noise bias beta = tr(W Sigma W') from the pseudo-measurement.
  bool bias_correction = true;

  /// A diagonal initial covariance: hard-iron standard deviation `hard_iron_sd` (data's unit) and
  /// scale-factor standard deviation `scale_sd` (unitless), per axis.
  static StateMatrix default_covariance(Scalar hard_iron_sd, Scalar scale_sd) {
    StateMatrix p = StateMatrix::Zero();
    for (int i = 0; i < Dim; ++i) {
      p(i, i) = hard_iron_sd * hard_iron_sd;
      p(Dim + i, Dim + i) = scale_sd * scale_sd;
    }
    return p;
  }
};

/// Extended Kalman Filter on [b; 1 + sf], one reading at a time. Fixed-size: `update()` does not
/// touch the heap. Not thread-safe; one object per sensor.
template <typename Scalar_, int Dim_>
class Ekf {
  static_assert(Dim_ == 2 || Dim_ == 3, "magcal: Dim must be 2 or 3");
  static_assert(std::is_floating_point<Scalar_>::value, "magcal: Scalar must be floating point");

 public:
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  static constexpr int States = 2 * Dim;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using StateVector = Eigen::Matrix<Scalar, States, 1>;
  using StateMatrix = Eigen::Matrix<Scalar, States, States>;
  using Options = EkfOptions<Scalar, Dim>;

  Ekf() { reset(Options{}); }
  explicit Ekf(const Options& options) { reset(options); }

  /// Restarts the filter from the options' initial guess and covariance. Returns Ok, or
  /// InvalidFieldStrength / NonFiniteInput / Degenerate (covariance not symmetric positive
  /// semi-definite on its diagonal, a scale factor not positive) and leaves the filter unusable
  /// (`update()` then returns the same status) until a valid reset.
  Status reset(const Options& options) {
    options_ = options;
    x_.template head<Dim>() = options.initial_hard_iron;
    x_.template tail<Dim>() = options.initial_scale_factors;
    p_ = options.initial_covariance;
    updates_ = 0;
    diverged_ = 0;
    last_innovation_ = Scalar(0);
    last_innovation_variance_ = Scalar(0);
    const Scalar r = options.field_strength;
    if (!std::isfinite(r) || !(r > Scalar(0))) return init_ = Status::InvalidFieldStrength;
    if (!x_.allFinite() || !p_.allFinite() || !std::isfinite(options.noise_sigma) ||
        !std::isfinite(options.process_noise_hard_iron) ||
        !std::isfinite(options.process_noise_scale))
      return init_ = Status::NonFiniteInput;
    if (!(options.noise_sigma >= Scalar(0)) || !(options.process_noise_hard_iron >= Scalar(0)) ||
        !(options.process_noise_scale >= Scalar(0)) ||
        !(x_.template tail<Dim>().minCoeff() > Scalar(0)) ||
        !(p_.diagonal().minCoeff() >= Scalar(0)))
      return init_ = Status::Degenerate;
    p_ = Scalar(0.5) * (p_ + p_.transpose()).eval();
    return init_ = Status::Ok;
  }

  /// Processes one reading `h` (sensor frame, data's unit). Returns:
  /// - Ok: the state and covariance were updated;
  /// - NonFiniteInput: `h` has a NaN or infinity (state unchanged);
  /// - NumericalFailure: the innovation variance H P H' + r is not finite or not positive
  ///   (state unchanged) -- e.g. zero noise and a collapsed covariance;
  /// - Diverged: the update would leave a non-finite state or covariance, or a scale factor
  ///   <= 0 (state unchanged; `diverged()` counts these);
  /// - the reset status if the filter was never validly initialised.
  Status update(const Vector& h) {
    if (init_ != Status::Ok) return init_;
    if (!h.allFinite()) return Status::NonFiniteInput;

    StateVector hrow;
    Scalar rvar;
    const Scalar innovation = -measurement(x_, h, options_, &hrow, &rvar);

    // Time update: constant parameters plus optional random walk.
    StateMatrix p = p_;
    if (options_.process_noise_hard_iron > Scalar(0) || options_.process_noise_scale > Scalar(0)) {
      for (int i = 0; i < Dim; ++i) {
        p(i, i) += options_.process_noise_hard_iron;
        p(Dim + i, Dim + i) += options_.process_noise_scale;
      }
    }

    const StateVector ph = p * hrow;
    const Scalar sv = hrow.dot(ph) + rvar;
    if (!std::isfinite(sv) || !(sv > Scalar(0))) return Status::NumericalFailure;
    const StateVector k = ph / sv;

    const StateVector x_new = x_ + k * innovation;
    // Joseph form: P+ = (I - K H) P (I - K H)' + K r K', evaluated by rank-one updates (the
    // measurement is scalar): M = (I - K H) P = P - K (P H')', then M (I - K H)' = M - (M H') K'.
    // The same products as the matrix form, associated differently: O(n^2), not O(n^3).
    StateMatrix p_new = p;
    p_new.noalias() -= k * ph.transpose();
    const StateVector mh = p_new * hrow;
    p_new.noalias() -= mh * k.transpose();
    p_new.noalias() += (rvar * k) * k.transpose();
    p_new = Scalar(0.5) * (p_new + p_new.transpose()).eval();

    if (!x_new.allFinite() || !p_new.allFinite() ||
        !(x_new.template tail<Dim>().minCoeff() > Scalar(0))) {
      ++diverged_;
      return Status::Diverged;
    }
    x_ = x_new;
    p_ = p_new;
    last_innovation_ = innovation;
    last_innovation_variance_ = sv;
    ++updates_;
    return Status::Ok;
  }

  /// The pseudo-measurement model at state `x` = [b; s] for reading `h` (sensor frame, data's
  /// unit): returns zhat = |W (h - b)|^2 - R^2 - beta (data's unit squared; 0 at the truth up to
  /// noise) and, when asked, its Jacobian dz/dx and its variance r (data's unit^4), as derived in
  /// the header comment. Public so that tests can check it against finite differences.
  static Scalar measurement(const StateVector& x, const Vector& h, const Options& options,
                            StateVector* jacobian = nullptr, Scalar* variance = nullptr) {
    const Vector b = x.template head<Dim>();
    const Vector inv_s = x.template tail<Dim>().cwiseInverse();
    const Vector e = (h - b).cwiseProduct(inv_s);  // W (h - b), W = diag(1/s)
    const Scalar sigma2 = options.noise_sigma * options.noise_sigma;
    const Vector inv_s2 = inv_s.cwiseAbs2();
    const Scalar beta = options.bias_correction ? sigma2 * inv_s2.sum() : Scalar(0);
    const Scalar r0 = options.field_strength;
    if (jacobian) {
      jacobian->template head<Dim>() = Scalar(-2) * e.cwiseProduct(inv_s);
      jacobian->template tail<Dim>() = Scalar(-2) * e.cwiseAbs2().cwiseProduct(inv_s);
      // d beta / d s_i = -2 sigma^2 / s_i^3, and z carries -beta.
      if (options.bias_correction)
        jacobian->template tail<Dim>() += Scalar(2) * sigma2 * inv_s2.cwiseProduct(inv_s);
    }
    if (variance) {
      *variance = Scalar(4) * sigma2 * e.cwiseProduct(inv_s).squaredNorm() +
                  Scalar(2) * sigma2 * sigma2 * inv_s2.cwiseAbs2().sum();
    }
    return e.squaredNorm() - r0 * r0 - beta;
  }

  /// The current estimate as a calibration (hard iron b, W = diag(1/s)).
  Calibration<Scalar, Dim> calibration() const {
    return Calibration<Scalar, Dim>::from_scale_factors(hard_iron(), scale_factors());
  }
  /// State [b; s]: hard iron (data's unit), scale factors 1 + sf (unitless).
  const StateVector& state() const { return x_; }
  Vector hard_iron() const { return x_.template head<Dim>(); }
  Vector scale_factors() const { return x_.template tail<Dim>(); }
  /// Covariance of [b; s] (units as the state's, squared).
  const StateMatrix& covariance() const { return p_; }
  /// Status of the last reset (Ok if the filter can run).
  Status status() const { return init_; }
  /// Readings accepted so far, and updates refused as divergent.
  std::int64_t updates() const { return updates_; }
  std::int64_t diverged() const { return diverged_; }
  /// Innovation (0 - zhat, data's unit squared) and its variance of the last accepted update:
  /// innovation^2 / variance is the normalised innovation squared, ~ chi^2(1) when consistent.
  Scalar last_innovation() const { return last_innovation_; }
  Scalar last_innovation_variance() const { return last_innovation_variance_; }
  const Options& options() const { return options_; }

 private:
  Options options_{};
  StateVector x_ = StateVector::Zero();
  StateMatrix p_ = StateMatrix::Zero();
  Status init_ = Status::Ok;
  std::int64_t updates_ = 0;
  std::int64_t diverged_ = 0;
  Scalar last_innovation_ = Scalar(0);
  Scalar last_innovation_variance_ = Scalar(0);
};

/// Runs the EKF once over a batch of readings (one column per reading, sensor frame, data's unit)
/// and reports the final state as a FitResult. Non-finite readings are skipped (`rejected`);
/// the result is Diverged if any update diverged or the final state is not finite, and carries
/// the magnitude residual |W (h - b)| - R over the batch at the final estimate.
template <typename Scalar, int Dim>
FitResult<Scalar, Dim> ekf_fit(const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>& samples,
                               const EkfOptions<Scalar, Dim>& options,
                               Ekf<Scalar, Dim>* filter_out = nullptr) {
  using R = Reason<Scalar>;
  constexpr int States = 2 * Dim;
  FitResult<Scalar, Dim> out;
  Ekf<Scalar, Dim> local;
  Ekf<Scalar, Dim>& f = filter_out ? *filter_out : local;
  Status st = f.reset(options);
  if (st != Status::Ok) {
    out.set(st, R::make(ReasonCode::EkfOptionsInvalid).values(Scalar(static_cast<int>(st))));
    return out;
  }
  if (samples.cols() < States) {
    out.set(Status::TooFewSamples,
            R::make(ReasonCode::EkfTooFewReadings).counts(samples.cols(), States));
    return out;
  }
  std::int64_t failed = 0;
  for (Eigen::Index k = 0; k < samples.cols(); ++k) {
    const Status s = f.update(samples.col(k));
    if (s == Status::NonFiniteInput) {
      ++out.rejected;
    } else if (s != Status::Ok) {
      ++failed;
    }
  }
  out.samples = f.updates();
  out.field_strength = options.field_strength;
  out.field_estimated = false;
  if (out.samples < States) {
    out.set(Status::TooFewSamples, R::make(ReasonCode::EkfTooFewFinite)
                                       .counts(out.samples, samples.cols())
                                       .values(Scalar(States)));
    return out;
  }
  {
    // The motion must excite every axis, by the test the two-step applies (detail::check_coverage),
    // on the finite readings: on planar or identical readings the filter would return its prior
    // as if it were a result.
    const auto m = detail::sample_mean<Scalar, Dim>(samples);
    const Eigen::Matrix<Scalar, Dim, Dim> cov = detail::sample_covariance<Scalar, Dim>(samples, m);
    out.samples = m.finite;
    if (!cov.allFinite() || !m.mean.allFinite()) {
      out.set(Status::NumericalFailure,
              R::make(ReasonCode::ReadingsOverflow).values(samples.cwiseAbs().maxCoeff()));
      return out;
    }
    if (!detail::check_coverage<Scalar, Dim>(cov, m.mean.norm() + std::sqrt(cov.trace()),
                                             Scalar(0.05), out))
      return out;
    out.samples = f.updates();
  }
  if (failed > 0 || !f.state().allFinite()) {
    out.set(Status::Diverged, R::make(ReasonCode::EkfDiverged).counts(failed, samples.cols()));
    return out;
  }
  out.calibration = f.calibration();
  const auto res = detail::magnitude_residuals<Scalar, Dim>(
      samples, options.field_strength,
      detail::Algebra<model::Axis, Scalar, Dim>::corrected_norm2(out.calibration), true);
  out.residual_rms = res.rms;
  out.residual_max = res.max;
  out.residual_max_known = true;
  out.set(Status::Ok, R::make(ReasonCode::OkEkf).counts(out.samples));
  return out;
}

using Ekf2f = Ekf<float, 2>;
using Ekf2d = Ekf<double, 2>;
using Ekf3f = Ekf<float, 3>;
using Ekf3d = Ekf<double, 3>;

}  // namespace magcal
