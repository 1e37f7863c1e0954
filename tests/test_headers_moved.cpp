// The flat include paths of magcal 0.1 keep working for one release as forwarding headers:
// each compiles and gives the same entities as its new path.
#include <magcal/assert.hpp>
#include <magcal/constants.hpp>
#include <magcal/status.hpp>
#include <magcal/reason.hpp>
#include <magcal/calibration.hpp>
#include <magcal/options.hpp>
#include <magcal/refine_summary.hpp>
#include <magcal/two_step.hpp>
#include <magcal/normal_equations.hpp>
#include <magcal/fit_result.hpp>
#include <magcal/refine.hpp>
#include <magcal/auto_fit.hpp>
#include <magcal/diagnostics.hpp>
#include <magcal/crlb.hpp>
#include <magcal/sample_buffer.hpp>
#include <magcal/segments.hpp>
#include <magcal/heading.hpp>
#include <magcal/tilt.hpp>
#include <magcal/alignment.hpp>
#include <magcal/joint.hpp>
#include <magcal/swing.hpp>
#include <magcal/ekf.hpp>
#include <magcal/simulation.hpp>
#include "catch.hpp"

#include <type_traits>

// One entity from each old path, named through the umbrella-free forwarding include above.
TEST_CASE("the old flat include paths forward to the subsystem folders", "[headers]") {
  STATIC_REQUIRE(std::is_class_v<magcal::TwoStepAccumulator3d>);          // normal_equations.hpp
  STATIC_REQUIRE(std::is_class_v<magcal::Calibration<double, 3>>);        // calibration.hpp
  STATIC_REQUIRE(std::is_class_v<magcal::RefineOptions<double>>);         // refine.hpp
  STATIC_REQUIRE(std::is_class_v<magcal::AutoOptions<double>>);           // auto_fit.hpp
  STATIC_REQUIRE(std::is_class_v<magcal::AlignmentOptions<double>>);      // alignment.hpp
  STATIC_REQUIRE(std::is_class_v<magcal::TiltOptions<double>>);           // tilt.hpp
  STATIC_REQUIRE(std::is_class_v<magcal::SampleBuffer<double, 3, 64>>);   // sample_buffer.hpp
  STATIC_REQUIRE(std::is_class_v<magcal::Ekf<double, 3>>);                // ekf.hpp
  STATIC_REQUIRE(std::is_enum_v<magcal::Status>);                         // status.hpp
  CHECK(magcal::heading_normalize_deg(-90.0) == 270.0);                   // heading.hpp
  magcal::TwoStepAccumulator3d acc;
  acc.add(Eigen::Vector3d(1, 0, 0));
  CHECK(acc.count() == 1);
}
