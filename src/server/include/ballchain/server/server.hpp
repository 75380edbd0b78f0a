// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Server: the engine of the ballchain_server daemon (docs/host.md).
//
//   serial device --reader thread--> FrameStream --FrameRing--> worker thread
//   (or LCM raw_field_t, --lcm-input)                           filter.update(q, t) -> SHAPE
//                                                               (track() -> SHAPE_FRAME, optional)
//                                                               RAW for every serial frame
//                                                               STATUS once a second
//
// The reader thread only reads, decodes and converts; it hands each data
// frame to the worker through a bounded ring (frame_ring.hpp) and never
// waits on estimating or publishing. The worker takes everything queued and
// estimates the frames in order while they are fresh; a frame older than
// max_backlog_us is skipped (counted) so the estimator catches up with the
// newest. When the ring is full the reader overwrites the oldest entry
// (counted as dropped). Unplug: the reader closes the port, reports
// device_connected = false and reopens it every reconnect_interval_ms until
// it is back.
//
// Time: the board's clock is mapped to the host's with the minimum of (host
// arrival - board frame close) over the last 1-2 s of board time
// (io::BoardClock: follows drift; reset at reconnect and board reset).
// shape_t.utime is the host-epoch time of the mean end of conversion of the
// samples used; latency_us and the latency figures (latency_stats.hpp) run
// from there to publication.
//
// Settings: when the setup names sensor settings, the reader sends
// CMD_SET_SETTINGS with the board's first frame after connecting and after a
// board reset, checks the INFO that answers (or an ERROR BAD_SETTINGS), says
// which sensor differs and how, and retries a few times.
//
// Every line goes to options.log (log.hpp), problems rate-limited per kind.
// Depends on ballchain::core, ballchain::io and ballchain::lcm.

#include <lcm/lcm-cpp.hpp>

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>

#include "ballchain/lcm/convert.hpp"
#include "ballchain/option_rules.hpp"
#include "ballchain/server/log.hpp"
#include "ballchain/setup.hpp"

namespace ballchain::server {

/// What SHAPE carries.
enum class EstimatorKind {
  kFilter,   ///< the tracking filter (ShapeFilter) on the samples' times
  kPerFrame  ///< the per-frame estimator (ShapeEstimator::track)
};

/// The longest a replay waits for the next event: a jump in the log's
/// timestamps (10^15 us) must not hang the replay.
inline constexpr double kMaxReplayPauseS = 1.0;

/// A board clock that advances less than this per DATA frame is stalled
/// (frozen): no board delivers frames 10 us apart (the MLX90393 needs
/// ~2 ms per conversion, ballchain_sim runs at most 20 kHz, 50 us).
inline constexpr std::int64_t kMinBoardAdvance_us = 10;

/// The channel replays read unless told otherwise: what a live server with
/// the default prefix publishes (and `lcm-logger -c BALLCHAIN_RAW` records).
inline constexpr const char* kDefaultRawChannel = "BALLCHAIN_RAW";

struct ServerOptions {
  EstimatorKind estimator = EstimatorKind::kFilter;
  /// With the filter on SHAPE, also publish the per-frame estimate on
  /// prefix + "SHAPE_FRAME".
  bool per_frame_channel = false;
  std::string device;               ///< serial device path
  int baud = 1000000;
  /// The output channels: prefix + "RAW", "SHAPE", "SHAPE_FRAME", "STATUS".
  /// It never renames an input (replay_channel, lcm_input).
  std::string channel_prefix = "BALLCHAIN_";
  double status_period_s = 1.0;
  int reconnect_interval_ms = 500;
  /// When not empty, re-estimate the raw_field_t events on replay_channel of
  /// this lcm-logger file instead of reading a device.
  std::string replay_log;
  std::string replay_channel = kDefaultRawChannel;
  /// Replay pace: 1 = as recorded, 2 = twice as fast, 0 = as fast as possible.
  double replay_speed = 1.0;
  /// When not empty (and no replay_log), take raw_field_t from this LCM
  /// channel instead of a device (e.g. fed by lcm-logplayer); RAW is then not
  /// republished.
  std::string lcm_input;
  /// A queued frame older than this when the worker reaches it is skipped
  /// (the estimator catches up with the newest instead), microseconds.
  std::int64_t max_backlog_us = 5000;
  /// Where the engine's lines go (empty: stderr_sink()).
  LogSink log = stderr_sink();

  /// True when every option is in range; otherwise false and *error says
  /// "server.KEY: must be ..., got VALUE" (OptionRules). Server's
  /// constructor throws std::invalid_argument with it.
  bool IsValid(std::string* error = nullptr) const {
    OptionRules r("server");
    r.positive("baud", baud);
    r.require(lcm::Channels::prefix_fits(channel_prefix), "channel_prefix",
              "at most " + std::to_string(lcm::Channels::kMaxPrefixLength) + " characters", channel_prefix);
    r.require(status_period_s > 0.0 && std::isfinite(status_period_s), "status_period_s", "positive and finite",
              status_period_s);
    r.at_least("reconnect_interval_ms", reconnect_interval_ms, 1);
    r.require(replay_speed >= 0.0 && std::isfinite(replay_speed), "replay_speed",
              "at least 0 and finite (0: as fast as possible)", replay_speed);
    r.require(max_backlog_us >= 0, "max_backlog_us", "at least 0", max_backlog_us);
    return r.ok(error);
  }
};

/// Totals of a run (also the summary line at exit).
struct ServerTotals {
  std::uint64_t frames_ok = 0;
  /// Frames the decoder refused: bad CRC, impossible length, another
  /// protocol version (frames_bad_crc is the first of those alone).
  std::uint64_t frames_rejected = 0, frames_bad_crc = 0;
  /// Good CRC, but the payload did not parse (replay: events skipped as
  /// undecodable or inconsistent).
  std::uint64_t frames_malformed = 0;
  /// Good frames of an unknown type; INFO and ERROR frames; ERROR frames
  /// about an address the setup lacks; board restarts (a backward or huge
  /// sequence jump).
  std::uint64_t frames_unknown = 0, info_frames = 0, error_frames = 0, protocol_errors = 0, board_resets = 0;
  std::uint64_t frames_dropped = 0, bytes_discarded = 0;
  std::uint64_t sequence_gaps = 0, host_queue_drops = 0, estimates = 0, skipped = 0, reconnects = 0;
  std::uint64_t raw_published = 0, estimates_converged = 0, estimates_not_converged = 0;
  std::uint64_t samples_saturated = 0;  ///< sensor samples refused as saturated (status 6)
  /// Sensor samples refused for their time (status 8: sample_utime after
  /// the frame's close, or older than io::sample_age_limit_us()).
  std::uint64_t samples_bad_time = 0;
  /// DATA frames whose board clock did not advance (a frozen clock): stamped
  /// with their arrival time; the filter reports a time fault for them.
  std::uint64_t time_faults = 0;
  /// Measurement (mean end of conversion of the samples used, board clock
  /// mapped to host time) to the return of the SHAPE publish call.
  double latency_p50_us = 0, latency_p99_us = 0, latency_max_us = 0;
};

class Server {
 public:
  /// `lcm` must be good() and outlive the server.
  Server(const Setup& setup, ServerOptions options, ::lcm::LCM& lcm);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  /// Runs until `stop` becomes true (or the replay ends). Returns the exit
  /// code: 0 after a clean stop or a replay of at least one frame; 1 (one
  /// line to the log says why) when the device cannot be opened at start,
  /// the replay log is unreadable, is not an lcm log at all, or has no
  /// raw_field_t on replay_channel, or the LCM input cannot be subscribed.
  /// A replay skips (and counts) malformed events, never sleeps more than
  /// kMaxReplayPauseS for a gap in the log's times, and stops within
  /// 50 ms of `stop`.
  int run(const std::atomic<bool>& stop);

  ServerTotals totals() const;
  /// One line: the totals, as printed at exit.
  std::string summary_line() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ballchain::server
