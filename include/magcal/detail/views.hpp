// magcal: argument types kept out of template argument deduction, and the Eigen views of 3 x N
// sample matrices that the attitude functions take (Scalar comes from the options or the
// calibration, so a Matrix3Xd, a Map or a block all bind without a copy).
#pragma once

#include <Eigen/Core>

namespace magcal::detail {

/// Keeps an argument out of template argument deduction (C++20's std::type_identity_t), so that
/// a double literal can be passed where Scalar is float.
template <typename T>
struct non_deduced {
  using type = T;
};
template <typename T>
using non_deduced_t = typename non_deduced<T>::type;

template <typename Scalar>
using Mat3X = Eigen::Matrix<Scalar, 3, Eigen::Dynamic>;
// Views in a non-deduced context: Scalar comes from the calibration or the options.
template <typename Scalar>
using View3X = non_deduced_t<Eigen::Ref<const Mat3X<Scalar>>>;
template <typename Scalar>
using ViewX = non_deduced_t<Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>>;
template <typename Scalar>
using Out3X = non_deduced_t<Eigen::Ref<Mat3X<Scalar>>>;

}  // namespace magcal::detail
