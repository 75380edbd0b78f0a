// SPDX-License-Identifier: BSD-3-Clause
// SensorMap: frame sensors -> setup sensors, their channels, statuses and
// the frame's measurement time.
#include <gtest/gtest.h>

#include <cmath>

#include "ballchain/server/sensor_map.hpp"

namespace {

using ballchain::io::RawField;
using ballchain::server::SensorMap;

RawField frame(std::vector<int> addresses) {
  RawField f;
  f.num_sensors = static_cast<int>(addresses.size());
  f.board_utime = 5000;
  for (int i = 0; i < f.num_sensors; ++i) {
    f.address[i] = static_cast<std::uint8_t>(addresses[i]);
    for (int a = 0; a < 3; ++a) f.field_T[i][a] = 100 * addresses[i] + a;  // which sensor, which axis
    f.sample_utime[i] = 4000 + 100 * i;
  }
  return f;
}

TEST(SensorMap, ByAddressWhenEverySetupAddressIsInTheFrame) {
  SensorMap map({0x0C, 0x0D, 0x0E});
  const RawField f = frame({0x0E, 0x0C, 0x0D});
  EXPECT_TRUE(map.update(f));
  EXPECT_EQ(map.mapping(), SensorMap::Mapping::kByAddress);
  double q[9];
  EXPECT_EQ(map.gather(f, q), (4100 + 4200 + 4000) / 3);
  EXPECT_EQ(q[0], 100 * 0x0C);
  EXPECT_EQ(q[5], 100 * 0x0D + 2);
  EXPECT_EQ(q[6], 100 * 0x0E);
  EXPECT_EQ(map.sensors()[0].frame_index, 1);
  EXPECT_FALSE(map.update(f)) << "same addresses: the mapping is kept";
}

TEST(SensorMap, ByPositionWhenAddressesDifferButTheCountAgrees) {
  SensorMap map({0x0C, 0x0D});
  const RawField f = frame({0x20, 0x21});
  map.update(f);
  EXPECT_EQ(map.mapping(), SensorMap::Mapping::kByPosition);
  double q[6];
  map.gather(f, q);
  EXPECT_EQ(q[3], 100 * 0x21);
}

TEST(SensorMap, NoneWhenNeitherFitsAndAgainWhenTheFrameChanges) {
  SensorMap map({0x0C, 0x0D});
  const RawField three = frame({0x20, 0x21, 0x22});
  EXPECT_TRUE(map.update(three));
  EXPECT_EQ(map.mapping(), SensorMap::Mapping::kNone);
  double q[6];
  EXPECT_EQ(map.gather(three, q), three.board_utime);  // nothing used: the frame's close
  for (double v : q) EXPECT_TRUE(std::isnan(v));
  EXPECT_EQ(map.sensors()[1].last_status, -1);
  const RawField good = frame({0x0D, 0x0C});
  EXPECT_TRUE(map.update(good));
  EXPECT_EQ(map.mapping(), SensorMap::Mapping::kByAddress);
}

TEST(SensorMap, AFlaggedSensorIsLeftOutOfTheTimeAndCounted) {
  SensorMap map({0x0C, 0x0D});
  RawField f = frame({0x0C, 0x0D});
  f.sensor_status[1] = ballchain::io::kSensorSaturated;
  map.update(f);
  double q[6];
  EXPECT_EQ(map.gather(f, q), 4000);  // sensor 0's end of conversion only
  EXPECT_EQ(map.sensors()[1].last_status, ballchain::io::kSensorSaturated);
  EXPECT_EQ(map.sensors()[1].frames_flagged, 1u);
  f.sensor_status[1] = 0;
  map.gather(f, q);
  EXPECT_EQ(map.sensors()[1].last_status, 0);
  EXPECT_EQ(map.sensors()[1].frames_flagged, 1u);
  EXPECT_EQ(map.sensors()[0].frames_flagged, 0u);
}

}  // namespace
