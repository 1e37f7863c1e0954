// magcal CLI: see calibration_file.hpp.
#include "calibration_file.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <set>
#include <utility>

namespace magcal_cli {
namespace {

/// How far a correction may stray from its model's shape, relative to its largest entry. A file
/// `magcal fit` writes holds each number exactly (nlohmann_json prints the shortest text that
/// reads back as the same double), so what remains is the fit's own rounding, far below this;
/// an edit that changes the model is far above it.
constexpr double kShapeTolerance = 1e-9;

/// A JSON value for a message, on one line and in ASCII: a string or number as written (cut
/// when long), a list or object by its kind (printing it would recurse into its depth).
std::string shown(const nlohmann::json& v) {
  if (v.is_array()) return "a list";
  if (v.is_object()) return "an object";
  std::string s = v.dump(-1, ' ', /*ensure_ascii=*/true, nlohmann::json::error_handler_t::replace);
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

/// `v` with `digits` significant digits.
std::string number(double v, int digits = 6) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return buf;
}

std::string entry(Eigen::Index i, Eigen::Index k) {
  return "[" + std::to_string(i) + "][" + std::to_string(k) + "]";
}

/// Why the correction `w` cannot be what the model `model` gives, or an empty string when it can.
std::string model_contradiction(const std::string& model, const Eigen::MatrixXd& w) {
  const Eigen::Index dim = w.rows();
  const double tol = kShapeTolerance * w.cwiseAbs().maxCoeff();
  const std::string said = "'model' is \"" + model + "\" but 'correction' ";
  if (model == "sphere" || model == "axis") {
    const char* shape = model == "sphere" ? "is not a multiple of the identity: " : "is not diagonal: ";
    for (Eigen::Index i = 0; i < dim; ++i)
      for (Eigen::Index k = 0; k < dim; ++k)
        if (i != k && std::abs(w(i, k)) > tol)
          return said + shape + entry(i, k) + " is " + number(w(i, k));
    for (Eigen::Index i = 0; i < dim; ++i) {
      if (!(w(i, i) > 0))
        return said + "has a diagonal entry that is not positive: " + entry(i, i) + " is " + number(w(i, i));
      if (model == "sphere" && std::abs(w(i, i) - w(0, 0)) > tol)
        return said + shape + "its diagonal holds " + number(w(0, 0)) + " and " + number(w(i, i));
    }
    return {};
  }
  if (model == "full") {
    for (Eigen::Index i = 0; i < dim; ++i)
      for (Eigen::Index k = i + 1; k < dim; ++k)
        if (std::abs(w(i, k) - w(k, i)) > tol)
          return said + "is not symmetric: " + entry(i, k) + " is " + number(w(i, k)) + " and " +
                 entry(k, i) + " is " + number(w(k, i));
    // Scaled to a largest entry of 1, as for the determinant: the factorisation squares them.
    const Eigen::MatrixXd unit = w / w.cwiseAbs().maxCoeff();
    const Eigen::MatrixXd sym = 0.5 * (unit + unit.transpose());
    if (Eigen::LLT<Eigen::MatrixXd>(sym).info() != Eigen::Success)
      return said + "is not positive definite";
    return {};
  }
  if (model == "aligned") {
    // R W, a rotation times one of the models above: any matrix of positive determinant.
    if (dim != 3) return "'model' is \"aligned\" but the calibration is 2-D (an alignment is 3-D)";
    return {};
  }
  return "unknown 'model' " + shown(nlohmann::json(model)) + " (sphere, axis, full or aligned)";
}

}  // namespace

bool parse_calibration(std::string_view text, const std::string& name, CalibrationFile& out,
                       std::string& error) {
  out = CalibrationFile{};
  const auto fail = [&](const std::string& what) {
    error = name + ": " + what;
    return false;
  };
  // nlohmann_json keeps the last of a repeated key without a word; the parser's callback sees
  // every key as it is read, with the keys of each open object.
  std::vector<std::set<std::string>> open_objects;
  std::string repeated;
  bool has_repeated = false;
  const auto callback = [&](int, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
    using Event = nlohmann::json::parse_event_t;
    if (event == Event::object_start) {
      open_objects.emplace_back();
    } else if (event == Event::object_end) {
      if (!open_objects.empty()) open_objects.pop_back();
    } else if (event == Event::key && !has_repeated && !open_objects.empty() && parsed.is_string()) {
      if (!open_objects.back().insert(parsed.get<std::string>()).second) {
        has_repeated = true;
        repeated = parsed.get<std::string>();
      }
    }
    return true;
  };
  const nlohmann::json j =
      nlohmann::json::parse(text.data(), text.data() + text.size(), callback, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) return fail("not a JSON object");
  if (has_repeated)
    return fail("the key " + shown(nlohmann::json(repeated)) + " appears twice in one object");
  return parse_calibration_json(j, name, out, error);
}

bool parse_calibration_json(const nlohmann::json& j, const std::string& name, CalibrationFile& out,
                            std::string& error) {
  out = CalibrationFile{};
  const auto fail = [&](const std::string& what) {
    error = name + ": " + what;
    return false;
  };
  if (!j.is_object()) return fail("not a JSON object");
  const auto status = j.find("status");
  if (status != j.end() && *status != "ok")
    return fail("the calibration's status is " + shown(*status) + ", not \"ok\"");
  for (const char* key : {"hard_iron", "correction"}) {
    if (!j.contains(key)) return fail("missing key '" + std::string(key) + "'");
  }
  const nlohmann::json& jb = j.at("hard_iron");
  const nlohmann::json& jw = j.at("correction");
  if (!jb.is_array() || (jb.size() != 2 && jb.size() != 3))
    return fail("'hard_iron' must be a list of 2 or 3 numbers");
  const Eigen::Index dim = static_cast<Eigen::Index>(jb.size());
  std::string sized_by = "'hard_iron' holds " + std::to_string(dim) + " numbers";
  const auto jdim = j.find("dim");
  if (jdim != j.end()) {
    if (!jdim->is_number_integer() || (*jdim != 2 && *jdim != 3))
      return fail("'dim' must be 2 or 3, not " + shown(*jdim));
    if (*jdim != dim) return fail("'dim' is " + shown(*jdim) + " but " + sized_by);
    sized_by = "'dim' is " + std::to_string(dim);
  }
  Eigen::VectorXd b(dim);
  Eigen::MatrixXd w(dim, dim);
  for (Eigen::Index i = 0; i < dim; ++i) {
    const auto& x = jb[static_cast<std::size_t>(i)];
    if (!x.is_number()) return fail("'hard_iron' holds a non-number at [" + std::to_string(i) + "]");
    b(i) = x.get<double>();
  }
  if (!jw.is_array())
    return fail("'correction' must be " + std::to_string(dim) + " rows (it is " + shown(jw) + "), as " + sized_by);
  if (static_cast<Eigen::Index>(jw.size()) != dim)
    return fail("'correction' must be " + std::to_string(dim) + " rows (it has " + std::to_string(jw.size()) +
                "), as " + sized_by);
  for (Eigen::Index i = 0; i < dim; ++i) {
    const auto& row = jw[static_cast<std::size_t>(i)];
    if (!row.is_array() || static_cast<Eigen::Index>(row.size()) != dim)
      return fail("'correction' row " + std::to_string(i) + " must hold " + std::to_string(dim) +
                  " numbers (it " + (row.is_array() ? "holds " + std::to_string(row.size()) : "is " + shown(row)) +
                  "): the matrix must be square");
    for (Eigen::Index k = 0; k < dim; ++k) {
      const auto& x = row[static_cast<std::size_t>(k)];
      if (!x.is_number()) return fail("'correction' holds a non-number at " + entry(i, k));
      w(i, k) = x.get<double>();
    }
  }
  if (!b.allFinite() || !w.allFinite()) return fail("the calibration holds non-finite numbers");
  // Singular relative to its size: the determinant of W over its largest entry (computing
  // det(W) itself overflows for entries near 1e300, and then every such W looked singular).
  const double largest = w.cwiseAbs().maxCoeff();
  const double det = largest > 0 ? (w / largest).determinant() : 0.0;
  if (!std::isfinite(det)) return fail("the correction matrix has no finite determinant");
  if (!(std::abs(det) > 1e-12))
    return fail("the correction matrix is singular (determinant " + number(det, 3) +
                " relative to its largest entry)");
  if (det < 0)
    return fail("the correction matrix has a negative determinant (" + number(det, 3) +
                " relative to its largest entry): a reflection, which no fit gives");
  const auto model = j.find("model");
  if (model != j.end()) {
    if (!model->is_string())
      return fail("'model' must be a name (sphere, axis, full or aligned), not " + shown(*model));
    out.model = model->get<std::string>();
    const std::string why = model_contradiction(out.model, w);
    if (!why.empty()) return fail(why);
  }
  const auto field = j.find("field");
  if (field != j.end() &&
      !(field->is_number() && std::isfinite(field->get<double>()) && field->get<double>() > 0))
    return fail("'field' (the field strength) must be a positive number, not " + shown(*field));
  const auto columns = j.find("columns");
  if (columns != j.end()) {
    if (!columns->is_array()) return fail("'columns' must be a list of column names, not " + shown(*columns));
    for (const auto& c : *columns) {
      if (!c.is_string()) return fail("'columns' holds " + shown(c) + ", not a column name");
      const std::string& n = c.get_ref<const std::string&>();
      for (const auto& before : out.columns)
        if (before == n) return fail("'columns' names " + shown(c) + " twice");
      out.columns.push_back(n);
    }
    if (!out.columns.empty() && static_cast<Eigen::Index>(out.columns.size()) != dim)
      return fail("'columns' names " + std::to_string(out.columns.size()) + " columns but " + sized_by);
  }
  const auto unit = j.find("unit");
  if (unit != j.end() && unit->is_string()) out.unit = unit->get<std::string>();
  if (field != j.end()) out.field = field->get<double>();
  out.hard_iron = b;
  out.correction = w;
  return true;
}

bool load_calibration(const std::string& path, CalibrationFile& out, std::string& error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    error = "cannot open calibration '" + path + "'";
    return false;
  }
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return parse_calibration(text, path, out, error);
}

bool load_calibration(const std::string& path, Eigen::VectorXd& b, Eigen::MatrixXd& w,
                      std::vector<std::string>& columns, std::string& error, std::string* unit) {
  CalibrationFile cal;
  if (!load_calibration(path, cal, error)) return false;
  b = std::move(cal.hard_iron);
  w = std::move(cal.correction);
  columns = std::move(cal.columns);
  if (unit) *unit = std::move(cal.unit);
  return true;
}

bool inertial_columns(const LoadedSamples& loaded, const std::vector<std::string>& names,
                      const char* what, Eigen::Matrix3Xd& out, std::string& error,
                      const std::vector<std::size_t>* rows_given) {
  const std::vector<std::size_t>& rows = rows_given ? *rows_given : loaded.rows;
  std::size_t col[3] = {0, 0, 0};
  for (int i = 0; i < 3; ++i) {
    const auto idx = column_index(loaded.table, names[static_cast<std::size_t>(i)]);
    if (!idx) {
      error = std::string(what) + ": no column named '" + names[static_cast<std::size_t>(i)] + "'";
      return false;
    }
    col[i] = *idx;
  }
  out.resize(3, static_cast<Eigen::Index>(rows.size()));
  for (std::size_t k = 0; k < rows.size(); ++k) {
    for (int i = 0; i < 3; ++i) {
      double v = 0;
      const std::string_view cell = loaded.table.cell(rows[k], col[i]);
      if (!parse_number(cell, v)) {
        error = std::string(what) + ": line " + std::to_string(loaded.table.line_number(rows[k])) +
                ": cell '" + std::string(cell.substr(0, 40)) + "' is not a number";
        return false;
      }
      out(i, static_cast<Eigen::Index>(k)) = v;  // non-finite: the alignment skips the sample
    }
  }
  return true;
}

bool inertial_matrix(const LoadedSamples& loaded, const std::string& spec, bool gyro,
                     Eigen::Matrix3Xd& out, std::string& error, const std::vector<std::size_t>* rows) {
  const char* what = gyro ? "--gyro" : "--accel";
  std::vector<std::string> names;
  double scale = 1.0;
  if (spec == "auto") {
    if (!find_inertial_columns(loaded.table, gyro, names, scale, error)) return false;
  } else {
    names = split_list(spec);
    if (names.size() != 3) {
      error = gyro ? "--gyro must name 3 columns (gx,gy,gz, rad/s), or be auto"
                   : "--accel must name 3 columns (ax,ay,az), or be auto";
      return false;
    }
  }
  if (!inertial_columns(loaded, names, what, out, error, rows)) return false;
  if (scale != 1.0) out *= scale;
  return true;
}

std::size_t read_times(const CsvTable& table, std::size_t tcol, const std::vector<std::size_t>& rows,
                       Eigen::VectorXd& out) {
  out.resize(static_cast<Eigen::Index>(rows.size()));
  std::size_t first_bad = rows.size();
  for (std::size_t k = 0; k < rows.size(); ++k) {
    double t = 0;
    if (!parse_number(table.cell(rows[k], tcol), t)) t = std::nan("");
    out(static_cast<Eigen::Index>(k)) = t;
    if (first_bad == rows.size() &&
        (!std::isfinite(t) || (k > 0 && !(t > out(static_cast<Eigen::Index>(k) - 1)))))
      first_bad = k;
  }
  return first_bad;
}

bool load_calibration_and_columns(const std::string& path, const std::string& columns, Eigen::VectorXd& b,
                                  Eigen::MatrixXd& w, std::vector<std::string>& names, std::string& error,
                                  std::string* unit) {
  if (!load_calibration(path, b, w, names, error, unit)) return false;
  if (!columns.empty()) names = split_list(columns);
  if (!names.empty() && static_cast<Eigen::Index>(names.size()) != b.size()) {
    error = "--columns must name " + std::to_string(b.size()) + " columns";
    return false;
  }
  return true;
}

bool load_field_log(const std::string& file, const std::vector<std::string>& names, Eigen::Index dim,
                    bool strict, LoadedSamples& loaded, std::string& error, const FieldLogOptions& log,
                    InputDescription& description) {
  SampleSelection selection;
  selection.columns = names;
  selection.find_dim = static_cast<int>(dim);
  selection.strict = strict;
  LogOptions options;
  options.instance = log.instance;
  options.unit = log.unit;
  options.command = log.command;
  options.calibration_columns = !log.columns_given;
  options.when = log.when;
  return load_input(file, selection, options, loaded, description, error);
}

std::string join_cells(const std::vector<std::string>& cells) {
  std::string out;
  for (std::size_t c = 0; c < cells.size(); ++c) out += (c ? "," : "") + cells[c];
  return out;
}

}  // namespace magcal_cli
