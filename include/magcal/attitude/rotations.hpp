// magcal: the autopilots' standard sensor rotations, and the one nearest a given rotation.
//
// ArduPilot (COMPASS_ORIENTn, AHRS_ORIENTATION; enum Rotation in libraries/AP_Math/rotations.h
// at 08b63b03a3f4a52b792765e820b4a416adfec412) and PX4 (CAL_MAGn_ROT, SENS_BOARD_ROT; enum
// Rotation and rot_lookup[] in src/lib/conversion/rotation.h at
// 019b565433800f9b56cd0fb51dc93777c3a79d56) name a sensor's mounting by an enum value whose
// rotation is given by Euler angles in degrees. Both take the matrix as
//     R = Rz(yaw) Ry(pitch) Rx(roll),
// and apply it to the sensor's reading to give the vehicle-frame vector (ArduPilot's
// Vector3::rotate() equals Matrix3::from_euler(roll, pitch, yaw) times the vector, which its
// rotation tests check; PX4's get_rot_matrix() is Dcmf(Eulerf(roll, pitch, yaw))). The two lists
// agree up to value 40; from 41 they differ. One entry differs in its angles: value 38 is roll
// 90, pitch 68.8, yaw 293.3 in ArduPilot (its tests' angles) and 90, 68, 293 in PX4's table.
// The tables hold only the facts (value, name, angles); nothing here is either project's code.
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <cstddef>

namespace magcal {

enum class Autopilot { ArduPilot, PX4 };

constexpr const char* to_string(Autopilot a) noexcept {
  return a == Autopilot::ArduPilot ? "ArduPilot" : "PX4";
}

/// One standard rotation: its enum value and name in the autopilot's source, and its Euler
/// angles (degrees).
struct StandardRotation {
  int value;
  const char* name;
  double roll_deg, pitch_deg, yaw_deg;
};

namespace detail {
// Values 0-37: the same names and angles in both lists.
inline constexpr StandardRotation kCommonRotations[] = {
    {0, "ROTATION_NONE", 0, 0, 0},
    {1, "ROTATION_YAW_45", 0, 0, 45},
    {2, "ROTATION_YAW_90", 0, 0, 90},
    {3, "ROTATION_YAW_135", 0, 0, 135},
    {4, "ROTATION_YAW_180", 0, 0, 180},
    {5, "ROTATION_YAW_225", 0, 0, 225},
    {6, "ROTATION_YAW_270", 0, 0, 270},
    {7, "ROTATION_YAW_315", 0, 0, 315},
    {8, "ROTATION_ROLL_180", 180, 0, 0},
    {9, "ROTATION_ROLL_180_YAW_45", 180, 0, 45},
    {10, "ROTATION_ROLL_180_YAW_90", 180, 0, 90},
    {11, "ROTATION_ROLL_180_YAW_135", 180, 0, 135},
    {12, "ROTATION_PITCH_180", 0, 180, 0},
    {13, "ROTATION_ROLL_180_YAW_225", 180, 0, 225},
    {14, "ROTATION_ROLL_180_YAW_270", 180, 0, 270},
    {15, "ROTATION_ROLL_180_YAW_315", 180, 0, 315},
    {16, "ROTATION_ROLL_90", 90, 0, 0},
    {17, "ROTATION_ROLL_90_YAW_45", 90, 0, 45},
    {18, "ROTATION_ROLL_90_YAW_90", 90, 0, 90},
    {19, "ROTATION_ROLL_90_YAW_135", 90, 0, 135},
    {20, "ROTATION_ROLL_270", 270, 0, 0},
    {21, "ROTATION_ROLL_270_YAW_45", 270, 0, 45},
    {22, "ROTATION_ROLL_270_YAW_90", 270, 0, 90},
    {23, "ROTATION_ROLL_270_YAW_135", 270, 0, 135},
    {24, "ROTATION_PITCH_90", 0, 90, 0},
    {25, "ROTATION_PITCH_270", 0, 270, 0},
    {26, "ROTATION_PITCH_180_YAW_90", 0, 180, 90},
    {27, "ROTATION_PITCH_180_YAW_270", 0, 180, 270},
    {28, "ROTATION_ROLL_90_PITCH_90", 90, 90, 0},
    {29, "ROTATION_ROLL_180_PITCH_90", 180, 90, 0},
    {30, "ROTATION_ROLL_270_PITCH_90", 270, 90, 0},
    {31, "ROTATION_ROLL_90_PITCH_180", 90, 180, 0},
    {32, "ROTATION_ROLL_270_PITCH_180", 270, 180, 0},
    {33, "ROTATION_ROLL_90_PITCH_270", 90, 270, 0},
    {34, "ROTATION_ROLL_180_PITCH_270", 180, 270, 0},
    {35, "ROTATION_ROLL_270_PITCH_270", 270, 270, 0},
    {36, "ROTATION_ROLL_90_PITCH_180_YAW_90", 90, 180, 90},
    {37, "ROTATION_ROLL_90_YAW_270", 90, 0, 270},
};
// From 38 on, each list's own (value 38: ArduPilot's tests' angles, PX4's rot_lookup[]).
inline constexpr StandardRotation kArduPilotFrom38[] = {
    {38, "ROTATION_ROLL_90_PITCH_68_YAW_293", 90, 68.8, 293.3},
    {39, "ROTATION_PITCH_315", 0, 315, 0},
    {40, "ROTATION_ROLL_90_PITCH_315", 90, 315, 0},
    {41, "ROTATION_PITCH_7", 0, 7, 0},
};
inline constexpr StandardRotation kPx4From38[] = {
    {38, "ROTATION_ROLL_90_PITCH_68_YAW_293", 90, 68, 293},
    {39, "ROTATION_PITCH_315", 0, 315, 0},
    {40, "ROTATION_ROLL_90_PITCH_315", 90, 315, 0},
    {41, "ROTATION_ROLL_270_YAW_180", 270, 0, 180},
    {42, "ROTATION_ROLL_270_YAW_270", 270, 0, 270},
    {43, "ROTATION_PITCH_90_YAW_180", 0, 90, 180},
    {44, "ROTATION_PITCH_9_YAW_180", 0, 9, 180},
    {45, "ROTATION_PITCH_45", 0, 45, 0},
    {46, "ROTATION_ROLL_270_YAW_225", 270, 0, 225},
    {47, "ROTATION_ROLL_270_YAW_315", 270, 0, 315},
};

/// A whole list: the common rows, then the list's own.
struct RotationList {
  StandardRotation rows[48];
  std::size_t size;
};
template <std::size_t N>
constexpr RotationList rotation_list(const StandardRotation (&own)[N]) noexcept {
  RotationList out{};
  constexpr std::size_t common = sizeof(kCommonRotations) / sizeof(StandardRotation);
  static_assert(common + N <= sizeof(out.rows) / sizeof(StandardRotation), "list too long");
  for (std::size_t i = 0; i < common; ++i) out.rows[i] = kCommonRotations[i];
  for (std::size_t i = 0; i < N; ++i) out.rows[common + i] = own[i];
  out.size = common + N;
  return out;
}
inline constexpr RotationList kArduPilotRotations = rotation_list(kArduPilotFrom38);
inline constexpr RotationList kPx4Rotations = rotation_list(kPx4From38);
}  // namespace detail

/// The autopilot's list of standard rotations (in enum order; `count` set to its length).
inline const StandardRotation* standard_rotations(Autopilot a, std::size_t& count) noexcept {
  const detail::RotationList& list =
      a == Autopilot::ArduPilot ? detail::kArduPilotRotations : detail::kPx4Rotations;
  count = list.size;
  return list.rows;
}

/// R = Rz(yaw) Ry(pitch) Rx(roll): sensor frame to vehicle frame.
template <typename Scalar = double>
Eigen::Matrix<Scalar, 3, 3> rotation_matrix(const StandardRotation& s) noexcept {
  const Scalar d = Scalar(3.14159265358979323846) / Scalar(180);
  const Scalar r = Scalar(s.roll_deg) * d, p = Scalar(s.pitch_deg) * d, y = Scalar(s.yaw_deg) * d;
  Eigen::Matrix<Scalar, 3, 3> rx, ry, rz;
  rx << 1, 0, 0, 0, std::cos(r), -std::sin(r), 0, std::sin(r), std::cos(r);
  ry << std::cos(p), 0, std::sin(p), 0, 1, 0, -std::sin(p), 0, std::cos(p);
  rz << std::cos(y), -std::sin(y), 0, std::sin(y), std::cos(y), 0, 0, 0, 1;
  return rz * ry * rx;
}

/// The angle (degrees) of the rotation a' b, the smallest rotation taking `a` to `b`.
template <typename Scalar>
Scalar rotation_distance_deg(const Eigen::Matrix<Scalar, 3, 3>& a,
                             const Eigen::Matrix<Scalar, 3, 3>& b) noexcept {
  const Scalar c = ((a.transpose() * b).trace() - Scalar(1)) / Scalar(2);
  const Scalar clamped = c > Scalar(1) ? Scalar(1) : (c < Scalar(-1) ? Scalar(-1) : c);
  return std::acos(clamped) * Scalar(180) / Scalar(3.14159265358979323846);
}

/// The standard rotation nearest `r` and the runner-up, with their distances (degrees).
/// `best` is nullptr when `r` is not finite.
struct NearestRotation {
  const StandardRotation* best = nullptr;
  double best_deg = 0;
  const StandardRotation* runner_up = nullptr;
  double runner_up_deg = 0;
};

template <typename Scalar>
NearestRotation nearest_standard_rotation(Autopilot a,
                                          const Eigen::Matrix<Scalar, 3, 3>& r) noexcept {
  NearestRotation out;
  if (!r.allFinite()) return out;
  std::size_t n = 0;
  const StandardRotation* list = standard_rotations(a, n);
  for (std::size_t i = 0; i < n; ++i) {
    const double d =
        double(rotation_distance_deg<Scalar>(rotation_matrix<Scalar>(list[i]), r));
    if (out.best == nullptr || d < out.best_deg) {
      out.runner_up = out.best;
      out.runner_up_deg = out.best_deg;
      out.best = &list[i];
      out.best_deg = d;
    } else if (out.runner_up == nullptr || d < out.runner_up_deg) {
      out.runner_up = &list[i];
      out.runner_up_deg = d;
    }
  }
  return out;
}

}  // namespace magcal
