// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The noise model of a setup's channels: each sensor's measured noise
// (`noise_T`, written by `ballchain_analyze tare`) when the setup has it, else
// its measurement settings (its `settings:`, or the firmware defaults
// GAIN_SEL 7, OSR 0, DIG_FILT 2) through the datasheet table of
// sensor_noise.hpp: (x, y, z) = (xy, xy, z).
// One definition for the estimator's weights and the filter's noise (through
// rig_model(), setup.hpp), the calibration and the analyses.

#include <Eigen/Core>

#include "ballchain/sensor_noise.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {

/// Per-channel datasheet noise at each sensor's settings (the firmware
/// default when it names none), tesla (3m entries, sensor-major x, y, z).
/// Ignores a measured noise_T. The datasheet's figures do not state their
/// HALLCONF (sensor_noise.hpp).
inline Eigen::VectorXd datasheet_noise_T(const Setup& setup) {
  Eigen::VectorXd sigma(setup.num_channels());
  for (int j = 0; j < setup.num_sensors(); ++j) {
    SensorNoise n = default_sensor_noise_T();
    if (setup.sensors[j].settings) {
      const SensorSettings& s = *setup.sensors[j].settings;
      n = sensor_noise_T(s.gain_sel, s.osr, s.dig_filt);
    }
    sigma.segment<3>(3 * j) = Eigen::Vector3d(n.sigma_xy_T, n.sigma_xy_T, n.sigma_z_T);
  }
  return sigma;
}

/// Per-channel noise sigma, tesla: a sensor's measured noise_T when it has
/// one, else datasheet_noise_T. The noise model of the estimator, the
/// filter, the calibration and the analyses.
inline Eigen::VectorXd channel_sigma_T(const Setup& setup) {
  Eigen::VectorXd sigma = datasheet_noise_T(setup);
  for (int j = 0; j < setup.num_sensors(); ++j)
    if (setup.sensors[j].noise_T) sigma.segment<3>(3 * j) = *setup.sensors[j].noise_T;
  return sigma;
}

/// Per channel: one LSB at each sensor's GAIN_SEL and RES (HALLCONF 0xC,
/// the datasheet's sensitivity times 2^RES; 0.150 / 0.242 uT at GAIN_SEL 7,
/// RES 0), tesla.
Eigen::VectorXd reading_lsb_T(const Setup& setup);

}  // namespace ballchain
