// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// ConstantCurvature: one constant-curvature section with a known base, the
// paper's model. Parameters x = gamma = psi (-sin phi, cos phi), radians, in
// the base frame (chain_kinematics.hpp): no singularity at the straight
// chain, feasible set the disk |gamma| <= pi (psi at most pi), its boundary
// chart the bending plane phi on the circle |gamma| = pi. The analyses'
// slice is (phi, psi): every gamma is on it.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <utility>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/constants.hpp"
#include "ballchain/rig_model.hpp"
#include "ballchain/shape_model.hpp"

namespace ballchain {

class ConstantCurvature {
 public:
  static constexpr int kDim = 2;
  static constexpr int kBoundaryDim = 1;
  using Params = Eigen::Vector2d;
  using BoundaryParams = Eigen::Matrix<double, 1, 1>;

  static const ShapeModelInfo& info() {
    static const char* const names[] = {"gamma_x", "gamma_y"};
    static const char* const units[] = {"rad", "rad"};
    static const ShapeModelInfo i{"constant_curvature", kDim, names, units};
    return i;
  }

  explicit ConstantCurvature(const RigModel& rig)
      : num_balls_(rig.chain.num_balls),
        ball_diameter_m_(rig.chain.ball_diameter_m),
        world_R_base_(rig.world_T_base.linear()),
        world_p_base_m_(rig.world_T_base.translation()) {}

  int num_balls() const { return num_balls_; }

  template <typename T, typename Visit>
  void walk(const Eigen::Matrix<T, 2, 1>& gamma, bool with_jacobian, Visit&& visit) const {
    walk_chain<T>(gamma, num_balls_, ball_diameter_m_, world_R_base_.cast<T>(), world_p_base_m_.cast<T>(),
                  with_jacobian, std::forward<Visit>(visit));
  }

  Params plus(const Params& x, const Params& delta) const { return x + delta; }
  Params minus(const Params& y, const Params& x) const { return y - x; }

  double bound_excess(const Params& x, Params* outward_normal) const {
    const double rho = x.norm();
    if (outward_normal != nullptr) *outward_normal = rho > 0.0 ? Params(x / rho) : Params::Zero();
    return rho - kPi;
  }
  bool project(Params& x) const {
    const double rho = x.norm();
    if (!(rho > kPi)) return false;
    x *= kPi / rho;
    // Rounding may leave |x| one ulp above pi: idempotent only if inside.
    while (x.norm() > kPi) x *= 1.0 - std::numeric_limits<double>::epsilon();
    return true;
  }

  BoundaryParams to_boundary(const Params& x) const { return BoundaryParams(phi_from_gamma(x)); }
  Params from_boundary(const BoundaryParams& phi, const Params& /*anchor*/,
                       Eigen::Matrix<double, 2, 1>* J_gamma_phi) const {
    if (J_gamma_phi != nullptr) *J_gamma_phi = kPi * Eigen::Vector2d(-std::cos(phi[0]), -std::sin(phi[0]));
    return gamma_from_phi_psi(phi[0], kPi);
  }

  /// Polar grid: the centre, then ring i (rho = pi i / R) with
  /// max(3, outer * i / R) points, staggered by half a step on odd rings.
  std::vector<Params> seeds(const EstimatorOptions& options) const {
    std::vector<Params> grid{Params::Zero()};
    for (int i = 1; i <= options.grid_rings; ++i) {
      const double rho = kPi * i / options.grid_rings;
      const int points = std::max(3, options.grid_outer_points * i / options.grid_rings);
      for (int p = 0; p < points; ++p) {
        const double angle = 2.0 * kPi * (p + 0.5 * (i % 2)) / points;
        grid.push_back(rho * Params(std::cos(angle), std::sin(angle)));
      }
    }
    return grid;
  }
  double seed_separation(const EstimatorOptions& options) const { return 1.5 * kPi / options.grid_rings; }

  /// The analyses' slice: (phi, psi), radians (the paper's figures, in degrees).
  static ShapeSlice slice() { return ShapeSlice{{"phi", "psi"}, "deg"}; }
  Params from_slice(const Eigen::Vector2d& phi_psi) const { return gamma_from_phi_psi(phi_psi[0], phi_psi[1]); }
  Eigen::Vector2d to_slice(const Params& gamma) const { return {phi_from_gamma(gamma), psi_from_gamma(gamma)}; }

 private:
  int num_balls_;
  double ball_diameter_m_;
  Eigen::Matrix3d world_R_base_;
  Eigen::Vector3d world_p_base_m_;
};

static_assert(check_shape_model<ConstantCurvature>());
static_assert(detail::has_slice<ConstantCurvature>::value);

/// True when `model` is ConstantCurvature (an estimate's params are gamma).
inline bool is_constant_curvature(const ShapeModelInfo* model) {
  return model != nullptr && std::strcmp(model->id, ConstantCurvature::info().id) == 0;
}

}  // namespace ballchain
