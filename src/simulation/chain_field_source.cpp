// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/chain_field_source.hpp"

namespace ballchain {

ChainFieldSource::ChainFieldSource(const Setup& setup, const BoardTrajectory& trajectory,
                                   const Eigen::Vector3d& background_T)
    : model_(rig_model(setup)), trajectory_(trajectory), background_T_(background_T) {}

std::array<double, 3> ChainFieldSource::field_T(int j, double t_s) const {
  const Eigen::VectorXd q = model_.field_T(gamma_at(t_s));
  return {q(3 * j) + background_T_.x(), q(3 * j + 1) + background_T_.y(), q(3 * j + 2) + background_T_.z()};
}

}  // namespace ballchain
