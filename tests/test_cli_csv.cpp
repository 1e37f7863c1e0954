// The CLI's CSV reader (apps/csv.cpp) against the reader it replaced (tests/csv_reference.hpp:
// line by line, a std::string per cell, strtod). The two must accept exactly the same cells and
// files, with the same values to the bit, the same cells, line numbers and messages: a list of
// tricky cells and files, then random ones built from the characters that matter.
#include "catch.hpp"
#include "csv_compare.hpp"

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
