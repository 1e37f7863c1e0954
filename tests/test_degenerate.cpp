// Every degenerate input gets its status and a reason that says what is wrong.
#include "catch.hpp"
#include "test_support.hpp"

#include <limits>
#include <string>

using namespace magcal;

namespace {
bool contains(const char* text, const char* part) { return std::string(text).find(part) != std::string::npos; }

template <typename Scalar, int Dim>
void both(const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>& h, const TwoStepOptions<Scalar>& opt,
          Status expected, const char* reason_part) {
  const auto batch = two_step_fit<Scalar, Dim>(h, opt);
  TwoStepAccumulator<Scalar, Dim> acc;
  for (Eigen::Index k = 0; k < h.cols(); ++k) acc.add(h.col(k));
  const auto streamed = acc.solve(opt);
  INFO("batch: " << batch.reason());
  CHECK(batch.status == expected);
  CHECK(contains(batch.reason(), reason_part));
  INFO("streamed: " << streamed.reason());
  if (expected == Status::NonFiniteInput) {
    // the accumulator rejects non-finite samples one by one and fits the rest
    CHECK(streamed.rejected > 0);
  } else {
    CHECK(streamed.status == expected);
    CHECK(contains(streamed.reason(), reason_part));
  }
  CHECK_FALSE(batch.ok());
  CHECK(batch.calibration.hard_iron().allFinite());
}

Eigen::Matrix3Xd sphere(Eigen::Index n, std::uint64_t seed) {
  auto rng = magcal::test::seeded(seed, "degenerate-case sphere");
  return sim::readings<double, 3>(Calibration3d(), 1.0, 0.001, sim::cap_directions(n, 180.0, rng), rng);
}
}  // namespace

TEST_CASE("empty and one-sample data: too few samples", "[degenerate]") {
  both<double, 3>(Eigen::Matrix3Xd(3, 0), {}, Status::TooFewSamples, "no samples");
  both<double, 3>(sphere(1, 1), {}, Status::TooFewSamples, "1 sample;");
  both<double, 2>(Eigen::Matrix2Xd::Random(2, 3), {}, Status::TooFewSamples, "4 parameters");
}

TEST_CASE("NaN or Inf in the data: non-finite input", "[degenerate]") {
  auto h = sphere(50, 2);
  h(1, 17) = std::numeric_limits<double>::quiet_NaN();
  both<double, 3>(h, {}, Status::NonFiniteInput, "sample 17");
  h(1, 17) = std::numeric_limits<double>::infinity();
  both<double, 3>(h, {}, Status::NonFiniteInput, "non-finite");
  TwoStepAccumulator3d acc;
  acc.add(Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()));
  const auto r = acc.solve();
  CHECK(r.status == Status::NonFiniteInput);
  CHECK(contains(r.reason(), "1 rejected"));
}

TEST_CASE("duplicate points: all samples identical", "[degenerate]") {
  const Eigen::Matrix3Xd h = Eigen::Vector3d(0.2, -0.1, 0.4).replicate(1, 100);
  both<double, 3>(h, {}, Status::Degenerate, "identical");
  const Eigen::Matrix<float, 2, Eigen::Dynamic> h2 = Eigen::Vector2f(2e4f, 3e4f).replicate(1, 100);
  both<float, 2>(h2, {}, Status::Degenerate, "identical");
}

TEST_CASE("planar motion given to a 3-D fit names the axis it does not excite", "[degenerate]") {
  // A level swing: rotation about z only, so z is (nearly) constant up to noise of 0.2%.
  auto rng = magcal::test::seeded(8000, "level swing in 3-D");
  const auto u2 = sim::arc_directions(500, 360.0, rng);
  Eigen::Matrix3Xd u(3, u2.cols());
  u.topRows<2>() = 0.6 * u2;
  u.row(2).setConstant(0.8);
  const auto h = sim::readings<double, 3>(Calibration3d(Eigen::Vector3d(0.1, 0.2, 0.3), Eigen::Matrix3d::Identity()),
                                          1.0, 0.002, u, rng);
  both<double, 3>(h, {}, Status::Degenerate, "does not excite the z axis");
  // Rotation about x: the x axis is unexcited.
  Eigen::Matrix3Xd ux(3, u2.cols());
  ux.row(0).setConstant(0.8);
  ux.bottomRows<2>() = 0.6 * u2;
  const auto hx = sim::readings<double, 3>(Calibration3d(), 1.0, 0.002, ux, rng);
  both<double, 3>(hx, {}, Status::Degenerate, "does not excite the x axis");
}

TEST_CASE("colinear samples: along a line", "[degenerate]") {
  Eigen::Matrix3Xd h(3, 200);
  for (int k = 0; k < 200; ++k) h.col(k) = Eigen::Vector3d(1, 2, 3) * (k / 100.0 - 1.0);
  both<double, 3>(h, {}, Status::Degenerate, "along a line");
  Eigen::Matrix2Xd h2(2, 200);
  for (int k = 0; k < 200; ++k) h2.col(k) = Eigen::Vector2d(1, 0) * (k / 100.0 - 1.0) + Eigen::Vector2d(0, 0.5);
  both<double, 2>(h2, {}, Status::Degenerate, "does not excite the y axis");
}

TEST_CASE("a field strength of zero, negative or NaN is refused", "[degenerate]") {
  const auto h = sphere(100, 3);
  TwoStepOptions<double> opt;
  for (double bad : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    opt.field_strength = bad;
    both<double, 3>(h, opt, Status::InvalidFieldStrength, "positive and finite");
  }
}

TEST_CASE("data that do not trace an ellipsoid: not an ellipsoid", "[degenerate]") {
  // Points on the hyperboloid x^2 + y^2 - z^2 = 1: eq. 14 fits k_z < 0.
  Eigen::Matrix3Xd h(3, 400);
  auto rng = magcal::test::seeded(8100, "hyperboloid");
  std::uniform_real_distribution<double> t(-1.5, 1.5), phi(0.0, 6.283185307179586);
  for (int k = 0; k < 400; ++k) {
    const double z = t(rng), r = std::sqrt(1 + z * z), p = phi(rng);
    h.col(k) = Eigen::Vector3d(r * std::cos(p), r * std::sin(p), z);
  }
  both<double, 3>(h, {}, Status::NotAnEllipsoid, "not an ellipsoid");
}

TEST_CASE("values too large for the arithmetic: numerical failure, never NaN", "[degenerate]") {
  const Eigen::Matrix3Xd h = sphere(100, 4) * 1e300;
  both<double, 3>(h, {}, Status::NumericalFailure, "overflow");
  const Eigen::Matrix<float, 3, Eigen::Dynamic> hf = (sphere(100, 5) * 1e25).cast<float>();
  both<float, 3>(hf, {}, Status::NumericalFailure, "overflow");
}

TEST_CASE("to_string names every status", "[status]") {
  CHECK(std::string(to_string(Status::Ok)) == "ok");
  CHECK(std::string(to_string(Status::Degenerate)) == "degenerate");
  CHECK(std::string(to_string(Status::TooFewSamples)) == "too_few_samples");
  CHECK(std::string(to_string(Status::NotAnEllipsoid)) == "not_an_ellipsoid");
}

namespace {
template <int Dim, typename Model>
void check_cloud_refused(double sigma) {
  std::mt19937_64 rng(41);
  std::normal_distribution<double> n(0.0, sigma);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> h(Dim, 2000);
  Eigen::Matrix<double, Dim, 1> at;
  for (int i = 0; i < Dim; ++i) at(i) = 20.0 - 15.0 * i;
  for (Eigen::Index k = 0; k < h.cols(); ++k) {
    h.col(k) = at;
    for (int i = 0; i < Dim; ++i) h(i, k) += n(rng);
  }
  for (const bool given : {false, true}) {
    TwoStepOptions<double> o;
    if (given) o.field_strength = 50.0;
    const auto r = two_step_fit<double, Dim, Model>(h, o);
    INFO("Dim " << Dim << " field " << (given ? "given" : "estimated") << ": " << r.reason());
    CHECK(r.status == Status::Degenerate);
    CHECK(r.why().code == ReasonCode::NoiseCloud);
    CHECK(r.calibration.hard_iron().isZero());
    TwoStepAccumulator<double, Dim, Model> acc;
    for (Eigen::Index k = 0; k < h.cols(); ++k) acc.add(h.col(k));
    const auto s = acc.solve(o);
    INFO("streaming: " << s.reason());
    CHECK(s.status == Status::Degenerate);
    CHECK(s.why().code == ReasonCode::NoiseCloud);
  }
}
}  // namespace

TEST_CASE("a cloud of readings at rest is refused, not fitted by a noise-sized ellipsoid", "[degenerate]") {
  // Before: the full and sphere fits of 2000 readings at one attitude (noise 0.3, |h| ~ 50) were
  // Ok, the hard iron the cloud's centre, R 0.53 with the field estimated (residual 0.40 R).
  check_cloud_refused<3, model::Full>(0.3);
  check_cloud_refused<3, model::Sphere>(0.3);
  check_cloud_refused<2, model::Full>(0.3);
  check_cloud_refused<2, model::Sphere>(0.3);
  // auto_fit and the refinement have no Ok candidate then.
  std::mt19937_64 rng(42);
  std::normal_distribution<double> n(0.0, 0.3);
  Eigen::Matrix3Xd h(3, 2000);
  for (Eigen::Index k = 0; k < h.cols(); ++k) h.col(k) = Eigen::Vector3d(20 + n(rng), -30 + n(rng), 35 + n(rng));
  CHECK_FALSE(auto_fit<double, 3>(h).ok());
  CHECK_FALSE(refined_fit<model::Full>(h).ok());
  // A rotated sensor with 10 % noise on a full sphere keeps its Ok (residual ~0.10 of R).
  auto truth = sim::random_soft_iron_truth<3>(25.0, 0.05, 0.9, 1.1, rng);
  const auto g = sim::readings<double, 3>(truth, 50.0, 5.0, sim::cap_directions(2000, 180.0, rng), rng);
  const auto f = two_step_fit<double, 3, model::Full>(g);
  INFO(f.reason());
  CHECK(f.ok());
}
