// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// SensorMap: which sensor of a frame is which sensor of the setup, and each
// setup sensor's latest status. By I2C address when every setup address is
// in the frame, else by position when the counts agree, else none (no
// estimates). The mapping is kept until the frame's addresses change.
// Worker thread only (not thread-safe).

#include <cstdint>
#include <vector>

#include "ballchain/io/frame_stream.hpp"

namespace ballchain::server {

class SensorMap {
 public:
  enum class Mapping { kNone, kByAddress, kByPosition };

  /// Per setup sensor.
  struct Sensor {
    int address = 0;               ///< the setup's I2C address
    int frame_index = -1;          ///< its index in the frame, -1 when unmapped
    int last_status = -1;          ///< sensor_status of the latest gathered frame, -1 before any (or unmapped)
    std::uint64_t frames_flagged = 0;  ///< gathered frames where its status was not 0
  };

  /// The setup's sensors, by their I2C addresses, in setup order.
  explicit SensorMap(std::vector<int> setup_addresses);

  /// Maps `frame`'s sensors (again only when its addresses changed since the
  /// previous call). Returns true when the mapping was made anew.
  bool update(const io::RawField& frame);
  Mapping mapping() const { return mapping_; }

  /// Setup sensor j's three channels from `frame` into q_T[3j..3j+2] (NaN
  /// when unmapped; the frame has NaN where a sample failed) and each
  /// sensor's status. Returns the frame's measurement time on the board
  /// clock: the mean end of conversion of the sensors used (mapped, status
  /// 0), or the frame's close when none is. Call update(frame) first.
  std::int64_t gather(const io::RawField& frame, double* q_T);

  const std::vector<Sensor>& sensors() const { return sensors_; }

 private:
  std::vector<Sensor> sensors_;
  std::vector<std::uint8_t> key_;  // frame addresses the mapping was made for
  bool have_key_ = false;
  Mapping mapping_ = Mapping::kNone;
};

}  // namespace ballchain::server
