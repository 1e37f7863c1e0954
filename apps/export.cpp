// magcal export: see export.hpp. The firmware formulas each branch inverts are quoted, with the
// source file they come from, in docs/guide/autopilot-export.md.
#include "export.hpp"

#include <magcal/attitude/rotations.hpp>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace magcal_cli {
namespace {

constexpr double kTeslaPerGauss = 1e-4;
constexpr double kTeslaPerMilligauss = 1e-7;
constexpr double kInt16Max = 32767.0;

const char kAxis[3] = {'X', 'Y', 'Z'};

std::string fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

/// A value as a parameter file holds it: integers without a fraction, floats with enough
/// digits to come back as the same double to about 1e-10.
std::string value_text(const Parameter& p) {
  if (p.integer) return fmt("%.0f", p.value);
  return fmt("%.10g", p.value);
}

/// A float for YAML: always with a point or an exponent, so that a ROS 2 double array never
/// reads as integers.
std::string yaml_float(double v) {
  std::string s = fmt("%.10g", v);
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

ExportResult refuse(std::string reason) {
  ExportResult r;
  r.ok = false;
  r.reason = std::move(reason);
  return r;
}

/// The calibration's offset in `to_tesla` units per data unit, or a reason.
bool unit_factor(const ExportInput& in, const char* firmware, double& tesla, std::string& why) {
  if (in.unit.empty()) {
    why = std::string(firmware) +
          " needs the data's unit: the calibration file has no 'unit'; pass --units nT|uT|mG|G|T";
    return false;
  }
  const auto t = tesla_per_unit(in.unit);
  if (!t) {
    why = "unknown unit '" + in.unit + "' (nT, uT, mG, G or T)";
    return false;
  }
  tesla = *t;
  return true;
}

/// The symmetric part S of W = R S for ArduPilot and PX4, or the reason when R is more than the
/// tolerance (or W mirrors an axis). `carrier` names the parameters that would have to hold R.
bool symmetric_part(const ExportInput& in, const ExportOptions& opt, magcal::Autopilot autopilot,
                    const std::string& params, const std::string& carrier, Eigen::Matrix3d& s,
                    std::vector<std::string>& warnings, std::string& why) {
  Eigen::Matrix3d r;
  if (!polar_decomposition(in.correction, r, s)) {
    why = "the correction's determinant is not positive: it mirrors an axis, which " + params +
          " cannot carry (check the axes' signs in the log)";
    return false;
  }
  const double angle = rotation_angle_deg(r);
  if (angle > opt.rotation_tolerance_deg) {
    const Eigen::Vector3d axis = Eigen::AngleAxisd(r).axis();
    why = "the correction is not symmetric: it holds a rotation of " + fmt("%.3g", angle) + " deg about (" +
          fmt("%.3f", axis(0)) + ", " + fmt("%.3f", axis(1)) + ", " + fmt("%.3f", axis(2)) +
          ") (W = R S), beyond --rotation-tolerance " + fmt("%g", opt.rotation_tolerance_deg) +
          " deg; " + params + " carry only a symmetric matrix: put the mounting rotation in " +
          carrier + " and export a fit without --accel";
    const magcal::NearestRotation near = magcal::nearest_standard_rotation(autopilot, r);
    if (near.best != nullptr && near.runner_up != nullptr)
      why += " (the nearest " + std::string(magcal::to_string(autopilot)) + " standard rotation is " +
             near.best->name + " = " + std::to_string(near.best->value) + ", " +
             fmt("%.3g", near.best_deg) + " deg away; the next " + near.runner_up->name + ", " +
             fmt("%.3g", near.runner_up_deg) + " deg)";
    return false;
  }
  if (angle > 1e-6)
    warnings.push_back("dropped a rotation of " + fmt("%.3g", angle) +
                       " deg from the correction (W = R S, S exported), within --rotation-tolerance");
  return true;
}

std::string header_comment(const ExportInput& in, const std::string& formula) {
  std::string t = "# magcal export: " + formula + "\n";
  t += "# from hard_iron b and correction W (corrected = W (raw - b)), data unit " +
       (in.unit.empty() ? std::string("unknown") : in.unit) + "\n";
  return t;
}

void add_warnings_as_comments(const ExportResult& r, std::string& text) {
  for (const auto& w : r.warnings) text += "# warning: " + w + "\n";
}

ExportResult export_ardupilot(const ExportInput& in, const ExportOptions& opt) {
  const int index = opt.index < 0 ? 1 : opt.index;
  if (index < 1 || index > 3) return refuse("--index must be 1, 2 or 3 for ardupilot (COMPASS_*, *2, *3)");
  const std::string n = index == 1 ? "" : std::to_string(index);
  double tesla = 0;
  std::string why;
  if (!unit_factor(in, "ardupilot", tesla, why)) return refuse(why);
  ExportResult r;
  Eigen::Matrix3d s;
  if (!symmetric_part(in, opt, magcal::Autopilot::ArduPilot, "COMPASS_DIA" + n + "/ODI" + n, "COMPASS_ORIENT" + n +
                      " (external) or AHRS_ORIENTATION (internal)", s, r.warnings, why))
    return refuse(why);
  const double to_mg = tesla / kTeslaPerMilligauss;
  for (int i = 0; i < 3; ++i) {
    const double o = -in.hard_iron(i) * to_mg;
    const std::string name = "COMPASS_OFS" + n + "_" + kAxis[i];
    if (!(std::abs(o) < opt.ardupilot_offs_max))
      return refuse(name + " = " + fmt("%.1f", o) + " mG is beyond COMPASS_OFFS_MAX (" +
                    fmt("%g", opt.ardupilot_offs_max) +
                    " mG), which ArduPilot's calibration and arming checks refuse (--offs-max to change)");
    r.params.push_back({name, o, false});
  }
  for (int i = 0; i < 3; ++i) {
    const std::string name = "COMPASS_DIA" + n + "_" + kAxis[i];
    if (!(s(i, i) > 0.2 && s(i, i) < 5.0))
      return refuse(name + " = " + fmt("%.4g", s(i, i)) +
                    " is outside ArduPilot's bound 0.2 < DIA < 5 (CompassCalibrator fit_acceptable)");
    r.params.push_back({name, s(i, i), false});
  }
  // ODI_X = M(0,1), ODI_Y = M(0,2), ODI_Z = M(1,2).
  const double odi[3] = {s(0, 1), s(0, 2), s(1, 2)};
  for (int i = 0; i < 3; ++i) {
    const std::string name = "COMPASS_ODI" + n + "_" + kAxis[i];
    if (!(std::abs(odi[i]) < 1.0))
      return refuse(name + " = " + fmt("%.4g", odi[i]) +
                    " is outside ArduPilot's bound |ODI| < 1 (CompassCalibrator fit_acceptable)");
    r.params.push_back({name, odi[i], false});
  }
  // The matrix carries the scale: COMPASS_SCALE 1 (inside every valid scale-factor window).
  r.params.push_back({"COMPASS_SCALE" + n, 1.0, false});
  if (std::isfinite(in.field)) {
    const double f = in.field * to_mg;
    if (!(f > 150.0 && f < 950.0))
      r.warnings.push_back("the field is " + fmt("%.0f", f) +
                           " mG, outside the 150-950 mG ArduPilot's calibrator accepts: is the unit right?");
  }
  r.text = header_comment(in, "ArduPilot compass " + std::to_string(index) +
                                  ": field = M * (COMPASS_SCALE" + n + " * (raw + COMPASS_OFS" + n +
                                  ")), offsets in mG,\n"
                                  "# M = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]]"
                                  " (AP_Compass_Backend::correct_field)");
  add_warnings_as_comments(r, r.text);
  for (const auto& p : r.params) r.text += p.name + " " + value_text(p) + "\n";
  r.ok = true;
  return r;
}

ExportResult export_px4(const ExportInput& in, const ExportOptions& opt, bool shell) {
  const int index = opt.index < 0 ? 0 : opt.index;
  if (index < 0 || index > 3) return refuse("--index must be 0, 1, 2 or 3 for px4 (CAL_MAG0 .. CAL_MAG3)");
  const std::string p = "CAL_MAG" + std::to_string(index) + "_";
  double tesla = 0;
  std::string why;
  if (!unit_factor(in, shell ? "px4-shell" : "px4", tesla, why)) return refuse(why);
  ExportResult r;
  Eigen::Matrix3d s;
  if (!symmetric_part(in, opt, magcal::Autopilot::PX4, p + "{X,Y,Z}SCALE/ODIAG", p + "ROT (external) or SENS_BOARD_ROT (internal)", s,
                      r.warnings, why))
    return refuse(why);
  if (opt.device_id) {
    if (*opt.device_id <= 0 || *opt.device_id > 2147483647)
      return refuse("--device-id must be between 1 and 2147483647 (" + p + "ID is an INT32)");
    r.params.push_back({p + "ID", double(*opt.device_id), true});
  }
  if (opt.rotation) {
    if (*opt.rotation < -1)
      return refuse("--rotation must be -1 (internal) or a PX4 rotation number (" + p + "ROT)");
    r.params.push_back({p + "ROT", double(*opt.rotation), true});
  }
  const double to_gauss = tesla / kTeslaPerGauss;
  bool large = false;
  for (int i = 0; i < 3; ++i) {
    const double o = in.hard_iron(i) * to_gauss;
    large = large || std::abs(o) > 1.3;
    r.params.push_back({p + kAxis[i] + "OFF", o, false});
  }
  for (int i = 0; i < 3; ++i) r.params.push_back({p + kAxis[i] + "SCALE", s(i, i), false});
  // XODIAG = S(0,1), YODIAG = S(0,2), ZODIAG = S(1,2) (Magnetometer::set_offdiagonal).
  const double odiag[3] = {s(0, 1), s(0, 2), s(1, 2)};
  for (int i = 0; i < 3; ++i) r.params.push_back({p + kAxis[i] + "ODIAG", odiag[i], false});
  if (large)
    r.warnings.push_back("an offset is beyond 1.3 G, for which PX4's calibration warns of large offsets"
                         " (the sensor may saturate)");
  if (shell) {
    for (const auto& w : r.warnings) r.text += "echo \"warning: " + w + "\"\n";
    for (const auto& q : r.params) r.text += "param set " + q.name + " " + value_text(q) + "\n";
  } else {
    if (opt.sys_id < 1 || opt.sys_id > 255) return refuse("--sys-id must be a MAVLink system id, 1 to 255");
    const std::string sys = std::to_string(opt.sys_id);
    r.text = "# Onboard parameters for Vehicle " + sys + "\n#\n";
    r.text += header_comment(in, "PX4 " + p + "*: data = rotation * (S * (raw - OFF)), offsets in gauss,\n"
                                 "# S = [[XSCALE, XODIAG, YODIAG], [XODIAG, YSCALE, ZODIAG], [YODIAG, ZODIAG, ZSCALE]]"
                                 " (calibration::Magnetometer::Correct)");
    add_warnings_as_comments(r, r.text);
    r.text += "#\n# Vehicle-Id Component-Id Name Value Type\n";
    for (const auto& q : r.params)
      r.text += sys + "\t1\t" + q.name + "\t" + value_text(q) + "\t" + (q.integer ? "6" : "9") + "\n";
  }
  r.ok = true;
  return r;
}

/// Counts per data unit for Betaflight and iNav, or a reason.
bool counts_per_unit(const ExportInput& in, const ExportOptions& opt, const char* firmware, const char* what,
                     double& per_unit, std::string& why) {
  double tesla = 0;
  if (!unit_factor(in, firmware, tesla, why)) return false;
  if (!(std::isfinite(opt.lsb_per_gauss) && opt.lsb_per_gauss > 0)) {
    why = std::string(firmware) + " needs --lsb-per-gauss (the sensor's counts per gauss): " + what +
          " is in the sensor's raw counts";
    return false;
  }
  per_unit = opt.lsb_per_gauss * tesla / kTeslaPerGauss;
  return true;
}

bool int16_count(const std::string& name, double v, std::int64_t& out, std::string& why) {
  const double rounded = std::round(v);
  if (!(std::abs(rounded) <= kInt16Max)) {
    why = name + " = " + fmt("%.0f", rounded) + " counts is outside the int16 range the firmware stores";
    return false;
  }
  out = static_cast<std::int64_t>(rounded);
  return true;
}

ExportResult export_betaflight(const ExportInput& in, const ExportOptions& opt) {
  double per_unit = 0;
  std::string why;
  if (!counts_per_unit(in, opt, "betaflight", "mag_calibration", per_unit, why)) return refuse(why);
  ExportResult r;
  const Eigen::Matrix3d w = in.correction;
  const double det = w.determinant();
  if (!(det > 0))
    return refuse("the correction's determinant is not positive: it mirrors an axis (check the axes' signs)");
  const double dev = (w / std::cbrt(det) - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (dev > opt.soft_iron_tolerance) {
    if (!opt.offsets_only)
      return refuse("betaflight carries offsets only (mag_calibration) and this correction is " +
                    fmt("%.3g", dev) + " from a scaled identity (max |W / det(W)^(1/3) - I|), beyond"
                    " --soft-iron-tolerance " + fmt("%g", opt.soft_iron_tolerance) +
                    ": pass --offsets-only to drop the soft iron");
    r.warnings.push_back("--offsets-only: the soft iron (" + fmt("%.3g", dev) +
                         " from a scaled identity) is dropped; headings keep its error");
  }
  std::int64_t z[3];
  for (int i = 0; i < 3; ++i)
    if (!int16_count(std::string("mag_calibration ") + kAxis[i], in.hard_iron(i) * per_unit, z[i], why))
      return refuse(why);
  for (int i = 0; i < 3; ++i)
    r.params.push_back({std::string("mag_calibration_") + char('x' + i), double(z[i]), true});
  r.text = header_comment(in, "Betaflight: magADC = aligned raw - mag_calibration, in counts"
                              " (src/main/sensors/compass.c compassUpdate)");
  r.text += "# counts per gauss " + fmt("%g", opt.lsb_per_gauss) + "\n";
  add_warnings_as_comments(r, r.text);
  r.text += "set mag_calibration = " + std::to_string(z[0]) + "," + std::to_string(z[1]) + "," +
            std::to_string(z[2]) + "\nsave\n";
  r.ok = true;
  return r;
}

ExportResult export_inav(const ExportInput& in, const ExportOptions& opt) {
  double per_unit = 0;
  std::string why;
  if (!counts_per_unit(in, opt, "inav", "magzero", per_unit, why)) return refuse(why);
  ExportResult r;
  const Eigen::Matrix3d w = in.correction;
  double dev = 0;
  bool positive = true;
  for (int i = 0; i < 3; ++i) positive = positive && w(i, i) > 0;
  if (positive) {
    for (int i = 0; i < 3; ++i)
      for (int k = 0; k < 3; ++k)
        if (i != k) dev = std::max(dev, std::abs(w(i, k)) / std::sqrt(w(i, i) * w(k, k)));
  }
  if (!opt.offsets_only) {
    if (!positive) return refuse("the correction has a diagonal entry that is not positive: maggain cannot carry it");
    if (dev > opt.soft_iron_tolerance)
      return refuse("inav carries per-axis offsets and gains only (magzero, maggain) and this correction's"
                    " off-diagonal part is " + fmt("%.3g", dev) + " of its diagonal, beyond"
                    " --soft-iron-tolerance " + fmt("%g", opt.soft_iron_tolerance) +
                    ": pass --offsets-only to export the offsets alone");
    if (!(std::isfinite(in.field) && in.field > 0))
      return refuse("inav's maggain needs the field strength: the calibration file has no 'field'");
  } else {
    r.warnings.push_back("--offsets-only: maggain is left as it is and the correction matrix is dropped");
  }
  std::int64_t z[3];
  for (int i = 0; i < 3; ++i)
    if (!int16_count(std::string("magzero_") + char('x' + i), in.hard_iron(i) * per_unit, z[i], why))
      return refuse(why);
  for (int i = 0; i < 3; ++i) r.params.push_back({std::string("magzero_") + char('x' + i), double(z[i]), true});
  if (!opt.offsets_only) {
    // (raw - zero) * 1024 / gain = 1024 W_ii (h - b)_i / F: gain = F W_ii^-1 in counts.
    for (int i = 0; i < 3; ++i) {
      std::int64_t g = 0;
      const std::string name = std::string("maggain_") + char('x' + i);
      if (!int16_count(name, in.field * per_unit / w(i, i), g, why)) return refuse(why);
      if (g < 1) return refuse(name + " rounds to " + std::to_string(g) + ": the gain must be at least 1 count");
      r.params.push_back({name, double(g), true});
    }
  }
  r.text = header_comment(in, "iNav: magADC = (raw - magzero) * 1024 / maggain, then the alignment"
                              " (src/main/sensors/compass.c compassUpdate)");
  r.text += "# counts per gauss " + fmt("%g", opt.lsb_per_gauss) + "\n";
  add_warnings_as_comments(r, r.text);
  for (const auto& q : r.params) r.text += "set " + q.name + " = " + value_text(q) + "\n";
  r.text += "save\n";
  r.ok = true;
  return r;
}

ExportResult export_ros2(const ExportInput& in, const ExportOptions& opt) {
  const Eigen::Index dim = in.hard_iron.size();
  ExportResult r;
  double factor = 1.0;
  std::string unit = in.unit.empty() ? "unknown" : in.unit;
  if (!in.unit.empty()) {
    const auto t = tesla_per_unit(in.unit);
    if (!t) return refuse("unknown unit '" + in.unit + "' (nT, uT, mG, G or T)");
    factor = *t;  // sensor_msgs/MagneticField is in tesla
    unit = "T";
  } else {
    r.warnings.push_back("the data's unit is not known: the offsets are written in it (unit: unknown)");
  }
  if (opt.ros_node.empty() || opt.ros_node.find_first_of(":#\n\"'") != std::string::npos)
    return refuse("--node must be a ROS 2 node name (or /**) without ':', '#' or quotes");
  std::string t = header_comment(in, "ROS 2 parameters: corrected = soft_iron_matrix * (raw - hard_iron_offset),\n"
                                     "# soft_iron_matrix row-major, " + std::to_string(dim) + " x " +
                                     std::to_string(dim) + ", hard_iron_offset and the corrected field in `unit`");
  add_warnings_as_comments(r, t);
  t += opt.ros_node + ":\n  ros__parameters:\n    magnetometer_calibration:\n";
  t += "      unit: \"" + unit + "\"\n";
  t += "      dim: " + std::to_string(dim) + "\n";
  t += "      hard_iron_offset: [";
  for (Eigen::Index i = 0; i < dim; ++i) {
    const double v = in.hard_iron(i) * factor;
    t += (i ? ", " : "") + yaml_float(v);
    r.params.push_back({std::string("hard_iron_offset_") + char('x' + i), v, false});
  }
  t += "]\n      soft_iron_matrix: [";
  for (Eigen::Index i = 0; i < dim; ++i)
    for (Eigen::Index k = 0; k < dim; ++k) {
      t += (i || k ? ", " : "") + yaml_float(in.correction(i, k));
      r.params.push_back({"soft_iron_matrix_" + std::to_string(i) + std::to_string(k), in.correction(i, k), false});
    }
  t += "]\n";
  r.text = t;
  r.ok = true;
  return r;
}

}  // namespace

bool parse_firmware(const std::string& name, Firmware& out) {
  if (name == "ardupilot") out = Firmware::ArduPilot;
  else if (name == "px4") out = Firmware::PX4;
  else if (name == "px4-shell") out = Firmware::PX4Shell;
  else if (name == "betaflight") out = Firmware::Betaflight;
  else if (name == "inav") out = Firmware::INav;
  else if (name == "ros2") out = Firmware::Ros2;
  else return false;
  return true;
}

const char* firmware_name(Firmware f) {
  switch (f) {
    case Firmware::ArduPilot: return "ardupilot";
    case Firmware::PX4: return "px4";
    case Firmware::PX4Shell: return "px4-shell";
    case Firmware::Betaflight: return "betaflight";
    case Firmware::INav: return "inav";
    case Firmware::Ros2: return "ros2";
  }
  return "?";
}

std::optional<double> tesla_per_unit(const std::string& unit) {
  if (unit == "nT") return 1e-9;
  if (unit == "uT") return 1e-6;
  if (unit == "mG") return kTeslaPerMilligauss;
  if (unit == "G") return kTeslaPerGauss;
  if (unit == "T") return 1.0;
  return std::nullopt;
}

bool polar_decomposition(const Eigen::Matrix3d& w, Eigen::Matrix3d& r, Eigen::Matrix3d& s) {
  if (!w.allFinite() || !(w.determinant() > 0)) return false;
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(w, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d& u = svd.matrixU();
  const Eigen::Matrix3d& v = svd.matrixV();
  // det(W) > 0, so det(U V^T) = +1: a proper rotation.
  r = u * v.transpose();
  s = v * svd.singularValues().asDiagonal() * v.transpose();
  s = 0.5 * (s + s.transpose());  // exactly symmetric, as the firmware's matrix is
  return true;
}

double rotation_angle_deg(const Eigen::Matrix3d& r) {
  return Eigen::AngleAxisd(r).angle() * 180.0 / 3.14159265358979323846;
}

ExportResult export_calibration(const ExportInput& in, const ExportOptions& opt) {
  const Eigen::Index dim = in.hard_iron.size();
  if ((dim != 2 && dim != 3) || in.correction.rows() != dim || in.correction.cols() != dim)
    return refuse("the calibration must have a hard iron of 2 or 3 numbers and a matching correction");
  if (!in.hard_iron.allFinite() || !in.correction.allFinite())
    return refuse("the calibration holds non-finite numbers");
  if (!(opt.rotation_tolerance_deg >= 0) || !(opt.soft_iron_tolerance >= 0))
    return refuse("--rotation-tolerance and --soft-iron-tolerance must be non-negative numbers");
  if (!(opt.ardupilot_offs_max > 0)) return refuse("--offs-max must be a positive number of mG");
  if (opt.index >= 0 && opt.to != Firmware::ArduPilot && opt.to != Firmware::PX4 && opt.to != Firmware::PX4Shell)
    return refuse(std::string("--index is for ardupilot and px4; ") + firmware_name(opt.to) + " has one compass");
  if (opt.to != Firmware::Ros2 && dim != 3)
    return refuse(std::string("a 2-D calibration cannot be exported to ") + firmware_name(opt.to) +
                  ": its compass calibration is 3-D (fit a 3-axis log with --dim 3)");
  switch (opt.to) {
    case Firmware::ArduPilot: return export_ardupilot(in, opt);
    case Firmware::PX4: return export_px4(in, opt, false);
    case Firmware::PX4Shell: return export_px4(in, opt, true);
    case Firmware::Betaflight: return export_betaflight(in, opt);
    case Firmware::INav: return export_inav(in, opt);
    case Firmware::Ros2: return export_ros2(in, opt);
  }
  return refuse("unknown firmware");
}

}  // namespace magcal_cli
