#include "csv.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cctype>
#include <fstream>
#include <iostream>
#include <set>
#include <streambuf>
#include <string>
#include <utility>
#include <vector>

namespace magcal_cli {
namespace {
/// Longest accepted line, in bytes; a longer one is refused with its line number. A row of
/// readings is well under 1 kB; 64 kB leaves room for wide logs.
constexpr std::size_t kMaxLineBytes = 64 * 1024;

std::string trim(const std::string& s) {
  std::size_t b = 0, e = s.size();
  while (b < e && (s[b] == ' ' || s[b] == '\t')) ++b;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t' || s[e - 1] == '\r')) --e;
  return s.substr(b, e - b);
}

std::vector<std::string> split_cells(const std::string& line) {
  std::vector<std::string> cells;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = line.find(',', start);
    if (comma == std::string::npos) {
      cells.push_back(trim(line.substr(start)));
      return cells;
    }
    cells.push_back(trim(line.substr(start, comma - start)));
    start = comma + 1;
  }
}

/// Reads one line (without its '\n') into `line`, refusing to buffer more than kMaxLineBytes:
/// an unbounded std::getline would let a file with no newline exhaust memory. Returns false at
/// the end of the input; sets `too_long` (and skips the rest of that line) when it is longer.
bool read_line(std::istream& in, std::string& line, bool& too_long) {
  line.clear();
  too_long = false;
  std::streambuf* buf = in.rdbuf();
  bool any = false;
  for (;;) {
    const int c = buf->sbumpc();
    if (c == std::char_traits<char>::eof()) {
      in.setstate(std::ios::eofbit);
      return any;
    }
    any = true;
    if (c == '\n') return true;
    if (line.size() >= kMaxLineBytes) {
      too_long = true;
      continue;  // drop the rest of the line, keep counting lines
    }
    line.push_back(static_cast<char>(c));
  }
}

bool blank(const std::string& line) {
  for (char c : line)
    if (c != ' ' && c != '\t' && c != '\r') return false;
  return true;
}
}  // namespace

std::vector<std::string> split_list(const std::string& text) { return split_cells(text); }

bool read_csv(std::istream& in, CsvTable& table, CsvError& error) {
  table = CsvTable{};
  std::string line;
  std::int64_t line_no = 0;
  bool have_header = false;
  bool too_long = false;
  while (read_line(in, line, too_long)) {
    ++line_no;
    if (too_long) {
      error = {line_no, "line is longer than " + std::to_string(kMaxLineBytes) +
                            " bytes (not a CSV of readings?)"};
      return false;
    }
    if (blank(line)) continue;
    if (!have_header) {
      if (line.size() >= 3 && static_cast<unsigned char>(line[0]) == 0xEF &&
          static_cast<unsigned char>(line[1]) == 0xBB && static_cast<unsigned char>(line[2]) == 0xBF)
        line.erase(0, 3);  // UTF-8 byte-order mark
      table.header = split_cells(line);
      std::set<std::string> seen;
      for (const auto& name : table.header) {
        if (name.empty()) {
          error = {line_no, "empty column name in the header"};
          return false;
        }
        if (!seen.insert(name).second) {
          error = {line_no, "duplicate column name '" + name + "' in the header"};
          return false;
        }
      }
      have_header = true;
      continue;
    }
    auto cells = split_cells(line);
    if (cells.size() != table.header.size()) {
      error = {line_no, "row has " + std::to_string(cells.size()) + " cells, the header has " +
                            std::to_string(table.header.size())};
      return false;
    }
    table.rows.push_back(std::move(cells));
    table.line_numbers.push_back(line_no);
  }
  if (in.bad()) {
    error = {line_no, "read error"};
    return false;
  }
  if (!have_header) {
    error = {0, "the file is empty: a header line of column names is needed"};
    return false;
  }
  return true;
}

std::optional<std::size_t> column_index(const CsvTable& table, const std::string& name) {
  for (std::size_t i = 0; i < table.header.size(); ++i)
    if (table.header[i] == name) return i;
  return std::nullopt;
}

std::optional<std::size_t> time_column(const CsvTable& table) {
  const auto t = column_index(table, "t");
  return t ? t : column_index(table, "t_s");
}

bool parse_number(const std::string& cell, double& value) {
  if (cell.empty()) return false;
  const char* begin = cell.c_str();
  char* end = nullptr;
  errno = 0;
  value = std::strtod(begin, &end);
  if (end == begin) return false;
  while (*end == ' ' || *end == '\t') ++end;
  if (end != begin + cell.size()) return false;  // trailing text, or an embedded NUL byte
  // strtod accepts hex floats; fine. ERANGE on overflow gives +-HUGE_VAL: reported as infinite.
  return true;
}

namespace {

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

using UnitTable = std::vector<std::pair<const char*, const char*>>;

/// Magnetic units a column name may end in (lower case -> the unit's name).
const UnitTable& magnetic_units() {
  static const UnitTable units = {
      {"ut", "uT"}, {"nt", "nT"}, {"mg", "mG"}, {"g", "G"}, {"t", "T"}, {"gauss", "G"},
      {"mgauss", "mG"}, {"milligauss", "mG"}, {"tesla", "T"}, {"microtesla", "uT"},
      {"nanotesla", "nT"}};
  return units;
}

/// Splits a lower-cased column name into its stem and a unit suffix of `units` (unit "" when it
/// has none, or an unknown one: then the stem is the whole name).
void split_unit(const std::string& name, std::string& stem, std::string& unit,
                const UnitTable& units = magnetic_units()) {
  stem = name;
  unit.clear();
  std::string body = name;
  // Brackets: "mx[ut]", "mx (ut)".
  if (!body.empty() && (body.back() == ']' || body.back() == ')')) {
    const char open = body.back() == ']' ? '[' : '(';
    const std::size_t at = body.rfind(open);
    if (at == std::string::npos) return;
    const std::string u = body.substr(at + 1, body.size() - at - 2);
    std::string s = body.substr(0, at);
    while (!s.empty() && (s.back() == ' ' || s.back() == '_')) s.pop_back();
    for (const auto& [k, v] : units)
      if (u == k) {
        stem = s;
        unit = v;
        return;
      }
    return;
  }
  // A suffix: the longest unit of the table that ends the name after a '_', ' ' or '-' (so
  // "gx_deg_s" reads as gx in deg_s), with a stem before it.
  std::size_t best = 0;
  const char* best_unit = nullptr;
  for (const auto& [k, v] : units) {
    const std::size_t n = std::char_traits<char>::length(k);
    if (n <= best || body.size() < n + 2 || body.compare(body.size() - n, n, k) != 0) continue;
    const char sep = body[body.size() - n - 1];
    if (sep != '_' && sep != ' ' && sep != '-') continue;
    best = n;
    best_unit = v;
  }
  if (!best_unit) return;
  stem = body.substr(0, body.size() - best - 1);
  unit = best_unit;
}

/// The first of `families` ("m%": % is the axis letter) whose dim columns are all in the header
/// once, with one unit suffix of `unit_table` on every axis.
bool find_axis_columns(const CsvTable& table, int dim, const std::vector<const char*>& families,
                       const UnitTable& unit_table, std::vector<std::string>& names,
                       std::string& unit) {
  const char axes[3] = {'x', 'y', 'z'};
  std::vector<std::string> stems(table.header.size()), units(table.header.size());
  for (std::size_t i = 0; i < table.header.size(); ++i) {
    split_unit(lower(table.header[i]), stems[i], units[i], unit_table);
    for (char& c : stems[i]) c = c == ' ' ? '_' : c;  // "Mag X" reads as mag_x
  }
  for (const char* family : families) {
    std::vector<std::string> found;
    std::string found_unit;
    bool complete = true;
    for (int a = 0; a < dim && complete; ++a) {
      std::string want = family;
      want.replace(want.find('%'), 1, 1, axes[a]);
      std::size_t hits = 0, at = 0;
      for (std::size_t i = 0; i < stems.size(); ++i)
        if (stems[i] == want) {
          ++hits;
          at = i;
        }
      if (hits != 1 || (a > 0 && units[at] != found_unit)) {
        complete = false;
        break;
      }
      if (a == 0) found_unit = units[at];
      found.push_back(table.header[at]);
    }
    if (complete) {
      names = found;
      unit = found_unit;
      return true;
    }
  }
  return false;
}

std::string header_list(const CsvTable& table) {
  std::string list;
  for (std::size_t i = 0; i < table.header.size() && i < 40; ++i)
    list += (i ? ", " : "") + table.header[i];
  if (table.header.size() > 40) list += ", ...";
  return std::to_string(table.header.size()) + " columns: " + list;
}

}  // namespace

bool find_field_columns(const CsvTable& table, int dim, std::vector<std::string>& names,
                        std::string& unit, std::string& error) {
  static const std::vector<const char*> families = {
      "m%",  "mag%", "mag_%", "mag.%", "m_%", "magnetometer_%", "magnetometer.%",
      "magnetic_field_%", "magnetic_field.%", "field_%", "field.%", "%"};
  if (find_axis_columns(table, dim, families, magnetic_units(), names, unit)) return true;
  error = "no magnetometer columns found by name (mx, mag_x, MagX, mx_uT, ...) among the header's " +
          header_list(table) + "; name them with --columns";
  return false;
}

bool find_inertial_columns(const CsvTable& table, bool gyro, std::vector<std::string>& names,
                           double& scale, std::string& error) {
  static const std::vector<const char*> accel_families = {
      "a%", "acc%", "acc_%", "acc.%", "accel%", "accel_%", "accel.%", "a_%", "accelerometer_%",
      "accelerometer.%", "linear_acceleration_%", "linear_acceleration.%", "acceleration_%"};
  static const std::vector<const char*> gyro_families = {
      "g%", "gyr%", "gyr_%", "gyro%", "gyro_%", "gyro.%", "g_%", "gyroscope_%", "gyroscope.%",
      "w%", "omega_%", "angular_velocity_%", "angular_velocity.%", "rate_%"};
  // Unit suffixes and their factor to m/s^2 or rad/s.
  static const UnitTable accel_units = {{"mps2", "m/s^2"}, {"ms2", "m/s^2"}, {"m_s2", "m/s^2"},
                                        {"m/s^2", "m/s^2"}, {"m/s2", "m/s^2"}, {"g", "g"},
                                        {"mg", "mg"}};
  static const UnitTable gyro_units = {{"radps", "rad/s"}, {"rad_s", "rad/s"}, {"rad/s", "rad/s"},
                                       {"dps", "deg/s"},   {"deg_s", "deg/s"}, {"deg/s", "deg/s"},
                                       {"degps", "deg/s"}};
  std::string unit;
  if (find_axis_columns(table, 3, gyro ? gyro_families : accel_families,
                        gyro ? gyro_units : accel_units, names, unit)) {
    scale = unit == "g" ? 9.80665 : unit == "mg" ? 9.80665e-3 : unit == "deg/s" ? 3.14159265358979323846 / 180.0 : 1.0;
    return true;
  }
  error = std::string(gyro ? "--gyro auto: no gyroscope columns found by name (gx, gyro_x, GyroX, "
                             "gx_radps, gx_dps, ...)"
                           : "--accel auto: no accelerometer columns found by name (ax, acc_x, "
                             "AccX, ax_mps2, ax_g, ...)") +
          " among the header's " + header_list(table) + "; name them";
  return false;
}

bool load_samples(const std::string& path, const SampleSelection& selection, LoadedSamples& out,
                  std::string& error) {
  out = LoadedSamples{};
  const bool from_stdin = path == "-";
  const std::string label = from_stdin ? std::string("<stdin>") : path;
  std::ifstream file;
  if (!from_stdin) {
    file.open(path, std::ios::binary);
    if (!file) {
      error = "cannot open '" + path + "'";
      return false;
    }
  }
  std::istream& in = from_stdin ? std::cin : static_cast<std::istream&>(file);
  CsvError err;
  if (!read_csv(in, out.table, err)) {
    error = label + (err.line > 0 ? ":" + std::to_string(err.line) : std::string()) + ": " +
            err.message;
    return false;
  }
  const auto& table = out.table;
  out.names = selection.columns;
  if (out.names.empty() && selection.find_dim > 0) {
    std::string why;
    if (!find_field_columns(table, selection.find_dim, out.names, out.unit, why)) {
      error = label + ": " + why;
      return false;
    }
  }
  for (const auto& name : out.names) {
    const auto idx = column_index(table, name);
    if (!idx) {
      error = label + ": no column named '" + name + "' in the header";
      return false;
    }
    out.columns.push_back(*idx);
  }
  std::optional<std::size_t> tcol;
  if (selection.t0) {
    tcol = time_column(table);
    if (!tcol) {
      error = label + ": --window needs a time column named 't' or 't_s'";
      return false;
    }
  }
  const std::size_t dim = out.columns.size();
  out.values.reserve(table.rows.size() * dim);
  std::vector<double> v(dim);
  for (std::size_t r = 0; r < table.rows.size(); ++r) {
    const auto& row = table.rows[r];
    const auto where = [&]() { return label + ":" + std::to_string(table.line_numbers[r]); };
    if (tcol) {
      double t = 0;
      if (!parse_number(row[*tcol], t) || !std::isfinite(t)) {
        error = where() + ": time cell '" + row[*tcol] + "' is not a finite number";
        return false;
      }
      if (t < *selection.t0 || t > *selection.t1) continue;
    }
    ++out.in_window;
    bool finite = true;
    for (std::size_t c = 0; c < dim; ++c) {
      if (!parse_number(row[out.columns[c]], v[c])) {
        error = where() + ": cell '" + row[out.columns[c]].substr(0, 40) + "' in column '" +
                out.names[c] + "' is not a number";
        return false;
      }
      finite = finite && std::isfinite(v[c]);
    }
    if (!finite) {
      if (selection.strict) {
        error = where() + ": non-finite value in the field columns (--strict)";
        return false;
      }
      if (out.skipped++ == 0) out.first_skipped_line = table.line_numbers[r];
      continue;
    }
    out.rows.push_back(r);
    out.values.insert(out.values.end(), v.begin(), v.end());
  }
  return true;
}

}  // namespace magcal_cli
