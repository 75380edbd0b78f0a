// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The settings handshake of a serial connection (private to
// ballchain::server; the serial reader's).

#include <cstdint>
#include <string>
#include <vector>

#include "ballchain/io/frame_stream.hpp"
#include "ballchain/io/serial_port.hpp"
#include "ballchain/server/log.hpp"
#include "ballchain/setup.hpp"

namespace ballchain::server::detail {

/// Sends the setup's sensor settings to the board (CMD_SET_SETTINGS) when a
/// connection starts or the board resets, checks the INFO that answers
/// (or an ERROR BAD_SETTINGS) and retries a few times. Reader thread only.
class SettingsSync {
 public:
  static constexpr int kMaxAttempts = 4;                // the first send and three retries
  static constexpr std::int64_t kAnswerNs = 500000000;  // an attempt's answers are judged after this long

  SettingsSync(const Setup& setup, RateLimitedLog& log);

  bool active() const { return !wanted_.empty(); }

  /// A new connection: the settings go out with the board's next frame (a
  /// board that resets when its port opens is still booting now and would
  /// not hear them), with kMaxAttempts attempts.
  void start();

  /// The board restarted: its settings are the defaults again, so they go
  /// out again, but the attempts count on since the last success. A board
  /// that restarts while a command awaits its answer is counted: one that
  /// does so after every command gets kMaxAttempts of them, then up.
  void on_board_reset();

  /// A DATA frame: after the board confirmed the settings, the first
  /// converted sample of each sensor must carry them too (a board whose INFO
  /// says one thing and whose samples another is not believed).
  void on_data(const io::FrameStream& stream);

  /// Any good frame from the board: it is listening.
  void on_frame(io::SerialPort& port, std::int64_t now_ns);

  /// An INFO: success as soon as every sensor has the setup's settings;
  /// otherwise what differs is kept for the verdict at the deadline (with
  /// per-sensor commands every command is answered by its own INFO, and a
  /// periodic INFO may predate the commands).
  void on_info(const io::FrameStream& stream);

  /// An ERROR BAD_SETTINGS: that command was refused (the board keeps the
  /// old settings); the verdict comes at the deadline with the rest.
  void on_error(const ballchain_wire_error_t& e);

  /// Every reader loop iteration: the verdict of an attempt at its deadline.
  void poll(io::SerialPort& port, std::int64_t now_ns);

 private:
  struct Wanted {
    ballchain_wire_settings_t settings;
    std::string name;
  };
  enum State { kIdle, kArmed, kWaiting, kDone, kGaveUp };

  void give_up();

  void send(io::SerialPort& port, std::int64_t now_ns);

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

}  // namespace ballchain::server::detail
