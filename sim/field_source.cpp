// SPDX-License-Identifier: BSD-3-Clause
#include "field_source.hpp"

namespace ballchain::sim {

ChainFieldSource::ChainFieldSource(const Setup& setup, const Trajectory& trajectory,
                                   const Eigen::Vector3d& background_T)
    : model_(rig_model(setup)), trajectory_(trajectory), background_T_(background_T) {}

Eigen::Vector2d ChainFieldSource::gamma_at(double t_s) const {
  if (trajectory_.kind == Trajectory::Kind::kSweep) return sweep_gamma(t_s, trajectory_.sweep_period_s);
  return gamma_from_phi_psi(trajectory_.phi_rad, trajectory_.psi_rad);
}

std::array<double, 3> ChainFieldSource::field_T(int j, double t_s) const {
  const Eigen::VectorXd q = model_.field_T(gamma_at(t_s));
  return {q(3 * j) + background_T_.x(), q(3 * j + 1) + background_T_.y(), q(3 * j + 2) + background_T_.z()};
}

}  // namespace ballchain::sim
