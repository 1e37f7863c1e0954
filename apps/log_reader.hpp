// magcal CLI: native readers of the autopilots' binary logs, for `magcal fit flight.ulg|.bin`.
//
// PX4 ULog (log_ulog.cpp), following the ULog File Format page of the PX4 User Guide v1.16
// (docs.px4.io/v1.16/en/dev_log/ulog_file_format.html, file format version 1): the header, the
// flag bits ('B', appended data), the formats ('F', nested types flattened), the subscriptions
// ('A'), parameters ('P'), information ('I'), data ('D') and sync ('S') messages. Read: every
// instance of `sensor_mag` (x, y, z in gauss, the driver's reading before PX4's calibration;
// device_id; timestamp), `sensor_combined.magnetometer_ga` (logs from before `sensor_mag` was
// logged, about 2019), `vehicle_attitude` (q), `vehicle_gps_position` or `sensor_gps` (lat, lon,
// alt, fix_type, time_utc_usec) and `battery_status` (current_a); when asked (`imu`), the
// first IMU's specific force and rate from `sensor_combined` (accelerometer_m_s2, gyro_rad).
//
// ArduPilot DataFlash (log_dataflash.cpp), binary `.bin` and text `.log`, decoded by the log's
// own FMT messages (format characters of libraries/AP_Logger/LogStructure.h, ArduPilot commit
// 001064f4): `MAG` (with an instance field `I`) or `MAG`/`MAG2`/`MAG3` (older firmware: one
// message per compass), `ATT`, `GPS`, `BAT` (or `CURR`), `PARM`, and when asked (`imu`) `IMU`
// of the first IMU (AccX..Z, GyrX..Z). The vehicle's own calibration,
// applied before MAG is logged (AP_Compass_Backend::correct_field(): offsets added, the scale
// factor, the soft-iron matrix, the motor term added last), is undone with the parameters in
// force at each message, as pymagcal's reader does (python/pymagcal/readers.py).
//
// Damage is reported, not hidden: a message that cannot be a message (an unknown type, a size
// its format does not allow) is counted and the reader resynchronises (ULog: at the next sync
// message; DataFlash: at the next message header of a known type); a file that ends inside a
// message is `truncated`. Both come back in LogData with a warning the CLI prints.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace magcal_cli {

enum class LogFormat { Csv, ULog, DataFlash, DataFlashText, Ros1Bag, Ros2Mcap, Sqlite, Unknown };

/// The format of a file from its first bytes (`head`: at least its first 4 KiB, or all of it)
/// and, where the bytes do not settle it, its name: ULog magic, the DataFlash header 0xA3 0x95,
/// a text line "FMT, 128, 89, FMT", the ROS bag and MCAP magics, SQLite (a ROS 2 .db3); a first
/// line with control bytes (a binary) or text under a binary format's name (.ulg, .bin, .bag,
/// .mcap, .db3) is Unknown; other text is CSV.
LogFormat detect_log_format(std::string_view head, std::string_view path);

/// "ULog", "DataFlash", ...: the format's name in messages.
const char* to_string(LogFormat f);

/// Whether `s` ends with `suffix` (lower case), the case of `s` ignored: ".BIN" is ".bin".
bool has_suffix(std::string_view s, std::string_view suffix);

/// A field of a log's messages that a row condition (--when) reads: `message.field` (ULog:
/// topic and flattened field, "vehicle_gps_position.vel_m_s"; DataFlash: "GPS.Spd"), of one
/// instance (ULog multi_id; DataFlash the message's I or Instance field) or of any (-1).
struct FieldRef {
  std::string message;
  int instance = -1;
  std::string field;
};

/// Whether a log holds a watched field: its message (a ULog topic subscribed, a DataFlash
/// FMT), the field in it, and the message's fields (for the message that says it is missing).
struct FieldFound {
  bool message = false;
  bool field = false;
  std::vector<std::string> fields;
};

/// One magnetometer's readings as the log holds them.
struct MagSeries {
  std::string source;            ///< "sensor_mag[1]", "MAG[0]", "MAG2", "sensor_combined.magnetometer_ga"
  int instance = 0;              ///< the magnetometer's index (--instance)
  std::uint32_t device_id = 0;   ///< PX4's device id (0 unknown)
  std::string unit;              ///< "G" (ULog) or "mG" (DataFlash)
  std::vector<double> t;         ///< seconds on the log's clock (boot time)
  std::vector<double> xyz;       ///< 3 per reading, in `unit`, sensor (ULog) or body (DataFlash) frame
  std::int64_t undone = 0;       ///< DataFlash: readings whose logged calibration was undone
  std::int64_t not_undone = 0;   ///< DataFlash: readings left as logged (a singular matrix)
  /// Per reading, the value of each watched field (FieldRef) in the last message of its type
  /// before the reading in the file (NaN before the first): watch.size() per reading.
  std::vector<double> watched;
};

/// A GPS position report.
struct GpsFix {
  double t = 0;                 ///< s, the log's clock
  double latitude = 0, longitude = 0;  ///< degrees
  double altitude = 0;          ///< m above mean sea level
  int fix = 0;                  ///< 3: a 3-D fix (PX4 fix_type, ArduPilot Status)
  double utc = 0;               ///< seconds since 1970 (UTC), 0 unknown
};

/// What a reader found in a log.
struct LogData {
  LogFormat format = LogFormat::Unknown;
  std::vector<MagSeries> mags;  ///< by instance
  std::vector<GpsFix> gps;
  std::int64_t attitude = 0;    ///< vehicle_attitude / ATT messages read
  std::int64_t battery = 0;     ///< battery_status / BAT (CURR) messages read
  std::vector<double> attitude_t, attitude_q;  ///< ULog: q (w, x, y, z) per message; DataFlash: roll, pitch, yaw (deg) and 0
  std::vector<double> battery_t, battery_current;  ///< A
  /// The first IMU, read only when the reader is asked (`imu`): its time stamps (s, the log's
  /// clock), specific force (m/s^2) and angular rate (rad/s), 3 per reading, sensor (ULog) or
  /// body (DataFlash) frame; `imu_source` names the message ("sensor_combined", "IMU[0]", "IMU").
  std::string imu_source;
  std::vector<double> imu_t, imu_accel, imu_gyro;
  std::map<std::string, double> params;  ///< the last value of each parameter
  std::int64_t messages = 0;    ///< messages read
  std::int64_t damaged = 0;     ///< messages (or runs of bytes) skipped as damaged
  std::int64_t damaged_bytes = 0;
  bool truncated = false;       ///< the file ends inside a message
  std::vector<std::string> warnings;
  std::vector<FieldFound> found;  ///< per watched field
};

/// Reads a ULog held in `data` (`size` bytes). False, with `error`, when it is not a ULog or
/// holds no message at all; damage and truncation are reported in `out` instead. `watch`: the
/// fields whose values are kept beside each reading (MagSeries::watched, LogData::found);
/// `imu`: the first IMU's readings too (LogData::imu_t; an IMU logs many times the magnetometer's
/// rate, so a reader that does not need them leaves them out).
bool read_ulog(const char* data, std::size_t size, LogData& out, std::string& error,
               const std::vector<FieldRef>& watch = {}, bool imu = false);

/// Reads a binary DataFlash log. As read_ulog().
bool read_dataflash(const char* data, std::size_t size, LogData& out, std::string& error,
                    const std::vector<FieldRef>& watch = {}, bool imu = false);

/// Reads a text DataFlash log (lines "NAME, v1, v2, ..." described by "FMT, ..." lines).
bool read_dataflash_text(const char* data, std::size_t size, LogData& out, std::string& error,
                         const std::vector<FieldRef>& watch = {}, bool imu = false);

/// The magnetometer of `log` with index `instance`, or nullptr.
const MagSeries* find_instance(const LogData& log, int instance);

}  // namespace magcal_cli
