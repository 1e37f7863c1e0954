// magcal benchmark: the heading-domain baseline (compass swinging, Gebre-Egziabher et al.,
// section 2) against the field-domain calibration, at the place of the swing and 2,000 km away.
//
// The paper's argument, in numbers: the five swing coefficients are fitted from known headings
// at one place; they hold for that place's field only (hard iron moves the heading by about
// |b| / H, a vertical field coupled in by soft iron by about Z / H, and H and Z change with the
// place), while a field-domain calibration describes the sensor and holds anywhere; and the
// swing needs a heading reference, the field-domain fit does not.
//
// Set-up, per trial: a 3-axis sensor with a random symmetric soft iron (diagonal and
// eigenvalues in [0.95, 1.05], off-diagonal up to 0.03) and hard iron uniform in
// [-0.1 F_A, 0.1 F_A] per axis; noise 0.1 % of F_A per axis. Fields: IGRF-14 on 2026-12-15 at
// A (Stanford, where the paper's authors worked) and at B, 2,000 km due north of A along the
// WGS84 geodesic. Calibration at A only:
// - swing: level, 36 true headings 10 degrees apart, one reading each; fit_swing();
// - field domain: auto_fit() with the strength F_A, on `samples` readings over a full sphere of
//   directions and over a 90-degree cap about a random pole (no heading reference).
// Use at A and at B: level, 360 true headings 1 degree apart, one reading each; heading RMS
// error of the raw readings, the swing's correction, the field-domain calibrations, and of the
// true calibration (the noise floor, which grows as 1 / H).
// Targets (PASS/MISS): the swing, used at B, at least 2x its error at A; the full-sphere
// field-domain calibration at B within 1.25x the true calibration's (the noise floor).
#include "bench.hpp"

#include "magcal/fit/auto_fit.hpp"
#include "magcal/geomag/geomag.hpp"
#include "magcal/attitude/heading.hpp"
#include "magcal/baseline/simulation.hpp"
#include "magcal/attitude/swing.hpp"
#include "magcal_instances.hpp"  // auto_fit, compiled once (instances/)

#include <GeographicLib/Geodesic.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <string>

namespace magcal::bench {
namespace {

struct Place {
  const char* name;
  double lat, lon;
  ReferenceField f;
};

// Level body frame at true magnetic heading psi (deg): the field in the body is
// Rz(psi)' (H, 0, Z).
Eigen::Vector3d level_body_field(const ReferenceField& f, double psi_deg) {
  const double p = deg_to_rad(psi_deg);
  return Eigen::Vector3d(f.horizontal * std::cos(p), -f.horizontal * std::sin(p), f.down);
}

double level_heading(const Eigen::Vector3d& b) {
  return magnetic_heading_deg(Eigen::Vector2d(b(0), b(1))).heading_deg;
}

enum Method { kRaw, kSwing, kFieldSphere, kFieldCap, kTruth, kMethods };
constexpr const char* kNames[kMethods] = {
    "raw (uncalibrated)", "swing at A (36 known headings)", "field domain, full sphere (auto)",
    "field domain, 90-deg cap, random pole", "true calibration (noise floor)"};
constexpr const char* kNeedsRef[kMethods] = {"-", "yes", "no", "no", "-"};

}  // namespace

nlohmann::json run_swing(const Settings& s, bool& ok) {
  nlohmann::json j;
  const auto igrf = MagneticReference::load(FieldModel::Igrf14);
  if (!igrf) {
    std::printf("\n== Swing baseline skipped: %s ==\n", igrf.message().c_str());
    j["skipped"] = igrf.message();
    return j;
  }
  const double year = *decimal_year(CalendarDate{2026, 12, 15});
  Place places[2] = {{"A Stanford", 37.4275, -122.1697, {}}, {"B 2,000 km N", 0, -122.1697, {}}};
  double azi2 = 0;
  GeographicLib::Geodesic::WGS84().Direct(places[0].lat, places[0].lon, 0.0, 2.0e6, places[1].lat,
                                          places[1].lon, azi2);
  for (Place& p : places) {
    const auto f = igrf->field(p.lat, p.lon, 0.0, year);
    if (!f) {
      std::printf("\n== Swing baseline skipped: %s ==\n", f.message().c_str());
      j["skipped"] = f.message();
      return j;
    }
    p.f = *f;
  }
  const double fa = places[0].f.total;
  const int trials = s.mode == Mode::Smoke ? 4 : (s.mode == Mode::Full ? 400 : 100);
  const int n_fit = s.samples;
  const double sigma = 1e-3 * fa;

  std::mt19937_64 rng(s.seed + 12);
  std::normal_distribution<double> g(0.0, 1.0);
  double se[kMethods][2] = {};
  long count[kMethods][2] = {};
  int fit_ok[kMethods] = {};
  for (int t = 0; t < trials; ++t) {
    const Calibration<double, 3> truth = sim::random_soft_iron_truth<3>(0.1 * fa, 0.03, 0.95, 1.05, rng);
    const Eigen::Matrix3d a = truth.distortion();
    auto read = [&](const Eigen::Vector3d& m_b) {
      return Eigen::Vector3d(a * m_b + truth.hard_iron() +
                             sigma * Eigen::Vector3d(g(rng), g(rng), g(rng)));
    };
    // Swing at A.
    Eigen::VectorXd meas(36), ref(36);
    for (int k = 0; k < 36; ++k) {
      ref(k) = 10.0 * k;
      meas(k) = level_heading(read(level_body_field(places[0].f, ref(k))));
    }
    const SwingFit<double> swing = fit_swing(meas, ref);
    // Field domain at A.
    Calibration<double, 3> cal[2];
    bool cal_ok[2] = {false, false};
    for (int c = 0; c < 2; ++c) {
      const Eigen::Matrix3Xd u =
          c == 0 ? sim::cap_directions(n_fit, 180.0, rng, Eigen::Vector3d::UnitZ())
                 : sim::cap_directions(n_fit, 90.0, rng, sim::random_unit_vector(rng));
      const auto h = sim::readings<double, 3>(truth, fa, sigma, u, rng);
      AutoOptions<double> opt;
      opt.fit.field_strength = fa;
      const auto r = auto_fit<double, 3>(h, opt);
      cal_ok[c] = r.ok();
      if (r.ok()) cal[c] = r.calibration();
    }
    if (swing.ok()) ++fit_ok[kSwing];
    if (cal_ok[0]) ++fit_ok[kFieldSphere];
    if (cal_ok[1]) ++fit_ok[kFieldCap];
    // Use at A and at B.
    for (int p = 0; p < 2; ++p) {
      for (int k = 0; k < 360; ++k) {
        const double psi = double(k);
        const Eigen::Vector3d h = read(level_body_field(places[p].f, psi));
        auto add = [&](int m, double est) {
          const double e = angle_diff_deg(psi, est);
          se[m][p] += e * e;
          ++count[m][p];
        };
        const double raw = level_heading(h);
        add(kRaw, raw);
        if (swing.ok()) add(kSwing, swing.model.correct_deg(raw));
        if (cal_ok[0]) add(kFieldSphere, level_heading(cal[0].apply(h)));
        if (cal_ok[1]) add(kFieldCap, level_heading(cal[1].apply(h)));
        add(kTruth, level_heading(truth.apply(h)));
      }
    }
  }
  fit_ok[kRaw] = fit_ok[kTruth] = trials;

  double rms[kMethods][2];
  for (int m = 0; m < kMethods; ++m)
    for (int p = 0; p < 2; ++p)
      rms[m][p] = count[m][p] > 0 ? std::sqrt(se[m][p] / double(count[m][p]))
                                  : std::numeric_limits<double>::quiet_NaN();

  std::printf("\n== Heading-domain swing against field-domain calibration (paper, section 2) ==\n");
  std::printf("IGRF-14, 2026-12-15, sea level; 3-axis sensor used level; soft iron symmetric (eig 0.95-1.05, "
              "off-diag <= 0.03), hard iron <= 0.1 F_A per axis, noise 0.1%% of F_A; %d trials; field-domain fits N = %d\n",
              trials, n_fit);
  for (const Place& p : places)
    std::printf("  %-13s %7.3f N %8.3f E: F %6.0f nT, H %6.0f nT, Z %6.0f nT, I %5.2f deg\n", p.name, p.lat,
                p.lon, p.f.total, p.f.horizontal, p.f.down, p.f.inclination);
  std::printf("%-40s %-8s %6s | %10s %10s %6s\n", "method (calibrated at A)", "heading", "Ok", "RMS at A",
              "RMS at B", "B/A");
  std::printf("%-40s %-8s %6s | %10s %10s %6s\n", "", "ref?", "", "deg", "deg", "");
  nlohmann::json rows = nlohmann::json::array();
  for (int m = 0; m < kMethods; ++m) {
    std::printf("%-40s %-8s %6d | %10.3f %10.3f %6.2f\n", kNames[m], kNeedsRef[m], fit_ok[m], rms[m][0],
                rms[m][1], rms[m][1] / rms[m][0]);
    rows.push_back({{"method", kNames[m]}, {"needs_heading_reference", kNeedsRef[m]}, {"ok", fit_ok[m]},
                    {"rms_a_deg", rms[m][0]}, {"rms_b_deg", rms[m][1]}});
    for (int p = 0; p < 2; ++p)
      if (m != kRaw && !std::isfinite(rms[m][p])) ok = false;
  }
  const double swing_ratio = rms[kSwing][1] / rms[kSwing][0];
  const double field_floor = rms[kFieldSphere][1] / rms[kTruth][1];
  const bool t1 = swing_ratio >= 2.0, t2 = field_floor <= 1.25;
  std::printf("targets: swing used at B >= 2x its error at A  %s (%.2fx) | field domain (full sphere) at B <= 1.25x "
              "the noise floor  %s (%.2fx)\n",
              t1 ? "PASS" : "MISS", swing_ratio, t2 ? "PASS" : "MISS", field_floor);

  {
    std::ofstream csv(out_path(s, "swing.csv"));
    csv << "method,needs_heading_reference,ok,rms_a_deg,rms_b_deg\n";
    for (int m = 0; m < kMethods; ++m)
      csv << '"' << kNames[m] << "\"," << kNeedsRef[m] << ',' << fit_ok[m] << ',' << rms[m][0] << ','
          << rms[m][1] << '\n';
  }
  nlohmann::json pj = nlohmann::json::array();
  for (const Place& p : places)
    pj.push_back({{"name", p.name}, {"lat", p.lat}, {"lon", p.lon}, {"F_nT", p.f.total},
                  {"H_nT", p.f.horizontal}, {"Z_nT", p.f.down}, {"inclination_deg", p.f.inclination}});
  j["places"] = pj;
  j["trials"] = trials;
  j["rows"] = rows;
  j["targets"] = {{"swing_b_over_a", swing_ratio}, {"swing_b_over_a_pass", t1},
                  {"field_b_over_floor", field_floor}, {"field_b_over_floor_pass", t2}};
  return j;
}

}  // namespace magcal::bench
