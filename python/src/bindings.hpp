// pymagcal: the pieces of the nanobind module shared by its translation units (one per scalar
// type and dimension, so they compile in parallel, and module.cpp for the rest).
//
// Arrays: samples arrive as (N, Dim) C-contiguous numpy arrays of the scalar type, which is
// the memory layout of Eigen's column-major (Dim, N) matrix, so they are mapped, not copied
// (the Python layer makes the copy, and says so, when an array is of another dtype or not
// C-contiguous). The GIL is released while the library computes.
#pragma once

#include <magcal/magcal.hpp>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace pymagcal {

namespace nb = nanobind;

/// A failed MAGCAL_ENSURE, thrown by the handler module.cpp installs (assert.hpp's hook), and
/// raised in Python as pymagcal.ContractViolation.
struct ContractViolation : std::runtime_error {
  using std::runtime_error::runtime_error;
};

template <typename S, int D>
using SamplesIn = nb::ndarray<const S, nb::shape<-1, D>, nb::c_contig, nb::device::cpu>;
template <typename S>
using WeightsIn = nb::ndarray<const S, nb::shape<-1>, nb::c_contig, nb::device::cpu>;

template <typename S, int D>
Eigen::Map<const Eigen::Matrix<S, D, Eigen::Dynamic>> as_columns(const SamplesIn<S, D>& a) {
  return {a.data(), D, static_cast<Eigen::Index>(a.shape(0))};
}

/// A new numpy array that owns `values` (moved onto the heap, freed with the array).
template <typename T>
nb::ndarray<nb::numpy, T> owned_array(std::vector<T>&& values, std::vector<size_t> shape) {
  auto* heap = new std::vector<T>(std::move(values));
  nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::ndarray<nb::numpy, T>(heap->data(), shape.size(), shape.data(), owner);
}

template <typename V>
nb::list to_list(const V& v) {
  nb::list l;
  for (Eigen::Index i = 0; i < v.size(); ++i) l.append(double(v(i)));
  return l;
}

template <typename M>
nb::list rows_list(const M& m) {
  nb::list rows;
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    nb::list row;
    for (Eigen::Index k = 0; k < m.cols(); ++k) row.append(double(m(i, k)));
    rows.append(row);
  }
  return rows;
}

/// A FitResult as a dict, with the keys of `magcal fit`'s JSON where they exist.
template <typename S, int D, typename Model>
nb::dict result_dict(const magcal::FitResult<S, D, Model>& r) {
  nb::dict d;
  d["status"] = magcal::to_string(r.status);
  d["reason"] = std::string(r.reason());
  d["reason_code"] = magcal::to_string(r.why().code);
  d["model"] = magcal::to_string(Model::kind);
  d["dim"] = D;
  d["samples"] = r.samples;
  d["rejected"] = r.rejected;
  d["hard_iron"] = to_list(r.calibration.hard_iron());
  d["correction"] = rows_list(r.calibration.correction());
  if (r.ok()) d["scale_factors"] = to_list(r.calibration.scale_factors());
  else d["scale_factors"] = nb::none();
  d["field"] = double(r.field_strength);
  d["field_estimated"] = r.field_estimated;
  d["residual_rms"] = double(r.residual_rms);
  d["residual_max"] = double(r.residual_max);
  d["residual_max_known"] = r.residual_max_known;
  d["coverage"] = double(r.coverage);
  d["first_step"] = to_list(r.first_step);
  d["covariance_known"] = r.covariance_known;
  if (r.covariance_known) d["covariance"] = rows_list(r.covariance);
  else d["covariance"] = nb::none();
  return d;
}

template <typename S, int D>
nb::dict diagnostics_dict(const magcal::Diagnostics<S, D>& x) {
  nb::dict d;
  d["valid"] = x.valid;
  d["cells_visited"] = x.cells_visited;
  d["cells_total"] = x.cells_total;
  d["cell_fraction"] = double(x.cell_fraction);
  d["sides_mask"] = int(x.sides_mask);
  d["sides_visited"] = x.sides_visited;
  d["sides_total"] = 2 * D;
  d["residual_rms"] = double(x.residual_rms);
  d["noise_sigma"] = double(x.noise_sigma);
  d["radius"] = double(x.radius);
  d["unit_ratio"] = double(x.unit_ratio);
  d["bound_ok"] = x.bound_ok;
  d["hard_iron_sigma_crlb"] = x.bound_ok ? nb::object(to_list(x.hard_iron_sigma)) : nb::none();
  d["fisher_condition"] = double(x.information_condition);
  d["weakest_direction"] = to_list(x.weakest_direction);
  d["weakest_sigma"] = double(x.weakest_sigma);
  d["weakest_axis"] = x.weakest_axis;
  d["rotate_about_axis"] = x.rotate_about_axis;
  nb::list warnings;
  for (magcal::Warning w : magcal::kAllWarnings)
    if (x.has(w)) warnings.append(magcal::to_string(w));
  d["warnings"] = warnings;
  return d;
}

inline nb::dict test_dict(const magcal::ModelTest<double>& t) {
  nb::dict d;
  d["computed"] = t.computed;
  d["f_statistic"] = t.computed ? nb::object(nb::float_(t.statistic)) : nb::none();
  d["critical"] = t.critical;
  d["extra_parameters"] = t.extra_parameters;
  d["level"] = t.level;
  d["variance_ratio"] = t.inflation;
  d["shift"] = t.shift_computed ? nb::object(nb::float_(t.shift)) : nb::none();
  d["shift_critical"] = t.shift_computed ? nb::object(nb::float_(t.shift_critical)) : nb::none();
  d["log_bayes_factor"] = t.evidence_computed ? nb::object(nb::float_(t.log_bayes_factor)) : nb::none();
  d["significant"] = t.significant();
  return d;
}

template <typename S>
magcal::ModelTest<double> to_double(const magcal::ModelTest<S>& t) {
  magcal::ModelTest<double> o;
  o.computed = t.computed;
  o.statistic = double(t.statistic);
  o.critical = double(t.critical);
  o.extra_parameters = t.extra_parameters;
  o.level = double(t.level);
  o.inflation = double(t.inflation);
  o.base_critical = double(t.base_critical);
  o.shift_computed = t.shift_computed;
  o.shift = double(t.shift);
  o.shift_critical = double(t.shift_critical);
  o.evidence_computed = t.evidence_computed;
  o.log_bayes_factor = double(t.log_bayes_factor);
  o.evidence_margin = double(t.evidence_margin);
  return o;
}

template <typename S, int D, typename Model>
nb::dict candidate_dict(const magcal::FitResult<S, D, Model>& r) {
  nb::dict d;
  d["status"] = magcal::to_string(r.status);
  d["reason_code"] = magcal::to_string(r.why().code);
  d["residual_rms"] = r.ok() ? nb::object(nb::float_(double(r.residual_rms))) : nb::none();
  d["refined"] = r.refinement.refined;
  d["cost"] = r.ok() && r.refinement.refined ? nb::object(nb::float_(double(r.refinement.final_cost)))
                                             : nb::none();
  return d;
}

/// Register fit(), the accumulators and the heading function of one scalar and dimension
/// (fit_d3.cpp, ...).
void register_d2(nb::module_& m);
void register_d3(nb::module_& m);
void register_f2(nb::module_& m);
void register_f3(nb::module_& m);
/// Register export_calibration(): magcal export's conversion (export.cpp, apps/export.cpp).
void register_export(nb::module_& m);
/// Register read_log() and detect_log_format(): the CLI's native log readers (logs.cpp).
void register_logs(nb::module_& m);

}  // namespace pymagcal
