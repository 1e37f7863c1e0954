// magcal: robust statistics without storage: the median of |value| over a filtered sequence,
// for the robust scale of the refinement and the accelerometer's |g| of the alignment.
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>

namespace magcal::detail {

/// Median of |value| over the samples for which `value(k, v)` returns true, in three passes
/// (range; 256 logarithmic bins; 256 linear bins inside the median's bin) and no storage: exact
/// to 1/256 of a bin that spans at most a factor exp(span / 256) of the range.
template <typename Scalar, typename F>
Scalar median_abs(Eigen::Index n, F&& value) noexcept {
  constexpr int B = 256;
  std::int64_t count = 0, zeros = 0;
  Scalar lo = std::numeric_limits<Scalar>::infinity(), hi = Scalar(0), v = Scalar(0);
  for (Eigen::Index k = 0; k < n; ++k) {
    if (!value(k, v)) continue;
    v = std::abs(v);
    ++count;
    if (v == Scalar(0)) {
      ++zeros;
    } else {
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  }
  if (count == 0) return Scalar(0);
  const std::int64_t target = (count - 1) / 2;  // the lower median's rank
  if (target < zeros) return Scalar(0);
  if (!(hi > lo)) return lo;
  const Scalar log_lo = std::log(lo), span = std::log(hi) - log_lo;
  auto log_bin = [&](Scalar x) {
    const Scalar f = (std::log(x) - log_lo) / span * Scalar(B);
    return std::min(B - 1, std::max(0, static_cast<int>(f)));
  };
  std::array<std::int64_t, B> hist{};
  for (Eigen::Index k = 0; k < n; ++k)
    if (value(k, v) && v != Scalar(0)) ++hist[static_cast<std::size_t>(log_bin(std::abs(v)))];
  std::int64_t below = zeros;
  int bin = 0;
  for (; bin < B; ++bin) {
    if (below + hist[static_cast<std::size_t>(bin)] > target) break;
    below += hist[static_cast<std::size_t>(bin)];
  }
  bin = std::min(bin, B - 1);
  const Scalar e0 = std::exp(log_lo + span * Scalar(bin) / Scalar(B));
  const Scalar e1 = std::exp(log_lo + span * Scalar(bin + 1) / Scalar(B));
  // Only values near [e0, e1] can fall in the median's bin: the logarithm is taken for those
  // alone. The margin is wider than log_bin()'s rounding and exp()'s (a few units in the last
  // place of a logarithm of at most 745 in double, 104 in float), so the bins are the same.
  constexpr Scalar margin = std::is_same_v<Scalar, float> ? Scalar(1e-3) : Scalar(1e-9);
  const Scalar near_lo = bin == 0 ? Scalar(0) : e0 * (Scalar(1) - margin);
  const Scalar near_hi = bin == B - 1 ? std::numeric_limits<Scalar>::infinity()
                                      : e1 * (Scalar(1) + margin);
  std::array<std::int64_t, B> fine{};
  for (Eigen::Index k = 0; k < n; ++k) {
    if (!value(k, v) || v == Scalar(0)) continue;
    v = std::abs(v);
    if (v < near_lo || v > near_hi || log_bin(v) != bin) continue;
    const Scalar f = (v - e0) / (e1 - e0) * Scalar(B);
    ++fine[static_cast<std::size_t>(std::min(B - 1, std::max(0, static_cast<int>(f))))];
  }
  int sub = 0;
  for (; sub < B - 1; ++sub) {
    if (below + fine[static_cast<std::size_t>(sub)] > target) break;
    below += fine[static_cast<std::size_t>(sub)];
  }
  return e0 + (Scalar(sub) + Scalar(0.5)) * (e1 - e0) / Scalar(B);
}

}  // namespace magcal::detail
