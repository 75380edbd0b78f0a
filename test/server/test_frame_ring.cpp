// SPDX-License-Identifier: BSD-3-Clause
// FrameRing: the queue between the reader and the worker thread.
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "ballchain/server/frame_ring.hpp"

namespace {

using ballchain::server::FrameRing;
using ballchain::server::QueuedFrame;
using namespace std::chrono_literals;

QueuedFrame frame(std::uint32_t seq) {
  QueuedFrame q;
  q.raw.seq = seq;
  q.board_to_steady_us = 10 * seq;
  return q;
}

TEST(FrameRing, TakesEverythingQueuedOldestFirst) {
  FrameRing ring;
  auto batch = std::make_unique<FrameRing::Batch>();
  for (std::uint32_t i = 0; i < 5; ++i) ring.push(frame(i));
  bool closed = true;
  ASSERT_EQ(ring.take_all(*batch, 0ms, &closed), 5u);
  EXPECT_FALSE(closed);
  for (std::uint32_t i = 0; i < 5; ++i) {
    EXPECT_EQ((*batch)[i].raw.seq, i);
    EXPECT_EQ((*batch)[i].board_to_steady_us, 10 * i);
  }
  EXPECT_EQ(ring.take_all(*batch, 0ms, &closed), 0u);
  EXPECT_EQ(ring.drops(), 0u);
}

TEST(FrameRing, AFullRingOverwritesTheOldestAndCountsIt) {
  FrameRing ring;
  auto batch = std::make_unique<FrameRing::Batch>();
  const std::uint32_t n = FrameRing::kCapacity + 10;
  for (std::uint32_t i = 0; i < n; ++i) ring.push(frame(i));
  EXPECT_EQ(ring.drops(), 10u);
  ASSERT_EQ(ring.take_all(*batch, 0ms, nullptr), FrameRing::kCapacity);
  EXPECT_EQ((*batch)[0].raw.seq, 10u);
  EXPECT_EQ((*batch)[FrameRing::kCapacity - 1].raw.seq, n - 1);
  // Wrapped around: order still holds on the next round.
  for (std::uint32_t i = 0; i < 3; ++i) ring.push(frame(100 + i));
  ASSERT_EQ(ring.take_all(*batch, 0ms, nullptr), 3u);
  EXPECT_EQ((*batch)[2].raw.seq, 102u);
}

TEST(FrameRing, APushWakesAWaitingWorkerAndCloseEndsIt) {
  FrameRing ring;
  auto batch = std::make_unique<FrameRing::Batch>();
  std::thread reader([&] {
    std::this_thread::sleep_for(50ms);
    ring.push(frame(7));
    std::this_thread::sleep_for(50ms);
    ring.push(frame(8));
    ring.close();
  });
  const auto t0 = std::chrono::steady_clock::now();
  bool closed = false;
  std::size_t n = ring.take_all(*batch, 5000ms, &closed);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2000ms) << "the push did not wake the worker";
  ASSERT_EQ(n, 1u);
  EXPECT_EQ((*batch)[0].raw.seq, 7u);
  std::size_t total = n;
  while (!closed) total += ring.take_all(*batch, 5000ms, &closed);
  reader.join();
  total += ring.take_all(*batch, 0ms, &closed);
  EXPECT_EQ(total, 2u);  // the frame queued before close() is not lost
  EXPECT_TRUE(closed);
}

}  // namespace
