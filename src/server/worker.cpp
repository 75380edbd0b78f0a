// SPDX-License-Identifier: BSD-3-Clause
#include "worker.hpp"

#include <algorithm>
#include <chrono>

namespace ballchain::server::detail {

using lcm::kSourceFilter;
using lcm::steady_ns;
using lcm::to_message;
using lcm::usable;
using lcm::wall_utime;

Worker::Worker(const Setup& setup, const ServerOptions& options, ::lcm::LCM& lcm, const lcm::Channels& channels,
               RateLimitedLog& log, FrameRing& ring, const SharedCounts& counts)
    : setup_(setup),
      options_(options),
      lcm_(lcm),
      channels_(channels),
      log_(log),
      ring_(ring),
      counts_(counts),
      estimator_(std::make_unique<FrameEstimator>(setup, options.estimator == EstimatorKind::kFilter)),
      per_frame_(options.per_frame_channel && options.estimator == EstimatorKind::kFilter
                     ? std::make_unique<FrameEstimator>(setup, false)
                     : nullptr),
      q_T_(static_cast<std::size_t>(setup.num_channels())),
      sensor_map_(setup_addresses(setup)) {}

std::string Worker::source_name() const {
  if (!options_.replay_log.empty()) return options_.replay_log;
  if (!options_.lcm_input.empty()) return "lcm:" + options_.lcm_input;
  return options_.device;
}

Worker::Totals Worker::totals() const {
  std::lock_guard<std::mutex> lock(totals_mutex_);
  return totals_;
}

void Worker::estimate_and_publish(const QueuedFrame& frame) {
  const io::RawField& f = frame.raw;
  if (sensor_map_.update(f) && sensor_map_.mapping() == SensorMap::Mapping::kNone) {
    log_.print("sensor-map", "the board sends " + std::to_string(f.num_sensors) + " sensors but the setup has " +
                                std::to_string(setup_.num_sensors()) + " (addresses differ too): no estimates");
  }
  // The sensors used (mapped, status 0; saturated and failed samples are
  // NaN and dropped) give the frame's measurement time: their mean end of
  // conversion on the board clock.
  const std::int64_t board_us = sensor_map_.gather(f, q_T_.data());
  const std::int64_t sample_steady_us = board_us + frame.board_to_steady_us;
  EstimatorFrame input;
  input.q_T = q_T_.data();
  input.sample_time_s = static_cast<double>(sample_steady_us) * 1e-6;
  input.seq = f.seq;
  shape_t msg;
  const EstimateStatus status = estimator_->estimate(input, msg);
  // Host epoch of the measurement: the steady time shifted by the
  // wall-minus-steady difference at the frame's arrival (a stalled board
  // clock: the arrival itself).
  const std::int64_t stamp_steady_us = frame.board_clock_stalled ? f.arrival_ns / 1000 : sample_steady_us;
  const std::int64_t sample_epoch_us = stamp_steady_us + (f.host_utime - f.arrival_ns / 1000);
  auto stamp = [&](shape_t& m) {
    m.utime = sample_epoch_us;
    m.seq = static_cast<std::int32_t>(f.seq);
    const std::int64_t latency_raw_us = steady_ns() / 1000 - stamp_steady_us;
    m.latency_us = static_cast<std::int32_t>(std::min<std::int64_t>(latency_raw_us, 1 << 30));
  };
  stamp(msg);
  lcm_.publish(channels_.shape, &msg);
  if (per_frame_) {
    shape_t frame_msg;
    per_frame_->estimate(input, frame_msg);
    stamp(frame_msg);
    lcm_.publish(channels_.shape_frame, &frame_msg);
  }
  // latency until the publish call returned (what a subscriber can see)
  latency_.record(steady_ns() / 1000 - stamp_steady_us);
  std::lock_guard<std::mutex> lock(totals_mutex_);
  ++totals_.estimates;
  if (usable(msg)) {
    ++totals_.converged;
  } else {
    ++totals_.not_converged;
    // The estimate's status (model_mismatch, no_signal, ...), and for the
    // filter what it did with the frame.
    const std::string what =
        std::string(to_string(status)) +
        (msg.source == kSourceFilter
             ? std::string(" (filter ") + to_string(static_cast<FilterStatus>(msg.filter_status)) + ")"
             : std::string());
    log_.print(std::string("estimate-") + what, std::string("estimate of frame ") + std::to_string(f.seq) + ": " + what);
  }
}

void Worker::publish_status(std::int64_t now_ns) {
  status_t msg;
  msg.utime = wall_utime();
  msg.device = source_name();
  const std::uint64_t drops = ring_.drops();
  const SourceCounts source = counts_.get();
  const io::StreamStats& s = source.stream;
  msg.device_connected = source.connected;
  msg.protocol_errors = static_cast<std::int64_t>(source.protocol_errors);
  msg.time_faults = static_cast<std::int64_t>(source.time_faults);
  msg.frames_malformed = static_cast<std::int64_t>(s.frames_malformed);
  msg.frames_unknown = static_cast<std::int64_t>(s.other_frames);
  msg.info_frames = static_cast<std::int64_t>(s.info_frames);
  msg.error_frames = static_cast<std::int64_t>(s.error_frames);
  msg.board_resets = static_cast<std::int64_t>(s.board_resets);
  msg.frames_ok = static_cast<std::int64_t>(s.frames_ok);
  msg.frames_rejected = static_cast<std::int64_t>(s.frames_rejected());
  msg.frames_bad_crc = static_cast<std::int64_t>(s.frames_bad_crc);

  msg.frames_dropped = static_cast<std::int64_t>(s.frames_dropped + drops);
  msg.bytes_discarded = static_cast<std::int64_t>(s.bytes_discarded);
  msg.samples_saturated = static_cast<std::int64_t>(s.samples_saturated);
  msg.samples_bad_time = static_cast<std::int64_t>(s.samples_bad_time);
  const double dt = status_last_ns_ > 0 ? (now_ns - status_last_ns_) * 1e-9 : 0.0;
  std::uint64_t est;
  {
    std::lock_guard<std::mutex> lock(totals_mutex_);
    est = totals_.estimates;
  }
  msg.frame_rate_hz = dt > 0 ? (s.frames_ok - status_frames_ok_) / dt : 0.0;
  msg.estimate_rate_hz = dt > 0 ? (est - status_estimates_) / dt : 0.0;
  const LatencyStats::Window w = latency_.take_window();
  msg.latency_p50_us = w.p50_us;
  msg.latency_max_us = w.max_us;
  status_frames_ok_ = s.frames_ok;
  status_estimates_ = est;
  status_last_ns_ = now_ns;
  lcm_.publish(channels_.status, &msg);
}

void Worker::run(bool republish_raw) {
  const std::int64_t period_ns = static_cast<std::int64_t>(options_.status_period_s * 1e9);
  std::int64_t next_status_ns = steady_ns();
  for (;;) {
    bool done = false;
    const std::size_t n = ring_.take_all(batch_, std::chrono::milliseconds(20), &done);
    // Every queued frame is estimated in order while it is fresh; a frame
    // older than the backlog budget is skipped (counted) so the estimator
    // catches up with the newest, which is always estimated.
    std::uint64_t skipped_now = 0;
    for (std::size_t i = 0; i < n; ++i) {
      if (i + 1 == n || steady_ns() - batch_[i].raw.arrival_ns < options_.max_backlog_us * 1000) {
        estimate_and_publish(batch_[i]);
      } else {
        ++skipped_now;
      }
      if (republish_raw) {
        const raw_field_t raw = to_message(batch_[i].raw);
        lcm_.publish(channels_.raw, &raw);
      }
    }
    if (n > 0) {
      std::lock_guard<std::mutex> lock(totals_mutex_);
      totals_.skipped += skipped_now;
      if (republish_raw) totals_.raw_published += n;
    }
    const std::int64_t now = steady_ns();
    if (now >= next_status_ns) {
      publish_status(now);
      next_status_ns = std::max(next_status_ns + period_ns, now + period_ns / 2);
    }
    if (done && n == 0) {
      publish_status(steady_ns());
      return;
    }
  }
}

}  // namespace ballchain::server::detail
