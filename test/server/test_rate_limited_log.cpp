// SPDX-License-Identifier: BSD-3-Clause
// RateLimitedLog and the log sink: lines go to the sink the embedding
// program sets, one per kind per interval, then how many were suppressed.
#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include "ballchain/server/log.hpp"

namespace {

using ballchain::server::RateLimitedLog;

TEST(RateLimitedLog, OneLinePerKindPerIntervalThenTheSuppressedCount) {
  std::vector<std::string> lines;
  RateLimitedLog log([&](std::string_view l) { lines.emplace_back(l); });
  for (int i = 0; i < 5; ++i) log.print("a", "problem a", 0.2);
  log.print("b", "problem b", 0.2);
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[0], "problem a");
  EXPECT_EQ(lines[1], "problem b");
  std::this_thread::sleep_for(std::chrono::milliseconds(250));
  log.print("a", "problem a", 0.2);
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_EQ(lines[2], "problem a (4 more like it since the last report)");
  log.line("always");
  log.line("always");
  EXPECT_EQ(lines.size(), 5u);
}

TEST(RateLimitedLog, AFloodOfDistinctKindsIsAFewLinesAndBoundedMemory) {
  // 2,048 ERROR frames of distinct (address, code) gave 2,048 lines, and a
  // soak of random ones grew the key map without bound.
  std::vector<std::string> lines;
  RateLimitedLog log([&](std::string_view l) { lines.emplace_back(l); });
  for (int i = 0; i < 2048; ++i) log.print("board-error-" + std::to_string(i), "error " + std::to_string(i));
  EXPECT_EQ(lines.size(), static_cast<std::size_t>(RateLimitedLog::kBurst));
  EXPECT_LE(log.kinds(), RateLimitedLog::kMaxKinds + 1);
  // After a second the bucket lets one through, saying what it held back.
  std::this_thread::sleep_for(std::chrono::milliseconds(1100));
  log.print("new-kind", "new kind");
  ASSERT_EQ(lines.size(), static_cast<std::size_t>(RateLimitedLog::kBurst) + 1);
  EXPECT_EQ(lines.back(), "new kind [2038 lines held back by the log's rate limit]");
  // line() is never limited.
  for (int i = 0; i < 50; ++i) log.line("always");
  EXPECT_EQ(lines.size(), static_cast<std::size_t>(RateLimitedLog::kBurst) + 51);
}

TEST(RateLimitedLog, AnEmptySinkFallsBackToStderr) {
  RateLimitedLog log{ballchain::server::LogSink{}};
  testing::internal::CaptureStderr();
  log.line("to stderr");
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "ballchain_server: to stderr\n");
}

}  // namespace
