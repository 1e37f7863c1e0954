// The CLI's CSV reader as it was before issue 35 part 3 (apps/csv.cpp at a03b6b9): one line at
// a time through the stream buffer, every cell copied into a std::string, numbers by strtod.
// Kept, unchanged in behaviour, as the reference the new reader is compared against: the
// differential test (tests/test_cli_csv.cpp) and the fuzz target (fuzz/fuzz_csv.cpp) check that
// apps/csv.cpp accepts exactly what this accepts, with the same cells, values, line numbers and
// messages. Header-only; not part of the CLI.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <istream>
#include <set>
#include <streambuf>
#include <string>
#include <utility>
#include <vector>

namespace magcal_cli_reference {

struct Table {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::vector<std::int64_t> line_numbers;
};

struct Error {
  std::int64_t line = 0;
  std::string message;
};

constexpr std::size_t kMaxLineBytes = 64 * 1024;

inline std::string trim(const std::string& s) {
  std::size_t b = 0, e = s.size();
  while (b < e && (s[b] == ' ' || s[b] == '\t')) ++b;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t' || s[e - 1] == '\r')) --e;
  return s.substr(b, e - b);
}

inline std::vector<std::string> split_cells(const std::string& line) {
  std::vector<std::string> cells;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = line.find(',', start);
    if (comma == std::string::npos) {
      cells.push_back(trim(line.substr(start)));
      return cells;
    }
    cells.push_back(trim(line.substr(start, comma - start)));
    start = comma + 1;
  }
}

inline bool read_line(std::istream& in, std::string& line, bool& too_long) {
  line.clear();
  too_long = false;
  std::streambuf* buf = in.rdbuf();
  bool any = false;
  for (;;) {
    const int c = buf->sbumpc();
    if (c == std::char_traits<char>::eof()) {
      in.setstate(std::ios::eofbit);
      return any;
    }
    any = true;
    if (c == '\n') return true;
    if (line.size() >= kMaxLineBytes) {
      too_long = true;
      continue;
    }
    line.push_back(static_cast<char>(c));
  }
}

inline bool blank(const std::string& line) {
  for (char c : line)
    if (c != ' ' && c != '\t' && c != '\r') return false;
  return true;
}

inline bool read_csv(std::istream& in, Table& table, Error& error) {
  table = Table{};
  std::string line;
  std::int64_t line_no = 0;
  bool have_header = false;
  bool too_long = false;
  while (read_line(in, line, too_long)) {
    ++line_no;
    if (too_long) {
      error = {line_no, "line is longer than " + std::to_string(kMaxLineBytes) +
                            " bytes (not a CSV of readings?)"};
      return false;
    }
    if (blank(line)) continue;
    if (!have_header) {
      if (line.size() >= 3 && static_cast<unsigned char>(line[0]) == 0xEF &&
          static_cast<unsigned char>(line[1]) == 0xBB && static_cast<unsigned char>(line[2]) == 0xBF)
        line.erase(0, 3);
      table.header = split_cells(line);
      std::set<std::string> seen;
      for (const auto& name : table.header) {
        if (name.empty()) {
          error = {line_no, "empty column name in the header"};
          return false;
        }
        if (!seen.insert(name).second) {
          error = {line_no, "duplicate column name '" + name + "' in the header"};
          return false;
        }
      }
      have_header = true;
      continue;
    }
    auto cells = split_cells(line);
    if (cells.size() != table.header.size()) {
      error = {line_no, "row has " + std::to_string(cells.size()) + " cells, the header has " +
                            std::to_string(table.header.size())};
      return false;
    }
    table.rows.push_back(std::move(cells));
    table.line_numbers.push_back(line_no);
  }
  if (in.bad()) {
    error = {line_no, "read error"};
    return false;
  }
  if (!have_header) {
    error = {0, "the file is empty: a header line of column names is needed"};
    return false;
  }
  return true;
}

inline bool parse_number(const std::string& cell, double& value) {
  if (cell.empty()) return false;
  const char* begin = cell.c_str();
  char* end = nullptr;
  value = std::strtod(begin, &end);
  if (end == begin) return false;
  while (*end == ' ' || *end == '\t') ++end;
  if (end != begin + cell.size()) return false;
  return true;
}

}  // namespace magcal_cli_reference
