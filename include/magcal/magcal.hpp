// magcal: umbrella header (Eigen only). The GeographicLib reference field is separate:
// #include <magcal/geomag.hpp> and link magcal::geomag.
#pragma once

#include "magcal/alignment.hpp"
#include "magcal/assert.hpp"
#include "magcal/auto_fit.hpp"
#include "magcal/calibration.hpp"
#include "magcal/constants.hpp"
#include "magcal/crlb.hpp"
#include "magcal/diagnostics.hpp"
#include "magcal/fit_result.hpp"
#include "magcal/heading.hpp"
#include "magcal/models/tags.hpp"
#include "magcal/normal_equations.hpp"
#include "magcal/options.hpp"
#include "magcal/reason.hpp"
#include "magcal/refine.hpp"
#include "magcal/refine_summary.hpp"
#include "magcal/sample_buffer.hpp"
#include "magcal/status.hpp"
#include "magcal/swing.hpp"
#include "magcal/two_step.hpp"
