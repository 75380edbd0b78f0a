// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// A whole ballchain setup: the chain, where its base is, the sensor array,
// estimator options and calibration results, as read from one YAML file.
//
// Reading is the only place that throws (SetupError, one line naming the file
// and the field); everything downstream takes a validated Setup.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "ballchain/estimator_options.hpp"
#include "ballchain/rig_model.hpp"

namespace ballchain {

/// Moment magnitude of a uniformly magnetised sphere: Br V / mu0, V = pi d^3 / 6.
double sphere_moment_Am2(double remanence_T, double diameter_m);

/// MLX90393 measurement settings of one sensor (registers 0x00 and 0x02), as
/// the board is asked to use them (CMD_SET_SETTINGS, docs/protocol.md). The
/// defaults are the firmware's.
struct SensorSettings {
  int gain_sel = 7;                ///< GAIN_SEL 0..7 (7: 0.150 uT/LSB x, y at RES 0)
  int hallconf = 0xC;              ///< HALLCONF: fixed at 0xC (the only one with a datasheet sensitivity table)
  std::array<int, 3> res{0, 0, 0};  ///< RES_X, RES_Y, RES_Z 0..3 (each step doubles the LSB and the range)
  int osr = 0;                     ///< OSR 0..3 (ADC oversampling, 2^OSR)
  int dig_filt = 2;                ///< DIG_FILT 0..7 (digital filter, 2 + 2^DIG_FILT)
  /// Time of the firmware's conversion sequence at these settings, us: the
  /// datasheet's 220 + 360 + 3 (67 + 64 2^OSR (2 + 2^DIG_FILT)) + 100 (2033 at
  /// OSR 0, DIG_FILT 2).
  int period_us() const;
  bool operator==(const SensorSettings& o) const {
    return gain_sel == o.gain_sel && hallconf == o.hallconf && res == o.res && osr == o.osr && dig_filt == o.dig_filt;
  }
  bool operator!=(const SensorSettings& o) const { return !(*this == o); }
};

/// Empty when the MLX90393 accepts `s` and the host converts its counts:
/// every field in range, HALLCONF 0xC, and (OSR, DIG_FILT) not one of the
/// pairs the datasheet forbids at HALLCONF 0xC: (0, 0), (0, 1), (1, 0).
/// Otherwise what is wrong, e.g. "OSR 0 with DIG_FILT 1 is not allowed ...".
/// The same rule as ballchain_wire_settings_allowed() (the core does not
/// link the wire library; a test checks they agree).
std::string sensor_settings_problem(const SensorSettings& s);
inline bool sensor_settings_allowed(const SensorSettings& s) { return sensor_settings_problem(s).empty(); }

struct SensorSpec {
  std::string name;
  int i2c_address = 0;
  Eigen::Vector3d world_p_sensor_m = Eigen::Vector3d::Zero();
  /// Maps sensor coordinates into world coordinates (orthonormal, det +1).
  Eigen::Matrix3d world_R_sensor = Eigen::Matrix3d::Identity();
  /// Background field (Earth, board) in the sensor frame, subtracted from
  /// measurements before estimation; set by `tare` or `calibrate`.
  Eigen::Vector3d offset_T = Eigen::Vector3d::Zero();
  /// Per-axis measurement range: |field| >= range_T counts as saturated.
  double range_T = 0.05;
  /// Measured RMS reading noise per axis (x, y, z), tesla: written by `tare`
  /// (the sample standard deviation of the chain-absent frames); each entry
  /// positive and finite. Empty: not measured, use the MLX90393 datasheet's
  /// figure for the sensor's settings (sensor_noise.hpp).
  std::optional<Eigen::Vector3d> noise_T;
  /// Settings the server asks the board for (the setup's top-level
  /// `settings:` with this sensor's `settings:` over it); empty when the
  /// setup names none: the firmware's defaults, and nothing is sent.
  std::optional<SensorSettings> settings;
  /// The settings the sensor runs at: its own, else the firmware defaults.
  SensorSettings settings_in_force() const { return settings.value_or(SensorSettings{}); }
};

struct Setup {
  std::string name;
  ChainSpec chain;
  /// The optional `shape_model:` block (type: one of shipped_shape_models());
  /// absent: constant curvature, what every older file means.
  ShapeModelSpec shape_model;
  Eigen::Isometry3d world_T_base = Eigen::Isometry3d::Identity();
  std::vector<SensorSpec> sensors;
  EstimatorOptions estimator;
  std::vector<RegionGain> region_gains;

  int num_sensors() const { return static_cast<int>(sensors.size()); }
  int num_channels() const { return 3 * num_sensors(); }
};

/// Thrown while reading or validating a setup: "FILE: FIELD: what is wrong".
class SetupError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The rig as the model and the estimators see it: poses, offsets, ranges,
/// each sensor's noise (channel_noise.hpp: measured noise_T, else the
/// datasheet's at its settings), region gains and estimator options.
RigModel rig_model(const Setup& setup);

/// Time of one frame at the setup's settings: the slowest sensor's
/// mlx90393_measurement_time_us (2033 us at the firmware default).
int frame_period_us(const Setup& setup);

/// Setup files are small (a few kB); anything beyond this is not one.
inline constexpr std::size_t kMaxSetupFileBytes = 1 << 20;

/// Reads and validates a setup file: a regular file of at most
/// kMaxSetupFileBytes. Throws SetupError.
Setup load_setup(const std::string& path);
/// Same, from YAML text; `source` names it in error messages.
Setup parse_setup(const std::string& yaml_text, const std::string& source);
/// Checks the invariants load_setup guarantees (also for Setups built in
/// code). Throws SetupError naming `source` and the field.
void validate_setup(const Setup& setup, const std::string& source);
/// Complete YAML that parse_setup reads back to the same Setup.
std::string setup_to_yaml(const Setup& setup);
/// Writes setup_to_yaml atomically (temporary file, then rename): a failed
/// write leaves no partial file. Throws SetupError.
void save_setup(const Setup& setup, const std::string& path);

}  // namespace ballchain
