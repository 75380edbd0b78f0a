// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Calibration of a rig (docs/design.md section 4):
//
// - compute_tare: frames with the chain absent -> per-sensor background
//   offsets (mean), subtracted before estimation, and each channel's noise
//   (sample standard deviation), which apply_tare writes as the sensor's
//   noise_T (the filter and the calibration then use it instead of the
//   datasheet's figure).
// - compute_region_gains: the paper's section V-A. For each labelled shape
//   gamma_k, e_M = max_t |q_kt - offset - q(gamma_k)| per channel and
//   K_k = diag(e_M)^-1 (e_M floored), the table Algorithm 1 uses, over the
//   readings the estimator would use (channel_screen.hpp: finite, within
//   range_T); a channel with none at a shape gets gain 0 (dropped there).
// - identify_model: beyond the paper. With ceres::Problem, fit
//
//     min sum_frames sum_sensors rho( |(q_meas_j - o_j - q_j(gamma; theta)) / s|^2 )
//         + sum_priors |(noise_T / s) (x - x0) / sigma_x|^2
//
//   over theta = (moment scale per chain or per ball, per-sensor offsets o_j,
//   base position correction dp, base rotation correction w, optionally
//   sensor position and rotation corrections dp_j, w_j), where the corrected
//   base is p0 + dp, exp([w]x) R_B and the corrected sensor p_sj + dp_j,
//   exp([w_j]x) R_sj (rotation vectors in world coordinates), rho a Huber loss
//   of scale huber_T and s = 1 uT. Per-ball scales and sensor poses have
//   Gaussian priors weighed against a fixed reading noise noise_T (not the
//   fit's residual), so a good fit does not make them vanish.
//   Parameter standard deviations come from ceres::Covariance of data and
//   priors, scaled by sigma^2, sigma = max(data residual RMS per degree of
//   freedom, noise_T). The residual RMS reported is of the data only. Data
//   that cannot identify a fitted parameter (a rank-deficient Jacobian of the
//   data at the start, or of data and priors at the solution, e.g. all frames
//   at one shape, or sensor poses without priors) is refused with
//   CalibrationError naming it; there is no pseudo-inverse.
//
// Offline code (allocates). Eigen and Ceres only.

#include <Eigen/Core>
#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "ballchain/constants.hpp"
#include "ballchain/labelled_frame.hpp"
#include "ballchain/option_rules.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {

/// Thrown for data that cannot give the calibration asked for; the message
/// is one line saying what is wrong and what data would do.
class CalibrationError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct TareResult {
  int frames = 0;
  std::vector<Eigen::Vector3d> offset_T;  // per sensor, sensor frame
  std::vector<Eigen::Vector3d> std_T;     // sample standard deviation per axis (0 with < 2 finite readings)
  /// Per sensor: the noise apply_tare writes (std_T floored at LSB / sqrt(12),
  /// the quantisation's, at the sensor's GAIN_SEL and RES), or empty when an
  /// axis has fewer than 2 finite readings (no noise estimate).
  std::vector<std::optional<Eigen::Vector3d>> noise_T;
  double rms_before_T = 0, rms_after_T = 0;  // RMS over all channels and frames
  /// Finite readings at or beyond the sensor's range_T, dropped.
  int saturated_readings = 0;
};

/// Mean and sample standard deviation of each channel over the frames.
/// Throws CalibrationError when there are no frames, a frame has the wrong
/// size, or a channel has no reading the screen passes (non-finite readings,
/// and readings at or beyond the sensor's range_T, are skipped).
TareResult compute_tare(const Setup& setup, const std::vector<Eigen::VectorXd>& frames);
/// Why this tare looks wrong, one line each: readings dropped as saturated,
/// and every channel whose spread (std_T) exceeds max_spread_ratio times the
/// datasheet noise at its sensor's settings (the chain still present, a
/// moving field). Empty: plausible.
std::vector<std::string> tare_warnings(const Setup& setup, const TareResult& tare, double max_spread_ratio = 3.0);
/// Writes the offsets into setup.sensors[j].offset_T and, where measured,
/// the noise into setup.sensors[j].noise_T (a sensor without a noise
/// estimate keeps what it had).
void apply_tare(Setup& setup, const TareResult& tare);

struct RegionGainOptions {
  /// e_M below this is raised to it (1/K bounded), tesla.
  double floor_T = 0.1e-6;

  /// True when every option is in range; otherwise false and *error says
  /// "region_gains.KEY: must be ..., got VALUE" (OptionRules).
  bool IsValid(std::string* error = nullptr) const {
    OptionRules r("region_gains");
    r.require(floor_T > 0.0 && std::isfinite(floor_T), "floor_T", "positive and finite", floor_T);
    return r.ok(error);
  }
};

/// One RegionGain per distinct labelled shape (frames whose gamma agree to
/// 1e-6 rad share a centre), with the setup's offsets subtracted first.
/// Readings the channel screen drops (not finite, at or beyond range_T) are
/// skipped; a channel with none left at a shape gets gain 0 there (dropped,
/// as K = 0 means to the estimator).
std::vector<RegionGain> compute_region_gains(const Setup& setup, const std::vector<LabelledFrame>& frames,
                                             const RegionGainOptions& options = {});

struct IdentifyOptions {
  bool moment = true;          // moment scale
  bool per_ball_moment = false;  // one scale per ball on top of the chain's
  /// Per-ball scales: Gaussian prior of this sigma around the chain scale
  /// (the magnets' catalogue tolerance); needed, see identify_model.
  double per_ball_prior_sigma = 0.02;
  bool offsets = true;         // per-sensor offsets o_j
  bool base_position = true;   // dp
  bool base_orientation = true;  // w
  /// Sensor poses (beyond docs/design.md section 4): a position and a rotation
  /// correction per sensor, each with a Gaussian prior (a common motion of
  /// all sensors equals a base motion, so without priors they are not
  /// identifiable); the base correction then gets a weak prior too.
  bool sensor_position = false;
  bool sensor_orientation = false;
  double sensor_position_prior_m = 0.5e-3;
  double sensor_rotation_prior_rad = 1.0 * kRadPerDeg;
  double base_position_prior_m = 5e-3;
  double base_rotation_prior_rad = 3.0 * kRadPerDeg;
  /// (Prior sigmas must be positive; infinity means no prior.)
  /// RMS noise of one reading, tesla, that the priors are weighed against
  /// and the floor of the sigma the covariance is scaled by. 0 (default):
  /// the RMS over all channels of the start setup's channel_sigma_T (each
  /// sensor's noise_T from `tare`, else the MLX90393 datasheet's figure at
  /// its settings: 3.04 / 4.63 uT at the firmware default, 3.65 uT RMS).
  /// Lower it for frames that are averages.
  double noise_T = 0.0;
  /// Huber loss scale, tesla (0: plain least squares). 12 uT: 2.6 sigma of
  /// z and 3.9 sigma of x, y at the firmware's default setting.
  double huber_T = 12e-6;
  int max_iterations = 200;
  /// Refuse when the smallest singular value of the column-normalised
  /// Jacobian is below this times the largest.
  double min_reciprocal_condition = 1e-7;

  /// True when every option is in range; otherwise false and *error says
  /// "calibrate.KEY: must be ..., got VALUE" (OptionRules).
  bool IsValid(std::string* error = nullptr) const {
    OptionRules r("calibrate");
    const char* prior = "positive (infinity: no prior)";
    r.require(per_ball_prior_sigma > 0.0, "per_ball_prior_sigma", prior, per_ball_prior_sigma);
    r.require(sensor_position_prior_m > 0.0, "sensor_position_prior_m", prior, sensor_position_prior_m);
    r.require(sensor_rotation_prior_rad > 0.0, "sensor_rotation_prior_rad", prior, sensor_rotation_prior_rad);
    r.require(base_position_prior_m > 0.0, "base_position_prior_m", prior, base_position_prior_m);
    r.require(base_rotation_prior_rad > 0.0, "base_rotation_prior_rad", prior, base_rotation_prior_rad);
    r.require(noise_T >= 0.0 && std::isfinite(noise_T), "noise_T", "at least 0 and finite (0: from the setup)",
              noise_T);
    r.require(huber_T >= 0.0 && std::isfinite(huber_T), "huber_T", "at least 0 and finite (0: least squares)", huber_T);
    r.at_least("max_iterations", max_iterations, 1);
    r.require(min_reciprocal_condition >= 0.0 && min_reciprocal_condition < 1.0, "min_reciprocal_condition",
              "in [0, 1)", min_reciprocal_condition);
    return r.ok(error);
  }
};

struct IdentifiedParameter {
  std::string name;   // e.g. "moment_scale", "s2.offset_y_T", "base.position_x_m"
  std::string unit;   // "1", "T", "m", "rad"
  double initial = 0, value = 0, std = 0;
};

struct IdentifyResult {
  Setup setup;  // the calibrated setup (region gains cleared)
  std::vector<IdentifiedParameter> parameters;
  int frames = 0, shapes = 0, iterations = 0;
  /// Data residual RMS over all finite channels (priors excluded), before
  /// the fit (the start setup) and after (the calibrated setup).
  double rms_before_T = 0, rms_after_T = 0;
  /// The fit against the noise model: RMS over the data of residual /
  /// channel sigma (the start setup's channel_sigma_T: tare's noise_T, else
  /// the datasheet's). 1: the model explains the data down to the noise;
  /// beyond kCalibrationResidualLimit the calibration is not to be trusted.
  double residual_noise_ratio = 0;
  /// The frames that fit worst (index into the frames, their ratio as
  /// above), worst first, at most 3.
  struct FrameResidual {
    int frame = 0;
    double noise_ratio = 0;
  };
  std::vector<FrameResidual> worst_frames;
  /// Sensor readings left out: an axis at or beyond the sensor's range_T.
  int saturated_readings = 0;
  /// Base correction in world coordinates: p0' = p0 + dp, R' = exp([w]x) R.
  Eigen::Vector3d base_dp_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d base_w_rad = Eigen::Vector3d::Zero();
  /// Per-sensor corrections, world coordinates (zero when not fitted):
  /// p_sj' = p_sj + dp_j, R_sj' = exp([w_j]x) R_sj; applied to setup.sensors.
  std::vector<Eigen::Vector3d> sensor_dp_m, sensor_w_rad;
};

/// A calibration whose residual_noise_ratio exceeds this is refused by
/// `calibrate` (exit 1 without --force): random fields give ~70, shuffled
/// labels ~11; a good fit is ~1, also with a hand-built rig's unfitted
/// sensor-pose errors of 0.5 mm, 1 deg (1.07: test/analysis/test_calibration.cpp).
inline constexpr double kCalibrationResidualLimit = 3.0;

/// Fits what `options` selects, starting from `start` (its offsets, if any,
/// are the initial offsets). Throws CalibrationError for too little or
/// degenerate data, or when the solver fails.
IdentifyResult identify_model(const Setup& start, const std::vector<LabelledFrame>& frames,
                              const IdentifyOptions& options = {});

/// Writes a calibrated setup file atomically (complete or absent), after
/// validate_setup. Throws SetupError for an invalid setup (a bug upstream)
/// and FileWriteError (ballchain/atomic_file.hpp) when the file cannot be
/// written, so callers can tell bad input from a runtime failure.
void write_calibrated_setup(const Setup& setup, const std::string& path);

/// Number of distinct shapes among the frames (gamma within 1e-6 rad).
int count_distinct_shapes(const std::vector<LabelledFrame>& frames);

}  // namespace ballchain
