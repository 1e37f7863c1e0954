// `magcal fit` and `magcal apply` on simulated logs, against the truth that made them.
// Done-means of the core issue: a full-sphere log with noise 0.1% of the field recovers the
// hard iron within 0.05% of the field and the scale factors within 1e-3; a 90-degree cap (a
// hemisphere) within 0.5% and 5e-3. (The expected errors at 5000 samples are ~20x smaller:
// sigma sqrt(3/N) = 0.0025% of the field on the full sphere.)
#include "catch.hpp"
#include "cli_support.hpp"
#include "log_writer.hpp"
#include "test_support.hpp"

#include <magcal/baseline/flight.hpp>

#include <nlohmann/json.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <cstdio>
#include <random>
#include <tuple>

using namespace magcal;
using magcal::test::quote;

namespace {
const std::string kCli = MAGCAL_CLI_PATH;

struct Log {
  Calibration3d truth;
  double field;
};

Log write_log(const std::string& path, double cap_deg, double noise_frac, std::uint64_t seed) {
  auto rng = magcal::test::seeded(seed, "CLI log");
  Log log{sim::random_axis_truth<3>(2.0 * 48500.0, 0.8, 1.2, rng), 48500.0};
  const auto h = sim::readings<double, 3>(log.truth, log.field, noise_frac * log.field,
                                          sim::cap_directions(5000, cap_deg, rng), rng);
  std::FILE* f = std::fopen(path.c_str(), "w");
  std::fprintf(f, "t_s,mx,my,mz,temperature\n");
  for (Eigen::Index k = 0; k < h.cols(); ++k)
    std::fprintf(f, "%.2f,%.10g,%.10g,%.10g,21.5\n", 0.01 * double(k), h(0, k), h(1, k), h(2, k));
  std::fclose(f);
  return log;
}

void check_fit(const nlohmann::json& j, const Log& log, double tol_b_frac, double tol_sf) {
  REQUIRE(j["status"] == "ok");
  CHECK(j["model"] == "axis");
  CHECK(j["dim"] == 3);
  CHECK(j["samples"] == 5000);
  CHECK(j["field_source"] == "given");
  double worst_b = 0, worst_s = 0;
  for (int i = 0; i < 3; ++i) {
    worst_b = std::max(worst_b, std::abs(j["hard_iron"][i].get<double>() - log.truth.hard_iron()(i)));
    worst_s = std::max(worst_s, std::abs(j["scale_factors"][i].get<double>() - log.truth.scale_factors()(i)));
    CHECK(std::abs(j["correction"][i][i].get<double>() * j["scale_factors"][i].get<double>() - 1.0) < 1e-12);
  }
  std::printf("magcal fit: hard iron error %.4f%% of the field, scale factor error %.2e\n",
              100 * worst_b / log.field, worst_s);
  CHECK(worst_b < tol_b_frac * log.field);
  CHECK(worst_s < tol_sf);
}
}  // namespace

TEST_CASE("magcal fit: full sphere, noise 0.1%", "[cli]") {
  magcal::test::TempDir dir;
  const auto log = write_log(dir.file("log.csv"), 180.0, 0.001, 11);
  const auto r = magcal::test::run(kCli + " fit --field 48500 --output " + quote(dir.file("cal.json")) +
                                   " " + quote(dir.file("log.csv")));
  REQUIRE(r.exit_code == 0);
  const auto j = nlohmann::json::parse(r.out);
  check_fit(j, log, 0.0005, 1e-3);
  CHECK(nlohmann::json::parse(magcal::test::slurp(dir.file("cal.json"))) == j);

  // apply: the calibrated magnitudes sit on the field strength.
  const auto a = magcal::test::run(kCli + " apply --calibration " + quote(dir.file("cal.json")) + " " +
                                   quote(dir.file("log.csv")));
  REQUIRE(a.exit_code == 0);
  std::size_t lines = 0;
  double worst = 0;
  std::size_t pos = a.out.find('\n') + 1;  // skip the header
  CHECK(a.out.substr(0, pos) == "t_s,mx,my,mz,temperature\n");
  while (pos < a.out.size()) {
    const std::size_t end = a.out.find('\n', pos);
    double t, x, y, z, temp;
    REQUIRE(std::sscanf(a.out.substr(pos, end - pos).c_str(), "%lf,%lf,%lf,%lf,%lf", &t, &x, &y, &z, &temp) == 5);
    worst = std::max(worst, std::abs(std::sqrt(x * x + y * y + z * z) - 48500.0));
    CHECK(temp == 21.5);
    ++lines;
    pos = end + 1;
  }
  CHECK(lines == 5000);
  CHECK(worst < 6 * 48.5);  // 6 sigma of the radial noise
}

TEST_CASE("magcal fit: 90-degree cap, noise 0.1%", "[cli]") {
  magcal::test::TempDir dir;
  const auto log = write_log(dir.file("log.csv"), 90.0, 0.001, 12);
  const auto r = magcal::test::run(kCli + " fit --field 48500 " + quote(dir.file("log.csv")));
  REQUIRE(r.exit_code == 0);
  check_fit(nlohmann::json::parse(r.out), log, 0.005, 5e-3);
}

TEST_CASE("magcal fit: no field given, det(W) = 1 and the field is estimated", "[cli]") {
  magcal::test::TempDir dir;
  const auto log = write_log(dir.file("log.csv"), 180.0, 0.001, 13);
  const auto r = magcal::test::run(kCli + " fit " + quote(dir.file("log.csv")));
  REQUIRE(r.exit_code == 0);
  const auto j = nlohmann::json::parse(r.out);
  CHECK(j["field_source"] == "estimated");
  const double g = std::cbrt(log.truth.scale_factors().prod());
  CHECK(std::abs(j["field"].get<double>() - 48500.0 * g) < 1e-3 * 48500.0);
}

TEST_CASE("magcal fit: --window and --columns select rows and columns", "[cli]") {
  magcal::test::TempDir dir;
  write_log(dir.file("log.csv"), 180.0, 0.001, 14);
  const auto r = magcal::test::run(kCli + " fit --field 48500 --window 0,9.995 --columns mx,my,mz " +
                                   quote(dir.file("log.csv")));
  REQUIRE(r.exit_code == 0);
  const auto j = nlohmann::json::parse(r.out);
  CHECK(j["samples"] == 1000);  // t_s = 0.00 .. 9.99
  CHECK(j["status"] == "ok");
  // A 2-D fit of the x,y columns of 3-D data is refused or fitted, never garbage: here the
  // pair traces a filled disc, not an ellipse, and the fit leaves large residuals.
  const auto r2 = magcal::test::run(kCli + " fit --dim 2 --columns mx,my " + quote(dir.file("log.csv")));
  const auto j2 = nlohmann::json::parse(r2.out);
  if (j2["status"] == "ok") CHECK(j2["residual_rms"].get<double>() > 1000.0);
  else CHECK(r2.exit_code == 3);
}

TEST_CASE("magcal fit: data that cannot be calibrated exit with 3 and say why", "[cli]") {
  magcal::test::TempDir dir;
  std::FILE* f = std::fopen(dir.file("level.csv").c_str(), "w");
  std::fprintf(f, "mx,my,mz\n");
  for (int k = 0; k < 360; ++k) {
    const double a = magcal::deg_to_rad(double(k));
    std::fprintf(f, "%.6f,%.6f,%.6f\n", 20000 * std::cos(a) + 300, 20000 * std::sin(a) - 100, 44000.0 + (k % 7));
  }
  std::fclose(f);
  const auto r = magcal::test::run(kCli + " fit " + quote(dir.file("level.csv")));
  CHECK(r.exit_code == 3);
  const auto j = nlohmann::json::parse(r.out);
  CHECK(j["status"] == "degenerate");
  CHECK(j["reason"].get<std::string>().find("z axis") != std::string::npos);
  CHECK(j["hard_iron"].is_null());
}

TEST_CASE("magcal fit: the acceptance gates in the JSON, on stderr and in the exit code", "[cli][quality]") {
  magcal::test::TempDir dir;
  // A clean full-sphere log: every gate passes, the unit (a column suffix) makes the mGauss
  // limits absolute and the field-range gate evaluated.
  {
    auto rng = magcal::test::seeded(860, "CLI quality: clean");
    const Calibration3d truth = sim::random_axis_truth<3>(0.3 * 48500.0, 0.9, 1.1, rng);
    const auto h = sim::readings<double, 3>(truth, 48500.0, 0.005 * 48500.0, sim::cap_directions(600, 180.0, rng), rng);
    std::FILE* f = std::fopen(dir.file("clean.csv").c_str(), "w");
    std::fprintf(f, "mx_nT,my_nT,mz_nT\n");
    for (Eigen::Index k = 0; k < h.cols(); ++k) std::fprintf(f, "%.10g,%.10g,%.10g\n", h(0, k), h(1, k), h(2, k));
    std::fclose(f);
  }
  const auto clean = magcal::test::run(kCli + " fit " + quote(dir.file("clean.csv")), dir.file("clean.err"));
  CHECK(clean.exit_code == 0);
  const auto jc = nlohmann::json::parse(clean.out);
  CHECK(jc["quality"]["verdict"] == "accept");
  CHECK(jc["quality"]["gates"].size() == std::size_t(kGateCount));
  for (const auto& g : jc["quality"]["gates"]) {
    CHECK(g.contains("name"));
    CHECK(g.contains("value"));
    CHECK(g.contains("limit"));
    CHECK(g["pass"] == true);
    CHECK(g["hard"].is_boolean());
    if (g["name"] == "field_range") {
      CHECK(g["evaluated"] == true);
      CHECK(g["unit"] == "mG");
      CHECK(std::abs(g["value"].get<double>() - 485.0) < 15.0);
      CHECK(g["limit"] == nlohmann::json::array({150.0, 950.0}));
    }
  }
  CHECK(magcal::test::slurp(dir.file("clean.err")).find("gate") == std::string::npos);

  // A yaw-only swing with 5 degrees of wobble: Ok, and rejected by single_axis (exit 3 by
  // default, named on stderr with its numbers; --accept warn: the same lines, exit 0).
  {
    auto rng = magcal::test::seeded(861, "CLI quality: yaw swing");
    const Calibration3d truth = sim::random_axis_truth<3>(0.3 * 48500.0, 0.9, 1.1, rng);
    const double dip = deg_to_rad(60.0), w = deg_to_rad(5.0);
    Eigen::Matrix3Xd dirs(3, 600);
    for (Eigen::Index k = 0; k < dirs.cols(); ++k) {
      const double t = double(k) / double(dirs.cols());
      const Eigen::Matrix3d r = (Eigen::AngleAxisd(4.0 * pi<double> * t, Eigen::Vector3d::UnitZ()) *
                                 Eigen::AngleAxisd(w * std::sin(2.0 * pi<double> * 11.9 * t + 1.0), Eigen::Vector3d::UnitY()) *
                                 Eigen::AngleAxisd(w * std::sin(2.0 * pi<double> * 7.3 * t), Eigen::Vector3d::UnitX()))
                                    .toRotationMatrix();
      dirs.col(k) = r.transpose() * Eigen::Vector3d(std::cos(dip), 0.0, std::sin(dip));
    }
    const auto h = sim::readings<double, 3>(truth, 48500.0, 0.005 * 48500.0, dirs, rng);
    std::FILE* f = std::fopen(dir.file("yaw.csv").c_str(), "w");
    std::fprintf(f, "mx,my,mz\n");
    for (Eigen::Index k = 0; k < h.cols(); ++k) std::fprintf(f, "%.10g,%.10g,%.10g\n", h(0, k), h(1, k), h(2, k));
    std::fclose(f);
  }
  const auto strict = magcal::test::run(kCli + " fit " + quote(dir.file("yaw.csv")), dir.file("strict.err"));
  CHECK(strict.exit_code == 3);
  const auto js = nlohmann::json::parse(strict.out);
  CHECK(js["status"] == "ok");
  CHECK(js["quality"]["verdict"] == "reject");
  bool named = false;
  for (const auto& g : js["quality"]["gates"])
    if (g["name"] == "single_axis") {
      named = true;
      CHECK(g["pass"] == false);
      CHECK(g["hard"] == true);
      CHECK(g["value"].get<double>() < 8.0);
      CHECK(g["limit"] == 8.0);
      CHECK(g["unit"] == "deg");
    }
  CHECK(named);
  const std::string err = magcal::test::slurp(dir.file("strict.err"));
  INFO(err);
  CHECK(err.find("gate single_axis failed (hard): ") != std::string::npos);
  CHECK(err.find("at least 8 deg") != std::string::npos);
  CHECK(err.find("rejected") != std::string::npos);
  const auto warn = magcal::test::run(kCli + " fit --accept warn " + quote(dir.file("yaw.csv")), dir.file("warn.err"));
  CHECK(warn.exit_code == 0);
  CHECK(nlohmann::json::parse(warn.out)["quality"] == js["quality"]);
  CHECK(magcal::test::slurp(dir.file("warn.err")).find("gate single_axis failed (hard)") != std::string::npos);
  // One model (--model): its gates too.
  const auto one = magcal::test::run(kCli + " fit --model sphere " + quote(dir.file("yaw.csv")), dir.file("one.err"));
  CHECK(one.exit_code == 3);
  CHECK(nlohmann::json::parse(one.out)["quality"]["verdict"] == "reject");
  CHECK(magcal::test::run(kCli + " fit --accept maybe " + quote(dir.file("yaw.csv")), dir.file("bad.err")).exit_code == 2);
}

TEST_CASE("magcal fit: the refinement's sigmas, --no-refine and --robust", "[cli]") {
  magcal::test::TempDir dir;
  const auto log = write_log(dir.file("log.csv"), 90.0, 0.005, 15);
  const auto r = magcal::test::run(kCli + " fit --field 48500 --model axis " + quote(dir.file("log.csv")));
  REQUIRE(r.exit_code == 0);
  const auto j = nlohmann::json::parse(r.out);
  REQUIRE(j["status"] == "ok");
  CHECK(j["refined"] == true);
  CHECK(j["loss"] == "none");
  CHECK(j["iterations"].get<int>() >= 1);
  REQUIRE(j["hard_iron_sigma"].is_array());
  REQUIRE(j["covariance"]["matrix"].size() == 6);
  CHECK(j["covariance"]["layout"] == "b_x b_y b_z A_xx A_yy A_zz");
  for (int i = 0; i < 3; ++i) {
    const double s = j["hard_iron_sigma"][i].get<double>();
    CHECK(s > 0.0);
    CHECK(std::abs(s * s - j["covariance"]["matrix"][i][i].get<double>()) < 1e-12 * s * s);
    // The truth lies within 5 of the reported sigmas.
    CHECK(std::abs(j["hard_iron"][i].get<double>() - log.truth.hard_iron()(i)) < 5.0 * s);
  }
  CHECK(std::abs(j["noise_sigma"].get<double>() - 0.005 * 48500.0) < 0.1 * 0.005 * 48500.0);

  const auto plain = nlohmann::json::parse(
      magcal::test::run(kCli + " fit --field 48500 --model axis --no-refine " + quote(dir.file("log.csv"))).out);
  CHECK(plain["status"] == "ok");
  CHECK(plain["refined"] == false);
  CHECK(plain["termination"] == "not_run");
  CHECK(plain["hard_iron_sigma"].is_null());
  CHECK(plain["covariance"].is_null());

  // Spikes on 5 % of the rows: the robust fit stays near the truth and counts them.
  std::FILE* in = std::fopen(dir.file("log.csv").c_str(), "r");
  std::FILE* out = std::fopen(dir.file("spiky.csv").c_str(), "w");
  char line[256];
  int row = 0;
  while (std::fgets(line, sizeof line, in)) {
    double t, x, y, z, temp;
    if (row++ > 0 && row % 20 == 0 && std::sscanf(line, "%lf,%lf,%lf,%lf,%lf", &t, &x, &y, &z, &temp) == 5)
      std::fprintf(out, "%.2f,%.10g,%.10g,%.10g,21.5\n", t, x + 15000.0, y, z - 8000.0);
    else std::fputs(line, out);
  }
  std::fclose(in);
  std::fclose(out);
  const auto robust = nlohmann::json::parse(
      magcal::test::run(kCli + " fit --field 48500 --robust cauchy " + quote(dir.file("spiky.csv"))).out);
  REQUIRE(robust["status"] == "ok");
  CHECK(robust["loss"] == "cauchy");
  CHECK(robust["outliers"].get<int>() >= 200);
  CHECK(robust["start_reweightings"].get<int>() > 0);
  for (int i = 0; i < 3; ++i)
    CHECK(std::abs(robust["hard_iron"][i].get<double>() - log.truth.hard_iron()(i)) <
          5.0 * j["hard_iron_sigma"][i].get<double>() + 2.0 * std::abs(j["hard_iron"][i].get<double>() - log.truth.hard_iron()(i)));
  // The default, --robust auto: the clean log's test finds nothing; on the spiky one it finds the
  // spikes and refits with Cauchy, near the truth as well; --robust none keeps least squares.
  REQUIRE(j["spikes"].is_object());
  CHECK(j["spikes"]["found"] == false);
  CHECK(j["loss"] == "none");
  const auto dflt = nlohmann::json::parse(
      magcal::test::run(kCli + " fit --field 48500 " + quote(dir.file("spiky.csv"))).out);
  REQUIRE(dflt["status"] == "ok");
  REQUIRE(dflt["spikes"].is_object());
  CHECK(dflt["spikes"]["found"] == true);
  CHECK(dflt["spikes"]["refitted"] == true);
  CHECK(dflt["spikes"]["count"].get<int>() > dflt["spikes"]["critical"].get<int>());
  CHECK(dflt["loss"] == "cauchy");
  const auto none = nlohmann::json::parse(
      magcal::test::run(kCli + " fit --field 48500 --robust none " + quote(dir.file("spiky.csv"))).out);
  CHECK(none["spikes"].is_null());
  CHECK(none["loss"] == "none");
  for (int i = 0; i < 3; ++i) {
    const double e_auto = std::abs(dflt["hard_iron"][i].get<double>() - log.truth.hard_iron()(i));
    const double e_none = std::abs(none["hard_iron"][i].get<double>() - log.truth.hard_iron()(i));
    CHECK(e_auto < 5.0 * j["hard_iron_sigma"][i].get<double>() +
                       2.0 * std::abs(j["hard_iron"][i].get<double>() - log.truth.hard_iron()(i)));
    CHECK(e_auto < e_none);
  }
}

TEST_CASE("magcal fit --accel: the magnetometer's mounting rotation, and apply uses it", "[cli]") {
  magcal::test::TempDir dir;
  auto rng = magcal::test::seeded(16, "CLI alignment");
  std::normal_distribution<double> g(0.0, 1.0);
  const auto truth = sim::random_soft_iron_truth<3>(20.0, 0.05, 0.9, 1.1, rng);
  // The calibrated magnetometer frame is 6 degrees off the accelerometer's (body) frame.
  const Eigen::Matrix3d mount =
      Eigen::AngleAxisd(deg_to_rad(6.0), Eigen::Vector3d(1.0, -2.0, 0.5).normalized()).toRotationMatrix();
  const double dip = deg_to_rad(64.0), field = 50.0;
  const Eigen::Vector3d f_ned(std::cos(dip), 0.0, std::sin(dip)), up_ned(0.0, 0.0, -1.0);
  std::FILE* f = std::fopen(dir.file("imu.csv").c_str(), "w");
  std::fprintf(f, "t,mx,my,mz,ax,ay,az,yaw,pitch\n");
  for (int k = 0; k < 800; ++k) {  // at rest in 800 random attitudes
    Eigen::Quaterniond q(g(rng), g(rng), g(rng), g(rng));
    q.normalize();
    const Eigen::Matrix3d c = q.toRotationMatrix();  // body to NED
    const Eigen::Vector3d m = truth.distortion() * (mount.transpose() * c.transpose() * f_ned * field) +
                              truth.hard_iron() + 0.1 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    const Eigen::Vector3d a = 9.81 * (c.transpose() * up_ned) + 0.02 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    // The true heading and pitch of C = Rz(psi) Ry(theta) Rx(phi), for magcal heading below.
    const double yaw = rad_to_deg(std::atan2(c(1, 0), c(0, 0))), pitch = rad_to_deg(-std::asin(c(2, 0)));
    std::fprintf(f, "%.2f,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g,%.6f,%.6f\n", 0.5 * k, m(0), m(1), m(2), a(0), a(1),
                 a(2), yaw, pitch);
  }
  std::fclose(f);
  const auto r = magcal::test::run(kCli + " fit --field 50 --accel ax,ay,az --output " +
                                   quote(dir.file("cal.json")) + " " + quote(dir.file("imu.csv")));
  INFO(r.out.substr(0, 3000));
  REQUIRE(r.exit_code == 0);
  const auto j = nlohmann::json::parse(r.out);
  const auto& x = j["alignment"];
  REQUIRE(x["status"] == "ok");
  CHECK(j["model"] == "aligned");
  CHECK(x["gravity_source"] == "quasi-static");
  CHECK(x["samples"] == 800);
  Eigen::Matrix3d est;
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) est(i, k) = x["rotation_matrix"][i][k].get<double>();
  const Eigen::AngleAxisd e(est * mount.transpose());
  const Eigen::Vector3d err = e.angle() * e.axis();
  for (int i = 0; i < 3; ++i)
    CHECK(std::abs(rad_to_deg(err(i))) <= 4.0 * x["sigma_deg"][i].get<double>() + 0.05);
  CHECK(std::abs(x["dip_deg"].get<double>() - 64.0) <= 4.0 * x["dip_sigma_deg"].get<double>() + 0.05);
  CHECK(std::abs(x["angle_deg"].get<double>() - 6.0) < 0.2);
  CHECK(x["correction_unaligned"].is_array());

  // apply with that JSON gives the field in the accelerometer's frame: the angle between the
  // two is the dip in every attitude.
  const auto ap = magcal::test::run(kCli + " apply --calibration " + quote(dir.file("cal.json")) + " " +
                                    quote(dir.file("imu.csv")));
  REQUIRE(ap.exit_code == 0);
  std::size_t pos = ap.out.find('\n') + 1;
  double worst = 0;
  int rows = 0;
  while (pos < ap.out.size()) {
    const std::size_t end = ap.out.find('\n', pos);
    double t, mx, my, mz, ax, ay, az;
    REQUIRE(std::sscanf(ap.out.substr(pos, end - pos).c_str(), "%lf,%lf,%lf,%lf,%lf,%lf,%lf", &t, &mx, &my,
                        &mz, &ax, &ay, &az) == 7);
    const Eigen::Vector3d m(mx, my, mz), a(ax, ay, az);
    worst = std::max(worst, std::abs(m.normalized().dot(a.normalized()) + std::sin(dip)));
    ++rows;
    pos = end + 1;
  }
  CHECK(rows == 800);
  CHECK(worst < 0.02);  // noise: 0.1 / 50 on the field, 0.02 / 9.81 on gravity, per axis

  // magcal heading with that JSON: the tilt-compensated heading against the true one, where the
  // pitch is under 60 degrees (closer to +-90 the accelerometer's noise swings the heading);
  // then with the symmetric correction alone, the mount's 6 degrees left in.
  auto heading_rms = [&](const std::string& calibration) {
    const auto hd = magcal::test::run(kCli + " heading --calibration " + quote(calibration) +
                                      " --accel ax,ay,az " + quote(dir.file("imu.csv")));
    REQUIRE(hd.exit_code == 0);
    REQUIRE(hd.out.substr(0, hd.out.find('\n')) == "t,mx,my,mz,ax,ay,az,yaw,pitch,heading_deg");
    std::size_t p = hd.out.find('\n') + 1;
    double ss = 0;
    int n = 0, lines = 0;
    while (p < hd.out.size()) {
      const std::size_t end = hd.out.find('\n', p);
      double v[10];
      REQUIRE(std::sscanf(hd.out.substr(p, end - p).c_str(), "%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf", &v[0],
                          &v[1], &v[2], &v[3], &v[4], &v[5], &v[6], &v[7], &v[8], &v[9]) == 10);
      CHECK(v[9] >= 0.0);
      CHECK(v[9] < 360.0);
      if (std::abs(v[8]) < 60.0) {
        const double de = angle_diff_deg(v[7], v[9]);
        ss += de * de;
        ++n;
      }
      ++lines;
      p = end + 1;
    }
    CHECK(lines == 800);
    REQUIRE(n > 400);
    return std::sqrt(ss / n);
  };
  const double aligned = heading_rms(dir.file("cal.json"));
  nlohmann::json unaligned = j;
  unaligned["correction"] = x["correction_unaligned"];
  {
    std::FILE* u = std::fopen(dir.file("cal_unaligned.json").c_str(), "w");
    std::fputs(unaligned.dump().c_str(), u);
    std::fclose(u);
  }
  const double symmetric = heading_rms(dir.file("cal_unaligned.json"));
  std::printf("magcal heading: RMS heading error %.3f deg with the alignment, %.3f deg without (6-degree mount)\n",
              aligned, symmetric);
  CHECK(aligned < 0.5);
  CHECK(symmetric > 3.0 * aligned);

  // The log rewritten under another header: each data line of imu.csv through `row`.
  auto rewrite = [&](const std::string& name, const std::string& header, auto row) {
    std::ifstream in(dir.file("imu.csv"));
    std::ofstream out(dir.file(name));
    std::string line;
    std::getline(in, line);
    out << header << "\n";
    while (std::getline(in, line)) out << row(line) << "\n";
  };
  // The columns found by their common names: the same log with MagX.. and AccX_g.. (in g, so the
  // suffix's factor must bring it back to m/s^2) gives the same alignment with --accel auto.
  rewrite("imu_named.csv", "t,MagX,MagY,MagZ,AccX_g,AccY_g,AccZ_g,yaw,pitch,gx_deg_s,gy_deg_s,gz_deg_s,wx,wy,wz",
          [](const std::string& line) {
            double v[9];
            REQUIRE(std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf", &v[0], &v[1], &v[2], &v[3],
                                &v[4], &v[5], &v[6], &v[7], &v[8]) == 9);
            char buf[512];
            std::snprintf(buf, sizeof buf, "%.2f,%.10g,%.10g,%.10g,%.12g,%.12g,%.12g,%.6f,%.6f,100,0,0,100,0,0", v[0],
                          v[1], v[2], v[3], v[4] / 9.80665, v[5] / 9.80665, v[6] / 9.80665, v[7], v[8]);
            return std::string(buf);
          });
  const auto named = magcal::test::run(kCli + " fit --field 50 --accel auto " + quote(dir.file("imu_named.csv")),
                                       dir.file("err.txt"));
  INFO(magcal::test::slurp(dir.file("err.txt")));
  REQUIRE(named.exit_code == 0);
  const auto jn = nlohmann::json::parse(named.out);
  REQUIRE(jn["alignment"]["status"] == "ok");
  CHECK(jn["columns"] == nlohmann::json::array({"MagX", "MagY", "MagZ"}));
  CHECK(std::abs(jn["alignment"]["angle_deg"].get<double>() - x["angle_deg"].get<double>()) < 1e-6);
  CHECK(std::abs(jn["alignment"]["dip_deg"].get<double>() - x["dip_deg"].get<double>()) < 1e-6);
  // The gyro found by name: 100 deg/s (gx_deg_s) is 1.75 rad/s, accepted; the same 100 read as
  // rad/s (wx, no suffix) is refused as more than a gyroscope's range.
  const auto dps = magcal::test::run(kCli + " fit --field 50 --accel auto --gyro auto " +
                                         quote(dir.file("imu_named.csv")), dir.file("err.txt"));
  CHECK(dps.exit_code != 2);
  CHECK(magcal::test::slurp(dir.file("err.txt")).find("35 rad/s") == std::string::npos);
  // With the gyroscope, gravity comes from the tilt smoother (tilt.hpp).
  REQUIRE(dps.exit_code == 0);
  const auto jd = nlohmann::json::parse(dps.out);
  CHECK(jd["alignment"]["gravity_source"] == "gyro-smoothed");
  CHECK(jd["alignment"]["tilt"]["status"] == "ok");
  CHECK(jd["alignment"]["tilt"]["gyro_bias_radps"].size() == 3);
  const auto radps = magcal::test::run(kCli + " fit --field 50 --accel auto --gyro wx,wy,wz " +
                                           quote(dir.file("imu_named.csv")), dir.file("err.txt"));
  CHECK(radps.exit_code == 2);
  CHECK(magcal::test::slurp(dir.file("err.txt")).find("35 rad/s") != std::string::npos);
  // magcal heading finds them too.
  const auto hn = magcal::test::run(kCli + " heading --calibration " + quote(dir.file("cal.json")) +
                                    " --columns MagX,MagY,MagZ --accel auto " + quote(dir.file("imu_named.csv")));
  CHECK(hn.exit_code == 0);
  // No accelerometer columns: the message lists the header.
  rewrite("mag_only.csv", "t,mx,my,mz", [](const std::string& line) {
    std::size_t cut = 0;
    for (int c = 0; c < 4; ++c) cut = line.find(',', cut) + 1;
    return line.substr(0, cut - 1);
  });
  const auto none = magcal::test::run(kCli + " fit --field 50 --accel auto " + quote(dir.file("mag_only.csv")),
                                      dir.file("err.txt"));
  CHECK(none.exit_code == 2);
  const std::string none_err = magcal::test::slurp(dir.file("err.txt"));
  INFO(none_err);
  CHECK(none_err.find("no accelerometer columns found by name") != std::string::npos);
  CHECK(none_err.find("4 columns: t, mx, my, mz") != std::string::npos);
}

namespace {

/// A log of a continuous motion with accelerometer and gyroscope: 3 s at rest, 60 s of
/// tumbling (body rates varying smoothly), 3 s at rest, at 100 Hz; the calibrated magnetometer
/// frame `mount` off the body frame, soft and hard iron `truth`, dip `dip_deg`, field 50.
void write_motion_log(const std::string& path, const Calibration3d& truth, const Eigen::Matrix3d& mount,
                      double dip_deg, std::mt19937_64& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  const double dip = deg_to_rad(dip_deg), field = 50.0, dt = 0.01;
  const Eigen::Vector3d f_ned(std::cos(dip), 0.0, std::sin(dip)), up_ned(0.0, 0.0, -1.0);
  Eigen::Matrix3d c = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1.0, -0.4).normalized()).toRotationMatrix();
  std::FILE* f = std::fopen(path.c_str(), "w");
  std::fprintf(f, "t,mx,my,mz,ax,ay,az,gx,gy,gz\n");
  for (int k = 0; k < 6600; ++k) {
    const double t = dt * k;
    const double on = t < 3.0 || t > 63.0 ? 0.0 : 1.0;
    const Eigen::Vector3d w = on * Eigen::Vector3d(1.2 * std::sin(0.50 * t), 0.9 * std::sin(0.37 * t + 1.0),
                                                   1.0 * std::cos(0.23 * t));
    const Eigen::Vector3d m = truth.distortion() * (mount.transpose() * c.transpose() * f_ned * field) +
                              truth.hard_iron() + 0.05 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    const Eigen::Vector3d a = 9.81 * (c.transpose() * up_ned) + 0.02 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    const Eigen::Vector3d gy = w + 0.002 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    std::fprintf(f, "%.2f,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g\n", t, m(0), m(1), m(2), a(0),
                 a(1), a(2), gy(0), gy(1), gy(2));
    if (w.norm() > 0) c = c * Eigen::AngleAxisd(w.norm() * dt, w.normalized()).toRotationMatrix();
  }
  std::fclose(f);
}

}  // namespace

TEST_CASE("magcal fit --accel --gyro: the joint refinement, taken or refused with its reason", "[cli][joint]") {
  magcal::test::TempDir dir;
  auto rng = magcal::test::seeded(34, "CLI joint");
  const auto truth = sim::random_soft_iron_truth<3>(20.0, 0.05, 0.9, 1.1, rng);
  const Eigen::Matrix3d mount =
      Eigen::AngleAxisd(deg_to_rad(4.0), Eigen::Vector3d(0.5, 1.0, -1.5).normalized()).toRotationMatrix();
  write_motion_log(dir.file("motion.csv"), truth, mount, 62.0, rng);
  const std::string log = quote(dir.file("motion.csv"));
  const std::string cmd = kCli + " fit --field 50 --accel ax,ay,az --gyro gx,gy,gz";

  const auto r = magcal::test::run(cmd + " --output " + quote(dir.file("cal.json")) + " " + log,
                                   dir.file("err.txt"));
  const std::string err = magcal::test::slurp(dir.file("err.txt"));
  INFO(err);
  INFO(r.out.substr(0, 4000));
  REQUIRE(r.exit_code == 0);
  const auto j = nlohmann::json::parse(r.out);
  REQUIRE(j["alignment"]["status"] == "ok");
  REQUIRE(j.contains("joint"));
  const auto& x = j["joint"];
  CHECK(x["run"] == true);
  REQUIRE(x["code"].is_string());
  REQUIRE(x["reason"].is_string());
  CHECK(!x["reason"].get<std::string>().empty());
  for (const char* key : {"excitation", "min_excitation", "dip_change_deg", "max_dip_change_deg",
                          "singular_value_change", "max_singular_value_change", "spread_ratio",
                          "max_spread_ratio"})
    CHECK(x["guards"][key].is_number());
  // A clean log with a tumbling motion: no guard fires, the joint estimate is taken and written.
  REQUIRE(x["taken"] == true);
  CHECK(x["code"] == "ok");
  CHECK(x["status"] == "ok");
  CHECK(x["iterations"].get<int>() >= 1);
  CHECK(x["cost_final"].get<double>() < x["cost_initial"].get<double>());
  CHECK(err.find("joint") == std::string::npos);  // no warning when taken
  CHECK(j["model"] == "aligned");
  CHECK(x["hard_iron_sequential"].is_array());
  CHECK(x["correction_sequential"].is_array());
  CHECK(j["hard_iron"] != x["hard_iron_sequential"]);
  CHECK(j["correction"] != x["correction_sequential"]);
  // Against the truth: the joint rotation and dip within their sigmas (a margin for the
  // smoothed gravity), the written W' = R_am W of the truth, the hard iron the truth's.
  Eigen::Matrix3d rot, w;
  Eigen::Vector3d b;
  for (int i = 0; i < 3; ++i) {
    b(i) = j["hard_iron"][i].get<double>();
    for (int k = 0; k < 3; ++k) {
      rot(i, k) = x["rotation_matrix"][i][k].get<double>();
      w(i, k) = j["correction"][i][k].get<double>();
    }
  }
  const Eigen::AngleAxisd e(rot * mount.transpose());
  INFO("rotation error " << rad_to_deg(e.angle()) << " deg, dip " << x["dip_deg"].get<double>());
  CHECK(rad_to_deg(e.angle()) < 0.3);
  CHECK(std::abs(x["dip_deg"].get<double>() - 62.0) < 0.3);
  CHECK((w - mount * truth.correction()).cwiseAbs().maxCoeff() < 0.01);
  CHECK((b - truth.hard_iron()).norm() < 0.05);
  // The file reads back: apply and heading accept it.
  const auto ap = magcal::test::run(kCli + " apply --calibration " + quote(dir.file("cal.json")) + " " + log);
  CHECK(ap.exit_code == 0);
  const auto hd = magcal::test::run(kCli + " heading --calibration " + quote(dir.file("cal.json")) +
                                    " --accel ax,ay,az " + log);
  CHECK(hd.exit_code == 0);

  // --no-joint: the sequential output, which is the default one without "joint" and with the
  // sequential calibration.
  const auto nj = magcal::test::run(cmd + " --no-joint " + log, dir.file("err.txt"));
  REQUIRE(nj.exit_code == 0);
  const auto jn = nlohmann::json::parse(nj.out);
  CHECK(!jn.contains("joint"));
  nlohmann::json back = j;
  back.erase("joint");
  back["hard_iron"] = x["hard_iron_sequential"];
  back["correction"] = x["correction_sequential"];
  CHECK(back == jn);

  // A robust refinement has no noise sigma: the joint fit is refused before it runs, said in the
  // JSON and on stderr, and the calibration stays the sequential one.
  const auto rb = magcal::test::run(cmd + " --robust huber " + log, dir.file("err.txt"));
  REQUIRE(rb.exit_code == 0);
  const auto jr = nlohmann::json::parse(rb.out);
  const std::string rb_err = magcal::test::slurp(dir.file("err.txt"));
  INFO(rb_err);
  REQUIRE(jr.contains("joint"));
  CHECK(jr["joint"]["run"] == false);
  CHECK(jr["joint"]["taken"] == false);
  CHECK(jr["joint"]["code"] == "fit_not_ok");
  CHECK(jr["joint"]["reason"].get<std::string>().find("robust") != std::string::npos);
  CHECK(rb_err.find("warning: no joint refinement") != std::string::npos);
  CHECK(jr["model"] == "aligned");
  // --no-refine: no noise sigma either.
  const auto nr = magcal::test::run(cmd + " --no-refine " + log, dir.file("err.txt"));
  REQUIRE(nr.exit_code == 0);
  CHECK(nlohmann::json::parse(nr.out)["joint"]["code"] == "fit_not_ok");

  // Without a gyroscope there is no gravity at every sample: not run, said so.
  const auto ac = magcal::test::run(kCli + " fit --field 50 --accel ax,ay,az " + log, dir.file("err.txt"));
  REQUIRE(ac.exit_code == 0);
  const auto ja = nlohmann::json::parse(ac.out);
  CHECK(ja["joint"]["run"] == false);
  CHECK(ja["joint"]["code"] == "no_gyro");
}

TEST_CASE("magcal heading: a level two-axis log, magnetic and true heading", "[cli][heading]") {
  magcal::test::TempDir dir;
  {
    std::FILE* f = std::fopen(dir.file("cal.json").c_str(), "w");
    std::fputs(R"({"status": "ok", "dim": 2, "hard_iron": [120.0, -80.0], "correction": [[1.25, 0.0], [0.0, 0.8]]})", f);
    std::fclose(f);
  }
  // Readings h = A m + b with A = W^-1, m = H (cos psi, -sin psi): magnetic heading psi.
  std::FILE* f = std::fopen(dir.file("level.csv").c_str(), "w");
  std::fprintf(f, "psi,mx,my\n");
  const double h = 18000.0;
  for (int k = 0; k < 72; ++k) {
    const double psi = 5.0 * k + 0.5, r = deg_to_rad(psi);
    std::fprintf(f, "%.1f,%.10g,%.10g\n", psi, h * std::cos(r) / 1.25 + 120.0, -h * std::sin(r) / 0.8 - 80.0);
  }
  std::fclose(f);
  const auto r = magcal::test::run(kCli + " heading --calibration " + quote(dir.file("cal.json")) + " " +
                                   quote(dir.file("level.csv")));
  REQUIRE(r.exit_code == 0);
  std::size_t p = r.out.find('\n') + 1;
  int n = 0;
  while (p < r.out.size()) {
    const std::size_t end = r.out.find('\n', p);
    double psi, mx, my, hd;
    REQUIRE(std::sscanf(r.out.substr(p, end - p).c_str(), "%lf,%lf,%lf,%lf", &psi, &mx, &my, &hd) == 4);
    CHECK(std::abs(angle_diff_deg(psi, hd)) < 1e-3);  // printed to 1e-4
    ++n;
    p = end + 1;
  }
  CHECK(n == 72);
#ifdef MAGCAL_CLI_HAS_GEOMAG
  // With a place and date: the true heading is the magnetic one plus the model's declination.
  const auto fd = magcal::test::run(kCli + " field --location 52.5125,13.3270,40 --date 2026-12-14");
  REQUIRE(fd.exit_code == 0);
  const double decl = nlohmann::json::parse(fd.out)["declination"].get<double>();
  const auto t = magcal::test::run(kCli + " heading --calibration " + quote(dir.file("cal.json")) +
                                   " --location 52.5125,13.3270,40 --date 2026-12-14 " + quote(dir.file("level.csv")));
  REQUIRE(t.exit_code == 0);
  REQUIRE(t.out.substr(0, t.out.find('\n')) == "psi,mx,my,heading_deg,true_heading_deg");
  p = t.out.find('\n') + 1;
  while (p < t.out.size()) {
    const std::size_t end = t.out.find('\n', p);
    double psi, mx, my, hd, th;
    REQUIRE(std::sscanf(t.out.substr(p, end - p).c_str(), "%lf,%lf,%lf,%lf,%lf", &psi, &mx, &my, &hd, &th) == 5);
    CHECK(std::abs(angle_diff_deg(psi + decl, th)) < 1e-3);
    p = end + 1;
  }
#endif
}

TEST_CASE("every calibration magcal fit writes reads back in apply and heading", "[cli][calibration]") {
  // The reader refuses a file that contradicts itself (a model the correction cannot be, a
  // dim its sizes do not match, a reflection): what fit writes must never be one. Each model
  // in 2-D and 3-D, with the field given and estimated, then aligned with --accel.
  magcal::test::TempDir dir;
  auto rng = magcal::test::seeded(32, "CLI calibration files");
  std::normal_distribution<double> g(0.0, 1.0);
  const auto truth3 = sim::random_soft_iron_truth<3>(20.0, 0.08, 0.85, 1.15, rng);
  const auto truth2 = sim::random_soft_iron_truth<2>(20.0, 0.08, 0.85, 1.15, rng);
  const auto h3 = sim::readings<double, 3>(truth3, 50.0, 0.05, sim::cap_directions(600, 180.0, rng), rng);
  const auto h2 = sim::readings<double, 2>(truth2, 50.0, 0.05, sim::arc_directions(400, 360.0, rng), rng);
  {
    std::FILE* f = std::fopen(dir.file("log3.csv").c_str(), "w");
    std::fprintf(f, "mx,my,mz\n");
    for (Eigen::Index k = 0; k < h3.cols(); ++k) std::fprintf(f, "%.10g,%.10g,%.10g\n", h3(0, k), h3(1, k), h3(2, k));
    std::fclose(f);
    f = std::fopen(dir.file("log2.csv").c_str(), "w");
    std::fprintf(f, "mx,my\n");
    for (Eigen::Index k = 0; k < h2.cols(); ++k) std::fprintf(f, "%.10g,%.10g\n", h2(0, k), h2(1, k));
    std::fclose(f);
  }
  int fitted = 0;
  for (const int dim : {2, 3}) {
    const std::string log = dir.file(dim == 3 ? "log3.csv" : "log2.csv");
    for (const std::string model : {"sphere", "axis", "full", "auto"}) {
      for (const std::string field : {" --field 50", ""}) {
        INFO("--dim " << dim << " --model " << model << field);
        const std::string cal = dir.file("cal.json");
        // --accept warn: the sphere model leaves residuals the soft-iron truth's size, which the
        // residual gate refuses; the file it writes must read back all the same.
        const auto fit = magcal::test::run(kCli + " fit --accept warn --dim " + std::to_string(dim) + " --model " +
                                           model + field + " --output " + quote(cal) + " " + quote(log));
        REQUIRE(fit.exit_code == 0);
        const auto j = nlohmann::json::parse(fit.out);
        CHECK(j["dim"] == dim);
        if (model != "auto") CHECK(j["model"] == model);
        const auto ap = magcal::test::run(kCli + " apply --calibration " + quote(cal) + " " + quote(log),
                                          dir.file("apply.err"));
        INFO(magcal::test::slurp(dir.file("apply.err")));
        CHECK(ap.exit_code == 0);
        CHECK(std::count(ap.out.begin(), ap.out.end(), '\n') == 1 + (dim == 3 ? h3.cols() : h2.cols()));
        const auto hd = magcal::test::run(kCli + " heading --calibration " + quote(cal) +
                                              (dim == 3 ? " --level " : " ") + quote(log),
                                          dir.file("heading.err"));
        INFO(magcal::test::slurp(dir.file("heading.err")));
        CHECK(hd.exit_code == 0);
        ++fitted;
      }
    }
  }
  CHECK(fitted == 16);

  // Aligned: at rest in random attitudes, the magnetometer 5 degrees off the accelerometer.
  const Eigen::Matrix3d mount =
      Eigen::AngleAxisd(deg_to_rad(5.0), Eigen::Vector3d(0.3, 1.0, -0.4).normalized()).toRotationMatrix();
  const double dip = deg_to_rad(60.0);
  const Eigen::Vector3d f_ned(std::cos(dip), 0.0, std::sin(dip)), up_ned(0.0, 0.0, -1.0);
  std::FILE* f = std::fopen(dir.file("imu.csv").c_str(), "w");
  std::fprintf(f, "mx,my,mz,ax,ay,az\n");
  for (int k = 0; k < 500; ++k) {
    Eigen::Quaterniond q(g(rng), g(rng), g(rng), g(rng));
    q.normalize();
    const Eigen::Matrix3d c = q.toRotationMatrix();
    const Eigen::Vector3d m = truth3.distortion() * (mount.transpose() * c.transpose() * f_ned * 50.0) +
                              truth3.hard_iron() + 0.05 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    const Eigen::Vector3d a = 9.81 * (c.transpose() * up_ned) + 0.02 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    std::fprintf(f, "%.10g,%.10g,%.10g,%.10g,%.10g,%.10g\n", m(0), m(1), m(2), a(0), a(1), a(2));
  }
  std::fclose(f);
  for (const std::string model : {"sphere", "axis", "full"}) {
    INFO("--accel, --model " << model);
    const std::string cal = dir.file("aligned.json");
    // --accept warn: as above, the sphere model's residuals on a soft-iron truth fail a gate.
    const auto fit = magcal::test::run(kCli + " fit --accept warn --field 50 --model " + model +
                                       " --accel ax,ay,az --output " + quote(cal) + " " + quote(dir.file("imu.csv")));
    REQUIRE(fit.exit_code == 0);
    const auto j = nlohmann::json::parse(fit.out);
    CHECK(j["model"] == "aligned");
    const auto hd = magcal::test::run(kCli + " heading --calibration " + quote(cal) + " --accel ax,ay,az " +
                                          quote(dir.file("imu.csv")),
                                      dir.file("heading.err"));
    INFO(magcal::test::slurp(dir.file("heading.err")));
    CHECK(hd.exit_code == 0);
    CHECK(std::count(hd.out.begin(), hd.out.end(), '\n') == 501);
  }
}

TEST_CASE("magcal fit on flight logs: ULog and DataFlash by their bytes, refusals that say why", "[cli][logs]") {
  magcal::test::TempDir dir;
  auto rng = magcal::test::seeded(34, "CLI flight logs");
  // Raw readings in mG (a 500 mG field), distorted by a known axis calibration.
  const double field = 500.0;
  const Calibration3d truth = sim::random_axis_truth<3>(400.0, 0.85, 1.15, rng);
  const auto h = sim::readings<double, 3>(truth, field, 0.002 * field, sim::cap_directions(3000, 180, rng), rng);
  const std::vector<double> raw(h.data(), h.data() + h.size());
  const auto hard_iron_error = [&](const nlohmann::json& j, double unit_per_mg) {
    double worst = 0;
    for (int i = 0; i < 3; ++i)
      worst = std::max(worst, std::abs(j["hard_iron"][i].get<double>() / unit_per_mg - truth.hard_iron()(i)));
    return worst;
  };

  // DataFlash with the vehicle's own calibration applied: the fit sees the raw field again.
  magcal::test::VehicleCalibration cal;
  cal.ofs[0] = -120, cal.ofs[1] = 75, cal.ofs[2] = 210;
  cal.dia[0] = 1.05, cal.dia[1] = 0.97, cal.dia[2] = 1.02;
  cal.odi[0] = 0.02, cal.odi[1] = -0.01, cal.odi[2] = 0.015;
  cal.scale = 1.1;
  const std::string bin = dir.file("flight.bin");
  {
    std::ofstream out(bin, std::ios::binary);
    out << magcal::test::synthetic_dataflash(raw, 50.0, cal, 1, false);  // MAG2: compass 1, ArduPilot 3.x
  }
  auto r = magcal::test::run(kCli + " fit --instance 1 --model axis --field 500 --window all " + quote(bin));
  REQUIRE(r.exit_code == 0);
  auto j = nlohmann::json::parse(r.out);
  REQUIRE(j["status"] == "ok");
  CHECK(j["unit"] == "mG");
  CHECK(j["log"]["format"] == "DataFlash");
  CHECK(j["log"]["source"] == "MAG2");
  CHECK(j["log"]["calibration_undone"] == 3000);
  CHECK(j["log"]["samples"] == 3000);
  CHECK(j["log"]["position"]["date"] == "2025-06-11");
  const double err_bin = hard_iron_error(j, 1.0);
  std::printf("magcal fit flight.bin: hard iron error %.3f mG of %.0f\n", err_bin, field);
  CHECK(err_bin < 0.5);
  // Without --field, a build with the field model takes the place and date from the log's GPS.
  r = magcal::test::run(kCli + " fit --instance 1 --window all " + quote(bin));
#ifdef MAGCAL_CLI_HAS_GEOMAG
  REQUIRE(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  CHECK(j["field_source"] == "igrf14");
  CHECK(j["reference_field"]["from_log"] == true);
  CHECK(std::abs(j["reference_field"]["latitude"].get<double>() + 35.3632621) < 1e-6);
#endif
  // --unit converts the log's unit.
  r = magcal::test::run(kCli + " fit --instance 1 --model axis --field 50 --unit uT --window all " + quote(bin));
  REQUIRE(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  CHECK(j["unit"] == "uT");
  CHECK(hard_iron_error(j, 0.1) < 0.5);

  // ULog through standard input (gauss), the same readings.
  std::vector<float> gauss(raw.size());
  for (std::size_t i = 0; i < raw.size(); ++i) gauss[i] = static_cast<float>(raw[i] * 1e-3);
  const std::string ulg = dir.file("flight.ulg");
  const std::string ulog_bytes = magcal::test::synthetic_ulog(gauss, 50.0);
  {
    std::ofstream out(ulg, std::ios::binary);
    out << ulog_bytes;
  }
  r = magcal::test::run(kCli + " fit --model axis --field 0.5 --window all - < " + quote(ulg));
  REQUIRE(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  CHECK(j["unit"] == "G");
  CHECK(j["log"]["format"] == "ULog");
  CHECK(j["log"]["device_id"] == 0x4321);
  CHECK(j["log"]["position"]["date"] == "2025-06-15");
  const double err_ulg = hard_iron_error(j, 1e-3);
  std::printf("magcal fit - < flight.ulg: hard iron error %.3f mG\n", err_ulg);
  CHECK(err_ulg < 0.15);  // sigma sqrt(3 / 3000) x 1 mG = 0.03 mG

  // Half a ULog: read up to the cut, said on stderr and in the JSON.
  const std::string half = dir.file("half.ulg");
  {
    std::ofstream out(half, std::ios::binary);
    out << ulog_bytes.substr(0, ulog_bytes.size() / 2 + 5);
  }
  const std::string err = dir.file("err.txt");
  r = magcal::test::run(kCli + " fit --field 0.5 --window all " + quote(half), err);
  REQUIRE(r.exit_code == 0);
  CHECK(nlohmann::json::parse(r.out)["log"]["truncated"] == true);
  CHECK(magcal::test::slurp(err).find("truncated") != std::string::npos);

  // Refusals: an unknown binary, an empty .ulg, a missing instance, a ROS bag; none is a CSV message.
  const std::string elf = dir.file("program"), empty = dir.file("empty.ulg"), bag = dir.file("x.bag");
  {
    std::ofstream(elf, std::ios::binary) << std::string("\x7f" "ELF\x02\x01\x01\x00\x00\x00", 10);
    std::ofstream(empty, std::ios::binary) << "";
    std::ofstream(bag, std::ios::binary) << "#ROSBAG V2.0\n";
  }
  for (const auto& [file, args, want] :
       std::vector<std::tuple<std::string, std::string, std::string>>{
           {elf, "", "not a log magcal reads"},
           {empty, "", "the file is empty (a ULog starts with the bytes 'ULog' 01 12 35)"},
           {ulg, "--instance 3", "no magnetometer instance 3 in this ULog (instances: 0 (sensor_mag[0], 3000 readings)"},
           {bag, "", "a ROS 1 bag"},
           {ulg, "--columns a,b,c", "--columns names CSV columns"}}) {
    r = magcal::test::run(kCli + " fit " + args + " " + quote(file), err);
    CHECK(r.exit_code == 2);
    const std::string message = magcal::test::slurp(err);
    INFO(message);
    CHECK(message.find(want) != std::string::npos);
    CHECK(message.find("header") == std::string::npos);
  }
  r = magcal::test::run(kCli + " fit - < " + quote(elf), err);
  CHECK(r.exit_code == 2);
  CHECK(magcal::test::slurp(err).find("<stdin>: not a log magcal reads (magcal fit reads CSV text, PX4 ULog") !=
        std::string::npos);
}

TEST_CASE("magcal fit: flight logs that are cut, damaged, hold NaN or a singular calibration", "[cli][logs]") {
  magcal::test::TempDir dir;
  const std::string err = dir.file("err.txt");
  const auto has = [](const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; };
  std::vector<double> raw;
  std::vector<float> gauss;
  for (int i = 0; i < 400; ++i) {
    const double u = 0.37 * i, v = 0.11 * i;
    const double x[3] = {120 + 450 * std::cos(u) * std::cos(v), -80 + 430 * std::sin(u) * std::cos(v),
                         40 + 470 * std::sin(v)};
    for (double y : x) {
      raw.push_back(y);
      gauss.push_back(static_cast<float>(y * 1e-3));
    }
  }
  const auto write = [&](const std::string& name, const std::string& bytes) {
    std::ofstream(dir.file(name), std::ios::binary) << bytes;
    return dir.file(name);
  };
  // NaN readings in a ULog: skipped and counted as a CSV's are; --strict refuses them.
  for (int k = 50; k < 300; k += 50) gauss[3 * static_cast<std::size_t>(k) + 1] = std::nanf("");
  const std::string ulg = write("nan.ulg", magcal::test::synthetic_ulog(gauss, 50.0));
  auto r = magcal::test::run(kCli + " fit --field 0.5 --window all " + quote(ulg), err);
  CHECK(r.exit_code == 0);
  auto j = nlohmann::json::parse(r.out);
  CHECK(j["skipped_rows"] == 5);
  CHECK(j["samples"] == 395);
  CHECK(has(magcal::test::slurp(err), "warning: skipped 5 row(s)"));
  CHECK_FALSE(has(r.out, "nan"));
  r = magcal::test::run(kCli + " fit --strict --field 0.5 " + quote(ulg), err);
  CHECK(r.exit_code == 2);
  CHECK(has(magcal::test::slurp(err), "reading 51 of sensor_mag[0] is not finite (--strict)"));

  // A damaged stretch of a DataFlash log: skipped, counted, warned about; a cut one read to the cut.
  magcal::test::VehicleCalibration plain;
  std::string bin = magcal::test::synthetic_dataflash(raw, 25.0, plain);
  for (std::size_t k = 0; k < 40; ++k) bin[bin.size() / 2 + k] = '\x11';
  r = magcal::test::run(kCli + " fit --field 500 --window all " + quote(write("damaged.bin", bin)), err);
  CHECK(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  CHECK(j["log"]["damaged"].get<int>() >= 1);
  CHECK(j["log"]["damaged_bytes"].get<int>() >= 40);
  CHECK(has(magcal::test::slurp(err), "damaged message(s) skipped"));
  r = magcal::test::run(kCli + " fit --field 500 --window all " + quote(write("cut.bin", bin.substr(0, bin.size() / 3 + 5))), err);
  CHECK(r.exit_code == 0);
  CHECK(nlohmann::json::parse(r.out)["log"]["truncated"] == true);
  CHECK(has(magcal::test::slurp(err), "the log ends inside a message"));

  // COMPASS_DIA/ODI that make a singular matrix: the readings are left as logged, and said so.
  magcal::test::VehicleCalibration singular;
  for (int a = 0; a < 3; ++a) singular.dia[a] = singular.odi[a] = 0.5;
  r = magcal::test::run(kCli + " fit --window all " + quote(write("singular.bin", magcal::test::synthetic_dataflash(raw, 25.0, singular))), err);
  CHECK((r.exit_code == 0 || r.exit_code == 3));
  CHECK(nlohmann::json::parse(r.out)["log"]["calibration_undone"] == 0);
  CHECK(has(magcal::test::slurp(err), "400 reading(s) left as logged: the COMPASS_DIA/ODI matrix is singular"));
  CHECK_FALSE(has(r.out, "nan"));
}

namespace {
/// The rows of `magcal apply` / `heading` output: the header's names and each row's numbers
/// (an empty cell as NaN).
struct CsvOut {
  std::vector<std::string> header;
  std::vector<std::vector<double>> rows;
};
CsvOut parse_csv_out(const std::string& text) {
  CsvOut out;
  std::size_t b = 0;
  bool first = true;
  while (b < text.size()) {
    std::size_t e = text.find('\n', b);
    if (e == std::string::npos) e = text.size();
    const std::string line = text.substr(b, e - b);
    b = e + 1;
    std::vector<std::string> cells;
    for (std::size_t c = 0; c <= line.size();) {
      const std::size_t d = std::min(line.find(',', c), line.size());
      cells.push_back(line.substr(c, d - c));
      c = d + 1;
    }
    if (first) {
      out.header = cells;
      first = false;
      continue;
    }
    std::vector<double> v;
    for (const auto& s : cells) v.push_back(s.empty() ? std::nan("") : std::stod(s));
    out.rows.push_back(v);
  }
  return out;
}
}  // namespace

TEST_CASE("magcal apply, heading and fit --when on flight logs, against the truth", "[cli][logs]") {
  magcal::test::TempDir dir;
  const std::string err = dir.file("err.txt");
  const auto has = [](const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; };
  auto rng = magcal::test::seeded(3402, "CLI logs apply");
  const double field = 500.0;  // mG
  const Calibration3d truth = sim::random_axis_truth<3>(300.0, 0.9, 1.1, rng);
  const Eigen::Index n = 600;
  const auto h = sim::readings<double, 3>(truth, field, 0.001 * field, sim::cap_directions(n, 180, rng), rng);
  const std::vector<double> raw(h.data(), h.data() + h.size());
  magcal::test::VehicleCalibration cal;
  cal.ofs[0] = 60, cal.ofs[1] = -45, cal.ofs[2] = 110;
  cal.dia[0] = 1.03, cal.dia[1] = 0.98, cal.dia[2] = 1.01;
  cal.odi[0] = 0.01;
  const std::string bin = dir.file("flight.bin"), ulg = dir.file("flight.ulg"), fit = dir.file("fit.json");
  std::ofstream(bin, std::ios::binary) << magcal::test::synthetic_dataflash(raw, 50.0, cal);
  std::vector<float> gauss(raw.size());
  for (std::size_t i = 0; i < raw.size(); ++i) gauss[i] = static_cast<float>(raw[i] * 1e-3);
  std::ofstream(ulg, std::ios::binary) << magcal::test::synthetic_ulog(gauss, 50.0);

  // fit then apply on the same DataFlash log: the truth's calibrated field within the log's
  // int16 rounding (0.5 mG) and the fit's error.
  auto r = magcal::test::run(kCli + " fit --model axis --no-refine --field 500 --window all --output " + quote(fit) + " " +
                             quote(bin));
  REQUIRE(r.exit_code == 0);
  const auto worst_against_truth = [&](const CsvOut& out, std::size_t first_row, double per_mg) {
    double worst = 0;
    for (std::size_t k = 0; k < out.rows.size(); ++k) {
      const Eigen::Vector3d want = truth.apply(h.col(static_cast<Eigen::Index>(first_row + k)));
      for (int a = 0; a < 3; ++a) worst = std::max(worst, std::abs(out.rows[k][std::size_t(a) + 1] / per_mg - want(a)));
    }
    return worst;
  };
  r = magcal::test::run(kCli + " apply --calibration " + quote(fit) + " " + quote(bin), err);
  REQUIRE(r.exit_code == 0);
  CsvOut out = parse_csv_out(r.out);
  CHECK(out.header == std::vector<std::string>{"t", "mx_mG", "my_mG", "mz_mG"});
  REQUIRE(out.rows.size() == std::size_t(n));
  CHECK(std::abs(out.rows[1][0] - 1.02) < 1e-12);
  double worst = worst_against_truth(out, 0, 1.0);
  std::printf("magcal apply flight.bin: worst error %.3f mG against the truth\n", worst);
  CHECK(worst < 1.5);
  // The ULog (gauss) with the calibration in mG: converted to the calibration's unit.
  r = magcal::test::run(kCli + " apply --calibration " + quote(fit) + " - < " + quote(ulg), err);
  REQUIRE(r.exit_code == 0);
  out = parse_csv_out(r.out);
  CHECK(out.header == std::vector<std::string>{"t", "mx_mG", "my_mG", "mz_mG"});
  REQUIRE(out.rows.size() == std::size_t(n));
  worst = worst_against_truth(out, 0, 1.0);
  std::printf("magcal apply flight.ulg: worst error %.3f mG against the truth\n", worst);
  CHECK(worst < 1.5);

  // heading --level: the truth's level heading where the horizontal field is strong; with the
  // field model, the true heading is the model's declination at the log's GPS position away.
  r = magcal::test::run(kCli + " heading --calibration " + quote(fit) + " --level " + quote(bin), err);
  REQUIRE(r.exit_code == 0);
  out = parse_csv_out(r.out);
  REQUIRE(out.rows.size() == std::size_t(n));
  REQUIRE(out.header.size() >= 5);
  CHECK(out.header[4] == "heading_deg");
  double worst_deg = 0, declination = std::nan("");
  std::size_t compared = 0;
  for (std::size_t k = 0; k < out.rows.size(); ++k) {
    const Eigen::Vector3d v = truth.apply(h.col(static_cast<Eigen::Index>(k)));
    if (std::hypot(v(0), v(1)) < 0.5 * field) continue;
    const auto want = magcal::tilt_compensated_heading_deg(v, magcal::RollPitch<double>{});
    REQUIRE(want.ok());
    worst_deg = std::max(worst_deg, std::abs(std::remainder(out.rows[k][4] - want.heading_deg, 360.0)));
    ++compared;
    if (out.header.size() == 6) declination = std::remainder(out.rows[k][5] - out.rows[k][4], 360.0);
  }
  std::printf("magcal heading --level flight.bin: worst %.3f deg over %zu rows\n", worst_deg, compared);
  CHECK(compared > 200);
  CHECK(worst_deg < 0.5);
#ifdef MAGCAL_CLI_HAS_GEOMAG
  REQUIRE(out.header.size() == 6);
  CHECK(out.header[5] == "true_heading_deg");
  r = magcal::test::run(kCli + " field --location -35.3632621,149.1652374,584.5 --date 2025-06-11");
  REQUIRE(r.exit_code == 0);
  CHECK(std::abs(declination - nlohmann::json::parse(r.out)["declination"].get<double>()) < 2e-4);
#else
  CHECK(std::isnan(declination));  // no true heading without the field model
#endif

  // fit --when: the last GPS before each MAG in the file (GPS follows every 10th MAG), the
  // MAG's own time; the rows kept counted in the JSON's log object, the fit within the truth.
  r = magcal::test::run(kCli + " fit --model axis --no-refine --field 500 --window all --when "
                               "'GPS.TimeUS >= 3000000 and MAG.TimeUS < 10e6' " + quote(bin), err);
  REQUIRE(r.exit_code == 0);
  auto j = nlohmann::json::parse(r.out);
  std::int64_t expected = 0;
  for (Eigen::Index i = 1; i < n; ++i) {
    const double t_gps = 1e6 + 2e4 * double(10 * ((i - 1) / 10)), t_mag = 1e6 + 2e4 * double(i);
    expected += t_gps >= 3e6 && t_mag < 10e6 ? 1 : 0;
  }
  CHECK(expected == 349);
  CHECK(j["log"]["when"]["kept"] == expected);
  CHECK(j["log"]["when"]["of"] == n);
  CHECK(j["samples"] == expected);
  double worst_b = 0;
  for (int i = 0; i < 3; ++i) worst_b = std::max(worst_b, std::abs(j["hard_iron"][i].get<double>() - truth.hard_iron()(i)));
  std::printf("magcal fit --when flight.bin: %d rows kept, hard iron error %.3f mG\n", int(expected), worst_b);
  CHECK(worst_b < 0.5);
  CHECK(has(magcal::test::slurp(err), "keeps 349 of 600 rows"));
  // ULog topic fields (an array element), any instance; apply and heading take --when too.
  r = magcal::test::run(kCli + " fit --model sphere --no-refine --field 0.5 --window all --when "
                               "'vehicle_attitude.q[0] == 1 and (battery_status.current_a > 7 or sensor_gps.lat > 0)' " +
                               quote(ulg), err);
  REQUIRE(r.exit_code == 0);
  CHECK(nlohmann::json::parse(r.out)["log"]["when"]["kept"] == n - 1);  // none before the first attitude
  r = magcal::test::run(kCli + " apply --calibration " + quote(fit) + " --when 'GPS[0].Spd > 3 and MAG.TimeUS < 3e6' " + quote(bin), err);
  REQUIRE(r.exit_code == 0);
  out = parse_csv_out(r.out);
  REQUIRE(out.rows.size() == 99);  // readings 1 to 99: t < 3 s, after the first GPS
  CHECK(std::abs(out.rows[0][0] - 1.02) < 1e-12);
  CHECK(worst_against_truth(out, 1, 1.0) < 1.5);
  r = magcal::test::run(kCli + " heading --level --calibration " + quote(fit) + " --when 'MAG.TimeUS < 2e6' " + quote(bin), err);
  REQUIRE(r.exit_code == 0);
  CHECK(parse_csv_out(r.out).rows.size() == 50);
  // A CSV's columns by name (the raw readings, t_s = 0.02 i); the JSON's log object says CSV.
  const std::string csv = dir.file("log.csv");
  {
    std::ofstream c(csv);
    c << "t_s,mx,my,mz,temperature\n";
    for (Eigen::Index i = 0; i < n; ++i)
      c << 0.02 * double(i) << ',' << h(0, i) << ',' << h(1, i) << ',' << h(2, i) << ",21.5\n";
  }
  r = magcal::test::run(kCli + " fit --model axis --no-refine --field 500 --window all --when "
                               "'t_s >= 2 and t_s < 8 or temperature > 30' " + quote(csv), err);
  REQUIRE(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  CHECK(j["log"]["format"] == "CSV");
  CHECK(j["log"]["when"]["kept"] == 300);  // rows 100 to 399
  CHECK(j["samples"] == 300);
  worst_b = 0;
  for (int i = 0; i < 3; ++i) worst_b = std::max(worst_b, std::abs(j["hard_iron"][i].get<double>() - truth.hard_iron()(i)));
  CHECK(worst_b < 0.5);

  // Bad conditions and inputs: each refused (exit 2) with the field or the position at fault.
  const std::string text = dir.file("text.csv");
  std::ofstream(text) << "t,mx,my,mz,mode\n0,1,2,3,1\n1,2,3,4,hover\n";
  for (const auto& [file, cmd, want] : std::vector<std::tuple<std::string, std::string, std::string>>{
           {bin, "fit --when 'GPS.Spdx > 3'", "message GPS has no field 'Spdx' (its fields: TimeUS, I, Status, GMS"},
           {bin, "fit --when 'GPZ.Spd > 3'", "--when: no message 'GPZ' in this DataFlash log"},
           {bin, "fit --when 'GPS.Spd > 300'", "keeps none of the 600 rows (GPS.Spd ranges over [3.5, 3.5])"},
           {bin, "apply --calibration " + quote(fit) + " --when 'Spd > 3'", "'Spd' is not MSG.Field"},
           {ulg, "fit --when 'sensor_gpz.lat > 0'", "--when: no topic 'sensor_gpz' is logged in this ULog"},
           {ulg, "heading --level --calibration " + quote(fit) + " --when 'sensor_gps.speed > 0'",
            "topic sensor_gps has no field 'speed' (its fields: alt, extra[0].a, extra[0].b, extra[1].a"},
           {csv, "fit --when 'speed > 3'", "no column 'speed' in the header (columns: t_s, mx, my, mz, temperature)"},
           {text, "fit --when 'mode > 0'", ":3: --when: column 'mode' holds 'hover', not a number"},
           {csv, "fit --when 'GPS.Spd >> 3'", "--when: at character 10 of 'GPS.Spd >> 3': expected a finite number, found '> 3'"},
           {csv, "fit --when 't_s > 1 and'", "at character 12 of 't_s > 1 and': expected a field name"},
           {csv, "fit --when '(t_s > 1'", "expected ')', found the end"},
           {csv, "fit --when 't_s > 1 xor t_s < 2'", "expected 'and', 'or' or the end, found 'xor t_s < 2'"},
           {csv, "fit --when 't_s < nan'", "expected a finite number, found 'nan'"},
           {bin, "apply --calibration " + quote(fit) + " --instance 2", "no magnetometer instance 2 in this DataFlash log"},
           {bin, "apply --calibration " + quote(fit) + " --columns a,b,c", "--columns names CSV columns"},
           {bin, "heading --calibration " + quote(fit) + " --accel auto", "--accel reads CSV columns; a DataFlash log gives"}}) {
    r = magcal::test::run(kCli + " " + cmd + " " + quote(file), err);
    const std::string message = magcal::test::slurp(err);
    INFO(cmd << ": " << message);
    CHECK(r.exit_code == 2);
    CHECK(has(message, want));
  }
  const std::string cal2 = dir.file("cal2.json");
  std::ofstream(cal2) << R"({"status": "ok", "dim": 2, "hard_iron": [0, 0], "correction": [[1, 0], [0, 1]]})";
  r = magcal::test::run(kCli + " apply --calibration " + quote(cal2) + " " + quote(bin), err);
  CHECK(r.exit_code == 2);
  CHECK(has(magcal::test::slurp(err), "a log gives a 3-axis magnetometer: a 2-axis calibration does not apply to it"));
}

TEST_CASE("magcal fit --export: the exporter at the end of a fit, or the reason it did not run", "[cli][logs][export]") {
  magcal::test::TempDir dir;
  const std::string err = dir.file("err.txt");
  const auto has = [](const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; };
  auto rng = magcal::test::seeded(3404, "CLI fit --export");
  const Calibration3d truth = sim::random_axis_truth<3>(300.0, 0.9, 1.1, rng);
  const auto h = sim::readings<double, 3>(truth, 500.0, 0.5, sim::cap_directions(600, 180, rng), rng);
  const std::vector<double> raw(h.data(), h.data() + h.size());
  magcal::test::VehicleCalibration none;
  const std::string bin = dir.file("flight.bin"), ulg = dir.file("flight.ulg"), fit = dir.file("fit.json");
  const std::string parm = dir.file("vehicle.parm");
  std::ofstream(bin, std::ios::binary) << magcal::test::synthetic_dataflash(raw, 50.0, none);
  std::vector<float> gauss(raw.size());
  for (std::size_t i = 0; i < raw.size(); ++i) gauss[i] = static_cast<float>(raw[i] * 1e-3);
  std::ofstream(ulg, std::ios::binary) << magcal::test::synthetic_ulog(gauss, 50.0);
  const auto param = [](const std::string& text, const std::string& name, char sep) {
    const auto p = text.find(name + sep);
    return p == std::string::npos ? std::nan("") : std::stod(text.substr(p + name.size() + 1));
  };

  // ArduPilot: the same file as magcal export of the fit's JSON; COMPASS_OFS = -b of the truth.
  auto r = magcal::test::run(kCli + " fit --model axis --no-refine --field 500 --window all --output " + quote(fit) +
                                 " --export ardupilot --export-output " + quote(parm) + " " + quote(bin), err);
  REQUIRE(r.exit_code == 0);
  CHECK(nlohmann::json::parse(r.out)["status"] == "ok");  // the JSON stays on stdout
  const std::string exported = magcal::test::slurp(parm);
  CHECK(exported == magcal::test::run(kCli + " export " + quote(fit) + " --to ardupilot").out);
  for (int a = 0; a < 3; ++a) {
    const double ofs = param(exported, std::string("COMPASS_OFS_") + "XYZ"[a], ' ');
    INFO(exported);
    CHECK(std::abs(ofs + truth.hard_iron()(a)) < 0.5);
  }
  // PX4 from a ULog, to standard output (the JSON then in --output only): the log's device id.
  r = magcal::test::run(kCli + " fit --model axis --no-refine --field 0.5 --window all --export px4 " + quote(ulg), err);
  REQUIRE(r.exit_code == 0);
  CHECK_FALSE(has(r.out, "\"status\""));
  CHECK(has(r.out, "\tCAL_MAG0_ID\t17185\t"));
  CHECK(std::abs(param(r.out, "CAL_MAG0_XOFF", '\t') - 1e-3 * truth.hard_iron()(0)) < 5e-4 * 1e-3 * 500);
  // A firmware that cannot carry it: the exporter's reason, exit 3.
  r = magcal::test::run(kCli + " fit --model axis --no-refine --field 500 --window all --export betaflight " + quote(bin), err);
  CHECK(r.exit_code == 3);
  CHECK(has(magcal::test::slurp(err), "cannot export to betaflight: betaflight needs --lsb-per-gauss"));
  CHECK(r.out.empty());
  // A fit the gates reject (12 readings): nothing exported unless --accept warn.
  const std::string few = dir.file("few.bin"), few_parm = dir.file("few.parm");
  std::ofstream(few, std::ios::binary)
      << magcal::test::synthetic_dataflash(std::vector<double>(raw.begin(), raw.begin() + 36), 50.0, none);
  r = magcal::test::run(kCli + " fit --model axis --field 500 --window all --export ardupilot --export-output " +
                            quote(few_parm) + " " + quote(few), err);
  CHECK(r.exit_code == 3);
  CHECK(nlohmann::json::parse(r.out)["quality"]["verdict"] == "reject");
  CHECK(has(magcal::test::slurp(err), "nothing exported"));
  CHECK_FALSE(std::ifstream(few_parm).good());
  r = magcal::test::run(kCli + " fit --model axis --field 500 --window all --accept warn --export ardupilot "
                               "--export-output " + quote(few_parm) + " " + quote(few), err);
  CHECK(r.exit_code == 0);
  CHECK(has(magcal::test::slurp(few_parm), "COMPASS_OFS_X"));
}

namespace {

/// The vector calibration of `magcal fit --attitude`'s JSON (M, b, c, d in the data's unit,
/// `per_nt` of them per nT) on the flight's noise-free readings with the true attitude: the RMS
/// heading error (deg) against the model field.
double vector_heading_rms(const nlohmann::json& j, const sim::Flight& f, double per_nt) {
  const auto& x = j["vector"];
  Eigen::Matrix3d m;
  Eigen::Vector3d b, c = Eigen::Vector3d::Zero(), d = Eigen::Vector3d::Zero();
  for (int r = 0; r < 3; ++r) {
    b(r) = j["hard_iron"][r].get<double>();
    for (int k = 0; k < 3; ++k) m(r, k) = x["m"][r][k].get<double>();
    if (x["current"].contains("coefficient")) c(r) = x["current"]["coefficient"][r].get<double>();
    if (x.contains("temperature") && x["temperature"].contains("coefficient"))
      d(r) = x["temperature"]["coefficient"][r].get<double>();
  }
  const double t0 = x.contains("temperature") ? x["temperature"].value("reference", 0.0) : 0.0;
  const double truth = std::atan2(f.field_ned(1), f.field_ned(0));
  double sum = 0;
  for (std::size_t k = 0; k < f.size(); ++k) {
    const Eigen::Vector3d ned =
        f.attitude[k] * (m.inverse() * (per_nt * f.clean[k] - b - c * f.current[k] - d * (f.temperature[k] - t0)));
    const double e = std::remainder(std::atan2(ned(1), ned(0)) - truth, 2 * pi<double>);
    sum += e * e;
  }
  return rad_to_deg(std::sqrt(sum / double(f.size())));
}

/// The largest error of a 3-vector of the JSON against the truth (scaled by `per_nt`).
double vector_error(const nlohmann::json& v, const Eigen::Vector3d& truth, double per_nt) {
  double worst = 0;
  for (int r = 0; r < 3; ++r) worst = std::max(worst, std::abs(v[r].get<double>() - per_nt * truth(r)));
  return worst;
}

/// A ULog of the flight: sensor_mag (gauss, float) at every reading, vehicle_attitude (the
/// logged attitude) at every other reading when `attitude`, battery_status at every fifth and
/// the GPS fix of synthetic_ulog().
std::string flight_ulog(const sim::Flight& f, bool attitude) {
  magcal::test::UlogWriter w;
  magcal::test::ulog_definitions(w);
  w.subscribe(0, 0, "sensor_mag");
  w.subscribe(0, 1, "vehicle_attitude");
  w.subscribe(0, 2, "sensor_gps");
  w.subscribe(0, 3, "battery_status");
  for (std::size_t i = 0; i < f.size(); ++i) {
    const auto t = static_cast<std::uint64_t>(1e6 + 1e6 * f.time[i]);
    const Eigen::Vector3d g = 1e-5 * f.readings[i];
    w.data(0, magcal::test::ulog_mag(t, 0x4321, float(g(0)), float(g(1)), float(g(2))));
    if (attitude && i % 2 == 0) {
      const Eigen::Quaterniond q(f.logged[i]);
      magcal::test::Bytes att;
      att.put<std::uint64_t>(t).put<std::uint64_t>(t);
      att.put<float>(float(q.w())).put<float>(float(q.x())).put<float>(float(q.y())).put<float>(float(q.z()));
      for (int k = 0; k < 4; ++k) att.put<float>(0);
      att.put<std::uint8_t>(0);
      w.data(1, att);
    }
    if (i % 5 != 0) continue;
    magcal::test::Bytes bat;
    bat.put<std::uint64_t>(t).put<float>(16.0f).put<float>(float(f.current[i]));
    w.data(3, bat);
    if (i % 10 != 0) continue;
    magcal::test::Bytes gps;
    gps.put<std::uint64_t>(t).put<float>(1.0f).put<std::uint8_t>(2).put<float>(3.0f).put<std::uint8_t>(4);
    gps.put<std::uint64_t>(1749988800000000ull).put<std::int32_t>(-353632621);
    gps.put<std::int32_t>(1491652374).put<std::int32_t>(584500).put<std::uint8_t>(3);
    w.data(2, gps);
    if (i % 100 == 0) w.sync();
  }
  return w.bytes();
}

/// A binary DataFlash log of the flight: MAG (mG, int16) at every reading, ATT (the logged
/// attitude, centidegrees) at every other, BAT (the current) at every fifth; no GPS.
std::string flight_dataflash(const sim::Flight& f) {
  magcal::test::DataFlashWriter w;
  const std::uint8_t kMag = 65, kAtt = 66, kBat = 68;
  w.fmt(kMag, "MAG", "QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S");
  w.fmt(kAtt, "ATT", "QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF");
  w.fmt(kBat, "BAT", "QBfffffcfB", "TimeUS,Instance,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct");
  for (std::size_t i = 0; i < f.size(); ++i) {
    const auto t = static_cast<std::uint64_t>(1e6 + 1e6 * f.time[i]);
    const Eigen::Vector3d mg = 1e-2 * f.readings[i];
    magcal::test::Bytes b;
    b.put<std::uint64_t>(t).put<std::uint8_t>(0);
    for (int a = 0; a < 3; ++a) b.put<std::int16_t>(static_cast<std::int16_t>(std::lround(mg(a))));
    for (int a = 0; a < 6; ++a) b.put<std::int16_t>(0);
    b.put<std::uint8_t>(1).put<std::uint32_t>(static_cast<std::uint32_t>(t));
    w.message(kMag, b);
    if (i % 2 == 0) {
      const Eigen::Vector3d e = sim::detail::euler_of(f.logged[i]);
      double yaw = rad_to_deg(e(2));
      if (yaw < 0) yaw += 360;
      magcal::test::Bytes att;
      att.put<std::uint64_t>(t).put<std::int16_t>(0).put<std::int16_t>(static_cast<std::int16_t>(std::lround(100 * rad_to_deg(e(0)))));
      att.put<std::int16_t>(0).put<std::int16_t>(static_cast<std::int16_t>(std::lround(100 * rad_to_deg(e(1)))));
      att.put<std::uint16_t>(0).put<std::uint16_t>(static_cast<std::uint16_t>(std::lround(100 * yaw) % 36000));
      att.put<std::uint16_t>(0).put<std::uint16_t>(0).put<std::uint8_t>(1);
      w.message(kAtt, att);
    }
    if (i % 5 != 0) continue;
    magcal::test::Bytes bat;
    bat.put<std::uint64_t>(t).put<std::uint8_t>(0).put<float>(16.0f).put<float>(16.1f).put<float>(float(f.current[i]));
    bat.put<float>(100.0f).put<float>(5.0f).put<std::int16_t>(2500).put<float>(0.01f).put<std::uint8_t>(80);
    w.message(kBat, bat);
  }
  return w.bytes();
}

}  // namespace

TEST_CASE("magcal fit --attitude: the vector fit of simulated flights against their truth", "[cli][vector]") {
  magcal::test::TempDir dir;
  const std::string err = dir.file("err.txt");
  const auto has = [](const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; };
  // The model field at the synthetic logs' GPS fix, when the build has the field model.
  sim::FlightOptions o;
  o.kind = sim::FlightKind::FixedWing;
  o.seed = 33;
  o.duration_s = 240;         // 2400 readings at 10 Hz
  o.mount_rotation = 2;       // ROTATION_YAW_90, and 2 deg more about a random axis
  o.current_fraction = 0.45;  // compassmot's grey band
  const std::string place = "--location -35.3632621,149.1652374,584.5 --date 2025-06-15";
  std::string where_csv = "--field-ned 21,1.5,44", where_log = "--field-ned 0.21,0.015,0.44";
#ifdef MAGCAL_CLI_HAS_GEOMAG
  const auto model = nlohmann::json::parse(magcal::test::run(kCli + " field " + place).out);
  o.field_ned = Eigen::Vector3d(model["north"].get<double>(), model["east"].get<double>(), model["down"].get<double>());
  where_csv = place;
  where_log.clear();  // the log's GPS
#endif
  const sim::Flight f = sim::simulate_flight(o);
  const double field_ut = 1e-3 * f.field_ned.norm();

  // CSV in uT: the logged attitude as a quaternion, and as Euler angles whose yaw is off by 2 deg.
  const std::string csv = dir.file("flight.csv");
  {
    std::FILE* out = std::fopen(csv.c_str(), "w");
    std::fprintf(out, "t,mx_uT,my_uT,mz_uT,qw,qx,qy,qz,roll_deg,pitch_deg,yaw_deg,current,temp_c\n");
    for (std::size_t k = 0; k < f.size(); ++k) {
      const Eigen::Quaterniond q(f.logged[k]);
      const Eigen::Vector3d e = sim::detail::euler_of(f.logged[k]);
      const Eigen::Vector3d h = 1e-3 * f.readings[k];
      std::fprintf(out, "%.2f,%.9g,%.9g,%.9g,%.9f,%.9f,%.9f,%.9f,%.6f,%.6f,%.6f,%.4f,%.4f\n", f.time[k], h(0), h(1),
                   h(2), q.w(), q.x(), q.y(), q.z(), rad_to_deg(e(0)), rad_to_deg(e(1)), rad_to_deg(e(2)) + 2.0,
                   f.current[k], f.temperature[k]);
    }
    std::fclose(out);
  }
  auto r = magcal::test::run(kCli + " fit --attitude auto --current current --temperature temp_c " + where_csv +
                                 " " + quote(csv),
                             err);
  INFO(magcal::test::slurp(err));
  REQUIRE(r.exit_code == 0);
  auto j = nlohmann::json::parse(r.out);
  REQUIRE(j["status"] == "ok");
  CHECK(j["model"] == "aligned");
  CHECK(j["samples"] == 2400);
  CHECK(j["unit"] == "uT");
  CHECK(j["window"]["source"] == "all");
  const auto& x = j["vector"];
  CHECK(x["attitude"]["form"] == "quaternion_wxyz");
  CHECK(x["current"]["fitted"] == true);
  const double b_err = vector_error(j["hard_iron"], f.truth.hard_iron, 1e-3);
  const Eigen::Vector3d c_truth = 1e-3 * f.truth.current;
  const double c_rel = vector_error(x["current"]["coefficient"], f.truth.current, 1e-3) / c_truth.norm();
  const double d_err = vector_error(x["temperature"]["coefficient"], f.truth.temperature, 1e-3);
  const double heading = vector_heading_rms(j, f, 1e-3);
  // compassmot's figure of the truth: |M^-1 c i_max| / |B| at the largest current logged.
  const double i_max = *std::max_element(f.current.begin(), f.current.end());
  const double percent_truth = 100 * (f.truth.m().inverse() * f.truth.current).norm() * i_max / f.field_ned.norm();
  std::printf("magcal fit --attitude flight.csv: hard iron error %.3f uT of %.1f, current %.2f%%, temperature "
              "%.4f uT/K, heading %.3f deg (%.3f without the current term), current's field %.1f%% (truth "
              "%.1f%%), mount %s %s ratio %.2f\n",
              b_err, field_ut, 100 * c_rel, d_err, heading, x["without_current"]["heading_rms_deg"].get<double>(),
              x["interference"]["current_percent"].get<double>(), percent_truth,
              x["mount"]["code"].get<std::string>().c_str(), x["mount"]["best"]["name"].get<std::string>().c_str(),
              x["mount"]["cost_ratio"].get<double>());
  // 2400 readings with a temperature ramp: the hard iron's sigma is 0.3-0.5 % of the field.
  CHECK(b_err < 0.015 * field_ut);
  CHECK(c_rel < 0.05);
  CHECK(d_err < 0.2 * 1e-3 * f.truth.temperature.norm());
  CHECK(heading <= 0.3);
  CHECK(x["without_current"]["heading_rms_deg"].get<double>() > 1.0);
  CHECK(std::abs(x["interference"]["current_percent"].get<double>() - percent_truth) < 0.05 * percent_truth);
  CHECK(x["interference"]["band"] == "grey");
  CHECK(has(magcal::test::slurp(err), "compassmot: grey"));
  CHECK(x["mount"]["code"] == "found");
  CHECK(x["mount"]["best"]["value"] == 2);
  CHECK(x["ellipsoid"].contains("status"));
  CHECK(x["warnings"].empty());
  // The yaw 2 deg off in the Euler columns: the offset fitted, the calibration as good.
  r = magcal::test::run(kCli + " fit --attitude roll_deg,pitch_deg,yaw_deg --current current --temperature temp_c "
                               "--fit-yaw-offset " + where_csv + " " + quote(csv),
                        err);
  REQUIRE(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  REQUIRE(j["status"] == "ok");
  CHECK(j["vector"]["attitude"]["form"] == "euler_deg");
  const double offset = j["vector"]["yaw_offset_deg"].get<double>();
  const double heading_euler = vector_heading_rms(j, f, 1e-3);
  std::printf("magcal fit --attitude roll,pitch,yaw (yaw 2 deg off) --fit-yaw-offset: offset %.3f deg, heading %.3f deg\n",
              offset, heading_euler);
  CHECK(std::abs(offset - 2.0) < 0.1);
  CHECK(heading_euler <= 0.3);

  // A ULog of a second flight without a temperature term: attitude at every other reading
  // (interpolated), the battery's current at every fifth, the field at its GPS fix.
  o.seed = 34;
  o.duration_s = 200;
  o.temperature_coefficient_max = 0;
  const sim::Flight g = sim::simulate_flight(o);
  const std::string ulg = dir.file("flight.ulg");
  std::ofstream(ulg, std::ios::binary) << flight_ulog(g, true);
  r = magcal::test::run(kCli + " fit --attitude auto " + where_log + " " + quote(ulg), err);
  REQUIRE(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  REQUIRE(j["status"] == "ok");
  CHECK(j["unit"] == "G");
  // The last reading has no attitude after it, the three before it no current report.
  CHECK(j["samples"] == 1996);
  CHECK(j["vector"]["rows_without_attitude"] == 1);
  CHECK(j["vector"]["rows_without_current"] == 3);
  CHECK(j["vector"]["attitude"]["source"] == "vehicle_attitude.q");
  CHECK(j["vector"]["current"]["source"] == "battery_status.current_a");
  CHECK(j["vector"]["mount"]["list"] == "PX4");
#ifdef MAGCAL_CLI_HAS_GEOMAG
  CHECK(j["reference_field"]["from_log"] == true);
#endif
  const double b_log = vector_error(j["hard_iron"], g.truth.hard_iron, 1e-5);
  const double c_log = vector_error(j["vector"]["current"]["coefficient"], g.truth.current, 1e-5) /
                       (1e-5 * g.truth.current.norm());
  const double heading_log = vector_heading_rms(j, g, 1e-5);
  std::printf("magcal fit --attitude auto flight.ulg: hard iron error %.2f mG, current %.2f%%, heading %.3f deg\n",
              1e3 * b_log, 100 * c_log, heading_log);
  CHECK(b_log < 0.015 * 1e-5 * g.field_ned.norm());
  CHECK(c_log < 0.05);
  CHECK(heading_log <= 0.3);

  // The same flight as a DataFlash log: ATT's Euler angles (centidegrees), MAG in mG.
  const std::string bin = dir.file("flight.bin");
  std::ofstream(bin, std::ios::binary) << flight_dataflash(g);
  r = magcal::test::run(kCli + " fit --attitude auto --field-ned " + std::to_string(1e-2 * g.field_ned(0)) + "," +
                            std::to_string(1e-2 * g.field_ned(1)) + "," + std::to_string(1e-2 * g.field_ned(2)) + " " +
                            quote(bin),
                        err);
  REQUIRE(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  REQUIRE(j["status"] == "ok");
  CHECK(j["unit"] == "mG");
  CHECK(j["vector"]["attitude"]["source"] == "ATT.Roll,Pitch,Yaw");
  CHECK(j["vector"]["current"]["source"] == "BAT.Curr (or CURR)");
  CHECK(j["vector"]["mount"]["list"] == "ArduPilot");
  const double heading_bin = vector_heading_rms(j, g, 1e-2);
  const double b_bin = vector_error(j["hard_iron"], g.truth.hard_iron, 1e-2);
  std::printf("magcal fit --attitude auto flight.bin: hard iron error %.2f mG, heading %.3f deg\n", b_bin, heading_bin);
  CHECK(b_bin < 0.015 * 1e-2 * g.field_ned.norm());
  CHECK(heading_bin <= 0.3);

  // Refusals, each with its reason and exit code.
  const std::string plain = dir.file("plain.csv"), level = dir.file("level.csv"), bad_q = dir.file("bad_q.csv");
  {
    std::FILE* p = std::fopen(plain.c_str(), "w");
    std::FILE* l = std::fopen(level.c_str(), "w");
    std::FILE* q = std::fopen(bad_q.c_str(), "w");
    std::fprintf(p, "t,mx,my,mz\n");
    std::fprintf(l, "t,mx,my,mz,roll,pitch,yaw\n");
    std::fprintf(q, "t,mx,my,mz,qw,qx,qy,qz\n");
    for (std::size_t k = 0; k < 200; ++k) {
      // Level turns: the body-frame field never leaves its cone about z.
      const double yaw = 3.0 * double(k);
      const Eigen::Vector3d h = sim::detail::euler(0, 0, deg_to_rad(yaw)).transpose() * Eigen::Vector3d(21, 1.5, 44) +
                                Eigen::Vector3d(5, -3, 8);
      std::fprintf(p, "%zu,%.6f,%.6f,%.6f\n", k, h(0), h(1), h(2));
      std::fprintf(l, "%zu,%.6f,%.6f,%.6f,0,0,%.1f\n", k, h(0), h(1), h(2), yaw);
      std::fprintf(q, "%zu,%.6f,%.6f,%.6f,%d,0,0,0\n", k, h(0), h(1), h(2), k == 7 ? 2 : 1);
    }
    std::fclose(p);
    std::fclose(l);
    std::fclose(q);
  }
  r = magcal::test::run(kCli + " fit --attitude auto --field-ned 21,1.5,44 " + quote(level), err);
  CHECK(r.exit_code == 3);
  j = nlohmann::json::parse(r.out);
  CHECK(j["status"] != "ok");
  CHECK(j["reason_code"] == "attitude_unexcited");
  CHECK(has(j["reason"].get<std::string>(), "level flight turns about z only"));
  CHECK(j["hard_iron"].is_null());
  CHECK(j["vector"]["attitude"]["form"] == "euler_deg");
  // Every fourth reading, once with one axis reversed (a mirrored M, which no sensor gives, is
  // refused rather than written), once as read but the current left out (a current column
  // the residual follows is suggested).
  const std::string mirror = dir.file("mirror.csv"), no_current = dir.file("no_current.csv");
  for (const std::string& path : {mirror, no_current}) {
    const double sign = path == mirror ? -1.0 : 1.0;
    std::FILE* out = std::fopen(path.c_str(), "w");
    std::fprintf(out, "t,mx_uT,my_uT,mz_uT,qw,qx,qy,qz,current\n");
    for (std::size_t k = 0; k < f.size(); k += 4) {
      const Eigen::Quaterniond q(f.logged[k]);
      const Eigen::Vector3d h = 1e-3 * f.readings[k];
      std::fprintf(out, "%.2f,%.9g,%.9g,%.9g,%.9f,%.9f,%.9f,%.9f,%.4f\n", f.time[k], sign * h(0), h(1), h(2), q.w(),
                   q.x(), q.y(), q.z(), f.current[k]);
    }
    std::fclose(out);
  }
  r = magcal::test::run(kCli + " fit --attitude auto " + where_csv + " " + quote(no_current), err);
  CHECK(r.exit_code == 0);
  j = nlohmann::json::parse(r.out);
  CHECK(j["vector"]["current"]["fitted"] == false);
  CHECK(j["vector"]["current"]["suggested"]["column"] == "current");
  CHECK(j["vector"]["current"]["suggested"]["correlation"].get<double>() > 0.5);
  CHECK(has(magcal::test::slurp(err), "the residual follows the current of current (correlation"));
  r = magcal::test::run(kCli + " fit --attitude auto " + where_csv + " " + quote(mirror), err);
  CHECK(r.exit_code == 3);
  j = nlohmann::json::parse(r.out);
  CHECK(j["status"] == "degenerate");
  CHECK(j["reason_code"] == "reflection");
  CHECK(j["correction"].is_null());
  const std::string bare = dir.file("bare.ulg");
  std::ofstream(bare, std::ios::binary) << flight_ulog(g, false);
  for (const auto& [file, args, want] : std::vector<std::tuple<std::string, std::string, std::string>>{
           {plain, "--attitude auto --field-ned 21,1.5,44", "no attitude columns (qw,qx,qy,qz or q0..q3, or roll,pitch,yaw)"},
           {plain, "--attitude qw,qx,qy,qz --field-ned 21,1.5,44", "--attitude: no column named 'qw'"},
           {plain, "--attitude auto --field 48", "needs the field's direction, which --field does not give"},
           {plain, "--attitude auto --dim 2", "--attitude needs a 3-axis fit"},
           {bad_q, "--attitude auto --field-ned 21,1.5,44", "line 9: the quaternion (2, 0, 0, 0) has norm 2, not 1"},
           {bare, "--attitude auto --field-ned 0.21,0.015,0.44", "the log has no vehicle_attitude messages"},
           {ulg, "--attitude auto --temperature temp --field-ned 0.21,0.015,0.44", "a log's temperature is not read"}}) {
    r = magcal::test::run(kCli + " fit " + args + " " + quote(file), err);
    CHECK(r.exit_code == 2);
    const std::string message = magcal::test::slurp(err);
    INFO(args << ": " << message);
    CHECK(has(message, want));
  }
}

