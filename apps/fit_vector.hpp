// magcal fit --attitude: the vector fit against the model field with the logged attitude
// (fit/vector_fit.hpp), its interference report and the mounting rotation (attitude/mount.hpp),
// in place of the ellipsoid fit, which stays in the JSON as the comparison.
//
// The attitude comes from CSV columns (a quaternion qw,qx,qy,qz body to NED, or Euler angles
// roll,pitch,yaw in degrees, R = Rz(yaw) Ry(pitch) Rx(roll)) or, with `auto`, from a log's
// vehicle_attitude (ULog) or ATT (DataFlash) interpolated to each reading's time; the current
// from a column or the log's battery_status / BAT / CURR; the temperature from a column. The
// field vector (NED) is the model's at the place and date (--location/--date or the log's GPS)
// or --field-ned.
#pragma once

#include "csv.hpp"
#include "log_input.hpp"

#include <CLI/CLI.hpp>
#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <optional>
#include <string>

namespace magcal_cli {

/// The vector fit's options as given on the command line.
struct VectorRequest {
  std::string attitude;     ///< --attitude: qw,qx,qy,qz | roll,pitch,yaw | auto; empty: no vector fit
  std::string current;      ///< --current COL | auto | none; empty: auto for a log, none for CSV
  std::string temperature;  ///< --temperature COL
  std::string field_ned;    ///< --field-ned N,E,D (the data's unit)
  double attitude_sigma_deg = 0;  ///< --attitude-sigma: the logged attitude's error per axis
  bool yaw_offset = false;        ///< --fit-yaw-offset
  std::string rotations = "auto";  ///< --rotations ardupilot|px4|auto (the log's autopilot)
  Eigen::Vector3d field = Eigen::Vector3d::Zero();  ///< --field-ned parsed
};

/// Adds --attitude, --current, --temperature, --field-ned, --attitude-sigma, --fit-yaw-offset
/// and --rotations to `cmd`, bound to `v`.
void add_vector_options(CLI::App& cmd, VectorRequest& v);

/// The checks of the vector fit's arguments before the log is read (`dim`, `accel`: --dim and
/// --accel given); --field-ned sets `field` to its strength, and the window is every row unless
/// --window says otherwise (`window` "all"). Returns an empty string or a usage error.
std::string prepare_vector_fit(VectorRequest& v, int dim, bool accel, std::optional<double>& field,
                               std::string& window);

/// The vector fit of the fitted rows of `loaded` (`description`: the log's attitude and current),
/// against `model_field` (field_to_json()'s object, nT; null without a place) or --field-ned, in
/// the data's `unit`. `j` holds the ellipsoid fit of the same rows on entry and the vector fit's
/// JSON on return: status, reason, reason_code, model "aligned", hard_iron, correction = M^-1,
/// field, and "vector" with M, the terms and their sigmas, the interference report, the mount,
/// the heading and residual figures and the ellipsoid fit beside them. `ok`: the vector fit is
/// Ok. Returns an empty string or a usage error (no attitude column, a log without attitude, no
/// field vector).
std::string vector_fit_json(const VectorRequest& v, const LoadedSamples& loaded,
                            const InputDescription& description, const nlohmann::json& model_field,
                            const std::string& unit, nlohmann::json& j, bool& ok);

}  // namespace magcal_cli
