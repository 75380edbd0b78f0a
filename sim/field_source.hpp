// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// ChainFieldSource: the field each simulated sensor sees, from ballchain's
// forward model (CcFieldModel) along a trajectory, plus a constant background
// (Earth) field. Trajectories: static (phi, psi) and sweep (sweep_gamma:
// ballchain_sim's sweep, psi 0 -> 150 deg -> 0 per sweep_period_s while phi
// turns 360 deg per 3 sweep periods).
//
// sweep_gamma is header-only (Eigen and chain_kinematics.hpp only), so
// ballchain_sim and ballchain_simavr_board share the one definition of the
// sweep without linking this library.
#include <array>
#include <cmath>

#include <Eigen/Core>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"

namespace ballchain::sim {

/// The sweep's largest bending angle, radians (150 deg).
constexpr double kSweepPsiMaxRad = 150.0 * ballchain::kRadPerDeg;

/// The sweep of ballchain_sim and ballchain_simavr_board at t_s seconds:
/// psi = kSweepPsiMaxRad (1 - cos(2 pi t / T)) / 2 (0 at t = 0, the maximum
/// at T / 2, back to 0 at T) and phi = 2 pi t / (3 T), T = period_s > 0 (the
/// chain bends and straightens three times per turn of its bending plane).
/// Returns gamma = psi (-sin phi, cos phi); (0, 0) when period_s <= 0.
inline Eigen::Vector2d sweep_gamma(double t_s, double period_s) {
  if (!(period_s > 0)) return Eigen::Vector2d::Zero();
  const double psi = kSweepPsiMaxRad * 0.5 * (1.0 - std::cos(2.0 * kPi * t_s / period_s));
  const double phi = 2.0 * kPi * t_s / (3.0 * period_s);
  return gamma_from_phi_psi(phi, psi);
}

struct Trajectory {
  /// kStatic: (phi_rad, psi_rad) at all times; kSweep: sweep_gamma(t,
  /// sweep_period_s) (phi_rad and psi_rad unused).
  enum class Kind { kStatic, kSweep };
  Kind kind = Kind::kStatic;
  double phi_rad = 0.0;
  double psi_rad = 0.0;
  double sweep_period_s = 10.0;  ///< the sweep's period of psi, seconds
};

class ChainFieldSource {
 public:
  ChainFieldSource(const Setup& setup, const Trajectory& trajectory,
                   const Eigen::Vector3d& background_T = Eigen::Vector3d::Zero());
  /// Shape at time t_s (seconds since the board's reset).
  Eigen::Vector2d gamma_at(double t_s) const;
  /// Sensor j's field in its own frame, tesla, at t_s.
  std::array<double, 3> field_T(int j, double t_s) const;
  int num_sensors() const { return model_.num_sensors(); }

 private:
  CcFieldModel model_;
  Trajectory trajectory_;
  Eigen::Vector3d background_T_;
};

}  // namespace ballchain::sim
