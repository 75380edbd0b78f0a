// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// ShapeFilter<M, N>: temporal estimation of the chain's shape (the
// parameters of the shape model M, shape_model.hpp) from a stream of field
// samples, beating the single-frame noise floor. docs/filter.md.
//
// State s = (x (kDim), x_rate (kDim)); for ConstantCurvature x = gamma.
// Process (dt from the samples' times), white acceleration of spectral
// density a (units^2/s^3) per parameter:
//
//   x_k = F x_{k-1} + w,  F = [I dt I; 0 I],
//   Q = a [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I].
//
// Measurement: z = q_meas - offsets on the used channels, z = q(x) + v,
// v ~ N(0, s diag(sigma_i^2)): sigma per channel from the MLX90393
// datasheet for each sensor's setting (sensor_noise.hpp) or given, s an
// online noise scale (>= 1). Update: iterated EKF, Gauss-Newton on the MAP
// cost with the model's analytic Jacobian, in information form (every solve
// is 2 kDim x 2 kDim), linearised at one point shared by the modes.
//
// Adaptive intensity (default): an IMM of three models: hold (x a slow
// random walk, rate zero: a held shape averages down), slow and fast
// (constant velocity, low and high a: a quick move does not lag), with
// Markov switching; the output is the moment-matched mixture.
// adaptive = false: one constant-velocity model of intensity accel_psd.
//
// Robustness: NaN / infinite, saturated and masked channels are left out of
// that step; a frame whose innovation fails a chi-square gate (dof = the
// channels used; the smallest NIS over the modes) is rejected, counted and
// the prediction returned; divergence (several consecutive rejections, or
// a running NIS / dof far out while a cold start disagrees) and time gaps
// re-initialise from ShapeEstimator::estimate on the frame, and the
// estimate says so. A clock that stands still while frames arrive (a step
// below min_step_s) is a time fault: no filter step (one with dt = 0 adds
// no process noise, so its covariance would shrink while the shape moves);
// the frame's own estimate instead, and a re-initialisation when the clock
// advances again. The state stays in M's feasible set (CC: |gamma| <= pi).
//
// Real-time contract: update() never allocates (members sized at
// construction; test_shape_filter_no_malloc counts malloc in Release).
// Not thread-safe: one filter per stream.
//
// Offline: rts_smooth() runs a Rauch-Tung-Striebel smoother over the
// filter's records (last_record() after each update); filter_and_smooth()
// does both passes over a recording. These allocate.

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "ballchain/channel_screen.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/filter_types.hpp"
#include "ballchain/motion_model.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/rig_model.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_model.hpp"
#include "ballchain/rts_smoother.hpp"
#include "ballchain/statistics.hpp"

namespace ballchain {

template <typename M = ConstantCurvature, int kNumChannels = Eigen::Dynamic>
class ShapeFilter {
 public:
  using ShapeModel = M;
  using Channels = Eigen::Matrix<double, kNumChannels, 1>;
  static constexpr int kDim = M::kDim;
  static constexpr int kStateDim = 2 * kDim;
  using Params = typename M::Params;
  using ParamsCov = Eigen::Matrix<double, kDim, kDim>;
  using State = Eigen::Matrix<double, kStateDim, 1>;
  using StateCov = Eigen::Matrix<double, kStateDim, kStateDim>;
  using Record = FilterStepRecordOf<kStateDim>;
  static constexpr int kMaxModes = 3;
  static constexpr int kMinChannelsUsed = kDim + 1;

  /// Throws std::invalid_argument for a channel-count mismatch or options
  /// out of range (start-up only).
  explicit ShapeFilter(const RigModel& rig, const FilterOptions& options = FilterOptions());

  /// One sample (sensor frames, tesla, raw: offsets are subtracted here) at
  /// time t_s (seconds, any origin, increasing). Bit i of exclude_mask
  /// leaves channel i out of this step (as a NaN does). Never allocates.
  [[nodiscard]] FilterEstimate update(const Channels& q_meas_T, double t_s, std::uint64_t exclude_mask = 0);
  /// Forget the state and the clock: the next update() cold-starts (cause kReset).
  void reset() {
    if (initialised_ || clock_stalled_) pending_cause_ = FilterReinitCause::kReset;
    initialised_ = false;
    clock_stalled_ = false;
  }

  /// The step the last update() made, for rts_smooth().
  const Record& last_record() const { return record_; }
  const FieldModel<M>& model() const { return estimator_.model(); }
  const M& shape_model() const { return estimator_.shape_model(); }
  const FilterOptions& options() const { return options_; }
  /// Per-channel sigma in use (model_sigma_T included), tesla.
  const Channels& sigma_T() const { return sigma_T_; }
  int num_channels() const { return num_channels_; }
  int num_modes() const { return num_modes_; }
  /// The gate for `dof` channels (chi-square quantile).
  double gate(int dof) const { return gate_[std::max(0, std::min(dof, num_channels_))]; }

 private:
  struct Mode {
    State x = State::Zero();
    StateCov P = StateCov::Identity();
    double probability = 1.0;
    bool hold = false;      // rate held at zero, x a random walk
    double psd = 0.0;       // hold: units^2/s of x; otherwise units^2/s^3 of the acceleration
    double sojourn_s = 1.0;
  };

  int prepare(const Channels& q_meas_T, std::uint64_t exclude_mask, FilterEstimate& out);
  // q(x), J at x; A = J^T W J, b = J^T W (z - q), rr = |z - q|_W^2.
  void linearise(const Params& x, ParamsCov& A, Params& b, double& rr);
  void predict_mode(const Mode& m, double dt, const State& x0, const StateCov& P0, State& x, StateCov& P,
                    StateCov& F) const;
  void constrain(State& x, const StateCov& P) const;
  // The clock did not advance since the last frame the filter took.
  bool clock_stood_still(double dt) const {
    return (initialised_ || clock_stalled_) && dt >= 0.0 && dt < options_.min_step_s;
  }
  void frame_state(const ShapeEstimate& frame, State& x, StateCov& P, ParamsCov& A);
  void adopt_report(const ShapeEstimate& frame, FilterEstimate& out) const;
  void restart_modes(const State& x, const StateCov& P);
  void record_restart(const State& x, const StateCov& P, const FilterEstimate& out);
  bool reinitialise(FilterReinitCause cause, FilterEstimate& out);
  void time_fault(FilterEstimate& out);
  void combine(State& x, StateCov& P) const;
  void fill_shape(const State& x, const StateCov& P, FilterEstimate& out);
  void fill_residual(FilterEstimate& out, const ParamsCov& A);
  void mode_probabilities(FilterEstimate& out) const;
  void update_noise_scale(double nis, int dof, double dt);
  bool check_consistency(double dt, int used, const State& x, const StateCov& P, FilterEstimate& out);

  ShapeEstimator<M, kNumChannels> estimator_;
  FilterOptions options_;
  int num_channels_;
  int num_modes_;
  ChannelScreen<kNumChannels> screen_;
  Channels sigma_T_;
  std::vector<double> gate_;  // gate_[dof], sized at construction

  // Per-call scratch.
  Channels z_T_, screened_, weight_, q_model_T_, q_cold_T_;
  Eigen::Matrix<double, kNumChannels, kDim> J_q_x_;

  Mode modes_[kMaxModes];
  bool initialised_ = false;
  bool clock_stalled_ = false;  // a time fault since the last (re)initialisation or reset()
  FilterReinitCause pending_cause_ = FilterReinitCause::kFirstFrame;
  double t_prev_s_ = 0.0;
  int consecutive_rejections_ = 0;
  double nis_ratio_mean_ = 1.0;
  double time_since_init_s_ = 0.0;
  double time_since_check_s_ = 0.0;
  double agreement_gate_ = 0.0;  // chi-square, kDim dof, at the gate's tail
  std::uint64_t frames_ = 0, gated_frames_ = 0, reinitialisations_ = 0, time_faults_ = 0;
  double noise_scale_ = 1.0;         // variance multiplier in use
  double noise_ratio_mean_ = 1.0;    // running mean of the unscaled NIS / dof
  std::uint64_t noise_samples_ = 0;
  Record record_;
};

/// Filters a recording and smooths it (rts_smoother.hpp); offline, allocates.
/// Filters a recording (frames q_T[k] at times t_s[k]) and smooths it.
/// `filtered`, when given, receives the filter's estimates.
template <typename M = ConstantCurvature, int N>
std::vector<FilterEstimate> filter_and_smooth(const RigModel& rig, const std::vector<Eigen::Matrix<double, N, 1>>& q_T,
                                              const std::vector<double>& t_s,
                                              const FilterOptions& options = FilterOptions(),
                                              std::vector<FilterEstimate>* filtered = nullptr) {
  if (q_T.size() != t_s.size()) throw std::invalid_argument("filter_and_smooth: frames and times differ in number");
  ShapeFilter<M, N> filter(rig, options);
  std::vector<typename ShapeFilter<M, N>::Record> records;
  records.reserve(q_T.size());
  if (filtered != nullptr) {
    filtered->clear();
    filtered->reserve(q_T.size());
  }
  for (std::size_t k = 0; k < q_T.size(); ++k) {
    const FilterEstimate e = filter.update(q_T[k], t_s[k]);
    records.push_back(filter.last_record());
    if (filtered != nullptr) filtered->push_back(e);
  }
  return rts_smooth(filter.model(), records);
}

// ---------------------------------------------------------------------------
// Implementation

template <typename M, int N>
ShapeFilter<M, N>::ShapeFilter(const RigModel& rig, const FilterOptions& options)
    : estimator_(rig), options_(options), num_channels_(rig.num_channels()), screen_(rig, "ShapeFilter") {
  const int n = num_channels_;
  if (N != Eigen::Dynamic && N != n) {
    throw std::invalid_argument("ShapeFilter<" + std::to_string(N) + ">: the rig has " + std::to_string(n) +
                                " channels");
  }
  const FilterOptions& o = options_;
  std::string why;
  if (!o.IsValid(&why)) throw std::invalid_argument(why);
  const Eigen::VectorXd sigma = o.sigma_T.size() == 0 ? rig.channel_sigma_T() : o.sigma_T;
  if (sigma.size() != n || !(sigma.array() > 0.0).all() || !sigma.allFinite()) {
    throw std::invalid_argument("filter sigma_T: need " + std::to_string(n) + " positive entries");
  }
  sigma_T_ = (sigma.array().square() + o.model_sigma_T * o.model_sigma_T).sqrt().matrix();
  gate_.resize(static_cast<std::size_t>(n) + 1);
  for (int k = 0; k <= n; ++k) {
    gate_[k] = o.gate_innovations ? detail::chi_square_quantile_upper(k, o.gate_tail_probability)
                                  : std::numeric_limits<double>::infinity();
  }
  agreement_gate_ = detail::chi_square_quantile_upper(kDim, o.gate_tail_probability);
  z_T_.resize(n);
  screened_.resize(n);
  weight_.resize(n);
  q_model_T_.resize(n);
  q_cold_T_.resize(n);
  J_q_x_.resize(n, kDim);
  noise_scale_ = noise_ratio_mean_ = o.adapt_noise_scale ? o.min_noise_scale : 1.0;
  if (o.adaptive) {
    num_modes_ = 3;
    modes_[0].hold = true;
    modes_[0].psd = o.hold_psd;
    modes_[0].sojourn_s = o.mean_hold_s;
    modes_[1].psd = o.slow_accel_psd;
    modes_[1].sojourn_s = o.mean_slow_s;
    modes_[2].psd = o.fast_accel_psd;
    modes_[2].sojourn_s = o.mean_fast_s;
  } else {
    num_modes_ = 1;
    modes_[0].psd = o.accel_psd;
  }
}

template <typename M, int N>
int ShapeFilter<M, N>::prepare(const Channels& q_meas_T, std::uint64_t exclude_mask, FilterEstimate& out) {
  ShapeEstimate& s = out.shape;
  ChannelDrops drops;
  const int used = screen_.screen(q_meas_T, exclude_mask, z_T_, screened_, drops);
  s.dropped_not_finite = drops.not_finite;
  s.dropped_saturated = drops.saturated;
  out.excluded = drops.excluded;
  for (int i = 0; i < num_channels_; ++i) {
    const bool ok = screened_[i] != 0.0;
    weight_[i] = ok ? 1.0 / (noise_scale_ * sigma_T_[i] * sigma_T_[i]) : 0.0;
    // The cold start sees the same channels (NaN for a left-out one).
    q_cold_T_[i] = ok ? q_meas_T[i] : std::numeric_limits<double>::quiet_NaN();
  }
  s.channels_used = used;
  return used;
}

template <typename M, int N>
void ShapeFilter<M, N>::linearise(const Params& x, ParamsCov& A, Params& b, double& rr) {
  model().evaluate(x, q_model_T_, &J_q_x_);
  A.setZero();
  b.setZero();
  rr = 0.0;
  for (int i = 0; i < num_channels_; ++i) {  // rank-1 sums: no temporaries
    const double w = weight_[i];
    if (w == 0.0) continue;
    const double r = z_T_[i] - q_model_T_[i];
    const Params Ji = J_q_x_.row(i).transpose();
    A.noalias() += w * Ji * Ji.transpose();
    b += (w * r) * Ji;
    rr += w * r * r;
  }
}

template <typename M, int N>
void ShapeFilter<M, N>::predict_mode(const Mode& m, double dt, const State& x0, const StateCov& P0, State& x, StateCov& P,
                                  StateCov& F) const {
  if constexpr (detail::has_param_motion<M>::value) {
    // Per parameter: kShape follows the mode (as below); kSlowWalk (a base,
    // an insertion) is a random walk of slow_walk_psd in every mode, its
    // rate held at zero.
    const double rate_var = options_.hold_rate_sigma_rad_s * options_.hold_rate_sigma_rad_s;
    StateCov Q;
    if (m.hold) {
      F.setZero();
      F.template topLeftCorner<kDim, kDim>().setIdentity();
      Q.setZero();
      Q.template topLeftCorner<kDim, kDim>() = ParamsCov::Identity() * (m.psd * dt);
      Q.template bottomRightCorner<kDim, kDim>() = ParamsCov::Identity() * rate_var;
    } else {
      F = detail::transition<kDim>(dt);
      Q = detail::white_acceleration_noise<kDim>(m.psd, dt);
    }
    for (int i = 0; i < kDim; ++i) {
      if (shape_model().motion(i) != ParamMotion::kSlowWalk) continue;
      F(i, kDim + i) = 0.0;
      F(kDim + i, kDim + i) = 0.0;
      Q.row(i).setZero();
      Q.col(i).setZero();
      Q.row(kDim + i).setZero();
      Q.col(kDim + i).setZero();
      Q(i, i) = options_.slow_walk_psd * dt;
      Q(kDim + i, kDim + i) = rate_var;
    }
    x = F * x0;
    P = F * P0 * F.transpose() + Q;
  } else if (m.hold) {
    // x_k = x_{k-1} + w (random walk), x_rate_k ~ N(0, s^2).
    F.setZero();
    F.template topLeftCorner<kDim, kDim>().setIdentity();
    x = F * x0;
    P.setZero();
    P.template topLeftCorner<kDim, kDim>() =
        P0.template topLeftCorner<kDim, kDim>() + ParamsCov::Identity() * (m.psd * dt);
    P.template bottomRightCorner<kDim, kDim>() =
        ParamsCov::Identity() * (options_.hold_rate_sigma_rad_s * options_.hold_rate_sigma_rad_s);
  } else {
    F = detail::transition<kDim>(dt);
    x = F * x0;
    P = F * P0 * F.transpose() + detail::white_acceleration_noise<kDim>(m.psd, dt);
  }
}

template <typename M, int N>
void ShapeFilter<M, N>::constrain(State& x, const StateCov& P) const {
  Params n;
  const double excess = shape_model().bound_excess(x.template head<kDim>(), &n);
  if (!(excess > 0.0)) return;
  // Project onto the linearised bound n^T (x - x_bound) = 0 in the P metric
  // (so the correlated rate moves with it), then onto the bound itself; a
  // rate out through it is removed (CC: the chain cannot bend further).
  State d = State::Zero();
  d.template head<kDim>() = n;
  const State Pd = P * d;
  const double dPd = d.dot(Pd);
  if (dPd > 0.0) x -= Pd * (excess / dPd);
  Params p = x.template head<kDim>();
  shape_model().project(p);
  x.template head<kDim>() = p;
  Params n2;
  shape_model().bound_excess(p, &n2);
  const double outward = n2.dot(x.template tail<kDim>());
  if (outward > 0.0) x.template tail<kDim>() -= outward * n2;
}

template <typename M, int N>
void ShapeFilter<M, N>::combine(State& x, StateCov& P) const {
  x.setZero();
  for (int j = 0; j < num_modes_; ++j) x += modes_[j].probability * modes_[j].x;
  P.setZero();
  for (int j = 0; j < num_modes_; ++j) {
    const State d = modes_[j].x - x;
    P.noalias() += modes_[j].probability * (modes_[j].P + d * d.transpose());
  }
  // A convex combination of feasible points is feasible for a convex set
  // (CC's disk); guard rounding.
  Params p = x.template head<kDim>();
  if (shape_model().project(p)) x.template head<kDim>() = p;
}

template <typename M, int N>
void ShapeFilter<M, N>::mode_probabilities(FilterEstimate& out) const {
  out.mode_probability.setZero();
  for (int j = 0; j < num_modes_; ++j) out.mode_probability[j] = modes_[j].probability;
}

template <typename M, int N>
void ShapeFilter<M, N>::fill_shape(const State& x, const StateCov& P, FilterEstimate& out) {
  fill_state<M>(model(), x, P, out);
  mode_probabilities(out);
}

// Residual report from the last linearisation (q_model_T_, A).
template <typename M, int N>
void ShapeFilter<M, N>::fill_residual(FilterEstimate& out, const ParamsCov& A) {
  ShapeEstimate& s = out.shape;
  if (s.channels_used <= 0) return;
  double ss = 0.0, sigma2 = 0.0, chi2 = 0.0;
  for (int i = 0; i < num_channels_; ++i) {
    if (weight_[i] == 0.0) continue;
    const double r = q_model_T_[i] - z_T_[i];
    ss += r * r;
    chi2 += weight_[i] * r * r;  // against the sigma in force, noise scale included
    sigma2 += noise_scale_ * sigma_T_[i] * sigma_T_[i];
  }
  s.cost = 0.5 * ss / (kDefaultGainScale_T * kDefaultGainScale_T);
  s.residual_rms_T = std::sqrt(ss / s.channels_used);
  s.noise_T = std::sqrt(sigma2 / s.channels_used);
  // Of W^(1/2) J, with the model's prior information (zero without one): a
  // parameter the field cannot see is observable through its prior.
  const ParamsCov information = A + estimator_.prior_information();
  s.chi = detail::reciprocal_condition(information);
  if (!std::isfinite(s.chi)) s.chi = 0.0;
  // The posterior residual has between used - kDim and used dof (the prior
  // takes part): held against the used-dof quantile.
  s.residual_chi2 = chi2;
  s.residual_chi2_bound = estimator_.mismatch_bound(s.channels_used);
}

template <typename M, int N>
void ShapeFilter<M, N>::update_noise_scale(double nis, int dof, double dt) {
  if (!options_.adapt_noise_scale || dof <= 0 || !std::isfinite(nis)) return;
  // NIS under the scaled noise, back to the unscaled ratio; one frame counts
  // at most as much as a frame at the gate (an outlier barely moves it).
  const double sample = noise_scale_ * std::min(nis, gate(dof)) / dof;
  ++noise_samples_;
  const double a = std::max(1.0 - std::exp(-std::max(dt, 0.0) / options_.noise_scale_window_s),
                            1.0 / static_cast<double>(noise_samples_));
  noise_ratio_mean_ += a * (sample - noise_ratio_mean_);
  noise_scale_ = std::min(options_.max_noise_scale, std::max(options_.min_noise_scale, noise_ratio_mean_));
}

// This frame alone as a state: x from the per-frame solve, its
// covariance this frame's information there with the filter's per-channel
// weights (A) and the model's prior information (as the solve had it), the
// rate 0 +- initial_rate_sigma_rad_s.
template <typename M, int N>
void ShapeFilter<M, N>::frame_state(const ShapeEstimate& frame, State& x, StateCov& P, ParamsCov& A) {
  const Params x_frame = frame.params;
  Params b;
  double rr = 0.0;
  linearise(x_frame, A, b, rr);
  const ParamsCov information = A + estimator_.prior_information();
  ParamsCov P_x = information.inverse();
  if (!P_x.allFinite() || detail::reciprocal_condition(information) < 1e-9) {
    P_x = ParamsCov::Identity() * 0.25;  // unobservable here: a wide prior
  }
  x.setZero();
  x.template head<kDim>() = x_frame;
  P.setZero();
  P.template topLeftCorner<kDim, kDim>() = P_x;
  P.template bottomRightCorner<kDim, kDim>() =
      ParamsCov::Identity() * options_.initial_rate_sigma_rad_s * options_.initial_rate_sigma_rad_s;
}

// The per-frame solve's report (status, ambiguity, iterations) as this
// step's, with the filter's own view of the channels.
template <typename M, int N>
void ShapeFilter<M, N>::adopt_report(const ShapeEstimate& frame, FilterEstimate& out) const {
  const std::uint64_t not_finite = out.shape.dropped_not_finite, saturated = out.shape.dropped_saturated;
  const int used = out.shape.channels_used;
  out.shape = frame;
  out.shape.dropped_not_finite = not_finite;
  out.shape.dropped_saturated = saturated;
  out.shape.channels_used = used;
}

template <typename M, int N>
void ShapeFilter<M, N>::restart_modes(const State& x, const StateCov& P) {
  for (int j = 0; j < num_modes_; ++j) {
    modes_[j].x = x;
    modes_[j].P = P;
    modes_[j].probability = 1.0 / num_modes_;
  }
}

// A step that does not link to the previous one (the smoother starts a new
// segment here).
template <typename M, int N>
void ShapeFilter<M, N>::record_restart(const State& x, const StateCov& P, const FilterEstimate& out) {
  record_.t_s = out.t_s;
  record_.dt_s = out.dt_s;
  record_.x = record_.x_pred = x;
  record_.P = record_.P_pred = P;
  record_.cross.setZero();
  record_.valid = true;
  record_.restart = true;
  record_.status = out.status;
}

template <typename M, int N>
bool ShapeFilter<M, N>::reinitialise(FilterReinitCause cause, FilterEstimate& out) {
  const ShapeEstimate cold = estimator_.estimate(q_cold_T_);
  if (!gives_shape(cold.status)) return false;
  State x;
  StateCov P;
  ParamsCov A;
  frame_state(cold, x, P, A);
  restart_modes(x, P);
  const bool first = cause == FilterReinitCause::kFirstFrame;
  initialised_ = true;
  clock_stalled_ = false;
  consecutive_rejections_ = 0;
  nis_ratio_mean_ = 1.0;
  time_since_init_s_ = 0.0;
  time_since_check_s_ = 0.0;
  ++reinitialisations_;
  // Keep the cold start's report, with the filter's covariance and residual.
  adopt_report(cold, out);
  out.shape.cold_start = true;
  out.shape.lost_track_recovered = !first;
  out.status = first ? FilterStatus::kInitialised : FilterStatus::kReinitialised;
  out.reinit_cause = cause;
  out.reinitialised = true;
  fill_shape(x, P, out);
  fill_residual(out, A);
  record_restart(x, P, out);
  return true;
}

// The clock stood still: this frame's own estimate instead of a filter step,
// and a re-initialisation (kTimeFault) on the first frame it advances on,
// as after reset(). The per-frame solve is a cold start on the first frozen
// frame, then warm-started along them.
template <typename M, int N>
void ShapeFilter<M, N>::time_fault(FilterEstimate& out) {
  ++time_faults_;
  if (initialised_) pending_cause_ = FilterReinitCause::kTimeFault;
  initialised_ = false;
  const ShapeEstimate frame = clock_stalled_ ? estimator_.track(q_cold_T_) : estimator_.estimate(q_cold_T_);
  clock_stalled_ = true;
  out.status = FilterStatus::kTimeFault;
  adopt_report(frame, out);
  if (!gives_shape(frame.status)) {  // nothing to report but the solve's status
    out.params_rate.setZero(kDim);
    out.state_cov.setZero(kStateDim, kStateDim);
    record_ = Record();
    record_.t_s = out.t_s;
    record_.dt_s = out.dt_s;
    record_.restart = true;
    record_.status = out.status;
    return;
  }
  State x;
  StateCov P;
  ParamsCov A;
  frame_state(frame, x, P, A);
  restart_modes(x, P);  // no mode is known: fill_shape reports them equally likely
  fill_shape(x, P, out);
  fill_residual(out, A);
  record_restart(x, P, out);
}

template <typename M, int N>
FilterEstimate ShapeFilter<M, N>::update(const Channels& q_meas_T, double t_s, std::uint64_t exclude_mask) {
  if (q_meas_T.size() != num_channels_) {  // one compare; only the error path allocates
    throw std::invalid_argument("ShapeFilter: got " + std::to_string(q_meas_T.size()) + " channels, the rig has " +
                                std::to_string(num_channels_));
  }
  FilterEstimate out;
  ++frames_;
  out.t_s = t_s;
  const int used = prepare(q_meas_T, exclude_mask, out);
  // Chain absent (a field weaker than any shape makes): no update, no start.
  const bool absent = used >= kMinChannelsUsed && estimator_.no_signal(z_T_, weight_);
  out.nis_dof = used;
  out.gate = gate(used);
  auto finish = [&]() -> FilterEstimate& {
    out.frames = frames_;
    out.gated_frames = gated_frames_;
    out.reinitialisations = reinitialisations_;
    out.time_faults = time_faults_;
    out.nis_ratio_mean = nis_ratio_mean_;
    out.noise_scale = noise_scale_;
    return out;
  };
  double dt = t_s - t_prev_s_;
  if (clock_stood_still(dt)) {
    out.dt_s = dt;
    t_prev_s_ = t_s;
    time_fault(out);
    return finish();
  }
  const bool gap = initialised_ && !(dt >= 0.0 && dt <= options_.max_gap_s);
  if (!initialised_ || gap) {
    out.dt_s = initialised_ ? dt : 0.0;
    const FilterReinitCause cause = gap ? FilterReinitCause::kTimeGap : pending_cause_;
    if (used >= kMinChannelsUsed && !absent && reinitialise(cause, out)) {
      t_prev_s_ = t_s;
      return finish();
    }
    if (!initialised_) {
      out.status = FilterStatus::kNotInitialised;
      out.shape.status = absent ? EstimateStatus::kNoSignal : EstimateStatus::kInvalidInput;
      record_ = Record();
      record_.t_s = t_s;
      record_.restart = true;
      return finish();
    }
    // A gap with too few channels to start again: predict over it.
    dt = std::max(0.0, std::min(dt, options_.max_gap_s));
  }
  out.dt_s = dt;
  t_prev_s_ = t_s;
  time_since_init_s_ += dt;

  // IMM mixing (c_j: predicted mode probabilities, mu_i|j: mixing weights),
  // then each model's prediction; with it the moment-matched prediction and
  // its cross-covariance with the last posterior, for the smoother.
  double c[kMaxModes] = {1.0, 0.0, 0.0};
  State x_pred[kMaxModes];
  StateCov P_pred[kMaxModes];
  State x_prev;
  StateCov P_prev;
  combine(x_prev, P_prev);
  {
    double pi_[kMaxModes][kMaxModes];
    for (int i = 0; i < num_modes_; ++i) {
      const double leave = num_modes_ > 1 ? 1.0 - std::exp(-dt / modes_[i].sojourn_s) : 0.0;
      for (int j = 0; j < num_modes_; ++j) pi_[i][j] = i == j ? 1.0 - leave : leave / (num_modes_ - 1);
    }
    for (int j = 0; j < num_modes_; ++j) {
      c[j] = 0.0;
      for (int i = 0; i < num_modes_; ++i) c[j] += pi_[i][j] * modes_[i].probability;
    }
    record_.x_pred.setZero();
    record_.P_pred.setZero();
    record_.cross.setZero();
    State x0[kMaxModes];
    StateCov P0[kMaxModes], F[kMaxModes];
    for (int j = 0; j < num_modes_; ++j) {
      x0[j].setZero();
      double mu[kMaxModes];
      for (int i = 0; i < num_modes_; ++i) {
        mu[i] = c[j] > 0.0 ? pi_[i][j] * modes_[i].probability / c[j] : 1.0 / num_modes_;
        x0[j] += mu[i] * modes_[i].x;
      }
      P0[j].setZero();
      for (int i = 0; i < num_modes_; ++i) {
        const State d = modes_[i].x - x0[j];
        P0[j].noalias() += mu[i] * (modes_[i].P + d * d.transpose());
      }
      predict_mode(modes_[j], dt, x0[j], P0[j], x_pred[j], P_pred[j], F[j]);
      record_.x_pred += c[j] * x_pred[j];
    }
    for (int j = 0; j < num_modes_; ++j) {
      const State d = x_pred[j] - record_.x_pred;
      record_.P_pred.noalias() += c[j] * (P_pred[j] + d * d.transpose());
      record_.cross.noalias() += c[j] * (P0[j] * F[j].transpose() + (x0[j] - x_prev) * d.transpose());
    }
  }
  record_.t_s = t_s;
  record_.dt_s = dt;
  record_.valid = true;
  record_.restart = false;

  State x;
  StateCov P;
  auto coast = [&](FilterStatus status) {
    for (int j = 0; j < num_modes_; ++j) {
      modes_[j].x = x_pred[j];
      modes_[j].P = P_pred[j];
      modes_[j].probability = c[j];
    }
    combine(x, P);
    out.status = status;
    out.shape.status = EstimateStatus::kInvalidInput;
    fill_shape(x, P, out);
    record_.x = x;
    record_.P = P;
    record_.status = status;
  };

  if (used < kMinChannelsUsed || absent) {
    coast(FilterStatus::kPredicted);
    if (absent) out.shape.status = EstimateStatus::kNoSignal;
    return finish();
  }

  // Iterated update. Every linearisation is at one point shared by the
  // modes (first the combined prediction, then the combined estimate):
  // their priors lie within a fraction of a noise width of each other, far
  // inside the model's linear range. For mode j with prior (s_j, P_j),
  // Y_j = P_j^-1, and the model linearised at x_l,
  //   nu_j = z - q(x_l) - J (x_j - x_l),  beta_j = J^T W nu_j,
  //   Info_j = Y_j + [J^T W J, 0; 0, 0],  s_j+ = s_j + Info_j^-1 [beta_j; 0],
  //   P_j+ = Info_j^-1,  NIS_j = nu_j^T W nu_j - beta_j^T (Info_j^-1 [beta_j; 0])_x
  // (the Woodbury form of nu^T S^-1 nu), log det S_j - log det R =
  // log det Info_j + log det P_j (determinant lemma): 2 kDim algebra only.
  StateCov Y[kMaxModes];
  double log_det_P[kMaxModes];
  bool prior_ok = true;
  for (int j = 0; j < num_modes_; ++j) {
    const Eigen::LLT<StateCov> llt(P_pred[j]);
    prior_ok = prior_ok && llt.info() == Eigen::Success;
    Y[j] = llt.solve(StateCov::Identity());
    log_det_P[j] = 0.0;
    for (int k = 0; k < kStateDim; ++k) log_det_P[j] += 2.0 * std::log(llt.matrixL()(k, k));
  }
  Params x_lin = record_.x_pred.template head<kDim>();
  double nis[kMaxModes], log_det_ratio[kMaxModes];
  State x_post[kMaxModes];
  StateCov P_post[kMaxModes];
  ParamsCov A;
  Params b;
  double rr = 0.0;
  bool converged = false, finite = prior_ok;
  int iterations = 0;
  double post_prob[kMaxModes];
  for (int j = 0; j < num_modes_; ++j) post_prob[j] = c[j];
  while (finite && iterations < options_.max_iterations) {
    linearise(x_lin, A, b, rr);
    ++iterations;
    Params x_new = Params::Zero();
    for (int j = 0; j < num_modes_ && finite; ++j) {
      const Params delta = shape_model().minus(x_pred[j].template head<kDim>(), x_lin);
      const Params beta = b - A * delta;
      StateCov info = Y[j];
      info.template topLeftCorner<kDim, kDim>() += A;
      const Eigen::LLT<StateCov> llt(info);
      if (llt.info() != Eigen::Success) {
        finite = false;
        break;
      }
      State rhs = State::Zero();
      rhs.template head<kDim>() = beta;
      const State step = llt.solve(rhs);
      x_post[j] = x_pred[j] + step;
      P_post[j] = llt.solve(StateCov::Identity());
      if (iterations == 1) {
        const double nu_w_nu = rr - 2.0 * b.dot(delta) + delta.dot(A * delta);
        nis[j] = nu_w_nu - beta.dot(step.template head<kDim>());
        double log_det_info = 0.0;
        for (int k = 0; k < kStateDim; ++k) log_det_info += 2.0 * std::log(llt.matrixL()(k, k));
        log_det_ratio[j] = log_det_info + log_det_P[j];
      }
      finite = finite && x_post[j].allFinite() && std::isfinite(nis[j]);
    }
    if (!finite) break;
    if (iterations == 1) {
      // Gate on the innovation at the prior (the smaller NIS over the modes).
      double nis_min = std::numeric_limits<double>::infinity();
      for (int j = 0; j < num_modes_; ++j) nis_min = std::min(nis_min, nis[j]);
      out.nis = nis_min;
      if (!(nis_min <= out.gate)) break;
      // Mode probabilities from the likelihoods at the prior.
      if (num_modes_ > 1) {
        double log_l[kMaxModes], best = -std::numeric_limits<double>::infinity();
        for (int j = 0; j < num_modes_; ++j) {
          log_l[j] = std::log(std::max(c[j], 1e-300)) - 0.5 * (nis[j] + log_det_ratio[j]);
          best = std::max(best, log_l[j]);
        }
        double total = 0.0;
        for (int j = 0; j < num_modes_; ++j) total += std::exp(log_l[j] - best);
        for (int j = 0; j < num_modes_; ++j) {
          // A floor keeps every model alive to be switched back to.
          post_prob[j] = std::max(1e-9, std::exp(log_l[j] - best) / total);
        }
      } else {
        post_prob[0] = 1.0;
      }
    }
    for (int j = 0; j < num_modes_; ++j) x_new += post_prob[j] * x_post[j].template head<kDim>();
    const double moved = shape_model().minus(x_new, x_lin).norm();
    x_lin = x_new;
    if (moved < options_.step_tolerance_rad) {
      converged = true;
      break;
    }
  }
  out.shape.iterations = iterations;
  if (!finite || !(out.nis <= out.gate)) {
    if (!finite) out.nis = std::numeric_limits<double>::infinity();
    update_noise_scale(out.nis, used, dt);
    ++gated_frames_;
    ++consecutive_rejections_;
    out.gated = true;
    if (consecutive_rejections_ >= options_.divergence_rejections &&
        reinitialise(FilterReinitCause::kConsecutiveRejections, out)) {
      out.gated = true;
      return finish();
    }
    coast(FilterStatus::kGated);
    fill_residual(out, A);
    check_consistency(dt, used, x, P, out);
    return finish();
  }
  consecutive_rejections_ = 0;
  for (int j = 0; j < num_modes_; ++j) {
    constrain(x_post[j], P_post[j]);
    modes_[j].x = x_post[j];
    modes_[j].P = 0.5 * (P_post[j] + P_post[j].transpose());
    modes_[j].probability = post_prob[j];
  }
  combine(x, P);
  out.status = FilterStatus::kUpdated;
  fill_shape(x, P, out);
  fill_residual(out, A);  // at the last linearisation point (within step_tolerance_rad)
  out.shape.status = converged ? EstimateStatus::kConverged : EstimateStatus::kIterationLimit;
  if (!out.shape.covariance_known || !(out.shape.chi > 1e-12)) {
    out.shape.status = EstimateStatus::kUnobservable;
  } else if (!(out.shape.residual_chi2 <= out.shape.residual_chi2_bound)) {
    out.shape.status = EstimateStatus::kModelMismatch;
  }
  record_.x = x;
  record_.P = P;
  record_.status = out.status;

  update_noise_scale(out.nis, used, dt);
  check_consistency(dt, used, x, P, out);
  return finish();
}

template <typename M, int N>
bool ShapeFilter<M, N>::check_consistency(double dt, int used, const State& x, const StateCov& P, FilterEstimate& out) {
  // Running mean of NIS / dof over nis_window_s, gated frames included at
  // the gate. Persistently far out (a wrong basin whose misfit stays under
  // the gate, or data the noise scale has not caught up with): at most once
  // a window, ask the cold start; re-initialise only if it disagrees.
  const double a = std::exp(-dt / options_.nis_window_s);
  const double sample = std::min(out.nis, gate(used)) / std::max(1, used);
  nis_ratio_mean_ = a * nis_ratio_mean_ + (1.0 - a) * sample;
  time_since_check_s_ += dt;
  if (!(nis_ratio_mean_ > options_.divergence_nis_ratio) || time_since_init_s_ <= options_.nis_window_s ||
      time_since_check_s_ < options_.nis_window_s) {
    return false;
  }
  time_since_check_s_ = 0.0;
  const ShapeEstimate cold = estimator_.estimate(q_cold_T_);
  if (!gives_shape(cold.status)) return false;
  const Params d = shape_model().minus(Params(cold.params), x.template head<kDim>());
  const Eigen::LDLT<ParamsCov> S(P.template topLeftCorner<kDim, kDim>() + ParamsCov(cold.params_cov));
  if (!(d.dot(S.solve(d)) > agreement_gate_)) return false;
  const bool gated = out.gated;
  const bool ok = reinitialise(FilterReinitCause::kNisHigh, out);
  out.gated = gated;
  return ok;
}

// Compiled once in the ballchain::model library (estimator_instances.cpp);
// define BALLCHAIN_HEADER_ONLY to instantiate them in your own code instead.
#ifndef BALLCHAIN_HEADER_ONLY
extern template class ShapeFilter<ConstantCurvature, Eigen::Dynamic>;
extern template class ShapeFilter<ConstantCurvature, 12>;
#endif

/// The paper's filter: one constant-curvature section (state gamma, gamma_rate).
template <int kNumChannels = Eigen::Dynamic>
using CcShapeFilter = ShapeFilter<ConstantCurvature, kNumChannels>;

}  // namespace ballchain
