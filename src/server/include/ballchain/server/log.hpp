#pragma once
// Where the server's lines go. The engine never writes to stderr itself: the
// embedding program sets ServerOptions::log (the daemon keeps the default,
// stderr), and every problem line passes through a RateLimitedLog.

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
/// line of that kind says how many were suppressed in between. Thread-safe.
class RateLimitedLog {
 public:
  explicit RateLimitedLog(LogSink sink);
  /// `message` unless a line of kind `key` went out less than `interval_s` ago.
  void print(const std::string& key, const std::string& message, double interval_s = 5.0);
  /// Always `message` (start-up, connect, summary lines).
  void line(const std::string& message);

 private:
  struct Entry {
    bool printed = false;
    std::int64_t last_ns = 0;
    std::uint64_t suppressed = 0;
  };
  LogSink sink_;
  std::mutex mutex_;  // also serialises the sink's calls
  std::map<std::string, Entry> entries_;
};

}  // namespace ballchain::server
