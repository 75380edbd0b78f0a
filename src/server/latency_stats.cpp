// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/server/latency_stats.hpp"

#include <algorithm>
#include <cstdio>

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
  max_us_ = count_ == 0 ? latency_us : std::max(max_us_, latency_us);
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
  r.max_us = static_cast<double>(max_us_);
  return r;
}

std::string LatencyStats::quantile_text(double us) {
  if (us >= kBins - 1) return ">= " + std::to_string((kBins - 1) / 1000) + " ms";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.0f us", us);
  return buf;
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
