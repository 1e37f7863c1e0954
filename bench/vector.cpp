// magcal benchmark: the vector fit against the model field with the logged attitude, on
// simulated flights (baseline/flight.hpp), with the targets of issue 33.
//
// Per trial, a fixed-wing flight (straight legs level, climbing and descending; turns banked
// 15-30 deg) and a multirotor flight (hover, yaw spins, climbs, tilted dashes), 480 s at 10 Hz:
// symmetric soft iron (eigenvalues within 1 +- 0.08), hard iron up to 0.5 |B| per axis, a mount
// rotated by a random standard rotation (ArduPilot's list) times 2 deg about a random axis, a
// current field of 30 % of |B| at 40 A (current ~ throttle^1.5), a 20 K temperature ramp with up
// to 150 nT/K per axis, noise 0.5 % of |B|, the attitude logged with 0.3 deg of error per angle.
// Heading error: the calibration's, on the noise-free readings with the true attitude, RMS over
// the flight. Attitude sources: the logged one; a logged yaw drifting 0 -> 3 deg (plain, and with
// the yaw offset fitted); a yaw from a simulated estimator on this magnetometer (plain; the way
// out, fixed-wing only: the logged tilt and the GPS course in straight flight, the gyro through
// the turns).
// Targets (PASS/MISS): heading <= 0.3 deg RMS on every flight (logged attitude), <= 1.0 deg
// with the drifting yaw (the yaw offset fitted) and with the way out of the magnetometer's own
// yaw; hard iron error within 1.2x its CRLB (the linear model's covariance, unit weights, the
// normal equations corrected for the attitude's error: VectorFitOptions::attitude_sigma_rad); the
// current coefficient within 5 % on every flight; the standard rotation found on every trial
// where it beats the runner-up by 2x, none wrongly; the cost per sample of the streaming add()
// within 2x the TwoStepAccumulator's add() (model::Full, double).
#include "bench.hpp"

#include "magcal/attitude/mount.hpp"
#include "magcal/baseline/flight.hpp"
#include "magcal/fit/two_step_accumulator.hpp"
#include "magcal/fit/vector_fit.hpp"
#include "magcal_instances.hpp"  // the small factorisations, compiled once (instances/)

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <vector>

namespace magcal::bench {
namespace {

using V3 = Eigen::Vector3d;
using M3 = Eigen::Matrix3d;

std::vector<VectorSample<double>> to_samples(const sim::Flight& f, const std::vector<M3>& att) {
  std::vector<VectorSample<double>> s(f.size());
  for (std::size_t k = 0; k < f.size(); ++k) {
    s[k].reading = f.readings[k];
    s[k].attitude = att[k];
    s[k].current = f.current[k];
    s[k].temperature = f.temperature[k];
  }
  return s;
}

double heading_rms_deg(const sim::Flight& f, const VectorFitResult<double>& r) {
  if (!r.ok()) return std::numeric_limits<double>::quiet_NaN();
  const double truth = std::atan2(f.field_ned(1), f.field_ned(0));
  double sum = 0;
  for (std::size_t k = 0; k < f.size(); ++k) {
    const V3 ned = f.attitude[k] * r.correct(f.clean[k], f.current[k], f.temperature[k]);
    const double e = std::remainder(std::atan2(ned(1), ned(0)) - truth, 2 * pi<double>);
    sum += e * e;
  }
  return rad_to_deg(std::sqrt(sum / double(f.size())));
}

/// Nanoseconds per call of `add` over `n` samples, the smallest of `reps` runs.
template <typename F>
double ns_per_sample(F&& add, std::size_t n, int reps) {
  double best = std::numeric_limits<double>::infinity();
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    add();
    const double ns = std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count();
    best = std::min(best, ns / double(n));
  }
  return best;
}

struct Row {
  const char* name;
  double worst = 0, sum = 0;
  int count = 0;
  void add(double v) {
    worst = std::max(worst, std::isfinite(v) ? v : std::numeric_limits<double>::infinity());
    sum += v;
    ++count;
  }
  double mean() const { return count ? sum / count : std::numeric_limits<double>::quiet_NaN(); }
};

}  // namespace

nlohmann::json run_vector(const Settings& s, bool& ok) {
  const int trials = s.trials > 0 ? s.trials : (s.mode == Mode::Smoke ? 2 : (s.mode == Mode::Full ? 40 : 10));
  const double duration = s.mode == Mode::Smoke ? 240 : 480;
  std::mt19937_64 rng(s.seed + 33);
  std::size_t nrot = 0;
  const StandardRotation* rows = standard_rotations(Autopilot::ArduPilot, nrot);

  enum { kLogged, kNoCurrent, kDrift, kDriftYaw, kMagYaw, kCourse, kRows };
  const char* names[kRows] = {"logged attitude", "logged, no current term", "yaw drifting 3 deg",
                              "yaw drifting, yaw offset fitted", "yaw from this magnetometer",
                              "tilt + GPS course (fixed-wing)"};
  Row heading[2][kRows];
  for (auto& k : heading)
    for (int r = 0; r < kRows; ++r) k[r].name = names[r];
  double current_worst[2] = {0, 0};
  double z2[2] = {0, 0}, z2_plain[2] = {0, 0}, z2_noise[2] = {0, 0}, z2_weighted[2] = {0, 0};
  int zc[2] = {0, 0};
  int mount_trials = 0, mount_oracle = 0, mount_found = 0, mount_wrong = 0, mount_missed = 0;
  nlohmann::json flights = nlohmann::json::array();

  for (int t = 0; t < trials; ++t) {
    for (int kind = 0; kind < 2; ++kind) {
      sim::FlightOptions o;
      o.kind = kind ? sim::FlightKind::MultirotorHover : sim::FlightKind::FixedWing;
      o.seed = s.seed + 1000 * std::uint64_t(t) + std::uint64_t(kind);
      o.duration_s = duration;
      o.mount_rotation = int(rng() % nrot);
      const sim::Flight f = sim::simulate_flight(o);
      const auto logged = to_samples(f, f.logged);
      const VectorFitResult<double> r = vector_fit(logged.data(), logged.size(), f.field_ned);
      VectorFitOptions<double> nc;
      nc.current = false;
      const auto drift = to_samples(f, f.logged_drift);
      const auto mag = to_samples(f, f.logged_mag_yaw);
      double h[kRows];
      h[kLogged] = heading_rms_deg(f, r);
      h[kNoCurrent] = heading_rms_deg(f, vector_fit(logged.data(), logged.size(), f.field_ned, nc));
      h[kDrift] = heading_rms_deg(f, vector_fit(drift.data(), drift.size(), f.field_ned));
      h[kDriftYaw] = heading_rms_deg(f, fit_yaw_offset(drift.data(), drift.size(), f.field_ned).fit);
      h[kMagYaw] = heading_rms_deg(f, vector_fit(mag.data(), mag.size(), f.field_ned));
      h[kCourse] = std::numeric_limits<double>::quiet_NaN();
      if (!f.logged_course.empty()) {
        const auto course = to_samples(f, f.logged_course);
        h[kCourse] = heading_rms_deg(f, vector_fit(course.data(), course.size(), f.field_ned));
      }
      for (int k = 0; k < kRows; ++k)
        if (k != kCourse || kind == 0) heading[kind][k].add(h[k]);
      const double crel = r.ok() ? (r.current - f.truth.current).norm() / f.truth.current.norm()
                                 : std::numeric_limits<double>::infinity();
      current_worst[kind] = std::max(current_worst[kind], crel);
      // Hard iron against its bound: unit weights (the covariance is the linear model's CRLB),
      // the coverage-weighted fit against its own sandwich covariance, and the noise-only bound
      // (the same fit with the true attitude).
      VectorFitOptions<double> unit, corrected;
      unit.coverage_weights = corrected.coverage_weights = false;
      corrected.attitude_sigma_rad = deg_to_rad(o.attitude_error_deg);
      const VectorFitResult<double> rplain = vector_fit(logged.data(), logged.size(), f.field_ned, unit);
      const VectorFitResult<double> ru = vector_fit(logged.data(), logged.size(), f.field_ned, corrected);
      const auto truth_att = to_samples(f, f.attitude);
      const VectorFitResult<double> rt = vector_fit(truth_att.data(), truth_att.size(), f.field_ned, unit);
      if (ru.ok() && rt.ok() && r.ok() && rplain.ok()) {
        for (int a = 0; a < 3; ++a) {
          const double ep = rplain.hard_iron(a) - f.truth.hard_iron(a);
          z2_plain[kind] += ep * ep / (rplain.hard_iron_sigma()(a) * rplain.hard_iron_sigma()(a));
          const double e = ru.hard_iron(a) - f.truth.hard_iron(a);
          z2[kind] += e * e / (ru.hard_iron_sigma()(a) * ru.hard_iron_sigma()(a));
          z2_noise[kind] += e * e / (rt.hard_iron_sigma()(a) * rt.hard_iron_sigma()(a));
          const double ew = r.hard_iron(a) - f.truth.hard_iron(a);
          z2_weighted[kind] += ew * ew / (r.hard_iron_sigma()(a) * r.hard_iron_sigma()(a));
          ++zc[kind];
        }
      }
      // The mount.
      VectorAccumulator<double> acc(f.field_ned);
      for (const auto& x : logged) acc.add(x.reading, x.attitude, x.current, x.temperature);
      const MountDetection<double> d = detect_mount(acc);
      const M3 truth = rotation_matrix<double>(rows[o.mount_rotation]);
      const double own = constrained_mount_cost(acc, truth);
      double other = std::numeric_limits<double>::infinity();
      for (std::size_t j = 0; j < nrot; ++j)
        if (rotation_distance_deg<double>(rotation_matrix<double>(rows[j]), truth) > 1e-3)
          other = std::min(other, constrained_mount_cost(acc, rotation_matrix<double>(rows[j])));
      const bool beats = other > 2 * own;
      const bool right = d.best && rotation_distance_deg<double>(rotation_matrix<double>(*d.best), truth) < 1e-3;
      ++mount_trials;
      mount_oracle += beats;
      if (d.found()) (right ? mount_found : mount_wrong)++;
      if (beats && !(d.found() && right)) ++mount_missed;
      nlohmann::json fj = {{"kind", kind ? "multirotor" : "fixed-wing"}, {"seed", o.seed},
                           {"mount", rows[o.mount_rotation].name}, {"mount_found", d.found() && right},
                           {"mount_cost_ratio", d.cost_ratio}, {"current_rel_error", crel},
                           {"coverage", r.coverage}};
      for (int k = 0; k < kRows; ++k) fj[std::string("heading_deg_") + std::to_string(k)] = h[k];
      flights.push_back(fj);
      if (!std::isfinite(h[kLogged])) ok = false;
    }
  }

  // Speed: the streaming add() against the TwoStepAccumulator's add().
  const std::size_t n_speed = 4800;
  sim::FlightOptions so;
  so.duration_s = double(n_speed) / so.rate_hz;
  const sim::Flight sf = sim::simulate_flight(so);
  const int reps = s.mode == Mode::Smoke ? 3 : 20;
  double sink = 0;
  const double t_vector = ns_per_sample([&] {
    VectorAccumulator<double> acc(sf.field_ned);
    for (std::size_t k = 0; k < sf.size(); ++k) acc.add(sf.readings[k], sf.logged[k], sf.current[k], sf.temperature[k]);
    sink += acc.moments()(0, 0);
  }, sf.size(), reps);
  const double t_full = ns_per_sample([&] {
    TwoStepAccumulator<double, 3, model::Full> acc;
    for (std::size_t k = 0; k < sf.size(); ++k) acc.add(sf.readings[k]);
    sink += double(acc.count());
  }, sf.size(), reps);
  const double t_axis = ns_per_sample([&] {
    TwoStepAccumulator<double, 3> acc;
    for (std::size_t k = 0; k < sf.size(); ++k) acc.add(sf.readings[k]);
    sink += double(acc.count());
  }, sf.size(), reps);
  if (!std::isfinite(sink)) ok = false;

  std::printf("\n== Vector fit on simulated flights (issue 33) ==\n");
  std::printf("%d trials per kind, %.0f s at 10 Hz; mount: a random standard rotation x 2 deg; current 30 %% of |B|; "
              "20 K ramp; noise 0.5 %%; attitude error 0.3 deg\n", trials, duration);
  std::printf("%-34s | %22s | %22s\n", "heading RMS (deg), per flight", "fixed-wing mean / worst",
              "multirotor mean / worst");
  nlohmann::json hj = nlohmann::json::array();
  for (int k = 0; k < kRows; ++k) {
    std::printf("%-34s | %10.3f / %9.3f | ", names[k], heading[0][k].mean(), heading[0][k].worst);
    if (heading[1][k].count)
      std::printf("%10.3f / %9.3f\n", heading[1][k].mean(), heading[1][k].worst);
    else
      std::printf("%22s\n", "n/a (no course)");
    hj.push_back({{"source", names[k]}, {"fixed_wing_mean", heading[0][k].mean()},
                  {"fixed_wing_worst", heading[0][k].worst},
                  {"multirotor_mean", heading[1][k].count ? heading[1][k].mean() : 0.0},
                  {"multirotor_worst", heading[1][k].worst}});
  }
  double ratio[2], ratio_plain[2], ratio_noise[2], ratio_w[2];
  for (int k = 0; k < 2; ++k) {
    ratio[k] = std::sqrt(z2[k] / std::max(1, zc[k]));
    ratio_plain[k] = std::sqrt(z2_plain[k] / std::max(1, zc[k]));
    ratio_noise[k] = std::sqrt(z2_noise[k] / std::max(1, zc[k]));
    ratio_w[k] = std::sqrt(z2_weighted[k] / std::max(1, zc[k]));
  }
  std::printf("hard iron, RMS of error / sigma (unit weights, logged attitude): corrected for the attitude's "
              "0.3 deg: fixed-wing %.2f, multirotor %.2f; not corrected: %.2f, %.2f; against the noise-only bound "
              "(the fit with the true attitude): %.2f, %.2f; coverage-weighted fit (not corrected) / its sandwich "
              "covariance: %.2f, %.2f\n",
              ratio[0], ratio[1], ratio_plain[0], ratio_plain[1], ratio_noise[0], ratio_noise[1], ratio_w[0],
              ratio_w[1]);
  std::printf("current coefficient: worst relative error %.2f %% (fixed-wing), %.2f %% (multirotor)\n",
              100 * current_worst[0], 100 * current_worst[1]);
  std::printf("mount: %d trials, the truth beats the runner-up by 2x in %d; found %d, missed %d, wrong %d\n",
              mount_trials, mount_oracle, mount_found, mount_missed, mount_wrong);
  std::printf("add(): VectorAccumulator %.1f ns/sample, TwoStepAccumulator full %.1f, axis %.1f (ratio to full %.2f)\n",
              t_vector, t_full, t_axis, t_vector / t_full);

  const bool p_heading = heading[0][kLogged].worst <= 0.3 && heading[1][kLogged].worst <= 0.3;
  const bool p_drift = heading[0][kDriftYaw].worst <= 1.0 && heading[1][kDriftYaw].worst <= 1.0;
  const bool p_drift_plain = heading[0][kDrift].worst <= 1.0 && heading[1][kDrift].worst <= 1.0;
  const bool p_course = heading[0][kCourse].worst <= 1.0;
  const bool p_crlb = ratio[0] <= 1.2 && ratio[1] <= 1.2;
  const bool p_current = current_worst[0] <= 0.05 && current_worst[1] <= 0.05;
  const bool p_mount = mount_missed == 0 && mount_wrong == 0;
  const bool p_speed = t_vector <= 2 * t_full;
  auto pm = [](bool b) { return b ? "PASS" : "MISS"; };
  std::printf("targets: heading <= 0.3 deg every flight %s | drifting yaw <= 1.0 deg: plain %s, yaw offset fitted %s | "
              "magnetometer's yaw, way out <= 1.0 deg %s | hard iron <= 1.2x CRLB %s | current within 5 %% %s | "
              "mount found, none wrong %s | add() <= 2x accumulator's %s\n",
              pm(p_heading), pm(p_drift_plain), pm(p_drift), pm(p_course), pm(p_crlb), pm(p_current), pm(p_mount),
              pm(p_speed));
  {
    std::ofstream csv(out_path(s, "vector.csv"));
    csv << "source,fixed_wing_mean_deg,fixed_wing_worst_deg,multirotor_mean_deg,multirotor_worst_deg\n";
    for (int k = 0; k < kRows; ++k)
      csv << '"' << names[k] << "\"," << heading[0][k].mean() << ',' << heading[0][k].worst << ','
          << (heading[1][k].count ? heading[1][k].mean() : 0.0) << ',' << heading[1][k].worst << '\n';
  }
  nlohmann::json j;
  j["trials"] = trials;
  j["duration_s"] = duration;
  j["heading"] = hj;
  j["flights"] = flights;
  j["hard_iron_over_crlb"] = {ratio[0], ratio[1]};
  j["hard_iron_over_crlb_uncorrected"] = {ratio_plain[0], ratio_plain[1]};
  j["hard_iron_over_noise_bound"] = {ratio_noise[0], ratio_noise[1]};
  j["hard_iron_weighted_over_sandwich"] = {ratio_w[0], ratio_w[1]};
  j["current_worst_rel"] = {current_worst[0], current_worst[1]};
  j["mount"] = {{"trials", mount_trials}, {"oracle", mount_oracle}, {"found", mount_found},
                {"missed", mount_missed}, {"wrong", mount_wrong}};
  j["add_ns"] = {{"vector", t_vector}, {"two_step_full", t_full}, {"two_step_axis", t_axis}};
  j["targets"] = {{"heading", p_heading}, {"drift_plain", p_drift_plain}, {"drift_yaw_offset", p_drift},
                  {"mag_yaw_way_out", p_course}, {"hard_iron_crlb", p_crlb}, {"current", p_current},
                  {"mount", p_mount}, {"speed", p_speed}};
  return j;
}

}  // namespace magcal::bench
