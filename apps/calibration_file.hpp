// magcal CLI: what apply, heading and fit --accel share: a calibration read back from the JSON
// `magcal fit` writes, and the inertial (accelerometer, gyroscope) columns of a log.
#pragma once

#include "csv.hpp"

#include <Eigen/Core>

#include <string>
#include <vector>

namespace magcal_cli {

/// Reads hard_iron (Dim numbers) and correction (Dim rows of Dim) from a fit's JSON at `path`,
/// and its "columns" when present. Refuses a status other than "ok", missing or malformed keys,
/// non-finite numbers and a singular correction, with a message in `error`.
bool load_calibration(const std::string& path, Eigen::VectorXd& b, Eigen::MatrixXd& w,
                      std::vector<std::string>& columns, std::string& error);

/// The three columns `names` of the rows taken in `loaded`, 3 x N, or an error message (`what`
/// names the option: "--accel"). A cell that is not a number is an error; NaN and Inf are kept.
bool inertial_columns(const LoadedSamples& loaded, const std::vector<std::string>& names,
                      const char* what, Eigen::Matrix3Xd& out, std::string& error);

}  // namespace magcal_cli
