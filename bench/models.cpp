// magcal benchmark: the calibration models and automatic choice on the random-pole grid.
//
// A user's motion points anywhere, so every cell draws, per trial, a cap of field directions
// about a random pole (3-D; half-angle 180 = full sphere, 90, 45 degrees) or an arc of heading
// from a random start (2-D; 360, 180, 120 degrees), and one of two truths:
// - axis: hard iron uniform in [-F, F] per axis, scale factors uniform in [0.85, 1.15];
// - soft: the same hard iron and a symmetric A with diagonal in [0.8, 1.2], off-diagonal up to
//   0.1, eigenvalues in [0.8, 1.2] (sim::random_soft_iron_truth).
// F = 0.5 G, noise 0.5 % and 2 % of F per axis, `samples` readings per trial. Methods: the axis
// and full models (R known), each the two-step refined by maximum likelihood (refine.hpp), as
// auto_fit() makes its candidates, and auto_fit()'s choice among them (F test on the refined
// costs). The Cramer-Rao bound is that of the truth's own model (axis or full, crlb.hpp) at the
// truth; b/CR is the hard-iron RMSE over it.
// Targets (printed PASS/MISS): the full model on a full sphere within 1.2x its bound; on axis
// truths auto picks the axis model in >= 90 % of the trials whose axis bound is finite; on soft
// truths with coverage of 90 degrees or more it picks full in >= 95 %; auto's hard-iron RMSE
// never above 1.5x the better of axis and full, per cell.
#include "bench.hpp"
#include "grid.hpp"

#include "magcal/fit/auto_fit.hpp"
#include "magcal/fit/crlb.hpp"
#include "magcal/baseline/simulation.hpp"
#include "magcal_instances.hpp"  // auto_fit and crlb, compiled once (instances/)

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <string>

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

}  // namespace magcal::bench
