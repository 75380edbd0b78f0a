#pragma once
// The paper's analyses, and a simulated rig to run its experiment on.
//
// - observability_grid: chi = sigma_min / sigma_max of J = dq/dgamma over a
//   (phi, psi) grid (docs/design.md section 2, the paper's Fig. 3).
// - sensitivity_analysis: the paper's Monte Carlo: Gaussian noise of
//   sigma = noise_pct / 3 % of the field on every channel, cold-start
//   estimates, max and mean tip error in % of the chain length.
// - reading_lsb_T (noise: datasheet_noise_T / channel_sigma_T in channel_noise.hpp): each channel's
//   MLX90393 noise (datasheet, sensor_noise.hpp, at the sensor's settings;
//   or the noise `tare` measured) and LSB.
// - RigErrorModel / SimulatedRig: a rig whose truth differs from its setup
//   file (magnets, sensor placement and orientation, base mount, background
//   field) measured by MLX90393s (datasheet noise and quantisation at each
//   sensor's settings); every term is a named, documented field
//   (docs/accuracy.md).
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
// Depends on Eigen and Ceres only (through the estimator and calibration).

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "ballchain/channel_noise.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {

/// The rotation matrix exp([w]x) of a rotation vector w (axis w / |w|,
/// angle |w| rad); the identity for w = 0. Used for every small rotation
/// correction (rig errors, identified base and sensor rotations).
Eigen::Matrix3d exp_so3(const Eigen::Vector3d& w);

// ---------------------------------------------------------------------------
// Observability

struct ObservabilityPoint {
  double phi_deg = 0.0;
  double psi_deg = 0.0;
  /// 100 sigma_min / sigma_max of J_q_gamma (uniform channel weights).
  double chi_pct = 0.0;
};

/// chi of J_q_gamma at gamma, in [0, 1].
double observability_chi(const FieldModel& model, const Eigen::Vector2d& gamma);

/// phi over [-180, 180] and psi over [0, 180] deg, both ends included (the
/// last step is shortened when the step does not divide the range). Rows in
/// psi-major order. Throws std::invalid_argument for a step <= 0.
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
};

struct SensitivityRow {
  double phi_deg = 0.0, psi_deg = 0.0, noise_pct = 0.0;
  double max_tip_error_pct = 0.0, mean_tip_error_pct = 0.0;
};

/// One row per (phi, psi, noise) in that nesting order. Each configuration
/// draws from its own generator seeded from (seed, its index), so a row does
/// not depend on which other rows are computed.
std::vector<SensitivityRow> sensitivity_analysis(const Setup& setup, const SensitivityOptions& options);

// ---------------------------------------------------------------------------
// Sensor noise of a setup

/// Per channel: one LSB at each sensor's GAIN_SEL and RES (HALLCONF 0xC,
/// the datasheet's sensitivity times 2^RES; 0.150 / 0.242 uT at GAIN_SEL 7,
/// RES 0), tesla.
Eigen::VectorXd reading_lsb_T(const Setup& setup);
/// Time of one frame at the setup's settings: the slowest sensor's
/// mlx90393_measurement_time_us (2033 us at the firmware default).
int frame_period_us(const Setup& setup);

// ---------------------------------------------------------------------------
// Simulated rig

/// Error model of a real rig. Defaults: MLX90393 noise and quantisation at
/// each sensor's settings (the datasheet; the firmware's GAIN_SEL 7, RES 0,
/// HALLCONF 0xC, OSR 0, DIG_FILT 2 when the setup names none) and typical
/// tolerances of a hand-built rig. See docs/accuracy.md for the sources.
struct RigErrorModel {
  /// MLX90393 RMS noise per reading, x/y and z axes, tesla. Empty: each
  /// sensor's datasheet figure at its settings (datasheet_noise_T: 3.04 /
  /// 4.63 uT at the firmware default); a value: that on every sensor.
  std::optional<double> noise_xy_T, noise_z_T;
  /// One LSB, readings are rounded to it. Empty: each sensor's at its
  /// GAIN_SEL and RES (reading_lsb_T: 0.150 / 0.242 uT at GAIN_SEL 7,
  /// RES 0); a value: that on every sensor, 0 disables quantisation.
  std::optional<double> lsb_xy_T, lsb_z_T;
  /// Sensor placement: each coordinate of p_sj off by N(0, sigma).
  double sensor_position_sigma_m = 0.5e-3;
  /// Sensor orientation: a rotation vector with N(0, sigma) components.
  double sensor_rotation_sigma_rad = 1.0 * 3.14159265358979323846 / 180.0;
  /// Magnets: the chain's mean moment is off nominal by N(0, chain sigma)
  /// (grade, batch), each ball by a further N(0, ball sigma).
  double moment_chain_sigma = 0.03;
  double moment_ball_sigma = 0.01;
  /// Base mount: position N(0, sigma) per axis, rotation vector N(0, sigma).
  double base_position_sigma_m = 1.0e-3;
  double base_rotation_sigma_rad = 0.5 * 3.14159265358979323846 / 180.0;
  /// Background at each sensor: Earth's field (magnitude, random direction,
  /// the same in the world frame at every sensor) plus a board offset
  /// N(0, sigma) per axis. Removed by the tare.
  double earth_field_T = 50e-6;
  double board_offset_sigma_T = 5e-6;
  /// Residual background: drift between the tare and the measurement,
  /// N(0, sigma) per channel, fixed for a run.
  double background_drift_sigma_T = 1.0e-6;

  /// No error at all (a perfect rig read by perfect sensors).
  static RigErrorModel none();
  /// This model with every source but one set to zero: "sensor_noise"
  /// (noise and quantisation), "sensor_position", "sensor_orientation",
  /// "magnet_moment", "base_pose", "background_residual" (drift). Earth
  /// field and board offsets are kept (the tare removes them). Throws
  /// std::invalid_argument for another name.
  RigErrorModel only(const std::string& source) const;
  static const std::vector<std::string>& source_names();
  /// Per-channel noise and LSB this model gives the sensors of `setup`.
  Eigen::VectorXd noise_T(const Setup& setup) const;
  Eigen::VectorXd lsb_T(const Setup& setup) const;
};

/// A rig: the truth (geometry, moments) behind a nominal setup file, its
/// background field and drift, and the sensors' noise and quantisation.
class SimulatedRig {
 public:
  /// Draws the rig's deviations from `nominal` with `rng`.
  SimulatedRig(const Setup& nominal, const RigErrorModel& errors, std::mt19937_64& rng);
  /// A rig with given truth: `truth` (its offset_T are the background).
  SimulatedRig(const Setup& truth, const RigErrorModel& sensor_errors);

  /// The true setup (true moments, base, sensor poses; offset_T = background).
  const Setup& truth() const { return truth_; }
  /// Per-channel RMS noise and LSB of the readings (RigErrorModel::noise_T, lsb_T).
  const Eigen::VectorXd& noise_T() const { return noise_T_; }
  const Eigen::VectorXd& lsb_T() const { return lsb_T_; }
  /// Background in each sensor frame at tare time (3m).
  const Eigen::VectorXd& background_T() const { return background_T_; }

  /// One frame at shape gamma (sensor frames, tesla): field + background
  /// (+ drift after start_run) + noise, quantised.
  Eigen::VectorXd frame(const Eigen::Vector2d& gamma, std::mt19937_64& rng) const;
  /// The same, of the field `field_T` (sensor frames, without background).
  Eigen::VectorXd read(const Eigen::VectorXd& field_T, std::mt19937_64& rng) const;
  /// One frame with the chain absent.
  Eigen::VectorXd empty_frame(std::mt19937_64& rng) const;
  /// The background drifts by its residual N(0, drift sigma) from now on.
  void start_run(std::mt19937_64& rng);

 private:
  Setup truth_;
  FieldModel model_;
  RigErrorModel errors_;
  Eigen::VectorXd noise_T_, lsb_T_;
  Eigen::VectorXd background_T_;
  Eigen::VectorXd drift_T_;
};

/// A labelled frame: the true shape and the raw measurement.
struct LabelledFrame {
  Eigen::Vector2d gamma = Eigen::Vector2d::Zero();
  Eigen::VectorXd field_T;
};

/// The paper's fixture grid (phi, psi) = (j 90, k 30) deg, j = 0..4,
/// k = 0..6, in degrees, j-major.
std::vector<Eigen::Vector2d> paper_experiment_grid_deg();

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
/// model (FieldModel, no rig errors): seeded, the same motions for every
/// setting. Throws std::invalid_argument for options out of range.
SettingsResult predict_settings(const Setup& setup, const SettingsOptions& options);

}  // namespace ballchain
