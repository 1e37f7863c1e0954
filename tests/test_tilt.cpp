// The tilt smoother (tilt.hpp) against truth: a simulated hand-held log (rest, 34 s of motion at
// 1-3 rad/s with 1-3 m/s^2 of zero-mean linear acceleration, rest), a gyroscope with a bias of
// 0.01 rad/s per axis and noise. The smoothed gravity direction is checked against the true one
// (RMS error far below the raw accelerometer's and below track_gravity()'s, the forward pass
// alone worse than the smoother), the bias recovered from the initial rest, the alignment with
// the smoothed gravity against a known mount rotation (better than with track_gravity()), and
// bad input (each case its status, never NaN).
#include "catch.hpp"
#include "attitude_support.hpp"
#include "test_support.hpp"

#include <magcal/attitude/alignment.hpp>
#include <magcal/attitude/tilt.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

using namespace magcal;

namespace {

using test::field_n;
using test::kUpN;
using test::rotation_error;

using Mat3X = Eigen::Matrix<double, 3, Eigen::Dynamic>;


struct Log {
  Mat3X acc, gyr, mag, up_true;
  Eigen::VectorXd time;
  std::vector<bool> moving;
  Eigen::Vector3d bias;
  Calibration<double, 3> cal;
  Eigen::Matrix3d r_am;
  double dip;
};

/// 3 s at rest, 34 s of hand-like motion, 3 s at rest; integrated at 1 kHz, sampled at 100 Hz.
/// Body rate: three incommensurate sinusoids per axis, 1-3 rad/s; linear acceleration: the second
/// derivative of a displacement of a few cm (zero-mean), 1-3 m/s^2, in the NED frame. The
/// magnetometer reads the field `delay_s` late through a soft-iron distortion and the mount r_am.
Log simulate(std::uint64_t seed, double delay_s) {
  auto rng = test::seeded(seed, "tilt smoother: simulated hand-held log");
  std::normal_distribution<double> g(0.0, 1.0);
  Log s;
  s.cal = sim::random_soft_iron_truth<3>(20.0, 0.1, 0.8, 1.2, rng);
  s.r_am = Eigen::AngleAxisd(deg_to_rad(8.0), Eigen::Vector3d(0.3, -0.5, 0.8).normalized())
               .toRotationMatrix();
  s.dip = deg_to_rad(65.0);
  s.bias = Eigen::Vector3d(0.01, -0.01, 0.01);
  const double rest = 3.0, motion = 34.0, duration = 2 * rest + motion, grav = 9.81, field = 50.0;
  auto gate = [&](double t) {  // 0 at rest, ramps over 1 s
    const double a = std::clamp(t - rest, 0.0, 1.0), b = std::clamp(rest + motion - t, 0.0, 1.0);
    return std::pow(std::sin(pi<double> / 2 * std::min(a, b)), 2);
  };
  auto rate = [&](double t) -> Eigen::Vector3d {
    return gate(t) * Eigen::Vector3d(1.6 * std::sin(1.9 * t + 0.3) + 0.8 * std::sin(4.1 * t),
                                     1.4 * std::sin(2.3 * t + 1.1) + 0.9 * std::sin(3.7 * t + 2.0),
                                     1.5 * std::sin(1.7 * t + 2.0) + 0.7 * std::sin(4.9 * t + 0.5));
  };
  auto lin = [&](double t) -> Eigen::Vector3d {  // NED, m/s^2
    return gate(t) * Eigen::Vector3d(1.5 * std::sin(3.1 * t) + 0.8 * std::sin(5.3 * t + 1.0),
                                     1.3 * std::sin(2.7 * t + 0.4) + 0.9 * std::sin(6.1 * t),
                                     1.2 * std::sin(3.5 * t + 2.2) + 0.7 * std::sin(4.7 * t + 0.2));
  };
  const double h = 0.001;
  const int steps = int(duration / h), every = 10, lag = int(std::lround(delay_s / h));
  const Eigen::Index n = steps / every;
  std::vector<Eigen::Matrix3d> c(static_cast<std::size_t>(steps + 1));
  c[0] = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 0.5).normalized()).toRotationMatrix();
  for (int j = 0; j < steps; ++j)
    c[static_cast<std::size_t>(j + 1)] =
        c[static_cast<std::size_t>(j)] * detail::so3_exp<double>(rate((j + 0.5) * h) * h);
  s.acc.resize(3, n);
  s.gyr.resize(3, n);
  s.mag.resize(3, n);
  s.up_true.resize(3, n);
  s.time.resize(n);
  const Eigen::Matrix3d a = s.cal.distortion();
  for (Eigen::Index k = 0; k < n; ++k) {
    const int j = int(k) * every;
    const double t = j * h;
    s.time(k) = t;
    const Eigen::Matrix3d& ck = c[static_cast<std::size_t>(j)];
    const Eigen::Matrix3d& cm = c[static_cast<std::size_t>(std::max(0, j - lag))];
    s.up_true.col(k) = ck.transpose() * kUpN;
    s.moving.push_back(gate(t) > 0.0);
    // Specific force: C' (a_lin - g_n), g_n = (0, 0, g) down.
    s.acc.col(k) = ck.transpose() * (lin(t) + grav * kUpN) +
                   0.05 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    s.gyr.col(k) = rate(t) + s.bias + 0.005 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    s.mag.col(k) = a * (s.r_am.transpose() * (cm.transpose() * field_n(s.dip)) * field) +
                   s.cal.hard_iron() + 0.1 * Eigen::Vector3d(g(rng), g(rng), g(rng));
  }
  return s;
}

struct Err {
  double rms_deg = 0, worst_deg = 0;
  Eigen::Index used = 0;
};

/// Angle between estimated and true up over the moving samples that have an estimate.
Err up_error(const Log& s, const Mat3X& up) {
  Err e;
  double sum2 = 0;
  for (Eigen::Index k = 0; k < up.cols(); ++k) {
    if (!s.moving[static_cast<std::size_t>(k)] || !(up.col(k).squaredNorm() > 0)) continue;
    const Eigen::Vector3d u = up.col(k).normalized();
    const double d = rad_to_deg(std::atan2(u.cross(s.up_true.col(k)).norm(), u.dot(s.up_true.col(k))));
    sum2 += d * d;
    e.worst_deg = std::max(e.worst_deg, d);
    ++e.used;
  }
  e.rms_deg = e.used ? std::sqrt(sum2 / double(e.used)) : 0.0;
  return e;
}

}  // namespace

TEST_CASE("the tilt smoother follows gravity through hand-held motion", "[tilt]") {
  const Log s = simulate(1310, 0.0);
  const Eigen::Index n = s.acc.cols();
  Mat3X raw(3, n), tracked(3, n), carried_all(3, n), smoothed(3, n), forward(3, n), nobias(3, n);
  for (Eigen::Index k = 0; k < n; ++k) raw.col(k) = s.acc.col(k).normalized();
  AlignmentOptions<double> ao;
  track_gravity<double>(s.acc, s.gyr, s.time, ao, tracked);
  AlignmentOptions<double> ao_all = ao;
  ao_all.max_carry_s = 1e9;  // carried through the whole motion
  track_gravity<double>(s.acc, s.gyr, s.time, ao_all, carried_all);
  TiltOptions<double> o;
  const auto r = smooth_gravity<double>(s.acc, s.gyr, s.time, o, smoothed);
  INFO(r.reason);
  REQUIRE(r.ok());
  TiltOptions<double> of = o;
  of.smooth = false;
  REQUIRE(smooth_gravity<double>(s.acc, s.gyr, s.time, of, forward).ok());
  TiltOptions<double> onb = o;
  onb.estimate_bias = false;
  const auto rnb = smooth_gravity<double>(s.acc, s.gyr, s.time, onb, nobias);
  REQUIRE(rnb.ok());

  const Err e_raw = up_error(s, raw), e_track = up_error(s, tracked),
            e_all = up_error(s, carried_all), e_s = up_error(s, smoothed),
            e_f = up_error(s, forward), e_nb = up_error(s, nobias);
  std::printf("tilt, moving samples (%lld): up error RMS / worst (deg)\n"
              "  raw accelerometer          %6.2f / %6.2f\n"
              "  track_gravity (3 s carry)  %6.2f / %6.2f on %lld samples\n"
              "  track_gravity (no limit)   %6.2f / %6.2f\n"
              "  smoother, forward only     %6.2f / %6.2f\n"
              "  smoother, bias not removed %6.2f / %6.2f\n"
              "  smoother                   %6.2f / %6.2f\n"
              "  bias (%.5f %.5f %.5f) rad/s from rest [%lld, %lld), |g| %.4f\n",
              static_cast<long long>(e_raw.used), e_raw.rms_deg, e_raw.worst_deg, e_track.rms_deg,
              e_track.worst_deg, static_cast<long long>(e_track.used), e_all.rms_deg,
              e_all.worst_deg, e_f.rms_deg, e_f.worst_deg, e_nb.rms_deg, e_nb.worst_deg,
              e_s.rms_deg, e_s.worst_deg, r.gyro_bias.x(), r.gyro_bias.y(), r.gyro_bias.z(),
              static_cast<long long>(r.rest_begin), static_cast<long long>(r.rest_end), r.gravity);
  CHECK(r.samples == n);
  CHECK(r.skipped == 0);
  CHECK(r.rate_gaps == 0);
  CHECK(r.rest_found);
  CHECK(r.rest_begin == 50);  // 0.5 s trimmed
  CHECK(r.rest_end >= 250);   // the 3 s rest, its ramp and 0.5 s trimmed, at 100 Hz
  CHECK(r.rest_end <= 300);
  CHECK(std::abs(r.gravity - 9.81) < 0.01);
  // The bias: the mean of ~300 samples of 0.005 rad/s noise, 3e-4 rad/s 1-sigma.
  CHECK((r.gyro_bias - s.bias).cwiseAbs().maxCoeff() < 1.5e-3);
  for (Eigen::Index k = 0; k < n; ++k) REQUIRE(std::abs(smoothed.col(k).norm() - 1.0) < 1e-12);
  CHECK(e_s.used == e_raw.used);
  // Measured (x86-64, seed 1310): see the printout; the bounds keep a factor of about 1.5.
  CHECK(e_s.rms_deg < 0.2 * e_raw.rms_deg);
  CHECK(e_s.rms_deg < e_track.rms_deg);
  CHECK(e_s.rms_deg < e_all.rms_deg);
  CHECK(e_s.rms_deg < e_f.rms_deg);
  CHECK(e_s.rms_deg < e_nb.rms_deg);
  CHECK(e_track.used < e_raw.used / 2);  // track_gravity leaves most of the motion without
}

TEST_CASE("the alignment with the smoothed gravity recovers a known mount", "[tilt][alignment]") {
  const Log s = simulate(1320, 0.02);
  const Eigen::Index n = s.acc.cols();
  Mat3X tracked(3, n), smoothed(3, n);
  AlignmentOptions<double> o;
  o.estimate_delay = true;
  o.expected_dip_rad = s.dip;
  track_gravity<double>(s.acc, s.gyr, s.time, o, tracked);
  REQUIRE(smooth_gravity<double>(s.acc, s.gyr, s.time, TiltOptions<double>{}, smoothed).ok());
  const auto a_t = align<double>(s.cal, s.mag, tracked, o, s.time);
  const auto a_s = align<double>(s.cal, s.mag, smoothed, o, s.time);
  const Eigen::Vector3d e_t = rotation_error(a_t.rotation, s.r_am),
                        e_s = rotation_error(a_s.rotation, s.r_am);
  std::printf("tilt + align (mount 8 deg, delay 20 ms): track_gravity %s, error %.3f deg, delay "
              "%.2f ms, dip error %.3f deg, %lld samples; smoother %s, error %.3f deg, delay %.2f "
              "+- %.2f ms, dip error %.3f deg, %lld samples\n",
              to_string(a_t.status), rad_to_deg(e_t.norm()), 1e3 * a_t.delay_s,
              rad_to_deg(a_t.dip_rad - s.dip), static_cast<long long>(a_t.samples),
              to_string(a_s.status), rad_to_deg(e_s.norm()), 1e3 * a_s.delay_s,
              1e3 * a_s.delay_sigma_s(), rad_to_deg(a_s.dip_rad - s.dip),
              static_cast<long long>(a_s.samples));
  INFO(a_s.reason());
  REQUIRE(a_s.ok());
  CHECK(e_s.norm() < e_t.norm());
  CHECK(rad_to_deg(e_s.norm()) < 0.5);  // measured 0.29 (track_gravity: 4.9)
  CHECK(std::abs(a_s.delay_s - 0.02) < 3e-3);
  CHECK(std::abs(rad_to_deg(a_s.dip_rad - s.dip)) < 0.25);
  CHECK(a_s.samples > a_t.samples);
}

TEST_CASE("the tilt smoother in float", "[tilt]") {
  const Log s = simulate(1310, 0.0);
  const Eigen::Index n = s.acc.cols();
  const Eigen::Matrix<float, 3, Eigen::Dynamic> acc = s.acc.cast<float>(), gyr = s.gyr.cast<float>();
  // Float time loses digits far from zero; this log starts at 0 (subtract t_0 in real logs).
  const Eigen::VectorXf time = s.time.cast<float>();
  Eigen::Matrix<float, 3, Eigen::Dynamic> up(3, n);
  const auto r = smooth_gravity<float>(acc, gyr, time, TiltOptions<float>{}, up);
  REQUIRE(r.ok());
  Mat3X upd(3, n), ref(3, n);
  upd = up.cast<double>();
  REQUIRE(smooth_gravity<double>(s.acc, s.gyr, s.time, TiltOptions<double>{}, ref).ok());
  const Err ef = up_error(s, upd), ed = up_error(s, ref);
  INFO("float " << ef.rms_deg << " deg, double " << ed.rms_deg << " deg");
  CHECK(std::abs(ef.rms_deg - ed.rms_deg) < 0.02);
  CHECK(up.allFinite());
}

TEST_CASE("bad input to the tilt smoother gets a status, never NaN", "[tilt]") {
  const Log s = simulate(1330, 0.0);
  const Eigen::Index n = s.acc.cols();
  Mat3X acc = s.acc, gyr = s.gyr, up(3, n);
  Eigen::VectorXd time = s.time;
  const double nan = std::numeric_limits<double>::quiet_NaN(),
               inf = std::numeric_limits<double>::infinity();
  const TiltOptions<double> o;
  auto zero = [](const Mat3X& u) { return u.allFinite() && u.squaredNorm() == 0.0; };
  auto units = [](const Mat3X& u) {
    for (Eigen::Index k = 0; k < u.cols(); ++k)
      if (!u.col(k).allFinite() || std::abs(u.col(k).norm() - 1.0) > 1e-9) return false;
    return true;
  };
  SECTION("fewer than 2 samples") {
    Mat3X one(3, 1), e(3, 0);
    auto r = smooth_gravity<double>(acc.leftCols(1), gyr.leftCols(1), time.head(1), o, one);
    CHECK(r.status == Status::TooFewSamples);
    CHECK(zero(one));
    r = smooth_gravity<double>(e, e, Eigen::VectorXd(), o, e);
    CHECK(r.status == Status::TooFewSamples);
  }
  SECTION("sizes that differ") {
    Mat3X u(3, n);
    auto r = smooth_gravity<double>(acc, gyr.leftCols(n - 1), time, o, u);
    CHECK(r.status == Status::InvalidOption);
    r = smooth_gravity<double>(acc, gyr, time.head(n - 1), o, u);
    CHECK(r.status == Status::InvalidOption);
    CHECK(zero(u));
  }
  SECTION("a non-finite or zero accelerometer sample is skipped, the estimate propagated") {
    acc(1, 1000) = nan;
    acc(0, 1500) = inf;
    acc.col(2000).setZero();
    const auto r = smooth_gravity<double>(acc, gyr, time, o, up);
    CHECK(r.ok());
    CHECK(r.skipped == 3);
    CHECK(r.corrections == n - 1 - 3);
    CHECK(units(up));
    CHECK(up_error(s, up).rms_deg < 1.0);
  }
  SECTION("a non-finite rate holds the estimate over its two intervals") {
    gyr(2, 1200) = nan;
    const auto r = smooth_gravity<double>(acc, gyr, time, o, up);
    CHECK(r.ok());
    CHECK(r.rate_gaps == 2);
    CHECK(units(up));
  }
  SECTION("every accelerometer sample zero or NaN") {
    acc.setZero();
    acc.col(5).setConstant(nan);
    auto r = smooth_gravity<double>(acc, gyr, time, o, up);
    CHECK(r.status == Status::TooFewSamples);
    CHECK(zero(up));
  }
  SECTION("a time that is not finite") {
    time(300) = nan;
    CHECK(smooth_gravity<double>(acc, gyr, time, o, up).status == Status::NonFiniteInput);
    time(300) = inf;
    CHECK(smooth_gravity<double>(acc, gyr, time, o, up).status == Status::NonFiniteInput);
    CHECK(zero(up));
  }
  SECTION("time not strictly increasing") {
    time(400) = time(399);
    const auto r = smooth_gravity<double>(acc, gyr, time, o, up);
    CHECK(r.status == Status::InvalidOption);
    CHECK(std::string(r.reason).find("increase") != std::string::npos);
    CHECK(zero(up));
  }
  SECTION("tau out of range") {
    for (double tau : {0.0, -1.0, nan, inf}) {
      TiltOptions<double> b;
      b.tau_s = tau;
      const auto r = smooth_gravity<double>(acc, gyr, time, b, up);
      CHECK(r.status == Status::InvalidOption);
      CHECK(std::string(r.reason).find("tau_s") != std::string::npos);
    }
    TiltOptions<double> b;
    b.min_rest_s = -1.0;
    CHECK(smooth_gravity<double>(acc, gyr, time, b, up).status == Status::InvalidOption);
    b = TiltOptions<double>{};
    b.rest_trim_s = nan;
    CHECK(smooth_gravity<double>(acc, gyr, time, b, up).status == Status::InvalidOption);
    b = TiltOptions<double>{};
    b.static_rate_max = nan;
    CHECK(smooth_gravity<double>(acc, gyr, time, b, up).status == Status::InvalidOption);
  }
  SECTION("no rest: Ok, the bias not removed, and said") {
    const Eigen::Index from = 400, m = n - 800;  // the log cut inside the motion, both ends
    Mat3X u(3, m);
    const auto r = smooth_gravity<double>(acc.middleCols(from, m), gyr.middleCols(from, m),
                                          time.segment(from, m), o, u);
    CHECK(r.ok());
    CHECK_FALSE(r.rest_found);
    CHECK(r.gyro_bias.isZero());
    CHECK(std::string(r.reason).find("no initial rest") != std::string::npos);
    CHECK(units(u));
  }
}
