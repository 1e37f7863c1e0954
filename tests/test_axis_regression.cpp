// The axis model before and after its extraction into a model type (issue 9, part 1): the batch
// fit and the accumulator, float and double, 2-D and 3-D, on fixed cases, against the outputs
// recorded from the code before the change (tests/data/axis_golden.txt, written by this test
// with MAGCAL_WRITE_GOLDEN=<path> set).
//
// Every number is compared relative to the size of its kind (the field for offsets, residuals
// and first-step states; 1 for the correction and the coverage). On x86-64 without FMA, the
// machine the golden file was recorded on, statuses and counts must be equal and every number
// within the tolerances below (the two-step's arithmetic has been reordered twice since the
// recording, each time measured and documented here). Elsewhere
// the comparison is skipped, with a message: the inputs are drawn with libm-dependent
// distributions (std::normal_distribution rejects draws, so a different last bit of log or cos
// shifts the whole stream), and measured under qemu-aarch64 they are other samples altogether
// (coverage 0.879 against 0.898 for the first case), not the same ones rounded differently.
#include "catch.hpp"
#include "test_support.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

using namespace magcal;

namespace {

#if defined(__x86_64__) && !defined(__FMA__)
constexpr bool kExact = true;
#else
constexpr bool kExact = false;
#endif

// The streaming cases since the accumulator sums distinct moments (issue 11): the same sums in
// another rounding, so they are compared to a tolerance (the batch cases too, below).
// Double: 5e-12 of each value's scale. Measured 8.6e-14 when the moments came in; the 2-D
// span-120 cases with the field estimated are ill-conditioned, and there double's own error
// (against the same sums in long double, k_0 relative to field^2, 300 seeds of that case) is
// RMS 1.7e-12 and worst 2.0e-11 for add() before the 2-D double models alternated two banks
// (2026-12-24), RMS 7.7e-13 and worst 6.5e-12 after; one golden case (stream-prior-weights)
// moved from 8.2e-13 to 1.2e-12 of its scale with that, the golden itself 5e-13 from the
// long-double value. Float: 3e-4 of the scale, 5x the
// largest difference measured when the moments came in (6.1e-5, x86-64, g++ 12; the test prints
// it): rounding the same sums differently moves a float result by about its own rounding error.
constexpr double kStreamDouble = 5e-12;
constexpr double kStreamFloat = 3e-4;
// But a float stream's residual RMS: sqrt(g_PP - theta' rhs), a difference of sums of order
// N R^4 that cancel to about N sigma^2 R^2, so in float it is rounding, not the data, at
// 1e-4-1e-3 of the field: against the double stream of the same readings (2-D axis, 700
// readings, noise 1e-3 of the field, 200 seeds) RMS 2.2e-4 and worst 9.7e-4 of the field before
// add() counted the constant moment and alternated partial sums (2026-12-23), 1.4e-4 and 8.3e-4
// after; one golden case moved by 4.9e-4. Compared to 2e-3 of the field (a factor of 2 of a
// residual at this noise would still fail).
constexpr double kStreamFloatResidual = 2e-3;
// The batch fits: since issue 11's second pass the QR applies each reflector to a block of 128
// rows with the dot products formed in SIMD lanes side by side (two_step.hpp), a different
// rounding of the same factorisation, and step two's root prod(a_i) = 1 is taken with sqrt and
// cbrt (detail/roots.hpp; std::pow linked powf into a bare-metal image). Measured when the QR
// changed (x86-64, g++ 12): 1.3e-14 of the scale in double, 1.2e-5 in float (with the field
// estimated; 3.0e-6 with it known, 4.8e-7 for the float residuals); one tolerance per scalar,
// about 8x the largest of those (the estimated-field cases set it). Before, the batch cases with the field known matched to the bit. The float residuals
// also depend on the processor: Eigen's float square root (EIGEN_FAST_MATH) is rsqrtps refined by
// one Newton step, and rsqrtps is specified only to 1.5 x 2^-12 (an AMD EPYC Zen 1 and the
// Intel Xeon of the recording differed by 1.3e-9 to 7.6e-9 of the field, 2026-12-18).
constexpr double kBatchDouble = 1e-13;
constexpr double kBatchFloat = 1e-4;

struct Record {
  std::string name;
  std::vector<double> values;  // status, samples, rejected, field_estimated, then the numbers
  std::vector<double> scales;  // the size each value is compared relative to
  std::vector<bool> residual;  // a residual (RMS or largest): its largest difference is printed apart
};

template <typename Scalar, int Dim>
Record record(const std::string& name, const FitResult<Scalar, Dim>& r, double field) {
  Record rec;
  rec.name = name;
  auto put = [&](double v, double scale, bool residual = false) {
    rec.values.push_back(v);
    rec.scales.push_back(scale);
    rec.residual.push_back(residual);
  };
  put(double(static_cast<int>(r.status)), 0);
  put(double(r.samples), 0);
  put(double(r.rejected), 0);
  put(r.field_estimated ? 1.0 : 0.0, 0);
  put(double(r.coverage), 1.0);
  if (!r.ok()) return rec;
  for (int i = 0; i < Dim; ++i) put(double(r.calibration.hard_iron()(i)), field);
  for (int i = 0; i < Dim; ++i)
    for (int k = 0; k < Dim; ++k) put(double(r.calibration.correction()(i, k)), 1.0);
  put(double(r.field_strength), field);
  put(double(r.residual_rms), field, true);
  put(double(r.residual_max), field, true);
  put(r.residual_max_known ? 1.0 : 0.0, 0);
  // First-step states: b_x, k_i, k_i b_i (data's unit or unitless) and k_0 (unit squared).
  for (int i = 0; i < 2 * Dim; ++i) {
    const double scale = i == 2 * Dim - 1 ? field * field : (i == 0 || i % 2 == 0 ? field : 1.0);
    put(double(r.first_step(i)), scale);
  }
  return rec;
}

template <int Dim>
Eigen::Matrix<double, Dim, Eigen::Dynamic> directions(Eigen::Index n, double span,
                                                       std::mt19937_64& rng) {
  if constexpr (Dim == 3) {
    std::normal_distribution<double> g(0.0, 1.0);
    const Eigen::Vector3d pole(g(rng), g(rng), g(rng));
    return sim::cap_directions(n, span, rng, pole);
  } else {
    std::uniform_real_distribution<double> start(0.0, 360.0);
    return sim::arc_directions(n, span, rng, start(rng));
  }
}

template <typename Scalar, int Dim>
void cases(std::vector<Record>& out) {
  const char* type = sizeof(Scalar) == 4 ? "float" : "double";
  const double field = 48500.0;
  const double spans[] = {Dim == 3 ? 180.0 : 360.0, Dim == 3 ? 90.0 : 120.0};
  int index = 0;
  for (double span : spans) {
    for (double noise : {0.001, 0.02}) {
      for (bool known : {true, false}) {
        ++index;
        std::mt19937_64 rng(70000 + 100 * Dim + 10 * index);
        const auto truth = sim::random_axis_truth<Dim>(2.0 * field, 0.8, 1.2, rng);
        const Eigen::Index n = 700;
        const auto h = sim::readings<Scalar, Dim>(truth, field, noise * field,
                                                  directions<Dim>(n, span, rng), rng);
        TwoStepOptions<Scalar> opt;
        if (known) opt.field_strength = Scalar(field);
        char name[96];
        std::snprintf(name, sizeof name, "%s%d span%.0f noise%.3f %s", type, Dim, span, noise,
                      known ? "given" : "estimated");
        out.push_back(record(std::string(name) + " batch", two_step_fit<Scalar, Dim>(h, opt), field));
        // Streaming: centred on the first sample; on a prior; forgetting; two halves merged
        // onto different references.
        TwoStepAccumulator<Scalar, Dim> first, prior(truth.hard_iron().template cast<Scalar>()),
            forget, half_a, half_b(h.col(n - 1));
        forget.set_forgetting_factor(Scalar(0.999));
        for (Eigen::Index k = 0; k < n; ++k) {
          first.add(h.col(k));
          prior.add(h.col(k), Scalar(1 + (k % 3)));
          forget.add(h.col(k));
          (k < n / 2 ? half_a : half_b).add(h.col(k));
        }
        half_a.merge(half_b);
        out.push_back(record(std::string(name) + " stream", first.solve(opt), field));
        out.push_back(record(std::string(name) + " stream-prior-weights", prior.solve(opt), field));
        out.push_back(record(std::string(name) + " stream-forget", forget.solve(opt), field));
        out.push_back(record(std::string(name) + " stream-merged", half_a.solve(opt), field));
      }
    }
  }
  // Refusals keep their status (the coverage is recorded with them).
  std::mt19937_64 rng(79000 + Dim);
  const auto truth = sim::random_axis_truth<Dim>(field, 0.9, 1.1, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u = directions<Dim>(200, Dim == 3 ? 180.0 : 360.0, rng);
  u.row(Dim - 1).setZero();  // 3-D: planar; 2-D: colinear
  for (Eigen::Index k = 0; k < u.cols(); ++k)
    if (u.col(k).norm() > 0) u.col(k).normalize();
  const auto flat = sim::readings<Scalar, Dim>(truth, field, 1e-3 * field, u, rng);
  TwoStepAccumulator<Scalar, Dim> acc;
  for (Eigen::Index k = 0; k < flat.cols(); ++k) acc.add(flat.col(k));
  out.push_back(record(std::string(type) + std::to_string(Dim) + " flat batch",
                       two_step_fit<Scalar, Dim>(flat, {}), field));
  out.push_back(record(std::string(type) + std::to_string(Dim) + " flat stream", acc.solve(), field));
}

std::vector<Record> all_cases() {
  std::vector<Record> out;
  cases<float, 2>(out);
  cases<double, 2>(out);
  cases<float, 3>(out);
  cases<double, 3>(out);
  return out;
}

std::string golden_path() { return std::string(MAGCAL_TEST_DATA_DIR) + "/axis_golden.txt"; }

}  // namespace

TEST_CASE("axis fits equal the outputs recorded before the model became a type", "[regression]") {
  if (!kExact && !std::getenv("MAGCAL_WRITE_GOLDEN")) {
    WARN("axis regression skipped: the golden outputs were recorded on x86-64 without FMA, and "
         "this platform draws other inputs from the same seeds (see the file comment)");
    return;
  }
  const auto now = all_cases();
  if (const char* write = std::getenv("MAGCAL_WRITE_GOLDEN")) {
    std::ofstream f(write);
    f << "# magcal axis-model outputs (tests/test_axis_regression.cpp); hex floats\n";
    for (const auto& r : now) {
      f << r.name << '|';
      for (double v : r.values) {
        char buf[40];
        std::snprintf(buf, sizeof buf, " %a", v);
        f << buf;
      }
      f << '\n';
    }
    WARN("wrote " << write);
    return;
  }
  std::ifstream f(golden_path());
  REQUIRE(f.good());
  std::map<std::string, std::vector<double>> golden;
  std::string line;
  while (std::getline(f, line)) {
    if (line.empty() || line[0] == '#') continue;
    const auto bar = line.find('|');
    REQUIRE(bar != std::string::npos);
    std::istringstream in(line.substr(bar + 1));
    std::vector<double> v;
    std::string tok;
    while (in >> tok) v.push_back(std::strtod(tok.c_str(), nullptr));
    golden[line.substr(0, bar)] = v;
  }
  REQUIRE(golden.size() == now.size());
  double worst_double = 0, worst_float = 0, worst_stream_double = 0, worst_stream_float = 0;
  double worst_est_double = 0, worst_est_float = 0, worst_float_residual = 0, worst_stream_float_residual = 0;
  for (const auto& r : now) {
    INFO(r.name);
    REQUIRE(golden.count(r.name) == 1);
    const auto& g = golden[r.name];
    REQUIRE(g.size() == r.values.size());
    const bool is_float = r.name.rfind("float", 0) == 0;
    const bool streaming = r.name.find(" stream") != std::string::npos;
    const bool estimated = !streaming && r.name.find(" estimated") != std::string::npos;
    const double tol = streaming ? (is_float ? kStreamFloat : kStreamDouble) : (is_float ? kBatchFloat : kBatchDouble);
    for (std::size_t i = 0; i < g.size(); ++i) {
      INFO("value " << i << ": now " << r.values[i] << ", recorded " << g[i]);
      if (r.scales[i] == 0) {
        CHECK(r.values[i] == g[i]);  // status, counts, flags
        continue;
      }
      const double rel = std::abs(r.values[i] - g[i]) / r.scales[i];
      const bool float_residual = is_float && !streaming && !estimated && r.residual[i];
      const bool stream_float_residual = is_float && streaming && r.residual[i];
      const double allowed = stream_float_residual ? kStreamFloatResidual : tol;
      double& worst = stream_float_residual ? worst_stream_float_residual
                      : streaming      ? (is_float ? worst_stream_float : worst_stream_double)
                      : estimated    ? (is_float ? worst_est_float : worst_est_double)
                      : float_residual ? worst_float_residual
                                       : (is_float ? worst_float : worst_double);
      worst = std::max(worst, rel);
      CHECK(rel <= allowed);
    }
  }
  std::printf("axis regression: %zu cases; largest relative difference: batch double %.3g, float "
              "%.3g, float residuals %.3g; with the field estimated double %.3g, float %.3g (batch "
              "<= %.0e double, %.0e float); streaming double %.3g (<= %.0e), float %.3g (<= %.0e), "
              "float residuals %.3g (<= %.0e)\n",
              now.size(), worst_double, worst_float, worst_float_residual, worst_est_double,
              worst_est_float, kBatchDouble, kBatchFloat, worst_stream_double, kStreamDouble,
              worst_stream_float, kStreamFloat, worst_stream_float_residual, kStreamFloatResidual);
}
