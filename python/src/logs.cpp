// pymagcal: the CLI's native log readers (apps/log_ulog.cpp, apps/log_dataflash.cpp and the
// format detection of apps/log_format.cpp), its CSV reader (apps/csv.cpp) and its input
// (apps/log_input.cpp: CSV or log, --instance, --unit, --when), compiled into the module, as
// _core.read_log, _core.detect_log_format, _core.load_csv and _core.load_input, so that
// pymagcal.readers, `python -m pymagcal fit` and `magcal fit` read a file with one
// implementation and the same messages. pymagcal/readers.py turns the readers' results into a
// LogSamples; pymagcal/cli.py takes load_input's as magcal fit does.
#include "bindings.hpp"

#include "csv.hpp"
#include "log_input.hpp"
#include "log_reader.hpp"

#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <limits>
#include <optional>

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

/// The kept rows' times: the table's time column (t, else t_s; `tcol`), NaN without one or
/// where a cell is not a number.
std::vector<double> row_times(const magcal_cli::LoadedSamples& out, std::optional<std::size_t>& tcol) {
  tcol = magcal_cli::time_column(out.table);
  std::vector<double> times(out.rows.size(), std::numeric_limits<double>::quiet_NaN());
  if (tcol)
    for (std::size_t i = 0; i < out.rows.size(); ++i) {
      double v;
      if (magcal_cli::parse_number(out.table.cell(out.rows[i], *tcol), v)) times[i] = v;
    }
  return times;
}

/// The samples `out` holds into `d`: values (N, dim), t, the columns' names and unit, the
/// table's counts.
void put_samples(magcal_cli::LoadedSamples& out, std::vector<double>&& times, std::optional<std::size_t> tcol,
                 nb::dict& d) {
  const std::size_t n = out.rows.size(), dim = out.columns.size();
  d["values"] = owned_array(std::move(out.values), {n, dim});
  d["t"] = column(std::move(times));
  d["names"] = out.names;
  d["unit"] = out.unit;
  d["rows"] = out.table.row_count();
  d["in_window"] = out.in_window;
  d["skipped"] = out.skipped;
  d["first_skipped_line"] = out.first_skipped_line;
  d["time_column"] = tcol ? nb::cast(out.table.header[*tcol]) : nb::none();
}

/// The rows a fit reads: the field columns (empty: `dim` of them found by name), the window on
/// t or t_s, non-finite rows refused (`strict`) or skipped.
magcal_cli::SampleSelection selection_of(const std::vector<std::string>& columns, int dim, std::optional<double> t0,
                                         std::optional<double> t1, bool strict) {
  magcal_cli::SampleSelection selection;
  selection.columns = columns;
  selection.find_dim = dim;
  selection.t0 = t0;
  selection.t1 = t1;
  selection.strict = strict;
  return selection;
}

/// `magcal fit`'s CSV input (load_samples(): the strict reader, the field columns given or found
/// by name, the window on t or t_s, non-finite rows skipped or refused): the kept rows' values
/// (N, dim) and times (NaN without a time column), or the CLI's error text.
nb::dict load_csv(const std::string& path, const std::vector<std::string>& columns, int find_dim,
                  std::optional<double> t0, std::optional<double> t1, bool strict) {
  const magcal_cli::SampleSelection selection = selection_of(columns, find_dim, t0, t1, strict);
  magcal_cli::LoadedSamples out;
  std::string error;
  std::vector<double> times;
  std::optional<std::size_t> tcol;
  bool ok = false;
  {
    nb::gil_scoped_release release;
    ok = magcal_cli::load_samples(path, selection, out, error);
    if (ok) times = row_times(out, tcol);
  }
  nb::dict d;
  d["error"] = ok ? nb::none() : nb::cast(error);
  if (!ok) return d;
  put_samples(out, std::move(times), tcol, d);
  return d;
}

/// magcal fit's input (load_input(), as apps/cmd_fit.cpp read_input() calls it): the kept rows'
/// values (N, dim) and times (NaN without a time column), the table's facts, and the
/// description of a log (its "log" object as JSON text, the GPS position and date). Warnings,
/// and --when's count of kept rows, go to standard error as magcal fit prints them.
nb::dict load_input(const std::string& path, const std::vector<std::string>& columns, int dim,
                    std::optional<double> t0, std::optional<double> t1, bool strict, int instance,
                    const std::string& unit, const std::string& when) {
  const magcal_cli::SampleSelection selection = selection_of(columns, dim, t0, t1, strict);
  magcal_cli::LogOptions options;
  options.instance = instance;
  options.unit = unit;
  magcal_cli::RowCondition condition;
  nb::dict d;
  std::string error;
  if (!when.empty() && !condition.parse(when, error)) {
    d["error"] = error;
    return d;
  }
  if (!when.empty()) options.when = &condition;
  magcal_cli::LoadedSamples out;
  magcal_cli::InputDescription description;
  std::vector<double> times;
  std::optional<std::size_t> tcol;
  bool ok = false;
  {
    nb::gil_scoped_release release;
    ok = magcal_cli::load_input(path, selection, options, out, description, error);
    if (ok) times = row_times(out, tcol);
  }
  d["error"] = ok ? nb::none() : nb::cast(error);
  if (!ok) return d;
  put_samples(out, std::move(times), tcol, d);
  d["format"] = format_name(description.format);
  d["log"] = description.log.is_null() ? nb::none() : nb::cast(description.log.dump());
  d["location"] = description.location ? nb::cast(*description.location) : nb::none();
  d["date"] = description.date ? nb::cast(*description.date) : nb::none();
  return d;
}

/// find_field_columns() on a header alone (the names as a CSV's first line).
nb::dict find_columns(const std::vector<std::string>& header, int dim) {
  nb::dict d;
  std::string text;
  for (std::size_t i = 0; i < header.size(); ++i) {
    if (header[i].find_first_of(",\n") != std::string::npos) {
      d["error"] = "a column name cannot hold a comma or a line end: '" + header[i] + "'";
      return d;
    }
    text += (i ? "," : "") + header[i];
  }
  magcal_cli::CsvTable table;
  magcal_cli::CsvError csv_error;
  if (!magcal_cli::read_csv(text + "\n", table, csv_error)) {
    d["error"] = csv_error.message;
    return d;
  }
  std::vector<std::string> names;
  std::string unit, error;
  if (!magcal_cli::find_field_columns(table, dim, names, unit, error)) {
    d["error"] = error;
    return d;
  }
  d["error"] = nb::none();
  d["names"] = names;
  d["unit"] = unit;
  return d;
}

}  // namespace

void register_logs(nb::module_& m) {
  m.def("detect_log_format", &detect_log_format, nb::arg("head"), nb::arg("path"));
  m.def("read_log", &read_log, nb::arg("data"), nb::arg("format"), nb::arg("imu"));
  m.def("find_field_columns", &find_columns, nb::arg("header"), nb::arg("dim"));
  m.def("load_input", &load_input, nb::arg("path"), nb::arg("columns"), nb::arg("dim"), nb::arg("t0").none(),
        nb::arg("t1").none(), nb::arg("strict"), nb::arg("instance"), nb::arg("unit"), nb::arg("when"));
  m.def("load_csv", &load_csv, nb::arg("path"), nb::arg("columns"), nb::arg("find_dim"), nb::arg("t0").none(),
        nb::arg("t1").none(), nb::arg("strict"));
}

}  // namespace pymagcal
