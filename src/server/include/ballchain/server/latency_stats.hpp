// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// LatencyStats: the server's latency figures, measurement to the return of
// the SHAPE publish call. The worker records every estimate; totals() (any
// thread) reads the run's histogram and the STATUS report takes the window
// since the previous report. One mutex guards both, so a reader never sees a
// histogram the worker is writing.

#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

namespace ballchain::server {

class LatencyStats {
 public:
  /// 1 us bins; the last one collects everything >= 100 ms.
  static constexpr int kBins = 100001;

  LatencyStats();

  /// One latency, microseconds (negative counts as 0 in the histogram).
  /// Thread-safe.
  void record(std::int64_t latency_us);

  /// The whole run: quantiles from the histogram (to the microsecond; a
  /// quantile in the last bin is kBins - 1, i.e. ">= 100 ms"), the exact
  /// maximum.
  struct Run {
    std::uint64_t count = 0;
    double p50_us = 0, p99_us = 0, max_us = 0;
  };
  Run snapshot() const;

  /// Since the previous take_window() (exact median and maximum); starts a
  /// new window.
  struct Window {
    std::uint64_t count = 0;
    double p50_us = 0, max_us = 0;
  };
  Window take_window();

  /// "850 us", or ">= 100 ms" for a histogram quantile in the last bin.
  static std::string quantile_text(double us);

 private:
  mutable std::mutex mutex_;
  std::vector<std::uint64_t> histogram_;  // under mutex_
  std::uint64_t count_ = 0;               // under mutex_
  std::int64_t max_us_ = 0;               // under mutex_
  std::vector<std::int32_t> window_;      // under mutex_
  std::vector<std::int32_t> spare_;       // take_window() only: swapped with window_
};

}  // namespace ballchain::server
