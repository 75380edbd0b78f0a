// SPDX-License-Identifier: BSD-3-Clause
// The channel screen (channel_screen.hpp): which channels of a sample are
// used, what is measured on them, and that the estimator and the filter
// report exactly its verdict.
#include "ballchain/channel_screen.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"

namespace {

using ballchain::ChannelDrop;
using ballchain::ChannelDrops;
using ballchain::ChannelScreen;
using ballchain::channel_drop;

ballchain::RigModel config_I() {
  ballchain::RigModel rig = ballchain::rig_model(ballchain::load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"));
  for (int j = 0; j < rig.num_sensors(); ++j) rig.sensors[j].offset_T = Eigen::Vector3d(1e-6 * j, -2e-6, 3e-6);
  return rig;
}

TEST(ChannelScreen, OneReadingIsUsedWhenFiniteAndBelowItsRange) {
  EXPECT_EQ(channel_drop(1e-3, 2e-3), ChannelDrop::kUsed);
  EXPECT_EQ(channel_drop(-1.999e-3, 2e-3), ChannelDrop::kUsed);
  EXPECT_EQ(channel_drop(2e-3, 2e-3), ChannelDrop::kSaturated);  // at the range: the counts' limit
  EXPECT_EQ(channel_drop(-5e-3, 2e-3), ChannelDrop::kSaturated);
  EXPECT_EQ(channel_drop(std::nan(""), 2e-3), ChannelDrop::kNotFinite);
  EXPECT_EQ(channel_drop(std::numeric_limits<double>::infinity(), 2e-3), ChannelDrop::kNotFinite);
}

TEST(ChannelScreen, SubtractsTheOffsetOnUsedChannelsAndNamesEachDrop) {
  const ballchain::RigModel rig = config_I();
  const ChannelScreen<> screen(rig, "test");
  const int n = rig.num_channels();
  Eigen::VectorXd raw = Eigen::VectorXd::Constant(n, 10e-6), z(n), used(n);
  raw[1] = std::nan("");
  raw[4] = rig.sensors[1].range_T;
  raw[7] = -rig.sensors[2].range_T * 1.5;
  ChannelDrops drops;
  const int count = screen.screen(raw, std::uint64_t{1} << 9, z, used, drops);
  EXPECT_EQ(count, n - 4);
  EXPECT_EQ(drops.not_finite, std::uint64_t{1} << 1);
  EXPECT_EQ(drops.saturated, (std::uint64_t{1} << 4) | (std::uint64_t{1} << 7));
  EXPECT_EQ(drops.excluded, std::uint64_t{1} << 9);
  for (int i = 0; i < n; ++i) {
    const bool dropped = i == 1 || i == 4 || i == 7 || i == 9;
    EXPECT_EQ(used[i], dropped ? 0.0 : 1.0) << i;
    EXPECT_EQ(z[i], dropped ? 0.0 : raw[i] - rig.sensors[i / 3].offset_T[i % 3]) << i;
  }
}

TEST(ChannelScreen, RefusesARigThatWouldTurnEveryTestIntoNaN) {
  ballchain::RigModel rig = config_I();
  rig.sensors[2].offset_T.x() = std::nan("");
  try {
    ChannelScreen<> screen(rig, "ShapeEstimator");
    FAIL() << "a NaN offset was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "ShapeEstimator: sensor 2: offset_T must be finite, range_T and sigma_T positive and finite");
  }
  rig = config_I();
  rig.sensors[0].range_T = 0.0;
  EXPECT_THROW(ChannelScreen<> bad(rig, "x"), std::invalid_argument);
  EXPECT_THROW(ballchain::CcShapeEstimator<> estimator(rig), std::invalid_argument);
}

// The estimator and the filter drop exactly the channels the rule names:
// channel 2 not finite, channel 6 at its sensor's range.
TEST(ChannelScreen, TheEstimatorAndTheFilterDropWhatTheRuleDrops) {
  const ballchain::RigModel rig = config_I();
  const ballchain::CcFieldModel model(rig);
  Eigen::VectorXd raw = model.field_T(ballchain::gamma_from_phi_psi(0.3, 0.8));
  for (int j = 0; j < rig.num_sensors(); ++j) raw.segment<3>(3 * j) += rig.sensors[j].offset_T;
  raw[2] = std::nan("");
  raw[6] = rig.sensors[2].range_T;
  const int count = rig.num_channels() - 2;
  const std::uint64_t not_finite = std::uint64_t{1} << 2, saturated = std::uint64_t{1} << 6;
  ballchain::CcShapeEstimator<> estimator(rig);
  const ballchain::ShapeEstimate e = estimator.estimate(raw);
  EXPECT_EQ(e.channels_used, count);
  EXPECT_EQ(e.dropped_not_finite, not_finite);
  EXPECT_EQ(e.dropped_saturated, saturated);
  ballchain::CcShapeFilter<> filter(rig);
  const ballchain::FilterEstimate f = filter.update(raw, 0.0);
  EXPECT_EQ(f.shape.channels_used, count);
  EXPECT_EQ(f.shape.dropped_not_finite, not_finite);
  EXPECT_EQ(f.shape.dropped_saturated, saturated);
}

}  // namespace
