#include "csv.hpp"

#if defined(__unix__) || defined(__APPLE__)
#define MAGCAL_CSV_MMAP 1
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#else
#define MAGCAL_CSV_MMAP 0
#endif

#include <algorithm>
#include <cctype>
#include <cfloat>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <ios>
#include <iostream>
#include <iterator>
#include <limits>
#include <set>
#include <streambuf>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

namespace magcal_cli {
namespace {
/// Longest accepted line, in bytes; a longer one is refused with its line number. A row of
/// readings is well under 1 kB; 64 kB leaves room for wide logs.
constexpr std::size_t kMaxLineBytes = 64 * 1024;

/// Most bytes asked of the stream at once: a file of garbage without a line end is refused
/// after this much more than kMaxLineBytes, not after reading it all.
constexpr std::size_t kReadBlock = std::size_t(8) << 20;

bool space_or_tab(char c) { return c == ' ' || c == '\t'; }

/// [b, e) without the spaces and tabs before it, nor the spaces, tabs and '\r' after it.
std::string_view trimmed(const char* b, const char* e) {
  while (b < e && space_or_tab(*b)) ++b;
  while (e > b && (space_or_tab(e[-1]) || e[-1] == '\r')) --e;
  return {b, static_cast<std::size_t>(e - b)};
}

std::vector<std::string> split_cells(std::string_view line) {
  std::vector<std::string> cells;
  const char* p = line.data();
  const char* const end = p + line.size();
  for (;;) {
    const char* comma = std::find(p, end, ',');
    cells.emplace_back(trimmed(p, comma));
    if (comma == end) return cells;
    p = comma + 1;
  }
}
}  // namespace

/// Reads a CSV into a CsvTable, block by block: every complete line of what has arrived is
/// split and checked as it comes, so the first bad line ends the read.
class CsvParser {
 public:
  CsvParser(CsvTable& table, CsvError& error) : t_(table), error_(error) {}

  /// Takes the lines of the text's [pos_, limit): the complete ones, and with `at_end` a last one
  /// without its '\n'. False on the first bad line (error_ says why).
  bool feed(std::size_t limit, bool at_end) {
    const char* const base = t_.data();
    while (!have_header_ && pos_ < limit) {  // blank lines, then the header
      // No further than a line may be long: a file without line ends fails after 64 kB.
      const std::size_t window = std::min(limit - pos_, kMaxLineBytes + 1);
      const void* nl = std::memchr(base + pos_, '\n', window);
      if (!nl && window > kMaxLineBytes) {
        ++line_no_;  // too long whatever follows: refused before the rest is read
        return too_long();
      }
      if (!nl) {  // the last line, or one the next block ends
        if (at_end) {
          ++line_no_;
          if (!before_rows(pos_, limit)) return false;
          pos_ = limit;
        }
        return true;
      }
      const std::size_t e = static_cast<std::size_t>(static_cast<const char*>(nl) - base);
      ++line_no_;
      if (!before_rows(pos_, e)) return false;
      pos_ = e + 1;
    }
    return !have_header_ || rows(limit, at_end);
  }

  /// The stream failed after the lines taken so far.
  bool read_error(const std::string& why) {
    error_ = {line_no_, why.empty() ? std::string("read error") : "read error (" + why + ")"};
    return false;
  }

  bool finish() {
    if (!have_header_) {
      error_ = {0, "the file is empty: a header line of column names is needed"};
      return false;
    }
    return true;
  }

 private:
  bool too_long() {
    error_ = {line_no_, "line is longer than " + std::to_string(kMaxLineBytes) +
                            " bytes (not a CSV of readings?)"};
    return false;
  }

  /// A line before the first row, [b, e) of the text without its '\n': blank, or the header.
  bool before_rows(std::size_t b, std::size_t e) {
    if (e - b > kMaxLineBytes) return too_long();
    const char* p = t_.data() + b;
    const char* const end = t_.data() + e;
    if (blank(p, end)) return true;
    if (end - p >= 3 && static_cast<unsigned char>(p[0]) == 0xEF &&
        static_cast<unsigned char>(p[1]) == 0xBB && static_cast<unsigned char>(p[2]) == 0xBF)
      p += 3;  // UTF-8 byte-order mark
    t_.header = split_cells(std::string_view(p, static_cast<std::size_t>(end - p)));
    std::set<std::string> seen;
    for (const auto& name : t_.header) {
      if (name.empty()) {
        error_ = {line_no_, "empty column name in the header"};
        return false;
      }
      if (!seen.insert(name).second) {
        error_ = {line_no_, "duplicate column name '" + name + "' in the header"};
        return false;
      }
    }
    have_header_ = true;
    comma_at_.assign(t_.header.size(), 0);
    return true;
  }

  static bool blank(const char* p, const char* end) {
    while (p < end && (space_or_tab(*p) || *p == '\r')) ++p;
    return p == end;
  }

  /// The rows in the text's [pos_, limit), as feed() takes lines; a line not ended in this block
  /// is read again with the next. One pass over the bytes, 64 at a time: a mask of the commas
  /// and line ends among them, then a stop at each.
  bool rows(std::size_t limit, bool at_end) {
    const char* const base = t_.data();
    const std::size_t n = t_.header.size();
    std::size_t* const comma_at = comma_at_.data();  // the first n commas of the line
    std::size_t line = pos_, commas = 0;
    const auto delimiter = [&](std::size_t at) {
      if (base[at] == ',') {
        if (commas < n) comma_at[commas] = at - line;
        ++commas;
        return true;
      }
      ++line_no_;
      if (!end_row(line, at, commas)) return false;
      line = at + 1;
      commas = 0;
      return true;
    };
    std::size_t i = pos_;
    for (; limit - i >= 64; i += 64) {
      if (i - line > kMaxLineBytes) {  // too long whatever follows: refused here, not at its end
        ++line_no_;
        return too_long();
      }
      for (std::uint64_t m = delimiters64(base + i); m != 0; m &= m - 1)
        if (!delimiter(i + lowest_bit(m))) return false;
    }
    for (; i < limit; ++i)
      if ((base[i] == ',' || base[i] == '\n') && !delimiter(i)) return false;
    if (line < limit) {
      if (at_end) {
        ++line_no_;
        if (!end_row(line, limit, commas)) return false;
        line = limit;
      } else if (limit - line > kMaxLineBytes) {
        ++line_no_;  // too long whatever follows: refused before the rest is read
        return too_long();
      }
    }
    pos_ = line;
    return true;
  }

  /// Bytes p[0..8) as one word, p[0] in its lowest byte.
  static std::uint64_t load_le(const char* p) {
    std::uint64_t w = 0;
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    std::memcpy(&w, p, sizeof w);
#else
    for (int k = 7; k >= 0; --k) w = (w << 8) | static_cast<unsigned char>(p[k]);
#endif
    return w;
  }

  /// 0x80 in each byte of the word that is zero, 0 in the others (exact: no carry crosses a
  /// byte).
  static std::uint64_t zero_bytes(std::uint64_t y) {
    constexpr std::uint64_t low7 = 0x7F7F7F7F7F7F7F7FULL;
    return ~(((y & low7) + low7) | y | low7);
  }

  /// Bit k set where p[k] is a comma or a line end, k in [0, 64).
  static std::uint64_t delimiters64(const char* p) {
    constexpr std::uint64_t ones = 0x0101010101010101ULL;
    std::uint64_t mask = 0;
    for (int k = 0; k < 8; ++k) {
      const std::uint64_t w = load_le(p + 8 * k);
      const std::uint64_t z = zero_bytes(w ^ (ones * ',')) | zero_bytes(w ^ (ones * '\n'));
      // Each byte's flag (its bit 7, moved to bit 0) gathered into the top byte, in order.
      mask |= (((z >> 7) * 0x0102040810204080ULL) >> 56) << (8 * k);
    }
    return mask;
  }

  /// Index of the lowest set bit of a non-zero word.
  static std::size_t lowest_bit(std::uint64_t m) {
#if defined(__GNUC__) || defined(__clang__)
    return static_cast<std::size_t>(__builtin_ctzll(m));
#else
    std::size_t k = 0;
    while (!(m & 1)) m >>= 1, ++k;
    return k;
#endif
  }

  /// A row, [b, e) of the text, with `commas` commas (the first of them in comma_at_): its
  /// cells' ends recorded, header.size() of them from its start. A blank line is skipped; any
  /// other count of cells is a ragged row.
  bool end_row(std::size_t b, std::size_t e, std::size_t commas) {
    if (e - b > kMaxLineBytes) return too_long();
    const char* const base = t_.data();
    if (commas == 0 && blank(base + b, base + e)) return true;
    const std::size_t n = t_.header.size();
    if (commas + 1 != n) {
      error_ = {line_no_, "row has " + std::to_string(commas + 1) + " cells, the header has " +
                              std::to_string(n)};
      return false;
    }
    // Offsets within the row fit 16 bits: a comma's is below the row's length, at most
    // kMaxLineBytes, and the last cell's end is stored less one.
    for (std::size_t k = 0; k + 1 < n; ++k) t_.cell_end_.push_back(static_cast<std::uint16_t>(comma_at_[k]));
    t_.cell_end_.push_back(static_cast<std::uint16_t>(e - b - 1));
    const std::size_t r = t_.row_begin_.size();
    while ((static_cast<std::uint64_t>(b) >> 32) > t_.row_wrap_.size()) t_.row_wrap_.push_back(r);
    t_.row_begin_.push_back(static_cast<std::uint32_t>(b));
    const std::int64_t step = line_no_ - static_cast<std::int64_t>(r);
    if (t_.line_steps_.empty() || t_.line_steps_.back().second != step) t_.line_steps_.emplace_back(r, step);
    if (r + 1 == kSampleRows) reserve(e);
    return true;
  }

  /// After the first kSampleRows rows, ending at `done` in the text: room for as many rows as
  /// the rest of the buffer holds at their mean length (a seekable input's buffer holds it all).
  void reserve(std::size_t done) {
    const std::size_t mean = (done - t_.row_begin_.front()) / kSampleRows + 1;
    // An eighth more: a row of the sample a little longer than the rest must not cost a copy.
    const std::size_t rest = (t_.size() - done) / mean + 1;
    const std::size_t rows = kSampleRows + rest + rest / 8;
    t_.row_begin_.reserve(rows);
    t_.cell_end_.reserve(rows * t_.header.size());
  }

  static constexpr std::size_t kSampleRows = 16;

  CsvTable& t_;
  CsvError& error_;
  std::size_t pos_ = 0;  ///< start of the first line not taken yet
  std::int64_t line_no_ = 0;
  bool have_header_ = false;
  std::vector<std::size_t> comma_at_;  ///< scratch: where the current row's commas are
};

std::int64_t CsvTable::line_number(std::size_t r) const {
  // The last step at or before r (one step in all, without blank lines among the rows).
  auto it = std::upper_bound(line_steps_.begin(), line_steps_.end(), r,
                             [](std::size_t row, const auto& step) { return row < step.first; });
  return static_cast<std::int64_t>(r) + std::prev(it)->second;
}

CsvTable::CsvTable(CsvTable&& other) noexcept { *this = std::move(other); }

CsvTable& CsvTable::operator=(CsvTable&& other) noexcept {
  if (this == &other) return *this;
  unmap();
  header = std::move(other.header);
  text_ = std::move(other.text_);
  mapped_ = std::exchange(other.mapped_, nullptr);
  mapped_size_ = std::exchange(other.mapped_size_, 0);
  row_begin_ = std::move(other.row_begin_);
  row_wrap_ = std::move(other.row_wrap_);
  cell_end_ = std::move(other.cell_end_);
  line_steps_ = std::move(other.line_steps_);
  return *this;
}

CsvTable::~CsvTable() { unmap(); }

void CsvTable::append_row(std::string& out, std::size_t r) const {
  for (std::size_t c = 0; c < header.size(); ++c) {
    if (c) out += ',';
    out += cell(r, c);
  }
}

std::vector<std::string> split_list(const std::string& text) { return split_cells(text); }

bool read_csv(std::istream& in, CsvTable& table, CsvError& error, std::size_t size_hint) {
  table = CsvTable{};
  std::string& text = table.text_;
  std::streambuf* buf = in.rdbuf();
  // + 1: room for the read that finds the end, so that a hint that is right reallocates nothing.
  text.resize(size_hint > 0 ? size_hint + 1 : std::size_t(1) << 16);
  CsvParser parser(table, error);
  std::size_t used = 0;
  try {
    for (;;) {
      if (used == text.size()) text.resize(2 * text.size());
      const std::streamsize got = buf->sgetn(
          text.data() + used, static_cast<std::streamsize>(std::min(text.size() - used, kReadBlock)));
      if (got <= 0) break;
      used += static_cast<std::size_t>(got);
      if (!parser.feed(used, false)) return false;
    }
  } catch (const std::ios_base::failure& e) {  // libstdc++'s filebuf throws on a failed read(2)
    return parser.read_error(e.code().message());
  }
  text.resize(used);
  in.setstate(std::ios::eofbit);
  if (in.bad()) return parser.read_error("");
  return parser.feed(used, true) && parser.finish();
}

bool read_csv(std::string text, CsvTable& table, CsvError& error) {
  table = CsvTable{};
  table.text_ = std::move(text);
  CsvParser parser(table, error);
  return parser.feed(table.text_.size(), true) && parser.finish();
}

#if MAGCAL_CSV_MMAP
void CsvTable::unmap() {
  if (mapped_) ::munmap(const_cast<char*>(mapped_), mapped_size_);
  mapped_ = nullptr;
  mapped_size_ = 0;
}

bool read_csv_file(const std::string& path, CsvTable& table, CsvError& error, bool& opened) {
  table = CsvTable{};
  opened = false;
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd >= 0) {
    opened = true;
    struct stat st {};
    void* map = MAP_FAILED;
    // A regular file that is not empty, mapped whole: no copy of its bytes, and no fresh page
    // of memory per 4 kB of them. Its pages come in as the parser reaches them, so a file that
    // is not a CSV fails as soon as it does when read. Anything else is read.
    if (::fstat(fd, &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0 &&
        static_cast<std::uint64_t>(st.st_size) <= std::numeric_limits<std::size_t>::max())
      map = ::mmap(nullptr, static_cast<std::size_t>(st.st_size), PROT_READ, MAP_PRIVATE, fd, 0);
    ::close(fd);
    if (map != MAP_FAILED) {
      (void)::madvise(map, static_cast<std::size_t>(st.st_size), MADV_SEQUENTIAL);
      table.mapped_ = static_cast<const char*>(map);
      table.mapped_size_ = static_cast<std::size_t>(st.st_size);
      CsvParser parser(table, error);
      return parser.feed(table.mapped_size_, true) && parser.finish();
    }
  }
  std::ifstream file(path, std::ios::binary);
  if (!file) return false;
  opened = true;
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(path, ec);
  return read_csv(file, table, error, ec ? 0 : static_cast<std::size_t>(bytes));
}
#else
void CsvTable::unmap() {}

bool read_csv_file(const std::string& path, CsvTable& table, CsvError& error, bool& opened) {
  table = CsvTable{};
  std::ifstream file(path, std::ios::binary);
  opened = static_cast<bool>(file);
  if (!opened) return false;
  std::error_code ec;
  std::size_t size = 0;  // a regular file's size: its buffer allocated once
  if (std::filesystem::is_regular_file(path, ec)) {
    const auto bytes = std::filesystem::file_size(path, ec);
    if (!ec) size = static_cast<std::size_t>(bytes);
  }
  return read_csv(file, table, error, size);
}
#endif

std::optional<std::size_t> column_index(const CsvTable& table, const std::string& name) {
  for (std::size_t i = 0; i < table.header.size(); ++i)
    if (table.header[i] == name) return i;
  return std::nullopt;
}

std::optional<std::size_t> time_column(const CsvTable& table) {
  const auto t = column_index(table, "t");
  return t ? t : column_index(table, "t_s");
}

namespace {
/// White space as strtod skips it before a number (isspace in the C locale).
bool c_space(char c) { return c == ' ' || (c >= '\t' && c <= '\r'); }

/// strtod on a copy of `cell` ended by a NUL: the spellings from_chars reads differently or not
/// at all (inf, nan, hexadecimal) and the values out of its range.
bool parse_with_strtod(std::string_view cell, double& value) {
  char small[64];
  std::string large;
  const char* begin = small;
  if (cell.size() < sizeof small) {
    std::memcpy(small, cell.data(), cell.size());
    small[cell.size()] = '\0';
  } else {
    large.assign(cell);
    begin = large.c_str();
  }
  char* end = nullptr;
  value = std::strtod(begin, &end);
  if (end == begin) return false;
  while (space_or_tab(*end)) ++end;
  return end == begin + cell.size();  // else trailing text, or an embedded NUL byte
}
}  // namespace

namespace {
/// parse_number() past the common cell: any other decimal number by from_chars, which reads it
/// as strtod does (the longest decimal prefix, correctly rounded) but takes no sign of its own
/// and no hexadecimal unless told; the rest by strtod. `p`: the cell after its white space and
/// sign.
bool parse_other(std::string_view cell, const char* p, bool negative, double& value) {
  const char* const end = cell.data() + cell.size();
  if (p < end && ((*p >= '0' && *p <= '9') || *p == '.') &&
      !(*p == '0' && end - p >= 2 && (p[1] == 'x' || p[1] == 'X'))) {
    double v = 0;
    const auto [q, ec] = std::from_chars(p, end, v, std::chars_format::general);
    if (ec == std::errc()) {
      const char* rest = q;
      while (rest < end && space_or_tab(*rest)) ++rest;
      if (rest != end) return false;
      value = negative ? -v : v;
      return true;
    }
    if (ec != std::errc::result_out_of_range) return false;  // no digits ("." or ".e1")
  } else if (p == end || (*p != 'i' && *p != 'I' && *p != 'n' && *p != 'N' && *p != '0')) {
    return false;  // empty, white space alone, a second sign, or text
  }
  return parse_with_strtod(cell, value);
}

/// parse_number(), its common cell inline (load_samples converts with it).
inline bool parse_cell(std::string_view cell, double& value) {
  const char* p = cell.data();
  const char* const end = p + cell.size();
  while (p < end && c_space(*p)) ++p;
  // The sign without a branch: half the readings of a field are negative, in no order.
  const bool negative = p < end && *p == '-';
  p += negative || (p < end && *p == '+') ? 1 : 0;
#if defined(FLT_EVAL_METHOD) && FLT_EVAL_METHOD == 0
  // The common cell, digits with an optional point and at most 15 digits in all: its digits m
  // and the count f after the point are exact in a double (m < 2^53, 10^f <= 10^15), so the
  // one division m / 10^f is the correctly rounded value, the one strtod and from_chars give.
  static constexpr double kPow10[16] = {1e0, 1e1, 1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                        1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};
  const char* q = p;
  std::uint64_t m = 0;
  while (q < end && static_cast<unsigned>(*q - '0') < 10u) m = 10 * m + static_cast<unsigned>(*q++ - '0');
  std::ptrdiff_t digits = q - p, fraction = 0;
  if (q < end && *q == '.') {
    const char* f = ++q;
    while (q < end && static_cast<unsigned>(*q - '0') < 10u) m = 10 * m + static_cast<unsigned>(*q++ - '0');
    fraction = q - f;
    digits += fraction;
  }
  while (q < end && space_or_tab(*q)) ++q;
  if (q == end && digits > 0 && digits <= 15) {
    const double v = static_cast<double>(m) / kPow10[fraction];
    value = negative ? -v : v;
    return true;
  }
#endif
  return parse_other(cell, p, negative, value);
}
}  // namespace

bool parse_number(std::string_view cell, double& value) { return parse_cell(cell, value); }

namespace {

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

using UnitTable = std::vector<std::pair<const char*, const char*>>;

/// Magnetic units a column name may end in (lower case -> the unit's name).
const UnitTable& magnetic_units() {
  static const UnitTable units = {
      {"ut", "uT"}, {"nt", "nT"}, {"mg", "mG"}, {"g", "G"}, {"t", "T"}, {"gauss", "G"},
      {"mgauss", "mG"}, {"milligauss", "mG"}, {"tesla", "T"}, {"microtesla", "uT"},
      {"nanotesla", "nT"}};
  return units;
}

/// Splits a lower-cased column name into its stem and a unit suffix of `units` (unit "" when it
/// has none, or an unknown one: then the stem is the whole name).
void split_unit(const std::string& name, std::string& stem, std::string& unit,
                const UnitTable& units = magnetic_units()) {
  stem = name;
  unit.clear();
  std::string body = name;
  // Brackets: "mx[ut]", "mx (ut)".
  if (!body.empty() && (body.back() == ']' || body.back() == ')')) {
    const char open = body.back() == ']' ? '[' : '(';
    const std::size_t at = body.rfind(open);
    if (at == std::string::npos) return;
    const std::string u = body.substr(at + 1, body.size() - at - 2);
    std::string s = body.substr(0, at);
    while (!s.empty() && (s.back() == ' ' || s.back() == '_')) s.pop_back();
    for (const auto& [k, v] : units)
      if (u == k) {
        stem = s;
        unit = v;
        return;
      }
    return;
  }
  // A suffix: the longest unit of the table that ends the name after a '_', ' ' or '-' (so
  // "gx_deg_s" reads as gx in deg_s), with a stem before it.
  std::size_t best = 0;
  const char* best_unit = nullptr;
  for (const auto& [k, v] : units) {
    const std::size_t n = std::char_traits<char>::length(k);
    if (n <= best || body.size() < n + 2 || body.compare(body.size() - n, n, k) != 0) continue;
    const char sep = body[body.size() - n - 1];
    if (sep != '_' && sep != ' ' && sep != '-') continue;
    best = n;
    best_unit = v;
  }
  if (!best_unit) return;
  stem = body.substr(0, body.size() - best - 1);
  unit = best_unit;
}

/// The first of `families` ("m%": % is the axis letter) whose dim columns are all in the header
/// once, with one unit suffix of `unit_table` on every axis.
bool find_axis_columns(const CsvTable& table, int dim, const std::vector<const char*>& families,
                       const UnitTable& unit_table, std::vector<std::string>& names,
                       std::string& unit) {
  const char axes[3] = {'x', 'y', 'z'};
  std::vector<std::string> stems(table.header.size()), units(table.header.size());
  for (std::size_t i = 0; i < table.header.size(); ++i) {
    split_unit(lower(table.header[i]), stems[i], units[i], unit_table);
    for (char& c : stems[i]) c = c == ' ' ? '_' : c;  // "Mag X" reads as mag_x
  }
  for (const char* family : families) {
    std::vector<std::string> found;
    std::string found_unit;
    bool complete = true;
    for (int a = 0; a < dim && complete; ++a) {
      std::string want = family;
      want.replace(want.find('%'), 1, 1, axes[a]);
      std::size_t hits = 0, at = 0;
      for (std::size_t i = 0; i < stems.size(); ++i)
        if (stems[i] == want) {
          ++hits;
          at = i;
        }
      if (hits != 1 || (a > 0 && units[at] != found_unit)) {
        complete = false;
        break;
      }
      if (a == 0) found_unit = units[at];
      found.push_back(table.header[at]);
    }
    if (complete) {
      names = found;
      unit = found_unit;
      return true;
    }
  }
  return false;
}

std::string header_list(const CsvTable& table) {
  std::string list;
  for (std::size_t i = 0; i < table.header.size() && i < 40; ++i)
    list += (i ? ", " : "") + table.header[i];
  if (table.header.size() > 40) list += ", ...";
  return std::to_string(table.header.size()) + " columns: " + list;
}

}  // namespace

bool find_field_columns(const CsvTable& table, int dim, std::vector<std::string>& names,
                        std::string& unit, std::string& error) {
  static const std::vector<const char*> families = {
      "m%",  "mag%", "mag_%", "mag.%", "m_%", "magnetometer_%", "magnetometer.%",
      "magnetic_field_%", "magnetic_field.%", "field_%", "field.%", "%"};
  if (find_axis_columns(table, dim, families, magnetic_units(), names, unit)) return true;
  error = "no magnetometer columns found by name (mx, mag_x, MagX, mx_uT, ...) among the header's " +
          header_list(table) + "; name them with --columns";
  return false;
}

bool find_inertial_columns(const CsvTable& table, bool gyro, std::vector<std::string>& names,
                           double& scale, std::string& error) {
  static const std::vector<const char*> accel_families = {
      "a%", "acc%", "acc_%", "acc.%", "accel%", "accel_%", "accel.%", "a_%", "accelerometer_%",
      "accelerometer.%", "linear_acceleration_%", "linear_acceleration.%", "acceleration_%"};
  static const std::vector<const char*> gyro_families = {
      "g%", "gyr%", "gyr_%", "gyro%", "gyro_%", "gyro.%", "g_%", "gyroscope_%", "gyroscope.%",
      "w%", "omega_%", "angular_velocity_%", "angular_velocity.%", "rate_%"};
  // Unit suffixes and their factor to m/s^2 or rad/s.
  static const UnitTable accel_units = {{"mps2", "m/s^2"}, {"ms2", "m/s^2"}, {"m_s2", "m/s^2"},
                                        {"m/s^2", "m/s^2"}, {"m/s2", "m/s^2"}, {"g", "g"},
                                        {"mg", "mg"}};
  static const UnitTable gyro_units = {{"radps", "rad/s"}, {"rad_s", "rad/s"}, {"rad/s", "rad/s"},
                                       {"dps", "deg/s"},   {"deg_s", "deg/s"}, {"deg/s", "deg/s"},
                                       {"degps", "deg/s"}};
  std::string unit;
  if (find_axis_columns(table, 3, gyro ? gyro_families : accel_families,
                        gyro ? gyro_units : accel_units, names, unit)) {
    scale = unit == "g" ? 9.80665 : unit == "mg" ? 9.80665e-3 : unit == "deg/s" ? 3.14159265358979323846 / 180.0 : 1.0;
    return true;
  }
  error = std::string(gyro ? "--gyro auto: no gyroscope columns found by name (gx, gyro_x, GyroX, "
                             "gx_radps, gx_dps, ...)"
                           : "--accel auto: no accelerometer columns found by name (ax, acc_x, "
                             "AccX, ax_mps2, ax_g, ...)") +
          " among the header's " + header_list(table) + "; name them";
  return false;
}

bool load_samples(const std::string& path, const SampleSelection& selection, LoadedSamples& out,
                  std::string& error) {
  out = LoadedSamples{};
  const bool from_stdin = path == "-";
  const std::string label = from_stdin ? std::string("<stdin>") : path;
  CsvError err;
  bool opened = true;
  std::size_t stdin_size = 0;  // a file given as standard input: its buffer allocated once
#if MAGCAL_CSV_MMAP
  struct stat st {};
  if (from_stdin && ::fstat(STDIN_FILENO, &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0)
    stdin_size = static_cast<std::size_t>(st.st_size);
#endif
  if (!(from_stdin ? read_csv(std::cin, out.table, err, stdin_size)
                   : read_csv_file(path, out.table, err, opened))) {
    if (!opened) {
      error = "cannot open '" + path + "'";
      return false;
    }
    error = label + (err.line > 0 ? ":" + std::to_string(err.line) : std::string()) + ": " +
            err.message;
    return false;
  }
  return select_samples(label, selection, out, error);
}

bool load_samples_text(std::string text, const std::string& label, const SampleSelection& selection,
                       LoadedSamples& out, std::string& error) {
  out = LoadedSamples{};
  CsvError err;
  if (!read_csv(std::move(text), out.table, err)) {
    error = label + (err.line > 0 ? ":" + std::to_string(err.line) : std::string()) + ": " +
            err.message;
    return false;
  }
  return select_samples(label, selection, out, error);
}

bool select_samples(const std::string& label, const SampleSelection& selection, LoadedSamples& out,
                    std::string& error) {
  const auto& table = out.table;
  out.names = selection.columns;
  if (out.names.empty() && selection.find_dim > 0) {
    std::string why;
    if (!find_field_columns(table, selection.find_dim, out.names, out.unit, why)) {
      error = label + ": " + why;
      return false;
    }
  }
  for (const auto& name : out.names) {
    const auto idx = column_index(table, name);
    if (!idx) {
      error = label + ": no column named '" + name + "' in the header";
      return false;
    }
    out.columns.push_back(*idx);
  }
  std::optional<std::size_t> tcol;
  if (selection.t0) {
    tcol = time_column(table);
    if (!tcol) {
      error = label + ": --window needs a time column named 't' or 't_s'";
      return false;
    }
  }
  const std::size_t dim = out.columns.size();
  const std::size_t rows = table.row_count();
  out.values.reserve(rows * dim);
  out.rows.reserve(rows);
  for (std::size_t r = 0; r < rows; ++r) {
    const auto where = [&]() { return label + ":" + std::to_string(table.line_number(r)); };
    if (tcol) {
      double t = 0;
      const std::string_view cell = table.cell(r, *tcol);
      if (!parse_cell(cell, t) || !std::isfinite(t)) {
        error = where() + ": time cell '" + std::string(cell) + "' is not a finite number";
        return false;
      }
      if (t < *selection.t0 || t > *selection.t1) continue;
    }
    ++out.in_window;
    bool finite = true;
    for (std::size_t c = 0; c < dim; ++c) {
      const std::string_view cell = table.cell(r, out.columns[c]);
      double v = 0;
      if (!parse_cell(cell, v)) {
        error = where() + ": cell '" + std::string(cell.substr(0, 40)) + "' in column '" +
                out.names[c] + "' is not a number";
        return false;
      }
      finite = finite && std::isfinite(v);
      out.values.push_back(v);
    }
    if (!finite) {
      out.values.resize(out.values.size() - dim);
      if (selection.strict) {
        error = where() + ": non-finite value in the field columns (--strict)";
        return false;
      }
      if (out.skipped++ == 0) out.first_skipped_line = table.line_number(r);
      continue;
    }
    out.rows.push_back(r);
  }
  return true;
}

}  // namespace magcal_cli
