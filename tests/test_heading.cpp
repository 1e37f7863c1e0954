// Tests for include/magcal/attitude/heading.hpp, the angle helpers it uses (constants.hpp) and the compass
// swing (swing.hpp, at the end).
//
// Ground truth is constructed: an attitude C_nb = Rz(psi) Ry(theta) Rx(phi) (NED, body x
// forward, y right, z down), the Earth field m_n = F (cos I, 0, sin I) towards magnetic north
// with dip I, the body field B_b = C_nb' m_n, and the accelerometer's specific force at rest
// f_b = C_nb' (0, 0, -g). The truth is built in long double and rounded to the scalar under test.
#include "catch.hpp"
#include "test_support.hpp"

#include <magcal/core/constants.hpp>

#include <cmath>
#include <cstdio>
#include <limits>

TEMPLATE_TEST_CASE("heading_normalize_deg lands in [0, 360) at the wrap", "[heading][angles]", float,
                   double) {
  using S = TestType;
  using magcal::heading_normalize_deg;
  CHECK(heading_normalize_deg(S(-90)) == S(270));
  CHECK(heading_normalize_deg(S(360)) == S(0));
  CHECK(heading_normalize_deg(S(720.5)) == S(0.5));
  CHECK(heading_normalize_deg(S(-180)) == S(180));
  CHECK(heading_normalize_deg(S(180)) == S(180));
  // 360 + (a negative angle below half an ulp of 360) rounds to exactly 360: must come out 0.
  const S tiny = std::numeric_limits<S>::epsilon();
  CHECK(heading_normalize_deg(-tiny) == S(0));
  CHECK(heading_normalize_deg(-S(1e-20)) == S(0));
  CHECK(heading_normalize_deg(S(-360) - tiny) == S(0));
  // -0 comes out +0.
  CHECK_FALSE(std::signbit(heading_normalize_deg(S(-0.0))));
  // Just below 360 stays below 360.
  const S below = std::nextafter(S(360), S(0));
  CHECK(heading_normalize_deg(below) == below);
  CHECK(heading_normalize_deg(-(S(360) - below)) == below);
  CHECK(std::isnan(heading_normalize_deg(std::numeric_limits<S>::quiet_NaN())));
  for (S d = S(-1000); d <= S(1000); d += S(0.37)) {
    const S h = heading_normalize_deg(d);
    REQUIRE(h >= S(0));
    REQUIRE(h < S(360));
  }
}

// ---------------------------------------------------------------------------------------------
// heading.hpp

#include <magcal/attitude/heading.hpp>
#include <magcal/attitude/swing.hpp>

#include <algorithm>
#include <array>
#include <random>
#include <vector>

namespace {

using LD = long double;
using M3 = Eigen::Matrix<LD, 3, 3>;
using V3 = Eigen::Matrix<LD, 3, 1>;

// Elementary rotations, written out (docs/theory/heading.md): v_n = C_nb v_b.
M3 rot_x(LD a) {
  M3 r;
  r << 1, 0, 0, 0, std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a);
  return r;
}
M3 rot_y(LD a) {
  M3 r;
  r << std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a);
  return r;
}
M3 rot_z(LD a) {
  M3 r;
  r << std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1;
  return r;
}

/// C_nb = Rz(psi) Ry(theta) Rx(phi), angles in degrees.
M3 c_nb(LD yaw_deg, LD pitch_deg, LD roll_deg) {
  using magcal::deg_to_rad;
  return rot_z(deg_to_rad(yaw_deg)) * rot_y(deg_to_rad(pitch_deg)) * rot_x(deg_to_rad(roll_deg));
}

/// The Earth field in NED towards magnetic north: F (cos I, 0, sin I), dip I in degrees.
V3 earth_field(LD dip_deg, LD strength = 1) {
  const LD i = magcal::deg_to_rad(dip_deg);
  return V3(strength * std::cos(i), 0, strength * std::sin(i));
}

/// What an accelerometer at rest reads: f_b = C_nb' (0, 0, -g).
V3 specific_force_at_rest(const M3& cnb, LD g) { return cnb.transpose() * V3(0, 0, -g); }

template <typename S>
Eigen::Matrix<S, 3, 1> to(const V3& v) {
  return v.cast<S>();
}

/// Tolerance on a heading or an angle, degrees.
template <typename S>
constexpr double tol_deg() {
  return sizeof(S) == 4 ? 1e-3 : 1e-9;
}
template <typename S>
const char* name() {
  return sizeof(S) == 4 ? "float" : "double";
}

template <typename S>
bool in_range(S h) {
  return h >= S(0) && h < S(360);
}

/// |got - truth| in degrees, across the wrap.
double err_deg(double truth_deg, double got_deg) {
  return std::abs(magcal::angle_diff_deg(truth_deg, got_deg));
}
/// A heading within tol degrees of `truth_deg` (across the wrap) and in [0, 360).
template <typename S>
bool heading_near(S got, double truth_deg, double tol) {
  return in_range(got) && err_deg(truth_deg, double(got)) <= tol;
}
/// |got - want| <= tol |want|.
template <typename T>
bool rel_near(T got, double want, double tol) {
  return std::abs(double(got) - want) <= tol * std::abs(want);
}

/// Headings 0, 10, ..., 350 and odd ones near the wrap and the quadrant boundaries.
std::vector<LD> test_headings() {
  std::vector<LD> h;
  for (int k = 0; k < 36; ++k) h.push_back(10.0L * k);
  for (LD x : {359.9L, 0.05L, 359.99L, 359.9999L, 0.0001L, 89.95L, 90.05L, 179.99L, 180.01L,
               269.97L, 270.03L, 123.456L})
    h.push_back(x);
  return h;
}

constexpr std::array<LD, 5> kTiltsDeg{{-60, -30, 0, 30, 60}};
constexpr std::array<LD, 3> kDipsDeg{{60, -60, 0}};

}  // namespace

TEMPLATE_TEST_CASE("level 2-D heading: eq. 1 by hand", "[heading]", float, double) {
  using S = TestType;
  using V = Eigen::Matrix<S, 2, 1>;
  using magcal::magnetic_heading_deg;
  const double tol = tol_deg<S>();
  // The field along the nose: heading north.
  CHECK(magnetic_heading_deg(V(1, 0)).heading_deg == S(0));
  // Magnetic north to the LEFT of the nose (field along -y): the nose points east, 90.
  CHECK(heading_near(magnetic_heading_deg(V(0, -1)).heading_deg, 90.0, tol));
  // The field behind: 180.
  CHECK(heading_near(magnetic_heading_deg(V(-1, 0)).heading_deg, 180.0, tol));
  // Magnetic north to the RIGHT of the nose (field along +y): the nose points 90 degrees west of
  // north, heading 270 (not 90: the sign of eq. 1's -B_y).
  CHECK(heading_near(magnetic_heading_deg(V(0, 1)).heading_deg, 270.0, tol));
  CHECK(heading_near(magnetic_heading_deg(V(1, -1)).heading_deg, 45.0, tol));
  CHECK(heading_near(magnetic_heading_deg(V(1, 1)).heading_deg, 315.0, tol));
  const auto r = magnetic_heading_deg(V(S(0.3), S(-0.4)));
  CHECK(r.ok());
  CHECK(rel_near(r.horizontal, 0.5, 1e-6));
}

TEMPLATE_TEST_CASE("level 2-D heading recovers constructed headings", "[heading]", float, double) {
  using S = TestType;
  double worst = 0;
  for (LD psi : test_headings()) {
    // Level: B_b = C_nb' m_n with theta = phi = 0; its horizontal part is H (cos psi, -sin psi).
    const V3 b = c_nb(psi, 0, 0).transpose() * earth_field(0, 0.5L);
    const auto r = magcal::magnetic_heading_deg(Eigen::Matrix<S, 2, 1>(S(b.x()), S(b.y())));
    INFO("psi " << double(psi) << " got " << double(r.heading_deg));
    REQUIRE(r.ok());
    CHECK(heading_near(r.heading_deg, double(psi), tol_deg<S>()));
    worst = std::max(worst, err_deg(double(psi), double(r.heading_deg)));
  }
  std::printf("level 2-D (%s): worst heading error %.3g deg\n", name<S>(), worst);
}

TEMPLATE_TEST_CASE("tilt-compensated heading: signs by hand", "[heading]", float, double) {
  using S = TestType;
  using V = Eigen::Matrix<S, 3, 1>;
  using magcal::RollPitch;
  using magcal::tilt_compensated_heading_deg;
  const double tol = tol_deg<S>();
  const S s60 = std::sqrt(S(3)) / S(2);
  const S d30 = magcal::deg_to_rad(S(30)), d90 = magcal::deg_to_rad(S(90));
  // Level, dip 60 deg: the field's horizontal part along the nose -> 0; to the right -> 270.
  CHECK(tilt_compensated_heading_deg(V(S(0.5), 0, s60), RollPitch<S>{}).heading_deg == S(0));
  CHECK(heading_near(tilt_compensated_heading_deg(V(0, S(0.5), s60), RollPitch<S>{}).heading_deg,
                     270.0, tol));
  // Nose north, pitched up 30 deg, dip 60 deg: the field lies along body +z. Eq. 1 on the raw
  // (B_x, B_y) has nothing to work with; de-tilted with pitch +30 it is north, with the wrong
  // sign of pitch it would be south.
  const V along_z(0, 0, 1);
  CHECK(magcal::magnetic_heading_deg(Eigen::Matrix<S, 2, 1>(along_z.x(), along_z.y())).status ==
        magcal::Status::Degenerate);
  CHECK(heading_near(tilt_compensated_heading_deg(along_z, RollPitch<S>{0, d30}).heading_deg, 0.0,
                     tol));
  CHECK(heading_near(tilt_compensated_heading_deg(along_z, RollPitch<S>{0, -d30}).heading_deg,
                     180.0, tol));
  // Nose east, rolled right (right side down) 90 deg, dip 60 deg: body y points down, body z
  // points north, so B_b = (0, sin 60, cos 60). Roll +90 gives east (90); roll -90 gives 270.
  const V east_rolled(0, s60, S(0.5));
  CHECK(heading_near(tilt_compensated_heading_deg(east_rolled, RollPitch<S>{d90, 0}).heading_deg,
                     90.0, tol));
  CHECK(heading_near(tilt_compensated_heading_deg(east_rolled, RollPitch<S>{-d90, 0}).heading_deg,
                     270.0, tol));
  // The constructed attitudes agree with these hand vectors.
  CHECK((to<S>(c_nb(0, 30, 0).transpose() * earth_field(60)) - along_z).norm() <= S(1e-6));
  CHECK((to<S>(c_nb(90, 0, 90).transpose() * earth_field(60)) - east_rolled).norm() <= S(1e-6));
}

TEMPLATE_TEST_CASE("tilt-compensated heading recovers constructed attitudes", "[heading]", float,
                   double) {
  using S = TestType;
  double worst = 0;
  int cases = 0;
  for (LD dip : kDipsDeg)
    for (LD pitch : kTiltsDeg)
      for (LD roll : kTiltsDeg)
        for (LD psi : test_headings()) {
          const V3 b = c_nb(psi, pitch, roll).transpose() * earth_field(dip, 0.5L);
          const magcal::RollPitch<S> att{S(magcal::deg_to_rad(roll)),
                                         S(magcal::deg_to_rad(pitch))};
          const auto r = magcal::tilt_compensated_heading_deg(to<S>(b), att);
          INFO("psi " << double(psi) << " pitch " << double(pitch) << " roll " << double(roll)
                      << " dip " << double(dip) << " got " << double(r.heading_deg));
          REQUIRE(r.ok());
          CHECK(heading_near(r.heading_deg, double(psi), tol_deg<S>()));
          // The horizontal part is the Earth field's, H = F cos I, whatever the attitude.
          CHECK(rel_near(r.horizontal, 0.5 * std::cos(magcal::deg_to_rad(double(dip))), 1e-5));
          worst = std::max(worst, err_deg(double(psi), double(r.heading_deg)));
          ++cases;
        }
  std::printf("tilt grid (%s): %d attitudes, worst heading error %.3g deg\n", name<S>(), cases,
              worst);
}

TEMPLATE_TEST_CASE("tilt-compensated heading on random attitudes", "[heading]", float, double) {
  using S = TestType;
  auto rng = magcal::test::seeded(20250611, "random attitudes, |pitch| < 89, |dip| < 80 deg");
  std::uniform_real_distribution<double> yaw(0, 360), pitch(-89, 89), roll(-180, 180),
      dip(-80, 80), strength(1e-3, 1e3);
  double worst = 0;
  for (int k = 0; k < 5000; ++k) {
    const LD psi = yaw(rng), th = pitch(rng), ph = roll(rng), i = dip(rng), f = strength(rng);
    const V3 b = c_nb(psi, th, ph).transpose() * earth_field(i, f);
    const auto r = magcal::tilt_compensated_heading_deg(
        to<S>(b), magcal::RollPitch<S>{S(magcal::deg_to_rad(ph)), S(magcal::deg_to_rad(th))});
    INFO("k " << k << " psi " << double(psi) << " pitch " << double(th) << " roll " << double(ph)
              << " dip " << double(i) << " got " << double(r.heading_deg));
    REQUIRE(r.ok());
    CHECK(heading_near(r.heading_deg, double(psi), tol_deg<S>()));
    worst = std::max(worst, err_deg(double(psi), double(r.heading_deg)));
  }
  std::printf("random attitudes (%s): worst heading error %.3g deg\n", name<S>(), worst);
}

TEMPLATE_TEST_CASE("roll and pitch from the specific force: signs by hand", "[heading]", float,
                   double) {
  using S = TestType;
  using V = Eigen::Matrix<S, 3, 1>;
  using magcal::rad_to_deg;
  using magcal::roll_pitch_from_specific_force;
  const S g = S(9.81);
  const double tol = tol_deg<S>();
  const S s30 = S(0.5), c30 = std::sqrt(S(3)) / S(2);
  auto near_deg = [&](S rad, double want_deg) {
    return std::abs(double(rad_to_deg(rad)) - want_deg) <= tol;
  };
  // A level accelerometer at rest reads the specific force pointing up: -g on body z (down).
  const auto level = roll_pitch_from_specific_force(V(0, 0, -g));
  REQUIRE(level.ok());
  CHECK(level.attitude.roll_rad == S(0));
  CHECK(level.attitude.pitch_rad == S(0));
  CHECK(rel_near(level.magnitude, double(g), 1e-6));
  // Nose up 30 deg: the up-pointing specific force has a positive forward component.
  const auto up = roll_pitch_from_specific_force(V(g * s30, 0, -g * c30));
  REQUIRE(up.ok());
  CHECK(near_deg(up.attitude.pitch_rad, 30.0));
  CHECK(near_deg(up.attitude.roll_rad, 0.0));
  // Right side down 30 deg: body y tilts down, so the up-pointing force reads negative on y.
  const auto right = roll_pitch_from_specific_force(V(0, -g * s30, -g * c30));
  REQUIRE(right.ok());
  CHECK(near_deg(right.attitude.roll_rad, 30.0));
  CHECK(near_deg(right.attitude.pitch_rad, 0.0));
  // The gravity vector (pointing down) passed by mistake reads as upside down: |roll| = 180.
  const auto wrong = roll_pitch_from_specific_force(V(0, 0, g));
  REQUIRE(wrong.ok());
  CHECK(std::abs(std::abs(double(rad_to_deg(wrong.attitude.roll_rad))) - 180.0) <= tol);
  // Nose straight up or down (f along body x): roll is not determined.
  CHECK(roll_pitch_from_specific_force(V(g, 0, 0)).status == magcal::Status::Degenerate);
  CHECK(roll_pitch_from_specific_force(V(-g, 0, 0)).status == magcal::Status::Degenerate);
  // The construction f_b = C_nb' (0, 0, -g) agrees with these hand vectors.
  CHECK((to<S>(specific_force_at_rest(c_nb(0, 30, 0), 9.81L)) - V(g * s30, 0, -g * c30)).norm() <=
        S(1e-5));
  CHECK((to<S>(specific_force_at_rest(c_nb(0, 0, 30), 9.81L)) - V(0, -g * s30, -g * c30)).norm() <=
        S(1e-5));
}

TEMPLATE_TEST_CASE("accelerometer path: roll, pitch and heading from constructed attitudes",
                   "[heading]", float, double) {
  using S = TestType;
  double worst_att = 0, worst_hdg = 0;
  for (LD g : {1.0L, 9.80665L, 1000.0L})  // g, m/s^2, mg: any unit
    for (LD dip : kDipsDeg)
      for (LD pitch : kTiltsDeg)
        for (LD roll : kTiltsDeg)
          for (LD psi : test_headings()) {
            const M3 cnb = c_nb(psi, pitch, roll);
            const V3 b = cnb.transpose() * earth_field(dip, 0.5L);
            const V3 f = specific_force_at_rest(cnb, g);
            INFO("psi " << double(psi) << " pitch " << double(pitch) << " roll " << double(roll)
                        << " dip " << double(dip) << " g " << double(g));
            const auto rp = magcal::roll_pitch_from_specific_force(to<S>(f));
            REQUIRE(rp.ok());
            CHECK(rel_near(rp.magnitude, double(g), 1e-5));
            const double er =
                err_deg(double(roll), double(magcal::rad_to_deg(rp.attitude.roll_rad)));
            const double ep =
                err_deg(double(pitch), double(magcal::rad_to_deg(rp.attitude.pitch_rad)));
            CHECK(er <= tol_deg<S>());
            CHECK(ep <= tol_deg<S>());
            const auto r = magcal::tilt_compensated_heading_deg(to<S>(b), to<S>(f));
            REQUIRE(r.ok());
            CHECK(heading_near(r.heading_deg, double(psi), tol_deg<S>()));
            worst_att = std::max({worst_att, er, ep});
            worst_hdg = std::max(worst_hdg, err_deg(double(psi), double(r.heading_deg)));
          }
  std::printf("accelerometer path (%s): worst roll/pitch error %.3g deg, heading %.3g deg\n",
              name<S>(), worst_att, worst_hdg);
}

TEMPLATE_TEST_CASE("headings near 0 and 360 come out in [0, 360)", "[heading]", float, double) {
  using S = TestType;
  for (LD psi : {359.9L, 359.99L, 359.9999L, 360.0L - 1e-7L, 0.0L, 1e-7L, 0.05L, -0.05L}) {
    for (LD roll : {-30.0L, 0.0L, 30.0L}) {
      const M3 cnb = c_nb(psi, 15, roll);
      const V3 b = cnb.transpose() * earth_field(60);
      const auto r3 = magcal::tilt_compensated_heading_deg(
          to<S>(b), to<S>(specific_force_at_rest(cnb, 9.80665L)));
      const V3 bl = c_nb(psi, 0, 0).transpose() * earth_field(60);
      const auto r2 = magcal::magnetic_heading_deg(Eigen::Matrix<S, 2, 1>(S(bl.x()), S(bl.y())));
      INFO("psi " << double(psi) << " roll " << double(roll) << " 3-D " << double(r3.heading_deg)
                  << " 2-D " << double(r2.heading_deg));
      REQUIRE(r3.ok());
      REQUIRE(r2.ok());
      CHECK(heading_near(r3.heading_deg, double(psi), tol_deg<S>()));
      CHECK(heading_near(r2.heading_deg, double(psi), tol_deg<S>()));
    }
  }
}

TEMPLATE_TEST_CASE("true heading adds the declination and wraps", "[heading]", float, double) {
  using S = TestType;
  using magcal::true_heading_deg;
  const double tol = tol_deg<S>();
  // East declination: magnetic north lies east of true north, true = magnetic + D.
  CHECK(heading_near(true_heading_deg(S(355), S(5.2)), 0.2, tol));
  CHECK(heading_near(true_heading_deg(S(200), S(5.2)), 205.2, tol));
  CHECK(heading_near(true_heading_deg(S(354.8), S(5.2)), 0.0, tol));
  // West declination.
  CHECK(heading_near(true_heading_deg(S(3), S(-10)), 353.0, tol));
  CHECK(heading_near(true_heading_deg(S(0), S(-10)), 350.0, tol));
  CHECK(true_heading_deg(S(10), S(-10)) == S(0));
  for (int k = 0; k < 1440; ++k) {
    const S m = S(0.25) * S(k);
    for (S d : {S(5.2), S(-10), S(-179.9), S(179.9), S(0)})
      REQUIRE(heading_near(true_heading_deg(m, d), double(m) + double(d), tol));
  }
  // The result overload passes a failure on and checks the declination.
  magcal::HeadingResult<S> failed;
  failed.status = magcal::Status::NonFiniteInput;
  CHECK(true_heading_deg(failed, S(5.2)).status == magcal::Status::NonFiniteInput);
  const auto mag = magcal::magnetic_heading_deg(Eigen::Matrix<S, 2, 1>(1, 0));
  const auto t = true_heading_deg(mag, S(-10));
  REQUIRE(t.ok());
  CHECK(heading_near(t.heading_deg, 350.0, tol));
  CHECK(t.horizontal == mag.horizontal);
  const auto bad = true_heading_deg(mag, std::numeric_limits<S>::quiet_NaN());
  CHECK(bad.status == magcal::Status::NonFiniteInput);
  CHECK(bad.heading_deg == S(0));
}

TEMPLATE_TEST_CASE("degenerate and non-finite input give a status, never NaN", "[heading]", float,
                   double) {
  using S = TestType;
  using V2 = Eigen::Matrix<S, 2, 1>;
  using V = Eigen::Matrix<S, 3, 1>;
  using magcal::RollPitch;
  using magcal::Status;
  const S nan = std::numeric_limits<S>::quiet_NaN(), inf = std::numeric_limits<S>::infinity();
  auto no_nan = [](const magcal::HeadingResult<S>& r) {
    return std::isfinite(r.heading_deg) && std::isfinite(r.horizontal) && r.heading_deg == S(0);
  };
  // 2-D.
  CHECK(magcal::magnetic_heading_deg(V2(0, 0)).status == Status::Degenerate);
  CHECK(no_nan(magcal::magnetic_heading_deg(V2(0, 0))));
  CHECK(magcal::magnetic_heading_deg(V2(nan, 1)).status == Status::NonFiniteInput);
  CHECK(magcal::magnetic_heading_deg(V2(1, inf)).status == Status::NonFiniteInput);
  CHECK(no_nan(magcal::magnetic_heading_deg(V2(nan, 1))));
  // 3-D with roll and pitch.
  const RollPitch<S> tilt{S(0.3), S(-0.2)};
  CHECK(magcal::tilt_compensated_heading_deg(V(0, 0, 0), tilt).status == Status::Degenerate);
  CHECK(magcal::tilt_compensated_heading_deg(V(nan, 0, 1), tilt).status == Status::NonFiniteInput);
  CHECK(magcal::tilt_compensated_heading_deg(V(1, -inf, 1), tilt).status == Status::NonFiniteInput);
  CHECK(magcal::tilt_compensated_heading_deg(V(1, 0, 1), RollPitch<S>{nan, 0}).status ==
        Status::NonFiniteInput);
  CHECK(magcal::tilt_compensated_heading_deg(V(1, 0, 1), RollPitch<S>{0, inf}).status ==
        Status::NonFiniteInput);
  // The field along the vertical: level at a magnetic pole, and a tilted sensor whose field is
  // exactly the local vertical (dip +-90): the de-tilted horizontal part is only rounding.
  const auto pole = magcal::tilt_compensated_heading_deg(V(0, 0, S(0.6)), RollPitch<S>{});
  CHECK(pole.status == Status::Degenerate);
  CHECK(no_nan(pole));
  for (LD dip : {90.0L, -90.0L}) {
    const M3 cnb = c_nb(40, 30, -60);
    const V3 b = cnb.transpose() * earth_field(dip, 0.5L);
    const auto r = magcal::tilt_compensated_heading_deg(
        to<S>(b), RollPitch<S>{S(magcal::deg_to_rad(-60.0L)), S(magcal::deg_to_rad(30.0L))});
    INFO("dip " << double(dip) << " horizontal " << double(r.horizontal));
    CHECK(r.status == Status::Degenerate);
    CHECK(no_nan(r));
    CHECK(r.horizontal < S(1e-5));
    // Through the accelerometer too (the field is parallel to the specific force).
    const auto ra = magcal::tilt_compensated_heading_deg(to<S>(b),
                                                         to<S>(specific_force_at_rest(cnb, 1)));
    CHECK(ra.status == Status::Degenerate);
    CHECK(no_nan(ra));
  }
  // Near the pole but resolvable (dip 89.9 deg: H = 1.7e-3 F) stays Ok and right; float's
  // rounding of the inputs alone is about 1e-7 / 1.7e-3 rad there.
  {
    const V3 b = c_nb(250, 20, 10).transpose() * earth_field(89.9L);
    const auto r = magcal::tilt_compensated_heading_deg(
        to<S>(b), RollPitch<S>{S(magcal::deg_to_rad(10.0L)), S(magcal::deg_to_rad(20.0L))});
    REQUIRE(r.ok());
    CHECK(heading_near(r.heading_deg, 250.0, sizeof(S) == 4 ? 0.05 : 1e-9));
  }
  // Accelerometer: zero, non-finite, nose straight up or down.
  const V b(S(0.25), 0, S(0.43));
  CHECK(magcal::roll_pitch_from_specific_force(V(0, 0, 0)).status == Status::Degenerate);
  CHECK(magcal::roll_pitch_from_specific_force(V(0, nan, -1)).status == Status::NonFiniteInput);
  CHECK(magcal::roll_pitch_from_specific_force(V(inf, 0, -1)).status == Status::NonFiniteInput);
  CHECK(magcal::tilt_compensated_heading_deg(b, V(0, 0, 0)).status == Status::Degenerate);
  CHECK(magcal::tilt_compensated_heading_deg(b, V(nan, 0, -1)).status == Status::NonFiniteInput);
  CHECK(magcal::tilt_compensated_heading_deg(b, V(S(9.8), 0, 0)).status == Status::Degenerate);
  CHECK(no_nan(magcal::tilt_compensated_heading_deg(b, V(S(9.8), 0, 0))));
  const auto rp = magcal::roll_pitch_from_specific_force(V(0, nan, -1));
  CHECK(rp.attitude.roll_rad == S(0));
  CHECK(rp.attitude.pitch_rad == S(0));
}

TEMPLATE_TEST_CASE("heading does not depend on the field's magnitude", "[heading]", float, double) {
  using S = TestType;
  // Magnitudes whose squares over- or underflow S: the inputs are scaled before any square.
  const std::array<LD, 4> scales = sizeof(S) == 4
                                       ? std::array<LD, 4>{{1e-30L, 1e-3L, 1e3L, 1e30L}}
                                       : std::array<LD, 4>{{1e-300L, 1e-3L, 1e3L, 1e300L}};
  for (LD s : scales) {
    const M3 cnb = c_nb(123, -20, 35);
    const V3 b = cnb.transpose() * earth_field(60, s);
    const V3 f = specific_force_at_rest(cnb, 9.80665L * s);
    INFO("scale " << double(s));
    const auto r = magcal::tilt_compensated_heading_deg(to<S>(b), to<S>(f));
    REQUIRE(r.ok());
    CHECK(heading_near(r.heading_deg, 123.0, tol_deg<S>()));
    CHECK(rel_near(r.horizontal, 0.5 * double(s), 1e-5));
    const V3 bl = c_nb(123, 0, 0).transpose() * earth_field(0, s);
    const auto r2 = magcal::magnetic_heading_deg(Eigen::Matrix<S, 2, 1>(S(bl.x()), S(bl.y())));
    REQUIRE(r2.ok());
    CHECK(heading_near(r2.heading_deg, 123.0, tol_deg<S>()));
    CHECK(rel_near(r2.horizontal, double(s), 1e-5));
  }
}

// ---------------------------------------------------------------------------------------------
// include/magcal/attitude/swing.hpp: the five-coefficient compass swing (Gebre-Egziabher et al., section
// 2), against constructed deviations and against a simulated level compass with hard and soft
// iron whose true headings are known. (In this translation unit rather than its own: each test
// executable costs a Catch2 compile in every CI preset.)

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
