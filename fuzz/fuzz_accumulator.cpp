// libFuzzer target: the streaming accumulator (magcal::TwoStepAccumulator) on arbitrary
// readings, float and double, 2-D and 3-D: add() every reading (weights and forgetting from the
// input), solve() half way and at the end, and merge() two halves accumulated about different
// references. See fuzz_input.hpp for the layout and the invariants.
#include "fuzz_input.hpp"

#include <magcal/fit/two_step_accumulator.hpp>

namespace {
struct Run {
  const magcal_fuzz::Config& c;
  const std::uint8_t* data;
  std::size_t size;

  template <typename Scalar, int Dim>
  void operator()() const {
    const auto h = magcal_fuzz::readings<Scalar, Dim>(c, data, size);
    magcal::TwoStepOptions<Scalar> opt;
    opt.field_strength = magcal_fuzz::field<Scalar>(c);
    static constexpr float kLambda[8] = {1.0f, 1.0f, 0.999f, 0.9f, 1.0f, 0.5f, 1.0f, 1e-3f};
    magcal::TwoStepAccumulator<Scalar, Dim> all, first, second;
    all.set_forgetting_factor(Scalar(kLambda[c.option]));
    const Eigen::Index n = h.cols();
    std::int64_t rejected = 0;
    for (Eigen::Index k = 0; k < n; ++k) {
      // Every seventh reading weighted by its own first component (may be negative, NaN...).
      const Scalar w = k % 7 == 3 ? h(0, k) : Scalar(1);
      if (!all.add(h.col(k), w)) ++rejected;
      (k < n / 2 ? first : second).add(h.col(k), w);
      if (k == n / 2) magcal_fuzz::check(all.solve(opt), opt.field_strength);
    }
    if (all.rejected() != rejected) magcal_fuzz::fail("rejected count is wrong", "");
    magcal_fuzz::check(all.solve(opt), opt.field_strength);
    first.merge(second);  // different references: re-centred exactly
    magcal_fuzz::check(first.solve(opt), opt.field_strength);
    magcal::TwoStepAccumulator<Scalar, Dim> about_zero(Eigen::Matrix<Scalar, Dim, 1>::Zero());
    for (Eigen::Index k = 0; k < n; ++k) about_zero.add(h.col(k));
    magcal_fuzz::check(about_zero.solve(opt), opt.field_strength);
  }
};
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const magcal_fuzz::Config c = magcal_fuzz::config(data, size);
  magcal_fuzz::dispatch(c, Run{c, data, size});
  return 0;
}
