// magcal: umbrella header (Eigen only): the calibration (fit.hpp) and the attitude tools
// (attitude.hpp). Outside it: the baselines (baseline/ekf.hpp, baseline/simulation.hpp) and the
// GeographicLib reference field (#include <magcal/geomag/geomag.hpp>, link magcal::geomag).
#pragma once

#include "magcal/attitude.hpp"
#include "magcal/fit.hpp"
