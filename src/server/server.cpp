// SPDX-License-Identifier: BSD-3-Clause
// Server: reader thread (serial or LCM -> frames) and worker thread
// (estimate, publish). See server.hpp for the contract.
#include "ballchain/server/server.hpp"

#include <algorithm>
#include <chrono>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <sys/stat.h>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <thread>
#include <vector>

#include "ballchain/io/board_clock.hpp"
#include "ballchain/io/frame_stream.hpp"
#include "ballchain/io/serial_port.hpp"
#include "ballchain/lcm/convert.hpp"
#include "ballchain/server/frame_ring.hpp"
#include "ballchain/server/latency_stats.hpp"
#include "ballchain/server/recorded_frames.hpp"
#include "ballchain/server/sensor_map.hpp"
#include "ballchain/any_estimator.hpp"

namespace ballchain::server {
// The message adapters (Impl has a member named lcm, so name them here).
using lcm::Channels;
using lcm::kSourceFilter;
using lcm::steady_ns;
using lcm::to_message;
using lcm::usable;
using lcm::wall_utime;

namespace {

struct EstimatorFrame {
  const double* q_T = nullptr;  ///< 3 m channels, sensor frames, tesla; NaN = dropped (missing, saturated)
  /// When the field was measured: the mean end of conversion of the samples
  /// used, board clock mapped to the host's steady clock, seconds (for a
  /// temporal filter; the single-frame estimator does not use it).
  double sample_time_s = 0.0;
  std::uint32_t seq = 0;
};

/// The per-frame estimator or the tracking filter of the setup's shape
/// model (AnyShapeEstimator / AnyShapeFilter), each giving a SHAPE message.
class FrameEstimator {
 public:
  FrameEstimator(const Setup& setup, bool filter) {
    if (filter) {
      filter_.emplace(rig_model(setup));
    } else {
      estimator_.emplace(rig_model(setup));
    }
  }
  /// Estimates the frame; `out` is the message (utime, seq, latency unset).
  /// The filter steps on the samples' times (frame.sample_time_s).
  EstimateStatus estimate(const EstimatorFrame& frame, shape_t& out) {
    const int n = filter_ ? filter_->num_channels() : estimator_->num_channels();
    const Eigen::Map<const Eigen::VectorXd> q(frame.q_T, n);
    if (filter_) {
      const FilterEstimate e = filter_->update(q, frame.sample_time_s);
      out = to_message(e, 0, 0, 0);
      return e.shape.status;
    }
    const ShapeEstimate e = estimator_->track(q);
    out = to_message(e, 0, 0, 0);
    return e.status;
  }

 private:
  std::optional<AnyShapeEstimator> estimator_;
  std::optional<AnyShapeFilter> filter_;
};

const char* sensor_status_name(int status) {
  switch (status) {
    case BALLCHAIN_SENSOR_MISSING: return "missing (address not acknowledged)";
    case BALLCHAIN_SENSOR_BUS_ERROR: return "bus error or timeout";
    case BALLCHAIN_SENSOR_DEVICE_ERROR: return "device error (status byte ERROR)";
    case BALLCHAIN_SENSOR_CONFIG_ERROR: return "configuration error (register read-back mismatch)";
    case io::kSensorUnsupportedSettings: return "unsupported settings (HALLCONF is not 0xC)";
    case BALLCHAIN_SENSOR_SATURATED: return "saturated (an axis at the limit of its counts: the field is beyond its GAIN_SEL/RES range)";
    case BALLCHAIN_SENSOR_NO_SAMPLE: return "no sample (no conversion finished in time for the frame)";
    case io::kSensorBadSampleTime: return "sample time outside its frame (sample_utime after the frame's close or several conversion periods before it: a board clock or firmware fault)";
    default: return "unknown status";
  }
}

const char* error_code_name(int code) {
  switch (code) {
    case BALLCHAIN_ERROR_NACK: return "address not acknowledged";
    case BALLCHAIN_ERROR_TIMEOUT: return "I2C timeout";
    case BALLCHAIN_ERROR_BUS: return "I2C bus error";
    case BALLCHAIN_ERROR_STATUS: return "status byte ERROR";
    case BALLCHAIN_ERROR_CONFIG_VERIFY: return "register read-back mismatch";
    case BALLCHAIN_ERROR_RECOVERED: return "recovered";
    case BALLCHAIN_ERROR_BAD_SETTINGS: return "settings refused";
    case BALLCHAIN_ERROR_BUS_CLEARED: return "I2C bus cleared (SDA was held low)";
    default: return "unknown error";
  }
}

std::string hex2(int v) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "0x%02X", v & 0xFF);
  return buf;
}

/// The wire form of a setup sensor's settings.
ballchain_wire_settings_t to_wire(const SensorSettings& s, int address) {
  ballchain_wire_settings_t w{};
  w.address = static_cast<std::uint8_t>(address);
  w.gain_sel = static_cast<std::uint8_t>(s.gain_sel);
  w.hallconf = static_cast<std::uint8_t>(s.hallconf);
  w.res_x = static_cast<std::uint8_t>(s.res[0]);
  w.res_y = static_cast<std::uint8_t>(s.res[1]);
  w.res_z = static_cast<std::uint8_t>(s.res[2]);
  w.osr = static_cast<std::uint8_t>(s.osr);
  w.dig_filt = static_cast<std::uint8_t>(s.dig_filt);
  return w;
}

bool same_settings(const ballchain_wire_settings_t& a, const ballchain_wire_settings_t& b) {
  return a.gain_sel == b.gain_sel && a.hallconf == b.hallconf && a.res_x == b.res_x && a.res_y == b.res_y &&
         a.res_z == b.res_z && a.osr == b.osr && a.dig_filt == b.dig_filt;
}

std::string describe(const ballchain_wire_settings_t& s) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "GAIN_SEL %d, HALLCONF 0x%X, RES %d/%d/%d, OSR %d, DIG_FILT %d", s.gain_sel,
                s.hallconf, s.res_x, s.res_y, s.res_z, s.osr, s.dig_filt);
  return buf;
}

/// "OSR 0 (setup 1), DIG_FILT 2 (setup 3)": the fields of `in_force` that
/// differ from `wanted`.
std::string differences(const ballchain_wire_settings_t& in_force, const ballchain_wire_settings_t& wanted) {
  std::string out;
  auto field = [&](const char* name, int have, int want, bool hex = false) {
    if (have == want) return;
    char buf[64];
    if (hex) {
      std::snprintf(buf, sizeof buf, "%s 0x%X (setup 0x%X)", name, have, want);
    } else {
      std::snprintf(buf, sizeof buf, "%s %d (setup %d)", name, have, want);
    }
    out += (out.empty() ? "" : ", ") + std::string(buf);
  };
  field("GAIN_SEL", in_force.gain_sel, wanted.gain_sel);
  field("HALLCONF", in_force.hallconf, wanted.hallconf, true);
  field("RES_X", in_force.res_x, wanted.res_x);
  field("RES_Y", in_force.res_y, wanted.res_y);
  field("RES_Z", in_force.res_z, wanted.res_z);
  field("OSR", in_force.osr, wanted.osr);
  field("DIG_FILT", in_force.dig_filt, wanted.dig_filt);
  return out;
}

/// Sends the setup's sensor settings to the board (CMD_SET_SETTINGS) when a
/// connection starts or the board resets, checks the INFO that answers
/// (or an ERROR BAD_SETTINGS) and retries a few times. Reader thread only.
class SettingsSync {
 public:
  static constexpr int kMaxAttempts = 4;                // the first send and three retries
  static constexpr std::int64_t kAnswerNs = 500000000;  // an attempt's answers are judged after this long

  SettingsSync(const Setup& setup, RateLimitedLog& log) : log_(log) {
    bool all = true;
    for (int j = 0; j < setup.num_sensors(); ++j) {
      const SensorSpec& s = setup.sensors[j];
      if (!s.settings) {
        all = false;
        continue;
      }
      wanted_.push_back({to_wire(*s.settings, s.i2c_address), s.name});
    }
    if (wanted_.empty()) return;
    bool equal = all;
    for (const Wanted& w : wanted_) equal = equal && same_settings(w.settings, wanted_.front().settings);
    if (equal) {
      ballchain_wire_settings_t every = wanted_.front().settings;
      every.address = 0;
      commands_.push_back(every);
    } else {
      for (const Wanted& w : wanted_) commands_.push_back(w.settings);
    }
  }

  bool active() const { return !wanted_.empty(); }

  /// A new connection: the settings go out with the board's next frame (a
  /// board that resets when its port opens is still booting now and would
  /// not hear them), with kMaxAttempts attempts.
  void start() {
    if (!active()) return;
    attempts_ = 0;
    resets_after_command_ = 0;
    state_ = kArmed;
  }

  /// The board restarted: its settings are the defaults again, so they go
  /// out again, but the attempts count on since the last success. A board
  /// that restarts while a command awaits its answer is counted: one that
  /// does so after every command gets kMaxAttempts of them, then up.
  void on_board_reset() {
    if (!active() || state_ == kGaveUp) return;
    if (state_ == kWaiting) ++resets_after_command_;
    if (attempts_ >= kMaxAttempts) {
      give_up();
      return;
    }
    state_ = kArmed;
  }

  /// A DATA frame: after the board confirmed the settings, the first
  /// converted sample of each sensor must carry them too (a board whose INFO
  /// says one thing and whose samples another is not believed).
  void on_data(const io::FrameStream& stream) {
    if (state_ != kDone || data_checked_.size() == wanted_.size()) return;
    for (const Wanted& w : wanted_) {
      if (std::find(data_checked_.begin(), data_checked_.end(), w.settings.address) != data_checked_.end()) continue;
      ballchain_wire_settings_t have{};
      if (!stream.sample_settings(w.settings.address, &have)) continue;  // no conversion of it in this frame
      data_checked_.push_back(w.settings.address);
      if (same_settings(have, w.settings)) continue;
      log_.print("settings-data-" + std::to_string(w.settings.address),
                 "sensor " + hex2(w.settings.address) + " (" + w.name +
                     "): its samples carry other settings than the board's INFO confirmed: " +
                     differences(have, w.settings) + " (counts are converted with the settings each sample carries)");
    }
  }

  /// Any good frame from the board: it is listening.
  void on_frame(io::SerialPort& port, std::int64_t now_ns) {
    if (state_ == kArmed) send(port, now_ns);
  }

  /// An INFO: success as soon as every sensor has the setup's settings;
  /// otherwise what differs is kept for the verdict at the deadline (with
  /// per-sensor commands every command is answered by its own INFO, and a
  /// periodic INFO may predate the commands).
  void on_info(const io::FrameStream& stream) {
    if (state_ != kWaiting) return;
    differ_.clear();
    for (const Wanted& w : wanted_) {
      ballchain_wire_settings_t have{};
      const std::string who = "sensor " + hex2(w.settings.address) + " (" + w.name + ")";
      const std::string key = "settings-" + std::to_string(w.settings.address);
      if (!stream.info_settings(w.settings.address, &have)) {
        differ_.push_back({w.settings.address, key, who + ": not in the board's INFO, so its settings cannot be set"});
      } else if (!same_settings(have, w.settings)) {
        differ_.push_back({w.settings.address, key,
                           who + ": settings in force differ from the setup: " + differences(have, w.settings)});
      }
    }
    if (differ_.empty()) {
      state_ = kDone;
      attempts_ = 0;
      resets_after_command_ = 0;
      data_checked_.clear();
      log_.line("board confirms the setup's sensor settings (" + std::to_string(wanted_.size()) + " sensor" +
                (wanted_.size() == 1 ? "" : "s") + ", " + std::to_string(commands_.size()) + " command" +
                (commands_.size() == 1 ? "" : "s") + ")");
    }
  }

  /// An ERROR BAD_SETTINGS: that command was refused (the board keeps the
  /// old settings); the verdict comes at the deadline with the rest.
  void on_error(const ballchain_wire_error_t& e) {
    if (state_ != kWaiting || e.code != BALLCHAIN_ERROR_BAD_SETTINGS) return;
    std::string which = "every sensor";
    std::string settings = describe(commands_.front());
    for (const auto& c : commands_) {
      if (c.address != e.address || e.address == 0) continue;
      which = "sensor " + hex2(e.address);
      for (const Wanted& w : wanted_) {
        if (w.settings.address == e.address) which += " (" + w.name + ")";
      }
      settings = describe(c);
    }
    for (const auto& r : refused_) {
      if (r.address == e.address) return;  // already noted in this attempt
    }
    refused_.push_back({e.address, "settings-refused-" + std::to_string(e.address),
                        "board refused the settings for " + which + " (ERROR BAD_SETTINGS): " + settings +
                            "; it keeps its old settings"});
  }

  /// Every reader loop iteration: the verdict of an attempt at its deadline.
  void poll(io::SerialPort& port, std::int64_t now_ns) {
    if (state_ != kWaiting || now_ns - sent_ns_ < kAnswerNs) return;
    std::vector<Problem> problems = refused_;
    for (const Problem& d : differ_) {  // a refused sensor's old settings are no news
      bool refused = false;
      for (const Problem& r : refused_) refused = refused || r.address == 0 || r.address == d.address;
      if (!refused) problems.push_back(d);
    }
    if (problems.empty()) {  // no INFO and no ERROR since the commands
      problems.push_back({0, "settings-no-answer", "no INFO answered the settings command (CMD_SET_SETTINGS) within " +
                                                       std::to_string(kAnswerNs / 1000000) + " ms"});
    }
    const bool retry = attempts_ < kMaxAttempts;
    const std::string tail = retry ? "; retrying (attempt " + std::to_string(attempts_ + 1) + " of " +
                                         std::to_string(kMaxAttempts) + ")"
                                   : "; gave up after " + std::to_string(kMaxAttempts) +
                                         " attempts (counts are converted with the settings each sample carries)";
    for (const Problem& p : problems) log_.print(p.key + (retry ? "" : "-final"), p.line + tail);
    if (retry) {
      send(port, now_ns);
    } else {
      state_ = kGaveUp;
    }
  }


 private:
  struct Wanted {
    ballchain_wire_settings_t settings;
    std::string name;
  };
  enum State { kIdle, kArmed, kWaiting, kDone, kGaveUp };

  void give_up() {
    state_ = kGaveUp;
    const std::string n = std::to_string(resets_after_command_);
    log_.print("settings-board-resets",
               resets_after_command_ >= kMaxAttempts
                   ? "the board restarted after each of " + n +
                         " settings commands (CMD_SET_SETTINGS): no more are sent on this connection; estimating "
                         "with the settings the board delivers (each sample carries them)"
                   : "the board restarted " + n + " times while settings commands awaited their answer, " +
                         std::to_string(kMaxAttempts) +
                         " attempts in all: no more are sent on this connection; estimating with the settings "
                         "the board delivers");
  }

  void send(io::SerialPort& port, std::int64_t now_ns) {
    for (const ballchain_wire_settings_t& c : commands_) {
      std::uint8_t payload[BALLCHAIN_WIRE_SETTINGS_SIZE], frame[BALLCHAIN_WIRE_SETTINGS_SIZE + BALLCHAIN_WIRE_OVERHEAD];
      const std::size_t len = ballchain_wire_pack_settings(&c, payload, sizeof payload);
      const std::size_t n =
          ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS, payload, len, frame, sizeof frame);
      (void)port.write(frame, n, 10);
    }
    ++attempts_;
    sent_ns_ = now_ns;
    state_ = kWaiting;
    differ_.clear();
    refused_.clear();
  }

  RateLimitedLog& log_;
  std::vector<Wanted> wanted_;
  std::vector<ballchain_wire_settings_t> commands_;
  struct Problem {
    std::uint8_t address;  ///< the sensor (0: every sensor)
    std::string key;       ///< rate-limit key
    std::string line;
  };
  State state_ = kIdle;
  int attempts_ = 0;               // since the connection or the last success
  int resets_after_command_ = 0;   // board restarts while a command awaited its answer
  std::vector<std::uint8_t> data_checked_;  // sensors whose samples were compared after success
  std::int64_t sent_ns_ = 0;
  std::vector<Problem> differ_;   // per the newest INFO of this attempt
  std::vector<Problem> refused_;  // ERROR BAD_SETTINGS of this attempt
};

std::vector<int> setup_addresses(const Setup& setup) {
  std::vector<int> out;
  for (const SensorSpec& s : setup.sensors) out.push_back(s.i2c_address);
  return out;
}

}  // namespace

struct Server::Impl {
  Impl(const Setup& s, ServerOptions o, ::lcm::LCM& l)
      : setup(s),
        options(std::move(o)),
        lcm(l),
        channels(options.channel_prefix),
        log(options.log),
        estimator(std::make_unique<FrameEstimator>(s, options.estimator == EstimatorKind::kFilter)),
        per_frame(options.per_frame_channel && options.estimator == EstimatorKind::kFilter
                      ? std::make_unique<FrameEstimator>(s, false)
                      : nullptr),
        q_T(static_cast<std::size_t>(s.num_channels())),
        sensor_map(setup_addresses(s)) {}

  // --- shared between the threads ---------------------------------------
  Setup setup;
  ServerOptions options;
  ::lcm::LCM& lcm;
  Channels channels;
  RateLimitedLog log;
  FrameRing ring;
  LatencyStats latency;

  mutable std::mutex stats_mutex;
  io::StreamStats stream_stats;  // snapshot from the reader (replay, LCM input: their own counts)
  bool connected = false;
  std::uint64_t reconnects = 0;
  // ERROR frames about an address the setup lacks (the reader counts them:
  // the io layer does not know the setup).
  std::uint64_t protocol_errors = 0;
  std::uint64_t time_faults = 0;  // DATA frames whose board clock did not advance (board_clock_stalled)

  // --- worker only ---------------------------------------------------------
  std::unique_ptr<FrameEstimator> estimator;  // what SHAPE carries
  std::unique_ptr<FrameEstimator> per_frame;  // SHAPE_FRAME, when asked for beside the filter
  std::vector<double> q_T;
  FrameRing::Batch batch;
  SensorMap sensor_map;
  mutable std::mutex totals_mutex;  // worker's counters, read by totals()
  std::uint64_t estimates = 0, skipped = 0, raw_published = 0, converged = 0, not_converged = 0;
  std::uint64_t status_frames_ok = 0, status_estimates = 0;
  std::int64_t status_last_ns = 0;

  // ------------------------------------------------------------------------
  /// What STATUS calls the source.
  std::string source_name() const {
    if (!options.replay_log.empty()) return options.replay_log;
    if (!options.lcm_input.empty()) return "lcm:" + options.lcm_input;
    return options.device;
  }

  bool setup_has_address(int address) const {
    for (const SensorSpec& sensor : setup.sensors) {
      if (sensor.i2c_address == address) return true;
    }
    return false;
  }

  void publish_stats(const io::FrameStream& stream, bool is_connected) {
    std::lock_guard<std::mutex> lock(stats_mutex);
    stream_stats = stream.stats();
    connected = is_connected;
  }

  void estimate_and_publish(const QueuedFrame& frame) {
    const io::RawField& f = frame.raw;
    if (sensor_map.update(f) && sensor_map.mapping() == SensorMap::Mapping::kNone) {
      log.print("sensor-map", "the board sends " + std::to_string(f.num_sensors) + " sensors but the setup has " +
                                  std::to_string(setup.num_sensors()) + " (addresses differ too): no estimates");
    }
    // The sensors used (mapped, status 0; saturated and failed samples are
    // NaN and dropped) give the frame's measurement time: their mean end of
    // conversion on the board clock.
    const std::int64_t board_us = sensor_map.gather(f, q_T.data());
    const std::int64_t sample_steady_us = board_us + frame.board_to_steady_us;
    EstimatorFrame input;
    input.q_T = q_T.data();
    input.sample_time_s = static_cast<double>(sample_steady_us) * 1e-6;
    input.seq = f.seq;
    shape_t msg;
    const EstimateStatus status = estimator->estimate(input, msg);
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
    lcm.publish(channels.shape, &msg);
    if (per_frame) {
      shape_t frame_msg;
      per_frame->estimate(input, frame_msg);
      stamp(frame_msg);
      lcm.publish(channels.shape_frame, &frame_msg);
    }
    // latency until the publish call returned (what a subscriber can see)
    latency.record(steady_ns() / 1000 - stamp_steady_us);
    std::lock_guard<std::mutex> lock(totals_mutex);
    ++estimates;
    if (usable(msg)) {
      ++converged;
    } else {
      ++not_converged;
      // The estimate's status (model_mismatch, no_signal, ...), and for the
      // filter what it did with the frame.
      const std::string what =
          std::string(to_string(status)) +
          (msg.source == kSourceFilter
               ? std::string(" (filter ") + to_string(static_cast<FilterStatus>(msg.filter_status)) + ")"
               : std::string());
      log.print(std::string("estimate-") + what, std::string("estimate of frame ") + std::to_string(f.seq) + ": " + what);
    }
  }

  void publish_status(std::int64_t now_ns) {
    status_t msg;
    msg.utime = wall_utime();
    msg.device = source_name();
    const std::uint64_t drops = ring.drops();
    io::StreamStats s;
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      s = stream_stats;
      msg.device_connected = connected;
      msg.protocol_errors = static_cast<std::int64_t>(protocol_errors);
      msg.time_faults = static_cast<std::int64_t>(time_faults);
    }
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
    const double dt = status_last_ns > 0 ? (now_ns - status_last_ns) * 1e-9 : 0.0;
    std::uint64_t est;
    {
      std::lock_guard<std::mutex> lock(totals_mutex);
      est = estimates;
    }
    msg.frame_rate_hz = dt > 0 ? (s.frames_ok - status_frames_ok) / dt : 0.0;
    msg.estimate_rate_hz = dt > 0 ? (est - status_estimates) / dt : 0.0;
    const LatencyStats::Window w = latency.take_window();
    msg.latency_p50_us = w.p50_us;
    msg.latency_max_us = w.max_us;
    status_frames_ok = s.frames_ok;
    status_estimates = est;
    status_last_ns = now_ns;
    lcm.publish(channels.status, &msg);
  }

  /// `republish_raw`: frames from the serial device go out on RAW too; LCM
  /// input is already on LCM.
  void worker_loop(bool republish_raw) {
    const std::int64_t period_ns = static_cast<std::int64_t>(options.status_period_s * 1e9);
    std::int64_t next_status_ns = steady_ns();
    for (;;) {
      bool done = false;
      const std::size_t n = ring.take_all(batch, std::chrono::milliseconds(20), &done);
      // Every queued frame is estimated in order while it is fresh; a frame
      // older than the backlog budget is skipped (counted) so the estimator
      // catches up with the newest, which is always estimated.
      std::uint64_t skipped_now = 0;
      for (std::size_t i = 0; i < n; ++i) {
        if (i + 1 == n || steady_ns() - batch[i].raw.arrival_ns < options.max_backlog_us * 1000) {
          estimate_and_publish(batch[i]);
        } else {
          ++skipped_now;
        }
        if (republish_raw) {
          const raw_field_t raw = to_message(batch[i].raw);
          lcm.publish(channels.raw, &raw);
        }
      }
      if (n > 0) {
        std::lock_guard<std::mutex> lock(totals_mutex);
        skipped += skipped_now;
        if (republish_raw) raw_published += n;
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

  static void send_query(io::SerialPort& port) {
    std::uint8_t frame[BALLCHAIN_WIRE_OVERHEAD];
    const std::size_t len = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO, nullptr, 0, frame, sizeof frame);
    (void)port.write(frame, len, 10);
  }

  /// Reader-thread state of one connection.
  struct Link {
    io::BoardClock clock;
    SettingsSync settings;
    bool info_logged = false;
    std::uint64_t board_resets = 0;  // stream.stats().board_resets already handled
    bool have_seq = false;
    std::uint32_t last_seq = 0;
    bool have_board_time = false;
    std::int64_t last_board_utime = 0;
    Link(const Setup& setup, RateLimitedLog& log) : settings(setup, log) {}
  };

  /// A DATA frame whose board clock did not advance past the previous
  /// frame's by kMinBoardAdvance_us per frame: the board clock is frozen (or
  /// crawling), so its sample times say nothing. Such frames are stamped
  /// with their host arrival time and not used for the clock mapping; the
  /// filter sees their (frozen) sample times and reports a time fault.
  bool board_clock_stalled(Link& link, const io::RawField& f) {
    const bool stalled = link.have_board_time && link.have_seq &&
                         f.board_utime - link.last_board_utime <
                             kMinBoardAdvance_us * static_cast<std::int64_t>(f.seq - link.last_seq);
    link.have_board_time = true;
    link.last_board_utime = f.board_utime;
    if (!stalled) return false;
    std::uint64_t n = 0;
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      n = ++time_faults;
    }
    log.print("board-clock-stalled",
              options.device + ": the board's clock does not advance (board_utime " + std::to_string(f.board_utime) +
                  " us at frame " + std::to_string(f.seq) + "): a time fault (" + std::to_string(n) +
                  " frames so far); those frames are stamped with their arrival time and the filter does not step "
                  "on them");
    return true;
  }

  /// A new connection (or a board that restarted): the board clock starts
  /// again and the settings are sent again.
  void start_link(Link& link, io::SerialPort& port, const io::FrameStream& stream) {
    link.clock.reset();
    link.info_logged = false;
    link.board_resets = stream.stats().board_resets;
    link.have_seq = false;
    link.have_board_time = false;
    link.settings.start();
    send_query(port);
  }

  void on_event(io::StreamEvent ev, const io::FrameStream& stream, Link& link, io::SerialPort& port) {
    if (ev == io::StreamEvent::kData || ev == io::StreamEvent::kInfo || ev == io::StreamEvent::kError) {
      link.settings.on_frame(port, steady_ns());
    }
    switch (ev) {
      case io::StreamEvent::kData: {
        const io::RawField& f = stream.data();
        if (stream.stats().board_resets != link.board_resets) {  // the board restarted: its clock and settings too
          link.board_resets = stream.stats().board_resets;
          link.clock.reset();
          const std::string from = link.have_seq ? std::to_string(link.last_seq) + " to " : std::string();
          log.print("board-reset", options.device + ": the board restarted (sequence number " + from +
                                       std::to_string(f.seq) + ": backwards, or a jump of more than " +
                                       std::to_string(io::kMaxSequenceGap) + " frames)");
          link.settings.on_board_reset();
          link.have_board_time = false;
        }
        link.settings.on_data(stream);
        QueuedFrame q;
        q.raw = f;
        q.board_clock_stalled = board_clock_stalled(link, f);
        link.have_seq = true;
        link.last_seq = f.seq;
        if (!q.board_clock_stalled) link.clock.observe(f.arrival_ns / 1000, f.board_utime);
        q.board_to_steady_us = link.clock.offset_us();
        ring.push(q);
        for (int j = 0; j < f.num_sensors; ++j) {
          if (f.sensor_status[j] != 0) {
            log.print("sensor-status-" + std::to_string(f.address[j]) + "-" + std::to_string(f.sensor_status[j]),
                      "sensor " + hex2(f.address[j]) + ": " + sensor_status_name(f.sensor_status[j]) +
                          " (its channels are dropped from the estimate)");
          }
        }
        break;
      }
      case io::StreamEvent::kInfo: {
        link.settings.on_info(stream);
        if (link.info_logged) break;
        link.info_logged = true;
        const ballchain_wire_info_t& i = stream.info();
        char line[160];
        std::snprintf(line, sizeof line,
                      "board firmware %d.%d.%d, protocol %d, %d sensors, %u baud, I2C %u kHz, conversion %u us",
                      i.fw_major, i.fw_minor, i.fw_patch, i.protocol_version, i.num_sensors,
                      static_cast<unsigned>(i.uart_baud), static_cast<unsigned>(i.i2c_khz),
                      static_cast<unsigned>(i.conversion_us));
        log.line(line);
        break;
      }
      case io::StreamEvent::kError: {
        const ballchain_wire_error_t& e = stream.error();
        // Address 0 is the bus or every sensor; any other must be one of the setup's.
        if (e.address != 0 && !setup_has_address(e.address)) {
          {
            std::lock_guard<std::mutex> lock(stats_mutex);
            ++protocol_errors;
          }
          log.print("board-error-unknown-address",
                    "board reports an ERROR (" + std::string(error_code_name(e.code)) + ") for sensor " +
                        hex2(e.address) + ", which the setup does not have (counted as a protocol error)");
          break;
        }
        if (e.code == BALLCHAIN_ERROR_BAD_SETTINGS) {  // SettingsSync says which and what
          link.settings.on_error(e);
          break;
        }
        log.print("board-error-" + std::to_string(e.address) + "-" + std::to_string(e.code),
                  "board reports sensor " + hex2(e.address) + ": " + error_code_name(e.code) + " (detail " +
                      hex2(e.detail) + ", failure " + std::to_string(e.failures) + ", at frame " +
                      std::to_string(e.seq) + ")");
        break;
      }
      case io::StreamEvent::kBadCrc:
      case io::StreamEvent::kTooLong:
        log.print("bad-frames", options.device + ": frames rejected (bad CRC or length): " +
                                    std::to_string(stream.stats().frames_bad_crc) + " bad CRC, " +
                                    std::to_string(stream.stats().frames_too_long) +
                                    " too long so far; noise on the line, or a wrong baud rate?");
        break;
      case io::StreamEvent::kBadVersion:
        log.print("bad-version", options.device + ": board speaks protocol " +
                                     std::to_string(stream.last_bad_version()) + ", this host speaks " +
                                     std::to_string(BALLCHAIN_WIRE_VERSION) + " (update the firmware or the host)",
                  60.0);
        break;
      case io::StreamEvent::kMalformed:
        log.print("malformed", options.device + ": a frame with a good CRC did not parse (protocol mismatch?): " +
                                   std::to_string(stream.stats().frames_malformed) + " so far");
        break;
      case io::StreamEvent::kOther:
        log.print("unknown-type", options.device + ": frames of a type this host does not know (newer firmware?): " +
                                      std::to_string(stream.stats().other_frames) + " so far",
                  60.0);
        break;
      case io::StreamEvent::kNone:
        break;
    }
  }

  void reader_loop(io::SerialPort& port, const std::atomic<bool>& stop) {
    io::FrameStream stream;
    Link link(setup, log);
    std::uint8_t buffer[4096];
    std::int64_t last_attempt_ns = 0;
    bool was_connected = true;
    start_link(link, port, stream);
    publish_stats(stream, true);
    while (!stop.load(std::memory_order_relaxed)) {
      if (!port.is_open()) {
        const std::int64_t now = steady_ns();
        if (now - last_attempt_ns < static_cast<std::int64_t>(options.reconnect_interval_ms) * 1000000) {
          std::this_thread::sleep_for(std::chrono::milliseconds(10));
          continue;
        }
        last_attempt_ns = now;
        try {
          port.open(options.device, options.baud);
        } catch (const io::SerialError& e) {
          log.print("reopen", std::string(e.what()) + "; retrying every " +
                                  std::to_string(options.reconnect_interval_ms) + " ms");
          continue;
        }
        stream.restart();
        {
          std::lock_guard<std::mutex> lock(stats_mutex);
          ++reconnects;
        }
        log.line(options.device + ": reconnected");
        was_connected = true;
        publish_stats(stream, true);
        start_link(link, port, stream);
        continue;
      }
      link.settings.poll(port, steady_ns());
      const io::IoResult r = port.read(buffer, sizeof buffer, 50);
      if (r.status == io::IoStatus::kDisconnected) {
        port.close();
        if (was_connected) {
          log.line(options.device + ": device disconnected (" +
                   (r.error_number ? std::string(std::strerror(r.error_number)) : std::string("hangup")) +
                   "); reconnecting");
        }
        was_connected = false;
        publish_stats(stream, false);
        continue;
      }
      if (r.status != io::IoStatus::kOk) continue;
      const std::int64_t host_utime = wall_utime();
      const std::int64_t arrival_ns = steady_ns();
      for (std::size_t i = 0; i < r.bytes; ++i) {
        const io::StreamEvent ev = stream.push(buffer[i], host_utime, arrival_ns);
        if (ev != io::StreamEvent::kNone) on_event(ev, stream, link, port);
      }
      publish_stats(stream, true);
    }
  }

  /// Sleeps until steady `due_ns`, in slices, so `stop` (SIGINT) is seen
  /// within 50 ms. False when stopped.
  static bool sleep_until(std::int64_t due_ns, const std::atomic<bool>& stop) {
    for (;;) {
      if (stop.load(std::memory_order_relaxed)) return false;
      const std::int64_t left = due_ns - steady_ns();
      if (left <= 0) return true;
      std::this_thread::sleep_for(std::chrono::nanoseconds(std::min<std::int64_t>(left, 50000000)));
    }
  }

  /// Re-estimates the raw_field_t events on options.replay_channel of a log.
  /// A log with none is an error that names the channels it does have (the
  /// output prefix never renames the input); a file in which LCM finds no
  /// event at all is "not an lcm log". Malformed events are skipped and
  /// counted (frames_malformed).
  int run_replay(const std::atomic<bool>& stop) {
    struct stat st {};
    if (::stat(options.replay_log.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
      log.line(options.replay_log + ": cannot read the lcm-logger file (not a regular file)");
      return 1;
    }
    ::lcm::LogFile log_file(options.replay_log, "r");
    if (!log_file.good()) {
      log.line(options.replay_log + ": cannot read the lcm-logger file");
      return 1;
    }
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      connected = true;
    }
    const std::string& channel = options.replay_channel;
    constexpr std::size_t kMaxChannelNames = 16;  // named in the error; a hostile log has any number
    std::set<std::string> other_channels;
    std::uint64_t events = 0, decoded = 0, undecodable = 0, malformed = 0;
    bool paced = false;
    std::int64_t anchor_log_utime = 0, anchor_ns = 0;
    const std::int64_t max_pause_ns = static_cast<std::int64_t>(kMaxReplayPauseS * 1e9);
    RecordedFrames frames(setup_addresses(setup));
    while (!stop.load(std::memory_order_relaxed)) {
      const ::lcm::LogEvent* event = log_file.readNextEvent();
      if (event == nullptr) break;
      ++events;
      if (event->channel != channel) {
        if (other_channels.size() < kMaxChannelNames) other_channels.insert(event->channel);
        continue;
      }
      if (options.replay_speed > 0) {  // pace by the log's timestamps
        const std::int64_t now = steady_ns();
        // In double: hostile timestamps must not overflow the arithmetic.
        const double due_ns = paced ? static_cast<double>(anchor_ns) +
                                          (static_cast<double>(event->timestamp) - anchor_log_utime) * 1000.0 /
                                              options.replay_speed
                                    : static_cast<double>(now);
        // A jump forward beyond kMaxReplayPauseS, or back in time: pace on
        // from this event instead of waiting (10^15 us would be 30 years).
        if (!paced || due_ns < static_cast<double>(now) - max_pause_ns ||
            due_ns > static_cast<double>(now) + max_pause_ns) {
          paced = true;
          anchor_log_utime = event->timestamp;
          anchor_ns = now;
        } else if (!sleep_until(static_cast<std::int64_t>(due_ns), stop)) {
          break;
        }
      }
      QueuedFrame q;
      const RecordedFrames::Result r = frames.convert(event->data, event->datalen, steady_ns(), &q);
      if (r == RecordedFrames::Result::kUndecodable) {
        ++undecodable;
        continue;
      }
      if (r == RecordedFrames::Result::kMalformed) {
        ++malformed;
        {
          std::lock_guard<std::mutex> lock(stats_mutex);
          ++stream_stats.frames_malformed;
        }
        log.print("replay-malformed", options.replay_log + ": skipped a malformed raw_field_t event (" +
                                          std::to_string(malformed) + " so far; e.g. num_sensors out of range)");
        continue;
      }
      ++decoded;
      {
        std::lock_guard<std::mutex> lock(stats_mutex);
        ++stream_stats.frames_ok;
        stream_stats.samples_saturated = frames.samples_saturated();
      }
      estimate_and_publish(q);
    }
    if (decoded == 0 && !stop.load(std::memory_order_relaxed)) {
      if (events == 0 && st.st_size > 0) {  // LCM found no event header in the whole file
        log.line(options.replay_log + ": not an lcm log (no lcm-logger event in its " + std::to_string(st.st_size) +
                 " bytes)");
        return 1;
      }
      std::string line = options.replay_log + ": no raw_field_t to replay on " + channel;
      if (undecodable > 0 || malformed > 0) {
        line += " (" + std::to_string(undecodable + malformed) +
                " events did not decode as raw_field_t or were malformed: recorded before protocol 2?)";
      } else if (other_channels.empty()) {
        line += ": the log has no events";
      } else {
        line += "; the log has ";
        for (auto it = other_channels.begin(); it != other_channels.end(); ++it) {
          line += (it == other_channels.begin() ? "" : ", ") + *it;
        }
        if (other_channels.size() == kMaxChannelNames) line += ", ...";
        line += " (choose one with --replay-channel)";
      }
      log.line(line);
      return 1;
    }
    if (undecodable > 0) {
      log.line(options.replay_log + ": " + std::to_string(undecodable) + " " + channel +
               " events did not decode as raw_field_t");
    }
    if (malformed > 0) {
      log.line(options.replay_log + ": " + std::to_string(malformed) + " malformed " + channel +
               " events skipped");
    }
    log.line("replayed " + std::to_string(decoded) + " frames from " + options.replay_log + " (" + channel + ")");
    publish_status(steady_ns());
    return 0;
  }

  /// The reader for LCM input: raw_field_t from options.lcm_input into the
  /// ring, as the serial reader does with frames. `device_connected` means a
  /// message arrived within the last second.
  void lcm_reader_loop(const std::atomic<bool>& stop) {
    RecordedFrames frames(setup_addresses(setup));
    std::int64_t last_message_ns = -1;
    std::uint64_t undecodable = 0;
    struct Handler {
      Impl& s;
      RecordedFrames& frames;
      std::int64_t& last_message_ns;
      std::uint64_t& undecodable;
      void on_raw(const ::lcm::ReceiveBuffer* rbuf, const std::string& channel) {
        const std::int64_t now = steady_ns();
        last_message_ns = now;
        QueuedFrame q;
        const RecordedFrames::Result r =
            frames.convert(rbuf->data, static_cast<int>(rbuf->data_size), now, &q);
        if (r == RecordedFrames::Result::kUndecodable) {
          ++undecodable;
          s.log.print("lcm-input-undecodable", channel + ": " + std::to_string(undecodable) +
                                                   " messages did not decode as raw_field_t (protocol 2)");
          return;
        }
        if (r == RecordedFrames::Result::kMalformed) {
          std::uint64_t malformed = 0;
          {
            std::lock_guard<std::mutex> lock(s.stats_mutex);
            malformed = ++s.stream_stats.frames_malformed;
          }
          s.log.print("lcm-input-malformed", channel + ": " + std::to_string(malformed) +
                                                 " malformed raw_field_t skipped (e.g. num_sensors out of range)");
          return;
        }
        {
          std::lock_guard<std::mutex> lock(s.stats_mutex);
          ++s.stream_stats.frames_ok;
          s.stream_stats.samples_saturated = frames.samples_saturated();
          s.connected = true;
        }
        s.ring.push(q);
      }
    } handler{*this, frames, last_message_ns, undecodable};
    ::lcm::Subscription* sub = lcm.subscribe(options.lcm_input, &Handler::on_raw, &handler);
    while (!stop.load(std::memory_order_relaxed)) {
      if (lcm.handleTimeout(50) < 0 && !stop.load(std::memory_order_relaxed)) {  // a signal (Ctrl-C) is no failure
        log.print("lcm-handle", "LCM input " + options.lcm_input + ": receiving failed");
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
      const bool recent = last_message_ns >= 0 && steady_ns() - last_message_ns < 1000000000;
      std::lock_guard<std::mutex> lock(stats_mutex);
      connected = recent;
    }
    lcm.unsubscribe(sub);
  }

  /// The two threads: `reader` fills the ring until `stop`, the worker
  /// estimates.
  template <typename Reader>
  void run_threads(Reader reader, bool republish_raw) {
    std::thread worker([this, republish_raw] { worker_loop(republish_raw); });
    reader();
    ring.close();
    worker.join();
  }
};

namespace {
const ServerOptions& checked(const ServerOptions& options) {
  if (std::string why; !options.IsValid(&why)) throw std::invalid_argument(why);
  return options;
}
}  // namespace

Server::Server(const Setup& setup, ServerOptions options, ::lcm::LCM& lcm)
    : impl_(std::make_unique<Impl>(setup, checked(options), lcm)) {}

Server::~Server() = default;  // here, where Impl is complete

int Server::run(const std::atomic<bool>& stop) {
  Impl& s = *impl_;
  if (!s.options.replay_log.empty()) return s.run_replay(stop);
  if (!s.options.lcm_input.empty()) {
    s.log.line("reading raw_field_t from LCM channel " + s.options.lcm_input + "; publishing " + s.channels.shape +
               ", " + s.channels.status);
    s.run_threads([&] { s.lcm_reader_loop(stop); }, false);
    return 0;
  }
  io::SerialPort port;
  try {
    port.open(s.options.device, s.options.baud);
  } catch (const io::SerialError& e) {
    s.log.line(e.what());
    return 1;
  }
  s.log.line("reading " + s.options.device + " at " + std::to_string(s.options.baud) + " baud; publishing " +
             s.channels.raw + ", " + s.channels.shape + ", " + s.channels.status);
  s.run_threads([&] { s.reader_loop(port, stop); }, true);
  return 0;
}

ServerTotals Server::totals() const {
  const Impl& s = *impl_;
  ServerTotals t;
  {
    std::lock_guard<std::mutex> lock(s.stats_mutex);
    t.frames_ok = s.stream_stats.frames_ok;
    t.frames_rejected = s.stream_stats.frames_rejected();
    t.frames_bad_crc = s.stream_stats.frames_bad_crc;
    t.frames_malformed = s.stream_stats.frames_malformed;
    t.frames_unknown = s.stream_stats.other_frames;
    t.info_frames = s.stream_stats.info_frames;
    t.error_frames = s.stream_stats.error_frames;
    t.board_resets = s.stream_stats.board_resets;
    t.protocol_errors = s.protocol_errors;
    t.time_faults = s.time_faults;
    t.samples_bad_time = s.stream_stats.samples_bad_time;
    t.sequence_gaps = s.stream_stats.frames_dropped;
    t.bytes_discarded = s.stream_stats.bytes_discarded;
    t.reconnects = s.reconnects;
    t.samples_saturated = s.stream_stats.samples_saturated;
  }
  t.host_queue_drops = s.ring.drops();
  t.frames_dropped = t.sequence_gaps + t.host_queue_drops;
  {
    std::lock_guard<std::mutex> lock(s.totals_mutex);
    t.estimates = s.estimates;
    t.skipped = s.skipped;
    t.raw_published = s.raw_published;
    t.estimates_converged = s.converged;
    t.estimates_not_converged = s.not_converged;
  }
  const LatencyStats::Run latency = s.latency.snapshot();
  t.latency_p50_us = latency.p50_us;
  t.latency_p99_us = latency.p99_us;
  t.latency_max_us = latency.max_us;
  return t;
}

std::string Server::summary_line() const {
  const ServerTotals t = totals();
  char buf[900];
  std::snprintf(buf, sizeof buf,
                "frames_ok %" PRIu64 ", frames_rejected %" PRIu64 " (bad CRC %" PRIu64 "), frames_malformed %" PRIu64
                ", frames_dropped %" PRIu64 " (sequence gaps %" PRIu64 ", host queue %" PRIu64
                "), bytes_discarded %" PRIu64 ", estimates %" PRIu64 " (converged %" PRIu64 ", skipped frames %" PRIu64
                "), reconnects %" PRIu64 ", latency p50 %s p99 %s max %.0f us, samples_saturated %" PRIu64
                ", samples_bad_time %" PRIu64 ", time_faults %" PRIu64 ", board_resets %" PRIu64
                ", frames_unknown %" PRIu64 ", info_frames %" PRIu64 ", error_frames %" PRIu64 " (protocol errors %" PRIu64
                ")",
                t.frames_ok, t.frames_rejected, t.frames_bad_crc, t.frames_malformed, t.frames_dropped,
                t.sequence_gaps, t.host_queue_drops, t.bytes_discarded, t.estimates, t.estimates_converged, t.skipped,
                t.reconnects, LatencyStats::quantile_text(t.latency_p50_us).c_str(),
                LatencyStats::quantile_text(t.latency_p99_us).c_str(), t.latency_max_us, t.samples_saturated,
                t.samples_bad_time, t.time_faults, t.board_resets, t.frames_unknown, t.info_frames, t.error_frames,
                t.protocol_errors);
  return buf;
}

}  // namespace ballchain::server
