// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// ChainFieldSource: the field each simulated sensor of a board sees, from
// the forward model (CcFieldModel) along a BoardTrajectory, plus a constant
// background (Earth) field: what the simavr board's MLX90393s convert.

#include <Eigen/Core>
#include <array>

#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/trajectory.hpp"

namespace ballchain {

class ChainFieldSource {
 public:
  ChainFieldSource(const Setup& setup, const BoardTrajectory& trajectory,
                   const Eigen::Vector3d& background_T = Eigen::Vector3d::Zero());
  /// Shape at time t_s (seconds since the board's reset).
  Eigen::Vector2d gamma_at(double t_s) const { return trajectory_.gamma_at(t_s); }
  /// Sensor j's field in its own frame, tesla, at t_s.
  std::array<double, 3> field_T(int j, double t_s) const;
  int num_sensors() const { return model_.num_sensors(); }

 private:
  CcFieldModel model_;
  BoardTrajectory trajectory_;
  Eigen::Vector3d background_T_;
};

}  // namespace ballchain
