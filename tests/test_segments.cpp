// segments.hpp: which part of a log is the calibration, checked on simulated logs whose
// distortion changes at known times (a magnet attached at rest, removed during the motion).
#include "catch.hpp"
#include "test_support.hpp"

#include <magcal/fit/segments.hpp>
#include <magcal/baseline/simulation.hpp>

#include <cmath>
#include <limits>
#include <random>

using namespace magcal;

namespace {

constexpr double kField = 50.0;  // uT
constexpr double kRate = 100.0;  // readings per second

/// A field direction that turns continuously (about 1 rad/s, over the whole sphere) while
/// `moving`, and stays put otherwise.
struct Motion {
  double a = 0.3, b = 1.1;
  Eigen::Vector3d step(bool moving, double dt) {
    if (moving) {
      a += 1.0 * dt;
      b += 0.37 * dt;
    }
    return Eigen::Vector3d(std::cos(a) * std::sin(b), std::sin(a) * std::sin(b), std::cos(b));
  }
};

struct Log {
  Eigen::Matrix3Xd h;
  Eigen::VectorXd t;
};

/// Phases of (duration s, moving, hard iron, distortion); between two phases whose distortion
/// differs, `blend_s` seconds in which the hard iron slides from one to the other.
struct Phase {
  double seconds;
  bool moving;
  Eigen::Vector3d b;
  Eigen::Matrix3d a;
};

Log simulate(const std::vector<Phase>& phases, double blend_s, double sigma, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  Motion motion;
  std::vector<Eigen::Vector3d> h;
  std::vector<double> t;
  double now = 0;
  const double dt = 1.0 / kRate;
  for (std::size_t p = 0; p < phases.size(); ++p) {
    const Phase& ph = phases[p];
    const auto n = static_cast<int>(std::lround(ph.seconds * kRate));
    for (int k = 0; k < n; ++k) {
      Eigen::Vector3d b = ph.b;
      Eigen::Matrix3d a = ph.a;
      const double into = k * dt;
      if (p > 0 && into < blend_s && (phases[p - 1].b - ph.b).norm() > 0) {
        const double s = into / blend_s;
        b = (1 - s) * phases[p - 1].b + s * ph.b;
        a = (1 - s) * phases[p - 1].a + s * ph.a;
      }
      const Eigen::Vector3d u = motion.step(ph.moving, dt);
      h.push_back(a * (kField * u) + b + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
      t.push_back(now);
      now += dt;
    }
  }
  Log log;
  log.h.resize(3, static_cast<Eigen::Index>(h.size()));
  log.t.resize(static_cast<Eigen::Index>(t.size()));
  for (std::size_t k = 0; k < h.size(); ++k) {
    log.h.col(static_cast<Eigen::Index>(k)) = h[k];
    log.t(static_cast<Eigen::Index>(k)) = t[k];
  }
  return log;
}

const Eigen::Vector3d kB0(1.0, -2.0, 0.5);  // the board's own hard iron (uT)
const Eigen::Vector3d kMagnet(18.0, -9.0, 12.0);  // with a magnet attached

Eigen::Matrix3d soft_iron() {
  Eigen::Matrix3d a;
  a << 1.08, 0.04, -0.02, 0.04, 0.93, 0.03, -0.02, 0.03, 1.01;
  return a;
}

}  // namespace

TEST_CASE("calibration_window finds the span with the magnet attached", "[segments]") {
  const Eigen::Matrix3d i3 = Eigen::Matrix3d::Identity();
  // 20 s at rest without the magnet; attached (0.5 s) and 4 s at rest; 40 s of motion; removed
  // during the motion (0.5 s); 15 s of motion and 10 s at rest without it.
  const std::vector<Phase> phases = {{20.0, false, kB0, i3},
                                     {4.5, false, kMagnet, soft_iron()},
                                     {40.0, true, kMagnet, soft_iron()},
                                     {15.5, true, kB0, i3},
                                     {10.0, false, kB0, i3}};
  for (const std::uint64_t seed : {1u, 2u, 3u}) {
    const Log log = simulate(phases, 0.5, 0.3, seed);
    const SegmentResult w = calibration_window<double, 3>(log.h, log.t);
    INFO("seed " << seed << ": " << w.reason << "; window [" << w.t0 << ", " << w.t1 << "]");
    REQUIRE(w.ok());
    // The magnet is fully on over [20.5, 64.5) s: the window starts after the attaching and
    // ends before the removal, within a block (0.25 s) of each.
    CHECK(w.t0 >= 20.5);
    CHECK(w.t0 <= 20.5 + 0.5);
    CHECK(w.t1 <= 64.5 + 0.2);
    CHECK(w.t1 >= 64.5 - 0.5);
    // Segments cover every reading once, in order.
    REQUIRE(!w.segments.empty());
    CHECK(w.segments.front().begin == 0);
    CHECK(w.segments.back().end == log.h.cols());
    for (std::size_t s = 1; s < w.segments.size(); ++s)
      CHECK(w.segments[s].begin == w.segments[s - 1].end);
    // The fit of the window recovers the magnet's hard iron.
    const auto fit = two_step_fit<double, 3, model::Full>(Eigen::Matrix3Xd(log.h.middleCols(w.begin, w.end - w.begin)));
    REQUIRE(fit.ok());
    CHECK((fit.calibration.hard_iron() - kMagnet).norm() < 0.2);
  }
}

TEST_CASE("calibration_window keeps a log of one distortion whole, spikes and rests included",
          "[segments]") {
  const Eigen::Matrix3d a = soft_iron();
  const std::vector<Phase> phases = {{10.0, false, kMagnet, a}, {40.0, true, kMagnet, a},
                                     {5.0, false, kMagnet, a}, {20.0, true, kMagnet, a}};
  Log log = simulate(phases, 0.0, 0.3, 7);
  // Spikes: one reading in 500 off by 30 uT.
  for (Eigen::Index k = 250; k < log.h.cols(); k += 500) log.h(0, k) += 30.0;
  const SegmentResult w = calibration_window<double, 3>(log.h, log.t);
  INFO(w.reason);
  REQUIRE(w.ok());
  CHECK(w.begin == 0);
  CHECK(w.end == log.h.cols());
  for (const auto& s : w.segments) CHECK(s.chosen);
  // The rests turn by little, the motion by its ~45 rad (2600 deg) in total.
  double turned = 0;
  for (const auto& s : w.segments) turned += s.turn_deg;
  CHECK(turned > 1500.0);
  CHECK(turned < 4500.0);
}

TEST_CASE("calibration_window in 2-D: a level log with a disturbance switched on", "[segments]") {
  // A level pair turning at 0.5 rad/s; a motor switched on at 30 s adds 8 uT of hard iron.
  const double dt = 1.0 / kRate;
  const auto n = static_cast<Eigen::Index>(60 * kRate);
  Eigen::Matrix2Xd h(2, n);
  Eigen::VectorXd t(n);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> noise(0.0, 0.2);
  for (Eigen::Index k = 0; k < n; ++k) {
    t(k) = static_cast<double>(k) * dt;
    const double psi = 0.5 * t(k);
    const Eigen::Vector2d b = t(k) < 30.0 ? Eigen::Vector2d(2.0, -1.0) : Eigen::Vector2d(10.0, 4.0);
    h.col(k) = Eigen::Vector2d(20.0 * 1.05 * std::cos(psi), 20.0 * 0.95 * std::sin(psi)) + b +
               Eigen::Vector2d(noise(rng), noise(rng));
  }
  const SegmentResult w = calibration_window<double, 2>(h, t);
  INFO(w.reason << " [" << w.t0 << ", " << w.t1 << "]");
  REQUIRE(w.ok());
  CHECK(w.segments.size() == 2);
  // Both halves turn by the same 15 rad; the first in the list wins a tie: either half, whole.
  const bool first = w.t0 < 1.0 && std::abs(w.t1 - 30.0) < 0.3;
  const bool second = std::abs(w.t0 - 30.0) < 0.3 && w.t1 > 59.0;
  CHECK((first || second));
}

TEST_CASE("find_segments / calibration_window: bad input gets a status and a reason", "[segments]") {
  const Log log = simulate({{10.0, true, kB0, Eigen::Matrix3d::Identity()}}, 0.0, 0.3, 5);
  const auto check = [](const SegmentResult& r, Status s) {
    INFO(r.reason);
    CHECK(r.status == s);
    CHECK(std::string(r.reason).size() > 5);
    CHECK(r.segments.empty());
  };
  check(find_segments<double, 3>(Eigen::Matrix3Xd(3, 0), Eigen::VectorXd(0)), Status::TooFewSamples);
  check(find_segments<double, 3>(log.h.leftCols(1), log.t.head(1)), Status::TooFewSamples);
  check(find_segments<double, 3>(log.h, log.t.head(10)), Status::TooFewSamples);
  Eigen::Matrix3Xd nan_h = log.h;
  nan_h(1, 40) = std::numeric_limits<double>::quiet_NaN();
  check(find_segments<double, 3>(nan_h, log.t), Status::NonFiniteInput);
  Eigen::VectorXd t = log.t;
  t(100) = t(99);  // a repeated time
  check(calibration_window<double, 3>(log.h, t), Status::Degenerate);
  SegmentOptions o;
  o.spread_ratio = 1.0;
  check(find_segments<double, 3>(log.h, log.t, o), Status::InvalidOption);
  o = SegmentOptions{};
  o.window_s = std::numeric_limits<double>::quiet_NaN();
  check(find_segments<double, 3>(log.h, log.t, o), Status::InvalidOption);
  o = SegmentOptions{};
  o.block_s = 0;
  check(calibration_window<double, 3>(log.h, log.t, o), Status::InvalidOption);
  // All at rest: no segment has a fit that is Ok.
  const Log still = simulate({{10.0, false, kB0, Eigen::Matrix3d::Identity()}}, 0.0, 0.3, 6);
  const SegmentResult r = calibration_window<double, 3>(still.h, still.t);
  INFO(r.reason);
  CHECK(r.status == Status::Degenerate);
  // A log shorter than two windows is one segment, the whole log the window.
  o = SegmentOptions{};
  o.min_segment_turn_deg = 90;
  const SegmentResult s = calibration_window<double, 3>(log.h.leftCols(300), log.t.head(300), o);
  REQUIRE(s.ok());
  CHECK(s.segments.size() == 1);
  CHECK(s.begin == 0);
  CHECK(s.end == 300);
}

TEST_CASE("calibration_window: times in ms or epoch microseconds are refused; epoch seconds work",
          "[segments]") {
  const Eigen::Matrix3d i3 = Eigen::Matrix3d::Identity();
  const std::vector<Phase> phases = {{10.0, false, kB0, i3}, {4.5, false, kMagnet, soft_iron()},
                                     {30.0, true, kMagnet, soft_iron()}, {10.0, true, kB0, i3}};
  const Log log = simulate(phases, 0.5, 0.3, 9);
  const SegmentResult base = calibration_window<double, 3>(log.h, log.t);
  REQUIRE(base.ok());
  // Seconds since 2026 (1.8e9 s): the same window, shifted.
  const Eigen::VectorXd epoch = log.t.array() + 1.8e9;
  const SegmentResult shifted = calibration_window<double, 3>(log.h, epoch);
  INFO(shifted.reason);
  REQUIRE(shifted.ok());
  // (the same to within a block of 0.25 s, 25 readings: 1.8e9 + t rounds t to 2.4e-7 s, which
  // moves a candidate and a block's edge by a reading or so; measured 2 on x86-64, 5 on aarch64)
  CHECK(std::abs(shifted.begin - base.begin) <= 25);
  CHECK(std::abs(shifted.end - base.end) <= 25);
  // Milliseconds, and epoch microseconds (where adding a 0.05 s step to a double stalls):
  // too sparse for 2-second windows, said so at once.
  for (const double scale : {1e3, 1e6}) {
    const Eigen::VectorXd t = (log.t.array() * scale + (scale > 1e3 ? 1.8e15 : 0.0)).matrix();
    const SegmentResult r = calibration_window<double, 3>(log.h, t);
    INFO(r.reason);
    CHECK(r.status == Status::Degenerate);
    CHECK(std::string(r.reason).find("seconds") != std::string::npos);
  }
}

TEST_CASE("calibration_window: a log of unrelated attitudes (each reading a new direction)", "[segments]") {
  // Successive readings 90 degrees apart on average: the turn is counted in steps of at most
  // 30 degrees, so the log moves (before, the step was 5 x the median turn, 430 degrees, and no
  // segment could turn at all).
  std::mt19937_64 rng(13);
  const auto truth = sim::random_soft_iron_truth<3>(20.0, 0.05, 0.9, 1.1, rng);
  const auto h = sim::readings<double, 3>(truth, 50.0, 0.1, sim::cap_directions(400, 180.0, rng), rng);
  Eigen::VectorXd t(400);
  for (Eigen::Index k = 0; k < 400; ++k) t(k) = 0.1 * double(k);
  const SegmentResult w = calibration_window<double, 3>(h, t);
  INFO(w.reason);
  REQUIRE(w.ok());
  CHECK(w.boundary_turn_deg <= 30.0);
  CHECK(w.begin == 0);
  CHECK(w.end == 400);
}
