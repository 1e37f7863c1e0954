// magcal fit: the JSON object it prints, written from the library's results (a fit, its
// refinement and uncertainty, its diagnostics, auto_fit()'s candidates and tests). Only the
// writing: the command (cmd_fit.cpp) decides what is fitted and in what order.
//
// The templates are defined in fit_json.cpp and instantiated there for the models and
// dimensions the command fits (sphere, axis, full; 2-D and 3-D).
#pragma once

#include <magcal/magcal.hpp>

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace magcal_cli {

/// `v` printed with three significant digits ("%.3g"), for messages.
std::string format_short(double v);

/// A Dim x Dim matrix as an array of rows.
template <int Dim>
nlohmann::json matrix_json(const Eigen::Matrix<double, Dim, Dim>& m);

/// A fit: status, reason, the calibration (null when not Ok), what the refinement did and the
/// uncertainty it found.
template <int Dim, typename Model>
nlohmann::json result_json(const magcal::FitResult<double, Dim, Model>& r);

/// The diagnostics of an Ok fit as JSON, warnings with their numbers and, for a unit
/// mismatch, the unit the data are probably in. `field_source` is "given", "estimated" or the
/// field model's name; `unit` the data's unit.
template <int Dim>
nlohmann::json diagnostics_json(const magcal::Diagnostics<double, Dim>& d, double field,
                                const std::string& field_source, const std::string& unit);

/// A fit's acceptance gates (quality.hpp): the verdict, the counts of failed hard and soft gates,
/// and every gate with its name, value, limit (a number, or [min, max] for a range), unit, pass,
/// hard and evaluated (value null when not evaluated or unknown).
nlohmann::json quality_json(const magcal::Quality<double>& q);

/// One line per failed gate of `quality_json`'s object ("gate single_axis failed (hard): 2.9
/// deg, at least 8 deg"), then the verdict; nothing when every gate passed.
std::vector<std::string> quality_messages(const nlohmann::json& quality);

/// mGauss per unit of "nT", "uT", "mG", "G", "T" (the gates' absolute limits); 0 otherwise.
double milligauss_per_unit(const std::string& unit);

/// auto_fit()'s choice: the criterion, the three candidates and the F tests between them.
template <int Dim>
nlohmann::json model_choice_json(const magcal::AutoFitResult<double, Dim>& r);

}  // namespace magcal_cli
