// magcal CLI: the subcommands and the exit-code convention.
//
// Exit codes: 0 success; 2 usage errors, unreadable or malformed input (message on stderr, with
// the line number where there is one); 3 data that cannot be calibrated (the JSON result is
// still printed, with the status and reason); for export, 3 is a calibration the firmware's
// parameters cannot carry (the reason on stderr).
#pragma once

#include <CLI/CLI.hpp>
#include <nlohmann/json_fwd.hpp>

#include <limits>
#include <string>

namespace magcal_cli {

inline constexpr int kExitOk = 0;
inline constexpr int kExitUsage = 2;
inline constexpr int kExitCannotCalibrate = 3;
inline constexpr int kExitCannotExport = 3;

/// Adds `fit` to `app`; after parsing, `*exit_code` holds its exit code.
CLI::App* add_fit_command(CLI::App& app, int* exit_code);
/// Adds `apply` to `app`.
CLI::App* add_apply_command(CLI::App& app, int* exit_code);
/// Adds `heading` to `app`.
CLI::App* add_heading_command(CLI::App& app, int* exit_code);
/// Adds `export` to `app`.
CLI::App* add_export_command(CLI::App& app, int* exit_code);

/// magcal fit --export: the firmware (empty: no export), the file (empty: standard output, the
/// fit's JSON then only in --output) and the firmware's options.
struct FitExport {
  std::string to;
  std::string output;
  double lsb_per_gauss = std::numeric_limits<double>::quiet_NaN();
};
/// Adds --export, --export-output and --lsb-per-gauss to `fit`, bound to `e`.
void add_fit_export_options(CLI::App& fit, FitExport& e);
/// Writes the Ok fit `j` (its JSON: hard_iron, correction, unit, field, and a log's instance and
/// device id for the compass slot) as `e.to`'s parameters; the exit code (kExitCannotExport with
/// the exporter's reason on stderr when the firmware cannot carry it).
int export_fit(const FitExport& e, const nlohmann::json& j);

}  // namespace magcal_cli
