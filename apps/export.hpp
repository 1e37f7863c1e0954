// magcal export: a calibration (hard iron b, correction W: corrected = W (raw - b)) turned into
// an autopilot's parameters, or refused with the reason. Pure conversion, no file access: the
// command (cmd_export.cpp) reads the calibration and writes the text; tests/test_export.cpp
// calls this directly. The firmwares' formulas, parameter names and bounds, with the source
// files they were read from: docs/guide/autopilot-export.md.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

namespace magcal_cli {

enum class Firmware { ArduPilot, PX4, PX4Shell, Betaflight, INav, Ros2 };

/// "ardupilot", "px4", "px4-shell", "betaflight", "inav", "ros2"; false for anything else.
bool parse_firmware(const std::string& name, Firmware& out);
const char* firmware_name(Firmware f);

/// Tesla per unit for "nT", "uT", "mG", "G", "T"; nullopt for anything else.
std::optional<double> tesla_per_unit(const std::string& unit);

/// What export reads from a calibration file.
struct ExportInput {
  Eigen::VectorXd hard_iron;   ///< b, 2 or 3 numbers, in `unit`
  Eigen::MatrixXd correction;  ///< W, dim x dim
  std::string unit;            ///< the data's unit ("" when not known)
  double field = std::numeric_limits<double>::quiet_NaN();  ///< |W (raw - b)|, in `unit`; NaN: not known
};

struct ExportOptions {
  Firmware to = Firmware::ArduPilot;
  /// Compass slot: ArduPilot 1..3 (default 1), PX4 0..3 (default 0); -1: the default.
  int index = -1;
  /// Largest rotation (degrees) in W = R S that may be dropped, S exported alone.
  double rotation_tolerance_deg = 0.1;
  /// ArduPilot's COMPASS_OFFS_MAX (mG): offsets at or beyond it are refused.
  double ardupilot_offs_max = 1800.0;
  std::optional<std::int64_t> device_id;  ///< PX4: CAL_MAGn_ID
  std::optional<int> rotation;            ///< PX4: CAL_MAGn_ROT
  /// PX4 .params: the vehicle's MAVLink system id (QGC loads a file only onto that vehicle).
  int sys_id = 1;
  /// Betaflight, iNav: the sensor's counts per gauss (NaN: not given, refused).
  double lsb_per_gauss = std::numeric_limits<double>::quiet_NaN();
  /// Betaflight, iNav: how far W / det(W)^(1/3) may be from the identity (Betaflight) or from a
  /// diagonal (iNav) when only offsets (and iNav's per-axis gains) can be carried.
  double soft_iron_tolerance = 0.01;
  bool offsets_only = false;  ///< Betaflight, iNav: export the offsets, drop the matrix
  std::string ros_node = "/**";  ///< ROS 2: the node name the parameters are for
};

struct Parameter {
  std::string name;
  double value = 0;
  bool integer = false;  ///< written without a fraction (QGC type 6, INT32)
};

struct ExportResult {
  bool ok = false;
  std::string reason;  ///< why it was refused (one line), when !ok
  std::vector<Parameter> params;
  std::vector<std::string> warnings;  ///< accepted, but worth saying (stderr and comments)
  std::string text;                   ///< the file, when ok
};

/// W = R S: R a rotation, S symmetric positive definite (polar decomposition). false when
/// det(W) <= 0 (no such R).
bool polar_decomposition(const Eigen::Matrix3d& w, Eigen::Matrix3d& r, Eigen::Matrix3d& s);
/// The angle of the rotation `r`, degrees.
double rotation_angle_deg(const Eigen::Matrix3d& r);

/// The parameters of `in` for `opt.to`, rendered as that firmware's file, or the reason why not.
ExportResult export_calibration(const ExportInput& in, const ExportOptions& opt);

}  // namespace magcal_cli
