// libFuzzer target: the CLI's calibration-file reader (apps/calibration_file.cpp,
// parse_calibration) on arbitrary bytes. It either refuses them with a one-line message that
// begins with the file's name, or returns a calibration that apply and heading can use: 2 or 3
// axes, finite numbers, a square correction of positive determinant, its model's shape, at most
// one distinct column name per axis; written back as JSON, that calibration reads back the same.
// Nothing crashes, hangs or recurses without bound.
#include "calibration_file.hpp"

#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <set>
#include <string>
#include <string_view>

namespace {
[[noreturn]] void fail(const char* what) {
  std::fprintf(stderr, "magcal fuzz_calibration: invariant violated: %s\n", what);
  std::abort();
}

const std::string kName = "fuzz.json";

void check_calibration(const magcal_cli::CalibrationFile& c) {
  const Eigen::Index dim = c.hard_iron.size();
  if (dim != 2 && dim != 3) fail("a calibration of neither 2 nor 3 axes");
  if (c.correction.rows() != dim || c.correction.cols() != dim) fail("correction not dim x dim");
  if (!c.hard_iron.allFinite() || !c.correction.allFinite()) fail("non-finite calibration accepted");
  const double largest = c.correction.cwiseAbs().maxCoeff();
  if (!(largest > 0) || !((c.correction / largest).determinant() > 0))
    fail("a correction of determinant not positive accepted");
  if (!c.columns.empty() && static_cast<Eigen::Index>(c.columns.size()) != dim)
    fail("columns not one per axis");
  if (std::set<std::string>(c.columns.begin(), c.columns.end()).size() != c.columns.size())
    fail("a column named twice");
  const bool known = c.model.empty() || c.model == "sphere" || c.model == "axis" ||
                     c.model == "full" || c.model == "aligned";
  if (!known) fail("an unknown model accepted");
  if (c.model == "aligned" && dim != 3) fail("a 2-D aligned calibration accepted");
  const bool diagonal = c.correction.isDiagonal(1e-6);
  if ((c.model == "sphere" || c.model == "axis") && !diagonal) fail("a sphere or axis model not diagonal");
  if (c.model == "full" && !c.correction.isApprox(c.correction.transpose(), 1e-6))
    fail("a full model not symmetric");
}

/// The calibration as the keys apply reads, written the way `magcal fit` writes them.
std::string written(const magcal_cli::CalibrationFile& c) {
  nlohmann::json j;
  j["status"] = "ok";
  if (!c.model.empty()) j["model"] = c.model;
  j["dim"] = c.hard_iron.size();
  j["hard_iron"] = std::vector<double>(c.hard_iron.data(), c.hard_iron.data() + c.hard_iron.size());
  nlohmann::json rows = nlohmann::json::array();
  for (Eigen::Index i = 0; i < c.correction.rows(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (Eigen::Index k = 0; k < c.correction.cols(); ++k) row.push_back(c.correction(i, k));
    rows.push_back(row);
  }
  j["correction"] = rows;
  j["columns"] = c.columns;
  return j.dump(2);
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  magcal_cli::CalibrationFile cal;
  std::string error;
  if (!magcal_cli::parse_calibration(text, kName, cal, error)) {
    if (error.compare(0, kName.size() + 2, kName + ": ") != 0) fail("a message that does not name the file");
    if (error.size() == kName.size() + 2) fail("a message with nothing after the file's name");
    if (error.find_first_of("\r\n") != std::string::npos) fail("a message of more than one line");
    if (error.size() > kName.size() + 240) fail("a message longer than a line");
    return 0;
  }
  check_calibration(cal);
  // What was accepted, written back, is accepted again with the same numbers, exactly.
  magcal_cli::CalibrationFile again;
  if (!magcal_cli::parse_calibration(written(cal), kName, again, error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    fail("an accepted calibration, written back, is refused");
  }
  if (again.hard_iron != cal.hard_iron || again.correction != cal.correction ||
      again.columns != cal.columns || again.model != cal.model)
    fail("an accepted calibration does not read back the same");
  return 0;
}
