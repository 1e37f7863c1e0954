// magcal: options checked from one table per options type.
//
// Each options type keeps, beside its definition, a table of rows {name, check}: the check reads
// the option, reports its value in the estimator's scalar type and says whether it is in range.
// The estimator walks the table (first_invalid_option) and puts the failing row's name, index and
// value on its reason (BasicReason::named, counts, values), so the text names the option from the
// same row that checked it: no list of names kept in step with a list of checks.
#pragma once

#include <cmath>
#include <cstddef>

namespace magcal {

/// One row of an options type's check table. `check` sets `value` to the option's value (as a
/// Scalar: an integer or an enum converted, the orthogonality error of a matrix) and returns
/// whether it is in range.
template <typename Options, typename Scalar>
struct OptionCheck {
  const char* name;
  bool (*check)(const Options& options, Scalar& value) noexcept;
};

/// The failing row of a check table.
template <typename Scalar>
struct InvalidOption {
  int index = -1;             ///< the row, -1 when every option is in range
  const char* name = nullptr; ///< the option's name (static text)
  Scalar value = Scalar(0);   ///< its value
  explicit operator bool() const noexcept { return index >= 0; }
};

/// The first row of `table` that `options` fails (in the table's order), or index -1.
template <typename Options, typename Scalar, std::size_t N>
InvalidOption<Scalar> first_invalid_option(const OptionCheck<Options, Scalar> (&table)[N],
                                           const Options& options) noexcept {
  InvalidOption<Scalar> out;
  for (std::size_t i = 0; i < N; ++i) {
    Scalar value = Scalar(0);
    if (!table[i].check(options, value)) {
      out.index = static_cast<int>(i);
      out.name = table[i].name;
      out.value = value;
      return out;
    }
  }
  return out;
}

namespace detail {
/// The ranges the tables use; NaN is in none of them.
template <typename Scalar>
bool finite_at_least(Scalar v, Scalar lo) noexcept {
  return std::isfinite(v) && v >= lo;
}
template <typename Scalar>
bool finite_above(Scalar v, Scalar lo) noexcept {
  return std::isfinite(v) && v > lo;
}
/// [0, 1)
template <typename Scalar>
bool unit_fraction(Scalar v) noexcept {
  return v >= Scalar(0) && v < Scalar(1);
}

/// The rows most options share, for a member M of the options type O: finite and >= 0, finite
/// and > 0, an integer count >= 1.
template <typename O, typename Scalar, Scalar O::*M>
bool finite_non_negative(const O& o, Scalar& v) noexcept {
  return finite_at_least(v = o.*M, Scalar(0));
}
template <typename O, typename Scalar, Scalar O::*M>
bool finite_positive(const O& o, Scalar& v) noexcept {
  return finite_above(v = o.*M, Scalar(0));
}
template <typename O, typename Scalar, int O::*M>
bool at_least_one(const O& o, Scalar& v) noexcept {
  return (v = Scalar(o.*M)) >= Scalar(1);
}
}  // namespace detail

}  // namespace magcal
