// The maximum-likelihood refinement (refine.hpp), against truth: its Jacobian against finite
// differences for every model and dimension, a noise-free truth that stays put, convergence from
// the two-step on partial coverage, the reported covariance against the Monte Carlo spread, the
// robust losses against spikes, the field estimated, float and double, and its refusals.
#include "catch.hpp"
#include "test_support.hpp"

#include <magcal/fit/crlb.hpp>
#include <magcal/fit/refine.hpp>
#include <magcal/fit/sample_buffer.hpp>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

using namespace magcal;

namespace {

/// |a - b| <= rel |b| (Catch's Approx is spelt differently in v2 and v3).
bool near(double a, double b, double rel) { return std::abs(a - b) <= rel * std::abs(b); }

template <int Dim>
Eigen::Matrix<double, Dim, Eigen::Dynamic> directions(Eigen::Index n, double span,
                                                      std::mt19937_64& rng) {
  if constexpr (Dim == 3) return sim::cap_directions(n, span, rng, sim::random_unit_vector(rng));
  else {
    std::uniform_real_distribution<double> start(0.0, 360.0);
    return sim::arc_directions(n, span, rng, start(rng));
  }
}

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

template <typename M, int D>
struct MD {
  using Model = M;
  static constexpr int Dim = D;
};

template <typename Scalar, int Dim, typename M>
FitResult<Scalar, Dim, M> fit_of(const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>& h, double field) {
  TwoStepOptions<Scalar> o;
  o.field_strength = Scalar(field);
  return TwoStep<Scalar, Dim, M>().fit(h, o);
}

}  // namespace

TEMPLATE_TEST_CASE("the refinement's Jacobian matches central differences", "[refine]",
                   (MD<model::Sphere, 2>), (MD<model::Sphere, 3>), (MD<model::Axis, 2>),
                   (MD<model::Axis, 3>), (MD<model::Full, 2>), (MD<model::Full, 3>)) {
  using M = typename TestType::Model;
  constexpr int Dim = TestType::Dim;
  using R = detail::Refinement<M, double, Dim>;
  using Theta = typename R::Theta;
  auto rng = test::seeded(700 + Dim, "refine jacobian");
  const double field = 1.0;
  const auto truth = truth_of<M, Dim>(0.5, rng);
  const auto h = sim::readings<double, Dim>(truth, field, 0.05, directions<Dim>(50, 180.0, rng),
                                            rng);
  // Away from the truth, so that rho (and the derivative of 1 / |n|) is not small.
  Theta theta = R::Par::theta(truth.hard_iron(), truth.distortion());
  std::normal_distribution<double> g(0.0, 0.03);
  for (int p = 0; p < R::P; ++p) theta(p) += g(rng);
  Eigen::Matrix<double, Dim, Dim> w;
  REQUIRE(R::correction(theta, w));
  const Eigen::Matrix<double, Dim, 1> b = theta.template head<Dim>();
  double worst = 0.0;
  for (Eigen::Index k = 0; k < h.cols(); ++k) {
    double r = 0.0;
    Theta jac;
    REQUIRE(R::residual(h.col(k), b, w, field, r, &jac));
    for (int p = 0; p < R::P; ++p) {
      const double step = 1e-6;
      Theta tp = theta, tm = theta;
      tp(p) += step;
      tm(p) -= step;
      Eigen::Matrix<double, Dim, Dim> wp, wm;
      REQUIRE(R::correction(tp, wp));
      REQUIRE(R::correction(tm, wm));
      double rp = 0.0, rm = 0.0;
      REQUIRE(R::residual(h.col(k), tp.template head<Dim>(), wp, field, rp, nullptr));
      REQUIRE(R::residual(h.col(k), tm.template head<Dim>(), wm, field, rm, nullptr));
      const double fd = (rp - rm) / (2.0 * step);
      worst = std::max(worst, std::abs(fd - jac(p)) / std::max(1.0, std::abs(fd)));
    }
  }
  INFO("worst relative difference " << worst);
  CHECK(worst < 1e-7);
}

TEMPLATE_TEST_CASE("noise-free samples: the refinement from the truth stays at the truth",
                   "[refine]", (MD<model::Sphere, 3>), (MD<model::Axis, 2>), (MD<model::Axis, 3>),
                   (MD<model::Full, 2>), (MD<model::Full, 3>)) {
  using M = typename TestType::Model;
  constexpr int Dim = TestType::Dim;
  auto rng = test::seeded(710 + Dim, "refine from truth");
  const double field = 50000.0;
  const auto truth = truth_of<M, Dim>(field, rng);
  const auto h = sim::readings<double, Dim>(truth, field, 0.0, directions<Dim>(400, 90.0, rng),
                                            rng);
  auto start = fit_of<double, Dim, M>(h, field);
  REQUIRE(start.ok());
  start.calibration = truth;
  const auto r = refine<M>(h, start);
  INFO(r.reason());
  REQUIRE(r.ok());
  CHECK(r.refinement.refined);
  CHECK((r.calibration.hard_iron() - truth.hard_iron()).cwiseAbs().maxCoeff() < 1e-7 * field);
  CHECK((r.calibration.correction() - truth.correction()).cwiseAbs().maxCoeff() < 1e-10);
  CHECK(r.refinement.final_cost <= r.refinement.initial_cost);
}

TEMPLATE_TEST_CASE("from the two-step on partial coverage, the refinement converges near the "
                   "Cramer-Rao bound's scale",
                   "[refine]", (MD<model::Sphere, 2>), (MD<model::Sphere, 3>), (MD<model::Axis, 2>),
                   (MD<model::Axis, 3>), (MD<model::Full, 2>), (MD<model::Full, 3>)) {
  using M = typename TestType::Model;
  constexpr int Dim = TestType::Dim;
  auto rng = test::seeded(720 + Dim, "refine convergence");
  const double field = 50000.0, sigma = 0.01 * field;
  const double span = Dim == 3 ? 90.0 : 180.0;
  // Per axis, the squared error over its reported variance: about chi-square(1) each, so the
  // mean over trials and axes is near 1, and it may not be far above.
  double z2 = 0.0;
  int count = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const auto truth = truth_of<M, Dim>(field, rng);
    const auto u = directions<Dim>(1000, span, rng);
    const auto h = sim::readings<double, Dim>(truth, field, sigma, u, rng);
    const auto start = fit_of<double, Dim, M>(h, field);
    REQUIRE(start.ok());
    const auto r = refine<M>(h, start);
    INFO(r.reason());
    REQUIRE(r.ok());
    CHECK(r.covariance_known);
    CHECK(r.refinement.termination != Termination::MaxIterations);
    CHECK(r.refinement.final_cost <= r.refinement.initial_cost);
    CHECK(r.calibration.model() == M::kind);
    const auto e = (r.calibration.hard_iron() - truth.hard_iron()).eval();
    const auto s = r.hard_iron_sigma();
    for (int i = 0; i < Dim; ++i) {
      z2 += (e(i) / s(i)) * (e(i) / s(i));
      ++count;
    }
    // The noise the residuals imply is the noise put in.
    CHECK(near(r.refinement.noise_sigma, sigma, 0.1));
  }
  INFO("mean squared standardised hard-iron error " << z2 / count);
  CHECK(z2 / count < 2.0);
  CHECK(z2 / count > 0.4);
}

TEMPLATE_TEST_CASE("the reported sigmas match the Monte Carlo spread within 20 %",
                   "[refine][montecarlo]",
                   (MD<model::Axis, 3>), (MD<model::Full, 3>), (MD<model::Full, 2>)) {
  using M = typename TestType::Model;
  constexpr int Dim = TestType::Dim;
  const double field = 1.0, sigma = 0.01;
  for (double span : {180.0, 90.0}) {
    auto rng = test::seeded(730 + Dim + int(span), "refine sigma vs Monte Carlo");
    const auto truth = truth_of<M, Dim>(0.5, rng);
    const auto u = directions<Dim>(500, Dim == 3 ? span : 2.0 * span, rng);
    constexpr int trials = 300;
    Eigen::Matrix<double, Dim, 1> sum = Eigen::Matrix<double, Dim, 1>::Zero(), sum2 = sum, rep = sum;
    Eigen::Matrix<double, Dim, Dim> wsum = Eigen::Matrix<double, Dim, Dim>::Zero(), wsum2 = wsum,
                                    wrep = wsum;
    int ok = 0;
    for (int t = 0; t < trials; ++t) {
      const auto h = sim::readings<double, Dim>(truth, field, sigma, u, rng);
      const auto r = refined_fit<M>(h, [&] {
        TwoStepOptions<double> o;
        o.field_strength = field;
        return o;
      }());
      if (!r.ok()) continue;
      ++ok;
      const auto e = (r.calibration.hard_iron() - truth.hard_iron()).eval();
      sum += e;
      sum2 += e.cwiseProduct(e);
      rep += r.hard_iron_sigma();
      const auto we = (r.calibration.correction() - truth.correction()).eval();
      wsum += we;
      wsum2 += we.cwiseProduct(we);
      wrep += r.correction_sigma();
    }
    REQUIRE(ok == trials);
    const auto spread = (sum2 / trials - (sum / trials).cwiseAbs2()).cwiseSqrt().eval();
    const auto reported = (rep / trials).eval();
    const auto wspread = (wsum2 / trials - (wsum / trials).cwiseAbs2()).cwiseSqrt().eval();
    const auto wreported = (wrep / trials).eval();
    for (int i = 0; i < Dim; ++i) {
      INFO("span " << span << " axis " << i << ": reported " << reported(i) << ", Monte Carlo "
                   << spread(i));
      CHECK(near(reported(i), spread(i), 0.2));
      INFO("W(" << i << "," << i << "): reported " << wreported(i, i) << ", Monte Carlo "
                << wspread(i, i));
      CHECK(near(wreported(i, i), wspread(i, i), 0.2));
    }
    if constexpr (std::is_same<M, model::Full>::value) {
      INFO("W(0,1): reported " << wreported(0, 1) << ", Monte Carlo " << wspread(0, 1));
      CHECK(near(wreported(0, 1), wspread(0, 1), 0.2));
    }
    // And the reported sigma is the Cramer-Rao bound at the truth, to first order.
    const auto bound = crlb<M>(truth, field, sigma, u);
    REQUIRE(bound.ok());
    for (int i = 0; i < Dim; ++i)
      CHECK(near(reported(i), bound.hard_iron_sd()(i), 0.05));
  }
}

TEST_CASE("robust losses: 5 % spikes of 5,000-20,000 nT leave the hard iron within 2x of the "
          "clean fit",
          "[refine]") {
  auto rng = test::seeded(740, "refine spikes");
  const double field = 50000.0, sigma = 0.005 * field;
  for (Loss loss : {Loss::Huber, Loss::Cauchy}) {
    double clean2 = 0.0, robust2 = 0.0, plain2 = 0.0, clean_robust2 = 0.0;
    std::int64_t flagged = 0, spikes_total = 0;
    for (int trial = 0; trial < 20; ++trial) {
      const auto truth = sim::random_axis_truth<3>(field, 0.8, 1.2, rng);
      const auto u = directions<3>(1000, 90.0, rng);
      const Eigen::Matrix3Xd h = sim::readings<double, 3>(truth, field, sigma, u, rng);
      Eigen::Matrix3Xd hs = h;
      std::uniform_real_distribution<double> mag(5000.0, 20000.0);
      for (Eigen::Index k = 0; k < hs.cols(); k += 20) {  // every 20th: 5 %
        hs.col(k) += mag(rng) * sim::random_unit_vector(rng);
        ++spikes_total;
      }
      TwoStepOptions<double> o;
      o.field_strength = field;
      RefineOptions<double> plain, robust;
      robust.loss = loss;
      const auto c = refined_fit<model::Axis>(h, o, plain);
      const auto p = refined_fit<model::Axis>(hs, o, plain);
      const auto r = refined_fit<model::Axis>(hs, o, robust);
      const auto cr = refined_fit<model::Axis>(h, o, robust);
      REQUIRE(c.ok());
      INFO(r.reason());
      REQUIRE(r.ok());
      REQUIRE(cr.ok());
      CHECK(r.refinement.start_reweightings > 0);
      auto err2 = [&](const auto& f) {
        return (f.calibration.hard_iron() - truth.hard_iron()).squaredNorm();
      };
      clean2 += err2(c);
      plain2 += p.ok() ? err2(p) : 1e30;
      robust2 += err2(r);
      clean_robust2 += err2(cr);
      flagged += r.refinement.outliers;
    }
    const double clean = std::sqrt(clean2 / 20), robust = std::sqrt(robust2 / 20);
    INFO(to_string(loss) << ": clean " << clean << " nT, spiky plain " << std::sqrt(plain2 / 20)
                         << ", spiky robust " << robust << ", clean robust "
                         << std::sqrt(clean_robust2 / 20) << "; outliers flagged " << flagged
                         << " of " << spikes_total << " spikes");
    CHECK(robust < 2.0 * clean);
    CHECK(std::sqrt(plain2 / 20) > 2.0 * clean);  // the spikes matter: this case can fail
    CHECK(std::sqrt(clean_robust2 / 20) < 1.1 * clean);
    // Radial spikes are flagged; tangential ones hardly move |h| and need not be.
    CHECK(flagged > spikes_total / 3);
    CHECK(flagged < spikes_total + 20 * 10);
  }
}

TEMPLATE_TEST_CASE("the field estimated: the refinement keeps det(W) = 1 and recovers the shape",
                   "[refine]", (MD<model::Axis, 3>), (MD<model::Full, 3>), (MD<model::Sphere, 3>),
                   (MD<model::Full, 2>)) {
  using M = typename TestType::Model;
  constexpr int Dim = TestType::Dim;
  auto rng = test::seeded(750 + Dim, "refine field estimated");
  const double field = 1.0, sigma = 0.005;
  const auto truth = truth_of<M, Dim>(0.5, rng);
  const auto h = sim::readings<double, Dim>(truth, field, sigma, directions<Dim>(2000, Dim == 3 ? 120.0 : 270.0, rng), rng);
  const auto r = refined_fit<M>(h);
  INFO(r.reason());
  REQUIRE(r.ok());
  CHECK(r.field_estimated);
  CHECK(near(r.calibration.correction().determinant(), 1.0, 1e-9));
  // The estimate of A R = A_truth R_truth up to nothing: compare A R directly.
  const Eigen::Matrix<double, Dim, Dim> ar = r.calibration.distortion() * r.field_strength;
  const Eigen::Matrix<double, Dim, Dim> ar_truth = truth.distortion() * field;
  CHECK((ar - ar_truth).cwiseAbs().maxCoeff() < 0.01);
  const auto s = r.hard_iron_sigma();
  for (int i = 0; i < Dim; ++i)
    CHECK(std::abs(r.calibration.hard_iron()(i) - truth.hard_iron()(i)) < 5.0 * s(i));
  CHECK(r.covariance_known);
  CHECK(r.covariance.allFinite());
}

TEST_CASE("the posterior's log det for the evidence: in the refinement's own parameters, the "
          "field estimated or not", "[refine][prior]") {
  // With the field estimated, the renormalisation (det A = 1) leaves the reported covariance
  // singular along the scale; the evidence's Occam factor needs the posterior's log det before
  // it (RefineSummary::log_det_posterior). The refinement with the field estimated holds R at
  // the two-step's estimate; the same readings fitted with that R given are the same problem in
  // the same parameters, so the two log dets agree to rounding, while the renormalised
  // covariance's smallest equilibrated eigenvalue is rounding itself.
  auto rng = test::seeded(790, "refine log det");
  const double field = 50000.0;
  const auto truth = sim::random_soft_iron_truth<3>(field, 0.1, 0.85, 1.15, rng);
  const Eigen::Matrix3Xd h =
      sim::readings<double, 3>(truth, field, 0.005 * field, sim::cap_directions(3000, 120.0, rng), rng);
  const auto map = RefineOptions<double>::maximum_a_posteriori();
  const auto two_step = TwoStep<double, 3, model::Full>().fit(h, TwoStepOptions<double>{});
  REQUIRE(two_step.ok());
  TwoStepOptions<double> given;
  given.field_strength = two_step.field_strength;
  const auto known = refined_fit<model::Full>(h, given, map);
  const auto estimated = refined_fit<model::Full>(h, TwoStepOptions<double>{}, map);
  REQUIRE(known.ok());
  REQUIRE(estimated.ok());
  REQUIRE(estimated.field_estimated);
  REQUIRE(known.refinement.log_det_known);
  REQUIRE(estimated.refinement.log_det_known);
  // Field given: the log det of the covariance reported.
  const double direct = std::log(known.covariance.determinant());
  CHECK(std::abs(known.refinement.log_det_posterior - direct) < 1e-6 * std::abs(direct));
  auto smallest = [](const Eigen::Matrix<double, 9, 9>& c) {
    const Eigen::Matrix<double, 9, 1> d = c.diagonal().cwiseSqrt().cwiseInverse();
    const Eigen::Matrix<double, 9, 9> e = d.asDiagonal() * c * d.asDiagonal();
    return Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 9, 9>>(e).eigenvalues()(0);
  };
  std::printf("  log det posterior: field given %.3f, estimated %.3f; smallest equilibrated eigenvalue "
              "%.2e given, %.2e estimated (renormalised)\n", known.refinement.log_det_posterior,
              estimated.refinement.log_det_posterior, smallest(known.covariance), smallest(estimated.covariance));
  CHECK(std::abs(estimated.refinement.log_det_posterior - known.refinement.log_det_posterior) < 1e-6 * 90.0);
  CHECK(smallest(known.covariance) > 1e-3);
  CHECK(std::abs(smallest(estimated.covariance)) < 1e-10);
  // Without the prior there is no evidence to compute: not known.
  const auto ml = refined_fit<model::Full>(h, given);
  REQUIRE(ml.ok());
  CHECK_FALSE(ml.refinement.log_det_known);
}

TEMPLATE_TEST_CASE("float refinement agrees with double", "[refine]", (MD<model::Axis, 3>),
                   (MD<model::Full, 3>)) {
  using M = typename TestType::Model;
  constexpr int Dim = TestType::Dim;
  auto rng = test::seeded(760 + Dim, "refine float");
  const double field = 1.0, sigma = 0.005;
  const auto truth = truth_of<M, Dim>(0.5, rng);
  const auto u = directions<Dim>(3000, Dim == 3 ? 90.0 : 180.0, rng);
  const auto hd = sim::readings<double, Dim>(truth, field, sigma, u, rng);
  const Eigen::Matrix<float, Dim, Eigen::Dynamic> hf = hd.template cast<float>();
  TwoStepOptions<double> od;
  od.field_strength = field;
  TwoStepOptions<float> of;
  of.field_strength = float(field);
  const auto rd = refined_fit<M>(hd, od);
  const auto rf = refined_fit<M>(hf, of);
  INFO(rf.reason());
  REQUIRE(rd.ok());
  REQUIRE(rf.ok());
  const auto s = rd.hard_iron_sigma();
  for (int i = 0; i < Dim; ++i) {
    CHECK(std::abs(double(rf.calibration.hard_iron()(i)) - rd.calibration.hard_iron()(i)) <
          0.1 * s(i));
    CHECK(near(double(rf.hard_iron_sigma()(i)), s(i), 0.01));
  }
}

TEST_CASE("refusals and limits of the refinement", "[refine]") {
  auto rng = test::seeded(770, "refine refusals");
  const double field = 1.0;
  const auto truth = sim::random_axis_truth<3>(0.5, 0.8, 1.2, rng);
  const Eigen::Matrix3Xd h =
      sim::readings<double, 3>(truth, field, 0.02, directions<3>(500, 45.0, rng), rng);
  const auto start = fit_of<double, 3, model::Axis>(h, field);
  REQUIRE(start.ok());

  SECTION("invalid options are InvalidOption, named") {
    RefineOptions<double> o;
    o.max_iterations = 0;
    auto r = refine<model::Axis>(h, start, o);
    CHECK(r.status == Status::InvalidOption);
    CHECK(std::string(r.reason()).find("max_iterations") != std::string::npos);
    o = {};
    o.initial_damping = std::nan("");
    r = refine<model::Axis>(h, start, o);
    CHECK(r.status == Status::InvalidOption);
    CHECK(std::string(r.reason()).find("initial_damping") != std::string::npos);
    o = {};
    o.loss_scale = -1.0;
    CHECK(refine<model::Axis>(h, start, o).status == Status::InvalidOption);
  }
  SECTION("a start that is not Ok is returned as it is") {
    auto bad = start;
    bad.set(Status::Degenerate, Reason<double>::make(ReasonCode::Planar));
    const auto r = refine<model::Axis>(h, bad);
    CHECK(r.status == Status::Degenerate);
    CHECK_FALSE(r.refinement.refined);
    CHECK(r.refinement.termination == Termination::NotRun);
  }
  SECTION("the iteration limit: NotConverged, and never worse than the start") {
    RefineOptions<double> o;
    o.max_iterations = 1;
    o.gradient_tolerance = 0;
    o.step_tolerance = 0;
    o.cost_tolerance = 0;
    const auto r = refine<model::Axis>(h, start, o);
    CHECK(r.status == Status::NotConverged);
    CHECK(r.refinement.termination == Termination::MaxIterations);
    CHECK(r.refinement.iterations == 1);
    CHECK(r.refinement.final_cost < r.refinement.initial_cost);
    CHECK(std::string(r.reason()).find("did not converge") != std::string::npos);
  }
  SECTION("non-finite samples are skipped") {
    Eigen::Matrix3Xd hn = h;
    hn(1, 7) = std::numeric_limits<double>::quiet_NaN();
    hn(0, 9) = std::numeric_limits<double>::infinity();
    const auto r = refine<model::Axis>(hn, start);
    REQUIRE(r.ok());
    CHECK(std::isfinite(r.residual_rms));
    CHECK(r.calibration.hard_iron().allFinite());
    CHECK(r.covariance.allFinite());
    // Skipped, not counted: the same fit as on the samples without those two columns (498
    // against 500 samples, so the chunks of the vectorised evaluation fall differently; the
    // sums agree to rounding), plain and robust.
    Eigen::Matrix3Xd kept(3, h.cols() - 2);
    for (Eigen::Index k = 0, c = 0; k < h.cols(); ++k)
      if (k != 7 && k != 9) kept.col(c++) = h.col(k);
    RefineOptions<double> huber;
    huber.loss = Loss::Huber;
    for (const RefineOptions<double>& o : {RefineOptions<double>{}, huber}) {
      const auto with_bad = refine<model::Axis>(hn, start, o);
      const auto without = refine<model::Axis>(kept, start, o);
      REQUIRE(with_bad.ok());
      REQUIRE(without.ok());
      CHECK((with_bad.calibration.hard_iron() - without.calibration.hard_iron()).norm() < 1e-12 * field);
      CHECK(std::abs(with_bad.refinement.final_cost - without.refinement.final_cost) <=
            1e-12 * without.refinement.final_cost);
      CHECK(with_bad.refinement.iterations == without.refinement.iterations);
      CHECK(with_bad.refinement.outliers == without.refinement.outliers);
      CHECK((with_bad.covariance - without.covariance).norm() <= 1e-10 * without.covariance.norm());
    }
  }
  SECTION("the two-step's refusal passes through refined_fit") {
    const Eigen::Matrix3Xd planar = [&] {
      Eigen::Matrix3Xd p = h;
      p.row(2).setConstant(0.3);
      return p;
    }();
    const auto r = refined_fit<model::Axis>(planar);
    CHECK(r.status == Status::Degenerate);
    CHECK_FALSE(r.refinement.refined);
  }
}

TEST_CASE("the second start: a poorly determined fit is refined again from the sphere's offset",
          "[refine]") {
  // 45-degree caps about a sensor axis at 2 % noise: the two-step sometimes starts the
  // refinement in a far minimum (scale factors of 1.5-27 for a truth of 0.85-1.15).
  auto rng = test::seeded(775, "refine second start");
  const double field = 1.0;
  RefineOptions<double> off;
  off.restart_sigma = std::numeric_limits<double>::infinity();
  RefineOptions<double> always;
  always.restart_sigma = 0.0;
  double e_default = 0, e_off = 0;
  int trials = 0, tried = 0, kept = 0;
  for (int t = 0; t < 150; ++t) {
    const auto truth = magcal::test::grid::axis_truth<3>(field, rng);
    Eigen::Vector3d pole = Eigen::Vector3d::Zero();
    pole(t % 3) = t % 2 ? 1.0 : -1.0;
    const Eigen::Matrix3Xd h = sim::readings<double, 3>(
        truth, field, 0.02 * field, sim::cap_directions(300, 45.0, rng, pole), rng);
    const auto start = fit_of<double, 3, model::Axis>(h, field);
    if (!start.ok()) continue;
    const auto r = refine<model::Axis>(h, start);
    const auto r_off = refine<model::Axis>(h, start, off);
    const auto r_all = refine<model::Axis>(h, start, always);
    CHECK(r_off.refinement.starts == 1);
    CHECK_FALSE(r_off.refinement.second_start_kept);
    CHECK(r_all.refinement.starts == 2);
    if (!r.ok() || !r_off.ok()) continue;
    ++trials;
    tried += r.refinement.starts == 2;
    kept += r.refinement.second_start_kept;
    // Never a higher cost than the first start's result, and the same when it is kept.
    CHECK(r.refinement.final_cost <= r_off.refinement.final_cost * (1 + 1e-12));
    if (!r.refinement.second_start_kept) CHECK(r.refinement.final_cost == r_off.refinement.final_cost);
    if (r_all.ok()) CHECK(r_all.refinement.final_cost <= r_off.refinement.final_cost * (1 + 1e-12));
    CHECK(r.refinement.initial_cost == r_off.refinement.initial_cost);
    e_default += (r.calibration.hard_iron() - truth.hard_iron()).squaredNorm();
    e_off += (r_off.calibration.hard_iron() - truth.hard_iron()).squaredNorm();
  }
  std::printf("  second start: %d of %d fits tried it, %d kept it; hard-iron RMS %.4g without, %.4g with\n",
              tried, trials, kept, std::sqrt(e_off / trials), std::sqrt(e_default / trials));
  CHECK(trials >= 140);
  CHECK(kept >= 3);
  CHECK(std::sqrt(e_default) < 0.5 * std::sqrt(e_off));

  // A robust loss and an estimated field take the second start too (restart_sigma 0), at the
  // first run's robust scale and R, so the costs compare; never a higher one.
  {
    auto rng2 = test::seeded(776, "refine second start, robust and field estimated");
    const auto truth2 = magcal::test::grid::axis_truth<3>(field, rng2);
    const Eigen::Matrix3Xd h2 = sim::readings<double, 3>(
        truth2, field, 0.02 * field, sim::cap_directions(300, 45.0, rng2, Eigen::Vector3d::UnitZ()), rng2);
    RefineOptions<double> huber_off = off, huber_all = always;
    huber_off.loss = huber_all.loss = Loss::Huber;
    const auto s0 = fit_of<double, 3, model::Axis>(h2, field);
    REQUIRE(s0.ok());
    const auto a = refine<model::Axis>(h2, s0, huber_off);
    const auto b = refine<model::Axis>(h2, s0, huber_all);
    CHECK(b.refinement.starts == 2);
    CHECK(b.refinement.scale == a.refinement.scale);
    if (a.ok() && b.ok()) CHECK(b.refinement.final_cost <= a.refinement.final_cost * (1 + 1e-12));
    const auto s1 = TwoStep<double, 3, model::Axis>().fit(h2, TwoStepOptions<double>{});
    REQUIRE(s1.ok());
    REQUIRE(s1.field_estimated);
    const auto c = refine<model::Axis>(h2, s1, off);
    const auto d = refine<model::Axis>(h2, s1, always);
    CHECK(d.refinement.starts == 2);
    REQUIRE(d.ok());
    CHECK(std::abs(d.calibration.correction().determinant() - 1.0) < 1e-9);
    if (c.ok()) CHECK(d.refinement.final_cost <= c.refinement.final_cost * (1 + 1e-12));
  }

  // A well-determined fit (full sphere, 0.5 % noise) never restarts.
  const auto truth = magcal::test::grid::axis_truth<3>(field, rng);
  const Eigen::Matrix3Xd hs =
      sim::readings<double, 3>(truth, field, 0.005 * field, sim::cap_directions(300, 180.0, rng), rng);
  const auto rs = refine<model::Axis>(hs, fit_of<double, 3, model::Axis>(hs, field));
  REQUIRE(rs.ok());
  CHECK(rs.refinement.starts == 1);
  // The sphere model has no second start; a bad restart_sigma is refused by name.
  const auto sph = refine<model::Sphere>(hs, fit_of<double, 3, model::Sphere>(hs, field), always);
  CHECK(sph.refinement.starts == 1);
  for (double bad : {-0.1, std::nan("")}) {
    RefineOptions<double> o;
    o.restart_sigma = bad;
    const auto r = refine<model::Axis>(hs, fit_of<double, 3, model::Axis>(hs, field), o);
    CHECK(r.status == Status::InvalidOption);
    CHECK(std::string(r.reason()).find("restart_sigma") != std::string::npos);
  }
}

TEST_CASE("the prior: nothing on a full sphere, a physical estimate on a 45-degree cap",
          "[refine][prior]") {
  const double field = 50000.0;
  RefineOptions<double> ml, map;
  map.prior = RefinePrior<double>::physical();
  // Full sphere, 0.5 % noise, N = 600: the samples' information on every parameter is some 10^5
  // times the prior's, so MAP and ML agree to 2 % of a sigma (the shift is the prior's share,
  // ~4e-5, times the distance from the prior's centre in the data's sigmas).
  auto rng = test::seeded(780, "refine prior, full sphere");
  for (int t = 0; t < 4; ++t) {
    const auto truth = sim::random_soft_iron_truth<3>(field, 0.1, 0.8, 1.2, rng);
    const Eigen::Matrix3Xd h =
        sim::readings<double, 3>(truth, field, 0.005 * field, sim::cap_directions(600, 180.0, rng), rng);
    const auto start = fit_of<double, 3, model::Full>(h, field);
    REQUIRE(start.ok());
    const auto a = refine<model::Full>(h, start, ml);
    const auto b = refine<model::Full>(h, start, map);
    REQUIRE(a.ok());
    REQUIRE(b.ok());
    CHECK_FALSE(a.refinement.prior);
    CHECK(b.refinement.prior);
    CHECK(a.data_covariance == a.covariance);
    REQUIRE(b.data_covariance_known);
    const Eigen::Matrix<double, 9, 1> sd = a.covariance.diagonal().cwiseSqrt();
    Eigen::Matrix<double, 9, 1> ta, tb;
    ta << a.calibration.hard_iron(), detail::Parameters<model::Full, double, 3>::distortion_parameters(
                                         a.calibration.correction().inverse());
    tb << b.calibration.hard_iron(), detail::Parameters<model::Full, double, 3>::distortion_parameters(
                                         b.calibration.correction().inverse());
    const double shift = ((tb - ta).cwiseQuotient(sd)).cwiseAbs().maxCoeff();
    const double sigma_change = (b.covariance.diagonal().cwiseSqrt().cwiseQuotient(sd) -
                                 Eigen::Matrix<double, 9, 1>::Ones()).cwiseAbs().maxCoeff();
    const double data_change = (b.data_covariance.diagonal().cwiseSqrt().cwiseQuotient(sd) -
                                Eigen::Matrix<double, 9, 1>::Ones()).cwiseAbs().maxCoeff();
    std::printf("  full sphere: MAP - ML %.2e sigma, posterior sigma %.2e, data-only sigma %.2e "
                "relative off ML's; prior share %.2e\n", shift, sigma_change, data_change,
                b.refinement.prior_share);
    CHECK(shift < 0.02);
    CHECK(sigma_change < 0.01);
    CHECK(data_change < 0.01);
    CHECK(b.refinement.prior_share < 1e-3);
    CHECK_FALSE(b.refinement.prior_determined());
    CHECK((b.calibration.hard_iron() - truth.hard_iron()).norm() < 0.01 * field);
    // The posterior information is the samples' plus the prior's diagonal.
    const Eigen::Matrix<double, 9, 9> info_post = b.covariance.inverse();
    const Eigen::Matrix<double, 9, 9> info_data = b.data_covariance.inverse();
    Eigen::Matrix<double, 9, 1> prior_info;
    prior_info << Eigen::Vector3d::Constant(1.0 / std::pow(2.0 * field, 2)),
        Eigen::Vector3d::Constant(100.0), Eigen::Vector3d::Constant(100.0);
    const Eigen::Matrix<double, 9, 9> d = info_post - info_data;
    for (int p = 0; p < 9; ++p) CHECK(std::abs(d(p, p) - prior_info(p)) < 1e-6 * info_data(p, p));
  }
  // 45-degree caps about random poles, 2 % noise, N = 1000, axis truths with scale factors
  // 0.92-1.08: the full model's likelihood is nearly flat along ever larger ellipsoids. ML runs
  // off along it (hard-iron errors of many field strengths); with the prior every estimate stays
  // within 20 % of the field (nearly all within 10 %), and the prior says it determined a
  // direction.
  auto rng2 = test::seeded(781, "refine prior, 45-degree cap");
  int far_ml = 0, far_map = 0, determined = 0, trials = 0;
  double worst_ml = 0, worst_map = 0;
  for (int t = 0; t < 20; ++t) {
    const auto truth = sim::random_axis_truth<3>(field, 0.92, 1.08, rng2);
    const Eigen::Matrix3Xd h = sim::readings<double, 3>(
        truth, field, 0.02 * field, sim::cap_directions(1000, 45.0, rng2, sim::random_unit_vector(rng2)), rng2);
    const auto start = fit_of<double, 3, model::Full>(h, field);
    if (!start.ok()) continue;
    ++trials;
    const auto a = refine<model::Full>(h, start, ml);
    const auto b = refine<model::Full>(h, start, map);
    const double ea = (a.calibration.hard_iron() - truth.hard_iron()).norm();
    const double eb = (b.calibration.hard_iron() - truth.hard_iron()).norm();
    worst_ml = std::max(worst_ml, ea / field);
    worst_map = std::max(worst_map, eb / field);
    far_ml += ea > 0.1 * field;
    far_map += eb > 0.1 * field;
    determined += b.refinement.prior_determined();
    CHECK(b.ok());
    // The scale factors stay physical (ArduPilot's 0.2-5 is far outside what the prior allows).
    const Eigen::Vector3d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(b.calibration.correction()).eigenvalues();
    CHECK(ev.minCoeff() > 0.6);
    CHECK(ev.maxCoeff() < 1.6);
  }
  std::printf("  45-degree caps, full model: %d trials; |b error| > 10 %% F: ML %d (worst %.2f F), MAP %d "
              "(worst %.3f F); prior determined a direction in %d\n",
              trials, far_ml, worst_ml, far_map, worst_map, determined);
  CHECK(trials == 20);
  CHECK(far_ml >= far_map + 3);
  CHECK(far_map <= 2);
  CHECK(worst_map < 0.2);
  CHECK(worst_map < 0.5 * worst_ml);
  CHECK(determined >= trials / 2);
  // A prior option out of range is refused by name (only when the prior is on).
  const Eigen::Matrix3Xd hs = sim::readings<double, 3>(Calibration3d(), field, 0.005 * field,
                                                      sim::cap_directions(300, 180.0, rng), rng);
  RefineOptions<double> bad = map;
  bad.prior.cross = 0.0;
  const auto r = refine<model::Full>(hs, fit_of<double, 3, model::Full>(hs, field), bad);
  CHECK(r.status == Status::InvalidOption);
  CHECK(std::string(r.reason()).find("prior.cross") != std::string::npos);
  bad.prior.enabled = false;
  CHECK(refine<model::Full>(hs, fit_of<double, 3, model::Full>(hs, field), bad).ok());
}

TEST_CASE("the histogram median is the median", "[refine]") {
  auto rng = test::seeded(780, "median");
  std::lognormal_distribution<double> d(0.0, 2.0);
  for (int n : {1, 2, 3, 10, 1001}) {
    std::vector<double> v(static_cast<std::size_t>(n));
    std::bernoulli_distribution sign(0.5);
    for (auto& x : v) x = d(rng) * (sign(rng) ? -1.0 : 1.0);
    std::vector<double> a(v.size());
    for (std::size_t i = 0; i < v.size(); ++i) a[i] = std::abs(v[i]);
    std::sort(a.begin(), a.end());
    const double exact = a[(a.size() - 1) / 2];
    const double m = detail::median_abs<double>(n, [&](Eigen::Index k, double& out) {
      out = v[static_cast<std::size_t>(k)];
      return true;
    });
    INFO("n " << n);
    // Within the sub-bin around the median: the lower and upper neighbours bracket it.
    const double lo = a[(a.size() - 1) / 2 == 0 ? 0 : (a.size() - 1) / 2 - 1];
    const double hi = a[std::min(a.size() - 1, (a.size() - 1) / 2 + 1)];
    CHECK(m >= std::min(lo, exact) * (1.0 - 1e-3));
    CHECK(m <= std::max(hi, exact) * (1.0 + 1e-3));
    CHECK(near(m, exact, 0.05));
  }
}

TEST_CASE("SampleBuffer keeps a long dwell from crowding out the rest of the sphere", "[refine]") {
  auto rng = test::seeded(790, "sample buffer");
  const double field = 50000.0, sigma = 0.005 * field;
  const auto truth = magcal::test::grid::axis_truth<3>(field, rng);
  const Eigen::Vector3d pole(0.0, 0.0, 1.0);
  // 2,000 samples over a 120-degree cap, then 18,000 within 5 degrees of the pole.
  Eigen::Matrix3Xd u(3, 20000);
  u.leftCols(2000) = sim::cap_directions(2000, 120.0, rng, pole);
  u.rightCols(18000) = sim::cap_directions(18000, 5.0, rng, pole);
  const Eigen::Matrix3Xd h = sim::readings<double, 3>(truth, field, sigma, u, rng);
  SampleBuffer<double, 3, 300> buffer;
  CHECK_FALSE(buffer.add(Eigen::Vector3d(std::nan(""), 0.0, 0.0)));
  for (Eigen::Index k = 0; k < 100; ++k) REQUIRE(buffer.add(h.col(k)));
  REQUIRE(buffer.size() == 100);
  CHECK(buffer.samples() == h.leftCols(100));  // below capacity: every sample, in order
  for (Eigen::Index k = 100; k < h.cols(); ++k) buffer.add(h.col(k));
  CHECK(buffer.size() == 300);
  CHECK(buffer.seen() == 20000);
  // Of the stored samples, how many come from the dwell (direction within 5 degrees of it)?
  int dwell = 0;
  const Eigen::Matrix3d a = truth.distortion();
  for (int k = 0; k < buffer.size(); ++k) {
    const Eigen::Vector3d d = (a.inverse() * (buffer.samples().col(k) - truth.hard_iron())).normalized();
    if (d.dot(pole) > std::cos(5.5 * 3.14159265358979 / 180.0)) ++dwell;
  }
  INFO("dwell samples kept " << dwell << " of 300; cells " << buffer.cells_occupied());
  CHECK(dwell < 100);  // a ring of the last 300 would hold 300
  TwoStepOptions<double> o;
  o.field_strength = field;
  const auto held = refined_fit<model::Axis>(buffer.samples(), o);
  const auto last = refined_fit<model::Axis>(Eigen::Matrix3Xd(h.rightCols(300)), o);
  REQUIRE(held.ok());
  const auto s = held.hard_iron_sigma();
  for (int i = 0; i < 3; ++i)
    CHECK(std::abs(held.calibration.hard_iron()(i) - truth.hard_iron()(i)) < 5.0 * s(i));
  // The dwell alone determines the hard iron far worse, if at all.
  if (last.ok()) CHECK(last.hard_iron_sigma().norm() > 5.0 * s.norm());
}

TEST_CASE("threads: the refinement's sums split over threads agree with one thread's",
          "[refine][threads]") {
  auto rng = test::seeded(790, "refine threads");
  const double field = 50000.0;
  // Not a multiple of the 32-sample chunks; four parts of at least 16,384 samples.
  const Eigen::Index n = 70001;
  using R = detail::Refinement<model::Full, double, 3>;
  CHECK(R::evaluation_parts(16383, 8) == 1);
  CHECK(R::evaluation_parts(n, 1) == 1);
  CHECK(R::evaluation_parts(n, 8) == (MAGCAL_THREADS ? 4 : 1));
  CHECK(R::evaluation_parts(n, 3) == (MAGCAL_THREADS ? 3 : 1));
  const auto truth = sim::random_soft_iron_truth<3>(0.5 * field, 0.1, 0.8, 1.2, rng);
  Eigen::Matrix3Xd h =
      sim::readings<double, 3>(truth, field, 0.01 * field, directions<3>(n, 90.0, rng), rng);
  for (Eigen::Index k = 0; k < n; k += 50) h.col(k) += 10000.0 * sim::random_unit_vector(rng);
  // A reading the refinement skips (the two-step refuses it, so it starts from the others).
  Eigen::Matrix3Xd hn = h;
  hn(1, 7) = std::nan("");
  // The refinements on the first 33,000 (two parts: the sanitized build runs this case too).
  const Eigen::Matrix3Xd h2 = h.leftCols(33000), hn2 = hn.leftCols(33000);
  CHECK(R::evaluation_parts(hn2.cols(), 8) == (MAGCAL_THREADS ? 2 : 1));
  auto compare = [&](const auto& one, const auto& many) {
    REQUIRE(one.ok());
    REQUIRE(many.ok());
    CHECK(one.refinement.iterations == many.refinement.iterations);
    CHECK(one.refinement.outliers == many.refinement.outliers);
    CHECK(near(many.refinement.final_cost, one.refinement.final_cost, 1e-11));
    CHECK((many.calibration.hard_iron() - one.calibration.hard_iron()).cwiseAbs().maxCoeff() <
          1e-9 * field);
    CHECK((many.calibration.correction() - one.calibration.correction()).cwiseAbs().maxCoeff() <
          1e-11);
    REQUIRE(one.covariance_known);
    for (int i = 0; i < 3; ++i) CHECK(near(many.covariance(i, i), one.covariance(i, i), 1e-7));
  };
  for (Loss loss : {Loss::None, Loss::Cauchy}) {
    RefineOptions<double> one = RefineOptions<double>::maximum_a_posteriori(), many = one;
    one.loss = many.loss = loss;
    many.threads = 8;
    INFO(to_string(loss));
    const auto start = fit_of<double, 3, model::Full>(h2, field);
    REQUIRE(start.ok());
    compare(refine<model::Full>(hn2, start, one), refine<model::Full>(hn2, start, many));
    const auto axis_start = fit_of<double, 3, model::Axis>(h2, field);
    REQUIRE(axis_start.ok());
    compare(refine<model::Axis>(hn2, axis_start, one), refine<model::Axis>(hn2, axis_start, many));
  }
  // The sums themselves, at the axis model's two-step start: one part against 2, 3 and 4,
  // plain and Cauchy, with and without the Jacobian; the same number of parts twice gives the
  // same bits.
  {
    using RA = detail::Refinement<model::Axis, double, 3>;
    const auto s0 = fit_of<double, 3, model::Axis>(h, field);
    REQUIRE(s0.ok());
    const auto theta = RA::Par::theta(s0.calibration.hard_iron(), s0.calibration.distortion());
    for (bool jac : {false, true}) {
      for (double cs : {0.0, 0.03 * field}) {
        const Loss l = cs > 0 ? Loss::Cauchy : Loss::None;
        const auto one = RA::evaluate(hn, theta, field, l, cs, jac, 1);
        REQUIRE(one.valid);
        for (int t : {2, 3, 4}) {
          INFO("jac " << jac << ", cs " << cs << ", parts " << t);
          const auto many = RA::evaluate(hn, theta, field, l, cs, jac, t);
          CHECK(many.valid);
          CHECK(many.used == one.used);
          CHECK(many.outliers == one.outliers);
          CHECK(near(many.cost, one.cost, 1e-12));
          if (jac) {
            CHECK((many.h - one.h).cwiseAbs().maxCoeff() <= 1e-12 * one.h.cwiseAbs().maxCoeff());
            CHECK((many.g - one.g).cwiseAbs().maxCoeff() <= 1e-10 * one.g.cwiseAbs().maxCoeff());
            CHECK(near(many.psi2, one.psi2, 1e-12));
          }
          const auto again = RA::evaluate(hn, theta, field, l, cs, jac, t);
          CHECK(again.cost == many.cost);
          CHECK(again.h == many.h);
          CHECK(again.g == many.g);
        }
      }
    }
  }
  RefineOptions<double> all;
  all.threads = 0;  // the machine's
  const auto start = fit_of<double, 3, model::Axis>(h2, field);
  compare(refine<model::Axis>(h2, start, RefineOptions<double>{}), refine<model::Axis>(h2, start, all));
  RefineOptions<double> bad;
  bad.threads = -1;
  const auto refused = refine<model::Axis>(h, start, bad);
  CHECK(refused.status == Status::InvalidOption);
  CHECK(std::string(refused.reason()).find("threads") != std::string::npos);
}
