// Bad input, end to end, through the built `magcal` binary (issue 5, part 1).
//
// Each case writes a small file in a private temporary directory, runs `magcal fit`, `apply` or
// `field` on it with std::system(), and checks the exit code of the CLI's convention (0 ok; 2
// unreadable or malformed input, with the file and line number on stderr; 3 data that cannot
// be calibrated, with the JSON status and reason on stdout), the message, and that nothing the
// tool printed holds a NaN or an infinity. The path of the binary comes from CMake
// (MAGCAL_CLI_PATH, the magcal_cli target's file).
#include "catch.hpp"

#include <nlohmann/json.hpp>

#include <Eigen/Core>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#ifndef MAGCAL_CLI_PATH
#error "MAGCAL_CLI_PATH must name the magcal binary"
#endif

namespace fs = std::filesystem;

namespace {

constexpr int kOk = 0;
constexpr int kMalformed = 2;
constexpr int kCannotCalibrate = 3;

/// A private directory for one test run, removed at exit.
struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() /
           ("magcal_cli_bad_input_" + std::to_string(static_cast<long>(::getpid())));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

TempDir& temp() {
  static TempDir dir;
  return dir;
}

std::string write_file(const std::string& name, const std::string& content) {
  const fs::path p = temp().path / name;
  std::ofstream out(p, std::ios::binary);
  out << content;
  return p.string();
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

struct Run {
  int code = -1;
  std::string out, err;
  /// stdout parsed as JSON (discarded when it is not JSON).
  nlohmann::json json() const { return nlohmann::json::parse(out, nullptr, false); }
};

std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

/// Runs `magcal <args>`; stdout and stderr are captured in files.
Run magcal(const std::vector<std::string>& args) {
  const fs::path out = temp().path / "stdout.txt", err = temp().path / "stderr.txt";
  std::string cmd = quote(MAGCAL_CLI_PATH);
  for (const auto& a : args) cmd += " " + quote(a);
  cmd += " >" + quote(out.string()) + " 2>" + quote(err.string()) + " </dev/null";
  const int status = std::system(cmd.c_str());
  Run r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
  r.out = read_file(out);
  r.err = read_file(err);
  return r;
}

bool has(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

/// No "nan" or "inf" in anything printed as a result (JSON or CSV).
void check_no_non_finite_text(const Run& r) {
  std::string lower;
  for (char c : r.out) lower += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  INFO(r.out.substr(0, 400));
  CHECK_FALSE(has(lower, "nan"));
  CHECK_FALSE(has(lower, "inf"));
}

/// Every number in a JSON value is finite.
bool all_finite(const nlohmann::json& j) {
  if (j.is_number_float()) return std::isfinite(j.get<double>());
  if (j.is_array() || j.is_object()) {
    for (const auto& v : j)
      if (!all_finite(v)) return false;
  }
  return true;
}

/// Exit 3: the JSON result is printed, its status named, with a reason, and no NaN anywhere.
nlohmann::json expect_cannot_calibrate(const Run& r, const std::string& status,
                                       const std::string& reason_part) {
  INFO("stdout: " << r.out.substr(0, 600) << "\nstderr: " << r.err);
  CHECK(r.code == kCannotCalibrate);
  const auto j = r.json();
  REQUIRE_FALSE(j.is_discarded());
  CHECK(j.value("status", "") == status);
  const std::string reason = j.value("reason", "");
  CHECK_FALSE(reason.empty());
  CHECK(has(reason, reason_part));
  CHECK(j["hard_iron"].is_null());
  CHECK(all_finite(j));
  check_no_non_finite_text(r);
  return j;
}

/// Exit 2: a message on stderr naming `where` ("file:line" when there is a line), no result.
void expect_malformed(const Run& r, const std::string& where, const std::string& message_part) {
  INFO("stdout: " << r.out.substr(0, 300) << "\nstderr: " << r.err.substr(0, 600));
  CHECK(r.code == kMalformed);
  CHECK(has(r.err, where));
  CHECK(has(r.err, message_part));
  CHECK(r.out.empty());
}

/// Readings of a distorted sphere (3-D) or circle (2-D), field 50 (arbitrary unit), with a
/// header; `extra` adds columns t (seconds) and temp (ignored).
std::string good_csv(int dim, int n, unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.05);
  std::ostringstream s;
  s.precision(10);
  s << (dim == 3 ? "t,mx,my,mz,temp\n" : "t,mx,my,temp\n");
  for (int k = 0; k < n; ++k) {
    double v[3];
    double norm = 0;
    do {
      norm = 0;
      for (int i = 0; i < dim; ++i) {
        v[i] = u(rng);
        norm += v[i] * v[i];
      }
    } while (norm < 0.01 || norm > 1);
    norm = std::sqrt(norm);
    const double b[3] = {12, -7, 4}, a[3] = {1.1, 0.95, 1.02};
    s << 0.1 * k;
    for (int i = 0; i < dim; ++i) s << ',' << a[i] * 50 * v[i] / norm + b[i] + noise(rng);
    s << ",21.5\n";
  }
  return s.str();
}

std::string line_ref(const std::string& file, int line) { return file + ":" + std::to_string(line); }

}  // namespace

// ---------------------------------------------------------------------------------------------
// magcal fit

TEST_CASE("fit: good data calibrates (the baseline of the bad-input cases)", "[cli][fit]") {
  const auto f = write_file("good.csv", good_csv(3, 400));
  const Run r = magcal({"fit", "--field", "50", f});
  INFO(r.err);
  REQUIRE(r.code == kOk);
  const auto j = r.json();
  CHECK(j["status"] == "ok");
  CHECK(j["skipped_rows"] == 0);
  CHECK(std::abs(j["hard_iron"][0].get<double>() - 12) < 0.5);
  CHECK(all_finite(j));
  check_no_non_finite_text(r);
}

TEST_CASE("fit: a file that does not exist", "[cli][fit]") {
  expect_malformed(magcal({"fit", (temp().path / "absent.csv").string()}), "cannot open", "absent.csv");
}

TEST_CASE("fit: empty file", "[cli][fit]") {
  const auto f = write_file("empty.csv", "");
  expect_malformed(magcal({"fit", f}), f, "empty");
  const auto blank = write_file("blank.csv", "\n  \n\r\n");
  expect_malformed(magcal({"fit", blank}), blank, "empty");
}

TEST_CASE("fit: header only", "[cli][fit]") {
  const auto f = write_file("header.csv", "t,mx,my,mz\n");
  const auto j = expect_cannot_calibrate(magcal({"fit", f}), "too_few_samples", "no samples");
  CHECK(j["rows"] == 0);
}

TEST_CASE("fit: one sample", "[cli][fit]") {
  const auto f = write_file("one.csv", "mx,my,mz\n1,2,3\n");
  expect_cannot_calibrate(magcal({"fit", f}), "too_few_samples", "1 sample");
  expect_cannot_calibrate(magcal({"fit", "--dim", "2", "--columns", "mx,my", f}), "too_few_samples",
                          "1 sample");
}

TEST_CASE("fit: all samples identical", "[cli][fit]") {
  std::string csv = "mx,my,mz\n";
  for (int k = 0; k < 200; ++k) csv += "20.5,-3.25,41\n";
  const auto f = write_file("identical.csv", csv);
  expect_cannot_calibrate(magcal({"fit", f}), "degenerate", "identical");
  expect_cannot_calibrate(magcal({"fit", "--field", "50", f}), "degenerate", "identical");
}

TEST_CASE("fit: NaN or Inf in a field column is skipped, counted and warned about", "[cli][fit]") {
  for (const char* bad : {"nan", "NaN", "inf", "-inf", "Infinity", "1e400"}) {
    for (int column = 1; column <= 3; ++column) {
      std::istringstream in(good_csv(3, 300));
      std::string line, csv;
      int row = 0;
      while (std::getline(in, line)) {
        if (row > 0 && row < 300 && row % 50 == 0) {  // rows 50, 100, ... 250: five dropouts
          std::vector<std::string> cells;
          std::stringstream ls(line);
          for (std::string c; std::getline(ls, c, ',');) cells.push_back(c);
          cells[column] = bad;
          line.clear();
          for (std::size_t i = 0; i < cells.size(); ++i) line += (i ? "," : "") + cells[i];
        }
        csv += line + "\n";
        ++row;
      }
      const auto f = write_file("dropouts.csv", csv);
      INFO("value " << bad << " in column " << column);
      const Run r = magcal({"fit", "--field", "50", f});
      INFO(r.err);
      CHECK(r.code == kOk);
      const auto j = r.json();
      REQUIRE_FALSE(j.is_discarded());
      CHECK(j["status"] == "ok");
      CHECK(j["skipped_rows"] == 5);
      CHECK(j["samples"] == 295);
      CHECK(has(r.err, "warning: skipped 5 row(s)"));
      CHECK(has(r.err, "line 51"));  // row 50 is line 51 (the header is line 1)
      CHECK(all_finite(j));
      check_no_non_finite_text(r);

      const Run strict = magcal({"fit", "--strict", "--field", "50", f});
      expect_malformed(strict, line_ref(f, 51), "--strict");
    }
  }
}

TEST_CASE("fit: NaN in a column that is not a field column is ignored", "[cli][fit]") {
  std::string csv = good_csv(3, 300);
  // temp is the last column: replace a few of its values.
  for (std::size_t pos = 0, k = 0; (pos = csv.find(",21.5\n", pos)) != std::string::npos; ++k)
    csv.replace(pos, 6, k % 7 == 0 ? std::string(",nan\n") : std::string(",21.5\n")), pos += 5;
  const auto f = write_file("nan_other.csv", csv);
  const Run r = magcal({"fit", "--strict", "--field", "50", f});
  INFO(r.err);
  CHECK(r.code == kOk);
  CHECK(r.json()["skipped_rows"] == 0);
}

TEST_CASE("fit: every row NaN leaves nothing to calibrate", "[cli][fit]") {
  std::string csv = "mx,my,mz\n";
  for (int k = 0; k < 40; ++k) csv += "nan,nan,nan\n";
  const auto f = write_file("all_nan.csv", csv);
  const Run r = magcal({"fit", f});
  const auto j = expect_cannot_calibrate(r, "too_few_samples", "no samples");
  CHECK(j["skipped_rows"] == 40);
  CHECK(has(r.err, "skipped 40 row(s)"));
}

TEST_CASE("fit: a non-numeric cell names its line and column", "[cli][fit]") {
  std::string csv = "mx,my,mz\n1,2,3\n4,5,6\n7,eight,9\n";
  const auto f = write_file("text.csv", csv);
  expect_malformed(magcal({"fit", f}), line_ref(f, 4), "'eight' in column 'my' is not a number");
  const auto e = write_file("empty_cell.csv", "mx,my,mz\n1,2,3\n1,,3\n");
  expect_malformed(magcal({"fit", e}), line_ref(e, 3), "in column 'my' is not a number");
  const auto trail = write_file("trailing.csv", "mx,my,mz\n1,2,3\n1,2,3abc\n");
  expect_malformed(magcal({"fit", trail}), line_ref(trail, 3), "'3abc'");
  const auto nul = write_file("nul.csv", std::string("mx,my,mz\n1,2,3\n1,2\0x,3\n", 21) + "\n");
  expect_malformed(magcal({"fit", nul}), line_ref(nul, 3), "is not a number");
}

TEST_CASE("fit: a ragged row names its line", "[cli][fit]") {
  const auto f = write_file("ragged.csv", "mx,my,mz\n1,2,3\n4,5,6\n7,8\n");
  expect_malformed(magcal({"fit", f}), line_ref(f, 4), "row has 2 cells, the header has 3");
  const auto g = write_file("ragged_long.csv", "mx,my,mz\n1,2,3\n4,5,6,7\n");
  expect_malformed(magcal({"fit", g}), line_ref(g, 3), "row has 4 cells");
}

TEST_CASE("fit: an overlong row (1 MB) is refused with its line number", "[cli][fit]") {
  std::string csv = "mx,my,mz\n1,2,3\n";
  std::string row;
  while (row.size() < (1u << 20)) row += "1.000000000000,";
  csv += row + "1\n4,5,6\n";
  const auto f = write_file("overlong.csv", csv);
  expect_malformed(magcal({"fit", f}), line_ref(f, 3), "longer than");
  // One 1 MB cell, no newline at the end of the file.
  const auto g = write_file("overlong_cell.csv", "mx,my,mz\n1,2," + std::string(1u << 20, '7'));
  expect_malformed(magcal({"fit", g}), line_ref(g, 2), "longer than");
  // The same for apply.
  const auto cal = write_file("cal_for_overlong.json",
                              R"({"status":"ok","hard_iron":[0,0,0],"correction":[[1,0,0],[0,1,0],[0,0,1]]})");
  expect_malformed(magcal({"apply", "--calibration", cal, f}), line_ref(f, 3), "longer than");
}

TEST_CASE("fit: header problems", "[cli][fit]") {
  const auto dup = write_file("dup.csv", "mx,my,mx\n1,2,3\n");
  expect_malformed(magcal({"fit", dup}), line_ref(dup, 1), "duplicate column name 'mx'");
  const auto empty_name = write_file("empty_name.csv", "mx,,mz\n1,2,3\n");
  expect_malformed(magcal({"fit", empty_name}), line_ref(empty_name, 1), "empty column name");
  const auto missing = write_file("missing.csv", "mx,my,bz\n1,2,3\n");
  expect_malformed(magcal({"fit", "--columns", "mx,my,mz", missing}), missing, "no column named 'mz'");
  // Without --columns: none found by name, and the message lists what the header has.
  expect_malformed(magcal({"fit", missing}), missing, "no magnetometer columns found");
  expect_malformed(magcal({"fit", missing}), missing, "3 columns: mx, my, bz");
}

namespace {
/// good_csv() with the field columns renamed.
std::string renamed_csv(int dim, int n, const std::vector<std::string>& names) {
  std::string text = good_csv(dim, n);
  const std::string old = dim == 3 ? "t,mx,my,mz,temp" : "t,mx,my,temp";
  std::string header = "t";
  for (const auto& name : names) header += "," + name;
  return header + ",temp" + text.substr(old.size());
}
}  // namespace

TEST_CASE("fit: the field columns are found by their common names, with a unit suffix", "[cli][fit]") {
  struct Case {
    std::vector<std::string> names;
    std::string unit;
  };
  const Case cases[] = {{{"MagX", "MagY", "MagZ"}, "nT"},
                        {{"mag_x", "mag_y", "mag_z"}, "nT"},
                        {{"mx_uT", "my_uT", "mz_uT"}, "uT"},
                        {{"magnetic_field.x", "magnetic_field.y", "magnetic_field.z"}, "nT"},
                        {{"Mag X [mG]", "Mag Y [mG]", "Mag Z [mG]"}, "mG"},
                        {{"mx (G)", "my (G)", "mz (G)"}, "G"},
                        {{"x", "y", "z"}, "nT"}};
  for (const auto& c : cases) {
    const auto f = write_file("named.csv", renamed_csv(3, 300, c.names));
    // --accept warn: a field of 50 is not the Earth's in mG or G, which the field_range gate says.
    const Run r = magcal({"fit", "--accept", "warn", "--field", "50", f});
    INFO(c.names[0] << ": " << r.err);
    REQUIRE(r.code == kOk);
    if (c.unit == "mG" || c.unit == "G") CHECK(has(r.err, "gate field_range failed (hard)"));
    const auto j = r.json();
    CHECK(j["columns"] == nlohmann::json(c.names));
    CHECK(j["unit"] == c.unit);
    CHECK(std::abs(j["hard_iron"][0].get<double>() - 12) < 0.5);
  }
  // 2-D: the first two.
  const auto f2 = write_file("named2.csv", renamed_csv(2, 300, {"mag_x_uT", "mag_y_uT"}));
  const Run r2 = magcal({"fit", "--dim", "2", "--field", "50", f2});
  INFO(r2.err);
  REQUIRE(r2.code == kOk);
  CHECK(r2.json()["unit"] == "uT");
  // Units that differ between the axes, or two candidates for an axis: not a match.
  const auto mixed = write_file("mixed.csv", renamed_csv(3, 50, {"mx_uT", "my_nT", "mz_uT"}));
  expect_malformed(magcal({"fit", mixed}), mixed, "no magnetometer columns found");
  // A --unit that contradicts the columns' names is refused; one that agrees is fine.
  const auto ut = write_file("ut.csv", renamed_csv(3, 300, {"mx_uT", "my_uT", "mz_uT"}));
  expect_malformed(magcal({"fit", "--unit", "nT", ut}), "magcal fit", "the columns' names say uT");
  CHECK(magcal({"fit", "--unit", "uT", "--field", "50", ut}).code == kOk);
  // apply finds them the same way (the calibration JSON names them too).
  const auto cal = write_file("named_cal.json", R"({"status": "ok", "hard_iron": [1, 2, 3],
    "correction": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]})");
  const Run a = magcal({"apply", "--calibration", cal, ut});
  INFO(a.err);
  REQUIRE(a.code == kOk);
  CHECK(a.out.rfind("t,mx_uT,my_uT,mz_uT,temp\n", 0) == 0);
}

TEST_CASE("fit --accel/--gyro/--time: bad inertial input gets a clear message", "[cli][fit]") {
  // good_csv() plus accelerometer and gyroscope columns: level at rest, then the gyro in deg/s.
  std::string text = good_csv(3, 300);
  std::istringstream in(text);
  std::string line, imu, imu_degs, back;
  int k = 0;
  while (std::getline(in, line)) {
    if (k == 0) {
      imu = imu_degs = back = line + ",ax,ay,az,gx,gy,gz\n";
    } else {
      imu += line + ",0.1,0.2,-9.8,0.01,0.02,0.03\n";
      imu_degs += line + ",0.1,0.2,-9.8,40,-75,20\n";  // |omega| 87: deg/s read as rad/s
      // The time (first column, 0.1 k) runs backwards at row 150.
      back += (k == 150 ? "14.0" + line.substr(line.find(',')) : line) + ",0.1,0.2,-9.8,0.01,0.02,0.03\n";
    }
    ++k;
  }
  const auto f = write_file("imu.csv", imu);
  const auto degs = write_file("imu_degs.csv", imu_degs);
  const auto backwards = write_file("imu_back.csv", back);
  expect_malformed(magcal({"fit", "--gyro", "gx,gy,gz", f}), "magcal fit", "--gyro needs --accel");
  expect_malformed(magcal({"fit", "--dim", "2", "--accel", "ax,ay,az", f}), "magcal fit", "3-axis");
  expect_malformed(magcal({"fit", "--accel", "ax,ay", f}), "magcal fit", "--accel must name 3 columns");
  expect_malformed(magcal({"fit", "--accel", "ax,ay,aw", f}), "magcal fit", "no column named 'aw'");
  expect_malformed(magcal({"fit", "--accel", "ax,ay,az", "--gyro", "gx,gy,gz", degs}), "magcal fit",
                   "deg/s? divide by 57.3");
  expect_malformed(magcal({"fit", "--accel", "ax,ay,az", "--gyro", "gx,gy,gz", backwards}), "magcal fit",
                   "does not increase");
  expect_malformed(magcal({"fit", "--accel", "ax,ay,az", "--gyro", "gx,gy,gz", "--time", "when", f}),
                   "magcal fit", "--time: no column named 'when'");
  // One level attitude cannot show a rotation: the fit is kept, the alignment says why.
  const Run r = magcal({"fit", "--field", "50", "--accel", "ax,ay,az", f});
  INFO(r.err);
  REQUIRE(r.code == kOk);
  const auto j = r.json();
  CHECK(j["status"] == "ok");
  CHECK(j["alignment"]["status"] != "ok");
  CHECK(j["model"] != "aligned");
  CHECK(has(r.err, "no alignment"));
  CHECK(all_finite(j));
}

TEST_CASE("fit and apply read standard input for '-'; --version", "[cli]") {
  const auto f = write_file("stdin.csv", good_csv(3, 300));
  const Run file_run = magcal({"fit", "--field", "50", f});
  REQUIRE(file_run.code == kOk);
  const fs::path out = temp().path / "stdin_out.txt", err = temp().path / "stdin_err.txt";
  const std::string cmd = quote(MAGCAL_CLI_PATH) + " fit --field 50 - <" + quote(f) + " >" +
                          quote(out.string()) + " 2>" + quote(err.string());
  const int status = std::system(cmd.c_str());
  INFO(read_file(err));
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == kOk);
  const auto j = nlohmann::json::parse(read_file(out));
  CHECK(j["hard_iron"] == file_run.json()["hard_iron"]);
  // An empty standard input is an empty file, said as such.
  const Run empty = magcal({"fit", "-"});  // magcal() gives </dev/null
  expect_malformed(empty, "<stdin>", "empty");
  const Run v = magcal({"--version"});
  CHECK(v.code == kOk);
  CHECK(v.out.rfind("magcal ", 0) == 0);
  CHECK(has(v.out, "Eigen 3."));
}

TEST_CASE("fit: values of 1e300 overflow: a numerical failure, never a NaN", "[cli][fit]") {
  std::string csv = "mx,my,mz\n";
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int k = 0; k < 100; ++k) {
    std::ostringstream row;
    row.precision(17);
    row << u(rng) * 1e300 << ',' << u(rng) * 1e300 << ',' << u(rng) * 1e300 << '\n';
    csv += row.str();
  }
  const auto f = write_file("huge.csv", csv);
  expect_cannot_calibrate(magcal({"fit", f}), "numerical_failure", "overflow");
  expect_cannot_calibrate(magcal({"fit", "--field", "1e300", f}), "numerical_failure", "overflow");
  // One huge row among good ones.
  std::string mixed = good_csv(3, 200);
  mixed += "20,1e300,-1e300,5,21\n";
  const auto g = write_file("huge_one.csv", mixed);
  const Run r = magcal({"fit", "--field", "50", g});
  INFO(r.out << r.err);
  CHECK((r.code == kCannotCalibrate || r.code == kOk));
  const auto j = r.json();
  REQUIRE_FALSE(j.is_discarded());
  CHECK(all_finite(j));
  check_no_non_finite_text(r);
}

TEST_CASE("fit: a field strength of 0, negative or not finite is a usage error", "[cli][fit]") {
  const auto f = write_file("good_field.csv", good_csv(3, 200));
  for (const char* bad : {"0", "-50", "-0", "nan", "inf", "1e400"}) {
    INFO("--field " << bad);
    const Run r = magcal({"fit", "--field", bad, f});
    CHECK(r.code == kMalformed);
    CHECK(has(r.err, "--field"));
    CHECK(r.out.empty());
  }
  const Run text = magcal({"fit", "--field", "strong", f});
  CHECK(text.code == kMalformed);
}

TEST_CASE("fit: planar or colinear samples given to the 3-D fit", "[cli][fit]") {
  // A level swing: z constant.
  std::string planar = "mx,my,mz\n";
  std::string line3 = "mx,my,mz\n";
  for (int k = 0; k < 360; ++k) {
    const double a = k * 3.141592653589793 / 180;
    planar += std::to_string(30 * std::cos(a) + 5) + "," + std::to_string(28 * std::sin(a) - 2) + ",40\n";
    const double s = (k - 180) / 10.0;
    line3 += std::to_string(1 + s) + "," + std::to_string(2 + 2 * s) + "," + std::to_string(3 - s) + "\n";
  }
  const auto p = write_file("planar.csv", planar);
  expect_cannot_calibrate(magcal({"fit", p}), "degenerate", "does not excite the z axis");
  expect_cannot_calibrate(magcal({"fit", "--field", "50", p}), "degenerate", "plane");
  const auto c = write_file("colinear.csv", line3);
  expect_cannot_calibrate(magcal({"fit", c}), "degenerate", "along a line");
  // The same planar set is fine for a 2-D fit.
  const Run two = magcal({"fit", "--dim", "2", "--columns", "mx,my", p});
  INFO(two.err);
  CHECK(two.code == kOk);
}

TEST_CASE("fit: a window that selects nothing", "[cli][fit]") {
  const auto f = write_file("windowed.csv", good_csv(3, 200));  // t in [0, 19.9]
  const Run r = magcal({"fit", "--window", "100,200", f});
  expect_cannot_calibrate(r, "too_few_samples", "selects no rows");
  const Run ok = magcal({"fit", "--window", "0,10", "--field", "50", f});
  INFO(ok.err);
  CHECK(ok.code == kOk);
  CHECK(ok.json()["samples"] == 101);
  // Malformed windows and time cells.
  CHECK(magcal({"fit", "--window", "5", f}).code == kMalformed);
  CHECK(magcal({"fit", "--window", "9,1", f}).code == kMalformed);
  CHECK(magcal({"fit", "--window", "nan,1", f}).code == kMalformed);
  const auto bad_t = write_file("bad_t.csv", "t,mx,my,mz\n0,1,2,3\nsoon,1,2,3\n");
  expect_malformed(magcal({"fit", "--window", "0,1", bad_t}), line_ref(bad_t, 3), "time cell 'soon'");
  const auto no_t = write_file("no_t.csv", "mx,my,mz\n1,2,3\n");
  expect_malformed(magcal({"fit", "--window", "0,1", no_t}), no_t, "time column");
}

TEST_CASE("fit: usage errors", "[cli][fit]") {
  const auto f = write_file("good_usage.csv", good_csv(3, 100));
  CHECK(magcal({"fit", "--dim", "4", f}).code == kMalformed);
  CHECK(magcal({"fit", "--columns", "mx,my", f}).code == kMalformed);
  CHECK(magcal({"fit", "--min-coverage", "1.5", f}).code == kMalformed);
  CHECK(magcal({"fit"}).code == kMalformed);
  CHECK(magcal({}).code == kMalformed);
  CHECK(magcal({"calibrate", f}).code == kMalformed);
}

// ---------------------------------------------------------------------------------------------
// magcal apply

namespace {
std::string identity_cal(const std::string& name) {
  return write_file(name, R"({"status": "ok", "hard_iron": [1, 2, 3],
    "correction": [[2, 0, 0], [0, 1, 0], [0, 0, 0.5]], "columns": ["mx", "my", "mz"]})");
}
}  // namespace

TEST_CASE("apply: a good calibration applies", "[cli][apply]") {
  const auto cal = identity_cal("cal.json");
  const auto f = write_file("apply_good.csv", "t,mx,my,mz\n0,2,3,5\n1,1,2,3\n");
  const Run r = magcal({"apply", "--calibration", cal, f});
  INFO(r.err);
  CHECK(r.code == kOk);
  CHECK(r.out == "t,mx,my,mz\n0,2,1,1\n1,0,0,0\n");
}

TEST_CASE("apply: a fit's own JSON round-trips", "[cli][apply]") {
  const auto f = write_file("roundtrip.csv", good_csv(3, 300));
  const auto cal = (temp().path / "roundtrip.json").string();
  const Run fit = magcal({"fit", "--field", "50", "--output", cal, f});
  REQUIRE(fit.code == kOk);
  const Run r = magcal({"apply", "--calibration", cal, f});
  INFO(r.err);
  CHECK(r.code == kOk);
  CHECK(std::count(r.out.begin(), r.out.end(), '\n') == 301);
  check_no_non_finite_text(r);
}

TEST_CASE("apply: calibration JSON with missing keys", "[cli][apply]") {
  const auto f = write_file("apply_in.csv", "mx,my,mz\n1,2,3\n");
  const auto no_b = write_file("no_b.json", R"({"correction": [[1,0,0],[0,1,0],[0,0,1]]})");
  expect_malformed(magcal({"apply", "--calibration", no_b, f}), no_b, "missing key 'hard_iron'");
  const auto no_w = write_file("no_w.json", R"({"hard_iron": [0, 0, 0]})");
  expect_malformed(magcal({"apply", "--calibration", no_w, f}), no_w, "missing key 'correction'");
  const auto empty = write_file("empty.json", "");
  expect_malformed(magcal({"apply", "--calibration", empty, f}), empty, "not a JSON object");
  const auto garbage = write_file("garbage.json", "{\"hard_iron\": [0, 0");
  expect_malformed(magcal({"apply", "--calibration", garbage, f}), garbage, "not a JSON object");
  const auto list = write_file("list.json", "[1, 2, 3]");
  expect_malformed(magcal({"apply", "--calibration", list, f}), list, "not a JSON object");
  expect_malformed(magcal({"apply", "--calibration", (temp().path / "nope.json").string(), f}),
                   "nope.json", "cannot open");
}

TEST_CASE("apply: calibration JSON with wrong shapes or values", "[cli][apply]") {
  const auto f = write_file("apply_in2.csv", "mx,my,mz\n1,2,3\n");
  struct Bad {
    const char* json;
    const char* message;
  };
  for (const Bad& b : {
           Bad{R"({"hard_iron": [0, 0, 0, 0], "correction": [[1]]})", "list of 2 or 3 numbers"},
           Bad{R"({"hard_iron": "zero", "correction": [[1]]})", "list of 2 or 3 numbers"},
           Bad{R"({"hard_iron": [0, null, 0], "correction": [[1,0,0],[0,1,0],[0,0,1]]})", "non-number"},
           Bad{R"({"hard_iron": [0, 0, 0], "correction": [[1,0,0],[0,1,0]]})", "must be 3 rows"},
           Bad{R"({"hard_iron": [0, 0, 0], "correction": [[1,0,0],[0,1],[0,0,1]]})", "row 1 must hold 3"},
           Bad{R"({"hard_iron": [0, 0, 0], "correction": [[1,0,0],[0,"1",0],[0,0,1]]})", "non-number"},
           // nlohmann_json refuses a number that overflows double: not parsed at all.
           Bad{R"({"hard_iron": [1e999, 0, 0], "correction": [[1,0,0],[0,1,0],[0,0,1]]})", "not a JSON object"},
           Bad{R"({"status": "degenerate", "hard_iron": null, "correction": null})", "not \"ok\""},
       }) {
    const auto cal = write_file("bad_shape.json", b.json);
    INFO(b.json);
    expect_malformed(magcal({"apply", "--calibration", cal, f}), cal, b.message);
  }
}

TEST_CASE("apply: a non-invertible correction matrix", "[cli][apply]") {
  const auto f = write_file("apply_in3.csv", "mx,my,mz\n1,2,3\n");
  for (const char* w : {"[[1,0,0],[0,1,0],[0,0,0]]", "[[1,2,3],[2,4,6],[0,0,1]]",
                        "[[0,0,0],[0,0,0],[0,0,0]]", "[[1e-300,0,0],[0,1,0],[0,0,1]]"}) {
    const auto cal = write_file("singular.json", std::string(R"({"hard_iron": [0, 0, 0], "correction": )") + w + "}");
    INFO(w);
    expect_malformed(magcal({"apply", "--calibration", cal, f}), cal, "singular");
  }
  const auto cal2 = write_file("singular2.json", R"({"hard_iron": [0, 0], "correction": [[1, 1], [1, 1]]})");
  expect_malformed(magcal({"apply", "--calibration", cal2, f}), cal2, "singular");
}

namespace {
/// A calibration file of the keys given plus, when not among them, an identity correction and
/// a zero hard iron of `dim` axes.
std::string calibration_json(const std::string& keys, int dim = 3) {
  std::string text = "{" + keys;
  const auto add = [&](const char* key, const char* value) {
    if (has(keys, std::string("\"") + key + "\"")) return;
    text += std::string(text.size() > 1 ? ", " : "") + "\"" + key + "\": " + value;
  };
  add("hard_iron", dim == 3 ? "[0, 0, 0]" : "[0, 0]");
  add("correction", dim == 3 ? "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]" : "[[1, 0], [0, 1]]");
  return text + "}";
}

/// Exit 2 from both apply and heading on the calibration `json`, the message on one line naming
/// the file and holding `message`.
void expect_refused_calibration(const std::string& json, const std::string& message, int dim = 3) {
  const auto log = write_file("contradiction.csv", dim == 3 ? "mx,my,mz\n1,2,3\n3,1,2\n" : "mx,my\n1,2\n2,1\n");
  const auto cal = write_file("contradiction.json", json);
  INFO(json.substr(0, 300));
  for (const bool heading : {false, true}) {
    std::vector<std::string> args = {heading ? "heading" : "apply", "--calibration", cal};
    if (heading && dim == 3) args.push_back("--level");
    args.push_back(log);
    const Run r = magcal(args);
    INFO(args[0]);
    expect_malformed(r, cal, message);
    CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
  }
}
}  // namespace

TEST_CASE("apply, heading: a calibration that contradicts itself is refused, naming how", "[cli][apply][heading]") {
  // dim against the sizes of hard_iron and correction; a correction that is not square.
  expect_refused_calibration(calibration_json(R"("dim": 2, "hard_iron": [0, 0, 0])"),
                             "'dim' is 2 but 'hard_iron' holds 3 numbers");
  expect_refused_calibration(calibration_json(R"("dim": 3)", 2), "'dim' is 3 but 'hard_iron' holds 2 numbers", 2);
  expect_refused_calibration(calibration_json(R"("dim": 3, "correction": [[1, 0], [0, 1]])"),
                             "'correction' must be 3 rows (it has 2), as 'dim' is 3");
  expect_refused_calibration(calibration_json(R"("correction": [[1, 0], [0, 1]])"),
                             "'correction' must be 3 rows (it has 2), as 'hard_iron' holds 3 numbers");
  expect_refused_calibration(calibration_json(R"("correction": [[1, 0, 0], [0, 1, 0, 0], [0, 0, 1]])"),
                             "'correction' row 1 must hold 3 numbers (it holds 4): the matrix must be square");
  expect_refused_calibration(calibration_json(R"("correction": [[1, 0, 0], 5, [0, 0, 1]])"),
                             "'correction' row 1 must hold 3 numbers (it is 5)");
  for (const char* dim : {"4", "\"3\"", "3.0", "-3", "null", "[3]"}) {
    expect_refused_calibration(calibration_json(std::string(R"("dim": )") + dim),
                               std::string("'dim' must be 2 or 3, not ") + (dim[0] == '[' ? "a list" : dim));
  }
  // A reflection: no fit gives one (the determinant of R W is that of W, positive).
  expect_refused_calibration(calibration_json(R"("correction": [[1, 0, 0], [0, 1, 0], [0, 0, -1]])"),
                             "negative determinant (-1 relative to its largest entry): a reflection");
  expect_refused_calibration(calibration_json(R"("correction": [[0, 1], [1, 0]])", 2), "a reflection", 2);
  // The model against the correction's shape.
  expect_refused_calibration(
      calibration_json(R"("model": "sphere", "correction": [[1, 0, 0], [0, 1.1, 0], [0, 0, 1]])"),
      "'model' is \"sphere\" but 'correction' is not a multiple of the identity: its diagonal holds 1 and 1.1");
  expect_refused_calibration(
      calibration_json(R"("model": "sphere", "correction": [[1, 0, 0.01], [0, 1, 0], [0, 0, 1]])"),
      "'model' is \"sphere\" but 'correction' is not a multiple of the identity: [0][2] is 0.01");
  expect_refused_calibration(calibration_json(R"("model": "sphere", "correction": [[-2, 0], [0, -2]])", 2),
                             "'model' is \"sphere\" but 'correction' has a diagonal entry that is not positive: [0][0] is -2",
                             2);
  expect_refused_calibration(
      calibration_json(R"("model": "axis", "correction": [[1, 0, 0], [0, 1, 0], [0.02, 0, 1]])"),
      "'model' is \"axis\" but 'correction' is not diagonal: [2][0] is 0.02");
  expect_refused_calibration(
      calibration_json(R"("model": "axis", "correction": [[-1, 0, 0], [0, -1, 0], [0, 0, 1]])"),
      "'model' is \"axis\" but 'correction' has a diagonal entry that is not positive: [0][0] is -1");
  expect_refused_calibration(
      calibration_json(R"("model": "full", "correction": [[1, 0.01, 0], [0.02, 1, 0], [0, 0, 1]])"),
      "'model' is \"full\" but 'correction' is not symmetric: [0][1] is 0.01 and [1][0] is 0.02");
  expect_refused_calibration(
      calibration_json(R"("model": "full", "correction": [[-1, 0, 0], [0, -1, 0], [0, 0, 1]])"),
      "'model' is \"full\" but 'correction' is not positive definite");
  expect_refused_calibration(calibration_json(R"("model": "aligned")", 2),
                             "'model' is \"aligned\" but the calibration is 2-D (an alignment is 3-D)", 2);
  expect_refused_calibration(calibration_json(R"("model": "ellipsoid")"),
                             "unknown 'model' \"ellipsoid\" (sphere, axis, full or aligned)");
  expect_refused_calibration(calibration_json(R"("model": 3)"),
                             "'model' must be a name (sphere, axis, full or aligned), not 3");
  // The field strength, the columns, a key given twice.
  for (const char* field : {"0", "-50", "null", "\"50\""}) {
    expect_refused_calibration(calibration_json(std::string(R"("field": )") + field),
                               std::string("'field' (the field strength) must be a positive number, not ") + field);
  }
  expect_refused_calibration(calibration_json(R"("columns": ["mx", "my"])"),
                             "'columns' names 2 columns but 'hard_iron' holds 3 numbers");
  expect_refused_calibration(calibration_json(R"("dim": 3, "columns": ["mx", "my"])"),
                             "'columns' names 2 columns but 'dim' is 3");
  expect_refused_calibration(calibration_json(R"("columns": ["mx", "my", "mx"])"), "'columns' names \"mx\" twice");
  expect_refused_calibration(calibration_json(R"("columns": ["mx", 2, "mz"])"), "'columns' holds 2, not a column name");
  expect_refused_calibration(calibration_json(R"("columns": "mx,my,mz")"),
                             "'columns' must be a list of column names, not \"mx,my,mz\"");
  expect_refused_calibration(calibration_json(R"("hard_iron": [0, 0, 0], "hard_iron": [10, 20, 30])"),
                             "the key \"hard_iron\" appears twice in one object");
  expect_refused_calibration(calibration_json(R"("diagnostics": {"radius": 1, "radius": 2})"),
                             "the key \"radius\" appears twice in one object");
  // A status that is a deep list, a value nested far deeper than any calibration: refused or
  // read, never a crash (nor a message the size of the file).
  expect_refused_calibration(calibration_json(R"("status": )" + std::string(5000, '[') + std::string(5000, ']')),
                             "the calibration's status is a list, not \"ok\"");
  expect_refused_calibration(calibration_json(R"("status": "ok", "deep": )" + std::string(100000, '[')),
                             "not a JSON object");
  const auto log = write_file("deep.csv", "mx,my,mz\n1,2,3\n");
  const auto deep = write_file("deep.json", calibration_json(R"("deep": )" + std::string(100000, '[') +
                                                             std::string(100000, ']')));
  const Run r = magcal({"apply", "--calibration", deep, log});
  INFO(r.err);
  CHECK(r.code == kOk);
  CHECK(r.out == "mx,my,mz\n1,2,3\n");
}

TEST_CASE("apply: what the checks of a calibration leave accepted", "[cli][apply]") {
  const auto log = write_file("accepted.csv", "mx,my,mz\n3,4,5\n");
  const auto apply = [&](const std::string& json) {
    const auto cal = write_file("accepted.json", json);
    const Run r = magcal({"apply", "--calibration", cal, log});
    INFO(json << "\n" << r.err);
    CHECK(r.code == kOk);
    return r.out;
  };
  // Rounding far below the tolerance of the model's shape (what a fit leaves), each model.
  CHECK(apply(calibration_json(R"("model": "sphere", "correction": [[2, 0, 1e-15], [0, 2.000000000000001, 0], [0, 0, 2]])")) ==
        "mx,my,mz\n6,8,10\n");
  CHECK(apply(calibration_json(R"("model": "axis", "dim": 3, "correction": [[1, 0, 0], [0, 2, 0], [0, 0, 0.5]], "field": 48500)")) ==
        "mx,my,mz\n3,8,2.5\n");
  CHECK(apply(calibration_json(
            R"("model": "full", "correction": [[1, 0.1, 0], [0.10000000000000002, 1, 0], [0, 0, 1]])")) ==
        "mx,my,mz\n3.4,4.3,5\n");
  // Entries near 1e200: the shape and the determinant are judged relative to the largest.
  CHECK(apply(calibration_json(
            R"("model": "full", "correction": [[1e200, 1e199, 0], [1e199, 1e200, 0], [0, 0, 1e200]])")) ==
        "mx,my,mz\n3.4e+200,4.3e+200,5e+200\n");
  // Aligned: any positive determinant (a rotation by 90 degrees about z).
  CHECK(apply(calibration_json(R"("model": "aligned", "correction": [[0, -1, 0], [1, 0, 0], [0, 0, 1]])")) ==
        "mx,my,mz\n-4,3,5\n");
  // A file as the first magcal fit wrote it (before reason_code, the window, the refinement and
  // the diagnostics): read as before.
  CHECK(apply(R"({
  "columns": ["mx", "my", "mz"], "correction": [[0.9091, 0.0, 0.0], [0.0, 1.0526, 0.0], [0.0, 0.0, 0.9804]],
  "coverage": 0.98, "dim": 3, "field": 50.0, "field_source": "given", "hard_iron": [1.0, 2.0, 3.0],
  "model": "axis", "reason": "", "residual_max": 0.2, "residual_rms": 0.05, "rows": 300,
  "samples": 300, "scale_factors": [1.1, 0.95, 1.02], "skipped_rows": 0, "status": "ok", "unit": "nT"})") ==
        "mx,my,mz\n1.8182,2.1052,1.9608\n");
}

TEST_CASE("apply: malformed CSV input names its line", "[cli][apply]") {
  const auto cal = identity_cal("cal_csv.json");
  const auto empty = write_file("apply_empty.csv", "");
  expect_malformed(magcal({"apply", "--calibration", cal, empty}), empty, "empty");
  const auto ragged = write_file("apply_ragged.csv", "mx,my,mz\n1,2,3\n1,2\n");
  expect_malformed(magcal({"apply", "--calibration", cal, ragged}), line_ref(ragged, 3), "row has 2 cells");
  const auto text = write_file("apply_text.csv", "mx,my,mz\n1,2,3\n1,x,3\n");
  expect_malformed(magcal({"apply", "--calibration", cal, text}), line_ref(text, 3), "'x' in column 'my'");
  const auto missing = write_file("apply_missing.csv", "mx,my\n1,2\n");
  expect_malformed(magcal({"apply", "--calibration", cal, missing}), missing, "no column named 'mz'");
  const auto header = write_file("apply_header.csv", "mx,my,mz\n");
  const Run r = magcal({"apply", "--calibration", cal, header});
  CHECK(r.code == kOk);
  CHECK(r.out == "mx,my,mz\n");
}

TEST_CASE("apply: NaN rows are dropped and counted; --strict refuses them", "[cli][apply]") {
  const auto cal = identity_cal("cal_nan.json");
  const auto f = write_file("apply_nan.csv", "mx,my,mz\n2,3,5\nnan,1,1\n1,inf,1\n1,2,3\n");
  const Run r = magcal({"apply", "--calibration", cal, f});
  CHECK(r.code == kOk);
  CHECK(r.out == "mx,my,mz\n2,1,1\n0,0,0\n");
  CHECK(has(r.err, "dropped 2 row(s)"));
  check_no_non_finite_text(r);
  expect_malformed(magcal({"apply", "--strict", "--calibration", cal, f}), line_ref(f, 3), "--strict");
}

TEST_CASE("apply: a calibrated value that overflows is refused, never printed", "[cli][apply]") {
  // Well conditioned, but det(W) = 1e600 overflows: must not be mistaken for singular.
  const auto cal = write_file("cal_big.json", R"({"hard_iron": [0, 0, 0], "correction": [[1e200,0,0],[0,1e200,0],[0,0,1e200]]})");
  const auto f = write_file("apply_big.csv", "mx,my,mz\n1,1,1\n1e200,1,1\n");
  const Run r = magcal({"apply", "--calibration", cal, f});
  CHECK(r.code == kMalformed);
  CHECK(has(r.err, line_ref(f, 3)));
  CHECK(has(r.err, "overflows"));
  check_no_non_finite_text(r);
}

// ---------------------------------------------------------------------------------------------
// magcal field

// ---------------------------------------------------------------------------------------------
// magcal heading

TEST_CASE("heading: bad calibrations, columns and attitude options get a clear message", "[cli][heading]") {
  const auto f3 = write_file("h3.csv", good_csv(3, 50));
  const auto f2 = write_file("h2.csv", good_csv(2, 50));
  const auto cal3 = write_file("cal3.json", R"({"status": "ok", "hard_iron": [12, -7, 4],
      "correction": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]})");
  const auto cal2 = write_file("cal2.json", R"({"status": "ok", "hard_iron": [12, -7], "correction": [[1, 0], [0, 1]]})");
  const auto bad = write_file("bad.json", R"({"status": "degenerate", "hard_iron": [0, 0, 0],
      "correction": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]})");
  const auto singular = write_file("singular.json", R"({"status": "ok", "hard_iron": [0, 0, 0],
      "correction": [[1, 0, 0], [0, 0, 0], [0, 0, 1]]})");
  expect_malformed(magcal({"heading", "--calibration", cal3, f3}), "magcal heading", "--accel AX,AY,AZ");
  expect_malformed(magcal({"heading", "--calibration", cal2, "--level", f2}), "magcal heading", "2-axis");
  expect_malformed(magcal({"heading", "--calibration", cal3, "--level", "--accel", "mx,my,mz", f3}),
                   "magcal heading", "exclude each other");
  expect_malformed(magcal({"heading", "--calibration", cal3, "--accel", "ax,ay", f3}), "magcal heading",
                   "--accel must name 3 columns");
  expect_malformed(magcal({"heading", "--calibration", cal3, "--accel", "ax,ay,az", f3}), "magcal heading",
                   "no column named 'ax'");
  expect_malformed(magcal({"heading", "--calibration", bad, "--level", f3}), "magcal heading", "not \"ok\"");
  expect_malformed(magcal({"heading", "--calibration", singular, "--level", f3}), "magcal heading", "singular");
  expect_malformed(magcal({"heading", "--calibration", cal3, "--level", "--columns", "mx,my", f3}),
                   "magcal heading", "--columns must name 3");
  expect_malformed(magcal({"heading", "--calibration", cal3, "--level", (temp().path / "absent.csv").string()}),
                   "magcal heading", "absent.csv");
  // A calibrated value that overflows is an error with its line, as in apply; a log that
  // already has the column heading writes is refused (its output would name it twice).
  const auto huge = write_file("huge.csv", "mx,my,mz\n1,2,3\n1e308,-1e308,1e308\n");
  const auto big = write_file("big.json", R"({"status": "ok", "hard_iron": [0, 0, 0],
      "correction": [[10, 0, 0], [0, 10, 0], [0, 0, 10]]})");
  expect_malformed(magcal({"heading", "--calibration", big, "--level", huge}), "huge.csv:3", "overflows");
  const auto twice = write_file("twice.csv", "mx,my,mz,heading_deg\n1,2,3,0\n2,1,3,0\n");
  expect_malformed(magcal({"heading", "--calibration", cal3, "--level", twice}), "magcal heading",
                   "already has a column 'heading_deg'");
  // Level, and with the temperature column read as an accelerometer that is zero on one row: the
  // rows are all written, the undefined headings empty and counted.
  const Run level = magcal({"heading", "--calibration", cal3, "--level", f3});
  INFO(level.err);
  REQUIRE(level.code == kOk);
  CHECK(has(level.out, "t,mx,my,mz,temp,heading_deg\n"));
  std::string text = good_csv(3, 50);
  text.replace(text.find("temp"), 4, "ax,ay,az");
  std::string rows;
  std::istringstream in(text);
  std::string line;
  int k = 0;
  while (std::getline(in, line)) {
    if (k == 0) rows = line + "\n";
    else rows += line.substr(0, line.rfind(',')) + (k == 7 ? ",0,0,0\n" : ",0.1,-0.2,-9.8\n");
    ++k;
  }
  const auto fa = write_file("ha.csv", rows);
  const Run tilt = magcal({"heading", "--calibration", cal3, "--accel", "ax,ay,az", fa});
  INFO(tilt.err);
  REQUIRE(tilt.code == kOk);
  CHECK(has(tilt.err, "1 row(s) without a heading"));
  std::istringstream out(tilt.out);
  int lines = 0, empty = 0;
  while (std::getline(out, line)) {
    ++lines;
    if (!line.empty() && line.back() == ',') ++empty;
  }
  CHECK(lines == 51);
  CHECK(empty == 1);
}

#ifdef MAGCAL_TEST_HAVE_FIELD
TEST_CASE("field: a good request", "[cli][field]") {
  const Run r = magcal({"field", "--location", "80,0,0", "--date", "2025-01-01", "--field-model",
                        "wmm2025", "--magnetic-path", MAGCAL_TEST_MAGNETIC_DIR});
  INFO(r.err);
  CHECK(r.code == kOk);
  CHECK(all_finite(r.json()));
}

TEST_CASE("field: bad locations, dates and models", "[cli][field]") {
  struct Bad {
    std::vector<std::string> args;
    const char* message;
  };
  const std::string dir = MAGCAL_TEST_MAGNETIC_DIR;
  for (const Bad& b : {
           Bad{{"--location", "abc", "--date", "2025-01-01"}, "--location"},
           Bad{{"--location", "1,2", "--date", "2025-01-01"}, "--location"},
           Bad{{"--location", "nan,0,0", "--date", "2025-01-01"}, "--location"},
           Bad{{"--location", "0,inf,0", "--date", "2025-01-01"}, "--location"},
           Bad{{"--location", "1e300,0,0", "--date", "2025-01-01"}, "atitude"},
           Bad{{"--location", "91,0,0", "--date", "2025-01-01"}, "atitude"},
           Bad{{"--location", "0,0,1e300", "--date", "2025-01-01"}, "eight"},
           Bad{{"--location", "45,10,0", "--date", "2025-13-01"}, "not a calendar date"},
           Bad{{"--location", "45,10,0", "--date", "yesterday"}, "yesterday"},
           Bad{{"--location", "45,10,0", "--date", "1800-01-01"}, ""},
           Bad{{"--location", "45,10,0", "--date", "2031-01-01"}, ""},
       }) {
    std::vector<std::string> args = {"field"};
    args.insert(args.end(), b.args.begin(), b.args.end());
    args.insert(args.end(), {"--magnetic-path", dir});
    const Run r = magcal(args);
    INFO(b.args[1] << " " << b.args[3] << ": " << r.err);
    CHECK(r.code == kMalformed);
    CHECK(has(r.err, b.message));
    CHECK(r.out.empty());
  }
  CHECK(magcal({"field", "--location", "45,10,0"}).code == kMalformed);  // --date missing
  CHECK(magcal({"field", "--location", "45,10,0", "--date", "2025-01-01", "--field-model", "igrf13"}).code ==
        kMalformed);
  const Run no_models = magcal({"field", "--location", "45,10,0", "--date", "2025-01-01",
                                "--magnetic-path", (temp().path / "no_models").string()});
  CHECK(no_models.code == kMalformed);
  CHECK_FALSE(no_models.err.empty());
}

TEST_CASE("fit --location: a zero or unusable reference field is a usage error", "[cli][field]") {
  const auto f = write_file("good_loc.csv", good_csv(3, 200));
  const Run r = magcal({"fit", "--location", "91,0,0", "--date", "2025-01-01", "--magnetic-path",
                        MAGCAL_TEST_MAGNETIC_DIR, f});
  CHECK(r.code == kMalformed);
  CHECK(r.out.empty());
  CHECK(magcal({"fit", "--location", "45,10,0", "--date", "2025-01-01", "--field", "50", f}).code ==
        kMalformed);
}
#endif

namespace {
/// A log (t_s, mx, my, mz in uT, 100 rows/s) whose hard iron changes: 15 s at rest without a
/// magnet; the magnet attached at rest (0.5 s) and 3.5 s at rest with it; 30 s of motion with
/// it; removed during the motion (0.5 s); 10 s of motion without it. `time`: false leaves the
/// time column out.
std::string magnet_log(bool time) {
  std::mt19937_64 rng(21);
  std::normal_distribution<double> noise(0.0, 0.3);
  const Eigen::Vector3d board(1.0, -2.0, 0.5), magnet(18.0, -9.0, 12.0);
  std::string text = time ? "t_s,mx,my,mz\n" : "mx,my,mz\n";
  double a = 0.3, b = 1.1;
  char buf[160];
  for (int k = 0; k < 5950; ++k) {
    const double t = 0.01 * k;
    const bool moving = t >= 19.0;
    if (moving) {
      a += 0.02;
      b += 0.0074;
    }
    double s = t < 15.0 ? 0.0 : t < 15.5 ? (t - 15.0) / 0.5 : t < 49.0 ? 1.0 : t < 49.5 ? (49.5 - t) / 0.5 : 0.0;
    const Eigen::Vector3d u(std::cos(a) * std::sin(b), std::sin(a) * std::sin(b), std::cos(b));
    const Eigen::Vector3d h = 50.0 * u + (1 - s) * board + s * magnet +
                              Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    if (time) std::snprintf(buf, sizeof buf, "%.2f,%.6f,%.6f,%.6f\n", t, h.x(), h.y(), h.z());
    else std::snprintf(buf, sizeof buf, "%.6f,%.6f,%.6f\n", h.x(), h.y(), h.z());
    text += buf;
  }
  return text;
}
}  // namespace

TEST_CASE("fit --window auto: the span of one distortion is found; all and T0,T1 override it", "[cli][fit]") {
  const auto f = write_file("magnet.csv", magnet_log(true));
  // The default with a time column: the magnet is fully on over [15.5, 49.0] s.
  const Run r = magcal({"fit", f});
  INFO(r.err);
  REQUIRE(r.code == kOk);
  const auto j = r.json();
  const auto& w = j["window"];
  CHECK(w["source"] == "auto");
  CHECK(w["t0"].get<double>() >= 15.5);
  CHECK(w["t0"].get<double>() <= 16.0);
  // The end: the magnet leaves over [49.0, 49.5] s, and a block of that ramp whose offset change
  // lies across the field direction of its readings moves |h| little and may pass the block
  // test (gcc's Release and sanitize builds stop at 49.1-49.2, clang's sanitize build at 49.32).
  CHECK(w["t1"].get<double>() <= 49.5);
  CHECK(w["t1"].get<double>() >= 48.5);
  CHECK(w["samples"] == j["samples"]);
  REQUIRE(w["segments"].size() >= 2);
  int chosen = 0;
  for (const auto& s : w["segments"]) chosen += s["chosen"].get<bool>() ? 1 : 0;
  CHECK(chosen >= 1);
  for (int i = 0; i < 3; ++i)
    CHECK(std::abs(j["hard_iron"][i].get<double>() - std::array<double, 3>{18.0, -9.0, 12.0}[std::size_t(i)]) < 0.2);
  CHECK(all_finite(j));
  // --window auto says so too; all takes every row (and fits worse); T0,T1 is the window given.
  CHECK(magcal({"fit", "--window", "auto", f}).json()["window"] == w);
  const auto all = magcal({"fit", "--window", "all", f}).json();
  CHECK(all["window"]["source"] == "all");
  CHECK(all["samples"] == 5950);
  CHECK(all["residual_rms"].get<double>() > 5 * j["residual_rms"].get<double>());
  const auto given = magcal({"fit", "--window", "20,40", f}).json();
  CHECK(given["window"]["source"] == "given");
  CHECK(given["window"]["samples"] == 2001);
  // Without a time column: every row, unless --window auto is asked for (then an error).
  const auto untimed = write_file("magnet_untimed.csv", magnet_log(false));
  const auto u = magcal({"fit", untimed}).json();
  CHECK(u["window"]["source"] == "all");
  CHECK(u["samples"] == 5950);
  expect_malformed(magcal({"fit", "--window", "auto", untimed}), "magcal fit", "needs a time column");
  // A time that runs backwards: a warning and every row by default, an error when asked for.
  std::string back = magnet_log(true);
  const auto at = back.find("\n30.00,");
  REQUIRE(at != std::string::npos);
  back.replace(at + 1, 5, "10.00");
  const auto backwards = write_file("magnet_back.csv", back);
  const Run rb = magcal({"fit", backwards});
  CHECK(has(rb.err, "do not increase"));
  CHECK(rb.json()["window"]["source"] == "all");
  CHECK(has(rb.json()["window"]["auto_reason"].get<std::string>(), "t_s"));
  expect_malformed(magcal({"fit", "--window", "auto", backwards}), "magcal fit", "do not increase");
}

TEST_CASE("fit --plot FILE.svg: the locus before and after and the cells visited", "[cli][fit]") {
  const auto f = write_file("plot.csv", good_csv(3, 400));
  const std::string svg = (temp().path / "fit.svg").string();
  const Run r = magcal({"fit", "--field", "50", "--plot", svg, f});
  INFO(r.err);
  REQUIRE(r.code == kOk);
  const std::string text = read_file(svg);
  CHECK(text.rfind("<?xml", 0) == 0);
  CHECK(has(text, "<svg"));
  CHECK(has(text, "</svg>"));
  CHECK(has(text, "calibrated, circle |B| = 50.0"));
  CHECK(has(text, "cells visited: "));
  CHECK(has(text, " of 72"));
  CHECK_FALSE(has(text, "nan"));
  // 2-D: the 36 sectors of the circle.
  const auto f2 = write_file("plot2.csv", good_csv(2, 300));
  const std::string svg2 = (temp().path / "fit2.svg").string();
  REQUIRE(magcal({"fit", "--dim", "2", "--field", "50", "--plot", svg2, f2}).code == kOk);
  CHECK(has(read_file(svg2), " of 36"));
  // A fit that is not Ok still draws the raw locus and says why there is no calibration.
  const auto flat = write_file("plot_flat.csv", "mx,my,mz\n1,2,3\n1,2,3\n1,2,3\n1,2,3\n");
  const std::string svg3 = (temp().path / "fit3.svg").string();
  const Run bad = magcal({"fit", "--plot", svg3, flat});
  CHECK(bad.code == 3);
  CHECK(has(read_file(svg3), "no calibration"));
  // PNG is the Python CLI's (matplotlib); this one writes SVG and says so.
  expect_malformed(magcal({"fit", "--plot", (temp().path / "fit.png").string(), f}), "magcal fit", "--plot writes SVG");
  expect_malformed(magcal({"fit", "--plot", "/nonexistent-dir/fit.svg", f}), "magcal fit", "cannot write");
}

TEST_CASE("fit: readings at rest (a noise cloud) cannot be calibrated, and say so", "[cli][fit]") {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n(0.0, 0.3);
  std::string text = "mx,my,mz\n";
  char buf[96];
  for (int k = 0; k < 500; ++k) {
    std::snprintf(buf, sizeof buf, "%.4f,%.4f,%.4f\n", 20 + n(rng), -30 + n(rng), 35 + n(rng));
    text += buf;
  }
  const auto f = write_file("rest.csv", text);
  for (const char* model : {"auto", "full", "sphere"}) {
    const Run r = magcal({"fit", "--model", model, f});
    INFO(model << ": " << r.out);
    CHECK(r.code == 3);
    const auto j = r.json();
    CHECK(j["status"] != "ok");
    if (std::string(model) != "auto") {  // auto reports its first candidate's (the axis model's)
      CHECK(j["status"] == "degenerate");
      CHECK(j["reason_code"] == "noise_cloud");
      CHECK(has(j["reason"].get<std::string>(), "not rotated"));
    }
  }
}
