#pragma once
// BoardClock: the board's clock (micros(), unwrapped: RawField::board_utime,
// sample_utime) mapped onto a host clock.
//
// Every DATA frame says when the board closed it (board time) and arrives at
// the host some time later (host time): host - board = offset + transport
// delay, the delay being at least the bytes' time on the wire and never
// negative. The running minimum of (host arrival - board close) over a
// connection is therefore the offset plus the smallest delay seen, and
// host time of a board instant = board time + that minimum. The minimum only
// falls, so it converges on the fastest frame; it is reset when the board's
// clock restarts (reconnect, board reset). It does not follow clock drift
// that makes host - board grow (a board clock running slow): over a long
// connection such a board's mapped times fall behind by the drift.
//
// Plain value type, no allocation; one thread.

#include <cstdint>

namespace ballchain::io {

class BoardClock {
 public:
  /// Forgets the mapping (a new connection or a board reset).
  void reset() { valid_ = false; }
  /// A frame the board closed at `board_us` arrived at `host_us`.
  void observe(std::int64_t host_us, std::int64_t board_us) {
    const std::int64_t d = host_us - board_us;
    if (!valid_ || d < offset_us_) offset_us_ = d;
    valid_ = true;
  }
  bool valid() const { return valid_; }
  /// min(host arrival - board close) so far, us (0 before the first frame).
  std::int64_t offset_us() const { return valid_ ? offset_us_ : 0; }
  /// Host time of a board instant, us.
  std::int64_t to_host_us(std::int64_t board_us) const { return board_us + offset_us(); }

 private:
  bool valid_ = false;
  std::int64_t offset_us_ = 0;
};

}  // namespace ballchain::io
