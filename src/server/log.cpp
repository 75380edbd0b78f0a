#include "ballchain/server/log.hpp"

#include <chrono>
#include <cstdio>
#include <utility>

namespace ballchain::server {

LogSink stderr_sink() {
  return [](std::string_view line) {
    std::fprintf(stderr, "ballchain_server: %.*s\n", static_cast<int>(line.size()), line.data());
  };
}

RateLimitedLog::RateLimitedLog(LogSink sink) : sink_(sink ? std::move(sink) : stderr_sink()) {}

void RateLimitedLog::print(const std::string& key, const std::string& message, double interval_s) {
  const std::int64_t now = std::chrono::duration_cast<std::chrono::nanoseconds>(
                               std::chrono::steady_clock::now().time_since_epoch())
                               .count();
  std::lock_guard<std::mutex> lock(mutex_);
  Entry& e = entries_[key];
  if (e.printed && now - e.last_ns < static_cast<std::int64_t>(interval_s * 1e9)) {
    ++e.suppressed;
    return;
  }
  if (e.suppressed > 0) {
    sink_(message + " (" + std::to_string(e.suppressed) + " more like it since the last report)");
  } else {
    sink_(message);
  }
  e.printed = true;
  e.last_ns = now;
  e.suppressed = 0;
}

void RateLimitedLog::line(const std::string& message) {
  std::lock_guard<std::mutex> lock(mutex_);
  sink_(message);
}

}  // namespace ballchain::server
