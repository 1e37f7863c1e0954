// magcal CLI: the input of `magcal fit` by its format (log_input.hpp).
#include "log_input.hpp"

#include <algorithm>
#include <charconv>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>

namespace magcal_cli {
namespace {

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
  if (has_suffix(path, ".ulg")) what = empty ? "the file is empty, not a ULog" : "named .ulg but does not start with the ULog bytes 'ULog' 01 12 35";
  else if (has_suffix(path, ".bin")) what = empty ? "the file is empty, not a DataFlash log" : "named .bin but does not start with the DataFlash header A3 95";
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

/// The recursive-descent parser of RowCondition (the grammar in log_input.hpp).
class ConditionParser {
 public:
  ConditionParser(const std::string& text, std::vector<std::string>& names,
                  std::vector<RowCondition::Node>& nodes)
      : t_(text), names_(names), nodes_(nodes) {}

  int parse(std::string& error) {
    const int root = condition(0);
    if (root >= 0 && (skip(), pos_ < t_.size())) fail("'and', 'or' or the end");
    if (!error_.empty()) error = error_;
    return error_.empty() ? root : -1;
  }

 private:
  static constexpr int kMaxDepth = 16, kMaxComparisons = 64;

  void skip() {
    while (pos_ < t_.size() && (t_[pos_] == ' ' || t_[pos_] == '\t')) ++pos_;
  }
  static bool name_start(char c) { return std::isalpha(static_cast<unsigned char>(c)) || c == '_'; }
  static bool name_char(char c) {
    return name_start(c) || std::isdigit(static_cast<unsigned char>(c)) || c == '.' || c == '[' || c == ']';
  }
  /// The word at the position (a name or keyword), without consuming it.
  std::string peek_word() const {
    std::size_t e = pos_;
    if (e < t_.size() && name_start(t_[e]))
      while (e < t_.size() && name_char(t_[e])) ++e;
    return t_.substr(pos_, e - pos_);
  }
  int fail(const std::string& expected) {
    if (!error_.empty()) return -1;
    std::string found = pos_ < t_.size() ? "'" + t_.substr(pos_, 12) + "'" : std::string("the end");
    error_ = "--when: at character " + std::to_string(pos_ + 1) + " of '" + t_ + "': expected " + expected +
             ", found " + found;
    return -1;
  }
  int add(RowCondition::Node n) {
    nodes_.push_back(n);
    return static_cast<int>(nodes_.size()) - 1;
  }
  int condition(int depth) {
    int left = conjunction(depth);
    while (left >= 0) {
      skip();
      if (peek_word() != "or") break;
      pos_ += 2;
      const int right = conjunction(depth);
      if (right < 0) return -1;
      left = add({RowCondition::Node::Or, 0, 0, 0, left, right});
    }
    return left;
  }
  int conjunction(int depth) {
    int left = comparison(depth);
    while (left >= 0) {
      skip();
      if (peek_word() != "and") break;
      pos_ += 3;
      const int right = comparison(depth);
      if (right < 0) return -1;
      left = add({RowCondition::Node::And, 0, 0, 0, left, right});
    }
    return left;
  }
  int comparison(int depth) {
    skip();
    if (pos_ < t_.size() && t_[pos_] == '(') {
      if (depth >= kMaxDepth) return fail("at most " + std::to_string(kMaxDepth) + " nested parentheses");
      ++pos_;
      const int inner = condition(depth + 1);
      if (inner < 0) return -1;
      skip();
      if (pos_ >= t_.size() || t_[pos_] != ')') return fail("')'");
      ++pos_;
      return inner;
    }
    const std::string name = peek_word();
    if (name.empty() || name == "and" || name == "or")
      return fail("a field name (MSG.Field, or a CSV column) or '('");
    if (++comparisons_ > kMaxComparisons) return fail("at most " + std::to_string(kMaxComparisons) + " comparisons");
    pos_ += name.size();
    skip();
    static const char* const ops[6] = {"<=", ">=", "==", "!=", "<", ">"};
    static const int codes[6] = {1, 3, 4, 5, 0, 2};
    int op = -1;
    for (int k = 0; k < 6 && op < 0; ++k)
      if (t_.compare(pos_, std::strlen(ops[k]), ops[k]) == 0) {
        op = codes[k];
        pos_ += std::strlen(ops[k]);
      }
    if (op < 0) return fail("a comparison (<, <=, >, >=, ==, !=) after '" + name + "'");
    skip();
    std::size_t e = pos_;
    while (e < t_.size() && (std::isdigit(static_cast<unsigned char>(t_[e])) || std::strchr("+-.eE", t_[e]))) ++e;
    double value = 0;
    const std::string number = t_.substr(pos_, e - pos_);
    if (number.empty() || !parse_number(number, value) || !std::isfinite(value)) return fail("a finite number");
    pos_ = e;
    int index = 0;
    while (index < static_cast<int>(names_.size()) && names_[static_cast<std::size_t>(index)] != name) ++index;
    if (index == static_cast<int>(names_.size())) names_.push_back(name);
    return add({RowCondition::Node::Compare, index, op, value, -1, -1});
  }

  const std::string& t_;
  std::vector<std::string>& names_;
  std::vector<RowCondition::Node>& nodes_;
  std::size_t pos_ = 0;
  int comparisons_ = 0;
  std::string error_;
};

/// A log's field named in a condition: MSG.Field, MSG[N].Field.
bool field_ref(const std::string& name, FieldRef& f, std::string& error) {
  const auto dot = name.find('.');
  if (dot == std::string::npos || dot == 0 || dot + 1 == name.size()) {
    error = "--when: '" + name + "' is not MSG.Field: a log's fields are named by their message (GPS.Spd; ULog "
            "topic.field, vehicle_gps_position.vel_m_s)";
    return false;
  }
  f.message = name.substr(0, dot);
  f.field = name.substr(dot + 1);
  const auto open = f.message.find('[');
  if (open != std::string::npos) {
    const std::string n = f.message.substr(open + 1, f.message.size() - open - 2);
    if (f.message.back() != ']' || n.empty() || n.size() > 3 ||
        n.find_first_not_of("0123456789") != std::string::npos) {
      error = "--when: '" + name + "': an instance is MSG[N].Field, N a number";
      return false;
    }
    f.instance = std::stoi(n);
    f.message.resize(open);
  }
  return true;
}

std::string short_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

std::string joined(const std::vector<std::string>& v, std::size_t most) {
  std::string s;
  for (std::size_t i = 0; i < v.size() && i < most; ++i) s += (i ? ", " : "") + v[i];
  if (v.size() > most) s += ", ... (" + std::to_string(v.size()) + " in all)";
  return s;
}

/// Keeps the rows of `out` where `when` holds, `value(k, i)` the i-th name's value at the k-th
/// row taken; notes the count in `log`. False with `error` when no row is kept.
template <typename Value>
bool keep_rows(const RowCondition& when, const std::string& label, const std::string& command, int dim,
               const Value& value, LoadedSamples& out, nlohmann::json& log, std::string& error) {
  const std::size_t n = out.rows.size(), k = when.names().size(), d = static_cast<std::size_t>(dim);
  std::vector<double> v(k), lo(k, HUGE_VAL), hi(k, -HUGE_VAL);
  std::size_t kept = 0;
  for (std::size_t r = 0; r < n; ++r) {
    for (std::size_t i = 0; i < k; ++i) {
      v[i] = value(r, i);
      if (std::isfinite(v[i])) lo[i] = std::min(lo[i], v[i]), hi[i] = std::max(hi[i], v[i]);
    }
    if (!when.holds(v.data())) continue;
    out.rows[kept] = out.rows[r];
    std::copy_n(out.values.begin() + static_cast<std::ptrdiff_t>(r * d), d,
                out.values.begin() + static_cast<std::ptrdiff_t>(kept * d));
    ++kept;
  }
  if (kept == 0) {
    error = label + ": --when '" + when.text() + "' keeps none of the " + std::to_string(n) + " rows (";
    for (std::size_t i = 0; i < k; ++i) {
      error += (i ? "; " : "") + when.names()[i];
      if (lo[i] <= hi[i]) error += " ranges over [" + short_number(lo[i]) + ", " + short_number(hi[i]) + "]";
      else error += " has no value at any of them";
    }
    error += ")";
    return false;
  }
  out.rows.resize(kept);
  out.values.resize(kept * d);
  if (log.is_null()) log = {{"format", "CSV"}};
  log["when"] = {{"condition", when.text()}, {"kept", kept}, {"of", n}};
  std::cerr << "magcal " << command << ": --when '" << when.text() << "' keeps " << kept << " of " << n << " rows\n";
  return true;
}

}  // namespace

bool RowCondition::parse(const std::string& text, std::string& error) {
  text_ = text;
  names_.clear();
  nodes_.clear();
  root_ = ConditionParser(text_, names_, nodes_).parse(error);
  return root_ >= 0;
}

bool RowCondition::eval(int node, const double* values) const {
  const Node& n = nodes_[static_cast<std::size_t>(node)];
  if (n.kind == Node::And) return eval(n.left, values) && eval(n.right, values);
  if (n.kind == Node::Or) return eval(n.left, values) || eval(n.right, values);
  const double x = values[n.name];
  if (std::isnan(x)) return false;
  switch (n.op) {
    case 0: return x < n.value;
    case 1: return x <= n.value;
    case 2: return x > n.value;
    case 3: return x >= n.value;
    case 4: return x == n.value;
    default: return x != n.value;
  }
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
    if (!(from_stdin ? load_samples_text(std::move(bytes), label, selection, out, error)
                     : load_samples(path, selection, out, error)))
      return false;
    if (!options.when) return true;
    std::vector<std::size_t> cols;
    for (const auto& name : options.when->names()) {
      const auto c = column_index(out.table, name);
      if (!c) {
        error = label + ": --when: no column '" + name + "' in the header (columns: " + joined(out.table.header, 30) + ")";
        return false;
      }
      cols.push_back(*c);
    }
    std::string bad;
    const auto value = [&](std::size_t k, std::size_t i) {
      double v = 0;
      const std::size_t r = out.rows[k];
      if (parse_number(out.table.cell(r, cols[i]), v)) return v;
      if (bad.empty())
        bad = label + ":" + std::to_string(out.table.line_number(r)) + ": --when: column '" +
              out.table.header[cols[i]] + "' holds '" + std::string(out.table.cell(r, cols[i])) + "', not a number";
      return std::nan("");
    };
    const bool kept = keep_rows(*options.when, label, options.command, static_cast<int>(out.columns.size()),
                                value, out, description.log, error);
    if (!bad.empty()) error = bad;
    return kept && bad.empty();
  }
  if (format != LogFormat::ULog && format != LogFormat::DataFlash && format != LogFormat::DataFlashText) {
    error = refusal(label, format, path, bytes.empty());
    return false;
  }
  if (!selection.columns.empty() && !options.calibration_columns) {
    error = label + ": --columns names CSV columns; a " + std::string(to_string(format)) +
            " log's magnetometer is chosen with --instance";
    return false;
  }
  if (selection.find_dim != 3) {
    error = label + (options.command == "fit" ? ": a log gives a 3-axis magnetometer: use --dim 3"
                                              : ": a log gives a 3-axis magnetometer: a 2-axis calibration does not apply to it");
    return false;
  }
  std::vector<FieldRef> watch;
  if (options.when)
    for (const auto& name : options.when->names()) {
      watch.emplace_back();
      if (!field_ref(name, watch.back(), error)) return false;
    }
  if (!from_stdin && !read_all(path, bytes)) {
    error = "cannot read '" + path + "'";
    return false;
  }
  LogData log;
  std::string why;
  const bool ok = format == LogFormat::ULog        ? read_ulog(bytes.data(), bytes.size(), log, why, watch)
                  : format == LogFormat::DataFlash ? read_dataflash(bytes.data(), bytes.size(), log, why, watch)
                                                   : read_dataflash_text(bytes.data(), bytes.size(), log, why, watch);
  if (!ok) {
    error = label + ": " + why;
    return false;
  }
  for (std::size_t w = 0; w < watch.size(); ++w) {
    const FieldFound& f = log.found[w];
    const bool ulog = format == LogFormat::ULog;
    if (!f.message) {
      error = label + ": --when: " + (ulog ? "no topic '" + watch[w].message + "' is logged in this ULog"
                                          : "no message '" + watch[w].message + "' in this " + to_string(format) + " log");
      return false;
    }
    if (!f.field) {
      error = label + ": --when: " + (ulog ? "topic " : "message ") + watch[w].message + " has no field '" +
              watch[w].field + "'" + (watch[w].instance >= 0 && !ulog ? " or no instance field (I)" : "") +
              " (its fields: " + joined(f.fields, 40) + ")";
      return false;
    }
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
  description.attitude_t = std::move(log.attitude_t);
  description.attitude = std::move(log.attitude_q);
  description.attitude_euler = format != LogFormat::ULog;
  description.current_t = std::move(log.battery_t);
  description.current = std::move(log.battery_current);
  for (const auto& w : description.warnings)
    std::cerr << "magcal " << options.command << ": warning: " << label << ": " << w << '\n';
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
  if (!options.when) return true;
  const std::size_t fields = watch.size();
  const auto value = [&](std::size_t row, std::size_t i) { return m->watched[out.rows[row] * fields + i]; };
  return keep_rows(*options.when, label, options.command, 3, value, out, description.log, error);
}

}  // namespace magcal_cli
