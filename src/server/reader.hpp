// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The server's readers and what they share with the worker (private to
// ballchain::server). A reader turns its source into frames: the serial
// reader (serial_reader.cpp: the board's byte stream, the clock mapping and
// the settings handshake) and the LCM input (lcm_reader.cpp) push them into
// the ring for the worker thread; the replay (log_replay.cpp) hands them to
// the worker in its own thread, paced by the log.

#include <atomic>
#include <cstdint>
#include <mutex>
#include <vector>

#include "ballchain/io/frame_stream.hpp"
#include "ballchain/io/serial_port.hpp"
#include "ballchain/server/frame_ring.hpp"
#include "ballchain/server/log.hpp"
#include "ballchain/server/server.hpp"
#include "ballchain/setup.hpp"

namespace lcm {
class LCM;
}

namespace ballchain::server::detail {

class Worker;

/// What a reader counts about its source, for STATUS and Server::totals().
struct SourceCounts {
  /// The serial reader's FrameStream statistics; the replay and the LCM
  /// input keep their own counts of good and malformed frames in it.
  io::StreamStats stream;
  bool connected = false;
  std::uint64_t reconnects = 0;
  /// ERROR frames about an address the setup lacks (the reader counts them:
  /// the io layer does not know the setup).
  std::uint64_t protocol_errors = 0;
  /// DATA frames whose board clock did not advance (board_clock_stalled).
  std::uint64_t time_faults = 0;
};

/// SourceCounts under a mutex: the reader writes, the worker and totals() read.
class SharedCounts {
 public:
  SourceCounts get() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return counts_;
  }
  /// Runs f(SourceCounts&) under the lock; returns what f returns.
  template <typename F>
  auto update(F&& f) {
    std::lock_guard<std::mutex> lock(mutex_);
    return f(counts_);
  }

 private:
  mutable std::mutex mutex_;
  SourceCounts counts_;
};

/// What every reader works with.
struct ReaderContext {
  const Setup& setup;
  const ServerOptions& options;
  RateLimitedLog& log;
  FrameRing& ring;
  SharedCounts& counts;
};

/// The setup's sensors' I2C addresses, in setup order.
std::vector<int> setup_addresses(const Setup& setup);

/// Reads the board on `port` (open) into the ring until `stop`, reopening
/// the device when it goes away.
void read_serial(io::SerialPort& port, const ReaderContext& context, const std::atomic<bool>& stop);
/// Reads raw_field_t from options.lcm_input into the ring until `stop`.
void read_lcm(::lcm::LCM& lcm, const ReaderContext& context, const std::atomic<bool>& stop);
/// Re-estimates the raw_field_t events of options.replay_log with `worker`,
/// in this thread. Returns the exit code (1: a log it cannot replay, said why).
int replay_log(const ReaderContext& context, Worker& worker, const std::atomic<bool>& stop);

}  // namespace ballchain::server::detail
