// magcal benchmark: the Monte Carlo accuracy study.
//
// Every figure is against a known truth drawn per trial:
// - field strength F = 0.5 G (the data's unit is the gauss), total field for 3-D, horizontal
//   field for the level 2-D pair;
// - hard iron: each component uniform in [-hi F, hi F], hi in {0.1, 1};
// - scale factors 1 + sf uniform in [0.85, 1.15] per axis;
// - noise sigma per axis in {0.1 %, 0.5 %, 2 %} of F;
// - coverage: 3-D field directions uniform on a cap of half-angle 180 (full sphere), 90, 45
//   degrees about the sensor's +z axis; 2-D level swings of 360 and 120 degrees of heading;
// - `samples` readings per trial (300 by default).
// Methods: the batch two-step (two_step.hpp, R known), the EKF (ekf.hpp) from a zero/unit guess
// (b = 0, s = 1, P0 = diag((hi F)^2, 0.15^2): honest about the range of the truth), the EKF
// from a good guess (truth + N(0, (0.05 F)^2) on b, + N(0, 0.02^2) on s, P0 matched), and the
// library's maximum-likelihood refinement (refine.hpp, Levenberg-Marquardt from the two-step
// result) showing what an efficient estimator reaches.
// The Cramer-Rao bound (crlb.hpp) is computed per trial for its truth and directions.
#include "bench.hpp"
#include "grid.hpp"
#include "magcal_instances.hpp"  // refine, crlb, ekf_fit: compiled once (instances/)

#include "magcal/core/constants.hpp"
#include "magcal/fit/crlb.hpp"
#include "magcal/baseline/ekf.hpp"
#include "magcal/fit/refine.hpp"
#include "magcal/baseline/simulation.hpp"
#include "magcal/fit/two_step.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>
#include <vector>

namespace magcal::bench {
namespace {

// The grid (grid.hpp): F = 0.5 G, the coverages, noise levels and hard-iron ranges.
using grid::Coverage;
using grid::kCoverages;
using grid::kField;
using grid::kHardIron;
using grid::kNoise;
constexpr double kDipDeg = 60.0;   // inclination of the Earth field for the heading test
constexpr double kTiltDeg = 30.0;  // tilt of the tilted heading test
constexpr int kMethods = 4;
constexpr std::array<const char*, kMethods> kMethodNames{{"two_step", "ekf_zero", "ekf_good", "refined"}};

/// Per-trial outcome of one method.
struct TrialOutcome {
  bool ok = false;            // status Ok and finite numbers
  bool diverged = true;       // !ok or some |error| > 10 CRLB sd
  double eb2 = 0, es2 = 0;    // squared errors summed over axes
  double es_sum = 0;          // signed scale-factor error summed over axes (bias)
  double residual = 0;        // RMS |W (h - b)| - F over the trial's samples (G)
  double mag_err2 = 0;        // mean square noise-free |B_hat| - F over the heading attitudes
  double hdg_level2 = 0;      // mean square heading error, level (deg^2)
  double hdg_tilt2 = 0;       // mean square heading error, 30 deg tilt (deg^2), 3-D only
};

/// Sums over the trials of one cell and method.
struct Aggregate {
  int trials = 0, failed = 0, diverged = 0;
  double eb2 = 0, es2 = 0, crlb_b = 0, crlb_s = 0;  // over non-diverged trials
  double eb2_all = 0, es2_all = 0;                  // over all ok trials
  int ok_all = 0;
  double es_sum = 0, residual = 0, mag_err2 = 0, hdg_level2 = 0, hdg_tilt2 = 0;

  void add(const TrialOutcome& t, double cb, double cs) {
    ++trials;
    if (!t.ok) {
      ++failed;
      ++diverged;
      return;
    }
    ++ok_all;
    eb2_all += t.eb2;
    es2_all += t.es2;
    if (t.diverged) {
      ++diverged;
      return;
    }
    eb2 += t.eb2;
    es2 += t.es2;
    crlb_b += cb;
    crlb_s += cs;
    es_sum += t.es_sum;
    residual += t.residual;
    mag_err2 += t.mag_err2;
    hdg_level2 += t.hdg_level2;
    hdg_tilt2 += t.hdg_tilt2;
  }
  int good() const { return trials - diverged; }
  double nan() const { return std::numeric_limits<double>::quiet_NaN(); }
  // Per-axis RMS errors over non-diverged trials (data's unit; unitless).
  double rmse_b(int dim) const { return good() ? std::sqrt(eb2 / (good() * dim)) : nan(); }
  double rmse_s(int dim) const { return good() ? std::sqrt(es2 / (good() * dim)) : nan(); }
  double rmse_b_all(int dim) const { return ok_all ? std::sqrt(eb2_all / (ok_all * dim)) : nan(); }
  double rmse_s_all(int dim) const { return ok_all ? std::sqrt(es2_all / (ok_all * dim)) : nan(); }
  double ratio_b() const { return good() ? std::sqrt(eb2 / crlb_b) : nan(); }
  double ratio_s() const { return good() ? std::sqrt(es2 / crlb_s) : nan(); }
  double bias_s(int dim) const { return good() ? es_sum / (good() * dim) : nan(); }
  double residual_mean() const { return good() ? residual / good() : nan(); }
  double mag_err_rms() const { return good() ? std::sqrt(mag_err2 / good()) : nan(); }
  double hdg_level() const { return good() ? std::sqrt(hdg_level2 / good()) : nan(); }
  double hdg_tilt() const { return good() ? std::sqrt(hdg_tilt2 / good()) : nan(); }
  double div_rate() const { return trials ? double(diverged) / trials : nan(); }
};

/// Heading errors of a calibration, noise-free, over headings 0, 10, ..., 350 degrees.
///
/// 3-D: the Earth field in NED is m_n = F [cos I, 0, sin I] (I = 60 deg dip, magnetic north);
/// for an attitude (yaw psi, pitch theta, roll phi; C_nb = Rz(psi) Ry(theta) Rx(phi)) the true
/// body field is B_b = C_nb' m_n and the raw reading h = A B_b + b. The calibrated field
/// W (h - b) is de-tilted with the known roll and pitch, B_l = Ry(theta) Rx(phi) W (h - b), and
/// the heading is psi_hat = atan2(-B_l,y, B_l,x) (degrees east of magnetic north), compared with
/// psi. "Level": theta = phi = 0. "30 deg tilt": each heading at roll +30, roll -30, pitch +30,
/// pitch -30 degrees.
/// 2-D: level pair, x forward, y right: B_b = F [cos psi, -sin psi], psi_hat = atan2(-B_y, B_x).
template <int Dim>
void heading_errors(const Calibration<double, Dim>& truth, const Calibration<double, Dim>& est,
                    TrialOutcome& out) {
  const Eigen::Matrix<double, Dim, Dim> a = truth.distortion();
  double lvl2 = 0, tilt2 = 0, mag2 = 0;
  int nl = 0, nt = 0;
  for (int k = 0; k < 36; ++k) {
    const double psi = 10.0 * k;
    if constexpr (Dim == 2) {
      const Eigen::Vector2d bb(kField * std::cos(deg_to_rad(psi)), -kField * std::sin(deg_to_rad(psi)));
      const Eigen::Vector2d bh = est.apply(a * bb + truth.hard_iron());
      const double e = angle_diff_deg(psi, rad_to_deg(std::atan2(-bh.y(), bh.x())));
      lvl2 += e * e;
      mag2 += (bh.norm() - kField) * (bh.norm() - kField);
      ++nl;
    } else {
      const double dip = deg_to_rad(kDipDeg);
      const Eigen::Vector3d mn(kField * std::cos(dip), 0.0, kField * std::sin(dip));
      const double t = deg_to_rad(kTiltDeg);
      const std::array<std::array<double, 2>, 5> att{{{0, 0}, {t, 0}, {-t, 0}, {0, t}, {0, -t}}};
      for (int j = 0; j < 5; ++j) {
        const double roll = att[j][0], pitch = att[j][1];
        const Eigen::Matrix3d tilt = (Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                                      Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                                         .toRotationMatrix();
        const Eigen::Matrix3d cnb =
            Eigen::AngleAxisd(deg_to_rad(psi), Eigen::Vector3d::UnitZ()).toRotationMatrix() * tilt;
        const Eigen::Vector3d bb = cnb.transpose() * mn;
        const Eigen::Vector3d bh = est.apply(a * bb + truth.hard_iron());
        const Eigen::Vector3d bl = tilt * bh;
        const double e = angle_diff_deg(psi, rad_to_deg(std::atan2(-bl.y(), bl.x())));
        mag2 += (bh.norm() - kField) * (bh.norm() - kField);
        if (j == 0) {
          lvl2 += e * e;
          ++nl;
        } else {
          tilt2 += e * e;
          ++nt;
        }
      }
    }
  }
  out.hdg_level2 = lvl2 / nl;
  out.hdg_tilt2 = nt ? tilt2 / nt : 0.0;
  out.mag_err2 = mag2 / (nl + nt);
}

template <int Dim>
TrialOutcome assess(const Calibration<double, Dim>& truth, const Calibration<double, Dim>& est,
                    bool ok, const Eigen::Matrix<double, Dim, Eigen::Dynamic>& h,
                    const CrlbResult<double, Dim>& bound) {
  TrialOutcome t;
  const Eigen::Matrix<double, Dim, 1> eb = est.hard_iron() - truth.hard_iron();
  const Eigen::Matrix<double, Dim, 1> es = est.scale_factors() - truth.scale_factors();
  t.ok = ok && eb.allFinite() && es.allFinite();
  if (!t.ok) return t;
  t.eb2 = eb.squaredNorm();
  t.es2 = es.squaredNorm();
  t.es_sum = es.sum();
  const bool big = (eb.cwiseAbs().array() > 10.0 * bound.hard_iron_sd().array()).any() ||
                   (es.cwiseAbs().array() > 10.0 * bound.scale_sd().array()).any();
  t.diverged = big;
  double r2 = 0;
  for (Eigen::Index k = 0; k < h.cols(); ++k) {
    const double r = est.apply(h.col(k)).norm() - kField;
    r2 += r * r;
  }
  t.residual = std::sqrt(r2 / double(h.cols()));
  heading_errors<Dim>(truth, est, t);
  return t;
}

template <int Dim>
EkfOptions<double, Dim> ekf_options(double sigma) {
  EkfOptions<double, Dim> o;
  o.field_strength = kField;
  o.noise_sigma = sigma;
  return o;
}

/// One trial of every method on one draw.
template <int Dim>
void run_trial(const Coverage& c, double noise, double hi, int n, std::mt19937_64& rng,
               std::array<Aggregate, kMethods>& agg, double& crlb_b_all, double& crlb_s_all) {
  const double sigma = noise * kField;
  const auto truth = grid::axis_truth<Dim>(hi * kField, rng);
  const auto u = grid::directions<Dim>(c, n, rng);
  const auto h = sim::readings<double, Dim>(truth, kField, sigma, u, rng);
  const auto bound = crlb(truth, kField, sigma, u);
  const double cb = bound.hard_iron_trace(), cs = bound.scale_trace();
  crlb_b_all += cb;
  crlb_s_all += cs;

  TwoStepOptions<double> ts;
  ts.field_strength = kField;
  const auto r2s = two_step_fit<double, Dim>(h, ts);
  agg[0].add(assess<Dim>(truth, r2s.calibration, r2s.ok() && bound.ok(), h, bound), cb, cs);

  auto oz = ekf_options<Dim>(sigma);
  oz.initial_covariance = EkfOptions<double, Dim>::default_covariance(hi * kField, 0.15);
  const auto rz = ekf_fit<double, Dim>(h, oz);
  agg[1].add(assess<Dim>(truth, rz.calibration, rz.ok() && bound.ok(), h, bound), cb, cs);

  std::normal_distribution<double> g(0.0, 1.0);
  auto og = ekf_options<Dim>(sigma);
  for (int i = 0; i < Dim; ++i) {
    og.initial_hard_iron(i) = truth.hard_iron()(i) + 0.05 * kField * g(rng);
    og.initial_scale_factors(i) = truth.scale_factors()(i) + 0.02 * g(rng);
  }
  og.initial_covariance = EkfOptions<double, Dim>::default_covariance(0.05 * kField, 0.02);
  const auto rg = ekf_fit<double, Dim>(h, og);
  agg[2].add(assess<Dim>(truth, rg.calibration, rg.ok() && bound.ok(), h, bound), cb, cs);

  if (r2s.ok()) {
    const auto ml = refine<model::Axis>(h, r2s);
    agg[3].add(assess<Dim>(truth, ml.calibration, ml.ok() && bound.ok(), h, bound), cb, cs);
  } else {
    agg[3].add(TrialOutcome{}, cb, cs);
  }
}

struct Cell {
  Coverage coverage;
  double noise, hi;
  std::uint64_t seed;
  int trials;
  std::array<Aggregate, kMethods> agg;
  double crlb_b = 0, crlb_s = 0;  // mean per-axis CRLB sd over all trials
};

bool finite(double x) { return std::isfinite(x); }

int default_trials(const Settings& s) {
  if (s.trials > 0) return s.trials;
  switch (s.mode) {
    case Mode::Smoke: return 4;
    case Mode::Default: return 100;
    case Mode::Full: return 400;
  }
  return 100;
}

/// Divergence of the EKF against the initial-guess error (3-D sphere and 2-D circle, 0.5 %
/// noise, hard iron up to 1 F). Guess: b0 = b + e F d (d a random unit vector), s0 = 1;
/// P0 = diag(max(e F / sqrt(Dim), 0.02 F)^2, 0.15^2), i.e. a covariance that admits the error.
template <int Dim>
void divergence_sweep(const Settings& s, int trials, std::uint64_t seed, nlohmann::json& rows,
                      std::ofstream& csv) {
  const std::array<double, 9> errs{{0.0, 0.1, 0.2, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0}};
  const double sigma = 0.005 * kField;
  for (double e : errs) {
    std::mt19937_64 rng(seed);
    int div_ekf = 0, div_ts = 0;
    for (int t = 0; t < trials; ++t) {
      const auto truth = grid::axis_truth<Dim>(kField, rng);
      const auto u = grid::directions<Dim>(Coverage{"", Dim, Dim == 3 ? 180.0 : 360.0}, s.samples, rng);
      const auto h = sim::readings<double, Dim>(truth, kField, sigma, u, rng);
      const auto bound = crlb(truth, kField, sigma, u);
      std::normal_distribution<double> g(0.0, 1.0);
      Eigen::Matrix<double, Dim, 1> d;
      for (int i = 0; i < Dim; ++i) d(i) = g(rng);
      d.normalize();
      auto o = ekf_options<Dim>(sigma);
      o.initial_hard_iron = truth.hard_iron() + e * kField * d;
      o.initial_scale_factors.setOnes();
      o.initial_covariance = EkfOptions<double, Dim>::default_covariance(
          std::max(e * kField / std::sqrt(double(Dim)), 0.02 * kField), 0.15);
      const auto r = ekf_fit<double, Dim>(h, o);
      if (assess<Dim>(truth, r.calibration, r.ok() && bound.ok(), h, bound).diverged) ++div_ekf;
      TwoStepOptions<double> ts;
      ts.field_strength = kField;
      const auto r2 = two_step_fit<double, Dim>(h, ts);
      if (assess<Dim>(truth, r2.calibration, r2.ok() && bound.ok(), h, bound).diverged) ++div_ts;
    }
    const double de = double(div_ekf) / trials, dt = double(div_ts) / trials;
    csv << Dim << "," << e << "," << trials << "," << seed << "," << de << "," << dt << "\n";
    rows.push_back({{"dim", Dim}, {"guess_error_F", e}, {"trials", trials}, {"seed", seed},
                    {"ekf_divergence", de}, {"two_step_divergence", dt}});
  }
}

/// The paper's Figure 3: one 2-D swing, true circle, distorted noisy samples, two-step estimate.
void figure3(const Settings& s, nlohmann::json& j) {
  const std::uint64_t seed = s.seed + 999;
  std::mt19937_64 rng(seed);
  const Eigen::Vector2d b(0.15, -0.1), sf(1.15, 0.85);
  const auto truth = Calibration2d::from_scale_factors(b, sf);
  const double sigma = 0.02 * kField;
  const auto u = sim::arc_directions(s.samples, 360.0, rng);
  const auto h = sim::readings<double, 2>(truth, kField, sigma, u, rng);
  TwoStepOptions<double> ts;
  ts.field_strength = kField;
  const auto r = two_step_fit<double, 2>(h, ts);
  std::ofstream samples(out_path(s, "fig3_samples.csv"));
  samples << "raw_x,raw_y,calibrated_x,calibrated_y\n";
  for (Eigen::Index k = 0; k < h.cols(); ++k) {
    const Eigen::Vector2d c = r.calibration.apply(h.col(k));
    samples << h(0, k) << "," << h(1, k) << "," << c.x() << "," << c.y() << "\n";
  }
  std::ofstream curves(out_path(s, "fig3_curves.csv"));
  curves << "angle_deg,circle_x,circle_y,true_ellipse_x,true_ellipse_y,est_ellipse_x,est_ellipse_y\n";
  const Eigen::Vector2d eb = r.calibration.hard_iron(), es = r.calibration.scale_factors();
  for (int k = 0; k <= 360; k += 2) {
    const double a = deg_to_rad(double(k));
    const Eigen::Vector2d c(kField * std::cos(a), kField * std::sin(a));
    const Eigen::Vector2d te = sf.cwiseProduct(c) + b, ee = es.cwiseProduct(c) + eb;
    curves << k << "," << c.x() << "," << c.y() << "," << te.x() << "," << te.y() << ","
           << ee.x() << "," << ee.y() << "\n";
  }
  j = {{"seed", seed},
       {"status", to_string(r.status)},
       {"true_hard_iron", {b.x(), b.y()}},
       {"true_scale", {sf.x(), sf.y()}},
       {"est_hard_iron", {eb.x(), eb.y()}},
       {"est_scale", {es.x(), es.y()}},
       {"noise_sigma", sigma}};
}

/// The grid: every coverage, noise and hard-iron range, `trials` trials per cell; the seed of
/// cell k is s.seed + 1000 k.
std::vector<Cell> run_grid(const Settings& s, int trials) {
  std::vector<Cell> cells;
  std::uint64_t cell_index = 0;
  for (const Coverage& c : kCoverages)
    for (double noise : kNoise)
      for (double hi : kHardIron) {
        Cell cell{c, noise, hi, s.seed + 1000 * (++cell_index), trials, {}, 0, 0};
        std::mt19937_64 rng(cell.seed);
        double cb = 0, cs = 0;
        for (int t = 0; t < trials; ++t) {
          if (c.dim == 3)
            run_trial<3>(c, noise, hi, s.samples, rng, cell.agg, cb, cs);
          else
            run_trial<2>(c, noise, hi, s.samples, rng, cell.agg, cb, cs);
        }
        cell.crlb_b = std::sqrt(cb / (trials * c.dim));
        cell.crlb_s = std::sqrt(cs / (trials * c.dim));
        cells.push_back(cell);
      }
  return cells;
}

/// Table 1: RMSE / CRLB and divergence.
void print_ratio_table(const Settings& s, int trials, const std::vector<Cell>& cells) {
  std::printf("\n== Accuracy: RMSE / CRLB (hard iron b, scale factor s) and divergence rate ==\n");
  std::printf("F = %.1f G; %d samples per trial; %d trials per cell; seed of cell k = %llu + 1000 k\n",
              kField, s.samples, trials, static_cast<unsigned long long>(s.seed));
  std::printf("RMSE over non-diverged trials; diverged = failed, non-finite, or an error > 10 CRLB sd.\n");
  std::printf("CRLB: per-axis sd of b (mG) and of s (ppm) averaged over the trials.\n\n");
  std::printf("%-7s %5s %4s %8s %7s |", "cover", "noise", "hi", "CRLB_b", "CRLB_s");
  for (const char* m : kMethodNames) std::printf(" %-21s|", m);
  std::printf("\n%-7s %5s %4s %8s %7s |", "", "%F", "F", "mG", "ppm");
  for (int m = 0; m < kMethods; ++m) std::printf(" %6s %6s %6s |", "b/CR", "s/CR", "div%");
  std::printf("\n");
  for (const Cell& c : cells) {
    std::printf("%-7s %5.1f %4.1f %8.3f %7.0f |", c.coverage.name, 100 * c.noise, c.hi,
                1000 * c.crlb_b, 1e6 * c.crlb_s);
    for (const Aggregate& a : c.agg)
      std::printf(" %6.2f %6.2f %6.1f |", a.ratio_b(), a.ratio_s(), 100 * a.div_rate());
    std::printf("\n");
  }
}

/// Table 2: errors as a user sees them.
void print_error_table(const std::vector<Cell>& cells) {
  std::printf("\n== Accuracy: errors after calibration (non-diverged trials) ==\n");
  std::printf("b_rmse: per-axis RMS hard-iron error; s_rmse: per-axis RMS scale-factor error;\n"
              "s_bias: mean signed scale-factor error; resid: RMS |W(h-b)| - F over the fit's own\n"
              "samples (includes the noise); |B|err: noise-free calibrated-magnitude RMS error;\n"
              "hdg0 / hdg30: RMS heading error level / at 30 deg roll or pitch (3-D; see the\n"
              "header of bench/accuracy.cpp for the exact computation).\n\n");
  std::printf("%-7s %5s %4s %-9s %8s %8s %8s %7s %7s %7s %7s %6s\n", "cover", "noise", "hi", "method",
              "b_rmse", "s_rmse", "s_bias", "resid", "|B|err", "hdg0", "hdg30", "div%");
  std::printf("%-7s %5s %4s %-9s %8s %8s %8s %7s %7s %7s %7s %6s\n", "", "%F", "F", "", "mG", "ppm",
              "ppm", "mG", "mG", "deg", "deg", "");
  for (const Cell& c : cells) {
    for (int m = 0; m < kMethods; ++m) {
      const Aggregate& a = c.agg[m];
      const int d = c.coverage.dim;
      char tilt[16];
      if (d == 3)
        std::snprintf(tilt, sizeof tilt, "%7.3f", a.hdg_tilt());
      else
        std::snprintf(tilt, sizeof tilt, "%7s", "n/a");
      std::printf("%-7s %5.1f %4.1f %-9s %8.3f %8.0f %8.0f %7.3f %7.3f %7.3f %s %6.1f\n",
                  c.coverage.name, 100 * c.noise, c.hi, kMethodNames[m], 1000 * a.rmse_b(d),
                  1e6 * a.rmse_s(d), 1e6 * a.bias_s(d), 1000 * a.residual_mean(),
                  1000 * a.mag_err_rms(), a.hdg_level(), tilt, 100 * a.div_rate());
    }
  }
}

/// Every cell's figures: accuracy.csv, and the same as JSON (returned). `ok` turns false when
/// the bound, or the two-step on full coverage, is not finite (the smoke check).
nlohmann::json write_cells(const Settings& s, const std::vector<Cell>& cells, bool& ok) {
  nlohmann::json jcells = nlohmann::json::array();
  std::ofstream csv(out_path(s, "accuracy.csv"));
  csv << "coverage,dim,coverage_deg,noise_frac,hard_iron_F,seed,trials,samples,method,"
         "crlb_b_sd,crlb_s_sd,rmse_b,rmse_s,ratio_b,ratio_s,rmse_b_all_ok,rmse_s_all_ok,"
         "bias_s,failed,diverged,divergence_rate,residual_rms,mag_err_rms,heading_level_rms_deg,"
         "heading_tilt30_rms_deg\n";
  for (const Cell& c : cells) {
    const int d = c.coverage.dim;
    for (int m = 0; m < kMethods; ++m) {
      const Aggregate& a = c.agg[m];
      const double tilt = d == 3 ? a.hdg_tilt() : std::numeric_limits<double>::quiet_NaN();
      csv << c.coverage.name << "," << d << "," << c.coverage.deg << "," << c.noise << ","
          << c.hi << "," << c.seed << "," << c.trials << "," << s.samples << ","
          << kMethodNames[m] << "," << c.crlb_b << "," << c.crlb_s << "," << a.rmse_b(d) << ","
          << a.rmse_s(d) << "," << a.ratio_b() << "," << a.ratio_s() << "," << a.rmse_b_all(d)
          << "," << a.rmse_s_all(d) << "," << a.bias_s(d) << "," << a.failed << ","
          << a.diverged << "," << a.div_rate() << "," << a.residual_mean() << ","
          << a.mag_err_rms() << "," << a.hdg_level() << "," << tilt << "\n";
      auto num = [](double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(); };
      jcells.push_back({{"coverage", c.coverage.name}, {"dim", d}, {"coverage_deg", c.coverage.deg},
                        {"noise_frac", c.noise}, {"hard_iron_F", c.hi}, {"seed", c.seed},
                        {"trials", c.trials}, {"samples", s.samples}, {"method", kMethodNames[m]},
                        {"crlb_b_sd", num(c.crlb_b)}, {"crlb_s_sd", num(c.crlb_s)},
                        {"rmse_b", num(a.rmse_b(d))}, {"rmse_s", num(a.rmse_s(d))},
                        {"ratio_b", num(a.ratio_b())}, {"ratio_s", num(a.ratio_s())},
                        {"rmse_b_all_ok", num(a.rmse_b_all(d))}, {"rmse_s_all_ok", num(a.rmse_s_all(d))},
                        {"bias_s", num(a.bias_s(d))}, {"failed", a.failed},
                        {"diverged", a.diverged}, {"divergence_rate", num(a.div_rate())},
                        {"residual_rms", num(a.residual_mean())}, {"mag_err_rms", num(a.mag_err_rms())},
                        {"heading_level_rms_deg", num(a.hdg_level())},
                        {"heading_tilt30_rms_deg", num(tilt)}});
    }
    // The smoke check: the bound and the two-step on full coverage must be finite.
    if (!finite(c.crlb_b) || !finite(c.crlb_s)) ok = false;
    if ((c.coverage.deg >= 180.0) && !finite(c.agg[0].rmse_b(d))) ok = false;
  }
  return jcells;
}

/// RMSE/CRLB (hard iron) against noise, one block per coverage (gnuplot `index`), hi = 0.1 F.
void write_ratio_vs_noise(const Settings& s, const std::vector<Cell>& cells) {
  std::ofstream dat(out_path(s, "ratio_vs_noise.dat"));
  for (const Coverage& cov : kCoverages) {
    dat << "# " << cov.name << "\n# noise_pct ratio_b:two_step ekf_zero ekf_good refined "
        << "ratio_s:two_step ekf_zero ekf_good refined\n";
    for (const Cell& c : cells) {
      if (std::string(c.coverage.name) != cov.name || c.hi != 0.1) continue;
      dat << 100 * c.noise;
      for (const Aggregate& a : c.agg) dat << " " << a.ratio_b();
      for (const Aggregate& a : c.agg) dat << " " << a.ratio_s();
      dat << "\n";
    }
    dat << "\n\n";
  }
}

/// The paper's claims, each with the cell it is judged on, the figure measured and a verdict
/// (printed as they are judged).
struct Claims {
  const std::vector<Cell>& cells;
  nlohmann::json list = nlohmann::json::array();

  /// The cell of a coverage, noise and hard-iron range (the first cell if there is none).
  const Cell& find(const char* cov, double noise, double hi) const {
    for (const Cell& c : cells)
      if (std::string(c.coverage.name) == cov && c.noise == noise && c.hi == hi) return c;
    return cells.front();
  }
  void add(const std::string& text, const std::string& measured, bool holds, const std::string& criterion) {
    std::printf("%-62s %-30s %s\n", text.c_str(), measured.c_str(), holds ? "HOLDS" : "DOES NOT HOLD");
    list.push_back({{"claim", text}, {"measured", measured}, {"criterion", criterion},
                    {"verdict", holds ? "holds" : "does not hold"}});
  }
};

/// The residual of a low-cost sensor: 0.5 % of 0.5 G = 2.5 mG per axis.
void claim_residual(Claims& claims) {
  char buf[128];
  const Cell& c = claims.find("sphere", 0.005, 1.0);
  const double r = c.agg[0].residual_mean();
  std::snprintf(buf, sizeof buf, "resid %.2f mG (noise 2.5 mG)", 1000 * r);
  claims.add("residual < 5 mG on 0.5 G, noise 0.5% F (sphere, hi 1F)", buf, r < 0.005,
             "two-step RMS magnitude residual < 0.005 G");
  const Cell& c2 = claims.find("sphere", 0.02, 1.0);
  const double r2 = c2.agg[0].residual_mean();
  std::snprintf(buf, sizeof buf, "resid %.2f mG (noise 10 mG)", 1000 * r2);
  claims.add("  same at 2% F noise (10 mG per axis)", buf, r2 < 0.005, "two-step RMS magnitude residual < 0.005 G");
}

/// Heading errors of about a degree or better.
void claim_heading(Claims& claims) {
  char buf[128];
  const Cell& c = claims.find("arc360", 0.005, 1.0);
  const double hd = c.agg[0].hdg_level();
  std::snprintf(buf, sizeof buf, "%.3f deg RMS", hd);
  claims.add("heading error ~1 deg or better: 2-D level, 360 arc, 0.5% F", buf, hd <= 1.0,
             "two-step RMS heading error <= 1 deg");
  const Cell& c3 = claims.find("sphere", 0.005, 1.0);
  const double ht = c3.agg[0].hdg_tilt();
  std::snprintf(buf, sizeof buf, "%.3f deg RMS", ht);
  claims.add("heading error ~1 deg or better: 3-D sphere, 30 deg tilt", buf, ht <= 1.0,
             "two-step RMS heading error <= 1 deg");
  const Cell& c4 = claims.find("arc360", 0.02, 1.0);
  const double h4 = c4.agg[0].hdg_level();
  std::snprintf(buf, sizeof buf, "%.3f deg RMS", h4);
  claims.add("  same, 2-D 360 arc at 2% F noise", buf, h4 <= 1.0, "two-step RMS heading error <= 1 deg");
}

/// The two-step against the EKF.
void claim_ekf(Claims& claims) {
  char buf[128];
  // "Beats": in a cell, the two-step diverges no more often than the EKF and, where both have
  // non-diverged trials, its hard-iron RMSE is no larger (within 5 %).
  for (int m : {1, 2}) {
    int wins = 0, n = 0;
    for (const Cell& c : claims.cells) {
      const Aggregate &t = c.agg[0], &e = c.agg[m];
      const bool fewer_div = t.div_rate() <= e.div_rate();
      const bool smaller = !(e.good() > 0) || (t.good() > 0 && t.rmse_b(c.coverage.dim) <=
                                                                   1.05 * e.rmse_b(c.coverage.dim));
      if (fewer_div && smaller) ++wins;
      ++n;
    }
    std::snprintf(buf, sizeof buf, "better in %d of %d cells", wins, n);
    claims.add(std::string("two-step beats the EKF from a ") + (m == 1 ? "zero/unit guess" : "good guess"),
               buf, 2 * wins > n, "two-step divergence rate <= EKF's and b RMSE <= 1.05 x EKF's, in most cells");
  }
  // Tolerates more noise: divergence at 2 % noise, over all coverages.
  int dts = 0, dek = 0, tot = 0;
  for (const Cell& c : claims.cells)
    if (c.noise == 0.02) {
      dts += c.agg[0].diverged;
      dek += c.agg[1].diverged;
      tot += c.agg[0].trials;
    }
  std::snprintf(buf, sizeof buf, "div %.1f%% vs EKF(0) %.1f%%", 100.0 * dts / tot, 100.0 * dek / tot);
  claims.add("two-step tolerates more noise (2% F, all coverages)", buf, dts <= dek,
             "two-step divergence rate <= EKF(zero guess) at 2% noise");
}

/// A partial arc suffices: the two-step still works (< 5 % divergence) and the level heading
/// error stays <= 1 deg at 0.5 % noise, hard iron 1 F.
void claim_partial_arc(Claims& claims) {
  char buf[128];
  for (const char* cov : {"cap90", "cap45", "arc120"}) {
    const Cell& c = claims.find(cov, 0.005, 1.0);
    const Aggregate& a = c.agg[0];
    std::snprintf(buf, sizeof buf, "div %.1f%%, hdg0 %.2f deg", 100 * a.div_rate(), a.hdg_level());
    claims.add(std::string("a partial arc suffices: ") + cov + ", 0.5% F, hi 1F", buf,
               a.div_rate() < 0.05 && a.hdg_level() <= 1.0,
               "two-step divergence < 5% and RMS level heading error <= 1 deg");
  }
}

/// Judges the paper's claims on the grid (printed, claims.csv); returns them as JSON.
nlohmann::json judge_claims(const Settings& s, const std::vector<Cell>& cells) {
  Claims claims{cells};
  std::printf("\n== The paper's claims ==\n");
  std::printf("%-62s %-30s %s\n", "claim (and the cell it is judged on)", "measured", "verdict");
  claim_residual(claims);
  claim_heading(claims);
  claim_ekf(claims);
  claim_partial_arc(claims);
  std::ofstream csv(out_path(s, "claims.csv"));
  csv << "claim,measured,criterion,verdict\n";
  for (const auto& c : claims.list)
    csv << '"' << c["claim"].get<std::string>() << "\",\"" << c["measured"].get<std::string>()
        << "\",\"" << c["criterion"].get<std::string>() << "\"," << c["verdict"].get<std::string>()
        << "\n";
  return claims.list;
}

/// Divergence against the initial-guess error, 3-D and 2-D (printed, divergence.csv).
nlohmann::json divergence_vs_guess(const Settings& s) {
  nlohmann::json div = nlohmann::json::array();
  const int dtrials = s.mode == Mode::Smoke ? 3 : (s.mode == Mode::Full ? 400 : 100);
  std::ofstream csv(out_path(s, "divergence.csv"));
  csv << "dim,guess_error_F,trials,seed,ekf_divergence_rate,two_step_divergence_rate\n";
  divergence_sweep<3>(s, dtrials, s.seed + 7, div, csv);
  divergence_sweep<2>(s, dtrials, s.seed + 8, div, csv);
  std::printf("\n== EKF divergence against initial-guess error (sphere / circle, noise 0.5%% F, "
              "hi 1F, %d trials, guess b0 = b + e F d, s0 = 1) ==\n", dtrials);
  std::printf("%4s %8s %10s %12s\n", "dim", "e [F]", "EKF div%", "2-step div%");
  for (const auto& r : div)
    std::printf("%4d %8.2f %10.1f %12.1f\n", r["dim"].get<int>(), r["guess_error_F"].get<double>(),
                100 * r["ekf_divergence"].get<double>(), 100 * r["two_step_divergence"].get<double>());
  return div;
}

}  // namespace

nlohmann::json run_accuracy(const Settings& s, bool& ok) {
  const auto t0 = std::chrono::steady_clock::now();
  const int trials = default_trials(s);
  const std::vector<Cell> cells = run_grid(s, trials);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  print_ratio_table(s, trials, cells);
  print_error_table(cells);
  std::printf("\n(accuracy grid: %.1f s)\n", secs);
  const nlohmann::json jcells = write_cells(s, cells, ok);
  write_ratio_vs_noise(s, cells);
  const nlohmann::json claims = judge_claims(s, cells);
  const nlohmann::json div = divergence_vs_guess(s);
  nlohmann::json fig3;
  figure3(s, fig3);

  return {{"field_G", kField},       {"samples_per_trial", s.samples}, {"trials_per_cell", trials},
          {"base_seed", s.seed},     {"cells", jcells},                {"claims", claims},
          {"divergence_vs_guess", div}, {"figure3", fig3},             {"seconds", secs}};
}

}  // namespace magcal::bench
