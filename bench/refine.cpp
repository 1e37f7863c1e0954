// magcal benchmark: the maximum-likelihood refinement (refine.hpp) against the Cramer-Rao bound,
// its robustness to spikes, and its cost.
//
// 1. Efficiency. Per trial a truth, a coverage and noise are drawn as in models.cpp (F = 0.5 G,
//    hard iron uniform in [-F, F] per axis; axis truths: scale factors in [0.85, 1.15]; soft
//    truths: symmetric A, off-diagonal up to 0.1, eigenvalues in [0.8, 1.2]). Coverage: 3-D caps
//    of half-angle 180, 90, 45 degrees about a random pole ("pole") or about a random sensor axis
//    +-x, +-y, +-z ("axis"); 2-D arcs of 360, 180, 120 degrees from a random start heading
//    ("pole") or from 0 ("axis"). Noise 0.1, 0.5 and 2 % of F, `samples` readings. The axis model
//    is fitted to axis truths, the full model to soft truths (full and 90-degree coverage; 2-D:
//    360 and 180), R known; b/CR is the hard-iron RMSE over the root of the mean trace of the
//    truth's bound, for the two-step and for its refinement; "from truth" refines the same
//    samples from the truth itself (the ML estimate of the truth's own basin: where it is far
//    from the bound, no start reaches the bound).
//    Targets: refined axis <= 1.1x on every cell and never failing where the two-step
//    succeeds; refined full <= 1.1x on every cell.
// 2. Robustness. 3-D caps of 180 and 90 degrees about random poles, 0.5 % noise, N = 1000; 2 %
//    and 5 % of the samples get a spike of 5,000-20,000 nT (0.05-0.2 G) in a random direction.
//    Target: the robust refinement's hard-iron RMSE within 2x of the plain refinement on the
//    clean samples, and on clean samples the robust fit within 10 % of the plain one.
// 4. Sample buffer. A log of 20,000 samples, 0.5 % noise, axis truths: 80 % of them dwell
//    within 10 degrees of one attitude, the rest spread over a 90-degree cap about a random pole
//    (3-D). The refinement on all samples, on a SampleBuffer<300>, on the last 300 samples and
//    on 300 drawn at random; b/CR against the bound of all samples.
// 3. Cost. 10^4 samples, 3-D double, 90-degree cap, 0.5 % noise: the two-step fit, the
//    refinement from it, the robust refined_fit; target: refinement < 5x the two-step's time.
#include "bench.hpp"
#include "grid.hpp"
#include "magcal_instances.hpp"  // refine, crlb, ekf_fit: compiled once (instances/)

#include "magcal/fit/crlb.hpp"
#include "magcal/fit/refine.hpp"
#include "magcal/fit/sample_buffer.hpp"
#include "magcal/baseline/simulation.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace magcal::bench {
namespace {

constexpr double kF = grid::kField;  // 0.5 G

struct EffTally {
  int trials = 0, bound_ok = 0, ok_two = 0, ok_ref = 0, ref_failed_where_two_ok = 0, ok_truth = 0;
  double e_two = 0, e_ref = 0, crlb = 0, sigma_ref = 0, e_truth = 0;
};

template <typename M, int Dim>
void efficiency_cell(int samples, bool about_axis, double span, double noise, int trials,
                     std::uint64_t seed, EffTally& t) {
  std::mt19937_64 rng(seed);
  constexpr bool soft = std::is_same_v<M, model::Full>;
  for (int k = 0; k < trials; ++k) {
    const Calibration<double, Dim> truth = soft ? grid::soft_truth<Dim>(kF, rng) : grid::axis_truth<Dim>(kF, rng);
    Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
    if constexpr (Dim == 3)
      u = about_axis ? sim::cap_directions(samples, span, rng, grid::random_sensor_axis(rng))
                     : grid::cap_about_random_pole(samples, span, rng);
    else u = about_axis ? sim::arc_directions(samples, span, rng) : grid::arc_from_random_start(samples, span, rng);
    const auto h = sim::readings<double, Dim>(truth, kF, noise * kF, u, rng);
    ++t.trials;
    const auto bound = crlb<M>(truth, kF, noise * kF, u);
    if (!bound.ok() || !(bound.hard_iron_trace() > 0)) continue;
    ++t.bound_ok;
    t.crlb += bound.hard_iron_trace();
    TwoStepOptions<double> o;
    o.field_strength = kF;
    const auto two = TwoStep<double, Dim, M>().fit(h, o);
    auto err = [&](const Calibration<double, Dim>& c) {
      return (c.hard_iron() - truth.hard_iron()).squaredNorm();
    };
    if (!two.ok()) continue;
    ++t.ok_two;
    t.e_two += err(two.calibration);
    const auto ref = refine<M>(h, two);
    if (!ref.ok()) {
      ++t.ref_failed_where_two_ok;
      continue;
    }
    ++t.ok_ref;
    t.e_ref += err(ref.calibration);
    t.sigma_ref += ref.hard_iron_sigma().squaredNorm();
    // The same samples refined from the truth (one start, no second): the maximum-likelihood
    // estimate of the truth's own basin; where it is far from the bound, the bound is not attained.
    auto at_truth = two;
    at_truth.calibration = truth;
    RefineOptions<double> one_start;
    one_start.restart_sigma = std::numeric_limits<double>::infinity();
    const auto from_truth = refine<M>(h, at_truth, one_start);
    if (from_truth.ok()) {
      ++t.ok_truth;
      t.e_truth += err(from_truth.calibration);
    }
  }
}

double ratio(double e, int n, double crlb, int nb) {
  if (n == 0 || nb == 0) return std::numeric_limits<double>::quiet_NaN();
  return std::sqrt((e / n) / (crlb / nb));
}

template <typename F>
double best_seconds(int reps, F&& f) {
  double best = std::numeric_limits<double>::infinity();
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  return best;
}

const char* pass_or_miss(bool pass) { return pass ? "PASS" : "MISS"; }

/// Trials per cell of the efficiency grid: --trials, else the mode's.
int refine_trials(const Settings& s) {
  return s.trials > 0 ? s.trials : (s.mode == Mode::Smoke ? 3 : (s.mode == Mode::Full ? 400 : 100));
}

/// One cell of the efficiency grid: model 0 axis, 1 full; 3-D caps or 2-D arcs of `span`.
EffTally efficiency_of(const Settings& s, int model, int dim, double span, bool about_axis, double noise,
                       int trials, std::uint64_t seed) {
  EffTally t;
  if (model == 0) {
    if (dim == 3) efficiency_cell<model::Axis, 3>(s.samples, about_axis, span, noise, trials, seed, t);
    else efficiency_cell<model::Axis, 2>(s.samples, about_axis, span, noise, trials, seed, t);
  } else {
    if (dim == 3) efficiency_cell<model::Full, 3>(s.samples, about_axis, span, noise, trials, seed, t);
    else efficiency_cell<model::Full, 2>(s.samples, about_axis, span, noise, trials, seed, t);
  }
  return t;
}

/// 1. Efficiency: the b/CR table (printed, refine.csv) and its targets.
nlohmann::json refine_efficiency(const Settings& s, int trials, bool& ok) {
  std::printf("\n== Refinement (refine.hpp) against the Cramer-Rao bound: hard-iron RMSE / CRLB ==\n");
  std::printf("F = %.1f G; %d samples; %d trials per cell; 'pole': caps about random poles (2-D: arcs from a random start), "
              "'axis': about a random sensor axis (2-D: from heading 0)\n", kF, s.samples, trials);
  std::printf("%-5s %-4s %-6s %-5s %5s | %8s %8s %9s | %10s | %s\n", "model", "dim", "cover", "about", "noise", "two-step",
              "refined", "sigma/CR", "from truth", "refine failed where two-step ok");
  std::ofstream csv(out_path(s, "refine.csv"));
  csv << "model,dim,coverage_deg,about,noise_frac,trials,bound_ok,two_step_b_over_crlb,refined_b_over_crlb,"
         "reported_sigma_over_crlb,refined_from_truth_b_over_crlb,refine_failed_where_two_step_ok\n";
  nlohmann::json rows = nlohmann::json::array();
  double worst_axis = 0, worst_full = 0;
  int failed = 0;
  std::uint64_t k = 0;
  for (int model = 0; model < 2; ++model) {
    for (int dim : {3, 2}) {
      const double spans3[] = {180.0, 90.0, 45.0}, spans2[] = {360.0, 180.0, 120.0};
      const int nspans = model == 0 ? 3 : 2;
      for (int si = 0; si < nspans; ++si) {
        const double span = dim == 3 ? spans3[si] : spans2[si];
        for (bool about_axis : {false, true}) {
          for (double noise : grid::kNoise) {
            const std::uint64_t seed = s.seed + 880000 + 1000 * k++;
            const EffTally t = efficiency_of(s, model, dim, span, about_axis, noise, trials, seed);
            const double r2 = ratio(t.e_two, t.ok_two, t.crlb, t.bound_ok);
            const double rr = ratio(t.e_ref, t.ok_ref, t.crlb, t.bound_ok);
            const double rs = ratio(t.sigma_ref, t.ok_ref, t.crlb, t.bound_ok);
            const double rt = ratio(t.e_truth, t.ok_truth, t.crlb, t.bound_ok);
            char cover[16];
            std::snprintf(cover, sizeof cover, "%s%.0f", dim == 3 ? "cap" : "arc", span);
            const char* name = model == 0 ? "axis" : "full";
            std::printf("%-5s %-4d %-6s %-5s %5.1f | %8.2f %8.2f %9.2f | %10.2f | %d\n", name, dim, cover,
                        about_axis ? "axis" : "pole", 100 * noise, r2, rr, rs, rt, t.ref_failed_where_two_ok);
            csv << name << "," << dim << "," << span << "," << (about_axis ? "axis" : "pole") << "," << noise << ","
                << t.trials << "," << t.bound_ok << "," << r2 << "," << rr << "," << rs << "," << rt << ","
                << t.ref_failed_where_two_ok << "\n";
            rows.push_back({{"model", name}, {"dim", dim}, {"coverage_deg", span},
                            {"about", about_axis ? "axis" : "pole"}, {"noise_frac", noise},
                            {"trials", t.trials}, {"two_step_b_over_crlb", r2},
                            {"refined_b_over_crlb", rr}, {"reported_sigma_over_crlb", rs},
                            {"refined_from_truth_b_over_crlb", rt},
                            {"refine_failed_where_two_step_ok", t.ref_failed_where_two_ok}});
            if (t.ok_ref > 0 && !std::isfinite(rr)) ok = false;
            if (std::isfinite(rr)) (model == 0 ? worst_axis : worst_full) = std::max(model == 0 ? worst_axis : worst_full, rr);
            failed += t.ref_failed_where_two_ok;
          }
        }
      }
    }
  }
  std::printf("targets: refined axis <= 1.1x CRLB on every cell  %s (worst %.2f), never failing where the two-step "
              "succeeds  %s (%d failures) | refined full on full and 90-degree coverage <= 1.1x  %s (worst %.2f)\n",
              pass_or_miss(worst_axis <= 1.1), worst_axis, pass_or_miss(failed == 0), failed,
              pass_or_miss(worst_full <= 1.1), worst_full);
  return {{"rows", rows},
          {"targets", {{"axis_worst", worst_axis}, {"full_worst", worst_full}, {"failures", failed}}}};
}

/// Squared hard-iron errors summed over the robustness trials of one cell.
struct SpikeTally {
  double e[6] = {0, 0, 0, 0, 0, 0};  // clean, two-step spiky, refined spiky, huber, cauchy
  double ec[2] = {0, 0};             // huber, cauchy on the clean samples
  int used = 0;
};

/// One robustness cell: `rtrials` trials of N = n samples on caps of `span` about random poles,
/// a fraction `frac` of them spiked.
SpikeTally spike_cell(int rtrials, int n, double noise, double span, double frac, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  SpikeTally st;
  auto& e = st.e;
  auto& ec = st.ec;
  int& used = st.used;
  for (int t = 0; t < rtrials; ++t) {
    const auto truth = grid::axis_truth<3>(kF, rng);
    const auto u = grid::cap_about_random_pole(n, span, rng);
    const Eigen::Matrix3Xd h = sim::readings<double, 3>(truth, kF, noise * kF, u, rng);
    Eigen::Matrix3Xd hs = h;
    std::uniform_real_distribution<double> mag(0.05, 0.2);  // 5,000-20,000 nT in gauss
    std::uniform_int_distribution<Eigen::Index> which(0, n - 1);
    const int spikes = int(frac * n);
    for (int q = 0; q < spikes; ++q) hs.col(which(rng)) += mag(rng) * sim::random_unit_vector(rng);
    TwoStepOptions<double> o;
    o.field_strength = kF;
    RefineOptions<double> plain, hub, cau;
    hub.loss = Loss::Huber;
    cau.loss = Loss::Cauchy;
    const auto c = refined_fit<model::Axis>(h, o, plain);
    const auto two = TwoStep<double, 3, model::Axis>().fit(hs, o);
    const auto p = refined_fit<model::Axis>(hs, o, plain);
    const auto rh = refined_fit<model::Axis>(hs, o, hub);
    const auto rc = refined_fit<model::Axis>(hs, o, cau);
    const auto ch = refined_fit<model::Axis>(h, o, hub);
    const auto cc = refined_fit<model::Axis>(h, o, cau);
    if (!c.ok() || !two.ok() || !p.ok() || !rh.ok() || !rc.ok() || !ch.ok() || !cc.ok()) continue;
    ++used;
    auto err = [&](const auto& f) { return (f.calibration.hard_iron() - truth.hard_iron()).squaredNorm(); };
    e[0] += err(c);
    e[1] += err(two);
    e[2] += err(p);
    e[3] += err(rh);
    e[4] += err(rc);
    ec[0] += err(ch);
    ec[1] += err(cc);
  }
  return st;
}

/// 2. Robustness: the spikes' table and its targets.
nlohmann::json refine_robustness(const Settings& s, int trials, bool& ok) {
  const int rtrials = s.mode == Mode::Smoke ? 2 : trials / 2;
  const int n = 1000;
  const double noise = 0.005;
  std::printf("\n== Refinement with spikes: hard-iron RMSE (mG), 3-D axis model, caps about random poles, "
              "%.1f %% noise, N = %d, %d trials ==\n", 100 * noise, n, rtrials);
  std::printf("%-6s %6s | %7s %8s %8s %8s %8s | %7s %7s | %9s %9s\n", "cover", "spikes", "clean", "two-step",
              "refined", "huber", "cauchy", "hub/cln", "cau/cln", "cln hub", "cln cau");
  nlohmann::json rrows = nlohmann::json::array();
  double worst_spiky = 0, worst_clean = 0;
  std::uint64_t kk = 0;
  for (double span : {180.0, 90.0}) {
    for (double frac : {0.02, 0.05}) {
      const SpikeTally st = spike_cell(rtrials, n, noise, span, frac, s.seed + 990000 + 1000 * kk++);
      const auto& e = st.e;
      const auto& ec = st.ec;
      const int used = st.used;
      auto rms = [&](double v) { return used ? 1000 * std::sqrt(v / used) : std::nan(""); };
      const double hub_ratio = rms(e[3]) / rms(e[0]), cau_ratio = rms(e[4]) / rms(e[0]);
      const double hub_clean = rms(ec[0]) / rms(e[0]), cau_clean = rms(ec[1]) / rms(e[0]);
      char cover[16];
      std::snprintf(cover, sizeof cover, "cap%.0f", span);
      std::printf("%-6s %5.0f%% | %7.3f %8.3f %8.3f %8.3f %8.3f | %7.2f %7.2f | %9.2f %9.2f\n", cover, 100 * frac,
                  rms(e[0]), rms(e[1]), rms(e[2]), rms(e[3]), rms(e[4]), hub_ratio, cau_ratio, hub_clean, cau_clean);
      rrows.push_back({{"coverage_deg", span}, {"spike_frac", frac}, {"trials", used},
                       {"clean_mG", rms(e[0])}, {"two_step_spiky_mG", rms(e[1])},
                       {"refined_spiky_mG", rms(e[2])}, {"huber_spiky_mG", rms(e[3])},
                       {"cauchy_spiky_mG", rms(e[4])}, {"huber_clean_over_plain", hub_clean},
                       {"cauchy_clean_over_plain", cau_clean}});
      if (used == 0) ok = false;
      worst_spiky = std::max({worst_spiky, hub_ratio, cau_ratio});
      worst_clean = std::max({worst_clean, hub_clean, cau_clean});
    }
  }
  std::printf("targets: robust with spikes within 2x of the clean fit  %s (worst %.2f) | robust on clean samples "
              "within 10 %% of plain  %s (worst %.2f)\n",
              pass_or_miss(worst_spiky <= 2.0), worst_spiky, pass_or_miss(worst_clean <= 1.1), worst_clean);
  return {{"rows", rrows}, {"targets", {{"spiky_worst", worst_spiky}, {"clean_worst", worst_clean}}}};
}

/// The sample buffer's log: 20 % of `n` directions on a 90-degree cap about `pole`, 80 % within
/// 10 degrees of a direction 60 degrees from it, shuffled together.
Eigen::Matrix3Xd dwelling_directions(int n, const Eigen::Vector3d& pole, std::mt19937_64& rng) {
  const int spread = n / 5;
  Eigen::Matrix3Xd ordered(3, n);
  ordered.leftCols(spread) = sim::cap_directions(spread, 90.0, rng, pole);
  // The dwell: within 10 degrees of a direction 60 degrees from the pole.
  const Eigen::Vector3d side = pole.unitOrthogonal();
  const Eigen::Vector3d dwell = (std::cos(1.047) * pole + std::sin(1.047) * side).normalized();
  ordered.rightCols(n - spread) = sim::cap_directions(n - spread, 10.0, rng, dwell);
  // Interleave: the dwell is spread through the log, not at its end.
  std::vector<Eigen::Index> order(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) order[static_cast<std::size_t>(i)] = i;
  std::shuffle(order.begin(), order.end(), rng);
  Eigen::Matrix3Xd u(3, n);
  for (Eigen::Index i = 0; i < n; ++i) u.col(i) = ordered.col(order[static_cast<std::size_t>(i)]);
  return u;
}

/// 4. Sample buffer: the refinement on all samples, a SampleBuffer<300>, the last 300 and 300 at
/// random, against the bound of all samples.
nlohmann::json refine_buffer(const Settings& s, int trials, bool& ok) {
  const int btrials = s.mode == Mode::Smoke ? 2 : std::max(10, trials / 4);
  const int n = 20000;
  constexpr int kCap = 300;
  std::mt19937_64 rng(s.seed + 997000);
  double e[4] = {0, 0, 0, 0}, bound_sum = 0;
  int used = 0, cells = 0;
  for (int t = 0; t < btrials; ++t) {
    const auto truth = grid::axis_truth<3>(kF, rng);
    const Eigen::Vector3d pole = sim::random_unit_vector(rng);
    const Eigen::Matrix3Xd u = dwelling_directions(n, pole, rng);
    const Eigen::Matrix3Xd h = sim::readings<double, 3>(truth, kF, 0.005 * kF, u, rng);
    const auto bound = crlb<model::Axis>(truth, kF, 0.005 * kF, u);
    if (!bound.ok()) continue;
    TwoStepOptions<double> o;
    o.field_strength = kF;
    SampleBuffer<double, 3, kCap> buffer;
    for (Eigen::Index i = 0; i < n; ++i) buffer.add(h.col(i));
    std::uniform_int_distribution<Eigen::Index> pick(0, n - 1);
    Eigen::Matrix3Xd random(3, kCap);
    for (int i = 0; i < kCap; ++i) random.col(i) = h.col(pick(rng));
    const Eigen::Matrix3Xd last = h.rightCols(kCap);
    const Eigen::Matrix3Xd held = buffer.samples();
    const auto fa = refined_fit<model::Axis>(h, o);
    const auto fb = refined_fit<model::Axis>(held, o);
    const auto fl = refined_fit<model::Axis>(last, o);
    const auto fr = refined_fit<model::Axis>(random, o);
    auto err = [&](const auto& f) {
      return f.ok() ? (f.calibration.hard_iron() - truth.hard_iron()).squaredNorm()
                    : std::numeric_limits<double>::infinity();
    };
    e[0] += err(fa);
    e[1] += err(fb);
    e[2] += err(fl);
    e[3] += err(fr);
    bound_sum += bound.hard_iron_trace();
    cells += buffer.cells_occupied();
    ++used;
  }
  auto r = [&](double v) { return used ? std::sqrt(v / bound_sum) : std::nan(""); };
  std::printf("\n== Refinement on a fixed-capacity SampleBuffer<300>: 20,000 samples, 80 %% dwelling within 10 deg of "
              "one attitude, the rest on a 90-degree cap; 0.5 %% noise, %d trials; b/CR against the bound of all "
              "samples ==\n", used);
  std::printf("all samples %.2f | SampleBuffer<300> %.2f (%.1f cells of 72 held) | last 300 %.2f | 300 at random %.2f\n",
              r(e[0]), r(e[1]), used ? double(cells) / used : 0.0, r(e[2]), r(e[3]));
  if (used == 0 || !std::isfinite(r(e[1]))) ok = false;
  return {{"trials", used}, {"all", r(e[0])}, {"buffer_300", r(e[1])}, {"last_300", r(e[2])},
          {"random_300", r(e[3])}};
}

/// 3. Cost: the two-step, the refinement from it and the robust refined_fit on 10^4 samples.
nlohmann::json refine_cost(const Settings& s, bool& ok) {
  std::mt19937_64 rng(s.seed + 995000);
  const int n = 10000;
  const auto truth = grid::axis_truth<3>(kF, rng);
  const auto soft = grid::soft_truth<3>(kF, rng);
  const auto u = grid::cap_about_random_pole(n, 90.0, rng);
  const Eigen::Matrix3Xd ha = sim::readings<double, 3>(truth, kF, 0.005 * kF, u, rng);
  const Eigen::Matrix3Xd hf = sim::readings<double, 3>(soft, kF, 0.005 * kF, u, rng);
  TwoStepOptions<double> o;
  o.field_strength = kF;
  const int reps = s.mode == Mode::Smoke ? 1 : (s.mode == Mode::Full ? 30 : 10);
  std::printf("\n== Refinement cost: 10^4 samples, 3-D double, 90-degree cap, 0.5 %% noise (best of %d) ==\n", reps);
  nlohmann::json crows = nlohmann::json::array();
  double worst = 0;
  auto time_model = [&](auto tag, const Eigen::Matrix3Xd& h, const char* name) {
    using M = decltype(tag);
    TwoStep<double, 3, M> solver;
    FitResult<double, 3, M> start, ref, rob;
    const double t_two = best_seconds(reps, [&] { start = solver.fit(h, o); });
    const double t_ref = best_seconds(reps, [&] { ref = refine<M>(h, start); });
    RefineOptions<double> ro;
    ro.loss = Loss::Cauchy;
    const double t_rob = best_seconds(reps, [&] { rob = refined_fit<M>(h, o, ro); });
    const double x = t_ref / t_two;
    std::printf("%-5s two-step %7.3f ms | refine %7.3f ms (%d iterations, %s) = %5.2fx | robust refined_fit %7.3f ms "
                "(%d reweightings, %d iterations) = %5.2fx\n",
                name, 1e3 * t_two, 1e3 * t_ref, ref.refinement.iterations, to_string(ref.refinement.termination), x,
                1e3 * t_rob, rob.refinement.start_reweightings, rob.refinement.iterations, t_rob / t_two);
    crows.push_back({{"model", name}, {"two_step_ms", 1e3 * t_two}, {"refine_ms", 1e3 * t_ref},
                     {"iterations", ref.refinement.iterations}, {"refine_over_two_step", x},
                     {"robust_ms", 1e3 * t_rob}});
    if (!ref.ok() || !rob.ok()) ok = false;
    worst = std::max(worst, x);
  };
  time_model(model::Axis{}, ha, "axis");
  time_model(model::Full{}, hf, "full");
  std::printf("target: refinement of 10^4 samples < 5x the two-step's time  %s (worst %.2fx)\n", pass_or_miss(worst < 5.0),
              worst);

  // RefineOptions::threads: one thread against every hardware thread, on a large set.
  const int big = s.mode == Mode::Smoke ? 100000 : 1000000;
  const int hw = static_cast<int>(std::thread::hardware_concurrency());
  const auto ub = grid::cap_about_random_pole(big, 90.0, rng);
  const Eigen::Matrix3Xd hb = sim::readings<double, 3>(soft, kF, 0.005 * kF, ub, rng);
  const int treps = s.mode == Mode::Full ? 7 : 3;
  std::printf("\n== Refinement threads: %d samples, axis and full models on a soft-iron truth, one thread against %d (best of %d) ==\n", big, hw,
              treps);
  nlohmann::json trows = nlohmann::json::array();
  double least = std::numeric_limits<double>::infinity();
  auto time_threads = [&](auto tag, const char* name) {
    using M = decltype(tag);
    TwoStep<double, 3, M> solver;
    const FitResult<double, 3, M> start = solver.fit(hb, o);
    RefineOptions<double> one, all;
    one.threads = 1;
    all.threads = 0;
    FitResult<double, 3, M> r1, ra;
    const double t1 = best_seconds(treps, [&] { r1 = refine<M>(hb, start, one); });
    const double ta = best_seconds(treps, [&] { ra = refine<M>(hb, start, all); });
    const double diff = (r1.calibration.hard_iron() - ra.calibration.hard_iron()).cwiseAbs().maxCoeff() / kF;
    std::printf("%-5s one thread %8.2f ms | %d threads %8.2f ms = %.2fx | hard iron apart by %.1e of the field\n", name,
                1e3 * t1, hw, 1e3 * ta, t1 / ta, diff);
    trows.push_back({{"model", name}, {"one_thread_ms", 1e3 * t1}, {"all_threads_ms", 1e3 * ta},
                     {"speedup", t1 / ta}, {"hard_iron_difference", diff}});
    if (!r1.ok() || !ra.ok() || !(diff < 1e-9)) ok = false;
    least = std::min(least, t1 / ta);
  };
  time_threads(model::Axis{}, "axis");
  time_threads(model::Full{}, "full");
  if (hw >= 2)
    std::printf("target: refinement of %d samples on %d threads >= 1.7x one thread  %s (least %.2fx)\n", big, hw,
                pass_or_miss(least >= 1.7), least);
  return {{"rows", crows},
          {"worst_ratio", worst},
          {"threads", {{"samples", big}, {"hardware_threads", hw}, {"rows", trows}, {"least_speedup", least}}}};
}

}  // namespace

nlohmann::json run_refine(const Settings& s, bool& ok) {
  const int trials = refine_trials(s);
  nlohmann::json out;
  out["efficiency"] = refine_efficiency(s, trials, ok);
  out["robust"] = refine_robustness(s, trials, ok);
  out["buffer"] = refine_buffer(s, trials, ok);
  if (s.speed) out["cost"] = refine_cost(s, ok);
  return out;
}

}  // namespace magcal::bench
