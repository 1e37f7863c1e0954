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
  // The fields a --when condition reads: one of every topic in the seeds, an instance, a nested one.
  static const std::vector<magcal_cli::FieldRef> watch = {
      {"sensor_gps", -1, "lat"}, {"vehicle_attitude", -1, "q[0]"}, {"sensor_mag", 1, "x"},
      {"sensor_gps", -1, "extra[1].a"}};
  // The IMU read as well (pymagcal's readers ask for it; the CLI does not).
  const bool ok = magcal_cli::read_ulog(bytes.data(), bytes.size(), log, error, watch, true);
  magcal_fuzz::check(ok, log, error, size, watch.size());
  return 0;
}
