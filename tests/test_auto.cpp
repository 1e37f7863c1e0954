// Automatic model choice (auto_fit.hpp) on cases built for each model, and the diagnostics
// (diagnostics.hpp) against what the constructed motion must give.
#include "catch.hpp"
#include "test_support.hpp"
#include "../bench/trust.hpp"

#include <magcal/fit/auto_fit.hpp>
#include <magcal/fit/quality.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <optional>
#include <random>
#include <string>
#include <utility>

using namespace magcal;

namespace {

struct Counts {
  int sphere = 0, axis = 0, full = 0, failed = 0;
  double err_auto = 0, err_axis = 0, err_full = 0;  // summed squared hard-iron errors
};

/// `trials` draws of a truth from `make` on `n` directions from `dirs`; tallies the choice.
template <typename Make, typename Dirs>
Counts tally(int trials, std::uint64_t seed, double noise, Eigen::Index n, Make make, Dirs dirs) {
  Counts c;
  const double field = 50000.0;
  auto rng = magcal::test::seeded(seed, "auto choice");
  for (int t = 0; t < trials; ++t) {
    const Calibration3d truth = make(rng);
    const auto h = sim::readings<double, 3>(truth, field, noise * field, dirs(n, rng), rng);
    AutoOptions<double> opt;
    opt.fit.field_strength = field;
    const auto r = auto_fit<double, 3>(h, opt);
    if (!r.ok()) {
      ++c.failed;
      continue;
    }
    (r.chosen == Model::Full ? c.full : r.chosen == Model::Sphere ? c.sphere : c.axis) += 1;
    c.err_auto += (r.calibration().hard_iron() - truth.hard_iron()).squaredNorm();
    if (r.axis.ok()) c.err_axis += (r.axis.calibration.hard_iron() - truth.hard_iron()).squaredNorm();
    if (r.full.ok()) c.err_full += (r.full.calibration.hard_iron() - truth.hard_iron()).squaredNorm();
  }
  std::printf("  sphere %d, axis %d, full %d, failed %d; hard-iron RMS auto %.3g, axis %.3g, full %.3g\n",
              c.sphere, c.axis, c.full, c.failed, std::sqrt(c.err_auto / trials),
              std::sqrt(c.err_axis / trials), std::sqrt(c.err_full / trials));
  return c;
}

auto sphere_dirs = [](Eigen::Index n, std::mt19937_64& rng) { return sim::cap_directions(n, 180.0, rng); };

}  // namespace

TEST_CASE("auto picks the axis model on axis truths and the full model on soft iron", "[auto]") {
  const int trials = 30;
  // Axis truths: scale factors 0.85-1.15, no off-diagonal: the 1 % test picks full by chance
  // about once in a hundred.
  const auto axis = tally(trials, 800, 0.005, 600,
                          [](std::mt19937_64& rng) { return magcal::test::grid::axis_truth<3>(50000.0, rng); },
                          sphere_dirs);
  CHECK(axis.axis >= trials - 3);
  CHECK(axis.full <= 2);
  // Soft iron with off-diagonals up to 0.1 on a full sphere: full every time.
  const auto soft = tally(trials, 801, 0.005, 600,
                          [](std::mt19937_64& rng) { return magcal::test::grid::soft_truth<3>(50000.0, rng); },
                          sphere_dirs);
  CHECK(soft.full >= trials - 1);
  // Equal scale factors: the sphere model suffices and is chosen.
  const auto round = tally(trials, 802, 0.005, 600,
                           [](std::mt19937_64& rng) {
                             return sim::random_axis_truth<3>(50000.0, 1.02, 1.02 + 1e-9, rng);
                           },
                           sphere_dirs);
  // The scale-factor test is at 5 % (alpha_scales): about 1.5 of 30 chance axis picks.
  CHECK(round.sphere >= trials - 5);
}

TEST_CASE("auto does not over-fit a narrow cap: never much worse than the better fixed model",
          "[auto]") {
  // Axis truths (no off-diagonal at all) on 45-degree caps about random poles: the two-step full
  // model is badly biased there (its hard iron several times worse than the axis model's) and
  // must not be chosen. Then soft iron on the same caps: auto no worse than the better model.
  const int trials = 30;
  const auto cap = [](Eigen::Index n, std::mt19937_64& rng) {
    return magcal::test::grid::cap_about_random_pole(n, 45.0, rng);
  };
  const auto a = tally(trials, 810, 0.005, 600,
                       [](std::mt19937_64& rng) { return magcal::test::grid::axis_truth<3>(50000.0, rng); },
                       cap);
  CHECK(a.full <= trials / 5);
  CHECK(std::sqrt(a.err_auto) <= 1.5 * std::sqrt(std::min(a.err_axis, a.err_full)));
  const auto s = tally(trials, 811, 0.005, 600,
                       [](std::mt19937_64& rng) { return sim::random_soft_iron_truth<3>(50000.0, 0.01, 0.9, 1.1, rng); },
                       cap);
  CHECK(std::sqrt(s.err_auto) <= 1.5 * std::sqrt(std::min(s.err_axis, s.err_full)));
}

namespace {

/// Caps of `cap` degrees about random poles, 2 % noise, axis truths with scale factors
/// 0.92-1.08 and hard irons up to the field: how often auto's Ok result is a full model more
/// than 10 % of the field off, and how often its hard iron is more than 5 reported sigmas off
/// on some axis.
struct CapCounts {
  int ok = 0, far_full = 0, beyond_5_sigma = 0, widened = 0;
};
CapCounts cap_trials(int trials, std::uint64_t seed, double cap, Eigen::Index n, const AutoOptions<double>& opt) {
  const double field = 50000.0;
  auto rng = magcal::test::seeded(seed, "auto on narrow caps");
  CapCounts c;
  for (int t = 0; t < trials; ++t) {
    const auto truth = sim::random_axis_truth<3>(field, 0.92, 1.08, rng);
    const auto h = sim::readings<double, 3>(
        truth, field, 0.02 * field, sim::cap_directions(n, cap, rng, sim::random_unit_vector(rng)), rng);
    const auto r = auto_fit<double, 3>(h, opt);
    if (!r.ok()) continue;
    ++c.ok;
    const Eigen::Vector3d e = r.calibration().hard_iron() - truth.hard_iron();
    const Eigen::Vector3d sg = r.visit([](const auto& x) { return x.hard_iron_sigma(); });
    c.far_full += r.chosen == Model::Full && e.norm() > 0.1 * field;
    c.beyond_5_sigma += (e.array().abs() > 5.0 * sg.array()).any();
    c.widened += r.hard_iron_widened;
  }
  return c;
}

}  // namespace

TEST_CASE("auto never takes an undetermined full model, and its sigma carries the choice",
          "[auto][prior][montecarlo]") {
  AutoOptions<double> opt;  // the defaults: MAP candidates, the evidence, the widened sigma
  opt.fit.field_strength = 50000.0;
  AutoOptions<double> old = opt;  // maximum likelihood and the F tests
  old.refinement.prior.enabled = false;
  old.criterion = ModelCriterion::FTest;
  // 45-degree caps, N = 1000: the F test takes the full model on the flat direction now and
  // then (in 2 of 200 draws of a scratch run, 16-25 % of the field off; none at these seeds).
  const auto a = cap_trials(60, 850, 45.0, 1000, opt);
  const auto a_old = cap_trials(60, 850, 45.0, 1000, old);
  std::printf("  45-degree caps, N = 1000: full model > 10 %% F off: defaults %d of %d, ML + F test %d of %d\n",
              a.far_full, a.ok, a_old.far_full, a_old.ok);
  CHECK(a.ok == 60);
  CHECK(a.far_full == 0);
  // 30-degree caps: the sphere model, kept when unequal scale factors barely show, carries them
  // into its hard iron; the reported sigma must say so.
  int beyond = 0, beyond_old = 0, ok = 0, ok_old = 0;
  for (Eigen::Index n : {300, 1000, 3000}) {
    const auto c = cap_trials(40, 851 + std::uint64_t(n), 30.0, n, opt);
    const auto c_old = cap_trials(40, 851 + std::uint64_t(n), 30.0, n, old);
    std::printf("  30-degree caps, N = %d: error > 5 sigma in %d of %d Ok (widened %d); ML + F test %d of %d\n",
                int(n), c.beyond_5_sigma, c.ok, c.widened, c_old.beyond_5_sigma, c_old.ok);
    beyond += c.beyond_5_sigma;
    ok += c.ok;
    beyond_old += c_old.beyond_5_sigma;
    ok_old += c_old.ok;
  }
  std::printf("  30-degree caps, all N: %d of %d Ok beyond 5 sigma; ML + F test %d of %d\n", beyond, ok,
              beyond_old, ok_old);
  CHECK(ok >= 115);
  // The issue's target is < 0.5 % (none of 120); the defaults leave 2 of 120 (N = 1000 and
  // 3000), against 33 with maximum likelihood and the F tests.
  CHECK(beyond <= 2);
  CHECK(beyond_old >= 10);  // what the defaults fix
}

TEST_CASE("chi-square critical values match the published table", "[auto]") {
  // Abramowitz & Stegun, Table 26.8 (upper quantiles), to its printed three decimals.
  struct Row { int dof; double alpha, value; };
  const Row rows[] = {{1, 0.05, 3.841},  {2, 0.05, 5.991},  {3, 0.05, 7.815},  {6, 0.05, 12.592},
                      {1, 0.01, 6.635},  {2, 0.01, 9.210},  {3, 0.01, 11.345}, {6, 0.01, 16.812},
                      {1, 0.001, 10.828}, {3, 0.001, 16.266}, {5, 0.001, 20.515}, {9, 0.01, 21.666}};
  for (const auto& r : rows) {
    INFO("dof " << r.dof << " alpha " << r.alpha);
    CHECK(std::abs(detail::chi2_critical<double>(r.dof, r.alpha) - r.value) < 6e-4);
    CHECK(std::abs(detail::chi2_upper_tail(r.value, r.dof) - r.alpha) < 1e-3 * r.alpha + 1e-5);
  }
  CHECK(std::abs(detail::chi2_critical<float>(3, 0.01f) - 11.345f) < 1e-3f);
}

TEST_CASE("the soft-iron test's level follows the hard-iron variance inflation", "[auto]") {
  const double field = 50000.0;
  auto rng = magcal::test::seeded(830, "auto inflation");
  const auto truth = magcal::test::grid::axis_truth<3>(field, rng);
  AutoOptions<double> opt;
  opt.fit.field_strength = field;
  // Full sphere: the full model's hard iron is about as certain as the axis model's.
  const auto hs = sim::readings<double, 3>(truth, field, 0.005 * field, sim::cap_directions(600, 180.0, rng), rng);
  const auto rs = auto_fit<double, 3>(hs, opt);
  REQUIRE(rs.ok());
  CHECK(rs.full_vs_axis.inflation >= 1.0);
  CHECK(rs.full_vs_axis.inflation < 1.5);
  CHECK(std::abs(rs.full_vs_axis.level - 0.01 / std::sqrt(rs.full_vs_axis.inflation)) < 1e-15);
  CHECK(rs.full_vs_axis.shift_computed);
  CHECK(rs.axis_vs_sphere.level == 0.05);
  CHECK(rs.axis_vs_sphere.inflation == 1.0);
  CHECK_FALSE(rs.axis_vs_sphere.shift_computed);
  // 45-degree cap: many times less certain, so a stricter level and a larger critical value.
  const auto hc = sim::readings<double, 3>(truth, field, 0.005 * field,
                                           magcal::test::grid::cap_about_random_pole(600, 45.0, rng), rng);
  const auto rc = auto_fit<double, 3>(hc, opt);
  REQUIRE(rc.ok());
  REQUIRE(rc.full_vs_axis.computed);
  CHECK(rc.full_vs_axis.inflation > 5.0);
  CHECK(rc.full_vs_axis.level < 0.01 / 2);
  CHECK(rc.full_vs_axis.critical > rc.full_vs_axis.base_critical);
  const auto& t = rc.full_vs_axis;
  CHECK(t.f_significant() == (t.statistic > t.critical || (t.statistic > t.base_critical && t.shift > t.shift_critical)));
  // Unweighted: the plain F test at alpha.
  opt.weigh_inflation = false;
  const auto rp = auto_fit<double, 3>(hc, opt);
  CHECK(rp.full_vs_axis.level == 0.01);
  CHECK(rp.full_vs_axis.critical == rp.full_vs_axis.base_critical);
  CHECK_FALSE(rp.full_vs_axis.shift_computed);
  CHECK(rp.full_vs_axis.statistic == rc.full_vs_axis.statistic);
  CHECK(rp.full_vs_axis.f_significant() == (rp.full_vs_axis.statistic > rp.full_vs_axis.critical));
}

namespace {

/// Readings of an axis truth on a cap about a random pole (field 50,000 nT, 2 % noise) with a
/// fraction `frac` of them spiked by 5,000-20,000 nT in a random direction (bench/refine.cpp's
/// spikes), and the same readings clean.
struct SpikyLog {
  Calibration3d truth;
  Eigen::Matrix<double, 3, Eigen::Dynamic> clean, spiky;
};
SpikyLog spiky_log(Eigen::Index n, double cap, double frac, std::mt19937_64& rng) {
  const double field = 50000.0;
  SpikyLog s;
  s.truth = sim::random_axis_truth<3>(field, 0.9, 1.1, rng);
  s.clean = sim::readings<double, 3>(s.truth, field, 0.02 * field,
                                     sim::cap_directions(n, cap, rng, sim::random_unit_vector(rng)), rng);
  s.spiky = s.clean;
  std::uniform_int_distribution<Eigen::Index> which(0, n - 1);
  std::uniform_real_distribution<double> mag(5000.0, 20000.0);
  for (int q = 0; q < int(frac * double(n)); ++q) s.spiky.col(which(rng)) += mag(rng) * sim::random_unit_vector(rng);
  return s;
}

}  // namespace

TEST_CASE("spikes: the false-alarm rate on clean logs and the refit's error on spiky ones",
          "[auto][spikes][montecarlo]") {
  // The critical counts of the Poisson tail (4 robust scales, level 1e-3), against the
  // distribution's own tail P(X > c) <= 1e-3 < P(X > c - 1) computed here by summing upwards.
  for (std::int64_t n : {100, 300, 1000, 10000, 1000000}) {
    const std::int64_t c = detail::spike_critical(n, 4.0, 1e-3);
    const double lambda = double(n) * std::erfc(4.0 / std::sqrt(2.0));
    double cdf = 0.0, pmf = std::exp(-lambda);
    std::int64_t expect = -1;
    for (std::int64_t k = 0; k < 100000 && expect < 0; ++k) {
      cdf += pmf;
      if (1.0 - cdf <= 1e-3) expect = k;
      pmf *= lambda / double(k + 1);
    }
    INFO("n " << n << " lambda " << lambda);
    CHECK(c == expect);
  }
  CHECK(detail::spike_critical(0, 4.0, 1e-3) == 0);

  AutoOptions<double> opt;
  opt.fit.field_strength = 50000.0;
  AutoOptions<double> off = opt;
  off.spikes.detect = false;
  auto rng = magcal::test::seeded(880, "spikes");
  // Clean Gaussian readings: a false alarm at the 1e-3 level per log (at most a few in 150).
  int false_alarms = 0, tested = 0;
  for (Eigen::Index n : {300, 1000, 3000}) {
    for (int t = 0; t < 50; ++t) {
      const auto s = spiky_log(n, t % 2 ? 180.0 : 90.0, 0.0, rng);
      const auto r = auto_fit<double, 3>(s.clean, opt);
      REQUIRE(r.ok());
      tested += r.spikes.computed;
      false_alarms += r.spikes.found();
      if (!r.spikes.found()) {
        // No refit: the result is the plain fit's, to the bit.
        const auto p = auto_fit<double, 3>(s.clean, off);
        CHECK(p.calibration().hard_iron() == r.calibration().hard_iron());
        CHECK(!p.spikes.computed);
      }
    }
  }
  std::printf("  spike test on clean readings: %d false alarms in %d logs\n", false_alarms, tested);
  CHECK(tested == 150);
  CHECK(false_alarms <= 2);

  // 2 % and 5 % spikes on 90-degree caps and full spheres, N = 1000: found, refitted with
  // Cauchy; the hard iron within 2x (plus a noise floor) of the same fit on the clean readings,
  // where the plain fit is many times off.
  double worst_ratio = 0.0, plain_worst = 0.0;
  for (double frac : {0.02, 0.05}) {
    for (int t = 0; t < 10; ++t) {
      const auto s = spiky_log(1000, t % 2 ? 180.0 : 90.0, frac, rng);
      const auto clean = auto_fit<double, 3>(s.clean, opt);
      const auto r = auto_fit<double, 3>(s.spiky, opt);
      const auto plain = auto_fit<double, 3>(s.spiky, off);
      REQUIRE(clean.ok());
      REQUIRE(r.ok());
      REQUIRE(plain.ok());
      CHECK(r.spikes.found());
      CHECK(r.spikes.refitted);
      CHECK(r.spikes.count > r.spikes.critical);
      r.visit([](const auto& x) {
        CHECK(x.refinement.loss == Loss::Cauchy);
        CHECK(x.refinement.spikes.refitted);
      });
      const double e_clean = (clean.calibration().hard_iron() - s.truth.hard_iron()).norm();
      const double e = (r.calibration().hard_iron() - s.truth.hard_iron()).norm();
      const double e_plain = (plain.calibration().hard_iron() - s.truth.hard_iron()).norm();
      worst_ratio = std::max(worst_ratio, e / (e_clean + 20.0));
      plain_worst = std::max(plain_worst, e_plain / (e_clean + 20.0));
    }
  }
  std::printf("  spikes 2-5 %%: hard-iron error / clean fit's: defaults worst %.2f, plain least squares worst %.2f\n",
              worst_ratio, plain_worst);
  CHECK(worst_ratio < 2.0);
  CHECK(plain_worst > 2.5);  // what the test is for (3.9 with clang)
}

TEST_CASE("spikes: found from the plain fit's residuals, refitted with Cauchy, said so", "[auto][spikes]") {
  AutoOptions<double> opt;
  opt.fit.field_strength = 50000.0;
  auto rng = magcal::test::seeded(881, "spikes");
  {
    const auto clean = spiky_log(1000, 90.0, 0.0, rng);
    const auto r = auto_fit<double, 3>(clean.clean, opt);
    REQUIRE(r.ok());
    CHECK(r.spikes.computed);
    CHECK_FALSE(r.spikes.found());
    const auto s = spiky_log(1000, 90.0, 0.05, rng);
    const auto rs = auto_fit<double, 3>(s.spiky, opt);
    REQUIRE(rs.ok());
    CHECK(rs.spikes.found());
    CHECK(rs.spikes.refitted);
    rs.visit([](const auto& x) { CHECK(x.refinement.loss == Loss::Cauchy); });
    // Within 2x (plus a floor) of the same fit on the readings before the spikes.
    const auto rc = auto_fit<double, 3>(s.clean, opt);
    REQUIRE(rc.ok());
    const double e = (rs.calibration().hard_iron() - s.truth.hard_iron()).norm();
    const double e_clean = (rc.calibration().hard_iron() - s.truth.hard_iron()).norm();
    std::printf("  one 90-degree cap log, 5 %% spikes: hard-iron error %.0f nT, on the clean readings %.0f nT\n", e,
                e_clean);
    CHECK(e < 2.0 * (e_clean + 20.0));
  }
  // One model (model_fit, magcal fit --model axis): the same test on its own residuals.
  const auto s = spiky_log(1000, 180.0, 0.05, rng);
  const auto one = model_fit<model::Axis, double, 3>(s.spiky, opt);
  REQUIRE(one.ok());
  CHECK(one.refinement.spikes.found());
  CHECK(one.refinement.loss == Loss::Cauchy);
  CHECK((one.calibration.hard_iron() - s.truth.hard_iron()).norm() < 300.0);
  // A loss given is used as given: no test.
  AutoOptions<double> given = opt;
  given.refinement.loss = Loss::Cauchy;
  const auto gc = model_fit<model::Axis, double, 3>(s.spiky, given);
  CHECK(!gc.refinement.spikes.computed);
  CHECK(gc.refinement.loss == Loss::Cauchy);
  // Out-of-range spike options are refused by name.
  AutoOptions<double> bad = opt;
  bad.spikes.threshold = 1.0;
  CHECK(std::string(auto_fit<double, 3>(s.spiky, bad).reason()).find("spikes.threshold") != std::string::npos);
  bad = opt;
  bad.spikes.level = 0.0;
  CHECK(std::string(auto_fit<double, 3>(s.spiky, bad).reason()).find("spikes.level") != std::string::npos);
  bad = opt;
  bad.spikes.loss = Loss::None;
  CHECK(auto_fit<double, 3>(s.spiky, bad).status() == Status::InvalidOption);
}

TEST_CASE("auto refuses a significance level outside (0, 0.5] and a bad refinement option", "[auto]") {
  auto rng = magcal::test::seeded(840, "auto options");
  const auto h = sim::readings<double, 3>(Calibration3d(), 1.0, 1e-3, sim::cap_directions(200, 180.0, rng), rng);
  for (double bad : {0.0, -0.01, 0.6, std::nan("")}) {
    AutoOptions<double> a;
    a.alpha = bad;
    const auto r = auto_fit<double, 3>(h, a);
    CHECK(r.status() == Status::InvalidOption);
    CHECK(r.axis.why().code == ReasonCode::AutoInvalidOption);
    CHECK(std::string(r.reason()).find("alpha") != std::string::npos);
    AutoOptions<double> b;
    b.alpha_scales = bad;
    const auto q = auto_fit<double, 3>(h, b);
    CHECK(q.status() == Status::InvalidOption);
    CHECK(std::string(q.reason()).find("alpha_scales") != std::string::npos);
  }
  // A refinement option out of range is refused too (else every candidate would keep its
  // two-step fit silently), each candidate saying so.
  AutoOptions<double> r_bad;
  r_bad.refinement.restart_sigma = -1.0;
  const auto rb = auto_fit<double, 3>(h, r_bad);
  CHECK(rb.status() == Status::InvalidOption);
  CHECK(rb.sphere.status == Status::InvalidOption);
  CHECK(rb.full.status == Status::InvalidOption);
  CHECK(std::string(rb.reason()).find("restart_sigma") != std::string::npos);
  r_bad.refine = false;  // not refined: not checked
  CHECK(auto_fit<double, 3>(h, r_bad).ok());
  AutoOptions<double> edge;
  edge.alpha = 0.5;
  edge.alpha_scales = 1e-6;
  CHECK(auto_fit<double, 3>(h, edge).ok());
}

TEST_CASE("auto refuses what no model can fit, with the axis model's reason", "[auto]") {
  auto rng = magcal::test::seeded(820, "auto on planar data");
  auto u = sim::cap_directions(300, 180.0, rng);
  u.row(2).setZero();
  for (Eigen::Index k = 0; k < u.cols(); ++k) u.col(k).normalize();
  const auto h = sim::readings<double, 3>(Calibration3d(), 1.0, 1e-3, u, rng);
  const auto r = auto_fit<double, 3>(h);
  CHECK_FALSE(r.ok());
  CHECK(r.status() == Status::Degenerate);
  CHECK(r.chosen == Model::AxisAligned);
  CHECK(std::string(r.reason()).find("z axis") != std::string::npos);
  CHECK_FALSE(r.diagnostics.valid);
}

TEST_CASE("diagnostics: coverage cells, sides, weakest direction, predicted sigma", "[diagnostics]") {
  const double field = 50000.0, sigma = 0.005 * field;
  auto rng = magcal::test::seeded(830, "diagnostics");
  const auto truth = sim::random_axis_truth<3>(field, 0.9, 1.1, rng);
  // Full sphere: every cell and side, no warning, and the predicted hard-iron sigma near the
  // bound at the truth (~ sigma sqrt(3 / N)).
  {
    const auto u = sim::cap_directions(3000, 180.0, rng);
    const auto h = sim::readings<double, 3>(truth, field, sigma, u, rng);
    TwoStepOptions<double> opt;
    opt.field_strength = field;
    const auto r = two_step_fit<double, 3>(h, opt);
    REQUIRE(r.ok());
    const auto d = diagnose<model::Axis>(r, h);
    REQUIRE(d.valid);
    CHECK(d.cells_visited == d.cells_total);
    CHECK(d.sides_visited == 6);
    CHECK(d.warnings == 0u);
    CHECK(std::abs(d.noise_sigma / sigma - 1.0) < 0.1);
    REQUIRE(d.bound_ok);
    const auto at_truth = crlb(truth, field, sigma, u);
    for (int i = 0; i < 3; ++i)
      CHECK(std::abs(d.hard_iron_sigma(i) / at_truth.hard_iron_sd()(i) - 1.0) < 0.2);
    CHECK(std::abs(d.unit_ratio - 1.0) < 0.2);
  }
  // A 30-degree cap about +z: the top band of cells only (12 of 72), one face of the cube, and
  // the hard iron least determined along z, where it trades against the z scale factor (the
  // field never points towards -z); rotating about x or y swings the field towards it.
  {
    const auto u = sim::cap_directions(3000, 30.0, rng);
    const auto h = sim::readings<double, 3>(truth, field, sigma, u, rng);
    TwoStepOptions<double> opt;
    opt.field_strength = field;
    const auto r = two_step_fit<double, 3>(h, opt);
    REQUIRE(r.ok());
    const auto d = diagnose<model::Axis>(r, h);
    REQUIRE(d.bound_ok);
    CHECK(d.sides_visited == 1);
    CHECK(d.sides_mask == 1u << 4);  // +z
    CHECK(d.has(Warning::SidesMissing));
    CHECK(d.has(Warning::LowCoverage));
    CHECK(d.cells_visited == 12);
    CHECK(d.weakest_axis == 2);
    CHECK(std::abs(d.weakest_direction(2)) > 0.9);
    CHECK(d.rotate_about_axis != 2);
    CHECK(d.weakest_sigma > 5 * d.hard_iron_sigma.head<2>().maxCoeff());
    CHECK(d.information_condition > 100.0);
  }
  // Readings in uT against a field given in nT: a unit mismatch, with the ratio.
  {
    const auto u = sim::cap_directions(1000, 180.0, rng);
    const auto h = sim::readings<double, 3>(truth, 44.0, 0.2, u, rng);
    TwoStepOptions<double> opt;
    opt.field_strength = 49822.0;
    const auto r = two_step_fit<double, 3>(h, opt);
    REQUIRE(r.ok());
    const auto d = diagnose<model::Axis>(r, h);
    CHECK(d.has(Warning::UnitMismatch));
    CHECK(d.has(Warning::DiagonalOutOfRange));
    CHECK(std::abs(d.radius / 44.0 - 1.0) < 0.15);
    CHECK(std::abs(d.unit_ratio * 49822.0 / 44.0 - 1.0) < 0.15);
  }
}

// ---- Acceptance gates (quality.hpp): every gate fires on a case made for it, and clean data
// (full sphere, 90-degree caps) pass every gate.

namespace {

/// |a - b| <= rel |b| (Catch's Approx is spelt differently in v2 and v3).
bool near(double a, double b, double rel) { return std::abs(a - b) <= rel * std::abs(b); }

/// The field directions of a yaw-only swing (two turns) at `dip_deg`, with roll and pitch
/// wobbling sinusoidally by `wobble_deg` (amplitude) at two unrelated frequencies.
Eigen::Matrix3Xd yaw_swing(Eigen::Index n, double dip_deg, double wobble_deg) {
  const double dip = deg_to_rad(dip_deg), w = deg_to_rad(wobble_deg);
  const Eigen::Vector3d earth(std::cos(dip), 0.0, std::sin(dip));
  Eigen::Matrix3Xd d(3, n);
  for (Eigen::Index k = 0; k < n; ++k) {
    const double t = double(k) / double(n);
    const double yaw = 4.0 * pi<double> * t;
    const double roll = w * std::sin(2.0 * pi<double> * 7.3 * t);
    const double pitch = w * std::sin(2.0 * pi<double> * 11.9 * t + 1.0);
    const Eigen::Matrix3d r = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                                  .toRotationMatrix();
    d.col(k) = r.transpose() * earth;
  }
  return d;
}

/// Prints every failed gate of `q` (so a failure names what fired).
template <typename Scalar>
void print_quality(const char* what, const Quality<Scalar>& q) {
  std::printf("  %s: %s", what, to_string(q.verdict));
  for (const auto& g : q.gates)
    if (!g.pass)
      std::printf("; %s %s %.4g [%.4g, %.4g]", g.name(), g.hard ? "hard" : "soft", double(g.value),
                  double(g.lower), double(g.upper));
  std::printf("\n");
}

/// The failed gates of `q` as a bit mask (bit i: Gate i).
template <typename Scalar>
unsigned failed_mask(const Quality<Scalar>& q) {
  unsigned m = 0;
  for (int i = 0; i < kGateCount; ++i)
    if (!q.gates[std::size_t(i)].pass) m |= 1u << i;
  return m;
}

unsigned bit(Gate g) { return 1u << static_cast<int>(g); }

AutoFitResult<double, 3> auto_fit_of(const Eigen::Matrix3Xd& h, std::optional<double> field = {},
                                     std::optional<double> mg_per_unit = {}) {
  AutoOptions<double> opt;
  opt.fit.field_strength = field;
  opt.quality.milligauss_per_unit = mg_per_unit;
  return auto_fit<double, 3>(h, opt);
}

}  // namespace

TEST_CASE("quality: clean full-sphere and 90-degree-cap logs pass every gate", "[quality]") {
  // Axis and soft-iron truths of the benchmark's grid (hard iron up to the field), caps about
  // random poles, 0.5 % and 2 % noise, N = 300; field given (unit unknown) and estimated (nT).
  const double field = 50000.0;
  auto rng = magcal::test::seeded(850, "quality: clean logs");
  int trials = 0, accepted = 0;
  for (double cap : {180.0, 90.0})
    for (double noise : {0.005, 0.02})
      for (int t = 0; t < 10; ++t) {
        const Calibration3d truth = t % 2 ? magcal::test::grid::soft_truth<3>(field, rng)
                                          : magcal::test::grid::axis_truth<3>(field, rng);
        const auto h = sim::readings<double, 3>(
            truth, field, noise * field, magcal::test::grid::cap_about_random_pole(300, cap, rng), rng);
        const bool estimated = t % 3 == 0;
        const auto r = estimated ? auto_fit_of(h, {}, 0.01) : auto_fit_of(h, field);
        REQUIRE(r.ok());
        ++trials;
        if (r.quality.accepted()) {
          ++accepted;
        } else {
          INFO("cap " << cap << " noise " << noise << " trial " << t);
          print_quality("false alarm", r.quality);
        }
        CHECK(r.quality.accepted());
        CHECK(r.quality[Gate::SingleAxis].evaluated);
        CHECK(r.quality[Gate::FieldRange].evaluated == estimated);
      }
  std::printf("  clean logs: %d of %d accepted\n", accepted, trials);
}

TEST_CASE("quality: a yaw-only swing fails single_axis whatever the tilt wobble", "[quality]") {
  // Flat yaw is refused by the fit itself (Degenerate); with 3-10 degrees of wobble the fit is
  // Ok and its hard iron is 5 to 180 % of the field off: the gate must fire.
  const double field = 50000.0;
  auto rng = magcal::test::seeded(851, "quality: yaw-only swings");
  for (double wobble : {3.0, 5.0, 10.0}) {
    const Calibration3d truth = magcal::test::grid::axis_truth<3>(0.3 * field, rng);
    const auto h = sim::readings<double, 3>(truth, field, 0.005 * field, yaw_swing(600, 60.0, wobble), rng);
    const auto r = auto_fit_of(h);
    INFO("wobble " << wobble << " deg");
    REQUIRE(r.ok());
    print_quality("yaw swing", r.quality);
    CHECK(r.quality.verdict == Verdict::Reject);
    CHECK(r.quality.failed(Gate::SingleAxis));
    CHECK(r.quality[Gate::SingleAxis].hard);
    CHECK(r.quality[Gate::SingleAxis].value < 8.0);
  }
  // Exactly flat: the fit's own refusal, which the `fit` gate carries.
  const Calibration3d truth = magcal::test::grid::axis_truth<3>(0.3 * field, rng);
  const auto flat = auto_fit_of(sim::readings<double, 3>(truth, field, 0.005 * field, yaw_swing(600, 60.0, 0.0), rng));
  CHECK(flat.status() == Status::Degenerate);
  CHECK(flat.quality.verdict == Verdict::Reject);
  CHECK(failed_mask(flat.quality) == bit(Gate::Fit));
}

TEST_CASE("quality: 4 and 6 samples, a normalised log, a non-converged refinement", "[quality]") {
  const double field = 50000.0;
  auto rng = magcal::test::seeded(852, "quality: tiny, normalised, not converged");
  const Calibration3d truth = magcal::test::grid::axis_truth<3>(0.3 * field, rng);
  // 4 samples: refused by the fit itself (3-D needs 2 Dim = 6), which the `fit` gate carries.
  const auto h4 = sim::readings<double, 3>(truth, field, 0.005 * field, sim::cap_directions(4, 180.0, rng), rng);
  const auto r4 = auto_fit_of(h4, field);
  CHECK(r4.status() == Status::TooFewSamples);
  CHECK(failed_mask(r4.quality) == bit(Gate::Fit));
  CHECK(r4.quality.verdict == Verdict::Reject);
  // 6 samples: auto takes the sphere, determined (2 degrees of freedom) but 1.5 samples per
  // parameter; the axis model on them is exactly determined (6 parameters): not a calibration.
  const auto h6 = sim::readings<double, 3>(truth, field, 0.005 * field, sim::cap_directions(6, 180.0, rng), rng);
  const auto r6 = auto_fit_of(h6);
  REQUIRE(r6.ok());
  print_quality("6 samples", r6.quality);
  CHECK(!r6.quality.failed(Gate::Determined));
  CHECK(r6.quality.failed(Gate::SamplesPerParameter));
  CHECK(near(r6.quality[Gate::SamplesPerParameter].value, 1.5, 1e-12));
  CHECK(r6.quality.verdict == Verdict::Reject);
  const auto a6 = model_fit<model::Axis, double, 3>(h6, AutoOptions<double>{});
  REQUIRE(a6.ok());
  const auto q6 = assess(a6, diagnose<model::Axis>(a6, h6), h6);
  print_quality("6 samples, axis model", q6);
  CHECK(q6.failed(Gate::Determined));
  CHECK(q6[Gate::Determined].value == 0.0);
  CHECK(q6.verdict == Verdict::Reject);

  // A driver that normalises every reading to 1e-4 (tesla): the fit is "perfect" and means nothing.
  Eigen::Matrix3Xd unit_h = sim::cap_directions(500, 180.0, rng) * 1e-4;
  const auto rn = auto_fit_of(unit_h);
  REQUIRE(rn.ok());
  print_quality("normalised", rn.quality);
  CHECK(rn.quality.failed(Gate::MagnitudeSpread));
  CHECK(rn.quality[Gate::MagnitudeSpread].value < 1e-12);
  CHECK(rn.quality.verdict == Verdict::Reject);

  // The refinement at its iteration limit: model_fit keeps it as Ok, the gate says so (soft).
  const auto hc = sim::readings<double, 3>(truth, field, 0.005 * field, sim::cap_directions(300, 180.0, rng), rng);
  AutoOptions<double> opt;
  opt.fit.field_strength = field;
  opt.refinement.max_iterations = 1;  // and no tolerance that the first step could meet
  opt.refinement.cost_tolerance = opt.refinement.step_tolerance = opt.refinement.gradient_tolerance = 0.0;
  const auto rc = auto_fit<double, 3>(hc, opt);
  REQUIRE(rc.ok());
  print_quality("1 iteration", rc.quality);
  CHECK(rc.visit([](const auto& x) { return x.refinement.termination; }) == Termination::MaxIterations);
  CHECK(failed_mask(rc.quality) == bit(Gate::Converged));
  CHECK(rc.quality.verdict == Verdict::Warn);
}

TEST_CASE("quality: the gates on W, the field, the hard iron and its sigma", "[quality]") {
  const double field = 52000.0;  // nT
  auto rng = magcal::test::seeded(853, "quality: W, field, hard iron");
  const Eigen::Vector3d b(3000.0, -2000.0, 1500.0);
  auto log = [&](const Eigen::Matrix3d& w, const Eigen::Vector3d& hard_iron, double cap, double noise) {
    return sim::readings<double, 3>(Calibration3d(hard_iron, w, Model::Full), field, noise * field,
                                    magcal::test::grid::cap_about_random_pole(400, cap, rng), rng);
  };
  auto model = [](const Eigen::Matrix3Xd& h, std::optional<double> f, std::optional<double> mg) {
    AutoOptions<double> opt;
    opt.fit.field_strength = f;
    opt.fit.min_coverage = 0.01;  // the raw spread ratio of W's 0.05 case is 0.05
    // Maximum likelihood: fits made to fail the gates (the physical prior would pull the 20- and
    // 45-degree caps' W and hard iron back; test_refine checks the prior).
    opt.refinement.prior.enabled = false;
    const auto r = model_fit<model::Full, double, 3>(h, opt);
    QualityOptions<double> qo;
    qo.milligauss_per_unit = mg;
    return std::make_pair(r, assess(r, diagnose<model::Full>(r, h), h, qo));
  };

  // A full-model W with an eigenvalue of 0.05 along (1, 1, 1): its diagonal (0.68) and
  // off-diagonal (0.32) pass ArduPilot's checks; the eigenvalue gate does not.
  const Eigen::Vector3d axis = Eigen::Vector3d::Ones().normalized();
  const Eigen::Matrix3d w05 = Eigen::Matrix3d::Identity() - 0.95 * axis * axis.transpose();
  const auto [r05, q05] = model(log(w05, b, 180.0, 0.005), field, {});
  REQUIRE(r05.ok());
  print_quality("W eigenvalue 0.05", q05);
  CHECK(!q05.failed(Gate::CorrectionDiagonal));
  CHECK(!q05.failed(Gate::CorrectionOffDiagonal));
  CHECK(q05.failed(Gate::CorrectionEigenvalues));
  CHECK(near(q05[Gate::CorrectionEigenvalues].value, 0.05, 0.02));
  CHECK(q05.verdict == Verdict::Reject);

  // A sensor whose gain is 37x too low (a PX4 log fitted with the field estimated: 1,408 nT for
  // an IGRF field of 52,000): estimated, the field is outside ArduPilot's 150-950 mGauss; given,
  // the correction's entries of 37 are.
  const Eigen::Matrix3d w37 = Eigen::Matrix3d::Identity() * (52000.0 / 1408.0);
  const auto h37 = sim::readings<double, 3>(Calibration3d(b / 37.0, w37, Model::Full), field, 0.005 * 1408.0,
                                            sim::cap_directions(400, 180.0, rng), rng);
  const auto [re, qe] = model(h37, {}, 0.01);
  REQUIRE(re.ok());
  CHECK(near(re.field_strength, 1408.0, 0.01));
  print_quality("field estimated 1408 nT", qe);
  CHECK(qe.failed(Gate::FieldRange));
  CHECK(near(qe[Gate::FieldRange].value, 14.08, 0.01));  // mGauss
  CHECK(qe.verdict == Verdict::Reject);
  const auto [rg, qg] = model(h37, field, 0.01);
  REQUIRE(rg.ok());
  print_quality("field given 52000 nT", qg);
  CHECK(qg.failed(Gate::FieldRange));
  CHECK(qg.failed(Gate::CorrectionDiagonal));
  CHECK(qg.failed(Gate::CorrectionEigenvalues));
  CHECK(near(qg[Gate::CorrectionDiagonal].value, 52000.0 / 1408.0, 0.01));
  // The same data with the unit unknown: the radius range is not evaluated.
  const auto [ru, qu] = model(h37, {}, {});
  CHECK(!qu[Gate::FieldRange].evaluated);

  // Off-diagonal 1.1 (eigenvalues 0.9, 1, 3.1): ArduPilot's off-diagonal check and the soft scale.
  Eigen::Matrix3d woff = Eigen::Matrix3d::Identity() * 2.0;
  woff(2, 2) = 1.0;
  woff(0, 1) = woff(1, 0) = 1.1;
  const auto [ro, qo] = model(log(woff, b, 180.0, 0.005), field, {});
  REQUIRE(ro.ok());
  print_quality("off-diagonal 1.1", qo);
  CHECK(failed_mask(qo) == (bit(Gate::CorrectionOffDiagonal) | bit(Gate::ScaleFactor)));
  // A scale of 1.8 on one axis: the soft gate alone, a Warn.
  Eigen::Matrix3d w18 = Eigen::Matrix3d::Identity();
  w18(0, 0) = 1.8;
  const auto [rs, qs] = model(log(w18, b, 180.0, 0.005), field, {});
  print_quality("scale 1.8", qs);
  CHECK(failed_mask(qs) == bit(Gate::ScaleFactor));
  CHECK(qs.verdict == Verdict::Warn);

  // Hard iron 3x the field: beyond ArduPilot's earlier 1000 mGauss (2 R) but within
  // COMPASS_OFFS_MAX (3.6 R): a Warn; 4x the field: a Reject.
  const Eigen::Vector3d b3(3.0 * field, 0.2 * field, -0.1 * field);
  const auto [r3, q3] = model(log(Eigen::Matrix3d::Identity(), b3, 180.0, 0.005), field, {});
  REQUIRE(r3.ok());
  print_quality("hard iron 3 R", q3);
  CHECK(failed_mask(q3) == bit(Gate::HardIron));
  CHECK(near(q3[Gate::HardIron].value, 3.0, 0.01));
  CHECK(q3.verdict == Verdict::Warn);
  const auto [r4, q4] = model(log(Eigen::Matrix3d::Identity(), 4.0 / 3.0 * b3, 180.0, 0.005), field, 0.01);
  print_quality("hard iron 4 R (nT)", q4);
  CHECK(q4.failed(Gate::HardIronMax));
  CHECK(near(q4[Gate::HardIronMax].value, 2080.0, 0.01));  // mGauss
  CHECK(q4.verdict == Verdict::Reject);

  // The residual: 5 % noise against ArduPilot's 16 mGauss at 520 mGauss (3.1 %).
  const auto [rn, qn] = model(log(Eigen::Matrix3d::Identity(), b, 180.0, 0.05), field, 0.01);
  print_quality("noise 5 %", qn);
  CHECK(qn.failed(Gate::Residual));
  CHECK(qn[Gate::Residual].value > 16.0);

  // The hard-iron sigma: a full model on a 45-degree cap at 2 % noise (the issue's case)
  // determines the hard iron to tens of percent of the field: both sigma gates fire, and only
  // they (its W is sane). On a 20-degree cap the full model's W is absurd, which those gates fire on.
  const auto [r45, q45] = model(log(Eigen::Matrix3d::Identity(), b, 45.0, 0.02), field, {});
  REQUIRE(r45.ok());
  print_quality("full model, 45-degree cap", q45);
  CHECK(failed_mask(q45) == (bit(Gate::HardIronSigma) | bit(Gate::HardIronSigmaMax)));
  CHECK(q45[Gate::HardIronSigma].value > 0.1);
  CHECK(q45.verdict == Verdict::Reject);
  const auto [r20, q20] = model(log(Eigen::Matrix3d::Identity(), b, 20.0, 0.02), field, {});
  REQUIRE(r20.ok());
  print_quality("full model, 20-degree cap", q20);
  CHECK(q20.failed(Gate::CorrectionEigenvalues));
  CHECK(q20.verdict == Verdict::Reject);
}

TEST_CASE("quality: 2-D and float", "[quality]") {
  // A level pair over a full circle passes; normalised, it fails magnitude_spread. The 3-D
  // gates (single_axis, field_range) are not evaluated in 2-D.
  const float field = 20000.0f;
  auto rng = magcal::test::seeded(854, "quality: 2-D float");
  const auto truth = magcal::test::grid::axis_truth<2>(0.3 * double(field), rng);
  const auto dirs = sim::arc_directions(300, 360.0, rng);
  const auto h = sim::readings<float, 2>(truth, double(field), 0.005 * double(field), dirs, rng);
  TwoStepOptions<float> fo;
  fo.field_strength = field;
  const auto start = TwoStep<float, 2, model::Axis>().fit(h, fo);
  REQUIRE(start.ok());
  const auto r = refine<model::Axis>(h, start, RefineOptions<float>{});
  REQUIRE(r.ok());
  const auto q = assess(r, Diagnostics<float, 2>{}, h);
  print_quality("2-D float circle", q);
  CHECK(q.accepted());
  CHECK(!q[Gate::SingleAxis].evaluated);
  CHECK(!q[Gate::FieldRange].evaluated);
  const Eigen::Matrix2Xf flat = dirs.cast<float>() * 0.5f;
  const auto rf = TwoStep<float, 2, model::Axis>().fit(flat, TwoStepOptions<float>{});
  REQUIRE(rf.ok());
  const auto qf = assess(rf, Diagnostics<float, 2>{}, flat);
  print_quality("2-D float normalised", qf);
  CHECK(qf.failed(Gate::MagnitudeSpread));
  CHECK(qf.verdict == Verdict::Reject);
}

TEST_CASE("trust: the benchmark's targets on a small seeded grid", "[auto][trust][montecarlo]") {
  // The cells of bench/trust.hpp (magcal_bench --only trust), a few trials each: the targets the
  // benchmark prints PASS/MISS for, on the cells where its grid passes them (docs/results/trust.md:
  // full spheres and 90- and 60-degree caps, clean or spiked; the cap of 45 degrees clean).
  // Spikes on caps of 45 degrees and less miss some of them there and are not claimed.
  namespace tr = magcal::bench::trust;
  const int trials = 8;
  int beyond = 0, ok = 0;
  auto run = [&](const tr::Cell& c, std::uint64_t seed) {
    const tr::Tally t = tr::run_cell(c, trials, seed);
    std::printf("  cap %.0f N %d noise %.1f %% %s spikes %.0f %%: Ok %d/%d (common %d), defaults %.3f mG, "
                "/best %.2f, MAP/ML %.3f, /clean %.3f, /plain %.3f, > 5 sigma %d, accepted > 10 %% F %d\n",
                c.cap_deg, c.samples, 100 * c.noise, c.soft ? "soft" : "axis", 100 * c.spikes, t.ok, t.trials,
                t.common, 1e3 * t.rmse(tr::kDefaults), t.rmse(tr::kDefaults) / t.best_reference(),
                t.rmse(t.true_map(c.soft)) / t.rmse(t.true_ml(c.soft)),
                t.rmse(tr::kDefaults) / t.rmse(tr::kClean), t.rmse(tr::kDefaults) / t.rmse(tr::kPlain),
                t.beyond_5_sigma, t.beyond_10_percent);
    CHECK(t.ok == t.trials);
    CHECK(t.common == t.trials);
    CHECK(t.beyond_10_percent == 0);
    beyond += t.beyond_5_sigma;
    ok += t.ok;
    return t;
  };
  // Determined cells: the defaults as good as the better fixed model, MAP costs nothing against
  // ML, and without spikes the spike test changes nothing.
  for (const tr::Cell& c : {tr::Cell{90, 1000, 0.005, true, 0.0, false}, tr::Cell{180, 300, 0.02, false, 0.0, false}}) {
    const auto t = run(c, 9301 + std::uint64_t(c.cap_deg));
    CHECK(t.rmse(tr::kDefaults) <= 1.3 * t.best_reference());
    CHECK(t.rmse(t.true_map(c.soft)) <= 1.05 * t.rmse(t.true_ml(c.soft)));
    CHECK(t.rmse(tr::kDefaults) <= 1.05 * t.rmse(tr::kPlain));
  }
  // Spikes on a full sphere, a 90- and a 60-degree cap: within 2x of the same defaults on the
  // readings before the spikes (with Huber's refit and the evidence's variance from its cost
  // the grid's spiked 60-degree caps had 5.5 % of trials beyond 5 sigma, up to 5x the clean).
  for (const tr::Cell& c : {tr::Cell{180, 300, 0.02, false, 0.05, false}, tr::Cell{90, 1000, 0.02, false, 0.02, false},
                            tr::Cell{60, 1000, 0.02, false, 0.05, false}}) {
    const auto t = run(c, 9401 + std::uint64_t(c.cap_deg));
    CHECK(t.rmse(tr::kDefaults) <= 1.3 * t.best_reference());
    CHECK(t.rmse(tr::kDefaults) <= 2.0 * t.rmse(tr::kClean));
    CHECK(t.spikes_found == t.trials);
  }
  // A narrow clean cap, where the full model is undetermined: no accepted result far off, and
  // the sigma still holds.
  run({45, 1000, 0.02, false, 0.0, false}, 9501);
  CHECK(beyond == 0);
  CHECK(ok == 6 * trials);
  // A soft truth on a 45-degree cap, 0.5 %, N = 1000: in trial 20 of this seed the axis
  // candidate's refinement failed and its two-step fit (hard iron 137 G, 275 F off) was Ok
  // without evidence, which sent the choice to the F tests, which took it. Now the candidates
  // with evidence decide (the full model, 0.009 G off).
  const tr::Tally w = tr::run_cell({45, 1000, 0.005, true, 0.0, false}, 21, 29490401);
  std::printf("  soft truth, 45-degree cap, 21 trials: defaults %.3f mG RMS\n", 1e3 * w.rmse(tr::kDefaults));
  CHECK(w.common == 21);
  CHECK(w.rmse(tr::kDefaults) < 0.1 * magcal::bench::grid::kField);
  CHECK(w.pick[1] == 0);
  // A soft truth on a 45-degree cap, 2 %, N = 300, 2 % spikes: in trial 69 of this seed the axis
  // candidate's start had scale factors outside [0.2, 5], so it was refined without the prior
  // and had no evidence, which again sent the choice to the F tests, which took it (hard iron
  // 17.8 G, 35 F off; sigma 213 G). Now a candidate without evidence takes no part. (Trials 33
  // and 85 stay 0.62 F off: the full model bends to the spikes, which moved readings off the
  // cap, so the spike test does not fire; the gates reject both.)
  const tr::Tally v = tr::run_cell({45, 300, 0.02, true, 0.02, false}, 70, 29488401);
  std::printf("  soft truth, 45-degree cap, 2 %% spikes, 70 trials: defaults %.3f mG RMS over %d, %d accepted "
              "beyond 10 %% F\n", 1e3 * v.rmse(tr::kDefaults), v.common, v.beyond_10_percent);
  CHECK(v.ok == v.trials);
  CHECK(v.beyond_10_percent == 0);
  CHECK(v.rmse(tr::kDefaults) < 0.2 * magcal::bench::grid::kField);
  // The blocked cell: a 45-degree cap about a sensor axis, 2 %, N = 300. The axis model's MAP fit
  // within 1.1x the posterior bound at the truth, where its ML fit is far above the CRLB.
  const tr::Tally e = tr::run_cell({45, 300, 0.02, false, 0.0, true}, 40, 9601);
  const double map_bayes = e.rmse(tr::kAxisMap) / e.bayes_rms();
  const double ml_crlb = e.rmse(tr::kAxisMl) / e.crlb_rms();
  std::printf("  blocked cell: axis MAP %.2fx the posterior bound, axis ML %.2fx the CRLB (%d trials)\n", map_bayes,
              ml_crlb, e.common);
  CHECK(e.common >= 38);
  CHECK(map_bayes <= 1.1);
  CHECK(ml_crlb > 1.5);  // what the prior is for
}
