// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// A frame of raw readings with the shape it was taken at: the input of the
// calibrations and the output of a simulated rig.

#include <Eigen/Core>

namespace ballchain {

/// A labelled frame: the true shape and the raw measurement.
struct LabelledFrame {
  Eigen::Vector2d gamma = Eigen::Vector2d::Zero();
  Eigen::VectorXd field_T;
};

}  // namespace ballchain
