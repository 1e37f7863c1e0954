// pymagcal: the CLI's native log readers (apps/log_ulog.cpp, apps/log_dataflash.cpp and the
// format detection of apps/log_format.cpp, compiled into the module) as _core.read_log and
// _core.detect_log_format, so that pymagcal.readers and `magcal fit flight.ulg|.bin` read a log
// with one implementation. pymagcal/readers.py turns the result into a LogSamples.
#include "bindings.hpp"

#include "log_reader.hpp"

#include <nanobind/stl/string.h>

#include <string>
#include <utility>
#include <vector>

namespace pymagcal {
namespace {

std::string format_name(magcal_cli::LogFormat f) {
  using magcal_cli::LogFormat;
  switch (f) {
    case LogFormat::Csv: return "csv";
    case LogFormat::ULog: return "ulog";
    case LogFormat::DataFlash: return "dataflash";
    case LogFormat::DataFlashText: return "dataflash_text";
    case LogFormat::Ros1Bag: return "ros1";
    case LogFormat::Ros2Mcap: return "mcap";
    case LogFormat::Sqlite: return "sqlite";
    case LogFormat::Unknown: break;
  }
  return "unknown";
}

std::string detect_log_format(const nb::bytes& head, const std::string& path) {
  const std::string_view h(static_cast<const char*>(head.data()), head.size());
  return format_name(magcal_cli::detect_log_format(h.substr(0, 4096), path));
}

/// (N, 3) array of a vector of 3 N values.
nb::ndarray<nb::numpy, double> triples(std::vector<double>&& v) {
  const std::size_t n = v.size() / 3;
  return owned_array(std::move(v), {n, 3});
}

nb::ndarray<nb::numpy, double> column(std::vector<double>&& v) {
  const std::size_t n = v.size();
  return owned_array(std::move(v), {n});
}

nb::dict read_log(const nb::bytes& data, const std::string& format, bool imu) {
  const char* p = static_cast<const char*>(data.data());
  const std::size_t size = data.size();
  magcal_cli::LogData log;
  std::string error;
  bool ok = false;
  {
    // The bytes object is held by the caller for the whole call; the reader touches no Python
    // object.
    nb::gil_scoped_release release;
    if (format == "ulog") ok = magcal_cli::read_ulog(p, size, log, error, {}, imu);
    else if (format == "dataflash") ok = magcal_cli::read_dataflash(p, size, log, error, {}, imu);
    else if (format == "dataflash_text") ok = magcal_cli::read_dataflash_text(p, size, log, error, {}, imu);
    else error = "format must be ulog, dataflash or dataflash_text, not '" + format + "'";
  }
  nb::dict d;
  d["error"] = ok ? nb::none() : nb::cast(error);
  if (!ok) return d;
  d["format"] = magcal_cli::to_string(log.format);
  nb::list mags;
  for (auto& m : log.mags) {
    nb::dict s;
    s["source"] = m.source;
    s["instance"] = m.instance;
    s["device_id"] = m.device_id;
    s["unit"] = m.unit;
    s["undone"] = m.undone;
    s["not_undone"] = m.not_undone;
    s["t"] = column(std::move(m.t));
    s["xyz"] = triples(std::move(m.xyz));
    mags.append(s);
  }
  d["mags"] = mags;
  std::vector<double> gps;
  gps.reserve(6 * log.gps.size());
  for (const auto& g : log.gps)
    gps.insert(gps.end(), {g.t, g.latitude, g.longitude, g.altitude, double(g.fix), g.utc});
  const std::size_t fixes = log.gps.size();
  d["gps"] = owned_array(std::move(gps), {fixes, 6});
  d["attitude_t"] = column(std::move(log.attitude_t));
  const std::size_t attitudes = log.attitude_q.size() / 4;
  d["attitude"] = owned_array(std::move(log.attitude_q), {attitudes, 4});
  d["battery_t"] = column(std::move(log.battery_t));
  d["battery_current"] = column(std::move(log.battery_current));
  d["imu_source"] = log.imu_source;
  d["imu_t"] = column(std::move(log.imu_t));
  d["accel"] = triples(std::move(log.imu_accel));
  d["gyro"] = triples(std::move(log.imu_gyro));
  nb::dict params;
  for (const auto& [name, value] : log.params) params[nb::cast(name)] = value;
  d["params"] = params;
  d["messages"] = log.messages;
  d["damaged"] = log.damaged;
  d["damaged_bytes"] = log.damaged_bytes;
  d["truncated"] = log.truncated;
  nb::list warnings;
  for (const auto& w : log.warnings) warnings.append(w);
  d["warnings"] = warnings;
  return d;
}

}  // namespace

void register_logs(nb::module_& m) {
  m.def("detect_log_format", &detect_log_format, nb::arg("head"), nb::arg("path"));
  m.def("read_log", &read_log, nb::arg("data"), nb::arg("format"), nb::arg("imu"));
}

}  // namespace pymagcal
