// magcal CLI: what apply, heading and fit --accel share: a calibration read back from the JSON
// `magcal fit` writes, and the inertial (accelerometer, gyroscope) columns of a log.
#pragma once

#include "csv.hpp"
#include "log_input.hpp"

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <limits>
#include <string>
#include <string_view>
#include <vector>

namespace magcal_cli {

/// A calibration as a fit's JSON holds it: the hard iron b (2 or 3 numbers), the correction W
/// (dim x dim), the field columns named (empty when none) and the model ("" when absent).
struct CalibrationFile {
  Eigen::VectorXd hard_iron;
  Eigen::MatrixXd correction;
  std::vector<std::string> columns;
  std::string model;
  std::string unit;  ///< the data's unit as the fit wrote it ("" when absent)
  double field = std::numeric_limits<double>::quiet_NaN();  ///< the field strength (NaN when absent)
};

/// Reads a calibration from the JSON `text` of a fit. Refuses, with a one-line message in
/// `error` that begins with `name` (the file's path) and names the key at fault: text that is
/// not a JSON object or repeats a key within an object; a status other than "ok"; hard_iron or
/// correction missing, malformed or not finite; a `dim` that contradicts their sizes; a
/// correction that is singular, or whose determinant is negative (a reflection); a model the
/// correction cannot be (sphere: a positive multiple of the identity, axis: diagonal and
/// positive, full: symmetric positive definite, aligned: any, 3-D only), or an unknown one; a
/// field strength that is not a positive number; columns that are not distinct names, one per
/// axis. A file without `model` or `dim` is read as the general case, as before they were
/// checked.
bool parse_calibration(std::string_view text, const std::string& name, CalibrationFile& out,
                       std::string& error);

/// parse_calibration() of a JSON value already parsed (pymagcal passes a dict this way; a
/// repeated key cannot occur in one, and a non-finite number is refused by the checks).
bool parse_calibration_json(const nlohmann::json& j, const std::string& name, CalibrationFile& out,
                            std::string& error);

/// parse_calibration() of the file at `path` (messages begin with the path) into `out`.
bool load_calibration(const std::string& path, CalibrationFile& out, std::string& error);

/// parse_calibration() of the file at `path` (messages begin with the path): its hard iron in
/// `b`, its correction in `w` and its field columns, when it names them, in `columns` (and its
/// unit in `*unit`, when asked).
bool load_calibration(const std::string& path, Eigen::VectorXd& b, Eigen::MatrixXd& w,
                      std::vector<std::string>& columns, std::string& error, std::string* unit = nullptr);

/// What apply and heading share before their own checks: the calibration at `path`
/// (load_calibration) and the field columns to read, `columns` (comma-separated) when given, else
/// the calibration's (empty: found by their common names), checked against its dimension.
bool load_calibration_and_columns(const std::string& path, const std::string& columns, Eigen::VectorXd& b,
                                  Eigen::MatrixXd& w, std::vector<std::string>& names, std::string& error,
                                  std::string* unit = nullptr);

/// How apply and heading read a log beside its field columns: a flight log's magnetometer
/// (log_input.hpp), converted to the calibration's unit, and the rows a condition keeps.
struct FieldLogOptions {
  std::string command;            ///< "apply", "heading": names the command in messages
  bool columns_given = false;     ///< --columns on the command line (a flight log refuses it)
  int instance = 0;               ///< --instance
  std::string unit;               ///< the calibration's unit ("": the log's own)
  const RowCondition* when = nullptr;
};

/// Reads the log `file` with the field columns `names` (empty: found by their common names, as
/// magcal fit does) of a `dim`-axis calibration: a CSV table (load_samples), or a ULog or
/// DataFlash log's magnetometer as magcal fit reads it (load_input; `description` says which).
bool load_field_log(const std::string& file, const std::vector<std::string>& names, Eigen::Index dim,
                    bool strict, LoadedSamples& loaded, std::string& error, const FieldLogOptions& log,
                    InputDescription& description);

/// `cells` joined by commas (a CSV row as read, without quoting), no line end.
std::string join_cells(const std::vector<std::string>& cells);

/// The three columns `names` of the rows taken in `loaded` (or of the table rows `rows`, when
/// given), 3 x N, or an error message (`what` names the option: "--accel"). A cell that is not
/// a number is an error; NaN and Inf are kept.
bool inertial_columns(const LoadedSamples& loaded, const std::vector<std::string>& names,
                      const char* what, Eigen::Matrix3Xd& out, std::string& error,
                      const std::vector<std::size_t>* rows = nullptr);

/// The accelerometer's (gyro false) or the gyroscope's columns as the option `spec` names them:
/// "auto" finds them by their common names (find_inertial_columns: the unit suffix's factor to
/// m/s^2 or rad/s applied), anything else is three comma-separated names. 3 x N (the rows
/// taken, or `rows`), or an error.
bool inertial_matrix(const LoadedSamples& loaded, const std::string& spec, bool gyro,
                     Eigen::Matrix3Xd& out, std::string& error,
                     const std::vector<std::size_t>* rows = nullptr);

/// The times (s) in column `tcol` of the table rows `rows`, NaN where a cell is not a number.
/// Returns the index into `rows` of the first time that is not finite or not above the one
/// before it, or rows.size() when every time is finite and increasing.
std::size_t read_times(const CsvTable& table, std::size_t tcol, const std::vector<std::size_t>& rows,
                       Eigen::VectorXd& out);

}  // namespace magcal_cli
