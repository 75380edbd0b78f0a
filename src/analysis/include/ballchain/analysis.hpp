// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The paper's analyses, run on the model and on simulated rigs
// (simulated_rig.hpp).
//
// - observability_grid: chi = sigma_min / sigma_max of J = dq/dgamma over a
//   (phi, psi) grid (docs/design.md section 2, the paper's Fig. 3).
// - sensitivity_analysis: the paper's Monte Carlo: Gaussian noise of
//   sigma = noise_pct / 3 % of the field on every channel, cold-start
//   estimates, max and mean tip error in % of the chain length.
// - run_experiment: the paper's experiment (its grid of fixtures) on such a
//   rig, with the paper's method (tare + region gains + Algorithm 1, N = 2)
//   and ballchain's (tare + model identification) side by side, per plane,
//   per frame (ShapeEstimator::track), filtered (ShapeFilter) and smoothed
//   (filter_and_smooth) over a run that visits the fixtures at the setup's
//   frame rate; and one error source at a time to find the dominant one.
// - predict_settings: for every (OSR, DIG_FILT) the MLX90393 allows, the
//   frame rate and the tip error a short simulated run of a given motion
//   gives per frame and filtered; recommends the lowest filtered error.
//
// Offline analysis code: allocates freely, not for the real-time path.
// Layer: above model, setup, simulation and calibration (docs/architecture.md).

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "ballchain/channel_noise.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/option_rules.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/simulated_rig.hpp"
#include "ballchain/statistics.hpp"

namespace ballchain {

// ---------------------------------------------------------------------------
// Observability

// The analyses work in a named 2-D slice of the shape model's parameters
// (shape_model.hpp: ShapeSlice): constant curvature's (phi, psi), so their
// tables and figures are the paper's. A setup of another shape model is
// refused (std::invalid_argument, one line naming the slice and the model).

struct ObservabilityPoint {
  double phi_deg = 0.0;
  double psi_deg = 0.0;
  /// 100 sigma_min / sigma_max of J_q_x (uniform channel weights).
  double chi_pct = 0.0;
};

/// chi of J_q_x = dq/dx at x (all of the model's parameters; CC: gamma),
/// in [0, 1].
template <typename M>
double observability_chi(const FieldModel<M>& model, const typename M::Params& x) {
  Eigen::Matrix<double, Eigen::Dynamic, M::kDim> J;
  model.field_T(x, &J);
  return detail::reciprocal_condition(J.transpose() * J);
}

/// phi over [-180, 180] and psi over [0, 180] deg, both ends included (the
/// last step is shortened when the step does not divide the range). Rows in
/// psi-major order. Throws std::invalid_argument for a step <= 0 (or NaN)
/// and for a grid of more than kMaxObservabilityGridPoints (checked first).
inline constexpr double kMaxObservabilityGridPoints = 1e6;
std::vector<ObservabilityPoint> observability_grid(const Setup& setup, double phi_step_deg, double psi_step_deg);

// ---------------------------------------------------------------------------
// Sensitivity (the paper's Monte Carlo)

/// What "x % noise" is a percentage of. The paper adds noise of standard
/// deviation 5/3 % ("5 % noise" as three sigma) "of the measurement".
enum class NoiseReference {
  /// sigma_i = noise_pct / 300 * |q_i|, each channel its own magnitude.
  kChannel,
  /// sigma = noise_pct / 300 * |q| (the Euclidean norm of all 3m channels),
  /// the same on every channel: docs/design.md's literal reading.
  kFieldNorm,
};

struct SensitivityOptions {
  std::vector<double> noise_pct{0.0, 5.0, 10.0};
  int samples = 100;
  std::uint64_t seed = 1;
  /// The paper's grid: phi = j 90 deg, j = 0..2; psi = k 30 deg, k = -6..6
  /// (a negative psi bends in the opposite half-plane, phi + 180 deg).
  std::vector<double> phi_deg{0.0, 90.0, 180.0};
  std::vector<double> psi_deg{-180, -150, -120, -90, -60, -30, 0, 30, 60, 90, 120, 150, 180};
  NoiseReference reference = NoiseReference::kFieldNorm;
  /// Called after each configuration (done, total); may be empty.
  std::function<void(int, int)> progress;

  /// sensitivity_options_error(*this) is empty; otherwise false and *error is it.
  bool IsValid(std::string* error = nullptr) const;
};

struct SensitivityRow {
  double phi_deg = 0.0, psi_deg = 0.0, noise_pct = 0.0;
  double max_tip_error_pct = 0.0, mean_tip_error_pct = 0.0;
};

/// Noise levels sensitivity_analysis takes: [0, kMaxSensitivityNoisePct] %.
inline constexpr double kMaxSensitivityNoisePct = 1000.0;

/// The rule for SensitivityOptions, the one ballchain_analyze and the Python
/// package apply: every noise_pct in [0, kMaxSensitivityNoisePct], samples
/// >= 1, every phi_deg and psi_deg finite (NaN breaks each). Empty when the
/// options keep it, else one line naming the argument and its first bad
/// value: "noise_pct: must be in [0, 1000], got -5".
std::string sensitivity_options_error(const SensitivityOptions& options);

/// One row per (phi, psi, noise) in that nesting order. Each configuration
/// draws from its own generator seeded from (seed, its index), so a row does
/// not depend on which other rows are computed. Throws std::invalid_argument
/// with sensitivity_options_error's line for options that break the rule.
std::vector<SensitivityRow> sensitivity_analysis(const Setup& setup, const SensitivityOptions& options);

// ---------------------------------------------------------------------------
// Tip error statistics

/// Mean and maximum tip error over a set of frames, metres.
struct TipErrorStats {
  double mean_m = 0.0, max_m = 0.0;
  int count = 0;
  void add(double error_m);
  void merge(const TipErrorStats& other);
};

/// One method's tip errors on the same frames: per frame
/// (ShapeEstimator::track on the stream), filtered (ShapeFilter::update)
/// and smoothed (filter_and_smooth, offline).
struct EstimatorErrors {
  TipErrorStats per_frame, filtered, smoothed;
  void merge(const EstimatorErrors& other);
};

// ---------------------------------------------------------------------------
// The experiment

struct ExperimentOptions {
  RigErrorModel errors;
  /// Independent rigs drawn from the error model (the paper had one).
  int rigs = 5;
  /// Calibration: independent frames per fixture (the paper took 10).
  int samples = 10;
  int tare_frames = 100;
  /// The test: one stream at the setup's frame rate (frame_period_us, 2033
  /// us at the firmware default, +-20 us jitter) that visits the fixtures
  /// (psi up on phi = 0, down on phi = 90, ...) with a minimum-jerk move
  /// between them (duration |delta gamma| / move_speed_rad_s, at least
  /// min_move_s) and holds each for hold_s. Errors at the hold frames are
  /// the fixtures' (per plane); those of the moves are reported apart.
  double hold_s = 0.2;
  double move_speed_rad_s = 1.0;
  double min_move_s = 0.2;
  std::uint64_t seed = 1;
  /// ballchain's method also identifies sensor positions and orientations
  /// (with priors; see IdentifyOptions).
  bool identify_sensor_poses = true;
  /// Also run each error source alone, to find the dominant one.
  bool per_source = true;
  /// Also keep per-shape results (estimated vs true balls) of the first rig.
  bool keep_shapes = true;
  std::function<void(const std::string&)> progress;

  /// True when every option is in range; otherwise false and *error says
  /// "experiment.KEY: must be ..., got VALUE" (OptionRules).
  bool IsValid(std::string* error = nullptr) const {
    OptionRules r("experiment");
    r.at_least("rigs", rigs, 1);
    r.at_least("samples", samples, 1);
    r.at_least("tare_frames", tare_frames, 1);
    r.positive("hold_s", hold_s);
    r.positive("move_speed_rad_s", move_speed_rad_s);
    r.positive("min_move_s", min_move_s);
    return r.ok(error);
  }
};

struct PlaneResult {
  std::string method;    // "paper" or "ballchain"
  double plane_deg = 0;  // 0 (phi 0, 180, 360) or 90 (phi 90, 270)
  EstimatorErrors errors;  // over the hold frames of the plane's fixtures, all rigs
};

struct MoveResult {
  std::string method;
  EstimatorErrors errors;  // over the frames between fixtures, all rigs
};

struct SourceResult {
  std::string source;
  std::string method;
  EstimatorErrors errors;  // hold frames, all rigs, that source alone
};

struct DominantSource {
  std::string method;     // "paper" or "ballchain"
  std::string estimator;  // "per_frame" or "filtered"
  std::string source;     // largest mean tip error alone
};

struct ShapeResult {
  std::string method;
  double phi_deg = 0, psi_deg = 0;
  EstimatorErrors errors;  // this fixture's hold frames, first rig
  /// Balls at the fixture's last hold frame: true, per-frame, filtered, smoothed.
  Eigen::Matrix3Xd true_ball_m, estimated_ball_m, filtered_ball_m, smoothed_ball_m;
};

struct ExperimentResult {
  double chain_length_m = 0;
  double frame_period_s = 0;  // of the test stream
  int frames_per_rig = 0;     // test stream length
  std::vector<PlaneResult> planes;  // paper 0, 90, ballchain 0, 90
  std::vector<MoveResult> moves;    // paper, ballchain
  std::vector<SourceResult> sources;  // empty unless per_source
  std::vector<DominantSource> dominant;  // empty unless per_source
  std::vector<ShapeResult> shapes;
};

/// Runs the experiment on a nominal setup (the paper's is Config I; any
/// setup works). Throws std::invalid_argument for options out of range.
ExperimentResult run_experiment(const Setup& nominal, const ExperimentOptions& options);

// ---------------------------------------------------------------------------
// Choosing the MLX90393 setting

enum class Motion {
  /// A held shape per run (random phi, psi in [0.3, 2.5] rad).
  kHold,
  /// psi swept back and forth sinusoidally over [0.4, 2.2] rad at a random
  /// fixed phi, peak rate speed_rad_s.
  kSweep,
  /// A hand: random steps of (phi, psi) (each within +-0.8 rad, psi kept in
  /// [0.2, 2.6] rad), minimum-jerk moves of peak rate speed_rad_s, holds of
  /// 0.2-0.8 s between them.
  kHand,
};

/// "hold", "sweep", "hand"; parse_motion throws std::invalid_argument.
const char* to_string(Motion motion);
Motion parse_motion(const std::string& name);

struct SettingsOptions {
  Motion motion = Motion::kHand;
  double speed_rad_s = 1.0;
  /// Runs per setting (each its own motion, the same for every setting),
  /// each duration_s long; statistics from warmup_s on.
  int runs = 12;
  double duration_s = 4.0;
  double warmup_s = 0.5;
  /// The estimate in use is sampled every eval_period_s (see SettingPrediction).
  double eval_period_s = 1e-3;
  std::uint64_t seed = 1;

  /// True when every option is in range; otherwise false and *error says
  /// "settings.KEY: must be ..., got VALUE" (OptionRules).
  bool IsValid(std::string* error = nullptr) const {
    OptionRules r("settings");
    r.at_least("runs", runs, 1);
    // The slowest allowed setting (OSR 3, DIG_FILT 7) takes 200.6 ms a frame.
    r.require(warmup_s >= 0.25, "warmup_s", "at least 0.25 (the slowest setting's first frame)", warmup_s);
    r.require(duration_s > warmup_s && std::isfinite(duration_s), "duration_s", "finite and above warmup_s",
              duration_s);
    r.positive("eval_period_s", eval_period_s);
    r.require(speed_rad_s >= 0.0 && std::isfinite(speed_rad_s), "speed_rad_s", "at least 0 and finite", speed_rad_s);
    r.require(motion == Motion::kHold || speed_rad_s > 0.0, "speed_rad_s", "positive for a sweep or hand motion",
              speed_rad_s);
    return r.ok(error);
  }
};

/// One (OSR, DIG_FILT) at the setup's GAIN_SEL and RES: what a simulated
/// run gives. Frame k converts over [k T, (k + 1) T] (T = the measurement
/// time), reads the field at the middle of that window with the datasheet
/// noise of this setting (quantised to the LSB), is stamped there, and its
/// estimate is in use from (k + 1) T until the next one (as the server
/// publishes it): the error is |tip in use - true tip now|, averaged over
/// time (every eval_period_s), so a slow setting pays for its latency.
struct SettingPrediction {
  int osr = 0, dig_filt = 0;
  int measurement_time_us = 0;
  double frame_rate_hz = 0.0;
  /// Noise of the first sensor at this setting (its gain), tesla.
  double sigma_xy_T = 0.0, sigma_z_T = 0.0;
  int frames = 0;  // per run, on average
  /// ShapeEstimator::track on each frame.
  double per_frame_mean_tip_error_m = 0.0;
  /// ShapeFilter (defaults, sigma = this setting's datasheet noise).
  double filtered_mean_tip_error_m = 0.0, filtered_max_tip_error_m = 0.0;
  /// Standard error of filtered_mean_tip_error_m (spread of the runs' means / sqrt(runs)).
  double filtered_mean_tip_error_se_m = 0.0;
  bool current = false;  // the setup's own setting (first sensor; firmware default when none)
};

struct SettingsResult {
  std::vector<SettingPrediction> settings;  // OSR-major, allowed pairs only
  int recommended = -1;                     // index of the lowest filtered mean
  int current = -1;                         // index of the setup's setting
  double chain_length_m = 0.0;
};

/// Every (OSR, DIG_FILT) allowed at HALLCONF 0xC (29 of 32), applied to
/// every sensor (each keeps its GAIN_SEL and RES), on the setup's true
/// model (CcFieldModel, no rig errors): seeded, the same motions for every
/// setting. Throws std::invalid_argument for options out of range.
SettingsResult predict_settings(const Setup& setup, const SettingsOptions& options);

}  // namespace ballchain
