// Writers of tiny PX4 ULog and ArduPilot DataFlash logs, for the readers' tests and benchmark
// (apps/log_reader.hpp): the bytes each format's specification gives, written field by field,
// so that what a reader gives back can be compared with what was written.
#pragma once

#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <string>
#include <vector>

namespace magcal::test {

/// Little-endian bytes appended field by field.
struct Bytes {
  std::string s;
  template <typename T>
  Bytes& put(T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof v);
    s.append(b, sizeof b);
    return *this;
  }
  /// `text` in a field of `n` bytes, NUL-padded (DataFlash's n, N, Z).
  Bytes& chars(const std::string& text, std::size_t n) {
    std::string t = text.substr(0, n);
    t.resize(n, '\0');
    s += t;
    return *this;
  }
};

/// A ULog (file format version 1): header, flag bits, then messages in the order written.
class UlogWriter {
 public:
  UlogWriter() {
    bytes_.append("ULog\x01\x12\x35", 7);
    bytes_.push_back('\x01');
    Bytes t;
    t.put<std::uint64_t>(1000);
    bytes_ += t.s;
    message('B', std::string(40, '\0'));
  }
  void message(char type, const std::string& payload) {
    Bytes h;
    h.put<std::uint16_t>(static_cast<std::uint16_t>(payload.size()));
    bytes_ += h.s;
    bytes_.push_back(type);
    bytes_ += payload;
  }
  /// 'F': "name:type field;..."
  void format(const std::string& definition) { message('F', definition); }
  /// 'P' with a float value.
  void param(const std::string& name, float value) {
    const std::string key = "float " + name;
    Bytes b;
    b.put<std::uint8_t>(static_cast<std::uint8_t>(key.size()));
    b.s += key;
    b.put<float>(value);
    message('P', b.s);
  }
  /// 'I' with a string value.
  void info(const std::string& key_name, const std::string& value) {
    const std::string key = "char[" + std::to_string(value.size()) + "] " + key_name;
    Bytes b;
    b.put<std::uint8_t>(static_cast<std::uint8_t>(key.size()));
    b.s += key + value;
    message('I', b.s);
  }
  void subscribe(std::uint8_t multi_id, std::uint16_t msg_id, const std::string& name) {
    Bytes b;
    b.put<std::uint8_t>(multi_id).put<std::uint16_t>(msg_id);
    b.s += name;
    message('A', b.s);
  }
  void data(std::uint16_t msg_id, const Bytes& payload) {
    Bytes b;
    b.put<std::uint16_t>(msg_id);
    message('D', b.s + payload.s);
  }
  void sync() { message('S', std::string("\x2F\x73\x13\x20\x25\x0C\xBB\x12", 8)); }
  const std::string& bytes() const { return bytes_; }

 private:
  std::string bytes_;
};

/// A binary DataFlash log: FMT messages describing the types, then messages.
class DataFlashWriter {
 public:
  DataFlashWriter() {
    // FMT describes itself first, as ArduPilot writes it.
    fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns");
  }
  /// The size of a format character's field (LogStructure.h).
  static int size_of(char c) {
    switch (c) {
      case 'b': case 'B': case 'M': return 1;
      case 'h': case 'H': case 'c': case 'C': return 2;
      case 'i': case 'I': case 'f': case 'e': case 'E': case 'L': case 'n': return 4;
      case 'd': case 'q': case 'Q': return 8;
      case 'N': return 16;
      default: return 64;
    }
  }
  void fmt(std::uint8_t type, const std::string& name, const std::string& format, const std::string& labels) {
    int length = 3;
    for (char c : format) length += size_of(c);
    Bytes b;
    b.put<std::uint8_t>(type).put<std::uint8_t>(static_cast<std::uint8_t>(length));
    b.chars(name, 4).chars(format, 16).chars(labels, 64);
    message(128, b);
  }
  void message(std::uint8_t type, const Bytes& payload) {
    bytes_.push_back('\xA3');
    bytes_.push_back('\x95');
    bytes_.push_back(static_cast<char>(type));
    bytes_ += payload.s;
  }
  void parm(std::uint64_t time_us, const std::string& name, float value) {
    Bytes b;
    b.put<std::uint64_t>(time_us).chars(name, 16).put<float>(value);
    message(kParm, b);
  }
  static constexpr std::uint8_t kParm = 64;
  const std::string& bytes() const { return bytes_; }

 private:
  std::string bytes_;
};

// ---- whole logs for the tests and the benchmark -----------------------------------------------

/// sensor_mag as PX4 v1.14 logs it (with a nested type elsewhere to exercise flattening).
inline void ulog_definitions(UlogWriter& w) {
  w.info("sys_name", "PX4");
  w.format("sensor_mag:uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;float x;float y;"
           "float z;float temperature;uint32_t error_count;");
  w.format("vehicle_attitude:uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;"
           "uint8_t quat_reset_counter;uint8_t[7] _padding0;");
  // A nested type before the fields read: their offsets must count its size (5 bytes, twice).
  w.format("gps_extra:float a;uint8_t b;");
  w.format("sensor_gps:uint64_t timestamp;gps_extra[2] extra;uint64_t time_utc_usec;int32_t lat;"
           "int32_t lon;int32_t alt;uint8_t fix_type;uint8_t[7] _padding0;");
  w.format("battery_status:uint64_t timestamp;float voltage_v;float current_a;");
  w.param("CAL_MAG0_XOFF", 0.125f);
}

inline Bytes ulog_mag(std::uint64_t t_us, std::uint32_t device_id, float x, float y, float z) {
  Bytes b;
  b.put<std::uint64_t>(t_us).put<std::uint64_t>(t_us - 50).put<std::uint32_t>(device_id);
  b.put<float>(x).put<float>(y).put<float>(z).put<float>(25.0f).put<std::uint32_t>(0);
  return b;
}

/// A ULog of `xyz` (3 per reading, gauss) as sensor_mag instance 0 at `rate_hz`, device
/// 0x4321; every 10th reading also an attitude, a GPS fix (-35.3632621, 149.1652374, 584.5 m,
/// 2025-06-15T12:00:00Z) and a battery report.
inline std::string synthetic_ulog(const std::vector<float>& xyz, double rate_hz) {
  UlogWriter w;
  ulog_definitions(w);
  w.subscribe(0, 0, "sensor_mag");
  w.subscribe(0, 1, "vehicle_attitude");
  w.subscribe(0, 2, "sensor_gps");
  w.subscribe(0, 3, "battery_status");
  const std::size_t n = xyz.size() / 3;
  for (std::size_t i = 0; i < n; ++i) {
    const auto t = static_cast<std::uint64_t>(1e6 + 1e6 * static_cast<double>(i) / rate_hz);
    w.data(0, ulog_mag(t, 0x4321, xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]));
    if (i % 10 != 0) continue;
    Bytes att;
    att.put<std::uint64_t>(t).put<std::uint64_t>(t).put<float>(1).put<float>(0).put<float>(0).put<float>(0);
    for (int k = 0; k < 4; ++k) att.put<float>(0);
    att.put<std::uint8_t>(0);  // the trailing padding is not logged
    w.data(1, att);
    Bytes gps;
    gps.put<std::uint64_t>(t).put<float>(1.0f).put<std::uint8_t>(2).put<float>(3.0f).put<std::uint8_t>(4);
    gps.put<std::uint64_t>(1749988800000000ull).put<std::int32_t>(-353632621);
    gps.put<std::int32_t>(1491652374).put<std::int32_t>(584500).put<std::uint8_t>(3);
    w.data(2, gps);
    Bytes bat;
    bat.put<std::uint64_t>(t).put<float>(16.0f).put<float>(7.5f);
    w.data(3, bat);
    if (i % 100 == 0) w.sync();
  }
  return w.bytes();
}

/// The vehicle's compass calibration a DataFlash log is written with (ArduPilot's parameters).
struct VehicleCalibration {
  double ofs[3] = {0, 0, 0};          ///< COMPASS_OFS_X..Z, integers (MAG logs them as int16)
  double dia[3] = {0, 0, 0};          ///< COMPASS_DIA_X..Z (all zero: identity)
  double odi[3] = {0, 0, 0};          ///< COMPASS_ODI_X..Z
  double scale = 0;                   ///< COMPASS_SCALE (0: none)
  double mot[3] = {0, 0, 0};          ///< the motor term logged as MOX..Z
};

/// The field ArduPilot logs for the raw body-frame reading `r` (AP_Compass_Backend::
/// correct_field: offsets, scale, matrix, motor term), rounded to the int16 of MAG.
inline void vehicle_corrected(const double r[3], const VehicleCalibration& c, double m[3]) {
  const bool unset = c.dia[0] == 0 && c.dia[1] == 0 && c.dia[2] == 0;
  const double d[3] = {unset ? 1 : c.dia[0], unset ? 1 : c.dia[1], unset ? 1 : c.dia[2]};
  const double M[3][3] = {{d[0], c.odi[0], c.odi[1]}, {c.odi[0], d[1], c.odi[2]}, {c.odi[1], c.odi[2], d[2]}};
  const double s = c.scale >= 1 / 1.5 && c.scale <= 1.5 ? c.scale : 1.0;
  double v[3];
  for (int a = 0; a < 3; ++a) v[a] = s * (r[a] + c.ofs[a]);
  for (int a = 0; a < 3; ++a) {
    const double x = M[a][0] * v[0] + M[a][1] * v[1] + M[a][2] * v[2] + c.mot[a];
    m[a] = static_cast<double>(static_cast<std::int16_t>(x < 0 ? x - 0.5 : x + 0.5));
  }
}

/// A binary DataFlash log of the raw body-frame readings `raw` (3 per reading, mG) of compass
/// `instance` at `rate_hz`, corrected by `cal` as ArduPilot logs them: MAG with an instance
/// field (`with_instance`, ArduPilot 4.x) or MAG/MAG2/MAG3 (3.x); PARM before the first MAG;
/// every 10th reading an ATT, a GPS fix (-35.3632621, 149.1652374, 584.5 m, GPS week 2370) and
/// a BAT. `logged`, when given, receives the MagX..Z written.
inline std::string synthetic_dataflash(const std::vector<double>& raw, double rate_hz, const VehicleCalibration& cal,
                                       int instance = 0, bool with_instance = true,
                                       std::vector<double>* logged = nullptr) {
  DataFlashWriter w;
  w.fmt(DataFlashWriter::kParm, "PARM", "QNf", "TimeUS,Name,Value");
  const std::uint8_t kMag = 65, kAtt = 66, kGps = 67, kBat = 68;
  const std::string mag_name = with_instance || instance == 0 ? "MAG" : "MAG" + std::to_string(instance + 1);
  if (with_instance)
    w.fmt(kMag, "MAG", "QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S");
  else
    w.fmt(kMag, mag_name, "QhhhhhhhhhBI", "TimeUS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOfsX,MOfsY,MOfsZ,Health,S");
  w.fmt(kAtt, "ATT", "QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF");
  w.fmt(kGps, "GPS", "QBBIHBcLLeffffB", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U");
  w.fmt(kBat, "BAT", "QBfffffcfB", "TimeUS,Instance,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct");
  const std::string n = instance == 0 ? "" : std::to_string(instance + 1);
  const char* axis[3] = {"_X", "_Y", "_Z"};
  for (int a = 0; a < 3; ++a) {
    w.parm(100, "COMPASS_OFS" + n + axis[a], static_cast<float>(cal.ofs[a]));
    w.parm(100, "COMPASS_DIA" + n + axis[a], static_cast<float>(cal.dia[a]));
    w.parm(100, "COMPASS_ODI" + n + axis[a], static_cast<float>(cal.odi[a]));
  }
  w.parm(100, "COMPASS_SCALE" + n, static_cast<float>(cal.scale));
  // The written parameters are floats: correct with the values the reader will see.
  VehicleCalibration as_logged = cal;
  for (int a = 0; a < 3; ++a) {
    as_logged.dia[a] = static_cast<float>(cal.dia[a]);
    as_logged.odi[a] = static_cast<float>(cal.odi[a]);
  }
  as_logged.scale = static_cast<float>(cal.scale);
  const std::size_t count = raw.size() / 3;
  for (std::size_t i = 0; i < count; ++i) {
    const auto t = static_cast<std::uint64_t>(1e6 + 1e6 * static_cast<double>(i) / rate_hz);
    double m[3];
    vehicle_corrected(&raw[3 * i], as_logged, m);
    if (logged) logged->insert(logged->end(), {m[0], m[1], m[2]});
    Bytes b;
    b.put<std::uint64_t>(t);
    if (with_instance) b.put<std::uint8_t>(static_cast<std::uint8_t>(instance));
    for (int a = 0; a < 3; ++a) b.put<std::int16_t>(static_cast<std::int16_t>(m[a]));
    for (int a = 0; a < 3; ++a) b.put<std::int16_t>(static_cast<std::int16_t>(cal.ofs[a]));
    for (int a = 0; a < 3; ++a) b.put<std::int16_t>(static_cast<std::int16_t>(cal.mot[a]));
    b.put<std::uint8_t>(1).put<std::uint32_t>(static_cast<std::uint32_t>(t));
    w.message(kMag, b);
    if (i % 10 != 0) continue;
    Bytes att;
    att.put<std::uint64_t>(t);
    for (int k = 0; k < 4; ++k) att.put<std::int16_t>(static_cast<std::int16_t>(100 * k));
    for (int k = 0; k < 4; ++k) att.put<std::uint16_t>(0);
    att.put<std::uint8_t>(1);
    w.message(kAtt, att);
    Bytes gps;
    gps.put<std::uint64_t>(t).put<std::uint8_t>(0).put<std::uint8_t>(3).put<std::uint32_t>(302400000);
    gps.put<std::uint16_t>(2370).put<std::uint8_t>(12).put<std::int16_t>(80).put<std::int32_t>(-353632621);
    gps.put<std::int32_t>(1491652374).put<std::int32_t>(58450).put<float>(3.5f).put<float>(90.0f);
    gps.put<float>(0.0f).put<float>(0.0f).put<std::uint8_t>(1);
    w.message(kGps, gps);
    Bytes bat;
    bat.put<std::uint64_t>(t).put<std::uint8_t>(0).put<float>(16.0f).put<float>(16.1f).put<float>(7.5f);
    bat.put<float>(100.0f).put<float>(5.0f).put<std::int16_t>(2500).put<float>(0.01f).put<std::uint8_t>(80);
    w.message(kBat, bat);
  }
  return w.bytes();
}

}  // namespace magcal::test
