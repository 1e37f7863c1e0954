// Tests for include/magcal/swing.hpp: the five-coefficient compass swing (Gebre-Egziabher et
// al., section 2), against constructed deviations and against a simulated level compass with
// hard and soft iron whose true headings are known.
#include "catch.hpp"

#include <magcal/heading.hpp>
#include <magcal/swing.hpp>

#include <cmath>
#include <limits>
#include <random>

namespace {

template <typename S>
Eigen::Matrix<S, 5, 1> coefficients_deg(double a, double b, double c, double d, double e) {
  Eigen::Matrix<S, 5, 1> x;
  x << S(magcal::deg_to_rad(a)), S(magcal::deg_to_rad(b)), S(magcal::deg_to_rad(c)),
      S(magcal::deg_to_rad(d)), S(magcal::deg_to_rad(e));
  return x;
}

// A level two-axis compass: field (H cos psi, -H sin psi) in the body, read as A m + b.
double compass_deg(double psi_deg, double h, const Eigen::Matrix2d& a, const Eigen::Vector2d& b) {
  const double p = magcal::deg_to_rad(psi_deg);
  const Eigen::Vector2d m = a * Eigen::Vector2d(h * std::cos(p), -h * std::sin(p)) + b;
  return magcal::magnetic_heading_deg(m).heading_deg;
}

}  // namespace

TEMPLATE_TEST_CASE("fit_swing recovers the five coefficients of a constructed deviation", "[swing]", float,
                   double) {
  using S = TestType;
  magcal::SwingModel<S> truth;
  truth.coefficients = coefficients_deg<S>(1.5, -2.0, 0.75, 0.5, -0.25);
  // Measured headings every 7.5 degrees, crossing 0/360; the true ones are measured - dpsi.
  const int n = 48;
  Eigen::Matrix<S, Eigen::Dynamic, 1> meas(n), ref(n);
  for (int k = 0; k < n; ++k) {
    meas(k) = S(7.5 * k - 3.0);  // -3 .. 349.5: wraps
    ref(k) = meas(k) - magcal::rad_to_deg(truth.deviation_rad(magcal::deg_to_rad(meas(k))));
  }
  const auto fit = magcal::fit_swing(meas, ref);
  REQUIRE(fit.ok());
  CHECK(fit.samples == n);
  const double tol = std::is_same<S, float>::value ? 2e-6 : 1e-13;
  for (int i = 0; i < 5; ++i)
    CHECK(std::abs(double(fit.model.coefficients(i) - truth.coefficients(i))) < tol);
  CHECK(double(fit.residual_rms_deg) < (std::is_same<S, float>::value ? 1e-3 : 1e-10));
  CHECK(double(fit.largest_gap_deg) <= 8.0);
  // The correction gives the true heading back, in [0, 360).
  for (int k = 0; k < n; ++k) {
    const S c = fit.model.correct_deg(meas(k));
    CHECK(c >= S(0));
    CHECK(c < S(360));
    CHECK(std::abs(double(magcal::angle_diff_deg(c, ref(k)))) < (std::is_same<S, float>::value ? 1e-3 : 1e-10));
  }
}

TEST_CASE("a swing corrects a compass where it was swung, and not where the field differs", "[swing]") {
  // Hard iron 0.04 H and a soft iron with 3 % scale difference and 2 % cross-coupling: a few
  // degrees of deviation, which the five coefficients take out to second order.
  const double h_a = 22500.0;  // nT, the horizontal intensity of the swing's place
  Eigen::Matrix2d a;
  a << 1.02, 0.02, 0.02, 0.99;
  const Eigen::Vector2d b(0.04 * h_a, -0.03 * h_a);
  Eigen::VectorXd meas(36), ref(36);
  for (int k = 0; k < 36; ++k) {
    ref(k) = 10.0 * k;
    meas(k) = compass_deg(ref(k), h_a, a, b);
  }
  const auto fit = magcal::fit_swing(meas, ref);
  REQUIRE(fit.ok());
  auto rms = [&](double h, bool corrected) {
    double ss = 0;
    for (int k = 0; k < 720; ++k) {
      const double psi = 0.5 * k + 0.25;
      const double m = compass_deg(psi, h, a, b);
      const double e = magcal::angle_diff_deg(psi, corrected ? fit.model.correct_deg(m) : m);
      ss += e * e;
    }
    return std::sqrt(ss / 720.0);
  };
  const double raw_a = rms(h_a, false), fit_a = rms(h_a, true);
  INFO("raw " << raw_a << " deg, swung " << fit_a << " deg at the swing's place");
  CHECK(raw_a > 2.0);
  CHECK(fit_a < 0.02 * raw_a);  // second-order terms only
  // Where the horizontal intensity is 0.6 of the swing's (further north), the hard iron's share
  // of the deviation grows by 1 / 0.6 and the coefficients no longer match it.
  const double fit_b = rms(0.6 * h_a, true);
  INFO("swung at A, used where H = 0.6 H_A: " << fit_b << " deg");
  CHECK(fit_b > 10.0 * fit_a);
  CHECK(fit_b > 0.5);
}

TEST_CASE("fit_swing reports input that cannot determine the coefficients", "[swing][bad_input]") {
  Eigen::VectorXd m(8), r(8);
  for (int k = 0; k < 8; ++k) {
    m(k) = 45.0 * k;
    r(k) = m(k) + 1.0;
  }
  CHECK(magcal::fit_swing(m, r).ok());
  // Sizes differ, too few, empty.
  CHECK(magcal::fit_swing(m, Eigen::VectorXd(r.head(7))).status == magcal::Status::TooFewSamples);
  CHECK(magcal::fit_swing(Eigen::VectorXd(m.head(4)), Eigen::VectorXd(r.head(4))).status ==
        magcal::Status::TooFewSamples);
  CHECK(magcal::fit_swing(Eigen::VectorXd(), Eigen::VectorXd()).status == magcal::Status::TooFewSamples);
  // NaN or infinity anywhere.
  for (int which = 0; which < 2; ++which)
    for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
      Eigen::VectorXd m2 = m, r2 = r;
      (which == 0 ? m2 : r2)(3) = bad;
      const auto f = magcal::fit_swing(m2, r2);
      CHECK(f.status == magcal::Status::NonFiniteInput);
      CHECK(f.model.coefficients.isZero());
    }
  // Four distinct headings, repeated: five coefficients are not determined.
  Eigen::VectorXd m4(12), r4(12);
  for (int k = 0; k < 12; ++k) {
    m4(k) = 90.0 * (k % 4);
    r4(k) = m4(k);
  }
  const auto f4 = magcal::fit_swing(m4, r4);
  CHECK(f4.status == magcal::Status::Degenerate);
  CHECK(f4.model.coefficients.allFinite());
  // Every heading within a 45-degree arc.
  Eigen::VectorXd ma(50), ra(50);
  for (int k = 0; k < 50; ++k) {
    ma(k) = 100.0 + 0.9 * k;
    ra(k) = ma(k) - 2.0;
  }
  const auto fa = magcal::fit_swing(ma, ra);
  CHECK(fa.status == magcal::Status::Degenerate);
  CHECK(fa.largest_gap_deg > 300.0);
  // A half circle is enough (the fit then interpolates over the other half).
  Eigen::VectorXd mh(50), rh(50);
  for (int k = 0; k < 50; ++k) {
    mh(k) = 3.6 * k;
    rh(k) = mh(k) - 2.0;
  }
  CHECK(magcal::fit_swing(mh, rh).ok());
}
