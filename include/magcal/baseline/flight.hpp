// magcal: simulated flights with a known truth, for the vector fit (fit/vector_fit.hpp), its
// tests and the benchmark. Outside the umbrella (it allocates and draws random numbers).
//
// A flight is a sequence of attitudes R_k (body to NED, R = Rz(yaw) Ry(pitch) Rx(roll)) sampled
// at `rate_hz`, with a throttle and the battery current that follows it, and the cabin
// temperature ramping by `temperature_rise_k` over the flight. The sensor reads
//     h_k = A R_s' R_k' B + b + c i_k + d (T_k - T_0) + n_k,   n_k ~ N(0, sigma^2 I),
// with B the model field (NED), R_s the mount (sensor to vehicle: a standard rotation of
// ArduPilot's list times a small extra rotation), A a symmetric soft iron near the identity
// (sensor frame), b the hard iron, c the current coefficient (field per ampere, sensor frame),
// d the temperature coefficient (field per kelvin, sensor frame). The true M of the vector fit
// is A R_s'.
//
// What the log holds beside the readings (each the true attitude with its own error):
// - `logged`: each Euler angle off by N(0, attitude_error_deg^2), independently per sample;
// - `logged_drift`: the same, with a yaw error growing linearly from 0 to yaw_drift_deg;
// - `logged_mag_yaw`: the tilt of `logged`, the yaw of a simple estimator that blends the gyro
//   with the heading of this magnetometer (complementary filter, time constant
//   mag_yaw_time_constant_s), read through the calibration the vehicle flew with: the standard
//   rotation, the hard iron off by `old_hard_iron_error` of |B| per axis, no soft iron, no
//   current or temperature term;
// - `logged_course`: the tilt of `logged`, the yaw from the GPS course in straight flight (calm
//   air: course = heading, off by N(0, course_error_deg^2) per leg), carried through the turns by
//   the gyro (bias gyro_bias_deg_s). Fixed-wing flights only (a hovering multirotor has no
//   course): empty for a multirotor.
#pragma once

#include "magcal/attitude/rotations.hpp"
#include "magcal/core/constants.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

namespace magcal::sim {

enum class FlightKind : std::uint8_t {
  /// Straight legs (level, climbing, descending) joined by coordinated turns banked 15-30 deg.
  FixedWing,
  /// Hover with yaw spins, climbs and short tilted dashes.
  MultirotorHover,
};

struct FlightOptions {
  FlightKind kind = FlightKind::FixedWing;
  std::uint64_t seed = 1;
  double duration_s = 480;
  double rate_hz = 10;
  /// Model field, NED (nT).
  Eigen::Vector3d field_ned = Eigen::Vector3d(21000, 1500, 44000);
  /// Noise per axis as a fraction of |B|.
  double noise_fraction = 0.005;
  /// |c| i_max as a fraction of |B| (the current's field at the largest current).
  double current_fraction = 0.3;
  double max_current_a = 40;
  /// Temperature ramp over the flight (K), and the largest |d_j| (nT/K).
  double temperature_rise_k = 20;
  double temperature_coefficient_max = 150;
  double attitude_error_deg = 0.3;
  double yaw_drift_deg = 3;
  /// The mount: ArduPilot's enum value, and the extra rotation about a random axis (deg).
  int mount_rotation = 0;
  double mount_extra_deg = 2;
  /// Soft iron: eigenvalues of A within 1 +- this, off-diagonals up to soft_iron_offdiag.
  double soft_iron_scale = 0.08;
  double soft_iron_offdiag = 0.04;
  /// Hard iron: each component uniform in +- this fraction of |B|.
  double hard_iron_fraction = 0.5;
  double old_hard_iron_error = 0.1;
  double mag_yaw_time_constant_s = 5;
  double course_error_deg = 0.5;
  double gyro_bias_deg_s = 0.005;
};

struct FlightTruth {
  Eigen::Matrix3d soft_iron = Eigen::Matrix3d::Identity();  ///< A (sensor frame, symmetric)
  Eigen::Matrix3d mount = Eigen::Matrix3d::Identity();      ///< R_s, sensor to vehicle
  int mount_standard = 0;                                   ///< its standard part (ArduPilot)
  Eigen::Vector3d hard_iron = Eigen::Vector3d::Zero();
  Eigen::Vector3d current = Eigen::Vector3d::Zero();      ///< c, nT/A, sensor frame
  Eigen::Vector3d temperature = Eigen::Vector3d::Zero();  ///< d, nT/K, sensor frame
  double reference_temperature = 20;                     ///< T_0 (deg C)
  /// M = A R_s' of the vector fit.
  Eigen::Matrix3d m() const { return soft_iron * mount.transpose(); }
};

struct Flight {
  FlightTruth truth;
  Eigen::Vector3d field_ned = Eigen::Vector3d::Zero();
  std::vector<double> time, throttle, current, temperature;
  std::vector<Eigen::Vector3d> readings;  ///< with noise
  std::vector<Eigen::Vector3d> clean;     ///< the same, noise-free
  std::vector<Eigen::Matrix3d> attitude, logged, logged_drift, logged_mag_yaw, logged_course;
  std::vector<char> straight;  ///< 1 in straight, unaccelerated flight (GPS course = heading)
  std::size_t size() const { return time.size(); }
};

namespace detail {
inline Eigen::Matrix3d euler(double roll, double pitch, double yaw) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}
/// Roll, pitch, yaw (rad) of R = Rz Ry Rx.
inline Eigen::Vector3d euler_of(const Eigen::Matrix3d& r) {
  return Eigen::Vector3d(std::atan2(r(2, 1), r(2, 2)), std::asin(std::clamp(-r(2, 0), -1.0, 1.0)),
                         std::atan2(r(1, 0), r(0, 0)));
}
inline double wrap_pi(double a) { return std::remainder(a, 2 * pi<double>); }

struct Knot {  // the commanded state of one sample
  double roll, pitch, yaw_rate, throttle;
  bool straight;
};
}  // namespace detail

/// A simulated flight (FlightOptions), deterministic for a given seed.
inline Flight simulate_flight(const FlightOptions& o) {
  using detail::Knot;
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  std::normal_distribution<double> gauss(0.0, 1.0);
  const double field = o.field_ned.norm();
  const double dt = 1.0 / o.rate_hz;
  const std::size_t n = static_cast<std::size_t>(o.duration_s * o.rate_hz);

  Flight f;
  f.field_ned = o.field_ned;
  FlightTruth& t = f.truth;
  // Soft iron: a symmetric A = Q diag(1 + e) Q' with off-diagonal part bounded.
  {
    Eigen::Matrix3d a = Eigen::Matrix3d::Identity();
    for (int i = 0; i < 3; ++i) a(i, i) += o.soft_iron_scale * (2 * uni(rng) - 1);
    for (int i = 0; i < 3; ++i)
      for (int j = i + 1; j < 3; ++j) a(i, j) = a(j, i) = o.soft_iron_offdiag * (2 * uni(rng) - 1);
    t.soft_iron = a;
  }
  std::size_t count = 0;
  const StandardRotation* list = standard_rotations(Autopilot::ArduPilot, count);
  t.mount_standard = o.mount_rotation;
  Eigen::Vector3d axis(gauss(rng), gauss(rng), gauss(rng));
  axis.normalize();
  t.mount = rotation_matrix<double>(list[std::min<std::size_t>(std::size_t(o.mount_rotation), count - 1)]) *
            Eigen::AngleAxisd(deg_to_rad(o.mount_extra_deg), axis).toRotationMatrix();
  for (int i = 0; i < 3; ++i) t.hard_iron(i) = o.hard_iron_fraction * field * (2 * uni(rng) - 1);
  Eigen::Vector3d cdir(gauss(rng), gauss(rng), gauss(rng));
  t.current = cdir.normalized() * (o.current_fraction * field / o.max_current_a);
  for (int i = 0; i < 3; ++i)
    t.temperature(i) = o.temperature_coefficient_max * (2 * uni(rng) - 1);
  t.reference_temperature = 20;

  // The commanded motion, one knot per sample.
  std::vector<Knot> plan;
  plan.reserve(n);
  auto hold = [&](double seconds, Knot k) {
    for (std::size_t s = 0; s < std::size_t(seconds * o.rate_hz) && plan.size() < n; ++s) plan.push_back(k);
  };
  const double g = 9.80665, speed = 20;
  while (plan.size() < n) {
    if (o.kind == FlightKind::FixedWing) {
      // A straight leg: level, climbing or descending.
      const double r = uni(rng);
      const double pitch = r < 0.4 ? 0.0 : (r < 0.7 ? deg_to_rad(8.0) : deg_to_rad(-5.0));
      const double thr = r < 0.4 ? 0.5 : (r < 0.7 ? 0.9 : 0.15);
      hold(15 + 15 * uni(rng), Knot{0, pitch, 0, thr, true});
      // A coordinated turn, banked 15-30 deg, through 90-270 deg, either way.
      const double bank = deg_to_rad(15 + 15 * uni(rng)) * (uni(rng) < 0.5 ? -1 : 1);
      const double rate = g * std::tan(bank) / speed;
      const double turn = deg_to_rad(90 + 180 * uni(rng));
      const double roll_in = 2.0;  // s, roll in and out linearly
      for (double s = 0; s < roll_in; s += dt)
        plan.push_back(Knot{bank * s / roll_in, deg_to_rad(2.0), rate * s / roll_in, 0.6, false});
      hold(turn / std::abs(rate), Knot{bank, deg_to_rad(3.0), rate, 0.65, false});
      for (double s = 0; s < roll_in; s += dt)
        plan.push_back(Knot{bank * (1 - s / roll_in), deg_to_rad(2.0), rate * (1 - s / roll_in), 0.6, false});
    } else {
      const double r = uni(rng);
      if (r < 0.35) {  // hover, then a spin of 360 deg at 30-60 deg/s either way
        hold(5 + 5 * uni(rng), Knot{0, 0, 0, 0.55, false});
        const double rate = deg_to_rad(30 + 30 * uni(rng)) * (uni(rng) < 0.5 ? -1 : 1);
        hold(2 * pi<double> / std::abs(rate), Knot{0, 0, rate, 0.57, false});
      } else if (r < 0.55) {  // climb or descend
        const bool up = uni(rng) < 0.5;
        hold(4 + 4 * uni(rng), Knot{0, 0, 0, up ? 0.85 : 0.3, false});
      } else {  // a tilted dash: 10-25 deg of pitch or roll, with a slow yaw
        const double tilt = deg_to_rad(10 + 15 * uni(rng)) * (uni(rng) < 0.5 ? -1 : 1);
        const bool pitch_dash = uni(rng) < 0.5;
        hold(3 + 3 * uni(rng), Knot{pitch_dash ? 0 : tilt, pitch_dash ? tilt : 0,
                                    deg_to_rad(20.0) * (uni(rng) - 0.5), 0.75, false});
      }
    }
  }
  plan.resize(n);

  // Smooth the commanded roll and pitch (first order, 0.5 s) and integrate the yaw.
  const double alpha = dt / (0.5 + dt);
  double roll = 0, pitch = 0, yaw = 2 * pi<double> * uni(rng), thr = plan[0].throttle;
  double temp = t.reference_temperature;
  // Logged-yaw estimators' states.
  const double decl = std::atan2(o.field_ned(1), o.field_ned(0));
  const Eigen::Vector3d old_hard_iron =
      t.hard_iron + o.old_hard_iron_error * field * Eigen::Vector3d(2 * uni(rng) - 1, 2 * uni(rng) - 1, 2 * uni(rng) - 1);
  const Eigen::Matrix3d standard = rotation_matrix<double>(list[std::min<std::size_t>(std::size_t(o.mount_rotation), count - 1)]);
  double mag_yaw = yaw, course_yaw = yaw, course_err = 0;
  bool was_straight = false;
  const double k_mag = dt / o.mag_yaw_time_constant_s;
  const double sigma = o.noise_fraction * field;
  f.time.reserve(n);
  for (std::size_t k = 0; k < n; ++k) {
    const Knot& c = plan[k];
    roll += alpha * (c.roll - roll);
    pitch += alpha * (c.pitch - pitch);
    const double yaw_prev = yaw;
    yaw = detail::wrap_pi(yaw + c.yaw_rate * dt);
    thr += alpha * (c.throttle - thr);
    temp = t.reference_temperature + o.temperature_rise_k * double(k) / double(n);
    const double current = o.max_current_a * std::pow(std::clamp(thr, 0.0, 1.0), 1.5) + 0.3 * gauss(rng);

    const Eigen::Matrix3d r_true = detail::euler(roll, pitch, yaw);
    const Eigen::Vector3d body = r_true.transpose() * o.field_ned;
    const Eigen::Vector3d clean = t.soft_iron * (t.mount.transpose() * body) + t.hard_iron +
                                  t.current * current + t.temperature * (temp - t.reference_temperature);
    const Eigen::Vector3d noisy = clean + sigma * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng));

    const double e = deg_to_rad(o.attitude_error_deg);
    const double lr = roll + e * gauss(rng), lp = pitch + e * gauss(rng), ly = yaw + e * gauss(rng);
    const double drift = deg_to_rad(o.yaw_drift_deg) * double(k) / double(n);

    // The magnetometer's own yaw: its reading through the old calibration, tilt-compensated
    // with the logged roll and pitch, blended with the gyro's yaw increment.
    const Eigen::Vector3d body_mag = standard * (noisy - old_hard_iron);
    const Eigen::Vector3d level = detail::euler(lr, lp, 0.0) * body_mag;
    const double measured = std::atan2(-level(1), level(0)) + decl;
    const double gyro_step = detail::wrap_pi(yaw - yaw_prev) + deg_to_rad(o.gyro_bias_deg_s) * dt;
    mag_yaw = detail::wrap_pi(mag_yaw + gyro_step);
    mag_yaw = detail::wrap_pi(mag_yaw + k_mag * detail::wrap_pi(measured - mag_yaw));
    // GPS course in straight flight (one error per leg), the gyro through the turns.
    if (c.straight) {
      if (!was_straight) course_err = deg_to_rad(o.course_error_deg) * gauss(rng);
      course_yaw = detail::wrap_pi(yaw + course_err);
    } else {
      course_yaw = detail::wrap_pi(course_yaw + gyro_step);
    }
    was_straight = c.straight;

    f.time.push_back(double(k) * dt);
    f.throttle.push_back(thr);
    f.current.push_back(current);
    f.temperature.push_back(temp);
    f.readings.push_back(noisy);
    f.clean.push_back(clean);
    f.attitude.push_back(r_true);
    f.logged.push_back(detail::euler(lr, lp, ly));
    f.logged_drift.push_back(detail::euler(lr, lp, ly + drift));
    f.logged_mag_yaw.push_back(detail::euler(lr, lp, mag_yaw));
    if (o.kind == FlightKind::FixedWing) f.logged_course.push_back(detail::euler(lr, lp, course_yaw));
    f.straight.push_back(c.straight ? 1 : 0);
  }
  return f;
}

}  // namespace magcal::sim
