// The C++ side of python/bench/speed.py: times magcal's batch fit (TwoStep, no diagnostics), the
// same fit with what pymagcal.fit(refine=False) does beside it (diagnose() and the acceptance
// gates' assess(), as python/src/scalar_impl.hpp fit_one() calls them), and the accumulator, on
// the same samples the Python side fits, read from a raw little-endian file of N x 3 doubles
// (row-major, as numpy's tofile() writes them). Prints one JSON line.
//   cpp_fit_time FILE N REPEATS
#include <magcal/magcal.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <type_traits>
#include <vector>

template <typename F>
double best_seconds(int repeats, F&& f) {
  double best = 1e300;
  for (int i = 0; i < repeats; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    const auto t1 = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double>(t1 - t0).count());
  }
  return best;
}

int main(int argc, char** argv) {
  if (argc != 4) return 2;
  const long n = std::atol(argv[2]);
  const int repeats = std::atoi(argv[3]);
  std::vector<double> v(static_cast<std::size_t>(n) * 3);
  std::ifstream in(argv[1], std::ios::binary);
  in.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(v.size() * sizeof(double)));
  if (!in) return 1;
  std::vector<float> vf(v.begin(), v.end());
  const Eigen::Map<const Eigen::Matrix<double, 3, Eigen::Dynamic>> h(v.data(), 3, n);
  const Eigen::Map<const Eigen::Matrix<float, 3, Eigen::Dynamic>> hf(vf.data(), 3, n);
  magcal::TwoStepOptions<double> o;
  o.field_strength = 50.0;
  magcal::TwoStepOptions<float> of;
  of.field_strength = 50.0f;
  double sink = 0;
  const double axis_d = best_seconds(repeats, [&] {
    sink += magcal::TwoStep<double, 3, magcal::model::Axis>().fit(h, o).residual_rms;
  });
  const double full_d = best_seconds(repeats, [&] {
    sink += magcal::TwoStep<double, 3, magcal::model::Full>().fit(h, o).residual_rms;
  });
  const double axis_f = best_seconds(repeats, [&] {
    sink += magcal::TwoStep<float, 3, magcal::model::Axis>().fit(hf, of).residual_rms;
  });
  // The fit as pymagcal.fit(model, refine=False) makes it: the two-step, its diagnosis and gates.
  const auto gated = [&](auto model, const auto& samples, const auto& options) {
    using M = decltype(model);
    using S = typename std::decay_t<decltype(samples)>::Scalar;
    const auto r = magcal::TwoStep<S, 3, M>().fit(samples, options);
    const auto d = magcal::diagnose<M>(r, samples);
    const auto q = magcal::assess(r, d, samples, magcal::QualityOptions<S>{});
    return static_cast<double>(r.residual_rms) + (q.accepted() ? 1.0 : 0.0);
  };
  const double axis_d_gated = best_seconds(repeats, [&] { sink += gated(magcal::model::Axis{}, h, o); });
  const double full_d_gated = best_seconds(repeats, [&] { sink += gated(magcal::model::Full{}, h, o); });
  const double axis_f_gated = best_seconds(repeats, [&] { sink += gated(magcal::model::Axis{}, hf, of); });
  const double acc_d = best_seconds(repeats, [&] {
    magcal::TwoStepAccumulator<double, 3> a;
    for (long k = 0; k < n; ++k) a.add(h.col(k));
    sink += a.solve(o).residual_rms;
  });
  std::printf("{\"axis_double\": %.6f, \"full_double\": %.6f, \"axis_float\": %.6f, "
              "\"axis_double_gated\": %.6f, \"full_double_gated\": %.6f, \"axis_float_gated\": %.6f, "
              "\"accumulator_axis_double\": %.6f, \"sink\": %g}\n",
              axis_d, full_d, axis_f, axis_d_gated, full_d_gated, axis_f_gated, acc_d, sink);
  return 0;
}
