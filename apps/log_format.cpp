// magcal CLI: which format a file is (log_reader.hpp), shared by the CLI's input
// (log_input.cpp) and pymagcal's readers (python/src/logs.cpp).
#include "log_reader.hpp"

namespace magcal_cli {
namespace {

bool starts(std::string_view s, std::string_view prefix) { return s.substr(0, prefix.size()) == prefix; }

/// A text line "FMT, 128, ..." (or "FMT,128") in `head`: a text DataFlash log.
bool has_text_fmt(std::string_view head) {
  for (std::size_t b = 0; b < head.size();) {
    auto e = head.find('\n', b);
    if (e == std::string_view::npos) e = head.size();
    std::string_view line = head.substr(b, e - b);
    while (!line.empty() && (line.front() == ' ' || line.front() == '\t')) line.remove_prefix(1);
    if (starts(line, "FMT,")) {
      line.remove_prefix(4);
      while (!line.empty() && line.front() == ' ') line.remove_prefix(1);
      if (starts(line, "128")) return true;
    }
    b = e + 1;
  }
  return false;
}

}  // namespace

bool has_suffix(std::string_view s, std::string_view suffix) {
  if (s.size() < suffix.size()) return false;
  for (std::size_t i = 0; i < suffix.size(); ++i) {
    const char c = s[s.size() - suffix.size() + i];
    if ((c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c) != suffix[i]) return false;
  }
  return true;
}

const char* to_string(LogFormat f) {
  switch (f) {
    case LogFormat::Csv: return "CSV";
    case LogFormat::ULog: return "ULog";
    case LogFormat::DataFlash: return "DataFlash";
    case LogFormat::DataFlashText: return "DataFlash text";
    case LogFormat::Ros1Bag: return "ROS 1 bag";
    case LogFormat::Ros2Mcap: return "MCAP";
    case LogFormat::Sqlite: return "SQLite";
    case LogFormat::Unknown: break;
  }
  return "unknown";
}

LogFormat detect_log_format(std::string_view head, std::string_view path) {
  if (head.empty()) {
    if (has_suffix(path, ".ulg")) return LogFormat::ULog;
    if (has_suffix(path, ".bin")) return LogFormat::DataFlash;
    return LogFormat::Csv;
  }
  if (starts(head, std::string_view("ULog\x01\x12\x35", 7))) return LogFormat::ULog;
  if (head.size() >= 2 && static_cast<unsigned char>(head[0]) == 0xA3 && static_cast<unsigned char>(head[1]) == 0x95)
    return LogFormat::DataFlash;
  if (starts(head, "#ROSBAG")) return LogFormat::Ros1Bag;
  if (starts(head, "\x89MCAP")) return LogFormat::Ros2Mcap;
  if (starts(head, std::string_view("SQLite format 3\0", 16))) return LogFormat::Sqlite;
  // A binary: control bytes in the first line (a CSV header is text; a NUL in a later cell is
  // the CSV reader's to report, with its line).
  const std::string_view first = head.substr(0, head.find('\n'));
  for (const char c : first)
    if ((static_cast<unsigned char>(c) < 0x20 && c != '\t' && c != '\r') || c == '\x7f') return LogFormat::Unknown;
  if (has_suffix(path, ".ulg") || has_suffix(path, ".bin") || has_suffix(path, ".bag") || has_suffix(path, ".mcap") ||
      has_suffix(path, ".db3"))
    return LogFormat::Unknown;  // text under a binary format's name
  if (has_text_fmt(head)) return LogFormat::DataFlashText;
  return LogFormat::Csv;
}

const MagSeries* find_instance(const LogData& log, int instance) {
  for (const auto& m : log.mags)
    if (m.instance == instance) return &m;
  return nullptr;
}

}  // namespace magcal_cli
