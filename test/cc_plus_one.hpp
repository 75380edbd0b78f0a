// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// What the test models built on constant curvature with one parameter more
// share (test_shape_models.cpp's insertion, test_shape_prior.cpp's roll):
// x = (gamma_x, gamma_y, extra), a vector space, the disk bound on gamma
// only. Each adds its kDim, info(), walk, seeds and what else it needs.
#include <Eigen/Core>

#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/rig_model.hpp"

namespace ballchain::test {

class CcPlusOne {
 public:
  using Params = Eigen::Vector3d;

  explicit CcPlusOne(const RigModel& rig) : cc_(rig) {}
  int num_balls() const { return cc_.num_balls(); }
  Params plus(const Params& x, const Params& d) const { return x + d; }
  Params minus(const Params& y, const Params& x) const { return y - x; }
  double bound_excess(const Params& x, Params* normal) const {
    Eigen::Vector2d n2;
    const double e = cc_.bound_excess(x.head<2>(), normal != nullptr ? &n2 : nullptr);
    if (normal != nullptr) *normal << n2, 0.0;
    return e;
  }
  bool project(Params& x) const {
    Eigen::Vector2d g = x.head<2>();
    const bool moved = cc_.project(g);
    x.head<2>() = g;
    return moved;
  }
  double seed_separation(const EstimatorOptions& o) const { return cc_.seed_separation(o); }

 protected:
  ConstantCurvature cc_;
};

}  // namespace ballchain::test
