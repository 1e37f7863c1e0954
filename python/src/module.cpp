// pymagcal._core: the nanobind module. The Python package (pymagcal/__init__.py) is the API;
// this module is its engine and is not meant to be used directly.
#include "bindings.hpp"

#include <nanobind/stl/string.h>

#ifdef MAGCAL_HAVE_GEOMAG
#include <magcal/geomag/geomag.hpp>
#endif

#include <string>

namespace pymagcal {
namespace {

// assert.hpp's hook: a failed contract check becomes a C++ exception, which nanobind turns
// into pymagcal.ContractViolation instead of the default handler's abort().
void throw_on_contract_violation(const char* condition, const char* message, const char* file,
                                 int line) {
  throw ContractViolation(std::string(message) + " (check '" + condition + "' failed at " + file +
                          ":" + std::to_string(line) + ")");
}

#ifdef MAGCAL_HAVE_GEOMAG
struct GeomagError : std::runtime_error {
  GeomagError(magcal::GeomagStatus s, const std::string& m)
      : std::runtime_error(m), status(magcal::to_string(s)) {}
  std::string status;
};

nb::dict reference_field(double latitude, double longitude, double height, double year,
                         const std::string& model, const std::string& directory) {
  const auto which = magcal::parse_field_model(model);
  if (!which) throw nb::value_error(("model must be 'igrf14' or 'wmm2025', got '" + model + "'").c_str());
  const auto ref = magcal::MagneticReference::load(*which, directory);
  if (!ref) throw GeomagError(ref.status(), ref.message());
  const auto f = ref->field(latitude, longitude, height, year);
  if (!f) throw GeomagError(f.status(), f.message());
  nb::dict d;
  d["north"] = f->north;
  d["east"] = f->east;
  d["down"] = f->down;
  d["total"] = f->total;
  d["horizontal"] = f->horizontal;
  d["declination"] = f->declination;
  d["inclination"] = f->inclination;
  d["model"] = magcal::to_string(*which);
  d["latitude"] = latitude;
  d["longitude"] = longitude;
  d["height_m"] = height;
  d["decimal_year"] = year;
  return d;
}
#endif

}  // namespace
}  // namespace pymagcal

NB_MODULE(_core, m) {
  using namespace pymagcal;
  m.doc() = "magcal's C++ library, bound with nanobind; use the pymagcal package, not this module";
  magcal::set_ensure_handler(&throw_on_contract_violation);
  nb::exception<ContractViolation>(m, "ContractViolation", PyExc_RuntimeError);

  register_d3(m);
  register_d2(m);
  register_f3(m);
  register_f2(m);
  register_export(m);
  register_logs(m);

  m.def("_contract_violation_for_test", []() {
    // Calls the library with an argument that breaks its contract, bypassing the Python
    // checks, to show the violation arrives as an exception and the interpreter lives on.
    magcal::TwoStepAccumulator<double, 3> a;
    a.set_forgetting_factor(2.0);
  });

#ifdef MAGCAL_HAVE_GEOMAG
  m.attr("HAVE_GEOMAG") = true;
  static nb::exception<GeomagError> geomag_error(m, "GeomagError", PyExc_ValueError);
  (void)geomag_error;
  m.def("reference_field", &reference_field, nb::arg("latitude"), nb::arg("longitude"),
        nb::arg("height"), nb::arg("year"), nb::arg("model"), nb::arg("directory"));
  m.def("decimal_year", [](int y, int mo, int d) {
    const auto r = magcal::decimal_year(magcal::CalendarDate{y, mo, d});
    if (!r) throw GeomagError(r.status(), r.message());
    return *r;
  });
#else
  m.attr("HAVE_GEOMAG") = false;
#endif
}
