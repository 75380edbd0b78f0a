// SPDX-License-Identifier: BSD-3-Clause
// The instantiations that shape_estimator.hpp and shape_filter.hpp declare
// `extern template`: 12 channels (four sensors) and the dynamic size.

#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"

namespace ballchain {

template class ShapeEstimator<ConstantCurvature, Eigen::Dynamic>;
template class ShapeEstimator<ConstantCurvature, 12>;
template class ShapeFilter<ConstantCurvature, Eigen::Dynamic>;
template class ShapeFilter<ConstantCurvature, 12>;

}  // namespace ballchain
