// Tests of the Cramer-Rao bound (include/magcal/fit/crlb.hpp): the hand-derived cases, and a Monte
// Carlo check that an efficient estimator on full coverage reaches the bound (axis model); for
// the Sphere and Full models the hand-derived cases, nesting, rotation invariance,
// identifiability and a finite-difference check of the derivation (no full-model estimator yet,
// so no Monte Carlo for it).
#include "magcal/fit/crlb.hpp"
#include "magcal/fit/diagnostics.hpp"
#include "magcal/baseline/ekf.hpp"
#include "magcal/baseline/simulation.hpp"
#include "magcal_instances.hpp"  // crlb, ekf_fit: compiled once (instances/)

#include "magcal/fit/refine.hpp"

#include "catch.hpp"

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <type_traits>
#include <vector>

namespace {

// magcal::crlb() with the directions (double, from sim::) cast to the scalar first: the values
// its add_all() casts them to, so the same bound, and for float the instantiation compiled once
// in instances/ (directions of the bound's own scalar) instead of one more in this file.
template <typename Model = magcal::model::Axis, typename S, int D, typename Derived>
magcal::CrlbResult<S, D, Model> crlb_of(const magcal::Calibration<S, D>& truth, S field, S sigma,
                                        const Eigen::MatrixBase<Derived>& u) {
  const Eigen::Matrix<S, D, Eigen::Dynamic> us = u.template cast<S>();
  return magcal::crlb<Model>(truth, field, sigma, us);
}

template <typename Scalar>
double rel_tol() {
  return std::is_same<Scalar, float>::value ? 1e-3 : 1e-6;
}

}  // namespace

// Hand derivation (hard iron only, A = I, R known): each sample h = R u + b + n informs b only
// through the noise along the normal u (the tangential noise is absorbed by the unknown
// direction), so J_bb = sum_k u_k u_k' / sigma^2. For uniform directions E[u u'] = I/3:
// J_bb -> N / (3 sigma^2) I and the bound on b alone is 3 sigma^2 / N per axis.
TEMPLATE_TEST_CASE("CRLB: hard iron only equals sum u u' / sigma^2, ~ 3 sigma^2 / N", "[crlb]",
                   float, double) {
  const std::uint64_t seed = 101;
  std::printf("test_crlb: hard-iron-only seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  const int n = 20000;
  const double sigma = 0.01, field = 0.5;
  const auto u = magcal::sim::cap_directions(n, 180.0, rng);
  const magcal::Calibration<TestType, 3> identity;
  const auto res = crlb_of(identity, TestType(field), TestType(sigma), u);
  REQUIRE(res.ok());
  // Exact: the b block of the information is sum u u' / sigma^2.
  const Eigen::Matrix3d sum_uu = u * u.transpose();
  const Eigen::Matrix3d jbb = res.information.template topLeftCorner<3, 3>().template cast<double>();
  CHECK((jbb - sum_uu / (sigma * sigma)).cwiseAbs().maxCoeff() <=
        rel_tol<TestType>() * 10 * jbb.cwiseAbs().maxCoeff());
  // Statistical: N/(3 sigma^2) I within the sampling spread of the directions (~1 % here).
  const Eigen::Matrix3d cov_b_only = jbb.inverse();
  for (int i = 0; i < 3; ++i) {
    CHECK(std::abs(cov_b_only(i, i) / (3 * sigma * sigma / n) - 1.0) <= 0.03);
    for (int j = 0; j < 3; ++j)
      if (i != j) CHECK(std::abs(cov_b_only(i, j)) <= 0.03 * 3 * sigma * sigma / n);
  }
}

// Full parameter set, A = I, uniform directions. Moments of the uniform sphere: E[u_i^2] = 1/3,
// E[u_i^4] = 1/5, E[u_i^2 u_j^2] = 1/15, odd moments 0. Then F_bs = 0 and
// F_ss = N R^2 / (15 sigma^2) (2 I + 1 1'), whose inverse is 15 sigma^2 / (2 N R^2) (I - 1 1'/5):
// var(s_i) = 6 sigma^2 / (N R^2), cov(s_i, s_j) = -1.5 sigma^2 / (N R^2), var(b_i) = 3 sigma^2 / N.
// Circle: E[u_i^2] = 1/2, E[u_i^4] = 3/8, E[u_1^2 u_2^2] = 1/8: F_ss = N R^2/(8 sigma^2)(2I + 1 1'),
// var(s_i) = 3 sigma^2 / (N R^2), cov = -sigma^2 / (N R^2), var(b_i) = 2 sigma^2 / N.
TEST_CASE("CRLB: all parameters, identity truth, uniform sphere and circle", "[crlb]") {
  const std::uint64_t seed = 102;
  std::printf("test_crlb: full-parameter seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  const int n = 40000;
  const double sigma = 0.01, field = 0.5;
  const double vb = sigma * sigma / n, vs = sigma * sigma / (n * field * field);
  SECTION("sphere") {
    const auto u = magcal::sim::cap_directions(n, 180.0, rng);
    const auto res = crlb_of(magcal::Calibration3d(), field, sigma, u);
    REQUIRE(res.ok());
    for (int i = 0; i < 3; ++i) {
      CHECK(std::abs(res.covariance(i, i) / (3 * vb) - 1) <= 0.03);
      CHECK(std::abs(res.covariance(3 + i, 3 + i) / (6 * vs) - 1) <= 0.03);
      for (int j = 0; j < 3; ++j)
        if (j != i) CHECK(std::abs(res.covariance(3 + i, 3 + j) / (-1.5 * vs) - 1) <= 0.05);
    }
  }
  SECTION("circle") {
    const auto u = magcal::sim::arc_directions(n, 360.0, rng);
    const auto res = crlb_of(magcal::Calibration2d(), field, sigma, u);
    REQUIRE(res.ok());
    for (int i = 0; i < 2; ++i) {
      CHECK(std::abs(res.covariance(i, i) / (2 * vb) - 1) <= 0.03);
      CHECK(std::abs(res.covariance(2 + i, 2 + i) / (3 * vs) - 1) <= 0.03);
    }
    CHECK(std::abs(res.covariance(2, 3) / (-1 * vs) - 1) <= 0.05);
  }
}

TEST_CASE("CRLB: degenerate and too-few-sample inputs are Status", "[crlb]") {
  magcal::CramerRao3d acc(magcal::Calibration3d(), 0.5, 0.01);
  acc.add(Eigen::Vector3d::UnitZ());
  CHECK(acc.bound().status == magcal::Status::TooFewSamples);
  for (int k = 0; k < 20; ++k) acc.add(Eigen::Vector3d::UnitZ());  // one direction only
  CHECK(acc.bound().status == magcal::Status::Degenerate);
}

TEST_CASE("CRLB: merge equals adding the samples to one accumulator", "[crlb]") {
  std::mt19937_64 rng(103);
  std::printf("test_crlb: merge seed 103\n");
  const auto truth = magcal::sim::random_axis_truth<3>(0.1, 0.9, 1.1, rng);
  const auto u = magcal::sim::cap_directions(200, 90.0, rng);
  magcal::CramerRao3d all(truth, 0.5, 0.01), a(truth, 0.5, 0.01), b(truth, 0.5, 0.01);
  all.add_all(u);
  a.add_all(u.leftCols(80));
  b.add_all(u.rightCols(120));
  a.merge(b);
  CHECK((a.information() - all.information()).cwiseAbs().maxCoeff() <=
        1e-9 * all.information().cwiseAbs().maxCoeff());
}

// An efficient estimator reaches the bound: the library's maximum-likelihood refinement
// (refine.hpp, from the two-step), over many trials on one fixed truth and one fixed set of directions
// (the bound is conditional on them), with only the noise redrawn.
TEST_CASE("CRLB: Monte Carlo, an efficient estimator on full coverage reaches the bound",
          "[crlb][montecarlo]") {
  const std::uint64_t seed = 104;
  std::printf("test_crlb: Monte Carlo seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  const double field = 0.5, sigma = 0.005 * field;
  const int n = 300, trials = 400;
  SECTION("3-D sphere") {
    const auto truth = magcal::sim::random_axis_truth<3>(0.5 * field, 0.9, 1.1, rng);
    const auto u = magcal::sim::cap_directions(n, 180.0, rng);
    const auto bound = crlb_of(truth, field, sigma, u);
    REQUIRE(bound.ok());
    Eigen::Matrix<double, 6, 1> sum2 = Eigen::Matrix<double, 6, 1>::Zero();
    for (int t = 0; t < trials; ++t) {
      const auto h = magcal::sim::readings<double, 3>(truth, field, sigma, u, rng);
      magcal::TwoStepOptions<double> opt;
      opt.field_strength = field;
      const auto ml = magcal::refined_fit<magcal::model::Axis>(h, opt);
      REQUIRE(ml.ok());
      Eigen::Matrix<double, 6, 1> e;
      e << ml.calibration.hard_iron() - truth.hard_iron(),
          ml.calibration.scale_factors() - truth.scale_factors();
      sum2 += e.cwiseAbs2();
    }
    const Eigen::Matrix<double, 6, 1> ratio =
        (sum2 / trials).cwiseQuotient(bound.covariance.diagonal()).cwiseSqrt();
    INFO("RMSE/CRLB per parameter: " << ratio.transpose());
    // 400 trials: the sampling spread of an RMSE ratio is about 1/sqrt(2*400) = 3.5 %.
    CHECK(ratio.minCoeff() >= 0.88);
    CHECK(ratio.maxCoeff() <= 1.12);
  }
  SECTION("2-D circle") {
    const auto truth = magcal::sim::random_axis_truth<2>(0.5 * field, 0.9, 1.1, rng);
    const auto u = magcal::sim::arc_directions(n, 360.0, rng);
    const auto bound = crlb_of(truth, field, sigma, u);
    REQUIRE(bound.ok());
    Eigen::Vector4d sum2 = Eigen::Vector4d::Zero();
    for (int t = 0; t < trials; ++t) {
      const auto h = magcal::sim::readings<double, 2>(truth, field, sigma, u, rng);
      magcal::TwoStepOptions<double> opt;
      opt.field_strength = field;
      const auto ml = magcal::refined_fit<magcal::model::Axis>(h, opt);
      REQUIRE(ml.ok());
      Eigen::Vector4d e;
      e << ml.calibration.hard_iron() - truth.hard_iron(),
          ml.calibration.scale_factors() - truth.scale_factors();
      sum2 += e.cwiseAbs2();
    }
    const Eigen::Vector4d ratio = (sum2 / trials).cwiseQuotient(bound.covariance.diagonal()).cwiseSqrt();
    INFO("RMSE/CRLB per parameter: " << ratio.transpose());
    CHECK(ratio.minCoeff() >= 0.88);
    CHECK(ratio.maxCoeff() <= 1.12);
  }
}

TEST_CASE("CRLB: a narrower cap gives a larger bound", "[crlb]") {
  std::mt19937_64 rng(105);
  std::printf("test_crlb: cap seed 105\n");
  const auto truth = magcal::sim::random_axis_truth<3>(0.1, 0.9, 1.1, rng);
  double last = 0;
  for (double cap : {180.0, 90.0, 45.0}) {
    const auto u = magcal::sim::cap_directions(1000, cap, rng);
    const auto b = crlb_of(truth, 0.5, 0.0025, u);
    REQUIRE(b.ok());
    CHECK(b.hard_iron_trace() > last);
    last = b.hard_iron_trace();
  }
}

// ---- The bound for every model (Sphere, Axis, Full; layout of include/magcal/models/tags.hpp).

namespace {

template <typename Scalar>
const char* scalar_name() {
  return std::is_same<Scalar, float>::value ? "float" : "double";
}

std::mt19937_64 seeded(std::uint64_t seed, const char* what, const char* scalar) {
  std::printf("test_crlb: %s [%s] seed %llu\n", what, scalar, static_cast<unsigned long long>(seed));
  return std::mt19937_64(seed);
}

/// The hand-derived information for A = I (n = u, |n| = 1): F = sum g g' / sigma^2 with
///   Sphere g = [u; R],  Full g = [u; R u o u; 2 R u_i u_j (i < j, row by row)],
/// so every entry is a sum of the directions' moments (u o u: elementwise square). Double.
template <typename Model, int Dim>
Eigen::MatrixXd identity_information(const Eigen::Matrix<double, Dim, Eigen::Dynamic>& u,
                                     double field, double sigma) {
  const int p = Model::template parameters<Dim>;
  Eigen::MatrixXd f = Eigen::MatrixXd::Zero(p, p);
  Eigen::VectorXd g(p);
  for (Eigen::Index k = 0; k < u.cols(); ++k) {
    const Eigen::Matrix<double, Dim, 1> uk = u.col(k);
    g.head(Dim) = uk;
    if constexpr (std::is_same<Model, magcal::model::Sphere>::value) {
      g(Dim) = field;
    } else {
      g.segment(Dim, Dim) = field * uk.cwiseAbs2();
      int q = 2 * Dim;
      for (int i = 0; i < Dim; ++i)
        for (int j = i + 1; j < Dim; ++j) g(q++) = 2 * field * uk(i) * uk(j);
    }
    f += g * g.transpose() / (sigma * sigma);
  }
  return f;
}

/// max |a - b| relative to max |b|.
double rel_diff(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a - b).cwiseAbs().maxCoeff() / b.cwiseAbs().maxCoeff();
}

/// Smallest eigenvalue of the symmetric `m` scaled to the unit diagonal of `scale` (both
/// covariances; the scaling makes b and the distortion comparable).
double scaled_min_eigenvalue(const Eigen::MatrixXd& m, const Eigen::MatrixXd& scale) {
  const Eigen::VectorXd s = scale.diagonal().cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd x = s.asDiagonal() * m * s.asDiagonal();
  return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(0.5 * (x + x.transpose())).eigenvalues()(0);
}

/// A random symmetric positive definite distortion near I: I + (M + M') / 2, M_ij ~ N(0, spread^2).
template <int Dim>
Eigen::Matrix<double, Dim, Dim> random_symmetric_distortion(double spread, std::mt19937_64& rng) {
  std::normal_distribution<double> nd(0.0, spread);
  Eigen::Matrix<double, Dim, Dim> m;
  for (int i = 0; i < Dim * Dim; ++i) m(i) = nd(rng);
  return Eigen::Matrix<double, Dim, Dim>::Identity() + 0.5 * (m + m.transpose());
}

/// The truth with hard iron `b` (data's unit) and a symmetric distortion `a` (W = A^-1), in Scalar.
template <typename Scalar, int Dim>
magcal::Calibration<Scalar, Dim> full_truth(const Eigen::Matrix<double, Dim, 1>& b,
                                            const Eigen::Matrix<double, Dim, Dim>& a) {
  const Eigen::Matrix<double, Dim, Dim> w = a.inverse();
  return magcal::Calibration<double, Dim>(b, 0.5 * (w + w.transpose()), magcal::Model::Full)
      .template cast<Scalar>();
}

}  // namespace

// Full model, A = I, directions uniform on the sphere, N = 20000, R = 0.5, sigma = 0.01.
// With n = u the per-sample gradient is g = [u; R u o u; 2 R u_1 u_2, 2 R u_1 u_3, 2 R u_2 u_3]
// (g_{a_ij} = R (u_j n_i + u_i n_j) = 2 R u_i u_j). Moments of the uniform sphere:
// E[u_i^2] = 1/3, E[u_i^4] = 1/5, E[u_i^2 u_j^2] = 1/15 (i != j), every odd moment 0. So:
//   F_bb = N/(3 sigma^2) I;  F_b,A_ii = N R E[u u_i^2] / sigma^2 = 0 and
//   F_b,a_ij = 2 N R E[u u_i u_j] / sigma^2 = 0 (odd moments);
//   F_diag = N R^2/(15 sigma^2) (2 I + 1 1'), inverse 15 sigma^2/(2 N R^2) (I - 1 1'/5):
//     var(A_ii) = 6 sigma^2/(N R^2), cov(A_ii, A_jj) = -1.5 sigma^2/(N R^2) (the axis model's);
//   F_{A_kk, a_ij} = 2 N R^2 E[u_k^2 u_i u_j] / sigma^2 = 0 for i != j (odd in u_i or u_j,
//     whatever k);
//   F_{a_ij, a_kl} = 4 N R^2 E[u_i u_j u_k u_l] / sigma^2 = 0 for (i,j) != (k,l) (an index
//     appears once);
//   F_{a_ij, a_ij} = 4 R^2 N E[u_i^2 u_j^2] / sigma^2 = 4 N R^2 / (15 sigma^2)
//     -> var(a_ij) = 15 sigma^2 / (4 N R^2), uncorrelated with b and the diagonal.
// The information is checked exactly against these sums of the directions' moments; the bound
// against the expectations within the sampling spread of 20000 random directions. That spread,
// measured over 200 seeds (rms relative deviation): var(b_i) 0.6 %, var(A_ii) 1.0 %,
// var(a_ij) 0.7 %, cov(A_ii, A_jj) 1.6 %, and 0.0066 (about 1/sqrt(N)) for the correlations
// that should be 0; the tolerances are about 5 of those (3 %, 5 %, 3.5 %, 8 %, 0.04).
TEMPLATE_TEST_CASE("CRLB Full: A = I, uniform sphere, the hand-derived bound", "[crlb][full]",
                   float, double) {
  auto rng = seeded(106, "full 3-D sphere", scalar_name<TestType>());
  const int n = 20000;
  const double sigma = 0.01, field = 0.5;
  const double vb = sigma * sigma / n, vs = sigma * sigma / (n * field * field);
  const auto u = magcal::sim::cap_directions(n, 180.0, rng);
  const auto res = crlb_of<magcal::model::Full>(magcal::Calibration<TestType, 3>(),
                                              TestType(field), TestType(sigma), u);
  REQUIRE(res.ok());
  STATIC_REQUIRE(decltype(res)::Params == 9);
  const Eigen::MatrixXd info = res.information.template cast<double>();
  CHECK(rel_diff(info, identity_information<magcal::model::Full, 3>(u, field, sigma)) <=
        10 * rel_tol<TestType>());
  const Eigen::MatrixXd c = res.covariance.template cast<double>();
  const Eigen::VectorXd sd = c.diagonal().cwiseSqrt();
  std::printf("  var(b_i) / (sigma^2/N): %.4f %.4f %.4f (3)\n", c(0, 0) / vb, c(1, 1) / vb,
              c(2, 2) / vb);
  std::printf("  var(A_ii) / (sigma^2/(N R^2)): %.4f %.4f %.4f (6); cov: %.4f %.4f %.4f (-1.5)\n",
              c(3, 3) / vs, c(4, 4) / vs, c(5, 5) / vs, c(3, 4) / vs, c(3, 5) / vs, c(4, 5) / vs);
  std::printf("  var(a_12, a_13, a_23) / (sigma^2/(N R^2)): %.4f %.4f %.4f (3.75)\n", c(6, 6) / vs,
              c(7, 7) / vs, c(8, 8) / vs);
  double max_corr = 0;  // over the entries the derivation says are uncorrelated
  for (int i = 0; i < 9; ++i) {
    if (i < 3) {
      CHECK(std::abs(c(i, i) / (3 * vb) - 1) <= 0.03);
    } else if (i < 6) {
      CHECK(std::abs(c(i, i) / (6 * vs) - 1) <= 0.05);
    } else {
      CHECK(std::abs(c(i, i) / (3.75 * vs) - 1) <= 0.035);
    }
    for (int j = 0; j < i; ++j) {
      if (i >= 3 && i < 6 && j >= 3) {
        CHECK(std::abs(c(i, j) / (-1.5 * vs) - 1) <= 0.08);
      } else {
        max_corr = std::max(max_corr, std::abs(c(i, j)) / (sd(i) * sd(j)));
      }
    }
  }
  std::printf("  largest |correlation| that should be 0: %.4f\n", max_corr);
  CHECK(max_corr <= 0.04);
  // The accessors read the same covariance: scale = diag(A) (Dim entries), distortion = all 6.
  CHECK(std::abs(double(res.hard_iron_trace()) / (9 * vb) - 1) <= 0.03);
  CHECK(std::abs(double(res.scale_trace()) / (18 * vs) - 1) <= 0.05);
  STATIC_REQUIRE(decltype(res.distortion_sd())::RowsAtCompileTime == 6);
  CHECK((res.scale_sd().template cast<double>() - sd.segment(3, 3)).cwiseAbs().maxCoeff() <=
        rel_tol<TestType>() * sd(3));
  CHECK((res.distortion_sd().template cast<double>() - sd.tail(6)).cwiseAbs().maxCoeff() <=
        rel_tol<TestType>() * sd(3));
  CHECK((res.hard_iron_sd().template cast<double>() - sd.head(3)).cwiseAbs().maxCoeff() <=
        rel_tol<TestType>() * sd(0));
}

// Full model in 2-D, A = I, the full circle. Moments: E[u_i^2] = 1/2, E[u_i^4] = 3/8,
// E[u_1^2 u_2^2] = 1/8, odd moments 0 (E[u_1^3 u_2] = E[cos^3 sin] = 0 too). So
//   F_bb = N/(2 sigma^2) I -> var(b_i) = 2 sigma^2 / N;
//   F_diag = N R^2/(8 sigma^2) (2 I + 1 1'), inverse 4 sigma^2/(N R^2) (I - 1 1'/4)
//     -> var(A_ii) = 3 sigma^2/(N R^2), cov(A_11, A_22) = -sigma^2/(N R^2);
//   g_{a_12} = 2 R u_1 u_2: F = 4 R^2 N E[u_1^2 u_2^2]/sigma^2 = N R^2/(2 sigma^2)
//     -> var(a_12) = 2 sigma^2/(N R^2); F_{A_kk, a_12} = 2 N R^2 E[u_k^2 u_1 u_2] / sigma^2 = 0.
// Sampling spread over 200 seeds (rms): variances 0.5 to 0.75 %, cov(A_11, A_22) 1.0 %,
// correlations that should be 0 0.0065; tolerances 4 %, 5 %, 0.035.
TEMPLATE_TEST_CASE("CRLB Full: A = I, full circle, the hand-derived bound", "[crlb][full]", float,
                   double) {
  auto rng = seeded(107, "full 2-D circle", scalar_name<TestType>());
  const int n = 20000;
  const double sigma = 0.01, field = 0.5;
  const double vb = sigma * sigma / n, vs = sigma * sigma / (n * field * field);
  const auto u = magcal::sim::arc_directions(n, 360.0, rng);
  const auto res = crlb_of<magcal::model::Full>(magcal::Calibration<TestType, 2>(),
                                              TestType(field), TestType(sigma), u);
  REQUIRE(res.ok());
  STATIC_REQUIRE(decltype(res)::Params == 5);
  CHECK(rel_diff(res.information.template cast<double>(),
                 identity_information<magcal::model::Full, 2>(u, field, sigma)) <=
        10 * rel_tol<TestType>());
  const Eigen::MatrixXd c = res.covariance.template cast<double>();
  const Eigen::VectorXd sd = c.diagonal().cwiseSqrt();
  std::printf("  var(b_i)/(sigma^2/N): %.4f %.4f (2); var(A_ii)/(sigma^2/(N R^2)): %.4f %.4f (3); "
              "cov: %.4f (-1); var(a_12): %.4f (2)\n",
              c(0, 0) / vb, c(1, 1) / vb, c(2, 2) / vs, c(3, 3) / vs, c(2, 3) / vs, c(4, 4) / vs);
  const double expected[5] = {2 * vb, 2 * vb, 3 * vs, 3 * vs, 2 * vs};
  double max_corr = 0;
  for (int i = 0; i < 5; ++i) {
    CHECK(std::abs(c(i, i) / expected[i] - 1) <= 0.04);
    for (int j = 0; j < i; ++j)
      if (!(i == 3 && j == 2)) max_corr = std::max(max_corr, std::abs(c(i, j)) / (sd(i) * sd(j)));
  }
  CHECK(std::abs(c(2, 3) / (-1 * vs) - 1) <= 0.05);
  std::printf("  largest |correlation| that should be 0: %.4f\n", max_corr);
  CHECK(max_corr <= 0.035);
}

// Sphere model, A = I: g = [n; R u'n] = [u; R] for every sample, so F_ss = N R^2 / sigma^2 and
// F_bs = R sum u / sigma^2 exactly, F_bb = sum u u' / sigma^2. On uniform directions F_bs -> 0
// (its size, R |sum u| ~ R sqrt(N), shifts var(s) by about Dim/N relative), so
//   var(b_i) = 3 sigma^2 / N (2 sigma^2 / N on the circle), var(s) = sigma^2 / (N R^2).
// scale_sd() repeats sd(s) for every diagonal entry of A = s I; scale_trace() is Dim var(s).
// Sampling spread over 200 seeds (rms): var(b_i) 0.6 % (3-D), 0.5 % (2-D); var(s) 0.02 %.
// Tolerances 3 % and 0.5 %.
TEMPLATE_TEST_CASE("CRLB Sphere: A = I, uniform sphere and circle, the hand-derived bound",
                   "[crlb][sphere]", float, double) {
  auto rng = seeded(108, "sphere model", scalar_name<TestType>());
  const int n = 20000;
  const double sigma = 0.01, field = 0.5;
  const double vb = sigma * sigma / n, vs = sigma * sigma / (n * field * field);
  SECTION("3-D") {
    const auto u = magcal::sim::cap_directions(n, 180.0, rng);
    const auto res = crlb_of<magcal::model::Sphere>(magcal::Calibration<TestType, 3>(),
                                                  TestType(field), TestType(sigma), u);
    REQUIRE(res.ok());
    STATIC_REQUIRE(decltype(res)::Params == 4);
    const Eigen::MatrixXd info = res.information.template cast<double>();
    CHECK(rel_diff(info, identity_information<magcal::model::Sphere, 3>(u, field, sigma)) <=
          10 * rel_tol<TestType>());
    CHECK(std::abs(info(3, 3) / (n * field * field / (sigma * sigma)) - 1) <=
          10 * rel_tol<TestType>());
    const Eigen::MatrixXd c = res.covariance.template cast<double>();
    std::printf("  3-D: var(b_i)/(sigma^2/N): %.4f %.4f %.4f (3); "
                "var(s)/(sigma^2/(N R^2)): %.5f (1)\n",
                c(0, 0) / vb, c(1, 1) / vb, c(2, 2) / vb, c(3, 3) / vs);
    for (int i = 0; i < 3; ++i) CHECK(std::abs(c(i, i) / (3 * vb) - 1) <= 0.03);
    CHECK(std::abs(c(3, 3) / vs - 1) <= 0.005);
    const double sd_s = std::sqrt(c(3, 3));
    for (int i = 0; i < 3; ++i)
      CHECK(std::abs(double(res.scale_sd()(i)) / sd_s - 1) <= rel_tol<TestType>());
    CHECK(std::abs(double(res.scale_trace()) / (3 * c(3, 3)) - 1) <= rel_tol<TestType>());
    STATIC_REQUIRE(decltype(res.distortion_sd())::RowsAtCompileTime == 1);
    CHECK(std::abs(double(res.distortion_sd()(0)) / sd_s - 1) <= rel_tol<TestType>());
  }
  SECTION("2-D") {
    const auto u = magcal::sim::arc_directions(n, 360.0, rng);
    const auto res = crlb_of<magcal::model::Sphere>(magcal::Calibration<TestType, 2>(),
                                                  TestType(field), TestType(sigma), u);
    REQUIRE(res.ok());
    STATIC_REQUIRE(decltype(res)::Params == 3);
    CHECK(rel_diff(res.information.template cast<double>(),
                   identity_information<magcal::model::Sphere, 2>(u, field, sigma)) <=
          10 * rel_tol<TestType>());
    const Eigen::MatrixXd c = res.covariance.template cast<double>();
    std::printf("  2-D: var(b_i)/(sigma^2/N): %.4f %.4f (2); var(s)/(sigma^2/(N R^2)): %.5f (1)\n",
                c(0, 0) / vb, c(1, 1) / vb, c(2, 2) / vs);
    for (int i = 0; i < 2; ++i) CHECK(std::abs(c(i, i) / (2 * vb) - 1) <= 0.03);
    CHECK(std::abs(c(2, 2) / vs - 1) <= 0.005);
  }
}

// More parameters can only raise a bound: each model is a linear restriction of the next
// (Sphere's dA = ds I is Axis' dA = diag(ds 1); Axis' parameters are Full's diagonal), so on a
// common truth F_axis = T' F_full T with T selecting [b; diag(A)], F_sphere = T' F_axis T with
// T = [I 0; 0 1], both checked exactly, and then cov_full[b; diag] - cov_axis >= 0 and
// cov_axis[b] - cov_sphere[b] >= 0 (positive semi-definite, smallest eigenvalue after scaling to
// unit variances no lower than the rounding of the bounds).
TEMPLATE_TEST_CASE("CRLB: the models nest, Sphere <= Axis <= Full on the shared parameters",
                   "[crlb][full][sphere]", float, double) {
  auto rng = seeded(109, "nesting", scalar_name<TestType>());
  const TestType field(0.5), sigma(TestType(0.0025));
  const double tol = 10 * rel_tol<TestType>();
  auto check = [&](const auto& truth, const auto& u, const char* what) {
    constexpr int D = std::decay_t<decltype(truth)>::Dim;
    const auto full = crlb_of<magcal::model::Full>(truth, field, sigma, u);
    const auto axis = crlb_of(truth, field, sigma, u);
    const auto sphere = crlb_of<magcal::model::Sphere>(truth, field, sigma, u);
    REQUIRE(full.ok());
    REQUIRE(axis.ok());
    REQUIRE(sphere.ok());
    const Eigen::MatrixXd f_full = full.information.template cast<double>();
    const Eigen::MatrixXd f_axis = axis.information.template cast<double>();
    Eigen::MatrixXd t = Eigen::MatrixXd::Zero(2 * D, D + 1);
    t.topLeftCorner(D, D).setIdentity();
    t.bottomRightCorner(D, 1).setOnes();
    CHECK(rel_diff(f_full.topLeftCorner(2 * D, 2 * D), f_axis) <= tol);
    CHECK(rel_diff(t.transpose() * f_axis * t, sphere.information.template cast<double>()) <= tol);
    const Eigen::MatrixXd c_full = full.covariance.template cast<double>();
    const Eigen::MatrixXd c_axis = axis.covariance.template cast<double>();
    const Eigen::MatrixXd c_sphere = sphere.covariance.template cast<double>();
    const double e1 = scaled_min_eigenvalue(c_full.topLeftCorner(2 * D, 2 * D) - c_axis, c_axis);
    const double e2 = scaled_min_eigenvalue(
        c_axis.topLeftCorner(D, D) - c_sphere.topLeftCorner(D, D), c_sphere.topLeftCorner(D, D));
    std::printf("  %s: b trace full/axis %.4f, axis/sphere %.4f; min eig of the scaled "
                "differences %.2e, %.2e\n",
                what, double(full.hard_iron_trace() / axis.hard_iron_trace()),
                double(axis.hard_iron_trace() / sphere.hard_iron_trace()), e1, e2);
    CHECK(e1 >= -tol);
    CHECK(e2 >= -tol);
    CHECK(full.scale_trace() >= axis.scale_trace() * TestType(1 - tol));
    CHECK(axis.hard_iron_trace() >= sphere.hard_iron_trace() * TestType(1 - tol));
  };
  for (double cap : {180.0, 90.0}) {
    const auto truth =
        magcal::sim::random_axis_truth<3>(0.1, 0.85, 1.15, rng).template cast<TestType>();
    check(truth, magcal::sim::cap_directions(2000, cap, rng),
          cap > 100 ? "3-D sphere" : "3-D cap 90");
  }
  for (double arc : {360.0, 120.0}) {
    const auto truth =
        magcal::sim::random_axis_truth<2>(0.1, 0.85, 1.15, rng).template cast<TestType>();
    check(truth, magcal::sim::arc_directions(2000, arc, rng),
          arc > 200 ? "2-D circle" : "2-D arc 120");
  }
}

// The full model is closed under rotations of the sensor frame: with Q a rotation, the truth
// (Q b, Q A Q') seen along the directions Q u_k gives readings Q h_k, so the whole problem is
// rotated and the b block of the bound becomes Q C_bb Q', its trace unchanged. (The axis model
// is not closed: Q A Q' is no longer diagonal, and its bound changes, printed for contrast.)
TEMPLATE_TEST_CASE("CRLB Full: rotating directions and truth together leaves the b bound's trace",
                   "[crlb][full]", float, double) {
  auto rng = seeded(110, "rotation invariance", scalar_name<TestType>());
  const TestType field(0.5), sigma(TestType(0.0025));
  const double tol = 10 * rel_tol<TestType>();
  std::normal_distribution<double> nd(0.0, 1.0);
  SECTION("3-D, 90-degree cap") {
    const Eigen::Matrix3d a = random_symmetric_distortion<3>(0.1, rng);
    const Eigen::Vector3d b(0.1 * nd(rng), 0.1 * nd(rng), 0.1 * nd(rng));
    const Eigen::Matrix3d q =
        Eigen::Quaterniond(nd(rng), nd(rng), nd(rng), nd(rng)).normalized().toRotationMatrix();
    const auto u = magcal::sim::cap_directions(2000, 90.0, rng);
    const Eigen::Matrix<double, 3, Eigen::Dynamic> qu = q * u;
    const auto truth = full_truth<TestType, 3>(b, a);
    const auto rotated = full_truth<TestType, 3>(q * b, Eigen::Matrix3d(q * a * q.transpose()));
    const auto r0 = crlb_of<magcal::model::Full>(truth, field, sigma, u);
    const auto r1 = crlb_of<magcal::model::Full>(rotated, field, sigma, qu);
    REQUIRE(r0.ok());
    REQUIRE(r1.ok());
    const Eigen::Matrix3d c0 = r0.covariance.template topLeftCorner<3, 3>().template cast<double>();
    const Eigen::Matrix3d c1 = r1.covariance.template topLeftCorner<3, 3>().template cast<double>();
    const auto a0 = crlb_of(truth, field, sigma, u);
    const auto a1 = crlb_of(rotated, field, sigma, qu);
    std::printf("  3-D: b trace rotated/original %.8f (full), %.4f (axis, not invariant)\n",
                double(r1.hard_iron_trace() / r0.hard_iron_trace()),
                double(a1.hard_iron_trace() / a0.hard_iron_trace()));
    CHECK(std::abs(double(r1.hard_iron_trace() / r0.hard_iron_trace()) - 1) <= tol);
    CHECK(rel_diff(c1, q * c0 * q.transpose()) <= tol);
  }
  SECTION("2-D, 120-degree arc") {
    const Eigen::Matrix2d a = random_symmetric_distortion<2>(0.1, rng);
    const Eigen::Vector2d b(0.1 * nd(rng), 0.1 * nd(rng));
    const Eigen::Matrix2d q = Eigen::Rotation2Dd(1.0).toRotationMatrix();
    const auto u = magcal::sim::arc_directions(2000, 120.0, rng);
    const Eigen::Matrix<double, 2, Eigen::Dynamic> qu = q * u;
    const auto truth = full_truth<TestType, 2>(b, a);
    const auto rotated = full_truth<TestType, 2>(q * b, Eigen::Matrix2d(q * a * q.transpose()));
    const auto r0 = crlb_of<magcal::model::Full>(truth, field, sigma, u);
    const auto r1 = crlb_of<magcal::model::Full>(rotated, field, sigma, qu);
    REQUIRE(r0.ok());
    REQUIRE(r1.ok());
    std::printf("  2-D: b trace rotated/original %.8f (full)\n",
                double(r1.hard_iron_trace() / r0.hard_iron_trace()));
    CHECK(std::abs(double(r1.hard_iron_trace() / r0.hard_iron_trace()) - 1) <= tol);
  }
}

// Identifiability of the full model with R known: all 9 parameters on a 90-degree cap (the
// bound finite, above the full sphere's), none of the 4 a planar ellipse leaves free when the
// directions lie in one plane: bound() says Degenerate on a tilted great circle, on a small
// circle and on the level circle (the last with A = I, where the information of A_33, A_13, A_23
// and b_3 is exactly 0), never an Ok with garbage. N = 20000, a generic symmetric A.
TEMPLATE_TEST_CASE("CRLB Full: identifiable on a 90-degree cap, Degenerate on planar directions",
                   "[crlb][full]", float, double) {
  auto rng = seeded(111, "full identifiability", scalar_name<TestType>());
  const int n = 20000;
  const TestType field(0.5), sigma(TestType(0.0025));
  const Eigen::Matrix3d a = random_symmetric_distortion<3>(0.1, rng);
  const auto truth = full_truth<TestType, 3>(Eigen::Vector3d(0.05, -0.1, 0.02), a);
  const auto sphere = crlb_of<magcal::model::Full>(truth, field, sigma,
                                                        magcal::sim::cap_directions(n, 180.0, rng));
  REQUIRE(sphere.ok());
  for (const Eigen::Vector3d& pole : {Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(1, -2, 0.5)}) {
    const auto cap = crlb_of<magcal::model::Full>(
        truth, field, sigma, magcal::sim::cap_directions(n, 90.0, rng, pole));
    REQUIRE(cap.ok());
    CHECK(cap.distortion_sd().allFinite());
    CHECK(cap.distortion_sd().minCoeff() > TestType(0));
    std::printf("  90-degree cap: b trace / full sphere's %.2f, "
                "max distortion sd / sphere's %.2f\n",
                double(cap.hard_iron_trace() / sphere.hard_iron_trace()),
                double(cap.distortion_sd().maxCoeff() / sphere.distortion_sd().maxCoeff()));
    CHECK(cap.hard_iron_trace() > sphere.hard_iron_trace());
  }
  std::uniform_real_distribution<double> uni(0.0, 2 * magcal::pi<double>);
  auto circle = [&](const Eigen::Vector3d& normal, double offset) {
    const Eigen::Vector3d e3 = normal.normalized();
    const Eigen::Vector3d e1 = e3.unitOrthogonal(), e2 = e3.cross(e1);
    Eigen::Matrix<double, 3, Eigen::Dynamic> u(3, n);
    for (int k = 0; k < n; ++k) {
      const double p = uni(rng);
      u.col(k) =
          std::sqrt(1 - offset * offset) * (std::cos(p) * e1 + std::sin(p) * e2) + offset * e3;
    }
    return u;
  };
  using magcal::model::Full;
  const magcal::Calibration<TestType, 3> identity;
  CHECK(crlb_of<Full>(truth, field, sigma, circle({0.3, -0.5, 1.0}, 0.0)).status ==
        magcal::Status::Degenerate);  // tilted great circle
  CHECK(crlb_of<Full>(truth, field, sigma, circle({-1.0, 0.2, 0.4}, 0.5)).status ==
        magcal::Status::Degenerate);  // small circle, 60 degrees from its pole
  CHECK(crlb_of<Full>(identity, field, sigma, circle({0, 0, 1}, 0.0)).status ==
        magcal::Status::Degenerate);  // level circle, A = I
  // Fewer samples than the 9 parameters.
  const auto eight = magcal::sim::cap_directions(8, 180.0, rng);
  CHECK(crlb_of<Full>(truth, field, sigma, eight).status == magcal::Status::TooFewSamples);
}

namespace {

/// The unit vector at polar angle ang(0) and azimuth ang(1) (3-D), or heading ang(0) (2-D).
template <int Dim>
Eigen::Matrix<double, Dim, 1> direction_from_angles(const Eigen::Matrix<double, Dim - 1, 1>& ang) {
  Eigen::Matrix<double, Dim, 1> u;
  if constexpr (Dim == 3) {
    u << std::sin(ang(0)) * std::cos(ang(1)), std::sin(ang(0)) * std::sin(ang(1)),
        std::cos(ang(0));
  } else {
    u << std::cos(ang(0)), std::sin(ang(0));
  }
  return u;
}

/// One sample's information by brute force, in double: h(theta, angles) = A(theta) R u(angles) + b,
/// with A(theta) = A + sum_p theta_p E_p in the layout of tags.hpp (E_s = I; E_ii = e_i e_i';
/// E_ij = e_i e_j' + e_j e_i'), the Jacobian M = [dh/dtheta, dh/dangles] by central differences,
/// and the nuisance angles profiled out of M'M / sigma^2 by the Schur complement.
template <typename Model, int Dim>
Eigen::MatrixXd brute_force_information(const Eigen::Matrix<double, Dim, Dim>& a,
                                        const Eigen::Matrix<double, Dim - 1, 1>& angles,
                                        double field, double sigma) {
  constexpr int p = Model::template parameters<Dim>;
  using Vec = Eigen::Matrix<double, Dim, 1>;
  using Mat = Eigen::Matrix<double, Dim, Dim>;
  std::vector<Mat> e;
  if constexpr (std::is_same<Model, magcal::model::Sphere>::value) {
    e.push_back(Mat::Identity());
  } else {
    for (int i = 0; i < Dim; ++i) e.push_back(Vec::Unit(i) * Vec::Unit(i).transpose());
    if constexpr (std::is_same<Model, magcal::model::Full>::value)
      for (int i = 0; i < Dim; ++i)
        for (int j = i + 1; j < Dim; ++j)
          e.push_back(Vec::Unit(i) * Vec::Unit(j).transpose() +
                      Vec::Unit(j) * Vec::Unit(i).transpose());
  }
  // theta = [b; distortion] about the truth (b enters additively: its columns are I).
  auto h = [&](const Eigen::VectorXd& theta, const Eigen::Matrix<double, Dim - 1, 1>& ang) {
    Mat am = a;
    for (int q = Dim; q < p; ++q) am += theta(q) * e[q - Dim];
    return Vec(am * (field * direction_from_angles<Dim>(ang)) + theta.head(Dim));
  };
  const double step = 1e-5;
  Eigen::MatrixXd m(Dim, p + Dim - 1);
  const Eigen::VectorXd theta0 = Eigen::VectorXd::Zero(p);
  for (int q = 0; q < p; ++q) {
    Eigen::VectorXd tp = theta0, tm = theta0;
    tp(q) += step;
    tm(q) -= step;
    m.col(q) = (h(tp, angles) - h(tm, angles)) / (2 * step);
  }
  for (int q = 0; q < Dim - 1; ++q) {
    Eigen::Matrix<double, Dim - 1, 1> ap = angles, am = angles;
    ap(q) += step;
    am(q) -= step;
    m.col(p + q) = (h(theta0, ap) - h(theta0, am)) / (2 * step);
  }
  const Eigen::MatrixXd full = m.transpose() * m / (sigma * sigma);
  const Eigen::MatrixXd tt = full.bottomRightCorner(Dim - 1, Dim - 1);
  const Eigen::MatrixXd pt = full.topRightCorner(p, Dim - 1);
  return full.topLeftCorner(p, p) - pt * tt.inverse() * pt.transpose();
}

template <typename Scalar, int Dim, typename Model>
void check_single_samples(std::mt19937_64& rng, bool symmetric, const char* what) {
  std::normal_distribution<double> nd(0.0, 1.0);
  std::uniform_real_distribution<double> uni(0.3, 2.8);  // polar angle away from the poles
  Eigen::Matrix<double, Dim, Dim> a = random_symmetric_distortion<Dim>(0.1, rng);
  if (!symmetric)
    for (int i = 0; i < Dim * Dim; ++i) a(i) += 0.05 * nd(rng);
  Eigen::Matrix<double, Dim, 1> b;
  for (int i = 0; i < Dim; ++i) b(i) = 0.1 * nd(rng);
  const double field = 0.5, sigma = 0.01;
  const magcal::Calibration<Scalar, Dim> truth =
      symmetric ? full_truth<Scalar, Dim>(b, a)
                : magcal::Calibration<double, Dim>(b, a.inverse()).template cast<Scalar>();
  double worst = 0;
  for (int s = 0; s < 5; ++s) {
    Eigen::Matrix<double, Dim - 1, 1> ang;
    for (int i = 0; i < Dim - 1; ++i) ang(i) = i == 0 ? uni(rng) : 3 * uni(rng);
    const Eigen::Matrix<double, Dim, 1> u = direction_from_angles<Dim>(ang);
    magcal::CramerRao<Scalar, Dim, Model> acc(truth, Scalar(field), Scalar(sigma));
    acc.add(u.template cast<Scalar>());
    const Eigen::MatrixXd ref = brute_force_information<Model, Dim>(a, ang, field, sigma);
    worst = std::max(worst, rel_diff(acc.information().template cast<double>(), ref));
  }
  std::printf("  %s: largest relative difference from the brute-force information %.2e\n", what,
              worst);
  CHECK(worst <= 10 * rel_tol<Scalar>());
}

}  // namespace

// The derivation itself, per model: F_k = g_k g_k' / (sigma^2 |n_k|^2) against the Schur
// complement of the Fisher information of [theta; angles] with every derivative taken by central
// differences (STYLE: Jacobians against finite differences). A general (non-symmetric) A for
// Sphere and Axis exercises n = A^-T u; a symmetric one for Full.
TEMPLATE_TEST_CASE("CRLB: one sample's information is the profiled Fisher information "
                   "(finite differences)",
                   "[crlb][full][sphere]", float, double) {
  auto rng = seeded(112, "single-sample information", scalar_name<TestType>());
  check_single_samples<TestType, 3, magcal::model::Sphere>(rng, false, "sphere 3-D");
  check_single_samples<TestType, 3, magcal::model::Axis>(rng, false, "axis 3-D");
  check_single_samples<TestType, 3, magcal::model::Full>(rng, true, "full 3-D");
  check_single_samples<TestType, 2, magcal::model::Sphere>(rng, false, "sphere 2-D");
  check_single_samples<TestType, 2, magcal::model::Axis>(rng, false, "axis 2-D");
  check_single_samples<TestType, 2, magcal::model::Full>(rng, true, "full 2-D");
}

// The diagnostics' coverage cells (fit/diagnostics.hpp) take the longitude from an approximate
// atan2 away from a sector boundary and from the exact one near it: the cell must be the exact
// definition's for every direction, the boundaries themselves and their neighbours included.
TEMPLATE_TEST_CASE("diagnostics: the fast cell of a direction is the exact definition's cell",
                   "[crlb][diagnostics]", float, double) {
  using S = TestType;
  std::mt19937 rng(20261225);
  std::normal_distribution<double> g(0.0, 1.0);
  long checked = 0, mismatched3 = 0, mismatched2 = 0;
  auto check3 = [&](const Eigen::Matrix<S, 3, 1>& u) {
    ++checked;
    mismatched3 += magcal::detail::cell_of<S, 3>(u) != magcal::detail::cell_of_exact<S, 3>(u);
  };
  auto check2 = [&](const Eigen::Matrix<S, 2, 1>& u) {
    mismatched2 += magcal::detail::cell_of<S, 2>(u) != magcal::detail::cell_of_exact<S, 2>(u);
  };
  for (int k = 0; k < 400000; ++k) {
    Eigen::Vector3d v(g(rng), g(rng), g(rng));
    v.normalize();
    check3(v.cast<S>());
    check2(Eigen::Vector2d(v.head<2>().normalized()).cast<S>());
  }
  // Every sector boundary of both grids (multiples of 10 degrees), the axes, and the next
  // representable directions on either side, at several heights.
  for (int deg = -180; deg <= 180; deg += 10) {
    const double a = deg * 3.14159265358979323846 / 180.0;
    for (double z : {0.0, 0.3, -0.7, 0.999}) {
      const double c = std::sqrt(1.0 - z * z);
      const S x = S(c * std::cos(a)), y = S(c * std::sin(a));
      for (S dx : {S(0), S(1), S(-1)})
        for (S dy : {S(0), S(1), S(-1)}) {
          const S xs = dx == 0 ? x : std::nextafter(x, dx * std::numeric_limits<S>::infinity());
          const S ys = dy == 0 ? y : std::nextafter(y, dy * std::numeric_limits<S>::infinity());
          check3(Eigen::Matrix<S, 3, 1>(xs, ys, S(z)));
          check2(Eigen::Matrix<S, 2, 1>(xs, ys));
        }
    }
  }
  for (int i = 0; i < 3; ++i) {
    check3(Eigen::Matrix<S, 3, 1>::Unit(i));
    check3(-Eigen::Matrix<S, 3, 1>::Unit(i));
  }
  check2(Eigen::Matrix<S, 2, 1>(S(-1), S(0)));
  check2(Eigen::Matrix<S, 2, 1>(S(-1), -S(0)));
  CHECK(checked > 400000);
  CHECK(mismatched3 == 0);
  CHECK(mismatched2 == 0);
}
