// magcal heading --calibration cal.json [--columns mx,my,mz] (--accel AX,AY,AZ|auto | --level)
//                [--location LAT,LON,ALT_M --date YYYY-MM-DD] [--strict] [--instance N]
//                [--when CONDITION] FILE.csv|FILE.ulg|FILE.bin|FILE.log|-
// Writes FILE.csv to stdout with `heading_deg` appended: the magnetic heading of each row's
// calibrated field W (h - b), degrees east of magnetic north in [0, 360) (heading.hpp: NED,
// body x forward, y right, z down). A 2-axis calibration gives the level heading of eq. 1 of
// Gebre-Egziabher et al.; a 3-axis one is tilt-compensated with the accelerometer's specific
// force (--accel; the sensor at rest or at constant velocity) or taken as level (--level). With
// --location and --date, `true_heading_deg` is appended too: the magnetic heading plus the
// field model's declination there. Rows with NaN or Inf in the field columns are dropped, as
// apply drops them (--strict refuses them), and a calibrated value that overflows is an error,
// as in apply; a row whose heading is undefined (a zero or non-finite accelerometer reading, no
// horizontal field) keeps empty heading cells, counted on stderr. A ULog or DataFlash log is read
// as apply reads it (its magnetometer alone: --level, as its accelerometer is not read); its GPS
// stands in for --location and --date, as in fit.
#include "calibration_file.hpp"
#include "commands.hpp"
#include "csv.hpp"

#ifdef MAGCAL_HAVE_GEOMAG
#include "geomag_cli.hpp"
#endif

#include <magcal/attitude/heading.hpp>

#include <Eigen/Core>

#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace magcal_cli {
namespace {

struct HeadingArgs {
  std::string file;
  std::string calibration;
  std::string columns;
  std::string accel;
  bool level = false;
  bool strict = false;
  int instance = 0;
  std::string when;
#ifdef MAGCAL_HAVE_GEOMAG
  FieldOptions where;
#endif
};

int heading_error(const std::string& message) {
  std::cerr << "magcal heading: " << message << '\n';
  return kExitUsage;
}

std::string format_heading(double deg) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4f", deg);
  return buf;
}

int run_heading(const HeadingArgs& a) {
  Eigen::VectorXd b;
  Eigen::MatrixXd w;
  std::vector<std::string> names;
  std::string error;
  FieldLogOptions log{"heading", !a.columns.empty(), a.instance, {}, nullptr};
  if (!load_calibration_and_columns(a.calibration, a.columns, b, w, names, error, &log.unit))
    return heading_error(error);
  RowCondition when;
  if (!a.when.empty() && !when.parse(a.when, error)) return heading_error(error);
  if (!a.when.empty()) log.when = &when;
  const Eigen::Index dim = b.size();
  if (dim == 2 && (!a.accel.empty() || a.level))
    return heading_error("a 2-axis calibration gives the level heading: --accel and --level need a 3-axis one");
  if (dim == 3 && a.accel.empty() && !a.level)
    return heading_error("a 3-axis heading needs the attitude: --accel AX,AY,AZ (tilt compensation), "
                         "or --level if the sensor was level");
  if (!a.accel.empty() && a.level) return heading_error("--accel and --level exclude each other");

  std::optional<double> declination;
#ifdef MAGCAL_HAVE_GEOMAG
  if (!a.where.location.empty() || !a.where.date.empty()) {
    if (a.where.location.empty() || a.where.date.empty())
      return heading_error("--location and --date need each other");
    const auto field = resolve_field(a.where);
    if (!field) return heading_error(field.message());
    declination = field->field.declination;
  }
#endif

  LoadedSamples loaded;
  InputDescription input;
  if (!load_field_log(a.file, names, dim, a.strict, loaded, error, log, input)) return heading_error(error);
  if (input.format != LogFormat::Csv && !a.accel.empty())
    return heading_error(a.file + ": --accel reads CSV columns; a " + std::string(to_string(input.format)) +
                         " log gives its magnetometer alone (t, " + loaded.names[0] + ", ...): use --level, or "
                         "write the log's field and accelerometer to a CSV");
#ifdef MAGCAL_HAVE_GEOMAG
  // The log's GPS stands in for --location and --date (as in fit); its failure is a warning.
  if (!declination && input.location && input.date) {
    FieldOptions where = a.where;
    where.location = *input.location;
    where.date = *input.date;
    const auto field = resolve_field(where);
    if (field) declination = field->field.declination;
    else
      std::cerr << "magcal heading: warning: the declination at the log's GPS position (" << where.location
                << ", " << where.date << "): " << field.message() << "; no true heading\n";
  }
#endif
  Eigen::Matrix3Xd acc;
  if (!a.accel.empty()) {
    if (!inertial_matrix(loaded, a.accel, false, acc, error)) return heading_error(error);
  }

  const CsvTable& table = loaded.table;
  for (const char* added : {"heading_deg", "true_heading_deg"})
    if (column_index(table, added))
      return heading_error(a.file + ": already has a column '" + std::string(added) +
                           "' (the output would name it twice)");
  std::string out = join_cells(table.header) + (declination ? ",heading_deg,true_heading_deg\n" : ",heading_deg\n");
  std::int64_t undefined = 0;
  for (std::size_t k = 0; k < loaded.rows.size(); ++k) {
    const std::size_t r = loaded.rows[k];
    const Eigen::VectorXd h = Eigen::Map<const Eigen::VectorXd>(loaded.values.data() + k * dim, dim);
    const Eigen::VectorXd cal = w * (h - b);
    if (!cal.allFinite())
      return heading_error(a.file + ":" + std::to_string(table.line_number(r)) +
                           ": the calibrated value overflows");
    magcal::HeadingResult<double> hd;
    if (dim == 2) {
      hd = magcal::magnetic_heading_deg(Eigen::Vector2d(cal(0), cal(1)));
    } else if (a.level) {
      hd = magcal::tilt_compensated_heading_deg(Eigen::Vector3d(cal(0), cal(1), cal(2)),
                                                magcal::RollPitch<double>{});
    } else {
      hd = magcal::tilt_compensated_heading_deg(Eigen::Vector3d(cal(0), cal(1), cal(2)),
                                                Eigen::Vector3d(acc.col(static_cast<Eigen::Index>(k))));
    }
    table.append_row(out, r);
    if (hd.ok()) {
      out += "," + format_heading(hd.heading_deg);
      if (declination) out += "," + format_heading(magcal::true_heading_deg(hd.heading_deg, *declination));
    } else {
      ++undefined;
      out += declination ? ",," : ",";
    }
    out += '\n';
  }
  std::cout << out;
  if (loaded.skipped > 0)
    std::cerr << "magcal heading: warning: dropped " << loaded.skipped
              << " row(s) with NaN or Inf in the field columns\n";
  if (undefined > 0)
    std::cerr << "magcal heading: warning: " << undefined
              << " row(s) without a heading (a zero or non-finite accelerometer reading, or no "
                 "horizontal field): their cells are empty\n";
  return kExitOk;
}

}  // namespace

CLI::App* add_heading_command(CLI::App& app, int* exit_code) {
  auto args = std::make_shared<HeadingArgs>();
  CLI::App* cmd = app.add_subcommand(
      "heading", "Magnetic (and true) heading of each row of a CSV log, with a calibration from `magcal fit`");
  cmd->add_option("FILE", args->file,
                  "CSV file with a header line, PX4 ULog or ArduPilot DataFlash log (as in fit), or - for "
                  "standard input")->required();
  cmd->add_option("--instance", args->instance, "the magnetometer of a ULog or DataFlash log (as in fit)")
      ->check(CLI::Range(0, 255));
  cmd->add_option("--when", args->when,
                  "CONDITION: only the rows where it holds, e.g. 'GPS.Spd > 3' (as in fit)");
  cmd->add_option("--calibration", args->calibration, "JSON written by `magcal fit`")->required();
  cmd->add_option("--columns", args->columns,
                  "field columns (default: the calibration's, or found by their common names as in fit)");
  cmd->add_option("--accel", args->accel,
                  "AX,AY,AZ: accelerometer columns (or auto: found by their common names, as in "
                  "fit), for the tilt compensation of a 3-axis heading (sensor at rest or at "
                  "constant velocity; any unit)");
  cmd->add_flag("--level", args->level, "a 3-axis sensor that was level: heading from x and y alone");
  cmd->add_flag("--strict", args->strict, "refuse rows with NaN or Inf in the field columns instead of dropping them");
#ifdef MAGCAL_HAVE_GEOMAG
  add_field_options(*cmd, args->where);
#endif
  cmd->callback([args, exit_code]() { *exit_code = run_heading(*args); });
  return cmd;
}

}  // namespace magcal_cli
