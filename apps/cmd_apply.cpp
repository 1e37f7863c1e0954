// magcal apply --calibration cal.json [--columns mx,my,mz] [--strict] FILE.csv|-
// Writes FILE.csv to stdout with the field columns replaced by W (h - b). Rows whose field
// values are NaN or Inf are dropped (counted on stderr); --strict refuses them.
#include "commands.hpp"
#include "csv.hpp"

#include <magcal/calibration.hpp>

#include <Eigen/Core>
#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

namespace magcal_cli {
namespace {

struct ApplyArgs {
  std::string file;
  std::string calibration;
  std::string columns;
  bool strict = false;
};

int apply_error(const std::string& message) {
  std::cerr << "magcal apply: " << message << '\n';
  return kExitUsage;
}

/// Reads hard_iron (Dim numbers) and correction (Dim rows of Dim) from a fit's JSON.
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

std::string format_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

int run_apply(const ApplyArgs& a) {
  Eigen::VectorXd b;
  Eigen::MatrixXd w;
  std::vector<std::string> names;
  std::string error;
  if (!load_calibration(a.calibration, b, w, names, error)) return apply_error(error);
  if (!a.columns.empty()) names = split_list(a.columns);
  if (!names.empty() && static_cast<Eigen::Index>(names.size()) != b.size())
    return apply_error("--columns must name " + std::to_string(b.size()) + " columns");

  SampleSelection selection;
  selection.columns = names;  // empty: found by their common names, as magcal fit does
  selection.find_dim = static_cast<int>(b.size());
  selection.strict = a.strict;
  LoadedSamples loaded;
  if (!load_samples(a.file, selection, loaded, error)) return apply_error(error);
  const CsvTable& table = loaded.table;
  std::string out;
  for (std::size_t c = 0; c < table.header.size(); ++c) out += (c ? "," : "") + table.header[c];
  out += '\n';
  const std::int64_t skipped = loaded.skipped;
  const Eigen::Index dim = b.size();
  for (std::size_t k = 0; k < loaded.rows.size(); ++k) {
    const std::size_t r = loaded.rows[k];
    auto row = table.rows[r];
    const Eigen::VectorXd h = Eigen::Map<const Eigen::VectorXd>(loaded.values.data() + k * dim, dim);
    const Eigen::VectorXd cal = w * (h - b);
    if (!cal.allFinite())
      return apply_error(a.file + ":" + std::to_string(table.line_numbers[r]) +
                         ": the calibrated value overflows");
    for (std::size_t c = 0; c < loaded.columns.size(); ++c)
      row[loaded.columns[c]] = format_number(cal(static_cast<Eigen::Index>(c)));
    for (std::size_t c = 0; c < row.size(); ++c) out += (c ? "," : "") + row[c];
    out += '\n';
  }
  std::cout << out;
  if (skipped > 0)
    std::cerr << "magcal apply: warning: dropped " << skipped
              << " row(s) with NaN or Inf in the field columns\n";
  return kExitOk;
}

}  // namespace

CLI::App* add_apply_command(CLI::App& app, int* exit_code) {
  auto args = std::make_shared<ApplyArgs>();
  CLI::App* cmd = app.add_subcommand("apply", "Apply a calibration (JSON from `magcal fit`) to a CSV log");
  cmd->add_option("FILE", args->file, "CSV file with a header line")->required();
  cmd->add_option("--calibration", args->calibration, "JSON written by `magcal fit`")->required();
  cmd->add_option("--columns", args->columns, "field columns (default: the calibration's, or found by their common names as in fit)");
  cmd->add_flag("--strict", args->strict, "refuse rows with NaN or Inf instead of dropping them");
  cmd->callback([args, exit_code]() { *exit_code = run_apply(*args); });
  return cmd;
}

}  // namespace magcal_cli
