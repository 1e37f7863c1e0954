// magcal CLI: the subcommands and the exit-code convention.
//
// Exit codes: 0 success; 2 usage errors, unreadable or malformed input (message on stderr, with
// the line number where there is one); 3 data that cannot be calibrated (the JSON result is
// still printed, with the status and reason); for export, 3 is a calibration the firmware's
// parameters cannot carry (the reason on stderr).
#pragma once

#include <CLI/CLI.hpp>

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

}  // namespace magcal_cli
