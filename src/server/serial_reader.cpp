// SPDX-License-Identifier: BSD-3-Clause
// The serial reader: the board's byte stream into frames for the ring, the
// board clock mapped to the host's, the settings handshake, and one log line
// for each kind of trouble on the line.

#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <thread>

#include "ballchain/io/board_clock.hpp"
#include "ballchain/lcm/convert.hpp"
#include "reader.hpp"
#include "settings_sync.hpp"
#include "wire_text.hpp"

namespace ballchain::server::detail {
namespace {

using lcm::steady_ns;
using lcm::wall_utime;

bool setup_has_address(const Setup& setup, int address) {
  for (const SensorSpec& sensor : setup.sensors) {
    if (sensor.i2c_address == address) return true;
  }
  return false;
}

class SerialReader {
 public:
  explicit SerialReader(const ReaderContext& context) : c_(context) {}
  void run(io::SerialPort& port, const std::atomic<bool>& stop);

 private:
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
    const std::uint64_t n = c_.counts.update([](SourceCounts& c) { return ++c.time_faults; });
    c_.log.print("board-clock-stalled",
                 c_.options.device + ": the board's clock does not advance (board_utime " + std::to_string(f.board_utime) +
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
          c_.log.print("board-reset", c_.options.device + ": the board restarted (sequence number " + from +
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
        c_.ring.push(q);
        for (int j = 0; j < f.num_sensors; ++j) {
          if (f.sensor_status[j] != 0) {
            c_.log.print("sensor-status-" + std::to_string(f.address[j]) + "-" + std::to_string(f.sensor_status[j]),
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
        c_.log.line(line);
        break;
      }
      case io::StreamEvent::kError: {
        const ballchain_wire_error_t& e = stream.error();
        // Address 0 is the bus or every sensor; any other must be one of the setup's.
        if (e.address != 0 && !setup_has_address(c_.setup, e.address)) {
          c_.counts.update([](SourceCounts& c) { ++c.protocol_errors; });
          c_.log.print("board-error-unknown-address",
                       "board reports an ERROR (" + std::string(error_code_name(e.code)) + ") for sensor " +
                           hex2(e.address) + ", which the setup does not have (counted as a protocol error)");
          break;
        }
        if (e.code == BALLCHAIN_ERROR_BAD_SETTINGS) {  // SettingsSync says which and what
          link.settings.on_error(e);
          break;
        }
        c_.log.print("board-error-" + std::to_string(e.address) + "-" + std::to_string(e.code),
                     "board reports sensor " + hex2(e.address) + ": " + error_code_name(e.code) + " (detail " +
                         hex2(e.detail) + ", failure " + std::to_string(e.failures) + ", at frame " +
                         std::to_string(e.seq) + ")");
        break;
      }
      case io::StreamEvent::kBadCrc:
      case io::StreamEvent::kTooLong:
        c_.log.print("bad-frames", c_.options.device + ": frames rejected (bad CRC or length): " +
                                       std::to_string(stream.stats().frames_bad_crc) + " bad CRC, " +
                                       std::to_string(stream.stats().frames_too_long) +
                                       " too long so far; noise on the line, or a wrong baud rate?");
        break;
      case io::StreamEvent::kBadVersion:
        c_.log.print("bad-version", c_.options.device + ": board speaks protocol " +
                                        std::to_string(stream.last_bad_version()) + ", this host speaks " +
                                        std::to_string(BALLCHAIN_WIRE_VERSION) + " (update the firmware or the host)",
                     60.0);
        break;
      case io::StreamEvent::kMalformed:
        c_.log.print("malformed", c_.options.device + ": a frame with a good CRC did not parse (protocol mismatch?): " +
                                      std::to_string(stream.stats().frames_malformed) + " so far");
        break;
      case io::StreamEvent::kOther:
        c_.log.print("unknown-type", c_.options.device + ": frames of a type this host does not know (newer firmware?): " +
                                         std::to_string(stream.stats().other_frames) + " so far",
                     60.0);
        break;
      case io::StreamEvent::kNone:
        break;
    }
  }

  void publish_stats(const io::FrameStream& stream, bool is_connected) {
    c_.counts.update([&](SourceCounts& c) {
      c.stream = stream.stats();
      c.connected = is_connected;
    });
  }

  const ReaderContext c_;
};

void SerialReader::run(io::SerialPort& port, const std::atomic<bool>& stop) {
  io::FrameStream stream;
  Link link(c_.setup, c_.log);
  std::uint8_t buffer[4096];
  std::int64_t last_attempt_ns = 0;
  bool was_connected = true;
  start_link(link, port, stream);
  publish_stats(stream, true);
  while (!stop.load(std::memory_order_relaxed)) {
    if (!port.is_open()) {
      const std::int64_t now = steady_ns();
      if (now - last_attempt_ns < static_cast<std::int64_t>(c_.options.reconnect_interval_ms) * 1000000) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
        continue;
      }
      last_attempt_ns = now;
      try {
        port.open(c_.options.device, c_.options.baud);
      } catch (const io::SerialError& e) {
        c_.log.print("reopen", std::string(e.what()) + "; retrying every " +
                                   std::to_string(c_.options.reconnect_interval_ms) + " ms");
        continue;
      }
      stream.restart();
      c_.counts.update([](SourceCounts& c) { ++c.reconnects; });
      c_.log.line(c_.options.device + ": reconnected");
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
        c_.log.line(c_.options.device + ": device disconnected (" +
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

}  // namespace

void read_serial(io::SerialPort& port, const ReaderContext& context, const std::atomic<bool>& stop) {
  SerialReader(context).run(port, stop);
}

}  // namespace ballchain::server::detail
