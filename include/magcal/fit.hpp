// magcal: the calibration (Eigen only): the core types, the models, the two-step fit and its
// streaming accumulator, the maximum-likelihood refinement, the model choice, the diagnostics,
// the acceptance gates, the Cramer-Rao bound, the sample buffer and the window search.
#pragma once

#include "magcal/core/assert.hpp"
#include "magcal/core/calibration.hpp"
#include "magcal/core/constants.hpp"
#include "magcal/core/options.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/refine_summary.hpp"
#include "magcal/core/status.hpp"
#include "magcal/core/summary.hpp"
#include "magcal/core/version.hpp"
#include "magcal/fit/auto_fit.hpp"
#include "magcal/fit/crlb.hpp"
#include "magcal/fit/diagnostics.hpp"
#include "magcal/fit/fit_result.hpp"
#include "magcal/fit/quality.hpp"
#include "magcal/fit/refine.hpp"
#include "magcal/fit/sample_buffer.hpp"
#include "magcal/fit/segments.hpp"
#include "magcal/fit/two_step.hpp"
#include "magcal/fit/two_step_accumulator.hpp"
#include "magcal/fit/vector_fit.hpp"
#include "magcal/models/axis.hpp"
#include "magcal/models/full.hpp"
#include "magcal/models/sphere.hpp"
#include "magcal/models/tags.hpp"
