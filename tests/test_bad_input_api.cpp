// Bad input through the library API (issue 5, part 1), for float and double, 2-D and 3-D, and
// for every estimator: the batch two-step fit, the streaming accumulator and the EKF.
// test_degenerate.cpp checks the reasons in detail for double 3-D; this file checks that each
// case gets its specific status in every configuration, and the invariant that holds for every
// input: an Ok result has finite numbers, any other result a non-empty reason.
#include "catch.hpp"
#include "test_support.hpp"

#include <magcal/baseline/ekf.hpp>

#include <cstring>
#include <limits>
#include <string>

using namespace magcal;

namespace {

template <typename Scalar, int Dim>
using Samples = Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>;

template <typename Scalar, int Dim>
void check_invariant(const FitResult<Scalar, Dim>& r) {
  INFO(to_string(r.status) << ": " << r.reason());
  CHECK(std::strlen(r.reason()) > 0);
  if (r.ok()) {
    CHECK(r.calibration.hard_iron().allFinite());
    CHECK(r.calibration.correction().allFinite());
    CHECK(std::isfinite(r.field_strength));
    CHECK(std::isfinite(r.residual_rms));
    CHECK(std::isfinite(r.coverage));
  }
}

struct Outcome {
  Status batch, streamed, ekf;
  std::int64_t rejected;  // by the accumulator
};

/// Runs the three estimators on `h` and checks the invariant for each.
template <typename Scalar, int Dim>
Outcome run_all(const Samples<Scalar, Dim>& h, std::optional<Scalar> field = Scalar(1)) {
  TwoStepOptions<Scalar> opt;
  opt.field_strength = field;
  const auto batch = two_step_fit<Scalar, Dim>(h, opt);
  TwoStepAccumulator<Scalar, Dim> acc;
  for (Eigen::Index k = 0; k < h.cols(); ++k) acc.add(h.col(k));
  const auto streamed = acc.solve(opt);
  EkfOptions<Scalar, Dim> eo;
  eo.field_strength = field ? *field : Scalar(1);
  const auto ekf = ekf_fit<Scalar, Dim>(h, eo);
  check_invariant(batch);
  check_invariant(streamed);
  check_invariant(ekf);
  return {batch.status, streamed.status, ekf.status, streamed.rejected};
}

template <typename Scalar, int Dim>
Samples<Scalar, Dim> good(Eigen::Index n, std::uint64_t seed) {
  auto rng = magcal::test::seeded(seed, "bad-input API: good data");
  const auto truth = sim::random_axis_truth<Dim>(0.3, 0.9, 1.1, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
  if constexpr (Dim == 3) u = sim::cap_directions(n, 180.0, rng);
  else u = sim::arc_directions(n, 360.0, rng);
  return sim::readings<Scalar, Dim>(truth, 1.0, 0.005, u, rng);
}

}  // namespace

#define MAGCAL_CASES magcal::test::F2, magcal::test::D2, magcal::test::F3, magcal::test::D3

TEMPLATE_TEST_CASE("API: good data is Ok for every estimator (baseline)", "[bad_input]", MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  const Outcome o = run_all<S, D>(good<S, D>(400, 5100 + D));
  CHECK(o.batch == Status::Ok);
  CHECK(o.streamed == Status::Ok);
  CHECK(o.ekf == Status::Ok);
}

TEMPLATE_TEST_CASE("API: empty, one sample, one short of the parameters", "[bad_input]", MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  for (Eigen::Index n : {Eigen::Index(0), Eigen::Index(1), Eigen::Index(2 * D - 1)}) {
    INFO(n << " samples");
    const Outcome o = run_all<S, D>(good<S, D>(n, 5200));
    CHECK(o.batch == Status::TooFewSamples);
    CHECK(o.streamed == Status::TooFewSamples);
    CHECK(o.ekf == Status::TooFewSamples);
  }
}

TEMPLATE_TEST_CASE("API: all samples identical", "[bad_input]", MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  const Samples<S, D> h = Eigen::Matrix<S, D, 1>::Constant(S(0.7)).replicate(1, 300);
  const Outcome o = run_all<S, D>(h);
  CHECK(o.batch == Status::Degenerate);
  CHECK(o.streamed == Status::Degenerate);
  // ekf_fit applies the two-step's coverage check (it used to return its prior as Ok here).
  CHECK(o.ekf == Status::Degenerate);
}

TEMPLATE_TEST_CASE("API: NaN, +Inf or -Inf in any component", "[bad_input]", MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  using L = std::numeric_limits<S>;
  for (S bad : {L::quiet_NaN(), L::infinity(), -L::infinity()}) {
    for (int axis = 0; axis < D; ++axis) {
      Samples<S, D> h = good<S, D>(400, 5300);
      for (Eigen::Index k = 10; k < h.cols(); k += 100) h(axis, k) = bad;  // 4 dropouts
      INFO("value " << double(bad) << " on axis " << axis);
      const Outcome o = run_all<S, D>(h);
      CHECK(o.batch == Status::NonFiniteInput);  // the batch fit refuses the whole set
      CHECK(o.streamed == Status::Ok);           // the accumulator rejects and counts them
      CHECK(o.rejected == 4);
      CHECK(o.ekf == Status::Ok);                // the EKF skips them
    }
  }
  // Every sample non-finite.
  const Samples<S, D> all = Samples<S, D>::Constant(D, 50, L::quiet_NaN());
  const Outcome o = run_all<S, D>(all);
  CHECK(o.batch == Status::NonFiniteInput);
  CHECK(o.streamed == Status::NonFiniteInput);
  // ekf_fit counts finite readings (it used to return Ok over 0 readings).
  CHECK(o.ekf == Status::TooFewSamples);
}

TEMPLATE_TEST_CASE("API: values too large for the arithmetic", "[bad_input]", MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  const S big = sizeof(S) == 4 ? S(1e30) : S(1e300);
  const Samples<S, D> h = good<S, D>(300, 5400) * big;
  const Outcome o = run_all<S, D>(h, big);
  CHECK(o.batch == Status::NumericalFailure);
  CHECK(o.streamed == Status::NumericalFailure);
  // One huge sample among good ones.
  Samples<S, D> mixed = good<S, D>(300, 5401);
  mixed(0, 7) = big;
  const Outcome m = run_all<S, D>(mixed);
  CHECK(m.batch != Status::Ok);
  CHECK(m.streamed != Status::Ok);
}

TEMPLATE_TEST_CASE("API: values too small for the arithmetic", "[bad_input]", MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  const S tiny = std::numeric_limits<S>::min() * S(16);  // near the subnormals
  const Samples<S, D> h = good<S, D>(300, 5500) * tiny;
  const Outcome o = run_all<S, D>(h, std::nullopt);
  CHECK(o.batch != Status::Ok);  // the spread underflows: refused, with a reason
  CHECK(o.streamed != Status::Ok);
}

TEMPLATE_TEST_CASE("API: a field strength of 0, negative or not finite", "[bad_input]", MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  using L = std::numeric_limits<S>;
  const auto h = good<S, D>(300, 5600);
  for (S bad : {S(0), S(-1), -L::min(), L::quiet_NaN(), L::infinity(), -L::infinity()}) {
    INFO("field " << double(bad));
    const Outcome o = run_all<S, D>(h, bad);
    CHECK(o.batch == Status::InvalidFieldStrength);
    CHECK(o.streamed == Status::InvalidFieldStrength);
    CHECK(o.ekf == Status::InvalidFieldStrength);
  }
}

TEMPLATE_TEST_CASE("API: planar (3-D) or colinear samples", "[bad_input]", MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  auto rng = magcal::test::seeded(5700, "bad-input API: level swing");
  const auto u2 = sim::arc_directions(400, 360.0, rng);
  if constexpr (D == 3) {
    Eigen::Matrix3Xd u(3, u2.cols());
    u.topRows<2>() = 0.6 * u2;
    u.row(2).setConstant(0.8);
    const auto h = sim::readings<S, 3>(Calibration3d(Eigen::Vector3d(0.1, 0.2, 0.3), Eigen::Matrix3d::Identity()),
                                       1.0, 0.002, u, rng);
    const Outcome o = run_all<S, 3>(h);
    CHECK(o.batch == Status::Degenerate);
    CHECK(o.streamed == Status::Degenerate);
  }
  Samples<S, D> line(D, 300);
  for (Eigen::Index k = 0; k < line.cols(); ++k)
    for (int i = 0; i < D; ++i) line(i, k) = S(i + 1) * S(k - 150) / S(100) + S(0.5);
  const Outcome o = run_all<S, D>(line);
  CHECK(o.batch == Status::Degenerate);
  CHECK(o.streamed == Status::Degenerate);
}

TEMPLATE_TEST_CASE("API: accumulator weights that are negative or not finite are rejected", "[bad_input]",
                   MAGCAL_CASES) {
  using S = typename TestType::Scalar;
  constexpr int D = TestType::Dim;
  using L = std::numeric_limits<S>;
  const auto h = good<S, D>(300, 5800);
  TwoStepAccumulator<S, D> acc;
  for (Eigen::Index k = 0; k < h.cols(); ++k) acc.add(h.col(k));
  CHECK_FALSE(acc.add(h.col(0), S(-1)));
  CHECK_FALSE(acc.add(h.col(0), L::quiet_NaN()));
  CHECK_FALSE(acc.add(h.col(0), L::infinity()));
  CHECK(acc.rejected() == 3);
  TwoStepOptions<S> opt;
  opt.field_strength = S(1);
  const auto r = acc.solve(opt);
  check_invariant(r);
  CHECK(r.ok());
  // All weights zero: nothing to fit.
  TwoStepAccumulator<S, D> zero;
  for (Eigen::Index k = 0; k < h.cols(); ++k) zero.add(h.col(k), S(0));
  const auto rz = zero.solve(opt);
  check_invariant(rz);
  CHECK(rz.status == Status::TooFewSamples);
}

namespace {
template <typename Options>
struct BadOption {
  const char* name;
  void (*spoil)(Options&);
};

/// The option's reason: status InvalidOption, the table's row named `name`, and its text.
template <typename Result>
void check_named(const Result& r, const char* name) {
  INFO(name << ": " << r.reason());
  CHECK(r.status == Status::InvalidOption);
  REQUIRE(r.why().option != nullptr);
  CHECK(std::string(r.why().option) == name);
  CHECK(std::string(r.reason()).find(name) != std::string::npos);
}
}  // namespace

TEST_CASE("API: every option out of range is refused by its own name", "[bad_input]") {
  constexpr double nan = std::numeric_limits<double>::quiet_NaN();
  constexpr double inf = std::numeric_limits<double>::infinity();
  const auto h = good<double, 3>(300, 5900);
  TwoStepOptions<double> so;
  so.field_strength = 1.0;
  const auto start = two_step_fit<double, 3, model::Axis>(h, so);
  REQUIRE(start.ok());

  SECTION("refinement, directly and through the model choice") {
    using O = RefineOptions<double>;
    const BadOption<O> bad[] = {
        {"max_iterations", [](O& o) { o.max_iterations = 0; }},
        {"cost_tolerance", [](O& o) { o.cost_tolerance = -1; }},
        {"step_tolerance", [](O& o) { o.step_tolerance = nan; }},
        {"gradient_tolerance", [](O& o) { o.gradient_tolerance = inf; }},
        {"initial_damping", [](O& o) { o.initial_damping = 0; }},
        {"loss_scale", [](O& o) { o.loss_scale = -1; }},
        {"loss", [](O& o) { o.loss = static_cast<Loss>(9); }},
        {"robust_start_iterations", [](O& o) { o.robust_start_iterations = -1; }},
        {"restart_sigma", [](O& o) { o.restart_sigma = nan; }},
    };
    for (const auto& b : bad) {
      O o;
      b.spoil(o);
      check_named(refine<model::Axis>(h, start, o), b.name);
      AutoOptions<double> ao;
      ao.fit = so;
      ao.refinement = o;
      const auto a = auto_fit<double, 3>(h, ao);
      CHECK(a.axis.why().code == ReasonCode::RefineInvalidOption);
      check_named(a.axis, b.name);
    }
    O edge;  // infinity turns the second start off: in range
    edge.restart_sigma = inf;
    CHECK_FALSE(invalid_option(edge));
  }
  SECTION("model choice levels") {
    using O = AutoOptions<double>;
    const BadOption<O> bad[] = {{"alpha", [](O& o) { o.alpha = 0.6; }},
                                {"alpha_scales", [](O& o) { o.alpha_scales = 0; }}};
    for (const auto& b : bad) {
      O o;
      o.fit = so;
      b.spoil(o);
      const auto a = auto_fit<double, 3>(h, o);
      CHECK(a.full.why().code == ReasonCode::AutoInvalidOption);
      check_named(a.full, b.name);
    }
  }
  const Eigen::Matrix3Xd up = Eigen::Matrix3Xd::Constant(3, h.cols(), 0.5);
  SECTION("alignment") {
    using O = AlignmentOptions<double>;
    const BadOption<O> bad[] = {
        {"gravity", [](O& o) { o.gravity = -9.8; }},
        {"static_accel_tolerance", [](O& o) { o.static_accel_tolerance = 0; }},
        {"static_rate_max", [](O& o) { o.static_rate_max = inf; }},
        {"anchor_gain", [](O& o) { o.anchor_gain = 1.5; }},
        {"max_carry_s", [](O& o) { o.max_carry_s = nan; }},
        {"max_iterations", [](O& o) { o.max_iterations = 0; }},
        {"cost_tolerance", [](O& o) { o.cost_tolerance = -1; }},
        {"step_tolerance", [](O& o) { o.step_tolerance = nan; }},
        {"initial_damping", [](O& o) { o.initial_damping = 0; }},
        {"initial_rotation", [](O& o) { o.initial_rotation(0, 0) = 2; }},
        {"max_delay_s", [](O& o) { o.max_delay_s = 0; }},
        {"min_excitation", [](O& o) { o.min_excitation = 1; }},
        {"max_angle_sigma_rad", [](O& o) { o.max_angle_sigma_rad = -1; }},
        {"expected_dip_rad", [](O& o) { o.expected_dip_rad = 2; }},
        {"max_dip_error_rad", [](O& o) { o.max_dip_error_rad = 0; }},
        {"max_dip_unreferenced_rad", [](O& o) { o.max_dip_unreferenced_rad = 2; }},
    };
    for (const auto& b : bad) {
      O o;
      b.spoil(o);
      const auto r = align<double>(start.calibration, h, up, o);
      CHECK(r.why().code == AlignmentCode::InvalidOption);
      check_named(r, b.name);
      const auto w = align_with_imu<double>(start.calibration, h, up, Eigen::Matrix3Xd(),
                                            Eigen::VectorXd(), o);
      check_named(w, b.name);
    }
  }
  SECTION("joint refinement") {
    using O = JointOptions<double>;
    const BadOption<O> bad[] = {
        {"dip_weight", [](O& o) { o.dip_weight = -1; }},
        {"max_iterations", [](O& o) { o.max_iterations = 0; }},
        {"cost_tolerance", [](O& o) { o.cost_tolerance = nan; }},
        {"initial_damping", [](O& o) { o.initial_damping = 0; }},
        {"max_delay_s", [](O& o) { o.max_delay_s = inf; }},
        {"min_excitation", [](O& o) { o.min_excitation = -0.1; }},
        {"max_dip_change_rad", [](O& o) { o.max_dip_change_rad = nan; }},
        {"max_singular_value_change", [](O& o) { o.max_singular_value_change = 0; }},
        {"max_spread_ratio", [](O& o) { o.max_spread_ratio = -1; }},
    };
    const AlignmentResult<double> sequential;  // the options are checked first
    for (const auto& b : bad) {
      O o;
      b.spoil(o);
      const auto r = joint_refine(start, sequential, h, up, o);
      CHECK(r.why().code == JointCode::InvalidOption);
      CHECK_FALSE(r.joint);
      check_named(r, b.name);
    }
    O off;  // an infinite guard limit turns the guard off: in range
    off.max_spread_ratio = inf;
    CHECK_FALSE(invalid_option(off));
  }
}
