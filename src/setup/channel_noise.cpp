// SPDX-License-Identifier: BSD-3-Clause
// LSB and frame period of a setup's sensors (ballchain/channel_noise.hpp,
// ballchain/setup.hpp).

#include "ballchain/channel_noise.hpp"

#include <algorithm>

#include "ballchain/sensor_noise.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {

Eigen::VectorXd reading_lsb_T(const Setup& setup) {
  Eigen::VectorXd lsb(setup.num_channels());
  for (int j = 0; j < setup.num_sensors(); ++j) {
    const SensorSettings c = setup.sensors[j].settings_in_force();
    for (int a = 0; a < 3; ++a) {
      const double sens_uT = a == 2 ? kMlx90393SensitivityZ_uT[c.gain_sel] : kMlx90393SensitivityXY_uT[c.gain_sel];
      lsb[3 * j + a] = 1e-6 * sens_uT * static_cast<double>(1 << c.res[a]);
    }
  }
  return lsb;
}

int frame_period_us(const Setup& setup) {
  int period = 0;
  for (const SensorSpec& s : setup.sensors) {
    const SensorSettings c = s.settings_in_force();
    period = std::max(period, mlx90393_measurement_time_us(c.osr, c.dig_filt));
  }
  return period;
}

}  // namespace ballchain
