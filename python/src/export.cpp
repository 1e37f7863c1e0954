// pymagcal: magcal export's conversion (apps/export.cpp, compiled into the module) as
// _core.export_calibration, so that pymagcal.export() and `magcal export` are one
// implementation and write the same text. pymagcal/_export.py reads the calibration and checks
// the arguments' types; what the firmware cannot carry comes back as ok False with the reason.
#include "bindings.hpp"

#include "export.hpp"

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

}  // namespace

void register_export(nb::module_& m) {
  m.def("export_calibration", &export_calibration, nb::arg("hard_iron"), nb::arg("correction"), nb::arg("unit"),
        nb::arg("field"), nb::arg("to"), nb::arg("index"), nb::arg("device_id").none(),
        nb::arg("rotation").none(), nb::arg("sys_id"), nb::arg("lsb_per_gauss"), nb::arg("offsets_only"),
        nb::arg("ros_node"), nb::arg("rotation_tolerance_deg"), nb::arg("soft_iron_tolerance"),
        nb::arg("ardupilot_offs_max"));
}

}  // namespace pymagcal
