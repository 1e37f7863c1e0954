// magcal_bench: where the two-step estimator and the EKF stand against the Cramer-Rao bound, the
// paper's claims with a verdict, and the speed of the streaming and batch paths.
//
//   magcal_bench              the short run (100 trials per cell)
//   magcal_bench --full       the long grid (400 trials per cell, longer timing)
//   magcal_bench --smoke      the smallest run; checks that it completes with finite numbers (CTest)
//   --out DIR                 where CSV, JSON and plots go (default ./bench-results)
//   --only speed,swing        only these studies (accuracy, models, refine, swing, vector, trust, speed; csv:
//                             the speed study's CSV reading alone)
//
// See docs/guide/benchmark.md for what every column means.
#include "bench.hpp"

#include <CLI/CLI.hpp>
#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#ifndef MAGCAL_BENCH_CXX_FLAGS
#define MAGCAL_BENCH_CXX_FLAGS "unknown"
#endif
#ifndef MAGCAL_BENCH_BUILD_TYPE
#define MAGCAL_BENCH_BUILD_TYPE "unknown"
#endif
#ifndef MAGCAL_BENCH_MARCH
#define MAGCAL_BENCH_MARCH "no -march"
#endif
#ifndef MAGCAL_BENCH_SOURCE_DIR
#define MAGCAL_BENCH_SOURCE_DIR "."
#endif

namespace magcal::bench {

std::string out_path(const Settings& s, const std::string& name) {
  std::filesystem::create_directories(s.out_dir);
  return (std::filesystem::path(s.out_dir) / name).string();
}

nlohmann::json machine_info() {
  std::string cpu = "unknown";
  std::ifstream in("/proc/cpuinfo");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) cpu = line.substr(colon + 2);
      break;
    }
  }
  std::string compiler;
#if defined(__clang__)
  compiler = "clang " __clang_version__;
#elif defined(__GNUC__)
  compiler = "gcc " __VERSION__;
#else
  compiler = "unknown";
#endif
  std::ostringstream eigen;
  eigen << EIGEN_WORLD_VERSION << "." << EIGEN_MAJOR_VERSION << "." << EIGEN_MINOR_VERSION;
  return {{"cpu", cpu},
          {"hardware_threads", std::thread::hardware_concurrency()},
          {"compiler", compiler},
          {"build_type", MAGCAL_BENCH_BUILD_TYPE},
          {"flags", MAGCAL_BENCH_CXX_FLAGS},
          {"eigen", eigen.str()},
          {"eigen_simd", Eigen::SimdInstructionSetsInUse()}};
}

}  // namespace magcal::bench

int main(int argc, char** argv) {
  using namespace magcal::bench;
  Settings s;
  bool full = false, smoke = false, no_speed = false, no_plots = false;
  CLI::App app{"magcal benchmark: two-step vs EKF vs the Cramer-Rao bound, and speed"};
  app.add_flag("--full", full, "long grid: 400 trials per cell, longer timing (~minutes)");
  app.add_flag("--smoke,--quick", smoke, "a few seconds: checks completion and finite numbers");
  app.add_option("--out", s.out_dir, "output directory for CSV, JSON and plots");
  app.add_option("--seed", s.seed, "base seed (cell k uses seed + 1000 k)");
  app.add_option("--samples", s.samples, "readings per Monte Carlo trial")->check(CLI::Range(20, 100000));
  app.add_option("--trials", s.trials, "trials per grid cell (default: 4 smoke, 100, 400 full)");
  app.add_flag("--no-speed", no_speed, "skip the speed study");
  app.add_flag("--no-plots", no_plots, "do not call gnuplot");
  std::vector<std::string> only;
  app.add_option("--only", only, "run only these studies (accuracy, models, refine, swing, vector, trust, speed; csv: the speed study's CSV reading alone)")
      ->check(CLI::IsMember({"accuracy", "models", "refine", "swing", "vector", "trust", "speed", "csv"}))
      ->delimiter(',');
  CLI11_PARSE(app, argc, argv);
  auto wanted = [&](const char* study) {
    return only.empty() || std::find(only.begin(), only.end(), study) != only.end();
  };
  s.mode = smoke ? Mode::Smoke : (full ? Mode::Full : Mode::Default);
  s.speed = !no_speed;
  s.plots = !no_plots && s.mode != Mode::Smoke && wanted("accuracy");

  const auto t0 = std::chrono::steady_clock::now();
  nlohmann::json machine = machine_info();
  std::printf("magcal_bench (%s mode)\n", s.mode == Mode::Full ? "full" : (s.mode == Mode::Smoke ? "smoke" : "default"));
  std::printf("machine: %s, %u hardware threads\ncompiler: %s\nflags: %s (%s; %s)\n"
              "Eigen %s, SIMD: %s\n",
              machine["cpu"].get<std::string>().c_str(), machine["hardware_threads"].get<unsigned>(),
              machine["compiler"].get<std::string>().c_str(), machine["flags"].get<std::string>().c_str(),
              machine["build_type"].get<std::string>().c_str(), MAGCAL_BENCH_MARCH,
              machine["eigen"].get<std::string>().c_str(),
              machine["eigen_simd"].get<std::string>().c_str());

  bool ok = true;
  nlohmann::json j;
  j["machine"] = machine;
  j["mode"] = s.mode == Mode::Full ? "full" : (s.mode == Mode::Smoke ? "smoke" : "default");
  try {
#ifndef MAGCAL_BENCH_SPEED_ONLY  // magcal_bench_native: the speed study only
    if (wanted("accuracy")) j["accuracy"] = run_accuracy(s, ok);
    if (wanted("models")) j["models"] = run_models(s, ok);
    if (wanted("trust")) j["trust"] = run_trust(s, ok);
    if (wanted("refine")) j["refine"] = run_refine(s, ok);
    if (wanted("vector")) j["vector"] = run_vector(s, ok);
#ifdef MAGCAL_BENCH_SWING
    if (wanted("swing")) j["swing"] = run_swing(s, ok);
#else
    if (wanted("swing"))
      std::printf("\n== Swing baseline skipped: magcal built without GeographicLib (the field at two places) ==\n");
#endif
#endif
#ifndef MAGCAL_BENCH_NO_SPEED
    if (s.speed && wanted("speed")) j["speed"] = run_speed(s, ok);
#ifdef MAGCAL_BENCH_CSV
    if (s.speed && (wanted("speed") || wanted("csv"))) j["csv"] = run_csv_speed(s, ok);
    if (s.speed && (wanted("speed") || wanted("csv"))) j["logs"] = run_log_speed(s, ok);
#endif
#else
    if (s.speed && wanted("speed"))
      std::printf("\n== Speed study not built (MAGCAL_BENCH_SPEED=OFF; the test preset leaves it out) ==\n");
#endif
  } catch (const std::exception& e) {
    std::fprintf(stderr, "magcal_bench: %s\n", e.what());
    return 2;
  }
  j["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  {
    std::ofstream out(out_path(s, "results.json"));
    out << j.dump(2) << "\n";
  }
  std::printf("\nCSV and JSON written to %s/ (accuracy.csv, claims.csv, divergence.csv, models.csv, trust.csv, refine.csv, swing.csv, speed.csv, "
              "fig3_*.csv, ratio_vs_noise.dat, results.json)\n", s.out_dir.c_str());

  if (s.plots) {
    if (std::system("command -v gnuplot >/dev/null 2>&1") != 0) {
      std::printf("gnuplot not found: plots skipped (install gnuplot-nox, then run "
                  "gnuplot -e \"dir='%s'\" bench/plots.gp)\n", s.out_dir.c_str());
    } else {
      const std::string cmd = "gnuplot -e \"dir='" + s.out_dir + "'\" '" +
                              std::string(MAGCAL_BENCH_SOURCE_DIR) + "/plots.gp'";
      if (std::system(cmd.c_str()) == 0)
        std::printf("plots written to %s/ (fig3.png, ratio_vs_noise.png, divergence.png, models.png)\n",
                    s.out_dir.c_str());
      else
        std::printf("gnuplot failed: plots skipped (command: %s)\n", cmd.c_str());
    }
  }
  std::printf("total: %.1f s\n", j["seconds"].get<double>());
  if (!ok) {
    std::fprintf(stderr, "magcal_bench: some figures that must be finite are not\n");
    return 1;
  }
  return 0;
}
