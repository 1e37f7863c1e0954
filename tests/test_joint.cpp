// Joint refinement of the calibration and the alignment (joint.hpp), against truth: the Jacobian
// against central differences, recovery of the hard iron, W' = R W, the rotation and the dip
// within the reported sigmas with the body-frame field no worse than the sequential estimate's,
// a vanishing dip weight giving back the sequential estimate, each guard falling back to the
// sequential estimate and saying which, and bad input that never crashes or returns NaN.
#include "catch.hpp"
#include "attitude_support.hpp"
#include "test_support.hpp"

#include <magcal/attitude/alignment.hpp>
#include <magcal/attitude/joint.hpp>
#include <magcal/fit/refine.hpp>

#include <Eigen/Geometry>

#include <cmath>
#include <limits>
#include <random>
#include <string>

using namespace magcal;

namespace {

using test::field_n;
using test::kUpN;
using test::random_rotation;
using test::rotation_about;
using test::rotation_error;

using Mat3X = Eigen::Matrix<double, 3, Eigen::Dynamic>;
using FullFit = FitResult<double, 3, model::Full>;

constexpr double kField = 50.0;

struct Scene {
  Mat3X mag;  // raw, sensor frame
  Mat3X up;   // accelerometer, body frame
};

/// h = A R_am' C_k' f_n F + b + n_m and the specific force g C_k' up_n + n_a (as
/// test_alignment.cpp), for attitudes C_k (body to NED) from `att`.
template <typename Attitude>
Scene scene(Eigen::Index n, const Calibration<double, 3>& cal, const Eigen::Matrix3d& r_am,
            double dip, double sigma_mag, double sigma_acc, std::mt19937_64& rng, Attitude att) {
  std::normal_distribution<double> g(0.0, 1.0);
  const Eigen::Matrix3d a = cal.distortion();
  Scene s{Mat3X(3, n), Mat3X(3, n)};
  for (Eigen::Index k = 0; k < n; ++k) {
    const Eigen::Matrix3d c = att(k);
    const Eigen::Vector3d m_cal = r_am.transpose() * (c.transpose() * field_n(dip)) * kField;
    s.mag.col(k) = a * m_cal + cal.hard_iron() +
                   sigma_mag * kField * Eigen::Vector3d(g(rng), g(rng), g(rng));
    s.up.col(k) = 9.81 * (c.transpose() * kUpN) +
                  sigma_acc * 9.81 * Eigen::Vector3d(g(rng), g(rng), g(rng));
  }
  return s;
}

/// RMS angle (rad) between the body-frame field a calibration gives on noise-free readings at
/// fresh random attitudes and the true one: what a heading would see.
double field_direction_rms(const Calibration<double, 3>& est, const Calibration<double, 3>& cal,
                           const Eigen::Matrix3d& r_am, double dip, std::mt19937_64& rng) {
  const Eigen::Matrix3d a = cal.distortion();
  double s2 = 0.0;
  const int n = 400;
  for (int k = 0; k < n; ++k) {
    const Eigen::Matrix3d c = random_rotation(rng);
    const Eigen::Vector3d body = c.transpose() * field_n(dip);
    const Eigen::Vector3d h = a * (r_am.transpose() * body * kField) + cal.hard_iron();
    const Eigen::Vector3d m = est.apply(h).normalized();
    const double ang = std::atan2(m.cross(body).norm(), m.dot(body));
    s2 += ang * ang;
  }
  return std::sqrt(s2 / n);
}

struct Pipeline {
  FullFit fit;
  AlignmentResult<double> seq;
};

/// The sequential pipeline: refined full-model fit (field strength known), then align().
Pipeline sequential(const Scene& s) {
  TwoStepOptions<double> fo;
  fo.field_strength = kField;
  Pipeline p{refined_fit<model::Full>(s.mag, fo), {}};
  p.seq = align<double>(p.fit.calibration, s.mag, s.up);
  return p;
}

bool finite(const JointResult<double>& r) {
  return r.calibration.hard_iron().allFinite() && r.calibration.correction().allFinite() &&
         r.rotation.allFinite() && std::isfinite(r.dip_rad) && r.covariance.allFinite() &&
         r.rotation_sigma_rad.allFinite() && std::isfinite(r.dip_sigma_rad) &&
         r.hard_iron_sigma.allFinite() && std::isfinite(r.initial_cost) &&
         std::isfinite(r.final_cost) && std::string(r.reason()).size() > 0;
}

/// The result carries the sequential estimate unchanged.
bool is_sequential(const JointResult<double>& r, const AlignmentResult<double>& seq) {
  return !r.joint && r.calibration.hard_iron() == seq.calibration.hard_iron() &&
         r.calibration.correction() == seq.calibration.correction() &&
         r.rotation == seq.rotation && r.dip_rad == seq.dip_rad;
}

Calibration<double, 3> random_cal(std::mt19937_64& rng) {
  return sim::random_soft_iron_truth<3>(20.0, 0.1, 0.8, 1.2, rng);
}

}  // namespace

TEST_CASE("the joint Jacobian matches central differences", "[joint]") {
  using Prob = detail::JointProblem<double>;
  using Row = Prob::Row;
  auto rng = test::seeded(1500, "joint jacobian");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = rotation_about(sim::random_unit_vector(rng), deg_to_rad(12.0));
  auto s = scene(60, cal, r_am, 1.0, 0.01, 0.01, rng,
                 [&](Eigen::Index) { return random_rotation(rng); });
  // Away from the truth: a general (not symmetric) W', an offset b, a field not matching.
  const Eigen::Vector3d b = cal.hard_iron() + Eigen::Vector3d(0.7, -0.4, 0.3);
  Eigen::Matrix3d skew_scale;
  skew_scale << 1.02, 0.015, -0.01, 0.005, 0.97, 0.02, -0.012, 0.008, 1.01;
  const Eigen::Matrix3d w = detail::so3_exp<double>(Eigen::Vector3d(0.03, 0.02, -0.05)) * r_am *
                            cal.correction() * skew_scale;
  const double dip = 0.95, field = 48.0, h = 1e-6;
  auto perturbed = [&](int p, double e, Eigen::Vector3d& bb, Eigen::Matrix3d& ww, double& dd) {
    bb = b;
    ww = w;
    dd = dip;
    if (p < 3) bb(p) += e;
    else if (p < 12) ww((p - 3) % 3, (p - 3) / 3) += e;
    else dd += e;
  };
  double worst_m = 0.0, worst_d = 0.0;
  for (Eigen::Index k = 0; k < s.mag.cols(); ++k) {
    const Eigen::Vector3d hk = s.mag.col(k), u = s.up.col(k).normalized();
    double rm = 0.0, rd = 0.0;
    Row jm, jd;
    REQUIRE(Prob::magnitude(hk, b, w, field, rm, &jm));
    REQUIRE(Prob::dip_residual(hk, u, b, w, dip, rd, &jd));
    for (int p = 0; p < 13; ++p) {
      Eigen::Vector3d bp, bm;
      Eigen::Matrix3d wp, wm;
      double dp = 0.0, dm = 0.0, rp = 0.0, rn = 0.0;
      perturbed(p, h, bp, wp, dp);
      perturbed(p, -h, bm, wm, dm);
      REQUIRE(Prob::magnitude(hk, bp, wp, field, rp, nullptr));
      REQUIRE(Prob::magnitude(hk, bm, wm, field, rn, nullptr));
      const double fm = (rp - rn) / (2.0 * h);
      worst_m = std::max(worst_m, std::abs(fm - jm(p)) / std::max(1.0, std::abs(fm)));
      REQUIRE(Prob::dip_residual(hk, u, bp, wp, dp, rp, nullptr));
      REQUIRE(Prob::dip_residual(hk, u, bm, wm, dm, rn, nullptr));
      const double fd = (rp - rn) / (2.0 * h);
      worst_d = std::max(worst_d, std::abs(fd - jd(p)) / std::max(1.0, std::abs(fd)));
    }
  }
  INFO("worst relative difference: magnitude " << worst_m << ", dip " << worst_d);
  CHECK(worst_m < 1e-6);
  CHECK(worst_d < 1e-6);
  // The rotation's derivative in W' (polar factor), used for the rotation's sigma.
  Eigen::Matrix3d r0;
  Eigen::Matrix<double, 3, 9> jr;
  REQUIRE(detail::polar_rotation<double>(w, r0, &jr));
  CHECK((r0.transpose() * r0 - Eigen::Matrix3d::Identity()).norm() < 1e-12);
  const Eigen::Matrix3d sym = r0.transpose() * w;
  CHECK((sym - sym.transpose()).norm() < 1e-12);
  double worst_r = 0.0;
  for (int p = 0; p < 9; ++p) {
    Eigen::Matrix3d wp = w, wm = w, rp, rn;
    wp(p % 3, p / 3) += h;
    wm(p % 3, p / 3) -= h;
    REQUIRE(detail::polar_rotation<double>(wp, rp, nullptr));
    REQUIRE(detail::polar_rotation<double>(wm, rn, nullptr));
    const Eigen::Vector3d fd = (rotation_error(rp, r0) - rotation_error(rn, r0)) / (2.0 * h);
    worst_r = std::max(worst_r, (fd - jr.col(p)).norm());
  }
  INFO("polar rotation derivative: worst difference " << worst_r);
  CHECK(worst_r < 1e-6);
}

TEST_CASE("the joint estimate recovers the truth within its sigmas and is no worse than the "
          "sequential one", "[joint]") {
  auto rng = test::seeded(1510, "joint recovery");
  double err_seq = 0.0, err_joint = 0.0, b_seq = 0.0, b_joint = 0.0;
  const int trials = 4;
  for (int trial = 0; trial < trials; ++trial) {
    const auto cal = random_cal(rng);
    const Eigen::Matrix3d r_am =
        rotation_about(sim::random_unit_vector(rng), deg_to_rad(5.0 + 3.0 * trial));
    const double dip = deg_to_rad(40.0 + 8.0 * trial);
    const auto s = scene(1500, cal, r_am, dip, 0.005, 0.005, rng,
                         [&](Eigen::Index) { return random_rotation(rng); });
    const auto p = sequential(s);
    REQUIRE(p.fit.ok());
    REQUIRE(p.seq.ok());
    const auto r = joint_refine(p.fit, p.seq, s.mag, s.up);
    INFO("trial " << trial << ": " << r.reason() << "; excitation " << r.excitation
                  << ", dip moved " << rad_to_deg(r.dip_change_rad) << " deg, sv "
                  << r.singular_value_change << ", spread " << r.spread_ratio);
    REQUIRE(r.ok());
    REQUIRE(r.joint);
    REQUIRE(r.covariance_known);
    CHECK(finite(r));
    CHECK(r.calibration.model() == Model::Aligned);
    CHECK(r.final_cost < r.initial_cost);
    CHECK(r.iterations >= 1);
    CHECK(r.magnitude_samples == 1500);
    CHECK(r.dip_samples == 1500);
    const double k = 4.5;
    const Eigen::Vector3d db = r.calibration.hard_iron() - cal.hard_iron();
    INFO("hard iron error " << db.transpose() << ", sigma " << r.hard_iron_sigma.transpose());
    for (int i = 0; i < 3; ++i) CHECK(std::abs(db(i)) <= k * r.hard_iron_sigma(i));
    const Eigen::Matrix3d w_true = r_am * cal.correction();
    for (int p9 = 0; p9 < 9; ++p9) {
      const double e = r.calibration.correction()(p9 % 3, p9 / 3) - w_true(p9 % 3, p9 / 3);
      CHECK(std::abs(e) <= k * std::sqrt(r.covariance(3 + p9, 3 + p9)));
    }
    const Eigen::Vector3d dr = rotation_error(r.rotation, r_am);
    INFO("rotation error (deg) " << rad_to_deg(dr.norm()) << ", sigma (deg) "
                                 << rad_to_deg(r.rotation_sigma_rad.maxCoeff()));
    for (int i = 0; i < 3; ++i) CHECK(std::abs(dr(i)) <= k * r.rotation_sigma_rad(i));
    CHECK(std::abs(r.dip_rad - dip) <= k * r.dip_sigma_rad);
    // The sigmas are of the order the noise implies, and the dip term tightens the hard iron.
    CHECK(r.rotation_sigma_rad.maxCoeff() < 1e-3);
    CHECK(r.dip_sigma_rad > 1e-5);
    CHECK(r.hard_iron_sigma.maxCoeff() < p.fit.hard_iron_sigma().maxCoeff());
    std::mt19937_64 same = rng;  // the same held-out attitudes for both
    err_seq += field_direction_rms(p.seq.calibration, cal, r_am, dip, same);
    same = rng;
    err_joint += field_direction_rms(r.calibration, cal, r_am, dip, same);
    b_seq += (p.seq.calibration.hard_iron() - cal.hard_iron()).squaredNorm();
    b_joint += db.squaredNorm();
  }
  INFO("body-frame field direction RMS (deg): sequential " << rad_to_deg(err_seq / trials)
       << ", joint " << rad_to_deg(err_joint / trials) << "; hard iron RMS sequential "
       << std::sqrt(b_seq / trials) << ", joint " << std::sqrt(b_joint / trials));
  CHECK(err_joint <= err_seq);
  CHECK(b_joint <= b_seq);
}

TEST_CASE("a vanishing dip weight gives back the sequential estimate", "[joint]") {
  auto rng = test::seeded(1520, "joint small weight");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = rotation_about(sim::random_unit_vector(rng), deg_to_rad(10.0));
  const auto s = scene(1500, cal, r_am, deg_to_rad(60.0), 0.005, 0.005, rng,
                       [&](Eigen::Index) { return random_rotation(rng); });
  const auto p = sequential(s);
  REQUIRE(p.seq.ok());
  auto moved = [&](const JointResult<double>& r) {
    // Largest change of b in the fit's sigmas, of W' and of the dip in the alignment's sigma.
    const Eigen::Vector3d db = (r.calibration.hard_iron() - p.seq.calibration.hard_iron())
                                   .cwiseQuotient(p.fit.hard_iron_sigma());
    const double dw =
        (r.calibration.correction() - p.seq.calibration.correction()).cwiseAbs().maxCoeff();
    return std::max({db.cwiseAbs().maxCoeff(), dw / 1e-4,
                     std::abs(r.dip_rad - p.seq.dip_rad) / p.seq.dip_sigma_rad()});
  };
  JointOptions<double> o;
  o.dip_weight = 1e-8;
  const auto tiny = joint_refine(p.fit, p.seq, s.mag, s.up, o);
  INFO("tiny weight: " << tiny.reason() << ", moved " << moved(tiny));
  // Taken (measured: Ok after 1 iteration, 0.0007 sigma from the sequential), not refused: a
  // refusal would return the sequential estimate and pass the next check trivially.
  CHECK(tiny.joint);
  CHECK(tiny.why().code == JointCode::Ok);
  CHECK(finite(tiny));
  CHECK(moved(tiny) < 0.05);
  o.dip_weight = 0.0;
  const auto zero = joint_refine(p.fit, p.seq, s.mag, s.up, o);
  INFO("zero weight: " << zero.reason() << ", moved " << moved(zero));
  CHECK(finite(zero));
  CHECK(moved(zero) < 0.05);
  CHECK(zero.dip_rad == p.seq.dip_rad);
  const auto full = joint_refine(p.fit, p.seq, s.mag, s.up);
  REQUIRE(full.joint);
  INFO("unit weight moved " << moved(full));
  CHECK(moved(full) > 0.2);  // the weight matters
}

TEST_CASE("the guards fall back to the sequential estimate and say which fired", "[joint]") {
  auto rng = test::seeded(1530, "joint guards");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = rotation_about(sim::random_unit_vector(rng), deg_to_rad(8.0));
  const double dip = deg_to_rad(55.0);
  SECTION("rotations about one body axis only: the sequential alignment is not Ok") {
    // The calibration from a full sphere of attitudes; the alignment from a spin about the body
    // z axis alone, which leaves the rotation about it traded against the dip (Degenerate).
    const auto rich = scene(1500, cal, r_am, dip, 0.005, 0.005, rng,
                            [&](Eigen::Index) { return random_rotation(rng); });
    Pipeline p = sequential(rich);
    REQUIRE(p.fit.ok());
    const Eigen::Matrix3d tilt = rotation_about(Eigen::Vector3d(1.0, 0.3, 0.0), deg_to_rad(50.0));
    const auto s = scene(1500, cal, r_am, dip, 0.005, 0.005, rng, [&](Eigen::Index k) {
      const double a = 2.0 * pi<double> * double(k % 500) / 500.0;
      return Eigen::Matrix3d(tilt * rotation_about(Eigen::Vector3d::UnitZ(), a));
    });
    // With noise, align() slides along the blind valley to a minimum near the pole (dip about
    // 89 deg): refused as near_pole without an expected dip (test_alignment), and here, with the
    // expected dip, as dip_implausible (the CLI with --location).
    AlignmentOptions<double> ao;
    ao.expected_dip_rad = dip;
    p.seq = align<double>(p.fit.calibration, s.mag, s.up, ao);
    INFO("alignment: " << p.seq.reason());
    REQUIRE(p.seq.status == Status::Degenerate);
    const auto r = joint_refine(p.fit, p.seq, s.mag, s.up);
    CHECK(r.why().code == JointCode::SequentialNotOk);
    CHECK(r.status == Status::Degenerate);
    CHECK_FALSE(r.joint);
    CHECK_FALSE(r.usable());
    CHECK(is_sequential(r, p.seq));
    CHECK(finite(r));
    CHECK(std::string(r.reason()).find("sequential alignment is not Ok") != std::string::npos);
  }
  SECTION("little rotation variety: the excitation guard") {
    // Yaw all round, tilted only within a few degrees of one attitude: the alignment is
    // determined (sequential Ok), but only just.
    std::uniform_real_distribution<double> yaw(0.0, 2.0 * pi<double>), t(-1.0, 1.0);
    const Eigen::Matrix3d base = random_rotation(rng);
    double tilt_deg = 0.0;
    JointResult<double> r;
    Pipeline p;
    Scene data;
    for (tilt_deg = 2.0; tilt_deg <= 40.0; tilt_deg *= 1.5) {
      data = scene(1500, cal, r_am, dip, 0.005, 0.005, rng, [&](Eigen::Index) {
        const Eigen::Vector3d ax(t(rng), t(rng), 0.0);
        return Eigen::Matrix3d(rotation_about(Eigen::Vector3d::UnitZ(), yaw(rng)) *
                               rotation_about(ax, deg_to_rad(tilt_deg) * ax.norm()) * base);
      });
      p = sequential(data);
      if (!p.seq.ok()) continue;
      r = joint_refine(p.fit, p.seq, data.mag, data.up);
      break;
    }
    INFO("tilt " << tilt_deg << " deg: alignment " << p.seq.reason() << "; joint " << r.reason()
                 << ", excitation " << r.excitation);
    REQUIRE(p.seq.ok());
    CHECK(r.why().code == JointCode::LowExcitation);
    CHECK(r.status == Status::Degenerate);
    CHECK(r.usable());
    CHECK(r.excitation < 0.1);
    CHECK(r.excitation > 0.0);
    CHECK(is_sequential(r, p.seq));
    CHECK(r.rotation_sigma_rad == p.seq.rotation_sigma_rad());
    CHECK(std::string(r.reason()).find("rotation variety") != std::string::npos);
    // Without the guard the joint fit runs on the same data.
    JointOptions<double> o;
    o.min_excitation = 0.0;
    o.max_dip_change_rad = o.max_singular_value_change = o.max_spread_ratio = 1e9;
    const auto unguarded = joint_refine(p.fit, p.seq, data.mag, data.up, o);
    INFO("unguarded: " << unguarded.reason() << ", dip moved "
                       << rad_to_deg(unguarded.dip_change_rad)
                       << " deg, sv " << unguarded.singular_value_change);
    CHECK(unguarded.why().code != JointCode::LowExcitation);
    // ... and breaks as on BROAD: the dip or the soft iron moves further than the guards allow.
    CHECK((std::abs(unguarded.dip_change_rad) > JointOptions<double>{}.max_dip_change_rad ||
           unguarded.singular_value_change > JointOptions<double>{}.max_singular_value_change));
  }
  SECTION("each threshold, tightened, fires its own guard") {
    const auto s = scene(1500, cal, r_am, dip, 0.005, 0.005, rng,
                         [&](Eigen::Index) { return random_rotation(rng); });
    const auto p = sequential(s);
    REQUIRE(p.seq.ok());
    const auto ok = joint_refine(p.fit, p.seq, s.mag, s.up);
    REQUIRE(ok.joint);
    CHECK(ok.excitation > 0.3);
    CHECK(std::abs(ok.dip_change_rad) > 0.0);
    CHECK(ok.singular_value_change > 0.0);
    CHECK(ok.spread_ratio > 0.5);
    struct Tight {
      JointOptions<double> o;
      JointCode code;
      const char* word;
    };
    JointOptions<double> a, b, c, d;
    a.min_excitation = 0.999;
    b.max_dip_change_rad = 0.5 * std::abs(ok.dip_change_rad);
    c.max_singular_value_change = 0.5 * ok.singular_value_change;
    d.max_spread_ratio = 0.5 * ok.spread_ratio;
    for (const Tight& t : {Tight{a, JointCode::LowExcitation, "excitation"},
                           Tight{b, JointCode::DipMoved, "dip"},
                           Tight{c, JointCode::SingularValuesMoved, "singular value"},
                           Tight{d, JointCode::SpreadIncreased, "spread"}}) {
      const auto r = joint_refine(p.fit, p.seq, s.mag, s.up, t.o);
      INFO(to_string(t.code) << ": " << r.reason());
      CHECK(r.why().code == t.code);
      CHECK(r.status == Status::Degenerate);
      CHECK(r.usable());
      CHECK(is_sequential(r, p.seq));
      CHECK(finite(r));
      CHECK(std::string(r.reason()).find(t.word) != std::string::npos);
    }
  }
}

TEST_CASE("bad input to the joint refinement never crashes and never gives NaN", "[joint]") {
  auto rng = test::seeded(1540, "joint bad input");
  const auto cal = random_cal(rng);
  const Eigen::Matrix3d r_am = rotation_about(sim::random_unit_vector(rng), deg_to_rad(8.0));
  auto s = scene(400, cal, r_am, deg_to_rad(50.0), 0.005, 0.005, rng,
                 [&](Eigen::Index) { return random_rotation(rng); });
  const auto p = sequential(s);
  REQUIRE(p.seq.ok());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  SECTION("a NaN reading and a NaN gravity are skipped") {
    s.mag(1, 3) = nan;
    s.up(0, 7) = nan;
    const auto r = joint_refine(p.fit, p.seq, s.mag, s.up);
    INFO(r.reason());
    CHECK(finite(r));
    CHECK(r.rejected == 1);  // sample 7 still has its magnitude residual
    CHECK(r.magnitude_samples == 399);
    CHECK(r.dip_samples == 398);
  }
  SECTION("with a time column the ends have no dip residual, as in align() with the delay") {
    const Eigen::VectorXd time = Eigen::VectorXd::LinSpaced(400, 0.0, 3.99);  // 100 Hz
    const auto r = joint_refine(p.fit, p.seq, s.mag, s.up, {}, time);
    INFO(r.reason());
    CHECK(r.joint);
    CHECK(finite(r));
    CHECK(r.magnitude_samples == 400);
    CHECK(r.dip_samples == 380);  // t_k within 0.1 s of either end skipped
    CHECK(r.rejected == 0);
  }
  SECTION("every reading NaN, or no samples") {
    Mat3X all = s.mag;
    all.setConstant(nan);
    const auto r = joint_refine(p.fit, p.seq, all, s.up);
    CHECK(r.why().code == JointCode::TooFewSamples);
    CHECK(r.status == Status::TooFewSamples);
    CHECK(finite(r));
    CHECK(is_sequential(r, p.seq));
    const auto e = joint_refine(p.fit, p.seq, Mat3X(3, 0), Mat3X(3, 0));
    CHECK(e.why().code == JointCode::TooFewSamples);
    CHECK(finite(e));
  }
  SECTION("mismatched sizes") {
    const Mat3X shorter = s.up.leftCols(300);
    const auto r = joint_refine(p.fit, p.seq, s.mag, shorter);
    CHECK(r.why().code == JointCode::SizeMismatch);
    CHECK(r.status == Status::InvalidOption);
    CHECK(finite(r));
    const auto t =
        joint_refine(p.fit, p.seq, s.mag, s.up, {}, Eigen::VectorXd::LinSpaced(10, 0.0, 1.0));
    CHECK(t.why().code == JointCode::SizeMismatch);
    Eigen::VectorXd back = Eigen::VectorXd::LinSpaced(400, 0.0, 4.0);
    back(100) = back(99);
    CHECK(joint_refine(p.fit, p.seq, s.mag, s.up, {}, back).why().code == JointCode::NoTime);
    auto delayed = p.seq;
    delayed.delay_s = 0.01;
    CHECK(joint_refine(p.fit, delayed, s.mag, s.up).why().code == JointCode::NoTime);
    // A delay beyond max_delay_s would extrapolate gravity past the samples kept.
    const Eigen::VectorXd times = Eigen::VectorXd::LinSpaced(400, 0.0, 4.0);
    delayed.delay_s = 0.2;
    const auto far = joint_refine(p.fit, delayed, s.mag, s.up, {}, times);
    CHECK(far.why().code == JointCode::InvalidOption);
    CHECK_FALSE(far.joint);
    CHECK(finite(far));
  }
  SECTION("non-finite or not Ok inputs, invalid options") {
    auto bad = p.seq;
    bad.calibration =
        Calibration<double, 3>(Eigen::Vector3d(nan, 0, 0), Eigen::Matrix3d::Identity());
    const auto r = joint_refine(p.fit, bad, s.mag, s.up);
    CHECK(r.why().code == JointCode::NonFiniteInput);
    CHECK(r.status == Status::NonFiniteInput);
    CHECK_FALSE(r.joint);
    auto no_rms = p.seq;
    no_rms.residual_rms = 0.0;
    CHECK(joint_refine(p.fit, no_rms, s.mag, s.up).why().code == JointCode::NonFiniteInput);
    auto fit = p.fit;
    fit.refinement.noise_sigma = nan;
    CHECK(joint_refine(fit, p.seq, s.mag, s.up).why().code == JointCode::FitNotOk);
    fit = p.fit;
    fit.set(Status::Degenerate, fit.why());
    CHECK(joint_refine(fit, p.seq, s.mag, s.up).why().code == JointCode::FitNotOk);
    fit = p.fit;  // a robust fit: its scale is not the plain noise sigma the joint cost needs
    fit.refinement.loss = Loss::Huber;
    CHECK(joint_refine(fit, p.seq, s.mag, s.up).why().code == JointCode::FitNotOk);
    JointOptions<double> o;
    o.dip_weight = -1.0;
    CHECK(joint_refine(p.fit, p.seq, s.mag, s.up, o).why().code == JointCode::InvalidOption);
    o = {};
    o.max_spread_ratio = nan;
    CHECK(joint_refine(p.fit, p.seq, s.mag, s.up, o).status == Status::InvalidOption);
    o = {};
    o.max_iterations = 0;
    const auto q = joint_refine(p.fit, p.seq, s.mag, s.up, o);
    CHECK(q.why().code == JointCode::InvalidOption);
    CHECK(finite(q));
    CHECK(is_sequential(q, p.seq));
  }
}
