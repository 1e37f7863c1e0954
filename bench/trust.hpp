// The trust study's grid (issue 32): what auto_fit() with its defaults (the MAP candidates, the
// evidence, the spike test) gives on the random-pole grid, against the fixed models fitted by
// MAP and by maximum likelihood on the same readings, and whether its reported sigma and its
// gates can be believed. bench/models.cpp prints the tables and the PASS/MISS targets;
// tests/test_auto.cpp runs the same cells on a small seeded grid.
//
// Build-internal, header-only (like grid.hpp): neither installed nor exported.
#pragma once

#include "grid.hpp"

#include "magcal/baseline/simulation.hpp"
#include "magcal/fit/auto_fit.hpp"
#include "magcal/fit/crlb.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>

namespace magcal::bench::trust {

/// One cell of the grid: 3-D readings on a cap of `cap_deg` about a random pole (or about a
/// sensor axis drawn at random), `samples` of them, noise `noise` x F per axis, an axis or a
/// soft truth (grid.hpp), a fraction `spikes` of the readings spiked by 0.05-0.2 G (10-40 % of
/// F) in random directions.
struct Cell {
  double cap_deg = 180.0;
  int samples = 300;
  double noise = 0.02;
  bool soft = false;
  double spikes = 0.0;
  bool about_sensor_axis = false;
};

/// The fits compared in a cell (hard-iron errors summed over the trials where all are Ok).
enum Method : int {
  kDefaults,  ///< auto_fit() with its defaults, on the cell's readings
  kAxisMap,   ///< the axis model, MAP (auto_fit()'s candidate)
  kAxisMl,    ///< the axis model, maximum likelihood (model_fit(), the prior off)
  kFullMap,   ///< the full model, MAP (soft truths: the true model)
  kFullMl,    ///< the full model, maximum likelihood (soft truths)
  kPlain,     ///< auto_fit() without the spike test (clean cells)
  kClean,     ///< auto_fit() with its defaults on the same readings before the spikes
  kMethods
};

struct Tally {
  int trials = 0;
  int common = 0;  ///< trials where every fit the cell makes is Ok: the RMSEs' trials
  std::array<double, kMethods> se{};  ///< squared hard-iron errors over the common trials
  std::array<bool, kMethods> made{};  ///< fits the cell makes
  int ok = 0;        ///< the defaults' Status::Ok
  int accepted = 0;  ///< Ok and every gate passed (quality Accept)
  int beyond_5_sigma = 0;     ///< Ok, some axis more than 5 reported sigmas off
  int beyond_10_percent = 0;  ///< accepted, |hard-iron error| > 10 % of F
  int spikes_found = 0;       ///< the defaults' spike test fired
  std::array<int, 3> pick{};  ///< the defaults' choice: sphere, axis, full
  int bound_ok = 0;           ///< trials whose bounds are Ok
  double crlb_trace = 0;      ///< the truth's model's CRLB, hard-iron trace, summed
  double bayes_trace = 0;     ///< the posterior bound at the truth (CRLB information + prior's)

  double rmse(Method m) const {
    return common > 0 && made[m] ? std::sqrt(se[m] / common) : std::numeric_limits<double>::quiet_NaN();
  }
  /// The true model's fit (axis or full) and the better of it and the axis model, MAP or ML.
  Method true_map(bool soft) const { return soft ? kFullMap : kAxisMap; }
  Method true_ml(bool soft) const { return soft ? kFullMl : kAxisMl; }
  double best_reference() const {
    double b = std::numeric_limits<double>::infinity();
    for (Method m : {kAxisMap, kAxisMl, kFullMap, kFullMl})
      if (made[m]) b = std::min(b, rmse(m));
    return b;
  }
  double crlb_rms() const {
    return bound_ok ? std::sqrt(crlb_trace / bound_ok) : std::numeric_limits<double>::quiet_NaN();
  }
  double bayes_rms() const {
    return bound_ok ? std::sqrt(bayes_trace / bound_ok) : std::numeric_limits<double>::quiet_NaN();
  }
};

/// The hard-iron traces of the truth's model's bound at the truth: the CRLB and the posterior
/// bound (the CRLB's information plus the physical prior's, RefinePrior::physical(), in the
/// bound's layout [b; diag(A); upper off-diagonal of A]). False when the CRLB is not Ok.
template <typename Model>
bool bounds(const Calibration<double, 3>& truth, double field, double sigma, const Eigen::Matrix3Xd& u,
            double& crlb_trace, double& bayes_trace) {
  const auto b = crlb<Model>(truth, field, sigma, u);
  if (!b.ok()) return false;
  crlb_trace = b.hard_iron_trace();
  const RefinePrior<double> p = RefinePrior<double>::physical();
  auto info = b.information;
  for (int i = 0; i < info.rows(); ++i) {
    const double sd = i < 3 ? p.hard_iron * field : (i < 6 ? p.scale : p.cross);
    info(i, i) += 1.0 / (sd * sd);
  }
  const auto post = info.ldlt().solve(decltype(info)::Identity());
  bayes_trace = post.diagonal().template head<3>().sum();
  return std::isfinite(crlb_trace) && std::isfinite(bayes_trace);
}

/// Moves `count` readings of `h`, drawn with replacement, by 0.05-0.2 G each in a random
/// direction (bench/refine.cpp's spikes).
inline void add_spikes(Eigen::Matrix3Xd& h, int count, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> mag(0.05, 0.2);
  std::uniform_int_distribution<Eigen::Index> which(0, h.cols() - 1);
  for (int q = 0; q < count; ++q) h.col(which(rng)) += mag(rng) * sim::random_unit_vector(rng);
}

/// `trials` trials of one cell from `seed`; per trial, in this order: the truth, the cap's
/// pole and directions, the readings, the spikes.
inline Tally run_cell(const Cell& c, int trials, std::uint64_t seed) {
  constexpr double kF = grid::kField;
  std::mt19937_64 rng(seed);
  Tally t;
  const bool spiky = c.spikes > 0;
  t.made[kDefaults] = t.made[kAxisMap] = t.made[kAxisMl] = true;
  t.made[kFullMap] = t.made[kFullMl] = c.soft;
  t.made[kPlain] = !spiky;
  t.made[kClean] = spiky;
  AutoOptions<double> opt;
  opt.fit.field_strength = kF;
  AutoOptions<double> ml = opt;
  ml.refinement.prior.enabled = false;
  AutoOptions<double> plain = opt;
  plain.spikes.detect = false;
  for (int k = 0; k < trials; ++k) {
    const Calibration<double, 3> truth = c.soft ? grid::soft_truth<3>(kF, rng) : grid::axis_truth<3>(kF, rng);
    const Eigen::Vector3d pole = c.about_sensor_axis ? grid::random_sensor_axis(rng) : sim::random_unit_vector(rng);
    const Eigen::Matrix3Xd u = sim::cap_directions(c.samples, c.cap_deg, rng, pole);
    const Eigen::Matrix3Xd h = sim::readings<double, 3>(truth, kF, c.noise * kF, u, rng);
    Eigen::Matrix3Xd hs = h;
    if (spiky) add_spikes(hs, int(c.spikes * c.samples), rng);
    ++t.trials;
    const auto r = auto_fit<double, 3>(hs, opt);
    const auto axis_ml = model_fit<model::Axis, double, 3>(hs, ml);
    FitResult<double, 3, model::Full> full_ml;
    if (c.soft) full_ml = model_fit<model::Full, double, 3>(hs, ml);
    AutoFitResult<double, 3> other;
    if (spiky) other = auto_fit<double, 3>(h, opt);
    else other = auto_fit<double, 3>(hs, plain);

    const Eigen::Vector3d b = truth.hard_iron();
    auto err = [&](const Calibration<double, 3>& cal) { return (cal.hard_iron() - b).squaredNorm(); };
    if (r.ok()) {
      ++t.ok;
      ++t.pick[r.chosen == Model::Sphere ? 0 : (r.chosen == Model::Full ? 2 : 1)];
      const Eigen::Vector3d e = r.calibration().hard_iron() - b;
      const Eigen::Vector3d sg = r.visit([](const auto& x) { return x.hard_iron_sigma(); });
      t.beyond_5_sigma += (e.array().abs() > 5.0 * sg.array()).any() ? 1 : 0;
      if (r.quality.accepted()) {
        ++t.accepted;
        t.beyond_10_percent += e.norm() > 0.1 * kF ? 1 : 0;
      }
      t.spikes_found += r.spikes.found() ? 1 : 0;
    }
    double ct = 0, bt = 0;
    const bool bound = c.soft ? bounds<model::Full>(truth, kF, c.noise * kF, u, ct, bt)
                              : bounds<model::Axis>(truth, kF, c.noise * kF, u, ct, bt);
    if (bound) {
      ++t.bound_ok;
      t.crlb_trace += ct;
      t.bayes_trace += bt;
    }
    const bool all_ok = r.ok() && r.axis.ok() && axis_ml.ok() && other.ok() &&
                        (!c.soft || (r.full.ok() && full_ml.ok()));
    if (!all_ok) continue;
    ++t.common;
    t.se[kDefaults] += err(r.calibration());
    t.se[kAxisMap] += err(r.axis.calibration);
    t.se[kAxisMl] += err(axis_ml.calibration);
    if (c.soft) {
      t.se[kFullMap] += err(r.full.calibration);
      t.se[kFullMl] += err(full_ml.calibration);
    }
    t.se[spiky ? kClean : kPlain] += err(other.calibration());
  }
  return t;
}

}  // namespace magcal::bench::trust
