// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Constant-curvature kinematics of a chain of n touching balls.
//
// Shape parameter gamma = psi * (-sin phi, cos phi) in the base frame B:
// psi in [0, pi] is the total bending angle, phi the bending plane
// (phi = 0 bends toward +x_B, phi = 90 deg toward +y_B). gamma has no
// singularity at psi = 0, unlike (phi, psi). Ball k = 1..n, a = k/n,
// rho = |gamma|, theta = a rho:
//
//   u_k = exp([a (gamma_x, gamma_y, 0)]x) e3
//       = (a gamma_y sinc(theta), -a gamma_x sinc(theta), cos(theta))
//
// is ball k's unit tangent (and magnetisation direction) in base coordinates.
// Everything is computed from theta^2, with a series below
// kBendSeriesThreshold, so it is smooth (and Jet-differentiable) through 0.

#include <Eigen/Core>
#include <cmath>

#include "ballchain/dipole.hpp"
#include "ballchain/shape_model.hpp"

namespace ballchain {

template <typename T>
using Vector2 = Eigen::Matrix<T, 2, 1>;

/// gamma from the bending plane phi and bending angle psi (radians).
inline Eigen::Vector2d gamma_from_phi_psi(double phi_rad, double psi_rad) {
  return psi_rad * Eigen::Vector2d(-std::sin(phi_rad), std::cos(phi_rad));
}

/// psi = |gamma|; phi = atan2(-gamma_x, gamma_y), 0 for the straight chain.
inline double psi_from_gamma(const Eigen::Vector2d& gamma) { return gamma.norm(); }
inline double phi_from_gamma(const Eigen::Vector2d& gamma) {
  return gamma.squaredNorm() > 0.0 ? std::atan2(-gamma.x(), gamma.y()) : 0.0;
}

/// theta below which cos, sinc and (sinc'/theta) use their Taylor series; at
/// 0.1 both forms agree to ~1e-15 (truncation theta^10/4e7, cancellation in
/// the closed form eps/theta^2).
inline constexpr double kBendSeriesThreshold = 0.1;

/// cos(theta), sinc(theta) = sin(theta)/theta and
/// dsinc_over_theta = sinc'(theta)/theta = (theta cos theta - sin theta)/theta^3,
/// all as functions of theta^2.
template <typename T>
struct BendTerms {
  T cos_theta;
  T sinc_theta;
  T dsinc_over_theta;
};

template <typename T>
BendTerms<T> bend_terms(const T& theta2) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  BendTerms<T> b;
  if (theta2 < T(kBendSeriesThreshold * kBendSeriesThreshold)) {
    const T t2 = theta2;
    b.cos_theta = T(1.0) - t2 / T(2.0) * (T(1.0) - t2 / T(12.0) * (T(1.0) - t2 / T(30.0) * (T(1.0) - t2 / T(56.0))));
    b.sinc_theta = T(1.0) - t2 / T(6.0) * (T(1.0) - t2 / T(20.0) * (T(1.0) - t2 / T(42.0) * (T(1.0) - t2 / T(72.0))));
    // (theta cos - sin)/theta^3 = sum_{k>=1} (-1)^k 2k theta^(2k-2) / (2k+1)!
    b.dsinc_over_theta = T(-1.0 / 3.0) + t2 * (T(1.0 / 30.0) + t2 * (T(-1.0 / 840.0) + t2 * (T(1.0 / 45360.0) + t2 * T(-1.0 / 3991680.0))));
  } else {
    const T theta = sqrt(theta2);
    b.cos_theta = cos(theta);
    const T sin_theta = sin(theta);
    b.sinc_theta = sin_theta / theta;
    b.dsinc_over_theta = (theta * b.cos_theta - sin_theta) / (theta2 * theta);
  }
  return b;
}

/// BendTerms of theta_k = k rho / n for k = 1..n, in order, with one sin and
/// one cos per chain instead of one per ball: cos and sin of theta_k follow
/// by angle addition (error ~k eps). Below the series threshold the terms
/// come from theta_k^2 directly, so a straight chain needs no sqrt (Jets stay
/// finite at gamma = 0).
template <typename T>
class BendSequence {
 public:
  BendSequence(const T& rho2, int num_balls) : num_balls_(num_balls), rho2_(rho2) {
    using std::cos;
    using std::sin;
    using std::sqrt;
    if (rho2 >= T(kBendSeriesThreshold * kBendSeriesThreshold)) {
      const T theta_1 = sqrt(rho2) / T(num_balls);
      cos_1_ = cos(theta_1);
      sin_1_ = sin(theta_1);
      theta_1_ = theta_1;
    }
  }

  /// Terms for ball k (call with k = 1, 2, ..., n in order).
  BendTerms<T> next() {
    ++k_;
    const T cos_k = k_ == 1 ? cos_1_ : cos_k_ * cos_1_ - sin_k_ * sin_1_;
    const T sin_k = k_ == 1 ? sin_1_ : sin_k_ * cos_1_ + cos_k_ * sin_1_;
    cos_k_ = cos_k;
    sin_k_ = sin_k;
    const double a = static_cast<double>(k_) / num_balls_;
    const T theta2 = T(a * a) * rho2_;
    if (theta2 < T(kBendSeriesThreshold * kBendSeriesThreshold)) return bend_terms(theta2);
    const T theta = T(static_cast<double>(k_)) * theta_1_;
    BendTerms<T> b;
    b.cos_theta = cos_k;
    b.sinc_theta = sin_k / theta;
    b.dsinc_over_theta = (theta * cos_k - sin_k) / (theta2 * theta);
    return b;
  }

 private:
  int num_balls_;
  int k_ = 0;
  T rho2_;
  T theta_1_ = T(0.0);
  T cos_1_ = T(1.0), sin_1_ = T(0.0);
  T cos_k_ = T(1.0), sin_k_ = T(0.0);
};

/// Unit tangent u(a) in base coordinates at arc fraction a = k/n, from the
/// bend terms of theta = a |gamma|, and optionally J_u_gamma = du/dgamma (3x2).
template <typename T>
Vector3<T> tangent_in_base(const Vector2<T>& gamma, double a, const BendTerms<T>& b,
                           Eigen::Matrix<T, 3, 2>* J_u_gamma = nullptr) {
  const T gx = gamma.x();
  const T gy = gamma.y();
  const T aa = T(a);
  const T a2 = aa * aa;
  if (J_u_gamma != nullptr) {
    // d sinc(theta)/d gamma = a^2 gamma * (sinc'(theta)/theta);
    // d cos(theta)/d gamma = -a^2 gamma * sinc(theta).
    const T a3f = a2 * aa * b.dsinc_over_theta;
    const T as = aa * b.sinc_theta;
    (*J_u_gamma)(0, 0) = a3f * gy * gx;
    (*J_u_gamma)(0, 1) = as + a3f * gy * gy;
    (*J_u_gamma)(1, 0) = -as - a3f * gx * gx;
    (*J_u_gamma)(1, 1) = -a3f * gx * gy;
    (*J_u_gamma)(2, 0) = -a2 * gx * b.sinc_theta;
    (*J_u_gamma)(2, 1) = -a2 * gy * b.sinc_theta;
  }
  return Vector3<T>(aa * gy * b.sinc_theta, -aa * gx * b.sinc_theta, b.cos_theta);
}

/// One ball of a walk along the chain: centre p = p_base + d sum_{i<=k} t_i,
/// unit tangent (and magnetisation direction) t = R_B u_k, world axes, and
/// (with_jacobian only) J_p_x = dp/dgamma, J_t_x = dt/dgamma.
template <typename T>
using ChainPoint = BallPoint<T, 2>;

/// The one walk along the chain, base to tip: calls visit(k, point) for
/// ball k = 1..n. ConstantCurvature's walk (the field model, the tip) and
/// the calibration (p_base 0: offsets from the base) use it.
template <typename T, typename Visit>
void walk_chain(const Vector2<T>& gamma, int num_balls, double ball_diameter_m, const Matrix3<T>& world_R_base,
                const Vector3<T>& p_base, bool with_jacobian, Visit&& visit) {
  ChainPoint<T> point;
  point.p = p_base;
  point.J_p_x.setZero();
  Eigen::Matrix<T, 3, 2> J_u_gamma;
  const T d = T(ball_diameter_m);
  BendSequence<T> bends(gamma.squaredNorm(), num_balls);
  for (int k = 1; k <= num_balls; ++k) {
    const double a = static_cast<double>(k) / num_balls;
    point.t = world_R_base * tangent_in_base(gamma, a, bends.next(), with_jacobian ? &J_u_gamma : nullptr);
    point.p += d * point.t;
    if (with_jacobian) {
      point.J_t_x = world_R_base * J_u_gamma;
      point.J_p_x += d * point.J_t_x;
    }
    visit(k, static_cast<const ChainPoint<T>&>(point));
  }
}

/// Unit tangent u(a) for one arc fraction a (computes its own bend terms).
template <typename T>
Vector3<T> tangent_in_base(const Vector2<T>& gamma, double a, Eigen::Matrix<T, 3, 2>* J_u_gamma = nullptr) {
  return tangent_in_base(gamma, a, bend_terms(T(a * a) * gamma.squaredNorm()), J_u_gamma);
}

}  // namespace ballchain
