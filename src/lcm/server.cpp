// Server: reader thread (serial -> frames) and worker thread (estimate,
// publish). See server.hpp for the contract.
#include "ballchain/lcm/server.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cinttypes>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "ballchain/io/board_clock.hpp"
#include "ballchain/io/frame_stream.hpp"
#include "ballchain/io/serial_port.hpp"
#include "ballchain/lcm/convert.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"

namespace ballchain::lcm {
namespace {

constexpr std::size_t kRingSize = 256;
constexpr int kHistogramBins = 100001;  // 1 us bins, the last one collects >= 100 ms

/// One line on stderr per kind of problem, at most once per interval; the
/// next line says how many were suppressed in between.
class RateLimitedLog {
 public:
  void print(const std::string& key, const std::string& message, double interval_s = 5.0) {
    std::lock_guard<std::mutex> lock(mutex_);
    Entry& e = entries_[key];
    const std::int64_t now = steady_ns();
    if (e.printed && now - e.last_ns < static_cast<std::int64_t>(interval_s * 1e9)) {
      ++e.suppressed;
      return;
    }
    if (e.suppressed > 0) {
      std::fprintf(stderr, "ballchain_server: %s (%" PRIu64 " more like it since the last report)\n",
                   message.c_str(), e.suppressed);
    } else {
      std::fprintf(stderr, "ballchain_server: %s\n", message.c_str());
    }
    e.printed = true;
    e.last_ns = now;
    e.suppressed = 0;
  }

 private:
  struct Entry {
    bool printed = false;
    std::int64_t last_ns = 0;
    std::uint64_t suppressed = 0;
  };
  std::mutex mutex_;
  std::map<std::string, Entry> entries_;
};

/// What the worker hands the estimator for one frame.
struct EstimatorFrame {
  const double* q_T = nullptr;  ///< 3 m channels, sensor frames, tesla; NaN = dropped (missing, saturated)
  /// When the field was measured: the mean end of conversion of the samples
  /// used, board clock mapped to the host's steady clock, seconds (for a
  /// temporal filter; the single-frame estimator does not use it).
  double sample_time_s = 0.0;
  std::uint32_t seq = 0;
};

/// One estimator behind a virtual call (fixed size for four sensors): the
/// per-frame estimator or the tracking filter, each giving a SHAPE message.
struct AnyEstimator {
  virtual ~AnyEstimator() = default;
  /// Estimates the frame; `out` is the message (utime, seq, latency unset).
  virtual EstimateStatus estimate(const EstimatorFrame& frame, shape_t& out) = 0;
};

template <int N>
struct FrameEstimatorOf final : AnyEstimator {
  explicit FrameEstimatorOf(const Setup& setup) : estimator(rig_model(setup)), q(setup.num_channels()) {}
  EstimateStatus estimate(const EstimatorFrame& frame, shape_t& out) override {
    for (Eigen::Index i = 0; i < q.size(); ++i) q[i] = frame.q_T[i];
    const ShapeEstimate e = estimator.track(q);
    out = to_message(e, 0, 0, 0);
    return e.status;
  }
  ShapeEstimator<N> estimator;
  typename ShapeEstimator<N>::Channels q;
};

/// The filter steps on the samples' times (frame.sample_time_s).
template <int N>
struct FilterOf final : AnyEstimator {
  explicit FilterOf(const Setup& setup) : filter(rig_model(setup)), q(setup.num_channels()) {}
  EstimateStatus estimate(const EstimatorFrame& frame, shape_t& out) override {
    for (Eigen::Index i = 0; i < q.size(); ++i) q[i] = frame.q_T[i];
    const FilterEstimate e = filter.update(q, frame.sample_time_s);
    out = to_message(e, 0, 0, 0);
    return e.shape.status;
  }
  ShapeFilter<N> filter;
  typename ShapeFilter<N>::Channels q;
};

std::unique_ptr<AnyEstimator> make_estimator(const Setup& setup, bool filter) {
  if (setup.num_channels() == 12) {
    if (filter) return std::make_unique<FilterOf<12>>(setup);
    return std::make_unique<FrameEstimatorOf<12>>(setup);
  }
  if (filter) return std::make_unique<FilterOf<Eigen::Dynamic>>(setup);
  return std::make_unique<FrameEstimatorOf<Eigen::Dynamic>>(setup);
}

const char* sensor_status_name(int status) {
  switch (status) {
    case 1: return "missing (address not acknowledged)";
    case 2: return "bus error or timeout";
    case 3: return "device error (status byte ERROR)";
    case 4: return "configuration error (register read-back mismatch)";
    case 5: return "unsupported settings (HALLCONF is not 0xC)";
    case 6: return "saturated (an axis at the limit of its counts: the field is beyond its GAIN_SEL/RES range)";
    case 7: return "no sample (no conversion finished in time for the frame)";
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

  /// A new connection or a board reset: the settings go out again with the
  /// board's next frame (a board that resets when its port opens is still
  /// booting now and would not hear them).
  void start() {
    if (!active()) return;
    attempts_ = 0;
    state_ = kArmed;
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
      std::fprintf(stderr,
                   "ballchain_server: board confirms the setup's sensor settings (%zu sensor%s, %zu command%s)\n",
                   wanted_.size(), wanted_.size() == 1 ? "" : "s", commands_.size(),
                   commands_.size() == 1 ? "" : "s");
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
  int attempts_ = 0;
  std::int64_t sent_ns_ = 0;
  std::vector<Problem> differ_;   // per the newest INFO of this attempt
  std::vector<Problem> refused_;  // ERROR BAD_SETTINGS of this attempt
};

/// A frame queued for the worker: the converted frame plus the board-to-host
/// clock mapping in force when it arrived.
struct QueuedFrame {
  io::RawField raw;
  /// Host steady clock (us) of a board instant = board us + this.
  std::int64_t board_to_steady_us = 0;
};

}  // namespace

struct Server::Impl {
  Impl(const Setup& s, ServerOptions o, ::lcm::LCM& l)
      : setup(s), options(std::move(o)), lcm(l), channels(options.channel_prefix), estimator(make_estimator(s, options.estimator == EstimatorKind::kFilter)),
        per_frame(options.per_frame_channel && options.estimator == EstimatorKind::kFilter
                      ? make_estimator(s, false)
                      : nullptr),
        q_T(static_cast<std::size_t>(s.num_channels())), histogram(kHistogramBins, 0) {
    window_latency_us.reserve(1 << 16);
  }

  // --- shared between the threads ---------------------------------------
  Setup setup;
  ServerOptions options;
  ::lcm::LCM& lcm;
  Channels channels;
  RateLimitedLog log;

  mutable std::mutex ring_mutex;
  std::condition_variable ring_cv;
  std::array<QueuedFrame, kRingSize> ring;
  std::size_t ring_head = 0, ring_count = 0;  // oldest entry, entries queued
  std::uint64_t host_queue_drops = 0;         // under ring_mutex
  bool reader_done = false;                   // under ring_mutex

  mutable std::mutex stats_mutex;
  io::StreamStats stream_stats;  // snapshot from the reader (replay: its own counts)
  bool connected = false;
  std::uint64_t reconnects = 0;

  // --- worker only ---------------------------------------------------------
  std::unique_ptr<AnyEstimator> estimator;  // what SHAPE carries
  std::unique_ptr<AnyEstimator> per_frame;  // SHAPE_FRAME, when asked for beside the filter
  std::vector<double> q_T;
  std::array<QueuedFrame, kRingSize> batch;
  std::vector<std::uint64_t> histogram;
  std::vector<std::int32_t> window_latency_us;
  mutable std::mutex totals_mutex;  // worker's counters, read by totals()
  std::uint64_t estimates = 0, skipped = 0, raw_published = 0, converged = 0, not_converged = 0;
  std::uint64_t status_frames_ok = 0, status_estimates = 0;
  std::int64_t status_last_ns = 0;
  std::vector<int> sensor_index;       // setup sensor j -> index in the frame
  std::vector<std::uint8_t> map_key;   // frame addresses the map was made for

  // ------------------------------------------------------------------------
  void enqueue(const QueuedFrame& field) {
    {
      std::lock_guard<std::mutex> lock(ring_mutex);
      if (ring_count == kRingSize) {  // full: overwrite the oldest
        ring_head = (ring_head + 1) % kRingSize;
        --ring_count;
        ++host_queue_drops;
      }
      ring[(ring_head + ring_count) % kRingSize] = field;
      ++ring_count;
    }
    ring_cv.notify_one();
  }

  void publish_stats(const io::FrameStream& stream, bool is_connected) {
    std::lock_guard<std::mutex> lock(stats_mutex);
    stream_stats = stream.stats();
    connected = is_connected;
  }

  // Sensor j of the setup -> index in the frame: by I2C address when every
  // setup address is in the frame, else by position.
  bool map_sensors(const io::RawField& f) {
    if (map_key.size() == static_cast<std::size_t>(f.num_sensors) &&
        std::equal(map_key.begin(), map_key.end(), f.address.begin())) {
      return !sensor_index.empty();
    }
    map_key.assign(f.address.begin(), f.address.begin() + f.num_sensors);
    sensor_index.clear();
    const int m = setup.num_sensors();
    std::vector<int> by_address(m, -1);
    bool all_found = true;
    for (int j = 0; j < m; ++j) {
      for (int i = 0; i < f.num_sensors; ++i) {
        if (f.address[i] == setup.sensors[j].i2c_address) by_address[j] = i;
      }
      all_found = all_found && by_address[j] >= 0;
    }
    if (all_found) {
      sensor_index = by_address;
    } else if (f.num_sensors == m) {
      for (int j = 0; j < m; ++j) sensor_index.push_back(j);
    } else {
      log.print("sensor-map", "the board sends " + std::to_string(f.num_sensors) + " sensors but the setup has " +
                                  std::to_string(m) + " (addresses differ too): no estimates");
      return false;
    }
    return true;
  }

  void estimate_and_publish(const QueuedFrame& frame) {
    const io::RawField& f = frame.raw;
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const bool mapped = map_sensors(f);
    // The sensors used (mapped, status 0; saturated and failed samples are
    // NaN and dropped) give the frame's measurement time: their mean end of
    // conversion on the board clock.
    std::int64_t board_sum_us = 0;
    int used = 0;
    for (int j = 0; j < setup.num_sensors(); ++j) {
      const int i = mapped ? sensor_index[j] : -1;
      for (int a = 0; a < 3; ++a) q_T[3 * j + a] = i >= 0 ? f.field_T[i][a] : nan;
      if (i >= 0 && f.sensor_status[i] == 0) {
        board_sum_us += f.sample_utime[i];
        ++used;
      }
    }
    const std::int64_t board_us = used > 0 ? board_sum_us / used : f.board_utime;
    const std::int64_t sample_steady_us = board_us + frame.board_to_steady_us;
    EstimatorFrame input;
    input.q_T = q_T.data();
    input.sample_time_s = static_cast<double>(sample_steady_us) * 1e-6;
    input.seq = f.seq;
    shape_t msg;
    const EstimateStatus status = estimator->estimate(input, msg);
    // Host epoch of the measurement: the steady time shifted by the
    // wall-minus-steady difference at the frame's arrival.
    const std::int64_t sample_epoch_us = sample_steady_us + (f.host_utime - f.arrival_ns / 1000);
    auto stamp = [&](shape_t& m) {
      m.utime = sample_epoch_us;
      m.seq = static_cast<std::int32_t>(f.seq);
      const std::int64_t latency_raw_us = steady_ns() / 1000 - sample_steady_us;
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
    const std::int64_t published_us = steady_ns() / 1000 - sample_steady_us;
    histogram[std::min<std::int64_t>(std::max<std::int64_t>(published_us, 0), kHistogramBins - 1)]++;
    window_latency_us.push_back(static_cast<std::int32_t>(std::min<std::int64_t>(published_us, 1 << 30)));
    std::lock_guard<std::mutex> lock(totals_mutex);
    ++estimates;
    if (usable(msg)) {
      ++converged;
    } else {
      ++not_converged;
      const std::string what = msg.source == kSourceFilter
                                   ? std::string("filter ") + to_string(static_cast<FilterStatus>(msg.filter_status))
                                   : std::string(to_string(status));
      log.print(std::string("estimate-") + what, std::string("estimate of frame ") + std::to_string(f.seq) + ": " + what);
    }
  }

  void publish_status(std::int64_t now_ns) {
    status_t msg;
    msg.utime = wall_utime();
    msg.device = options.replay_log.empty() ? options.device : options.replay_log;
    std::uint64_t drops;
    {
      std::lock_guard<std::mutex> lock(ring_mutex);
      drops = host_queue_drops;
    }
    io::StreamStats s;
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      s = stream_stats;
      msg.device_connected = connected;
    }
    msg.frames_ok = static_cast<std::int64_t>(s.frames_ok);
    msg.frames_bad_crc = static_cast<std::int64_t>(s.frames_rejected());
    msg.frames_dropped = static_cast<std::int64_t>(s.frames_dropped + drops);
    msg.bytes_discarded = static_cast<std::int64_t>(s.bytes_discarded);
    msg.samples_saturated = static_cast<std::int64_t>(s.samples_saturated);
    const double dt = status_last_ns > 0 ? (now_ns - status_last_ns) * 1e-9 : 0.0;
    std::uint64_t est;
    {
      std::lock_guard<std::mutex> lock(totals_mutex);
      est = estimates;
    }
    msg.frame_rate_hz = dt > 0 ? (s.frames_ok - status_frames_ok) / dt : 0.0;
    msg.estimate_rate_hz = dt > 0 ? (est - status_estimates) / dt : 0.0;
    if (!window_latency_us.empty()) {
      auto mid = window_latency_us.begin() + window_latency_us.size() / 2;
      std::nth_element(window_latency_us.begin(), mid, window_latency_us.end());
      msg.latency_p50_us = *mid;
      msg.latency_max_us = *std::max_element(window_latency_us.begin(), window_latency_us.end());
    } else {
      msg.latency_p50_us = 0;
      msg.latency_max_us = 0;
    }
    window_latency_us.clear();
    status_frames_ok = s.frames_ok;
    status_estimates = est;
    status_last_ns = now_ns;
    lcm.publish(channels.status, &msg);
  }

  void worker_loop() {
    const std::int64_t period_ns = static_cast<std::int64_t>(options.status_period_s * 1e9);
    std::int64_t next_status_ns = steady_ns();
    for (;;) {
      std::size_t n = 0;
      bool done = false;
      {
        std::unique_lock<std::mutex> lock(ring_mutex);
        ring_cv.wait_for(lock, std::chrono::milliseconds(20), [&] { return ring_count > 0 || reader_done; });
        n = ring_count;
        for (std::size_t i = 0; i < n; ++i) batch[i] = ring[(ring_head + i) % kRingSize];
        ring_head = (ring_head + n) % kRingSize;
        ring_count = 0;
        done = reader_done;
      }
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
        const raw_field_t raw = to_message(batch[i].raw);
        lcm.publish(channels.raw, &raw);
      }
      if (n > 0) {
        std::lock_guard<std::mutex> lock(totals_mutex);
        skipped += skipped_now;
        raw_published += n;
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
    Link(const Setup& setup, RateLimitedLog& log) : settings(setup, log) {}
  };

  /// A new connection (or a board that restarted): the board clock starts
  /// again and the settings are sent again.
  void start_link(Link& link, io::SerialPort& port, const io::FrameStream& stream) {
    link.clock.reset();
    link.info_logged = false;
    link.board_resets = stream.stats().board_resets;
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
          log.print("board-reset", options.device + ": the board restarted (sequence number went back to " +
                                       std::to_string(f.seq) + ")");
          link.settings.start();
        }
        link.clock.observe(f.arrival_ns / 1000, f.board_utime);
        QueuedFrame q;
        q.raw = f;
        q.board_to_steady_us = link.clock.offset_us();
        enqueue(q);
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
        std::fprintf(stderr,
                     "ballchain_server: board firmware %d.%d.%d, protocol %d, %d sensors, %u baud, I2C %u kHz, "
                     "conversion %u us\n",
                     i.fw_major, i.fw_minor, i.fw_patch, i.protocol_version, i.num_sensors,
                     static_cast<unsigned>(i.uart_baud), static_cast<unsigned>(i.i2c_khz),
                     static_cast<unsigned>(i.conversion_us));
        break;
      }
      case io::StreamEvent::kError: {
        const ballchain_wire_error_t& e = stream.error();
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
                                    std::to_string(stream.stats().frames_bad_crc + stream.stats().frames_too_long) +
                                    " so far; noise on the line, or a wrong baud rate?");
        break;
      case io::StreamEvent::kBadVersion:
        log.print("bad-version", options.device + ": board speaks protocol " +
                                     std::to_string(stream.last_bad_version()) + ", this host speaks " +
                                     std::to_string(BALLCHAIN_WIRE_VERSION) + " (update the firmware or the host)",
                  60.0);
        break;
      case io::StreamEvent::kMalformed:
        log.print("malformed", options.device + ": a frame with a good CRC did not parse (protocol mismatch?)");
        break;
      case io::StreamEvent::kOther:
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
        std::fprintf(stderr, "ballchain_server: %s: reconnected\n", options.device.c_str());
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
          std::fprintf(stderr, "ballchain_server: %s: device disconnected (%s); reconnecting\n",
                       options.device.c_str(), r.error_number ? std::strerror(r.error_number) : "hangup");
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

  int run_replay(const std::atomic<bool>& stop) {
    ::lcm::LogFile log_file(options.replay_log, "r");
    if (!log_file.good()) {
      std::fprintf(stderr, "ballchain_server: %s: cannot read the lcm-logger file\n", options.replay_log.c_str());
      return 1;
    }
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      connected = true;
    }
    std::uint64_t decoded = 0, undecodable = 0;
    std::int64_t first_log_utime = -1, start_ns = 0;
    io::BoardClock clock;
    bool have_board = false;
    std::int64_t last_board_utime = 0;
    while (!stop.load(std::memory_order_relaxed)) {
      const ::lcm::LogEvent* event = log_file.readNextEvent();
      if (event == nullptr) break;
      if (event->channel != channels.raw) continue;
      if (options.replay_speed > 0) {  // pace by the log's timestamps
        const std::int64_t now = steady_ns();
        if (first_log_utime < 0) {
          first_log_utime = event->timestamp;
          start_ns = now;
        }
        const std::int64_t due_ns =
            start_ns + static_cast<std::int64_t>((event->timestamp - first_log_utime) * 1000.0 / options.replay_speed);
        if (due_ns > now) std::this_thread::sleep_for(std::chrono::nanoseconds(due_ns - now));
      }
      raw_field_t raw;
      if (raw.decode(event->data, 0, event->datalen) < 0) {
        ++undecodable;
        continue;
      }
      ++decoded;
      QueuedFrame q;
      io::RawField& f = q.raw;
      f.host_utime = raw.utime;
      f.arrival_ns = steady_ns();
      f.board_utime = raw.board_utime;
      f.seq = static_cast<std::uint32_t>(raw.seq);
      f.num_sensors = std::min<int>(raw.num_sensors, io::kMaxSensors);
      std::uint64_t saturated = 0;
      for (int j = 0; j < f.num_sensors; ++j) {
        for (int a = 0; a < 3; ++a) f.field_T[j][a] = raw.field_T[j][a];
        f.sensor_status[j] = raw.sensor_status[j];
        f.sample_utime[j] = raw.sample_utime[j];
        f.address[j] = static_cast<std::uint8_t>(setup.sensors[std::min(j, setup.num_sensors() - 1)].i2c_address);
        saturated += raw.sensor_status[j] == io::kSensorSaturated;
      }
      // The recorded clocks, mapped as live: the running minimum of (host
      // receive - board close) over the log, restarted when the board clock
      // went back (a board reset). The recorded age of each measurement at
      // its arrival is kept: its steady time is now - (utime - sample time).
      if (have_board && f.board_utime < last_board_utime) clock.reset();
      have_board = true;
      last_board_utime = f.board_utime;
      clock.observe(f.host_utime, f.board_utime);
      q.board_to_steady_us = clock.offset_us() + (f.arrival_ns / 1000 - f.host_utime);
      {
        std::lock_guard<std::mutex> lock(stats_mutex);
        ++stream_stats.frames_ok;
        stream_stats.samples_saturated += saturated;
      }
      estimate_and_publish(q);
    }
    if (undecodable > 0) {
      std::fprintf(stderr, "ballchain_server: %s: %" PRIu64 " %s events did not decode as raw_field_t\n",
                   options.replay_log.c_str(), undecodable, channels.raw.c_str());
    }
    std::fprintf(stderr, "ballchain_server: replayed %" PRIu64 " frames from %s\n", decoded,
                 options.replay_log.c_str());
    publish_status(steady_ns());
    return 0;
  }
};

Server::Server(const Setup& setup, ServerOptions options, ::lcm::LCM& lcm)
    : impl_(new Impl(setup, std::move(options), lcm)) {}

Server::~Server() { delete impl_; }

int Server::run(const std::atomic<bool>& stop) {
  Impl& s = *impl_;
  if (!s.options.replay_log.empty()) return s.run_replay(stop);
  io::SerialPort port;
  try {
    port.open(s.options.device, s.options.baud);
  } catch (const io::SerialError& e) {
    std::fprintf(stderr, "ballchain_server: %s\n", e.what());
    return 1;
  }
  std::fprintf(stderr, "ballchain_server: reading %s at %d baud; publishing %s, %s, %s\n", s.options.device.c_str(),
               s.options.baud, s.channels.raw.c_str(), s.channels.shape.c_str(), s.channels.status.c_str());
  std::thread worker([&s] { s.worker_loop(); });
  s.reader_loop(port, stop);
  {
    std::lock_guard<std::mutex> lock(s.ring_mutex);
    s.reader_done = true;
  }
  s.ring_cv.notify_one();
  worker.join();
  return 0;
}

ServerTotals Server::totals() const {
  const Impl& s = *impl_;
  ServerTotals t;
  {
    std::lock_guard<std::mutex> lock(s.stats_mutex);
    t.frames_ok = s.stream_stats.frames_ok;
    t.frames_rejected = s.stream_stats.frames_rejected();
    t.sequence_gaps = s.stream_stats.frames_dropped;
    t.bytes_discarded = s.stream_stats.bytes_discarded;
    t.reconnects = s.reconnects;
    t.samples_saturated = s.stream_stats.samples_saturated;
  }
  {
    std::lock_guard<std::mutex> lock(s.ring_mutex);
    t.host_queue_drops = s.host_queue_drops;
  }
  t.frames_dropped = t.sequence_gaps + t.host_queue_drops;
  std::lock_guard<std::mutex> lock(s.totals_mutex);
  t.estimates = s.estimates;
  t.skipped = s.skipped;
  t.raw_published = s.raw_published;
  t.estimates_converged = s.converged;
  t.estimates_not_converged = s.not_converged;
  std::uint64_t total = 0;
  for (std::uint64_t c : s.histogram) total += c;
  if (total > 0) {
    auto quantile = [&](double q) {
      const std::uint64_t rank = static_cast<std::uint64_t>(q * (total - 1));
      std::uint64_t seen = 0;
      for (int i = 0; i < kHistogramBins; ++i) {
        seen += s.histogram[i];
        if (seen > rank) return static_cast<double>(i);
      }
      return static_cast<double>(kHistogramBins - 1);
    };
    t.latency_p50_us = quantile(0.5);
    t.latency_p99_us = quantile(0.99);
    for (int i = kHistogramBins - 1; i >= 0; --i) {
      if (s.histogram[i] > 0) {
        t.latency_max_us = i;
        break;
      }
    }
  }
  return t;
}

std::string Server::summary_line() const {
  const ServerTotals t = totals();
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "frames_ok %" PRIu64 ", frames_bad_crc %" PRIu64 ", frames_dropped %" PRIu64
                " (sequence gaps %" PRIu64 ", host queue %" PRIu64 "), bytes_discarded %" PRIu64
                ", estimates %" PRIu64 " (converged %" PRIu64 ", skipped frames %" PRIu64 "), reconnects %" PRIu64
                ", latency p50 %.0f us p99 %.0f us max %.0f us, samples_saturated %" PRIu64,
                t.frames_ok, t.frames_rejected, t.frames_dropped, t.sequence_gaps, t.host_queue_drops,
                t.bytes_discarded, t.estimates, t.estimates_converged, t.skipped, t.reconnects, t.latency_p50_us,
                t.latency_p99_us, t.latency_max_us, t.samples_saturated);
  return buf;
}

}  // namespace ballchain::lcm
