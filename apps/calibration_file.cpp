// magcal CLI: see calibration_file.hpp.
#include "calibration_file.hpp"

#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>

namespace magcal_cli {

bool load_calibration(const std::string& path, Eigen::VectorXd& b, Eigen::MatrixXd& w,
                      std::vector<std::string>& columns, std::string& error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    error = "cannot open calibration '" + path + "'";
    return false;
  }
  const nlohmann::json j = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) {
    error = path + ": not a JSON object";
    return false;
  }
  if (j.contains("status") && j["status"] != "ok") {
    error = path + ": the calibration's status is " + j["status"].dump() + ", not \"ok\"";
    return false;
  }
  for (const char* key : {"hard_iron", "correction"}) {
    if (!j.contains(key)) {
      error = path + ": missing key '" + std::string(key) + "'";
      return false;
    }
  }
  const auto& jb = j["hard_iron"];
  const auto& jw = j["correction"];
  if (!jb.is_array() || (jb.size() != 2 && jb.size() != 3)) {
    error = path + ": 'hard_iron' must be a list of 2 or 3 numbers";
    return false;
  }
  const Eigen::Index dim = static_cast<Eigen::Index>(jb.size());
  b.resize(dim);
  w.resize(dim, dim);
  for (Eigen::Index i = 0; i < dim; ++i) {
    if (!jb[i].is_number()) {
      error = path + ": 'hard_iron' holds a non-number";
      return false;
    }
    b(i) = jb[i].get<double>();
  }
  if (!jw.is_array() || static_cast<Eigen::Index>(jw.size()) != dim) {
    error = path + ": 'correction' must be " + std::to_string(dim) + " rows";
    return false;
  }
  for (Eigen::Index i = 0; i < dim; ++i) {
    if (!jw[i].is_array() || static_cast<Eigen::Index>(jw[i].size()) != dim) {
      error = path + ": 'correction' row " + std::to_string(i) + " must hold " +
              std::to_string(dim) + " numbers";
      return false;
    }
    for (Eigen::Index k = 0; k < dim; ++k) {
      if (!jw[i][k].is_number()) {
        error = path + ": 'correction' holds a non-number";
        return false;
      }
      w(i, k) = jw[i][k].get<double>();
    }
  }
  if (!b.allFinite() || !w.allFinite()) {
    error = path + ": the calibration holds non-finite numbers";
    return false;
  }
  // Singular relative to its size: the determinant of W over its largest entry (computing
  // det(W) itself overflows for entries near 1e300, and then every such W looked singular).
  const double largest = w.cwiseAbs().maxCoeff();
  const double det = largest > 0 ? (w / largest).determinant() : 0.0;
  if (!(std::abs(det) > 1e-12)) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.3g", det);
    error = path + ": the correction matrix is singular (determinant " + buf +
            " relative to its largest entry)";
    return false;
  }
  if (j.contains("columns") && j["columns"].is_array()) {
    for (const auto& c : j["columns"])
      if (c.is_string()) columns.push_back(c.get<std::string>());
  }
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
    const auto& row = loaded.table.rows[rows[k]];
    for (int i = 0; i < 3; ++i) {
      double v = 0;
      if (!parse_number(row[col[i]], v)) {
        error = std::string(what) + ": line " + std::to_string(loaded.table.line_numbers[rows[k]]) +
                ": cell '" + row[col[i]].substr(0, 40) + "' is not a number";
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
    if (!parse_number(table.rows[rows[k]][tcol], t)) t = std::nan("");
    out(static_cast<Eigen::Index>(k)) = t;
    if (first_bad == rows.size() &&
        (!std::isfinite(t) || (k > 0 && !(t > out(static_cast<Eigen::Index>(k) - 1)))))
      first_bad = k;
  }
  return first_bad;
}

bool load_calibration_and_columns(const std::string& path, const std::string& columns, Eigen::VectorXd& b,
                                  Eigen::MatrixXd& w, std::vector<std::string>& names, std::string& error) {
  if (!load_calibration(path, b, w, names, error)) return false;
  if (!columns.empty()) names = split_list(columns);
  if (!names.empty() && static_cast<Eigen::Index>(names.size()) != b.size()) {
    error = "--columns must name " + std::to_string(b.size()) + " columns";
    return false;
  }
  return true;
}

bool load_field_log(const std::string& file, const std::vector<std::string>& names, Eigen::Index dim,
                    bool strict, LoadedSamples& loaded, std::string& error) {
  SampleSelection selection;
  selection.columns = names;
  selection.find_dim = static_cast<int>(dim);
  selection.strict = strict;
  return load_samples(file, selection, loaded, error);
}

std::string join_cells(const std::vector<std::string>& cells) {
  std::string out;
  for (std::size_t c = 0; c < cells.size(); ++c) out += (c ? "," : "") + cells[c];
  return out;
}

}  // namespace magcal_cli
