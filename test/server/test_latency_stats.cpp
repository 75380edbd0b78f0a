// SPDX-License-Identifier: BSD-3-Clause
// LatencyStats: the run's quantiles from the histogram, the window since the
// previous report, and record() racing snapshot()/take_window() (built with
// -fsanitize=thread this proves the lock; see docs/host.md).
#include <gtest/gtest.h>

#include <atomic>
#include <thread>
#include <vector>

#include "ballchain/server/latency_stats.hpp"

namespace {

using ballchain::server::LatencyStats;

TEST(LatencyStats, QuantilesOfTheRunToTheMicrosecond) {
  LatencyStats s;
  EXPECT_EQ(s.snapshot().count, 0u);
  for (int i = 1; i <= 100; ++i) s.record(i);
  const LatencyStats::Run r = s.snapshot();
  EXPECT_EQ(r.count, 100u);
  EXPECT_EQ(r.p50_us, 50);
  EXPECT_EQ(r.p99_us, 99);
  EXPECT_EQ(r.max_us, 100);
}

TEST(LatencyStats, NegativeCountsAsZeroAndTheLastBinCollectsTheSlowOnes) {
  LatencyStats s;
  for (int i = 0; i < 50; ++i) s.record(-5);
  for (int i = 0; i < 50; ++i) s.record(10'000'000 + i);
  const LatencyStats::Run r = s.snapshot();
  EXPECT_EQ(r.p50_us, 0);
  EXPECT_EQ(r.p99_us, LatencyStats::kBins - 1);
  EXPECT_EQ(r.max_us, 10'000'049) << "the maximum is exact";
  // The summary prints a quantile in the last bin as what it is, a bound
  // (it used to print "p99 100000 us max 100000 us").
  EXPECT_EQ(LatencyStats::quantile_text(r.p99_us), ">= 100 ms");
  EXPECT_EQ(LatencyStats::quantile_text(850), "850 us");
}

TEST(LatencyStats, WindowIsSinceThePreviousTakeAndExact) {
  LatencyStats s;
  for (int v : {300, 100, 200, 150000}) s.record(v);
  LatencyStats::Window w = s.take_window();
  EXPECT_EQ(w.count, 4u);
  EXPECT_EQ(w.p50_us, 300);    // upper median of 100, 200, 300, 150000
  EXPECT_EQ(w.max_us, 150000);  // exact, beyond the histogram's range
  w = s.take_window();
  EXPECT_EQ(w.count, 0u);
  EXPECT_EQ(w.max_us, 0);
  s.record(7);
  EXPECT_EQ(s.take_window().p50_us, 7);
  EXPECT_EQ(s.snapshot().count, 5u);  // the run keeps everything
}

// The worker records while totals() and STATUS read: every record is seen
// exactly once and the quantiles stay inside the recorded range.
TEST(LatencyStats, ConcurrentRecordAndSnapshot) {
  LatencyStats s;
  constexpr int kWriters = 2, kPerWriter = 50000;
  std::atomic<bool> done{false};
  std::uint64_t windowed = 0;
  std::thread reader([&] {
    while (!done.load()) {
      const LatencyStats::Run r = s.snapshot();
      if (r.count > 0) {
        EXPECT_GE(r.p50_us, 10);
        EXPECT_LE(r.max_us, 1009);
      }
      windowed += s.take_window().count;
    }
  });
  std::vector<std::thread> writers;
  for (int w = 0; w < kWriters; ++w) {
    writers.emplace_back([&s, w] {
      for (int i = 0; i < kPerWriter; ++i) s.record(10 + (i + w) % 1000);
    });
  }
  for (auto& t : writers) t.join();
  done.store(true);
  reader.join();
  windowed += s.take_window().count;
  EXPECT_EQ(s.snapshot().count, static_cast<std::uint64_t>(kWriters * kPerWriter));
  EXPECT_EQ(windowed, static_cast<std::uint64_t>(kWriters * kPerWriter));
}

}  // namespace
