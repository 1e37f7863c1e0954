// magcal CLI: the ArduPilot DataFlash readers, binary and text (log_reader.hpp says which
// messages), and the undoing of the vehicle's compass calibration.
//
// ArduPilot logs MAG after AP_Compass_Backend::correct_field() (libraries/AP_Compass/
// AP_Compass_Backend.cpp): with r the reading rotated into the body frame, o the offsets
// (COMPASS_OFS*, logged in the message as OfsX..Z), s the scale factor (COMPASS_SCALE*, used only
// inside [1/1.5, 1.5], else 1: Compass::have_scale_factor()), M the symmetric matrix of
// COMPASS_DIA* (diagonal; all zero: the identity) and COMPASS_ODI* (off-diagonal) and c the motor
// term (MOX..Z; MOfsX..Z in older messages), the logged field is m = M (s (r + o)) + c. The
// readers return r = M^-1 (m - c) / s - o, the parameters taken as the PARM messages before each
// MAG set them (as python/pymagcal/readers.py does): the raw field in the body frame, in mG.
#include "log_reader.hpp"

#include <Eigen/Core>
#include <Eigen/LU>

#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <optional>

namespace magcal_cli {
namespace {

constexpr unsigned char kHead1 = 0xA3, kHead2 = 0x95;
constexpr int kFmtType = 128, kFmtLength = 89;
constexpr double kMaxScale = 1.5;  // AP_Compass.h COMPASS_MAX_SCALE_FACTOR; the minimum is 1/1.5
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

template <typename T>
T load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

/// Bytes of a DataFlash format character (LogStructure.h), 0 for an unknown one.
int char_size(char c) {
  switch (c) {
    case 'b': case 'B': case 'M': return 1;
    case 'h': case 'H': case 'c': case 'C': return 2;
    case 'i': case 'I': case 'f': case 'e': case 'E': case 'L': case 'n': return 4;
    case 'd': case 'q': case 'Q': return 8;
    case 'N': return 16;
    case 'Z': case 'a': return 64;
    default: return 0;
  }
}

/// A field's value in the units the log means: c, C, e, E hundredths; L 1e-7 degrees.
double char_value(const char* p, char c) {
  switch (c) {
    case 'b': return load<std::int8_t>(p);
    case 'B': case 'M': return load<std::uint8_t>(p);
    case 'h': return load<std::int16_t>(p);
    case 'H': return load<std::uint16_t>(p);
    case 'c': return load<std::int16_t>(p) * 0.01;
    case 'C': return load<std::uint16_t>(p) * 0.01;
    case 'i': return load<std::int32_t>(p);
    case 'I': return load<std::uint32_t>(p);
    case 'e': return load<std::int32_t>(p) * 0.01;
    case 'E': return load<std::uint32_t>(p) * 0.01;
    case 'L': return load<std::int32_t>(p) * 1e-7;
    case 'f': return load<float>(p);
    case 'd': return load<double>(p);
    case 'q': return static_cast<double>(load<std::int64_t>(p));
    case 'Q': return static_cast<double>(load<std::uint64_t>(p));
    default: return kNaN;
  }
}

/// `v` as an int, `fallback` when it is not finite or outside [-2^31, 2^31) (a damaged field).
int small_int(double v, int fallback) {
  return v >= -2147483648.0 && v < 2147483648.0 ? static_cast<int>(v) : fallback;
}

enum class Role { Other, Mag, Att, Gps, Bat, Parm, Imu };

/// What a message type is read for, and the columns read from it (-1: absent).
struct Layout {
  Role role = Role::Other;
  int instance = 0;  ///< MAG2 -> 1, MAG3 -> 2; else from the column `inst`
  int time = -1;
  double time_scale = 1e-6;  ///< TimeUS; TimeMS 1e-3
  int inst = -1, v[3] = {-1, -1, -1}, ofs[3] = {-1, -1, -1}, mot[3] = {-1, -1, -1};
  int gyr[3] = {-1, -1, -1};  ///< IMU: GyrX..Z (v: AccX..Z)
  int status = -1, week = -1, tow = -1, name = -1, value = -1;
  /// Watched fields (--when) in this message: column, index into the watch list, the instance
  /// wanted (-1 any), and the message's instance column (-1 none).
  struct Watched {
    int column, watch, instance;
  };
  std::vector<Watched> watched;
  int watch_inst = -1;
};

int find_column(const std::vector<std::string>& labels, std::initializer_list<const char*> names) {
  for (const char* n : names)
    for (std::size_t i = 0; i < labels.size(); ++i)
      if (labels[i] == n) return static_cast<int>(i);
  return -1;
}

/// The layout of message `name` with columns `labels`; the watched fields found are noted in
/// `found` (one per `watch`); `imu`: IMU messages read too.
Layout layout_of(const std::string& name, const std::vector<std::string>& labels,
                 const std::vector<FieldRef>& watch, std::vector<FieldFound>& found, bool imu) {
  Layout l;
  for (std::size_t w = 0; w < watch.size(); ++w) {
    if (watch[w].message != name) continue;
    FieldFound& f = found[w];
    f.message = true;
    f.fields = labels;
    const int column = find_column(labels, {watch[w].field.c_str()});
    const int inst = find_column(labels, {"I", "Instance"});
    // A field of an instance needs the message's instance column.
    if (column < 0 || (watch[w].instance >= 0 && inst < 0)) continue;
    f.field = true;
    l.watch_inst = inst;
    l.watched.push_back({column, static_cast<int>(w), watch[w].instance});
  }
  l.time = find_column(labels, {"TimeUS"});
  if (l.time < 0) {
    l.time = find_column(labels, {"TimeMS"});
    l.time_scale = 1e-3;
  }
  if (name == "MAG" || name == "MAG2" || name == "MAG3") {
    l.role = Role::Mag;
    l.instance = name == "MAG2" ? 1 : name == "MAG3" ? 2 : 0;
    if (name == "MAG") l.inst = find_column(labels, {"I", "Instance"});
    const char* axes[3][3] = {{"MagX", "OfsX", "MOX"}, {"MagY", "OfsY", "MOY"}, {"MagZ", "OfsZ", "MOZ"}};
    const char* old_mot[3] = {"MOfsX", "MOfsY", "MOfsZ"};
    for (int a = 0; a < 3; ++a) {
      l.v[a] = find_column(labels, {axes[a][0]});
      l.ofs[a] = find_column(labels, {axes[a][1]});
      l.mot[a] = find_column(labels, {axes[a][2], old_mot[a]});
    }
    if (l.v[0] < 0 || l.v[1] < 0 || l.v[2] < 0) l.role = Role::Other;
  } else if (name == "ATT") {
    l.role = Role::Att;
    l.v[0] = find_column(labels, {"Roll"});
    l.v[1] = find_column(labels, {"Pitch"});
    l.v[2] = find_column(labels, {"Yaw"});
  } else if (name == "GPS") {
    l.role = Role::Gps;
    l.inst = find_column(labels, {"I", "Instance"});
    l.status = find_column(labels, {"Status"});
    l.week = find_column(labels, {"GWk", "Week"});
    l.tow = find_column(labels, {"GMS"});
    if (l.tow < 0 && l.week >= 0 && l.time_scale == 1e-3) {  // 3.1: TimeMS is the GPS time of week
      l.tow = l.time;
      l.time = -1;
    }
    l.v[0] = find_column(labels, {"Lat"});
    l.v[1] = find_column(labels, {"Lng"});
    l.v[2] = find_column(labels, {"Alt"});
    if (l.v[0] < 0 || l.v[1] < 0 || l.status < 0) l.role = Role::Other;
  } else if (name == "BAT" || name == "CURR") {
    l.role = Role::Bat;
    l.inst = find_column(labels, {"Instance", "Inst", "I"});
    l.v[0] = find_column(labels, {"Curr"});
    if (l.v[0] < 0) l.role = Role::Other;
  } else if (name == "IMU" && imu) {
    // The first IMU: IMU with its instance column I 0 (or without one: older firmware logged
    // IMU, IMU2, IMU3).
    l.role = Role::Imu;
    l.inst = find_column(labels, {"I", "Instance"});
    const char* acc[3] = {"AccX", "AccY", "AccZ"};
    const char* gyr[3] = {"GyrX", "GyrY", "GyrZ"};
    for (int a = 0; a < 3; ++a) {
      l.v[a] = find_column(labels, {acc[a]});
      l.gyr[a] = find_column(labels, {gyr[a]});
      if (l.v[a] < 0 || l.gyr[a] < 0) l.role = Role::Other;
    }
    if (l.time < 0) l.role = Role::Other;
  } else if (name == "PARM") {
    l.role = Role::Parm;
    l.name = find_column(labels, {"Name"});
    l.value = find_column(labels, {"Value"});
    if (l.name < 0 || l.value < 0) l.role = Role::Other;
  }
  return l;
}

/// Receives the decoded messages of either reader and fills LogData, undoing the calibration.
class Sink {
 public:
  Sink(LogData& out, std::size_t watched) : out_(out), current_(watched, kNaN) {}

  void parm(const std::string& name, double value) {
    out_.params[name] = value;
    if (name.rfind("COMPASS_", 0) == 0)
      for (auto& c : cal_) c.dirty = true;
  }

  void mag(int instance, double t, const double m[3], const double ofs[3], const double mot[3]) {
    if (instance < 0 || instance > 255) return;
    MagSeries& s = series(instance);
    if (cal_.size() <= static_cast<std::size_t>(instance)) cal_.resize(static_cast<std::size_t>(instance) + 1);
    Calib& c = cal_[static_cast<std::size_t>(instance)];
    if (c.dirty) update(c, instance);
    const Eigen::Vector3d field(m[0], m[1], m[2]), o(ofs[0], ofs[1], ofs[2]), mo(mot[0], mot[1], mot[2]);
    Eigen::Vector3d r = field;
    if (c.invertible) {
      r = c.inverse * (field - mo) / c.scale - o;
      const bool changed = !o.isZero(0) || !mo.isZero(0) || c.scale != 1.0 || !c.identity;
      s.undone += changed ? 1 : 0;
    } else {
      ++s.not_undone;
    }
    s.t.push_back(t);
    s.xyz.insert(s.xyz.end(), {r.x(), r.y(), r.z()});
    s.watched.insert(s.watched.end(), current_.begin(), current_.end());
  }

  void gps(double t, int status, double lat, double lon, double alt, double week, double tow_ms) {
    GpsFix g;
    g.t = t;
    g.fix = status;
    g.latitude = lat;
    g.longitude = lon;
    g.altitude = alt;
    // GPS time (from 1980-01-06) to UTC, less the 18 leap seconds of 2017 onwards.
    if (week > 0 && std::isfinite(week) && std::isfinite(tow_ms))
      g.utc = 315964800.0 + week * 604800.0 + tow_ms * 1e-3 - 18.0;
    out_.gps.push_back(g);
  }

  /// One message of type `name` with layout `l`: `col(c)` gives column c's value in the log's
  /// units, `str(c)` a text column (both readers call this).
  template <typename Col, typename Str>
  void message(const std::string& name, const Layout& l, const Col& col, const Str& str) {
    const double time = l.time >= 0 ? col(l.time) * l.time_scale : kNaN;
    for (const auto& w : l.watched)
      if (w.instance < 0 || col(l.watch_inst) == w.instance) current_[static_cast<std::size_t>(w.watch)] = col(w.column);
    switch (l.role) {
      case Role::Parm: parm(str(l.name), col(l.value)); break;
      case Role::Mag: {
        const int instance = l.inst >= 0 ? small_int(col(l.inst), -1) : l.instance;
        double m[3], o[3], mo[3];
        for (int a = 0; a < 3; ++a) {
          m[a] = col(l.v[a]);
          o[a] = l.ofs[a] >= 0 ? col(l.ofs[a]) : 0;
          mo[a] = l.mot[a] >= 0 ? col(l.mot[a]) : 0;
        }
        const std::size_t before = out_.mags.size();
        mag(instance, time, m, o, mo);
        if (out_.mags.size() != before) out_.mags.back().source = l.inst >= 0 ? name + "[" + std::to_string(instance) + "]" : name;
        break;
      }
      case Role::Att:
        ++out_.attitude;
        out_.attitude_t.push_back(time);
        out_.attitude_q.insert(out_.attitude_q.end(), {col(l.v[0]), col(l.v[1]), col(l.v[2]), 0.0});
        break;
      case Role::Gps:
        if (l.inst >= 0 && col(l.inst) != 0) break;
        gps(time, small_int(col(l.status), 0), col(l.v[0]), col(l.v[1]), col(l.v[2]), col(l.week), col(l.tow));
        break;
      case Role::Imu:
        if (l.inst >= 0 && col(l.inst) != 0) break;
        if (out_.imu_source.empty()) out_.imu_source = l.inst >= 0 ? name + "[0]" : name;
        out_.imu_t.push_back(time);
        for (int a = 0; a < 3; ++a) out_.imu_accel.push_back(col(l.v[a]));
        for (int a = 0; a < 3; ++a) out_.imu_gyro.push_back(col(l.gyr[a]));
        break;
      case Role::Bat:
        if (l.inst >= 0 && col(l.inst) != 0) break;
        ++out_.battery;
        out_.battery_t.push_back(time);
        out_.battery_current.push_back(col(l.v[0]));
        break;
      case Role::Other: break;
    }
  }

  void finish() {
    for (const auto& s : out_.mags)
      if (s.not_undone > 0)
        out_.warnings.push_back(s.source + ": " + std::to_string(s.not_undone) +
                                " reading(s) left as logged: the COMPASS_DIA/ODI matrix is singular");
  }

 private:
  struct Calib {
    bool dirty = true, invertible = true, identity = true;
    double scale = 1;
    Eigen::Matrix3d inverse = Eigen::Matrix3d::Identity();
  };

  double param(const std::string& name) const {
    const auto it = out_.params.find(name);
    return it == out_.params.end() ? 0.0 : it->second;
  }

  void update(Calib& c, int instance) {
    const std::string n = instance == 0 ? "" : std::to_string(instance + 1);
    const double dia[3] = {param("COMPASS_DIA" + n + "_X"), param("COMPASS_DIA" + n + "_Y"),
                           param("COMPASS_DIA" + n + "_Z")};
    const double odi[3] = {param("COMPASS_ODI" + n + "_X"), param("COMPASS_ODI" + n + "_Y"),
                           param("COMPASS_ODI" + n + "_Z")};
    const double scale = param("COMPASS_SCALE" + n);
    Eigen::Matrix3d m;
    const bool unset = dia[0] == 0 && dia[1] == 0 && dia[2] == 0;
    m << (unset ? 1 : dia[0]), odi[0], odi[1], odi[0], (unset ? 1 : dia[1]), odi[2], odi[1], odi[2],
        (unset ? 1 : dia[2]);
    c.scale = scale >= 1.0 / kMaxScale && scale <= kMaxScale ? scale : 1.0;
    const Eigen::FullPivLU<Eigen::Matrix3d> lu(m);
    c.invertible = m.allFinite() && lu.isInvertible();
    if (c.invertible) c.inverse = lu.inverse();
    c.identity = m == Eigen::Matrix3d::Identity();
    c.dirty = false;
  }

  MagSeries& series(int instance) {
    for (auto& s : out_.mags)
      if (s.instance == instance) return s;
    MagSeries s;
    s.instance = instance;
    s.unit = "mG";
    out_.mags.push_back(std::move(s));
    return out_.mags.back();
  }

  LogData& out_;
  std::vector<Calib> cal_;
  std::vector<double> current_;  ///< the watched fields' last values
};

// ---- binary -------------------------------------------------------------------------------------

struct BinType {
  bool defined = false, decodable = false;
  int length = 0;  ///< bytes of the message, with its 3-byte header
  std::string name, format;
  std::vector<int> offsets;  ///< of each column in the payload
  Layout layout;
};

class BinReader {
 public:
  BinReader(const char* data, std::size_t size, LogData& out, const std::vector<FieldRef>& watch, bool imu)
      : d_(data), n_(size), out_(out), sink_(out, watch.size()), watch_(watch), imu_(imu) {
    types_[kFmtType].defined = true;
    types_[kFmtType].length = kFmtLength;
  }

  bool run(std::string& error) {
    if (n_ < 3 || static_cast<unsigned char>(d_[0]) != kHead1 || static_cast<unsigned char>(d_[1]) != kHead2) {
      error = n_ == 0 ? "the file is empty (a DataFlash log starts with the bytes A3 95)"
                      : "not a binary DataFlash log (it starts with the bytes A3 95)";
      return false;
    }
    std::size_t pos = 0;
    while (pos < n_) {
      if (n_ - pos < 3) {
        if (head_at(pos, n_ - pos)) out_.truncated = true;
        else skip_damage(pos);
        break;
      }
      const BinType& t = types_[static_cast<unsigned char>(d_[pos + 2])];
      if (!head_at(pos, 2) || !t.defined) {
        if (!skip_damage(pos)) break;
        continue;
      }
      if (n_ - pos < static_cast<std::size_t>(t.length)) {
        out_.truncated = true;
        break;
      }
      const char* p = d_ + pos + 3;
      if (static_cast<unsigned char>(d_[pos + 2]) == kFmtType) fmt(p);
      else if ((t.layout.role != Role::Other || !t.layout.watched.empty()) && t.decodable) message(t, p);
      ++out_.messages;
      pos += static_cast<std::size_t>(t.length);
    }
    sink_.finish();
    return true;
  }

 private:
  bool head_at(std::size_t pos, std::size_t avail) const {
    return static_cast<unsigned char>(d_[pos]) == kHead1 && (avail < 2 || static_cast<unsigned char>(d_[pos + 1]) == kHead2);
  }

  /// Skips bytes up to the next header of a defined type; false at the end of the file.
  bool skip_damage(std::size_t& pos) {
    ++out_.damaged;
    std::size_t q = pos + 1;
    for (; q + 2 < n_; ++q)
      if (static_cast<unsigned char>(d_[q]) == kHead1 && static_cast<unsigned char>(d_[q + 1]) == kHead2 &&
          types_[static_cast<unsigned char>(d_[q + 2])].defined)
        break;
    if (q + 2 >= n_) q = n_;
    out_.damaged_bytes += static_cast<std::int64_t>(q - pos);
    pos = q;
    return q < n_;
  }

  static std::string text(const char* p, std::size_t n) {
    std::size_t k = 0;
    while (k < n && p[k] != '\0') ++k;
    return std::string(p, k);
  }

  void fmt(const char* p) {
    const int type = static_cast<unsigned char>(p[0]);
    const int length = static_cast<unsigned char>(p[1]);
    if (type == kFmtType) return;  // FMT's own definition: fixed
    BinType t;
    t.name = text(p + 2, 4);
    t.format = text(p + 6, 16);
    std::vector<std::string> labels;
    const std::string columns = text(p + 22, 64);
    for (std::size_t b = 0; b <= columns.size();) {
      const auto e = std::min(columns.find(',', b), columns.size());
      labels.push_back(columns.substr(b, e - b));
      b = e + 1;
    }
    int offset = 0;
    t.decodable = labels.size() == t.format.size();
    for (char c : t.format) {
      const int s = char_size(c);
      t.decodable = t.decodable && s > 0;
      t.offsets.push_back(offset);
      offset += s;
    }
    t.decodable = t.decodable && offset + 3 == length;
    t.defined = length >= 3;
    t.length = length;
    t.layout = layout_of(t.name, labels, watch_, out_.found, imu_);
    if (!t.defined) {
      out_.warnings.push_back("FMT of type " + std::to_string(type) + " (" + t.name + ") has length " +
                              std::to_string(length) + "; its messages are treated as damage");
    } else if (!t.decodable && t.layout.role != Role::Other) {
      out_.warnings.push_back("FMT of " + t.name + " ('" + t.format + "', length " + std::to_string(length) +
                              ") cannot be decoded; its messages are skipped");
    }
    types_[static_cast<std::size_t>(type)] = std::move(t);
  }

  void message(const BinType& t, const char* p) {
    const auto col = [&](int c) {
      return c < 0 ? kNaN : char_value(p + t.offsets[static_cast<std::size_t>(c)], t.format[static_cast<std::size_t>(c)]);
    };
    const auto str = [&](int c) {
      return text(p + t.offsets[static_cast<std::size_t>(c)],
                  static_cast<std::size_t>(char_size(t.format[static_cast<std::size_t>(c)])));
    };
    sink_.message(t.name, t.layout, col, str);
  }

  const char* d_;
  std::size_t n_;
  LogData& out_;
  Sink sink_;
  const std::vector<FieldRef>& watch_;
  bool imu_;
  std::array<BinType, 256> types_;
};

// ---- text ---------------------------------------------------------------------------------------

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

double number(std::string_view s) {
  const std::string t(s);
  char* end = nullptr;
  const double v = std::strtod(t.c_str(), &end);
  return end && end != t.c_str() && *end == '\0' ? v : kNaN;
}

}  // namespace

bool read_dataflash(const char* data, std::size_t size, LogData& out, std::string& error,
                    const std::vector<FieldRef>& watch, bool imu) {
  out = LogData{};
  out.format = LogFormat::DataFlash;
  out.found.resize(watch.size());
  error.clear();
  return BinReader(data, size, out, watch, imu).run(error);
}

bool read_dataflash_text(const char* data, std::size_t size, LogData& out, std::string& error,
                         const std::vector<FieldRef>& watch, bool imu) {
  out = LogData{};
  out.format = LogFormat::DataFlashText;
  out.found.resize(watch.size());
  error.clear();
  Sink sink(out, watch.size());
  struct TextType {
    Layout layout;
    std::size_t columns = 0;
  };
  std::map<std::string, TextType> types;
  std::vector<std::string_view> cells;
  std::size_t pos = 0, line = 0;
  std::int64_t fmts = 0;
  while (pos < size) {
    const char* nl = static_cast<const char*>(std::memchr(data + pos, '\n', size - pos));
    const std::size_t end = nl ? static_cast<std::size_t>(nl - data) : size;
    const std::string_view text(data + pos, end - pos);
    pos = end + 1;
    ++line;
    cells.clear();
    for (std::size_t b = 0; b <= text.size();) {
      const auto e = std::min(text.find(',', b), text.size());
      cells.push_back(trim(text.substr(b, e - b)));
      b = e + 1;
    }
    if (cells.size() < 2) continue;  // the firmware's banner lines, blank lines
    const std::string name(cells[0]);
    if (name == "FMT") {
      if (cells.size() < 6) {
        ++out.damaged;
        continue;
      }
      TextType t;
      std::vector<std::string> labels;
      for (std::size_t i = 5; i < cells.size(); ++i) labels.emplace_back(cells[i]);
      t.layout = layout_of(std::string(cells[3]), labels, watch, out.found, imu);
      t.columns = labels.size();
      types[std::string(cells[3])] = std::move(t);
      ++fmts;
      ++out.messages;
      continue;
    }
    const auto it = types.find(name);
    if (it == types.end()) continue;
    const TextType& t = it->second;
    if (cells.size() - 1 != t.columns) {
      // A line cut short (the log's last, or one the firmware's writer lost).
      ++out.damaged;
      out.truncated = out.truncated || pos >= size;
      continue;
    }
    ++out.messages;
    const auto col = [&](int c) { return c < 0 ? kNaN : number(cells[static_cast<std::size_t>(c) + 1]); };
    const auto str = [&](int c) { return std::string(cells[static_cast<std::size_t>(c) + 1]); };
    sink.message(name, t.layout, col, str);
  }
  if (fmts == 0) {
    error = "not a text DataFlash log (no line 'FMT, ...' describes its messages)";
    return false;
  }
  sink.finish();
  return true;
}

}  // namespace magcal_cli
