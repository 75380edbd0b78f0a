// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/server/latency_stats.hpp"

#include <algorithm>

namespace ballchain::server {

LatencyStats::LatencyStats() : histogram_(kBins, 0) {
  window_.reserve(1 << 16);
  spare_.reserve(1 << 16);
}

void LatencyStats::record(std::int64_t latency_us) {
  const std::size_t bin = static_cast<std::size_t>(std::clamp<std::int64_t>(latency_us, 0, kBins - 1));
  const std::int32_t capped = static_cast<std::int32_t>(std::min<std::int64_t>(latency_us, 1 << 30));
  std::lock_guard<std::mutex> lock(mutex_);
  ++histogram_[bin];
  ++count_;
  window_.push_back(capped);
}

LatencyStats::Run LatencyStats::snapshot() const {
  std::lock_guard<std::mutex> lock(mutex_);
  Run r;
  r.count = count_;
  if (count_ == 0) return r;
  auto quantile = [&](double q) {
    const std::uint64_t rank = static_cast<std::uint64_t>(q * static_cast<double>(count_ - 1));
    std::uint64_t seen = 0;
    for (int i = 0; i < kBins; ++i) {
      seen += histogram_[i];
      if (seen > rank) return static_cast<double>(i);
    }
    return static_cast<double>(kBins - 1);
  };
  r.p50_us = quantile(0.5);
  r.p99_us = quantile(0.99);
  for (int i = kBins - 1; i >= 0; --i) {
    if (histogram_[i] > 0) {
      r.max_us = i;
      break;
    }
  }
  return r;
}

LatencyStats::Window LatencyStats::take_window() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    spare_.clear();
    window_.swap(spare_);  // the worker goes on recording into the emptied vector
  }
  Window w;
  w.count = spare_.size();
  if (spare_.empty()) return w;
  auto mid = spare_.begin() + spare_.size() / 2;
  std::nth_element(spare_.begin(), mid, spare_.end());
  w.p50_us = *mid;
  w.max_us = *std::max_element(spare_.begin(), spare_.end());
  return w;
}

}  // namespace ballchain::server
