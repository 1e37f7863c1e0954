// magcal benchmark: the CLI's CSV reader (apps/csv.cpp) on a log of 10^6 rows, against the floor
// of reading its bytes, the line-by-line reader it replaced (tests/csv_reference.hpp) and the
// whole `magcal fit --model axis --no-refine` on the same file. Then the native log readers
// (apps/log_reader.hpp) on a generated ArduPilot DataFlash and PX4 ULog of as many readings
// (tests/log_writer.hpp: with an attitude, a GPS fix and a battery report every 10th), and
// `magcal fit FILE.bin` end to end with its defaults.
//
// The log is three field columns (mx,my,mz) of 10^6 readings (10^4 in smoke mode) printed with
// five decimals, as a logger writes them (28 bytes a row), in a private temporary directory.
// Each figure is the smallest CPU time (the process's, or the child's for the CLI) over the
// repetitions, as the rest of the speed study.
#include "bench.hpp"

#include "csv.hpp"
#include "csv_reference.hpp"
#include "log_reader.hpp"
#include "log_writer.hpp"

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <thread>
#include <vector>

#ifndef MAGCAL_BENCH_CLI_PATH
#define MAGCAL_BENCH_CLI_PATH ""
#endif

namespace magcal::bench {
namespace {

double cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double wall_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

/// The log: an axis-model distortion of a 50 uT field over the whole sphere, with noise.
std::string make_log(long rows, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uz(-1.0, 1.0), uphi(0.0, 2.0 * 3.14159265358979323846);
  std::normal_distribution<double> noise(0.0, 0.1);
  std::string text = "mx,my,mz\n";
  text.reserve(static_cast<std::size_t>(rows) * 29 + 16);
  char line[96];
  for (long k = 0; k < rows; ++k) {
    const double z = uz(rng), phi = uphi(rng), r = std::sqrt(1.0 - z * z);
    const int n = std::snprintf(line, sizeof line, "%.5f,%.5f,%.5f\n",
                                52.5 * r * std::cos(phi) + 12.5 + noise(rng),
                                48.5 * r * std::sin(phi) - 7.25 + noise(rng), 50.0 * z + 3.0 + noise(rng));
    text.append(line, static_cast<std::size_t>(n));
  }
  return text;
}

/// The smallest of `reps` calls of `f`, each returning the CPU seconds it timed.
double best_of(int reps, const std::function<double()>& f) {
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < reps; ++k) best = std::min(best, f());
  return best;
}

struct ChildTime {
  double cpu = std::numeric_limits<double>::infinity();  ///< user + system of the child
  double wall = std::numeric_limits<double>::infinity();
  bool ok = true;
};

/// Runs `argv` with standard output to /dev/null, `reps` times: the smallest CPU and wall times.
ChildTime time_command(const std::vector<std::string>& argv, int reps) {
  ChildTime best;
  for (int k = 0; k < reps; ++k) {
    std::fflush(nullptr);  // else the child's exit writes what this process has buffered
    const double t0 = wall_seconds();
    const pid_t pid = fork();
    if (pid < 0) {
      best.ok = false;
      return best;
    }
    if (pid == 0) {
      const int null = open("/dev/null", O_WRONLY);
      if (null < 0 || dup2(null, STDOUT_FILENO) < 0) _exit(126);
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      execv(args[0], args.data());
      _exit(127);
    }
    int status = 0;
    rusage ru{};
    if (wait4(pid, &status, 0, &ru) != pid || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
      best.ok = false;
      return best;
    }
    const double wall = wall_seconds() - t0;
    const double cpu = static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
                       1e-6 * static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
    best.cpu = std::min(best.cpu, cpu);
    best.wall = std::min(best.wall, wall);
  }
  return best;
}

/// A private directory, removed at destruction.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    path = std::filesystem::temp_directory_path() /
           ("magcal_bench_csv_" + std::to_string(static_cast<long>(getpid())));
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
};

}  // namespace

nlohmann::json run_csv_speed(const Settings& s, bool& ok) {
  const long rows = s.mode == Mode::Smoke ? 10000 : 1000000;
  const int reps = s.mode == Mode::Smoke ? 1 : (s.mode == Mode::Full ? 9 : 5);
  const int reference_reps = s.mode == Mode::Full ? 3 : 1;
  const std::string text = make_log(rows, s.seed + 35);
  const double mb = static_cast<double>(text.size()) / 1e6;
  TempDir dir;
  const std::string path = (dir.path / "readings.csv").string();
  {
    std::ofstream out(path, std::ios::binary);
    out << text;
    if (!out) throw std::runtime_error("cannot write " + path);
  }
  std::printf("\n== CSV reading: %ld rows of mx,my,mz (%.1f MB), CPU time, smallest of %d ==\n", rows, mb, reps);
  std::fflush(stdout);

  // The floor: the file's bytes read into memory and summed.
  std::uint64_t byte_sum = 0;
  const double floor_s = best_of(reps, [&] {
    const double t0 = cpu_seconds();
    std::ifstream in(path, std::ios::binary);
    std::string bytes(text.size(), '\0');
    in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    std::uint64_t sum = 0;
    for (unsigned char c : bytes) sum += c;
    byte_sum = sum;
    return cpu_seconds() - t0;
  });

  // The parser on the text in memory: split into cells, the three columns converted.
  double checksum = 0;
  bool parsed = true;
  const double memory_s = best_of(reps, [&] {
    std::string copy = text;  // not timed
    const double t0 = cpu_seconds();
    magcal_cli::CsvTable table;
    magcal_cli::CsvError error;
    parsed = parsed && magcal_cli::read_csv(std::move(copy), table, error);
    double sum = 0;
    for (std::size_t r = 0; r < table.row_count(); ++r)
      for (std::size_t c = 0; c < 3; ++c) {
        double v = 0;
        parsed = parsed && magcal_cli::parse_number(table.cell(r, c), v);
        sum += v;
      }
    checksum = sum;
    return cpu_seconds() - t0;
  });

  // What the CLI does: the file read (mapped), split, the field columns found and converted.
  std::size_t loaded_rows = 0;
  const double load_s = best_of(reps, [&] {
    const double t0 = cpu_seconds();
    magcal_cli::SampleSelection selection;
    selection.find_dim = 3;
    magcal_cli::LoadedSamples loaded;
    std::string error;
    parsed = parsed && magcal_cli::load_samples(path, selection, loaded, error);
    loaded_rows = loaded.rows.size();
    return cpu_seconds() - t0;
  });

  // Before: the line-by-line reader, a std::string per cell, strtod.
  const double reference_s = best_of(reference_reps, [&] {
    const double t0 = cpu_seconds();
    std::ifstream in(path, std::ios::binary);
    magcal_cli_reference::Table table;
    magcal_cli_reference::Error error;
    parsed = parsed && magcal_cli_reference::read_csv(in, table, error);
    double sum = 0;
    for (const auto& row : table.rows)
      for (std::size_t c = 0; c < 3; ++c) {
        double v = 0;
        parsed = parsed && magcal_cli_reference::parse_number(row[c], v);
        sum += v;
      }
    if (sum != checksum) parsed = false;  // the same values
    return cpu_seconds() - t0;
  });
  if (!parsed || loaded_rows != static_cast<std::size_t>(rows)) {
    std::printf("CSV reading failed on the generated log\n");
    ok = false;
  }

  nlohmann::json results = nlohmann::json::array();
  const auto report = [&](const char* what, double seconds) {
    std::printf("%-52s %9.1f ms %8.0f MB/s %8.1f ns/row\n", what, seconds * 1e3, mb / seconds,
                seconds / static_cast<double>(rows) * 1e9);
    results.push_back({{"case", what}, {"ms", seconds * 1e3}, {"mb_per_s", mb / seconds},
                       {"ns_per_row", seconds / static_cast<double>(rows) * 1e9}});
  };
  report("floor: read the file, sum its bytes", floor_s);
  report("parse in memory (read_csv + 3 columns converted)", memory_s);
  report("load_samples: the file read, split, converted", load_s);
  report("before: line-by-line reader, strtod [ctx]", reference_s);
  std::printf("%-52s %9.1fx\n", "speed-up load_samples / before", reference_s / load_s);

  // The whole fit, as a user runs it.
  nlohmann::json cli = nullptr;
  ChildTime fit;
  const std::string binary = MAGCAL_BENCH_CLI_PATH;
  if (!binary.empty() && std::filesystem::exists(binary)) {
    fit = time_command({binary, "fit", "--field", "50", "--model", "axis", "--no-refine", path}, reps);
    if (fit.ok) {
      std::printf("%-52s %9.1f ms CPU, %.1f ms wall (smallest of %d)\n",
                  "magcal fit --field 50 --model axis --no-refine", fit.cpu * 1e3, fit.wall * 1e3, reps);
      std::printf("%-52s %9.1f ms CPU\n", "  of which not reading (the fit, its diagnostics, JSON)",
                  (fit.cpu - load_s) * 1e3);
      cli = {{"cpu_ms", fit.cpu * 1e3}, {"wall_ms", fit.wall * 1e3}};
    } else {
      std::printf("magcal fit failed on the generated log\n");
      ok = false;
    }
  } else {
    std::printf("magcal fit end to end: skipped (the CLI was not built)\n");
  }
  // The defaults (auto model, refinement, spike test, diagnostics), on one thread and on all.
  ChildTime one, all;
  one.ok = all.ok = false;  // until run
  const int hw = static_cast<int>(std::thread::hardware_concurrency());
  if (fit.ok) {
    one = time_command({binary, "fit", "--field", "50", "--threads", "1", path}, reps);
    all = time_command({binary, "fit", "--field", "50", path}, reps);
    if (one.ok && all.ok) {
      std::printf("%-52s %9.1f ms wall, %.1f ms CPU\n", "magcal fit --field 50 --threads 1", one.wall * 1e3,
                  one.cpu * 1e3);
      std::printf("%-52s %9.1f ms wall, %.1f ms CPU (%d hardware threads)\n", "magcal fit --field 50",
                  all.wall * 1e3, all.cpu * 1e3, hw);
      cli["defaults"] = {{"one_thread_wall_ms", one.wall * 1e3}, {"one_thread_cpu_ms", one.cpu * 1e3},
                         {"wall_ms", all.wall * 1e3},           {"cpu_ms", all.cpu * 1e3},
                         {"hardware_threads", hw}};
    } else {
      std::printf("magcal fit (defaults) failed on the generated log\n");
      ok = false;
    }
  }

  nlohmann::json targets = nlohmann::json::array();
  const auto target = [&](const std::string& what, double value, double limit, bool less) {
    const bool pass = std::isfinite(value) && (less ? value <= limit : value >= limit);
    std::printf("%-52s %10.2f %s %-6g %s\n", what.c_str(), value, less ? "<=" : ">=", limit,
                pass ? "PASS" : "MISS");
    targets.push_back({{"target", what}, {"value", value}, {"limit", limit},
                       {"comparison", less ? "<=" : ">="}, {"result", pass ? "PASS" : "MISS"}});
  };
  if (s.mode == Mode::Smoke) {
    std::printf("-- CSV targets: not judged in smoke mode (10^4 rows; the targets are for 10^6)\n");
  } else {
    std::printf("-- CSV targets\n");
    target("CSV parse, load_samples from the file [MB/s]", mb / load_s, 300.0, false);
    if (fit.ok) target("magcal fit --model axis --no-refine, CPU [s]", fit.cpu, 0.15, true);
    if (one.ok && all.ok) {
      target("magcal fit, defaults, wall [s]", all.wall, 0.3, true);
      if (hw >= 2) target("magcal fit, defaults, one thread / all [x]", one.wall / all.wall, 1.7, false);
    }
  }

  return {{"rows", rows},       {"megabytes", mb}, {"repetitions", reps}, {"results", results},
          {"cli", cli},         {"targets", targets},
          {"byte_sum", byte_sum}};  // the floor's result, kept so that its loop is not dropped
}

nlohmann::json run_log_speed(const Settings& s, bool& ok) {
  const long rows = s.mode == Mode::Smoke ? 10000 : 1000000;
  const int reps = s.mode == Mode::Smoke ? 1 : (s.mode == Mode::Full ? 9 : 5);
  std::mt19937_64 rng(s.seed + 36);
  std::uniform_real_distribution<double> uz(-1.0, 1.0), uphi(0.0, 2.0 * 3.14159265358979323846);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<double> raw;  // mG: an axis distortion of a 500 mG field over the sphere
  std::vector<float> gauss;
  raw.reserve(static_cast<std::size_t>(rows) * 3);
  for (long k = 0; k < rows; ++k) {
    const double z = uz(rng), phi = uphi(rng), r = std::sqrt(1.0 - z * z);
    const double v[3] = {525 * r * std::cos(phi) + 125 + noise(rng), 485 * r * std::sin(phi) - 72 + noise(rng),
                         500 * z + 30 + noise(rng)};
    for (double x : v) {
      raw.push_back(x);
      gauss.push_back(static_cast<float>(x * 1e-3));
    }
  }
  magcal::test::VehicleCalibration cal;
  cal.ofs[0] = -120, cal.ofs[1] = 75, cal.ofs[2] = 210;
  cal.dia[0] = 1.05, cal.dia[1] = 0.97, cal.dia[2] = 1.02;
  cal.odi[0] = 0.02, cal.odi[1] = -0.01, cal.odi[2] = 0.015;
  cal.scale = 1.1;
  const std::string bin = magcal::test::synthetic_dataflash(raw, 100.0, cal);
  const std::string ulg = magcal::test::synthetic_ulog(gauss, 100.0);
  std::printf("\n== Log reading: %ld readings, DataFlash %.1f MB, ULog %.1f MB, CPU time, smallest of %d ==\n",
              rows, static_cast<double>(bin.size()) / 1e6, static_cast<double>(ulg.size()) / 1e6, reps);
  nlohmann::json results = nlohmann::json::array();
  const auto time_reader = [&](const char* what, const std::string& bytes, auto reader) {
    std::size_t got = 0;
    const double sec = best_of(reps, [&] {
      const double t0 = cpu_seconds();
      magcal_cli::LogData log;
      std::string error;
      const bool read = reader(bytes.data(), bytes.size(), log, error, {}, false);  // no --when fields, no IMU
      got = read && !log.mags.empty() ? log.mags[0].t.size() : 0;
      return cpu_seconds() - t0;
    });
    if (got != static_cast<std::size_t>(rows)) {
      std::printf("%s: read %zu of %ld readings\n", what, got, rows);
      ok = false;
    }
    const double mb = static_cast<double>(bytes.size()) / 1e6;
    const double per_million = sec / static_cast<double>(rows) * 1e6;
    std::printf("%-52s %9.1f ms %8.0f MB/s %8.3f s per 10^6 readings\n", what, sec * 1e3, mb / sec, per_million);
    results.push_back({{"case", what}, {"ms", sec * 1e3}, {"mb_per_s", mb / sec}, {"s_per_million", per_million}});
    return mb / sec;
  };
  const double df_rate = time_reader("read_dataflash (calibration undone)", bin, magcal_cli::read_dataflash);
  const double ulog_rate = time_reader("read_ulog", ulg, magcal_cli::read_ulog);

  nlohmann::json cli = nullptr;
  ChildTime fit;
  const std::string binary = MAGCAL_BENCH_CLI_PATH;
  if (!binary.empty() && std::filesystem::exists(binary)) {
    TempDir dir;
    const std::string path = (dir.path / "flight.bin").string();
    {
      std::ofstream out(path, std::ios::binary);
      out << bin;
    }
    fit = time_command({binary, "fit", path}, reps);
    if (fit.ok) {
      std::printf("%-52s %9.1f ms CPU, %.1f ms wall (smallest of %d)\n", "magcal fit FLIGHT.bin (its defaults)",
                  fit.cpu * 1e3, fit.wall * 1e3, reps);
      cli = {{"cpu_ms", fit.cpu * 1e3}, {"wall_ms", fit.wall * 1e3}};
    } else {
      std::printf("magcal fit failed on the generated DataFlash log\n");
      ok = false;
    }
  }
  nlohmann::json targets = nlohmann::json::array();
  if (s.mode != Mode::Smoke) {
    std::printf("-- log targets\n");
    const auto target = [&](const std::string& what, double value, double limit, bool less) {
      const bool pass = std::isfinite(value) && (less ? value <= limit : value >= limit);
      std::printf("%-52s %10.2f %s %-6g %s\n", what.c_str(), value, less ? "<=" : ">=", limit, pass ? "PASS" : "MISS");
      targets.push_back({{"target", what}, {"value", value}, {"limit", limit},
                         {"comparison", less ? "<=" : ">="}, {"result", pass ? "PASS" : "MISS"}});
    };
    target("read_dataflash [MB/s]", df_rate, 50.0, false);
    target("read_ulog [MB/s]", ulog_rate, 50.0, false);
    if (fit.ok) target("magcal fit FLIGHT.bin, 10^6 readings, wall [s]", fit.wall, 2.0, true);
  }
  return {{"readings", rows}, {"repetitions", reps}, {"results", results}, {"cli", cli}, {"targets", targets}};
}

}  // namespace magcal::bench
