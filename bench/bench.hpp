// magcal benchmark: shared declarations of the accuracy study and the speed study.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace magcal::bench {

enum class Mode { Smoke, Default, Full };

struct Settings {
  Mode mode = Mode::Default;
  std::uint64_t seed = 20240401;
  int samples = 300;      ///< readings per Monte Carlo trial
  int trials = 0;         ///< per grid cell; 0 = the mode's default
  std::string out_dir = "bench-results";
  bool speed = true;
  bool plots = true;
};

/// Runs the Monte Carlo accuracy grid, the paper's claims and the plot data; prints its tables,
/// writes CSV files into `out_dir` and returns everything as JSON. `ok` turns false when a number
/// that must be finite is not (the smoke test's check).
nlohmann::json run_accuracy(const Settings& s, bool& ok);

/// Runs the models' grid (random poles; axis, full and auto; model-choice rates and targets).
nlohmann::json run_models(const Settings& s, bool& ok);

/// Runs the trust study (bench/trust.hpp: the defaults against the fixed models, the sigmas and
/// gates, the spikes, the blocked cell, the default path's cost; PASS/MISS targets).
nlohmann::json run_trust(const Settings& s, bool& ok);

/// Runs the refinement's study (efficiency against the bound, spikes, cost; bench/refine.cpp).
nlohmann::json run_refine(const Settings& s, bool& ok);

/// Runs the heading-domain swing baseline against the field-domain calibration at the swing's
/// place and 2,000 km away (bench/swing.cpp; needs magcal::geomag).
nlohmann::json run_swing(const Settings& s, bool& ok);

/// Runs the vector fit's study on simulated flights (bench/vector.cpp).
nlohmann::json run_vector(const Settings& s, bool& ok);

/// Runs the speed study with Google Benchmark; prints the ratios and targets, writes speed.csv.
nlohmann::json run_speed(const Settings& s, bool& ok);

/// Times the CLI's CSV reader on a generated log of 10^6 rows against the floor of reading its
/// bytes and the reader it replaced, and the CLI's whole fit on it; prints the figures and the
/// targets (bench/csv_speed.cpp).
nlohmann::json run_csv_speed(const Settings& s, bool& ok);
/// The native ULog and DataFlash readers, and `magcal fit` on a DataFlash log, with their
/// targets (bench/csv_speed.cpp).
nlohmann::json run_log_speed(const Settings& s, bool& ok);

/// The machine the benchmark runs on: CPU model, cores, compiler, flags.
nlohmann::json machine_info();

/// Opens out_dir/name for writing (creating out_dir); throws on failure.
std::string out_path(const Settings& s, const std::string& name);

}  // namespace magcal::bench
