// The CLI's CSV reader (apps/csv.cpp) against the reader it replaced (tests/csv_reference.hpp:
// line by line, a std::string per cell, strtod). The two must accept exactly the same cells and
// files, with the same values to the bit, the same cells, line numbers and messages: a list of
// tricky cells and files, then random ones built from the characters that matter.
#include "catch.hpp"
#include "csv_compare.hpp"
#include "log_reader.hpp"
#include "log_writer.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <streambuf>
#include <string>
#include <unistd.h>
#include <vector>

namespace {

std::string show(const std::string& s) {
  std::string out;
  for (unsigned char c : s) {
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    }
  }
  return out;
}

std::uint64_t bits(double v) {
  std::uint64_t b = 0;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

/// parse_number() and the reference agree on `cell`: both refuse it, or both accept it with the
/// same value (bit for bit; any NaN matches a NaN of the same sign). Returns whether accepted.
bool same_number(const std::string& cell) {
  double got = -12345.0, want = -12345.0;
  const bool ok = magcal_cli::parse_number(cell, got);
  const bool ref = magcal_cli_reference::parse_number(cell, want);
  INFO("cell '" << show(cell) << "'");
  REQUIRE(ok == ref);
  if (ok) {
    if (std::isnan(want)) {
      CHECK(std::isnan(got));
      CHECK(std::signbit(got) == std::signbit(want));
    } else {
      CHECK(bits(got) == bits(want));
    }
  }
  return ok;
}

using magcal_cli_reference::Trickle;

/// The new reader's table equals the reference's: header, cells, line numbers, each row joined
/// back, each cell's value.
void check_same_table(const magcal_cli_reference::Table& ref, const magcal_cli::CsvTable& table) {
  long long row = 0, column = 0;
  const char* what = magcal_cli_reference::first_difference(ref, table, row, column);
  INFO("row " << row << ", column " << column);
  REQUIRE(what == nullptr);
}

/// The path of a private file holding `text`, removed at destruction.
struct TempFile {
  std::string path;
  explicit TempFile(const std::string& text) {
    static int count = 0;
    path = (std::filesystem::temp_directory_path() /
            ("magcal_test_cli_csv_" + std::to_string(::getpid()) + "_" + std::to_string(count++) + ".csv"))
               .string();
    std::ofstream(path, std::ios::binary) << text;
  }
  ~TempFile() { std::remove(path.c_str()); }
};

/// Every way the new reader takes `text` (in memory, from a stream in pieces of 1, 3 and 4096
/// bytes, from a file) agrees with the reference: both refuse it with the same line and
/// message, or both accept it with the same table. Returns whether it was accepted.
bool same_table(const std::string& text) {
  INFO("text '" << show(text.substr(0, 200)) << (text.size() > 200 ? "...'" : "'"));
  std::istringstream ref_in(text);
  magcal_cli_reference::Table ref;
  magcal_cli_reference::Error ref_error;
  const bool ref_ok = magcal_cli_reference::read_csv(ref_in, ref, ref_error);
  const auto check = [&](bool ok, const magcal_cli::CsvTable& table, const magcal_cli::CsvError& error) {
    REQUIRE(ok == ref_ok);
    if (ok) {
      check_same_table(ref, table);
    } else {
      CHECK(error.line == ref_error.line);
      CHECK(error.message == ref_error.message);
    }
  };
  {
    magcal_cli::CsvTable table;
    magcal_cli::CsvError error;
    check(magcal_cli::read_csv(text, table, error), table, error);
  }
  for (std::size_t piece : {std::size_t(1), std::size_t(3), std::size_t(4096)}) {
    if (piece < 4096 && text.size() > 20000) continue;  // a byte at a time is for small texts
    INFO("pieces of " << piece);
    Trickle buf(text, piece);
    std::istream in(&buf);
    magcal_cli::CsvTable table;
    magcal_cli::CsvError error;
    check(magcal_cli::read_csv(in, table, error), table, error);
  }
  {
    INFO("from a file");
    const TempFile file(text);
    magcal_cli::CsvTable table;
    magcal_cli::CsvError error;
    bool opened = false;
    const bool ok = magcal_cli::read_csv_file(file.path, table, error, opened);
    REQUIRE(opened);
    check(ok, table, error);
    // A table moved keeps its cells (the mapped file or the buffer goes with it).
    magcal_cli::CsvTable moved(std::move(table));
    if (ok) check_same_table(ref, moved);
  }
  return ref_ok;
}

}  // namespace

TEST_CASE("parse_number accepts exactly what strtod did: tricky cells", "[cli][csv]") {
  const std::vector<std::string> accepted = {
      "0", "-0", "+0", "1", "+1", "-1", "1.", ".5", "-.5", "+.5", "1.5e3", "1.5E3", "1e+3",
      "1e-3", "-1.25e-07", "007", "0.000", "123456789012345678901234567890",
      "0.1000000000000000055511151231257827", "2.2250738585072011e-308", "4.9e-324", "1e-400",
      "-1e-400", "1e400", "-1e400", "1.7976931348623157e308", "1.7976931348623159e308",
      "inf", "INF", "-inf", "+inf", "Inf", "infinity", "Infinity", "-INFINITY", "nan", "NaN",
      "-nan", "+NAN", "nan()", "nan(123)", "nan(abc_9)", "0x1p3", "0X1P-2", "-0x10", "0x.8p1",
      "0x1.8", "+0xAbC", "0x1p-1074", "0x1p5000", " 1", "\t1", "  -2.5", "1 ", "1\t", " 1 \t ",
      "\r1", "\v1", "\f1", "\n1", " \r\v\f\n\t3", "1.5   ",
      "3.14159265358979323846264338327950288419716939937510",
      "0.00000000000000000000000000000000000000000000000000000000000000000000000000000000001",
      "9007199254740993", "1e0000000000000000000000001", "1e-0000000000000000000000001"};
  for (const auto& cell : accepted) CHECK(same_number(cell));
  const std::vector<std::string> refused = {
      "", " ", "\t", "+", "-", ".", "+.", "-.", "e5", ".e5", "1e", "1e+", "1e-", "1.5e", "1E+x",
      "++1", "+-1", "-+1", "--1", "1..5", "1.5.", "1,5", "1 2", "1_000", "1abc", "abc", "in",
      "infin", "infinit", "infinityx", "na", "nanx", "nan(", "nan(1", "nan(1 2)", "inf inf",
      "0x", "0x.", "0xg", "0x1p", "0x1p+", "1p3", "x1", "1\r", "1 \r", "1\n", "1\v", "1\f",
      "- 1", "+ 1", "1-", "1+", "$1", "1e5e5", "0x1.8p1.5", std::string("1\0", 2),
      std::string("\0" "1", 2), std::string("1\0" "2", 3), "１", "1\xc2\xa0"};
  for (const auto& cell : refused) CHECK_FALSE(same_number(cell));
}

TEST_CASE("parse_number accepts exactly what strtod did: random cells", "[cli][csv]") {
  std::mt19937_64 rng(35);
  // The characters strtod and from_chars treat differently, and the ones around them.
  const std::string alphabet = "0123456789012345678901234567890123456789..++--eEeExXpPaAfFbB"
                               "iInNfFtTyY()_ \t\r\v\f\n";
  std::uniform_int_distribution<std::size_t> pick(0, alphabet.size() - 1), len(0, 14);
  int accepted = 0;
  for (int k = 0; k < 200000; ++k) {
    std::string cell;
    for (std::size_t n = len(rng); n > 0; --n) cell += alphabet[pick(rng)];
    accepted += same_number(cell);
  }
  CHECK(accepted > 1000);  // the alphabet makes numbers often enough to compare values
  // Printed doubles of every magnitude, in the forms a logger writes them.
  std::uniform_int_distribution<std::uint64_t> any;
  for (int k = 0; k < 50000; ++k) {
    std::uint64_t b = any(rng);
    double v = 0;
    std::memcpy(&v, &b, sizeof v);
    char buf[64];
    const char* formats[] = {"%.17g", "%.9g", "%g", "%e", "%.3f", "%a", "%+.12e", " %.6g\t"};
    for (const char* f : formats) {
      std::snprintf(buf, sizeof buf, f, v);
      CHECK(same_number(buf));
    }
  }
}

TEST_CASE("read_csv reads tables exactly as the line-by-line reader did: tricky files", "[cli][csv]") {
  const std::string bom = "\xEF\xBB\xBF";
  const std::string long_cell(70000, '7');
  const std::vector<std::string> accepted = {
      "mx,my,mz\n1,2,3\n4,5,6\n",
      "mx,my,mz\n1,2,3\n4,5,6",                        // no line end at the end
      "mx,my,mz\r\n1,2,3\r\n4,5,6\r\n",               // CRLF
      bom + "mx,my,mz\n1,2,3\n",                       // byte-order mark
      "\n  \n\r\n" + bom + "mx,my\n1,2\n",            // blank lines, then a BOM'd header
      "mx,my\n\n1,2\n \t \n\r\n3,4\n\n\n5,6\n\n",    // blank lines among the rows
      "  mx , my\t,\tmz \n 1 ,\t2 , 3\t\n",            // spaces and tabs around cells
      "a,b\n,\n , \n\"x\",\" 1\"\n",                   // empty and quoted cells (no CSV quoting)
      "a,b\nnan,inf\n-nan,+Infinity\n0x1p3,1e400\n",
      "a,b\n1\r,2\r\n",                                 // '\r' at a cell's end
      "a,b\n\r1,\v2\n",                                 // '\r' and '\v' at a cell's start stay
      std::string("a,b\n1\0,2\n", 9),                    // a NUL byte in a cell
      "a\n1\n2\n\n3",                                    // one column
      "t\n" + std::string(65536, '1') + "\n2\n",          // a line of exactly 64 kB
      "a,b\n" + std::string(65534, '1') + ",2\n",        // a row of exactly 64 kB, two cells
      "mx,my,mz\n" + std::string(65536, ' ') + "\n1,2,3\n",  // a blank line of 64 kB
      "a,\xEF\xBB\xBF" "b\n1,2\n",                         // a BOM not at the start stays
      "h",                                                 // a header alone, no line end
      "a,b\n1,2\n\n",
  };
  for (const auto& text : accepted) CHECK(same_table(text));
  const std::vector<std::string> refused = {
      "", "\n", " \n\t\n\r\n", "\r",                      // empty
      "mx,my,mx\n1,2,3\n", "mx,,mz\n", ",\n", bom + "\n",   // header problems
      bom, bom + ",a\n",
      "mx,my,mz\n1,2,3\n4,5\n", "mx,my,mz\n1,2,3\n4,5,6,7\n", "a,b\n1,2\n3",
      "a\n1\n2,3\n", "a,b\n\n,\n,,\n", "a,b\n\"1,2\",3\n",  // no quoting: 3 cells
      "a,b\n" + long_cell + "\n",                          // a line over 64 kB
      "a,b\n1,2\n" + long_cell,                             // the same, without its line end
      "a,b\n1,2\n" + std::string(65537, ' ') + "\n",       // a blank line over 64 kB
      std::string(65537, ' ') + "\na,b\n",                  // before the header
      "a," + long_cell + "\n1,2\n",                         // the header
      "a,b\n" + std::string(65535, '1') + ",2\n",          // a row of 64 kB + 1
      "a,b\n1,2\n3,4,5\n" + long_cell + "\n",              // the first problem is reported
      "a,b\n" + long_cell + "\n3,4,5\n",
  };
  for (const auto& text : refused) CHECK_FALSE(same_table(text));
}

TEST_CASE("read_csv reads tables exactly as the line-by-line reader did: random files", "[cli][csv]") {
  std::mt19937_64 rng(3535);
  const std::vector<std::string> pieces = {
      ",", ",", ",", "\n", "\n", "\n", "\r\n", "\r", " ", "\t", "1", "-2.5", "nan", "inf", "x",
      "mx", "my", "\"", "\xEF\xBB\xBF", std::string(1, '\0'), "1e5", "0x1p3", "+", "."};
  std::uniform_int_distribution<std::size_t> pick(0, pieces.size() - 1), len(0, 40);
  int accepted = 0;
  for (int k = 0; k < 3000; ++k) {
    std::string text;
    // Mostly a header of 1 to 3 columns and rows of as many: some files are tables.
    const int columns = 1 + k % 3;
    if (k % 4 != 0) {
      for (int c = 0; c < columns; ++c) text += (c ? "," : "") + std::string(1, static_cast<char>('a' + c));
      text += "\n";
      for (int r = 0; r < 5; ++r) {
        for (int c = 0; c < columns; ++c) text += (c ? "," : "") + pieces[pick(rng)];
        text += "\n";
      }
    }
    for (std::size_t n = len(rng); n > 0; --n) text += pieces[pick(rng)];
    accepted += same_table(text);
  }
  CHECK(accepted > 150);  // enough of them are tables to compare cells
}

TEST_CASE("load_samples: the selected columns' values, and messages naming the line", "[cli][csv]") {
  const TempFile good("t,mx,my,mz,note\n0,1,2,3,a\n\n0.5,nan,2,3,b\n1,4e0,0x10,-0,c\n");
  magcal_cli::SampleSelection sel;
  sel.find_dim = 3;
  magcal_cli::LoadedSamples out;
  std::string error;
  REQUIRE(magcal_cli::load_samples(good.path, sel, out, error));
  CHECK(out.names == std::vector<std::string>{"mx", "my", "mz"});
  CHECK(out.rows == std::vector<std::size_t>{0, 2});
  CHECK(out.values == std::vector<double>{1, 2, 3, 4, 16, 0});
  CHECK(std::signbit(out.values[5]));
  CHECK(out.skipped == 1);
  CHECK(out.first_skipped_line == 4);
  CHECK(out.table.line_number(2) == 5);

  const TempFile bad("mx,my,mz\n1,2,3\n1, 2x ,3\n");
  CHECK_FALSE(magcal_cli::load_samples(bad.path, sel, out, error));
  CHECK(error == bad.path + ":3: cell '2x' in column 'my' is not a number");
  const TempFile ragged("mx,my,mz\n1,2,3\n\n1,2\n");
  CHECK_FALSE(magcal_cli::load_samples(ragged.path, sel, out, error));
  CHECK(error == ragged.path + ":4: row has 2 cells, the header has 3");
  sel.t0 = 0;
  sel.t1 = 1;
  const TempFile times("t,mx,my,mz\n0,1,2,3\nsoon,1,2,3\n");
  CHECK_FALSE(magcal_cli::load_samples(times.path, sel, out, error));
  CHECK(error == times.path + ":3: time cell 'soon' is not a finite number");
  CHECK_FALSE(magcal_cli::load_samples(times.path + ".absent", sel, out, error));
  CHECK(error == "cannot open '" + times.path + ".absent'");
}

// ---- the native log readers (apps/log_reader.hpp) on logs written here (tests/log_writer.hpp) --

namespace {

std::vector<float> ulog_readings(std::size_t n) {
  std::vector<float> xyz;
  for (std::size_t i = 0; i < n; ++i) {
    const float k = static_cast<float>(i);
    xyz.insert(xyz.end(), {0.25f + 0.001f * k, -0.125f - 0.002f * k, 0.5f + 1e-7f * k * k});
  }
  return xyz;
}

}  // namespace

TEST_CASE("ULog reader: a written log read back exactly", "[cli][logs]") {
  using magcal::test::Bytes;
  magcal::test::UlogWriter w;
  magcal::test::ulog_definitions(w);
  // Two magnetometers, subscribed with message ids out of order, and one topic not read.
  w.format("actuator_outputs:uint64_t timestamp;float[16] output;");
  w.subscribe(1, 7, "sensor_mag");
  w.subscribe(0, 3, "sensor_mag");
  w.subscribe(0, 5, "actuator_outputs");
  w.subscribe(0, 2, "sensor_gps");
  const std::vector<float> xyz = ulog_readings(40);
  for (std::size_t i = 0; i < 40; ++i) {
    w.data(3, magcal::test::ulog_mag(1000 + 20000 * i, 0x10, xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]));
    if (i % 2 == 0) w.data(7, magcal::test::ulog_mag(1500 + 40000 * i, 0x20, -xyz[3 * i], 1.0f, 2.0f));
    Bytes out;
    out.put<std::uint64_t>(1000 + 20000 * i);
    for (int k = 0; k < 16; ++k) out.put<float>(1500.0f);
    w.data(5, out);
  }
  Bytes gps;
  gps.put<std::uint64_t>(5000).put<float>(1).put<std::uint8_t>(2).put<float>(3).put<std::uint8_t>(4);
  gps.put<std::uint64_t>(1749988800000000ull).put<std::int32_t>(473977419).put<std::int32_t>(85455938);
  gps.put<std::int32_t>(488000).put<std::uint8_t>(3);
  w.data(2, gps);
  const std::string& bytes = w.bytes();

  magcal_cli::LogData log;
  std::string error;
  REQUIRE(magcal_cli::read_ulog(bytes.data(), bytes.size(), log, error));
  CHECK(log.damaged == 0);
  CHECK_FALSE(log.truncated);
  REQUIRE(log.mags.size() == 2);
  const magcal_cli::MagSeries* m0 = magcal_cli::find_instance(log, 0);
  const magcal_cli::MagSeries* m1 = magcal_cli::find_instance(log, 1);
  REQUIRE(m0);
  REQUIRE(m1);
  CHECK(m0->source == "sensor_mag[0]");
  CHECK(m0->unit == "G");
  CHECK(m0->device_id == 0x10);
  CHECK(m1->device_id == 0x20);
  REQUIRE(m0->t.size() == 40);
  REQUIRE(m1->t.size() == 20);
  for (std::size_t i = 0; i < 40; ++i) {
    CHECK(m0->t[i] == static_cast<double>(1000 + 20000 * i) * 1e-6);
    for (std::size_t a = 0; a < 3; ++a) CHECK(m0->xyz[3 * i + a] == static_cast<double>(xyz[3 * i + a]));
  }
  CHECK(m1->xyz[3 * 19] == static_cast<double>(-xyz[3 * 38]));
  CHECK(m1->xyz[3 * 19 + 2] == 2.0);
  REQUIRE(log.gps.size() == 1);
  CHECK(log.gps[0].latitude == 473977419 * 1e-7);
  CHECK(log.gps[0].longitude == 85455938 * 1e-7);
  CHECK(log.gps[0].altitude == 488.0);
  CHECK(log.gps[0].fix == 3);
  CHECK(log.gps[0].utc == 1749988800.0);
  CHECK(log.params.at("CAL_MAG0_XOFF") == 0.125);

  // A whole synthetic log: attitude, GPS and battery every 10th reading.
  const std::string full = magcal::test::synthetic_ulog(ulog_readings(100), 50.0);
  REQUIRE(magcal_cli::read_ulog(full.data(), full.size(), log, error));
  CHECK(log.mags.size() == 1);
  CHECK(log.mags[0].t.size() == 100);
  CHECK(log.mags[0].t[99] == 1.0 + 99.0 / 50.0);
  CHECK(log.attitude == 10);
  CHECK(log.attitude_q[0] == 1.0);
  CHECK(log.battery == 10);
  CHECK(log.battery_current[9] == 7.5);
  CHECK(log.gps.size() == 10);
}

TEST_CASE("ULog reader: sensor_combined's magnetometer in logs without sensor_mag", "[cli][logs]") {
  using magcal::test::Bytes;
  magcal::test::UlogWriter w;
  w.format("sensor_combined:uint64_t timestamp;float[3] gyro_rad;int32_t magnetometer_timestamp_relative;"
           "float[3] magnetometer_ga;");
  w.subscribe(0, 0, "sensor_combined");
  // Rows at 200 Hz; a new magnetometer reading every 4th row, repeated in between; one row
  // without one (the relative time's invalid value).
  int fresh = 0;
  for (int i = 0; i < 40; ++i) {
    Bytes b;
    const std::uint64_t t = 10000 + 5000 * static_cast<std::uint64_t>(i);
    b.put<std::uint64_t>(t).put<float>(0).put<float>(0).put<float>(0);
    const int since = i % 4;
    b.put<std::int32_t>(i == 1 ? 0x7fffffff : -5000 * since);
    const float v = static_cast<float>(i - since);
    b.put<float>(v).put<float>(-v).put<float>(0.5f);
    fresh += since == 0 ? 1 : 0;
    w.data(0, b);
  }
  magcal_cli::LogData log;
  std::string error;
  REQUIRE(magcal_cli::read_ulog(w.bytes().data(), w.bytes().size(), log, error));
  REQUIRE(log.mags.size() == 1);
  CHECK(log.mags[0].source == "sensor_combined.magnetometer_ga");
  REQUIRE(log.mags[0].t.size() == static_cast<std::size_t>(fresh));
  CHECK(log.mags[0].t[1] == 30000e-6);
  CHECK(log.mags[0].xyz[3] == 4.0);
}

TEST_CASE("ULog reader: truncated and damaged files are reported", "[cli][logs]") {
  const std::string full = magcal::test::synthetic_ulog(ulog_readings(3000), 50.0);
  magcal_cli::LogData log;
  std::string error;
  // Half the file: the readings up to the cut, and the cut reported.
  REQUIRE(magcal_cli::read_ulog(full.data(), full.size() / 2 + 5, log, error));  // inside a message
  CHECK(log.truncated);
  CHECK(log.damaged == 0);
  REQUIRE(log.mags.size() == 1);
  const std::size_t half = log.mags[0].t.size();
  CHECK(half > 1000);
  CHECK(half < 2000);
  // A damaged message header in the middle: counted, and reading resumes at the next sync.
  std::string broken = full;
  const std::size_t at = full.size() / 3;
  for (std::size_t k = 0; k < 64; ++k) broken[at + k] = '\x7f';
  REQUIRE(magcal_cli::read_ulog(broken.data(), broken.size(), log, error));
  CHECK_FALSE(log.truncated);
  CHECK(log.damaged >= 1);
  CHECK(log.damaged_bytes > 64);
  CHECK(log.mags[0].t.size() < 3000);
  CHECK(log.mags[0].t.size() > 2500);
  CHECK(log.mags[0].t.back() == 60980000 * 1e-6);
  // Not a ULog at all.
  CHECK_FALSE(magcal_cli::read_ulog("ULog", 4, log, error));
  CHECK(error.find("not a ULog") != std::string::npos);
}

namespace {

/// r = M^-1 (m - c) / s - o, M inverted by its adjugate (not the reader's LU).
void undo_expected(const double m[3], const magcal::test::VehicleCalibration& c0, double r[3]) {
  magcal::test::VehicleCalibration c = c0;
  for (int a = 0; a < 3; ++a) {
    c.dia[a] = static_cast<float>(c.dia[a]);
    c.odi[a] = static_cast<float>(c.odi[a]);
  }
  c.scale = static_cast<float>(c.scale);
  const bool unset = c.dia[0] == 0 && c.dia[1] == 0 && c.dia[2] == 0;
  const double a = unset ? 1 : c.dia[0], b = unset ? 1 : c.dia[1], d = unset ? 1 : c.dia[2];
  const double x = c.odi[0], y = c.odi[1], z = c.odi[2];
  const double M[3][3] = {{a, x, y}, {x, b, z}, {y, z, d}};
  const double det = a * (b * d - z * z) - x * (x * d - z * y) + y * (x * z - b * y);
  double adj[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      const int i1 = (j + 1) % 3, i2 = (j + 2) % 3, j1 = (i + 1) % 3, j2 = (i + 2) % 3;
      adj[i][j] = M[i1][j1] * M[i2][j2] - M[i1][j2] * M[i2][j1];
    }
  const double s = c.scale >= 1 / 1.5 && c.scale <= 1.5 ? c.scale : 1.0;
  double v[3];
  for (int k = 0; k < 3; ++k) v[k] = m[k] - c.mot[k];
  for (int k = 0; k < 3; ++k) r[k] = (adj[k][0] * v[0] + adj[k][1] * v[1] + adj[k][2] * v[2]) / det / s - c.ofs[k];
}

std::vector<double> raw_readings(std::size_t n) {
  std::vector<double> raw;
  for (std::size_t i = 0; i < n; ++i) {
    const double u = 0.37 * static_cast<double>(i), v = 0.11 * static_cast<double>(i);
    raw.insert(raw.end(), {120 + 450 * std::cos(u) * std::cos(v), -80 + 430 * std::sin(u) * std::cos(v), 40 + 470 * std::sin(v)});
  }
  return raw;
}

}  // namespace

TEST_CASE("DataFlash reader: a written log read back, the vehicle's calibration undone", "[cli][logs]") {
  magcal::test::VehicleCalibration cal;
  cal.ofs[0] = -479, cal.ofs[1] = 356, cal.ofs[2] = 394;
  cal.dia[0] = 1.197, cal.dia[1] = 1.1088, cal.dia[2] = 0.8737;
  cal.odi[0] = 0.0574, cal.odi[1] = 0.1935, cal.odi[2] = -0.1758;
  cal.scale = 1.129;
  cal.mot[0] = 3, cal.mot[1] = -2, cal.mot[2] = 1;
  const std::vector<double> raw = raw_readings(200);
  for (const bool with_instance : {true, false}) {
    for (const int instance : {0, 1}) {
      if (!with_instance && instance == 0) continue;
      std::vector<double> logged;
      const std::string bytes = magcal::test::synthetic_dataflash(raw, 25.0, cal, instance, with_instance, &logged);
      magcal_cli::LogData log;
      std::string error;
      REQUIRE(magcal_cli::read_dataflash(bytes.data(), bytes.size(), log, error));
      CHECK(log.damaged == 0);
      CHECK_FALSE(log.truncated);
      const magcal_cli::MagSeries* m = magcal_cli::find_instance(log, instance);
      REQUIRE(m);
      CHECK(m->source == (with_instance ? "MAG[" + std::to_string(instance) + "]" : std::string("MAG2")));
      CHECK(m->unit == "mG");
      REQUIRE(m->t.size() == 200);
      CHECK(m->undone == 200);
      double worst = 0, worst_truth = 0;
      for (std::size_t i = 0; i < 200; ++i) {
        double r[3];
        undo_expected(&logged[3 * i], cal, r);
        for (std::size_t a = 0; a < 3; ++a) {
          worst = std::max(worst, std::abs(m->xyz[3 * i + a] - r[a]));
          worst_truth = std::max(worst_truth, std::abs(m->xyz[3 * i + a] - raw[3 * i + a]));
        }
      }
      CHECK(worst < 1e-9);
      CHECK(worst_truth < 1.0);  // the int16 rounding of the logged field, through M^-1 / s
      CHECK(m->t[199] == 8960000 * 1e-6);
      CHECK(log.attitude == 20);
      CHECK(log.attitude_q[0] == 1.0);  // Roll, Pitch, Yaw: centidegrees 100, 300, 0
      CHECK(log.attitude_q[1] == 3.0);
      CHECK(log.attitude_q[2] == 0.0);
      CHECK(log.battery == 20);
      REQUIRE(log.gps.size() == 20);
      CHECK(log.gps[0].latitude == -353632621 * 1e-7);
      CHECK(log.gps[0].altitude == 584.5);
      CHECK(log.gps[0].utc == 315964800.0 + 2370 * 604800.0 + 302400.0 - 18.0);
    }
  }
  // The identity calibration: the logged integers less the logged offsets, exactly.
  magcal::test::VehicleCalibration plain;
  plain.ofs[0] = 10, plain.ofs[1] = -20, plain.ofs[2] = 30;
  std::vector<double> logged;
  const std::string bytes = magcal::test::synthetic_dataflash(raw, 25.0, plain, 0, true, &logged);
  magcal_cli::LogData log;
  std::string error;
  REQUIRE(magcal_cli::read_dataflash(bytes.data(), bytes.size(), log, error));
  for (std::size_t i = 0; i < 600; ++i) CHECK(log.mags[0].xyz[i] == logged[i] - plain.ofs[i % 3]);
}

TEST_CASE("DataFlash reader: truncated, damaged, text and unknown files", "[cli][logs]") {
  magcal::test::VehicleCalibration plain;
  const std::string bytes = magcal::test::synthetic_dataflash(raw_readings(1000), 25.0, plain);
  magcal_cli::LogData log;
  std::string error;
  REQUIRE(magcal_cli::read_dataflash(bytes.data(), bytes.size(), log, error));
  const std::int64_t messages = log.messages;
  REQUIRE(magcal_cli::read_dataflash(bytes.data(), bytes.size() / 2 + 7, log, error));
  CHECK(log.truncated);
  CHECK(log.mags[0].t.size() > 400);
  CHECK(log.mags[0].t.size() < 600);
  std::string broken = bytes;
  for (std::size_t k = 0; k < 50; ++k) broken[bytes.size() / 3 + k] = '\x55';
  REQUIRE(magcal_cli::read_dataflash(broken.data(), broken.size(), log, error));
  CHECK_FALSE(log.truncated);
  CHECK(log.damaged >= 1);
  CHECK(log.damaged_bytes >= 50);
  CHECK(log.messages >= messages - 3);  // 50 bytes: at most three messages lost
  CHECK(log.messages < messages);
  CHECK_FALSE(magcal_cli::read_dataflash("\xA3", 1, log, error));

  // Text DataFlash as ArduCopter 3.1 writes it: TimeMS, MAG and MAG2, PARM before.
  const std::string text =
      "\nArduCopter V3.1\n\nFMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format\n"
      "FMT, 129, 23, PARM, Nf, Name,Value\n"
      "FMT, 15, 25, MAG, Ihhhhhhhhh, TimeMS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOfsX,MOfsY,MOfsZ\n"
      "FMT, 27, 25, MAG2, Ihhhhhhhhh, TimeMS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOfsX,MOfsY,MOfsZ\n"
      "FMT, 130, 45, GPS, BIHBcLLeeEefI, Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T\n"
      "PARM, COMPASS_OFS_X, -86.91773\n"
      "GPS, 3, 56674000, 1777, 12, 1.32, 14.1105766, 100.6191906, -0.06, -2.50, 2.48, 287.33, -1.2, 95901\n"
      "MAG, 95980, -424, 68, 62, -86, 10, 139, 0, 0, 0\n"
      "MAG2, 95980, -282, -19, 236, 0, 0, 0, 0, 0, 0\n"
      "MAG, 96080, -420, 70, 60, -86, 10, 139, 1, 2, 3\n"
      "MAG, 96180, -41\n";
  REQUIRE(magcal_cli::read_dataflash_text(text.data(), text.size(), log, error));
  const magcal_cli::MagSeries* m = magcal_cli::find_instance(log, 0);
  REQUIRE(m);
  REQUIRE(m->t.size() == 2);
  CHECK(m->t[0] == 95.98);
  CHECK(m->xyz == std::vector<double>{-424 + 86, 68 - 10, 62 - 139, -420 + 86 - 1, 70 - 10 - 2, 60 - 139 - 3});
  REQUIRE(magcal_cli::find_instance(log, 1));
  CHECK(magcal_cli::find_instance(log, 1)->source == "MAG2");
  CHECK(log.damaged == 1);  // the line cut short
  CHECK(log.truncated);
  REQUIRE(log.gps.size() == 1);
  CHECK(log.gps[0].latitude == 14.1105766);
  CHECK(log.gps[0].utc == 315964800.0 + 1777 * 604800.0 + 56674.0 - 18.0);

  using magcal_cli::LogFormat;
  CHECK(magcal_cli::detect_log_format(std::string("ULog\x01\x12\x35\x01", 8), "x") == LogFormat::ULog);
  CHECK(magcal_cli::detect_log_format("\xA3\x95\x80", "x") == LogFormat::DataFlash);
  CHECK(magcal_cli::detect_log_format(text, "x.log") == LogFormat::DataFlashText);
  CHECK(magcal_cli::detect_log_format("#ROSBAG V2.0\n", "x.bag") == LogFormat::Ros1Bag);
  CHECK(magcal_cli::detect_log_format("mx,my,mz\n1,2,3\n", "x.log") == LogFormat::Csv);
  CHECK(magcal_cli::detect_log_format("mx,my,mz\n1,2,3\n", "x.ulg") == LogFormat::Unknown);
  CHECK(magcal_cli::detect_log_format(std::string("\x7f" "ELF\x02\x01\x00", 7), "x") == LogFormat::Unknown);
  CHECK(magcal_cli::detect_log_format(std::string("mx,my\n1,\0\n", 11), "x.csv") == LogFormat::Csv);
  CHECK(magcal_cli::detect_log_format("", "x.ulg") == LogFormat::ULog);
  CHECK(magcal_cli::detect_log_format("", "x.csv") == LogFormat::Csv);
}
