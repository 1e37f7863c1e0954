// Batch two-step estimator against ground truth: full and partial coverage, noise 0.1% - 2% of
// the field, hard iron up to 2x the field, scale factors 0.8 - 1.2, float and double, 2-D and 3-D.
//
// Tolerances follow from the noise. For N samples with noise sigma per axis, an efficient
// estimator on a full sphere has a hard-iron standard deviation near sigma * sqrt(3 / N) per
// axis and a scale-factor one near (sigma / R) * sqrt(5 / N) (hard iron alone: 3 sigma^2 / N,
// the Fisher information of the radial component; scale factors add a factor of about 5/3).
// Partial coverage inflates both by a geometric factor kappa that depends only on the cap or
// arc (stated per case below; it is the CRLB's growth, measured by the benchmark). Each check
// allows 6 such standard deviations, plus the algebraic fit's known bias in the scale factors
// (about 1.5 sigma^2 / R^2: the mean of |h - b|^2 is R^2 + 3 sigma^2), plus the rounding floor.
#include "catch.hpp"
#include "test_support.hpp"

#include <Eigen/QR>

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

using namespace magcal;
using magcal::test::Case;

namespace {

struct Coverage {
  double span_deg;  // 3-D: cap half-angle; 2-D: arc of heading
  double kappa;     // geometric inflation of the standard deviation relative to full coverage
};

template <typename C>
void check_case(const Coverage& cov, double noise_frac, std::uint64_t seed) {
  using Scalar = typename C::Scalar;
  constexpr int Dim = C::Dim;
  const double field = 48500.0;  // nT, a mid-latitude total intensity
  const double sigma = noise_frac * field;
  const Eigen::Index n = 2000;
  char what[160];
  std::snprintf(what, sizeof what, "%s %dD span %.0f deg noise %.1f%%",
                sizeof(Scalar) == 4 ? "float" : "double", Dim, cov.span_deg, noise_frac * 100);
  auto rng = magcal::test::seeded(seed, what);
  const auto truth = sim::random_axis_truth<Dim>(2.0 * field, 0.8, 1.2, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
  if constexpr (Dim == 3) u = sim::cap_directions(n, cov.span_deg, rng);
  else u = sim::arc_directions(n, cov.span_deg, rng);
  const auto h = sim::readings<Scalar, Dim>(truth, field, sigma, u, rng);

  TwoStepOptions<Scalar> opt;
  opt.field_strength = Scalar(field);
  const auto r = two_step_fit<Scalar, Dim>(h, opt);
  INFO(what << ": " << r.reason());
  REQUIRE(r.ok());
  REQUIRE(r.samples == n);

  const double sd_b = sigma * std::sqrt(3.0 / double(n)) * cov.kappa;
  const double sd_s = noise_frac * std::sqrt(5.0 / double(n)) * cov.kappa;
  const double floor = magcal::test::rounding_floor<Scalar>();
  const double tol_b = 6.0 * sd_b + floor * 3.0 * field;
  const double tol_s = 6.0 * sd_s + 1.5 * noise_frac * noise_frac + floor * 3.0;
  const Eigen::Matrix<double, Dim, 1> b = r.calibration.hard_iron().template cast<double>();
  const Eigen::Matrix<double, Dim, 1> s = r.calibration.scale_factors().template cast<double>();
  for (int i = 0; i < Dim; ++i) {
    INFO("axis " << i << " b " << b(i) << " truth " << truth.hard_iron()(i) << " tol " << tol_b);
    CHECK(std::abs(b(i) - truth.hard_iron()(i)) < tol_b);
    INFO("axis " << i << " sf " << s(i) << " truth " << truth.scale_factors()(i) << " tol " << tol_s);
    CHECK(std::abs(s(i) - truth.scale_factors()(i)) < tol_s);
  }
  // The calibrated magnitudes scatter by about the radial noise sigma / a (the residual of a
  // correct model); a wrong model would leave residuals of order |b| or |sf - 1| R.
  CHECK(double(r.residual_rms) < 1.5 * sigma / 0.8 + floor * field);
  CHECK(double(r.residual_rms) > 0.5 * sigma / 1.2);
  CHECK(r.residual_max_known);
  CHECK(double(r.residual_max) >= double(r.residual_rms));
  CHECK(std::abs(double(r.field_strength) - field) < 1e-6 * field);
  CHECK_FALSE(r.field_estimated);
}

}  // namespace

TEMPLATE_TEST_CASE("two-step recovers the truth on a full sphere or circle", "[two_step]",
                   magcal::test::F2, magcal::test::D2, magcal::test::F3, magcal::test::D3) {
  std::uint64_t seed = 1000 + 10 * TestType::Dim + sizeof(typename TestType::Scalar);
  for (double noise : {0.001, 0.005, 0.02}) {
    check_case<TestType>({TestType::Dim == 3 ? 180.0 : 360.0, 1.0}, noise, seed++);
  }
}

TEMPLATE_TEST_CASE("two-step works from a partial arc: a 90-degree cap (3-D), 120 degrees (2-D)",
                   "[two_step]", magcal::test::F2, magcal::test::D2, magcal::test::F3,
                   magcal::test::D3) {
  // kappa: 6 for a hemisphere (the pole axis is seen from one side only), 25 for a 120-degree
  // arc of heading, where the two axes' offset and scale trade against each other.
  std::uint64_t seed = 2000 + 10 * TestType::Dim + sizeof(typename TestType::Scalar);
  const Coverage cov = TestType::Dim == 3 ? Coverage{90.0, 6.0} : Coverage{120.0, 25.0};
  for (double noise : {0.001, 0.005, 0.02}) check_case<TestType>(cov, noise, seed++);
}

TEMPLATE_TEST_CASE("without a field strength, det(W) = 1 fixes the scale", "[two_step]",
                   magcal::test::F2, magcal::test::D2, magcal::test::F3, magcal::test::D3) {
  using Scalar = typename TestType::Scalar;
  constexpr int Dim = TestType::Dim;
  const double field = 0.5;  // gauss
  const double sigma = 0.001 * field;
  auto rng = magcal::test::seeded(3000 + Dim, "unit determinant");
  const auto truth = sim::random_axis_truth<Dim>(field, 0.8, 1.2, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
  if constexpr (Dim == 3) u = sim::cap_directions(3000, 180.0, rng);
  else u = sim::arc_directions(3000, 360.0, rng);
  const auto h = sim::readings<Scalar, Dim>(truth, field, sigma, u, rng);
  const auto r = two_step_fit<Scalar, Dim>(h);
  INFO(r.reason());
  REQUIRE(r.ok());
  CHECK(r.field_estimated);
  // Truth rescaled: A / g and R g with g = (prod a)^(1/Dim) describe the same readings.
  const double g = std::pow(truth.scale_factors().prod(), 1.0 / Dim);
  const double tol = 6.0 * 0.001 * std::sqrt(5.0 / 3000.0) + 1e-4;
  CHECK(std::abs(double(r.field_strength) - field * g) < tol * field);
  CHECK(std::abs(double(r.calibration.correction().determinant()) - 1.0) < 1e-5);
  for (int i = 0; i < Dim; ++i)
    CHECK(std::abs(double(r.calibration.scale_factors()(i)) - truth.scale_factors()(i) / g) < tol);
}

TEST_CASE("first-step states match the paper's definitions (eq. 14)", "[two_step]") {
  auto rng = magcal::test::seeded(4000, "first-step states, noise-free");
  const double field = 1.0;
  const auto truth = sim::random_axis_truth<3>(0.5, 0.8, 1.2, rng);
  const auto h = sim::readings<double, 3>(truth, field, 0.0, sim::cap_directions(100, 180.0, rng), rng);
  TwoStepOptions<double> opt;
  opt.field_strength = field;
  const auto r = two_step_fit<double, 3>(h, opt);
  REQUIRE(r.ok());
  const auto b = truth.hard_iron();
  const auto a = truth.scale_factors();
  Eigen::Matrix<double, 6, 1> x;
  x << b(0), a(0) * a(0) / (a(1) * a(1)), a(0) * a(0) / (a(1) * a(1)) * b(1),
      a(0) * a(0) / (a(2) * a(2)), a(0) * a(0) / (a(2) * a(2)) * b(2), 0.0;
  x(5) = a(0) * a(0) * field * field - b(0) * b(0) - x(1) * b(1) * b(1) - x(3) * b(2) * b(2);
  CHECK((r.first_step - x).cwiseAbs().maxCoeff() < 1e-9);
  CHECK(r.residual_max < 1e-9);  // noise-free data fit exactly
}

namespace {
// Eq. 14 on the raw readings, solved by Eigen's HouseholderQR of the whole N x 2D regression.
template <int Dim>
Eigen::Matrix<double, 2 * Dim, 1> eigen_qr_first_step(const Eigen::Matrix<double, Dim, Eigen::Dynamic>& h) {
  const Eigen::Index n = h.cols();
  Eigen::MatrixXd phi(n, 2 * Dim);
  Eigen::VectorXd y(n);
  for (Eigen::Index k = 0; k < n; ++k) {
    phi(k, 0) = 2.0 * h(0, k);
    for (int i = 1; i < Dim; ++i) {
      phi(k, 2 * i - 1) = -h(i, k) * h(i, k);
      phi(k, 2 * i) = 2.0 * h(i, k);
    }
    phi(k, 2 * Dim - 1) = 1.0;
    y(k) = h(0, k) * h(0, k);
  }
  return Eigen::HouseholderQR<Eigen::MatrixXd>(phi).solve(y);
}

template <int Dim>
void check_against_eigen_qr(Eigen::Index n, std::uint64_t seed) {
  auto rng = magcal::test::seeded(seed, "batch QR against Eigen::HouseholderQR");
  const auto truth = sim::random_axis_truth<Dim>(0.5, 0.8, 1.2, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
  if constexpr (Dim == 3) u = sim::cap_directions(n, 120.0, rng);
  else u = sim::arc_directions(n, 240.0, rng);
  const auto h = sim::readings<double, Dim>(truth, 1.0, 0.02, u, rng);
  TwoStepOptions<double> opt;
  opt.field_strength = 1.0;
  const auto r = two_step_fit<double, Dim>(h, opt);
  INFO(Dim << "-D, " << n << " samples: " << r.reason());
  REQUIRE(r.ok());
  const Eigen::Matrix<double, 2 * Dim, 1> ref = eigen_qr_first_step<Dim>(h);
  INFO("magcal " << r.first_step.transpose() << "\nEigen  " << ref.transpose());
  CHECK((r.first_step - ref).cwiseAbs().maxCoeff() < 1e-10 * (1.0 + ref.cwiseAbs().maxCoeff()));
}
}  // namespace

TEST_CASE("the blocked QR solves eq. 14 as Eigen::HouseholderQR of the whole regression does",
          "[two_step]") {
  // Sizes below one block (128 rows), one short of it, at it, one past it, and many blocks with a
  // partial last.
  for (const Eigen::Index n : {Eigen::Index(9), Eigen::Index(127), Eigen::Index(128), Eigen::Index(129),
                               Eigen::Index(1001)}) {
    check_against_eigen_qr<2>(n, 4200 + std::uint64_t(n));
    check_against_eigen_qr<3>(n, 4300 + std::uint64_t(n));
  }
}

TEST_CASE("the reusable TwoStep object gives the same answer as the one-shot fit", "[two_step]") {
  auto rng = magcal::test::seeded(4100, "reuse");
  const auto truth = sim::random_axis_truth<3>(1.0, 0.8, 1.2, rng);
  const auto h = sim::readings<double, 3>(truth, 1.0, 0.01, sim::cap_directions(500, 180.0, rng), rng);
  TwoStep3d solver;
  const auto r1 = solver.fit(h);
  const auto r2 = solver.fit(h.leftCols(300));
  const auto r3 = solver.fit(h);
  const auto r4 = two_step_fit<double, 3>(h);
  REQUIRE(r1.ok());
  REQUIRE(r2.ok());
  CHECK(r2.samples == 300);
  CHECK((r1.calibration.hard_iron() - r3.calibration.hard_iron()).norm() == 0.0);
  CHECK((r1.calibration.hard_iron() - r4.calibration.hard_iron()).norm() < 1e-12);
}

TEST_CASE("Calibration applies W (h - b) and reports A = W^-1", "[calibration]") {
  const Eigen::Vector3d b(10, -20, 30), sf(1.1, 0.9, 1.05);
  const auto cal = Calibration3d::from_scale_factors(b, sf);
  const Eigen::Vector3d field(0.2, -0.3, 0.4);
  const Eigen::Vector3d raw = sf.asDiagonal() * field + b;
  CHECK((cal.apply(raw) - field).norm() < 1e-14);
  CHECK((cal.scale_factors() - sf).norm() < 1e-15);
  CHECK((cal.distortion() * cal.correction() - Eigen::Matrix3d::Identity()).norm() < 1e-15);
  const auto calf = cal.cast<float>();
  CHECK((calf.hard_iron().cast<double>() - b).norm() < 1e-5);
  CHECK(std::string(to_string(cal.model())) == "axis");
}

// sim::cap_directions rotates its cap onto the pole with sim::detail::rotation_from_z, written
// out so that no translation unit instantiates Eigen's FromTwoVectors (its opposite-vector branch
// costs a 2x3 JacobiSVD's compile time in every test). Bit for bit Eigen's rotation wherever the
// pole is not opposite +z (the golden outputs of test_axis_regression hang on those bits), and a
// proper rotation taking +z onto the pole everywhere, -z and poles a hair from it included.
TEST_CASE("the simulation's cap rotation equals Eigen's FromTwoVectors", "[sim]") {
  auto rng = magcal::test::seeded(4100, "cap rotation");
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Eigen::Vector3d> poles;
  for (int k = 0; k < 200; ++k) poles.emplace_back(g(rng), g(rng), g(rng));
  for (int i = 0; i < 3; ++i)
    for (double s : {1.0, -1.0, 2.5, -0.25}) poles.push_back(s * Eigen::Vector3d::Unit(i));
  poles.emplace_back(1e-13, 0.0, -1.0);
  poles.emplace_back(0.0, -3e-9, -2.0);
  poles.emplace_back(2e-6, 1e-6, -1.0);  // c = -1 + 2.5e-12: just outside the opposite branch
  int eigen_equal = 0, opposite = 0;
  for (const auto& p : poles) {
    INFO("pole " << p.transpose());
    const Eigen::Matrix3d r = sim::detail::rotation_from_z(p);
    // Near -z outside the opposite branch the half-angle formula loses digits as eps / (1 + c)
    // (Eigen's too: 5e-7 at 1 + c = 2.5e-12); elsewhere a rotation to rounding (with FMA, as on
    // aarch64, a few eps more: 1.3e-14 at 1 + c = 0.04).
    const double tol = 1e-13 + 1e-15 / std::max(1e-12, 1.0 + p.normalized().z());
    CHECK((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < tol);
    CHECK(r.determinant() == Approx(1.0).margin(tol));
    CHECK((r.col(2) - p.normalized()).norm() < tol + 1e-6);  // sqrt(1e-12) at the opposite pole
    const Eigen::Matrix3d e =
        Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), p).toRotationMatrix();
    const bool is_opposite = p.normalized().z() < -1.0 + 1e-12;
    if (is_opposite) {
      ++opposite;
      // Eigen's axis (from an SVD) and ours may differ in sign: the same half turn to 1e-6.
      CHECK((r - e).norm() < 1e-5);
    } else {
      CHECK(r == e);
      ++eigen_equal;
    }
  }
  CHECK(opposite == 4);
  CHECK(eigen_equal == int(poles.size()) - 4);
  // Exactly on -z both are the half turn about -x, to the bit.
  CHECK(sim::detail::rotation_from_z(-Eigen::Vector3d::UnitZ()) ==
        Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), -Eigen::Vector3d::UnitZ())
            .toRotationMatrix());
}

// ---------------------------------------------------------------------------------------------
// The solvers of step one: the normal equations (Auto, Normal) against the QR.

namespace {

/// The largest difference of two fits' calibrations: hard iron and field relative to the
/// field, the correction W absolutely (it is O(1)).
template <typename A, typename B>
double calibration_difference(const A& a, const B& b, double field) {
  const double db = (a.calibration.hard_iron().template cast<double>() -
                     b.calibration.hard_iron().template cast<double>()).cwiseAbs().maxCoeff();
  const double dw = (a.calibration.correction().template cast<double>() -
                     b.calibration.correction().template cast<double>()).cwiseAbs().maxCoeff();
  const double df = std::abs(double(a.field_strength) - double(b.field_strength));
  return std::max({db / field, dw, df / field});
}

template <int Dim>
Eigen::Matrix<double, Dim, Eigen::Dynamic> span_directions(Eigen::Index n, double span, std::mt19937_64& rng) {
  if constexpr (Dim == 3) return sim::cap_directions(n, span, rng, sim::random_unit_vector(rng));
  else {
    std::uniform_real_distribution<double> start(0.0, 360.0);
    return sim::arc_directions(n, 2.0 * span, rng, start(rng));  // an arc of twice the cap angle
  }
}

template <typename Scalar, int Dim, typename Model>
FitResult<Scalar, Dim, Model> fit_with(const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>& h,
                                       std::optional<double> field, TwoStepSolver how) {
  TwoStepOptions<Scalar> o;
  if (field) o.field_strength = Scalar(*field);
  o.solver = how;
  return two_step_fit<Scalar, Dim, Model>(h, o);
}

struct SolverWorst {
  double normal = 0;  // Normal against QR
  int fitted = 0;
};

/// Double: on caps of 30, 45, 90 and 180 degrees about random poles (2-D: arcs of 60 to 360
/// degrees), noise 0, 0.1 % and 2 % of the field, hard iron up to the field and 100 times it,
/// field known and estimated: Auto and Normal equal the QR within 1e-9 of the field, and Auto
/// equals Normal to the bit (it took the normal equations).
template <int Dim, typename Model>
void check_normal_against_qr(std::uint64_t seed, SolverWorst& worst) {
  const double field = 0.5;
  auto rng = magcal::test::seeded(seed, "normal equations against the QR");
  for (double span : {30.0, 45.0, 90.0, 180.0})
    for (double noise : {0.0, 0.001, 0.02})
      for (double offset : {1.0, 100.0}) {
        const auto truth = sim::random_soft_iron_truth<Dim>(offset * field, 0.1, 0.8, 1.2, rng);
        const auto h = sim::readings<double, Dim>(truth, field, noise * field,
                                                  span_directions<Dim>(1500, span, rng), rng);
        for (const bool known : {true, false}) {
          const std::optional<double> f = known ? std::optional<double>(field) : std::nullopt;
          const auto qr = fit_with<double, Dim, Model>(h, f, TwoStepSolver::QR);
          const auto normal = fit_with<double, Dim, Model>(h, f, TwoStepSolver::Normal);
          const auto automatic = fit_with<double, Dim, Model>(h, f, TwoStepSolver::Auto);
          INFO(to_string(Model::kind) << " " << Dim << "-D span " << span << " noise " << noise
                                      << " offset " << offset << " known " << known << ": QR "
                                      << qr.reason() << "; normal " << normal.reason());
          CHECK(automatic.status == qr.status);
          if (!qr.ok()) continue;
          REQUIRE(normal.ok());
          const double d = calibration_difference(normal, qr, field);
          worst.normal = std::max(worst.normal, d);
          ++worst.fitted;
          CHECK(d <= 1e-9);
          CHECK(calibration_difference(automatic, normal, field) == 0.0);
          CHECK(automatic.residual_max_known);
          CHECK(std::abs(double(automatic.residual_rms - qr.residual_rms)) <= 1e-9 * field);
          CHECK(std::abs(double(automatic.residual_max - qr.residual_max)) <= 1e-9 * field);
        }
      }
}
}  // namespace

TEST_CASE("the normal equations equal the QR within 1e-9 of the field (double, every model)",
          "[two_step][solver]") {
  SolverWorst w;
  check_normal_against_qr<3, model::Axis>(5100, w);
  check_normal_against_qr<3, model::Full>(5101, w);
  check_normal_against_qr<3, model::Sphere>(5102, w);
  check_normal_against_qr<2, model::Axis>(5103, w);
  check_normal_against_qr<2, model::Full>(5104, w);
  check_normal_against_qr<2, model::Sphere>(5105, w);
  std::printf("normal equations against the QR, double: %d fits, largest difference %.3g of the field\n",
              w.fitted, w.normal);
  CHECK(w.fitted > 200);
}

namespace {
/// Float: the normal equations (refined) are as accurate as the float QR, both against the
/// double QR of the same readings: within 4 times the float QR's error plus 2e-5 of the field
/// (measured over these cases: at most 7 times where the QR's error is 3e-6, and up to 40 times
/// smaller where the float QR loses digits).
template <int Dim, typename Model>
void check_float_normal(std::uint64_t seed, double& worst_ratio) {
  const double field = 0.5;
  auto rng = magcal::test::seeded(seed, "float normal equations against the float QR");
  for (double span : {30.0, 45.0, 90.0, 180.0})
    for (double noise : {0.001, 0.02}) {
      const auto truth = sim::random_soft_iron_truth<Dim>(field, 0.1, 0.8, 1.2, rng);
      const auto hd = sim::readings<double, Dim>(truth, field, noise * field,
                                                 span_directions<Dim>(1500, span, rng), rng);
      const Eigen::Matrix<float, Dim, Eigen::Dynamic> hf = hd.template cast<float>();
      const auto ref = fit_with<double, Dim, Model>(hf.template cast<double>(), field, TwoStepSolver::QR);
      const auto qr = fit_with<float, Dim, Model>(hf, field, TwoStepSolver::QR);
      const auto automatic = fit_with<float, Dim, Model>(hf, field, TwoStepSolver::Auto);
      INFO(to_string(Model::kind) << " float " << Dim << "-D span " << span << " noise " << noise
                                  << ": QR " << qr.reason() << "; auto " << automatic.reason());
      CHECK(automatic.status == qr.status);
      if (!qr.ok() || !ref.ok()) continue;
      const double eq = calibration_difference(qr, ref, field);
      const double ea = calibration_difference(automatic, ref, field);
      INFO("float QR off the double QR by " << eq << ", Auto by " << ea);
      CHECK(ea <= 4.0 * eq + 2e-5);
      worst_ratio = std::max(worst_ratio, ea / std::max(eq, 1e-7));
    }
}
}  // namespace

TEST_CASE("float: the normal equations are as accurate as the float QR (every model)", "[two_step][solver]") {
  double worst = 0;
  check_float_normal<3, model::Axis>(5200, worst);
  check_float_normal<3, model::Full>(5201, worst);
  check_float_normal<3, model::Sphere>(5202, worst);
  check_float_normal<2, model::Axis>(5203, worst);
  check_float_normal<2, model::Full>(5204, worst);
  check_float_normal<2, model::Sphere>(5205, worst);
  std::printf("float normal equations: largest error / float QR's error %.3g\n", worst);
}

TEMPLATE_TEST_CASE("an ill-conditioned first step takes the QR (Auto), and a 10-degree cap 100x "
                   "the field off matches it (double)", "[two_step][solver]", float, double) {
  using Scalar = TestType;
  const double field = 0.5;
  auto rng = magcal::test::seeded(5300 + sizeof(Scalar), "ill-conditioned first step");
  // The full model on noise-free readings of a narrow cap, the hard iron 100 times the field:
  // centred, the offset costs the normal equations nothing, the narrow cap does. In float a
  // 30-degree cap (a condition number of 1.1e4, past float's 1 / sqrt(eps) = 2.9e3; at 10 degrees
  // it is 1.2e6 and every solver refuses); in double 3 degrees (near 2e9, past 6.7e7). The
  // coverage check off (min_coverage 0: the 3-degree cap is thinner than 0.05).
  const double cap = sizeof(Scalar) == 4 ? 30.0 : 3.0;
  const auto truth = sim::random_soft_iron_truth<3>(100.0 * field, 0.1, 0.8, 1.2, rng);
  const auto hd = sim::readings<double, 3>(truth, field, 0.0, sim::cap_directions(2000, cap, rng), rng);
  const Eigen::Matrix<Scalar, 3, Eigen::Dynamic> h = hd.template cast<Scalar>();
  TwoStepOptions<Scalar> o;
  o.field_strength = Scalar(field);
  o.min_coverage = Scalar(0);
  auto fit = [&](TwoStepSolver how) {
    o.solver = how;
    return two_step_fit<Scalar, 3, model::Full>(h, o);
  };
  const auto qr = fit(TwoStepSolver::QR), automatic = fit(TwoStepSolver::Auto), normal = fit(TwoStepSolver::Normal);
  INFO("QR " << qr.reason() << "; auto " << automatic.reason() << "; normal " << normal.reason());
  REQUIRE(qr.ok());
  REQUIRE(automatic.ok());
  // Auto is the QR, to the bit; the normal equations alone are another answer.
  CHECK(calibration_difference(automatic, qr, field) == 0.0);
  CHECK(automatic.residual_rms == qr.residual_rms);
  CHECK(!(normal.ok() && calibration_difference(normal, qr, field) == 0.0));

  // A 10-degree cap, 100 times the field off, with noise: in double on the normal equations
  // (Auto equals Normal), within 1e-9 of the field of the QR.
  if constexpr (sizeof(Scalar) == 8) {
    for (const double noise : {0.0, 0.001}) {
      const auto t2 = sim::random_axis_truth<3>(100.0 * field, 0.8, 1.2, rng);
      const auto h2 = sim::readings<double, 3>(t2, field, noise * field, sim::cap_directions(2000, 10.0, rng), rng);
      TwoStepOptions<double> o2;
      o2.field_strength = field;
      o2.min_coverage = 0.0;
      o2.solver = TwoStepSolver::QR;
      const auto q2 = two_step_fit<double, 3>(h2, o2);
      o2.solver = TwoStepSolver::Auto;
      const auto a2 = two_step_fit<double, 3>(h2, o2);
      o2.solver = TwoStepSolver::Normal;
      const auto n2 = two_step_fit<double, 3>(h2, o2);
      INFO("10-degree cap, noise " << noise << ": QR " << q2.reason() << "; auto " << a2.reason());
      REQUIRE(q2.ok());
      REQUIRE(a2.ok());
      CHECK(calibration_difference(a2, n2, field) == 0.0);
      CHECK(calibration_difference(a2, q2, field) <= 1e-9);
    }
  }
}

TEMPLATE_TEST_CASE("bad input: every solver refuses as the QR does", "[two_step][solver]",
                   magcal::test::F2, magcal::test::D2, magcal::test::F3, magcal::test::D3) {
  using Scalar = typename TestType::Scalar;
  constexpr int Dim = TestType::Dim;
  using M = Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>;
  auto rng = magcal::test::seeded(5400 + Dim, "bad input, every solver");
  const auto truth = sim::random_axis_truth<Dim>(0.5, 0.8, 1.2, rng);
  M good = sim::readings<Scalar, Dim>(truth, 1.0, 0.01, span_directions<Dim>(1000, 180.0, rng), rng);
  std::vector<std::pair<const char*, M>> cases;
  M nan = good;
  nan(Dim - 1, 617) = std::numeric_limits<Scalar>::quiet_NaN();
  cases.emplace_back("a NaN", nan);
  M inf = good;
  inf(0, 3) = std::numeric_limits<Scalar>::infinity();
  cases.emplace_back("an infinity", inf);
  cases.emplace_back("one sample", good.leftCols(1));
  cases.emplace_back("too few samples", good.leftCols(3));
  cases.emplace_back("no samples", good.leftCols(0));
  cases.emplace_back("duplicates", good.col(5).replicate(1, 400));
  M flat = good;
  flat.row(Dim - 1).setConstant(Scalar(0.3));  // planar (3-D), colinear (2-D)
  cases.emplace_back("planar", flat);
  M huge = good * Scalar(sizeof(Scalar) == 4 ? 1e37 : 1e306);
  cases.emplace_back("readings that overflow", huge);
  for (const auto& [what, h] : cases) {
    for (const bool known : {true, false}) {
      TwoStepOptions<Scalar> o;
      if (known) o.field_strength = Scalar(1);
      o.solver = TwoStepSolver::QR;
      const auto qr = two_step_fit<Scalar, Dim>(h, o);
      for (const TwoStepSolver how : {TwoStepSolver::Auto, TwoStepSolver::Normal}) {
        o.solver = how;
        const auto r = two_step_fit<Scalar, Dim>(h, o);
        INFO(what << ", solver " << to_string(how) << ": " << r.reason() << " (QR: " << qr.reason() << ")");
        CHECK_FALSE(qr.ok());
        CHECK(r.status == qr.status);
        CHECK(r.why().code == qr.why().code);
        CHECK(r.calibration.hard_iron().allFinite());
        if (how == TwoStepSolver::Auto) CHECK(std::string(r.reason()) == qr.reason());
      }
    }
  }
  // An invalid solver is refused by name.
  TwoStepOptions<Scalar> o;
  o.solver = static_cast<TwoStepSolver>(7);
  const auto r = two_step_fit<Scalar, Dim>(good, o);
  INFO(r.reason());
  CHECK(r.status == Status::InvalidOption);
  CHECK(r.why().code == ReasonCode::TwoStepInvalidOption);
  CHECK(std::string(r.reason()).find("solver") != std::string::npos);
}
