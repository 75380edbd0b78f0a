// SPDX-License-Identifier: BSD-3-Clause
// The simulated experiment: a perfect rig gives no error; on the default
// error model (MLX90393 datasheet noise at the firmware's setting and
// ~492 frames/s) the paper's method lands at the paper's measured level
// (mean 1.5-2.2 mm per frame), the filter and smoother beat per-frame
// estimates, and one-source runs name a dominant source.

#include <gtest/gtest.h>

#include <iostream>

#include "ballchain/analysis.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {
namespace {

ballchain::Setup config_I() { return load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"); }

void print(const std::string& what, const EstimatorErrors& e) {
  std::cout << what << ": per frame " << e.per_frame.mean_m * 1e3 << " / " << e.per_frame.max_m * 1e3 << " mm, filtered "
            << e.filtered.mean_m * 1e3 << " / " << e.filtered.max_m * 1e3 << " mm, smoothed " << e.smoothed.mean_m * 1e3
            << " / " << e.smoothed.max_m * 1e3 << " mm (" << e.per_frame.count << " frames)\n";
}

TEST(Experiment, PerfectRigGivesNoErrorAndTheStreamHoldsAtEachFixture) {
  ExperimentOptions o;
  o.errors = RigErrorModel::none();
  o.rigs = 1;
  o.samples = 2;
  o.tare_frames = 2;
  o.per_source = false;
  const ExperimentResult r = run_experiment(config_I(), o);
  ASSERT_EQ(r.planes.size(), 4u);
  for (const PlaneResult& p : r.planes) {
    print(p.method + " plane " + std::to_string(static_cast<int>(p.plane_deg)), p.errors);
    EXPECT_LT(p.errors.per_frame.max_m, 1e-6) << p.method << " " << p.plane_deg;
    // The filter is told the datasheet noise and lags the moves a little; at
    // the holds it settles to well under a millimetre.
    EXPECT_LT(p.errors.filtered.mean_m, 0.2e-3) << p.method << " " << p.plane_deg;
  }
  // Firmware default OSR 0, DIG_FILT 2: 2033 us a frame.
  EXPECT_DOUBLE_EQ(r.frame_period_s, 2033e-6);
  // Hold frames: 0.2 s at each fixture, 1 / 2033 us (+-20 us jitter, mean 0):
  // 98 or 99 a fixture; plane 0 has phi = 0, 180, 360 (21 fixtures), 90 has 14.
  const double per_fixture = 0.2 / 2033e-6;
  EXPECT_NEAR(r.planes[0].errors.per_frame.count, 21 * per_fixture, 21 * 2.0);
  EXPECT_NEAR(r.planes[1].errors.per_frame.count, 14 * per_fixture, 14 * 2.0);
  EXPECT_EQ(r.planes[0].errors.filtered.count, r.planes[0].errors.per_frame.count);
  // The moves, from the options alone: 35 fixtures visited psi up on phi 0,
  // down on phi 90, ...: 30 moves of 30 deg in psi and 4 of 90 deg in phi,
  // each |delta| / move_speed_rad_s (above min_move_s): 7 pi s of frames.
  const double move_s = (30 * (kPi / 6) + 4 * (kPi / 2)) / o.move_speed_rad_s;
  const double hold_s = 35 * o.hold_s;
  EXPECT_NEAR(r.frames_per_rig, (move_s + hold_s) / 2033e-6, 10.0);
  ASSERT_EQ(r.moves.size(), 2u);
  for (std::size_t m = 0; m < r.moves.size(); ++m) {
    const MoveResult& move = r.moves[m];
    EXPECT_EQ(move.method, m == 0 ? "paper" : "ballchain");
    EXPECT_NEAR(move.errors.per_frame.count, move_s / 2033e-6, 10.0) << move.method;
    // Every frame is a hold at one plane's fixture or a move: nothing lost, nothing twice.
    EXPECT_EQ(move.errors.per_frame.count + r.planes[2 * m].errors.per_frame.count +
                  r.planes[2 * m + 1].errors.per_frame.count,
              r.frames_per_rig)
        << move.method;
    EXPECT_EQ(move.errors.filtered.count, move.errors.per_frame.count);
    // A perfect rig: the per-frame estimate is exact while moving too.
    EXPECT_LT(move.errors.per_frame.max_m, 1e-6) << move.method;
  }
  ASSERT_EQ(r.shapes.size(), 2u * 35u);
  EXPECT_EQ(r.shapes[0].true_ball_m.cols(), 10);
  EXPECT_EQ(r.shapes[0].filtered_ball_m.cols(), 10);
}

TEST(Experiment, DefaultErrorModelFilteredAndDominantSource) {
  ExperimentOptions o;
  o.rigs = 3;
  const ExperimentResult r = run_experiment(config_I(), o);
  for (const PlaneResult& p : r.planes) {
    print(p.method + " plane " + std::to_string(static_cast<int>(p.plane_deg)), p.errors);
    EXPECT_GT(p.errors.per_frame.mean_m, 0.3e-3);
    EXPECT_LT(p.errors.per_frame.mean_m, 4e-3);
    // The filter averages the noise at each hold: better than per frame.
    EXPECT_LT(p.errors.filtered.mean_m, p.errors.per_frame.mean_m);
    EXPECT_LT(p.errors.smoothed.mean_m, p.errors.per_frame.mean_m);
  }
  for (const MoveResult& m : r.moves) print(m.method + " moves", m.errors);
  for (const SourceResult& s : r.sources) print("  only " + s.source + " (" + s.method + ")", s.errors);
  EXPECT_EQ(r.sources.size(), 2 * RigErrorModel::source_names().size());
  ASSERT_EQ(r.dominant.size(), 4u);
  for (const DominantSource& d : r.dominant) {
    std::cout << "dominant " << d.method << " " << d.estimator << ": " << d.source << "\n";
    ASSERT_TRUE(d.estimator == "per_frame" || d.estimator == "filtered") << d.estimator;
    // The source whose run alone has the largest mean tip error, found here
    // from the per-source results.
    std::string largest;
    double largest_m = -1.0;
    int runs = 0;
    for (const SourceResult& s : r.sources) {
      if (s.method != d.method) continue;
      ++runs;
      const double mean_m = d.estimator == "per_frame" ? s.errors.per_frame.mean_m : s.errors.filtered.mean_m;
      if (mean_m > largest_m) {
        largest_m = mean_m;
        largest = s.source;
      }
    }
    EXPECT_EQ(runs, static_cast<int>(RigErrorModel::source_names().size())) << d.method;
    EXPECT_EQ(d.source, largest) << d.method << " " << d.estimator;
  }
  // Identification removes the base pose error the paper's method keeps;
  // the filter removes most of the noise.
  for (const SourceResult& s : r.sources) {
    if (s.source == "base_pose" && s.method == "ballchain") {
      EXPECT_LT(s.errors.per_frame.mean_m, 0.1e-3);
    }
    if (s.source == "base_pose" && s.method == "paper") {
      EXPECT_GT(s.errors.per_frame.mean_m, 0.5e-3);
    }
    if (s.source == "sensor_noise") {
      EXPECT_LT(s.errors.filtered.mean_m, 0.4 * s.errors.per_frame.mean_m) << s.method;
    }
  }
}

}  // namespace
}  // namespace ballchain
