// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/server/log.hpp"

#include <algorithm>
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
  auto it = entries_.find(key);
  if (it == entries_.end() && entries_.size() < kMaxKinds) it = entries_.emplace(key, Entry{}).first;
  const bool shared = it == entries_.end();
  Entry& e = shared ? overflow_ : it->second;
  if (e.printed && now - e.last_ns < static_cast<std::int64_t>(interval_s * 1e9)) {
    ++(shared ? held_back_ : e.suppressed);  // the shared entry's kinds differ: no "more like it"
    return;
  }
  // The bucket over all kinds.
  if (tokens_ns_ != 0) tokens_ = std::min<double>(kBurst, tokens_ + (now - tokens_ns_) * 1e-9 * kLinesPerSecond);
  tokens_ns_ = now;
  if (tokens_ < 1.0) {
    if (!shared) ++e.suppressed;
    ++held_back_;
    return;
  }
  tokens_ -= 1.0;
  std::string out = message;
  if (e.suppressed > 0) {
    out += " (" + std::to_string(e.suppressed) + " more like it since the last report)";
  }
  if (held_back_ > 0) {
    out += " [" + std::to_string(held_back_) + " lines held back by the log's rate limit]";
  }
  sink_(out);
  e.printed = true;
  e.last_ns = now;
  e.suppressed = 0;
  held_back_ = 0;
}

std::size_t RateLimitedLog::kinds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return entries_.size() + (overflow_.printed ? 1 : 0);
}

void RateLimitedLog::line(const std::string& message) {
  std::lock_guard<std::mutex> lock(mutex_);
  sink_(message);
}

}  // namespace ballchain::server
