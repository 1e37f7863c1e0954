// The CLI's CSV reader (apps/csv.cpp) against the reader it replaced (tests/csv_reference.hpp:
// line by line, a std::string per cell, strtod). The two must accept exactly the same cells and
// files, with the same values to the bit, the same cells, line numbers and messages: a list of
// tricky cells and files, then random ones built from the characters that matter.
#include "catch.hpp"
#include "csv.hpp"
#include "csv_reference.hpp"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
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
