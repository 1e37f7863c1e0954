// magcal CLI: a strict CSV reader for magnetometer logs.
//
// Format: a header line of column names, then rows of numbers, separated by commas (spaces and
// tabs around cells are ignored; a trailing '\r' is stripped; blank lines are skipped). Cells
// in the selected columns must be numbers ("nan", "inf" are read as such so that dropouts can be
// counted); other columns may hold anything and are never parsed. Every problem comes back as a
// message naming the line.
#pragma once

#include <cstddef>
#include <cstdint>
#include <istream>
#include <optional>
#include <string>
#include <vector>

namespace magcal_cli {

struct CsvTable {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;  ///< raw cells, header.size() per row
  std::vector<std::int64_t> line_numbers;      ///< 1-based line of each row in the file
};

struct CsvError {
  std::int64_t line = 0;  ///< 0: not tied to a line
  std::string message;
};

/// Reads the whole table. Fails on a missing header, duplicate column names, or a row whose
/// cell count differs from the header's (a ragged row).
bool read_csv(std::istream& in, CsvTable& table, CsvError& error);

/// Index of a column by name, or nullopt.
std::optional<std::size_t> column_index(const CsvTable& table, const std::string& name);

/// The time column of a log: `t`, else `t_s`; nullopt without either.
std::optional<std::size_t> time_column(const CsvTable& table);

/// Parses a cell as a double: optional spaces, a number in C locale (or nan/inf), nothing
/// else. Returns false for non-numeric text.
bool parse_number(const std::string& cell, double& value);

/// Splits "a,b,c" on commas, trimming spaces.
std::vector<std::string> split_list(const std::string& text);

/// Which readings of a log to take: the field columns by name, an optional time window
/// [t0, t1] on the column `t` (or `t_s`), and whether a row with NaN or Inf in the field columns
/// is refused (strict) or skipped and counted.
struct SampleSelection {
  std::vector<std::string> columns;
  /// With `columns` empty: find this many field columns by their common names
  /// (find_field_columns()); 0 means `columns` is required.
  int find_dim = 0;
  std::optional<double> t0, t1;
  bool strict = false;
};

/// The readings of a log: the table, the index of each field column, the rows taken (finite,
/// inside the window) and their values, columns.size() per row in the columns' order.
struct LoadedSamples {
  CsvTable table;
  std::vector<std::size_t> columns;
  std::vector<std::string> names;  ///< the field columns' names (given or found)
  std::string unit;                ///< the unit their names carry ("uT", ...), or empty
  std::vector<std::size_t> rows;
  std::vector<double> values;
  std::int64_t in_window = 0;           ///< rows inside the window (all rows without one)
  std::int64_t skipped = 0;             ///< rows inside it skipped as non-finite
  std::int64_t first_skipped_line = 0;  ///< line of the first of them
};

/// The `dim` magnetometer columns of a header found by their common names, for a log read
/// without --columns: per axis a of x, y, z (case ignored, a space read as '_') m<a>, mag<a>, mag_<a>, mag.<a>, m_<a>,
/// magnetometer_<a>, magnetometer.<a>, magnetic_field_<a>, magnetic_field.<a>, field_<a>,
/// field.<a> (in that order of preference), then plain x, y, z; each with an optional unit suffix
/// (_uT, _nT, _mG, _G, _T, _gauss, _tesla, or in brackets: mx[uT], mx (uT)) that must be the same
/// on every axis and is returned in `unit` ("uT", "nT", "mG", "G", "T"; empty without one). On
/// failure the message lists the header's columns.
bool find_field_columns(const CsvTable& table, int dim, std::vector<std::string>& names,
                        std::string& unit, std::string& error);

/// The accelerometer's (gyro false) or the gyroscope's three columns found by their common
/// names, as find_field_columns does: accelerometer a<a>, acc<a>, acc_<a>, accel<a>, accel_<a>,
/// a_<a>, accelerometer_<a>, linear_acceleration_<a>, ... (ax, AccX, accel_x, ax_mps2);
/// gyroscope g<a>, gyr<a>, gyro<a>, gyro_<a>, g_<a>, gyroscope_<a>, w<a>, omega_<a>,
/// angular_velocity_<a>, ... (gx, GyroX, gyro_x, gx_radps). A unit suffix the same on every axis
/// sets `scale`, the factor to m/s^2 (mps2, ms2, m_s2, g, mg) or rad/s (radps, rad_s, dps,
/// deg_s, degps);
/// 1 without one. On failure the message lists the header's columns.
bool find_inertial_columns(const CsvTable& table, bool gyro, std::vector<std::string>& names,
                           double& scale, std::string& error);

/// Reads `path` ("-": standard input) and takes its readings. On failure returns false with a message that names the
/// file and, where there is one, the line (the CLI's usage-error text).
bool load_samples(const std::string& path, const SampleSelection& selection, LoadedSamples& out,
                  std::string& error);

}  // namespace magcal_cli
