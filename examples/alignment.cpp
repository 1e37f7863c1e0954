// magcal example: the magnetometer's mounting rotation against the IMU, from the accelerometer
// and gyroscope (alignment.hpp).
//
// The magnetometer is calibrated first (its frame is then its own, unknown to the body); the
// dip between gravity and the field is the same in every attitude, which lets align_with_imu()
// find the rotation from the calibrated magnetometer frame to the accelerometer's, and the
// magnetometer's delay. Simulated here: a board mounted 7 degrees off, turned by hand with rests
// between the turns, at 100 Hz, the magnetometer 20 ms late. Exit 1 if the rotation found is more
// than 4 sigma + 0.2 degrees from the truth.
#include <magcal/magcal.hpp>
#include <magcal/baseline/simulation.hpp>

#include <Eigen/Geometry>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

int main() {
  using magcal::deg_to_rad;
  using magcal::rad_to_deg;
  std::mt19937_64 rng(11);
  std::normal_distribution<double> g(0.0, 1.0);
  const auto truth = magcal::sim::random_soft_iron_truth<3>(20.0, 0.05, 0.9, 1.1, rng);
  const Eigen::Matrix3d mount =
      Eigen::AngleAxisd(deg_to_rad(7.0), Eigen::Vector3d(1, 2, -1).normalized()).toRotationMatrix();
  const double dip = deg_to_rad(60.0), field = 50.0, grav = 9.81, lag = 0.02;
  const Eigen::Vector3d f_ned(std::cos(dip), 0.0, std::sin(dip)), up_ned(0.0, 0.0, -1.0);

  // 4 s of turning, 1 s at rest, for 90 s; attitude integrated at 1 kHz, sampled at 100 Hz.
  auto gate = [](double t) {
    const double p = std::fmod(t, 5.0);
    return p < 4.0 ? std::pow(std::sin(3.14159265358979 * p / 4.0), 2) : 0.0;
  };
  auto rate = [&](double t) -> Eigen::Vector3d {
    return Eigen::Vector3d(1.1 * std::sin(0.8 * t + 0.2), 0.9 * std::sin(1.3 * t + 1.0),
                           1.3 * std::sin(0.6 * t + 2.1)) * gate(t);
  };
  const double h = 0.001;
  const int steps = 90000, every = 10, n = steps / every, delay_steps = int(lag / h);
  std::vector<Eigen::Matrix3d> c(static_cast<std::size_t>(steps + 1), Eigen::Matrix3d::Identity());
  for (int j = 0; j < steps; ++j)
    c[std::size_t(j + 1)] = c[std::size_t(j)] * magcal::detail::so3_exp<double>(rate((j + 0.5) * h) * h);
  Eigen::Matrix3Xd mag(3, n), acc(3, n), gyr(3, n);
  Eigen::VectorXd time(n);
  for (int k = 0; k < n; ++k) {
    const int j = k * every;
    time(k) = j * h;
    const Eigen::Matrix3d& now = c[std::size_t(j)];
    const Eigen::Matrix3d& late = c[std::size_t(std::max(0, j - delay_steps))];
    acc.col(k) = grav * now.transpose() * up_ned + 0.02 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    gyr.col(k) = rate(time(k)) + 0.003 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    mag.col(k) = truth.distortion() * (mount.transpose() * late.transpose() * f_ned * field) +
                 truth.hard_iron() + 0.1 * Eigen::Vector3d(g(rng), g(rng), g(rng));
  }

  // 1. The magnetometer's calibration (no IMU needed).
  const auto cal = magcal::refined_fit<magcal::model::Full>(mag);
  std::printf("calibration: %s\n", cal.reason());
  if (!cal.ok()) return 3;
  // 2. Its rotation into the IMU's frame, with the delay.
  magcal::AlignmentOptions<double> options;
  options.estimate_delay = true;
  const auto a = magcal::align_with_imu<double>(cal.calibration, mag, acc, gyr, time, options);
  std::printf("alignment: %s\n", a.reason());
  if (!a.ok()) return 3;
  const Eigen::Vector3d s = a.rotation_sigma_rad();
  std::printf("rotation %.3f deg about (%.3f %.3f %.3f); 1-sigma per axis %.3f %.3f %.3f deg\n",
              rad_to_deg(a.angle_rad()), a.rotation_vector(0) / a.angle_rad(),
              a.rotation_vector(1) / a.angle_rad(), a.rotation_vector(2) / a.angle_rad(),
              rad_to_deg(s(0)), rad_to_deg(s(1)), rad_to_deg(s(2)));
  std::printf("dip %.3f +- %.3f deg (truth %.1f), delay %.2f +- %.2f ms (truth %.0f)\n",
              rad_to_deg(a.dip_rad), rad_to_deg(a.dip_sigma_rad()), rad_to_deg(dip), 1e3 * a.delay_s,
              1e3 * a.delay_sigma_s(), 1e3 * lag);
  // a.calibration applies both: W' = R W, the field in the body (IMU) frame.
  const Eigen::AngleAxisd e(a.rotation * mount.transpose());
  const Eigen::Vector3d err = e.angle() * e.axis();
  std::printf("error against the true mount %.3f deg\n", rad_to_deg(err.norm()));
  int bad = 0;
  for (int i = 0; i < 3; ++i) bad += !(std::abs(err(i)) <= 4.0 * s(i) + deg_to_rad(0.2));
  return bad == 0 ? 0 : 1;
}
