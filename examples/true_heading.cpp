// magcal example: tilt-compensated true heading from a position and a date.
//
//   example_true_heading [LAT LON HEIGHT_M YYYY-MM-DD]   (default: Berlin, 2026-12-14)
//
// The reference field comes from IGRF-14 (magcal::geomag, GeographicLib): its total intensity
// is the radius the calibration fits the readings to, and its declination turns the magnetic
// heading into a true one. Simulated sensor: soft iron and hard iron, turned about to calibrate,
// then read on a tilted vehicle at a known true heading of 123.4 degrees. The roll and pitch come
// from the accelerometer (at rest). Exit 1 if the true heading is more than 1 degree off.
#include <magcal/geomag/geomag.hpp>
#include <magcal/magcal.hpp>
#include <magcal/baseline/simulation.hpp>

#include <Eigen/Geometry>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>

int main(int argc, char** argv) {
  const double lat = argc > 4 ? std::atof(argv[1]) : 52.52, lon = argc > 4 ? std::atof(argv[2]) : 13.40,
               height = argc > 4 ? std::atof(argv[3]) : 40.0;
  const auto date = magcal::parse_date(argc > 4 ? argv[4] : "2026-12-14");
  if (!date) {
    std::fprintf(stderr, "%s\n", date.message().c_str());
    return 2;
  }
  const auto model = magcal::MagneticReference::load(magcal::FieldModel::Igrf14);
  if (!model) {
    std::fprintf(stderr, "%s\n", model.message().c_str());
    return 2;
  }
  const auto ref = model->field(lat, lon, height, *date);
  if (!ref) {  // a latitude, height or date outside the model's range says so here
    std::fprintf(stderr, "%s\n", ref.message().c_str());
    return 2;
  }
  std::printf("IGRF-14 at %.2f, %.2f, %.0f m: F %.1f nT, declination %.2f deg, dip %.2f deg\n", lat,
              lon, height, ref->total, ref->declination, ref->inclination);
  const Eigen::Vector3d b_ned(ref->north / 1000.0, ref->east / 1000.0, ref->down / 1000.0);  // uT

  // Calibrate: 1,500 readings over the whole sphere, fitted to the model's total intensity.
  std::mt19937_64 rng(5);
  const auto truth = magcal::sim::random_soft_iron_truth<3>(25.0, 0.06, 0.9, 1.1, rng);
  const auto h = magcal::sim::readings<double, 3>(truth, b_ned.norm(), 0.1,
                                                  magcal::sim::cap_directions(1500, 180.0, rng), rng);
  magcal::TwoStepOptions<double> fit_options;
  fit_options.field_strength = b_ned.norm();
  const auto fit = magcal::refined_fit<magcal::model::Full>(h, fit_options);
  std::printf("calibration: %s\n", fit.reason());
  if (!fit.ok()) return 3;

  // One reading on a vehicle at true heading 123.4 deg, pitch 8 deg, roll -15 deg, at rest.
  const double psi = magcal::deg_to_rad(123.4), theta = magcal::deg_to_rad(8.0),
               phi = magcal::deg_to_rad(-15.0);
  const Eigen::Matrix3d c_nb = (Eigen::AngleAxisd(psi, Eigen::Vector3d::UnitZ()) *
                                Eigen::AngleAxisd(theta, Eigen::Vector3d::UnitY()) *
                                Eigen::AngleAxisd(phi, Eigen::Vector3d::UnitX()))
                                   .toRotationMatrix();
  // Body axes are NED-like (x forward, y right, z down); IGRF's frame is geodetic NED, and the
  // true heading is measured from geodetic north: b_body = C_nb' b_ned.
  const Eigen::Vector3d raw = truth.distortion() * (c_nb.transpose() * b_ned) + truth.hard_iron();
  const Eigen::Vector3d specific_force = c_nb.transpose() * Eigen::Vector3d(0, 0, -9.81);
  const Eigen::Vector3d calibrated = fit.calibration.apply(raw);
  const auto magnetic = magcal::tilt_compensated_heading_deg<double>(calibrated, specific_force);
  const auto truehead = magcal::true_heading_deg(magnetic, ref->declination);
  if (!truehead.ok()) {
    std::fprintf(stderr, "no heading: %s\n", magcal::to_string(truehead.status));
    return 3;
  }
  const auto uncalibrated = magcal::true_heading_deg(
      magcal::tilt_compensated_heading_deg<double>(raw, specific_force), ref->declination);
  const double err = std::remainder(truehead.heading_deg - 123.4, 360.0);
  std::printf("magnetic heading %.2f deg, true heading %.2f deg (truth 123.40; error %+.3f deg; "
              "uncalibrated %.2f deg)\n",
              magnetic.heading_deg, truehead.heading_deg, err, uncalibrated.heading_deg);
  return std::abs(err) < 1.0 ? 0 : 1;
}
