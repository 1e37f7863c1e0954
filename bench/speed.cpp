// magcal benchmark: the speed study, on Google Benchmark.
//
// Per sample: the streaming accumulator's add() (2-D, 3-D; float, double), the EKF update(), and a
// hand-written loop of exactly the multiply-adds add() forms -- the practical floor. add() (see
// normal_equations.hpp) centres the reading on a reference, x = h - c, forms the axis basis
// z = [x_1^2 .. x_D^2, x_1 .. x_D, 1] (K = 2D + 1 terms) and adds w z_i z_j to the packed upper
// triangle of a Gram matrix (K (K + 1) / 2 products: 28 in 3-D, 15 in 2-D, plus K products w z_i).
// The floor does the same arithmetic on plain arrays, without add()'s finiteness checks, its
// forgetting-factor test, its sample count and its block folding.
// Per fit: the batch two-step (QR) on 10^3, 10^5, 10^6 samples, and the accumulator's solve().
// Each figure is the median over repetitions of Google Benchmark's per-iteration real time.
#include "bench.hpp"

#include "magcal/ekf.hpp"
#include "magcal/normal_equations.hpp"
#include "magcal/simulation.hpp"
#include "magcal/two_step.hpp"

#include <benchmark/benchmark.h>

#include <Eigen/Core>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace magcal::bench {
namespace {

constexpr int kBuffer = 4096;  // readings cycled per benchmark iteration
constexpr double kField = 0.5;

template <typename Scalar, int Dim>
std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> make_data(Eigen::Index n,
                                                                      std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const auto truth = sim::random_axis_truth<Dim>(0.2 * kField, 0.9, 1.1, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
  if constexpr (Dim == 3) {
    u = sim::cap_directions(n, 180.0, rng);
  } else {
    u = sim::arc_directions(n, 360.0, rng);
  }
  return std::make_shared<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>(
      sim::readings<Scalar, Dim>(truth, kField, 0.005 * kField, u, rng));
}

template <typename Scalar, int Dim>
void bm_add(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  TwoStepAccumulator<Scalar, Dim> acc;
  for (auto _ : state) {
    for (Eigen::Index k = 0; k < h->cols(); ++k) acc.add(h->col(k));
    benchmark::DoNotOptimize(&acc);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * h->cols());
}

template <typename Scalar, int Dim>
void bm_floor(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  constexpr int K = 2 * Dim + 1;
  constexpr int Packed = K * (K + 1) / 2;
  Scalar g[Packed] = {};
  Scalar c[Dim];
  for (int i = 0; i < Dim; ++i) c[i] = (*h)(i, 0);
  const Scalar* data = h->data();
  const Eigen::Index n = h->cols();
  Scalar w = Scalar(1);
  benchmark::DoNotOptimize(&w);
  for (auto _ : state) {
    for (Eigen::Index k = 0; k < n; ++k) {
      Scalar z[K];
      for (int i = 0; i < Dim; ++i) {
        const Scalar x = data[k * Dim + i] - c[i];
        z[i] = x * x;
        z[Dim + i] = x;
      }
      z[2 * Dim] = Scalar(1);
      int idx = 0;
      for (int i = 0; i < K; ++i) {
        const Scalar wz = w * z[i];
        for (int j = i; j < K; ++j) g[idx++] += wz * z[j];
      }
    }
    benchmark::DoNotOptimize(g);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}

template <typename Scalar, int Dim>
void bm_ekf(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  EkfOptions<Scalar, Dim> o;
  o.field_strength = Scalar(kField);
  o.noise_sigma = Scalar(0.005 * kField);
  o.initial_covariance = EkfOptions<Scalar, Dim>::default_covariance(Scalar(0.2 * kField), Scalar(0.1));
  Ekf<Scalar, Dim> ekf(o);
  int bad = 0;
  for (auto _ : state) {
    for (Eigen::Index k = 0; k < h->cols(); ++k) bad += ekf.update(h->col(k)) != Status::Ok;
    benchmark::DoNotOptimize(&ekf);
    benchmark::ClobberMemory();
  }
  benchmark::DoNotOptimize(bad);
  state.SetItemsProcessed(state.iterations() * h->cols());
}

/// For context only: the same filter step with the covariance update written as the textbook
/// Joseph form, P+ = (I - K H) P (I - K H)' + K r K' with full n x n matrix products (O(n^3)),
/// the way most EKF implementations and the 20x target assume. magcal's Ekf evaluates
/// the same expression by rank-one updates (O(n^2)); the two agree to rounding.
template <typename Scalar, int Dim>
void bm_ekf_textbook(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  using Filter = Ekf<Scalar, Dim>;
  using StateVector = typename Filter::StateVector;
  using StateMatrix = typename Filter::StateMatrix;
  EkfOptions<Scalar, Dim> o;
  o.field_strength = Scalar(kField);
  o.noise_sigma = Scalar(0.005 * kField);
  StateVector x = StateVector::Zero();
  x.template tail<Dim>().setOnes();
  StateMatrix p = EkfOptions<Scalar, Dim>::default_covariance(Scalar(0.2 * kField), Scalar(0.1));
  const StateVector x0 = x;
  const StateMatrix p0 = p;
  int bad = 0;
  for (auto _ : state) {
    for (Eigen::Index k = 0; k < h->cols(); ++k) {
      StateVector hrow;
      Scalar rvar;
      const Scalar innovation = -Filter::measurement(x, h->col(k), o, &hrow, &rvar);
      const StateVector ph = p * hrow;
      const Scalar sv = hrow.dot(ph) + rvar;
      if (!(sv > Scalar(0))) {
        ++bad;
        continue;
      }
      const StateVector gain = ph / sv;
      x += gain * innovation;
      const StateMatrix ikh = StateMatrix::Identity() - gain * hrow.transpose();
      StateMatrix pn = ikh * p * ikh.transpose();
      pn.noalias() += (rvar * gain) * gain.transpose();
      p = Scalar(0.5) * (pn + pn.transpose());
    }
    benchmark::DoNotOptimize(x.data());
    benchmark::DoNotOptimize(p.data());
    benchmark::ClobberMemory();
    x = x0;  // the same filter run again, as bm_ekf's filter continues (both stay converged)
    p = p0;
  }
  benchmark::DoNotOptimize(bad);
  state.SetItemsProcessed(state.iterations() * h->cols());
}

template <typename Scalar, int Dim>
void bm_batch(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  // The solver holds its fixed-size workspace (fit() allocates nothing); kept off this frame.
  auto solver = std::make_unique<TwoStep<Scalar, Dim>>();
  TwoStepOptions<Scalar> opt;
  opt.field_strength = Scalar(kField);
  double failures = 0;
  for (auto _ : state) {
    const auto r = solver->fit(*h, opt);
    Scalar b0 = r.calibration.hard_iron()(0);
    benchmark::DoNotOptimize(b0);
    failures += r.ok() ? 0.0 : 1.0;
  }
  state.SetItemsProcessed(state.iterations() * h->cols());
  state.counters["failures"] = failures;
}

template <typename Scalar, int Dim>
void bm_solve(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  TwoStepAccumulator<Scalar, Dim> acc;
  for (Eigen::Index k = 0; k < h->cols(); ++k) acc.add(h->col(k));
  TwoStepOptions<Scalar> opt;
  opt.field_strength = Scalar(kField);
  double failures = 0;
  for (auto _ : state) {
    const auto r = acc.solve(opt);
    Scalar b0 = r.calibration.hard_iron()(0);
    benchmark::DoNotOptimize(b0);
    failures += r.ok() ? 0.0 : 1.0;
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["failures"] = failures;
}

/// Collects the median (or, with one repetition, the only) real time per iteration, in ns.
class Collector : public benchmark::BenchmarkReporter {
 public:
  explicit Collector(int repetitions) : repetitions_(repetitions) {}
  bool ReportContext(const Context&) override { return true; }
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.error_occurred) {
        errors.push_back(r.benchmark_name());
        continue;
      }
      const bool take = repetitions_ > 1 ? (r.run_type == Run::RT_Aggregate && r.aggregate_name == "median")
                                         : r.run_type == Run::RT_Iteration;
      if (!take) continue;
      const double ns = r.GetAdjustedRealTime() * unit_to_ns(r.time_unit);
      ns_per_iteration[r.run_name.function_name] = ns;
      auto f = r.counters.find("failures");
      if (f != r.counters.end() && f->second.value > 0) errors.push_back(r.benchmark_name() + " (fit failed)");
    }
  }
  std::map<std::string, double> ns_per_iteration;
  std::vector<std::string> errors;

 private:
  static double unit_to_ns(benchmark::TimeUnit u) {
    switch (u) {
      case benchmark::kNanosecond: return 1.0;
      case benchmark::kMicrosecond: return 1e3;
      case benchmark::kMillisecond: return 1e6;
      case benchmark::kSecond: return 1e9;
    }
    return 1.0;
  }
  int repetitions_;
};

struct Registered {
  std::string name;
  double items;  // per iteration
};

template <typename Scalar, int Dim>
std::string tag() {
  return std::string(sizeof(Scalar) == 4 ? "float" : "double") + "/" + std::to_string(Dim) + "D";
}

template <typename Scalar, int Dim>
void register_per_sample(std::vector<Registered>& reg) {
  auto data = make_data<Scalar, Dim>(kBuffer, 77 + Dim);
  const std::string t = tag<Scalar, Dim>();
  benchmark::RegisterBenchmark(("add/" + t).c_str(), bm_add<Scalar, Dim>, data);
  benchmark::RegisterBenchmark(("floor/" + t).c_str(), bm_floor<Scalar, Dim>, data);
  benchmark::RegisterBenchmark(("ekf/" + t).c_str(), bm_ekf<Scalar, Dim>, data);
  benchmark::RegisterBenchmark(("ekf_textbook/" + t).c_str(), bm_ekf_textbook<Scalar, Dim>, data);
  benchmark::RegisterBenchmark(("solve/" + t).c_str(), bm_solve<Scalar, Dim>,
                               make_data<Scalar, Dim>(1000, 88 + Dim));
  for (const char* what : {"add/", "floor/", "ekf/", "ekf_textbook/"}) reg.push_back({what + t, double(kBuffer)});
  reg.push_back({"solve/" + t, 1.0});
}

}  // namespace

nlohmann::json run_speed(const Settings& s, bool& ok) {
  std::vector<Registered> reg;
  register_per_sample<float, 2>(reg);
  register_per_sample<double, 2>(reg);
  register_per_sample<float, 3>(reg);
  register_per_sample<double, 3>(reg);
  std::vector<long> sizes{1000, 100000};
  if (s.mode != Mode::Smoke) sizes.push_back(1000000);
  for (long n : sizes) {
    const std::string name = "batch/double/3D/" + std::to_string(n);
    benchmark::RegisterBenchmark(name.c_str(), bm_batch<double, 3>, make_data<double, 3>(n, 99))
        ->Unit(benchmark::kMillisecond);
    reg.push_back({name, double(n)});
  }
  benchmark::RegisterBenchmark("batch/float/3D/100000", bm_batch<float, 3>, make_data<float, 3>(100000, 99))
      ->Unit(benchmark::kMillisecond);
  reg.push_back({"batch/float/3D/100000", 1e5});
  benchmark::RegisterBenchmark("batch/double/2D/100000", bm_batch<double, 2>, make_data<double, 2>(100000, 98))
      ->Unit(benchmark::kMillisecond);
  reg.push_back({"batch/double/2D/100000", 1e5});

  const int reps = s.mode == Mode::Smoke ? 1 : (s.mode == Mode::Full ? 7 : 3);
  const char* min_time = s.mode == Mode::Smoke ? "0.002" : (s.mode == Mode::Full ? "0.5" : "0.08");
  std::vector<std::string> args{"magcal_bench", std::string("--benchmark_min_time=") + min_time,
                                "--benchmark_repetitions=" + std::to_string(reps)};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  int argc = static_cast<int>(argv.size());
  benchmark::Initialize(&argc, argv.data());
  std::printf("\n== Speed (Google Benchmark %s, min time %s s, median of %d repetitions) ==\n",
              "1.7", min_time, reps);
  std::fflush(stdout);
  Collector col(reps);
  benchmark::RunSpecifiedBenchmarks(&col);
  benchmark::ClearRegisteredBenchmarks();

  std::map<std::string, double> per_item;  // ns per sample (per call for solve)
  for (const auto& r : reg) {
    auto it = col.ns_per_iteration.find(r.name);
    per_item[r.name] = it == col.ns_per_iteration.end() ? std::numeric_limits<double>::quiet_NaN()
                                                         : it->second / r.items;
  }
  for (const auto& e : col.errors) {
    std::printf("benchmark error: %s\n", e.c_str());
    ok = false;
  }

  const std::vector<std::string> tags{"float/2D", "double/2D", "float/3D", "double/3D"};
  std::printf("%-34s", "ns per sample");
  for (const auto& t : tags) std::printf(" %10s", t.c_str());
  std::printf("\n");
  auto row = [&](const char* label, auto f) {
    std::printf("%-34s", label);
    for (const auto& t : tags) std::printf(" %10.2f", f(t));
    std::printf("\n");
  };
  row("accumulator add()", [&](const std::string& t) { return per_item["add/" + t]; });
  row("hand-written floor (same FMAs)", [&](const std::string& t) { return per_item["floor/" + t]; });
  row("EKF update()", [&](const std::string& t) { return per_item["ekf/" + t]; });
  row("EKF, textbook Joseph O(n^3) [ctx]", [&](const std::string& t) { return per_item["ekf_textbook/" + t]; });
  row("ratio add / floor", [&](const std::string& t) { return per_item["add/" + t] / per_item["floor/" + t]; });
  row("ratio EKF / add", [&](const std::string& t) { return per_item["ekf/" + t] / per_item["add/" + t]; });
  row("ratio textbook EKF / add [ctx]", [&](const std::string& t) { return per_item["ekf_textbook/" + t] / per_item["add/" + t]; });
  row("accumulator solve() [us per call]", [&](const std::string& t) { return per_item["solve/" + t] / 1e3; });

  std::printf("\n%-34s %12s %12s\n", "batch two-step (QR), R known", "ms per fit", "ns/sample");
  for (const auto& r : reg) {
    if (r.name.rfind("batch/", 0) != 0) continue;
    std::printf("%-34s %12.3f %12.2f\n", r.name.c_str(), per_item[r.name] * r.items / 1e6, per_item[r.name]);
  }

  nlohmann::json targets = nlohmann::json::array();
  std::printf("\n== Speed targets ==\n");
  auto target = [&](const std::string& what, double value, double limit, bool less) {
    const bool pass = std::isfinite(value) && (less ? value <= limit : value >= limit);
    std::printf("%-46s %10.2f %s %-6g %s\n", what.c_str(), value, less ? "<=" : ">=", limit,
                pass ? "PASS" : "MISS");
    targets.push_back({{"target", what}, {"value", value}, {"limit", limit},
                       {"comparison", less ? "<=" : ">="}, {"result", pass ? "PASS" : "MISS"}});
  };
  for (const auto& t : tags)
    target("add() / floor, " + t, per_item["add/" + t] / per_item["floor/" + t], 1.5, true);
  for (const auto& t : tags)
    target("EKF update() / add(), " + t, per_item["ekf/" + t] / per_item["add/" + t], 20.0, false);
  target("batch two-step, 10^5 samples, double 3-D [ms]", per_item["batch/double/3D/100000"] * 1e5 / 1e6,
         2.0, true);

  std::ofstream csv(out_path(s, "speed.csv"));
  csv << "benchmark,items_per_iteration,ns_per_item\n";
  nlohmann::json jb = nlohmann::json::array();
  for (const auto& r : reg) {
    csv << r.name << "," << r.items << "," << per_item[r.name] << "\n";
    jb.push_back({{"benchmark", r.name}, {"items_per_iteration", r.items},
                  {"ns_per_item", std::isfinite(per_item[r.name]) ? nlohmann::json(per_item[r.name])
                                                                  : nlohmann::json()}});
    if (!std::isfinite(per_item[r.name]) || !(per_item[r.name] > 0)) ok = false;
  }
  return {{"repetitions", reps}, {"min_time_s", min_time}, {"benchmarks", jb}, {"targets", targets}};
}

}  // namespace magcal::bench
