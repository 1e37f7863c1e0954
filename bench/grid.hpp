// The Monte Carlo grid that the benchmark (bench/accuracy.cpp, models.cpp, refine.cpp) and the
// tests that check its figures (tests/test_float_double.cpp, test_auto.cpp, ...; through
// tests/test_support.hpp) draw from: the field, the truths, the coverages, the noise levels.
// One definition, so that a test "on the benchmark's grid" is on it.
//
// Build-internal: header-only on magcal/simulation.hpp, neither installed nor exported. Each
// function makes the same calls on the generator, in the same order, as the code it replaced,
// so every sample is unchanged.
#pragma once

#include "magcal/baseline/simulation.hpp"

#include <Eigen/Core>

#include <array>
#include <random>

namespace magcal::bench::grid {

/// The field strength of the grid, F = 0.5 (the data's unit is the gauss): the total field for
/// 3-D, the horizontal field for the level 2-D pair.
inline constexpr double kField = 0.5;

/// Axis truths: scale factors 1 + sf uniform in [kScaleMin, kScaleMax] per axis.
inline constexpr double kScaleMin = 0.85, kScaleMax = 1.15;

/// Soft truths: a symmetric A with diagonal in [kSoftEigMin, kSoftEigMax], off-diagonal up to
/// kSoftOffDiagonal, eigenvalues in [kSoftEigMin, kSoftEigMax] (sim::random_soft_iron_truth).
inline constexpr double kSoftOffDiagonal = 0.1, kSoftEigMin = 0.8, kSoftEigMax = 1.2;

/// Noise sigma per axis as fractions of F: 0.1 %, 0.5 %, 2 %.
inline constexpr std::array<double, 3> kNoise{{0.001, 0.005, 0.02}};

/// The accuracy grid's hard iron: each component uniform in [-hi F, hi F], hi in {0.1, 1}.
inline constexpr std::array<double, 2> kHardIron{{0.1, 1.0}};

/// A coverage of the accuracy grid: 3-D, a cap of half-angle `deg` about the sensor's +z axis
/// (180: the full sphere); 2-D, a level swing of `deg` degrees of heading from heading 0.
struct Coverage {
  const char* name;
  int dim;
  double deg;
};
inline constexpr std::array<Coverage, 5> kCoverages{{{"sphere", 3, 180.0},
                                                     {"cap90", 3, 90.0},
                                                     {"cap45", 3, 45.0},
                                                     {"arc360", 2, 360.0},
                                                     {"arc120", 2, 120.0}}};

/// An axis truth: hard iron uniform in [-hard_iron_max, hard_iron_max] per axis, scale factors
/// in [kScaleMin, kScaleMax].
template <int Dim>
Calibration<double, Dim> axis_truth(double hard_iron_max, std::mt19937_64& rng) {
  return sim::random_axis_truth<Dim>(hard_iron_max, kScaleMin, kScaleMax, rng);
}

/// A soft truth: hard iron as axis_truth's, soft iron as kSoftOffDiagonal, kSoftEigMin and
/// kSoftEigMax say.
template <int Dim>
Calibration<double, Dim> soft_truth(double hard_iron_max, std::mt19937_64& rng) {
  return sim::random_soft_iron_truth<Dim>(hard_iron_max, kSoftOffDiagonal, kSoftEigMin, kSoftEigMax, rng);
}

/// `n` directions of an accuracy-grid coverage (about +z; from heading 0).
template <int Dim>
Eigen::Matrix<double, Dim, Eigen::Dynamic> directions(const Coverage& c, Eigen::Index n, std::mt19937_64& rng) {
  if constexpr (Dim == 3) {
    return sim::cap_directions(n, c.deg, rng);
  } else {
    return sim::arc_directions(n, c.deg, rng);
  }
}

/// A sensor axis drawn at random: +x, +y, +z, -x, -y, -z with equal chance.
inline Eigen::Vector3d random_sensor_axis(std::mt19937_64& rng) {
  std::uniform_int_distribution<int> pick(0, 5);
  const int k = pick(rng);
  Eigen::Vector3d v = Eigen::Vector3d::Zero();
  v(k % 3) = k < 3 ? 1.0 : -1.0;
  return v;
}

/// `n` directions on a cap of half-angle `cap_deg` about a random pole (drawn first).
inline Eigen::Matrix<double, 3, Eigen::Dynamic> cap_about_random_pole(Eigen::Index n, double cap_deg,
                                                                       std::mt19937_64& rng) {
  return sim::cap_directions(n, cap_deg, rng, sim::random_unit_vector(rng));
}

/// `n` level directions on an arc of `arc_deg` degrees from a start heading uniform in
/// [0, 360) (drawn first).
inline Eigen::Matrix<double, 2, Eigen::Dynamic> arc_from_random_start(Eigen::Index n, double arc_deg,
                                                                       std::mt19937_64& rng) {
  std::uniform_real_distribution<double> start(0.0, 360.0);
  return sim::arc_directions(n, arc_deg, rng, start(rng));
}

}  // namespace magcal::bench::grid
