// What the CSV differential test (tests/test_cli_csv.cpp) and the fuzz target (fuzz/fuzz_csv.cpp)
// share: a stream buffer that hands out a few bytes per read, and the comparison of the CLI's
// table (apps/csv.cpp) with the reference reader's (tests/csv_reference.hpp).
#pragma once

#include "csv.hpp"
#include "csv_reference.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <streambuf>
#include <string>

namespace magcal_cli_reference {

/// A stream buffer that hands out at most `piece` bytes per read, as a pipe may.
class Trickle : public std::streambuf {
 public:
  Trickle(const std::string& text, std::size_t piece) : text_(text), piece_(piece) {}

 protected:
  std::streamsize xsgetn(char* s, std::streamsize n) override {
    const std::size_t k = std::min({static_cast<std::size_t>(n), piece_, text_.size() - at_});
    std::memcpy(s, text_.data() + at_, k);
    at_ += k;
    return static_cast<std::streamsize>(k);
  }
  int_type underflow() override {
    return at_ < text_.size() ? traits_type::to_int_type(text_[at_]) : traits_type::eof();
  }

 private:
  const std::string& text_;
  std::size_t piece_;
  std::size_t at_ = 0;
};

/// Where the CLI's `table` first differs from the reference's `ref` (null when they agree): the
/// header, the row count, a row's line number, a cell's text, a row joined back with commas, or
/// a cell's number (both parse it or neither does; the same value to the bit, any NaN matching a
/// NaN of the same sign). `row` and `column` say where (-1 when not a cell's).
inline const char* first_difference(const Table& ref, const magcal_cli::CsvTable& table,
                                    long long& row, long long& column) {
  row = column = -1;
  if (table.header != ref.header) return "headers differ";
  if (table.row_count() != ref.rows.size()) return "row counts differ";
  std::string joined, want;
  for (std::size_t r = 0; r < ref.rows.size(); ++r) {
    row = static_cast<long long>(r);
    if (table.line_number(r) != ref.line_numbers[r]) return "line numbers differ";
    want.clear();
    for (std::size_t c = 0; c < ref.header.size(); ++c) {
      column = static_cast<long long>(c);
      const std::string& cell = ref.rows[r][c];
      if (table.cell(r, c) != cell) return "cells differ";
      double a = 0, b = 0;
      const bool ok = magcal_cli::parse_number(table.cell(r, c), a);
      if (ok != parse_number(cell, b)) return "a cell parses on one side only";
      if (ok && std::isnan(a) != std::isnan(b)) return "values differ";
      if (ok && !std::isnan(a)) {
        std::uint64_t ba = 0, bb = 0;
        std::memcpy(&ba, &a, sizeof a);
        std::memcpy(&bb, &b, sizeof b);
        if (ba != bb) return "values differ";
      }
      if (ok && std::signbit(a) != std::signbit(b)) return "signs differ";
      want += (c ? "," : "") + cell;
    }
    column = -1;
    joined.clear();
    table.append_row(joined, r);
    if (joined != want) return "a row joined back differs";
  }
  row = -1;
  return nullptr;
}

}  // namespace magcal_cli_reference
