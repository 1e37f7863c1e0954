// libFuzzer target: the CLI's CSV reader (apps/csv.cpp) on arbitrary bytes, against the reader
// it replaced (tests/csv_reference.hpp). Both must accept the same inputs with the same header,
// cells, line numbers and values, and refuse the same ones with the same line and message; the
// input is also fed to the new reader in small pieces (the block boundaries of a pipe). Nothing
// crashes or hangs.
#include "csv_compare.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <streambuf>
#include <string>

namespace {
[[noreturn]] void fail(const char* what) {
  std::fprintf(stderr, "magcal fuzz_csv: invariant violated: %s\n", what);
  std::abort();
}

void same(const magcal_cli_reference::Table& ref, const magcal_cli::CsvTable& table) {
  long long row = 0, column = 0;
  if (const char* what = magcal_cli_reference::first_difference(ref, table, row, column)) fail(what);
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::istringstream ref_in(text);
  magcal_cli_reference::Table ref;
  magcal_cli_reference::Error ref_error;
  const bool ref_ok = magcal_cli_reference::read_csv(ref_in, ref, ref_error);

  magcal_cli::CsvTable table;
  magcal_cli::CsvError error;
  const bool ok = magcal_cli::read_csv(text, table, error);
  if (ok != ref_ok) fail("the readers disagree on whether the input is a table");
  if (!ok) {
    if (error.message.empty()) fail("failure without a message");
    if (error.line != ref_error.line || error.message != ref_error.message) fail("errors differ");
  } else {
    same(ref, table);
  }

  // The same text through a stream, a few bytes at a time.
  magcal_cli_reference::Trickle trickle(text, 1 + (size > 0 ? data[0] % 7 : 0));
  std::istream in(&trickle);
  magcal_cli::CsvTable streamed;
  magcal_cli::CsvError streamed_error;
  if (magcal_cli::read_csv(in, streamed, streamed_error) != ok) fail("stream and buffer disagree");
  if (!ok && (streamed_error.line != error.line || streamed_error.message != error.message))
    fail("stream and buffer errors differ");
  if (ok) same(ref, streamed);

  const std::string head = text.substr(0, 256);
  if (magcal_cli::split_list(head) != magcal_cli_reference::split_cells(head)) fail("split_list differs");
  return 0;
}
