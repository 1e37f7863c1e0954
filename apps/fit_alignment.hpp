// magcal fit --accel [--gyro --time]: the rotation of the calibrated magnetometer into the
// accelerometer's frame (alignment.hpp), then with a gyroscope the joint refinement of the
// calibration, the rotation and the dip (joint.hpp), the fit's last steps.
#pragma once

#include "csv.hpp"

#include <magcal/fit/fit_result.hpp>
#include <magcal/models/tags.hpp>

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <variant>
#include <vector>

namespace magcal_cli {

/// The inertial columns of `magcal fit`, as given on its command line.
struct ImuColumns {
  std::string accel;  ///< --accel AX,AY,AZ or auto
  std::string gyro;   ///< --gyro GX,GY,GZ (rad/s) or auto; empty: quasi-static samples only
  std::string time;   ///< --time: the time column (s); empty: t or t_s
};

/// The 3-D fit `magcal fit` wrote (the model --model or auto_fit chose): the joint refinement
/// starts from it (its noise sigma, field strength and loss). Empty for a 2-D fit.
using Fit3 = std::variant<std::monostate, magcal::FitResult<double, 3, magcal::model::Sphere>,
                          magcal::FitResult<double, 3, magcal::model::Axis>,
                          magcal::FitResult<double, 3, magcal::model::Full>>;

/// Adds the alignment of the Ok 3-D fit `j` (its hard_iron and correction) to `j` as
/// "alignment"; when Ok the correction becomes W' = R W (model "aligned"), which magcal apply
/// uses unchanged. With `joint` (and a gyroscope) then the joint refinement from `fit` and that
/// alignment, as "joint": when taken, hard_iron and correction become the joint b and W'.
/// `values` are the fitted rows' field readings (3 per row), `loaded` the log they came from.
/// Returns an empty string or a usage error.
std::string add_alignment(const ImuColumns& imu, const LoadedSamples& loaded,
                          const std::vector<double>& values, std::optional<double> expected_dip_deg,
                          const Fit3& fit, bool joint, nlohmann::json& j);

}  // namespace magcal_cli
