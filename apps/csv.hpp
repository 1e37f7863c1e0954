// magcal CLI: a strict CSV reader for magnetometer logs.
//
// Format: a header line of column names, then rows of numbers, separated by commas (spaces and
// tabs around cells are ignored; a trailing '\r' is stripped; blank lines are skipped). Cells
// in the selected columns must be numbers ("nan", "inf" are read as such so that dropouts can be
// counted); other columns may hold anything and are never parsed. Every problem comes back as a
// message naming the line.
//
// The input is kept whole by the table: a regular file mapped into memory, anything else
// (standard input, a pipe) read in large blocks into one buffer. A row is the offsets of its
// cells in it, and a cell is converted to a number only when asked for (load_samples()
// converts the selected columns alone). A mapped file must not be truncated while it is read.
#pragma once

#include <cstddef>
#include <cstdint>
#include <istream>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace magcal_cli {

struct CsvError {
  std::int64_t line = 0;  ///< 0: not tied to a line
  std::string message;
};

/// A table read by read_csv(): the header's names, and each row's cells as views into the text
/// the table holds (the input read whole, or a file mapped into memory). A row costs the table
/// 4 + 2 x header.size() bytes beside its text: the offset of its start and of each cell's end.
class CsvTable {
 public:
  std::vector<std::string> header;

  std::size_t row_count() const { return row_begin_.size(); }
  /// 1-based line of row `r` in the file.
  std::int64_t line_number(std::size_t r) const;
  /// Cell `c` of row `r`, without the spaces and tabs around it (or a '\r' at its end); valid
  /// while the table lives.
  std::string_view cell(std::size_t r, std::size_t c) const {
    const char* row = data() + row_begin(r);
    const std::uint16_t* ends = cell_end_.data() + r * header.size();
    // The last cell's end is stored less one (a row has at least one byte: 65,536 fits).
    const std::size_t b = c == 0 ? 0 : std::size_t(ends[c - 1]) + 1;
    const std::size_t e = std::size_t(ends[c]) + (c + 1 == header.size() ? 1 : 0);
    return trimmed(row + b, row + e);
  }
  /// Appends row `r`'s cells, as cell() gives them, joined by commas (no line end).
  void append_row(std::string& out, std::size_t r) const;

  CsvTable() = default;
  CsvTable(CsvTable&&) noexcept;
  CsvTable& operator=(CsvTable&&) noexcept;
  CsvTable(const CsvTable&) = delete;
  CsvTable& operator=(const CsvTable&) = delete;
  ~CsvTable();

 private:
  friend class CsvParser;
  friend bool read_csv(std::istream&, CsvTable&, CsvError&, std::size_t);
  friend bool read_csv(std::string, CsvTable&, CsvError&);
  friend bool read_csv_file(const std::string&, CsvTable&, CsvError&, bool&);

  static std::string_view trimmed(const char* b, const char* e) {
    while (b < e && (*b == ' ' || *b == '\t')) ++b;
    while (e > b && (e[-1] == ' ' || e[-1] == '\t' || e[-1] == '\r')) --e;
    return {b, static_cast<std::size_t>(e - b)};
  }
  const char* data() const { return mapped_ ? mapped_ : text_.data(); }
  std::size_t size() const { return mapped_ ? mapped_size_ : text_.size(); }
  std::uint64_t row_begin(std::size_t r) const {
    std::uint64_t high = 0;  // texts of 4 GiB and more: 2^32 more for each wrap at or before r
    for (std::size_t w : row_wrap_) high += r >= w ? 1 : 0;
    return row_begin_[r] + (high << 32);
  }
  void unmap();

  std::string text_;                     ///< the input, read whole (when not mapped)
  const char* mapped_ = nullptr;         ///< or the file, mapped
  std::size_t mapped_size_ = 0;
  std::vector<std::uint32_t> row_begin_;  ///< each row's first byte, modulo 2^32
  std::vector<std::size_t> row_wrap_;     ///< the first row past each 4 GiB of text
  std::vector<std::uint16_t> cell_end_;   ///< per row, header.size() cell ends from its start
  /// (first row, line of it less its index): a new entry wherever blank lines intervene.
  std::vector<std::pair<std::size_t, std::int64_t>> line_steps_;
};

/// Reads the whole table. Fails on a missing header, duplicate column names, or a row whose
/// cell count differs from the header's (a ragged row). `size_hint`: the bytes the stream is
/// expected to hold (a file's size; 0 unknown), so that its buffer is allocated once.
bool read_csv(std::istream& in, CsvTable& table, CsvError& error, std::size_t size_hint = 0);

/// The same, on text already in memory (taken over by the table).
bool read_csv(std::string text, CsvTable& table, CsvError& error);

/// The same, on the file at `path`, mapped into memory where the system allows it (a regular
/// file on POSIX), else read. `opened` false: the file could not be opened.
bool read_csv_file(const std::string& path, CsvTable& table, CsvError& error, bool& opened);

/// Index of a column by name, or nullopt.
std::optional<std::size_t> column_index(const CsvTable& table, const std::string& name);

/// The time column of a log: `t`, else `t_s`; nullopt without either.
std::optional<std::size_t> time_column(const CsvTable& table);

/// Parses a cell as a double: optional white space, a number in C locale as strtod reads it
/// (decimal or hexadecimal, or nan/inf; out of range: +-inf or the rounded tiny value), optional
/// spaces or tabs, nothing else. Returns false for non-numeric text.
bool parse_number(std::string_view cell, double& value);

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

/// The same, on text already in memory (standard input read whole, a log's table); `label`
/// names it in messages.
bool load_samples_text(std::string text, const std::string& label, const SampleSelection& selection,
                       LoadedSamples& out, std::string& error);

/// The selection's readings of `out.table` (already read) into `out`, as load_samples() takes them.
bool select_samples(const std::string& label, const SampleSelection& selection, LoadedSamples& out,
                    std::string& error);

}  // namespace magcal_cli
