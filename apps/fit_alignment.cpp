// magcal fit --accel [--gyro --time]: the alignment step (fit_alignment.hpp).
#include "fit_alignment.hpp"
#include "calibration_file.hpp"
#include "fit_json.hpp"

#include <magcal/magcal.hpp>
#include <magcal/attitude/joint.hpp>
#include <magcal/attitude/tilt.hpp>
#include "magcal_instances.hpp"  // the fits and diagnostics, compiled once (instances/)

#include <algorithm>
#include <array>
#include <type_traits>
#include <variant>
#include <cmath>
#include <iostream>

namespace magcal_cli {
namespace {

/// --gyro: the rates (rad/s) and the times (s) of the fitted rows. False with a usage error in
/// `error` when they cannot be read, the rates look like deg/s, or the time does not increase.
bool read_gyro(const ImuColumns& imu, const LoadedSamples& loaded, Eigen::Matrix3Xd& gyr,
               Eigen::VectorXd& time, std::string& error) {
  if (!inertial_matrix(loaded, imu.gyro, true, gyr, error)) return false;
  // A gyroscope's range ends near 2000 deg/s = 35 rad/s: more is deg/s read as rad/s.
  double peak = 0;
  for (Eigen::Index k = 0; k < gyr.cols(); ++k)
    if (gyr.col(k).allFinite()) peak = std::max(peak, gyr.col(k).norm());
  if (peak > 35.0) {
    error = "--gyro: the rates reach " + format_short(peak) +
            ", more than a gyroscope's 35 rad/s (2000 deg/s): rad/s expected (deg/s? divide by 57.3)";
    return false;
  }
  const auto tcol = imu.time.empty() ? time_column(loaded.table) : column_index(loaded.table, imu.time);
  if (!tcol) {
    error = "--gyro needs a time column (seconds): --time NAME, or a column t or t_s";
    return false;
  }
  const std::string& tname = loaded.table.header[*tcol];
  const std::size_t bad = read_times(loaded.table, *tcol, loaded.rows, time);
  if (bad < loaded.rows.size()) {
    const auto k = static_cast<Eigen::Index>(bad);
    const auto line = loaded.table.line_number(loaded.rows[bad]);
    if (!std::isfinite(time(k)))
      error = "--time: line " + std::to_string(line) + ": the time is not a finite number";
    else
      error = "--time: line " + std::to_string(line) + ": the time column '" + tname +
              "' does not increase (" + format_short(time(k - 1)) + " then " + format_short(time(k)) + ")";
    return false;
  }
  return true;
}

/// The fit's calibration as its JSON holds it (hard_iron, correction), as the full model.
magcal::Calibration3d calibration_of(const nlohmann::json& j) {
  Eigen::Vector3d b;
  Eigen::Matrix3d w;
  for (int r = 0; r < 3; ++r) {
    b(r) = j["hard_iron"][static_cast<std::size_t>(r)].get<double>();
    for (int c = 0; c < 3; ++c)
      w(r, c) = j["correction"][static_cast<std::size_t>(r)][static_cast<std::size_t>(c)].get<double>();
  }
  return magcal::Calibration3d(b, w, magcal::Model::Full);
}

/// With a gyroscope, gravity at every fitted sample (`up`, one column per fitted row) from the
/// forward-backward complementary smoother (tilt.hpp), run over every row of the log (the IMU
/// does not see what the window leaves out: the rests before and after give the gyro's bias),
/// then the window's rows taken; over the window's rows alone (`acc`, `gyr`, `time`) when the
/// whole log's inertial columns or time cannot be read or its smoother fails. Returns the
/// "tilt" JSON: which rows, the smoother's status, its rest and gyro bias.
nlohmann::json smoothed_gravity(const ImuColumns& imu, const LoadedSamples& loaded,
                                const Eigen::Matrix3Xd& acc, const Eigen::Matrix3Xd& gyr,
                                const Eigen::VectorXd& time, Eigen::Matrix3Xd& up) {
  nlohmann::json tilt;
  const std::size_t rows_all = loaded.table.row_count();
  std::vector<std::size_t> every(rows_all);
  for (std::size_t k = 0; k < rows_all; ++k) every[k] = k;
  Eigen::Matrix3Xd acc_all, gyr_all;
  Eigen::VectorXd time_all;
  std::string ignored;
  const auto tcol = imu.time.empty() ? time_column(loaded.table) : column_index(loaded.table, imu.time);
  bool whole = rows_all > loaded.rows.size() &&
               inertial_matrix(loaded, imu.accel, false, acc_all, ignored, &every) &&
               inertial_matrix(loaded, imu.gyro, true, gyr_all, ignored, &every) &&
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
  return tilt;
}

/// The "alignment" JSON of a result: status, rotation, dip, delay and their sigmas (null where
/// the covariance is unknown), the excitation.
nlohmann::json alignment_json(const magcal::AlignmentResult<double>& r,
                              const magcal::AlignmentOptions<double>& o,
                              std::optional<double> expected_dip_deg) {
  nlohmann::json x;
  x["status"] = magcal::to_string(r.status);
  x["code"] = magcal::to_string(r.why().code);
  x["reason"] = r.reason();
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
  return x;
}

/// The JSON of a joint refinement that was not run: why (the request check's code and text).
nlohmann::json joint_not_run(const char* code, const std::string& reason) {
  return {{"run", false}, {"taken", false}, {"code", code}, {"reason", reason}};
}

/// A vector of angles (rad) in degrees.
nlohmann::json degrees(const Eigen::Vector3d& v) {
  return {magcal::rad_to_deg(v(0)), magcal::rad_to_deg(v(1)), magcal::rad_to_deg(v(2))};
}

/// The "joint" JSON of a joint refinement that ran: taken or not and why, the solver, the
/// guards' statistics against their limits, and the estimate it carries (the joint one when
/// taken, else the sequential alignment's), with its sigmas (null where unknown).
nlohmann::json joint_json(const magcal::JointResult<double>& r, const magcal::JointOptions<double>& o) {
  nlohmann::json x;
  x["run"] = true;
  x["taken"] = r.joint;
  x["status"] = magcal::to_string(r.status);
  x["code"] = magcal::to_string(r.why().code);
  x["reason"] = r.reason();
  x["iterations"] = r.iterations;
  x["termination"] = magcal::to_string(r.termination);
  x["cost_initial"] = r.initial_cost;
  x["cost_final"] = r.final_cost;
  x["dip_weight"] = o.dip_weight;
  x["magnitude_samples"] = r.magnitude_samples;
  x["dip_samples"] = r.dip_samples;
  x["rejected"] = r.rejected;
  x["guards"] = {
      {"excitation", r.excitation},
      {"min_excitation", o.min_excitation},
      {"dip_change_deg", magcal::rad_to_deg(r.dip_change_rad)},
      {"max_dip_change_deg", magcal::rad_to_deg(o.max_dip_change_rad)},
      {"singular_value_change", r.singular_value_change},
      {"max_singular_value_change", o.max_singular_value_change},
      {"spread_ratio", r.spread_ratio},
      {"max_spread_ratio", o.max_spread_ratio}};
  x["magnitude_rms"] = r.magnitude_rms;
  x["dip_rms"] = r.dip_rms;
  const Eigen::AngleAxisd aa(r.rotation);
  x["rotation_matrix"] = matrix_json<3>(r.rotation);
  x["rotation_vector_deg"] = degrees(aa.angle() * aa.axis());
  x["angle_deg"] = magcal::rad_to_deg(aa.angle());
  x["dip_deg"] = magcal::rad_to_deg(r.dip_rad);
  x["delay_ms"] = 1e3 * r.delay_s;
  const bool sigmas = r.joint ? r.covariance_known : r.dip_sigma_rad > 0;
  x["sigma_deg"] = sigmas ? degrees(r.rotation_sigma_rad) : nlohmann::json();
  x["dip_sigma_deg"] = sigmas ? nlohmann::json(magcal::rad_to_deg(r.dip_sigma_rad)) : nlohmann::json();
  const Eigen::Vector3d hs = r.hard_iron_sigma;
  x["hard_iron_sigma"] = hs.allFinite() && hs.minCoeff() > 0
                             ? nlohmann::json({hs(0), hs(1), hs(2)})
                             : nlohmann::json();
  return x;
}

/// The joint refinement after an Ok sequential alignment `seq` (gravity `up`, the fitted rows'
/// `time`), when its request checks pass; into `j`: "joint" and, when taken, the joint hard
/// iron and correction (the sequential ones kept in "joint" as hard_iron_sequential and
/// correction_sequential). A refusal is a warning on stderr.
void add_joint(const Fit3& fit, const magcal::AlignmentResult<double>& seq,
               const magcal::AlignmentOptions<double>& ao,
               const Eigen::Map<const Eigen::Matrix3Xd>& mag, const Eigen::Matrix3Xd& up,
               const Eigen::VectorXd& time, nlohmann::json& j) {
  magcal::JointOptions<double> o;
  o.max_delay_s = ao.max_delay_s;  // the sequential delay was estimated within it
  const magcal::detail::View3X<double> mv(mag), uv(up);
  const magcal::detail::ViewX<double> tv(time);
  const auto warn = [](const std::string& why) {
    std::cerr << "magcal fit: warning: no joint refinement (" << why
              << "); the calibration is the sequential alignment's\n";
  };
  if (std::holds_alternative<std::monostate>(fit)) {
    j["joint"] = joint_not_run(magcal::to_string(magcal::JointCode::FitNotOk),
                               "no joint refinement: no 3-D fit to start from");
    return;
  }
  const auto request = std::visit(
      [&](const auto& f) -> magcal::JointReason<double> {
        if constexpr (std::is_same_v<std::decay_t<decltype(f)>, std::monostate>)
          return magcal::JointReason<double>::make(magcal::JointCode::FitNotOk);
        else
          return magcal::detail::check_joint_request(f, seq, mv, uv, o, tv);
      },
      fit);
  if (request.code != magcal::JointCode::Ok) {
    std::array<char, 224> text{};
    magcal::render_reason(request, text.data(), text.size());
    j["joint"] = joint_not_run(magcal::to_string(request.code), text.data());
    if (request.code != magcal::JointCode::SequentialNotOk) warn(text.data());
    return;
  }
  const magcal::JointResult<double> r = std::visit(
      [&](const auto& f) -> magcal::JointResult<double> {
        if constexpr (std::is_same_v<std::decay_t<decltype(f)>, std::monostate>)
          return {};
        else
          return magcal::joint_refine(f, seq, mv, uv, o, tv);
      },
      fit);
  nlohmann::json x = joint_json(r, o);
  if (r.joint) {
    x["hard_iron_sequential"] = j["hard_iron"];
    x["correction_sequential"] = j["correction"];
    const Eigen::Vector3d b = r.calibration.hard_iron();
    j["hard_iron"] = {b(0), b(1), b(2)};
    j["correction"] = matrix_json<3>(r.calibration.correction());
    j["model"] = magcal::to_string(magcal::Model::Aligned);
  } else {
    warn(r.reason());
  }
  j["joint"] = x;
}

}  // namespace

std::string add_alignment(const ImuColumns& imu, const LoadedSamples& loaded,
                          const std::vector<double>& values, std::optional<double> expected_dip_deg,
                          const Fit3& fit, bool joint, nlohmann::json& j) {
  Eigen::Matrix3Xd acc, gyr(3, 0);
  std::string error;
  if (!inertial_matrix(loaded, imu.accel, false, acc, error)) return error;
  Eigen::VectorXd time;
  if (!imu.gyro.empty() && !read_gyro(imu, loaded, gyr, time, error)) return error;
  const Eigen::Map<const Eigen::Matrix3Xd> mag(values.data(), 3,
                                               static_cast<Eigen::Index>(values.size() / 3));
  const magcal::Calibration3d cal = calibration_of(j);
  magcal::AlignmentOptions<double> o;
  o.estimate_delay = gyr.cols() > 0;
  if (expected_dip_deg) o.expected_dip_rad = magcal::deg_to_rad(*expected_dip_deg);
  // With a gyroscope, gravity at every sample from the tilt smoother; without one, the
  // quasi-static samples alone.
  magcal::AlignmentResult<double> r;
  nlohmann::json tilt;
  Eigen::Matrix3Xd up;
  if (gyr.cols() > 0) {
    up.resize(3, mag.cols());
    tilt = smoothed_gravity(imu, loaded, acc, gyr, time, up);
    r = magcal::align<double>(cal, mag, up, o, time);  // a failed smoother leaves zero columns
  } else {
    r = magcal::align_with_imu<double>(cal, mag, acc, gyr, time, o);
  }
  nlohmann::json x = alignment_json(r, o, expected_dip_deg);
  x["gravity_source"] = gyr.cols() > 0 ? "gyro-smoothed" : "quasi-static";
  if (gyr.cols() > 0) x["tilt"] = tilt;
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
  if (joint && gyr.cols() == 0)
    j["joint"] = joint_not_run("no_gyro",
                               "no joint refinement: it needs gravity at every sample (--gyro)");
  else if (joint && !r.ok())
    j["joint"] = joint_not_run(magcal::to_string(magcal::JointCode::SequentialNotOk),
                               "no joint refinement: the sequential alignment is not Ok (see its "
                               "reason)");
  else if (joint)
    add_joint(fit, r, o, mag, up, time, j);
  return {};
}

}  // namespace magcal_cli
