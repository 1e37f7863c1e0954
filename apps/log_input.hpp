// magcal CLI: the input of `magcal fit`, a CSV table or a flight log, picked by the file's first
// bytes (standard input too), never by its name alone.
//
// A log's magnetometer (--instance N) becomes the table the rest of the fit reads: columns t (s),
// mx_U, my_U, mz_U in the unit U (the log's own: G for ULog, mG for DataFlash; or --unit,
// converted), so that the window, the unit and the plot work as for a CSV file. Its GPS gives
// the place and date of the reference field when --location/--date are not given.
#pragma once

#include "csv.hpp"
#include "log_reader.hpp"

#include <nlohmann/json.hpp>

#include <optional>
#include <string>

namespace magcal_cli {

/// How a log is read: which magnetometer, and the unit of the table (empty: the log's own).
struct LogOptions {
  int instance = 0;
  std::string unit;
};

/// What load_input() found beside the samples.
struct InputDescription {
  LogFormat format = LogFormat::Csv;
  nlohmann::json log;  ///< null for CSV; else format, source, samples, instances, ... (the fit's "log")
  /// From the log's GPS (the median of its 3-D fixes; the date of the first with UTC time):
  std::optional<std::string> location;  ///< "LAT,LON,ALT_M" as --location takes it
  std::optional<std::string> date;      ///< "YYYY-MM-DD"
  std::vector<std::string> warnings;    ///< damage, truncation and the reader's notes
};

/// Reads `path` ("-": standard input). CSV goes to load_samples(); a ULog or DataFlash log to its
/// reader, then its magnetometer `options.instance` into `out` as described above (selection's
/// columns must be empty: a log's are fixed). Other formats (ROS bags, unknown binaries) are
/// refused with a message naming the formats known. False with `error` on failure.
bool load_input(const std::string& path, const SampleSelection& selection, const LogOptions& options,
                LoadedSamples& out, InputDescription& description, std::string& error);

/// The UTC date "YYYY-MM-DD" of `seconds` since 1970-01-01 (proleptic Gregorian calendar).
std::string utc_date(double seconds);

}  // namespace magcal_cli
