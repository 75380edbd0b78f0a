// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// BoardClock: the board's clock (micros(), unwrapped: RawField::board_utime,
// sample_utime) mapped onto a host clock.
//
// Every DATA frame says when the board closed it (board time) and arrives at
// the host some time later (host time): host - board = offset + transport
// delay, the delay being at least the bytes' time on the wire and never
// negative. The minimum of (host arrival - board close) over recent frames
// is therefore the offset plus the smallest delay seen, and host time of a
// board instant = board time + that minimum. "Recent": the minimum over the
// current and the previous window of kWindow_us of board time, so the
// mapping follows a board clock that drifts against the host's (a ceramic
// resonator: ~0.1 %, 1 ms a second; simavr falling behind real time) within
// two windows, either way, instead of keeping the offset of the first second
// for ever. Reset when the board's clock restarts (reconnect, board reset).
//
// Plain value type, no allocation; one thread.

#include <algorithm>
#include <cstdint>

namespace ballchain::io {

class BoardClock {
 public:
  /// Board time per window of the running minimum, us.
  static constexpr std::int64_t kWindow_us = 1000000;

  /// Forgets the mapping (a new connection or a board reset).
  void reset() { valid_ = false; }
  /// A frame the board closed at `board_us` arrived at `host_us`.
  void observe(std::int64_t host_us, std::int64_t board_us) {
    const std::int64_t d = host_us - board_us;
    if (!valid_) {
      valid_ = true;
      window_start_us_ = board_us;
      current_min_ = previous_min_ = d;
    } else if (board_us - window_start_us_ >= kWindow_us || board_us < window_start_us_) {
      window_start_us_ = board_us;
      previous_min_ = current_min_;
      current_min_ = d;
    } else if (d < current_min_) {
      current_min_ = d;
    }
  }
  bool valid() const { return valid_; }
  /// min(host arrival - board close) over the last one to two windows, us
  /// (0 before the first frame).
  std::int64_t offset_us() const { return valid_ ? std::min(current_min_, previous_min_) : 0; }
  /// Host time of a board instant, us.
  std::int64_t to_host_us(std::int64_t board_us) const { return board_us + offset_us(); }

 private:
  bool valid_ = false;
  std::int64_t window_start_us_ = 0;
  std::int64_t current_min_ = 0, previous_min_ = 0;
};

}  // namespace ballchain::io
