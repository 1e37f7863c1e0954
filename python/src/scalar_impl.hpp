// pymagcal: fit(), the streaming accumulators and the vectorised heading for one scalar type and
// dimension. Included by fit_{f,d}{2,3}.cpp only: one translation unit per (scalar, dimension),
// because each instantiates three TwoStep fits, three diagnoses and auto_fit (about 75 s of
// compiler time each), and four units build in parallel.
#pragma once

#include "bindings.hpp"

#include <magcal/fit/quality.hpp>
#include <magcal/fit/refine.hpp>
#include <magcal/fit/segments.hpp>
// The module in the build tree (tests/python.cmake) links the explicit instantiations the tests
// share (instances/) instead of compiling its own; the wheel (python/CMakeLists.txt) does not.
#ifdef MAGCAL_PYMAGCAL_SHARED_INSTANCES
#include "magcal_instances.hpp"
#endif

#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>

#include <cmath>
#include <string>
#include <type_traits>

namespace pymagcal {

template <typename S>
const char* scalar_suffix() {
  return sizeof(S) == 4 ? "f" : "d";
}

/// The refinement's knobs as the Python fit() passes them. Bound in double only: a float32
/// refinement would double the compile time of the module for an offline step whose float
/// arithmetic nobody needs (pymagcal converts float32 samples to float64 for it, and says so).
struct RefineArgs {
  bool enabled = false;
  std::string loss = "auto";  ///< "auto" (least squares, refitted with Cauchy on spikes), "none", "huber", "cauchy"
  double loss_scale = 0;
  int max_iterations = 200;
  std::string prior = "physical";  ///< "physical" (RefinePrior::physical(), maximum a posteriori) or "none"
  int threads = 1;  ///< RefineOptions::threads (0: the machine's)
};

inline magcal::RefineOptions<double> refine_options(const RefineArgs& a) {
  magcal::RefineOptions<double> o;
  // As magcal fit --prior (apps/cmd_fit.cpp): the physical prior, or maximum likelihood.
  if (a.prior == "physical") o.prior = magcal::RefinePrior<double>::physical();
  else if (a.prior != "none")
    throw nb::value_error(("prior must be 'physical' or None, got '" + a.prior + "'").c_str());
  if (a.loss == "none" || a.loss == "auto") o.loss = magcal::Loss::None;
  else if (a.loss == "huber") o.loss = magcal::Loss::Huber;
  else if (a.loss == "cauchy") o.loss = magcal::Loss::Cauchy;
  else throw nb::value_error(("robust must be 'auto', None, 'huber' or 'cauchy', got '" + a.loss + "'").c_str());
  o.loss_scale = a.loss_scale;
  o.max_iterations = a.max_iterations;
  o.threads = a.threads;
  return o;
}

/// The options of model_fit() and auto_fit() for fit(): the two-step's, refined when asked (the
/// refinement is bound in double only: fit() refuses it for float).
template <typename S>
magcal::AutoOptions<S> auto_options(const magcal::TwoStepOptions<S>& options, const RefineArgs& ra) {
  magcal::AutoOptions<S> opt;
  opt.fit = options;
  opt.refine = false;
  if constexpr (std::is_same_v<S, double>) {
    opt.refine = ra.enabled;
    if (ra.enabled) opt.refinement = refine_options(ra);
    opt.spikes.detect = ra.loss == "auto";  // as magcal fit --robust auto
  }
  return opt;
}

template <typename S, int D, typename Model>
void add_refinement(nb::dict& d, const magcal::FitResult<S, D, Model>& r) {
  const auto& x = r.refinement;
  nb::dict j;
  j["refined"] = x.refined;
  j["termination"] = magcal::to_string(x.termination);
  j["loss"] = magcal::to_string(x.loss);
  j["iterations"] = x.iterations;
  j["start_reweightings"] = x.start_reweightings;
  j["starts"] = x.starts;
  j["second_start_kept"] = x.second_start_kept;
  if (x.spikes.computed) {
    nb::dict t;
    t["readings"] = x.spikes.readings;
    t["count"] = x.spikes.count;
    t["critical"] = x.spikes.critical;
    t["threshold"] = double(x.spikes.threshold);
    t["level"] = double(x.spikes.level);
    t["scale"] = double(x.spikes.scale);
    t["found"] = x.spikes.found();
    t["refitted"] = x.spikes.refitted;
    j["spikes"] = t;
  } else {
    j["spikes"] = nb::none();
  }
  j["prior"] = x.prior;
  j["prior_share"] = double(x.prior_share);
  j["prior_determined"] = x.prior_determined();
  if (r.data_covariance_known) {
    const Eigen::Matrix<double, D, 1> ds =
        r.data_covariance.diagonal().template head<D>().template cast<double>().cwiseMax(0.0).cwiseSqrt();
    j["data_hard_iron_sigma"] = to_list(ds);
  } else {
    j["data_hard_iron_sigma"] = nb::none();
  }
  j["initial_cost"] = double(x.initial_cost);
  j["final_cost"] = double(x.final_cost);
  j["scale"] = double(x.scale);
  j["noise_sigma"] = double(x.noise_sigma);
  j["outliers"] = x.outliers;
  d["refinement"] = j;
  if (r.covariance_known) {
    d["hard_iron_sigma"] = to_list(r.hard_iron_sigma());
    d["correction_sigma"] = rows_list(r.correction_sigma());
  } else {
    d["hard_iron_sigma"] = nb::none();
    d["correction_sigma"] = nb::none();
  }
}

/// The acceptance gates (quality.hpp) as magcal fit writes its "quality" object
/// (apps/fit_json.cpp quality_json()): the same keys, nulls and meanings.
template <typename S>
nb::dict quality_dict(const magcal::Quality<S>& q) {
  auto number = [](double v) -> nb::object {
    return std::isfinite(v) ? nb::object(nb::float_(v)) : nb::object(nb::none());
  };
  nb::list gates;
  for (const auto& g : q.gates) {
    nb::dict x;
    x["name"] = g.name();
    x["value"] = g.evaluated ? number(double(g.value)) : nb::object(nb::none());
    if (g.has_lower() && g.has_upper()) {
      nb::list limit;
      limit.append(double(g.lower));
      limit.append(double(g.upper));
      x["limit"] = limit;
    } else {
      x["limit"] = g.has_lower() ? number(double(g.lower)) : number(double(g.upper));
    }
    x["bound"] = g.bound();
    x["unit"] = magcal::to_string(g.unit);
    x["pass"] = g.pass;
    x["hard"] = g.hard;
    x["evaluated"] = g.evaluated;
    if (!g.pass) x["meaning"] = magcal::describe_failure(g.id);
    gates.append(x);
  }
  nb::dict d;
  d["verdict"] = magcal::to_string(q.verdict);
  d["hard_failures"] = q.failures(true);
  d["soft_failures"] = q.failures(false);
  d["gates"] = gates;
  return d;
}

/// The gates' limits: in mG when the data's unit is known (mg_per_unit > 0), as magcal fit.
template <typename S>
magcal::QualityOptions<S> quality_options(double mg_per_unit) {
  magcal::QualityOptions<S> o;
  if (mg_per_unit > 0) o.milligauss_per_unit = S(mg_per_unit);
  return o;
}

template <typename S, int D, typename Model>
nb::dict fit_one(const SamplesIn<S, D>& a, const magcal::TwoStepOptions<S>& options,
                 bool diagnostics, const RefineArgs& ra, double mg_per_unit) {
  // Through a Ref (no copy): the signatures of the instantiations instances/ shares.
  const Eigen::Ref<const Eigen::Matrix<S, D, Eigen::Dynamic>> h = as_columns<S, D>(a);
  // model_fit(): the path magcal fit --model takes (the two-step, refined when asked; a
  // refinement that reached its iteration limit is kept and Ok, its termination saying so).
  const auto opt = auto_options(options, ra);
  magcal::FitResult<S, D, Model> r;
  magcal::Diagnostics<S, D> diag, gated;
  magcal::Quality<S> quality;
  {
    nb::gil_scoped_release release;
    r = magcal::model_fit<Model, S, D>(h, opt);
    // The gates read the diagnostics whatever the status (apps/cmd_fit.cpp fit_model()).
    gated = magcal::diagnose<Model>(r, h);
    if (r.ok() && diagnostics) diag = gated;
    quality = magcal::assess(r, gated, h, quality_options<S>(mg_per_unit));
  }
  nb::dict d = result_dict(r);
  add_refinement(d, r);
  d["diagnostics"] = diagnostics_dict(diag);
  d["quality"] = quality_dict(quality);
  return d;
}

template <typename S, int D>
nb::dict fit_auto(const SamplesIn<S, D>& a, const magcal::TwoStepOptions<S>& options, S alpha,
                  bool diagnostics, const RefineArgs& ra, double mg_per_unit) {
  const auto h = as_columns<S, D>(a);
  // auto_fit refines every candidate and chooses on the refined likelihoods (auto_fit.hpp), as
  // magcal fit does.
  auto opt = auto_options(options, ra);
  opt.alpha = alpha;
  opt.quality = quality_options<S>(mg_per_unit);
  magcal::AutoFitResult<S, D> r;
  {
    nb::gil_scoped_release release;
    r = magcal::auto_fit<S, D>(h, opt);
  }
  nb::dict d = r.visit([](const auto& x) {
    nb::dict y = result_dict(x);
    add_refinement(y, x);
    return y;
  });
  d["diagnostics"] = diagnostics ? diagnostics_dict(r.diagnostics) : diagnostics_dict(magcal::Diagnostics<S, D>{});
  nb::dict candidates;
  candidates["sphere"] = candidate_dict(r.sphere);
  candidates["axis"] = candidate_dict(r.axis);
  candidates["full"] = candidate_dict(r.full);
  nb::dict choice;
  choice["candidates"] = candidates;
  choice["axis_vs_sphere"] = test_dict(to_double(r.axis_vs_sphere));
  choice["full_vs_axis"] = test_dict(to_double(r.full_vs_axis));
  choice["full_vs_sphere"] = test_dict(to_double(r.full_vs_sphere));
  choice["refined"] = r.axis.refinement.refined && r.full.refinement.refined;
  choice["criterion"] = magcal::to_string(r.criterion);
  nb::dict evidence, weight;
  const char* names[3] = {"sphere", "axis", "full"};
  for (int m = 0; m < 3; ++m) {
    const double e = double(r.log_evidence[std::size_t(m)]);
    evidence[names[m]] = std::isfinite(e) ? nb::object(nb::float_(e)) : nb::none();
    weight[names[m]] = double(r.model_weight[std::size_t(m)]);
  }
  choice["log_evidence"] = evidence;
  choice["model_weight"] = weight;
  choice["hard_iron_widened"] = r.hard_iron_widened;
  d["model_choice"] = choice;
  d["quality"] = quality_dict(r.quality);
  return d;
}

template <typename S>
magcal::TwoStepOptions<S> make_options(std::optional<double> field, double min_coverage) {
  magcal::TwoStepOptions<S> o;
  if (field) o.field_strength = S(*field);
  o.min_coverage = S(min_coverage);
  return o;
}

template <typename S, int D>
nb::dict fit(const SamplesIn<S, D>& a, const std::string& model, std::optional<double> field,
             double min_coverage, double alpha, bool diagnostics, bool refine,
             const std::string& loss, double loss_scale, int max_iterations,
             const std::string& prior, double mg_per_unit, int threads) {
  const auto o = make_options<S>(field, min_coverage);
  RefineArgs ra{refine, loss, loss_scale, max_iterations, prior, threads};
  if (threads < 0) throw nb::value_error("threads must be >= 0 (0: every hardware thread)");
  if (refine && !std::is_same_v<S, double>)
    throw nb::value_error("the refinement is bound in float64 only: pass float64 samples");
  if (refine) (void)refine_options(ra);  // an unknown loss is an error before any work
  if (!(mg_per_unit >= 0) || !std::isfinite(mg_per_unit))
    throw nb::value_error("mg_per_unit must be finite and >= 0 (0: the unit is not known)");
  if (model == "sphere") return fit_one<S, D, magcal::model::Sphere>(a, o, diagnostics, ra, mg_per_unit);
  if (model == "axis") return fit_one<S, D, magcal::model::Axis>(a, o, diagnostics, ra, mg_per_unit);
  if (model == "full") return fit_one<S, D, magcal::model::Full>(a, o, diagnostics, ra, mg_per_unit);
  if (model == "auto") return fit_auto<S, D>(a, o, S(alpha), diagnostics, ra, mg_per_unit);
  throw nb::value_error(("model must be 'sphere', 'axis', 'full' or 'auto', got '" + model + "'").c_str());
}

/// The streaming accumulator of one scalar, dimension and model, as the Python class
/// _Accumulator<d|f><2|3>_<model>. The Python Accumulator wraps it.
template <typename S, int D, typename Model>
void bind_accumulator(nb::module_& m) {
  using A = magcal::TwoStepAccumulator<S, D, Model>;
  using Vec = typename A::Vector;
  constexpr int K = A::K;
  const std::string name = std::string("_Accumulator") + scalar_suffix<S>() + std::to_string(D) +
                           "_" + magcal::to_string(Model::kind);
  nb::class_<A>(m, name.c_str())
      .def(nb::init<>())
      .def("__init__",
           [](A* self, const nb::ndarray<const S, nb::shape<D>, nb::device::cpu>& ref) {
             Vec v;
             for (int i = 0; i < D; ++i) v(i) = ref(i);
             new (self) A(v);
           })
      .def("set_forgetting_factor", &A::set_forgetting_factor)
      .def_prop_ro("forgetting_factor", &A::forgetting_factor)
      .def(
          "add",
          [](A& self, const SamplesIn<S, D>& a, std::optional<WeightsIn<S>> w) {
            const auto h = as_columns<S, D>(a);
            if (w && w->shape(0) != a.shape(0))
              throw nb::value_error("weights must have one entry per sample");
            // The block add(): the same sums as one add() per sample, to rounding, vectorised
            // across the samples (docs/results/speed.md).
            nb::gil_scoped_release release;
            if (w) {
              const Eigen::Map<const Eigen::Matrix<S, Eigen::Dynamic, 1>> wv(w->data(), h.cols());
              return std::int64_t(self.add(h, wv));
            }
            return std::int64_t(self.add(h));
          },
          nb::arg("samples"), nb::arg("weights") = nb::none())
      .def("merge", &A::merge)
      .def("reset", &A::reset, nb::arg("keep_reference") = true)
      .def(
          "solve",
          [](const A& self, std::optional<double> field, double min_coverage) {
            const auto o = make_options<S>(field, min_coverage);
            magcal::FitResult<S, D, Model> r;
            {
              nb::gil_scoped_release release;
              r = self.solve(o);
            }
            return result_dict(r);
          },
          nb::arg("field") = nb::none(), nb::arg("min_coverage") = 0.05)
      .def_prop_ro("count", &A::count)
      .def_prop_ro("rejected", &A::rejected)
      .def_prop_ro("has_reference", &A::has_reference)
      .def_prop_ro("reference", [](const A& self) { return to_list(self.reference()); })
      .def("state",
           [](const A& self) {
             const auto s = self.state();
             nb::dict d;
             d["gram"] = rows_list(s.gram);
             d["reference"] = to_list(s.reference);
             d["has_reference"] = s.has_reference;
             d["forgetting_factor"] = double(s.forgetting_factor);
             d["count"] = s.count;
             d["rejected"] = s.rejected;
             return d;
           })
      .def_static("from_state",
                  [](const nb::ndarray<const S, nb::shape<K, K>, nb::c_contig, nb::device::cpu>& gram,
                     const nb::ndarray<const S, nb::shape<D>, nb::device::cpu>& reference,
                     bool has_reference, double forgetting_factor, std::int64_t count,
                     std::int64_t rejected) {
                    typename A::State s;
                    for (int i = 0; i < K; ++i)
                      for (int j = 0; j < K; ++j) s.gram(i, j) = gram(i, j);
                    for (int i = 0; i < D; ++i) s.reference(i) = reference(i);
                    s.has_reference = has_reference;
                    s.forgetting_factor = S(forgetting_factor);
                    s.count = count;
                    s.rejected = rejected;
                    return A::from_state(s);
                  });
}

template <typename S, int D>
void register_fit(nb::module_& m) {
  m.def("fit", &fit<S, D>, nb::arg("samples"), nb::arg("model"), nb::arg("field").none(),
        nb::arg("min_coverage"), nb::arg("alpha"), nb::arg("diagnostics"), nb::arg("refine"),
        nb::arg("loss"), nb::arg("loss_scale"), nb::arg("max_iterations"), nb::arg("prior"),
        nb::arg("mg_per_unit"), nb::arg("threads"),
        "fit(samples (N, D) C-contiguous, model, field, min_coverage, alpha, diagnostics, "
        "refine, loss, loss_scale, max_iterations, prior, mg_per_unit, threads) -> dict");
  if constexpr (std::is_same_v<S, double>) {
    // segments.hpp's calibration window (double only: pymagcal converts float32 for it).
    m.def("calibration_window", [](const SamplesIn<S, D>& a, const WeightsIn<S>& t, double min_coverage) {
      if (t.shape(0) != a.shape(0)) throw nb::value_error("times must have one entry per reading");
      const auto h = as_columns<S, D>(a);
      const Eigen::Map<const Eigen::VectorXd> times(t.data(), Eigen::Index(t.shape(0)));
      magcal::SegmentResult w;
      {
        nb::gil_scoped_release release;
        magcal::TwoStepOptions<double> fit_options;
        fit_options.min_coverage = min_coverage;
        w = magcal::calibration_window<double, D>(h, times, {}, fit_options);
      }
      nb::dict d;
      d["status"] = magcal::to_string(w.status);
      d["reason"] = std::string(w.reason);
      d["begin"] = w.begin;
      d["end"] = w.end;
      d["t0"] = w.t0;
      d["t1"] = w.t1;
      d["noise"] = w.noise;
      d["turn_step_deg"] = w.boundary_turn_deg;
      nb::list segs;
      for (const auto& s : w.segments) {
        nb::dict e;
        e["begin"] = s.begin;
        e["end"] = s.end;
        e["t0"] = s.t0;
        e["t1"] = s.t1;
        e["turn_deg"] = s.turn_deg;
        e["fit_ok"] = s.fit_ok;
        e["chosen"] = s.chosen;
        segs.append(e);
      }
      d["segments"] = segs;
      return d;
    }, nb::arg("samples"), nb::arg("times"), nb::arg("min_coverage") = 0.05);
  }
  bind_accumulator<S, D, magcal::model::Sphere>(m);
  bind_accumulator<S, D, magcal::model::Axis>(m);
  bind_accumulator<S, D, magcal::model::Full>(m);
  if constexpr (D == 2) {
    // Heading, vectorised: returns (heading_deg, status code) arrays, one entry per row.
    m.def("magnetic_heading_deg", [](const SamplesIn<S, 2>& a) {
      const auto h = as_columns<S, 2>(a);
      const size_t n = size_t(h.cols());
      std::vector<S> out(n);
      std::vector<std::int8_t> st(n);
      {
        nb::gil_scoped_release release;
        for (size_t k = 0; k < n; ++k) {
          const auto r = magcal::magnetic_heading_deg<S>(h.col(Eigen::Index(k)));
          out[k] = r.ok() ? r.heading_deg : std::numeric_limits<S>::quiet_NaN();
          st[k] = std::int8_t(r.status);
        }
      }
      return nb::make_tuple(owned_array(std::move(out), {n}), owned_array(std::move(st), {n}));
    });
  } else {
    m.def("tilt_compensated_heading_deg",
          [](const SamplesIn<S, 3>& field, const SamplesIn<S, 3>& force, double min_ratio) {
            if (field.shape(0) != force.shape(0))
              throw nb::value_error("field and specific_force must have the same number of rows");
            const auto h = as_columns<S, 3>(field);
            const auto f = as_columns<S, 3>(force);
            const size_t n = size_t(h.cols());
            std::vector<S> out(n);
            std::vector<std::int8_t> st(n);
            {
              nb::gil_scoped_release release;
              for (size_t k = 0; k < n; ++k) {
                const Eigen::Matrix<S, 3, 1> hk = h.col(Eigen::Index(k)), fk = f.col(Eigen::Index(k));
                const auto r = magcal::tilt_compensated_heading_deg<S>(hk, fk, S(min_ratio));
                out[k] = r.ok() ? r.heading_deg : std::numeric_limits<S>::quiet_NaN();
                st[k] = std::int8_t(r.status);
              }
            }
            return nb::make_tuple(owned_array(std::move(out), {n}), owned_array(std::move(st), {n}));
          });
  }
}

}  // namespace pymagcal
