// magcal fit: the JSON of a fit (fit_json.hpp).
#include "fit_json.hpp"

#include "magcal_instances.hpp"  // the fits and diagnostics, compiled once (instances/)

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

namespace magcal_cli {
namespace {

/// nT per unit ("nT", "uT", "mG", "G", "T"); 1 for anything else.
double nanotesla_per_unit_or_one(const std::string& unit) {
  if (unit == "uT") return 1000.0;
  if (unit == "mG") return 100.0;
  if (unit == "G") return 1.0e5;
  if (unit == "T") return 1.0e9;
  return 1.0;
}

/// What the refinement did, and the uncertainty it found (null where there is none).
template <int Dim, typename Model>
void refinement_json(const magcal::FitResult<double, Dim, Model>& r, nlohmann::json& j) {
  const auto& s = r.refinement;
  j["refined"] = s.refined;
  j["termination"] = magcal::to_string(s.termination);
  j["iterations"] = s.iterations;
  j["loss"] = magcal::to_string(s.loss);
  j["outliers"] = s.outliers;
  j["start_reweightings"] = s.start_reweightings;
  j["starts"] = s.starts;
  j["second_start_kept"] = s.second_start_kept;
  j["prior"] = s.prior;
  if (s.prior && s.refined && r.ok()) {
    j["prior_share"] = s.prior_share;
    j["prior_determined"] = s.prior_determined();
    if (r.data_covariance_known) {
      const Eigen::Matrix<double, Dim, 1> ds =
          r.data_covariance.diagonal().template head<Dim>().cwiseMax(0.0).cwiseSqrt();
      j["data_hard_iron_sigma"] = std::vector<double>(ds.data(), ds.data() + Dim);
    } else {
      j["data_hard_iron_sigma"] = nullptr;
    }
  }
  if (s.spikes.computed) {
    const auto& t = s.spikes;
    j["spikes"] = {{"readings", t.readings}, {"count", t.count},       {"critical", t.critical},
                   {"threshold", t.threshold}, {"level", t.level},     {"scale", t.scale},
                   {"found", t.found()},       {"refitted", t.refitted}};
  } else {
    j["spikes"] = nullptr;
  }
  const bool known = r.ok() && r.covariance_known && r.covariance.allFinite();
  if (s.refined && r.ok()) {
    j["cost_initial"] = s.initial_cost;
    j["cost_final"] = s.final_cost;
    j["noise_sigma"] = std::isfinite(s.noise_sigma) ? nlohmann::json(s.noise_sigma) : nlohmann::json(nullptr);
  }
  if (!known) {
    j["hard_iron_sigma"] = nullptr;
    j["correction_sigma"] = nullptr;
    j["covariance"] = nullptr;
    return;
  }
  const auto hs = r.hard_iron_sigma();
  j["hard_iron_sigma"] = std::vector<double>(hs.data(), hs.data() + Dim);
  j["correction_sigma"] = matrix_json<Dim>(r.correction_sigma());
  nlohmann::json cov = nlohmann::json::array();
  for (int i = 0; i < r.covariance.rows(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (int k = 0; k < r.covariance.cols(); ++k) row.push_back(r.covariance(i, k));
    cov.push_back(row);
  }
  j["covariance"] = {{"layout", Dim == 3 ? (Model::kind == magcal::Model::Sphere ? "b_x b_y b_z s"
                                            : Model::kind == magcal::Model::AxisAligned
                                                ? "b_x b_y b_z A_xx A_yy A_zz"
                                                : "b_x b_y b_z A_xx A_yy A_zz A_xy A_xz A_yz")
                                         : (Model::kind == magcal::Model::Sphere ? "b_x b_y s"
                                            : Model::kind == magcal::Model::AxisAligned
                                                ? "b_x b_y A_xx A_yy"
                                                : "b_x b_y A_xx A_yy A_xy")},
                     {"matrix", cov}};
}

const char* axis_letter(int i) { return i == 0 ? "x" : (i == 1 ? "y" : "z"); }

template <int Dim, typename Model>
nlohmann::json candidate_json(const magcal::FitResult<double, Dim, Model>& r) {
  nlohmann::json j;
  j["status"] = magcal::to_string(r.status);
  j["reason_code"] = magcal::to_string(r.why().code);
  j["residual_rms"] = r.ok() ? nlohmann::json(r.residual_rms) : nlohmann::json(nullptr);
  j["refined"] = r.refinement.refined;
  j["cost"] = r.ok() && r.refinement.refined ? nlohmann::json(r.refinement.final_cost)
                                             : nlohmann::json(nullptr);
  return j;
}

nlohmann::json test_json(const magcal::ModelTest<double>& t) {
  nlohmann::json j;
  j["computed"] = t.computed;
  j["f_statistic"] = t.computed ? nlohmann::json(t.statistic) : nlohmann::json(nullptr);
  j["critical"] = t.critical;
  j["extra_parameters"] = t.extra_parameters;
  j["level"] = t.level;
  j["variance_ratio"] = t.inflation;
  j["shift"] = t.shift_computed ? nlohmann::json(t.shift) : nlohmann::json(nullptr);
  j["shift_critical"] = t.shift_computed ? nlohmann::json(t.shift_critical) : nlohmann::json(nullptr);
  j["log_bayes_factor"] = t.evidence_computed ? nlohmann::json(t.log_bayes_factor) : nlohmann::json(nullptr);
  j["significant"] = t.significant();
  return j;
}

}  // namespace

std::string format_short(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

template <int Dim>
nlohmann::json matrix_json(const Eigen::Matrix<double, Dim, Dim>& m) {
  nlohmann::json rows = nlohmann::json::array();
  for (int i = 0; i < Dim; ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (int k = 0; k < Dim; ++k) row.push_back(m(i, k));
    rows.push_back(row);
  }
  return rows;
}

template <int Dim, typename Model>
nlohmann::json result_json(const magcal::FitResult<double, Dim, Model>& r) {
  nlohmann::json j;
  j["status"] = magcal::to_string(r.status);
  j["reason"] = r.reason();
  j["reason_code"] = magcal::to_string(r.why().code);
  j["model"] = magcal::to_string(Model::kind);
  j["dim"] = Dim;
  j["samples"] = r.samples;
  if (!r.ok()) {
    for (const char* key : {"hard_iron", "correction", "scale_factors", "field", "residual_rms",
                            "residual_max"})
      j[key] = nullptr;
    j["coverage"] = std::isfinite(r.coverage) ? nlohmann::json(r.coverage) : nlohmann::json(nullptr);
    refinement_json<Dim>(r, j);
    return j;
  }
  const auto& cal = r.calibration;
  j["hard_iron"] = std::vector<double>(cal.hard_iron().data(), cal.hard_iron().data() + Dim);
  j["correction"] = matrix_json<Dim>(cal.correction());
  const auto sf = cal.scale_factors();
  j["scale_factors"] = std::vector<double>(sf.data(), sf.data() + Dim);
  j["field"] = r.field_strength;
  j["residual_rms"] = r.residual_rms;
  j["residual_max"] = r.residual_max;
  j["coverage"] = r.coverage;
  refinement_json<Dim>(r, j);
  return j;
}

/// The diagnostics of an Ok fit as JSON, warnings with their numbers and, for a unit
/// mismatch, the unit the data are probably in.
template <int Dim>
nlohmann::json diagnostics_json(const magcal::Diagnostics<double, Dim>& d, double field,
                                const std::string& field_source, const std::string& unit) {
  nlohmann::json j;
  j["cells_visited"] = d.cells_visited;
  j["cells_total"] = d.cells_total;
  j["cell_fraction"] = d.cell_fraction;
  j["sides_visited"] = d.sides_visited;
  j["sides_total"] = 2 * Dim;
  j["noise_sigma"] = d.noise_sigma;
  j["radius"] = d.radius;
  if (d.bound_ok) {
    j["hard_iron_sigma_crlb"] = std::vector<double>(d.hard_iron_sigma.data(), d.hard_iron_sigma.data() + Dim);
    j["fisher_condition"] = d.information_condition;  // of the unit-diagonal Fisher information
    j["weakest_direction"] = std::vector<double>(d.weakest_direction.data(), d.weakest_direction.data() + Dim);
    j["weakest_sigma"] = d.weakest_sigma;
    j["advice"] = Dim == 3 ? std::string("rotate about ") + axis_letter(d.rotate_about_axis) +
                                 " to excite " + axis_letter(d.weakest_axis)
                           : std::string("swing the sensor through a wider arc of heading");
  } else {
    j["hard_iron_sigma_crlb"] = nullptr;
  }
  nlohmann::json warnings = nlohmann::json::array();
  for (magcal::Warning w : magcal::kAllWarnings) {
    if (!d.has(w)) continue;
    nlohmann::json x;
    x["code"] = magcal::to_string(w);
    char buf[320];
    switch (w) {
      case magcal::Warning::UnitMismatch: {
        // The data's radius against the field: which unit would make them agree?
        std::snprintf(buf, sizeof buf,
                      "the data's own radius is %.4g against a field of %.6g: a factor of %.3g",
                      d.radius, field, d.unit_ratio);
        std::string text = buf;
        const double per_unit = nanotesla_per_unit_or_one(unit) / d.unit_ratio;
        const char* best = nullptr;
        double best_err = 0.3;  // within a factor of 2
        for (const char* u : {"nT", "uT", "mG", "G", "T"}) {
          const double err = std::abs(std::log10(nanotesla_per_unit_or_one(u) / per_unit));
          if (err < best_err) {
            best = u;
            best_err = err;
          }
        }
        if (best && field_source != "given" && field_source != "estimated") {
          text += std::string("; the data look like ") + best + " (|h| about " + format_short(d.radius) +
                  "): pass --unit " + best;
        } else if (best) {
          text += std::string("; the data look like ") + best +
                  " while the field is in " + unit + ": give the field in the data's unit";
        }
        x["message"] = text;
        x["ratio"] = d.unit_ratio;
        break;
      }
      case magcal::Warning::SidesMissing:
        std::snprintf(buf, sizeof buf, "the field pointed through %d of the %d faces of the cube",
                      d.sides_visited, 2 * Dim);
        x["message"] = buf;
        break;
      case magcal::Warning::LowCoverage:
        std::snprintf(buf, sizeof buf, "the field visited %d of %d equal-area cells (%.0f%%)",
                      d.cells_visited, d.cells_total, 100.0 * d.cell_fraction);
        x["message"] = buf;
        break;
      case magcal::Warning::WeakDirection:
        std::snprintf(buf, sizeof buf,
                      "the hard iron is determined to %.3g (1-sigma, Cramer-Rao) along the "
                      "least-excited direction, %.2g%% of the field",
                      d.weakest_sigma, 100.0 * d.weakest_sigma / field);
        x["message"] = buf;
        break;
      case magcal::Warning::ResidualLarge:
        std::snprintf(buf, sizeof buf, "RMS residual %.3g is %.2g%% of the field", d.residual_rms,
                      100.0 * d.residual_rms / field);
        x["message"] = buf;
        break;
      default:
        x["message"] = std::string("acceptance check failed: ") + magcal::to_string(w);
        break;
    }
    warnings.push_back(x);
  }
  j["warnings"] = warnings;
  return j;
}

double milligauss_per_unit(const std::string& unit) {
  if (unit == "nT") return 0.01;
  if (unit == "uT") return 10.0;
  if (unit == "mG") return 1.0;
  if (unit == "G") return 1000.0;
  if (unit == "T") return 1.0e7;
  return 0.0;
}

nlohmann::json quality_json(const magcal::Quality<double>& q) {
  auto number = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  nlohmann::json gates = nlohmann::json::array();
  for (const auto& g : q.gates) {
    nlohmann::json x;
    x["name"] = g.name();
    x["value"] = g.evaluated ? number(g.value) : nlohmann::json(nullptr);
    if (g.has_lower() && g.has_upper())
      x["limit"] = {g.lower, g.upper};
    else
      x["limit"] = g.has_lower() ? number(g.lower) : number(g.upper);
    x["bound"] = g.bound();
    x["unit"] = magcal::to_string(g.unit);
    x["pass"] = g.pass;
    x["hard"] = g.hard;
    x["evaluated"] = g.evaluated;
    if (!g.pass) x["meaning"] = magcal::describe_failure(g.id);
    gates.push_back(x);
  }
  return {{"verdict", magcal::to_string(q.verdict)},
          {"hard_failures", q.failures(true)},
          {"soft_failures", q.failures(false)},
          {"gates", gates}};
}

std::vector<std::string> quality_messages(const nlohmann::json& quality) {
  std::vector<std::string> out;
  auto text = [](const nlohmann::json& v, const std::string& unit) {
    std::string s = v.is_number() ? format_short(v.get<double>()) : std::string("unknown");
    return unit.empty() || !v.is_number() ? s : s + " " + unit;
  };
  for (const auto& g : quality["gates"]) {
    if (g["pass"].get<bool>()) continue;
    const std::string unit = g["unit"].get<std::string>();
    const std::string bound = g["bound"].get<std::string>();
    std::string line = "gate " + g["name"].get<std::string>() + " failed (" +
                       (g["hard"].get<bool>() ? "hard" : "soft") + "): " + text(g["value"], unit);
    if (bound == "range")
      line += ", limits " + text(g["limit"][0], "") + " to " + text(g["limit"][1], unit);
    else
      line += std::string(bound == "min" ? ", at least " : ", at most ") + text(g["limit"], unit);
    out.push_back(line + "; " + g["meaning"].get<std::string>());
  }
  if (!out.empty())
    out.push_back("quality: " + quality["verdict"].get<std::string>() + " (" +
                  std::to_string(quality["hard_failures"].get<int>()) + " hard, " +
                  std::to_string(quality["soft_failures"].get<int>()) + " soft gate(s) failed)");
  return out;
}

template <int Dim>
nlohmann::json model_choice_json(const magcal::AutoFitResult<double, Dim>& r) {
  const bool refined = r.axis.refinement.refined && r.full.refinement.refined;
  auto finite_or_null = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  nlohmann::json j = {
      {"criterion", refined ? "F tests on the refined (maximum-likelihood) costs: soft iron at 1% / sqrt(hard-iron variance ratio) with the shift test, scale factors at 5%"
                            : "F tests on the geometric residuals: soft iron at 1%, scale factors at 5%"},
      {"candidates",
       {{"sphere", candidate_json<Dim>(r.sphere)},
        {"axis", candidate_json<Dim>(r.axis)},
        {"full", candidate_json<Dim>(r.full)}}},
      {"axis_vs_sphere", test_json(r.axis_vs_sphere)},
      {"full_vs_axis", test_json(r.full_vs_axis)},
      {"full_vs_sphere", test_json(r.full_vs_sphere)}};
  if (r.criterion == magcal::ModelCriterion::Evidence) {
    j["criterion"] = "Laplace-approximated evidence of the MAP fits (physical prior); a richer model needs a log Bayes factor above the margin";
    j["log_evidence"] = {{"sphere", finite_or_null(r.log_evidence[0])}, {"axis", finite_or_null(r.log_evidence[1])},
                         {"full", finite_or_null(r.log_evidence[2])}};
    j["model_weight"] = {{"sphere", r.model_weight[0]}, {"axis", r.model_weight[1]}, {"full", r.model_weight[2]}};
    j["hard_iron_widened"] = r.hard_iron_widened;
  }
  return j;
}

#define MAGCAL_CLI_FIT_JSON(Dim)                                                                   \
  template nlohmann::json matrix_json<Dim>(const Eigen::Matrix<double, Dim, Dim>&);                \
  template nlohmann::json result_json<Dim, magcal::model::Sphere>(                                 \
      const magcal::FitResult<double, Dim, magcal::model::Sphere>&);                               \
  template nlohmann::json result_json<Dim, magcal::model::Axis>(                                   \
      const magcal::FitResult<double, Dim, magcal::model::Axis>&);                                 \
  template nlohmann::json result_json<Dim, magcal::model::Full>(                                   \
      const magcal::FitResult<double, Dim, magcal::model::Full>&);                                 \
  template nlohmann::json diagnostics_json<Dim>(const magcal::Diagnostics<double, Dim>&, double,   \
                                                const std::string&, const std::string&);           \
  template nlohmann::json model_choice_json<Dim>(const magcal::AutoFitResult<double, Dim>&);
MAGCAL_CLI_FIT_JSON(2)
MAGCAL_CLI_FIT_JSON(3)
#undef MAGCAL_CLI_FIT_JSON

}  // namespace magcal_cli
