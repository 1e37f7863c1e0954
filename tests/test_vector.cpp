// The vector fit (fit/vector_fit.hpp), the mounting rotation (attitude/mount.hpp) and the
// simulated flights (baseline/flight.hpp), against the flights' truth: hard iron, M, the current
// coefficient, the calibration's heading error (noise-free readings, true attitude), the logged
// yaw that drifts or comes from this magnetometer and the ways out, streaming == batch, the
// standard rotation found whenever it beats the runner-up by 2x and never wrongly, and bad input.
#define EIGEN_RUNTIME_NO_MALLOC  // add(), merge(), solve() and detect_mount() under the guard
#include "catch.hpp"

#include <magcal/attitude/mount.hpp>
#include <magcal/baseline/flight.hpp>
#include <magcal/fit/vector_fit.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <type_traits>
#include <utility>
#include <vector>

using namespace magcal;

namespace {

using V3 = Eigen::Vector3d;
using M3 = Eigen::Matrix3d;

sim::FlightOptions flight_options(sim::FlightKind kind, std::uint64_t seed, int mount) {
  sim::FlightOptions o;
  o.kind = kind;
  o.seed = seed;
  o.mount_rotation = mount;
  o.duration_s = 300;
  return o;
}

std::vector<VectorSample<double>> samples(const sim::Flight& f, const std::vector<M3>& attitude) {
  std::vector<VectorSample<double>> s(f.size());
  for (std::size_t k = 0; k < f.size(); ++k) {
    s[k].reading = f.readings[k];
    s[k].attitude = attitude[k];
    s[k].current = f.current[k];
    s[k].temperature = f.temperature[k];
  }
  return s;
}

/// RMS heading error (deg) of the calibration on the noise-free readings with the true attitude.
double heading_rms_deg(const sim::Flight& f, const VectorFitResult<double>& r) {
  const double truth = std::atan2(f.field_ned(1), f.field_ned(0));
  double sum = 0;
  for (std::size_t k = 0; k < f.size(); ++k) {
    const V3 ned = f.attitude[k] * r.correct(f.clean[k], f.current[k], f.temperature[k]);
    const double e = std::remainder(std::atan2(ned(1), ned(0)) - truth, 2 * pi<double>);
    sum += e * e;
  }
  return rad_to_deg(std::sqrt(sum / double(f.size())));
}

const char* kind_name(sim::FlightKind k) {
  return k == sim::FlightKind::FixedWing ? "fixed-wing" : "multirotor";
}

}  // namespace

TEST_CASE("vector fit: the truth of simulated flights, logged attitude with 0.3 deg of error") {
  for (sim::FlightKind kind : {sim::FlightKind::FixedWing, sim::FlightKind::MultirotorHover}) {
    for (std::uint64_t seed : {11u, 12u}) {
      const sim::Flight f = sim::simulate_flight(flight_options(kind, seed, int(seed % 8)));
      const auto s = samples(f, f.logged);
      const VectorFitResult<double> r = vector_fit(s.data(), s.size(), f.field_ned);
      INFO(kind_name(kind) << ", seed " << seed << ": " << r.reason());
      REQUIRE(r.ok());
      const double field = f.field_ned.norm();
      const V3 db = r.hard_iron - f.truth.hard_iron;
      const double heading = heading_rms_deg(f, r);
      const double current_rel = (r.current - f.truth.current).norm() / f.truth.current.norm();
      INFO("hard iron error " << db.transpose() << " (sigma " << r.hard_iron_sigma().transpose()
                              << "), |M - M_true| " << (r.m - f.truth.m()).norm() << ", current "
                              << current_rel << ", heading " << heading << " deg, coverage "
                              << r.coverage);
      CHECK(db.norm() < 0.02 * field);
      CHECK((db.array().abs() < 5 * r.hard_iron_sigma().array()).all());
      CHECK((r.m - f.truth.m()).norm() < 0.02);  // soft iron up to 0.08, the mount's extra 2 deg 0.035
      CHECK(current_rel < 0.05);
      CHECK((r.temperature - f.truth.temperature).norm() < 0.1 * f.truth.temperature.norm());
      CHECK(heading <= 0.3);
      CHECK(r.reference_temperature == f.temperature[0]);
      // The calibration's W = M^-1 gives the body-frame field: its norm is |B|.
      const V3 body = r.calibration().apply(f.clean[0] - r.current * f.current[0] -
                                            r.temperature * (f.temperature[0] - r.reference_temperature));
      CHECK(std::abs(body.norm() - field) < 0.01 * field);
      // Without the current term the fit cannot see the interference it leaves in.
      VectorFitOptions<double> no_current;
      no_current.current = false;
      const VectorFitResult<double> rn = vector_fit(s.data(), s.size(), f.field_ned, no_current);
      REQUIRE(rn.ok());
      CHECK(heading_rms_deg(f, rn) > 1.0);
    }
  }
}

TEST_CASE("vector fit: the attitude's error corrected in the normal equations") {
  // 0.6 deg of independent attitude error per sample shrinks M along the body axis the flight
  // excites least (errors in variables); the corrected normal equations remove the bias.
  double plain2 = 0, corrected2 = 0;
  for (std::uint64_t seed : {81u, 82u, 83u, 84u}) {
    sim::FlightOptions o = flight_options(sim::FlightKind::MultirotorHover, seed, 0);
    o.attitude_error_deg = 0.6;
    const sim::Flight f = sim::simulate_flight(o);
    const auto s = samples(f, f.logged);
    VectorFitOptions<double> plain, corrected;
    plain.coverage_weights = corrected.coverage_weights = false;
    corrected.attitude_sigma_rad = deg_to_rad(0.6);
    const VectorFitResult<double> rp = vector_fit(s.data(), s.size(), f.field_ned, plain);
    const VectorFitResult<double> rc = vector_fit(s.data(), s.size(), f.field_ned, corrected);
    REQUIRE(rp.ok());
    REQUIRE(rc.ok());
    const double ep = (f.truth.m().inverse() * rp.m - M3::Identity()).squaredNorm();
    const double ec = (f.truth.m().inverse() * rc.m - M3::Identity()).squaredNorm();
    const V3 db = rc.hard_iron - f.truth.hard_iron;
    INFO("seed " << seed << ": |M_true^-1 M - I| plain " << std::sqrt(ep) << ", corrected "
                 << std::sqrt(ec) << "; hard iron error " << db.transpose() << " (sigma "
                 << rc.hard_iron_sigma().transpose() << ")");
    CHECK((db.array().abs() < 4 * rc.hard_iron_sigma().array()).all());
    plain2 += ep;
    corrected2 += ec;
  }
  CHECK(corrected2 < plain2 / 3);
  VectorFitOptions<double> bad;
  bad.attitude_sigma_rad = -1;
  std::vector<VectorSample<double>> none;
  CHECK(vector_fit(none.data(), 0, V3(1, 0, 0), bad).status == Status::InvalidOption);
}

TEST_CASE("vector fit: a drifting logged yaw, and the fitted yaw offset") {
  const sim::Flight f = sim::simulate_flight(flight_options(sim::FlightKind::FixedWing, 21, 2));
  const auto s = samples(f, f.logged_drift);
  const VectorFitResult<double> plain = vector_fit(s.data(), s.size(), f.field_ned);
  REQUIRE(plain.ok());
  const YawOffsetFit<double> yaw = fit_yaw_offset(s.data(), s.size(), f.field_ned);
  REQUIRE(yaw.fit.ok());
  const double h_plain = heading_rms_deg(f, plain), h_yaw = heading_rms_deg(f, yaw.fit);
  INFO("drift 0 -> 3 deg: plain " << h_plain << " deg, yaw offset " << yaw.offset_deg
                                  << " deg fitted -> " << h_yaw << " deg");
  CHECK(h_plain > 1.0);  // the drift is absorbed into M and b
  CHECK(h_yaw <= 1.0);
  CHECK(std::abs(yaw.offset_deg - 1.5) < 0.5);  // the drift's mean
  // A constant offset is found to within 0.2 deg (4 deg given).
  std::vector<M3> offset(f.size());
  for (std::size_t k = 0; k < f.size(); ++k)
    offset[k] = Eigen::AngleAxisd(deg_to_rad(4.0), V3::UnitZ()).toRotationMatrix() * f.logged[k];
  const auto so = samples(f, offset);
  const YawOffsetFit<double> yo = fit_yaw_offset(so.data(), so.size(), f.field_ned);
  REQUIRE(yo.fit.ok());
  CHECK(std::abs(yo.offset_deg - 4.0) < 0.2);
  CHECK(heading_rms_deg(f, yo.fit) <= 0.3);
}

TEST_CASE("vector fit: a logged yaw derived from this magnetometer, and the way out") {
  const sim::Flight f = sim::simulate_flight(flight_options(sim::FlightKind::FixedWing, 31, 0));
  const auto s = samples(f, f.logged_mag_yaw);
  const VectorFitResult<double> circular = vector_fit(s.data(), s.size(), f.field_ned);
  REQUIRE(circular.ok());
  // Its residual looks healthy: the estimator's yaw error came from the same readings, and M
  // absorbs it, so the calibration repeats the flight controller's heading error.
  const double h_circular = heading_rms_deg(f, circular);
  // The way out: the logged tilt, the yaw from the GPS course in straight flight carried through
  // the turns by the gyro.
  REQUIRE(f.logged_course.size() == f.size());
  const auto sc = samples(f, f.logged_course);
  const VectorFitResult<double> course = vector_fit(sc.data(), sc.size(), f.field_ned);
  REQUIRE(course.ok());
  const double h_course = heading_rms_deg(f, course);
  INFO("magnetometer yaw: " << h_circular << " deg (residual " << circular.residual_rms()
                            << " nT); tilt + course: " << h_course << " deg");
  CHECK(h_circular > 2.0);
  CHECK(h_course <= 1.0);
  // A yaw offset does not repair it (the error depends on the heading).
  const YawOffsetFit<double> yaw = fit_yaw_offset(s.data(), s.size(), f.field_ned);
  CHECK(heading_rms_deg(f, yaw.fit) > 1.0);
}

TEST_CASE("vector fit: the accumulator equals the batch, merges exactly, allocates nothing") {
  const sim::Flight f = sim::simulate_flight(flight_options(sim::FlightKind::MultirotorHover, 41, 5));
  const auto s = samples(f, f.logged);
  VectorFitOptions<double> o;
  o.coverage_weights = false;
  const VectorFitResult<double> batch = vector_fit(s.data(), s.size(), f.field_ned, o);
  REQUIRE(batch.ok());
  VectorAccumulator<double> all(f.field_ned, o), first(f.field_ned, o), second(f.field_ned, o);
  static_assert(noexcept(all.add(std::declval<const V3&>(), std::declval<const M3&>(), 0.0, 0.0, 1.0)),
                "add() is noexcept");
  static_assert(noexcept(all.merge(first)), "merge() is noexcept");
  static_assert(noexcept(all.solve()), "solve() is noexcept");
  VectorFitResult<double> streamed, merged;
  MountDetection<double> mount;
  Eigen::internal::set_is_malloc_allowed(false);
  for (std::size_t k = 0; k < s.size(); ++k) {
    all.add(s[k].reading, s[k].attitude, s[k].current, s[k].temperature);
    (k < s.size() / 3 ? first : second).add(s[k].reading, s[k].attitude, s[k].current, s[k].temperature);
  }
  first.merge(second);
  streamed = all.solve();
  merged = first.solve();
  mount = detect_mount(all);
  Eigen::internal::set_is_malloc_allowed(true);
  REQUIRE(streamed.ok());
  REQUIRE(merged.ok());
  auto rel = [](const auto& a, const auto& b) { return (a - b).norm() / b.norm(); };
  CHECK(rel(streamed.m, batch.m) < 1e-10);
  CHECK(rel(streamed.hard_iron, batch.hard_iron) < 1e-10);
  CHECK(rel(streamed.current, batch.current) < 1e-10);
  CHECK(rel(streamed.temperature, batch.temperature) < 1e-9);
  CHECK(rel(streamed.covariance, batch.covariance) < 1e-8);
  CHECK(std::abs(streamed.cost - batch.cost) < 1e-7 * batch.cost);
  CHECK(rel(merged.m, streamed.m) < 1e-12);
  CHECK(rel(merged.hard_iron, streamed.hard_iron) < 1e-10);
  CHECK(rel(merged.covariance, streamed.covariance) < 1e-9);
  CHECK(mount.found());
  // Unit weights: the covariance is sigma^2 (X'X)^-1, the bound of the linear model.
  CHECK(batch.hard_iron_sigma().maxCoeff() > 0);
  // float keeps the digits that vary (the accumulator centres on its first sample).
  VectorAccumulator<float> fa(f.field_ned.cast<float>(), VectorFitOptions<float>{});
  for (const auto& x : s)
    fa.add(x.reading.cast<float>(), x.attitude.cast<float>(), float(x.current), float(x.temperature));
  const VectorFitResult<float> fr = fa.solve();
  INFO(fr.reason());
  REQUIRE(fr.ok());
  CHECK((fr.hard_iron.cast<double>() - batch.hard_iron).norm() < 1e-3 * f.field_ned.norm());
  CHECK((fr.m.cast<double>() - batch.m).norm() < 1e-3);
}

TEST_CASE("mount: the standard rotation found whenever it beats the runner-up by 2x, none wrongly") {
  int found = 0, oracle = 0, wrong = 0, trials = 0, refused = 0;
  for (Autopilot list : {Autopilot::ArduPilot, Autopilot::PX4}) {
    std::size_t n = 0;
    const StandardRotation* rows = standard_rotations(list, n);
    for (std::size_t r = 0; r < n; r += (list == Autopilot::PX4 ? 3 : 1)) {
      sim::FlightOptions o = flight_options(r % 2 ? sim::FlightKind::MultirotorHover : sim::FlightKind::FixedWing,
                                            500 + r, 0);
      o.duration_s = 120;
      sim::Flight f = sim::simulate_flight(o);
      // Re-mount the sensor: the list's rotation r times the flight's own 2-deg extra rotation.
      const M3 extra = rotation_matrix<double>(rows[0]).transpose() * f.truth.mount;
      const M3 mount = rotation_matrix<double>(rows[r]) * extra;
      VectorAccumulator<double> acc(f.field_ned);
      for (std::size_t k = 0; k < f.size(); ++k) {
        const V3 body = f.attitude[k].transpose() * f.field_ned;
        const V3 h = f.truth.soft_iron * (mount.transpose() * body) + f.truth.hard_iron +
                     f.truth.current * f.current[k] +
                     f.truth.temperature * (f.temperature[k] - f.truth.reference_temperature) +
                     (f.readings[k] - f.clean[k]);
        acc.add(h, f.logged[k], f.current[k], f.temperature[k]);
      }
      const MountDetection<double> d = detect_mount(acc, list);
      if (!d.fit.ok()) {  // a short hover can be too level to separate M's z column from b
        CHECK(d.fit.why().code == VectorCode::AttitudeUnexcited);
        ++refused;
        continue;
      }
      // The oracle: the true rotation's constrained cost against every other rotation's.
      const M3 truth = rotation_matrix<double>(rows[r]);
      const double own = constrained_mount_cost(acc, truth);
      double other = std::numeric_limits<double>::infinity();
      for (std::size_t j = 0; j < n; ++j)
        if (rotation_distance_deg<double>(rotation_matrix<double>(rows[j]), truth) > 1e-3)
          other = std::min(other, constrained_mount_cost(acc, rotation_matrix<double>(rows[j])));
      const bool beats = other > 2 * own;
      const bool right = d.best != nullptr &&
                         rotation_distance_deg<double>(rotation_matrix<double>(*d.best), truth) < 1e-3;
      INFO(to_string(list) << " " << rows[r].name << " (" << rows[r].value << "): " << to_string(d.code)
                           << ", best " << (d.best ? d.best->name : "-") << ", ratio " << d.cost_ratio
                           << ", polar " << d.polar.best_deg << " deg from its nearest, extra "
                           << d.extra_deg << " deg");
      ++trials;
      oracle += beats ? 1 : 0;
      if (beats) CHECK((d.found() && right));
      if (d.found()) {
        CHECK(right);
        found += right ? 1 : 0;
        wrong += right ? 0 : 1;
        CHECK(std::abs(d.extra_deg - 2.0) < 0.5);  // the 2-deg extra rotation, seen by the polar factor
      }
    }
  }
  std::printf("mount detection: %d trials (%d more refused as too level), truth beats the runner-up by 2x "
              "in %d, found %d, wrong %d\n", trials, refused, oracle, found, wrong);
  CHECK(wrong == 0);
  CHECK(refused <= 4);  // 0 with g++ 12, 2 with clang 14 (the flights differ in the last bits)
  CHECK(oracle >= trials - 4);  // only near-duplicates (ROTATION_PITCH_7 beside NONE) are close
}

TEST_CASE("interference report: compassmot's bands and the temperature coefficient") {
  for (double fraction : {0.1, 0.45, 0.8}) {
    sim::FlightOptions o = flight_options(sim::FlightKind::FixedWing, 61, 0);
    o.current_fraction = fraction;
    o.duration_s = 200;
    const sim::Flight f = sim::simulate_flight(o);
    VectorAccumulator<double> acc(f.field_ned);
    for (std::size_t k = 0; k < f.size(); ++k) acc.add(f.readings[k], f.logged[k], f.current[k], f.temperature[k]);
    const VectorFitResult<double> r = acc.solve();
    REQUIRE(r.ok());
    const InterferenceReport<double> rep = interference_report(r, acc.max_current(), f.field_ned.norm());
    const double truth = 100 * (f.truth.m().inverse() * f.truth.current * acc.max_current()).norm() / f.field_ned.norm();
    INFO("current fraction " << fraction << ": " << rep.current_percent << " % (truth " << truth
                             << " %), band " << to_string(rep.band));
    CHECK(std::abs(rep.current_percent - truth) < 0.05 * truth);
    CHECK(rep.band == (fraction < 0.3 ? InterferenceBand::Fine
                                      : (fraction < 0.6 ? InterferenceBand::Grey : InterferenceBand::Bad)));
    CHECK((rep.temperature_coefficient - f.truth.temperature).cwiseAbs().maxCoeff() <
          5 * rep.temperature_sigma.maxCoeff() + 1.0);
  }
}

TEST_CASE("vector fit: bad input is refused with its reason") {
  const sim::Flight f = sim::simulate_flight(flight_options(sim::FlightKind::FixedWing, 71, 0));
  auto s = samples(f, f.logged);
  const std::size_t n = 600;
  auto fit = [&](const std::vector<VectorSample<double>>& v, const V3& field,
                 const VectorFitOptions<double>& o = {}) { return vector_fit(v.data(), std::min(n, v.size()), field, o); };
  {
    auto bad = s;
    bad[17].reading(1) = std::numeric_limits<double>::quiet_NaN();
    const auto r = fit(bad, f.field_ned);
    CHECK(r.status == Status::NonFiniteInput);
    CHECK(r.why().code == VectorCode::NonFiniteSample);
    CHECK(r.why().count == 17);
    bad = s;
    bad[5].attitude(2, 2) = std::numeric_limits<double>::infinity();
    CHECK(fit(bad, f.field_ned).why().code == VectorCode::NonFiniteAttitude);
    bad = s;
    bad[5].attitude *= 2.0;
    CHECK(fit(bad, f.field_ned).why().code == VectorCode::NotARotation);
    bad = s;
    bad[9].current = std::numeric_limits<double>::infinity();
    CHECK(fit(bad, f.field_ned).why().code == VectorCode::NonFiniteSample);
    VectorFitOptions<double> no_current;
    no_current.current = false;
    CHECK(fit(bad, f.field_ned, no_current).ok());  // a term not fitted is not read
  }
  {
    const auto r = fit(s, V3::Zero());
    CHECK(r.status == Status::InvalidFieldStrength);
    CHECK(std::strstr(r.reason(), "model field") != nullptr);
    CHECK(fit(s, V3(std::numeric_limits<double>::quiet_NaN(), 0, 1)).status == Status::InvalidFieldStrength);
  }
  {
    std::vector<VectorSample<double>> few(s.begin(), s.begin() + 6);
    const auto r = fit(few, f.field_ned);
    CHECK(r.status == Status::TooFewSamples);
    CHECK(fit({}, f.field_ned).why().code == VectorCode::NoSamples);
  }
  {
    // Level flight with turns about z only: M's z column and b are not separable.
    std::vector<VectorSample<double>> level(400);
    for (std::size_t k = 0; k < level.size(); ++k) {
      const M3 r = Eigen::AngleAxisd(0.05 * double(k), V3::UnitZ()).toRotationMatrix();
      level[k].attitude = r;
      level[k].reading = f.truth.m() * (r.transpose() * f.field_ned) + f.truth.hard_iron;
      level[k].current = 10 + 5 * std::sin(0.01 * double(k));
      level[k].temperature = 20 + 0.01 * double(k);
    }
    const auto r = fit(level, f.field_ned);
    INFO(r.reason());
    CHECK(r.status == Status::Degenerate);
    CHECK(r.why().code == VectorCode::AttitudeUnexcited);
    CHECK(std::abs(r.why().direction[2]) > 0.99);  // the body z axis
    CHECK(std::strstr(r.reason(), "hard iron") != nullptr);
  }
  {
    auto constant = s;
    for (auto& x : constant) x.current = 12.5;
    const auto r = fit(constant, f.field_ned);
    CHECK(r.why().code == VectorCode::CurrentUnexcited);
    for (auto& x : constant) x.temperature = 30;
    VectorFitOptions<double> no_current;
    no_current.current = false;
    CHECK(fit(constant, f.field_ned, no_current).why().code == VectorCode::TemperatureUnexcited);
  }
  {
    VectorFitOptions<double> o;
    o.min_spread = 2;
    const auto r = fit(s, f.field_ned, o);
    CHECK(r.status == Status::InvalidOption);
    CHECK(std::strstr(r.reason(), "min_spread") != nullptr);
  }
  {
    // An axis wired reversed: M = truth M diag(1, 1, -1), a reflection no sensor's scale, soft
    // iron and mount give. Degenerate with its determinant, the fit kept for the diagnosis; the
    // mount detection says reflection.
    auto mirrored = s;
    const M3 flip = V3(1, 1, -1).asDiagonal();
    for (std::size_t k = 0; k < mirrored.size(); ++k)
      mirrored[k].reading = f.truth.hard_iron + f.truth.m() * flip * (s[k].attitude.transpose() * f.field_ned);
    VectorFitOptions<double> plain;
    plain.current = plain.temperature = false;
    const auto r = fit(mirrored, f.field_ned, plain);
    INFO(r.reason());
    CHECK(r.status == Status::Degenerate);
    CHECK(r.why().code == VectorCode::Reflection);
    CHECK(r.why().value[0] < 0);
    CHECK(r.why().value[0] == Approx(r.m.determinant()));
    CHECK((r.m - f.truth.m() * flip).norm() < 1e-6 * f.truth.m().norm());
    CHECK(std::strstr(r.reason(), "reflection") != nullptr);
    VectorAccumulator<double> acc(f.field_ned, plain);
    for (std::size_t k = 0; k < n; ++k) acc.add(mirrored[k].reading, mirrored[k].attitude);
    CHECK(acc.solve().why().code == VectorCode::Reflection);
    CHECK(detect_mount(acc).code == MountCode::Reflection);
    // The same readings unmirrored are Ok.
    CHECK(fit(s, f.field_ned).ok());
  }
  {
    // The accumulator skips what it cannot use and says how many.
    VectorAccumulator<double> acc(f.field_ned);
    CHECK_FALSE(acc.add(V3(1, std::numeric_limits<double>::quiet_NaN(), 0), M3::Identity()));
    CHECK_FALSE(acc.add(V3(1, 2, 3), M3::Identity() * 2));  // |R'B| = 2 |B|
    CHECK_FALSE(acc.add(V3(1, 2, 3), M3::Identity(), 0, 0, -1));
    CHECK(acc.solve().why().code == VectorCode::NoSamples);
    for (std::size_t k = 0; k < n; ++k) acc.add(s[k].reading, s[k].attitude, s[k].current, s[k].temperature);
    const auto r = acc.solve();
    CHECK(r.ok());
    CHECK(r.rejected == 3);
    CHECK(r.samples == std::int64_t(n));
  }
}
