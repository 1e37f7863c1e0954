// Shared helpers for magcal's tests: scalar/dimension cases, tolerances, seeds.
#pragma once

#include <magcal/magcal.hpp>
#include <magcal/baseline/simulation.hpp>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>

// The heavy templates (every model's TwoStep and TwoStepAccumulator, auto_fit, diagnose, crlb,
// ekf_fit; float and double, 2-D and 3-D) are instantiated once, in the magcal_instances library
// (instances/instances.inc), rather than in every test file: Eigen's fixed-size algebra takes
// several seconds to compile per instantiation. A test that wants its own copies defines
// MAGCAL_TEST_OWN_INSTANTIATIONS (and is added with OWN_INSTANCES, tests/CMakeLists.txt).
#ifndef MAGCAL_TEST_OWN_INSTANTIATIONS
#include "magcal_instances.hpp"
#endif

// The benchmark's Monte Carlo grid (truths, coverages, noise levels), for the tests that check
// its figures: magcal::test::grid.
#include "../bench/grid.hpp"

namespace magcal::test {

namespace grid = magcal::bench::grid;

template <typename S, int D>
struct Case {
  using Scalar = S;
  static constexpr int Dim = D;
};
using F2 = Case<float, 2>;
using D2 = Case<double, 2>;
using F3 = Case<float, 3>;
using D3 = Case<double, 3>;

/// Rounding floor of a result in Scalar relative to the field: Eigen's convention of 1e-3 for
/// float is far looser than needed here; float keeps about 1e-5 of the field through a fit of
/// a few thousand samples, double about 1e-12.
template <typename Scalar>
constexpr double rounding_floor() {
  return sizeof(Scalar) == 4 ? 1e-4 : 1e-9;
}

/// A reproducible generator whose seed is printed, so a failure can be replayed.
inline std::mt19937_64 seeded(std::uint64_t seed, const char* what) {
  std::printf("seed %llu: %s\n", static_cast<unsigned long long>(seed), what);
  return std::mt19937_64(seed);
}

}  // namespace magcal::test
