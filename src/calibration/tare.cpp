// SPDX-License-Identifier: BSD-3-Clause
// The tare: offsets and noise from frames with the chain absent.

#include <cmath>
#include <sstream>

#include "ballchain/calibration.hpp"
#include "ballchain/channel_noise.hpp"
#include "ballchain/channel_screen.hpp"

namespace ballchain {

TareResult compute_tare(const Setup& setup, const std::vector<Eigen::VectorXd>& frames) {
  const int n = setup.num_channels();
  if (frames.empty()) throw CalibrationError("tare: no frames (record frames with the chain absent)");
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(n), sum2 = Eigen::VectorXd::Zero(n);
  Eigen::VectorXi count = Eigen::VectorXi::Zero(n);
  // A reading at or beyond the sensor's range is dropped, as the estimator
  // drops it (one 1e308 cell would otherwise become the offset): the channel
  // screen's rule, before any offset (this finds them).
  Eigen::VectorXd range_T(n);
  for (int i = 0; i < n; ++i) range_T[i] = setup.sensors[i / 3].range_T;
  auto passes = [&](double v, int i) { return channel_drop(v, range_T[i]) == ChannelDrop::kUsed; };
  TareResult t;
  for (std::size_t f = 0; f < frames.size(); ++f) {
    if (frames[f].size() != n) {
      throw CalibrationError("tare: frame " + std::to_string(f) + " has " + std::to_string(frames[f].size()) +
                             " channels, the setup " + std::to_string(n));
    }
    for (int i = 0; i < n; ++i) {
      if (!passes(frames[f][i], i)) {
        t.saturated_readings += std::isfinite(frames[f][i]) ? 1 : 0;
        continue;
      }
      sum[i] += frames[f][i];
      ++count[i];
    }
  }
  t.frames = static_cast<int>(frames.size());
  Eigen::VectorXd mean(n);
  for (int i = 0; i < n; ++i) {
    if (count[i] == 0) {
      throw CalibrationError("tare: sensor " + setup.sensors[i / 3].name + " axis " + "xyz"[i % 3] +
                             " has no finite reading within its range_T in any frame");
    }
    mean[i] = sum[i] / count[i];
  }
  double before = 0, after = 0;
  int used = 0;
  for (const Eigen::VectorXd& f : frames) {
    for (int i = 0; i < n; ++i) {
      if (!passes(f[i], i)) continue;
      before += f[i] * f[i];
      after += (f[i] - mean[i]) * (f[i] - mean[i]);
      sum2[i] += (f[i] - mean[i]) * (f[i] - mean[i]);
      ++used;
    }
  }
  t.rms_before_T = std::sqrt(before / used);
  t.rms_after_T = std::sqrt(after / used);
  // Quantisation alone leaves LSB / sqrt(12): a channel that never changed
  // (a quiet sensor at a coarse LSB) gets that, not a noise of 0.
  const Eigen::VectorXd quantisation_T = reading_lsb_T(setup) / std::sqrt(12.0);
  for (int j = 0; j < setup.num_sensors(); ++j) {
    t.offset_T.push_back(mean.segment<3>(3 * j));
    Eigen::Vector3d sd;
    bool measured = true;
    for (int a = 0; a < 3; ++a) {
      const int i = 3 * j + a;
      sd[a] = count[i] > 1 ? std::sqrt(sum2[i] / (count[i] - 1)) : 0.0;
      measured = measured && count[i] > 1;
    }
    t.std_T.push_back(sd);
    if (measured) {
      t.noise_T.emplace_back(sd.cwiseMax(quantisation_T.segment<3>(3 * j)));
    } else {
      t.noise_T.emplace_back(std::nullopt);
    }
  }
  return t;
}

std::vector<std::string> tare_warnings(const Setup& setup, const TareResult& tare, double max_spread_ratio) {
  std::vector<std::string> warnings;
  if (tare.saturated_readings > 0) {
    warnings.push_back("tare: " + std::to_string(tare.saturated_readings) +
                       " readings at or beyond the sensors' range_T, dropped (a magnet near a sensor?)");
  }
  const Eigen::VectorXd datasheet = datasheet_noise_T(setup);
  for (int j = 0; j < setup.num_sensors() && j < static_cast<int>(tare.std_T.size()); ++j) {
    for (int a = 0; a < 3; ++a) {
      const double spread = tare.std_T[j][a], noise = datasheet[3 * j + a];
      if (spread > max_spread_ratio * noise) {
        std::ostringstream w;
        w.precision(3);
        w << "tare: sensor " << setup.sensors[j].name << " axis " << "xyz"[a] << ": spread " << spread * 1e6
          << " uT is " << spread / noise << "x the datasheet noise " << noise * 1e6
          << " uT (chain present, or the field changed during the tare?)";
        warnings.push_back(w.str());
      }
    }
  }
  return warnings;
}

void apply_tare(Setup& setup, const TareResult& tare) {
  for (int j = 0; j < setup.num_sensors(); ++j) {
    setup.sensors[j].offset_T = tare.offset_T[j];
    if (j < static_cast<int>(tare.noise_T.size()) && tare.noise_T[j]) setup.sensors[j].noise_T = tare.noise_T[j];
  }
}

}  // namespace ballchain
