// Tests of the EKF baseline (include/magcal/baseline/ekf.hpp): convergence against ground truth within its
// own 3-sigma, the pseudo-measurement's Jacobian and variance, failure as Status, and no heap in
// update().
//
// The allocation guard: EIGEN_RUNTIME_NO_MALLOC makes Eigen check a flag on every heap
// allocation; eigen_assert is redirected to throw so that the test can show the guard trips on a
// dynamic allocation inside the guarded region instead of aborting the run.
#define EIGEN_RUNTIME_NO_MALLOC
#include <stdexcept>
struct EigenAssertion : std::runtime_error {
  using std::runtime_error::runtime_error;
};
#define eigen_assert(x) \
  do {                  \
    if (!(x)) throw EigenAssertion(#x); \
  } while (false)

#include "magcal/baseline/ekf.hpp"
#include "magcal/baseline/simulation.hpp"

#include "catch.hpp"

#include <Eigen/Core>

#include <cmath>
#include <cstdio>
#include <limits>
#include <random>

namespace {

template <typename Scalar>
Scalar tol() {
  return std::is_same<Scalar, float>::value ? Scalar(1e-3) : Scalar(1e-6);
}

// A filter started near the truth with a covariance that covers the start error.
template <typename Scalar, int Dim>
magcal::EkfOptions<Scalar, Dim> good_guess(const magcal::Calibration<double, Dim>& truth,
                                           double field, double sigma, std::mt19937_64& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  magcal::EkfOptions<Scalar, Dim> o;
  o.field_strength = Scalar(field);
  o.noise_sigma = Scalar(sigma);
  const double b_sd = 0.05 * field, s_sd = 0.02;
  for (int i = 0; i < Dim; ++i) {
    o.initial_hard_iron(i) = Scalar(truth.hard_iron()(i) + b_sd * g(rng));
    o.initial_scale_factors(i) = Scalar(truth.scale_factors()(i) + s_sd * g(rng));
  }
  o.initial_covariance = magcal::EkfOptions<Scalar, Dim>::default_covariance(Scalar(b_sd), Scalar(s_sd));
  return o;
}

template <typename Scalar, int Dim>
void check_converges(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const double field = 0.5, sigma = 0.005 * field;
  const auto truth = magcal::sim::random_axis_truth<Dim>(0.2 * field, 0.9, 1.1, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
  if constexpr (Dim == 3) {
    u = magcal::sim::cap_directions(2000, 180.0, rng);
  } else {
    u = magcal::sim::arc_directions(2000, 360.0, rng);
  }
  const auto h = magcal::sim::readings<Scalar, Dim>(truth, field, sigma, u, rng);
  magcal::Ekf<Scalar, Dim> ekf(good_guess<Scalar, Dim>(truth, field, sigma, rng));
  REQUIRE(ekf.status() == magcal::Status::Ok);
  for (Eigen::Index k = 0; k < h.cols(); ++k) REQUIRE(ekf.update(h.col(k)) == magcal::Status::Ok);
  const auto p = ekf.covariance();
  const auto x = ekf.state();
  for (int i = 0; i < Dim; ++i) {
    const double eb = double(x(i)) - truth.hard_iron()(i);
    const double es = double(x(Dim + i)) - truth.scale_factors()(i);
    const double sb = std::sqrt(double(p(i, i))), ss = std::sqrt(double(p(Dim + i, Dim + i)));
    INFO("seed " << seed << " axis " << i << " b err " << eb << " sd " << sb << " s err " << es
                 << " sd " << ss);
    CHECK(std::abs(eb) <= 3.0 * sb);
    CHECK(std::abs(es) <= 3.0 * ss);
    // And the filter is not trivially "consistent" by staying uncertain: its sigma has shrunk
    // to the order of the Cramer-Rao bound (sqrt(3) sigma / sqrt(N) ~ 1e-4 here).
    CHECK(sb < 1e-3 * field);
  }
  // Symmetric, positive diagonal.
  CHECK((p - p.transpose()).cwiseAbs().maxCoeff() <= Scalar(0));
  CHECK(p.diagonal().minCoeff() > Scalar(0));
}

}  // namespace

TEMPLATE_TEST_CASE("EKF converges on easy data within its own 3 sigma", "[ekf]", float, double) {
  for (std::uint64_t seed : {11u, 12u, 13u}) {
    std::printf("test_ekf: convergence seed %llu (%s)\n", static_cast<unsigned long long>(seed),
                sizeof(TestType) == 4 ? "float" : "double");
    SECTION("3-D, seed " + std::to_string(seed)) { check_converges<TestType, 3>(seed); }
    SECTION("2-D, seed " + std::to_string(seed)) { check_converges<TestType, 2>(seed); }
  }
}

TEST_CASE("EKF pseudo-measurement Jacobian matches finite differences", "[ekf]") {
  using Ekf = magcal::Ekf3d;
  const std::uint64_t seed = 21;
  std::printf("test_ekf: jacobian seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  Ekf::Options o;
  o.field_strength = 0.5;
  o.noise_sigma = 0.01;
  for (int trial = 0; trial < 20; ++trial) {
    Ekf::StateVector x;
    x << 0.1 * uni(rng), 0.1 * uni(rng), 0.1 * uni(rng), 1.0 + 0.2 * uni(rng),
        1.0 + 0.2 * uni(rng), 1.0 + 0.2 * uni(rng);
    const Ekf::Vector h(0.6 * uni(rng), 0.6 * uni(rng), 0.6 * uni(rng));
    Ekf::StateVector jac;
    Ekf::measurement(x, h, o, &jac);
    for (int j = 0; j < Ekf::States; ++j) {
      const double step = 1e-6;
      Ekf::StateVector xp = x, xm = x;
      xp(j) += step;
      xm(j) -= step;
      const double fd = (Ekf::measurement(xp, h, o) - Ekf::measurement(xm, h, o)) / (2 * step);
      INFO("trial " << trial << " state " << j);
      CHECK(std::abs(fd - jac(j)) <= 1e-6 * (1.0 + std::abs(jac(j))));
    }
  }
}

TEST_CASE("EKF measurement variance and bias match Monte Carlo at the truth", "[ekf]") {
  using Ekf = magcal::Ekf3d;
  const std::uint64_t seed = 31;
  std::printf("test_ekf: measurement-variance seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  Ekf::Options o;
  o.field_strength = 0.5;
  o.noise_sigma = 0.05;  // large (10 % of the field) so the second-order term is visible
  Ekf::StateVector x;
  x << 0.1, -0.05, 0.2, 1.1, 0.9, 1.05;
  const Eigen::Vector3d u = Eigen::Vector3d(0.3, -0.5, 0.8).normalized();
  const Eigen::Vector3d h0 = x.tail<3>().cwiseProduct(o.field_strength * u) + x.head<3>();
  double r_model = 0;
  Ekf::measurement(x, h0, o, nullptr, &r_model);
  const int n = 200000;
  double sum = 0, sum2 = 0;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector3d h = h0 + o.noise_sigma * Eigen::Vector3d(g(rng), g(rng), g(rng));
    const double z = Ekf::measurement(x, h, o);
    sum += z;
    sum2 += z * z;
  }
  const double mean = sum / n, var = sum2 / n - mean * mean;
  INFO("mean " << mean << " var " << var << " model var " << r_model);
  // The bias correction makes the pseudo-measurement zero-mean at the truth (to MC precision).
  CHECK(std::abs(mean) <= 4.0 * std::sqrt(var / n));
  // The variance is exact for the quadratic form when evaluated at the noise-free reading.
  CHECK(std::abs(var / r_model - 1.0) <= 0.02);
}

TEST_CASE("EKF reports bad input and bad options as Status", "[ekf]") {
  magcal::Ekf3d::Options o;
  o.field_strength = 0.5;
  SECTION("non-finite reading leaves the state unchanged") {
    magcal::Ekf3d ekf(o);
    const auto x0 = ekf.state();
    const Eigen::Vector3d bad(0.1, std::numeric_limits<double>::quiet_NaN(), 0.2);
    CHECK(ekf.update(bad) == magcal::Status::NonFiniteInput);
    CHECK(ekf.state() == x0);
    CHECK(ekf.updates() == 0);
  }
  SECTION("zero noise and zero covariance: innovation variance 0 is a status, not NaN") {
    o.noise_sigma = 0;
    o.initial_covariance.setZero();
    magcal::Ekf3d ekf(o);
    CHECK(ekf.update(Eigen::Vector3d(0.3, 0.2, 0.1)) == magcal::Status::NumericalFailure);
    CHECK(ekf.state().allFinite());
  }
  SECTION("invalid field strength") {
    o.field_strength = -1;
    magcal::Ekf3d ekf(o);
    CHECK(ekf.status() == magcal::Status::InvalidFieldStrength);
    CHECK(ekf.update(Eigen::Vector3d(0.3, 0.2, 0.1)) == magcal::Status::InvalidFieldStrength);
  }
  SECTION("non-positive initial scale factor") {
    o.initial_scale_factors(1) = 0;
    magcal::Ekf3d ekf(o);
    CHECK(ekf.status() == magcal::Status::Degenerate);
  }
  SECTION("a reading at the hard iron with huge covariance cannot push a scale factor negative") {
    o.initial_covariance = magcal::Ekf3d::Options::default_covariance(100.0, 100.0);
    magcal::Ekf3d ekf(o);
    int diverged = 0;
    std::mt19937_64 rng(41);
    std::printf("test_ekf: divergence seed 41\n");
    std::normal_distribution<double> g(0.0, 1.0);
    for (int k = 0; k < 200; ++k) {
      const magcal::Status s = ekf.update(Eigen::Vector3d(5 * g(rng), 5 * g(rng), 5 * g(rng)));
      if (s == magcal::Status::Diverged) ++diverged;
      REQUIRE(ekf.state().allFinite());
      REQUIRE(ekf.scale_factors().minCoeff() > 0);
    }
    CHECK(diverged == ekf.diverged());
  }
  SECTION("ekf_fit refuses too few samples") {
    Eigen::Matrix<double, 3, Eigen::Dynamic> h(3, 3);
    h.setOnes();
    CHECK(magcal::ekf_fit(h, o).status == magcal::Status::TooFewSamples);
  }
}

TEMPLATE_TEST_CASE("EKF update() does not allocate", "[ekf][malloc]", float, double) {
  std::mt19937_64 rng(51);
  std::printf("test_ekf: no-malloc seed 51\n");
  const auto truth = magcal::sim::random_axis_truth<3>(0.1, 0.9, 1.1, rng);
  const auto u = magcal::sim::cap_directions(100, 180.0, rng);
  const auto h = magcal::sim::readings<TestType, 3>(truth, 0.5, 0.002, u, rng);
  typename magcal::Ekf<TestType, 3>::Options o;
  o.field_strength = TestType(0.5);
  o.noise_sigma = TestType(0.002);
  magcal::Ekf<TestType, 3> ekf(o);
  magcal::Ekf<TestType, 2> ekf2;  // 2-D too
  Eigen::internal::set_is_malloc_allowed(false);
  REQUIRE_FALSE(Eigen::internal::is_malloc_allowed());
  for (Eigen::Index k = 0; k < h.cols(); ++k) {
    const Eigen::Matrix<TestType, 3, 1> hk = h.col(k);
    ekf.update(hk);
    ekf2.update(hk.template head<2>());
  }
  (void)ekf.calibration();
  // The guard is really on: a dynamic allocation in the same region trips it.
  bool tripped = false;
  try {
    Eigen::Matrix<TestType, Eigen::Dynamic, Eigen::Dynamic> m(16, 16);
    m.setZero();
  } catch (const EigenAssertion&) {
    tripped = true;
  }
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(tripped);
  CHECK(ekf.updates() > 90);
}
