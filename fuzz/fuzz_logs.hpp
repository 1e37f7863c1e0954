// The invariants both log fuzz targets check on a reader's output (apps/log_reader.hpp).
#pragma once

#include "log_reader.hpp"

#include <cstdio>
#include <cstdlib>
#include <string>

namespace magcal_fuzz {

[[noreturn]] inline void fail(const char* what) {
  std::fprintf(stderr, "magcal log fuzz: invariant violated: %s\n", what);
  std::abort();
}

/// A read either fails with a message or gives series whose sizes agree and damage within the file
/// (`watched`: the fields asked for beside the readings, one value each per reading).
inline void check(bool ok, const magcal_cli::LogData& log, const std::string& error, std::size_t size,
                  std::size_t watched = 0) {
  if (!ok) {
    if (error.empty()) fail("failure without a message");
    return;
  }
  if (!error.empty()) fail("success with a message");
  for (const auto& m : log.mags) {
    if (m.xyz.size() != 3 * m.t.size()) fail("a series' readings and times differ in count");
    if (m.undone + m.not_undone > static_cast<std::int64_t>(m.t.size())) fail("more undone than read");
    if (m.watched.size() != watched * m.t.size()) fail("a series' watched values and readings differ in count");
  }
  if (log.found.size() != watched) fail("a watched field without its finding");
  if (log.damaged < 0 || log.damaged_bytes < 0 || static_cast<std::size_t>(log.damaged_bytes) > size)
    fail("damage outside the file");
  if (log.attitude_q.size() != 4 * log.attitude_t.size()) fail("attitude sizes differ");
  if (log.battery_current.size() != log.battery_t.size()) fail("battery sizes differ");
  if (log.imu_accel.size() != 3 * log.imu_t.size() || log.imu_gyro.size() != 3 * log.imu_t.size())
    fail("IMU sizes differ");
  if (!log.imu_t.empty() && log.imu_source.empty()) fail("IMU readings without their source");
}

}  // namespace magcal_fuzz
