// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Trajectories of the chain's shape, for everything that simulates one: the
// analyses' minimum-jerk paths of (phi, psi) (the experiment's stream, the
// settings predictor's motions) and the simulated boards' trajectories (a
// static shape, or the sweep of ballchain_sim and ballchain_simavr_board).
// Header only (Eigen and the model's chain_kinematics.hpp).

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/constants.hpp"

namespace ballchain {

/// The minimum-jerk profile on [0, 1]: 0 at 0, 1 at 1, with zero velocity
/// and acceleration at both ends.
inline double min_jerk(double s) { return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s); }

/// A path of (phi, psi), rad: minimum-jerk moves and holds, back to back.
class ShapePath {
 public:
  struct Segment {
    double t0 = 0.0, t1 = 0.0;
    Eigen::Vector2d from = Eigen::Vector2d::Zero(), to = Eigen::Vector2d::Zero();
    int fixture = -1;  ///< a hold at this fixture; -1: a move (or an unnamed hold)
  };

  explicit ShapePath(const Eigen::Vector2d& start) : end_(start) {}
  void hold(double duration_s, int fixture = -1) { add(end_, duration_s, fixture); }
  void move(const Eigen::Vector2d& to, double duration_s) { add(to, duration_s, -1); }
  double duration() const { return segments_.empty() ? 0.0 : segments_.back().t1; }
  const Eigen::Vector2d& end() const { return end_; }
  const std::vector<Segment>& segments() const { return segments_; }

  /// (phi, psi) at time t (clamped to the path), and the segment index.
  Eigen::Vector2d at(double t, int* segment = nullptr) const {
    auto it = std::lower_bound(segments_.begin(), segments_.end(), t,
                               [](const Segment& s, double time) { return s.t1 < time; });
    if (it == segments_.end()) --it;
    if (segment != nullptr) *segment = static_cast<int>(it - segments_.begin());
    const double span = it->t1 - it->t0;
    const double u = span > 0.0 ? std::clamp((t - it->t0) / span, 0.0, 1.0) : 1.0;
    return it->from + min_jerk(u) * (it->to - it->from);
  }

 private:
  void add(const Eigen::Vector2d& to, double duration_s, int fixture) {
    Segment s;
    s.t0 = duration();
    s.t1 = s.t0 + duration_s;
    s.from = end_;
    s.to = to;
    s.fixture = fixture;
    segments_.push_back(s);
    end_ = to;
  }

  Eigen::Vector2d end_;
  std::vector<Segment> segments_;
};

/// The sweep's largest bending angle, radians (150 deg).
inline constexpr double kSweepPsiMaxRad = 150.0 * kRadPerDeg;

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

/// A simulated board's shape over time.
struct BoardTrajectory {
  /// kStatic: (phi_rad, psi_rad) at all times; kSweep: sweep_gamma(t,
  /// sweep_period_s) (phi_rad and psi_rad unused).
  enum class Kind { kStatic, kSweep };
  Kind kind = Kind::kStatic;
  double phi_rad = 0.0;
  double psi_rad = 0.0;
  double sweep_period_s = 10.0;  ///< the sweep's period of psi, seconds

  /// The shape (gamma, rad) at t_s seconds since the board's reset.
  Eigen::Vector2d gamma_at(double t_s) const {
    if (kind == Kind::kSweep) return sweep_gamma(t_s, sweep_period_s);
    return gamma_from_phi_psi(phi_rad, psi_rad);
  }
};

}  // namespace ballchain
