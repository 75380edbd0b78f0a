// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/server/sensor_map.hpp"

#include <algorithm>
#include <limits>

namespace ballchain::server {

SensorMap::SensorMap(std::vector<int> setup_addresses) {
  for (int a : setup_addresses) sensors_.push_back(Sensor{a});
}

bool SensorMap::update(const io::RawField& f) {
  if (have_key_ && key_.size() == static_cast<std::size_t>(f.num_sensors) &&
      std::equal(key_.begin(), key_.end(), f.address.begin())) {
    return false;
  }
  have_key_ = true;
  key_.assign(f.address.begin(), f.address.begin() + f.num_sensors);
  const int m = static_cast<int>(sensors_.size());
  std::vector<int> by_address(m, -1);
  bool all_found = true;
  for (int j = 0; j < m; ++j) {
    for (int i = 0; i < f.num_sensors; ++i) {
      if (f.address[i] == sensors_[j].address) by_address[j] = i;
    }
    all_found = all_found && by_address[j] >= 0;
  }
  if (all_found) {
    mapping_ = Mapping::kByAddress;
  } else if (f.num_sensors == m) {
    mapping_ = Mapping::kByPosition;
    for (int j = 0; j < m; ++j) by_address[j] = j;
  } else {
    mapping_ = Mapping::kNone;
    std::fill(by_address.begin(), by_address.end(), -1);
  }
  for (int j = 0; j < m; ++j) sensors_[j].frame_index = by_address[j];
  return true;
}

std::int64_t SensorMap::gather(const io::RawField& f, double* q_T) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::int64_t board_sum_us = 0;
  int used = 0;
  for (std::size_t j = 0; j < sensors_.size(); ++j) {
    Sensor& s = sensors_[j];
    const int i = s.frame_index;
    for (int a = 0; a < 3; ++a) q_T[3 * j + a] = i >= 0 ? f.field_T[i][a] : nan;
    s.last_status = i >= 0 ? f.sensor_status[i] : -1;
    if (i < 0) continue;
    if (f.sensor_status[i] != 0) {  // never a reading, whatever numbers it carries (a replayed log may)
      for (int a = 0; a < 3; ++a) q_T[3 * j + a] = nan;
      ++s.frames_flagged;
      continue;
    }
    board_sum_us += f.sample_utime[i];
    ++used;
  }
  return used > 0 ? board_sum_us / used : f.board_utime;
}

}  // namespace ballchain::server
