// magcal export CALIB.json --to ardupilot|px4|px4-shell|betaflight|inav|ros2 [--index N]
//              [--units nT|uT|mG|G|T] [-o FILE] [firmware options]
// Writes a calibration from `magcal fit` as an autopilot's parameters (export.hpp), or refuses
// with the reason (exit 3). The formulas, names and bounds: docs/guide/autopilot-export.md.
#include "commands.hpp"
#include "calibration_file.hpp"
#include "export.hpp"

#include <nlohmann/json.hpp>

#include <Eigen/Core>

#include <cstdint>
#include <fstream>
#include <iostream>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace magcal_cli {
namespace {

struct ExportArgs {
  std::string calibration;
  std::string to;
  std::string units;
  std::string output;
  int index = -1;
  double rotation_tolerance_deg = 0.1;
  double offs_max = 1800.0;
  std::int64_t device_id = 0;
  bool device_id_given = false;
  int rotation = 0;
  bool rotation_given = false;
  int sys_id = 1;
  double lsb_per_gauss = std::numeric_limits<double>::quiet_NaN();
  double soft_iron_tolerance = 0.01;
  bool offsets_only = false;
  std::string node = "/**";
};

int export_usage_error(const std::string& message) {
  std::cerr << "magcal export: " << message << '\n';
  return kExitUsage;
}

int run_export(const ExportArgs& a) {
  ExportOptions opt;
  if (!parse_firmware(a.to, opt.to))
    return export_usage_error("--to must be ardupilot, px4, px4-shell, betaflight, inav or ros2, not '" + a.to + "'");
  ExportInput in;
  std::string error;
  CalibrationFile cal;
  if (!load_calibration(a.calibration, cal, error)) return export_usage_error(error);
  in.hard_iron = std::move(cal.hard_iron);
  in.correction = std::move(cal.correction);
  in.unit = std::move(cal.unit);
  in.field = cal.field;
  if (!a.units.empty()) {
    if (!tesla_per_unit(a.units)) return export_usage_error("unknown --units '" + a.units + "' (nT, uT, mG, G or T)");
    if (!in.unit.empty() && in.unit != a.units)
      std::cerr << "magcal export: warning: --units " << a.units << " overrides the file's unit " << in.unit
                << '\n';
    in.unit = a.units;
  }
  opt.index = a.index;
  opt.rotation_tolerance_deg = a.rotation_tolerance_deg;
  opt.ardupilot_offs_max = a.offs_max;
  if (a.device_id_given) opt.device_id = a.device_id;
  if (a.rotation_given) opt.rotation = a.rotation;
  opt.sys_id = a.sys_id;
  opt.lsb_per_gauss = a.lsb_per_gauss;
  opt.soft_iron_tolerance = a.soft_iron_tolerance;
  opt.offsets_only = a.offsets_only;
  opt.ros_node = a.node;
  const ExportResult r = export_calibration(in, opt);
  if (!r.ok) {
    std::cerr << "magcal export: cannot export to " << a.to << ": " << r.reason << '\n';
    return kExitCannotExport;
  }
  for (const auto& w : r.warnings) std::cerr << "magcal export: warning: " << w << '\n';
  if (a.output.empty()) {
    std::cout << r.text;
    return kExitOk;
  }
  std::ofstream out(a.output, std::ios::binary);
  out << r.text;
  out.close();
  if (!out) return export_usage_error("cannot write '" + a.output + "'");
  return kExitOk;
}

}  // namespace

void add_fit_export_options(CLI::App& fit, FitExport& e) {
  auto* to = fit.add_option("--export", e.to,
                 "FIRMWARE: also write the calibration as ardupilot, px4, px4-shell, betaflight, inav or "
                 "ros2 parameters (as magcal export does), unless the fit is not Ok or the quality "
                 "gates reject it (--accept warn exports it anyway)")
      ->check(CLI::IsMember({"ardupilot", "px4", "px4-shell", "betaflight", "inav", "ros2"}));
  fit.add_option("--export-output", e.output,
                 "FILE for --export's parameters (default: standard output, the JSON then only in --output)")
      ->needs(to);
  fit.add_option("--lsb-per-gauss", e.lsb_per_gauss, "betaflight, inav (with --export): the sensor's counts per gauss")
      ->needs(to);
}

int export_fit(const FitExport& e, const nlohmann::json& j) {
  ExportOptions opt;
  parse_firmware(e.to, opt.to);  // checked by the option
  ExportInput in;
  const auto dim = static_cast<Eigen::Index>(j["hard_iron"].size());
  in.hard_iron.resize(dim);
  in.correction.resize(dim, dim);
  for (Eigen::Index r = 0; r < dim; ++r) {
    in.hard_iron(r) = j["hard_iron"][std::size_t(r)].get<double>();
    for (Eigen::Index c = 0; c < dim; ++c) in.correction(r, c) = j["correction"][std::size_t(r)][std::size_t(c)].get<double>();
  }
  if (j.contains("unit") && j["unit"].is_string()) in.unit = j["unit"].get<std::string>();
  if (j.contains("field") && j["field"].is_number()) in.field = j["field"].get<double>();
  opt.lsb_per_gauss = e.lsb_per_gauss;
  // A flight log's magnetometer goes into its own slot: ArduPilot compass I + 1, PX4 CAL_MAG<I>
  // with the device id the log gives.
  const auto log = j.find("log");
  if (log != j.end() && log->is_object() && log->contains("instance")) {
    const int instance = (*log)["instance"].get<int>();
    const std::string format = (*log)["format"].get<std::string>();
    const bool px4 = opt.to == Firmware::PX4 || opt.to == Firmware::PX4Shell;
    if (opt.to == Firmware::ArduPilot && format.rfind("DataFlash", 0) == 0 && instance < 3) opt.index = instance + 1;
    if (px4 && format == "ULog" && instance < 4) opt.index = instance;
    if (px4 && format == "ULog" && log->contains("device_id")) opt.device_id = (*log)["device_id"].get<std::int64_t>();
  }
  const ExportResult r = export_calibration(in, opt);
  if (!r.ok) {
    std::cerr << "magcal fit: cannot export to " << e.to << ": " << r.reason << '\n';
    return kExitCannotExport;
  }
  for (const auto& w : r.warnings) std::cerr << "magcal fit: export warning: " << w << '\n';
  if (e.output.empty()) {
    std::cout << r.text;
    return kExitOk;
  }
  std::ofstream out(e.output, std::ios::binary);
  out << r.text;
  out.close();
  if (!out) {
    std::cerr << "magcal fit: cannot write '" << e.output << "'\n";
    return kExitUsage;
  }
  std::cerr << "magcal fit: " << e.to << " parameters written to " << e.output << '\n';
  return kExitOk;
}

CLI::App* add_export_command(CLI::App& app, int* exit_code) {
  auto args = std::make_shared<ExportArgs>();
  CLI::App* cmd = app.add_subcommand("export", "Write a calibration (JSON from `magcal fit`) as autopilot parameters");
  cmd->add_option("CALIB", args->calibration, "JSON written by `magcal fit`")->required();
  cmd->add_option("--to", args->to, "ardupilot (.parm), px4 (QGC .params), px4-shell (param set), betaflight, inav "
                                    "(CLI set lines) or ros2 (parameter YAML)")->required();
  cmd->add_option("--index", args->index, "compass slot: ardupilot 1-3 (default 1), px4 0-3 (default 0)");
  cmd->add_option("--units", args->units, "the data's unit (nT, uT, mG, G, T); default: the file's 'unit'");
  cmd->add_option("-o,--output", args->output, "write to FILE instead of stdout");
  cmd->add_option("--rotation-tolerance", args->rotation_tolerance_deg,
                  "ardupilot, px4: largest rotation in W = R S (degrees) dropped to export S (default 0.1)");
  cmd->add_option("--offs-max", args->offs_max, "ardupilot: COMPASS_OFFS_MAX in mG (default 1800)");
  cmd->add_option("--device-id", args->device_id, "px4: write CAL_MAGn_ID")
      ->each([args](const std::string&) { args->device_id_given = true; });
  cmd->add_option("--rotation", args->rotation, "px4: write CAL_MAGn_ROT")
      ->each([args](const std::string&) { args->rotation_given = true; });
  cmd->add_option("--sys-id", args->sys_id, "px4: the vehicle's MAVLink system id in the .params file (default 1)");
  cmd->add_option("--lsb-per-gauss", args->lsb_per_gauss, "betaflight, inav: the sensor's counts per gauss");
  cmd->add_option("--soft-iron-tolerance", args->soft_iron_tolerance,
                  "betaflight, inav: soft iron that may be dropped (default 0.01)");
  cmd->add_flag("--offsets-only", args->offsets_only, "betaflight, inav: export the offsets, drop the matrix");
  cmd->add_option("--node", args->node, "ros2: the node the parameters are for (default /**)");
  cmd->callback([args, exit_code]() { *exit_code = run_export(*args); });
  return cmd;
}

}  // namespace magcal_cli
