// magcal CLI: the reference field from a place and a date (issue 3), shared by `magcal field`
// and `magcal fit --location/--date/--field-model/--unit`. Needs magcal::geomag; the CLI compiles
// this only when the build defines MAGCAL_HAVE_GEOMAG (see the wiring note in cmd_field.cpp).
//
// Conventions, as on the command line:
//   --location LAT,LON,ALT_M   geodetic latitude and longitude in degrees (WGS84), height in metres
//                              above the WGS84 ellipsoid; e.g. "48.85,2.35,35"
//   --date YYYY-MM-DD          UTC calendar date, evaluated at 0h
//   --field-model igrf14|wmm2025   default igrf14
//   --magnetic-path DIR        model directory (else MAGCAL_MAGNETIC_PATH, install, build tree)
//   --unit uT|nT|G|mG          unit of the magnetometer data (fit only), default nT
#pragma once

#include <magcal/geomag/geomag.hpp>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <string>
#include <string_view>

namespace magcal_cli {

/// What the user asked for; strings as typed, validated by resolve_field().
struct FieldOptions {
  std::string location;       ///< "LAT,LON,ALT_M"; empty: no location given
  std::string date;           ///< "YYYY-MM-DD"
  std::string model = "igrf14";
  std::string magnetic_path;  ///< explicit model directory, optional
};

/// A resolved request: the inputs in numbers and the field there.
struct ResolvedField {
  double latitude = 0, longitude = 0, height = 0;  ///< degrees, degrees, metres (WGS84)
  double decimal_year = 0;                         ///< UTC
  magcal::FieldModel model = magcal::FieldModel::Igrf14;
  magcal::ReferenceField field;                    ///< nT and degrees, north-east-down
};

/// Adds --location, --date, --field-model and --magnetic-path to `cmd`, bound to `opt`.
/// --location and --date need each other.
inline void add_field_options(CLI::App& cmd, FieldOptions& opt) {
  auto* loc = cmd.add_option("--location", opt.location,
                             "LAT,LON,ALT_M: geodetic degrees and metres above the WGS84 ellipsoid");
  auto* date = cmd.add_option("--date", opt.date, "YYYY-MM-DD (UTC) of the reference field");
  loc->needs(date);
  date->needs(loc);
  cmd.add_option("--field-model", opt.model, "igrf14 (default) or wmm2025")
      ->check(CLI::IsMember({"igrf14", "wmm2025"}));
  cmd.add_option("--magnetic-path", opt.magnetic_path,
                 "directory of the model files (default: $MAGCAL_MAGNETIC_PATH, then the "
                 "installed data)");
}

/// Parses "LAT,LON,ALT_M" (three finite numbers, commas, no other text). The ranges are checked
/// by the model (latitude [-90, 90], longitude [-180, 360], height within the model's limits).
inline magcal::GeomagResult<ResolvedField> parse_location(std::string_view text) {
  using R = magcal::GeomagResult<ResolvedField>;
  double v[3] = {0, 0, 0};
  std::string s(text);
  const char* p = s.c_str();
  for (int i = 0; i < 3; ++i) {
    errno = 0;
    char* end = nullptr;
    v[i] = std::strtod(p, &end);
    const char expected = i < 2 ? ',' : '\0';
    if (end == p || errno != 0 || !std::isfinite(v[i]) || *end != expected)
      return R::failure(magcal::GeomagStatus::InvalidLatitude,
                        "--location must be LAT,LON,ALT_M (degrees, degrees, metres), got '" + s +
                            "'");
    p = end + 1;
  }
  ResolvedField r;
  r.latitude = v[0];
  r.longitude = v[1];
  r.height = v[2];
  return R::success(r);
}

/// Parses the options and evaluates the model. Every failure (syntax, range, missing model
/// files) comes back with a message fit for the terminal.
inline magcal::GeomagResult<ResolvedField> resolve_field(const FieldOptions& opt) {
  using R = magcal::GeomagResult<ResolvedField>;
  const std::optional<magcal::FieldModel> model = magcal::parse_field_model(opt.model);
  if (!model)
    return R::failure(magcal::GeomagStatus::ModelUnavailable,
                      "--field-model must be igrf14 or wmm2025, got '" + opt.model + "'");
  R parsed = parse_location(opt.location);
  if (!parsed) return parsed;
  ResolvedField r = parsed.value();
  const auto date = magcal::parse_date(opt.date);
  if (!date) return R::failure(date.status(), date.message());
  r.decimal_year = magcal::decimal_year(*date).value();
  r.model = *model;
  const auto ref = magcal::MagneticReference::load(*model, opt.magnetic_path);
  if (!ref) return R::failure(ref.status(), ref.message());
  const auto f = ref->field(r.latitude, r.longitude, r.height, r.decimal_year);
  if (!f) return R::failure(f.status(), f.message());
  r.field = f.value();
  return R::success(r);
}

/// nT per unit of the magnetometer data: "uT" 1000, "nT" 1, "G" 1e5 (1 gauss = 1e-4 T),
/// "mG" 100, "T" 1e9; nullopt for anything else.
inline std::optional<double> nanotesla_per_unit(std::string_view unit) noexcept {
  if (unit == "nT") return 1.0;
  if (unit == "uT") return 1000.0;
  if (unit == "G") return 1.0e5;
  if (unit == "mG") return 100.0;
  if (unit == "T") return 1.0e9;
  return std::nullopt;
}

/// The reference strength for a fit, in the data's unit: the total intensity F for a 3-axis fit
/// (dim 3), the horizontal intensity H for a level 2-axis fit (dim 2). `unit` as for
/// nanotesla_per_unit(); nullopt if the unit is unknown or dim is not 2 or 3.
inline std::optional<double> reference_strength(const ResolvedField& r, int dim,
                                                std::string_view unit) noexcept {
  const std::optional<double> scale = nanotesla_per_unit(unit);
  if (!scale || (dim != 2 && dim != 3)) return std::nullopt;
  return (dim == 3 ? r.field.total : r.field.horizontal) / *scale;
}

/// JSON for `magcal field`: north, east, down, total, horizontal (nT), declination, inclination
/// (degrees), plus the request (model, latitude, longitude, height_m, decimal_year).
inline nlohmann::json field_to_json(const ResolvedField& r) {
  nlohmann::json j;
  j["north"] = r.field.north;
  j["east"] = r.field.east;
  j["down"] = r.field.down;
  j["total"] = r.field.total;
  j["horizontal"] = r.field.horizontal;
  j["declination"] = r.field.declination;
  j["inclination"] = r.field.inclination;
  j["model"] = magcal::to_string(r.model);
  j["latitude"] = r.latitude;
  j["longitude"] = r.longitude;
  j["height_m"] = r.height;
  j["decimal_year"] = r.decimal_year;
  return j;
}

/// `magcal field`: prints field_to_json() on stdout; on error prints "magcal field: <reason>" on
/// stderr and returns 1. Defined in cmd_field.cpp.
int run_field(const FieldOptions& opt);

/// Adds the `field` subcommand to `app`; it calls run_field() and stores the exit code in
/// `*exit_code` (the caller returns it after app.parse()). Defined in cmd_field.cpp.
CLI::App* add_field_command(CLI::App& app, int* exit_code);

}  // namespace magcal_cli
