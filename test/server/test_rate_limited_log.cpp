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

TEST(RateLimitedLog, AnEmptySinkFallsBackToStderr) {
  RateLimitedLog log{ballchain::server::LogSink{}};
  testing::internal::CaptureStderr();
  log.line("to stderr");
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "ballchain_server: to stderr\n");
}

}  // namespace
