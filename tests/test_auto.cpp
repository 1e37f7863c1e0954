// Automatic model choice (auto_fit.hpp) on cases built for each model, and the diagnostics
// (diagnostics.hpp) against what the constructed motion must give.
#include "catch.hpp"
#include "test_support.hpp"

#include <magcal/fit/auto_fit.hpp>

#include <cmath>
#include <string>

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
  CHECK(t.significant() == (t.statistic > t.critical || (t.statistic > t.base_critical && t.shift > t.shift_critical)));
  // Unweighted: the plain F test at alpha.
  opt.weigh_inflation = false;
  const auto rp = auto_fit<double, 3>(hc, opt);
  CHECK(rp.full_vs_axis.level == 0.01);
  CHECK(rp.full_vs_axis.critical == rp.full_vs_axis.base_critical);
  CHECK_FALSE(rp.full_vs_axis.shift_computed);
  CHECK(rp.full_vs_axis.statistic == rc.full_vs_axis.statistic);
  CHECK(rp.full_vs_axis.significant() == (rp.full_vs_axis.statistic > rp.full_vs_axis.critical));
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
