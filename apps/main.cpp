// magcal: the command-line tool. `magcal fit`, `magcal apply`, `magcal heading`, `magcal export`,
// `magcal field`.
#include "commands.hpp"

#include <magcal/core/version.hpp>

#ifdef MAGCAL_HAVE_GEOMAG
#include "geomag_cli.hpp"
#if __has_include(<GeographicLib/Config.h>)
#include <GeographicLib/Config.h>
#endif
#endif

#include <Eigen/Core>

#include <exception>
#include <string>
#include <iostream>

int main(int argc, char** argv) {
  CLI::App app{"magcal: calibrate strapdown magnetometers without a heading reference"};
  app.require_subcommand(1);
  // magcal --version: the tool's version and what it was built with (for a bug report).
  std::string version = std::string("magcal ") + MAGCAL_VERSION_STRING + " (Eigen " +
                        std::to_string(EIGEN_WORLD_VERSION) + "." + std::to_string(EIGEN_MAJOR_VERSION) +
                        "." + std::to_string(EIGEN_MINOR_VERSION);
#ifdef GEOGRAPHICLIB_VERSION_STRING
  version += std::string(", GeographicLib ") + GEOGRAPHICLIB_VERSION_STRING;
#endif
  version += ")";
  app.set_version_flag("--version", version);
  int rc = magcal_cli::kExitOk;
  magcal_cli::add_fit_command(app, &rc);
  magcal_cli::add_apply_command(app, &rc);
  magcal_cli::add_heading_command(app, &rc);
  magcal_cli::add_export_command(app, &rc);
#ifdef MAGCAL_HAVE_GEOMAG
  magcal_cli::add_field_command(app, &rc);
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);  // prints help or the error
    return code == 0 ? magcal_cli::kExitOk : magcal_cli::kExitUsage;
  } catch (const std::exception& e) {
    std::cerr << "magcal: " << e.what() << '\n';
    return magcal_cli::kExitUsage;
  }
  return rc;
}
