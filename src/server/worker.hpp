// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The server's worker: estimates the frames the reader queued, in order,
// and publishes SHAPE (and SHAPE_FRAME, RAW) and STATUS (private to
// ballchain::server).

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "ballchain/lcm/convert.hpp"
#include "ballchain/server/frame_ring.hpp"
#include "ballchain/server/latency_stats.hpp"
#include "ballchain/server/log.hpp"
#include "ballchain/server/sensor_map.hpp"
#include "ballchain/server/server.hpp"
#include "frame_estimator.hpp"
#include "reader.hpp"

namespace ballchain::server::detail {

class Worker {
 public:
  /// What the worker counted; read by Server::totals().
  struct Totals {
    std::uint64_t estimates = 0, skipped = 0, raw_published = 0, converged = 0, not_converged = 0;
  };

  Worker(const Setup& setup, const ServerOptions& options, ::lcm::LCM& lcm, const lcm::Channels& channels,
         RateLimitedLog& log, FrameRing& ring, const SharedCounts& counts);

  /// The worker thread: estimates every frame of the ring while it is
  /// fresh, until the ring is closed and empty. `republish_raw`: frames
  /// from the serial device go out on RAW too (LCM input is on LCM already).
  void run(bool republish_raw);
  /// Estimates one frame and publishes SHAPE (and SHAPE_FRAME).
  void estimate_and_publish(const QueuedFrame& frame);
  /// Publishes STATUS: the source's counts and the rates since the last one.
  void publish_status(std::int64_t now_ns);

  Totals totals() const;
  LatencyStats::Run latency() const { return latency_.snapshot(); }

 private:
  std::string source_name() const;

  const Setup& setup_;
  const ServerOptions& options_;
  ::lcm::LCM& lcm_;
  const lcm::Channels& channels_;
  RateLimitedLog& log_;
  FrameRing& ring_;
  const SharedCounts& counts_;
  LatencyStats latency_;

  std::unique_ptr<FrameEstimator> estimator_;  // what SHAPE carries
  std::unique_ptr<FrameEstimator> per_frame_;  // SHAPE_FRAME, when asked for beside the filter
  std::vector<double> q_T_;
  FrameRing::Batch batch_;
  SensorMap sensor_map_;
  mutable std::mutex totals_mutex_;
  Totals totals_;
  std::uint64_t status_frames_ok_ = 0, status_estimates_ = 0;
  std::int64_t status_last_ns_ = 0;
};

}  // namespace ballchain::server::detail
