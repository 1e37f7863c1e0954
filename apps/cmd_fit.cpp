// magcal fit [--dim 2|3] [--field R | --location LAT,LON,ALT_M --date YYYY-MM-DD
//            [--field-model igrf14|wmm2025] [--unit uT|nT|G|mG|T]] [--columns mx,my,mz]
//            [--window T0,T1|auto|all] [--model sphere|axis|full|auto] [--no-refine]
//            [--robust none|huber|cauchy] [--strict] [--output F] [--plot F.svg]
//            [--accel AX,AY,AZ|auto [--gyro GX,GY,GZ|auto] [--time T]] FILE.csv|-
// Without --columns the field columns are found by their common names (csv.hpp), and a unit
// suffix in their names (mx_uT) is the data's unit.
// Fits a calibration model by the two-step estimator (batch QR), refines it by maximum
// likelihood (refine.hpp) unless --no-refine, and prints one JSON object.
#include "commands.hpp"
#include "calibration_file.hpp"
#include "csv.hpp"
#include "plot_svg.hpp"

#ifdef MAGCAL_HAVE_GEOMAG
#include "geomag_cli.hpp"
#endif

#include <magcal/magcal.hpp>
#include <magcal/fit/segments.hpp>
#include <magcal/attitude/tilt.hpp>
#include "magcal_instances.hpp"  // the fits and diagnostics, compiled once (instances/)

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace magcal_cli {
namespace {

struct FitArgs {
  std::string file;
  int dim = 3;
  std::string model = "auto";
  std::optional<double> field;
  std::string columns;
  std::string window;
  std::string output;
  std::string plot;  // --plot FILE.svg
  std::string unit = "nT";
  bool unit_given = false;  // --unit on the command line (else a column name's unit, else nT)
  bool strict = false;
  bool no_refine = false;
  std::string robust = "none";
  double min_coverage = 0.05;
  std::string accel;  // AX,AY,AZ: align the magnetometer to the accelerometer (alignment.hpp)
  std::string gyro;   // GX,GY,GZ (rad/s): carry gravity through the motion, estimate the delay
  std::string time;   // the time column (s) for --gyro; default t or t_s
#ifdef MAGCAL_HAVE_GEOMAG
  FieldOptions where;
#endif
};

/// nT per unit ("nT", "uT", "mG", "G", "T"); 1 for anything else.
double nanotesla_per_unit_or_one(const std::string& unit) {
  if (unit == "uT") return 1000.0;
  if (unit == "mG") return 100.0;
  if (unit == "G") return 1.0e5;
  if (unit == "T") return 1.0e9;
  return 1.0;
}

std::string format_short(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

int usage_error(const std::string& message) {
  std::cerr << "magcal fit: " << message << '\n';
  return kExitUsage;
}

template <int Dim>
nlohmann::json matrix_json(const Eigen::Matrix<double, Dim, Dim>& m) {
  nlohmann::json rows = nlohmann::json::array();
  for (int i = 0; i < Dim; ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (int k = 0; k < Dim; ++k) row.push_back(m(i, k));
    rows.push_back(row);
  }
  return rows;
}

/// What the refinement did, and the uncertainty it found (null where there is none).
template <int Dim, typename Model>
void refinement_json(const magcal::FitResult<double, Dim, Model>& r, nlohmann::json& j) {
  const auto& s = r.refinement;
  j["refined"] = s.refined;
  j["termination"] = magcal::to_string(s.termination);
  j["iterations"] = s.iterations;
  j["loss"] = magcal::to_string(s.loss);
  j["outliers"] = s.outliers;
  j["start_reweightings"] = s.start_reweightings;
  j["starts"] = s.starts;
  j["second_start_kept"] = s.second_start_kept;
  const bool known = r.ok() && r.covariance_known && r.covariance.allFinite();
  if (s.refined && r.ok()) {
    j["cost_initial"] = s.initial_cost;
    j["cost_final"] = s.final_cost;
    j["noise_sigma"] = std::isfinite(s.noise_sigma) ? nlohmann::json(s.noise_sigma) : nlohmann::json(nullptr);
  }
  if (!known) {
    j["hard_iron_sigma"] = nullptr;
    j["correction_sigma"] = nullptr;
    j["covariance"] = nullptr;
    return;
  }
  const auto hs = r.hard_iron_sigma();
  j["hard_iron_sigma"] = std::vector<double>(hs.data(), hs.data() + Dim);
  j["correction_sigma"] = matrix_json<Dim>(r.correction_sigma());
  nlohmann::json cov = nlohmann::json::array();
  for (int i = 0; i < r.covariance.rows(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (int k = 0; k < r.covariance.cols(); ++k) row.push_back(r.covariance(i, k));
    cov.push_back(row);
  }
  j["covariance"] = {{"layout", Dim == 3 ? (Model::kind == magcal::Model::Sphere ? "b_x b_y b_z s"
                                            : Model::kind == magcal::Model::AxisAligned
                                                ? "b_x b_y b_z A_xx A_yy A_zz"
                                                : "b_x b_y b_z A_xx A_yy A_zz A_xy A_xz A_yz")
                                         : (Model::kind == magcal::Model::Sphere ? "b_x b_y s"
                                            : Model::kind == magcal::Model::AxisAligned
                                                ? "b_x b_y A_xx A_yy"
                                                : "b_x b_y A_xx A_yy A_xy")},
                     {"matrix", cov}};
}

template <int Dim, typename Model>
nlohmann::json result_json(const magcal::FitResult<double, Dim, Model>& r) {
  nlohmann::json j;
  j["status"] = magcal::to_string(r.status);
  j["reason"] = r.reason();
  j["reason_code"] = magcal::to_string(r.why().code);
  j["model"] = magcal::to_string(Model::kind);
  j["dim"] = Dim;
  j["samples"] = r.samples;
  if (!r.ok()) {
    for (const char* key : {"hard_iron", "correction", "scale_factors", "field", "residual_rms",
                            "residual_max"})
      j[key] = nullptr;
    j["coverage"] = std::isfinite(r.coverage) ? nlohmann::json(r.coverage) : nlohmann::json(nullptr);
    refinement_json<Dim>(r, j);
    return j;
  }
  const auto& cal = r.calibration;
  j["hard_iron"] = std::vector<double>(cal.hard_iron().data(), cal.hard_iron().data() + Dim);
  j["correction"] = matrix_json<Dim>(cal.correction());
  const auto sf = cal.scale_factors();
  j["scale_factors"] = std::vector<double>(sf.data(), sf.data() + Dim);
  j["field"] = r.field_strength;
  j["residual_rms"] = r.residual_rms;
  j["residual_max"] = r.residual_max;
  j["coverage"] = r.coverage;
  refinement_json<Dim>(r, j);
  return j;
}

const char* axis_letter(int i) { return i == 0 ? "x" : (i == 1 ? "y" : "z"); }

/// The diagnostics of an Ok fit as JSON, warnings with their numbers and, for a unit
/// mismatch, the unit the data are probably in.
template <int Dim>
nlohmann::json diagnostics_json(const magcal::Diagnostics<double, Dim>& d, double field,
                                const std::string& field_source, const std::string& unit) {
  nlohmann::json j;
  j["cells_visited"] = d.cells_visited;
  j["cells_total"] = d.cells_total;
  j["cell_fraction"] = d.cell_fraction;
  j["sides_visited"] = d.sides_visited;
  j["sides_total"] = 2 * Dim;
  j["noise_sigma"] = d.noise_sigma;
  j["radius"] = d.radius;
  if (d.bound_ok) {
    j["hard_iron_sigma_crlb"] = std::vector<double>(d.hard_iron_sigma.data(), d.hard_iron_sigma.data() + Dim);
    j["fisher_condition"] = d.information_condition;  // of the unit-diagonal Fisher information
    j["weakest_direction"] = std::vector<double>(d.weakest_direction.data(), d.weakest_direction.data() + Dim);
    j["weakest_sigma"] = d.weakest_sigma;
    j["advice"] = Dim == 3 ? std::string("rotate about ") + axis_letter(d.rotate_about_axis) +
                                 " to excite " + axis_letter(d.weakest_axis)
                           : std::string("swing the sensor through a wider arc of heading");
  } else {
    j["hard_iron_sigma_crlb"] = nullptr;
  }
  nlohmann::json warnings = nlohmann::json::array();
  for (magcal::Warning w : magcal::kAllWarnings) {
    if (!d.has(w)) continue;
    nlohmann::json x;
    x["code"] = magcal::to_string(w);
    char buf[320];
    switch (w) {
      case magcal::Warning::UnitMismatch: {
        // The data's radius against the field: which unit would make them agree?
        std::snprintf(buf, sizeof buf,
                      "the data's own radius is %.4g against a field of %.6g: a factor of %.3g",
                      d.radius, field, d.unit_ratio);
        std::string text = buf;
        const double per_unit = nanotesla_per_unit_or_one(unit) / d.unit_ratio;
        const char* best = nullptr;
        double best_err = 0.3;  // within a factor of 2
        for (const char* u : {"nT", "uT", "mG", "G", "T"}) {
          const double err = std::abs(std::log10(nanotesla_per_unit_or_one(u) / per_unit));
          if (err < best_err) {
            best = u;
            best_err = err;
          }
        }
        if (best && field_source != "given" && field_source != "estimated") {
          text += std::string("; the data look like ") + best + " (|h| about " + format_short(d.radius) +
                  "): pass --unit " + best;
        } else if (best) {
          text += std::string("; the data look like ") + best +
                  " while the field is in " + unit + ": give the field in the data's unit";
        }
        x["message"] = text;
        x["ratio"] = d.unit_ratio;
        break;
      }
      case magcal::Warning::SidesMissing:
        std::snprintf(buf, sizeof buf, "the field pointed through %d of the %d faces of the cube",
                      d.sides_visited, 2 * Dim);
        x["message"] = buf;
        break;
      case magcal::Warning::LowCoverage:
        std::snprintf(buf, sizeof buf, "the field visited %d of %d equal-area cells (%.0f%%)",
                      d.cells_visited, d.cells_total, 100.0 * d.cell_fraction);
        x["message"] = buf;
        break;
      case magcal::Warning::WeakDirection:
        std::snprintf(buf, sizeof buf,
                      "the hard iron is determined to %.3g (1-sigma, Cramer-Rao) along the "
                      "least-excited direction, %.2g%% of the field",
                      d.weakest_sigma, 100.0 * d.weakest_sigma / field);
        x["message"] = buf;
        break;
      case magcal::Warning::ResidualLarge:
        std::snprintf(buf, sizeof buf, "RMS residual %.3g is %.2g%% of the field", d.residual_rms,
                      100.0 * d.residual_rms / field);
        x["message"] = buf;
        break;
      default:
        x["message"] = std::string("acceptance check failed: ") + magcal::to_string(w);
        break;
    }
    warnings.push_back(x);
  }
  j["warnings"] = warnings;
  return j;
}

template <int Dim, typename Model>
nlohmann::json candidate_json(const magcal::FitResult<double, Dim, Model>& r) {
  nlohmann::json j;
  j["status"] = magcal::to_string(r.status);
  j["reason_code"] = magcal::to_string(r.why().code);
  j["residual_rms"] = r.ok() ? nlohmann::json(r.residual_rms) : nlohmann::json(nullptr);
  j["refined"] = r.refinement.refined;
  j["cost"] = r.ok() && r.refinement.refined ? nlohmann::json(r.refinement.final_cost)
                                             : nlohmann::json(nullptr);
  return j;
}

nlohmann::json test_json(const magcal::ModelTest<double>& t) {
  nlohmann::json j;
  j["computed"] = t.computed;
  j["f_statistic"] = t.computed ? nlohmann::json(t.statistic) : nlohmann::json(nullptr);
  j["critical"] = t.critical;
  j["extra_parameters"] = t.extra_parameters;
  j["level"] = t.level;
  j["variance_ratio"] = t.inflation;
  j["shift"] = t.shift_computed ? nlohmann::json(t.shift) : nlohmann::json(nullptr);
  j["shift_critical"] = t.shift_computed ? nlohmann::json(t.shift_critical) : nlohmann::json(nullptr);
  j["significant"] = t.significant();
  return j;
}

struct FitContext {
  magcal::TwoStepOptions<double> options;
  bool refine = true;
  magcal::RefineOptions<double> refinement;
  std::string field_source;
  std::string unit;
};

template <int Dim, typename Model>
nlohmann::json fit_model(const Eigen::Ref<const Eigen::Matrix<double, Dim, Eigen::Dynamic>>& h,
                         const FitContext& c, bool& ok) {
  magcal::AutoOptions<double> opt;
  opt.fit = c.options;
  opt.refine = c.refine;
  opt.refinement = c.refinement;
  const auto r = magcal::model_fit<Model, double, Dim>(h, opt);
  ok = r.ok();
  nlohmann::json j = result_json<Dim>(r);
  if (r.ok())
    j["diagnostics"] = diagnostics_json<Dim>(magcal::diagnose<Model>(r, h), r.field_strength,
                                             c.field_source, c.unit);
  return j;
}

template <int Dim>
nlohmann::json fit_auto(const Eigen::Ref<const Eigen::Matrix<double, Dim, Eigen::Dynamic>>& h,
                        const FitContext& c, bool& ok) {
  magcal::AutoOptions<double> opt;
  opt.fit = c.options;
  opt.refine = c.refine;
  opt.refinement = c.refinement;
  const auto r = magcal::auto_fit<double, Dim>(h, opt);
  ok = r.ok();
  nlohmann::json j = r.visit([](const auto& x) { return result_json<Dim>(x); });
  const bool refined = r.axis.refinement.refined && r.full.refinement.refined;
  j["model_choice"] = {
      {"criterion", refined ? "F tests on the refined (maximum-likelihood) costs: soft iron at 1% / sqrt(hard-iron variance ratio) with the shift test, scale factors at 5%"
                            : "F tests on the geometric residuals: soft iron at 1%, scale factors at 5%"},
      {"candidates",
       {{"sphere", candidate_json<Dim>(r.sphere)},
        {"axis", candidate_json<Dim>(r.axis)},
        {"full", candidate_json<Dim>(r.full)}}},
      {"axis_vs_sphere", test_json(r.axis_vs_sphere)},
      {"full_vs_axis", test_json(r.full_vs_axis)},
      {"full_vs_sphere", test_json(r.full_vs_sphere)}};
  if (r.ok())
    j["diagnostics"] = diagnostics_json<Dim>(r.diagnostics,
                                             r.visit([](const auto& x) { return x.field_strength; }),
                                             c.field_source, c.unit);
  return j;
}

/// The models `--model` names, one row each.
template <int Dim>
nlohmann::json fit_samples(const std::vector<double>& values, const std::string& model,
                           const FitContext& c, bool& ok) {
  const Eigen::Index n = static_cast<Eigen::Index>(values.size() / Dim);
  const Eigen::Map<const Eigen::Matrix<double, Dim, Eigen::Dynamic>> h(values.data(), Dim, n);
  if (model == "sphere") return fit_model<Dim, magcal::model::Sphere>(h, c, ok);
  if (model == "axis") return fit_model<Dim, magcal::model::Axis>(h, c, ok);
  if (model == "full") return fit_model<Dim, magcal::model::Full>(h, c, ok);
  return fit_auto<Dim>(h, c, ok);
}

/// magcal fit --accel [--gyro --time]: the rotation of the calibrated magnetometer into the
/// accelerometer's frame (alignment.hpp), added to `j` as "alignment"; when Ok the correction
/// becomes W' = R W (model "aligned"), which magcal apply uses unchanged. Returns an empty string
/// or a usage error.
std::string add_alignment(const FitArgs& a, const LoadedSamples& loaded,
                          const std::vector<double>& values, std::optional<double> expected_dip_deg,
                          nlohmann::json& j) {
  Eigen::Matrix3Xd acc, gyr(3, 0);
  std::string error;
  if (!inertial_matrix(loaded, a.accel, false, acc, error)) return error;
  Eigen::VectorXd time;
  if (!a.gyro.empty()) {
    if (!inertial_matrix(loaded, a.gyro, true, gyr, error)) return error;
    // A gyroscope's range ends near 2000 deg/s = 35 rad/s: more is deg/s read as rad/s.
    double peak = 0;
    for (Eigen::Index k = 0; k < gyr.cols(); ++k)
      if (gyr.col(k).allFinite()) peak = std::max(peak, gyr.col(k).norm());
    if (peak > 35.0)
      return "--gyro: the rates reach " + format_short(peak) +
             ", more than a gyroscope's 35 rad/s (2000 deg/s): rad/s expected (deg/s? divide by 57.3)";
    const auto tcol = a.time.empty() ? time_column(loaded.table) : column_index(loaded.table, a.time);
    if (!tcol) return "--gyro needs a time column (seconds): --time NAME, or a column t or t_s";
    const std::string& tname = loaded.table.header[*tcol];
    const std::size_t bad = read_times(loaded.table, *tcol, loaded.rows, time);
    if (bad < loaded.rows.size()) {
      const auto k = static_cast<Eigen::Index>(bad);
      const auto line = loaded.table.line_numbers[loaded.rows[bad]];
      if (!std::isfinite(time(k)))
        return "--time: line " + std::to_string(line) + ": the time is not a finite number";
      return "--time: line " + std::to_string(line) + ": the time column '" + tname +
             "' does not increase (" + format_short(time(k - 1)) + " then " + format_short(time(k)) + ")";
    }
  }
  const Eigen::Map<const Eigen::Matrix3Xd> mag(values.data(), 3,
                                               static_cast<Eigen::Index>(values.size() / 3));
  Eigen::Vector3d b;
  Eigen::Matrix3d w;
  for (int r = 0; r < 3; ++r) {
    b(r) = j["hard_iron"][static_cast<std::size_t>(r)].get<double>();
    for (int c = 0; c < 3; ++c)
      w(r, c) = j["correction"][static_cast<std::size_t>(r)][static_cast<std::size_t>(c)].get<double>();
  }
  const magcal::Calibration3d cal(b, w, magcal::Model::Full);
  magcal::AlignmentOptions<double> o;
  o.estimate_delay = gyr.cols() > 0;
  if (expected_dip_deg) o.expected_dip_rad = magcal::deg_to_rad(*expected_dip_deg);
  // With a gyroscope, gravity at every sample from the forward-backward complementary smoother
  // (tilt.hpp), run over every row of the log (the IMU does not see what the window leaves out:
  // the rests before and after give the gyro's bias), then the window's rows; over the window's
  // rows alone when the whole log's inertial columns or time cannot be read. Without a
  // gyroscope, the quasi-static samples alone.
  magcal::AlignmentResult<double> r;
  nlohmann::json tilt;
  if (gyr.cols() > 0) {
    Eigen::Matrix3Xd up(3, mag.cols());
    const std::size_t rows_all = loaded.table.rows.size();
    std::vector<std::size_t> every(rows_all);
    for (std::size_t k = 0; k < rows_all; ++k) every[k] = k;
    Eigen::Matrix3Xd acc_all, gyr_all;
    Eigen::VectorXd time_all;
    std::string ignored;
    const auto tcol = a.time.empty() ? time_column(loaded.table) : column_index(loaded.table, a.time);
    bool whole = rows_all > loaded.rows.size() &&
                 inertial_matrix(loaded, a.accel, false, acc_all, ignored, &every) &&
                 inertial_matrix(loaded, a.gyro, true, gyr_all, ignored, &every) &&
                 read_times(loaded.table, *tcol, every, time_all) == rows_all;
    magcal::TiltResult<double> s;
    if (whole) {
      Eigen::Matrix3Xd up_all(3, static_cast<Eigen::Index>(rows_all));
      s = magcal::smooth_gravity<double>(acc_all, gyr_all, time_all, magcal::TiltOptions<double>{}, up_all);
      whole = s.ok();
      if (whole)
        for (std::size_t k = 0; k < loaded.rows.size(); ++k)
          up.col(static_cast<Eigen::Index>(k)) = up_all.col(static_cast<Eigen::Index>(loaded.rows[k]));
    }
    if (!whole) s = magcal::smooth_gravity<double>(acc, gyr, time, magcal::TiltOptions<double>{}, up);
    tilt["over"] = whole ? "log" : "rows fitted";
    tilt["status"] = magcal::to_string(s.status);
    tilt["reason"] = s.reason;
    tilt["rest_found"] = s.rest_found;
    tilt["gyro_bias_radps"] = {s.gyro_bias(0), s.gyro_bias(1), s.gyro_bias(2)};
    r = magcal::align<double>(cal, mag, up, o, time);  // a failed smoother leaves zero columns
  } else {
    r = magcal::align_with_imu<double>(cal, mag, acc, gyr, time, o);
  }
  nlohmann::json x;
  x["status"] = magcal::to_string(r.status);
  x["code"] = magcal::to_string(r.code);
  x["reason"] = r.reason();
  x["gravity_source"] = gyr.cols() > 0 ? "gyro-smoothed" : "quasi-static";
  if (gyr.cols() > 0) x["tilt"] = tilt;
  x["samples"] = r.samples;
  x["iterations"] = r.iterations;
  const Eigen::Vector3d rv = r.rotation_vector, sg = r.rotation_sigma_rad();
  x["rotation_matrix"] = matrix_json<3>(r.rotation);
  x["rotation_vector_deg"] = {magcal::rad_to_deg(rv(0)), magcal::rad_to_deg(rv(1)),
                              magcal::rad_to_deg(rv(2))};
  x["angle_deg"] = magcal::rad_to_deg(r.angle_rad());
  x["dip_deg"] = magcal::rad_to_deg(r.dip_rad);
  x["delay_ms"] = 1e3 * r.delay_s;
  if (r.covariance_known) {
    x["sigma_deg"] = {magcal::rad_to_deg(sg(0)), magcal::rad_to_deg(sg(1)), magcal::rad_to_deg(sg(2))};
    x["dip_sigma_deg"] = magcal::rad_to_deg(r.dip_sigma_rad());
    x["delay_sigma_ms"] = o.estimate_delay ? nlohmann::json(1e3 * r.delay_sigma_s()) : nlohmann::json();
  } else {
    x["sigma_deg"] = nullptr;
    x["dip_sigma_deg"] = nullptr;
    x["delay_sigma_ms"] = nullptr;
  }
  x["expected_dip_deg"] = expected_dip_deg ? nlohmann::json(*expected_dip_deg) : nlohmann::json();
  x["excitation"] = r.excitation;
  x["newton_step_sigma"] = r.newton_step_sigma;
  if (r.ok()) {
    // apply() then gives the field in the accelerometer's (body) frame.
    x["correction_unaligned"] = j["correction"];
    j["correction"] = matrix_json<3>(r.calibration.correction());
    j["model"] = magcal::to_string(magcal::Model::Aligned);
  } else {
    std::cerr << "magcal fit: warning: no alignment (" << r.reason()
              << "); the calibration is the magnetometer's own\n";
  }
  j["alignment"] = x;
  return {};
}

/// `--window auto` (the default when the log has a time column): the calibration window that
/// segments.hpp finds, the rows outside it dropped from `loaded`. Fills `window` (the JSON
/// object: source auto, t0, t1, samples, segments). A time column that does not increase is an
/// error for an explicit `--window auto` and a warning otherwise (then all rows are used, as
/// when no segment's fit is Ok).
std::string auto_window(const FitArgs& a, int dim, LoadedSamples& loaded, nlohmann::json& window) {
  const bool asked = a.window == "auto";
  const auto tcol = a.time.empty() ? time_column(loaded.table) : column_index(loaded.table, a.time);
  window = {{"source", "all"}};
  if (!a.time.empty() && !tcol) return "--time: no column named '" + a.time + "' in the header";
  if (!tcol) {
    if (asked) return "--window auto needs a time column (seconds): t, t_s, or --time NAME";
    return {};
  }
  const std::size_t n = loaded.rows.size();
  Eigen::VectorXd time;
  read_times(loaded.table, *tcol, loaded.rows, time);  // segments.hpp says what is wrong with them
  const auto fallback = [&](const std::string& why) -> std::string {
    if (asked && why.find("increase") != std::string::npos) return "--window auto: " + why;
    std::cerr << "magcal fit: warning: --window auto: " << why << "; all rows used\n";
    window["auto_reason"] = why;
    return {};
  };
  if (n < 2) return fallback("fewer than 2 rows");
  magcal::SegmentResult w;
  magcal::TwoStepOptions<double> fit_options;  // the segments' fits accept what the fit will
  fit_options.min_coverage = a.min_coverage;
  if (dim == 3)
    w = magcal::calibration_window<double, 3>(
        Eigen::Map<const Eigen::Matrix3Xd>(loaded.values.data(), 3, static_cast<Eigen::Index>(n)), time, {},
        fit_options);
  else
    w = magcal::calibration_window<double, 2>(
        Eigen::Map<const Eigen::Matrix2Xd>(loaded.values.data(), 2, static_cast<Eigen::Index>(n)), time, {},
        fit_options);
  if (!w.ok())
    return fallback(std::string(w.reason) + (w.status == magcal::Status::Degenerate &&
                                                     std::string(w.reason).find("increase") != std::string::npos
                                                 ? " (column '" + loaded.table.header[*tcol] + "')"
                                                 : std::string()));
  nlohmann::json segments = nlohmann::json::array();
  for (const auto& s : w.segments)
    segments.push_back({{"t0", s.t0}, {"t1", s.t1}, {"samples", s.end - s.begin},
                        {"turn_deg", s.turn_deg}, {"fit_ok", s.fit_ok}, {"chosen", s.chosen}});
  window = {{"source", "auto"}, {"t0", w.t0}, {"t1", w.t1}, {"samples", w.end - w.begin},
            {"segments", segments}};
  if (w.end - w.begin < static_cast<std::int64_t>(n))
    std::cerr << "magcal fit: --window auto: fitting the " << (w.end - w.begin) << " of " << n
              << " rows with t in [" << format_short(w.t0) << ", " << format_short(w.t1)
              << "] s (one distortion, the most motion; --window all for every row)\n";
  const auto b = static_cast<std::size_t>(w.begin), e = static_cast<std::size_t>(w.end);
  const auto d = static_cast<std::size_t>(dim);
  loaded.rows = std::vector<std::size_t>(loaded.rows.begin() + static_cast<std::ptrdiff_t>(b),
                                         loaded.rows.begin() + static_cast<std::ptrdiff_t>(e));
  loaded.values = std::vector<double>(loaded.values.begin() + static_cast<std::ptrdiff_t>(b * d),
                                      loaded.values.begin() + static_cast<std::ptrdiff_t>(e * d));
  return {};
}

int run_fit(const FitArgs& a) {
  if (a.field && !(std::isfinite(*a.field) && *a.field > 0))
    return usage_error("--field must be a positive, finite field strength (got " +
                       std::to_string(*a.field) + ")");
  if (!(a.min_coverage >= 0 && a.min_coverage < 1))
    return usage_error("--min-coverage must lie in [0, 1)");
  if (!a.gyro.empty() && a.accel.empty()) return usage_error("--gyro needs --accel");
  if (!a.accel.empty() && a.dim != 3) return usage_error("--accel needs a 3-axis fit (--dim 3)");
  if (!a.plot.empty() && !(a.plot.size() > 4 && a.plot.compare(a.plot.size() - 4, 4, ".svg") == 0))
    return usage_error("--plot writes SVG: name a FILE.svg (a PNG: python -m pymagcal fit --plot FILE.png)");

  // The field columns: named by --columns, else found by their common names (csv.hpp).
  std::vector<std::string> names;
  if (!a.columns.empty()) names = split_list(a.columns);
  if (!a.columns.empty() && static_cast<int>(names.size()) != a.dim)
    return usage_error("--columns must name " + std::to_string(a.dim) + " columns for --dim " +
                       std::to_string(a.dim));
  std::optional<double> t0, t1;
  if (!a.window.empty() && a.window != "auto" && a.window != "all") {
    const auto parts = split_list(a.window);
    double v0 = 0, v1 = 0;
    if (parts.size() != 2 || !parse_number(parts[0], v0) || !parse_number(parts[1], v1) ||
        !std::isfinite(v0) || !std::isfinite(v1) || v1 < v0)
      return usage_error("--window must be T0,T1 with finite T0 <= T1 (got '" + a.window + "')");
    t0 = v0;
    t1 = v1;
  }

  SampleSelection selection;
  selection.columns = names;
  selection.find_dim = a.dim;
  selection.t0 = t0;
  selection.t1 = t1;
  selection.strict = a.strict;
  LoadedSamples loaded;
  std::string error;
  if (!load_samples(a.file, selection, loaded, error)) return usage_error(error);
  names = loaded.names;
  nlohmann::json window = {{"source", "all"}};
  if (t0) {
    window = {{"source", "given"}, {"t0", *t0}, {"t1", *t1}, {"samples", loaded.rows.size()}};
  } else if (a.window != "all") {
    const std::string why = auto_window(a, a.dim, loaded, window);
    if (!why.empty()) return usage_error(why);
  }
  // The unit a column name carries (mx_uT) is the data's unit unless --unit says otherwise.
  std::string unit = a.unit;
  if (!loaded.unit.empty()) {
    if (a.unit_given && a.unit != loaded.unit)
      return usage_error("--unit " + a.unit + " but the columns' names say " + loaded.unit + " (" +
                         names[0] + ")");
    unit = loaded.unit;
  }
  const std::vector<double>& values = loaded.values;
  const std::int64_t skipped = loaded.skipped;
  if (skipped > 0)
    std::cerr << "magcal fit: warning: skipped " << skipped
              << " row(s) with NaN or Inf in the field columns (first at line "
              << loaded.first_skipped_line << ")\n";

  // The reference field strength: given, from a model at a place and date, or estimated.
  std::optional<double> field = a.field;
  nlohmann::json field_source = a.field ? "given" : "estimated";
  nlohmann::json model_field;
#ifdef MAGCAL_HAVE_GEOMAG
  if (!a.where.location.empty()) {
    if (a.field) return usage_error("--field and --location exclude each other");
    const auto resolved = resolve_field(a.where);
    if (!resolved) return usage_error(resolved.message());
    const auto strength = reference_strength(resolved.value(), a.dim, unit);
    if (!strength) return usage_error("unknown --unit '" + unit + "' (uT, nT, G, mG or T)");
    if (!(*strength > 0))
      return usage_error("the model's reference strength at that place is zero");
    field = *strength;
    field_source = magcal::to_string(resolved->model);
    model_field = field_to_json(resolved.value());
  }
#endif

  bool ok = false;
  FitContext context;
  context.options.field_strength = field;
  context.options.min_coverage = a.min_coverage;
  context.refine = !a.no_refine;
  context.refinement.loss = a.robust == "huber"    ? magcal::Loss::Huber
                            : a.robust == "cauchy" ? magcal::Loss::Cauchy
                                                   : magcal::Loss::None;
  context.field_source = field_source.get<std::string>();
  context.unit = unit;
  nlohmann::json j = a.dim == 3 ? fit_samples<3>(values, a.model, context, ok)
                                : fit_samples<2>(values, a.model, context, ok);
  if (t0 && loaded.in_window == 0) {
    j["status"] = magcal::to_string(magcal::Status::TooFewSamples);
    j["reason"] = "the window [" + std::to_string(*t0) + ", " + std::to_string(*t1) +
                  "] selects no rows";
    j["reason_code"] = "empty_window";
  }
  if (!a.accel.empty() && ok) {
    std::optional<double> expected_dip;
    if (!model_field.is_null()) expected_dip = model_field["inclination"].get<double>();
    const std::string why = add_alignment(a, loaded, values, expected_dip, j);
    if (!why.empty()) return usage_error(why);
  }
  j["field_source"] = field_source;
  if (!model_field.is_null()) j["reference_field"] = model_field;
  j["unit"] = unit;
  j["columns"] = names;
  j["window"] = window;
  j["skipped_rows"] = skipped;
  j["rows"] = static_cast<std::int64_t>(loaded.table.rows.size());

  if (!a.plot.empty()) {
    PlotInput p;
    p.dim = a.dim;
    p.values = &loaded.values;
    p.calibrated = ok;
    if (ok) {
      for (int r = 0; r < a.dim; ++r) {
        p.hard_iron(r) = j["hard_iron"][std::size_t(r)].get<double>();
        for (int c = 0; c < a.dim; ++c) p.correction(r, c) = j["correction"][std::size_t(r)][std::size_t(c)].get<double>();
      }
      p.field = j["field"].get<double>();
    }
    p.unit = unit;
    p.title = (a.file == "-" ? std::string("<stdin>") : a.file) + ": model " +
              (j.contains("model") && j["model"].is_string() ? j["model"].get<std::string>() : std::string("-")) +
              ", " + std::to_string(loaded.values.size() / std::size_t(a.dim)) + " readings, status " +
              j["status"].get<std::string>();
    std::string why;
    if (!write_plot_svg(a.plot, p, why)) return usage_error(why);
  }
  const std::string text = j.dump(2) + "\n";
  if (!a.output.empty()) {
    std::ofstream out(a.output, std::ios::binary);
    if (!(out << text)) return usage_error("cannot write '" + a.output + "'");
  }
  std::cout << text;
  return ok ? kExitOk : kExitCannotCalibrate;
}

}  // namespace

CLI::App* add_fit_command(CLI::App& app, int* exit_code) {
  auto args = std::make_shared<FitArgs>();
  CLI::App* cmd = app.add_subcommand("fit", "Fit a calibration to a CSV log of magnetometer readings");
  cmd->add_option("FILE", args->file, "CSV file with a header line ('-': standard input)")->required();
  cmd->add_option("--dim", args->dim, "2 (level two-axis pair) or 3 (triad); default 3")
      ->check(CLI::IsMember({2, 3}));
  cmd->add_option("--model", args->model,
                  "calibration model: sphere (offset and one scale), axis (offset and a scale "
                  "factor per axis), full (offset and symmetric soft iron), auto (the default: "
                  "the richest that fits significantly better)")
      ->check(CLI::IsMember({"sphere", "axis", "full", "auto"}));
  auto* field = cmd->add_option("--field", args->field,
                                "reference field strength in the data's unit (3-D: total "
                                "intensity, 2-D: horizontal); default: estimated with det(W) = 1");
  cmd->add_option("--columns", args->columns,
                  "field columns, e.g. mx,my,mz (default: found by their common names, mx, mag_x, "
                  "MagX, mx_uT, ..., the unit taken from a suffix)");
  cmd->add_option("--window", args->window,
                  "T0,T1: use rows whose t (or t_s) lies in [T0, T1]; auto (the default when the "
                  "log has a time column): the stretch of one distortion with the most motion, "
                  "cut where the field magnitude's level or spread jumps (segments.hpp; the "
                  "JSON lists the segments); all: every row");
  cmd->add_option("--output", args->output, "also write the JSON result to this file");
  cmd->add_option("--plot", args->plot,
                  "FILE.svg: draw the locus before and after and the cells of the sphere the "
                  "calibrated directions visit (the picture to check before trusting a fit)");
  cmd->add_flag("--no-refine", args->no_refine,
                "report the plain two-step fit, without the maximum-likelihood refinement (and "
                "so without sigmas)");
  cmd->add_option("--robust", args->robust,
                  "loss of the refinement: none (the default, least squares), huber or cauchy "
                  "(logs with spikes; also protects the two-step start)")
      ->check(CLI::IsMember({"none", "huber", "cauchy"}));
  cmd->add_flag("--strict", args->strict, "refuse rows with NaN or Inf instead of skipping them");
  cmd->add_option("--accel", args->accel,
                  "AX,AY,AZ: accelerometer columns (or auto: found by their common names, ax, "
                  "acc_x, AccX, ax_mps2, ...); also fit the rotation of the calibrated "
                  "magnetometer into the accelerometer's frame (the correction becomes R W, model "
                  "aligned; with --location the place's dip guards it)");
  cmd->add_option("--gyro", args->gyro,
                  "GX,GY,GZ: gyroscope columns (rad/s; or auto: gx, gyro_x, GyroX, gx_radps, "
                  "gx_dps, ..., a deg/s suffix converted) with --accel: gravity at every sample "
                  "from the tilt smoother (tilt.hpp), and the magnetometer's delay estimated");
  cmd->add_option("--time", args->time,
                  "time column in seconds for --window auto and --gyro (default t or t_s)");
  cmd->add_option("--min-coverage", args->min_coverage,
                  "smallest accepted spread ratio of the samples (default 0.05)");
  auto* unit = cmd->add_option("--unit", args->unit,
                               "unit of the data for --location: uT, nT, G, mG, T (default: the "
                               "columns' suffix, else nT)")
                   ->check(CLI::IsMember({"uT", "nT", "G", "mG", "T"}));
#ifdef MAGCAL_HAVE_GEOMAG
  add_field_options(*cmd, args->where);
  field->excludes(cmd->get_option("--location"));
#else
  (void)field;
#endif
  cmd->callback([args, exit_code, unit]() {
    args->unit_given = unit->count() > 0;
    *exit_code = run_fit(*args);
  });
  return cmd;
}

}  // namespace magcal_cli
