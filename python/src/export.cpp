// pymagcal: magcal export's conversion (apps/export.cpp, compiled into the module) as
// _core.export_calibration, so that pymagcal.export() and `magcal export` are one
// implementation and write the same text. pymagcal/_export.py reads the calibration and checks
// the arguments' types; what the firmware cannot carry comes back as ok False with the reason.
#include "bindings.hpp"

#include "calibration_file.hpp"
#include "export.hpp"

#include <nlohmann/json.hpp>

#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace pymagcal {
namespace {

nb::dict export_calibration(const std::vector<double>& hard_iron,
                            const std::vector<std::vector<double>>& correction, const std::string& unit,
                            double field, const std::string& to, int index,
                            std::optional<std::int64_t> device_id, std::optional<int> rotation, int sys_id,
                            double lsb_per_gauss, bool offsets_only, const std::string& ros_node,
                            double rotation_tolerance_deg, double soft_iron_tolerance,
                            double ardupilot_offs_max) {
  magcal_cli::ExportOptions opt;
  if (!magcal_cli::parse_firmware(to, opt.to))
    throw nb::value_error(("to must be ardupilot, px4, px4-shell, betaflight, inav or ros2, not '" + to + "'").c_str());
  const auto rows = static_cast<Eigen::Index>(correction.size());
  const auto cols = rows > 0 ? static_cast<Eigen::Index>(correction[0].size()) : Eigen::Index(0);
  magcal_cli::ExportInput in;
  in.hard_iron = Eigen::Map<const Eigen::VectorXd>(hard_iron.data(), static_cast<Eigen::Index>(hard_iron.size()));
  in.correction.resize(rows, cols);
  for (Eigen::Index i = 0; i < rows; ++i) {
    const auto& row = correction[static_cast<std::size_t>(i)];
    if (static_cast<Eigen::Index>(row.size()) != cols) throw nb::value_error("correction must be a square matrix");
    for (Eigen::Index k = 0; k < cols; ++k) in.correction(i, k) = row[static_cast<std::size_t>(k)];
  }
  in.unit = unit;
  in.field = field;
  opt.index = index;
  opt.device_id = device_id;
  opt.rotation = rotation;
  opt.sys_id = sys_id;
  opt.lsb_per_gauss = lsb_per_gauss;
  opt.offsets_only = offsets_only;
  opt.ros_node = ros_node;
  opt.rotation_tolerance_deg = rotation_tolerance_deg;
  opt.soft_iron_tolerance = soft_iron_tolerance;
  opt.ardupilot_offs_max = ardupilot_offs_max;

  // Pure arithmetic on a few numbers: no point releasing the GIL.
  const magcal_cli::ExportResult r = magcal_cli::export_calibration(in, opt);
  nb::dict d;
  d["ok"] = r.ok;
  d["reason"] = r.reason;
  nb::list params;
  for (const auto& p : r.params) params.append(nb::make_tuple(p.name, p.value, p.integer));
  d["params"] = params;
  nb::list warnings;
  for (const auto& w : r.warnings) warnings.append(w);
  d["warnings"] = warnings;
  d["text"] = r.text;
  return d;
}

/// A Python value of JSON's kinds (dict with str keys, list, tuple, str, int, float, bool,
/// None) as nlohmann::json; a TypeError for anything else.
nlohmann::json to_json(nb::handle h, int depth = 0) {
  if (depth > 64) throw nb::type_error("the calibration nests deeper than 64 levels");
  if (h.is_none()) return nullptr;
  if (nb::isinstance<nb::bool_>(h)) return nb::cast<bool>(h);
  if (nb::isinstance<nb::int_>(h)) {
    try {
      return nb::cast<std::int64_t>(h);
    } catch (const nb::cast_error&) {
      return nb::cast<double>(h);  // beyond 64 bits: as JSON text would read it
    }
  }
  if (nb::isinstance<nb::float_>(h)) return nb::cast<double>(h);
  if (nb::isinstance<nb::str>(h)) return nb::cast<std::string>(h);
  if (nb::isinstance<nb::dict>(h)) {
    nlohmann::json o = nlohmann::json::object();
    for (auto [k, v] : nb::borrow<nb::dict>(h)) {
      if (!nb::isinstance<nb::str>(k)) throw nb::type_error("a calibration's keys must be strings");
      o[nb::cast<std::string>(k)] = to_json(v, depth + 1);
    }
    return o;
  }
  if (nb::isinstance<nb::list>(h) || nb::isinstance<nb::tuple>(h)) {
    nlohmann::json a = nlohmann::json::array();
    for (nb::handle v : h) a.push_back(to_json(v, depth + 1));
    return a;
  }
  throw nb::type_error(("a calibration holds a " + std::string(nb::type_name(h.type()).c_str()) +
                        ", which JSON cannot").c_str());
}

/// calibration_file.cpp's parse_calibration() of JSON text (a str or bytes: a file's contents)
/// or of a dict, with the field strength and unit beside the hard iron and correction, as
/// magcal export reads them.
nb::dict read_calibration(nb::handle source, const std::string& name) {
  magcal_cli::CalibrationFile cal;
  std::string error;
  bool ok = false;
  if (nb::isinstance<nb::bytes>(source)) {
    const nb::bytes b = nb::borrow<nb::bytes>(source);
    ok = magcal_cli::parse_calibration(std::string_view(static_cast<const char*>(b.data()), b.size()), name, cal,
                                       error);
  } else if (nb::isinstance<nb::str>(source)) {
    ok = magcal_cli::parse_calibration(nb::cast<std::string>(source), name, cal, error);
  } else {
    ok = magcal_cli::parse_calibration_json(to_json(source), name, cal, error);
  }
  nb::dict d;
  d["error"] = ok ? nb::none() : nb::cast(error);
  if (!ok) return d;
  nb::list b, w;
  for (Eigen::Index i = 0; i < cal.hard_iron.size(); ++i) b.append(cal.hard_iron(i));
  for (Eigen::Index i = 0; i < cal.correction.rows(); ++i) {
    nb::list row;
    for (Eigen::Index k = 0; k < cal.correction.cols(); ++k) row.append(cal.correction(i, k));
    w.append(row);
  }
  d["hard_iron"] = b;
  d["correction"] = w;
  d["unit"] = cal.unit;
  d["field"] = cal.field;
  d["model"] = cal.model;
  d["columns"] = cal.columns;
  return d;
}

}  // namespace

void register_export(nb::module_& m) {
  m.def("read_calibration", &read_calibration, nb::arg("source"), nb::arg("name"));
  m.def("export_calibration", &export_calibration, nb::arg("hard_iron"), nb::arg("correction"), nb::arg("unit"),
        nb::arg("field"), nb::arg("to"), nb::arg("index"), nb::arg("device_id").none(),
        nb::arg("rotation").none(), nb::arg("sys_id"), nb::arg("lsb_per_gauss"), nb::arg("offsets_only"),
        nb::arg("ros_node"), nb::arg("rotation_tolerance_deg"), nb::arg("soft_iron_tolerance"),
        nb::arg("ardupilot_offs_max"));
}

}  // namespace pymagcal
