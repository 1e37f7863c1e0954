// magcal benchmark: the speed study, on Google Benchmark.
//
// Per sample, for every model (axis, full, sphere), float and double, 2-D and 3-D: the streaming
// accumulator's add() one reading at a time, its block add() of the whole buffer (one call per
// 4,096 readings, vectorised across samples), and a hand-written loop that sums the model's
// distinct moments on plain arrays (axis 3-D 25, full 35, sphere 14; see detail/moments.hpp)
// without add()'s finiteness checks, forgetting-factor test, sample count, block folding or
// weight: the practical floor of one-at-a-time accumulation. The EKF update() (the axis model's
// filter), and for context the textbook Joseph-form EKF step.
// Per fit: the batch two-step (its default solver) on 10^3, 10^5, 10^6 samples (axis) and 10^5
// (full), the QR at 10^6 (axis) and 10^5 (full), the memory-streaming floor of 10^6 samples (a
// pass that only sums their coordinates), and the accumulator's solve().
// Each figure is the smallest over repetitions of Google Benchmark's per-iteration CPU time (see
// Collector), the repetitions of all benchmarks run in random interleaved order.
#include "bench.hpp"

#include "magcal/baseline/ekf.hpp"
#include "magcal/fit/two_step_accumulator.hpp"
#include "magcal/baseline/simulation.hpp"
#include "magcal/fit/two_step.hpp"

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

template <typename Model, typename Scalar, int Dim>
void bm_add(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  TwoStepAccumulator<Scalar, Dim, Model> acc;
  for (auto _ : state) {
    for (Eigen::Index k = 0; k < h->cols(); ++k) acc.add(h->col(k));
    benchmark::DoNotOptimize(&acc);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * h->cols());
}

template <typename Model, typename Scalar, int Dim>
void bm_block(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  TwoStepAccumulator<Scalar, Dim, Model> acc;
  for (auto _ : state) {
    benchmark::DoNotOptimize(acc.add(*h));
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * h->cols());
}

/// The hand-written floor: each model's distinct moments of x = h - c summed on plain arrays,
/// one sample at a time, weight 1 (so no weight products).
template <typename Model, typename Scalar, int Dim>
struct Hand;

template <typename Scalar, int Dim>
struct Hand<model::Axis, Scalar, Dim> {  // x_i^4, x_i^2 x_j^2, x_i^2 x_j, x_i^2, x_i x_j, x_i, 1
  static void run(const Scalar* p, Eigen::Index n, const Scalar* c, Scalar* s) {
    for (Eigen::Index k = 0; k < n; ++k) {
      Scalar x[Dim], q[Dim];
      for (int i = 0; i < Dim; ++i) {
        x[i] = p[k * Dim + i] - c[i];
        q[i] = x[i] * x[i];
      }
      int m = 0;
      for (int i = 0; i < Dim; ++i) s[m++] += q[i] * q[i];
      for (int i = 0; i < Dim; ++i)
        for (int j = i + 1; j < Dim; ++j) s[m++] += q[i] * q[j];
      for (int i = 0; i < Dim; ++i)
        for (int j = 0; j < Dim; ++j) s[m++] += q[i] * x[j];
      for (int i = 0; i < Dim; ++i) s[m++] += q[i];
      for (int i = 0; i < Dim; ++i)
        for (int j = i + 1; j < Dim; ++j) s[m++] += x[i] * x[j];
      for (int i = 0; i < Dim; ++i) s[m++] += x[i];
      s[m++] += Scalar(1);
    }
  }
};

template <typename Scalar, int Dim>
struct Hand<model::Sphere, Scalar, Dim> {  // |x|^4, |x|^2 x_i, x_i x_j, x_i, 1
  static void run(const Scalar* p, Eigen::Index n, const Scalar* c, Scalar* s) {
    for (Eigen::Index k = 0; k < n; ++k) {
      Scalar x[Dim];
      Scalar r = 0;
      for (int i = 0; i < Dim; ++i) {
        x[i] = p[k * Dim + i] - c[i];
        r += x[i] * x[i];
      }
      int m = 0;
      s[m++] += r * r;
      for (int i = 0; i < Dim; ++i) s[m++] += r * x[i];
      for (int i = 0; i < Dim; ++i)
        for (int j = i; j < Dim; ++j) s[m++] += x[i] * x[j];
      for (int i = 0; i < Dim; ++i) s[m++] += x[i];
      s[m++] += Scalar(1);
    }
  }
};

template <typename Scalar, int Dim>
struct Hand<model::Full, Scalar, Dim> {  // every monomial of degree <= 4
  static void run(const Scalar* p, Eigen::Index n, const Scalar* c, Scalar* s) {
    for (Eigen::Index k = 0; k < n; ++k) {
      const Scalar x = p[k * Dim] - c[0], y = p[k * Dim + 1] - c[1];
      const Scalar xx = x * x, yy = y * y, xy = x * y;
      if constexpr (Dim == 3) {
        const Scalar z = p[k * Dim + 2] - c[2];
        const Scalar zz = z * z, xz = x * z, yz = y * z;
        s[0] += xx * xx; s[1] += yy * yy; s[2] += zz * zz; s[3] += xx * xy; s[4] += xx * xz;
        s[5] += yy * xy; s[6] += yy * yz; s[7] += zz * xz; s[8] += zz * yz; s[9] += xx * yy;
        s[10] += xx * zz; s[11] += yy * zz; s[12] += xx * yz; s[13] += yy * xz; s[14] += zz * xy;
        s[15] += xx * x; s[16] += yy * y; s[17] += zz * z; s[18] += xx * y; s[19] += xx * z;
        s[20] += yy * x; s[21] += yy * z; s[22] += zz * x; s[23] += zz * y; s[24] += xy * z;
        s[25] += xx; s[26] += yy; s[27] += zz; s[28] += xy; s[29] += xz; s[30] += yz;
        s[31] += x; s[32] += y; s[33] += z; s[34] += Scalar(1);
      } else {
        s[0] += xx * xx; s[1] += yy * yy; s[2] += xx * yy; s[3] += xx * xy; s[4] += yy * xy;
        s[5] += xx * x; s[6] += yy * y; s[7] += xx * y; s[8] += yy * x;
        s[9] += xx; s[10] += yy; s[11] += xy; s[12] += x; s[13] += y; s[14] += Scalar(1);
      }
    }
  }
};

template <typename Model, typename Scalar, int Dim>
void bm_hand(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  Scalar s[35] = {};
  Scalar c[Dim];
  for (int i = 0; i < Dim; ++i) c[i] = (*h)(i, 0);
  const Scalar* data = h->data();
  const Eigen::Index n = h->cols();
  for (auto _ : state) {
    Hand<Model, Scalar, Dim>::run(data, n, c, s);
    benchmark::DoNotOptimize(s);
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

template <typename Scalar, int Dim, typename Model = model::Axis>
void bm_batch(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h,
              TwoStepSolver how) {
  // The solver holds its fixed-size workspace (fit() allocates nothing); kept off this frame.
  auto solver = std::make_unique<TwoStep<Scalar, Dim, Model>>();
  TwoStepOptions<Scalar> opt;
  opt.field_strength = Scalar(kField);
  opt.solver = how;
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

template <typename Scalar, int Dim, typename Model = model::Axis>
void bm_solve(benchmark::State& state, std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>> h) {
  TwoStepAccumulator<Scalar, Dim, Model> acc;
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

/// The memory-streaming floor of a batch fit: one pass that only sums the samples' coordinates
/// (per axis), over the same array. Packets of two doubles, three of them per two 3-D samples,
/// each its own sum: the loop waits on memory, not on its additions.
void bm_stream(benchmark::State& state, std::shared_ptr<Eigen::Matrix<double, 3, Eigen::Dynamic>> h) {
  using Packet = Eigen::Array<double, 2, 1>;
  const Eigen::Index n = h->cols();
  for (auto _ : state) {
    const double* p = h->data();
    Packet a = Packet::Zero(), b = Packet::Zero(), c = Packet::Zero();
    Eigen::Index k = 0;
    for (; k + 2 <= n; k += 2, p += 6) {
      a += Eigen::Map<const Packet>(p);      // x0 y0
      b += Eigen::Map<const Packet>(p + 2);  // z0 x1
      c += Eigen::Map<const Packet>(p + 4);  // y1 z1
    }
    Eigen::Vector3d sum(a(0) + b(1), a(1) + c(0), b(0) + c(1));
    for (; k < n; ++k) sum += h->col(k);
    benchmark::DoNotOptimize(sum.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}

/// Collects the smallest CPU time per iteration over the repetitions, in ns. CPU time, not real
/// time: on a shared machine real time also counts the time the process waits for a core,
/// several times the CPU time when other builds share the cores; on an idle one the two agree.
/// The smallest, not the median: interference only ever adds time. The repetitions of all the
/// benchmarks run interleaved in random order (Google Benchmark's
/// --benchmark_enable_random_interleaving): run back to back, a benchmark's repetitions could
/// all fall in one busy spell of a shared machine, slowing one benchmark and not the one beside
/// it, and the ratios the targets compare would measure the neighbours.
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
      if (r.run_type != Run::RT_Iteration) continue;
      const double ns = r.GetAdjustedCPUTime() * unit_to_ns(r.time_unit);
      auto it = ns_per_iteration.find(r.run_name.function_name);
      if (it == ns_per_iteration.end() || ns < it->second) ns_per_iteration[r.run_name.function_name] = ns;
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
  [[maybe_unused]] int repetitions_;
};

struct Registered {
  std::string name;
  double items;  // per iteration
};

template <typename Scalar, int Dim>
std::string tag() {
  return std::string(sizeof(Scalar) == 4 ? "float" : "double") + "/" + std::to_string(Dim) + "D";
}

const char* const kModels[] = {"axis", "full", "sphere"};

template <typename Model, typename Scalar, int Dim>
void register_model(std::vector<Registered>& reg, const char* name,
                    const std::shared_ptr<Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& data) {
  const std::string t = std::string(name) + "/" + tag<Scalar, Dim>();
  benchmark::RegisterBenchmark(("add/" + t).c_str(), bm_add<Model, Scalar, Dim>, data);
  benchmark::RegisterBenchmark(("block/" + t).c_str(), bm_block<Model, Scalar, Dim>, data);
  benchmark::RegisterBenchmark(("hand/" + t).c_str(), bm_hand<Model, Scalar, Dim>, data);
  for (const char* what : {"add/", "block/", "hand/"}) reg.push_back({what + t, double(kBuffer)});
}

template <typename Scalar, int Dim>
void register_per_sample(std::vector<Registered>& reg) {
  auto data = make_data<Scalar, Dim>(kBuffer, 77 + Dim);
  const std::string t = tag<Scalar, Dim>();
  register_model<model::Axis, Scalar, Dim>(reg, "axis", data);
  register_model<model::Full, Scalar, Dim>(reg, "full", data);
  register_model<model::Sphere, Scalar, Dim>(reg, "sphere", data);
  benchmark::RegisterBenchmark(("ekf/" + t).c_str(), bm_ekf<Scalar, Dim>, data);
  benchmark::RegisterBenchmark(("ekf_textbook/" + t).c_str(), bm_ekf_textbook<Scalar, Dim>, data);
  benchmark::RegisterBenchmark(("solve/" + t).c_str(), bm_solve<Scalar, Dim>,
                               make_data<Scalar, Dim>(1000, 88 + Dim));
  for (const char* what : {"ekf/", "ekf_textbook/"}) reg.push_back({what + t, double(kBuffer)});
  reg.push_back({"solve/" + t, 1.0});
}

}  // namespace

nlohmann::json run_speed(const Settings& s, bool& ok) {
  std::vector<Registered> reg;
  register_per_sample<float, 2>(reg);
  register_per_sample<double, 2>(reg);
  register_per_sample<float, 3>(reg);
  register_per_sample<double, 3>(reg);
  // The batch fit with the default solver (Auto) and with the QR; at 10^6 samples the
  // memory-streaming floor over the same array.
  const long big = s.mode == Mode::Smoke ? 100000 : 1000000;
  std::vector<long> sizes{1000, 100000};
  if (big > 100000) sizes.push_back(big);
  constexpr TwoStepSolver kAuto = TwoStepSolver::Auto, kQr = TwoStepSolver::QR;
  auto batch = [&](const std::string& name, auto fn, auto data, TwoStepSolver how, double n) {
    benchmark::RegisterBenchmark(name.c_str(), fn, data, how)->Unit(benchmark::kMillisecond);
    reg.push_back({name, n});
  };
  for (long n : sizes) {
    auto data = make_data<double, 3>(n, 99);
    batch("batch/double/3D/" + std::to_string(n), bm_batch<double, 3>, data, kAuto, double(n));
    if (n == big) {
      batch("batch/qr/double/3D/" + std::to_string(n), bm_batch<double, 3>, data, kQr, double(n));
      const std::string floor = "stream/double/3D/" + std::to_string(n);
      benchmark::RegisterBenchmark(floor.c_str(), bm_stream, data)->Unit(benchmark::kMillisecond);
      reg.push_back({floor, double(n)});
    }
  }
  batch("batch/float/3D/100000", bm_batch<float, 3>, make_data<float, 3>(100000, 99), kAuto, 1e5);
  batch("batch/double/2D/100000", bm_batch<double, 2>, make_data<double, 2>(100000, 98), kAuto, 1e5);
  auto full = make_data<double, 3>(100000, 99);
  batch("batch/full/double/3D/100000", bm_batch<double, 3, model::Full>, full, kAuto, 1e5);
  batch("batch/qr/full/double/3D/100000", bm_batch<double, 3, model::Full>, full, kQr, 1e5);

  const int reps = s.mode == Mode::Smoke ? 1 : (s.mode == Mode::Full ? 7 : 5);
  const char* min_time = s.mode == Mode::Smoke ? "0.002" : (s.mode == Mode::Full ? "0.5" : "0.08");
  std::vector<std::string> args{"magcal_bench", std::string("--benchmark_min_time=") + min_time,
                                "--benchmark_repetitions=" + std::to_string(reps),
                                "--benchmark_enable_random_interleaving=true"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  int argc = static_cast<int>(argv.size());
  benchmark::Initialize(&argc, argv.data());
  std::printf("\n== Speed (Google Benchmark %s, min time %s s, CPU time, smallest of %d repetitions, "
              "interleaved) ==\n",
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
  auto ns = [&](const std::string& key) { return per_item[key]; };
  for (const char* m : kModels) {
    const std::string model = m;
    std::printf("-- %s model\n", m);
    row("accumulator add()", [&](const std::string& t) { return ns("add/" + model + "/" + t); });
    row("block add() of 4096", [&](const std::string& t) { return ns("block/" + model + "/" + t); });
    row("hand-written distinct-moment loop", [&](const std::string& t) { return ns("hand/" + model + "/" + t); });
    row("ratio add / hand loop", [&](const std::string& t) {
      return ns("add/" + model + "/" + t) / ns("hand/" + model + "/" + t);
    });
    row("speed-up block add / add", [&](const std::string& t) {
      return ns("add/" + model + "/" + t) / ns("block/" + model + "/" + t);
    });
  }
  std::printf("-- EKF (the axis model's filter)\n");
  row("EKF update()", [&](const std::string& t) { return ns("ekf/" + t); });
  row("EKF, textbook Joseph O(n^3) [ctx]", [&](const std::string& t) { return ns("ekf_textbook/" + t); });
  row("ratio EKF / block add (axis)", [&](const std::string& t) { return ns("ekf/" + t) / ns("block/axis/" + t); });
  row("ratio EKF / add (axis)", [&](const std::string& t) { return ns("ekf/" + t) / ns("add/axis/" + t); });
  row("accumulator solve() [us per call]", [&](const std::string& t) { return ns("solve/" + t) / 1e3; });

  std::printf("\n%-34s %12s %12s\n", "batch two-step, R known", "ms per fit", "ns/sample");
  for (const auto& r : reg) {
    if (r.name.rfind("batch/", 0) != 0 && r.name.rfind("stream/", 0) != 0) continue;
    std::printf("%-34s %12.3f %12.2f\n", r.name.c_str(), per_item[r.name] * r.items / 1e6, per_item[r.name]);
  }
  std::printf("(batch/: the default solver, Auto; batch/qr/: the QR; stream/: the memory-streaming "
              "floor, a pass summing the same samples' coordinates)\n");

  nlohmann::json targets = nlohmann::json::array();
  std::printf("\n== Speed targets ==\n");
  auto target = [&](const std::string& what, double value, double limit, bool less) {
    const bool pass = std::isfinite(value) && (less ? value <= limit : value >= limit);
    std::printf("%-46s %10.2f %s %-6g %s\n", what.c_str(), value, less ? "<=" : ">=", limit,
                pass ? "PASS" : "MISS");
    targets.push_back({{"target", what}, {"value", value}, {"limit", limit},
                       {"comparison", less ? "<=" : ">="}, {"result", pass ? "PASS" : "MISS"}});
  };
  for (const char* m : kModels)
    for (const auto& t : tags) {
      const std::string k = std::string(m) + "/" + t;
      target("add() / hand loop, " + k, ns("add/" + k) / ns("hand/" + k), 1.3, true);
    }
  for (const char* m : kModels)
    for (const auto& t : tags) {
      const std::string k = std::string(m) + "/" + t;
      target("add() / block add(), " + k, ns("add/" + k) / ns("block/" + k),
             t.rfind("float", 0) == 0 ? 2.0 : 1.5, false);
    }
  for (const auto& t : tags)
    target("EKF update() / block add() (axis), " + t, ns("ekf/" + t) / ns("block/axis/" + t), 20.0, false);
  target("batch two-step, 10^5 samples, double 3-D [ms]", per_item["batch/double/3D/100000"] * 1e5 / 1e6,
         2.0, true);
  target("batch two-step, full model, 10^5, double 3-D [ms]",
         per_item["batch/full/double/3D/100000"] * 1e5 / 1e6, 4.0, true);
  const std::string nb = std::to_string(big);
  target("batch two-step, " + std::string(big == 1000000 ? "10^6" : "10^5") +
             ", double 3-D / streaming floor",
         per_item["batch/double/3D/" + nb] / per_item["stream/double/3D/" + nb], 2.0, true);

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
