// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The filter's motion models per parameter: constant velocity over dt and
// the process noise of a white acceleration (the hold model is the filter's
// own: a random walk with the rate held at zero).

#include <Eigen/Core>

namespace ballchain {

namespace detail {

// gamma_q and chi_square_quantile_upper: statistics.hpp.

/// Constant velocity over dt for D parameters: F = [I dt I; 0 I].
template <int D>
Eigen::Matrix<double, 2 * D, 2 * D> transition(double dt) {
  Eigen::Matrix<double, 2 * D, 2 * D> F = Eigen::Matrix<double, 2 * D, 2 * D>::Identity();
  for (int i = 0; i < D; ++i) F(i, D + i) = dt;
  return F;
}

/// Q of white acceleration of density psd over dt, per parameter.
template <int D>
Eigen::Matrix<double, 2 * D, 2 * D> white_acceleration_noise(double psd, double dt) {
  Eigen::Matrix<double, 2 * D, 2 * D> Q = Eigen::Matrix<double, 2 * D, 2 * D>::Zero();
  const double q11 = psd * dt * dt * dt / 3.0, q12 = psd * dt * dt / 2.0, q22 = psd * dt;
  for (int i = 0; i < D; ++i) {
    Q(i, i) = q11;
    Q(i, D + i) = Q(D + i, i) = q12;
    Q(D + i, D + i) = q22;
  }
  return Q;
}

}  // namespace detail

}  // namespace ballchain
