// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// A simulated rig: the truth behind a nominal setup file (magnets, sensor
// placement and orientation, base mount, background field) measured by
// MLX90393s (datasheet noise and quantisation at each sensor's settings).
// Every error term is a named, documented field (docs/accuracy.md). Used by
// the analyses, the tests and ballchain_sim. Offline code: allocates freely.

#include <Eigen/Core>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "ballchain/constants.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {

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
  double sensor_rotation_sigma_rad = 1.0 * kRadPerDeg;
  /// Magnets: the chain's mean moment is off nominal by N(0, chain sigma)
  /// (grade, batch), each ball by a further N(0, ball sigma).
  double moment_chain_sigma = 0.03;
  double moment_ball_sigma = 0.01;
  /// Base mount: position N(0, sigma) per axis, rotation vector N(0, sigma).
  double base_position_sigma_m = 1.0e-3;
  double base_rotation_sigma_rad = 0.5 * kRadPerDeg;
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
  CcFieldModel model_;
  RigErrorModel errors_;
  Eigen::VectorXd noise_T_, lsb_T_;
  Eigen::VectorXd background_T_;
  Eigen::VectorXd drift_T_;
};

/// The paper's fixture grid (phi, psi) = (j 90, k 30) deg, j = 0..4,
/// k = 0..6, in degrees, j-major.
std::vector<Eigen::Vector2d> paper_experiment_grid_deg();

}  // namespace ballchain
