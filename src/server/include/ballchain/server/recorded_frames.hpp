// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Recorded raw_field_t (an event of a replayed log, or a message of the LCM
// input) -> frames for the estimator, held to what the serial path
// guarantees: at most io::kMaxSensors sensors, and a sample whose status is
// not 0 (or whose field is not finite) is NaN, never a reading. Events that
// do not decode or are inconsistent (num_sensors -1, times beyond 2^56 us)
// are refused, not fatal.
//
// The clocks are mapped as live: the running minimum of (host receive -
// board close) over the stream, restarted when the board clock went back (a
// board reset). The recorded age of each measurement at its arrival is kept:
// its steady time is now - (utime - sample time).

#include <cstdint>
#include <vector>

#include "ballchain/io/board_clock.hpp"
#include "ballchain/server/frame_ring.hpp"

namespace ballchain::server {

class RecordedFrames {
 public:
  enum class Result {
    kFrame,        ///< `out` holds the frame
    kUndecodable,  ///< not a raw_field_t (another type, or before protocol 2)
    kMalformed,    ///< a raw_field_t that is inconsistent (sizes, num_sensors)
  };

  /// `addresses`: the setup's sensors' I2C addresses, in order; they stand
  /// in for the ones raw_field_t does not carry.
  explicit RecordedFrames(std::vector<int> addresses);

  /// The LCM-encoded raw_field_t in `data` as it arrives now (steady clock
  /// `arrival_ns`). Never throws.
  Result convert(const void* data, int size, std::int64_t arrival_ns, QueuedFrame* out);

  /// Samples of the converted frames refused as saturated (status 6).
  std::uint64_t samples_saturated() const { return saturated_; }

 private:
  std::vector<int> addresses_;
  io::BoardClock clock_;
  bool have_board_ = false;
  std::int64_t last_board_utime_ = 0;
  std::uint64_t saturated_ = 0;
};

}  // namespace ballchain::server
