// magcal fit --plot FILE.svg: the picture a user checks before trusting a calibration, written
// as a self-contained SVG (no library): the raw locus (x-y and x-z projections), the calibrated
// locus against the circle of the field strength, and the cells of the sphere (3-D: 6 bands of
// equal height in z by 12 sectors, diagnostics.hpp's 72 equal-area cells; 2-D: 36 sectors of the
// circle) that the calibrated directions visit, shaded by how many readings fell in each.
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

namespace magcal_cli {

struct PlotInput {
  int dim = 3;
  const std::vector<double>* values = nullptr;  ///< dim per reading, the raw samples fitted
  Eigen::Vector3d hard_iron = Eigen::Vector3d::Zero();  ///< the first dim entries used
  Eigen::Matrix3d correction = Eigen::Matrix3d::Identity();  ///< the top-left dim x dim used
  double field = 0;       ///< the calibrated radius (data's unit)
  bool calibrated = false;  ///< false: the raw panel only (the fit was not Ok)
  std::string unit;       ///< for the axis labels
  std::string title;      ///< the first line of the picture
};

/// Writes the SVG to `path`. Returns false with `error` set when the file cannot be written.
bool write_plot_svg(const std::string& path, const PlotInput& in, std::string& error);

}  // namespace magcal_cli
