// Float against double (issue 5, part 6): on the benchmark's grid, the float estimators stay
// within a stated tolerance of the double ones fed the same readings (the double readings
// rounded to float).
//
// Grid, bench/accuracy.cpp's (bench/grid.hpp): F = 0.5 (gauss), noise sigma per axis 0.1 %,
// 0.5 %, 2 % of F, hard iron up to 0.1 F and 1 F per axis, scale factors in [0.85, 1.15]; 3-D
// directions on a full sphere, a 90-degree and a 45-degree cap (half-angles), 2-D level swings
// of 360 and 120 degrees; 300 readings per trial, kTrials trials per cell, seed of cell
// k = 7700 + 100 k.
//
// Measured: for each estimator (batch two-step, streaming accumulator, EKF from a "know nothing"
// start), the largest |b_float - b_double| / F (hard iron, per axis) and |s_float - s_double|
// (scale factors 1 + sf) over every trial in which both precisions returned Ok, and how often
// one precision returned Ok and the other did not. docs/reliability.md quotes the figures.
#include "catch.hpp"
#include "test_support.hpp"

#include <magcal/baseline/ekf.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

using namespace magcal;

namespace {

// The benchmark's grid (bench/grid.hpp): F, the coverages, noise levels and hard-iron ranges.
using magcal::test::grid::Coverage;
using magcal::test::grid::kCoverages;
using magcal::test::grid::kField;
using magcal::test::grid::kHardIron;
using magcal::test::grid::kNoise;
constexpr int kSamples = 300;
constexpr int kTrials = 4;

enum Estimator { kBatch = 0, kAccumulator = 1, kEkf = 2, kEstimators = 3 };
constexpr std::array<const char*, kEstimators> kNames{{"batch two-step", "accumulator", "EKF"}};

struct Diff {
  double hard_iron = 0;  // max |b_f - b_d| / F
  double scale = 0;      // max |s_f - s_d|
  int both_ok = 0;
  int only_double_ok = 0;
  int only_float_ok = 0;
  const char* worst_cell = "";

  void add(bool ok_d, bool ok_f, const Eigen::VectorXd& bd, const Eigen::VectorXd& bf,
           const Eigen::VectorXd& sd, const Eigen::VectorXd& sf, const char* cell) {
    if (ok_d && ok_f) {
      ++both_ok;
      const double eb = (bf - bd).cwiseAbs().maxCoeff() / kField;
      const double es = (sf - sd).cwiseAbs().maxCoeff();
      if (eb > hard_iron) worst_cell = cell;
      hard_iron = std::max(hard_iron, eb);
      scale = std::max(scale, es);
    } else if (ok_d) {
      ++only_double_ok;
    } else if (ok_f) {
      ++only_float_ok;
    }
  }
};

/// Per-estimator result of one grid region (3-D or 2-D).
using Diffs = std::array<Diff, kEstimators>;

template <int Dim>
void trial(const Coverage& c, double noise, double hi, std::mt19937_64& rng, Diffs& d,
           const char* cell) {
  const double sigma = noise * kField;
  const auto truth = magcal::test::grid::axis_truth<Dim>(hi * kField, rng);
  const Eigen::Matrix<double, Dim, Eigen::Dynamic> u = magcal::test::grid::directions<Dim>(c, kSamples, rng);
  const Eigen::Matrix<double, Dim, Eigen::Dynamic> h = sim::readings<double, Dim>(truth, kField, sigma, u, rng);
  const Eigen::Matrix<float, Dim, Eigen::Dynamic> hf = h.template cast<float>();
  // The double estimators see exactly the float readings, so only the arithmetic differs.
  const Eigen::Matrix<double, Dim, Eigen::Dynamic> hd = hf.template cast<double>();

  TwoStepOptions<double> od;
  od.field_strength = kField;
  TwoStepOptions<float> of;
  of.field_strength = float(kField);

  auto record = [&](Estimator e, const auto& rd, const auto& rf) {
    d[e].add(rd.ok(), rf.ok(), rd.calibration.hard_iron(),
             rf.calibration.hard_iron().template cast<double>(), rd.calibration.scale_factors(),
             rf.calibration.scale_factors().template cast<double>(), cell);
    if (rf.ok()) {  // an Ok float result is finite
      CHECK(rf.calibration.hard_iron().allFinite());
      CHECK(rf.calibration.correction().allFinite());
    }
  };

  record(kBatch, two_step_fit<double, Dim>(hd, od), two_step_fit<float, Dim>(hf, of));

  TwoStepAccumulator<double, Dim> ad;
  TwoStepAccumulator<float, Dim> af;
  for (Eigen::Index k = 0; k < hd.cols(); ++k) {
    ad.add(hd.col(k));
    af.add(hf.col(k));
  }
  record(kAccumulator, ad.solve(od), af.solve(of));

  EkfOptions<double, Dim> ed;
  ed.field_strength = kField;
  ed.noise_sigma = sigma;
  ed.initial_covariance = EkfOptions<double, Dim>::default_covariance(hi * kField, 0.15);
  EkfOptions<float, Dim> ef;
  ef.field_strength = float(kField);
  ef.noise_sigma = float(sigma);
  ef.initial_covariance = EkfOptions<float, Dim>::default_covariance(float(hi * kField), 0.15f);
  record(kEkf, ekf_fit<double, Dim>(hd, ed), ekf_fit<float, Dim>(hf, ef));
}

Diffs run_grid(int dim) {
  Diffs d;
  int cell_index = 0;
  static char names[64][48];
  for (const Coverage& c : kCoverages) {
    if (c.dim != dim) continue;
    for (double noise : kNoise)
      for (double hi : kHardIron) {
        ++cell_index;
        char* cell = names[(dim == 3 ? 0 : 32) + cell_index];
        std::snprintf(cell, 48, "%s noise %.1f%% hi %.1fF", c.name, 100 * noise, hi);
        auto rng = std::mt19937_64(7700 + 100 * cell_index + 10000 * dim);
        for (int t = 0; t < kTrials; ++t) {
          if (dim == 3) trial<3>(c, noise, hi, rng, d, cell);
          else trial<2>(c, noise, hi, rng, d, cell);
        }
      }
  }
  std::printf("float vs double, %d-D grid (%d cells x %d trials, seeds 7700 + 100 k + 10000 D):\n",
              dim, cell_index, kTrials);
  std::printf("  %-15s %12s %12s %8s %12s %12s  %s\n", "estimator", "max|db|/F", "max|ds|",
              "both ok", "only dbl ok", "only flt ok", "worst cell (hard iron)");
  for (int e = 0; e < kEstimators; ++e)
    std::printf("  %-15s %12.3g %12.3g %8d %12d %12d  %s\n", kNames[e], d[e].hard_iron, d[e].scale,
                d[e].both_ok, d[e].only_double_ok, d[e].only_float_ok, d[e].worst_cell);
  return d;
}

/// Stated tolerances (docs/reliability.md): hard iron relative to F, scale factor absolute.
struct Tolerance {
  double hard_iron, scale;
  int max_disagreements;  // trials where exactly one precision returned Ok
};

void check(const Diffs& d, const std::array<Tolerance, kEstimators>& tol) {
  for (int e = 0; e < kEstimators; ++e) {
    INFO(kNames[e]);
    CHECK(d[e].both_ok > 0);
    CHECK(d[e].hard_iron <= tol[e].hard_iron);
    CHECK(d[e].scale <= tol[e].scale);
    CHECK(d[e].only_double_ok + d[e].only_float_ok <= tol[e].max_disagreements);
  }
}

}  // namespace

TEST_CASE("float stays within the stated tolerance of double: 3-D grid", "[float_double]") {
  const Diffs d = run_grid(3);
  // Measured maxima over x86-64, aarch64 and armhf (gcc 12; see docs/reliability.md): batch
  // 1.6e-4, accumulator 4.7e-3 (both in the 45-degree cap at 2 % noise, where the regression is
  // worst conditioned), EKF 4.2e-2 (full sphere, 0.1 % noise, hard iron 1 F: the float
  // covariance loses its digits when the measurement variance is ~1e-6 of the prior's; FMA
  // contraction on aarch64 changes the figure). Tolerances: about 2-3x those.
  check(d, {{{5e-4, 5e-4, 0}, {1e-2, 1e-2, 0}, {1e-1, 1e-1, 4}}});
}

TEST_CASE("float stays within the stated tolerance of double: 2-D grid", "[float_double]") {
  const Diffs d = run_grid(2);
  // Measured maxima: batch 1.1e-6, accumulator 1.0e-4, EKF 1.4e-2 (120-degree arcs).
  check(d, {{{5e-6, 5e-6, 0}, {5e-4, 5e-4, 0}, {5e-2, 5e-2, 4}}});
}
