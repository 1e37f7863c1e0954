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
  // The fields a --when condition reads: of messages in the seeds, one of an instance.
  static const std::vector<magcal_cli::FieldRef> watch = {
      {"GPS", -1, "Spd"}, {"GPS", 0, "Spd"}, {"ATT", -1, "Roll"}, {"MAG", -1, "TimeUS"}};
  // The IMU read as well (pymagcal's readers ask for it; the CLI does not).
  bool ok = magcal_cli::read_dataflash(bytes.data(), bytes.size(), log, error, watch, true);
  magcal_fuzz::check(ok, log, error, size, watch.size());
  ok = magcal_cli::read_dataflash_text(bytes.data(), bytes.size(), log, error, watch, true);
  magcal_fuzz::check(ok, log, error, size, watch.size());
  return 0;
}
