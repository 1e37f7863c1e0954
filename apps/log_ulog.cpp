// magcal CLI: the PX4 ULog reader (log_reader.hpp says which messages and topics).
#include "log_reader.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <optional>
#include <unordered_map>

namespace magcal_cli {
namespace {

constexpr unsigned char kMagic[7] = {'U', 'L', 'o', 'g', 0x01, 0x12, 0x35};
constexpr unsigned char kSync[8] = {0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12};
constexpr double kRelativeInvalid = 2147483647.0;  // sensor_combined's *_timestamp_relative: no sample

template <typename T>
T load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

enum class Basic : std::uint8_t { I8, U8, I16, U16, I32, U32, I64, U64, F32, F64, Bool, Char, None };

Basic basic_type(std::string_view t, int& size) {
  struct Row {
    std::string_view name;
    Basic b;
    int size;
  };
  static constexpr Row rows[] = {{"int8_t", Basic::I8, 1},   {"uint8_t", Basic::U8, 1},
                                 {"int16_t", Basic::I16, 2}, {"uint16_t", Basic::U16, 2},
                                 {"int32_t", Basic::I32, 4}, {"uint32_t", Basic::U32, 4},
                                 {"int64_t", Basic::I64, 8}, {"uint64_t", Basic::U64, 8},
                                 {"float", Basic::F32, 4},   {"double", Basic::F64, 8},
                                 {"bool", Basic::Bool, 1},   {"char", Basic::Char, 1}};
  for (const Row& r : rows)
    if (r.name == t) {
      size = r.size;
      return r.b;
    }
  size = 0;
  return Basic::None;
}

int basic_size(Basic b) {
  switch (b) {
    case Basic::I16: case Basic::U16: return 2;
    case Basic::I32: case Basic::U32: case Basic::F32: return 4;
    case Basic::I64: case Basic::U64: case Basic::F64: return 8;
    default: return 1;
  }
}

double value_at(const char* p, Basic b) {
  switch (b) {
    case Basic::I8: return load<std::int8_t>(p);
    case Basic::U8: return load<std::uint8_t>(p);
    case Basic::I16: return load<std::int16_t>(p);
    case Basic::U16: return load<std::uint16_t>(p);
    case Basic::I32: return load<std::int32_t>(p);
    case Basic::U32: return load<std::uint32_t>(p);
    case Basic::I64: return static_cast<double>(load<std::int64_t>(p));
    case Basic::U64: return static_cast<double>(load<std::uint64_t>(p));
    case Basic::F32: return load<float>(p);
    case Basic::F64: return load<double>(p);
    case Basic::Bool:
    case Basic::Char: return load<std::uint8_t>(p);
    case Basic::None: break;
  }
  return std::numeric_limits<double>::quiet_NaN();
}

/// `v` as an integer of type T, 0 when it is not finite or out of T's range (a damaged field).
template <typename T>
T small_int(double v) {
  return v >= static_cast<double>(std::numeric_limits<T>::min()) && v <= static_cast<double>(std::numeric_limits<T>::max())
             ? static_cast<T>(v)
             : T(0);
}

/// A field of a flattened format ("q[2]", "x", "nested.field"): its offset and type.
struct Field {
  int offset = -1;
  Basic type = Basic::None;
  bool ok() const { return offset >= 0; }
  int end() const { return offset + basic_size(type); }
};

/// A format ('F' message) as written, and flattened on first use.
struct Format {
  struct Item {
    std::string type, name;
    int count = 1;
    bool array = false;
  };
  std::vector<Item> items;
  bool resolved = false, bad = false;
  int size = 0;
  std::unordered_map<std::string, Field> flat;
};

/// Parses "name:type field;type[n] field;..." into `name` and `f`; false when malformed.
bool parse_format(std::string_view text, std::string& name, Format& f) {
  const auto colon = text.find(':');
  if (colon == std::string_view::npos || colon == 0) return false;
  name = std::string(text.substr(0, colon));
  text.remove_prefix(colon + 1);
  while (!text.empty()) {
    const auto semi = text.find(';');
    std::string_view item = text.substr(0, semi);
    text.remove_prefix(semi == std::string_view::npos ? text.size() : semi + 1);
    if (item.empty()) continue;
    const auto space = item.find(' ');
    if (space == std::string_view::npos) return false;
    Format::Item it;
    std::string_view type = item.substr(0, space);
    it.name = std::string(item.substr(space + 1));
    const auto bracket = type.find('[');
    if (bracket != std::string_view::npos) {
      if (type.back() != ']') return false;
      int n = 0;
      for (char c : type.substr(bracket + 1, type.size() - bracket - 2)) {
        if (c < '0' || c > '9' || n > 100000) return false;
        n = 10 * n + (c - '0');
      }
      it.count = n;
      it.array = true;
      type = type.substr(0, bracket);
    }
    it.type = std::string(type);
    f.items.push_back(std::move(it));
  }
  return true;
}

class Formats {
 public:
  std::unordered_map<std::string, Format> map;

  /// Flattens format `name` (nested formats first); false when a type is unknown or nests itself.
  bool resolve(const std::string& name, int depth = 0) {
    auto it = map.find(name);
    if (it == map.end() || depth > 8) return false;
    Format& f = it->second;
    if (f.resolved) return !f.bad;
    f.resolved = f.bad = true;  // until done: a format that contains itself fails
    int offset = 0;
    for (const auto& item : f.items) {
      const bool padding = item.name.rfind("_padding", 0) == 0;
      int size = 0;
      const Basic b = basic_type(item.type, size);
      if (b != Basic::None) {
        for (int i = 0; i < item.count && !padding; ++i)
          f.flat[item.array ? item.name + "[" + std::to_string(i) + "]" : item.name] = Field{offset + i * size, b};
        offset += size * item.count;
      } else {
        if (!resolve(item.type, depth + 1)) return false;
        const Format& sub = map[item.type];
        for (int i = 0; i < item.count; ++i) {
          const std::string prefix = item.array ? item.name + "[" + std::to_string(i) + "]." : item.name + ".";
          for (const auto& kv : sub.flat) f.flat[prefix + kv.first] = Field{offset + kv.second.offset, kv.second.type};
          offset += sub.size;
        }
      }
      if (offset > (1 << 20)) return false;
    }
    f.size = offset;
    f.bad = false;
    return true;
  }
};

enum class Topic { Other, Mag, Combined, Attitude, Gps, SensorGps, Battery };

/// A subscription ('A'): the topic, its instance and the fields read from its data.
struct Sub {
  Topic topic = Topic::Other;
  bool active = false;
  int multi_id = 0;
  int need = 0;  ///< the bytes a 'D' payload needs (after its msg_id) for the fields read
  Field ts, f[4], dev, rel, fix, utc;
  Field acc[3], gyr[3];  ///< sensor_combined's IMU (read when asked)
  bool imu = false;      ///< acc and gyr are read from this subscription
  bool gps_double = false;
  int series = -1;  ///< index into the reader's magnetometer series
  std::vector<std::pair<Field, std::size_t>> watched;  ///< fields for --when, index into the watch list
};

Field field(const Format& f, const std::string& name) {
  const auto it = f.flat.find(name);
  return it == f.flat.end() ? Field{} : it->second;
}

class UlogReader {
 public:
  UlogReader(const char* data, std::size_t size, LogData& out, const std::vector<FieldRef>& watch, bool imu)
      : d_(data), n_(size), out_(out), watch_(watch), current_(watch.size(), std::numeric_limits<double>::quiet_NaN()),
        imu_(imu) {}

  bool run(std::string& error) {
    if (n_ < 16 || std::memcmp(d_, kMagic, sizeof kMagic) != 0) {
      error = n_ == 0 ? "the file is empty (a ULog starts with the bytes 'ULog' 01 12 35)"
                      : "not a ULog (a ULog starts with the bytes 'ULog' 01 12 35)";
      return false;
    }
    if (static_cast<unsigned char>(d_[7]) > 1)
      out_.warnings.push_back("ULog file version " + std::to_string(static_cast<unsigned char>(d_[7])) +
                              " (this reader follows version 1)");
    std::size_t pos = 16;
    while (pos < n_) {
      if (n_ - pos < 3) {
        out_.truncated = true;
        break;
      }
      const std::size_t size = load<std::uint16_t>(d_ + pos);
      const char type = d_[pos + 2];
      if (!known_type(type)) {
        if (!resync(pos)) break;
        continue;
      }
      if (n_ - pos - 3 < size) {
        out_.truncated = true;
        break;
      }
      const char* p = d_ + pos + 3;
      bool ok = true;
      switch (type) {
        case 'B': ok = flags(p, size, error); if (!error.empty()) return false; break;
        case 'F': ok = format(p, size); break;
        case 'P': ok = parameter(p, size); break;
        case 'A': ok = subscribe(p, size); break;
        case 'R': if (size >= 2) subs_at(load<std::uint16_t>(p)).active = false; else ok = false; break;
        case 'D': ok = data(p, size); break;
        case 'S': ok = size >= 8 && std::memcmp(p, kSync, 8) == 0; break;
        case 'O': if (size >= 2) dropout_ms_ += load<std::uint16_t>(p); break;
        default: break;  // 'I', 'M', 'Q', 'L', 'C': not needed
      }
      if (!ok) {
        // A message whose contents do not fit its type: its size cannot be trusted either.
        if (!resync(pos)) break;
        continue;
      }
      ++out_.messages;
      pos += 3 + size;
    }
    finish();
    return true;
  }

 private:
  static bool known_type(char t) {
    return std::strchr("BFIMPQARDLCSO", t) != nullptr && t != '\0';
  }

  Sub& subs_at(std::size_t id) {
    if (subs_.size() <= id) subs_.resize(id + 1);
    return subs_[id];
  }

  /// Skips a damaged message: on to just past the next sync magic, or to the end.
  bool resync(std::size_t& pos) {
    ++out_.damaged;
    const char* from = d_ + pos + 1;
    const char* const end = d_ + n_;
    const char* hit = std::search(from, end, reinterpret_cast<const char*>(kSync),
                                  reinterpret_cast<const char*>(kSync) + sizeof kSync);
    if (hit == end) {
      out_.damaged_bytes += static_cast<std::int64_t>(n_ - pos);
      pos = n_;
      return false;
    }
    const std::size_t next = static_cast<std::size_t>(hit - d_) + sizeof kSync;
    out_.damaged_bytes += static_cast<std::int64_t>(next - pos);
    pos = next;
    return true;
  }

  bool flags(const char* p, std::size_t size, std::string& error) {
    if (size < 40) return false;
    bool unknown = (static_cast<unsigned char>(p[8]) & ~1u) != 0;
    for (int i = 9; i < 16; ++i) unknown = unknown || p[i] != 0;
    if (unknown) {
      error = "the ULog sets incompatible flag bits this reader does not know (a newer format)";
      return false;
    }
    if ((p[8] & 1) != 0 && load<std::uint64_t>(p + 16) != 0)
      out_.warnings.push_back("the ULog has appended data (read in file order)");
    return true;
  }

  bool format(const char* p, std::size_t size) {
    std::string name;
    Format f;
    if (!parse_format(std::string_view(p, size), name, f)) return false;
    formats_.map[name] = std::move(f);
    return true;
  }

  bool parameter(const char* p, std::size_t size) {
    if (size < 1) return false;
    const std::size_t key_len = static_cast<unsigned char>(p[0]);
    if (key_len + 1 > size) return false;
    const std::string_view key(p + 1, key_len);
    const auto space = key.find(' ');
    if (space == std::string_view::npos) return false;
    int bytes = 0;
    const Basic b = basic_type(key.substr(0, space), bytes);
    if (b == Basic::None || size - 1 - key_len < static_cast<std::size_t>(bytes)) return true;  // a string or array
    out_.params[std::string(key.substr(space + 1))] = value_at(p + 1 + key_len, b);
    return true;
  }

  bool subscribe(const char* p, std::size_t size) {
    if (size < 4) return false;
    const int multi_id = static_cast<unsigned char>(p[0]);
    const std::uint16_t id = load<std::uint16_t>(p + 1);
    const std::string name(p + 3, size - 3);
    Sub s;
    s.active = true;
    s.multi_id = multi_id;
    s.topic = name == "sensor_mag"             ? Topic::Mag
              : name == "sensor_combined"      ? Topic::Combined
              : name == "vehicle_attitude"     ? Topic::Attitude
              : name == "vehicle_gps_position" ? Topic::Gps
              : name == "sensor_gps"           ? Topic::SensorGps
              : name == "battery_status"       ? Topic::Battery
                                               : Topic::Other;
    if (s.topic != Topic::Other && !formats_.resolve(name)) {
      out_.warnings.push_back("topic " + name + ": its format is missing or malformed; not read");
      s.topic = Topic::Other;
    }
    if (s.topic != Topic::Other) {
      const Format& f = formats_.map[name];
      s.ts = field(f, "timestamp");
      const char* names[4] = {nullptr, nullptr, nullptr, nullptr};
      switch (s.topic) {
        case Topic::Mag:
          names[0] = "x", names[1] = "y", names[2] = "z";
          s.dev = field(f, "device_id");
          break;
        case Topic::Combined:
          names[0] = "magnetometer_ga[0]", names[1] = "magnetometer_ga[1]", names[2] = "magnetometer_ga[2]";
          s.rel = field(f, "magnetometer_timestamp_relative");
          break;
        case Topic::Attitude: names[0] = "q[0]", names[1] = "q[1]", names[2] = "q[2]", names[3] = "q[3]"; break;
        case Topic::Gps:
        case Topic::SensorGps:
          s.gps_double = field(f, "latitude_deg").ok();
          if (s.gps_double) names[0] = "latitude_deg", names[1] = "longitude_deg", names[2] = "altitude_msl_m";
          else names[0] = "lat", names[1] = "lon", names[2] = "alt";
          s.fix = field(f, "fix_type");
          s.utc = field(f, "time_utc_usec");
          break;
        case Topic::Battery: names[0] = "current_a"; break;
        case Topic::Other: break;
      }
      bool complete = s.ts.ok();
      int need = s.ts.ok() ? s.ts.end() : 0;
      for (int i = 0; i < 4; ++i) {
        if (!names[i]) continue;
        s.f[i] = field(f, names[i]);
        complete = complete && s.f[i].ok();
        if (s.f[i].ok()) need = std::max(need, s.f[i].end());
      }
      for (const Field* o : {&s.dev, &s.rel, &s.fix, &s.utc})
        if (o->ok()) need = std::max(need, o->end());
      if (s.topic == Topic::Combined && imu_ && multi_id == 0 && s.ts.ok()) {
        static const char* const acc[3] = {"accelerometer_m_s2[0]", "accelerometer_m_s2[1]", "accelerometer_m_s2[2]"};
        static const char* const gyr[3] = {"gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"};
        s.imu = true;
        for (int i = 0; i < 3; ++i) {
          s.acc[i] = field(f, acc[i]);
          s.gyr[i] = field(f, gyr[i]);
          s.imu = s.imu && s.acc[i].ok() && s.gyr[i].ok();
        }
        if (s.imu) {
          for (int i = 0; i < 3; ++i) need = std::max({need, s.acc[i].end(), s.gyr[i].end()});
          out_.imu_source = name;
        }
      }
      s.need = need;
      if (!complete) {
        // sensor_combined without magnetometer_ga: a log that has sensor_mag instead.
        if (s.topic != Topic::Combined)
          out_.warnings.push_back("topic " + name + " lacks the fields read from it; not read");
        if (!s.imu) s.topic = Topic::Other;
      }
      if (complete && (s.topic == Topic::Mag || (s.topic == Topic::Combined && multi_id == 0))) {
        const std::string source = s.topic == Topic::Mag ? "sensor_mag[" + std::to_string(multi_id) + "]"
                                                         : std::string("sensor_combined.magnetometer_ga");
        s.series = -1;
        for (std::size_t i = 0; i < out_.mags.size(); ++i)  // subscribed again after an 'R'
          if (out_.mags[i].source == source) s.series = static_cast<int>(i);
        if (s.series < 0) {
          s.series = static_cast<int>(out_.mags.size());
          MagSeries m;
          m.instance = s.topic == Topic::Mag ? multi_id : 0;
          m.source = source;
          m.unit = "G";
          out_.mags.push_back(std::move(m));
          combined_.push_back(s.topic == Topic::Combined);
          last_t_.push_back(-1);
        }
      } else if (s.topic == Topic::Combined && !s.imu) {
        s.topic = Topic::Other;
      }
    }
    watch(name, s);
    subs_at(id) = s;
    return true;
  }

  /// The watched fields (--when) of topic `name` in subscription `s`.
  void watch(const std::string& name, Sub& s) {
    for (std::size_t w = 0; w < watch_.size(); ++w) {
      if (watch_[w].message != name || !formats_.resolve(name)) continue;
      const Format* f = &formats_.map[name];
      FieldFound& found = out_.found[w];
      if (!found.message) {
        for (const auto& kv : f->flat) found.fields.push_back(kv.first);
        std::sort(found.fields.begin(), found.fields.end());
      }
      found.message = true;
      const Field x = field(*f, watch_[w].field);
      if (!x.ok()) continue;
      found.field = true;
      if (watch_[w].instance >= 0 && watch_[w].instance != s.multi_id) continue;
      s.watched.emplace_back(x, w);
      s.need = std::max(s.need, x.end());
    }
  }

  bool data(const char* p, std::size_t size) {
    if (size < 2) return false;
    const std::uint16_t id = load<std::uint16_t>(p);
    if (id >= subs_.size() || !subs_[id].active) {
      ++unsubscribed_;
      return true;
    }
    const Sub& s = subs_[id];
    if (s.topic == Topic::Other && s.watched.empty()) return true;
    const char* q = p + 2;
    if (size - 2 < static_cast<std::size_t>(s.need)) {
      ++short_;
      return true;
    }
    for (const auto& [f, w] : s.watched) current_[w] = value_at(q + f.offset, f.type);
    if (s.topic == Topic::Other) return true;
    const double t_us = value_at(q + s.ts.offset, s.ts.type);
    const auto v = [&](int i) { return value_at(q + s.f[i].offset, s.f[i].type); };
    switch (s.topic) {
      case Topic::Mag:
      case Topic::Combined: {
        if (s.imu) {
          out_.imu_t.push_back(t_us * 1e-6);
          for (int i = 0; i < 3; ++i) out_.imu_accel.push_back(value_at(q + s.acc[i].offset, s.acc[i].type));
          for (int i = 0; i < 3; ++i) out_.imu_gyro.push_back(value_at(q + s.gyr[i].offset, s.gyr[i].type));
        }
        if (s.series < 0) break;  // sensor_combined read for its IMU alone
        MagSeries& m = out_.mags[static_cast<std::size_t>(s.series)];
        double t = t_us;
        if (s.topic == Topic::Combined) {
          if (s.rel.ok()) {
            const double rel = value_at(q + s.rel.offset, s.rel.type);
            if (rel == kRelativeInvalid) return true;
            t += rel;
          }
          // sensor_combined repeats the last magnetometer reading until a new one arrives.
          double& last = last_t_[static_cast<std::size_t>(s.series)];
          if (t == last) return true;
          last = t;
        }
        m.t.push_back(t * 1e-6);
        m.xyz.push_back(v(0));
        m.xyz.push_back(v(1));
        m.xyz.push_back(v(2));
        m.watched.insert(m.watched.end(), current_.begin(), current_.end());
        if (s.dev.ok() && m.device_id == 0)
          m.device_id = small_int<std::uint32_t>(value_at(q + s.dev.offset, s.dev.type));
        break;
      }
      case Topic::Attitude:
        ++out_.attitude;
        out_.attitude_t.push_back(t_us * 1e-6);
        for (int i = 0; i < 4; ++i) out_.attitude_q.push_back(v(i));
        break;
      case Topic::Gps:
      case Topic::SensorGps: {
        if (s.multi_id != 0) break;
        GpsFix g;
        g.t = t_us * 1e-6;
        g.latitude = s.gps_double ? v(0) : v(0) * 1e-7;
        g.longitude = s.gps_double ? v(1) : v(1) * 1e-7;
        g.altitude = s.gps_double ? v(2) : v(2) * 1e-3;
        g.fix = s.fix.ok() ? small_int<int>(value_at(q + s.fix.offset, s.fix.type)) : 0;
        g.utc = s.utc.ok() ? value_at(q + s.utc.offset, s.utc.type) * 1e-6 : 0;
        (s.topic == Topic::Gps ? gps_ : sensor_gps_).push_back(g);
        break;
      }
      case Topic::Battery:
        if (s.multi_id != 0) break;
        ++out_.battery;
        out_.battery_t.push_back(t_us * 1e-6);
        out_.battery_current.push_back(v(0));
        break;
      case Topic::Other: break;
    }
    return true;
  }

  void finish() {
    // sensor_combined's magnetometer only for a log without sensor_mag.
    bool have_mag = false;
    for (std::size_t i = 0; i < out_.mags.size(); ++i) have_mag = have_mag || (!combined_[i] && !out_.mags[i].t.empty());
    std::vector<MagSeries> kept;
    for (std::size_t i = 0; i < out_.mags.size(); ++i)
      if (!(combined_[i] && have_mag)) kept.push_back(std::move(out_.mags[i]));
    out_.mags = std::move(kept);
    std::sort(out_.mags.begin(), out_.mags.end(),
              [](const MagSeries& a, const MagSeries& b) { return a.instance < b.instance; });
    out_.gps = !gps_.empty() ? std::move(gps_) : std::move(sensor_gps_);
    if (unsubscribed_ > 0)
      out_.warnings.push_back(std::to_string(unsubscribed_) + " data message(s) of no subscribed topic");
    if (short_ > 0) {
      out_.damaged += short_;
      out_.warnings.push_back(std::to_string(short_) + " data message(s) shorter than their format");
    }
    if (dropout_ms_ > 0)
      out_.warnings.push_back("the logger dropped data for " + std::to_string(dropout_ms_) + " ms in all");
  }

  const char* d_;
  std::size_t n_;
  LogData& out_;
  const std::vector<FieldRef>& watch_;
  std::vector<double> current_;  ///< the watched fields' last values
  Formats formats_;
  std::vector<Sub> subs_;
  std::vector<bool> combined_;
  std::vector<double> last_t_;
  std::vector<GpsFix> gps_, sensor_gps_;
  std::int64_t unsubscribed_ = 0, short_ = 0, dropout_ms_ = 0;
  bool imu_ = false;
};

}  // namespace

bool read_ulog(const char* data, std::size_t size, LogData& out, std::string& error,
               const std::vector<FieldRef>& watch, bool imu) {
  out = LogData{};
  out.format = LogFormat::ULog;
  out.found.resize(watch.size());
  error.clear();
  return UlogReader(data, size, out, watch, imu).run(error);
}

}  // namespace magcal_cli
