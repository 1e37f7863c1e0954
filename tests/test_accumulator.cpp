// Streaming accumulator against the batch QR solution and against truth.
#include "catch.hpp"
#include "test_support.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

using namespace magcal;

namespace {
template <typename Scalar, int Dim>
TwoStepAccumulator<Scalar, Dim> stream(const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>& h) {
  TwoStepAccumulator<Scalar, Dim> acc;
  for (Eigen::Index k = 0; k < h.cols(); ++k) acc.add(h.col(k));
  return acc;
}

template <int Dim>
Eigen::Matrix<double, Dim, Eigen::Dynamic> directions(Eigen::Index n, double span,
                                                       std::mt19937_64& rng) {
  if constexpr (Dim == 3) return sim::cap_directions(n, span, rng);
  else return sim::arc_directions(n, span, rng);
}
}  // namespace

TEMPLATE_TEST_CASE("double: streamed solution equals the batch QR solution to 1e-9", "[accumulator]",
                   magcal::test::D2, magcal::test::D3) {
  constexpr int Dim = TestType::Dim;
  const double field = 48500.0;
  for (double span : {Dim == 3 ? 180.0 : 360.0, Dim == 3 ? 90.0 : 120.0}) {
    for (double noise : {0.001, 0.02}) {
      auto rng = magcal::test::seeded(5000 + Dim * 100 + std::uint64_t(span) + std::uint64_t(noise * 1000),
                                      "stream vs batch");
      const auto truth = sim::random_axis_truth<Dim>(2.0 * field, 0.8, 1.2, rng);
      const auto h = sim::readings<double, Dim>(truth, field, noise * field, directions<Dim>(5000, span, rng), rng);
      TwoStepOptions<double> opt;
      opt.field_strength = field;
      opt.solver = TwoStepSolver::QR;  // the accumulator ignores it
      const auto batch = two_step_fit<double, Dim>(h, opt);
      const auto streamed = stream<double, Dim>(h).solve(opt);
      REQUIRE(batch.ok());
      REQUIRE(streamed.ok());
      const double rel = (streamed.calibration.hard_iron() - batch.calibration.hard_iron()).norm() /
                         batch.calibration.hard_iron().norm();
      INFO("span " << span << " noise " << noise << " relative offset difference " << rel);
      CHECK(rel < 1e-9);
      CHECK((streamed.calibration.scale_factors() - batch.calibration.scale_factors()).cwiseAbs().maxCoeff() < 1e-9);
      CHECK((streamed.first_step - batch.first_step).cwiseAbs().maxCoeff() <
            1e-9 * batch.first_step.cwiseAbs().maxCoeff());
      // The streaming residual is first order in (|m| - R) / R: equal to the exact one to ~noise.
      CHECK(std::abs(streamed.residual_rms - batch.residual_rms) < 0.05 * batch.residual_rms);
      CHECK_FALSE(streamed.residual_max_known);
    }
  }
}

TEST_CASE("float: 10^6 samples of a 48,500 nT field keep the offset within 25 nT of double",
          "[accumulator][float]") {
  const double field = 48500.0;
  auto rng = magcal::test::seeded(6000, "float 1e6 samples");
  const auto truth = sim::random_axis_truth<3>(2.0 * field, 0.8, 1.2, rng);
  // 10^6 samples: 10^5 simulated readings streamed ten times. What is tested is the rounding of
  // 10^6 float additions into sums of the same size, which repeats do not make easier; drawing
  // 10^6 distinct readings took 36 s of the test's 38 under qemu-aarch64 (libm and the normal
  // draws emulated; the accumulation itself under 1 s), 0.2 s natively.
  const Eigen::Index distinct = 100000, repeats = 10, n = distinct * repeats;
  const auto hd = sim::readings<double, 3>(truth, field, 0.005 * field,
                                           sim::cap_directions(distinct, 180.0, rng), rng)
                      .replicate(1, repeats)
                      .eval();
  const Eigen::Matrix<float, 3, Eigen::Dynamic> hf = hd.cast<float>();
  TwoStepAccumulator3d accd;
  TwoStepAccumulator3f accf;
  for (Eigen::Index k = 0; k < n; ++k) {
    accd.add(hd.col(k));
    accf.add(hf.col(k));
  }
  TwoStepAccumulator3f blockf;  // the block add(): the same rounding guarantee
  blockf.add(hf);
  TwoStepOptions<double> od;
  od.field_strength = field;
  TwoStepOptions<float> of;
  of.field_strength = float(field);
  const auto rd = accd.solve(od);
  const auto rf = accf.solve(of);
  REQUIRE(rd.ok());
  INFO(rf.reason());
  REQUIRE(rf.ok());
  const double diff = (rf.calibration.hard_iron().cast<double>() - rd.calibration.hard_iron()).cwiseAbs().maxCoeff();
  const double dsf = (rf.calibration.scale_factors().cast<double>() - rd.calibration.scale_factors()).cwiseAbs().maxCoeff();
  std::printf("float vs double after 1e6 samples: offset %.3f nT, scale factor %.2e\n", diff, dsf);
  CHECK(diff < 25.0);
  CHECK(dsf < 1e-3);
  CHECK(rf.samples == n);
  const auto rb = blockf.solve(of);
  INFO(rb.reason());
  REQUIRE(rb.ok());
  const double diff_b = (rb.calibration.hard_iron().cast<double>() - rd.calibration.hard_iron()).cwiseAbs().maxCoeff();
  const double dsf_b = (rb.calibration.scale_factors().cast<double>() - rd.calibration.scale_factors()).cwiseAbs().maxCoeff();
  std::printf("float block add() vs double after 1e6 samples: offset %.3f nT, scale factor %.2e\n", diff_b, dsf_b);
  CHECK(diff_b < 25.0);
  CHECK(dsf_b < 1e-3);
  CHECK(rb.samples == n);
}

TEMPLATE_TEST_CASE("merge: two halves on different references equal the whole", "[accumulator]",
                   magcal::test::D2, magcal::test::D3, magcal::test::F3) {
  using Scalar = typename TestType::Scalar;
  constexpr int Dim = TestType::Dim;
  auto rng = magcal::test::seeded(7000 + Dim, "merge");
  const auto truth = sim::random_axis_truth<Dim>(1.0, 0.8, 1.2, rng);
  const auto h = sim::readings<Scalar, Dim>(truth, 1.0, 0.005, directions<Dim>(4000, Dim == 3 ? 180.0 : 360.0, rng), rng);
  auto whole = stream<Scalar, Dim>(h);
  auto first = stream<Scalar, Dim>(Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>(h.leftCols(1500)));
  auto second = stream<Scalar, Dim>(Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>(h.rightCols(2500)));
  REQUIRE((first.reference() - second.reference()).norm() > Scalar(0.1));
  first.merge(second);
  CHECK(first.count() == 4000);
  const auto rw = whole.solve();
  const auto rm = first.solve();
  REQUIRE(rw.ok());
  REQUIRE(rm.ok());
  const double tol = sizeof(Scalar) == 4 ? 1e-4 : 1e-10;
  CHECK((rw.calibration.hard_iron() - rm.calibration.hard_iron()).template cast<double>().norm() < tol);
  CHECK((rw.calibration.scale_factors() - rm.calibration.scale_factors()).template cast<double>().norm() < tol);
}

TEST_CASE("a weight of 2 counts like the sample added twice; weight 0 adds nothing", "[accumulator]") {
  auto rng = magcal::test::seeded(7100, "weights");
  const auto truth = sim::random_axis_truth<3>(1.0, 0.8, 1.2, rng);
  const auto h = sim::readings<double, 3>(truth, 1.0, 0.01, sim::cap_directions(300, 180.0, rng), rng);
  TwoStepAccumulator3d twice(h.col(0)), weighted(h.col(0));
  for (Eigen::Index k = 0; k < h.cols(); ++k) {
    const int reps = k % 3 == 0 ? 2 : 1;
    for (int r = 0; r < reps; ++r) twice.add(h.col(k));
    weighted.add(h.col(k), double(reps));
    weighted.add(h.col(k) * 3.0, 0.0);  // zero weight: no influence
  }
  const auto a = twice.solve(), b = weighted.solve();
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  CHECK((a.calibration.hard_iron() - b.calibration.hard_iron()).norm() < 1e-10);
  CHECK(weighted.count() == 300);
}

TEST_CASE("forgetting factor tracks a hard iron that changes", "[accumulator]") {
  auto rng = magcal::test::seeded(7200, "forgetting");
  const double field = 1.0;
  auto before = sim::random_axis_truth<3>(0.5, 0.9, 1.1, rng);
  const Eigen::Vector3d moved = before.hard_iron() + Eigen::Vector3d(0.2, -0.1, 0.15);
  const auto after = Calibration3d(moved, before.correction());
  const auto h1 = sim::readings<double, 3>(before, field, 0.002, sim::cap_directions(5000, 180.0, rng), rng);
  const auto h2 = sim::readings<double, 3>(after, field, 0.002, sim::cap_directions(5000, 180.0, rng), rng);
  TwoStepAccumulator3d plain, forgetting;
  forgetting.set_forgetting_factor(0.998);  // memory ~500 samples
  for (Eigen::Index k = 0; k < h1.cols(); ++k) {
    plain.add(h1.col(k));
    forgetting.add(h1.col(k));
  }
  for (Eigen::Index k = 0; k < h2.cols(); ++k) {
    plain.add(h2.col(k));
    forgetting.add(h2.col(k));
  }
  TwoStepOptions<double> opt;
  opt.field_strength = field;
  const auto rp = plain.solve(opt), rf = forgetting.solve(opt);
  REQUIRE(rp.ok());
  REQUIRE(rf.ok());
  // After 10 memory lengths the old data weigh e^-10: the estimate sits on the new offset,
  // within the noise of ~500 effective samples; without forgetting it sits between the two.
  CHECK((rf.calibration.hard_iron() - moved).norm() < 6 * 0.002 * std::sqrt(3.0 / 500.0) * 3);
  CHECK((rp.calibration.hard_iron() - moved).norm() > 0.05);
}

TEST_CASE("reset forgets samples; rejected samples are counted", "[accumulator]") {
  TwoStepAccumulator3d acc;
  CHECK_FALSE(acc.add(Eigen::Vector3d(std::nan(""), 0, 0)));
  CHECK_FALSE(acc.add(Eigen::Vector3d(1, 2, 3), -1.0));
  CHECK(acc.add(Eigen::Vector3d(1, 2, 3)));
  CHECK(acc.count() == 1);
  CHECK(acc.rejected() == 2);
  acc.reset();
  CHECK(acc.count() == 0);
  CHECK(acc.rejected() == 0);
  CHECK(acc.has_reference());
  acc.reset(false);
  CHECK_FALSE(acc.has_reference());
  CHECK(acc.solve().status == Status::TooFewSamples);
}

// ---------------------------------------------------------------------------------------------
// The moments (detail/moments.hpp) and the block add(), over every model, float and double.

namespace {
template <typename M, typename S, int D>
struct ModelCase {
  using Model = M;
  using Scalar = S;
  static constexpr int Dim = D;
};
using AxisF2 = ModelCase<model::Axis, float, 2>;
using AxisD2 = ModelCase<model::Axis, double, 2>;
using AxisF3 = ModelCase<model::Axis, float, 3>;
using AxisD3 = ModelCase<model::Axis, double, 3>;
using FullF2 = ModelCase<model::Full, float, 2>;
using FullD2 = ModelCase<model::Full, double, 2>;
using FullF3 = ModelCase<model::Full, float, 3>;
using FullD3 = ModelCase<model::Full, double, 3>;
using SphereF2 = ModelCase<model::Sphere, float, 2>;
using SphereD2 = ModelCase<model::Sphere, double, 2>;
using SphereF3 = ModelCase<model::Sphere, float, 3>;
using SphereD3 = ModelCase<model::Sphere, double, 3>;

/// A truth of the model's own kind (the sphere: A = s I; full: a symmetric soft iron).
template <typename M, int Dim>
Calibration<double, Dim> truth_of(double hard_iron_max, std::mt19937_64& rng) {
  if constexpr (std::is_same<M, model::Sphere>::value) {
    std::uniform_real_distribution<double> b(-hard_iron_max, hard_iron_max), s(0.8, 1.2);
    Eigen::Matrix<double, Dim, 1> hi;
    for (int i = 0; i < Dim; ++i) hi(i) = b(rng);
    return Calibration<double, Dim>(hi, Eigen::Matrix<double, Dim, Dim>::Identity() / s(rng),
                                    Model::Sphere);
  } else if constexpr (std::is_same<M, model::Axis>::value) {
    return sim::random_axis_truth<Dim>(hard_iron_max, 0.8, 1.2, rng);
  } else {
    return sim::random_soft_iron_truth<Dim>(hard_iron_max, 0.1, 0.8, 1.2, rng);
  }
}

/// Largest |a_ij - b_ij| / sqrt(a_ii a_jj): Gram entries compared on the scale Cauchy-Schwarz
/// gives them (odd moments about the centre nearly cancel, so their own size is no scale).
template <typename G>
double gram_difference(const G& a, const G& b) {
  double worst = 0;
  for (int i = 0; i < a.rows(); ++i)
    for (int j = 0; j < a.cols(); ++j) {
      const double scale = std::sqrt(double(a(i, i)) * double(a(j, j)));
      worst = std::max(worst, std::abs(double(a(i, j)) - double(b(i, j))) / scale);
    }
  return worst;
}
}  // namespace

TEST_CASE("a reading whose offset from the reference overflows is rejected, on every path",
          "[accumulator]") {
  const double big = std::numeric_limits<double>::max();
  TwoStepAccumulator3d acc(Eigen::Vector3d(-0.75 * big, 0, 0));
  const Eigen::Vector3d far(0.75 * big, 1, 2);  // finite, but far - reference overflows
  CHECK_FALSE(acc.add(far));                    // weight 1: add()'s fast path
  CHECK_FALSE(acc.add(far, 2.0));               // another weight: the general path
  CHECK(acc.add(Eigen::Vector3d(-0.75 * big, 3, 4)));
  Eigen::Matrix<double, 3, Eigen::Dynamic> block(3, 40);
  for (Eigen::Index k = 0; k < block.cols(); ++k) block.col(k) = Eigen::Vector3d(-0.75 * big, double(k), 1.0);
  block.col(17) = far;
  CHECK(acc.add(block) == 39);  // the block path rejects the same column
  CHECK(acc.count() == 40);
  CHECK(acc.rejected() == 3);
  CHECK(acc.gram().allFinite());
  TwoStepAccumulator3f accf(Eigen::Vector3f(-3e38f, 0, 0));
  CHECK_FALSE(accf.add(Eigen::Vector3f(3e38f, 0, 0)));
  CHECK_FALSE(accf.add(Eigen::Vector3f(std::numeric_limits<float>::infinity(), 0, 0)));
  CHECK(accf.rejected() == 2);
  CHECK(accf.count() == 0);
}

TEMPLATE_TEST_CASE("weight-1 add()s counted, not summed, in the constant moment: forgetting "
                   "switched on later, weights mixed in, merge, state and re-centring see them",
                   "[accumulator]", magcal::test::D2, magcal::test::D3) {
  constexpr int Dim = TestType::Dim;
  using Acc = TwoStepAccumulator<double, Dim>;
  using Alg = typename Acc::Algebra;
  using Gram = Eigen::Matrix<double, Alg::K, Alg::K>;
  auto rng = magcal::test::seeded(7150 + Dim, "constant moment counted");
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Eigen::Matrix<double, Dim, 1>> h(1200);
  for (auto& v : h)
    for (int i = 0; i < Dim; ++i) v(i) = 0.4 + g(rng);
  // Weights: 1 (the fast path) but every 7th 0.5 and every 11th 0 (the general path).
  auto weight = [](std::size_t k) { return k % 11 == 5 ? 0.0 : (k % 7 == 3 ? 0.5 : 1.0); };
  const double lambda = 0.999;
  const std::size_t forget_from = 700;  // forgetting switched on after 700 samples
  Acc acc;
  Gram direct = Gram::Zero();
  std::int64_t positive = 0;
  for (std::size_t k = 0; k < h.size(); ++k) {
    if (k == forget_from) acc.set_forgetting_factor(lambda);
    if (k >= forget_from) direct *= lambda;
    REQUIRE(acc.add(h[k], weight(k)));
    const auto z = Alg::basis(h[k] - h[0]);
    direct += weight(k) * z * z.transpose();
    positive += weight(k) > 0 ? 1 : 0;
    if (k == forget_from - 1) {
      // Before forgetting: the constant entry is the sum of the weights, exactly.
      double sum = 0;
      for (std::size_t j = 0; j <= k; ++j) sum += weight(j);
      CHECK(acc.gram()(Alg::K - 1, Alg::K - 1) == sum);
      CHECK(acc.count() == positive);
    }
  }
  CHECK(acc.count() == positive);
  CHECK(gram_difference(direct, acc.gram()) < 1e-12);

  // Without forgetting, re-centred by merge into an accumulator about another reference, and
  // through state().
  Acc a, b(h[0] + Eigen::Matrix<double, Dim, 1>::Constant(0.25));
  for (std::size_t k = 0; k < 600; ++k) a.add(h[k], weight(k));
  for (std::size_t k = 600; k < h.size(); ++k) b.add(h[k], weight(k));
  Gram whole = Gram::Zero();
  std::int64_t n = 0;
  for (std::size_t k = 0; k < h.size(); ++k) {
    const auto z = Alg::basis(h[k] - b.reference());
    whole += weight(k) * z * z.transpose();
    n += weight(k) > 0 ? 1 : 0;
  }
  Acc moved = b;
  moved.merge(a);  // a's sums re-centred onto b's reference
  CHECK(moved.count() == n);
  CHECK(gram_difference(whole, moved.gram()) < 1e-12);
  const Acc restored = Acc::from_state(moved.state());
  CHECK(restored.count() == n);
  CHECK(restored.gram() == moved.gram());
  Acc twice = b;
  twice.merge(b);  // the same reference: counts and sums add
  CHECK(twice.count() == 2 * b.count());
  CHECK(twice.gram()(Alg::K - 1, Alg::K - 1) == 2 * b.gram()(Alg::K - 1, Alg::K - 1));
}

TEST_CASE("distinct moments: axis 25 (3-D) and 13 (2-D), full 35 and 15, sphere 14 and 9",
          "[accumulator][moments]") {
  CHECK(detail::MomentLayout<detail::Algebra<model::Axis, double, 3>>::M == 25);
  CHECK(detail::MomentLayout<detail::Algebra<model::Axis, double, 2>>::M == 13);
  CHECK(detail::MomentLayout<detail::Algebra<model::Full, double, 3>>::M == 35);
  CHECK(detail::MomentLayout<detail::Algebra<model::Full, double, 2>>::M == 15);
  CHECK(detail::MomentLayout<detail::Algebra<model::Sphere, double, 3>>::M == 14);
  CHECK(detail::MomentLayout<detail::Algebra<model::Sphere, double, 2>>::M == 9);
}

TEMPLATE_TEST_CASE("the Gram assembled from the moments is sum w z z' of the model's basis",
                   "[accumulator][moments]", AxisD2, AxisD3, FullD2, FullD3, SphereD2, SphereD3) {
  using Model = typename TestType::Model;
  constexpr int Dim = TestType::Dim;
  using Alg = detail::Algebra<Model, double, Dim>;
  auto rng = magcal::test::seeded(7300 + 10 * Dim + int(Model::kind), "moments against the basis");
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 2.0);
  const Eigen::Matrix<double, Dim, 1> c = Eigen::Matrix<double, Dim, 1>::Constant(0.3);
  TwoStepAccumulator<double, Dim, Model> acc(c);
  Eigen::Matrix<double, Alg::K, Alg::K> direct = Eigen::Matrix<double, Alg::K, Alg::K>::Zero();
  for (int k = 0; k < 777; ++k) {
    Eigen::Matrix<double, Dim, 1> h;
    for (int i = 0; i < Dim; ++i) h(i) = g(rng);
    const double w = u(rng);
    acc.add(h, w);
    const auto z = Alg::basis(h - c);  // the basis as the batch fit forms it
    direct += w * z * z.transpose();
  }
  const double diff = gram_difference(direct, acc.gram());
  INFO("largest scaled difference " << diff);
  CHECK(diff < 1e-13);
}

TEMPLATE_TEST_CASE("block add() equals add() one at a time, to rounding, and recovers the truth",
                   "[accumulator][block]", AxisF2, AxisD2, AxisF3, AxisD3, FullF2, FullD2, FullF3,
                   FullD3, SphereF2, SphereD2, SphereF3, SphereD3) {
  using Model = typename TestType::Model;
  using Scalar = typename TestType::Scalar;
  constexpr int Dim = TestType::Dim;
  using Acc = TwoStepAccumulator<Scalar, Dim, Model>;
  const double field = 48500.0, sigma = 0.005 * field;
  auto rng = magcal::test::seeded(7400 + 10 * Dim + int(Model::kind) + 100 * sizeof(Scalar),
                                  "block add against add");
  const auto truth = truth_of<Model, Dim>(field, rng);
  const Eigen::Index n = 2000 + 37;  // not a multiple of any chunk or lane count
  Eigen::Matrix<Scalar, Dim, Eigen::Dynamic> h =
      sim::readings<Scalar, Dim>(truth, field, sigma, directions<Dim>(n, Dim == 3 ? 180.0 : 360.0, rng), rng);
  // Bad readings and weights in the middle of a chunk: rejected as add() rejects them.
  h(0, 301) = std::numeric_limits<Scalar>::quiet_NaN();
  h(Dim - 1, 1302) = std::numeric_limits<Scalar>::infinity();
  std::uniform_real_distribution<double> u(0.0, 2.0);
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1> w(n);
  for (Eigen::Index k = 0; k < n; ++k) w(k) = Scalar(k % 7 == 0 ? 0.0 : u(rng));
  w(901) = Scalar(-1);

  Acc one, block, one_w, block_w;
  Eigen::Index accepted = 0, accepted_w = 0;
  for (Eigen::Index k = 0; k < n; ++k) {
    accepted += one.add(h.col(k)) ? 1 : 0;
    accepted_w += one_w.add(h.col(k), w(k)) ? 1 : 0;
  }
  CHECK(block.add(h) == accepted);
  CHECK(block_w.add(h, w) == accepted_w);
  CHECK(block.count() == one.count());
  CHECK(block.rejected() == one.rejected());
  CHECK(block.rejected() == 2);
  CHECK(block_w.count() == one_w.count());
  CHECK(block_w.rejected() == one_w.rejected());
  CHECK(block_w.rejected() == 3);
  CHECK(block.reference() == one.reference());

  // Rounding: float sums of ~2000 terms, in another order; double likewise.
  const double tol = sizeof(Scalar) == 4 ? 2e-5 : 1e-13;
  const double d = gram_difference(one.gram(), block.gram());
  const double dw = gram_difference(one_w.gram(), block_w.gram());
  INFO("scaled Gram difference, unweighted " << d << ", weighted " << dw);
  CHECK(d < tol);
  CHECK(dw < tol);

  TwoStepOptions<Scalar> opt;
  opt.field_strength = Scalar(field);
  const auto r1 = one.solve(opt), rb = block.solve(opt), rw = block_w.solve(opt);
  INFO(rb.reason());
  REQUIRE(r1.ok());
  REQUIRE(rb.ok());
  REQUIRE(rw.ok());
  const double floor = magcal::test::rounding_floor<Scalar>() * field;
  CHECK((rb.calibration.hard_iron() - r1.calibration.hard_iron()).template cast<double>().norm() < floor);
  // Against the truth: 10 standard deviations sigma sqrt(Dim / N) of an efficient estimator
  // (the weighted fit has fewer effective samples: 20), plus the rounding floor.
  const double bound = 10 * sigma * std::sqrt(double(Dim) / double(n)) + floor;
  CHECK((rb.calibration.hard_iron().template cast<double>() - truth.hard_iron()).norm() < bound);
  CHECK((rw.calibration.hard_iron().template cast<double>() - truth.hard_iron()).norm() < 2 * bound);

  // Forgetting: the block takes the one-at-a-time path, so the sums are the same to the bit
  // where the compiler forms each product and sum alone; where it fuses multiply-adds (aarch64
  // contracts by default: g++ defines __FP_FAST_FMA, clang __ARM_FEATURE_FMA, and x86-64 with
  // FMA __FMA__) the two call sites may fuse differently, and the sums
  // agree to rounding, checked with the tolerance of the block sums above (under qemu-aarch64
  // those differ by 1.4e-7 to 2.4e-7 scaled in float and 3.2e-16 to 4.1e-16 in double).
  Acc one_f, block_f;
  one_f.set_forgetting_factor(Scalar(0.999));
  block_f.set_forgetting_factor(Scalar(0.999));
  for (Eigen::Index k = 0; k < n; ++k) one_f.add(h.col(k));
  block_f.add(h);
#if defined(__FP_FAST_FMA) || defined(__FP_FAST_FMAF) || defined(__ARM_FEATURE_FMA) || defined(__FMA__)
  CHECK(gram_difference(one_f.gram(), block_f.gram()) < tol);
#else
  CHECK(one_f.gram() == block_f.gram());
#endif

  // Two blocks on different references merge into the whole (re-centred through the moments).
  Acc first, second(h.col(n - 1));
  first.add(h.leftCols(900));
  second.add(h.rightCols(n - 900));
  first.merge(second);
  CHECK(first.count() == block.count());
  const auto rm = first.solve(opt);
  REQUIRE(rm.ok());
  CHECK((rm.calibration.hard_iron() - rb.calibration.hard_iron()).template cast<double>().norm() < floor);
}

namespace {
struct EnsureFailed {
  std::string message;
};
[[noreturn]] void throw_on_ensure(const char*, const char* message, const char*, int) {
  throw EnsureFailed{message};
}
}  // namespace

TEST_CASE("block add(): a run-time row count other than Dim, or one weight too few, fails MAGCAL_ENSURE",
          "[accumulator][block]") {
  // A matrix whose row count is known only at run time binds to the block add(); before the
  // check a 2 x N matrix given to a 3-D accumulator read past its columns in a Release build.
  struct Restore {
    EnsureHandler previous;
    ~Restore() { set_ensure_handler(previous); }
  } restore{set_ensure_handler(throw_on_ensure)};
  TwoStepAccumulator3d acc;
  const Eigen::MatrixXd two_rows = Eigen::MatrixXd::Constant(2, 50, 1.0);
  std::string message;
  try {
    acc.add(two_rows);
  } catch (const EnsureFailed& e) {
    message = e.message;
  }
  CHECK(message == "add(): the samples are the columns of a Dim x N matrix");
  CHECK(acc.count() == 0);
  CHECK(acc.rejected() == 0);

  const Eigen::MatrixXd three_rows = Eigen::MatrixXd::Random(3, 50);
  const Eigen::VectorXd weights = Eigen::VectorXd::Ones(49);
  message.clear();
  try {
    acc.add(three_rows, weights);
  } catch (const EnsureFailed& e) {
    message = e.message;
  }
  CHECK(message == "add(): one weight per column");
  CHECK(acc.count() == 0);

  // The right shapes still go through, as a dynamic-size matrix.
  CHECK(acc.add(three_rows, Eigen::VectorXd::Ones(50)) == 50);
  CHECK(acc.add(three_rows) == 50);
  CHECK(acc.count() == 100);
}
