// Attitudes for the tests of the magnetometer-to-IMU alignment, the tilt smoother and the joint
// refinement (test_alignment.cpp, test_tilt.cpp, test_joint.cpp): rotations and the NED frame's
// gravity and field directions.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cmath>
#include <random>

namespace magcal::test {

/// A rotation uniform on SO(3) (normalised Gaussian quaternion).
inline Eigen::Matrix3d random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::Quaterniond q(g(rng), g(rng), g(rng), g(rng));
  q.normalize();
  return q.toRotationMatrix();
}

inline Eigen::Matrix3d rotation_about(const Eigen::Vector3d& axis, double angle_rad) {
  return Eigen::AngleAxisd(angle_rad, axis.normalized()).toRotationMatrix();
}

/// Small-angle error of an estimated rotation: log(R_est R_true'), body frame (rad).
inline Eigen::Vector3d rotation_error(const Eigen::Matrix3d& est, const Eigen::Matrix3d& truth) {
  const Eigen::AngleAxisd aa(est * truth.transpose());
  return aa.angle() * aa.axis();
}

/// NED: gravity's specific force at rest points up, (0, 0, -1); the field is (cos I, 0, sin I).
inline const Eigen::Vector3d kUpN(0.0, 0.0, -1.0);
inline Eigen::Vector3d field_n(double dip_rad) { return {std::cos(dip_rad), 0.0, std::sin(dip_rad)}; }

}  // namespace magcal::test
