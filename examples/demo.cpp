// magcal demo: a simulated calibration in the spirit of Gebre-Egziabher et al.'s section 4.
//
// A low-cost magnetometer in a 0.5 G field (the paper's field strength) with hard iron and
// scale-factor errors is rotated through a full sphere, a 90-degree cap (a hemisphere), and, as
// a level two-axis pair, through full and 120-degree swings of heading. The truth, the
// distortion and the noise are this demo's own choice (listed below), not the paper's exact
// figures. For each case the demo prints truth against the two-step estimate, the calibrated
// magnitude residual and the heading error before and after calibration.
//
// Usage: magcal_demo [--seed N] [--log FILE.csv]   (--log writes the full-sphere readings as a
// CSV with columns t,mx,my,mz for `magcal fit`.)
#include <magcal/magcal.hpp>
#include <magcal/baseline/simulation.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>

namespace {

constexpr double kField = 0.5;     // gauss
constexpr double kSigma = 0.0025;  // gauss per axis, 0.5% of the field: a low-cost sensor
constexpr int kSamples = 1000;

template <int Dim>
double heading_deg(const Eigen::Matrix<double, Dim, 1>& level_field) {
  // Level sensor, x forward, y right: heading east of magnetic north is atan2(-B_y, B_x).
  return magcal::rad_to_deg(std::atan2(-level_field(1), level_field(0)));
}

template <int Dim>
void run_case(const char* title, const magcal::Calibration<double, Dim>& truth,
              const Eigen::Matrix<double, Dim, Eigen::Dynamic>& u, std::mt19937_64& rng,
              const char* log_path) {
  const auto h = magcal::sim::readings<double, Dim>(truth, kField, kSigma, u, rng);
  magcal::TwoStepOptions<double> opt;
  opt.field_strength = kField;
  const auto r = magcal::two_step_fit<double, Dim>(h, opt);
  std::printf("\n== %s: %d samples, noise %.4f G per axis (%.1f%% of %.2f G)\n", title, kSamples,
              kSigma, 100 * kSigma / kField, kField);
  if (!r.ok()) {
    std::printf("   fit refused: %s: %s\n", magcal::to_string(r.status), r.reason());
    return;
  }
  std::printf("   %-10s %12s %12s %12s\n", "", "truth", "estimate", "error");
  const char* axes[] = {"x", "y", "z"};
  for (int i = 0; i < Dim; ++i)
    std::printf("   b_%s [G]   %12.5f %12.5f %+12.5f\n", axes[i], truth.hard_iron()(i),
                r.calibration.hard_iron()(i), r.calibration.hard_iron()(i) - truth.hard_iron()(i));
  for (int i = 0; i < Dim; ++i)
    std::printf("   1+sf_%s    %12.5f %12.5f %+12.5f\n", axes[i], truth.scale_factors()(i),
                r.calibration.scale_factors()(i),
                r.calibration.scale_factors()(i) - truth.scale_factors()(i));
  // Magnitude residual; the angular error is the heading error for the level 2-D pair and the
  // angle between the true and the measured field direction for the 3-D triad.
  double raw_mag2 = 0, cal_mag2 = 0, head_raw2 = 0, head_cal2 = 0;
  for (Eigen::Index k = 0; k < h.cols(); ++k) {
    const Eigen::Matrix<double, Dim, 1> cal = r.calibration.apply(h.col(k));
    const double er = h.col(k).norm() - kField, ec = cal.norm() - kField;
    raw_mag2 += er * er;
    cal_mag2 += ec * ec;
    if constexpr (Dim == 2) {
      const Eigen::Matrix<double, 2, 1> truth_dir = u.col(k);
      const double t = heading_deg<2>(truth_dir);
      const double dr = magcal::angle_diff_deg(t, heading_deg<2>(Eigen::Matrix<double, 2, 1>(h.col(k))));
      const double dc = magcal::angle_diff_deg(t, heading_deg<2>(cal));
      head_raw2 += dr * dr;
      head_cal2 += dc * dc;
    } else {
      const Eigen::Vector3d truth_dir = u.col(k);
      const double dr = magcal::rad_to_deg(std::acos(std::min(1.0, truth_dir.dot(h.col(k).normalized()))));
      const double dc = magcal::rad_to_deg(std::acos(std::min(1.0, truth_dir.dot(cal.normalized()))));
      head_raw2 += dr * dr;
      head_cal2 += dc * dc;
    }
  }
  const double n = double(h.cols());
  std::printf("   |B| - R   RMS raw %.5f G, calibrated %.5f G (fit's own: rms %.5f, max %.5f G)\n",
              std::sqrt(raw_mag2 / n), std::sqrt(cal_mag2 / n), r.residual_rms, r.residual_max);
  std::printf("   %s error  RMS raw %.2f deg, calibrated %.2f deg\n",
              Dim == 2 ? "heading  " : "direction", std::sqrt(head_raw2 / n),
              std::sqrt(head_cal2 / n));
  if (log_path) {
    std::FILE* f = std::fopen(log_path, "w");
    if (!f) {
      std::fprintf(stderr, "magcal_demo: cannot write %s\n", log_path);
      return;
    }
    std::fprintf(f, "t,mx,my,mz\n");
    for (Eigen::Index k = 0; k < h.cols(); ++k)
      std::fprintf(f, "%.3f,%.9g,%.9g,%.9g\n", 0.01 * double(k), h(0, k), h(1, k), Dim == 3 ? h(Dim - 1, k) : 0.0);
    std::fclose(f);
    std::printf("   wrote the readings to %s (try: magcal fit --field %.2f %s)\n", log_path, kField, log_path);
  }
}

}  // namespace

int main(int argc, char** argv) {
  unsigned long long seed = 20261214;
  const char* log_path = nullptr;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--seed") == 0 && i + 1 < argc) seed = std::strtoull(argv[++i], nullptr, 10);
    else if (std::strcmp(argv[i], "--log") == 0 && i + 1 < argc) log_path = argv[++i];
    else {
      std::fprintf(stderr, "usage: magcal_demo [--seed N] [--log FILE.csv]\n");
      return 2;
    }
  }
  std::printf("magcal demo: two-step calibration (Gebre-Egziabher et al.) on simulated data, seed %llu\n", seed);
  std::mt19937_64 rng(seed);
  const auto truth3 = magcal::Calibration3d::from_scale_factors(Eigen::Vector3d(0.12, -0.07, 0.20),
                                                                Eigen::Vector3d(1.08, 0.93, 1.02));
  const auto truth2 = magcal::Calibration2d::from_scale_factors(Eigen::Vector2d(0.12, -0.07),
                                                                Eigen::Vector2d(1.08, 0.93));
  run_case<3>("3-D, full sphere", truth3, magcal::sim::cap_directions(kSamples, 180.0, rng), rng, log_path);
  run_case<3>("3-D, 90-degree cap (hemisphere)", truth3, magcal::sim::cap_directions(kSamples, 90.0, rng), rng, nullptr);
  run_case<2>("2-D, level, full circle", truth2, magcal::sim::arc_directions(kSamples, 360.0, rng), rng, nullptr);
  run_case<2>("2-D, level, 120-degree arc", truth2, magcal::sim::arc_directions(kSamples, 120.0, rng), rng, nullptr);
  std::printf("\nThe paper's headline: residual < 0.005 G on a 0.5 G field, heading error near 1 deg.\n");
  return 0;
}
