// Every public header of the core (Eigen-only) part of magcal, at its path in the subsystem
// folders (the old flat paths: test_headers_moved.cpp).
#include <magcal/attitude.hpp>
#include <magcal/attitude/alignment.hpp>
#include <magcal/attitude/alignment_result.hpp>
#include <magcal/attitude/gravity_track.hpp>
#include <magcal/attitude/heading.hpp>
#include <magcal/attitude/joint.hpp>
#include <magcal/attitude/mount.hpp>
#include <magcal/attitude/rotations.hpp>
#include <magcal/attitude/swing.hpp>
#include <magcal/attitude/tilt.hpp>
#if __has_include(<magcal/baseline/flight.hpp>)
#include <magcal/baseline/flight.hpp>
#endif
#if __has_include(<magcal/baseline/ekf.hpp>)
#include <magcal/baseline/ekf.hpp>
#endif
#if __has_include(<magcal/baseline/simulation.hpp>)
#include <magcal/baseline/simulation.hpp>
#endif
#include <magcal/core/assert.hpp>
#include <magcal/core/calibration.hpp>
#include <magcal/core/constants.hpp>
#include <magcal/core/option_check.hpp>
#include <magcal/core/options.hpp>
#include <magcal/core/reason.hpp>
#include <magcal/core/refine_summary.hpp>
#include <magcal/core/status.hpp>
#include <magcal/core/summary.hpp>
#include <magcal/core/version.hpp>
#include <magcal/fit.hpp>
#include <magcal/fit/auto_fit.hpp>
#if __has_include(<magcal/fit/crlb.hpp>)
#include <magcal/fit/crlb.hpp>
#endif
#include <magcal/fit/diagnostics.hpp>
#include <magcal/fit/fit_result.hpp>
#include <magcal/fit/quality.hpp>
#include <magcal/fit/refine.hpp>
#include <magcal/fit/sample_buffer.hpp>
#include <magcal/fit/segments.hpp>
#include <magcal/fit/two_step.hpp>
#include <magcal/fit/two_step_accumulator.hpp>
#include <magcal/fit/vector_fit.hpp>
#include <magcal/magcal.hpp>
#include <magcal/models/axis.hpp>
#include <magcal/models/full.hpp>
#include <magcal/models/parameters.hpp>
#include <magcal/models/sphere.hpp>
#include <magcal/models/tags.hpp>
