// magcal example: streaming calibration in an embedded-style loop.
//
// The readings arrive one at a time (here from a simulated sensor; on a target, from the
// magnetometer's interrupt or driver). A TwoStepAccumulator holds the calibration's normal
// equations in fixed memory (sizeof is printed: no buffer of samples, no heap), add() takes each
// reading in O(1), and solve() runs every 250 readings, as a task would at a low rate. The
// firmware switches to the new calibration only when solve() says Ok and the motion has covered
// enough of the sphere; until then it keeps the previous one. float throughout, as on a
// Cortex-M4F. Exit 1 if the final calibration is not within 2 % of the field of the truth.
#include <magcal/magcal.hpp>
#include <magcal/baseline/simulation.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

int main() {
  using Accumulator = magcal::TwoStepAccumulator<float, 3, magcal::model::Axis>;
  // The sensor: hard iron and scale factors (unknown to the firmware), 0.5 G field, noise 0.5 %.
  std::mt19937_64 rng(3);
  const auto truth = magcal::sim::random_axis_truth<3>(0.4, 0.85, 1.15, rng);
  const float field = 0.5f;
  // A slow tumble that visits more and more of the sphere (a user turning the device over): the
  // directions ordered from the +z pole down, so the visited cap grows with time.
  Eigen::Matrix3Xd directions = magcal::sim::cap_directions(3000, 180.0, rng);
  std::vector<Eigen::Index> order(static_cast<std::size_t>(directions.cols()));
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<Eigen::Index>(i);
  std::sort(order.begin(), order.end(),
            [&](Eigen::Index a, Eigen::Index b) { return directions(2, a) > directions(2, b); });
  const Eigen::Matrix3Xd sorted = directions(Eigen::all, order);
  directions = sorted;
  const auto readings = magcal::sim::readings<float, 3>(truth, field, 0.0025, directions, rng);

  static Accumulator acc;  // in .bss on a target: fixed size, no heap
  magcal::TwoStepOptions<float> options;
  options.field_strength = field;
  options.min_coverage = 0.3f;  // refuse a fit from too little of the sphere
  magcal::Calibration3f in_use;  // identity until the first good fit
  int updates = 0;
  std::printf("accumulator: %zu bytes, fixed\n", sizeof(Accumulator));
  for (Eigen::Index k = 0; k < readings.cols(); ++k) {
    acc.add(readings.col(k));  // the driver's callback: O(1), no allocation
    if ((k + 1) % 250 != 0) continue;
    const auto r = acc.solve(options);  // the low-rate task
    if (r.ok()) {
      in_use = r.calibration;
      ++updates;
    }
    std::printf("%5lld readings: %s%s\n", static_cast<long long>(k + 1), r.reason(),
                r.ok() ? "  -> calibration updated" : "");
  }
  const Eigen::Vector3f err = in_use.hard_iron() - truth.hard_iron().cast<float>();
  std::printf("%d updates; hard iron error %.5f %.5f %.5f G\n", updates, double(err(0)), double(err(1)),
              double(err(2)));
  return updates > 0 && err.cwiseAbs().maxCoeff() < 0.02f * field ? 0 : 1;
}
