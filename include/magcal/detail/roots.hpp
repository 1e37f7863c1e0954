// magcal: the positive roots step two needs, from sqrt and cbrt rather than std::pow: pow links
// a general power function (powf and its helpers, about 2 kB of a Cortex-M4F image; see
// scripts/baremetal.sh) and is not correctly rounded anyway, while sqrt is and cbrt is small.
#pragma once

#include <cmath>

namespace magcal::detail {

/// x^(1/N) for x >= 0 and N in {1, 2, 3, 4, 6}.
template <int N, typename Scalar>
Scalar positive_root(Scalar x) noexcept {
  static_assert(N == 1 || N == 2 || N == 3 || N == 4 || N == 6, "magcal: root of unsupported order");
  if constexpr (N == 1) return x;
  else if constexpr (N == 2) return std::sqrt(x);
  else if constexpr (N == 3) return std::cbrt(x);
  else if constexpr (N == 4) return std::sqrt(std::sqrt(x));
  else return std::sqrt(std::cbrt(x));
}

}  // namespace magcal::detail
