// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// FrameRing: the bounded queue from the reader thread (serial or LCM input)
// to the worker thread (estimate, publish). The reader never waits on the
// worker: when the ring is full it overwrites the oldest frame and counts it
// (status_t.frames_dropped includes those). The worker takes everything
// queued at once, oldest first.

#include <array>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <mutex>

#include "ballchain/io/frame_stream.hpp"

namespace ballchain::server {

/// A frame queued for the worker: the converted frame plus the board-to-host
/// clock mapping in force when it arrived.
struct QueuedFrame {
  io::RawField raw;
  /// Host steady clock (us) of a board instant = board us + this.
  std::int64_t board_to_steady_us = 0;
  /// The board's clock did not advance at this frame (a time fault): its
  /// sample times are meaningless, the host stamps it with its arrival.
  bool board_clock_stalled = false;
};

class FrameRing {
 public:
  static constexpr std::size_t kCapacity = 256;
  using Batch = std::array<QueuedFrame, kCapacity>;

  /// Queues `frame`; a full ring loses its oldest entry (counted in drops()).
  void push(const QueuedFrame& frame);
  /// Waits up to `timeout` for a frame or close(), then moves every queued
  /// frame into `out`, oldest first, and returns how many. `*closed` says
  /// whether close() was called (frames queued before it are still returned).
  std::size_t take_all(Batch& out, std::chrono::milliseconds timeout, bool* closed);
  /// The reader is done: wakes the worker.
  void close();
  /// Frames overwritten because the ring was full, since start.
  std::uint64_t drops() const;

 private:
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  Batch ring_;
  std::size_t head_ = 0, count_ = 0;  // oldest entry, entries queued
  std::uint64_t drops_ = 0;
  bool closed_ = false;
};

}  // namespace ballchain::server
