// magcal apply --calibration cal.json [--columns mx,my,mz] [--strict] [--instance N]
//              [--when CONDITION] FILE.csv|FILE.ulg|FILE.bin|FILE.log|-
// Writes FILE.csv to stdout with the field columns replaced by W (h - b). Rows whose field
// values are NaN or Inf are dropped (counted on stderr); --strict refuses them. A ULog or
// DataFlash log is read as magcal fit reads it (log_input.hpp): its magnetometer --instance N as
// the table t, mx_U, my_U, mz_U in the calibration's unit U. --when keeps the rows where a
// condition holds (log_input.hpp's RowCondition).
#include "commands.hpp"
#include "calibration_file.hpp"
#include "csv.hpp"

#include <magcal/core/calibration.hpp>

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
  int instance = 0;
  std::string when;
};

int apply_error(const std::string& message) {
  std::cerr << "magcal apply: " << message << '\n';
  return kExitUsage;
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
  FieldLogOptions log{"apply", !a.columns.empty(), a.instance, {}, nullptr};
  if (!load_calibration_and_columns(a.calibration, a.columns, b, w, names, error, &log.unit)) return apply_error(error);
  RowCondition when;
  if (!a.when.empty() && !when.parse(a.when, error)) return apply_error(error);
  if (!a.when.empty()) log.when = &when;
  LoadedSamples loaded;
  InputDescription input;
  if (!load_field_log(a.file, names, b.size(), a.strict, loaded, error, log, input)) return apply_error(error);
  const CsvTable& table = loaded.table;
  std::string out = join_cells(table.header) + '\n';
  const std::int64_t skipped = loaded.skipped;
  const Eigen::Index dim = b.size();
  // The field index written into each column, -1 for the columns copied as they are (a column
  // named twice in --columns takes the last).
  std::vector<int> field_of(table.header.size(), -1);
  for (std::size_t c = 0; c < loaded.columns.size(); ++c) field_of[loaded.columns[c]] = static_cast<int>(c);
  for (std::size_t k = 0; k < loaded.rows.size(); ++k) {
    const std::size_t r = loaded.rows[k];
    const Eigen::VectorXd h = Eigen::Map<const Eigen::VectorXd>(loaded.values.data() + k * dim, dim);
    const Eigen::VectorXd cal = w * (h - b);
    if (!cal.allFinite())
      return apply_error(a.file + ":" + std::to_string(table.line_number(r)) +
                         ": the calibrated value overflows");
    for (std::size_t c = 0; c < table.header.size(); ++c) {
      if (c) out += ',';
      if (field_of[c] < 0)
        out += table.cell(r, c);
      else
        out += format_number(cal(static_cast<Eigen::Index>(field_of[c])));
    }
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
  CLI::App* cmd = app.add_subcommand("apply", "Apply a calibration (JSON from `magcal fit`) to a CSV or flight log");
  cmd->add_option("FILE", args->file,
                  "CSV file with a header line, PX4 ULog or ArduPilot DataFlash log (as in fit), or - for "
                  "standard input")->required();
  cmd->add_option("--instance", args->instance, "the magnetometer of a ULog or DataFlash log (as in fit)")
      ->check(CLI::Range(0, 255));
  cmd->add_option("--when", args->when,
                  "CONDITION: only the rows where it holds, e.g. 'GPS.Spd > 3 and ATT.Roll < 30' (as in fit)");
  cmd->add_option("--calibration", args->calibration, "JSON written by `magcal fit`")->required();
  cmd->add_option("--columns", args->columns, "field columns (default: the calibration's, or found by their common names as in fit)");
  cmd->add_flag("--strict", args->strict, "refuse rows with NaN or Inf instead of dropping them");
  cmd->callback([args, exit_code]() { *exit_code = run_apply(*args); });
  return cmd;
}

}  // namespace magcal_cli
