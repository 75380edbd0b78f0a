// SPDX-License-Identifier: BSD-3-Clause
// Model identification: moments, offsets, base and sensor poses fitted to
// labelled frames with ceres::Problem (the maths: calibration.hpp).

#include "ballchain/calibration.hpp"

#include <ceres/ceres.h>
#include <ceres/covariance.h>
#include <ceres/dynamic_autodiff_cost_function.h>
#include <ceres/rotation.h>

#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <sstream>

#include "ballchain/channel_noise.hpp"
#include "ballchain/channel_screen.hpp"
#include "ballchain/dipole.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/so3.hpp"
#include "labelled_frames.hpp"

namespace ballchain {
namespace {

using detail::check_frames;
using detail::shape_index;

// Internal parameter units, so every column of the Jacobian is O(1..1e3):
// offsets in uT, base position in mm, base rotation in mrad.
constexpr double kResidualScale_T = 1e-6;
constexpr double kOffsetUnit_T = 1e-6;
constexpr double kPositionUnit_m = 1e-3;
constexpr double kRotationUnit_rad = 1e-3;

// Per frame, what does not depend on the fitted parameters: ball offsets
// from the base c_k = d sum_{i<=k} R_B u_i and tangents v_k = R_B u_k
// (world, before the rotation correction).
struct FrameGeometry {
  std::vector<Eigen::Vector3d> c_m, v;
};

FrameGeometry frame_geometry(const Setup& setup, const Eigen::Vector2d& gamma) {
  // The shape model's own walk (the estimator's), relative to its base.
  const ConstantCurvature model(rig_model(setup));
  const Eigen::Vector3d p0 = setup.world_T_base.translation();
  FrameGeometry g;
  model.walk(gamma, false, [&](int, const BallPoint<double, ConstantCurvature::kDim>& ball) {
    g.c_m.push_back(ball.p - p0);
    g.v.push_back(ball.t);
  });
  return g;
}

// Residual of one sensor in one frame, in units of kResidualScale_T:
//   (q_meas_j - o_j - R_sj^T sum_k B(p_sj - p_k, m_k)) / s
// p_k = p0 + dp + exp(w) c_k,  m_k = mu_k scale_k exp(w) v_k.
// Parameter blocks: chain scale (1), ball scales (n), offset_j (3, uT),
// dp (3, mm), w (3, mrad); moment of ball k = mu_k chain ball_k.
struct SensorResidual {
  const FrameGeometry* geometry;
  const std::vector<double>* moment_Am2;
  Eigen::Vector3d p0_m, p_sensor_m, q_meas_T;
  Eigen::Matrix3d sensor_R_world;

  template <typename T>
  bool operator()(T const* const* parameters, T* residuals) const {
    const T* chain_scale = parameters[0];
    const T* ball_scale = parameters[1];
    const T* offset_uT = parameters[2];
    const T* dp_mm = parameters[3];
    const T* w_mrad = parameters[4];
    const T* sensor_dp_mm = parameters[5];
    const T* sensor_w_mrad = parameters[6];
    const T w[3] = {w_mrad[0] * T(kRotationUnit_rad), w_mrad[1] * T(kRotationUnit_rad), w_mrad[2] * T(kRotationUnit_rad)};
    Vector3<T> base;
    for (int i = 0; i < 3; ++i) base[i] = T(p0_m[i]) + dp_mm[i] * T(kPositionUnit_m);
    Vector3<T> B = Vector3<T>::Zero();
    const int n = static_cast<int>(geometry->c_m.size());
    for (int k = 0; k < n; ++k) {
      const T c[3] = {T(geometry->c_m[k].x()), T(geometry->c_m[k].y()), T(geometry->c_m[k].z())};
      const T v[3] = {T(geometry->v[k].x()), T(geometry->v[k].y()), T(geometry->v[k].z())};
      T rc[3], rv[3];
      ceres::AngleAxisRotatePoint(w, c, rc);
      ceres::AngleAxisRotatePoint(w, v, rv);
      const T mu = T((*moment_Am2)[k]) * chain_scale[0] * ball_scale[k];
      Vector3<T> r, m;
      for (int i = 0; i < 3; ++i) {
        r[i] = T(p_sensor_m[i]) + sensor_dp_mm[i] * T(kPositionUnit_m) - (base[i] + rc[i]);
        m[i] = mu * rv[i];
      }
      B += dipole_field_T<T>(r, m);
    }
    // Sensor pose correction: p_s + dp_s, R_s' = exp(w_s) R_s, so
    // q = R_s^T exp(-w_s) B evaluated at the corrected position (above).
    const T minus_ws[3] = {-sensor_w_mrad[0] * T(kRotationUnit_rad), -sensor_w_mrad[1] * T(kRotationUnit_rad),
                           -sensor_w_mrad[2] * T(kRotationUnit_rad)};
    const T b_world[3] = {B[0], B[1], B[2]};
    T b_rot[3];
    ceres::AngleAxisRotatePoint(minus_ws, b_world, b_rot);
    const Vector3<T> q = sensor_R_world.cast<T>() * Vector3<T>(b_rot[0], b_rot[1], b_rot[2]);
    for (int i = 0; i < 3; ++i) {
      residuals[i] = (T(q_meas_T[i]) - offset_uT[i] * T(kOffsetUnit_T) - q[i]) / T(kResidualScale_T);
    }
    return true;
  }
};

// Gaussian prior on a block: weight * (x - centre), per coordinate.
struct GaussianPrior {
  int n;
  double centre, weight;
  template <typename T>
  bool operator()(T const* const* parameters, T* residuals) const {
    for (int k = 0; k < n; ++k) residuals[k] = T(weight) * (parameters[0][k] - T(centre));
    return true;
  }
};

std::string fixed(double v, int digits) {
  std::ostringstream s;
  s.precision(digits);
  s << v;
  return s.str();
}

// A fitted parameter block: its storage (internal units), a name per
// coordinate, the SI unit and factor, and its SI values before the fit.
struct Block {
  double* data;
  int size;
  std::vector<std::string> names;
  std::string unit;
  double to_si;
  std::vector<double> initial_si;
};

// The fitted blocks as Ceres wants them, and a name per coordinate.
struct Flat {
  std::vector<double*> blocks;
  std::vector<std::string> names;
};

Flat flatten(const std::vector<Block>& fitted) {
  Flat flat;
  for (const Block& b : fitted) {
    flat.blocks.push_back(b.data);
    flat.names.insert(flat.names.end(), b.names.begin(), b.names.end());
  }
  return flat;
}

// Sum of squares and count of the given residual blocks (no loss function),
// in units of kResidualScale_T.
struct ResidualStats {
  std::vector<double> r;  // the residuals, in block order
  double sum2 = 0.0;
  int count = 0;
  double rms() const { return count > 0 ? std::sqrt(sum2 / count) : 0.0; }
};

ResidualStats evaluate_residuals(ceres::Problem& problem, const std::vector<ceres::ResidualBlockId>& blocks) {
  ceres::Problem::EvaluateOptions eval;
  eval.residual_blocks = blocks;
  eval.apply_loss_function = false;
  double cost = 0.0;
  ResidualStats s;
  if (!problem.Evaluate(eval, &cost, &s.r, nullptr, nullptr)) {
    throw CalibrationError("calibrate: the model is not finite at these parameters (check the frames and the setup)");
  }
  for (double v : s.r) s.sum2 += v * v;
  s.count = static_cast<int>(s.r.size());
  return s;
}

// Refuses, naming the parameters of the weakest direction, when the
// column-normalised Jacobian of `residual_blocks` with respect to the fitted
// blocks is rank deficient (relative to min_reciprocal_condition).
void check_identifiable(ceres::Problem& problem, const std::vector<ceres::ResidualBlockId>& residual_blocks,
                        const Flat& flat, double min_reciprocal_condition, int num_shapes, const std::string& advice) {
  ceres::Problem::EvaluateOptions eval;
  eval.residual_blocks = residual_blocks;
  eval.parameter_blocks = flat.blocks;
  eval.apply_loss_function = false;
  double cost = 0.0;
  ceres::CRSMatrix crs;
  // An unchecked failure here (an inf residual) left J 0 x 0 for the SVD.
  if (!problem.Evaluate(eval, &cost, nullptr, nullptr, &crs) || crs.num_rows == 0 || crs.num_cols == 0) {
    throw CalibrationError("calibrate: the model or its Jacobian is not finite at these parameters (check the frames)");
  }
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(crs.num_rows, crs.num_cols);
  for (int r = 0; r < crs.num_rows; ++r) {
    for (int idx = crs.rows[r]; idx < crs.rows[r + 1]; ++idx) J(r, crs.cols[idx]) = crs.values[idx];
  }
  if (!J.allFinite()) throw CalibrationError("calibrate: the Jacobian is not finite at these parameters (check the frames)");
  const Eigen::VectorXd column_norm = J.colwise().norm().transpose();
  for (int c = 0; c < J.cols(); ++c) {
    if (column_norm[c] == 0.0) {
      throw CalibrationError("calibrate: the data does not depend on " + flat.names[c] + " at all; do not fit it");
    }
    J.col(c) /= column_norm[c];
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(J, Eigen::ComputeThinV);
  const Eigen::VectorXd sv = svd.singularValues();
  if (sv[sv.size() - 1] >= min_reciprocal_condition * sv[0]) return;
  const Eigen::VectorXd null = svd.matrixV().col(sv.size() - 1);
  std::vector<int> order(null.size());
  for (int i = 0; i < null.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](int a, int b) { return std::abs(null[a]) > std::abs(null[b]); });
  std::string which;
  int listed = 0;
  for (int i : order) {
    if (std::abs(null[i]) < 0.2 || listed == 6) break;
    which += (listed++ ? ", " : "") + flat.names[i];
  }
  throw CalibrationError("calibrate: the data cannot identify " + which + " (frames at " + std::to_string(num_shapes) +
                         " distinct shape" + (num_shapes == 1 ? "" : "s") + ", Jacobian condition " +
                         fixed(sv[sv.size() - 1] / sv[0], 2) + "); " + advice);
}

// Solves; returns the number of iterations. Throws CalibrationError.
int solve(ceres::Problem& problem, const IdentifyOptions& options) {
  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::DENSE_QR;
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.function_tolerance = 1e-12;
  solver_options.parameter_tolerance = 1e-12;
  solver_options.gradient_tolerance = 1e-14;
  solver_options.num_threads = 1;
  solver_options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);
  if (!summary.IsSolutionUsable()) throw CalibrationError("calibrate: the solver failed: " + summary.message);
  return static_cast<int>(summary.iterations.size());
}

}  // namespace

namespace {

// The noise the priors are weighed against (and the floor of the
// uncertainties): options.noise_T, or the setup's channel noise. Refuses
// options that make no sense.
double checked_reference_noise_T(const Setup& start, const IdentifyOptions& options) {
  if (!(options.moment || options.offsets || options.base_position || options.base_orientation)) {
    throw CalibrationError("calibrate: nothing to fit (select moment, offsets, base_position or base_orientation)");
  }
  if (std::string why; !options.IsValid(&why)) throw CalibrationError(why);
  return options.noise_T > 0.0 ? options.noise_T : std::sqrt(channel_sigma_T(start).array().square().mean());
}

// Model identification as two Ceres stages over one problem (the maths:
// calibration.hpp). The parameter storage, in internal units, stays in
// place: the problem points into it.
class ModelIdentification {
 public:
  ModelIdentification(const Setup& start, const IdentifyOptions& options, double noise_T)
      : start_(start),
        options_(options),
        n_balls_(start.chain.num_balls),
        m_(start.num_sensors()),
        noise_internal_(noise_T / kResidualScale_T),
        chain_scale_(1, 1.0),
        ball_scale_(n_balls_, 1.0),
        offset_uT_(m_),
        sensor_dp_mm_(m_, {0, 0, 0}),
        sensor_w_mrad_(m_, {0, 0, 0}) {
    for (int j = 0; j < m_; ++j) {
      for (int a = 0; a < 3; ++a) offset_uT_[j][a] = start.sensors[j].offset_T[a] / kOffsetUnit_T;
    }
  }
  ModelIdentification(const ModelIdentification&) = delete;
  ModelIdentification& operator=(const ModelIdentification&) = delete;

  bool sensor_poses() const { return options_.sensor_position || options_.sensor_orientation; }
  bool per_ball() const { return options_.moment && options_.per_ball_moment; }

  // One residual block per frame and sensor with a finite reading within
  // the sensor's range_T (a saturated axis drops that sensor's reading, as
  // the estimator drops the channel; else it would be absorbed into an offset).
  void add_data(const std::vector<LabelledFrame>& frames) {
    std::vector<Eigen::Vector2d> centres;
    const std::vector<int> index = shape_index(frames, &centres);
    num_shapes_ = static_cast<int>(centres.size());
    for (const Eigen::Vector2d& c : centres) geometry_.push_back(frame_geometry(start_, c));
    const double huber = options_.huber_T / kResidualScale_T;
    for (std::size_t f = 0; f < frames.size(); ++f) {
      for (int j = 0; j < m_; ++j) {
        const Eigen::Vector3d q = frames[f].field_T.segment<3>(3 * j);
        bool missing = false, saturated = false;
        for (int a = 0; a < 3; ++a) {
          const ChannelDrop d = channel_drop(q[a], start_.sensors[j].range_T);
          missing = missing || d == ChannelDrop::kNotFinite;
          saturated = saturated || d == ChannelDrop::kSaturated;
        }
        if (missing) continue;  // a missing reading: that sensor is left out of this frame
        if (saturated) {
          ++saturated_readings_;
          continue;
        }
        block_frame_.push_back(static_cast<int>(f));
        block_sensor_.push_back(j);
        auto* functor = new SensorResidual{&geometry_[index[f]], &start_.chain.moment_Am2,
                                           start_.world_T_base.translation(), start_.sensors[j].world_p_sensor_m, q,
                                           start_.sensors[j].world_R_sensor.transpose()};
        auto* cost = new ceres::DynamicAutoDiffCostFunction<SensorResidual, 8>(functor);
        for (int size : {1, n_balls_, 3, 3, 3, 3, 3}) cost->AddParameterBlock(size);
        cost->SetNumResiduals(3);
        ceres::LossFunction* loss = huber > 0.0 ? new ceres::HuberLoss(huber) : nullptr;
        data_blocks_.push_back(problem_.AddResidualBlock(
            cost, loss,
            {chain_scale_.data(), ball_scale_.data(), offset_uT_[j].data(), dp_mm_.data(), w_mrad_.data(),
             sensor_dp_mm_[j].data(), sensor_w_mrad_[j].data()}));
      }
    }
    if (data_blocks_.empty()) throw CalibrationError("calibrate: no finite readings within range_T in the frames");
  }

  // Stage 1: chain scale, offsets, base pose. Per-ball scales and sensor
  // poses are fixed (a cold per-ball solve can fall into a minimum with a
  // negative moment; sensor poses need the priors of stage 2). Refuses data
  // that cannot identify the parameters: the column-normalised data
  // Jacobian at the start must have full rank. Returns the iterations.
  int solve_stage_one() {
    fit_or_fix(chain_scale_.data(), 1, options_.moment, {"moment_scale"}, "1", 1.0);
    problem_.SetParameterBlockConstant(ball_scale_.data());
    for (int j = 0; j < m_; ++j) {
      if (problem_.HasParameterBlock(sensor_dp_mm_[j].data())) problem_.SetParameterBlockConstant(sensor_dp_mm_[j].data());
      if (problem_.HasParameterBlock(sensor_w_mrad_[j].data())) problem_.SetParameterBlockConstant(sensor_w_mrad_[j].data());
    }
    for (int j = 0; j < m_; ++j) {
      const std::string s = start_.sensors[j].name;
      fit_or_fix(offset_uT_[j].data(), 3, options_.offsets, {s + ".offset_x_T", s + ".offset_y_T", s + ".offset_z_T"},
                 "T", kOffsetUnit_T);
    }
    fit_or_fix(dp_mm_.data(), 3, options_.base_position,
               {"base.position_x_m", "base.position_y_m", "base.position_z_m"}, "m", kPositionUnit_m);
    fit_or_fix(w_mrad_.data(), 3, options_.base_orientation,
               {"base.rotation_x_rad", "base.rotation_y_rad", "base.rotation_z_rad"}, "rad", kRotationUnit_rad);
    const Flat flat = flatten(fitted_);
    const int num_readings = 3 * static_cast<int>(data_blocks_.size());
    if (num_readings <= static_cast<int>(flat.names.size())) {
      throw CalibrationError("calibrate: " + std::to_string(num_readings) + " readings cannot fit " +
                             std::to_string(flat.names.size()) + " parameters; record more frames at more shapes");
    }
    check_identifiable(problem_, data_blocks_, flat, options_.min_reciprocal_condition, num_shapes_, kMoreShapes);
    before_ = evaluate_residuals(problem_, data_blocks_);
    return solve(problem_, options_);
  }

  // Stage 2 (when sensor poses or per-ball moments are fitted): those, each
  // with a Gaussian prior. Returns the iterations (0: no stage 2).
  int solve_stage_two() {
    if (!sensor_poses() && !per_ball()) return 0;
    for (int j = 0; j < m_ && sensor_poses(); ++j) {
      const std::string sn = start_.sensors[j].name;
      if (options_.sensor_position && problem_.HasParameterBlock(sensor_dp_mm_[j].data())) {
        problem_.SetParameterBlockVariable(sensor_dp_mm_[j].data());
        add_prior(sensor_dp_mm_[j].data(), 3, 0.0, options_.sensor_position_prior_m / kPositionUnit_m);
        fit_or_fix(sensor_dp_mm_[j].data(), 3, true, {sn + ".position_x_m", sn + ".position_y_m", sn + ".position_z_m"},
                   "m", kPositionUnit_m);
      }
      if (options_.sensor_orientation && problem_.HasParameterBlock(sensor_w_mrad_[j].data())) {
        problem_.SetParameterBlockVariable(sensor_w_mrad_[j].data());
        add_prior(sensor_w_mrad_[j].data(), 3, 0.0, options_.sensor_rotation_prior_rad / kRotationUnit_rad);
        fit_or_fix(sensor_w_mrad_[j].data(), 3, true,
                   {sn + ".rotation_x_rad", sn + ".rotation_y_rad", sn + ".rotation_z_rad"}, "rad", kRotationUnit_rad);
      }
    }
    if (sensor_poses()) {
      // A common motion of all sensors is a base motion: the base's weak
      // prior (about the drawing) fixes that gauge.
      if (options_.base_position) add_prior(dp_mm_.data(), 3, 0.0, options_.base_position_prior_m / kPositionUnit_m);
      if (options_.base_orientation) {
        add_prior(w_mrad_.data(), 3, 0.0, options_.base_rotation_prior_rad / kRotationUnit_rad);
      }
    }
    if (per_ball()) {
      // The ball scales free about the chain scale, which is then fixed (a
      // chain of touching dipoles seen from afar cannot tell alternating
      // per-ball deviations apart: without the prior they run off to +-100).
      problem_.SetParameterBlockConstant(chain_scale_.data());
      problem_.SetParameterBlockVariable(ball_scale_.data());
      add_prior(ball_scale_.data(), n_balls_, 1.0, options_.per_ball_prior_sigma);
      std::vector<std::string> ball_names;
      for (int k = 0; k < n_balls_; ++k) ball_names.push_back("moment_scale[" + std::to_string(k) + "]");
      fitted_.front() = Block{ball_scale_.data(), n_balls_, ball_names, "1", chain_scale_[0],
                              std::vector<double>(n_balls_, 1.0)};
    }
    return solve(problem_, options_);
  }

  // Refuses a non-positive moment, then a fitted parameter the data and the
  // priors together do not identify (no pseudo-inverse hides a null
  // direction).
  void check_solution() {
    for (double s : chain_scale_) {
      if (!(s > 0.0)) throw CalibrationError("calibrate: the fit gave a non-positive moment; check the labels and units");
    }
    for (double s : ball_scale_) {
      if (!(s > 0.0)) throw CalibrationError("calibrate: the fit gave a non-positive moment; check the labels and units");
    }
    std::vector<ceres::ResidualBlockId> all_blocks;
    problem_.GetResidualBlocks(&all_blocks);
    check_identifiable(problem_, all_blocks, flatten(fitted_), options_.min_reciprocal_condition, num_shapes_,
                       sensor_poses() ? "give the sensor poses and the base priors, or fit less" : kMoreShapes);
  }

  // The residuals before and after, and every fitted parameter with its
  // uncertainty: (J^T J)^-1 of data and priors, times sigma^2 with sigma the
  // larger of the data residual RMS (priors excluded, per degree of
  // freedom) and noise_T, the noise the priors were weighed against.
  void report(IdentifyResult& result) {
    const Flat flat = flatten(fitted_);
    const ResidualStats after = evaluate_residuals(problem_, data_blocks_);
    const int num_fitted = static_cast<int>(flat.names.size());
    const double dof = std::max(1, after.count - num_fitted);
    const double variance = std::max(after.sum2 / dof, noise_internal_ * noise_internal_);
    ceres::Covariance::Options cov_options;
    cov_options.algorithm_type = ceres::DENSE_SVD;
    cov_options.num_threads = 1;
    ceres::Covariance covariance(cov_options);
    std::vector<std::pair<const double*, const double*>> pairs;
    for (double* b : flat.blocks) pairs.emplace_back(b, b);
    if (!covariance.Compute(pairs, &problem_)) {
      throw CalibrationError("calibrate: the parameter covariance is rank deficient at the solution; the data cannot "
                             "identify every fitted parameter (record frames at more shapes, or fit less)");
    }
    result.shapes = num_shapes_;
    result.rms_before_T = before_.rms() * kResidualScale_T;
    result.rms_after_T = after.rms() * kResidualScale_T;
    result.saturated_readings = saturated_readings_;
    judge_residual(after, result);
    for (const Block& b : fitted_) {
      std::vector<double> cov(b.size * b.size);
      covariance.GetCovarianceBlock(b.data, b.data, cov.data());
      for (int i = 0; i < b.size; ++i) {
        IdentifiedParameter param;
        param.name = b.names[i];
        param.unit = b.unit;
        param.initial = b.initial_si[i];
        param.value = b.data[i] * b.to_si;
        param.std = std::sqrt(std::max(0.0, cov[i * b.size + i] * variance)) * b.to_si;
        result.parameters.push_back(param);
      }
    }
  }

  // The fit against the noise model: RMS of residual / channel sigma
  // (1 when the model explains the data down to the noise), and the frames
  // that fit worst.
  void judge_residual(const ResidualStats& after, IdentifyResult& result) const {
    const Eigen::VectorXd sigma_T = channel_sigma_T(start_);
    std::vector<double> frame_sum2(static_cast<std::size_t>(result.frames), 0.0);
    std::vector<int> frame_count(static_cast<std::size_t>(result.frames), 0);
    double sum2 = 0.0;
    for (std::size_t b = 0; b < block_frame_.size(); ++b) {
      for (int a = 0; a < 3; ++a) {
        const double z = after.r[3 * b + a] * kResidualScale_T / sigma_T[3 * block_sensor_[b] + a];
        sum2 += z * z;
        frame_sum2[block_frame_[b]] += z * z;
        ++frame_count[block_frame_[b]];
      }
    }
    result.residual_noise_ratio = std::sqrt(sum2 / std::max<std::size_t>(1, 3 * block_frame_.size()));
    std::vector<std::pair<double, int>> by_frame;
    for (int f = 0; f < result.frames; ++f) {
      if (frame_count[f] > 0) by_frame.emplace_back(std::sqrt(frame_sum2[f] / frame_count[f]), f);
    }
    std::sort(by_frame.begin(), by_frame.end(), std::greater<>());
    for (std::size_t k = 0; k < by_frame.size() && k < 3; ++k) {
      result.worst_frames.push_back({by_frame[k].second, by_frame[k].first});
    }
  }

  // The calibrated setup: moments, offsets, base pose and sensor poses.
  void apply(IdentifyResult& result) const {
    Setup out = start_;
    for (int k = 0; k < n_balls_; ++k) {
      out.chain.moment_Am2[k] = start_.chain.moment_Am2[k] * chain_scale_[0] * ball_scale_[k];
    }
    auto vec = [](const std::array<double, 3>& v, double unit) -> Eigen::Vector3d {
      return Eigen::Vector3d(v[0], v[1], v[2]) * unit;
    };
    for (int j = 0; j < m_; ++j) {
      out.sensors[j].offset_T = vec(offset_uT_[j], kOffsetUnit_T);
      const Eigen::Vector3d dp = vec(sensor_dp_mm_[j], kPositionUnit_m), w = vec(sensor_w_mrad_[j], kRotationUnit_rad);
      out.sensors[j].world_p_sensor_m += dp;
      out.sensors[j].world_R_sensor = exp_so3(w) * start_.sensors[j].world_R_sensor;
      result.sensor_dp_m.push_back(dp);
      result.sensor_w_rad.push_back(w);
    }
    result.base_dp_m = vec(dp_mm_, kPositionUnit_m);
    result.base_w_rad = vec(w_mrad_, kRotationUnit_rad);
    out.world_T_base.linear() = exp_so3(result.base_w_rad) * start_.world_T_base.linear();
    out.world_T_base.translation() = start_.world_T_base.translation() + result.base_dp_m;
    out.region_gains.clear();
    result.setup = out;
  }

 private:
  static constexpr const char* kMoreShapes =
      "record labelled frames at more shapes, e.g. the paper's grid, or fit less";

  // A block in the problem is fitted (recorded with its initial SI values)
  // or held constant.
  void fit_or_fix(double* data, int size, bool fit, std::vector<std::string> names, std::string unit, double to_si) {
    if (!problem_.HasParameterBlock(data)) return;
    if (!fit) {
      problem_.SetParameterBlockConstant(data);
      return;
    }
    std::vector<double> initial_si(size);
    for (int i = 0; i < size; ++i) initial_si[i] = data[i] * to_si;
    fitted_.push_back({data, size, std::move(names), std::move(unit), to_si, std::move(initial_si)});
  }

  // Residuals are in units of kResidualScale_T, so a prior of sigma
  // (internal units) weighs (noise_T / kResidualScale_T) / sigma: its
  // information relative to the data is that of readings with noise_T,
  // however well stage 1 fits. Infinite sigma: no prior.
  void add_prior(double* block, int size, double centre, double sigma_internal) {
    if (std::isinf(sigma_internal)) return;
    auto* prior = new ceres::DynamicAutoDiffCostFunction<GaussianPrior, 10>(
        new GaussianPrior{size, centre, noise_internal_ / sigma_internal});
    prior->AddParameterBlock(size);
    prior->SetNumResiduals(size);
    problem_.AddResidualBlock(prior, nullptr, block);
  }

  const Setup& start_;
  const IdentifyOptions& options_;
  const int n_balls_, m_;
  const double noise_internal_;
  // Parameters, in internal units.
  std::vector<double> chain_scale_, ball_scale_;
  std::vector<std::array<double, 3>> offset_uT_;
  std::array<double, 3> dp_mm_{0, 0, 0}, w_mrad_{0, 0, 0};
  std::vector<std::array<double, 3>> sensor_dp_mm_, sensor_w_mrad_;
  std::vector<FrameGeometry> geometry_;  // per distinct shape
  int num_shapes_ = 0;
  ceres::Problem problem_;
  std::vector<ceres::ResidualBlockId> data_blocks_;  // the measurements, without the priors
  std::vector<int> block_frame_, block_sensor_;       // frame and sensor of each data block
  int saturated_readings_ = 0;
  std::vector<Block> fitted_;
  ResidualStats before_;
};

}  // namespace

IdentifyResult identify_model(const Setup& start, const std::vector<LabelledFrame>& frames,
                              const IdentifyOptions& options) {
  check_frames(start, frames, "calibrate");
  const double noise_T = checked_reference_noise_T(start, options);
  ModelIdentification id(start, options, noise_T);
  id.add_data(frames);
  IdentifyResult result;
  result.frames = static_cast<int>(frames.size());
  result.iterations = id.solve_stage_one();
  result.iterations += id.solve_stage_two();
  id.check_solution();
  id.report(result);
  id.apply(result);
  return result;
}

}  // namespace ballchain
