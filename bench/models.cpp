// magcal benchmark: the calibration models and automatic choice on the random-pole grid.
//
// A user's motion points anywhere, so every cell draws, per trial, a cap of field directions
// about a random pole (3-D; half-angle 180 = full sphere, 90, 45 degrees) or an arc of heading
// from a random start (2-D; 360, 180, 120 degrees), and one of two truths:
// - axis: hard iron uniform in [-F, F] per axis, scale factors uniform in [0.85, 1.15];
// - soft: the same hard iron and a symmetric A with diagonal in [0.8, 1.2], off-diagonal up to
//   0.1, eigenvalues in [0.8, 1.2] (sim::random_soft_iron_truth).
// F = 0.5 G, noise 0.5 % and 2 % of F per axis, `samples` readings per trial. Methods: the axis
// and full models (R known) as auto_fit() makes its candidates with its defaults (the two-step
// refined by MAP under the physical prior, the spike test), and auto_fit()'s choice among them
// (the evidence). The Cramer-Rao bound is that of the truth's own model (axis or full, crlb.hpp) at the
// truth; b/CR is the hard-iron RMSE over it.
// Targets (printed PASS/MISS): the full model on a full sphere within 1.2x its bound; on axis
// truths auto picks the axis model in >= 90 % of the trials whose axis bound is finite; on soft
// truths with coverage of 90 degrees or more it picks full in >= 95 %; auto's hard-iron RMSE
// never above 1.5x the better of axis and full, per cell.
#include "bench.hpp"
#include "grid.hpp"
#include "trust.hpp"

#include "magcal/fit/auto_fit.hpp"
#include "magcal/fit/crlb.hpp"
#include "magcal/baseline/simulation.hpp"
#include "magcal/fit/two_step.hpp"
#include "magcal_instances.hpp"  // auto_fit and crlb, compiled once (instances/)

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

namespace magcal::bench {
namespace {

constexpr double kF = grid::kField;  // 0.5 G

struct Tally {
  int trials = 0, bound_ok = 0;
  int pick[3] = {0, 0, 0};  // sphere, axis, full
  double e_axis = 0, e_full = 0, e_auto = 0, crlb = 0;  // summed squared errors / traces
  int ok_axis = 0, ok_full = 0, ok_auto = 0;
};

template <int Dim>
void cell(const Settings& s, bool soft, double span, double noise, int trials, std::uint64_t seed,
          Tally& t) {
  std::mt19937_64 rng(seed);
  for (int k = 0; k < trials; ++k) {
    const Calibration<double, Dim> truth = soft ? grid::soft_truth<Dim>(kF, rng) : grid::axis_truth<Dim>(kF, rng);
    Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
    if constexpr (Dim == 3) u = grid::cap_about_random_pole(s.samples, span, rng);
    else u = grid::arc_from_random_start(s.samples, span, rng);
    const auto h = sim::readings<double, Dim>(truth, kF, noise * kF, u, rng);
    AutoOptions<double> opt;
    opt.fit.field_strength = kF;
    const auto r = auto_fit<double, Dim>(h, opt);
    ++t.trials;
    double bound = 0;
    bool bound_ok = false;
    if (soft) {
      const auto b = crlb<model::Full>(truth, kF, noise * kF, u);
      bound_ok = b.ok();
      bound = b.hard_iron_trace();
    } else {
      const auto b = crlb<model::Axis>(truth, kF, noise * kF, u);
      bound_ok = b.ok();
      bound = b.hard_iron_trace();
    }
    if (!bound_ok || !std::isfinite(bound) || !(bound > 0)) continue;
    ++t.bound_ok;
    t.crlb += bound;
    auto err = [&](const Calibration<double, Dim>& c) {
      return (c.hard_iron() - truth.hard_iron()).squaredNorm();
    };
    if (r.axis.ok()) {
      t.e_axis += err(r.axis.calibration);
      ++t.ok_axis;
    }
    if (r.full.ok()) {
      t.e_full += err(r.full.calibration);
      ++t.ok_full;
    }
    if (r.ok()) {
      t.e_auto += err(r.calibration());
      ++t.ok_auto;
      ++t.pick[r.chosen == Model::Sphere ? 0 : (r.chosen == Model::Full ? 2 : 1)];
    }
  }
}

double rms_over_bound(double e, int n, double crlb, int nb) {
  if (n == 0 || nb == 0) return std::numeric_limits<double>::quiet_NaN();
  return std::sqrt((e / n) / (crlb / nb));
}

}  // namespace

nlohmann::json run_models(const Settings& s, bool& ok) {
  const int trials = s.trials > 0 ? s.trials : (s.mode == Mode::Smoke ? 4 : (s.mode == Mode::Full ? 400 : 100));
  std::printf("\n== Models on the random-pole grid: axis, full (both refined) and auto (hard-iron RMSE / CRLB of the truth's model) ==\n");
  std::printf("F = %.1f G; %d samples per trial; %d trials per cell; 3-D caps about random poles, 2-D arcs from random start headings\n",
              kF, s.samples, trials);
  std::printf("%-5s %-6s %5s %6s | %7s %7s %7s | %6s %6s %6s | %s\n", "truth", "cover", "noise", "CRLB_b",
              "axis", "full", "auto", "%sph", "%axis", "%full", "auto/best");
  std::printf("%-5s %-6s %5s %6s | %7s %7s %7s |\n", "", "", "%F", "mG", "b/CR", "b/CR", "b/CR");
  nlohmann::json rows = nlohmann::json::array();
  std::ofstream csv(out_path(s, "models.csv"));
  csv << "truth,dim,coverage_deg,noise_frac,trials,bound_ok,crlb_b_mG,axis_b_over_crlb,full_b_over_crlb,"
         "auto_b_over_crlb,pick_sphere,pick_axis,pick_full,auto_over_best\n";
  struct Target {
    int axis_trials = 0, axis_picks = 0, soft_trials = 0, soft_picks = 0;
    double worst_auto_over_best = 0, worst_full_sphere = 0;
  } target;
  std::uint64_t k = 0;
  for (int dim : {3, 2}) {
    const double spans3[] = {180.0, 90.0, 45.0}, spans2[] = {360.0, 180.0, 120.0};
    for (int si = 0; si < 3; ++si) {
      const double span = dim == 3 ? spans3[si] : spans2[si];
      for (double noise : {0.005, 0.02}) {
        for (bool soft : {false, true}) {
          Tally t;
          const std::uint64_t seed = s.seed + 777000 + 1000 * k++;
          if (dim == 3) cell<3>(s, soft, span, noise, trials, seed, t);
          else cell<2>(s, soft, span, noise, trials, seed, t);
          const double crlb_b = t.bound_ok ? std::sqrt(t.crlb / t.bound_ok / dim) : std::nan("");
          const double ra = rms_over_bound(t.e_axis, t.ok_axis, t.crlb, t.bound_ok);
          const double rf = rms_over_bound(t.e_full, t.ok_full, t.crlb, t.bound_ok);
          const double rt = rms_over_bound(t.e_auto, t.ok_auto, t.crlb, t.bound_ok);
          const double best = std::min(ra, rf);
          const double ratio = rt / best;
          const int picked = t.pick[0] + t.pick[1] + t.pick[2];
          auto pct = [&](int i) { return picked ? 100.0 * t.pick[i] / picked : std::nan(""); };
          char cover[16];
          std::snprintf(cover, sizeof cover, "%s%.0f", dim == 3 ? "cap" : "arc", span);
          std::printf("%-5s %-6s %5.1f %6.2f | %7.2f %7.2f %7.2f | %6.1f %6.1f %6.1f | %.2f\n",
                      soft ? "soft" : "axis", cover, 100 * noise, 1000 * crlb_b, ra, rf, rt, pct(0),
                      pct(1), pct(2), ratio);
          csv << (soft ? "soft" : "axis") << "," << dim << "," << span << "," << noise << "," << t.trials
              << "," << t.bound_ok << "," << 1000 * crlb_b << "," << ra << "," << rf << "," << rt << ","
              << pct(0) << "," << pct(1) << "," << pct(2) << "," << ratio << "\n";
          rows.push_back({{"truth", soft ? "soft" : "axis"}, {"dim", dim}, {"coverage_deg", span},
                          {"noise_frac", noise}, {"trials", t.trials}, {"bound_ok", t.bound_ok},
                          {"axis_b_over_crlb", ra}, {"full_b_over_crlb", rf}, {"auto_b_over_crlb", rt},
                          {"pick_sphere", t.pick[0]}, {"pick_axis", t.pick[1]}, {"pick_full", t.pick[2]}});
          if (!std::isfinite(rt) && t.ok_auto > 0) ok = false;
          if (std::isfinite(ratio)) target.worst_auto_over_best = std::max(target.worst_auto_over_best, ratio);
          if (soft && si == 0) target.worst_full_sphere = std::max(target.worst_full_sphere, rf);
          if (!soft) {
            target.axis_trials += picked;
            target.axis_picks += t.pick[1];
          } else if (si < 2) {  // coverage of 90 degrees or more (3-D) / 180 or more (2-D)
            target.soft_trials += picked;
            target.soft_picks += t.pick[2];
          }
        }
      }
    }
  }
  const double axis_rate = target.axis_trials ? 100.0 * target.axis_picks / target.axis_trials : 0;
  const double soft_rate = target.soft_trials ? 100.0 * target.soft_picks / target.soft_trials : 0;
  auto pm = [](bool pass) { return pass ? "PASS" : "MISS"; };
  std::printf("targets: full on a full sphere <= 1.2x CRLB  %s (worst %.2f) | auto picks axis on axis truths >= 90%%  %s (%.1f%%)\n"
              "         auto picks full on soft truths, coverage >= 90 deg (2-D: >= 180) >= 95%%  %s (%.1f%%) | "
              "auto <= 1.5x the better of axis and full  %s (worst %.2f)\n",
              pm(target.worst_full_sphere <= 1.2), target.worst_full_sphere, pm(axis_rate >= 90), axis_rate,
              pm(soft_rate >= 95), soft_rate, pm(target.worst_auto_over_best <= 1.5), target.worst_auto_over_best);
  return {{"rows", rows},
          {"targets",
           {{"full_sphere_worst", target.worst_full_sphere}, {"axis_pick_rate", axis_rate},
            {"soft_pick_rate", soft_rate}, {"auto_over_best_worst", target.worst_auto_over_best}}}};
}

namespace {

/// Median wall time of `reps` calls of f, in seconds.
template <typename F>
double median_seconds(int reps, F&& f) {
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    const auto a = std::chrono::steady_clock::now();
    f();
    t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count());
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

}  // namespace

nlohmann::json run_trust(const Settings& s, bool& ok) {
  using trust::Cell;
  using trust::Tally;
  const bool smoke = s.mode == Mode::Smoke;
  const int trials = s.trials > 0 ? s.trials : (smoke ? 3 : (s.mode == Mode::Full ? 100 : 20));
  std::vector<double> caps{180, 90, 60, 45, 30}, noises{0.005, 0.02}, spikes{0, 0.02, 0.05};
  std::vector<int> sizes{300, 1000, 3000};
  if (smoke) {
    caps = {180, 45};
    noises = {0.02};
    spikes = {0, 0.05};
    sizes = {300};
  }
  std::printf("\n== Trust: auto_fit()'s defaults (MAP candidates, evidence, spike test) against the fixed models, "
              "random-pole grid ==\n");
  std::printf("F = %.1f G; 3-D caps about random poles; axis and soft truths; spikes of 0.05-0.2 G in random "
              "directions; %d trials per cell.\nRMSEs over the trials where every fit is Ok; best = the better "
              "of the true and the axis model, MAP or ML; >5s = Ok with an axis beyond 5 reported sigmas\n",
              kF, trials);
  std::printf("%-5s %5s %5s %4s %4s | %5s %5s | %8s %6s %6s %7s | %4s %4s | %4s %4s %4s\n", "truth", "cap", "N",
              "%F", "%spk", "%ok", "%acc", "def mG", "/best", "MAP/ML", "/cln|pl", ">5s", ">10%", "%sph", "%axi",
              "%ful");
  std::ofstream csv(out_path(s, "trust.csv"));
  csv << "truth,cap_deg,samples,noise_frac,spike_frac,trials,common,ok,accepted,beyond_5_sigma,beyond_10_percent,"
         "spikes_found,pick_sphere,pick_axis,pick_full,defaults_mG,best_mG,axis_map_mG,axis_ml_mG,full_map_mG,"
         "full_ml_mG,plain_mG,clean_mG,crlb_mG,bayes_mG\n";
  nlohmann::json rows = nlohmann::json::array();
  struct {
    double worst_best = 0, worst_map_ml = 0, worst_spiky = 0, worst_clean = 0;
    int ok = 0, beyond5 = 0, accepted = 0, beyond10 = 0;
  } tg;
  auto mg = [](double v) { return 1000.0 * v; };
  auto nan_json = [](double v) -> nlohmann::json { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); };
  std::uint64_t k = 0;
  for (bool soft : {false, true})
    for (double cap : caps)
      for (int n : sizes)
        for (double noise : noises)
          for (double spk : spikes) {
            const Cell c{cap, n, noise, soft, spk, false};
            const Tally t = trust::run_cell(c, trials, s.seed + 9100000 + 1000 * k++);
            const double def = t.rmse(trust::kDefaults), best = t.best_reference();
            const double map_ml = t.rmse(t.true_map(soft)) / t.rmse(t.true_ml(soft));
            const double other = spk > 0 ? t.rmse(trust::kClean) : t.rmse(trust::kPlain);
            const double vs_other = def / other;
            tg.worst_best = std::max(tg.worst_best, def / best);
            if (spk == 0 && cap >= 90) tg.worst_map_ml = std::max(tg.worst_map_ml, map_ml);
            if (spk > 0) tg.worst_spiky = std::max(tg.worst_spiky, vs_other);
            if (spk == 0 && cap >= 60) tg.worst_clean = std::max(tg.worst_clean, vs_other);
            tg.ok += t.ok;
            tg.beyond5 += t.beyond_5_sigma;
            tg.accepted += t.accepted;
            tg.beyond10 += t.beyond_10_percent;
            const int picked = t.pick[0] + t.pick[1] + t.pick[2];
            auto pct = [](int a, int b) { return b ? 100.0 * a / b : std::nan(""); };
            std::printf("%-5s %5.0f %5d %4.1f %4.0f | %5.1f %5.1f | %8.3f %6.2f %6.3f %7.3f | %4d %4d | %4.0f %4.0f %4.0f\n",
                        soft ? "soft" : "axis", cap, n, 100 * noise, 100 * spk, pct(t.ok, t.trials),
                        pct(t.accepted, t.trials), mg(def), def / best, map_ml, vs_other, t.beyond_5_sigma,
                        t.beyond_10_percent, pct(t.pick[0], picked), pct(t.pick[1], picked), pct(t.pick[2], picked));
            csv << (soft ? "soft" : "axis") << "," << cap << "," << n << "," << noise << "," << spk << "," << t.trials
                << "," << t.common << "," << t.ok << "," << t.accepted << "," << t.beyond_5_sigma << ","
                << t.beyond_10_percent << "," << t.spikes_found << "," << t.pick[0] << "," << t.pick[1] << ","
                << t.pick[2] << "," << mg(def) << "," << mg(best) << "," << mg(t.rmse(trust::kAxisMap)) << ","
                << mg(t.rmse(trust::kAxisMl)) << "," << mg(t.rmse(trust::kFullMap)) << ","
                << mg(t.rmse(trust::kFullMl)) << "," << mg(t.rmse(trust::kPlain)) << ","
                << mg(t.rmse(trust::kClean)) << "," << mg(t.crlb_rms()) << "," << mg(t.bayes_rms()) << "\n";
            rows.push_back({{"truth", soft ? "soft" : "axis"}, {"cap_deg", cap}, {"samples", n},
                            {"noise_frac", noise}, {"spike_frac", spk}, {"trials", t.trials},
                            {"common", t.common}, {"ok", t.ok}, {"accepted", t.accepted},
                            {"beyond_5_sigma", t.beyond_5_sigma}, {"beyond_10_percent", t.beyond_10_percent},
                            {"spikes_found", t.spikes_found}, {"pick_sphere", t.pick[0]}, {"pick_axis", t.pick[1]},
                            {"pick_full", t.pick[2]}, {"defaults_mG", nan_json(mg(def))},
                            {"defaults_over_best", nan_json(def / best)}, {"map_over_ml", nan_json(map_ml)},
                            {"defaults_over_clean_or_plain", nan_json(vs_other)},
                            {"crlb_mG", nan_json(mg(t.crlb_rms()))}, {"bayes_mG", nan_json(mg(t.bayes_rms()))}});
            if (t.common > 0 && !std::isfinite(def)) ok = false;
          }

  // The cell the ML fit could not reach (45-degree cap about a sensor axis, 2 %, N = 300):
  // MAP against the posterior bound at the truth, ML against the CRLB.
  const int blocked_trials = smoke ? 6 : 5 * trials;
  const Tally bt = trust::run_cell(Cell{45, 300, 0.02, false, 0, true}, blocked_trials, s.seed + 9190000);
  const double map_bayes = bt.rmse(trust::kAxisMap) / bt.bayes_rms();
  const double ml_crlb = bt.rmse(trust::kAxisMl) / bt.crlb_rms();
  const double def_bayes = bt.rmse(trust::kDefaults) / bt.bayes_rms();
  std::printf("blocked cell (45-degree cap about a sensor axis, 2 %%, N = 300, axis truths, %d trials): axis MAP "
              "%.3f mG = %.2fx the posterior bound %.3f; defaults %.2fx; axis ML %.3f mG = %.2fx the CRLB %.3f\n",
              blocked_trials, mg(bt.rmse(trust::kAxisMap)), map_bayes, mg(bt.bayes_rms()), def_bayes,
              mg(bt.rmse(trust::kAxisMl)), ml_crlb, mg(bt.crlb_rms()));

  // Cost of the default path on 10^4 readings (90-degree cap about a random pole, 2 %, an axis
  // truth), clean and with 2 % spikes, against the full model's two-step.
  const int reps = smoke ? 1 : (s.mode == Mode::Full ? 11 : 5);
  std::mt19937_64 rng(s.seed + 9199000);
  const auto truth = grid::axis_truth<3>(kF, rng);
  const Eigen::Matrix3Xd u = grid::cap_about_random_pole(10000, 90.0, rng);
  const Eigen::Matrix3Xd h = sim::readings<double, 3>(truth, kF, 0.02 * kF, u, rng);
  Eigen::Matrix3Xd hs = h;
  trust::add_spikes(hs, 200, rng);
  AutoOptions<double> opt;
  opt.fit.field_strength = kF;
  double sink = 0;
  const double t_two = median_seconds(reps, [&] {
    sink += TwoStep<double, 3, model::Full>().fit(h, opt.fit).calibration.hard_iron()(0);
  });
  const double t_clean = median_seconds(reps, [&] { sink += auto_fit<double, 3>(h, opt).calibration().hard_iron()(0); });
  const double t_spiky = median_seconds(reps, [&] { sink += auto_fit<double, 3>(hs, opt).calibration().hard_iron()(0); });
  if (!std::isfinite(sink)) ok = false;
  std::printf("cost on 10^4 readings (90-degree cap, 2 %%; median of %d): full two-step %.2f ms; defaults %.2f ms "
              "(%.1fx) clean, %.2f ms (%.1fx) with 2 %% spikes\n",
              reps, 1e3 * t_two, 1e3 * t_clean, t_clean / t_two, 1e3 * t_spiky, t_spiky / t_two);

  auto pm = [](bool pass) { return pass ? "PASS" : "MISS"; };
  const double rate5 = tg.ok ? 100.0 * tg.beyond5 / tg.ok : 0;
  std::printf("targets: defaults <= 1.3x the better of the true and the axis model  %s (worst %.2f) | MAP <= 1.05x ML "
              "on caps >= 90 deg  %s (worst %.3f)\n"
              "         Ok beyond 5 sigma <= 0.5 %%  %s (%d of %d, %.2f %%) | accepted beyond 10 %% F: none  %s (%d of %d)\n"
              "         spikes: <= 2x the clean fit  %s (worst %.2f) | clean: <= 1.05x the plain fit, caps >= 60 deg  "
              "%s (worst %.3f)\n"
              "         blocked cell: MAP <= 1.1x the posterior bound  %s (%.2f; ML %.2fx the CRLB) | default path "
              "<= 8x the two-step  %s (%.1fx clean, %.1fx spiky)\n",
              pm(tg.worst_best <= 1.3), tg.worst_best, pm(tg.worst_map_ml <= 1.05), tg.worst_map_ml,
              pm(rate5 <= 0.5), tg.beyond5, tg.ok, rate5, pm(tg.beyond10 == 0), tg.beyond10, tg.accepted,
              pm(tg.worst_spiky <= 2), tg.worst_spiky, pm(tg.worst_clean <= 1.05), tg.worst_clean,
              pm(map_bayes <= 1.1), map_bayes, ml_crlb, pm(std::max(t_clean, t_spiky) / t_two <= 8),
              t_clean / t_two, t_spiky / t_two);
  return {{"rows", rows},
          {"trials", trials},
          {"blocked",
           {{"trials", blocked_trials}, {"axis_map_mG", nan_json(mg(bt.rmse(trust::kAxisMap)))},
            {"axis_ml_mG", nan_json(mg(bt.rmse(trust::kAxisMl)))}, {"bayes_mG", nan_json(mg(bt.bayes_rms()))},
            {"crlb_mG", nan_json(mg(bt.crlb_rms()))}, {"map_over_bayes", nan_json(map_bayes)},
            {"defaults_over_bayes", nan_json(def_bayes)}, {"ml_over_crlb", nan_json(ml_crlb)}}},
          {"cost", {{"samples", 10000}, {"reps", reps}, {"two_step_full_s", t_two}, {"defaults_clean_s", t_clean},
                    {"defaults_spiky_s", t_spiky}}},
          {"targets",
           {{"defaults_over_best_worst", tg.worst_best}, {"map_over_ml_worst", tg.worst_map_ml},
            {"ok", tg.ok}, {"beyond_5_sigma", tg.beyond5}, {"accepted", tg.accepted},
            {"beyond_10_percent", tg.beyond10}, {"spiky_over_clean_worst", tg.worst_spiky},
            {"clean_over_plain_worst", tg.worst_clean}}}};
}

}  // namespace magcal::bench
