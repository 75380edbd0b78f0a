// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// ShapeFilter's options, its statuses and what a step returns (FilterEstimate,
// no template parameter) or records for the smoother (FilterStepRecordOf),
// and fill_state, which turns a state into that output for the filter and
// the smoother alike. docs/filter.md.

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <sstream>
#include <string>

#include "ballchain/estimate_types.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/option_rules.hpp"
#include "ballchain/shape_model.hpp"

namespace ballchain {

struct FilterOptions {
  /// Noise standard deviation per channel, tesla (3m entries, sensor-major
  /// x, y, z). Empty: the rig's (RigModel::channel_sigma_T; from a setup,
  /// each sensor's measured noise or the datasheet's at its settings:
  /// 3.04 / 4.63 uT at the firmware default GAIN_SEL 7, OSR 0, DIG_FILT 2).
  Eigen::VectorXd sigma_T;
  /// Model error added in quadrature to every channel's sigma, tesla
  /// (calibration residual of a real rig; 0 for the true model).
  double model_sigma_T = 0.0;
  /// Scale the noise variance by an online estimate (running mean of
  /// NIS / dof over noise_scale_window_s, each frame's value clipped at the
  /// gate), within [min_noise_scale, max_noise_scale]: a rig noisier than
  /// its sigma (model error, a worse setting) widens the covariance and the
  /// gate instead of gating every other frame. With the datasheet sigma on
  /// the true model it stays at 1.
  bool adapt_noise_scale = true;
  double noise_scale_window_s = 2.0;
  double min_noise_scale = 1.0;
  double max_noise_scale = 100.0;

  /// IMM of a hold, a slow and a fast model (true), or one constant-velocity
  /// model of intensity accel_psd (false).
  bool adaptive = true;
  /// White-acceleration spectral density of the single model, rad^2/s^3.
  double accel_psd = 30.0;
  /// The units are CC's (rad); for another model, its parameters' units.
  /// Hold model: x a random walk of this spectral density (rad^2/s),
  /// its rate zero within hold_rate_sigma_rad_s.
  double hold_psd = 1e-6;
  double hold_rate_sigma_rad_s = 0.01;
  /// A model's slow blocks (ParamMotion::kSlowWalk: a base, an insertion):
  /// a random walk of this spectral density in every mode, units^2/s.
  double slow_walk_psd = 1e-6;
  /// Slow and fast models: constant velocity, white acceleration, rad^2/s^3.
  double slow_accel_psd = 0.3;
  double fast_accel_psd = 300.0;
  /// IMM switching: mean time in each mode before leaving it (to either of
  /// the other two, equally), s.
  double mean_hold_s = 3.0;
  double mean_slow_s = 1.0;
  double mean_fast_s = 0.3;
  /// Prior standard deviation of each rate component at a
  /// (re)initialisation, rad/s (the modes start equally likely).
  double initial_rate_sigma_rad_s = 3.0;

  /// Iterated EKF: at most this many linearisations per frame (one point
  /// shared by the modes: the combined estimate); stop when the estimate
  /// moves less than step_tolerance_rad from the last linearisation point.
  int max_iterations = 4;
  double step_tolerance_rad = 1e-5;

  /// Innovation gate: reject a frame whose NIS exceeds the chi-square
  /// quantile of (channels used) dof at 1 - gate_tail_probability
  /// (gate_innovations = false: accept every frame).
  bool gate_innovations = true;
  double gate_tail_probability = 1e-6;
  /// Divergence: this many consecutive rejections re-initialise (cold start).
  int divergence_rejections = 4;
  /// Divergence: while the running mean of NIS / dof (time constant
  /// nis_window_s; a gated frame counts at the gate) is above this ratio, a
  /// cold start runs at most once per nis_window_s; it re-initialises when
  /// its params are outside the filter's (chi-square, kDim dof, at the gate's tail
  /// probability on the sum of both covariances).
  double divergence_nis_ratio = 2.0;
  double nis_window_s = 0.1;
  /// A time step above this (or a negative one) re-initialises, s.
  double max_gap_s = 0.25;
  /// A time step in [0, min_step_s) is a time fault: the clock did not
  /// advance while a frame arrived (an MLX90393 needs >= 1.4 ms a frame), s.
  double min_step_s = 1e-5;

  /// True when every option is in range (a NaN is in no range); otherwise
  /// false, and *error (when given) names the first bad one as
  /// "filter.KEY: must be ..., got VALUE", as EstimatorOptions::IsValid.
  /// The models' own options are checked only for the models in use
  /// (adaptive: hold, slow and fast; otherwise accel_psd). sigma_T's size is
  /// the rig's business (the ShapeFilter constructor checks it).
  bool IsValid(std::string* error = nullptr) const {
    OptionRules r("filter");
    auto require = [&r](bool ok, const char* key, const char* rule, double value) { r.require(ok, key, rule, value); };
    auto positive = [&r](const char* key, double value) { r.positive(key, value); };
    if (adaptive) {
      positive("hold_psd", hold_psd);
      positive("hold_rate_sigma_rad_s", hold_rate_sigma_rad_s);
      positive("slow_accel_psd", slow_accel_psd);
      positive("fast_accel_psd", fast_accel_psd);
      positive("mean_hold_s", mean_hold_s);
      positive("mean_slow_s", mean_slow_s);
      positive("mean_fast_s", mean_fast_s);
    } else {
      positive("accel_psd", accel_psd);
    }
    positive("initial_rate_sigma_rad_s", initial_rate_sigma_rad_s);
    positive("slow_walk_psd", slow_walk_psd);
    require(max_iterations >= 1, "max_iterations", "at least 1", max_iterations);
    positive("step_tolerance_rad", step_tolerance_rad);
    require(gate_tail_probability > 0.0 && gate_tail_probability < 1.0, "gate_tail_probability", "in (0, 1)",
            gate_tail_probability);
    require(divergence_rejections >= 1, "divergence_rejections", "at least 1", divergence_rejections);
    require(divergence_nis_ratio > 1.0, "divergence_nis_ratio", "above 1", divergence_nis_ratio);
    positive("nis_window_s", nis_window_s);
    positive("max_gap_s", max_gap_s);
    positive("min_step_s", min_step_s);
    require(min_step_s < max_gap_s, "min_step_s", "below max_gap_s", min_step_s);
    require(model_sigma_T >= 0.0, "model_sigma_T", "at least 0", model_sigma_T);
    positive("noise_scale_window_s", noise_scale_window_s);
    positive("min_noise_scale", min_noise_scale);
    require(max_noise_scale >= min_noise_scale, "max_noise_scale", "at least min_noise_scale", max_noise_scale);
    return r.ok(error);
  }
};

enum class FilterStatus : std::int8_t {
  /// The frame updated the filter.
  kUpdated = 0,
  /// The frame failed the innovation gate: rejected, counted; the estimate
  /// is the prediction.
  kGated = 1,
  /// Fewer than kMinChannelsUsed channels used: the estimate is the
  /// prediction (or nothing, before the first estimate).
  kPredicted = 2,
  /// Initialised from a cold start on this frame (the first usable frame).
  kInitialised = 3,
  /// Re-initialised from a cold start on this frame (see FilterReinitCause).
  kReinitialised = 4,
  /// No estimate yet (the first frames had too few channels).
  kNotInitialised = 5,
  /// The clock did not advance (0 <= dt < min_step_s): no filter step; the
  /// estimate is this frame's own (a per-frame solve, its covariance from
  /// this frame alone). The filter re-initialises when the clock advances
  /// (FilterReinitCause::kTimeFault).
  kTimeFault = 6,
};

enum class FilterReinitCause : std::int8_t {
  kNone = 0,
  kFirstFrame = 1,
  kConsecutiveRejections = 2,  ///< options.divergence_rejections in a row
  kNisHigh = 3,                ///< running NIS / dof high and the cold start disagreed
  kTimeGap = 4,                ///< dt > max_gap_s or dt < 0
  kReset = 5,                  ///< reset() was called
  kTimeFault = 6,              ///< the clock stood still (FilterStatus::kTimeFault) and advances again
};

const char* to_string(FilterStatus status);
const char* to_string(FilterReinitCause cause);

/// Covariance of a filter state (params, params_rate): fixed capacity, no heap.
using FilterStateCov = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, 2 * kMaxShapeParams,
                                     2 * kMaxShapeParams>;

/// One filter step, ShapeEstimate-compatible.
struct FilterEstimate {
  /// params, tip, balls, params_cov, tip_cov_m2 (the filter's
  /// posterior), cost / residual_rms_T / chi at the last linearisation
  /// point (within step_tolerance_rad of the estimate),
  /// channels used and dropped, iterations (IEKF linearisations, all
  /// models). status: kConverged / kIterationLimit for an update,
  /// kInvalidInput when the frame was not used (gated, too few channels),
  /// the cold start's on a (re)initialisation, with lost_track_recovered set
  /// on a re-initialisation; cold_start (and ambiguous, runner_up) on a
  /// (re)initialisation. On a time fault: the per-frame solve's report and
  /// status, its covariance from this frame alone. noise_T: RMS of the used channels'
  /// sigma, noise scale included.
  ShapeEstimate shape;
  /// d params / dt, model units per second (CC: rad/s).
  ShapeParams params_rate;
  /// Covariance of the state (params, params_rate), 2 dim x 2 dim.
  FilterStateCov state_cov;
  /// Covariance of params_rate (the state covariance's lower right block).
  ShapeParamsCov params_rate_cov() const {
    const Eigen::Index d = params_rate.size();
    return state_cov.bottomRightCorner(d, d);
  }
  FilterStatus status = FilterStatus::kNotInitialised;
  FilterReinitCause reinit_cause = FilterReinitCause::kNone;
  bool gated = false;          ///< this frame failed the innovation gate
  bool reinitialised = false;  ///< this frame (re)initialised the filter
  /// Normalised innovation squared at the prior (smallest over the models),
  /// its dof (= channels used) and the gate it was held against.
  double nis = 0.0;
  int nis_dof = 0;
  double gate = 0.0;
  /// Running mean of NIS / dof over nis_window_s (1 when consistent).
  double nis_ratio_mean = 1.0;
  /// Noise variance scale in use (options.adapt_noise_scale), 1 = sigma_T.
  double noise_scale = 1.0;
  /// Posterior probabilities of the IMM's hold, slow and fast models
  /// ((1, 0, 0) with adaptive = false: the one model).
  Eigen::Vector3d mode_probability = Eigen::Vector3d(1.0, 0.0, 0.0);
  double t_s = 0.0, dt_s = 0.0;
  /// Channels left out because the caller's mask said so (bit i, first 64).
  std::uint64_t excluded = 0;
  /// Totals since construction (time_faults: frames with status kTimeFault).
  std::uint64_t frames = 0, gated_frames = 0, reinitialisations = 0, time_faults = 0;
};

/// What the smoother needs of one step: the posterior, the prediction it
/// was updated from, and the prediction's cross-covariance with the previous
/// posterior (moment-matched over the IMM's modes), and whether it links to
/// the previous step.
/// kStateDim = 2 kDim of the filter's model (ShapeFilter<M, N>::Record).
template <int kStateDim>
struct FilterStepRecordOf {
  using State = Eigen::Matrix<double, kStateDim, 1>;
  using StateCov = Eigen::Matrix<double, kStateDim, kStateDim>;
  double t_s = 0.0, dt_s = 0.0;
  State x = State::Zero();  ///< posterior (params, params_rate)
  StateCov P = StateCov::Zero();
  State x_pred = State::Zero();  ///< prediction from the previous record
  StateCov P_pred = StateCov::Zero();
  StateCov cross = StateCov::Zero();  ///< Cov(x_prev, x_pred)
  bool valid = false;    ///< an estimate exists (false before initialisation)
  bool restart = false;  ///< (re)initialised here: no link to the previous step
  FilterStatus status = FilterStatus::kNotInitialised;
};
/// The constant-curvature filter's record (state: gamma, gamma_rate).
using FilterStepRecord = FilterStepRecordOf<4>;

/// The shape of a filter state (x, x_rate) with covariance P into `out`:
/// params, balls, tip and their covariances (infinite when P overflowed,
/// never a NaN), params_rate and the state covariance. The filter's steps
/// and the smoother share it.
template <typename M, typename State, typename StateCov>
void fill_state(const FieldModel<M>& model, const State& x, const StateCov& P, FilterEstimate& out) {
  constexpr int D = M::kDim;
  ShapeEstimate& s = out.shape;
  s.model = &M::info();
  s.params = x.template head<D>();
  Eigen::Matrix<double, 3, D> J_tip;
  model.ball_positions_m(x.template head<D>(), s.ball_m, &J_tip);
  s.tip_m = s.ball_m.col(model.num_balls() - 1);
  const Eigen::Matrix<double, D, D> cov = P.template topLeftCorner<D, D>();
  s.tip_cov_m2 = J_tip * cov * J_tip.transpose();
  s.params_cov = cov;
  s.covariance_known = cov.allFinite() && s.tip_cov_m2.allFinite();
  if (!s.covariance_known) {  // overflowed: unknown, reported infinite (never a NaN)
    s.params_cov = Eigen::Matrix<double, D, 1>::Constant(std::numeric_limits<double>::infinity()).asDiagonal();
    s.tip_cov_m2 = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()).asDiagonal();
  }
  out.params_rate = x.template tail<D>();
  out.state_cov = P;
}

inline const char* to_string(FilterStatus status) {
  switch (status) {
    case FilterStatus::kUpdated: return "updated";
    case FilterStatus::kGated: return "gated";
    case FilterStatus::kPredicted: return "predicted";
    case FilterStatus::kInitialised: return "initialised";
    case FilterStatus::kReinitialised: return "reinitialised";
    case FilterStatus::kNotInitialised: return "not_initialised";
    case FilterStatus::kTimeFault: return "time_fault";
  }
  return "unknown";
}

inline const char* to_string(FilterReinitCause cause) {
  switch (cause) {
    case FilterReinitCause::kNone: return "none";
    case FilterReinitCause::kFirstFrame: return "first_frame";
    case FilterReinitCause::kConsecutiveRejections: return "consecutive_rejections";
    case FilterReinitCause::kNisHigh: return "nis_high";
    case FilterReinitCause::kTimeGap: return "time_gap";
    case FilterReinitCause::kReset: return "reset";
    case FilterReinitCause::kTimeFault: return "time_fault";
  }
  return "unknown";
}

}  // namespace ballchain
