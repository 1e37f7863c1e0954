// The magnetometer-to-IMU alignment (alignment.hpp), against truth: the Jacobian against central
// differences (rotation, dip and delay), recovery of a random mount rotation and dip within the
// reported sigmas for float and double, the sigmas against the Monte Carlo spread, a board at a
// right angle plus a small misalignment, the gravity carried by the gyroscope and the delay of
// the magnetometer, the degenerate motions refused with the unobservable direction named, and bad
// input that never crashes or returns NaN.
#include "catch.hpp"
#include "attitude_support.hpp"
#include "test_support.hpp"

#include <magcal/attitude/alignment.hpp>

#include <Eigen/Geometry>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

using namespace magcal;

namespace {

using test::field_n;
using test::kUpN;
using test::random_rotation;
using test::rotation_about;
using test::rotation_error;

using Mat3X = Eigen::Matrix<double, 3, Eigen::Dynamic>;

/// A mount rotation of `min_deg` to `max_deg` about a random axis.
Eigen::Matrix3d random_mount(double min_deg, double max_deg, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> a(min_deg, max_deg);
  return rotation_about(sim::random_unit_vector(rng), deg_to_rad(a(rng)));
}

struct Scene {
  Mat3X mag;   // raw, sensor frame
  Mat3X up;    // accelerometer, body frame (m/s^2)
};

/// Readings for attitudes C_k (body to NED): h = A (R_am' C_k' f_n F) + b + n_m, and the
/// specific force g C_k' up_n + n_a.
template <typename Attitude>
Scene scene(Eigen::Index n, const Calibration<double, 3>& cal, const Eigen::Matrix3d& r_am,
            double dip, double sigma_mag, double sigma_acc, std::mt19937_64& rng, Attitude att) {
  std::normal_distribution<double> g(0.0, 1.0);
  const double field = 50.0, grav = 9.81;
  const Eigen::Matrix3d a = cal.distortion();
  Scene s{Mat3X(3, n), Mat3X(3, n)};
  for (Eigen::Index k = 0; k < n; ++k) {
    const Eigen::Matrix3d c = att(k);
    const Eigen::Vector3d m_cal = r_am.transpose() * (c.transpose() * field_n(dip)) * field;
    s.mag.col(k) = a * m_cal + cal.hard_iron() +
                   sigma_mag * field * Eigen::Vector3d(g(rng), g(rng), g(rng));
    s.up.col(k) = grav * (c.transpose() * kUpN) +
                  sigma_acc * grav * Eigen::Vector3d(g(rng), g(rng), g(rng));
  }
  return s;
}

Calibration<double, 3> random_cal(std::mt19937_64& rng) {
  return sim::random_soft_iron_truth<3>(20.0, 0.1, 0.8, 1.2, rng);
}

double draw_dip(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> d(-70.0, 70.0);
  return deg_to_rad(d(rng));
}

}  // namespace

TEST_CASE("the alignment's Jacobian matches central differences", "[alignment]") {
  auto rng = test::seeded(1200, "alignment jacobian");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = random_mount(3.0, 20.0, rng);
  const double dip = draw_dip(rng);
  // A smooth motion sampled at 100 Hz, so the interpolated gravity has a slope.
  const Eigen::Index n = 200;
  const Eigen::Vector3d w = Eigen::Vector3d(0.7, -0.4, 1.1);
  const Eigen::Matrix3d c0 = random_rotation(rng);
  Eigen::VectorXd time(n);
  for (Eigen::Index k = 0; k < n; ++k) time(k) = 0.01 * double(k);
  auto s = scene(n, cal, r_am, dip, 0.01, 0.01, rng,
                 [&](Eigen::Index k) { return Eigen::Matrix3d(c0 * detail::so3_exp<double>(w * time(k))); });
  detail::AlignmentProblem<double> prob{cal, s.mag, s.up, time, true, 0.05};
  // Away from the truth, with a delay whose interpolation points stay inside one interval.
  const Eigen::Matrix3d r = detail::so3_exp<double>(Eigen::Vector3d(0.05, -0.03, 0.02)) * r_am;
  const double d0 = dip + 0.02, delay = 0.0134, h = 1e-6;
  double worst = 0.0;
  int used = 0;
  for (Eigen::Index k = 0; k < n; ++k) {
    double res = 0.0;
    Eigen::Matrix<double, 5, 1> j;
    if (!prob.residual(k, r, d0, delay, res, &j)) continue;
    ++used;
    for (int p = 0; p < 5; ++p) {
      double rp = 0.0, rm = 0.0;
      if (p < 3) {
        Eigen::Vector3d e = Eigen::Vector3d::Zero();
        e(p) = h;
        REQUIRE(prob.residual(k, detail::so3_exp<double>(e) * r, d0, delay, rp, nullptr));
        REQUIRE(prob.residual(k, detail::so3_exp<double>(-e) * r, d0, delay, rm, nullptr));
      } else if (p == 3) {
        REQUIRE(prob.residual(k, r, d0 + h, delay, rp, nullptr));
        REQUIRE(prob.residual(k, r, d0 - h, delay, rm, nullptr));
      } else {
        REQUIRE(prob.residual(k, r, d0, delay + h, rp, nullptr));
        REQUIRE(prob.residual(k, r, d0, delay - h, rm, nullptr));
      }
      const double fd = (rp - rm) / (2.0 * h);
      worst = std::max(worst, std::abs(fd - j(p)) / std::max(1.0, std::abs(fd)));
    }
  }
  INFO("worst relative difference " << worst << " over " << used << " samples");
  CHECK(used > 180);  // all but those within max_delay of either end
  CHECK(worst < 1e-7);
}

TEMPLATE_TEST_CASE("a random mount rotation and dip are recovered within the reported sigmas",
                   "[alignment]", float, double) {
  using S = TestType;
  auto rng = test::seeded(1210 + sizeof(S), "alignment recovery");
  const double floor = sizeof(S) == 4 ? 2e-4 : 1e-9;  // rad: float's rounding of the sums
  for (int trial = 0; trial < 5; ++trial) {
    const auto cal = random_cal(rng);
    const Eigen::Matrix3d r_am = random_mount(3.0, 20.0, rng);
    const double dip = draw_dip(rng);
    auto s = scene(2000, cal, r_am, dip, 0.005, 0.005, rng,
                   [&](Eigen::Index) { return random_rotation(rng); });
    const Eigen::Matrix<S, 3, Eigen::Dynamic> mag = s.mag.template cast<S>(), up = s.up.template cast<S>();
    const auto r = align<S>(cal.cast<S>(), mag, up);
    INFO("trial " << trial << ": " << r.reason());
    REQUIRE(r.ok());
    REQUIRE(r.covariance_known);
    const Eigen::Vector3d err = rotation_error(r.rotation.template cast<double>(), r_am);
    const Eigen::Vector3d sig = r.rotation_sigma_rad().template cast<double>();
    INFO("error (deg) " << rad_to_deg(err.norm()) << ", sigmas (deg) " << rad_to_deg(sig.x())
                        << " " << rad_to_deg(sig.y()) << " " << rad_to_deg(sig.z()));
    for (int i = 0; i < 3; ++i) CHECK(std::abs(err(i)) <= 4.5 * sig(i) + floor);
    CHECK(std::abs(double(r.dip_rad) - dip) <= 4.5 * double(r.dip_sigma_rad()) + floor);
    // The sigmas are of the order the noise implies (about 0.007 rad per sample over 2000).
    CHECK(sig.maxCoeff() < 1e-3);
    CHECK(sig.minCoeff() > 5e-5);
    CHECK(r.excitation > 0.3);
    // The aligned calibration gives the field in the body frame: the dip invariant holds.
    double worst = 0.0;
    for (Eigen::Index k = 0; k < 50; ++k) {
      const Eigen::Vector3d m = r.calibration.apply(mag.col(k)).template cast<double>().normalized();
      const Eigen::Vector3d u = s.up.col(k).normalized();
      worst = std::max(worst, std::abs(u.dot(m) + std::sin(dip)));
    }
    CHECK(worst < 0.05);  // 7 sigma of one sample's noise
    CHECK(r.calibration.model() == Model::Aligned);
    CHECK((r.calibration.hard_iron().template cast<double>() - cal.hard_iron()).norm() < 1e-4);
  }
}

TEST_CASE("the reported sigmas match the Monte Carlo spread of the estimates", "[alignment]") {
  auto rng = test::seeded(1220, "alignment monte carlo");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = random_mount(5.0, 15.0, rng);
  const double dip = deg_to_rad(60.0);
  // z = error / reported sigma, per axis and for the dip: mean square about 1.
  double z2 = 0.0;
  int nz = 0;
  const int trials = 150;
  for (int t = 0; t < trials; ++t) {
    auto s = scene(400, cal, r_am, dip, 0.01, 0.01, rng,
                   [&](Eigen::Index) { return random_rotation(rng); });
    const auto r = align<double>(cal, s.mag, s.up);
    REQUIRE(r.ok());
    const Eigen::Vector3d err = rotation_error(r.rotation, r_am);
    const Eigen::Vector3d sig = r.rotation_sigma_rad();
    for (int i = 0; i < 3; ++i) {
      z2 += (err(i) / sig(i)) * (err(i) / sig(i));
      ++nz;
    }
    z2 += std::pow((r.dip_rad - dip) / r.dip_sigma_rad(), 2);
    ++nz;
  }
  const double mean_z2 = z2 / double(nz);
  INFO("mean squared error over reported variance " << mean_z2 << " over " << nz);
  // 600 draws of chi-square(1): the mean's standard deviation is sqrt(2 / 600) = 0.06.
  CHECK(mean_z2 > 0.75);
  CHECK(mean_z2 < 1.3);
}

TEST_CASE("a board at a right angle plus a small misalignment is found without a hint",
          "[alignment]") {
  auto rng = test::seeded(1230, "alignment right angle");
  for (int i : {5, 13, 22}) {
    const auto cal = random_cal(rng);
    const Eigen::Matrix3d r_am =
        random_mount(5.0, 25.0, rng) * detail::right_angle_rotation<double>(i);
    const double dip = draw_dip(rng);
    auto s = scene(1000, cal, r_am, dip, 0.005, 0.005, rng,
                   [&](Eigen::Index) { return random_rotation(rng); });
    const auto r = align<double>(cal, s.mag, s.up);
    INFO(r.reason());
    REQUIRE(r.ok());
    const Eigen::Vector3d err = rotation_error(r.rotation, r_am);
    CHECK(err.norm() < 5.0 * r.rotation_sigma_rad().norm());
    // Started at the identity instead, the iteration may end elsewhere; the search is what finds it.
  }
}

TEST_CASE("motion that does not determine the alignment is refused and the blind direction "
          "named",
          "[alignment]") {
  auto rng = test::seeded(1240, "alignment degenerate");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = random_mount(5.0, 15.0, rng);
  const double dip = deg_to_rad(55.0);
  std::uniform_real_distribution<double> ang(-pi<double>, pi<double>);
  const Eigen::Matrix3d tilt = rotation_about(Eigen::Vector3d(1.0, 0.3, 0.0), 0.4);

  SECTION("rotation about the vertical only: one gravity direction in the body") {
    // C_k = Rz(psi_k) C0: the body sees gravity along C0' up_n in every sample.
    auto s = scene(1000, cal, r_am, dip, 0.003, 0.003, rng, [&](Eigen::Index) {
      return Eigen::Matrix3d(rotation_about(Eigen::Vector3d::UnitZ(), ang(rng)) * tilt);
    });
    const auto r = align<double>(cal, s.mag, s.up);
    INFO(r.reason());
    CHECK(r.status == Status::Degenerate);
    CHECK(r.why().code == AlignmentCode::Degenerate);
    CHECK(!r.covariance_known);
    CHECK(r.excitation < 0.05);
    const Eigen::Vector3d up_b = (tilt.transpose() * kUpN).normalized();
    // The blind direction is the rotation about gravity (in the body), with no dip in it.
    const Eigen::Vector3d axis = r.weakest.head<3>().normalized();
    CHECK(std::abs(axis.dot(up_b)) > 0.99);
    CHECK(std::abs(r.weakest(3)) < 0.1);
    CHECK(std::string(r.reason()).find("do not determine") != std::string::npos);
    CHECK(r.rotation.allFinite());
    CHECK(std::isfinite(r.dip_rad));
  }
  SECTION("rotation about one tilted body axis: that rotation traded against the dip") {
    const Eigen::Vector3d a = Eigen::Vector3d(0.3, -0.5, 0.8).normalized();  // body axis
    const Eigen::Matrix3d c0 = random_rotation(rng);
    auto s = scene(1000, cal, r_am, dip, 0.003, 0.003, rng, [&](Eigen::Index) {
      return Eigen::Matrix3d(c0 * rotation_about(a, ang(rng)));
    });
    const auto r = align<double>(cal, s.mag, s.up);
    INFO(r.reason());
    CHECK(r.status == Status::Degenerate);
    const Eigen::Vector3d axis = r.weakest.head<3>().normalized();
    CHECK(std::abs(axis.dot(a)) > 0.99);
  }
  SECTION("one attitude") {
    const Eigen::Matrix3d c0 = random_rotation(rng);
    auto s = scene(500, cal, r_am, dip, 0.003, 0.003, rng, [&](Eigen::Index) { return c0; });
    const auto r = align<double>(cal, s.mag, s.up);
    INFO(r.reason());
    CHECK(r.status == Status::Degenerate);
    CHECK(r.excitation < 0.05);
  }
  SECTION("few, noisy samples: the estimate is kept but called uncertain") {
    auto s = scene(20, cal, r_am, dip, 0.1, 0.1, rng,
                   [&](Eigen::Index) { return random_rotation(rng); });
    const auto r = align<double>(cal, s.mag, s.up);
    INFO(r.reason());
    CHECK(r.status == Status::Degenerate);
    CHECK(r.why().code == AlignmentCode::Uncertain);
    CHECK(r.covariance_known);
    CHECK(r.rotation_sigma_rad().maxCoeff() > deg_to_rad(1.0));
    CHECK(std::string(r.reason()).find("determined only to") != std::string::npos);
  }
  SECTION("rotations about two axes determine it") {
    auto s = scene(1000, cal, r_am, dip, 0.003, 0.003, rng, [&](Eigen::Index k) {
      return Eigen::Matrix3d(k % 2 ? rotation_about(Eigen::Vector3d::UnitZ(), ang(rng)) * tilt
                                   : rotation_about(Eigen::Vector3d::UnitX(), ang(rng)));
    });
    const auto r = align<double>(cal, s.mag, s.up);
    INFO(r.reason());
    CHECK(r.ok());
    CHECK(rotation_error(r.rotation, r_am).norm() < 5.0 * r.rotation_sigma_rad().norm());
  }
}

TEST_CASE("the gyroscope carries gravity through the motion and the magnetometer's delay is "
          "estimated",
          "[alignment]") {
  auto rng = test::seeded(1250, "alignment gyro and delay");
  std::normal_distribution<double> g(0.0, 1.0);
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = random_mount(5.0, 15.0, rng);
  const double dip = deg_to_rad(65.0), field = 50.0, grav = 9.81, delay_true = 0.02;
  // 4 s of smooth rotation then 1 s at rest, repeated; integrated at 1 kHz, sampled at 100 Hz.
  auto gate = [](double t) {
    const double p = std::fmod(t, 5.0);
    return p < 4.0 ? std::pow(std::sin(pi<double> * p / 4.0), 2) : 0.0;
  };
  auto rate = [&](double t) -> Eigen::Vector3d {
    return Eigen::Vector3d(1.2 * std::sin(0.9 * t + 0.3), 1.0 * std::sin(1.3 * t + 1.1),
                           1.4 * std::sin(0.7 * t + 2.0)) *
           gate(t);
  };
  const double h = 0.001, duration = 60.0;
  const int steps = int(duration / h), every = 10;
  const Eigen::Index n = steps / every;
  std::vector<Eigen::Matrix3d> c(static_cast<std::size_t>(steps + 1));
  c[0] = random_rotation(rng);
  for (int j = 0; j < steps; ++j)
    c[static_cast<std::size_t>(j + 1)] =
        c[static_cast<std::size_t>(j)] * detail::so3_exp<double>(rate((j + 0.5) * h) * h);
  const int lag = int(std::lround(delay_true / h));
  Mat3X mag(3, n), acc(3, n), gyr(3, n), up_true(3, n);
  Eigen::VectorXd time(n);
  const Eigen::Vector3d bias(0.004, -0.003, 0.005);
  const Eigen::Matrix3d a = cal.distortion();
  for (Eigen::Index k = 0; k < n; ++k) {
    const int j = int(k) * every;
    const double t = j * h;
    time(k) = t;
    const Eigen::Matrix3d& ck = c[static_cast<std::size_t>(j)];
    const Eigen::Matrix3d& cm = c[static_cast<std::size_t>(std::max(0, j - lag))];
    up_true.col(k) = ck.transpose() * kUpN;
    const Eigen::Vector3d lin = 0.8 * gate(t) * gate(t) * Eigen::Vector3d(std::sin(3 * t), std::cos(2 * t), std::sin(5 * t));
    acc.col(k) = grav * up_true.col(k) + lin + 0.02 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    gyr.col(k) = rate(t) + bias + 0.003 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    mag.col(k) = a * (r_am.transpose() * (cm.transpose() * field_n(dip)) * field) +
                 cal.hard_iron() + 0.1 * Eigen::Vector3d(g(rng), g(rng), g(rng));
  }
  AlignmentOptions<double> o;
  Mat3X up(3, n);
  const auto sel = track_gravity<double>(acc, gyr, time, o, up);
  INFO("quasi-static samples " << sel.count << ", |g| " << sel.gravity);
  CHECK(sel.count > 500);
  CHECK(sel.count < n / 2);
  CHECK(std::abs(sel.gravity - grav) < 0.05);
  double worst = 0.0, sum2 = 0.0;
  Eigen::Index tracked = 0;
  for (Eigen::Index k = 0; k < n; ++k) {
    if (up.col(k).squaredNorm() == 0.0) continue;
    ++tracked;
    const double e = std::acos(std::min(1.0, up.col(k).dot(up_true.col(k))));
    worst = std::max(worst, e);
    sum2 += e * e;
  }
  INFO("tracked " << tracked << " of " << n << ", error RMS " << rad_to_deg(std::sqrt(sum2 / double(tracked)))
                  << " deg, worst " << rad_to_deg(worst) << " deg");
  CHECK(tracked == n);
  CHECK(std::sqrt(sum2 / double(tracked)) < deg_to_rad(0.5));
  CHECK(worst < deg_to_rad(2.0));

  // Without the delay, the motion turns it into error; with it, the delay and rotation are found.
  const auto plain = align<double>(cal, mag, up, o, time);
  REQUIRE(plain.ok());
  o.estimate_delay = true;
  const auto r = align<double>(cal, mag, up, o, time);
  INFO(r.reason());
  REQUIRE(r.ok());
  INFO("delay " << r.delay_s << " +- " << r.delay_sigma_s() << " s");
  // The floor: the tracked gravity's own error (above) biases the delay and is not in its sigma;
  // measured 0.1 ms with x86-64's draws of this seed and 1.5 ms with armhf's (other libm, other
  // samples), against the 10 ms sample period. 2 ms still tells a 20 ms delay from none.
  CHECK(std::abs(r.delay_s - delay_true) <= 4.0 * r.delay_sigma_s() + 2e-3);
  CHECK(r.delay_sigma_s() < 0.003);
  CHECK(r.delay_sigma_s() > 0.0);
  const Eigen::Vector3d err = rotation_error(r.rotation, r_am);
  // The floor: the tracked gravity's own error (above), which the sigmas do not model.
  for (int i = 0; i < 3; ++i) CHECK(std::abs(err(i)) <= 4.5 * r.rotation_sigma_rad()(i) + deg_to_rad(0.2));
  CHECK(r.residual_rms < plain.residual_rms);
  // The same through the whole chain (accelerometer, gyroscope, time).
  const auto chain = align_with_imu<double>(cal, mag, acc, gyr, time, o);
  REQUIRE(chain.ok());
  CHECK(std::abs(chain.delay_s - r.delay_s) < 1e-12);
  // A gravity track with gaps (carried at most 1 s from a rest, so the middle 2 s of every
  // 4 s of motion have none, as in the BROAD recordings): the sample set must not change with
  // the delay, and an Ok must be at the minimum (the fit once stopped after one damped step).
  {
    AlignmentOptions<double> og = o;
    og.max_carry_s = 1.0;
    Mat3X gappy(3, n);
    track_gravity<double>(acc, gyr, time, og, gappy);
    Eigen::Index missing = 0;
    for (Eigen::Index k = 0; k < n; ++k) missing += gappy.col(k).squaredNorm() == 0.0;
    INFO("samples without gravity " << missing << " of " << n);
    CHECK(missing > n / 10);
    // The samples that take part do not depend on the delay: the cost is one function of it.
    const detail::AlignmentProblem<double> prob{cal, mag, gappy, time, true, og.max_delay_s};
    const Eigen::Matrix3d r0 = Eigen::Matrix3d::Identity();
    const auto used_at = [&](double d) { return prob.evaluate(r0, dip, d, false).used; };
    CHECK(used_at(0.0) == used_at(0.6 * og.max_delay_s));
    CHECK(used_at(0.0) == used_at(-0.6 * og.max_delay_s));
    CHECK(used_at(0.0) == used_at(0.999 * og.max_delay_s));
    const auto q = align<double>(cal, mag, gappy, og, time);
    INFO(q.reason());
    REQUIRE(q.ok());
    INFO("delay " << q.delay_s << " +- " << q.delay_sigma_s() << " s, " << q.iterations
                  << " iterations, Newton step " << q.newton_step_sigma << " sigma");
    CHECK(q.iterations > 1);
    CHECK(q.newton_step_sigma <= kAlignmentConvergedSigma<double>);
    CHECK(std::abs(q.delay_s - delay_true) <= 4.0 * q.delay_sigma_s() + 2e-3);
    const Eigen::Vector3d eq = rotation_error(q.rotation, r_am);
    for (int i = 0; i < 3; ++i) CHECK(std::abs(eq(i)) <= 4.5 * q.rotation_sigma_rad()(i) + deg_to_rad(0.2));
  }
  // The quasi-static samples alone (no gyroscope): fewer samples, no delay to see at rest.
  Mat3X still(3, n);
  quasi_static_up<double>(acc, gyr, o, still);
  o.estimate_delay = false;
  const auto stat = align<double>(cal, mag, still, o);
  INFO(stat.reason());
  REQUIRE(stat.ok());
  CHECK(stat.samples == sel.count);
  const Eigen::Vector3d err_s = rotation_error(stat.rotation, r_am);
  for (int i = 0; i < 3; ++i)
    CHECK(std::abs(err_s(i)) <= 4.5 * stat.rotation_sigma_rad()(i) + deg_to_rad(0.2));
}

TEST_CASE("bad input to the alignment never crashes and never gives NaN", "[alignment]") {
  auto rng = test::seeded(1260, "alignment bad input");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = random_mount(5.0, 15.0, rng);
  auto s = scene(300, cal, r_am, 0.9, 0.005, 0.005, rng,
                 [&](Eigen::Index) { return random_rotation(rng); });
  auto finite = [](const AlignmentResult<double>& r) {
    return r.rotation.allFinite() && std::isfinite(r.dip_rad) && r.covariance.allFinite() &&
           r.calibration.correction().allFinite() && std::string(r.reason()).size() > 0;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  SECTION("a few NaN samples are skipped") {
    s.mag(1, 3) = nan;
    s.up(0, 7) = nan;
    s.up.col(9).setZero();
    const auto r = align<double>(cal, s.mag, s.up);
    CHECK(r.ok());
    CHECK(r.rejected == 3);
    CHECK(r.samples == 297);
  }
  SECTION("all NaN") {
    s.mag.setConstant(nan);
    const auto r = align<double>(cal, s.mag, s.up);
    CHECK(r.status == Status::TooFewSamples);
    CHECK(finite(r));
  }
  SECTION("empty") {
    const Mat3X e(3, 0);
    const auto r = align<double>(cal, e, e);
    CHECK(r.status == Status::TooFewSamples);
    CHECK(finite(r));
    Mat3X up0(3, 0);
    CHECK(track_gravity<double>(e, e, Eigen::VectorXd(), AlignmentOptions<double>{}, up0).count == 0);
  }
  SECTION("mismatched lengths") {
    const Mat3X shorter = s.up.leftCols(200);
    const auto r = align<double>(cal, s.mag, shorter);
    CHECK(r.status == Status::InvalidOption);
    CHECK(r.why().code == AlignmentCode::SizeMismatch);
    CHECK(finite(r));
    const auto c = align_with_imu<double>(cal, s.mag, shorter, Mat3X(3, 0), Eigen::VectorXd());
    CHECK(c.why().code == AlignmentCode::SizeMismatch);
    AlignmentOptions<double> o;
    o.estimate_delay = true;
    const auto d = align<double>(cal, s.mag, s.up, o, Eigen::VectorXd::LinSpaced(10, 0.0, 1.0));
    CHECK(d.why().code == AlignmentCode::NoTime);
    Eigen::VectorXd back = Eigen::VectorXd::LinSpaced(300, 0.0, 3.0);
    back(100) = back(99);
    CHECK(align<double>(cal, s.mag, s.up, o, back).why().code == AlignmentCode::NoTime);
  }
  SECTION("a non-finite calibration or option") {
    const Calibration<double, 3> bad(Eigen::Vector3d(nan, 0, 0), Eigen::Matrix3d::Identity());
    const auto r = align<double>(bad, s.mag, s.up);
    CHECK(r.status == Status::NonFiniteInput);
    CHECK(finite(r));
    AlignmentOptions<double> o;
    o.min_excitation = 1.0;
    CHECK(align<double>(cal, s.mag, s.up, o).why().code == AlignmentCode::InvalidOption);
    o = {};
    o.gravity = nan;
    CHECK(align<double>(cal, s.mag, s.up, o).status == Status::InvalidOption);
    o = {};
    o.initial_rotation = 2.0 * Eigen::Matrix3d::Identity();
    o.search_start = false;
    const auto q = align<double>(cal, s.mag, s.up, o);
    CHECK(q.why().code == AlignmentCode::InvalidOption);
    CHECK(std::string(q.reason()).find("initial_rotation") != std::string::npos);
  }
  SECTION("a zero calibration: every field is zero") {
    const Calibration<double, 3> zero(Eigen::Vector3d::Zero(), Eigen::Matrix3d::Zero());
    const auto r = align<double>(zero, s.mag, s.up);
    CHECK(r.status == Status::TooFewSamples);
    CHECK(finite(r));
  }
  SECTION("the field along gravity (at a magnetic pole)") {
    auto p = scene(300, cal, r_am, pi<double> / 2, 0.0, 0.0, rng,
                   [&](Eigen::Index) { return random_rotation(rng); });
    // Without an expected dip so steep a dip is refused (NearPole: see the next test case).
    const auto unreferenced = align<double>(cal, p.mag, p.up);
    INFO(unreferenced.reason());
    CHECK(unreferenced.status == Status::Degenerate);
    CHECK(unreferenced.why().code == AlignmentCode::NearPole);
    CHECK(std::abs(rad_to_deg(unreferenced.dip_rad) - 90.0) < 0.5);
    AlignmentOptions<double> o;
    o.expected_dip_rad = pi<double> / 2;  // the place is known to be at the pole
    const auto r = align<double>(cal, p.mag, p.up, o);
    INFO(r.reason());
    CHECK(finite(r));
    // Each sample then gives v_k = -u_k, a full direction pair, so the rotation is determined
    // (Wahba's problem), though to second order only: dr/dphi = v x u vanishes at the solution,
    // and the iteration creeps (NotConverged, with the exact rotation). Not refused either way.
    CHECK((r.status == Status::Ok || r.status == Status::NotConverged));
    CHECK(rad_to_deg(rotation_error(r.rotation, r_am).norm()) < 0.5);
    INFO("error " << rad_to_deg(rotation_error(r.rotation, r_am).norm()) << " deg, dip "
                  << rad_to_deg(r.dip_rad) << " deg");
    CHECK(std::abs(rad_to_deg(r.dip_rad) - 90.0) < 0.5);
  }
}

TEST_CASE("an alignment stopped away from its minimum is not Ok", "[alignment]") {
  auto rng = test::seeded(1280, "alignment stopped early");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = random_mount(10.0, 20.0, rng);
  auto s = scene(400, cal, r_am, deg_to_rad(60.0), 0.01, 0.01, rng,
                 [&](Eigen::Index) { return random_rotation(rng); });
  AlignmentOptions<double> o;
  o.search_start = false;  // from the identity, 10-20 degrees away
  const auto full = align<double>(cal, s.mag, s.up, o);
  INFO(full.reason());
  REQUIRE(full.ok());
  CHECK(full.newton_step_sigma <= kAlignmentConvergedSigma<double>);
  // A cost tolerance that stops after the first step that lowers the cost at all: the estimate
  // is then degrees from the minimum, hundreds of its sigmas, and must say so.
  o.cost_tolerance = 0.999999;
  const auto early = align<double>(cal, s.mag, s.up, o);
  INFO(early.reason() << "; Newton step " << early.newton_step_sigma << " sigma");
  CHECK(early.termination == Termination::CostTolerance);
  CHECK(early.status == Status::NotConverged);
  CHECK(early.why().code == AlignmentCode::NotConverged);
  CHECK(early.newton_step_sigma > 1.0);
  CHECK(std::string(early.reason()).find("Gauss-Newton step left") != std::string::npos);
}

TEST_CASE("a steep dip with no expected dip is refused: a spin about one axis slides there",
          "[alignment]") {
  auto rng = test::seeded(1290, "alignment near pole");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = random_mount(5.0, 10.0, rng);
  const double dip = deg_to_rad(55.0);
  // A spin about the body z axis alone, tilted 50 deg: the rotation about z is traded against the
  // dip along a valley of equally good fits; with noise the cost falls along it towards the
  // vertical (the residual's noise scales with cos I), where each sample's magnetic east is
  // mostly noise and the excitation looks healthy.
  const Eigen::Matrix3d tilt = rotation_about(Eigen::Vector3d(1.0, 0.3, 0.0), deg_to_rad(50.0));
  const auto s = scene(1500, cal, r_am, dip, 0.005, 0.005, rng, [&](Eigen::Index k) {
    const double a = 2.0 * pi<double> * double(k % 500) / 500.0;
    return Eigen::Matrix3d(tilt * rotation_about(Eigen::Vector3d::UnitZ(), a));
  });
  const auto r = align<double>(cal, s.mag, s.up);
  INFO(r.reason() << "; dip " << rad_to_deg(r.dip_rad) << " deg, excitation " << r.excitation
                  << ", rotation error " << rad_to_deg(rotation_error(r.rotation, r_am).norm()) << " deg");
  CHECK(r.status == Status::Degenerate);
  CHECK(r.why().code == AlignmentCode::NearPole);
  CHECK(std::abs(rad_to_deg(r.dip_rad)) > 85.0);
  CHECK(std::string(r.reason()).find("steeper than 85.00 deg") != std::string::npos);
  CHECK(r.rotation.allFinite());
  CHECK(r.covariance.allFinite());
  // With the check off, every other test passes this estimate (the excitation and the sigmas
  // look healthy), yet its rotation and dip are far from the truth: what the check is for.
  AlignmentOptions<double> off;
  off.max_dip_unreferenced_rad = pi<double> / 2;
  const auto unchecked = align<double>(cal, s.mag, s.up, off);
  INFO("unchecked: " << unchecked.reason());
  CHECK(unchecked.ok());
  CHECK(unchecked.excitation > 0.05);
  CHECK(unchecked.rotation_sigma_rad().maxCoeff() < deg_to_rad(1.0));
  CHECK(rad_to_deg(rotation_error(unchecked.rotation, r_am).norm()) > 5.0);
  CHECK(std::abs(unchecked.dip_rad - dip) > deg_to_rad(20.0));
  // The expected dip refuses it too (DipImplausible), as the CLI does with --location.
  AlignmentOptions<double> placed;
  placed.expected_dip_rad = dip;
  CHECK(align<double>(cal, s.mag, s.up, placed).why().code == AlignmentCode::DipImplausible);
  // A second rotation axis determines the alignment: the same dip is then accepted (Ok), and the
  // check does not fire at ordinary dips.
  const auto rich = scene(1500, cal, r_am, dip, 0.005, 0.005, rng,
                          [&](Eigen::Index) { return random_rotation(rng); });
  const auto good = align<double>(cal, rich.mag, rich.up);
  INFO("rich: " << good.reason());
  CHECK(good.ok());
  CHECK(rad_to_deg(rotation_error(good.rotation, r_am).norm()) < 0.5);
  // The option's range: (0, pi/2].
  for (const double bad : {0.0, -0.1, pi<double> / 2 + 1e-6, std::numeric_limits<double>::quiet_NaN()}) {
    AlignmentOptions<double> o;
    o.max_dip_unreferenced_rad = bad;
    const auto q = align<double>(cal, rich.mag, rich.up, o);
    CHECK(q.why().code == AlignmentCode::InvalidOption);
    CHECK(std::string(q.reason()).find("max_dip_unreferenced_rad") != std::string::npos);
  }
}

TEST_CASE("a dip far from the one expected at the place is refused", "[alignment]") {
  auto rng = test::seeded(1270, "alignment dip plausibility");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = random_mount(3.0, 20.0, rng);
  const double dip = deg_to_rad(65.0);
  auto s = scene(400, cal, r_am, dip, 0.01, 0.01, rng, [&](Eigen::Index) { return random_rotation(rng); });
  AlignmentOptions<double> o;
  o.expected_dip_rad = deg_to_rad(62.0);  // the model's dip there; the local field is 3 deg off
  const auto near = align<double>(cal, s.mag, s.up, o);
  INFO(near.reason());
  REQUIRE(near.ok());
  CHECK(std::abs(near.dip_rad - dip) <= 4.0 * near.dip_sigma_rad() + 1e-9);
  o.expected_dip_rad = deg_to_rad(50.0);  // the wrong place: 15 deg off, beyond the 5 allowed
  const auto far = align<double>(cal, s.mag, s.up, o);
  INFO(far.reason());
  CHECK(far.status == Status::Degenerate);
  CHECK(far.why().code == AlignmentCode::DipImplausible);
  CHECK(std::string(far.reason()).find("deg from the 50.00 deg expected (more than 5.00)") != std::string::npos);
  CHECK(std::abs(far.dip_rad - near.dip_rad) < 1e-12);  // the estimate is kept, and said to be wrong
  o.max_dip_error_rad = deg_to_rad(20.0);
  CHECK(align<double>(cal, s.mag, s.up, o).ok());
  o.max_dip_error_rad = -1.0;
  CHECK(align<double>(cal, s.mag, s.up, o).why().code == AlignmentCode::InvalidOption);
  o.max_dip_error_rad = deg_to_rad(5.0);
  o.expected_dip_rad = 2.0;  // beyond the vertical
  const auto bad = align<double>(cal, s.mag, s.up, o);
  CHECK(bad.why().code == AlignmentCode::InvalidOption);
  CHECK(std::string(bad.reason()).find("expected_dip_rad") != std::string::npos);
}
