// libFuzzer target: the ArduPilot DataFlash readers (apps/log_dataflash.cpp), binary and text, on
// arbitrary bytes. Nothing crashes, hangs or reads outside the input; a read fails with a message
// or gives consistent series.
#include "fuzz_logs.hpp"

#include <cstdint>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::vector<char> bytes(data, data + size);
  magcal_cli::LogData log;
  std::string error;
  bool ok = magcal_cli::read_dataflash(bytes.data(), bytes.size(), log, error);
  magcal_fuzz::check(ok, log, error, size);
  ok = magcal_cli::read_dataflash_text(bytes.data(), bytes.size(), log, error);
  magcal_fuzz::check(ok, log, error, size);
  return 0;
}
