// SPDX-License-Identifier: BSD-3-Clause
#include "frame_estimator.hpp"

#include "ballchain/lcm/convert.hpp"

namespace ballchain::server::detail {

FrameEstimator::FrameEstimator(const Setup& setup, bool filter) {
  if (filter) {
    filter_.emplace(rig_model(setup));
  } else {
    estimator_.emplace(rig_model(setup));
  }
}

EstimateStatus FrameEstimator::estimate(const EstimatorFrame& frame, shape_t& out) {
  const int n = filter_ ? filter_->num_channels() : estimator_->num_channels();
  const Eigen::Map<const Eigen::VectorXd> q(frame.q_T, n);
  if (filter_) {
    const FilterEstimate e = filter_->update(q, frame.sample_time_s);
    out = lcm::to_message(e, 0, 0, 0);
    return e.shape.status;
  }
  const ShapeEstimate e = estimator_->track(q);
  out = lcm::to_message(e, 0, 0, 0);
  return e.status;
}

}  // namespace ballchain::server::detail
