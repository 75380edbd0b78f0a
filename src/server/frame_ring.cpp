// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/server/frame_ring.hpp"

namespace ballchain::server {

void FrameRing::push(const QueuedFrame& frame) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (count_ == kCapacity) {  // full: overwrite the oldest
      head_ = (head_ + 1) % kCapacity;
      --count_;
      ++drops_;
    }
    ring_[(head_ + count_) % kCapacity] = frame;
    ++count_;
  }
  cv_.notify_one();
}

std::size_t FrameRing::take_all(Batch& out, std::chrono::milliseconds timeout, bool* closed) {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return count_ > 0 || closed_; });
  const std::size_t n = count_;
  for (std::size_t i = 0; i < n; ++i) out[i] = ring_[(head_ + i) % kCapacity];
  head_ = (head_ + n) % kCapacity;
  count_ = 0;
  if (closed != nullptr) *closed = closed_;
  return n;
}

void FrameRing::close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
  }
  cv_.notify_one();
}

std::uint64_t FrameRing::drops() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return drops_;
}

}  // namespace ballchain::server
