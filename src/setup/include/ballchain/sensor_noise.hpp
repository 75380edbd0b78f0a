// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// MLX90393 reading noise and conversion time from its datasheet, per
// measurement setting. Header-only, no setup dependency (plain ints in).
//
// Noise table: RMS noise at GAIN_SEL 7, read off the datasheet's noise
// figures as sigma_xy / sigma_z in uT for every (DIG_FILT, OSR). The
// figures do not state their HALLCONF. The sensitivities below are the
// datasheet's for HALLCONF 0xC, and at HALLCONF 0xC the datasheet forbids
// (OSR, DIG_FILT) = (0, 0), (0, 1), (1, 0): the table still holds them (they
// are on the figures), mlx90393_allowed_at_hallconf_0xC() says which ones
// the firmware may use.
//
// Other gains: the noise in uT is assumed to grow with the gain's step,
//   sigma(gain) = sigma(7) * sens(gain) / sens(7),
// with the datasheet's sensitivity at HALLCONF 0xC, RES 0 (uT/LSB). This is
// a stated assumption, not a datasheet figure. RES does not change the
// noise in uT (it shifts the output word; only the LSB grows).
//
// Conversion time of one x, y, z sample (the firmware's sequence):
//   220 + 360 + 3 (67 + 64 2^OSR (2 + 2^DIG_FILT)) + 100 us
// = 2033 us at OSR 0, DIG_FILT 2 (the firmware runs ~490 frames/s there).
//
// Firmware defaults: GAIN_SEL 7, OSR 0, DIG_FILT 2 -> 3.04 / 4.63 uT.

#include <stdexcept>

namespace ballchain {

struct SensorNoise {
  double sigma_xy_T = 0.0;  ///< RMS noise of the x and y readings, tesla
  double sigma_z_T = 0.0;   ///< RMS noise of the z reading, tesla
};

/// Datasheet RMS noise at GAIN_SEL 7, uT: [DIG_FILT][OSR][0 = xy, 1 = z].
/// HALLCONF not stated on the figures (see above).
inline constexpr double kMlx90393NoiseGain7_uT[8][4][2] = {
    {{5.09, 7.68}, {3.46, 5.27}, {2.47, 3.76}, {1.72, 2.59}},  // DIG_FILT 0
    {{4.08, 6.14}, {2.82, 4.46}, {2.06, 3.05}, {1.42, 2.28}},  // DIG_FILT 1
    {{3.04, 4.63}, {2.21, 3.37}, {1.54, 2.38}, {1.07, 1.64}},  // DIG_FILT 2
    {{2.28, 3.52}, {1.57, 2.44}, {1.12, 1.70}, {0.81, 1.23}},  // DIG_FILT 3
    {{1.59, 2.48}, {1.13, 1.79}, {0.80, 1.23}, {0.59, 0.88}},  // DIG_FILT 4
    {{1.15, 1.72}, {0.81, 1.19}, {0.55, 0.90}, {0.42, 0.64}},  // DIG_FILT 5
    {{0.82, 1.25}, {0.60, 0.91}, {0.41, 0.64}, {0.31, 0.51}},  // DIG_FILT 6
    {{0.58, 0.92}, {0.42, 0.65}, {0.30, 0.47}, {0.22, 0.39}},  // DIG_FILT 7
};

/// Datasheet sensitivity at HALLCONF 0xC, RES 0, uT/LSB, GAIN_SEL 0..7.
inline constexpr double kMlx90393SensitivityXY_uT[8] = {0.751, 0.601, 0.451, 0.376, 0.300, 0.250, 0.200, 0.150};
inline constexpr double kMlx90393SensitivityZ_uT[8] = {1.210, 0.968, 0.726, 0.605, 0.484, 0.403, 0.323, 0.242};

/// The firmware's defaults (firmware/README.md).
inline constexpr int kDefaultGainSel = 7;
inline constexpr int kDefaultOsr = 0;
inline constexpr int kDefaultDigFilt = 2;

/// False when (osr, dig_filt) is one of the pairs the datasheet forbids at
/// HALLCONF 0xC: (0, 0), (0, 1), (1, 0). Out-of-range values are false too.
constexpr bool mlx90393_allowed_at_hallconf_0xC(int osr, int dig_filt) {
  if (osr < 0 || osr > 3 || dig_filt < 0 || dig_filt > 7) return false;
  return !((osr == 0 && dig_filt < 2) || (osr == 1 && dig_filt == 0));
}

/// RMS reading noise in tesla at (gain_sel 0..7, osr 0..3, dig_filt 0..7):
/// the table above, scaled by sens(gain_sel) / sens(7) for other gains.
/// Throws std::invalid_argument for a value out of range (not for the pairs
/// forbidden at HALLCONF 0xC: check mlx90393_allowed_at_hallconf_0xC).
constexpr SensorNoise sensor_noise_T(int gain_sel, int osr, int dig_filt) {
  if (gain_sel < 0 || gain_sel > 7 || osr < 0 || osr > 3 || dig_filt < 0 || dig_filt > 7) {
    throw std::invalid_argument("sensor_noise_T: gain_sel 0..7, osr 0..3, dig_filt 0..7");
  }
  SensorNoise n;
  n.sigma_xy_T = 1e-6 * kMlx90393NoiseGain7_uT[dig_filt][osr][0] * kMlx90393SensitivityXY_uT[gain_sel] /
                 kMlx90393SensitivityXY_uT[7];
  n.sigma_z_T = 1e-6 * kMlx90393NoiseGain7_uT[dig_filt][osr][1] * kMlx90393SensitivityZ_uT[gain_sel] /
                kMlx90393SensitivityZ_uT[7];
  return n;
}

/// The firmware's default setting: 3.04 / 4.63 uT.
constexpr SensorNoise default_sensor_noise_T() { return sensor_noise_T(kDefaultGainSel, kDefaultOsr, kDefaultDigFilt); }

/// One x, y, z conversion sequence, microseconds:
/// 220 + 360 + 3 (67 + 64 2^osr (2 + 2^dig_filt)) + 100 (2033 at OSR 0, DIG_FILT 2).
constexpr int mlx90393_measurement_time_us(int osr, int dig_filt) {
  if (osr < 0 || osr > 3 || dig_filt < 0 || dig_filt > 7) {
    throw std::invalid_argument("mlx90393_measurement_time_us: osr 0..3, dig_filt 0..7");
  }
  return 220 + 360 + 3 * (67 + 64 * (1 << osr) * (2 + (1 << dig_filt))) + 100;
}

}  // namespace ballchain
