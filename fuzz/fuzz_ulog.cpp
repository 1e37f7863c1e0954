// libFuzzer target: the PX4 ULog reader (apps/log_ulog.cpp) on arbitrary bytes. Nothing crashes,
// hangs or reads outside the input; a read fails with a message or gives consistent series.
#include "fuzz_logs.hpp"

#include <cstdint>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  // An exact-size copy, so that AddressSanitizer sees any read past the end.
  const std::vector<char> bytes(data, data + size);
  magcal_cli::LogData log;
  std::string error;
  const bool ok = magcal_cli::read_ulog(bytes.data(), bytes.size(), log, error);
  magcal_fuzz::check(ok, log, error, size);
  return 0;
}
