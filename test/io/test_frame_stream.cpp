// SPDX-License-Identifier: BSD-3-Clause
// FrameStream: golden frames decoded to the fields docs/protocol.md states,
// saturated samples refused, statistics for garbage, bad CRCs, sequence gaps,
// wraps and board resets; BoardClock's mapping.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "ballchain/io/board_clock.hpp"
#include "ballchain/io/frame_stream.hpp"

namespace {

using ballchain::io::FrameStream;
using ballchain::io::StreamEvent;
using Bytes = std::vector<std::uint8_t>;

Bytes read_hex(const std::string& name) {
  std::ifstream in(std::string(BALLCHAIN_WIRE_GOLDEN_DIR) + "/" + name + ".hex");
  EXPECT_TRUE(in.good()) << name;
  Bytes out;
  std::string tok;
  while (in >> tok) out.push_back(static_cast<std::uint8_t>(std::stoul(tok, nullptr, 16)));
  return out;
}

// Feeds bytes; returns the events other than kNone.
std::vector<StreamEvent> feed(FrameStream& s, const Bytes& bytes) {
  std::vector<StreamEvent> events;
  for (std::uint8_t b : bytes) {
    const StreamEvent e = s.push(b, 1000, 2000);
    if (e != StreamEvent::kNone) events.push_back(e);
  }
  return events;
}

// A four-sensor data frame from the shared encoder.
Bytes data_frame(std::uint32_t seq, std::uint32_t board_utime, std::int16_t x_counts = 100) {
  ballchain_wire_data_t d{};
  d.seq = seq;
  d.board_utime = board_utime;
  d.num_sensors = 4;
  for (int j = 0; j < 4; ++j) {
    d.sensors[j].address = static_cast<std::uint8_t>(0x0C + j);
    d.sensors[j].gain_sel = 7;
    d.sensors[j].hallconf = 0xC;
    d.sensors[j].raw_x = static_cast<std::uint16_t>(x_counts);
    d.sensors[j].osr = 0;
    d.sensors[j].dig_filt = 2;
    d.sensors[j].sample_utime = board_utime - 100u * static_cast<std::uint32_t>(4 - j);
  }
  std::uint8_t payload[BALLCHAIN_WIRE_MAX_PAYLOAD], frame[BALLCHAIN_WIRE_MAX_FRAME];
  const std::size_t len = ballchain_wire_pack_data(&d, payload, sizeof payload);
  const std::size_t n = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_DATA, payload, len, frame, sizeof frame);
  return Bytes(frame, frame + n);
}

TEST(FrameStream, GoldenDataFrameGivesTheFieldsOfProtocolMd) {
  FrameStream s;
  const auto events = feed(s, read_hex("data_4"));
  ASSERT_EQ(events.size(), 1u);
  ASSERT_EQ(events[0], StreamEvent::kData);
  const auto& f = s.data();
  EXPECT_EQ(f.seq, 7u);
  EXPECT_EQ(f.board_utime, 123456789);
  EXPECT_EQ(f.host_utime, 1000);
  EXPECT_EQ(f.arrival_ns, 2000);
  ASSERT_EQ(f.num_sensors, 4);
  // 0x0C, GAIN_SEL 7, RES 0: 0.150 uT (x, y) and 0.242 uT (z) per count;
  // its conversion ended 789 us before the frame closed.
  EXPECT_EQ(f.address[0], 0x0C);
  EXPECT_EQ(f.sensor_status[0], 0);
  EXPECT_NEAR(f.field_T[0][0], 100 * 0.150e-6, 1e-12);
  EXPECT_NEAR(f.field_T[0][1], -200 * 0.150e-6, 1e-12);
  EXPECT_NEAR(f.field_T[0][2], 1000 * 0.242e-6, 1e-12);
  EXPECT_EQ(f.sample_utime[0], 123456000);
  EXPECT_EQ(f.osr[0], 0);
  EXPECT_EQ(f.dig_filt[0], 2);
  // 0x0D saturated (status 6): no numbers, but its conversion time.
  EXPECT_EQ(f.sensor_status[1], 6);
  EXPECT_TRUE(std::isnan(f.field_T[1][0]) && std::isnan(f.field_T[1][1]) && std::isnan(f.field_T[1][2]));
  EXPECT_EQ(f.sample_utime[1], 123456250);
  // 0x0E no sample (status 7): no numbers; its time is the frame's.
  EXPECT_EQ(f.sensor_status[2], 7);
  EXPECT_TRUE(std::isnan(f.field_T[2][0]) && std::isnan(f.field_T[2][1]) && std::isnan(f.field_T[2][2]));
  EXPECT_EQ(f.sample_utime[2], 123456789);
  // 0x0F at RES 2/2/3: offsets 32768/32768/16384, sensitivity x4/x4/x8.
  EXPECT_NEAR(f.field_T[3][0], 1 * 0.600e-6, 1e-12);
  EXPECT_NEAR(f.field_T[3][1], -1 * 0.600e-6, 1e-12);
  EXPECT_NEAR(f.field_T[3][2], 2 * 1.936e-6, 1e-12);
  EXPECT_EQ(f.sample_utime[3], 123456700);
  EXPECT_EQ(f.osr[3], 1);
  EXPECT_EQ(f.dig_filt[3], 1);
  EXPECT_EQ(s.stats().frames_ok, 1u);
  EXPECT_EQ(s.stats().sensor_errors, 1u);
  EXPECT_EQ(s.stats().samples_saturated, 1u);
  EXPECT_EQ(s.stats().bytes_discarded, 0u);
}

TEST(FrameStream, GoldenInfoAndErrorFramesAreTyped) {
  FrameStream s;
  EXPECT_FALSE(s.have_info());
  ballchain_wire_settings_t set{};
  EXPECT_FALSE(s.info_settings(0x0C, &set));
  auto events = feed(s, read_hex("info_4"));
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0], StreamEvent::kInfo);
  EXPECT_TRUE(s.have_info());
  EXPECT_EQ(s.info().num_sensors, 4);
  EXPECT_EQ(s.info().conversion_us, 2417);
  EXPECT_EQ(s.info().sensors[3].period_us, 2417);
  // The settings in force, per sensor, as docs/protocol.md's example says.
  ASSERT_TRUE(s.info_settings(0x0F, &set));
  EXPECT_EQ(set.address, 0x0F);
  EXPECT_EQ(set.gain_sel, 5);
  EXPECT_EQ(set.hallconf, 0x0C);
  EXPECT_EQ(set.res_x, 1);
  EXPECT_EQ(set.res_y, 1);
  EXPECT_EQ(set.res_z, 2);
  EXPECT_EQ(set.osr, 1);
  EXPECT_EQ(set.dig_filt, 1);
  ASSERT_TRUE(s.info_settings(0x0C, &set));
  EXPECT_EQ(set.gain_sel, 7);
  EXPECT_EQ(set.osr, 0);
  EXPECT_EQ(set.dig_filt, 2);
  EXPECT_FALSE(s.info_settings(0x10, &set));
  events = feed(s, read_hex("error_nack"));
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0], StreamEvent::kError);
  EXPECT_EQ(s.error().address, 0x0E);
  EXPECT_EQ(s.error().code, 1);
  EXPECT_EQ(s.error().seq, 42u);
  EXPECT_EQ(s.stats().info_frames, 1u);
  EXPECT_EQ(s.stats().error_frames, 1u);
  s.restart();  // a new connection: the old INFO no longer holds
  EXPECT_FALSE(s.have_info());
  EXPECT_FALSE(s.info_settings(0x0F, &set));
}

// A one-sensor frame from the shared encoder with the words and RES given.
// A DATA frame of sensor 0x0C alone (GAIN_SEL 7, HALLCONF 0xC), the rest of
// its sample as `edit` leaves it.
template <typename Edit>
Bytes one_sensor_frame(Edit edit) {
  ballchain_wire_data_t d{};
  d.num_sensors = 1;
  d.sensors[0].address = 0x0C;
  d.sensors[0].gain_sel = 7;
  d.sensors[0].hallconf = 0xC;
  edit(d);
  std::uint8_t payload[64], frame[80];
  const std::size_t len = ballchain_wire_pack_data(&d, payload, sizeof payload);
  const std::size_t n = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_DATA, payload, len, frame, sizeof frame);
  return Bytes(frame, frame + n);
}

Bytes one_sensor_frame(std::uint8_t status, std::uint8_t res, std::uint16_t x, std::uint16_t y, std::uint16_t z) {
  return one_sensor_frame([&](ballchain_wire_data_t& d) {
    d.sensors[0].status = status;
    d.sensors[0].res_x = d.sensors[0].res_y = d.sensors[0].res_z = res;
    d.sensors[0].raw_x = x;
    d.sensors[0].raw_y = y;
    d.sensors[0].raw_z = z;
  });
}

TEST(FrameStream, TheHostRefusesAWordAtTheLimitOfItsResolution) {
  // Limits by the datasheet: RES 0/1 signed 16 bit, RES 2 0..65535, RES 3
  // 0..32767; the middle of each range is zero field.
  struct Case {
    std::uint8_t res;
    std::uint16_t low, high, zero;
  };
  const Case cases[] = {{0, 0x8000, 0x7FFF, 0}, {1, 0x8000, 0x7FFF, 0}, {2, 0, 0xFFFF, 32768}, {3, 0, 0x7FFF, 16384}};
  for (const Case& c : cases) {
    for (int axis = 0; axis < 3; ++axis) {
      for (std::uint16_t limit : {c.low, c.high}) {
        std::uint16_t w[3] = {c.zero, c.zero, c.zero};
        w[axis] = limit;
        FrameStream s;
        ASSERT_EQ(feed(s, one_sensor_frame(0, c.res, w[0], w[1], w[2])).back(), StreamEvent::kData);
        EXPECT_EQ(s.data().sensor_status[0], 6) << "RES " << int(c.res) << " axis " << axis << " word " << limit;
        EXPECT_TRUE(std::isnan(s.data().field_T[0][0]) && std::isnan(s.data().field_T[0][1]) &&
                    std::isnan(s.data().field_T[0][2]));
        EXPECT_EQ(s.stats().samples_saturated, 1u);
        EXPECT_EQ(s.stats().sensor_errors, 0u);
        // One count inside the range is a reading: (limit -/+ 1 - zero) counts.
        w[axis] = static_cast<std::uint16_t>(limit == c.low ? c.low + 1 : c.high - 1);
        FrameStream t;
        feed(t, one_sensor_frame(0, c.res, w[0], w[1], w[2]));
        ASSERT_EQ(t.data().sensor_status[0], 0) << "RES " << int(c.res) << " axis " << axis;
        const double lsb_uT = (axis == 2 ? 0.242 : 0.150) * (1 << c.res);
        const int counts = c.res <= 1 ? static_cast<std::int16_t>(w[axis]) : w[axis] - c.zero;
        EXPECT_NEAR(t.data().field_T[0][axis], counts * lsb_uT * 1e-6, 1e-9);
        EXPECT_EQ(t.stats().samples_saturated, 0u);
      }
    }
  }
  // The board's own flag is honoured even when the words look fine.
  FrameStream s;
  feed(s, one_sensor_frame(6, 0, 10, 20, 30));
  EXPECT_EQ(s.data().sensor_status[0], 6);
  EXPECT_TRUE(std::isnan(s.data().field_T[0][0]));
  EXPECT_EQ(s.stats().samples_saturated, 1u);
  // Other board statuses stay what they are and count as sensor errors.
  for (std::uint8_t status : {1, 2, 3, 4, 7}) {
    FrameStream e;
    feed(e, one_sensor_frame(status, 0, 0, 0, 0));
    EXPECT_EQ(e.data().sensor_status[0], status);
    EXPECT_TRUE(std::isnan(e.data().field_T[0][2]));
    EXPECT_EQ(e.stats().sensor_errors, 1u);
    EXPECT_EQ(e.stats().samples_saturated, 0u);
  }
}

TEST(FrameStream, GarbageAndBadCrcAreCountedAndEveryGoodFrameSurvives) {
  FrameStream s;
  std::mt19937 rng(3);
  Bytes stream;
  std::size_t garbage = 0, corrupted = 0, corrupted_bytes = 0;
  std::vector<bool> good(200, true);
  for (std::uint32_t seq = 0; seq < 200; ++seq) {
    if (seq % 7 == 3) {  // garbage without sync bytes
      const int n = 1 + static_cast<int>(rng() % 20);
      for (int i = 0; i < n; ++i) stream.push_back(static_cast<std::uint8_t>(0x20 + rng() % 0x40));
      garbage += n;
    }
    Bytes f = data_frame(seq, 1000 * seq);
    if (seq % 11 == 5) {  // one payload bit flipped: CRC fails
      f[10] ^= 0x04;
      ++corrupted;
      corrupted_bytes += f.size();
      good[seq] = false;
    }
    stream.insert(stream.end(), f.begin(), f.end());
  }
  std::vector<std::uint32_t> seqs;
  for (std::uint8_t b : stream) {
    if (s.push(b, 0, 0) == StreamEvent::kData) seqs.push_back(s.data().seq);
  }
  std::vector<std::uint32_t> expected;
  for (std::uint32_t seq = 0; seq < 200; ++seq) {
    if (good[seq]) expected.push_back(seq);
  }
  EXPECT_EQ(seqs, expected);
  EXPECT_EQ(s.stats().frames_ok, 200u - corrupted);
  EXPECT_EQ(s.stats().frames_bad_crc, corrupted);
  EXPECT_EQ(s.stats().frames_dropped, corrupted);  // each lost frame is a gap of one
  EXPECT_EQ(s.stats().bytes_discarded, garbage + corrupted_bytes);
  EXPECT_EQ(s.stats().bytes_received, stream.size());
}

TEST(FrameStream, RandomBytesNeverCrashAndNeverFakeAFrame) {
  FrameStream s;
  std::mt19937 rng(11);
  for (int i = 0; i < 200000; ++i) (void)s.push(static_cast<std::uint8_t>(rng()), 0, 0);
  // A random frame needs sync (2^-16), version (2^-8) and CRC (2^-16).
  EXPECT_EQ(s.stats().frames_ok, 0u);
  const auto events = feed(s, data_frame(5, 0));  // and it still decodes afterwards
  ASSERT_FALSE(events.empty());
  EXPECT_EQ(events.back(), StreamEvent::kData);
}

TEST(FrameStream, SequenceGapsWrapsAndBoardResets) {
  FrameStream s;
  for (std::uint32_t seq : {0xFFFFFFFDu, 0xFFFFFFFEu, 0xFFFFFFFFu, 0u, 1u}) feed(s, data_frame(seq, 0));
  EXPECT_EQ(s.stats().frames_dropped, 0u);
  feed(s, data_frame(5, 0));  // 2, 3, 4 lost
  EXPECT_EQ(s.stats().frames_dropped, 3u);
  feed(s, data_frame(0, 0));  // board restarted
  EXPECT_EQ(s.stats().board_resets, 1u);
  EXPECT_EQ(s.stats().frames_dropped, 3u);
  s.restart();  // reconnect: no gap across it
  feed(s, data_frame(1000, 0));
  EXPECT_EQ(s.stats().frames_dropped, 3u);
  EXPECT_EQ(s.stats().frames_ok, 8u);
}

TEST(FrameStream, AHugeOrBackwardSequenceJumpIsABoardResetNotLostFrames) {
  // One frame with seq + 0x7FFFFFFE added 2^31 to frames_dropped, and the
  // return to the old sequence did it again.
  FrameStream s;
  feed(s, data_frame(100, 0));
  feed(s, data_frame(100 + 0x7FFFFFFEu, 0));
  EXPECT_EQ(s.stats().frames_dropped, 0u);
  EXPECT_EQ(s.stats().board_resets, 1u);
  feed(s, data_frame(101, 0));
  EXPECT_EQ(s.stats().frames_dropped, 0u);
  EXPECT_EQ(s.stats().board_resets, 2u);
  // Up to kMaxSequenceGap ahead is lost frames; one more is a reset.
  feed(s, data_frame(101 + 1 + ballchain::io::kMaxSequenceGap, 0));
  EXPECT_EQ(s.stats().frames_dropped, ballchain::io::kMaxSequenceGap);
  EXPECT_EQ(s.stats().board_resets, 2u);
  const std::uint32_t last = 101 + 1 + ballchain::io::kMaxSequenceGap;
  feed(s, data_frame(last + 2 + ballchain::io::kMaxSequenceGap, 0));
  EXPECT_EQ(s.stats().frames_dropped, ballchain::io::kMaxSequenceGap);
  EXPECT_EQ(s.stats().board_resets, 3u);
  EXPECT_EQ(s.stats().frames_ok, 5u);
}

// A frame of `type` around `payload`, CRC and all.
Bytes frame_of(std::uint8_t type, const Bytes& payload) {
  std::uint8_t frame[BALLCHAIN_WIRE_MAX_FRAME];
  const std::size_t n = ballchain_wire_encode(type, payload.data(), payload.size(), frame, sizeof frame);
  return Bytes(frame, frame + n);
}

TEST(FrameStream, MalformedAndUnknownFramesAreCounted) {
  FrameStream s;
  // DATA saying n = 255 sensors (byte 8 of the payload, after seq and the
  // board time) in the size of a frame of 4.
  Bytes payload(BALLCHAIN_WIRE_DATA_SIZE(4), 0);
  payload[8] = 255;
  EXPECT_EQ(feed(s, frame_of(BALLCHAIN_WIRE_TYPE_DATA, payload)), std::vector<StreamEvent>{StreamEvent::kMalformed});
  EXPECT_EQ(feed(s, frame_of(BALLCHAIN_WIRE_TYPE_INFO, Bytes(3, 1))), std::vector<StreamEvent>{StreamEvent::kMalformed});
  EXPECT_EQ(feed(s, frame_of(BALLCHAIN_WIRE_TYPE_ERROR, Bytes(1, 1))), std::vector<StreamEvent>{StreamEvent::kMalformed});
  EXPECT_EQ(feed(s, frame_of(0x7E, Bytes(5, 2))), std::vector<StreamEvent>{StreamEvent::kOther});
  EXPECT_EQ(feed(s, frame_of(0x7E, Bytes())), std::vector<StreamEvent>{StreamEvent::kOther});
  EXPECT_EQ(s.stats().frames_malformed, 3u);
  EXPECT_EQ(s.stats().other_frames, 2u);
  EXPECT_EQ(s.stats().frames_ok, 0u);
  EXPECT_EQ(s.stats().bytes_discarded, 0u);  // good frames, all of them
}

TEST(FrameStream, BoardClockIsUnwrappedAcrossItsWrap) {
  FrameStream s;
  feed(s, data_frame(0, 0xFFFFF000u));
  EXPECT_EQ(s.data().board_utime, 0xFFFFF000ll);
  EXPECT_EQ(s.data().sample_utime[0], 0xFFFFF000ll - 400);
  feed(s, data_frame(1, 0x00000800u));
  EXPECT_EQ(s.data().board_utime, 0x100000800ll);
  EXPECT_EQ(s.data().sample_utime[3], 0x100000800ll - 100);
  // The frame closes just after the wrap, its samples ended just before it.
  feed(s, data_frame(2, 0xFFFFFF00u));
  EXPECT_EQ(s.data().board_utime, 0x1FFFFFF00ll);
  feed(s, data_frame(3, 0x00000100u));
  EXPECT_EQ(s.data().board_utime, 0x200000100ll);
  for (int j = 0; j < 4; ++j) EXPECT_EQ(s.data().sample_utime[j], 0x200000100ll - 100 * (4 - j)) << j;
  EXPECT_LT(s.data().sample_utime[0], 0x200000000ll);  // on the wire 0xFFFFFF70: before the wrap
}

TEST(BoardClock, RunningMinimumOfArrivalMinusCloseMapsBoardToHost) {
  ballchain::io::BoardClock c;
  EXPECT_FALSE(c.valid());
  EXPECT_EQ(c.offset_us(), 0);
  // Board time 0 is host time 1,000,000 us; frames arrive 300, 120, 500 us
  // after they closed.
  c.observe(1000000 + 1000 + 300, 1000);
  EXPECT_TRUE(c.valid());
  EXPECT_EQ(c.offset_us(), 1000300);
  c.observe(1000000 + 3000 + 120, 3000);
  EXPECT_EQ(c.offset_us(), 1000120);
  c.observe(1000000 + 5000 + 500, 5000);  // a slow one does not move it
  EXPECT_EQ(c.offset_us(), 1000120);
  // A sample that ended 789 us before the frame at board 5000 closed.
  EXPECT_EQ(c.to_host_us(5000 - 789), 1000000 + 5000 - 789 + 120);
  c.reset();  // a new connection or a board reset: the old offset is gone
  EXPECT_FALSE(c.valid());
  c.observe(2000000 + 40 + 900, 40);
  EXPECT_EQ(c.offset_us(), 2000900);
}

// A board clock running 0.2 % slow (host - board grows 2 ms a second), with
// delays of 100..400 us: after two windows the mapping is within the
// smallest delay plus one window's drift of the truth, not seconds behind.
TEST(BoardClock, FollowsABoardClockThatDrifts) {
  ballchain::io::BoardClock c;
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> delay(100, 400);
  const std::int64_t host0 = 5000000;
  std::int64_t worst_late = 0;
  for (std::int64_t board = 0; board < 10000000; board += 2000) {  // 10 s at 500 frames/s
    const std::int64_t truth = host0 + board + board / 500;        // host time of this board instant
    c.observe(truth + delay(rng), board);
    if (board > 2 * ballchain::io::BoardClock::kWindow_us) {
      const std::int64_t err = truth - c.to_host_us(board);  // > 0: the mapping lags
      worst_late = std::max(worst_late, err);
      EXPECT_LT(err, 2 * ballchain::io::BoardClock::kWindow_us / 500 + 10) << board;
      EXPECT_GT(err, -450) << board;  // never later than the largest delay
    }
  }
  EXPECT_GT(worst_late, 0);
}

// One sensor at (OSR, DIG_FILT) whose conversion ended at `sample_utime`,
// in a frame closed at `board_utime`.
Bytes timed_sample_frame(std::uint32_t seq, std::uint32_t board_utime, std::uint32_t sample_utime, std::uint8_t osr,
                         std::uint8_t dig_filt) {
  return one_sensor_frame([&](ballchain_wire_data_t& d) {
    d.seq = seq;
    d.board_utime = board_utime;
    d.sensors[0].raw_x = 100;
    d.sensors[0].osr = osr;
    d.sensors[0].dig_filt = dig_filt;
    d.sensors[0].sample_utime = sample_utime;
  });
}

// A sample's end of conversion must lie before its frame's close, by at most
// three of its conversion periods plus 5 ms (io::sample_age_limit_us):
// outside that it is refused (status 8, NaN) and counted, never moving the
// estimate's time. Before: sample_utime 0 put the sample 1000 s in the past,
// board_utime + 30 min put it 7.5 min (int32 wrap) in the future.
TEST(FrameStream, ASampleTimeOutsideItsFrameIsRefusedAndCounted) {
  const std::uint32_t close = 1000000000u;  // 1000 s of board time
  EXPECT_EQ(ballchain::io::sample_age_limit_us(0, 2), 3 * 2033 + 5000);
  EXPECT_EQ(ballchain::io::sample_age_limit_us(3, 7), 3 * 200561 + 5000);
  EXPECT_EQ(ballchain::io::sample_age_limit_us(4, 2), 0);
  struct Case {
    std::uint32_t sample_utime;
    std::uint8_t osr, dig_filt;
    bool believed;
  };
  const Case cases[] = {
      {close - 100u, 0, 2, true},                          // just read
      {close, 0, 2, true},                                 // at the close
      {close - 11099u, 0, 2, true},                        // at the limit
      {close - 11100u, 0, 2, false},                       // one us beyond it
      {close + 1u, 0, 2, false},                           // after the close
      {0u, 0, 2, false},                                   // a zeroed stamp
      {close + 1800u * 1000000u, 0, 2, false},             // 30 min ahead
      {close - 400000u, 3, 7, true},                       // OSR 3 / DIG_FILT 7: two periods
      {close - 400000u, 0, 2, false},                      // the same age at the default
  };
  FrameStream s;
  std::uint64_t refused = 0;
  std::uint32_t seq = 0;
  for (const Case& c : cases) {
    feed(s, timed_sample_frame(seq, close + seq * 2033u, c.sample_utime + seq * 2033u, c.osr, c.dig_filt));
    ++seq;
    const auto& f = s.data();
    if (c.believed) {
      EXPECT_EQ(f.sensor_status[0], 0) << "sample_utime " << c.sample_utime;
      EXPECT_EQ(f.sample_utime[0], f.board_utime - (close - c.sample_utime));
    } else {
      ++refused;
      EXPECT_EQ(f.sensor_status[0], ballchain::io::kSensorBadSampleTime) << "sample_utime " << c.sample_utime;
      EXPECT_TRUE(std::isnan(f.field_T[0][0]));
      EXPECT_EQ(f.sample_utime[0], f.board_utime) << "a refused time never moves the frame's";
    }
    EXPECT_EQ(s.stats().samples_bad_time, refused);
  }
  EXPECT_EQ(s.stats().board_resets, 0u);
}

TEST(FrameStream, UnsupportedHallconfGivesStatusFiveAndNaN) {
  ballchain_wire_data_t d{};
  d.num_sensors = 1;
  d.sensors[0].address = 0x0C;
  d.sensors[0].gain_sel = 7;
  d.sensors[0].hallconf = 0x0;
  d.sensors[0].raw_x = 10;
  std::uint8_t payload[64], frame[80];
  const std::size_t len = ballchain_wire_pack_data(&d, payload, sizeof payload);
  const std::size_t n = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_DATA, payload, len, frame, sizeof frame);
  FrameStream s;
  feed(s, Bytes(frame, frame + n));
  EXPECT_EQ(s.data().sensor_status[0], ballchain::io::kSensorUnsupportedSettings);
  EXPECT_TRUE(std::isnan(s.data().field_T[0][0]));
}

}  // namespace
