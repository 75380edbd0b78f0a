// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Where the server's lines go. The engine never writes to stderr itself: the
// embedding program sets ServerOptions::log (the daemon keeps the default,
// stderr), and every problem line passes through a RateLimitedLog.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <string_view>

namespace ballchain::server {

/// Receives one line (no trailing newline). Called from the reader and the
/// worker thread; a sink that is not thread-safe must lock.
using LogSink = std::function<void(std::string_view line)>;

/// The daemon's sink: "ballchain_server: " + line on stderr.
LogSink stderr_sink();

/// One line per kind of problem (a key), at most once per interval; the next
/// line of that kind says how many were suppressed in between. Over all
/// kinds together a token bucket (kBurst lines, then kLinesPerSecond) bounds
/// what reaches the sink, so a flood of distinct kinds (2,048 ERROR frames
/// for 2,048 addresses and codes) is a few lines, not one each; the next line
/// that passes says how many the bucket held back. At most kMaxKinds keys are
/// remembered (a flood of distinct keys must not grow memory): beyond them
/// every new kind shares one entry. Thread-safe.
class RateLimitedLog {
 public:
  static constexpr int kBurst = 10;
  static constexpr double kLinesPerSecond = 1.0;
  static constexpr std::size_t kMaxKinds = 64;

  explicit RateLimitedLog(LogSink sink);
  /// `message` unless a line of kind `key` went out less than `interval_s` ago
  /// or the bucket is empty.
  void print(const std::string& key, const std::string& message, double interval_s = 5.0);
  /// Always `message` (start-up, connect, summary lines): not limited.
  void line(const std::string& message);
  /// Kinds remembered (at most kMaxKinds + 1, the shared entry).
  std::size_t kinds() const;

 private:
  struct Entry {
    bool printed = false;
    std::int64_t last_ns = 0;
    std::uint64_t suppressed = 0;
  };
  LogSink sink_;
  mutable std::mutex mutex_;  // also serialises the sink's calls
  std::map<std::string, Entry> entries_;
  Entry overflow_;  // the kinds beyond kMaxKinds
  double tokens_ = kBurst;
  std::int64_t tokens_ns_ = 0;
  std::uint64_t held_back_ = 0;  // lines the bucket refused since the last line out
};

}  // namespace ballchain::server
