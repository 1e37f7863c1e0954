// magcal CLI: the input of `magcal fit` by its format (log_input.hpp).
#include "log_input.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>

namespace magcal_cli {
namespace {

bool ends_with(std::string_view s, std::string_view suffix) {
  if (s.size() < suffix.size()) return false;
  for (std::size_t i = 0; i < suffix.size(); ++i) {
    const char c = s[s.size() - suffix.size() + i];
    if ((c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c) != suffix[i]) return false;
  }
  return true;
}

bool starts(std::string_view s, std::string_view prefix) { return s.substr(0, prefix.size()) == prefix; }

/// A text line "FMT, 128, ..." (or "FMT,128") in `head`: a text DataFlash log.
bool has_text_fmt(std::string_view head) {
  for (std::size_t b = 0; b < head.size();) {
    auto e = head.find('\n', b);
    if (e == std::string_view::npos) e = head.size();
    std::string_view line = head.substr(b, e - b);
    while (!line.empty() && (line.front() == ' ' || line.front() == '\t')) line.remove_prefix(1);
    if (starts(line, "FMT,")) {
      line.remove_prefix(4);
      while (!line.empty() && line.front() == ' ') line.remove_prefix(1);
      if (starts(line, "128")) return true;
    }
    b = e + 1;
  }
  return false;
}

constexpr const char* kKnown =
    "magcal fit reads CSV text, PX4 ULog (.ulg, starting with 'ULog' 01 12 35) and ArduPilot "
    "DataFlash (.bin starting with A3 95, or a text .log with 'FMT, ...' lines)";

/// The refusal of a file that is none of the formats read here.
std::string refusal(const std::string& label, LogFormat f, std::string_view path, bool empty) {
  switch (f) {
    case LogFormat::Ros1Bag:
    case LogFormat::Ros2Mcap:
    case LogFormat::Sqlite:
      return label + ": a " +
             std::string(f == LogFormat::Ros1Bag ? "ROS 1 bag" : f == LogFormat::Ros2Mcap ? "MCAP file (ROS 2)" : "SQLite file (a ROS 2 .db3 bag?)") +
             ": " + kKnown + "; read ROS bags with python -m pymagcal fit (pip install './python[ros]'), " +
             "or write the MagneticField topic to CSV";
    default: break;
  }
  std::string what = empty ? "the file is empty" : "not a log magcal reads";
  if (ends_with(path, ".ulg")) what = empty ? "the file is empty, not a ULog" : "named .ulg but does not start with the ULog bytes 'ULog' 01 12 35";
  else if (ends_with(path, ".bin")) what = empty ? "the file is empty, not a DataFlash log" : "named .bin but does not start with the DataFlash header A3 95";
  return label + ": " + what + " (" + kKnown + ")";
}

bool read_all(const std::string& path, std::string& bytes) {
  if (path == "-") {
    char block[1 << 16];
    std::size_t n = 0;
    while ((n = std::fread(block, 1, sizeof block, stdin)) > 0) bytes.append(block, n);
    return std::ferror(stdin) == 0;
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  in.seekg(0, std::ios::end);
  const auto size = in.tellg();
  in.seekg(0, std::ios::beg);
  if (size > 0) {
    bytes.resize(static_cast<std::size_t>(size));
    in.read(bytes.data(), static_cast<std::streamsize>(size));
    bytes.resize(static_cast<std::size_t>(in.gcount()));
  }
  return !in.bad();
}

double nanotesla(const std::string& unit) {
  if (unit == "nT") return 1;
  if (unit == "uT") return 1e3;
  if (unit == "mG") return 1e2;
  if (unit == "G") return 1e5;
  if (unit == "T") return 1e9;
  return 0;
}

void append(std::string& s, double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  s.append(buf, static_cast<std::size_t>(r.ptr - buf));
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string instance_list(const LogData& log) {
  std::string s;
  for (const auto& m : log.mags)
    s += (s.empty() ? "" : ", ") + std::to_string(m.instance) + " (" + m.source + ", " +
         std::to_string(m.t.size()) + " readings)";
  return s.empty() ? "none" : s;
}

/// Describes the log for the fit's JSON and fills the position and the warnings.
void describe(const LogData& log, const MagSeries& m, const std::string& unit, InputDescription& d) {
  nlohmann::json instances = nlohmann::json::array();
  for (const auto& s : log.mags) {
    nlohmann::json i = {{"instance", s.instance}, {"source", s.source}, {"samples", s.t.size()}};
    if (s.device_id) i["device_id"] = s.device_id;
    instances.push_back(i);
  }
  std::vector<double> lat, lon, alt;
  double utc = 0;
  for (const auto& g : log.gps) {
    if (g.fix < 3 || !std::isfinite(g.latitude) || !std::isfinite(g.longitude) || !std::isfinite(g.altitude) ||
        std::abs(g.latitude) > 90 || std::abs(g.longitude) > 360 || (g.latitude == 0 && g.longitude == 0))
      continue;
    lat.push_back(g.latitude);
    lon.push_back(g.longitude);
    alt.push_back(g.altitude);
    if (utc == 0 && g.utc > 946684800.0 && std::isfinite(g.utc)) utc = g.utc;  // after 2000-01-01
  }
  nlohmann::json position = nullptr;
  if (!lat.empty()) {
    const double la = median(lat), lo = median(lon), al = median(alt);
    position = {{"latitude", la}, {"longitude", lo}, {"altitude_msl_m", al}, {"fixes", lat.size()}};
    char buf[96];
    std::snprintf(buf, sizeof buf, "%.7f,%.7f,%.1f", la, lo, al);
    d.location = buf;
    if (utc > 0) {
      d.date = utc_date(utc);
      position["date"] = *d.date;
    }
  }
  d.log = {{"format", to_string(log.format)}, {"source", m.source}, {"instance", m.instance},
           {"unit", m.unit}, {"samples", m.t.size()}, {"instances", instances},
           {"attitude", log.attitude}, {"gps", log.gps.size()}, {"battery", log.battery},
           {"position", position}, {"messages", log.messages}, {"damaged", log.damaged},
           {"damaged_bytes", log.damaged_bytes}, {"truncated", log.truncated}};
  if (unit != m.unit) d.log["converted_to"] = unit;
  if (m.device_id) d.log["device_id"] = m.device_id;
  if (log.format == LogFormat::DataFlash || log.format == LogFormat::DataFlashText)
    d.log["calibration_undone"] = m.undone;
  d.warnings = log.warnings;
  if (log.damaged > 0)
    d.warnings.push_back(std::to_string(log.damaged) + " damaged message(s) skipped (" +
                         std::to_string(log.damaged_bytes) + " bytes): the readings in them are lost");
  if (log.truncated)
    d.warnings.push_back("the log ends inside a message (a truncated file): the readings before it are used");
}

}  // namespace

const char* to_string(LogFormat f) {
  switch (f) {
    case LogFormat::Csv: return "CSV";
    case LogFormat::ULog: return "ULog";
    case LogFormat::DataFlash: return "DataFlash";
    case LogFormat::DataFlashText: return "DataFlash text";
    case LogFormat::Ros1Bag: return "ROS 1 bag";
    case LogFormat::Ros2Mcap: return "MCAP";
    case LogFormat::Sqlite: return "SQLite";
    case LogFormat::Unknown: break;
  }
  return "unknown";
}

LogFormat detect_log_format(std::string_view head, std::string_view path) {
  if (head.empty()) {
    if (ends_with(path, ".ulg")) return LogFormat::ULog;
    if (ends_with(path, ".bin")) return LogFormat::DataFlash;
    return LogFormat::Csv;
  }
  if (starts(head, std::string_view("ULog\x01\x12\x35", 7))) return LogFormat::ULog;
  if (head.size() >= 2 && static_cast<unsigned char>(head[0]) == 0xA3 && static_cast<unsigned char>(head[1]) == 0x95)
    return LogFormat::DataFlash;
  if (starts(head, "#ROSBAG")) return LogFormat::Ros1Bag;
  if (starts(head, "\x89MCAP")) return LogFormat::Ros2Mcap;
  if (starts(head, std::string_view("SQLite format 3\0", 16))) return LogFormat::Sqlite;
  // A binary: control bytes in the first line (a CSV header is text; a NUL in a later cell is
  // the CSV reader's to report, with its line).
  const std::string_view first = head.substr(0, head.find('\n'));
  for (const char c : first)
    if ((static_cast<unsigned char>(c) < 0x20 && c != '\t' && c != '\r') || c == '\x7f') return LogFormat::Unknown;
  if (ends_with(path, ".ulg") || ends_with(path, ".bin") || ends_with(path, ".bag") || ends_with(path, ".mcap") ||
      ends_with(path, ".db3"))
    return LogFormat::Unknown;  // text under a binary format's name
  if (has_text_fmt(head)) return LogFormat::DataFlashText;
  return LogFormat::Csv;
}

const MagSeries* find_instance(const LogData& log, int instance) {
  for (const auto& m : log.mags)
    if (m.instance == instance) return &m;
  return nullptr;
}

std::string utc_date(double seconds) {
  // Days since 1970-01-01 to the civil date (the algorithm of H. Hinnant's "chrono-Compatible
  // Low-Level Date Algorithms", civil_from_days, written here from its description).
  const long long z = static_cast<long long>(std::floor(seconds / 86400.0)) + 719468;
  const long long era = (z >= 0 ? z : z - 146096) / 146097;
  const long long doe = z - era * 146097;
  const long long yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
  const long long doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
  const long long mp = (5 * doy + 2) / 153;
  const long long day = doy - (153 * mp + 2) / 5 + 1;
  const long long month = mp < 10 ? mp + 3 : mp - 9;
  const long long year = yoe + era * 400 + (month <= 2 ? 1 : 0);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04lld-%02lld-%02lld", year, month, day);
  return buf;
}

bool load_input(const std::string& path, const SampleSelection& selection, const LogOptions& options,
                LoadedSamples& out, InputDescription& description, std::string& error) {
  description = InputDescription{};
  const bool from_stdin = path == "-";
  const std::string label = from_stdin ? std::string("<stdin>") : path;
  std::string bytes;
  if (from_stdin) {
    if (!read_all(path, bytes)) {
      error = "cannot read standard input";
      return false;
    }
  } else {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
      error = "cannot open '" + path + "'";
      return false;
    }
    bytes.resize(4096);
    in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    bytes.resize(static_cast<std::size_t>(in.gcount()));
  }
  const LogFormat format = detect_log_format(std::string_view(bytes).substr(0, 4096), path);
  description.format = format;
  if (format == LogFormat::Csv) {
    return from_stdin ? load_samples_text(std::move(bytes), label, selection, out, error)
                      : load_samples(path, selection, out, error);
  }
  if (format != LogFormat::ULog && format != LogFormat::DataFlash && format != LogFormat::DataFlashText) {
    error = refusal(label, format, path, bytes.empty());
    return false;
  }
  if (!selection.columns.empty()) {
    error = label + ": --columns names CSV columns; a " + std::string(to_string(format)) +
            " log's magnetometer is chosen with --instance";
    return false;
  }
  if (selection.find_dim != 3) {
    error = label + ": a log gives a 3-axis magnetometer: use --dim 3";
    return false;
  }
  if (!from_stdin && !read_all(path, bytes)) {
    error = "cannot read '" + path + "'";
    return false;
  }
  LogData log;
  std::string why;
  const bool ok = format == LogFormat::ULog        ? read_ulog(bytes.data(), bytes.size(), log, why)
                  : format == LogFormat::DataFlash ? read_dataflash(bytes.data(), bytes.size(), log, why)
                                                   : read_dataflash_text(bytes.data(), bytes.size(), log, why);
  if (!ok) {
    error = label + ": " + why;
    return false;
  }
  const MagSeries* m = find_instance(log, options.instance);
  if (!m || m->t.empty()) {
    error = label + ": no magnetometer instance " + std::to_string(options.instance) + " in this " +
            (format == LogFormat::ULog ? std::string("ULog") : to_string(format) + std::string(" log")) + " (instances: " + instance_list(log) + "; " +
            (format == LogFormat::ULog ? "read from sensor_mag, or sensor_combined.magnetometer_ga"
                                       : "read from MAG, MAG2, MAG3") +
            (log.truncated || log.damaged ? "; the log is truncated or damaged" : "") + ")";
    return false;
  }
  const std::string unit = options.unit.empty() ? m->unit : options.unit;
  const double to_nt = nanotesla(m->unit), from_nt = nanotesla(unit);
  if (!(to_nt > 0 && from_nt > 0)) {
    error = "unknown unit '" + unit + "' (uT, nT, G, mG or T)";
    return false;
  }
  const double k = to_nt / from_nt;
  const bool timed = std::all_of(m->t.begin(), m->t.end(), [](double t) { return std::isfinite(t); });
  std::string text;
  text.reserve(m->t.size() * 64 + 64);
  text += timed ? "t," : "";
  text += "mx_" + unit + ",my_" + unit + ",mz_" + unit + "\n";
  for (std::size_t i = 0; i < m->t.size(); ++i) {
    if (timed) {
      append(text, m->t[i]);
      text += ',';
    }
    for (int a = 0; a < 3; ++a) {
      append(text, m->xyz[3 * i + std::size_t(a)] * k);
      text += a < 2 ? ',' : '\n';
    }
  }
  describe(log, *m, unit, description);
  for (const auto& w : description.warnings) std::cerr << "magcal fit: warning: " << label << ": " << w << '\n';
  // The table's cells are the values below printed exactly (shortest round trip): the readings
  // are taken from the values, as select_samples() would take them from the cells.
  out = LoadedSamples{};
  CsvError csv_error;
  if (!read_csv(std::move(text), out.table, csv_error)) {
    error = label + ": " + csv_error.message;  // not expected: the table is written above
    return false;
  }
  out.names = {"mx_" + unit, "my_" + unit, "mz_" + unit};
  out.unit = unit;
  for (std::size_t c = 0; c < 3; ++c) out.columns.push_back(c + (timed ? 1 : 0));
  if (selection.t0 && !timed) {
    error = label + ": --window needs the readings' times, which this log does not give";
    return false;
  }
  out.values.reserve(m->xyz.size());
  out.rows.reserve(m->t.size());
  for (std::size_t r = 0; r < m->t.size(); ++r) {
    if (selection.t0 && (m->t[r] < *selection.t0 || m->t[r] > *selection.t1)) continue;
    ++out.in_window;
    const double v[3] = {m->xyz[3 * r] * k, m->xyz[3 * r + 1] * k, m->xyz[3 * r + 2] * k};
    if (!(std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]))) {
      if (selection.strict) {
        error = label + ": reading " + std::to_string(r + 1) + " of " + m->source + " is not finite (--strict)";
        return false;
      }
      if (out.skipped++ == 0) out.first_skipped_line = out.table.line_number(r);
      continue;
    }
    out.values.insert(out.values.end(), v, v + 3);
    out.rows.push_back(r);
  }
  return true;
}

}  // namespace magcal_cli
