// The autopilots' standard rotations (attitude/rotations.hpp): every matrix a proper rotation,
// the images of (1, 1, 1) that ArduPilot's own tests give (libraries/AP_Math/tests/
// test_math.cpp, TEST_ROTATION), and the nearest-rotation search with its runner-up.
#include "catch.hpp"

#include <magcal/attitude/rotations.hpp>

#include <Eigen/Geometry>

#include <cmath>
#include <limits>
#include <set>
#include <string>

using namespace magcal;

namespace {
const StandardRotation& find(Autopilot a, const std::string& name) {
  std::size_t n = 0;
  const StandardRotation* list = standard_rotations(a, n);
  for (std::size_t i = 0; i < n; ++i)
    if (name == list[i].name) return list[i];
  FAIL("no rotation " << name);
  return list[0];
}

Eigen::Matrix3d about(const Eigen::Vector3d& axis, double deg) {
  return Eigen::AngleAxisd(deg * 3.14159265358979323846 / 180.0, axis.normalized())
      .toRotationMatrix();
}
}  // namespace

TEST_CASE("standard rotations: proper rotations, numbered in enum order", "[rotations]") {
  for (Autopilot a : {Autopilot::ArduPilot, Autopilot::PX4}) {
    std::size_t n = 0;
    const StandardRotation* list = standard_rotations(a, n);
    CHECK(n == (a == Autopilot::ArduPilot ? 42u : 48u));
    std::set<std::string> names;
    for (std::size_t i = 0; i < n; ++i) {
      INFO(to_string(a) << " " << list[i].name);
      CHECK(list[i].value == int(i));
      names.insert(list[i].name);
      const Eigen::Matrix3d r = rotation_matrix(list[i]);
      CHECK((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-15);
      CHECK(std::abs(r.determinant() - 1.0) < 1e-15);
      // The search finds each one (or an equal one listed earlier) at zero distance.
      const NearestRotation near = nearest_standard_rotation(a, r);
      REQUIRE(near.best != nullptr);
      CHECK(near.best_deg < 1e-6);
      CHECK(near.best->value <= list[i].value);
    }
    CHECK(names.size() == n);
  }
}

TEST_CASE("standard rotations: ArduPilot's test images of (1, 1, 1)", "[rotations]") {
  const double s2 = std::sqrt(2.0);
  struct Image {
    const char* name;
    double x, y, z;
  };
  const Image images[] = {
      {"ROTATION_NONE", 1, 1, 1},
      {"ROTATION_PITCH_90", 1, 1, -1},
      {"ROTATION_PITCH_270", -1, 1, 1},
      {"ROTATION_PITCH_180_YAW_90", -1, -1, -1},
      {"ROTATION_PITCH_180_YAW_270", 1, 1, -1},
      {"ROTATION_ROLL_90_PITCH_90", 1, -1, -1},
      {"ROTATION_ROLL_180_PITCH_90", -1, -1, -1},
      {"ROTATION_ROLL_270_PITCH_90", -1, 1, -1},
      {"ROTATION_ROLL_90_PITCH_180", -1, -1, -1},
      {"ROTATION_ROLL_270_PITCH_180", -1, 1, 1},
      {"ROTATION_ROLL_90_PITCH_270", -1, -1, 1},
      {"ROTATION_ROLL_180_PITCH_270", 1, -1, 1},
      {"ROTATION_ROLL_270_PITCH_270", 1, 1, 1},
      {"ROTATION_ROLL_90_PITCH_180_YAW_90", 1, -1, -1},
      {"ROTATION_ROLL_90_YAW_270", -1, -1, 1},
      {"ROTATION_ROLL_90_PITCH_68_YAW_293", -0.40663092252764576617, -1.58396770182603141564,
       -0.57069923113341980425},
      {"ROTATION_PITCH_315", 0, 1, s2},
      {"ROTATION_ROLL_90_PITCH_315", 0, -1, s2},
      {"ROTATION_PITCH_7", 1.11441549504646952862, 1, 0.87067680823617454866},
  };
  for (const Image& im : images) {
    INFO(im.name);
    const Eigen::Vector3d v = rotation_matrix(find(Autopilot::ArduPilot, im.name)) *
                              Eigen::Vector3d::Ones();
    CHECK((v - Eigen::Vector3d(im.x, im.y, im.z)).cwiseAbs().maxCoeff() < 1e-12);
  }
  // PX4's table rounds value 38 to whole degrees: 0.8 deg away from ArduPilot's.
  const double d38 = rotation_distance_deg<double>(
      rotation_matrix(find(Autopilot::ArduPilot, "ROTATION_ROLL_90_PITCH_68_YAW_293")),
      rotation_matrix(find(Autopilot::PX4, "ROTATION_ROLL_90_PITCH_68_YAW_293")));
  CHECK(d38 > 0.3);
  CHECK(d38 < 1.5);
}

TEST_CASE("nearest standard rotation: a mount 2 degrees off, and non-finite input",
          "[rotations]") {
  const Eigen::Matrix3d roll180 = rotation_matrix(find(Autopilot::PX4, "ROTATION_ROLL_180"));
  const Eigen::Matrix3d r = roll180 * about(Eigen::Vector3d(0.3, -0.5, 0.8), 2.0);
  for (Autopilot a : {Autopilot::ArduPilot, Autopilot::PX4}) {
    const NearestRotation near = nearest_standard_rotation(a, r);
    REQUIRE(near.best != nullptr);
    REQUIRE(near.runner_up != nullptr);
    CHECK(std::string(near.best->name) == "ROTATION_ROLL_180");
    CHECK(near.best->value == 8);
    CHECK(near.best_deg == Approx(2.0).margin(1e-9));
    CHECK(near.runner_up_deg >= 43.0 - 1e-9);  // the list is 45 degrees apart about here
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Eigen::Matrix3d bad = Eigen::Matrix3d::Identity();
  bad(1, 2) = nan;
  CHECK(nearest_standard_rotation(Autopilot::ArduPilot, bad).best == nullptr);
}
