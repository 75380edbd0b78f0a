// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Where the view's messages come from: live LCM (the four channels,
// subscribed, nothing else decoded) or an lcm-logger file played at its
// recorded pace. Both hand each message to StreamState::on_message, so a
// replay draws exactly what the live view would have.

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>

#include "stream_state.hpp"

namespace ballchain::view {

/// A failure the user can act on, one line (LCM that cannot start, a log that cannot be read).
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class LiveInput {
 public:
  /// Throws InputError when LCM cannot start on `url`.
  LiveInput(const std::string& url, const ::ballchain::lcm::Channels& channels, StreamState& state);
  /// Handles the messages that arrive within `timeout_ms`.
  void handle(int timeout_ms);

 private:
  void on_message(const ::lcm::ReceiveBuffer* buffer, const std::string& channel);

  ::lcm::LCM lcm_;
  StreamState& state_;
};

class LogReplay {
 public:
  /// Opens the log and reads its first event. Throws InputError: not a
  /// regular file, unreadable, or no lcm-logger event in it ("not an lcm log").
  LogReplay(const std::string& path, StreamState& state);
  /// Hands over every event due by `now_ns` (steady clock: the first event
  /// is due at the first call, the others at their recorded spacing; a
  /// pause over 1 s in the log is skipped). False once the log has ended.
  bool advance(std::int64_t now_ns);
  std::uint64_t events() const { return events_; }

 private:
  std::string path_;
  std::unique_ptr<::lcm::LogFile> log_;
  StreamState& state_;
  const ::lcm::LogEvent* next_ = nullptr;
  std::int64_t anchor_log_utime_ = 0, anchor_ns_ = -1;
  std::uint64_t events_ = 0;
};

}  // namespace ballchain::view
