// The one Levenberg-Marquardt solver (detail/lm.hpp) on small problems with a known minimum:
// a circle fit (centre and radius; exact data and data with a deterministic perturbation) and
// Rosenbrock's valley, under both damping rules; each stop test fires when it alone is on; a
// trial the problem refuses is never taken; and the equilibrated inverse.
#include "catch.hpp"

#include <magcal/detail/lm.hpp>

#include <Eigen/Core>

#include <cmath>

using namespace magcal;
using detail::Damping;
using detail::LmOptions;
using detail::StepTest;

namespace {

using V3 = Eigen::Vector3d;
using M3 = Eigen::Matrix3d;

/// r_k = |p_k - c| - R over points p_k; x = (c_x, c_y, R).
struct Circle {
  using State = V3;
  struct Eval {
    bool valid = false;
    double cost = 0;
    M3 h = M3::Zero();
    V3 g = V3::Zero();
  };
  Eigen::Matrix<double, 2, 40> p;
  double max_radius = 1e300;  // accept() refuses a larger radius

  explicit Circle(double perturbation) {
    for (int k = 0; k < p.cols(); ++k) {
      const double t = 2 * 3.141592653589793 * k / double(p.cols());
      const double r = 2.0 + perturbation * std::sin(7.0 * t + 0.3);  // zero mean over the turn
      p.col(k) << 1.0 + r * std::cos(t), -0.5 + r * std::sin(t);
    }
  }
  Eval evaluate(const State& x) const {
    Eval e;
    for (int k = 0; k < p.cols(); ++k) {
      const Eigen::Vector2d d = p.col(k) - x.head<2>();
      const double n = d.norm();
      const double r = n - x(2);
      const V3 j(-d(0) / n, -d(1) / n, -1.0);
      e.cost += r * r;
      e.h += j * j.transpose();
      e.g += r * j;
    }
    e.valid = std::isfinite(e.cost);
    return e;
  }
  static State plus(const State& x, const V3& d) { return x + d; }
  bool accept(State& x, const Eval&, const Eval&) const { return x(2) <= max_radius; }
};

/// Rosenbrock: r = (10 (y - x^2), 1 - x), minimum 0 at (1, 1).
struct Rosenbrock {
  using State = Eigen::Vector2d;
  struct Eval {
    bool valid = false;
    double cost = 0;
    Eigen::Matrix2d h = Eigen::Matrix2d::Zero();
    Eigen::Vector2d g = Eigen::Vector2d::Zero();
  };
  Eval evaluate(const State& x) const {
    Eval e;
    const Eigen::Vector2d r(10 * (x(1) - x(0) * x(0)), 1 - x(0));
    Eigen::Matrix2d j;
    j << -20 * x(0), 10, -1, 0;
    e.cost = r.squaredNorm();
    e.h = j.transpose() * j;
    e.g = j.transpose() * r;
    e.valid = true;
    return e;
  }
  static State plus(const State& x, const Eigen::Vector2d& d) { return x + d; }
  static bool accept(State&, const Eval&, const Eval&) { return true; }
};

LmOptions<double> all_off(Damping damping, int iterations = 200) {
  LmOptions<double> o;  // every tolerance negative: off
  o.max_iterations = iterations;
  o.damping = damping;
  return o;
}

}  // namespace

TEST_CASE("lm: the circle's exact minimum, both damping rules", "[lm]") {
  for (Damping rule : {Damping::Nielsen, Damping::Tenfold}) {
    const Circle c(0.0);
    V3 x(0.0, 0.0, 1.0);
    auto ev = c.evaluate(x);
    const double start = ev.cost;
    const auto s = detail::lm_minimise<3>(c, x, ev, all_off(rule), 37.0);
    // Without a tolerance it runs until no damped step lowers the cost.
    CHECK(s.termination == Termination::NoDescent);
    CHECK(s.iterations > 0);
    CHECK(s.initial_cost == start);
    CHECK(s.final_cost == ev.cost);
    CHECK(ev.cost < 1e-25);
    CHECK(std::abs(x(0) - 1.0) < 1e-12);
    CHECK(std::abs(x(1) + 0.5) < 1e-12);
    CHECK(std::abs(x(2) - 2.0) < 1e-12);
  }
}

TEST_CASE("lm: Rosenbrock's valley, both damping rules", "[lm]") {
  for (Damping rule : {Damping::Nielsen, Damping::Tenfold}) {
    const Rosenbrock r;
    Eigen::Vector2d x(-1.2, 1.0);
    auto ev = r.evaluate(x);
    const auto s = detail::lm_minimise<2>(r, x, ev, all_off(rule), 1.0);
    CHECK(s.termination == Termination::NoDescent);
    CHECK(s.iterations > 5);  // the valley takes several steps
    CHECK(std::abs(x(0) - 1.0) < 1e-8);
    CHECK(std::abs(x(1) - 1.0) < 1e-8);
  }
}

TEST_CASE("lm: each stop test fires alone", "[lm]") {
  const Circle c(0.05);  // a perturbed circle: the minimum's cost is positive
  const V3 start(0.3, 0.2, 1.0);
  const double dof = 37.0;
  // The reference minimum: no tolerance, until no step lowers the cost.
  V3 best = start;
  auto eb = c.evaluate(best);
  detail::lm_minimise<3>(c, best, eb, all_off(Damping::Nielsen), dof);
  REQUIRE(eb.cost > 0.0);
  // At it the residuals are orthogonal to the Jacobian's columns, to working precision: the
  // scaled gradient max_p |g_p| / sqrt(h_pp cost) (1 for a residual along a column) is at the
  // rounding floor, which depends on the processor's contraction of products into FMA (x86-64
  // without FMA about 3e-15, aarch64 about 2e-11); the start's is of order 1.
  const double scaled_gradient =
      (eb.g.cwiseAbs().array() / (eb.h.diagonal().array() * eb.cost).sqrt()).maxCoeff();
  CAPTURE(scaled_gradient);
  CHECK(scaled_gradient < 1e-9);
  const auto e0 = c.evaluate(start);
  CHECK((e0.g.cwiseAbs().array() / (e0.h.diagonal().array() * e0.cost).sqrt()).maxCoeff() > 0.1);

  auto run = [&](const LmOptions<double>& o, V3& x) {
    x = start;
    auto ev = c.evaluate(x);
    return detail::lm_minimise<3>(c, x, ev, o, dof);
  };
  V3 x;
  for (Damping rule : {Damping::Nielsen, Damping::Tenfold}) {
    CAPTURE(int(rule));
    {
      auto o = all_off(rule);
      o.gradient_tolerance = 1e-6;
      const auto s = run(o, x);
      CHECK(s.termination == Termination::GradientTolerance);
      CHECK((x - best).norm() < 1e-6);
    }
    {
      auto o = all_off(rule);
      o.cost_tolerance = 1e-9;
      const auto s = run(o, x);
      CHECK(s.termination == Termination::CostTolerance);
      CHECK((x - best).norm() < 1e-4);
    }
    {
      auto o = all_off(rule);
      o.step_tolerance = 1e-3;
      o.step_test = StepTest::Proposed;
      const auto proposed = run(o, x);
      CHECK(proposed.termination == Termination::StepTolerance);
      CHECK((x - best).norm() < 1e-4);
      o.step_test = StepTest::Taken;
      const auto taken = run(o, x);
      CHECK(taken.termination == Termination::StepTolerance);
      CHECK((x - best).norm() < 1e-4);
      // The proposed step is tested before it is taken, the taken one after: one step more.
      CHECK(taken.iterations == proposed.iterations + 1);
    }
    {
      auto o = all_off(rule, 1);
      const auto s = run(o, x);
      CHECK(s.termination == Termination::MaxIterations);
      CHECK(s.iterations == 1);
      CHECK(s.final_cost < s.initial_cost);
    }
  }
}

TEST_CASE("lm: a trial the problem refuses is never taken", "[lm]") {
  Circle c(0.0);
  c.max_radius = 1.0;  // the start's radius: every step that grows it is refused
  V3 x(0.0, 0.0, 1.0);
  auto ev = c.evaluate(x);
  const auto s = detail::lm_minimise<3>(c, x, ev, all_off(Damping::Nielsen), 37.0);
  CHECK(x(2) <= 1.0);
  CHECK(s.final_cost <= s.initial_cost);
  c.max_radius = -1.0;  // every trial refused: the start is returned unchanged
  V3 y(0.0, 0.0, 1.0);
  auto ey = c.evaluate(y);
  const auto t = detail::lm_minimise<3>(c, y, ey, all_off(Damping::Tenfold), 37.0);
  CHECK(t.termination == Termination::NoDescent);
  CHECK(t.iterations == 0);
  CHECK(y == V3(0.0, 0.0, 1.0));
  CHECK(t.final_cost == t.initial_cost);
}

TEST_CASE("lm: the equilibrated inverse", "[lm]") {
  M3 a;
  a << 4e6, 3e2, 1.0, 3e2, 5e-2, 1e-4, 1.0, 1e-4, 7.0;  // badly scaled, positive definite
  const auto inv = detail::equilibrated_inverse<double, 3>(a);
  REQUIRE(inv.factored);
  CHECK(inv.positive);
  CHECK(inv.pivot_ratio > 0.0);
  CHECK(inv.pivot_ratio <= 1.0);
  CHECK((inv.inverse * a - M3::Identity()).cwiseAbs().maxCoeff() < 1e-9);
  M3 z = a;
  z(1, 1) = 0.0;  // a zero diagonal entry: not factored
  const auto none = detail::equilibrated_inverse<double, 3>(z);
  CHECK(!none.factored);
  CHECK(none.pivot_ratio == 0.0);
  CHECK(none.inverse.isZero());
  M3 s = a;
  s(0, 1) = s(1, 0) = 1e6;  // indefinite: factored, not positive
  const auto ind = detail::equilibrated_inverse<double, 3>(s);
  CHECK(ind.factored);
  CHECK(!ind.positive);
}
