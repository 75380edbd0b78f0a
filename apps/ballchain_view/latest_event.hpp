// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// A one-slot mailbox between the LCM thread and the browsers' threads: the
// LCM thread publishes the newest snapshot, each client waits for a newer
// one than it sent last. A slow client skips snapshots instead of queueing
// them, so no client can hold memory or back up the publisher.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>

namespace ballchain::view {

class LatestEvent {
 public:
  /// Replaces the snapshot and wakes every waiting client. Never blocks on a client.
  void publish(std::string text) {
    auto next = std::make_shared<const std::string>(std::move(text));
    {
      std::lock_guard<std::mutex> lock(mutex_);
      text_ = std::move(next);
      ++version_;
    }
    changed_.notify_all();
  }

  /// Waits up to `timeout` for a snapshot newer than `*version`; returns it
  /// (and updates `*version`), or nullptr on timeout or stop().
  std::shared_ptr<const std::string> wait_newer(std::uint64_t* version, std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (!changed_.wait_for(lock, timeout, [&] { return stopped_ || version_ > *version; }) || stopped_) return nullptr;
    *version = version_;
    return text_;
  }

  /// Wakes every waiter for good (shutdown).
  void stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopped_ = true;
    }
    changed_.notify_all();
  }

 private:
  std::mutex mutex_;
  std::condition_variable changed_;
  std::shared_ptr<const std::string> text_;
  std::uint64_t version_ = 0;
  bool stopped_ = false;
};

}  // namespace ballchain::view
