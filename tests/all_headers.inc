// Every public header of the core (Eigen-only) part of magcal.
#include <magcal/alignment.hpp>
#include <magcal/assert.hpp>
#include <magcal/auto_fit.hpp>
#include <magcal/calibration.hpp>
#include <magcal/constants.hpp>
#include <magcal/diagnostics.hpp>
#include <magcal/fit_result.hpp>
#include <magcal/heading.hpp>
#include <magcal/joint.hpp>
#include <magcal/magcal.hpp>
#include <magcal/models/axis.hpp>
#include <magcal/models/full.hpp>
#include <magcal/models/sphere.hpp>
#include <magcal/models/tags.hpp>
#include <magcal/normal_equations.hpp>
#include <magcal/options.hpp>
#include <magcal/reason.hpp>
#include <magcal/refine.hpp>
#include <magcal/refine_summary.hpp>
#include <magcal/sample_buffer.hpp>
#include <magcal/segments.hpp>
#include <magcal/simulation.hpp>
#include <magcal/status.hpp>
#include <magcal/swing.hpp>
#include <magcal/tilt.hpp>
#include <magcal/two_step.hpp>
#if __has_include(<magcal/ekf.hpp>)
#include <magcal/ekf.hpp>
#endif
#if __has_include(<magcal/crlb.hpp>)
#include <magcal/crlb.hpp>
#endif
