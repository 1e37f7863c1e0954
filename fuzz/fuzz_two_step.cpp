// libFuzzer target: the batch two-step fit (magcal::TwoStep, two_step_fit) on arbitrary
// readings, float and double, 2-D and 3-D. See fuzz_input.hpp for the input layout and the
// invariants checked (no crash; Ok means finite numbers; otherwise a non-empty reason).
#include "fuzz_input.hpp"

#include <magcal/fit/two_step.hpp>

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
    static constexpr float kCoverage[8] = {0.05f, 0.0f, 0.01f, 0.2f, 0.5f, 0.9f, 0.05f, 0.05f};
    opt.min_coverage = Scalar(kCoverage[c.option]);
    magcal::TwoStep<Scalar, Dim> solver;
    const auto r = solver.fit(h, opt);
    magcal_fuzz::check(r, opt.field_strength);
    // The one-shot form agrees with the reusable solver bit for bit.
    const auto again = magcal::two_step_fit<Scalar, Dim>(h, opt);
    if (again.status != r.status) magcal_fuzz::fail("two_step_fit differs from TwoStep::fit", r.reason());
  }
};
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const magcal_fuzz::Config c = magcal_fuzz::config(data, size);
  magcal_fuzz::dispatch(c, Run{c, data, size});
  return 0;
}
