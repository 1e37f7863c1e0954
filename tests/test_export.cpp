// magcal export (apps/export.cpp, apps/cmd_export.cpp): each firmware's file parsed back with
// the small parsers below, the firmware's correction formula applied to raw readings as the
// firmware's source has it (docs/guide/autopilot-export.md), against magcal's own W (raw - b).
// Then the refusals, and the command end to end.
#include "catch.hpp"
#include "cli_support.hpp"

#include "export.hpp"

#include <magcal/core/calibration.hpp>

#include <nlohmann/json.hpp>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

using magcal_cli::ExportInput;
using magcal_cli::ExportOptions;
using magcal_cli::ExportResult;
using magcal_cli::Firmware;
using magcal::test::quote;

namespace {

const std::string kCli = MAGCAL_CLI_PATH;

Eigen::Matrix3d rotation_about(const Eigen::Vector3d& axis, double deg) {
  return Eigen::AngleAxisd(deg * 3.14159265358979323846 / 180.0, axis.normalized()).toRotationMatrix();
}

/// A symmetric positive definite soft iron, a hard iron and the field, in uT.
ExportInput symmetric_calibration() {
  ExportInput in;
  in.hard_iron = Eigen::Vector3d(12.5, -33.0, 41.2);
  Eigen::Matrix3d w;
  w << 1.05, 0.02, -0.01, 0.02, 0.97, 0.015, -0.01, 0.015, 1.01;
  in.correction = w;
  in.unit = "uT";
  in.field = 50.0;
  return in;
}

/// Raw readings of `in` (data unit): m = W^-1 B + b for fields B of strength in.field in
/// directions spread over the sphere.
std::vector<Eigen::Vector3d> raw_readings(const ExportInput& in, int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  const Eigen::Matrix3d a = Eigen::Matrix3d(in.correction).inverse();
  std::vector<Eigen::Vector3d> out;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector3d u = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    out.push_back(a * (in.field * u) + Eigen::Vector3d(in.hard_iron));
  }
  return out;
}

/// magcal's own correction W (m - b), from the library.
Eigen::Vector3d magcal_corrected(const ExportInput& in, const Eigen::Vector3d& m) {
  const magcal::Calibration<double, 3> cal(Eigen::Vector3d(in.hard_iron), Eigen::Matrix3d(in.correction));
  return cal.apply(m);
}

double number(const std::string& s) {
  std::size_t used = 0;
  const double v = std::stod(s, &used);
  REQUIRE(used == s.size());
  return v;
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

/// Mission Planner / MAVProxy .parm: "NAME VALUE" (or "NAME,VALUE"), '#' comments.
std::map<std::string, double> parse_parm(const std::string& text) {
  std::map<std::string, double> out;
  for (auto line : lines_of(text)) {
    if (line.empty() || line[0] == '#') continue;
    for (auto& c : line)
      if (c == ',') c = ' ';
    std::istringstream f(line);
    std::string name, value, extra;
    f >> name >> value;
    REQUIRE(!value.empty());
    REQUIRE(!(f >> extra));
    REQUIRE(out.count(name) == 0);
    out[name] = number(value);
  }
  return out;
}

/// QGroundControl .params: '#' comments, then vehicle, component, name, value, type, tab-separated.
std::map<std::string, double> parse_qgc(const std::string& text, std::map<std::string, int>* types = nullptr) {
  std::map<std::string, double> out;
  bool header = false;
  for (const auto& line : lines_of(text)) {
    if (line == "# Vehicle-Id Component-Id Name Value Type") header = true;
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> f;
    std::string cell;
    std::istringstream in(line);
    while (std::getline(in, cell, '\t')) f.push_back(cell);
    REQUIRE(f.size() == 5);
    CHECK(f[0] == "1");
    CHECK(f[1] == "1");
    const int type = int(number(f[4]));
    CHECK((type == 9 || type == 6));
    if (type == 6) CHECK(f[3].find_first_of(".eE") == std::string::npos);
    out[f[2]] = number(f[3]);
    if (types) (*types)[f[2]] = type;
  }
  CHECK(header);
  return out;
}

/// PX4 shell: "param set NAME VALUE".
std::map<std::string, double> parse_px4_shell(const std::string& text) {
  std::map<std::string, double> out;
  for (const auto& line : lines_of(text)) {
    if (line.rfind("echo ", 0) == 0) continue;
    std::istringstream f(line);
    std::string param, set, name, value, extra;
    f >> param >> set >> name >> value;
    REQUIRE(param == "param");
    REQUIRE(set == "set");
    REQUIRE(!(f >> extra));
    out[name] = number(value);
  }
  return out;
}

/// Betaflight / iNav CLI: "set name = v" or "set name = v1,v2,v3"; '#' comments and "save".
std::map<std::string, std::vector<double>> parse_cli_set(const std::string& text) {
  std::map<std::string, std::vector<double>> out;
  bool saved = false;
  for (const auto& line : lines_of(text)) {
    if (line.empty() || line[0] == '#') continue;
    if (line == "save") {
      saved = true;
      continue;
    }
    REQUIRE(line.rfind("set ", 0) == 0);
    const auto eq = line.find(" = ");
    REQUIRE(eq != std::string::npos);
    const std::string name = line.substr(4, eq - 4);
    std::istringstream values(line.substr(eq + 3));
    std::vector<double> v;
    for (std::string cell; std::getline(values, cell, ',');) {
      v.push_back(number(cell));
      CHECK(v.back() == std::round(v.back()));  // integers
    }
    out[name] = v;
  }
  CHECK(saved);
  return out;
}

/// The ROS 2 YAML's list `key: [a, b, ...]`, and its unit.
std::vector<double> ros_list(const std::string& text, const std::string& key) {
  for (const auto& line : lines_of(text)) {
    const auto at = line.find(key + ": [");
    if (at == std::string::npos) continue;
    const auto open = line.find('[', at), close = line.find(']', at);
    REQUIRE(close != std::string::npos);
    std::vector<double> v;
    std::istringstream cells(line.substr(open + 1, close - open - 1));
    for (std::string cell; std::getline(cells, cell, ',');) {
      while (!cell.empty() && cell[0] == ' ') cell.erase(0, 1);
      CHECK(cell.find_first_of(".eE") != std::string::npos);  // doubles, never integers
      v.push_back(number(cell));
    }
    return v;
  }
  FAIL("no " << key << " in the YAML");
  return {};
}

ExportResult run_export(const ExportInput& in, Firmware to, ExportOptions opt = {}) {
  opt.to = to;
  return magcal_cli::export_calibration(in, opt);
}

// ---- ArduPilot: field = M (scale (raw + ofs)), M symmetric from DIA and ODI, offsets in mG.
Eigen::Vector3d ardupilot_correct(const std::map<std::string, double>& p, const std::string& n,
                                  const Eigen::Vector3d& raw_mg) {
  const auto get = [&](const std::string& k) { return p.at("COMPASS_" + k); };
  const Eigen::Vector3d ofs(get("OFS" + n + "_X"), get("OFS" + n + "_Y"), get("OFS" + n + "_Z"));
  Eigen::Matrix3d m;
  m << get("DIA" + n + "_X"), get("ODI" + n + "_X"), get("ODI" + n + "_Y"),  //
      get("ODI" + n + "_X"), get("DIA" + n + "_Y"), get("ODI" + n + "_Z"),   //
      get("ODI" + n + "_Y"), get("ODI" + n + "_Z"), get("DIA" + n + "_Z");
  Eigen::Vector3d v = raw_mg + ofs;
  const double scale = get("SCALE" + n);
  if (scale > 0) v *= scale;  // 0 (the default) is no scaling
  return m * v;
}

// ---- PX4: data = rotation (S (raw - off)), rotation none here; gauss.
Eigen::Vector3d px4_correct(const std::map<std::string, double>& p, int index, const Eigen::Vector3d& raw_g) {
  const std::string c = "CAL_MAG" + std::to_string(index) + "_";
  const auto get = [&](const std::string& k) { return p.at(c + k); };
  const Eigen::Vector3d off(get("XOFF"), get("YOFF"), get("ZOFF"));
  Eigen::Matrix3d s;
  s << get("XSCALE"), get("XODIAG"), get("YODIAG"),  //
      get("XODIAG"), get("YSCALE"), get("ZODIAG"),   //
      get("YODIAG"), get("ZODIAG"), get("ZSCALE");
  return s * (raw_g - off);
}

}  // namespace

TEST_CASE("export: ardupilot .parm round trip, compass 1 and 2", "[export]") {
  const ExportInput in = symmetric_calibration();
  const auto raw = raw_readings(in, 200, 1);
  for (int index : {1, 2, 3}) {
    ExportOptions opt;
    opt.index = index;
    const ExportResult r = run_export(in, Firmware::ArduPilot, opt);
    REQUIRE(r.ok);
    const auto p = parse_parm(r.text);
    const std::string n = index == 1 ? "" : std::to_string(index);
    CHECK(p.size() == 10);
    REQUIRE(p.count("COMPASS_SCALE" + n) == 1);
    double worst = 0;
    for (const auto& m : raw) {
      const Eigen::Vector3d fw = ardupilot_correct(p, n, 10.0 * m);  // uT -> mG
      worst = std::max(worst, (fw / 10.0 - magcal_corrected(in, m)).norm());
    }
    CHECK(worst < 1e-6 * in.field);
  }
}

TEST_CASE("export: px4 .params and shell round trip", "[export]") {
  const ExportInput in = symmetric_calibration();
  const auto raw = raw_readings(in, 200, 2);
  ExportOptions opt;
  opt.index = 2;
  opt.device_id = 396809;
  const ExportResult r = run_export(in, Firmware::PX4, opt);
  REQUIRE(r.ok);
  std::map<std::string, int> types;
  const auto p = parse_qgc(r.text, &types);
  CHECK(p.at("CAL_MAG2_ID") == 396809);
  CHECK(types.at("CAL_MAG2_ID") == 6);
  CHECK(types.at("CAL_MAG2_XOFF") == 9);
  CHECK(p.count("CAL_MAG2_ROT") == 0);  // left alone unless --rotation
  const ExportResult shell = run_export(in, Firmware::PX4Shell, opt);
  REQUIRE(shell.ok);
  const auto q = parse_px4_shell(shell.text);
  CHECK(q.size() == p.size());
  double worst = 0;
  for (const auto& m : raw) {
    const Eigen::Vector3d want = magcal_corrected(in, m);
    worst = std::max(worst, (px4_correct(p, 2, 0.01 * m) / 0.01 - want).norm());  // uT -> G
    worst = std::max(worst, (px4_correct(q, 2, 0.01 * m) / 0.01 - want).norm());
  }
  CHECK(worst < 1e-6 * in.field);
}

TEST_CASE("export: ros2 YAML round trip, 3-D and 2-D", "[export]") {
  const ExportInput in = symmetric_calibration();
  const ExportResult r = run_export(in, Firmware::Ros2);
  REQUIRE(r.ok);
  CHECK(r.text.find("ros__parameters:") != std::string::npos);
  CHECK(r.text.find("unit: \"T\"") != std::string::npos);
  const auto b = ros_list(r.text, "hard_iron_offset");
  const auto w = ros_list(r.text, "soft_iron_matrix");
  REQUIRE(b.size() == 3);
  REQUIRE(w.size() == 9);
  const Eigen::Vector3d bt(b[0], b[1], b[2]);
  Eigen::Matrix3d wt;
  wt << w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7], w[8];
  double worst = 0;
  for (const auto& m : raw_readings(in, 100, 3))
    worst = std::max(worst, (wt * (1e-6 * m - bt) / 1e-6 - magcal_corrected(in, m)).norm());
  CHECK(worst < 1e-6 * in.field);

  ExportInput flat;
  flat.hard_iron = Eigen::Vector2d(3.0, -4.0);
  flat.correction = Eigen::Matrix2d::Identity();
  flat.unit = "uT";
  const ExportResult r2 = run_export(flat, Firmware::Ros2);
  REQUIRE(r2.ok);
  CHECK(ros_list(r2.text, "hard_iron_offset").size() == 2);
  CHECK(ros_list(r2.text, "soft_iron_matrix").size() == 4);
}

TEST_CASE("export: betaflight offsets within the counts' quantisation", "[export]") {
  ExportInput in = symmetric_calibration();
  const double k = 1.03;
  in.correction = k * Eigen::Matrix3d::Identity();  // soft iron a scalar: nothing lost
  ExportOptions opt;
  opt.lsb_per_gauss = 1090.0;
  const ExportResult r = run_export(in, Firmware::Betaflight, opt);
  REQUIRE(r.ok);
  const auto p = parse_cli_set(r.text);
  REQUIRE(p.count("mag_calibration") == 1);
  const auto& z = p.at("mag_calibration");
  REQUIRE(z.size() == 3);
  const double per_ut = 1090.0 * 0.01;  // counts per uT
  double worst = 0;
  for (const auto& m : raw_readings(in, 200, 4)) {
    Eigen::Vector3d counts = (m * per_ut).array().round();  // what the sensor reports
    const Eigen::Vector3d fw = counts - Eigen::Vector3d(z[0], z[1], z[2]);  // Betaflight's magADC
    // magcal's W (m - b) = k (m - b): Betaflight's direction, scaled by k / counts per uT.
    worst = std::max(worst, (k * fw / per_ut - magcal_corrected(in, m)).cwiseAbs().maxCoeff());
  }
  // Two roundings of half a count each (the reading and mag_calibration) per axis.
  CHECK(worst <= k * 1.0 / per_ut + 1e-9);
  CHECK(worst > 0);  // the quantisation is there: the comparison is not of a value with itself
}

TEST_CASE("export: inav offsets and gains within the counts' quantisation", "[export]") {
  ExportInput in = symmetric_calibration();
  in.correction = Eigen::Vector3d(1.05, 0.97, 1.01).asDiagonal();
  ExportOptions opt;
  opt.lsb_per_gauss = 1090.0;
  const ExportResult r = run_export(in, Firmware::INav, opt);
  REQUIRE(r.ok);
  const auto p = parse_cli_set(r.text);
  const double per_ut = 1090.0 * 0.01;
  Eigen::Vector3d zero, gain;
  for (int i = 0; i < 3; ++i) {
    const std::string a(1, char('x' + i));
    REQUIRE(p.at("magzero_" + a).size() == 1);
    zero(i) = p.at("magzero_" + a)[0];
    gain(i) = p.at("maggain_" + a)[0];
  }
  double worst_rel = 0;
  for (const auto& m : raw_readings(in, 200, 5)) {
    const Eigen::Vector3d counts = (m * per_ut).array().round();
    // iNav: (raw - magzero) * 1024 / maggain in int32 (the division truncates); a field of
    // strength F reads as 1024.
    Eigen::Vector3d fw;
    for (int i = 0; i < 3; ++i) {
      const auto num = static_cast<std::int32_t>(counts(i) - zero(i)) * 1024;
      fw(i) = double(num / static_cast<std::int32_t>(gain(i)));
    }
    const Eigen::Vector3d want = magcal_corrected(in, m) * (1024.0 / in.field);
    for (int i = 0; i < 3; ++i) {
      // Half a count in the reading and in magzero, half a count of maggain, the truncation.
      const double bound =
          1.0 * 1024.0 / gain(i) + std::abs(want(i)) * 0.5 / (gain(i) - 0.5) + 1.0 + 1e-9;
      worst_rel = std::max(worst_rel, std::abs(fw(i) - want(i)) / bound);
    }
  }
  CHECK(worst_rel <= 1.0);
}

TEST_CASE("export: a rotation in W refused for ardupilot and px4, naming it", "[export]") {
  ExportInput in = symmetric_calibration();
  const Eigen::Matrix3d s = in.correction;
  in.correction = rotation_about(Eigen::Vector3d(0.2, -0.3, 1.0), 5.0) * s;
  for (Firmware f : {Firmware::ArduPilot, Firmware::PX4}) {
    const ExportResult r = run_export(in, f);
    REQUIRE_FALSE(r.ok);
    CHECK(r.reason.find("rotation of 5 deg about (0.188, -0.282, 0.941)") != std::string::npos);
    CHECK(r.reason.find(f == Firmware::ArduPilot ? "COMPASS_ORIENT" : "CAL_MAG0_ROT") != std::string::npos);
    CHECK(r.reason.find("standard rotation is ROTATION_NONE = 0, 5 deg away") != std::string::npos);
  }
  // A sensor mounted upside down (roll 180) and 1 degree off: the nearest standard rotation
  // named with its enum value.
  const Eigen::Matrix3d roll180 = Eigen::Vector3d(1, -1, -1).asDiagonal();
  in.correction = roll180 * rotation_about(Eigen::Vector3d(0, 1, 0), 1.0) * s;
  for (Firmware f : {Firmware::ArduPilot, Firmware::PX4}) {
    const ExportResult r = run_export(in, f);
    REQUIRE_FALSE(r.ok);
    INFO(r.reason);
    CHECK(r.reason.find("rotation of 180 deg") != std::string::npos);
    CHECK(r.reason.find("standard rotation is ROTATION_ROLL_180 = 8, 1 deg away") != std::string::npos);
  }
  // Within --rotation-tolerance: exported, S alone, with a warning.
  in.correction = rotation_about(Eigen::Vector3d(1, 0, 0), 0.05) * s;
  const ExportResult r = run_export(in, Firmware::ArduPilot);
  REQUIRE(r.ok);
  REQUIRE(r.warnings.size() == 1);
  CHECK(r.warnings[0].find("rotation of 0.05 deg") != std::string::npos);
  const auto p = parse_parm(r.text);
  CHECK(std::abs(p.at("COMPASS_DIA_X") - s(0, 0)) < 1e-9);
  CHECK(std::abs(p.at("COMPASS_ODI_Z") - s(1, 2)) < 1e-9);
}

TEST_CASE("export: polar decomposition", "[export]") {
  const Eigen::Matrix3d s0 = symmetric_calibration().correction;
  const Eigen::Matrix3d r0 = rotation_about(Eigen::Vector3d(1, 2, 3), 17.0);
  Eigen::Matrix3d r, s;
  REQUIRE(magcal_cli::polar_decomposition(r0 * s0, r, s));
  CHECK((r - r0).norm() < 1e-12);
  CHECK((s - s0).norm() < 1e-12);
  CHECK(std::abs(magcal_cli::rotation_angle_deg(r) - 17.0) < 1e-9);
  Eigen::Matrix3d mirror = s0;
  mirror.row(2) *= -1.0;
  CHECK_FALSE(magcal_cli::polar_decomposition(mirror, r, s));
  const ExportResult refused = run_export({symmetric_calibration().hard_iron, mirror, "uT", 50.0}, Firmware::PX4);
  REQUIRE_FALSE(refused.ok);
  CHECK(refused.reason.find("mirrors an axis") != std::string::npos);
}

TEST_CASE("export: bounds refused naming the parameter and the bound", "[export]") {
  ExportInput in = symmetric_calibration();
  in.hard_iron(1) = -190.0;  // uT: 1900 mG
  ExportResult r = run_export(in, Firmware::ArduPilot);
  REQUIRE_FALSE(r.ok);
  CHECK(r.reason.find("COMPASS_OFS_Y") != std::string::npos);
  CHECK(r.reason.find("COMPASS_OFFS_MAX (1800 mG)") != std::string::npos);
  ExportOptions opt;
  opt.index = 3;
  opt.ardupilot_offs_max = 3000;
  r = run_export(in, Firmware::ArduPilot, opt);
  CHECK(r.ok);  // a larger COMPASS_OFFS_MAX on the vehicle
  opt.ardupilot_offs_max = 1800;
  r = run_export(in, Firmware::ArduPilot, opt);
  REQUIRE_FALSE(r.ok);
  CHECK(r.reason.find("COMPASS_OFS3_Y") != std::string::npos);
  // PX4 only warns of large offsets.
  r = run_export(in, Firmware::PX4);
  REQUIRE(r.ok);
  REQUIRE(r.warnings.size() == 1);
  CHECK(r.warnings[0].find("1.3 G") != std::string::npos);

  in = symmetric_calibration();
  in.correction(0, 0) = 5.5;
  r = run_export(in, Firmware::ArduPilot);
  REQUIRE_FALSE(r.ok);
  CHECK(r.reason.find("COMPASS_DIA_X") != std::string::npos);
  CHECK(r.reason.find("0.2 < DIA < 5") != std::string::npos);

  in = symmetric_calibration();
  in.hard_iron(2) = 4000.0;  // uT: 40 G, beyond int16 at 1090 counts per gauss
  ExportOptions bf;
  bf.lsb_per_gauss = 1090.0;
  in.correction = Eigen::Matrix3d::Identity();
  r = run_export(in, Firmware::Betaflight, bf);
  REQUIRE_FALSE(r.ok);
  CHECK(r.reason.find("mag_calibration Z") != std::string::npos);
  CHECK(r.reason.find("int16") != std::string::npos);

  opt = {};
  opt.index = 4;
  r = run_export(symmetric_calibration(), Firmware::ArduPilot, opt);
  REQUIRE_FALSE(r.ok);
  CHECK(r.reason.find("--index must be 1, 2 or 3") != std::string::npos);
  opt.index = 1;
  r = run_export(symmetric_calibration(), Firmware::Betaflight, opt);
  REQUIRE_FALSE(r.ok);
  CHECK(r.reason.find("--index") != std::string::npos);
}

TEST_CASE("export: soft iron betaflight and inav cannot carry refused, or dropped with --offsets-only",
          "[export]") {
  const ExportInput in = symmetric_calibration();  // off-diagonal terms of about 2%
  ExportOptions opt;
  opt.lsb_per_gauss = 1090.0;
  for (Firmware f : {Firmware::Betaflight, Firmware::INav}) {
    opt.offsets_only = false;
    ExportResult r = run_export(in, f, opt);
    REQUIRE_FALSE(r.ok);
    CHECK(r.reason.find("--offsets-only") != std::string::npos);
    CHECK(r.reason.find("--soft-iron-tolerance") != std::string::npos);
    opt.offsets_only = true;
    r = run_export(in, f, opt);
    REQUIRE(r.ok);
    REQUIRE_FALSE(r.warnings.empty());
    const auto p = parse_cli_set(r.text);
    CHECK(p.count("maggain_x") == 0);
    const double z = f == Firmware::Betaflight ? p.at("mag_calibration")[1] : p.at("magzero_y")[0];
    CHECK(z == std::round(in.hard_iron(1) * 10.9));
  }
}

TEST_CASE("export: missing units, unknown units, 2-D, non-finite, missing lsb refused", "[export]") {
  ExportInput in = symmetric_calibration();
  in.unit = "";
  for (Firmware f : {Firmware::ArduPilot, Firmware::PX4, Firmware::PX4Shell, Firmware::Betaflight, Firmware::INav}) {
    const ExportResult r = run_export(in, f);
    REQUIRE_FALSE(r.ok);
    CHECK(r.reason.find("--units") != std::string::npos);
  }
  const ExportResult ros = run_export(in, Firmware::Ros2);  // generic: the data's unit kept
  REQUIRE(ros.ok);
  CHECK(ros.text.find("unit: \"unknown\"") != std::string::npos);
  in.unit = "furlong";
  CHECK(run_export(in, Firmware::ArduPilot).reason.find("unknown unit 'furlong'") != std::string::npos);

  ExportInput flat;
  flat.hard_iron = Eigen::Vector2d(3.0, -4.0);
  flat.correction = Eigen::Matrix2d::Identity();
  flat.unit = "uT";
  for (Firmware f : {Firmware::ArduPilot, Firmware::PX4, Firmware::Betaflight, Firmware::INav}) {
    const ExportResult r = run_export(flat, f);
    REQUIRE_FALSE(r.ok);
    CHECK(r.reason.find("2-D calibration cannot be exported") != std::string::npos);
  }

  in = symmetric_calibration();
  in.hard_iron(0) = std::nan("");
  CHECK(run_export(in, Firmware::Ros2).reason.find("non-finite") != std::string::npos);

  in = symmetric_calibration();
  in.correction = Eigen::Matrix3d::Identity();
  const ExportResult r = run_export(in, Firmware::Betaflight);
  REQUIRE_FALSE(r.ok);
  CHECK(r.reason.find("--lsb-per-gauss") != std::string::npos);
  in.field = std::nan("");
  ExportOptions opt;
  opt.lsb_per_gauss = 1090.0;
  CHECK(run_export(in, Firmware::INav, opt).reason.find("field strength") != std::string::npos);
}

// ---- The command end to end: a simulated log fitted, then exported.
TEST_CASE("magcal export: fit a log, export it, parse it back", "[cli][export]") {
  magcal::test::TempDir dir;
  const std::string log = dir.file("log.csv"), cal = dir.file("cal.json"), err = dir.file("err.txt");
  ExportInput truth = symmetric_calibration();
  truth.correction = Eigen::Vector3d(1.04, 0.95, 1.02).asDiagonal();  // the axis model's shape
  const auto raw = raw_readings(truth, 3000, 7);
  {
    std::FILE* f = std::fopen(log.c_str(), "w");
    REQUIRE(f);
    std::fprintf(f, "t_s,mx_uT,my_uT,mz_uT\n");
    for (std::size_t k = 0; k < raw.size(); ++k)
      std::fprintf(f, "%.2f,%.10g,%.10g,%.10g\n", 0.01 * double(k), raw[k](0), raw[k](1), raw[k](2));
    std::fclose(f);
  }
  auto r = magcal::test::run(kCli + " fit --field 50 " + quote(log) + " > " + quote(cal));
  REQUIRE(r.exit_code == 0);
  const nlohmann::json j = nlohmann::json::parse(magcal::test::slurp(cal));
  REQUIRE(j["status"] == "ok");
  REQUIRE(j["unit"] == "uT");
  ExportInput fitted;
  fitted.hard_iron.resize(3);
  fitted.correction.resize(3, 3);
  for (int i = 0; i < 3; ++i) {
    fitted.hard_iron(i) = j["hard_iron"][i].get<double>();
    for (int k = 0; k < 3; ++k) fitted.correction(i, k) = j["correction"][i][k].get<double>();
  }

  const std::string parm = dir.file("out.parm");
  r = magcal::test::run(kCli + " export " + quote(cal) + " --to ardupilot --index 2 -o " + quote(parm), err);
  REQUIRE(r.exit_code == 0);
  CHECK(r.out.empty());
  const auto p = parse_parm(magcal::test::slurp(parm));
  CHECK(p.size() == 10);
  double worst = 0;
  for (std::size_t k = 0; k < raw.size(); k += 100)
    worst = std::max(worst, (ardupilot_correct(p, "2", 10.0 * raw[k]) / 10.0 - magcal_corrected(fitted, raw[k])).norm());
  CHECK(worst < 1e-6 * 50.0);

  r = magcal::test::run(kCli + " export " + quote(cal) + " --to px4 --units mG", err);  // a wrong unit, said
  REQUIRE(r.exit_code == 0);
  CHECK(magcal::test::slurp(err).find("--units mG overrides the file's unit uT") != std::string::npos);
  r = magcal::test::run(kCli + " export " + quote(cal) + " --to px4", err);
  REQUIRE(r.exit_code == 0);
  const auto q = parse_qgc(r.out);
  worst = 0;
  for (std::size_t k = 0; k < raw.size(); k += 100)
    worst = std::max(worst, (px4_correct(q, 0, 0.01 * raw[k]) / 0.01 - magcal_corrected(fitted, raw[k])).norm());
  CHECK(worst < 1e-6 * 50.0);

  // Refusals: one line on stderr, exit 3; usage errors exit 2.
  r = magcal::test::run(kCli + " export " + quote(cal) + " --to betaflight", err);
  CHECK(r.exit_code == 3);
  std::string e = magcal::test::slurp(err);
  CHECK(e.find("magcal export: cannot export to betaflight: ") == 0);
  CHECK(e.find("--lsb-per-gauss") != std::string::npos);
  CHECK(std::count(e.begin(), e.end(), '\n') == 1);
  r = magcal::test::run(kCli + " export " + quote(cal) + " --to openpilot", err);
  CHECK(r.exit_code == 2);
  CHECK(magcal::test::slurp(err).find("--to must be ardupilot") != std::string::npos);
  r = magcal::test::run(kCli + " export " + quote(dir.file("none.json")) + " --to px4", err);
  CHECK(r.exit_code == 2);
  CHECK(magcal::test::slurp(err).find("cannot open calibration") != std::string::npos);
  r = magcal::test::run(kCli + " export " + quote(cal) + " --to px4 --units parsec", err);
  CHECK(r.exit_code == 2);
}
