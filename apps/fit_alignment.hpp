// magcal fit --accel [--gyro --time]: the rotation of the calibrated magnetometer into the
// accelerometer's frame (alignment.hpp), the fit's last step.
#pragma once

#include "csv.hpp"

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <vector>

namespace magcal_cli {

/// The inertial columns of `magcal fit`, as given on its command line.
struct ImuColumns {
  std::string accel;  ///< --accel AX,AY,AZ or auto
  std::string gyro;   ///< --gyro GX,GY,GZ (rad/s) or auto; empty: quasi-static samples only
  std::string time;   ///< --time: the time column (s); empty: t or t_s
};

/// Adds the alignment of the Ok 3-D fit `j` (its hard_iron and correction) to `j` as
/// "alignment"; when Ok the correction becomes W' = R W (model "aligned"), which magcal apply
/// uses unchanged. `values` are the fitted rows' field readings (3 per row), `loaded` the log
/// they came from. Returns an empty string or a usage error.
std::string add_alignment(const ImuColumns& imu, const LoadedSamples& loaded,
                          const std::vector<double>& values, std::optional<double> expected_dip_deg,
                          nlohmann::json& j);

}  // namespace magcal_cli
