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

#include "ballchain/field_model.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/rig_model.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_model.hpp"
#include "ballchain/statistics.hpp"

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
    std::string why;
    auto require = [&why](bool ok, const char* key, const char* rule, double value) {
      if (!why.empty() || ok) return;
      std::ostringstream s;
      s << "filter." << key << ": must be " << rule << ", got " << value;
      why = s.str();
    };
    auto positive = [&require](const char* key, double value) { require(value > 0.0, key, "positive", value); };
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
    if (error != nullptr) *error = why;
    return why.empty();
  }
};

enum class FilterStatus : std::int8_t {
  /// The frame updated the filter.
  kUpdated = 0,
  /// The frame failed the innovation gate: rejected, counted; the estimate
  /// is the prediction.
  kGated = 1,
  /// Fewer than kMinUsableChannels usable channels: the estimate is the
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
  static constexpr int kMinUsableChannels = kDim + 1;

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
  // A solve that gives a shape (a re-initialisation starts from it, a time
  // fault reports it).
  static bool has_solution(const ShapeEstimate& e) {
    return e.status != EstimateStatus::kInvalidInput && e.status != EstimateStatus::kSolverFailure &&
           e.status != EstimateStatus::kNoSignal;
  }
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
  Channels offset_T_, range_T_, sigma_T_;
  std::vector<double> gate_;  // gate_[dof], sized at construction

  // Per-call scratch.
  Channels z_T_, weight_, q_model_T_, q_cold_T_;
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

// ---------------------------------------------------------------------------
// Offline smoothing (allocates)

/// Rauch-Tung-Striebel smoother over a run's records (in time order): each
/// smoothed estimate uses every frame of its segment (a segment ends at a
/// re-initialisation). Returns one FilterEstimate per record: state, shape
/// (tip, balls, covariances recomputed from the smoothed state with
/// `model`), status of the record's step; records without an estimate
/// (before the first, or a time fault with no solve) come back with
/// shape.status kInvalidInput. With the IMM, the step between
/// records is the moment-matched Gaussian of the mixture (exact mean and
/// covariance of the prediction and its cross-covariance; the smoother
/// then treats it as Gaussian).
template <typename M>
std::vector<FilterEstimate> rts_smooth(const FieldModel<M>& model,
                                       const std::vector<FilterStepRecordOf<2 * M::kDim>>& records);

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

template <typename M, int N>
ShapeFilter<M, N>::ShapeFilter(const RigModel& rig, const FilterOptions& options)
    : estimator_(rig), options_(options), num_channels_(rig.num_channels()) {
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
  offset_T_.resize(n);
  range_T_.resize(n);
  for (int j = 0; j < rig.num_sensors(); ++j) {
    offset_T_.template segment<3>(3 * j) = rig.sensors[j].offset_T;
    range_T_.template segment<3>(3 * j).setConstant(rig.sensors[j].range_T);
  }
  gate_.resize(static_cast<std::size_t>(n) + 1);
  for (int k = 0; k <= n; ++k) {
    gate_[k] = o.gate_innovations ? detail::chi_square_quantile_upper(k, o.gate_tail_probability)
                                  : std::numeric_limits<double>::infinity();
  }
  agreement_gate_ = detail::chi_square_quantile_upper(kDim, o.gate_tail_probability);
  z_T_.resize(n);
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
  s.dropped_not_finite = s.dropped_saturated = 0;
  out.excluded = 0;
  int used = 0;
  for (int i = 0; i < num_channels_; ++i) {
    const double raw = q_meas_T[i];
    const std::uint64_t bit = i < 64 ? (std::uint64_t{1} << i) : 0;
    bool ok = true;
    if (!std::isfinite(raw)) {
      s.dropped_not_finite |= bit;
      ok = false;
    } else if (std::abs(raw) >= range_T_[i]) {
      s.dropped_saturated |= bit;
      ok = false;
    } else if ((exclude_mask & bit) != 0) {
      out.excluded |= bit;
      ok = false;
    }
    weight_[i] = ok ? 1.0 / (noise_scale_ * sigma_T_[i] * sigma_T_[i]) : 0.0;
    z_T_[i] = ok ? raw - offset_T_[i] : 0.0;
    // The cold start sees the same channels (NaN for a left-out one).
    q_cold_T_[i] = ok ? raw : std::numeric_limits<double>::quiet_NaN();
    used += ok ? 1 : 0;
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
  if (m.hold) {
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
  s.chi = detail::reciprocal_condition(A);  // of W^(1/2) J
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
// weights (A), the rate 0 +- initial_rate_sigma_rad_s.
template <typename M, int N>
void ShapeFilter<M, N>::frame_state(const ShapeEstimate& frame, State& x, StateCov& P, ParamsCov& A) {
  const Params x_frame = frame.params;
  Params b;
  double rr = 0.0;
  linearise(x_frame, A, b, rr);
  ParamsCov P_x = A.inverse();
  if (!P_x.allFinite() || detail::reciprocal_condition(A) < 1e-9) {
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
  if (!has_solution(cold)) return false;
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
  if (!has_solution(frame)) {  // nothing to report but the solve's status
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
  const bool absent = used >= kMinUsableChannels && estimator_.no_signal(z_T_, weight_);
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
    if (used >= kMinUsableChannels && !absent && reinitialise(cause, out)) {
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

  if (used < kMinUsableChannels || absent) {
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
  if (!has_solution(cold)) return false;
  const Params d = shape_model().minus(Params(cold.params), x.template head<kDim>());
  const Eigen::LDLT<ParamsCov> S(P.template topLeftCorner<kDim, kDim>() + ParamsCov(cold.params_cov));
  if (!(d.dot(S.solve(d)) > agreement_gate_)) return false;
  const bool gated = out.gated;
  const bool ok = reinitialise(FilterReinitCause::kNisHigh, out);
  out.gated = gated;
  return ok;
}

// ---------------------------------------------------------------------------

template <typename M>
std::vector<FilterEstimate> rts_smooth(const FieldModel<M>& model,
                                       const std::vector<FilterStepRecordOf<2 * M::kDim>>& records) {
  using Record = FilterStepRecordOf<2 * M::kDim>;
  using State = typename Record::State;
  using StateCov = typename Record::StateCov;
  const std::size_t K = records.size();
  std::vector<State> xs(K);
  std::vector<StateCov> Ps(K);
  for (std::size_t k = K; k-- > 0;) {
    const Record& r = records[k];
    xs[k] = r.x;
    Ps[k] = r.P;
    if (!r.valid || k + 1 == K) continue;
    const Record& next = records[k + 1];
    if (!next.valid || next.restart) continue;
    // G = Cov(x_k, x_k+1 | Z_k) P_pred^-1 (P_pred symmetric: G^T = P_pred^-1 cross^T).
    const Eigen::LDLT<StateCov> ldlt(next.P_pred);
    const StateCov G = ldlt.solve(next.cross.transpose()).transpose();
    if (!G.allFinite()) continue;
    xs[k] = r.x + G * (xs[k + 1] - next.x_pred);
    Ps[k] = r.P + G * (Ps[k + 1] - next.P_pred) * G.transpose();
    Ps[k] = 0.5 * (Ps[k] + Ps[k].transpose());
  }
  std::vector<FilterEstimate> out(K);
  for (std::size_t k = 0; k < K; ++k) {
    FilterEstimate& e = out[k];
    e.t_s = records[k].t_s;
    e.dt_s = records[k].dt_s;
    e.status = records[k].status;  // kNotInitialised, or kTimeFault, when not valid
    e.reinitialised = records[k].valid && (e.status == FilterStatus::kInitialised ||
                                           e.status == FilterStatus::kReinitialised);
    if (!records[k].valid) {
      e.shape.status = EstimateStatus::kInvalidInput;
      continue;
    }
    State x = xs[k];
    typename M::Params p = x.template head<M::kDim>();
    model.shape_model().project(p);
    x.template head<M::kDim>() = p;
    e.shape.status = EstimateStatus::kConverged;
    fill_state<M>(model, x, Ps[k], e);
  }
  return out;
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
