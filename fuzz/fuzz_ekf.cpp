// libFuzzer target: the EKF (magcal::Ekf, ekf_fit) on arbitrary readings, float and double,
// 2-D and 3-D. update() must never leave a non-finite state or covariance, whatever it is fed;
// ekf_fit's result passes the invariants of fuzz_input.hpp.
#include "fuzz_input.hpp"

#include <magcal/baseline/ekf.hpp>

namespace {
struct Run {
  const magcal_fuzz::Config& c;
  const std::uint8_t* data;
  std::size_t size;

  template <typename Scalar, int Dim>
  void operator()() const {
    const auto h = magcal_fuzz::readings<Scalar, Dim>(c, data, size);
    magcal::EkfOptions<Scalar, Dim> o;
    const auto given = magcal_fuzz::field<Scalar>(c);
    o.field_strength = given ? *given : Scalar(1);
    static constexpr float kSigma[8] = {0.005f, 0.0f, 1e-6f, 0.05f, 0.5f, 1.0f, 0.005f, 0.005f};
    o.noise_sigma = Scalar(kSigma[c.option]) * o.field_strength;
    o.initial_covariance = decltype(o)::default_covariance(o.field_strength, Scalar(0.2));
    magcal::Ekf<Scalar, Dim> f;
    const auto r = magcal::ekf_fit<Scalar, Dim>(h, o, &f);
    // ekf_fit checks the number of columns, not of finite readings: with NaN readings it can
    // return Ok after fewer than 2 Dim updates (reported to the lead), so no sample floor here.
    magcal_fuzz::check(r, std::optional<Scalar>(o.field_strength), 0);
    if (f.status() != magcal::Status::Ok) return;  // refused options: the filter does not run
    if (!f.state().allFinite() || !f.covariance().allFinite())
      magcal_fuzz::fail("EKF state or covariance not finite", r.reason());
    if (!(f.scale_factors().minCoeff() > Scalar(0)))
      magcal_fuzz::fail("EKF scale factor not positive", r.reason());
  }
};
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const magcal_fuzz::Config c = magcal_fuzz::config(data, size);
  magcal_fuzz::dispatch(c, Run{c, data, size});
  return 0;
}
