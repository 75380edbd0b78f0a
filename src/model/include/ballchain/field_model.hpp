// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Measurement model of a ball chain seen by a sensor array:
//
//   q(gamma) = (q_1; ...; q_m) in R^(3m),  q_j = world_R_sensor_j^T B_j,
//   B_j = sum_k dipole_field(p_sj - p_k, mu_k t_k),
//   t_k = R_B u_k(gamma),  p_k = p0 + d sum_{i<=k} t_i,
//
// and its analytic Jacobian J_q_gamma = dq/dgamma (3m x 2). Chain rule:
// dB = J_B_r (-dp_k) + J_B_m (mu_k dt_k), accumulated ball by ball, so an
// evaluation needs no storage beyond its outputs and never allocates when
// they are fixed-size or preallocated. Templated on the scalar of gamma so
// ceres::Jet can check the Jacobian. See docs/design.md section 1.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/dipole.hpp"
#include "ballchain/optional_jacobian.hpp"
#include "ballchain/rig_model.hpp"

namespace ballchain {

class FieldModel {
  template <typename T>
  using Jacobian3x2 = Eigen::Matrix<T, 3, 2, Eigen::RowMajor>;

 public:
  /// The chain, the base and the sensors' poses of `rig` (its offsets,
  /// noise and options are the estimator's business).
  explicit FieldModel(const RigModel& rig)
      : num_balls_(rig.chain.num_balls),
        ball_diameter_m_(rig.chain.ball_diameter_m),
        moment_Am2_(rig.chain.moment_Am2),
        world_R_base_(rig.world_T_base.linear()),
        world_p_base_m_(rig.world_T_base.translation()),
        world_p_sensor_m_(3, rig.num_sensors()),
        world_R_sensor_(rig.sensors.size()) {
    // Unvalidated rigs too (a RigModel built in code): evaluate() keeps the
    // balls in a stack array of kMaxBalls, and NaN geometry would poison
    // every field. Throws std::invalid_argument.
    if (!(num_balls_ >= 1 && num_balls_ <= kMaxBalls)) {
      throw std::invalid_argument("FieldModel: chain.num_balls must be 1.." + std::to_string(kMaxBalls) + ", got " +
                                  std::to_string(num_balls_));
    }
    if (!(ball_diameter_m_ > 0.0 && std::isfinite(ball_diameter_m_))) {
      throw std::invalid_argument("FieldModel: chain.ball_diameter_m must be positive and finite");
    }
    if (static_cast<int>(moment_Am2_.size()) != num_balls_) {
      throw std::invalid_argument("FieldModel: chain.moment_Am2 needs one entry per ball");
    }
    for (double mu : moment_Am2_) {
      if (!(mu > 0.0 && std::isfinite(mu))) throw std::invalid_argument("FieldModel: chain.moment_Am2 must be positive and finite");
    }
    if (!rig.world_T_base.matrix().allFinite()) throw std::invalid_argument("FieldModel: world_T_base must be finite");
    for (const SensorModel& sensor : rig.sensors) {
      if (!sensor.world_p_sensor_m.allFinite() || !sensor.world_R_sensor.allFinite()) {
        throw std::invalid_argument("FieldModel: a sensor pose is not finite");
      }
    }
    for (int j = 0; j < rig.num_sensors(); ++j) {
      world_p_sensor_m_.col(j) = rig.sensors[j].world_p_sensor_m;
      world_R_sensor_[j] = rig.sensors[j].world_R_sensor;
    }
  }

  int num_balls() const { return num_balls_; }
  int num_sensors() const { return static_cast<int>(world_R_sensor_.size()); }
  int num_channels() const { return 3 * num_sensors(); }
  double chain_length_m() const { return num_balls_ * ball_diameter_m_; }

  /// q(gamma) into q_T (3m rows), and J_q_gamma (3m x 2) when wanted
  /// (OptionalJacobian: `J`, `&J` or nothing; a dynamic J is sized, a fixed
  /// one must be 3m x 2).
  template <typename T, typename DerivedQ>
  void evaluate(const Vector2<T>& gamma, Eigen::MatrixBase<DerivedQ>& q_T,
                OptionalJacobian<Eigen::Dynamic, 2, typename detail::NonDeduced<T>::type> J_q_gamma = {}) const {
    if (q_T.rows() != num_channels() || q_T.cols() != 1) {
      throw std::invalid_argument("FieldModel::evaluate: q_T has " + std::to_string(q_T.rows()) + " rows, the rig " +
                                  std::to_string(num_channels()) + " channels");
    }
    // Pass 1: ball centres and moments (and their gamma derivatives), on the
    // stack. Pass 2: per sensor, the sum over balls in registers.
    BallState<T> balls[kMaxBalls];
    using JacobianMap = typename OptionalJacobian<Eigen::Dynamic, 2, T>::Map;
    const bool with_jacobian = static_cast<bool>(J_q_gamma);
    JacobianMap J = with_jacobian ? J_q_gamma.prepare(num_channels(), 2)
                                  : JacobianMap(nullptr, 0, 2, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>(1, 1));
    ball_states(gamma, with_jacobian, balls);
    for (int j = 0; j < num_sensors(); ++j) {
      const Vector3<T> p_s = world_p_sensor_m_.col(j).cast<T>();
      Vector3<T> B = Vector3<T>::Zero();
      Jacobian3x2<T> dB = Jacobian3x2<T>::Zero();
      for (int k = 0; k < num_balls_; ++k) {
        const BallState<T>& ball = balls[k];
        const Vector3<T> r = p_s - ball.p;
        const DipoleTerms<T> terms = dipole_terms(r, ball.m);
        B += dipole_field_unscaled(terms, r, ball.m);
        // dB = J_B_r (-dp) + J_B_m dm, both gamma columns at once.
        if (with_jacobian) add_dipole_jacobian_unscaled(terms, r, ball.m, ball.minus_dp, ball.dm, dB);
      }
      // World frame -> sensor frame, and the mu0/(4 pi) factor once.
      const Matrix3<T> sensor_R_world = T(kMu0Over4Pi) * world_R_sensor_[j].transpose().cast<T>();
      q_T.template segment<3>(3 * j) = sensor_R_world * B;
      if (with_jacobian) J.template block<3, 2>(3 * j, 0) = sensor_R_world * dB;
    }
  }

  /// Convenience (allocates): q(gamma), and J_q_gamma when wanted.
  Eigen::VectorXd field_T(const Eigen::Vector2d& gamma, OptionalJacobian<Eigen::Dynamic, 2> J_q_gamma = {}) const {
    Eigen::VectorXd q(num_channels());
    evaluate(gamma, q, J_q_gamma);
    return q;
  }

  /// Ball centres p_1..p_n in world coordinates (3 x n); the tip is the last.
  /// Resizes `p` (no allocation when its capacity is fixed, as in ShapeEstimate).
  /// With J_tip_gamma, also the tip's Jacobian (3 x 2), in the same pass.
  template <typename Derived>
  void ball_positions_m(const Eigen::Vector2d& gamma, Eigen::PlainObjectBase<Derived>& p,
                        OptionalJacobian<3, 2> J_tip_gamma = {}) const {
    p.resize(3, num_balls_);
    const bool with_jacobian = static_cast<bool>(J_tip_gamma);
    walk_chain<double>(gamma, num_balls_, ball_diameter_m_, world_R_base_, with_jacobian,
                       [&](int k, const ChainPoint<double>& point) {
                         p.col(k - 1) = world_p_base_m_ + point.c;
                         if (with_jacobian && k == num_balls_) J_tip_gamma.prepare(3, 2) = point.dc_gamma;
                       });
  }
  Eigen::Matrix3Xd ball_positions_m(const Eigen::Vector2d& gamma) const {
    Eigen::Matrix3Xd p;
    ball_positions_m(gamma, p);
    return p;
  }

  /// Tip p_n in world coordinates, and optionally J_tip_gamma (3 x 2).
  Eigen::Vector3d tip_m(const Eigen::Vector2d& gamma, OptionalJacobian<3, 2> J_tip_gamma = {}) const {
    Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::ColMajor, 3, kMaxBalls> balls;  // no heap
    ball_positions_m(gamma, balls, J_tip_gamma);
    return balls.col(num_balls_ - 1);
  }

  /// Chains longer than this are rejected by validate_setup and by the
  /// constructor (stack buffers).
  static constexpr int kMaxBalls = 128;

 private:
  template <typename T>
  struct BallState {
    Vector3<T> p;                     // centre, world, m
    Vector3<T> m;                     // moment, world, A m^2
    Jacobian3x2<T> minus_dp;  // -dp/dgamma
    Jacobian3x2<T> dm;        // dm/dgamma
  };

  template <typename T>
  void ball_states(const Vector2<T>& gamma, bool with_jacobian, BallState<T>* balls) const {
    const Vector3<T> p_base = world_p_base_m_.cast<T>();
    walk_chain<T>(gamma, num_balls_, ball_diameter_m_, world_R_base_.cast<T>(), with_jacobian,
                  [&](int k, const ChainPoint<T>& point) {
                    const T mu = T(moment_Am2_[k - 1]);
                    BallState<T>& ball = balls[k - 1];
                    ball.p = p_base + point.c;
                    ball.m = mu * point.t;
                    if (with_jacobian) {
                      ball.minus_dp = -point.dc_gamma;
                      ball.dm = mu * point.dt_gamma;
                    }
                  });
  }

  int num_balls_;
  double ball_diameter_m_;
  std::vector<double> moment_Am2_;
  Eigen::Matrix3d world_R_base_;
  Eigen::Vector3d world_p_base_m_;
  Eigen::Matrix3Xd world_p_sensor_m_;
  std::vector<Eigen::Matrix3d> world_R_sensor_;
};

}  // namespace ballchain
