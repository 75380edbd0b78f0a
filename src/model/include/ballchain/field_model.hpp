// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Measurement model of a ball chain seen by a sensor array, for any shape
// model M (shape_model.hpp):
//
//   q(x) = (q_1; ...; q_m) in R^(3m),  q_j = world_R_sensor_j^T B_j,
//   B_j = sum_k dipole_field(p_sj - p_k, mu_k t_k),
//
// with the balls' centres p_k and tangents t_k from M's walk, and its
// analytic Jacobian J_q_x = dq/dx (3m x kDim). Chain rule:
// dB = J_B_r (-dp_k) + J_B_m (mu_k dt_k), accumulated ball by ball. The balls
// go through a fixed chunk of kBallChunk on the stack (its size grows with
// kDim, not with the chain), so an evaluation needs no storage beyond its
// outputs and never allocates when they are fixed-size or preallocated.
// Templated on the scalar of x so ceres::Jet can check the Jacobian.
// FieldModel<ConstantCurvature> (CcFieldModel) is the paper's model.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "ballchain/dipole.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/optional_jacobian.hpp"
#include "ballchain/rig_model.hpp"
#include "ballchain/shape_model.hpp"

namespace ballchain {

template <typename M = ConstantCurvature>
class FieldModel {
  static_assert(check_shape_model<M>());

 public:
  using ShapeModel = M;
  static constexpr int kDim = M::kDim;
  using Params = typename M::Params;
  template <typename T>
  using ParamsT = Eigen::Matrix<T, kDim, 1>;

  /// The chain, the base and the sensors' poses of `rig` (its offsets,
  /// noise and options are the estimator's business); the shape model built
  /// from the rig, or the one given.
  explicit FieldModel(const RigModel& rig) : FieldModel(rig, M(rig)) {}
  FieldModel(const RigModel& rig, M model)
      : shape_(std::move(model)),
        num_balls_(rig.chain.num_balls),
        ball_diameter_m_(rig.chain.ball_diameter_m),
        moment_Am2_(rig.chain.moment_Am2),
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
    if (M::info().dim != kDim) {
      throw std::invalid_argument(std::string("FieldModel: the shape model ") + M::info().id + "'s info() names " +
                                  std::to_string(M::info().dim) + " parameters, kDim is " + std::to_string(kDim));
    }
    if (shape_.num_balls() != num_balls_) {
      throw std::invalid_argument(std::string("FieldModel: the shape model ") + M::info().id + " has " +
                                  std::to_string(shape_.num_balls()) + " balls, the chain " + std::to_string(num_balls_));
    }
    for (int j = 0; j < rig.num_sensors(); ++j) {
      world_p_sensor_m_.col(j) = rig.sensors[j].world_p_sensor_m;
      world_R_sensor_[j] = rig.sensors[j].world_R_sensor;
    }
  }

  const M& shape_model() const { return shape_; }
  int num_balls() const { return num_balls_; }
  int num_sensors() const { return static_cast<int>(world_R_sensor_.size()); }
  int num_channels() const { return 3 * num_sensors(); }
  double chain_length_m() const { return num_balls_ * ball_diameter_m_; }

  /// q(x) into q_T (3m rows), and J_q_x (3m x kDim) when wanted
  /// (OptionalJacobian: `J`, `&J` or nothing; a dynamic J is sized, a fixed
  /// one must be 3m x kDim).
  template <typename T, typename DerivedQ>
  void evaluate(const ParamsT<T>& x, Eigen::MatrixBase<DerivedQ>& q_T,
                OptionalJacobian<Eigen::Dynamic, kDim, typename detail::NonDeduced<T>::type> J_q_x = {}) const {
    if (q_T.rows() != num_channels() || q_T.cols() != 1) {
      throw std::invalid_argument("FieldModel::evaluate: q_T has " + std::to_string(q_T.rows()) + " rows, the rig " +
                                  std::to_string(num_channels()) + " channels");
    }
    using JacobianMap = typename OptionalJacobian<Eigen::Dynamic, kDim, T>::Map;
    const bool with_jacobian = static_cast<bool>(J_q_x);
    JacobianMap J = with_jacobian ? J_q_x.prepare(num_channels(), kDim)
                                  : JacobianMap(nullptr, 0, kDim, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>(1, 1));
    // The walk fills a chunk of balls; a full chunk (long chains only) is
    // summed into every sensor's world-frame field, and the last one with
    // the rotation into the sensor frames and the mu0/(4 pi) factor.
    BallState<T> chunk[kBallChunk];
    int in_chunk = 0;
    bool first_chunk = true;
    shape_.walk(x, with_jacobian, [&](int k, const BallPoint<T, kDim>& point) {
      if (in_chunk == kBallChunk) {
        if (first_chunk) {
          add_chunk<true, false>(chunk, in_chunk, with_jacobian, q_T, J);
        } else {
          add_chunk<false, false>(chunk, in_chunk, with_jacobian, q_T, J);
        }
        first_chunk = false;
        in_chunk = 0;
      }
      const T mu = T(moment_Am2_[k - 1]);
      BallState<T>& ball = chunk[in_chunk++];
      ball.p = point.p;
      ball.m = mu * point.t;
      if (with_jacobian) {
        ball.minus_dp = -point.J_p_x;
        ball.dm = mu * point.J_t_x;
      }
    });
    if (first_chunk) {
      add_chunk<true, true>(chunk, in_chunk, with_jacobian, q_T, J);  // chains up to kBallChunk balls
    } else {
      add_chunk<false, true>(chunk, in_chunk, with_jacobian, q_T, J);
    }
  }

  /// Convenience (allocates): q(x), and J_q_x when wanted.
  Eigen::VectorXd field_T(const Params& x, OptionalJacobian<Eigen::Dynamic, kDim> J_q_x = {}) const {
    Eigen::VectorXd q(num_channels());
    evaluate(x, q, J_q_x);
    return q;
  }

  /// Ball centres p_1..p_n in world coordinates (3 x n); the tip is the last.
  /// Resizes `p` (no allocation when its capacity is fixed, as in ShapeEstimate).
  /// With J_tip_x, also the tip's Jacobian (3 x kDim), in the same pass.
  template <typename Derived>
  void ball_positions_m(const Params& x, Eigen::PlainObjectBase<Derived>& p, OptionalJacobian<3, kDim> J_tip_x = {}) const {
    p.resize(3, num_balls_);
    const bool with_jacobian = static_cast<bool>(J_tip_x);
    shape_.walk(x, with_jacobian, [&](int k, const BallPoint<double, kDim>& point) {
      p.col(k - 1) = point.p;
      if (with_jacobian && k == num_balls_) J_tip_x.prepare(3, kDim) = point.J_p_x;
    });
  }
  Eigen::Matrix3Xd ball_positions_m(const Params& x) const {
    Eigen::Matrix3Xd p;
    ball_positions_m(x, p);
    return p;
  }

  /// Tip p_n in world coordinates, and optionally J_tip_x (3 x kDim).
  Eigen::Vector3d tip_m(const Params& x, OptionalJacobian<3, kDim> J_tip_x = {}) const {
    Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::ColMajor, 3, ballchain::kMaxBalls> balls;  // no heap
    ball_positions_m(x, balls, J_tip_x);
    return balls.col(num_balls_ - 1);
  }

  /// Chains longer than this are rejected by validate_setup and by the
  /// constructor (fixed-capacity ball arrays).
  static constexpr int kMaxBalls = ballchain::kMaxBalls;
  /// Balls summed per pass over the sensors (stack: kBallChunk ball states).
  static constexpr int kBallChunk = 16;

 private:
  // Row-major 3 x kDim: with kDim = 2 each line of the Jacobian kernel is
  // one 2-wide SIMD operation.
  template <typename T>
  using JacobianRows = Eigen::Matrix<T, 3, kDim, kDim == 1 ? Eigen::ColMajor : Eigen::RowMajor>;
  template <typename T>
  struct BallState {
    Vector3<T> p;              // centre, world, m
    Vector3<T> m;              // moment, world, A m^2
    JacobianRows<T> minus_dp;  // -dp/dx
    JacobianRows<T> dm;        // dm/dx
  };

  // Sums n balls' fields (and their Jacobians) at every sensor, in registers
  // per sensor, onto what earlier chunks left in q_T / J (world frame,
  // unscaled) or in place of it (first); the last chunk also rotates into
  // the sensor frame and applies mu0/(4 pi).
  template <bool kFirst, bool kLast, typename T, typename DerivedQ, typename JacobianMap>
  void add_chunk(const BallState<T>* chunk, int n, bool with_jacobian, Eigen::MatrixBase<DerivedQ>& q_T,
                 JacobianMap& J) const {
    for (int j = 0; j < num_sensors(); ++j) {
      const Vector3<T> p_s = world_p_sensor_m_.col(j).cast<T>();
      Vector3<T> B = Vector3<T>::Zero();
      JacobianRows<T> dB = JacobianRows<T>::Zero();
      if constexpr (!kFirst) {
        B = q_T.template segment<3>(3 * j);
        if (with_jacobian) dB = J.template block<3, kDim>(3 * j, 0);
      }
      for (int c = 0; c < n; ++c) {
        const BallState<T>& ball = chunk[c];
        const Vector3<T> r = p_s - ball.p;
        const DipoleTerms<T> terms = dipole_terms(r, ball.m);
        B += dipole_field_unscaled(terms, r, ball.m);
        // dB = J_B_r (-dp) + J_B_m dm, all kDim columns at once.
        if (with_jacobian) add_dipole_jacobian_unscaled(terms, r, ball.m, ball.minus_dp, ball.dm, dB);
      }
      if constexpr (kLast) {
        // World frame -> sensor frame, and the mu0/(4 pi) factor once.
        const Matrix3<T> sensor_R_world = T(kMu0Over4Pi) * world_R_sensor_[j].transpose().cast<T>();
        q_T.template segment<3>(3 * j) = sensor_R_world * B;
        if (with_jacobian) J.template block<3, kDim>(3 * j, 0) = sensor_R_world * dB;
      } else {
        q_T.template segment<3>(3 * j) = B;
        if (with_jacobian) J.template block<3, kDim>(3 * j, 0) = dB;
      }
    }
  }

  M shape_;
  int num_balls_;
  double ball_diameter_m_;
  std::vector<double> moment_Am2_;
  Eigen::Matrix3Xd world_p_sensor_m_;
  std::vector<Eigen::Matrix3d> world_R_sensor_;
};

/// The paper's model: one constant-curvature section, parameters gamma.
using CcFieldModel = FieldModel<ConstantCurvature>;

}  // namespace ballchain
