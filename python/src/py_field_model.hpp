// SPDX-License-Identifier: BSD-3-Clause
// The Python CcFieldModel (bind_model.cpp; observability_chi takes it too).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "arrays.hpp"
#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"

namespace ballchain::python {

/// CcFieldModel with what it needs to give the balls' moments too (for
/// comparisons with other field codes, such as magpylib's spheres).
class PyFieldModel : public CcFieldModel {
 public:
  explicit PyFieldModel(const RigModel& rig) : CcFieldModel(rig), moment_Am2_(rig.chain.moment_Am2) {}

  /// Ball moments mu_k t_k, world frame, A m^2: (num_balls, 3).
  RowMatrix moments_Am2(const Eigen::Vector2d& gamma) const {
    RowMatrix out(num_balls(), 3);
    shape_model().walk(gamma, false, [&](int k, const BallPoint<double, 2>& point) {
      out.row(k - 1) = moment_Am2_[k - 1] * point.t.transpose();
    });
    return out;
  }

 private:
  std::vector<double> moment_Am2_;
};

}  // namespace ballchain::python
