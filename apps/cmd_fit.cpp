// magcal fit [--dim 2|3] [--field R | --location LAT,LON,ALT_M --date YYYY-MM-DD
//            [--field-model igrf14|wmm2025] [--unit uT|nT|G|mG|T]] [--columns mx,my,mz]
//            [--window T0,T1|auto|all] [--model sphere|axis|full|auto] [--no-refine]
//            [--robust auto|none|huber|cauchy] [--prior physical|none] [--accept strict|warn]
//            [--strict] [--output F] [--plot F.svg]
//            [--accel AX,AY,AZ|auto [--gyro GX,GY,GZ|auto [--no-joint]] [--time T]]
//            [--attitude QW,QX,QY,QZ|ROLL,PITCH,YAW|auto [--current C] [--temperature T]
//             [--field-ned N,E,D] [--attitude-sigma DEG] [--fit-yaw-offset]] (fit_vector.hpp)
//            [--instance N] [--when CONDITION] [--export FIRMWARE [--export-output F]]
//            FILE.csv|FILE.ulg|FILE.bin|FILE.log|-
// A PX4 ULog or ArduPilot DataFlash log is recognised by its first bytes (log_input.hpp) and its
// magnetometer --instance N fitted; its GPS gives the reference field's place and date.
// Without --columns the field columns are found by their common names (csv.hpp), and a unit
// suffix in their names (mx_uT) is the data's unit.
// Fits a calibration model by the two-step estimator (batch QR), refines it by maximum
// likelihood (refine.hpp) unless --no-refine, and prints one JSON object. The fit's acceptance
// gates (quality.hpp) are in its "quality"; a failed hard gate exits 3 under --accept strict.
//
// The command: its options (add_fit_command) and run_fit's steps, in order: the arguments'
// own checks, the log's rows (the window, the unit), the reference field, the fit, the
// alignment and the joint refinement (fit_alignment.cpp), the JSON's description of the input, the plot, the output.
// The JSON of the results is written by fit_json.cpp.
#include "commands.hpp"
#include "calibration_file.hpp"
#include "csv.hpp"
#include "fit_alignment.hpp"
#include "fit_json.hpp"
#include "fit_vector.hpp"
#include "log_input.hpp"
#include "plot_svg.hpp"

#ifdef MAGCAL_HAVE_GEOMAG
#include "geomag_cli.hpp"
#endif

#include <magcal/magcal.hpp>
#include <magcal/fit/segments.hpp>
#include "magcal_instances.hpp"  // the fits and diagnostics, compiled once (instances/)

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace magcal_cli {
namespace {

struct FitArgs {
  std::string file;
  int dim = 3;
  std::string model = "auto";
  std::optional<double> field;
  std::string columns;
  std::string window;
  std::string output;
  std::string plot;  // --plot FILE.svg
  std::string unit = "nT";
  bool unit_given = false;  // --unit on the command line (else a column name's unit, else nT)
  std::string accept = "strict";  // --accept: strict (a failed hard gate exits 3) or warn
  bool strict = false;
  bool no_refine = false;
  std::string robust = "auto";
  std::string prior = "physical";
  double min_coverage = 0.05;
  std::string accel;  // AX,AY,AZ: align the magnetometer to the accelerometer (alignment.hpp)
  std::string gyro;   // GX,GY,GZ (rad/s): carry gravity through the motion, estimate the delay
  std::string time;   // the time column (s) for --gyro; default t or t_s
  bool no_joint = false;  // --no-joint: the sequential alignment only (joint.hpp not run)
  int instance = 0;       // --instance: the magnetometer of a log
  int threads = 0;        // --threads: RefineOptions::threads (0: the machine's)
  std::string when;       // --when: the rows where a condition holds (log_input.hpp)
  FitExport export_to;    // --export: the parameters written at the end (cmd_export.cpp)
  VectorRequest vector;   // --attitude ...: the vector fit (fit_vector.cpp)
#ifdef MAGCAL_HAVE_GEOMAG
  FieldOptions where;
#endif
};

int usage_error(const std::string& message) {
  std::cerr << "magcal fit: " << message << '\n';
  return kExitUsage;
}

struct FitContext {
  magcal::TwoStepOptions<double> options;
  bool refine = true;
  magcal::RefineOptions<double> refinement;
  bool detect_spikes = true;  // --robust auto: AutoOptions::spikes
  std::string field_source;
  std::string unit;
  magcal::QualityOptions<double> quality;  // the gates' limits (the unit when it is known)
  Fit3* kept = nullptr;  // where the 3-D fit's result is kept for the joint refinement
};

/// Keeps a 3-D fit's result in `c.kept` (when set); a 2-D one has no joint refinement.
template <int Dim, typename Model>
void keep_fit(const magcal::FitResult<double, Dim, Model>& r, const FitContext& c) {
  if constexpr (Dim == 3) {
    if (c.kept) *c.kept = r;
  } else {
    (void)r;
    (void)c;
  }
}

template <int Dim, typename Model>
nlohmann::json fit_model(const Eigen::Ref<const Eigen::Matrix<double, Dim, Eigen::Dynamic>>& h,
                         const FitContext& c, bool& ok) {
  magcal::AutoOptions<double> opt;
  opt.fit = c.options;
  opt.refine = c.refine;
  opt.refinement = c.refinement;
  opt.spikes.detect = c.detect_spikes;
  const auto r = magcal::model_fit<Model, double, Dim>(h, opt);
  ok = r.ok();
  keep_fit<Dim>(r, c);
  nlohmann::json j = result_json<Dim>(r);
  const auto d = magcal::diagnose<Model>(r, h);
  if (r.ok()) j["diagnostics"] = diagnostics_json<Dim>(d, r.field_strength, c.field_source, c.unit);
  j["quality"] = quality_json(magcal::assess(r, d, h, c.quality));
  return j;
}

template <int Dim>
nlohmann::json fit_auto(const Eigen::Ref<const Eigen::Matrix<double, Dim, Eigen::Dynamic>>& h,
                        const FitContext& c, bool& ok) {
  magcal::AutoOptions<double> opt;
  opt.fit = c.options;
  opt.refine = c.refine;
  opt.refinement = c.refinement;
  opt.spikes.detect = c.detect_spikes;
  opt.quality = c.quality;
  const auto r = magcal::auto_fit<double, Dim>(h, opt);
  ok = r.ok();
  r.visit([&c](const auto& x) { keep_fit<Dim>(x, c); });
  nlohmann::json j = r.visit([](const auto& x) { return result_json<Dim>(x); });
  j["model_choice"] = model_choice_json<Dim>(r);
  if (r.ok())
    j["diagnostics"] = diagnostics_json<Dim>(r.diagnostics,
                                             r.visit([](const auto& x) { return x.field_strength; }),
                                             c.field_source, c.unit);
  j["quality"] = quality_json(r.quality);
  return j;
}

/// The models `--model` names, one row each.
template <int Dim>
nlohmann::json fit_samples(const std::vector<double>& values, const std::string& model,
                           const FitContext& c, bool& ok) {
  const Eigen::Index n = static_cast<Eigen::Index>(values.size() / Dim);
  const Eigen::Map<const Eigen::Matrix<double, Dim, Eigen::Dynamic>> h(values.data(), Dim, n);
  if (model == "sphere") return fit_model<Dim, magcal::model::Sphere>(h, c, ok);
  if (model == "axis") return fit_model<Dim, magcal::model::Axis>(h, c, ok);
  if (model == "full") return fit_model<Dim, magcal::model::Full>(h, c, ok);
  return fit_auto<Dim>(h, c, ok);
}

/// `--window auto` (the default when the log has a time column): the calibration window that
/// segments.hpp finds, the rows outside it dropped from `loaded`. Fills `window` (the JSON
/// object: source auto, t0, t1, samples, segments). A time column that does not increase is an
/// error for an explicit `--window auto` and a warning otherwise (then all rows are used, as
/// when no segment's fit is Ok).
std::string auto_window(const FitArgs& a, int dim, bool log, LoadedSamples& loaded, nlohmann::json& window) {
  const bool asked = a.window == "auto";
  const auto tcol = a.time.empty() ? time_column(loaded.table) : column_index(loaded.table, a.time);
  window = {{"source", "all"}};
  if (!a.time.empty() && !tcol) return "--time: no column named '" + a.time + "' in the header";
  if (!tcol) {
    if (asked) return "--window auto needs a time column (seconds): t, t_s, or --time NAME";
    return {};
  }
  const std::size_t n = loaded.rows.size();
  Eigen::VectorXd time;
  read_times(loaded.table, *tcol, loaded.rows, time);  // segments.hpp says what is wrong with them
  const auto fallback = [&](const std::string& why) -> std::string {
    if (asked && why.find("increase") != std::string::npos) return "--window auto: " + why;
    std::cerr << "magcal fit: warning: --window auto: " << why << "; all rows used\n";
    window["auto_reason"] = why;
    return {};
  };
  if (n < 2) return fallback("fewer than 2 rows");
  magcal::SegmentResult w;
  magcal::TwoStepOptions<double> fit_options;  // the segments' fits accept what the fit will
  fit_options.min_coverage = a.min_coverage;
  if (dim == 3)
    w = magcal::calibration_window<double, 3>(
        Eigen::Map<const Eigen::Matrix3Xd>(loaded.values.data(), 3, static_cast<Eigen::Index>(n)), time, {},
        fit_options);
  else
    w = magcal::calibration_window<double, 2>(
        Eigen::Map<const Eigen::Matrix2Xd>(loaded.values.data(), 2, static_cast<Eigen::Index>(n)), time, {},
        fit_options);
  if (!w.ok()) {
    std::string why = w.reason;
    // A flight log's times are seconds: readings too sparse for the windows are the logger's
    // rate, not a unit (segments.hpp asks about the unit, as a CSV's times may be ms).
    const std::string unit_question = ": are the times in seconds?";
    const auto at = why.find(unit_question);
    if (log && at != std::string::npos)
      why = why.substr(0, at) + ": the magnetometer was logged at a low rate (the log's times are seconds)";
    if (w.status == magcal::Status::Degenerate && why.find("increase") != std::string::npos)
      why += " (column '" + loaded.table.header[*tcol] + "')";
    return fallback(why);
  }
  nlohmann::json segments = nlohmann::json::array();
  for (const auto& s : w.segments)
    segments.push_back({{"t0", s.t0}, {"t1", s.t1}, {"samples", s.end - s.begin},
                        {"turn_deg", s.turn_deg}, {"fit_ok", s.fit_ok}, {"chosen", s.chosen}});
  window = {{"source", "auto"}, {"t0", w.t0}, {"t1", w.t1}, {"samples", w.end - w.begin},
            {"segments", segments}};
  if (w.end - w.begin < static_cast<std::int64_t>(n))
    std::cerr << "magcal fit: --window auto: fitting the " << (w.end - w.begin) << " of " << n
              << " rows with t in [" << format_short(w.t0) << ", " << format_short(w.t1)
              << "] s (one distortion, the most motion; --window all for every row)\n";
  const auto b = static_cast<std::size_t>(w.begin), e = static_cast<std::size_t>(w.end);
  const auto d = static_cast<std::size_t>(dim);
  loaded.rows = std::vector<std::size_t>(loaded.rows.begin() + static_cast<std::ptrdiff_t>(b),
                                         loaded.rows.begin() + static_cast<std::ptrdiff_t>(e));
  loaded.values = std::vector<double>(loaded.values.begin() + static_cast<std::ptrdiff_t>(b * d),
                                      loaded.values.begin() + static_cast<std::ptrdiff_t>(e * d));
  return {};
}

/// The checks of the arguments alone, before the log is read. Returns an empty string or a
/// usage error.
std::string check_arguments(const FitArgs& a) {
  if (a.field && !(std::isfinite(*a.field) && *a.field > 0))
    return "--field must be a positive, finite field strength (got " + std::to_string(*a.field) + ")";
  if (!(a.min_coverage >= 0 && a.min_coverage < 1)) return "--min-coverage must lie in [0, 1)";
  if (!a.gyro.empty() && a.accel.empty()) return "--gyro needs --accel";
  if (!a.accel.empty() && a.dim != 3) return "--accel needs a 3-axis fit (--dim 3)";
  if (!a.plot.empty() && !(a.plot.size() > 4 && a.plot.compare(a.plot.size() - 4, 4, ".svg") == 0))
    return "--plot writes SVG: name a FILE.svg (a PNG: python -m pymagcal fit --plot FILE.png)";
  return {};
}

/// What the fit reads: the log's rows in the window, the window's JSON and the data's unit.
struct FitInput {
  LoadedSamples loaded;
  std::optional<double> t0, t1;  // --window T0,T1
  nlohmann::json window = {{"source", "all"}};
  std::string unit;
  InputDescription description;  // the log's format, magnetometer and position (CSV: none)
  bool unit_known = false;  // --unit given or a column name's suffix (else nT is assumed)
};

/// Reads the log: the field columns (named by --columns, else found by their common names,
/// csv.hpp), the rows of the window (given, auto or all) and the unit. Returns an empty string
/// or a usage error.
std::string read_input(const FitArgs& a, FitInput& in) {
  std::vector<std::string> names;
  if (!a.columns.empty()) names = split_list(a.columns);
  if (!a.columns.empty() && static_cast<int>(names.size()) != a.dim)
    return "--columns must name " + std::to_string(a.dim) + " columns for --dim " + std::to_string(a.dim);
  if (!a.window.empty() && a.window != "auto" && a.window != "all") {
    const auto parts = split_list(a.window);
    double v0 = 0, v1 = 0;
    if (parts.size() != 2 || !parse_number(parts[0], v0) || !parse_number(parts[1], v1) ||
        !std::isfinite(v0) || !std::isfinite(v1) || v1 < v0)
      return "--window must be T0,T1 with finite T0 <= T1 (got '" + a.window + "')";
    in.t0 = v0;
    in.t1 = v1;
  }

  SampleSelection selection;
  selection.columns = names;
  selection.find_dim = a.dim;
  selection.t0 = in.t0;
  selection.t1 = in.t1;
  selection.strict = a.strict;
  LoadedSamples& loaded = in.loaded;
  std::string error;
  LogOptions log_options;
  log_options.instance = a.instance;
  if (a.unit_given) log_options.unit = a.unit;
  RowCondition when;
  if (!a.when.empty() && !when.parse(a.when, error)) return error;
  if (!a.when.empty()) log_options.when = &when;
  if (!load_input(a.file, selection, log_options, loaded, in.description, error)) return error;
  if (in.t0) {
    in.window = {{"source", "given"}, {"t0", *in.t0}, {"t1", *in.t1}, {"samples", loaded.rows.size()}};
  } else if (a.window != "all") {
    const std::string why = auto_window(a, a.dim, in.description.format != LogFormat::Csv, loaded, in.window);
    if (!why.empty()) return why;
  }
  // The unit a column name carries (mx_uT) is the data's unit unless --unit says otherwise.
  in.unit = a.unit;
  in.unit_known = a.unit_given || !loaded.unit.empty();
  if (!loaded.unit.empty()) {
    if (a.unit_given && a.unit != loaded.unit)
      return "--unit " + a.unit + " but the columns' names say " + loaded.unit + " (" + loaded.names[0] + ")";
    in.unit = loaded.unit;
  }
  if (loaded.skipped > 0)
    std::cerr << "magcal fit: warning: skipped " << loaded.skipped
              << " row(s) with NaN or Inf in the field columns (first at line "
              << loaded.first_skipped_line << ")\n";
  return {};
}

/// The reference field strength: given, from a model at a place and date, or estimated.
struct ReferenceField {
  std::optional<double> strength;
  nlohmann::json source;  // "given", "estimated" or the field model's name
  nlohmann::json model;   // the model's field at the place (null without one)
};

/// Fills `f` from --field or --location (in the data's `unit`). Returns an empty string or a
/// usage error.
std::string reference_field(const FitArgs& a, const std::string& unit, const InputDescription& log,
                            ReferenceField& f) {
  f.strength = a.field;
  f.source = a.field ? "given" : "estimated";
  // A log's GPS position and date stand in for --location and --date; its failures are warnings.
  const bool from_log = !a.field && log.location && log.date;
#ifdef MAGCAL_HAVE_GEOMAG
  if (!a.field && a.where.location.empty() && log.location && !log.date)
    std::cerr << "magcal fit: warning: the log's GPS has a position but no UTC date: the field is "
                 "estimated (give --location and --date for the model's)\n";
  if (!a.where.location.empty() || from_log) {
    if (a.field) return "--field and --location exclude each other";
    FieldOptions where = a.where;
    const bool logged = where.location.empty();
    if (logged) {
      where.location = *log.location;
      where.date = *log.date;
    }
    const auto resolved = resolve_field(where);
    if (!resolved && logged) {
      std::cerr << "magcal fit: warning: the field at the log's GPS position (" << where.location << ", "
                << where.date << "): " << resolved.message() << "; the field is estimated\n";
      return {};
    }
    if (!resolved) return resolved.message();
    const auto strength = reference_strength(resolved.value(), a.dim, unit);
    if (!strength) return "unknown --unit '" + unit + "' (uT, nT, G, mG or T)";
    if (!(*strength > 0)) return "the model's reference strength at that place is zero";
    f.strength = *strength;
    f.source = magcal::to_string(resolved->model);
    f.model = field_to_json(resolved.value());
    if (logged) f.model["from_log"] = true;
  }
#else
  (void)unit;
  if (from_log)
    std::cerr << "magcal fit: warning: built without GeographicLib: the field at the log's GPS "
                 "position is not computed (it is estimated; --field gives it)\n";
#endif
  return {};
}

/// The fit of the window's rows by the model --model names (auto: auto_fit's choice); `ok`
/// tells whether it is Ok, `kept` receives a 3-D fit's result. A given window that selects no
/// rows is reported as such.
nlohmann::json fit_rows(const FitArgs& a, const FitInput& in, const ReferenceField& f, bool& ok,
                        Fit3& kept) {
  FitContext context;
  context.kept = &kept;
  context.options.field_strength = f.strength;
  context.options.min_coverage = a.min_coverage;
  context.refine = !a.no_refine;
  if (a.prior == "physical") context.refinement.prior = magcal::RefinePrior<double>::physical();
  context.refinement.loss = a.robust == "huber"    ? magcal::Loss::Huber
                            : a.robust == "cauchy" ? magcal::Loss::Cauchy
                                                   : magcal::Loss::None;
  context.detect_spikes = a.robust == "auto";
  context.refinement.threads = a.threads;
  context.field_source = f.source.get<std::string>();
  context.unit = in.unit;
  if (in.unit_known) context.quality.milligauss_per_unit = milligauss_per_unit(in.unit);
  const std::vector<double>& values = in.loaded.values;
  nlohmann::json j = a.dim == 3 ? fit_samples<3>(values, a.model, context, ok)
                                : fit_samples<2>(values, a.model, context, ok);
  if (in.t0 && in.loaded.in_window == 0) {
    j["status"] = magcal::to_string(magcal::Status::TooFewSamples);
    j["reason"] = "the window [" + std::to_string(*in.t0) + ", " + std::to_string(*in.t1) +
                  "] selects no rows";
    j["reason_code"] = "empty_window";
  }
  return j;
}

/// What the fit was given, added to its JSON: the field's source, the unit, the columns, the
/// window and the rows.
void describe_input(const FitInput& in, const ReferenceField& f, nlohmann::json& j) {
  j["field_source"] = f.source;
  if (!f.model.is_null()) j["reference_field"] = f.model;
  j["unit"] = in.unit;
  j["columns"] = in.loaded.names;
  j["window"] = in.window;
  j["skipped_rows"] = in.loaded.skipped;
  j["rows"] = static_cast<std::int64_t>(in.loaded.table.row_count());
  if (!in.description.log.is_null()) j["log"] = in.description.log;
}

/// --plot FILE.svg: the locus before and after the fit `j` (when Ok). Returns an empty string
/// or a usage error.
std::string write_plot(const FitArgs& a, const FitInput& in, bool ok, const nlohmann::json& j) {
  PlotInput p;
  p.dim = a.dim;
  p.values = &in.loaded.values;
  p.calibrated = ok;
  if (ok) {
    for (int r = 0; r < a.dim; ++r) {
      p.hard_iron(r) = j["hard_iron"][std::size_t(r)].get<double>();
      for (int c = 0; c < a.dim; ++c) p.correction(r, c) = j["correction"][std::size_t(r)][std::size_t(c)].get<double>();
    }
    p.field = j["field"].get<double>();
  }
  p.unit = in.unit;
  p.title = (a.file == "-" ? std::string("<stdin>") : a.file) + ": model " +
            (j.contains("model") && j["model"].is_string() ? j["model"].get<std::string>() : std::string("-")) +
            ", " + std::to_string(in.loaded.values.size() / std::size_t(a.dim)) + " readings, status " +
            j["status"].get<std::string>();
  std::string why;
  if (!write_plot_svg(a.plot, p, why)) return why;
  return {};
}

int run_fit(FitArgs a) {
  std::string why = check_arguments(a);
  const bool vector = !a.vector.attitude.empty();
  if (why.empty() && vector) why = prepare_vector_fit(a.vector, a.dim, !a.accel.empty(), a.field, a.window);
  if (!why.empty()) return usage_error(why);
  FitInput in;
  why = read_input(a, in);
  if (!why.empty()) return usage_error(why);
  ReferenceField f;
  why = reference_field(a, in.unit, in.description, f);
  if (!why.empty()) return usage_error(why);

  bool ok = false;
  Fit3 kept;
  nlohmann::json j = fit_rows(a, in, f, ok, kept);
  if (vector) {  // the vector fit takes the place of the ellipsoid fit, kept in it for comparison
    why = vector_fit_json(a.vector, in.loaded, in.description, f.model, in.unit, j, ok);
    if (!why.empty()) return usage_error(why);
  }
  if (!a.accel.empty() && ok) {
    std::optional<double> expected_dip;
    if (!f.model.is_null()) expected_dip = f.model["inclination"].get<double>();
    why = add_alignment(ImuColumns{a.accel, a.gyro, a.time}, in.loaded, in.loaded.values, expected_dip,
                        kept, !a.no_joint, j);
    if (!why.empty()) return usage_error(why);
  }
  describe_input(in, f, j);
  if (!a.plot.empty()) {
    why = write_plot(a, in, ok, j);
    if (!why.empty()) return usage_error(why);
  }

  const std::string text = j.dump(2) + "\n";
  if (!a.output.empty()) {
    std::ofstream out(a.output, std::ios::binary);
    if (!(out << text)) return usage_error("cannot write '" + a.output + "'");
  }
  const bool exporting = !a.export_to.to.empty();
  if (!exporting || !a.export_to.output.empty()) std::cout << text;
  if (!ok && exporting) std::cerr << "magcal fit: the fit is not Ok: nothing exported\n";
  if (!ok) return kExitCannotCalibrate;
  if (vector) return exporting ? export_fit(a.export_to, j) : kExitOk;  // no acceptance gates
  // The failed gates, with their numbers, on stderr; a failed hard gate is exit 3 when strict.
  const auto& quality = j["quality"];
  for (const std::string& line : quality_messages(quality))
    std::cerr << "magcal fit: " << line << '\n';
  const bool rejected = quality["verdict"] == "reject";
  if (rejected && a.accept == "strict") {
    std::cerr << "magcal fit: rejected: a hard acceptance gate failed (--accept warn to accept "
                 "it anyway; the JSON's \"quality\" lists every gate)" << (exporting ? "; nothing exported\n" : "\n");
    return kExitCannotCalibrate;
  }
  return exporting ? export_fit(a.export_to, j) : kExitOk;
}

}  // namespace

CLI::App* add_fit_command(CLI::App& app, int* exit_code) {
  auto args = std::make_shared<FitArgs>();
  CLI::App* cmd = app.add_subcommand("fit", "Fit a calibration to a log of magnetometer readings");
  cmd->add_option("FILE", args->file,
                  "CSV file with a header line, PX4 ULog (.ulg) or ArduPilot DataFlash (.bin, "
                  "text .log), told apart by their first bytes ('-': standard input)")
      ->required();
  cmd->add_option("--instance", args->instance,
                  "the magnetometer of a ULog or DataFlash log (0, 1, ...; default 0): PX4 "
                  "sensor_mag's instance, ArduPilot MAG's I (or MAG2, MAG3)")
      ->check(CLI::Range(0, 255));
  cmd->add_option("--when", args->when,
                  "CONDITION: fit only the rows where it holds, MSG.Field OP NUMBER joined by and / "
                  "or, e.g. 'GPS.Spd > 3 and ATT.Roll < 30' (DataFlash), 'vehicle_gps_position.vel_m_s "
                  "> 3' (ULog) or a CSV column's name; before the window");
  add_fit_export_options(*cmd, args->export_to);
  cmd->add_option("--dim", args->dim, "2 (level two-axis pair) or 3 (triad); default 3")
      ->check(CLI::IsMember({2, 3}));
  cmd->add_option("--model", args->model,
                  "calibration model: sphere (offset and one scale), axis (offset and a scale "
                  "factor per axis), full (offset and symmetric soft iron), auto (the default: "
                  "the richest that fits significantly better)")
      ->check(CLI::IsMember({"sphere", "axis", "full", "auto"}));
  auto* field = cmd->add_option("--field", args->field,
                                "reference field strength in the data's unit (3-D: total "
                                "intensity, 2-D: horizontal); default: estimated with det(W) = 1");
  cmd->add_option("--columns", args->columns,
                  "field columns, e.g. mx,my,mz (default: found by their common names, mx, mag_x, "
                  "MagX, mx_uT, ..., the unit taken from a suffix)");
  cmd->add_option("--window", args->window,
                  "T0,T1: use rows whose t (or t_s) lies in [T0, T1]; auto (the default when the "
                  "log has a time column): the stretch of one distortion with the most motion, "
                  "cut where the field magnitude's level or spread jumps (segments.hpp; the "
                  "JSON lists the segments); all: every row");
  cmd->add_option("--output", args->output, "also write the JSON result to this file");
  cmd->add_option("--plot", args->plot,
                  "FILE.svg: draw the locus before and after and the cells of the sphere the "
                  "calibrated directions visit (the picture to check before trusting a fit)");
  cmd->add_flag("--no-refine", args->no_refine,
                "report the plain two-step fit, without the maximum-likelihood refinement (and "
                "so without sigmas)");
  cmd->add_option("--robust", args->robust,
                  "loss of the refinement: auto (the default: least squares, refitted with cauchy "
                  "when the residuals show spikes), none (least squares), huber or cauchy (a "
                  "robust start, then the loss)")
      ->check(CLI::IsMember({"auto", "none", "huber", "cauchy"}));
  cmd->add_option("--accept", args->accept,
                  "strict (the default): exit 3 when a hard acceptance gate fails (docs/guide/"
                  "quality.md); warn: print the failed gates on stderr and exit 0")
      ->check(CLI::IsMember({"strict", "warn"}));
  cmd->add_option("--prior", args->prior,
                  "prior of the refinement: physical (the default: scale factors about 1 with "
                  "sigma 0.1, off-diagonals sigma 0.1, hard iron sigma 2 field strengths; "
                  "docs/theory/refinement.md) or none (maximum likelihood)")
      ->check(CLI::IsMember({"physical", "none"}));
  cmd->add_option("--threads", args->threads,
                  "threads for the refinement's sums over the readings: 0 (the default) uses "
                  "every hardware thread, 1 none besides the main one; a log shorter than "
                  "16,384 readings a thread runs on fewer (the result differs only in rounding)")
      ->check(CLI::Range(0, std::numeric_limits<int>::max()));
  cmd->add_flag("--strict", args->strict, "refuse rows with NaN or Inf instead of skipping them");
  cmd->add_option("--accel", args->accel,
                  "AX,AY,AZ: accelerometer columns (or auto: found by their common names, ax, "
                  "acc_x, AccX, ax_mps2, ...); also fit the rotation of the calibrated "
                  "magnetometer into the accelerometer's frame (the correction becomes R W, model "
                  "aligned; with --location the place's dip guards it)");
  cmd->add_option("--gyro", args->gyro,
                  "GX,GY,GZ: gyroscope columns (rad/s; or auto: gx, gyro_x, GyroX, gx_radps, "
                  "gx_dps, ..., a deg/s suffix converted) with --accel: gravity at every sample "
                  "from the tilt smoother (tilt.hpp), and the magnetometer's delay estimated");
  cmd->add_flag("--no-joint", args->no_joint,
                "with --accel and --gyro: skip the joint refinement of the calibration, rotation "
                "and dip (joint.hpp) and keep the sequential alignment (the JSON then has no "
                "\"joint\" object)");
  cmd->add_option("--time", args->time,
                  "time column in seconds for --window auto and --gyro (default t or t_s)");
  add_vector_options(*cmd, args->vector);
  cmd->add_option("--min-coverage", args->min_coverage,
                  "smallest accepted spread ratio of the samples (default 0.05)");
  auto* unit = cmd->add_option("--unit", args->unit,
                               "unit of the data for --location: uT, nT, G, mG, T (default: the "
                               "columns' suffix, else nT)")
                   ->check(CLI::IsMember({"uT", "nT", "G", "mG", "T"}));
#ifdef MAGCAL_HAVE_GEOMAG
  add_field_options(*cmd, args->where);
  field->excludes(cmd->get_option("--location"));
#else
  (void)field;
#endif
  cmd->callback([args, exit_code, unit]() {
    args->unit_given = unit->count() > 0;
    *exit_code = run_fit(*args);
  });
  return cmd;
}

}  // namespace magcal_cli
