// Compiled with -fno-exceptions -fno-rtti: the core headers must not need either. The embedded
// profile is float: every float estimator and filter is instantiated here (plus a few double
// ones, so that both scalar types go through the flags).
#include "all_headers.inc"

template class magcal::TwoStep<float, 2>;
template class magcal::TwoStep<float, 3>;
template class magcal::TwoStep<double, 2>;
template class magcal::TwoStepAccumulator<float, 3>;
template class magcal::TwoStepAccumulator<float, 2>;
template class magcal::TwoStepAccumulator<double, 3>;
template class magcal::Calibration<float, 2>;
template class magcal::Ekf<float, 2>;
template class magcal::Ekf<float, 3>;
template magcal::FitResult<float, 3> magcal::ekf_fit<float, 3>(
    const Eigen::Matrix<float, 3, Eigen::Dynamic>&, const magcal::EkfOptions<float, 3>&,
    magcal::Ekf<float, 3>*);

// Heading (heading.hpp): float and double.
template magcal::HeadingResult<float> magcal::magnetic_heading_deg<float>(
    const Eigen::Matrix<float, 2, 1>&) noexcept;
template magcal::HeadingResult<float> magcal::tilt_compensated_heading_deg<float>(
    const Eigen::Matrix<float, 3, 1>&, const magcal::RollPitch<float>&, float) noexcept;
template magcal::HeadingResult<float> magcal::tilt_compensated_heading_deg<float>(
    const Eigen::Matrix<float, 3, 1>&, const Eigen::Matrix<float, 3, 1>&, float) noexcept;
template magcal::RollPitchResult<float> magcal::roll_pitch_from_specific_force<float>(
    const Eigen::Matrix<float, 3, 1>&, float) noexcept;
template magcal::HeadingResult<float> magcal::true_heading_deg<float>(
    const magcal::HeadingResult<float>&, float) noexcept;
template magcal::HeadingResult<double> magcal::tilt_compensated_heading_deg<double>(
    const Eigen::Matrix<double, 3, 1>&, const Eigen::Matrix<double, 3, 1>&, double) noexcept;

// The tilt smoother (tilt.hpp): float and double.
template magcal::TiltResult<float> magcal::smooth_gravity<float>(
    const magcal::detail::View3X<float>&, const magcal::detail::View3X<float>&,
    const magcal::detail::ViewX<float>&, const magcal::TiltOptions<float>&,
    magcal::detail::Out3X<float>) noexcept;
template magcal::TiltResult<double> magcal::smooth_gravity<double>(
    const magcal::detail::View3X<double>&, const magcal::detail::View3X<double>&,
    const magcal::detail::ViewX<double>&, const magcal::TiltOptions<double>&,
    magcal::detail::Out3X<double>) noexcept;
