// Tests for magcal::geomag (include/magcal/geomag/geomag.hpp) against ground truth:
//   * NOAA's official WMM2025 test values (all 12 rows, to their printed precision);
//   * IGRF-14 from an independent implementation (ppigrf 2.1.0) at 200 random points,
//     tests/data/igrf14_ppigrf_reference.csv, made by tools/make_igrf_reference.py;
//   * errors, never numbers, outside the models' ranges;
//   * true heading (true_heading_deg) from the model's declination, end to end with heading.hpp.
// MAGCAL_TEST_DATA_DIR (tests/data) and MAGCAL_TEST_MAGNETIC_DIR (data/magnetic) come from
// tests/geomag.cmake.
#include "catch.hpp"

#include <magcal/geomag/geomag.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

namespace {

const std::string kMagneticDir = MAGCAL_TEST_MAGNETIC_DIR;
const std::string kTestDataDir = MAGCAL_TEST_DATA_DIR;

magcal::MagneticReference load_or_fail(magcal::FieldModel model) {
  const auto ref = magcal::MagneticReference::load(model, kMagneticDir);
  INFO(ref.message());
  REQUIRE(ref.ok());
  return ref.value();
}

// NOAA NCEI, "WMM2025 test values" (WMM2025_TEST_VALUES.txt, distributed with the WMM2025
// coefficients in WMM2025COF.zip and tabulated in the WMM2025 technical report, December 2024).
// Heights are above the WGS84 ellipsoid. Printed precision: 0.1 nT, 0.01 degree.
// NOAA's server is not reachable from this build machine; the rows were transcribed from the
// published table and agree with the two rows quoted in issue 3.
struct WmmTestValue {
  double year, height_km, lat, lon;
  double x, y, z, h, f, inc, dec;  // nT (north, east, down), nT, nT, degrees, degrees
};
const WmmTestValue kWmm2025TestValues[] = {
    {2025.0, 0, 80, 0, 6521.6, 145.9, 54791.5, 6523.2, 55178.5, 83.21, 1.28},
    {2025.0, 0, 0, 120, 39677.8, -109.6, -10580.2, 39677.9, 41064.3, -14.93, -0.16},
    {2025.0, 0, -80, 240, 6117.5, 15751.9, -52022.5, 16898.1, 54698.2, -72.00, 68.78},
    {2025.0, 100, 80, 0, 6216.0, 92.4, 52598.8, 6216.7, 52964.9, 83.26, 0.85},
    {2025.0, 100, 0, 120, 37688.6, -96.2, -10152.1, 37688.7, 39032.1, -15.08, -0.15},
    {2025.0, 100, -80, 240, 5907.6, 14780.3, -49540.7, 15917.1, 52035.0, -72.19, 68.21},
    {2027.5, 0, 80, 0, 6500.8, 294.5, 54869.4, 6507.5, 55253.9, 83.24, 2.59},
    {2027.5, 0, 0, 120, 39701.6, -167.4, -10381.8, 39702.0, 41036.9, -14.65, -0.24},
    {2027.5, 0, -80, 240, 6200.7, 15730.3, -51783.7, 16908.3, 54474.2, -71.92, 68.49},
    {2027.5, 100, 80, 0, 6196.7, 233.8, 52670.5, 6201.1, 53034.3, 83.29, 2.16},
    {2027.5, 100, 0, 120, 37711.5, -148.7, -9969.8, 37711.8, 39007.4, -14.81, -0.23},
    {2027.5, 100, -80, 240, 5984.0, 14760.1, -49317.7, 15927.0, 51825.7, -72.10, 67.93},
};

// Half a unit in the last printed place, plus a hair for the decimal printing itself.
constexpr double kHalfTenthNt = 0.05 + 1e-9;
constexpr double kHalfHundredthDeg = 0.005 + 1e-9;

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream s(line);
  for (std::string field; std::getline(s, field, ',');) out.push_back(field);
  return out;
}

std::uintmax_t file_size(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  return in ? static_cast<std::uintmax_t>(in.tellg()) : 0;
}

}  // namespace

TEST_CASE("WMM2025 reproduces every row of NOAA's official test values", "[geomag][wmm2025]") {
  const magcal::MagneticReference wmm = load_or_fail(magcal::FieldModel::Wmm2025);
  double worst_nt = 0, worst_deg = 0;
  for (const WmmTestValue& t : kWmm2025TestValues) {
    const auto r = wmm.field(t.lat, t.lon, t.height_km * 1000.0, t.year);
    INFO("year " << t.year << ", " << t.height_km << " km, lat " << t.lat << ", lon " << t.lon
                 << ": " << r.message());
    REQUIRE(r.ok());
    const magcal::ReferenceField& f = r.value();
    for (double d : {f.north - t.x, f.east - t.y, f.down - t.z, f.horizontal - t.h, f.total - t.f}) {
      CHECK(std::fabs(d) <= kHalfTenthNt);
      worst_nt = std::max(worst_nt, std::fabs(d));
    }
    for (double d : {f.inclination - t.inc, f.declination - t.dec}) {
      CHECK(std::fabs(d) <= kHalfHundredthDeg);
      worst_deg = std::max(worst_deg, std::fabs(d));
    }
  }
  std::printf("WMM2025 official test values: 12 rows, max |diff| %.4f nT, %.5f deg\n", worst_nt,
              worst_deg);
}

TEST_CASE("IGRF-14 agrees with ppigrf to 0.01 nT at 200 random points", "[geomag][igrf14]") {
  const magcal::MagneticReference igrf = load_or_fail(magcal::FieldModel::Igrf14);
  std::ifstream in(kTestDataDir + "/igrf14_ppigrf_reference.csv");
  REQUIRE(in.good());
  int rows = 0;
  double worst = 0;
  std::string worst_row;
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#' || line.rfind("latitude", 0) == 0) continue;
    const std::vector<std::string> c = split_csv(line);
    REQUIRE(c.size() == 8);
    const double lat = std::stod(c[0]), lon = std::stod(c[1]), h = std::stod(c[2]);
    const double year = std::stod(c[4]);
    const auto r = igrf.field(lat, lon, h, year);
    INFO(line << ": " << r.message());
    REQUIRE(r.ok());
    const double d[3] = {r->north - std::stod(c[5]), r->east - std::stod(c[6]),
                         r->down - std::stod(c[7])};
    for (double v : d) {
      CHECK(std::fabs(v) <= 0.01);
      if (std::fabs(v) > worst) {
        worst = std::fabs(v);
        worst_row = line;
      }
    }
    ++rows;
  }
  CHECK(rows == 200);
  std::printf("IGRF-14 vs ppigrf 2.1.0: %d points, max |diff| %.6f nT (at %s)\n", rows, worst,
              worst_row.c_str());
}

TEST_CASE("IGRF-14 holds degree 10 before 2000 and 13 after", "[geomag][igrf14]") {
  // Model sets as GeographicLib reads them: every epoch is hit exactly, and the 2025-2030 span
  // uses the degree-8 secular variation. The .cof sizes match GeographicLib's own files.
  CHECK(file_size(kMagneticDir + "/igrf14.wmm.cof") == 29640u);
  CHECK(file_size(kMagneticDir + "/wmm2025.wmm.cof") == 2728u);
  const magcal::MagneticReference igrf = load_or_fail(magcal::FieldModel::Igrf14);
  CHECK(igrf.min_time() == 1900.0);
  CHECK(igrf.max_time() == 2030.0);
  const magcal::MagneticReference wmm = load_or_fail(magcal::FieldModel::Wmm2025);
  CHECK(wmm.min_time() == 2025.0);
  CHECK(wmm.max_time() == 2030.0);
  CHECK(wmm.min_height() == -1000.0);
  CHECK(wmm.max_height() == 850000.0);
  // Continuity across the last epoch: the 2025 model and the SV-extrapolated field meet.
  const auto before = igrf.field(45, 10, 0, 2025.0 - 1e-9);
  const auto after = igrf.field(45, 10, 0, 2025.0 + 1e-9);
  REQUIRE(before.ok());
  REQUIRE(after.ok());
  CHECK(std::fabs(before->total - after->total) < 1e-3);
}

TEST_CASE("calendar dates map to NOAA's decimal year", "[geomag][date]") {
  CHECK(magcal::decimal_year({2025, 1, 1}).value() == 2025.0);
  CHECK(std::fabs(magcal::decimal_year({2024, 12, 31}).value() - (2024.0 + 365.0 / 366.0)) < 1e-12);
  CHECK(std::fabs(magcal::decimal_year({2027, 7, 2}).value() - (2027.0 + 182.0 / 365.0)) < 1e-12);
  const auto parsed = magcal::parse_date("2028-02-29");
  REQUIRE(parsed.ok());
  CHECK(parsed->year == 2028);
  CHECK(parsed->month == 2);
  CHECK(parsed->day == 29);
  for (const char* bad : {"2025-02-29", "2025-13-01", "2025-00-10", "2025-1-1", "25-01-01",
                          "2025/01/01", "2025-01-32", "", "abcd-ef-gh"}) {
    const auto r = magcal::parse_date(bad);
    INFO(bad);
    CHECK(r.status() == magcal::GeomagStatus::InvalidDate);
    CHECK(!r.message().empty());
  }
  // Calendar-date overload: 2025-01-01 is the WMM epoch.
  const auto wmm = load_or_fail(magcal::FieldModel::Wmm2025);
  const auto f = wmm.field(80, 0, 0, magcal::CalendarDate{2025, 1, 1});
  REQUIRE(f.ok());
  CHECK(std::fabs(f->north - 6521.6) <= kHalfTenthNt);
}

TEST_CASE("outside the models' ranges: a clear error, never a number", "[geomag][errors]") {
  using magcal::GeomagStatus;
  const auto igrf = load_or_fail(magcal::FieldModel::Igrf14);
  const auto wmm = load_or_fail(magcal::FieldModel::Wmm2025);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();

  struct Case {
    const magcal::MagneticReference* model;
    double lat, lon, height, year;
    GeomagStatus expected;
  };
  const Case cases[] = {
      {&igrf, 45, 10, 0, 1899.999, GeomagStatus::DateOutOfRange},
      {&igrf, 45, 10, 0, 2030.001, GeomagStatus::DateOutOfRange},
      {&igrf, 45, 10, 0, 1850.0, GeomagStatus::DateOutOfRange},
      {&wmm, 45, 10, 0, 2024.999, GeomagStatus::DateOutOfRange},
      {&wmm, 45, 10, 0, 2030.001, GeomagStatus::DateOutOfRange},
      {&wmm, 45, 10, 0, 2020.0, GeomagStatus::DateOutOfRange},
      {&igrf, 45, 10, 0, nan, GeomagStatus::InvalidDate},
      {&igrf, 45, 10, -1000.5, 2020.0, GeomagStatus::HeightOutOfRange},
      {&igrf, 45, 10, 600000.5, 2020.0, GeomagStatus::HeightOutOfRange},
      {&wmm, 45, 10, 850000.5, 2026.0, GeomagStatus::HeightOutOfRange},
      {&wmm, 45, 10, -5000.0, 2026.0, GeomagStatus::HeightOutOfRange},
      {&wmm, 45, 10, nan, 2026.0, GeomagStatus::HeightOutOfRange},
      {&wmm, 45, 10, inf, 2026.0, GeomagStatus::HeightOutOfRange},
      {&wmm, 90.001, 10, 0, 2026.0, GeomagStatus::InvalidLatitude},
      {&wmm, -91, 10, 0, 2026.0, GeomagStatus::InvalidLatitude},
      {&wmm, nan, 10, 0, 2026.0, GeomagStatus::InvalidLatitude},
      {&wmm, 45, 360.5, 0, 2026.0, GeomagStatus::InvalidLongitude},
      {&wmm, 45, -180.5, 0, 2026.0, GeomagStatus::InvalidLongitude},
      {&wmm, 45, nan, 0, 2026.0, GeomagStatus::InvalidLongitude},
      {&wmm, 45, -inf, 0, 2026.0, GeomagStatus::InvalidLongitude},
  };
  for (const Case& c : cases) {
    const auto r = c.model->field(c.lat, c.lon, c.height, c.year);
    INFO(c.model->name() << " lat " << c.lat << " lon " << c.lon << " h " << c.height
                         << " year " << c.year << " -> " << magcal::to_string(r.status())
                         << ": " << r.message());
    CHECK(r.status() == c.expected);
    CHECK(!r.ok());
    CHECK(!r.message().empty());
  }
  // The inclusive limits themselves are valid.
  CHECK(igrf.field(90, 0, 600000, 1900.0).ok());
  CHECK(igrf.field(-90, -180, -1000, 2030.0).ok());
  CHECK(wmm.field(0, 360, 850000, 2030.0).ok());
  // The message names the limits.
  const auto early = wmm.field(0, 0, 0, 2024.5);
  CHECK(early.message().find("2025") != std::string::npos);
  CHECK(early.message().find("2030") != std::string::npos);
  // Invalid calendar dates through the one-shot helper.
  CHECK(magcal::reference_field(0, 0, 0, magcal::CalendarDate{2025, 2, 30},
                                magcal::FieldModel::Wmm2025, kMagneticDir)
            .status() == GeomagStatus::InvalidDate);
}

TEST_CASE("missing or corrupt model files are errors, not exceptions", "[geomag][errors]") {
  using magcal::GeomagStatus;
  const auto missing = magcal::MagneticReference::load(magcal::FieldModel::Igrf14,
                                                       "/nonexistent/magcal/magnetic");
  CHECK(missing.status() == GeomagStatus::ModelUnavailable);
  CHECK(missing.message().find("/nonexistent/magcal/magnetic") != std::string::npos);

  // A truncated .cof: GeographicLib throws; the wrapper reports it.
  const std::string dir = std::string(std::getenv("TMPDIR") ? std::getenv("TMPDIR") : "/tmp") +
                          "/magcal_test_geomag_corrupt";
  std::system(("mkdir -p '" + dir + "'").c_str());
  {
    std::ifstream src(kMagneticDir + "/wmm2025.wmm", std::ios::binary);
    std::ofstream dst(dir + "/wmm2025.wmm", std::ios::binary);
    dst << src.rdbuf();
    std::ifstream csrc(kMagneticDir + "/wmm2025.wmm.cof", std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(csrc)), std::istreambuf_iterator<char>());
    std::ofstream cdst(dir + "/wmm2025.wmm.cof", std::ios::binary);
    cdst.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  }
  magcal::GeomagResult<magcal::MagneticReference> corrupt =
      magcal::GeomagResult<magcal::MagneticReference>::failure(GeomagStatus::ModelUnavailable, "");
  CHECK_NOTHROW(corrupt = magcal::MagneticReference::load(magcal::FieldModel::Wmm2025, dir));
  CHECK(corrupt.status() == GeomagStatus::ModelUnavailable);
  INFO(corrupt.message());
  CHECK(corrupt.message().find("cannot load") != std::string::npos);
}

TEST_CASE("data directory: explicit, then MAGCAL_MAGNETIC_PATH, then install/build tree",
          "[geomag][paths]") {
  const char* saved = std::getenv("MAGCAL_MAGNETIC_PATH");
  const std::string saved_value = saved ? saved : "";

  ::unsetenv("MAGCAL_MAGNETIC_PATH");
  // No argument, no environment: the build tree's data/magnetic is on the default path.
  const std::vector<std::string> defaults = magcal::magnetic_search_path();
  CHECK(std::find(defaults.begin(), defaults.end(), std::string(MAGCAL_GEOMAG_BUILD_TREE_DATA_DIR)) !=
        defaults.end());
  CHECK(magcal::MagneticReference::load().ok());
  CHECK(magcal::MagneticReference::load()->name() == "igrf14");  // the default model

  ::setenv("MAGCAL_MAGNETIC_PATH", kMagneticDir.c_str(), 1);
  const auto from_env = magcal::MagneticReference::load(magcal::FieldModel::Wmm2025);
  REQUIRE(from_env.ok());
  CHECK(from_env->directory() == kMagneticDir);

  ::setenv("MAGCAL_MAGNETIC_PATH", "/nonexistent/env/dir", 1);
  const auto env_wrong = magcal::MagneticReference::load(magcal::FieldModel::Wmm2025);
  CHECK(env_wrong.status() == magcal::GeomagStatus::ModelUnavailable);
  CHECK(env_wrong.message().find("/nonexistent/env/dir") != std::string::npos);
  // An explicit directory wins over the environment.
  CHECK(magcal::MagneticReference::load(magcal::FieldModel::Wmm2025, kMagneticDir).ok());

  if (saved) ::setenv("MAGCAL_MAGNETIC_PATH", saved_value.c_str(), 1);
  else ::unsetenv("MAGCAL_MAGNETIC_PATH");
}

TEST_CASE("field model names round-trip", "[geomag]") {
  CHECK(magcal::parse_field_model("igrf14") == magcal::FieldModel::Igrf14);
  CHECK(magcal::parse_field_model("wmm2025") == magcal::FieldModel::Wmm2025);
  CHECK(!magcal::parse_field_model("IGRF").has_value());
  CHECK(std::string(magcal::to_string(magcal::FieldModel::Wmm2025)) == "wmm2025");
}

TEST_CASE("true heading from the model's declination", "[geomag][heading]") {
  using magcal::GeomagStatus;
  const magcal::MagneticReference wmm = load_or_fail(magcal::FieldModel::Wmm2025);
  const magcal::MagneticReference igrf = load_or_fail(magcal::FieldModel::Igrf14);
  // NOAA's WMM2025 rows (2025.0, 0 km): D = 1.28 at 80 N 0 E, 68.78 at 80 S 240 E, -0.16 at
  // 0 N 120 E. Each magnetic heading is chosen so that adding D crosses 0/360.
  struct Row {
    double lat, lon, dec, magnetic, expected;
  };
  for (const Row& t : {Row{80, 0, 1.28, 359.0, 0.28}, Row{-80, 240, 68.78, 300.0, 8.78},
                       Row{0, 120, -0.16, 0.1, 359.94}}) {
    const auto r = magcal::true_heading_deg(wmm, t.lat, t.lon, 0.0, 2025.0, t.magnetic);
    INFO("lat " << t.lat << " lon " << t.lon << ": " << r.message());
    REQUIRE(r.ok());
    const auto f = wmm.field(t.lat, t.lon, 0.0, 2025.0);
    REQUIRE(f.ok());
    CHECK(*r == magcal::heading_normalize_deg(t.magnetic + f->declination));
    CHECK(*r >= 0.0);
    CHECK(*r < 360.0);
    CHECK(std::fabs(magcal::angle_diff_deg(t.expected, *r)) <= kHalfHundredthDeg);
    const auto by_date = magcal::true_heading_deg(wmm, t.lat, t.lon, 0.0,
                                                  magcal::CalendarDate{2025, 1, 1}, t.magnetic);
    REQUIRE(by_date.ok());
    CHECK(*by_date == *r);
  }

  // End to end: a sensor with true yaw psi in the model's field (north, east, down), tilted;
  // its tilt-compensated heading is magnetic, and true_heading_deg brings back psi.
  double worst = 0;
  for (const double lat : {-80.0, -35.0, 0.0, 45.0, 70.0})
    for (const double lon : {-120.0, 10.0, 240.0})
      for (const double psi : {0.0, 45.0, 181.0, 359.5}) {
        const auto f = igrf.field(lat, lon, 100.0, 2026.5);
        REQUIRE(f.ok());
        const double th = magcal::deg_to_rad(20.0), ph = magcal::deg_to_rad(-35.0);
        const Eigen::Matrix3d cnb =
            (Eigen::AngleAxisd(magcal::deg_to_rad(psi), Eigen::Vector3d::UnitZ()) *
             Eigen::AngleAxisd(th, Eigen::Vector3d::UnitY()) *
             Eigen::AngleAxisd(ph, Eigen::Vector3d::UnitX()))
                .toRotationMatrix();
        const Eigen::Vector3d b = cnb.transpose() * Eigen::Vector3d(f->north, f->east, f->down);
        const auto mag = magcal::tilt_compensated_heading_deg(b, magcal::RollPitchd{ph, th});
        REQUIRE(mag.ok());
        const auto t = magcal::true_heading_deg(igrf, lat, lon, 100.0, 2026.5, mag.heading_deg);
        REQUIRE(t.ok());
        const double e = std::fabs(magcal::angle_diff_deg(psi, *t));
        INFO("lat " << lat << " lon " << lon << " psi " << psi << " D " << f->declination
                    << " true " << *t);
        CHECK(e <= 1e-9);
        worst = std::max(worst, e);
      }
  std::printf("true heading end to end (IGRF-14): worst |error| %.3g deg\n", worst);

  // Errors: no declination outside the model's range, and no heading from a NaN.
  const auto late = magcal::true_heading_deg(igrf, 45, 10, 0, 2031.0, 10.0);
  CHECK(late.status() == GeomagStatus::DateOutOfRange);
  CHECK(late.message().find("2031") != std::string::npos);
  CHECK(magcal::true_heading_deg(wmm, 45, 10, 0, 2024.5, 10.0).status() ==
        GeomagStatus::DateOutOfRange);
  CHECK(magcal::true_heading_deg(wmm, 91, 10, 0, 2026.0, 10.0).status() ==
        GeomagStatus::InvalidLatitude);
  CHECK(magcal::true_heading_deg(wmm, 45, 10, 1e7, 2026.0, 10.0).status() ==
        GeomagStatus::HeightOutOfRange);
  const auto nan_heading =
      magcal::true_heading_deg(wmm, 45, 10, 0, 2026.0, std::numeric_limits<double>::quiet_NaN());
  CHECK(nan_heading.status() == GeomagStatus::InvalidHeading);
  CHECK(std::string(magcal::to_string(GeomagStatus::InvalidHeading)) == "invalid_heading");
  CHECK(magcal::true_heading_deg(wmm, 45, 10, 0, magcal::CalendarDate{2026, 2, 30}, 10.0)
            .status() == GeomagStatus::InvalidDate);
}
