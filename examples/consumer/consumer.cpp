// Uses the installed magcal: a streaming calibration of simulated readings.
#include <magcal/magcal.hpp>
#include <magcal/baseline/simulation.hpp>

#include <cstdio>

int main() {
  std::mt19937_64 rng(7);
  const auto truth = magcal::Calibration3d::from_scale_factors(Eigen::Vector3d(100, -50, 20),
                                                               Eigen::Vector3d(1.1, 0.9, 1.0));
  const auto h = magcal::sim::readings<double, 3>(truth, 1000.0, 1.0,
                                                  magcal::sim::cap_directions(2000, 180.0, rng), rng);
  magcal::TwoStepAccumulator3d acc;
  for (Eigen::Index k = 0; k < h.cols(); ++k) acc.add(h.col(k));
  magcal::TwoStepOptions<double> opt;
  opt.field_strength = 1000.0;
  const auto r = acc.solve(opt);
  std::printf("consumer: %s, hard iron %.2f %.2f %.2f\n", magcal::to_string(r.status),
              r.calibration.hard_iron()(0), r.calibration.hard_iron()(1), r.calibration.hard_iron()(2));
  const bool good = r.ok() && (r.calibration.hard_iron() - truth.hard_iron()).norm() < 1.0;
  return good ? 0 : 1;
}
