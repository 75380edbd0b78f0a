// SPDX-License-Identifier: BSD-3-Clause
// predict_settings: every (OSR, DIG_FILT) the MLX90393 allows at HALLCONF
// 0xC, its frame rate and the tip error of simulated runs, per frame and
// filtered. References: the datasheet's conversion-time formula and noise
// figures typed in here; linear error propagation (per-frame error on a held
// shape proportional to the noise); latency (a 5 frames/s setting cannot
// follow a 3 rad/s sweep).

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include "ballchain/analysis.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {
namespace {

ballchain::Setup config_I() { return load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"); }

// The datasheet's RMS noise at GAIN_SEL 7, uT, [DIG_FILT][OSR] = {xy, z},
// typed from the datasheet's figures (not read from sensor_noise.hpp).
constexpr double kDatasheet_uT[8][4][2] = {
    {{5.09, 7.68}, {3.46, 5.27}, {2.47, 3.76}, {1.72, 2.59}}, {{4.08, 6.14}, {2.82, 4.46}, {2.06, 3.05}, {1.42, 2.28}},
    {{3.04, 4.63}, {2.21, 3.37}, {1.54, 2.38}, {1.07, 1.64}}, {{2.28, 3.52}, {1.57, 2.44}, {1.12, 1.70}, {0.81, 1.23}},
    {{1.59, 2.48}, {1.13, 1.79}, {0.80, 1.23}, {0.59, 0.88}}, {{1.15, 1.72}, {0.81, 1.19}, {0.55, 0.90}, {0.42, 0.64}},
    {{0.82, 1.25}, {0.60, 0.91}, {0.41, 0.64}, {0.31, 0.51}}, {{0.58, 0.92}, {0.42, 0.65}, {0.30, 0.47}, {0.22, 0.39}},
};

// RMS over x, y, z of the datasheet noise at (osr, dig_filt), uT.
double datasheet_rms_uT(int osr, int dig_filt) {
  const double xy = kDatasheet_uT[dig_filt][osr][0], z = kDatasheet_uT[dig_filt][osr][1];
  return std::sqrt((2 * xy * xy + z * z) / 3);
}

int conversion_us(int osr, int dig_filt) { return 220 + 360 + 3 * (67 + 64 * (1 << osr) * (2 + (1 << dig_filt))) + 100; }

const SettingPrediction& find(const SettingsResult& r, int osr, int dig_filt) {
  for (const SettingPrediction& p : r.settings) {
    if (p.osr == osr && p.dig_filt == dig_filt) return p;
  }
  throw std::runtime_error("no such setting");
}

void print(const SettingsResult& r) {
  for (const SettingPrediction& p : r.settings) {
    std::cout << "  OSR " << p.osr << " DIG_FILT " << p.dig_filt << ": " << p.frame_rate_hz << " Hz, per frame "
              << p.per_frame_mean_tip_error_m * 1e3 << " mm, filtered " << p.filtered_mean_tip_error_m * 1e3 << " +- "
              << p.filtered_mean_tip_error_se_m * 1e3 << " mm" << (p.current ? " (current)" : "") << "\n";
  }
  const SettingPrediction& best = r.settings[r.recommended];
  std::cout << "  recommended OSR " << best.osr << " DIG_FILT " << best.dig_filt << "\n";
}

TEST(Settings, EveryAllowedPairWithItsRateNoiseAndTheLowestFilteredErrorRecommended) {
  SettingsOptions o;
  o.motion = Motion::kHold;
  o.runs = 2;
  o.duration_s = 1.5;
  const SettingsResult r = predict_settings(config_I(), o);
  ASSERT_EQ(r.settings.size(), 29u);  // 32 less (0, 0), (0, 1), (1, 0)
  int i = 0;
  for (int osr = 0; osr <= 3; ++osr) {
    for (int dig_filt = 0; dig_filt <= 7; ++dig_filt) {
      if ((osr == 0 && dig_filt < 2) || (osr == 1 && dig_filt == 0)) continue;
      const SettingPrediction& p = r.settings[i++];
      EXPECT_EQ(p.osr, osr);
      EXPECT_EQ(p.dig_filt, dig_filt);
      EXPECT_EQ(p.measurement_time_us, conversion_us(osr, dig_filt));
      EXPECT_DOUBLE_EQ(p.frame_rate_hz, 1e6 / conversion_us(osr, dig_filt));
      EXPECT_EQ(p.frames, static_cast<int>(1.5e6 / conversion_us(osr, dig_filt)));
      EXPECT_GT(p.filtered_mean_tip_error_m, 0.0);
      EXPECT_GE(p.filtered_max_tip_error_m, p.filtered_mean_tip_error_m);
      // Datasheet noise at GAIN_SEL 7.
      EXPECT_NEAR(p.sigma_xy_T, 1e-6 * kDatasheet_uT[dig_filt][osr][0], 1e-15);
      EXPECT_NEAR(p.sigma_z_T, 1e-6 * kDatasheet_uT[dig_filt][osr][1], 1e-15);
    }
  }
  // The paper's setup names no settings: the firmware default is current.
  ASSERT_GE(r.current, 0);
  EXPECT_EQ(r.settings[r.current].osr, 0);
  EXPECT_EQ(r.settings[r.current].dig_filt, 2);
  for (const SettingPrediction& p : r.settings) {
    EXPECT_GE(p.filtered_mean_tip_error_m, r.settings[r.recommended].filtered_mean_tip_error_m);
  }
  // Another gain scales the noise (sens(4) / sens(7), the stated assumption),
  // and the setup's own setting is the current one.
  ballchain::Setup gain4 = config_I();
  SensorSettings c;
  c.gain_sel = 4;
  c.osr = 2;
  c.dig_filt = 4;
  for (SensorSpec& s : gain4.sensors) s.settings = c;
  const SettingsResult g = predict_settings(gain4, o);
  EXPECT_NEAR(find(g, 0, 2).sigma_xy_T, 3.04e-6 * 0.300 / 0.150, 1e-15);
  EXPECT_EQ(g.settings[g.current].osr, 2);
  EXPECT_EQ(g.settings[g.current].dig_filt, 4);
}

// On a held shape the per-frame estimate's error is linear in the noise;
// the motion is the same for every setting, so the per-frame errors scale
// with the settings' sigma.
TEST(Settings, HeldShapePerFrameErrorScalesWithTheDatasheetNoise) {
  SettingsOptions o;
  o.motion = Motion::kHold;
  o.runs = 4;
  o.duration_s = 3.0;
  const SettingsResult r = predict_settings(config_I(), o);
  print(r);
  const SettingPrediction& ref = find(r, 0, 2);
  int checked = 0;
  for (const SettingPrediction& p : r.settings) {
    if (p.frame_rate_hz < 50) continue;  // too few frames for a 5 % statistic
    const double ratio = p.per_frame_mean_tip_error_m / ref.per_frame_mean_tip_error_m;
    const double expected = datasheet_rms_uT(p.osr, p.dig_filt) / datasheet_rms_uT(0, 2);
    EXPECT_NEAR(ratio, expected, 0.15 * expected) << p.osr << " " << p.dig_filt;
    ++checked;
  }
  EXPECT_GE(checked, 15);
  // With nothing moving, a quieter, slower setting filters better than the
  // fastest: the recommendation is not the default.
  EXPECT_LT(find(r, 3, 7).filtered_mean_tip_error_m, ref.filtered_mean_tip_error_m);
  EXPECT_FALSE(r.settings[r.recommended].current);
}

// A 3 rad/s sweep: the estimate of a 5 frames/s setting is up to 0.2 s old
// (the tip moves ~10 mm in that time); the fastest settings win.
TEST(Settings, FastMotionFavoursFastSettingsAndTheFilterBeatsPerFrame) {
  SettingsOptions o;
  o.motion = Motion::kSweep;
  o.speed_rad_s = 3.0;
  o.runs = 2;
  o.duration_s = 3.0;
  const SettingsResult r = predict_settings(config_I(), o);
  print(r);
  EXPECT_GT(find(r, 3, 7).per_frame_mean_tip_error_m, 5e-3);
  EXPECT_GT(find(r, 3, 7).filtered_mean_tip_error_m, 10 * find(r, 0, 2).filtered_mean_tip_error_m);
  EXPECT_GT(r.settings[r.recommended].frame_rate_hz, 200.0);
  // At the firmware default the filter beats per-frame estimates
  // (docs/filter.md: 0.18x on a hand run; here a sweep).
  EXPECT_LT(find(r, 0, 2).filtered_mean_tip_error_m, 0.5 * find(r, 0, 2).per_frame_mean_tip_error_m);
}

TEST(Settings, SeededAndOptionsChecked) {
  SettingsOptions o;
  o.runs = 1;
  o.duration_s = 1.0;
  const ballchain::Setup s = config_I();
  const SettingsResult a = predict_settings(s, o), b = predict_settings(s, o);
  for (std::size_t i = 0; i < a.settings.size(); ++i) {
    EXPECT_EQ(a.settings[i].filtered_mean_tip_error_m, b.settings[i].filtered_mean_tip_error_m);
  }
  o.seed = 2;
  EXPECT_NE(predict_settings(s, o).settings[0].filtered_mean_tip_error_m, a.settings[0].filtered_mean_tip_error_m);
  SettingsOptions bad = o;
  bad.runs = 0;
  EXPECT_THROW(predict_settings(s, bad), std::invalid_argument);
  bad = o;
  bad.warmup_s = 0.1;  // before the slowest setting's first frame (0.2 s)
  EXPECT_THROW(predict_settings(s, bad), std::invalid_argument);
  bad = o;
  bad.motion = Motion::kSweep;
  bad.speed_rad_s = 0.0;
  EXPECT_THROW(predict_settings(s, bad), std::invalid_argument);
  EXPECT_EQ(parse_motion("hand"), Motion::kHand);
  EXPECT_THROW(parse_motion("wave"), std::invalid_argument);
}

}  // namespace
}  // namespace ballchain
