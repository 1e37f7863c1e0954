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

/// A condition on a row (--when), MAGFit's `--condition` in a small strict grammar:
///   condition  := conjunction { "or" conjunction }
///   conjunction := comparison { "and" comparison }
///   comparison := NAME OP NUMBER | "(" condition ")"
/// with OP one of < <= > >= == !=, NUMBER a finite decimal number, and NAME letters, digits,
/// '_', '.', '[', ']' starting with a letter or '_': a CSV column's name, or a log's MSG.Field
/// (DataFlash "GPS.Spd", ULog "vehicle_gps_position.vel_m_s"; "GPS[1].Spd" one instance).
/// A comparison with a value that is NaN (a field whose message has not yet been logged) is false.
class RowCondition {
 public:
  /// Parses `text`; false with `error` ("--when: at character N of '...': expected ...").
  bool parse(const std::string& text, std::string& error);
  const std::string& text() const { return text_; }
  /// The names the condition reads, each once, in order of first use.
  const std::vector<std::string>& names() const { return names_; }
  /// Whether the condition holds for `values` (one per names()).
  bool holds(const double* values) const { return eval(root_, values); }

  /// A comparison, or the and / or of two nodes (the parser's output).
  struct Node {
    enum Kind { Compare, And, Or } kind = Compare;
    int name = 0, op = 0;  ///< Compare: index into names_, and < <= > >= == != as 0..5
    double value = 0;
    int left = -1, right = -1;  ///< And, Or
  };

 private:
  bool eval(int node, const double* values) const;
  std::string text_;
  std::vector<std::string> names_;
  std::vector<Node> nodes_;
  int root_ = -1;
};

/// How a log is read: which magnetometer, and the unit of the table (empty: the log's own).
struct LogOptions {
  int instance = 0;
  std::string unit;
  std::string command = "fit";        ///< the command that names itself in warnings
  bool calibration_columns = false;   ///< the selection's columns are a calibration's: a log ignores them
  const RowCondition* when = nullptr; ///< --when: the rows kept
};

/// What load_input() found beside the samples.
struct InputDescription {
  LogFormat format = LogFormat::Csv;
  nlohmann::json log;  ///< null for CSV; else format, source, samples, instances, ... (the fit's "log")
  /// From the log's GPS (the median of its 3-D fixes; the date of the first with UTC time):
  std::optional<std::string> location;  ///< "LAT,LON,ALT_M" as --location takes it
  std::optional<std::string> date;      ///< "YYYY-MM-DD"
  std::vector<std::string> warnings;    ///< damage, truncation and the reader's notes
  /// A log's attitude and battery current (empty for CSV), for magcal fit --attitude auto: the
  /// times (s, the log's clock) and 4 values per message, ULog's q (w, x, y, z, body to NED) or
  /// DataFlash's ATT roll, pitch, yaw (deg) and 0 (`attitude_euler`); the current in A.
  std::vector<double> attitude_t, attitude;
  bool attitude_euler = false;
  std::vector<double> current_t, current;
};

/// Reads `path` ("-": standard input). CSV goes to load_samples(); a ULog or DataFlash log to its
/// reader, then its magnetometer `options.instance` into `out` as described above (selection's
/// columns must be empty: a log's are fixed). Other formats (ROS bags, unknown binaries) are
/// refused with a message naming the formats known. With `options.when`, only the rows where
/// the condition holds are taken (a log's fields read as the last message of their type before
/// each reading); `description.log` then holds "when": {condition, kept, of} (a CSV's log
/// object is {format: CSV, when}); a condition that keeps no row, names a field the input
/// lacks or meets a cell that is not a number is an error. False with `error` on failure.
bool load_input(const std::string& path, const SampleSelection& selection, const LogOptions& options,
                LoadedSamples& out, InputDescription& description, std::string& error);

/// The UTC date "YYYY-MM-DD" of `seconds` since 1970-01-01 (proleptic Gregorian calendar).
std::string utc_date(double seconds);

}  // namespace magcal_cli
