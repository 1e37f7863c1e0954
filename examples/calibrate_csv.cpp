// magcal example: batch calibration of a CSV log.
//
//   example_calibrate_csv [LOG.csv FIELD]
//
// Reads the columns mx, my, mz of LOG.csv (a header line, then one reading per row), fits every
// model (sphere, axis-aligned, full soft iron), refines each by maximum likelihood and keeps the
// richest one the data support (auto_fit), then prints the correction with its 1-sigma. FIELD is
// the local field strength in the data's unit (0: estimated). Without arguments it writes a
// simulated log (a sensor with soft iron turned through a hemisphere) and calibrates that,
// checking the result against the truth that made it (exit 1 if it is more than 5 sigma off).
#include <magcal/magcal.hpp>
#include <magcal/baseline/simulation.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

namespace {

/// The columns mx, my, mz of a CSV with a header line; false (and a message) on any problem.
bool read_log(const std::string& path, Eigen::Matrix3Xd& h, std::string& error) {
  std::ifstream in(path);
  std::string line;
  if (!in || !std::getline(in, line)) {
    error = "cannot read '" + path + "'";
    return false;
  }
  std::vector<std::string> header;
  std::stringstream hs(line);
  for (std::string cell; std::getline(hs, cell, ',');) header.push_back(cell);
  int col[3] = {-1, -1, -1};
  const char* names[3] = {"mx", "my", "mz"};
  for (int a = 0; a < 3; ++a)
    for (std::size_t i = 0; i < header.size(); ++i)
      if (header[i] == names[a]) col[a] = static_cast<int>(i);
  if (col[0] < 0 || col[1] < 0 || col[2] < 0) {
    error = "'" + path + "' has no columns mx, my, mz";
    return false;
  }
  std::vector<double> values;
  while (std::getline(in, line)) {
    std::vector<double> row;
    std::stringstream rs(line);
    for (std::string cell; std::getline(rs, cell, ',');) row.push_back(std::strtod(cell.c_str(), nullptr));
    if (row.size() != header.size()) continue;  // a blank or ragged line
    for (int a = 0; a < 3; ++a) values.push_back(row[static_cast<std::size_t>(col[a])]);
  }
  h = Eigen::Map<const Eigen::Matrix3Xd>(values.data(), 3, static_cast<Eigen::Index>(values.size() / 3));
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  std::string path = argc > 1 ? argv[1] : "example_log.csv";
  double field = argc > 2 ? std::atof(argv[2]) : 0.0;
  const bool simulated = argc <= 1;
  magcal::Calibration3d truth;
  if (simulated) {
    // 2,000 readings over a 90-degree cap (a hemisphere) of a 50 uT field, noise 0.2 uT per axis.
    std::mt19937_64 rng(7);
    truth = magcal::sim::random_soft_iron_truth<3>(20.0, 0.08, 0.85, 1.15, rng);
    field = 50.0;
    const auto h = magcal::sim::readings<double, 3>(truth, field, 0.2,
                                                    magcal::sim::cap_directions(2000, 90.0, rng), rng);
    std::ofstream out(path);
    out << "t,mx,my,mz\n";
    for (Eigen::Index k = 0; k < h.cols(); ++k)
      out << 0.01 * double(k) << ',' << h(0, k) << ',' << h(1, k) << ',' << h(2, k) << '\n';
  }

  Eigen::Matrix3Xd h;
  std::string error;
  if (!read_log(path, h, error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 2;
  }
  magcal::AutoOptions<double> options;  // refine every candidate: the default
  if (field > 0) options.fit.field_strength = field;
  const auto fit = magcal::auto_fit<double, 3>(h, options);
  std::printf("%lld readings: %s\n", static_cast<long long>(h.cols()), fit.reason());
  if (!fit.ok()) return 3;  // the reason says why: too little motion, planar data, ...

  return fit.visit([&](const auto& r) {
    const auto& cal = r.calibration;
    const Eigen::Vector3d b = cal.hard_iron(), sb = r.hard_iron_sigma();
    std::printf("model %s, field %.4g, residual RMS %.3g\n", magcal::to_string(cal.model()),
                r.field_strength, r.residual_rms);
    std::printf("hard iron  %9.4f %9.4f %9.4f\n  1-sigma  %9.4f %9.4f %9.4f\n", b(0), b(1), b(2),
                sb(0), sb(1), sb(2));
    const Eigen::Matrix3d w = cal.correction();
    std::printf("correction (calibrated = W (raw - b)):\n");
    for (int i = 0; i < 3; ++i) std::printf("  %9.5f %9.5f %9.5f\n", w(i, 0), w(i, 1), w(i, 2));
    if (!simulated) return 0;
    // Against the truth: the hard iron within 5 of its own sigmas on every axis.
    int bad = 0;
    for (int i = 0; i < 3; ++i) {
      const double e = b(i) - truth.hard_iron()(i);
      std::printf("truth b_%d %9.4f, error %+8.4f (%.1f sigma)\n", i, truth.hard_iron()(i), e,
                  std::abs(e) / sb(i));
      bad += !(std::abs(e) <= 5.0 * sb(i));
    }
    return bad == 0 ? 0 : 1;
  });
}
