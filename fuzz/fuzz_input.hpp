// magcal fuzzing: turns libFuzzer's bytes into estimator inputs, and the checks every result
// must pass.
//
// Layout of an input: byte 0 selects the configuration, byte 1 a scale, the rest are readings.
//   byte 0, bit 0     Scalar: 0 float, 1 double
//           bit 1     Dim: 0 two, 1 three
//           bit 2     a reference field strength is given (else estimated)
//           bits 3-4  encoding of the readings: 0 raw Scalar bytes (any bit pattern: NaN, Inf,
//                     subnormals, 1e300), 1-3 little-endian int16 times 2^(byte 1 - 128) (finite,
//                     structured data over the whole exponent range)
//           bits 5-7  options: min_coverage index, forgetting factor index (accumulator)
//   byte 1            exponent of the scale (int16 encodings) and of the field strength
// A reading is Dim consecutive values; a trailing partial reading is dropped.
#pragma once

#include <magcal/fit/fit_result.hpp>

#include <Eigen/Core>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <vector>

namespace magcal_fuzz {

struct Config {
  bool is_double = false;
  int dim = 3;
  bool field_given = false;
  int encoding = 0;
  int option = 0;
  int exponent = 0;  // byte 1 - 128
};

inline Config config(const std::uint8_t* data, std::size_t size) {
  Config c;
  const std::uint8_t b0 = size > 0 ? data[0] : 0;
  c.is_double = (b0 & 1) != 0;
  c.dim = (b0 & 2) != 0 ? 3 : 2;
  c.field_given = (b0 & 4) != 0;
  c.encoding = (b0 >> 3) & 3;
  c.option = (b0 >> 5) & 7;
  c.exponent = size > 1 ? int(data[1]) - 128 : 0;
  return c;
}

/// The readings, one per column (Scalar, Dim), decoded from data[2..].
template <typename Scalar, int Dim>
Eigen::Matrix<Scalar, Dim, Eigen::Dynamic> readings(const Config& c, const std::uint8_t* data,
                                                    std::size_t size) {
  const std::uint8_t* p = data + (size > 2 ? 2 : size);
  const std::size_t bytes = size > 2 ? size - 2 : 0;
  const std::size_t width = c.encoding == 0 ? sizeof(Scalar) : 2;
  const std::size_t n = bytes / (width * Dim);
  Eigen::Matrix<Scalar, Dim, Eigen::Dynamic> h(Dim, static_cast<Eigen::Index>(n));
  const Scalar scale = std::ldexp(Scalar(1), c.exponent);
  for (std::size_t k = 0; k < n; ++k) {
    for (int i = 0; i < Dim; ++i) {
      const std::uint8_t* q = p + (k * Dim + std::size_t(i)) * width;
      Scalar v;
      if (c.encoding == 0) {
        std::memcpy(&v, q, sizeof(Scalar));
      } else {
        const std::int16_t s = static_cast<std::int16_t>(std::uint16_t(q[0]) | (std::uint16_t(q[1]) << 8));
        v = Scalar(s) * scale;
      }
      h(i, static_cast<Eigen::Index>(k)) = v;
    }
  }
  return h;
}

/// The reference field strength for the configuration: given (a positive power of two near
/// the data's scale, times 2^15 / 2 for the int16 encodings) or estimated.
template <typename Scalar>
std::optional<Scalar> field(const Config& c) {
  if (!c.field_given) return std::nullopt;
  return std::ldexp(Scalar(1), c.exponent + (c.encoding == 0 ? 0 : 14));
}

[[noreturn]] inline void fail(const char* what, const char* reason) {
  std::fprintf(stderr, "magcal fuzz: invariant violated: %s (reason: '%s')\n", what, reason);
  std::abort();
}

/// Every result: a non-Ok result has a non-empty reason; an Ok result has finite numbers, a
/// positive field strength, the given one when one was given, and positive scale factors.
/// `min_samples`: the fewest samples an Ok result may have used (the two-step estimators need
/// 2 Dim; ekf_fit counts its input's columns, not the finite ones).
template <typename Scalar, int Dim>
void check(const magcal::FitResult<Scalar, Dim>& r, std::optional<Scalar> given,
           std::int64_t min_samples = 2 * Dim) {
  const char* reason = r.reason();
  if (reason == nullptr || reason[0] == '\0') fail("empty reason", "");
  if (std::strlen(reason) >= 224) fail("reason not terminated", "");
  if (!r.ok()) return;
  const auto& cal = r.calibration;
  if (!cal.hard_iron().allFinite()) fail("Ok with a non-finite hard iron", reason);
  if (!cal.correction().allFinite()) fail("Ok with a non-finite correction", reason);
  if (!(std::isfinite(r.field_strength) && r.field_strength > Scalar(0)))
    fail("Ok with a non-finite or non-positive field strength", reason);
  if (given && r.field_strength != *given) fail("Ok with a field other than the given one", reason);
  if (!std::isfinite(r.residual_rms) || !(r.residual_rms >= Scalar(0)))
    fail("Ok with a non-finite residual RMS", reason);
  if (!std::isfinite(r.residual_max)) fail("Ok with a non-finite residual max", reason);
  if (!std::isfinite(r.coverage)) fail("Ok with a non-finite coverage", reason);
  if (!r.first_step.allFinite()) fail("Ok with non-finite first-step states", reason);
  if (!(cal.correction().diagonal().minCoeff() > Scalar(0)))
    fail("Ok with a non-positive scale factor", reason);
  if (r.samples < min_samples) fail("Ok with fewer samples than parameters", reason);
}

/// Calls f.template operator()<Scalar, Dim>() for the input's configuration.
template <typename F>
void dispatch(const Config& c, F&& f) {
  if (c.is_double) {
    if (c.dim == 3) f.template operator()<double, 3>();
    else f.template operator()<double, 2>();
  } else {
    if (c.dim == 3) f.template operator()<float, 3>();
    else f.template operator()<float, 2>();
  }
}

}  // namespace magcal_fuzz
