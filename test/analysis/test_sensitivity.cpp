// SPDX-License-Identifier: BSD-3-Clause
// The paper's Monte Carlo (docs/design.md section 2) on Config I: 0 % noise gives
// 0, the error does not depend on psi or phi, 5 % noise stays within 5 % of
// L, and the error grows linearly with the noise level.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <iostream>
#include <limits>
#include <stdexcept>
#include <utility>

#include "ballchain/analysis.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {
namespace {

ballchain::Setup config_I() { return load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"); }

std::vector<SensitivityRow> at(const std::vector<SensitivityRow>& rows, double noise) {
  std::vector<SensitivityRow> out;
  for (const auto& r : rows) {
    if (r.noise_pct == noise) out.push_back(r);
  }
  return out;
}

class PaperRun : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SensitivityOptions o;  // the paper's full run: 39 configurations x 3 levels x 100 samples
    o.seed = 7;
    rows_ = new std::vector<SensitivityRow>(sensitivity_analysis(config_I(), o));
  }
  static void TearDownTestSuite() { delete rows_; }
  static std::vector<SensitivityRow>* rows_;
};
std::vector<SensitivityRow>* PaperRun::rows_ = nullptr;

TEST_F(PaperRun, HasThePapersGrid) {
  EXPECT_EQ(rows_->size(), 3u * 13u * 3u);
  EXPECT_EQ(rows_->front().psi_deg, -180.0);
  EXPECT_EQ(rows_->back().psi_deg, 180.0);
}

TEST_F(PaperRun, NoNoiseGivesNoError) {
  for (const auto& r : at(*rows_, 0.0)) EXPECT_LT(r.max_tip_error_pct, 1e-5) << r.phi_deg << " " << r.psi_deg;
}

TEST_F(PaperRun, FivePercentNoiseStaysWithinFivePercentOfTheLength) {
  // docs/design.md's reading (sigma = 5/3 % of |q| on every channel), seed 7:
  // every configuration's maximum over its 100 samples is within 5 % of L
  // (the model gives 2.8-4.7 %). That maximum is a tail statistic: other
  // seeds put 1-2 of the 39 configurations at 5.3-5.6 % (docs/analyses.md),
  // so what holds whatever the seed is the typical maximum (median 3.7-3.8 %
  // over seeds 1, 2, 3, 7) and the mean error (1.36-1.39 %), asserted too.
  const auto five = at(*rows_, 5.0);
  std::vector<double> maxima;
  double mean = 0.0;
  for (const auto& r : five) {
    EXPECT_LE(r.max_tip_error_pct, 5.0) << r.phi_deg << " " << r.psi_deg;
    maxima.push_back(r.max_tip_error_pct);
    mean += r.mean_tip_error_pct / five.size();
  }
  std::sort(maxima.begin(), maxima.end());
  EXPECT_NEAR(maxima[maxima.size() / 2], 3.75, 0.25);
  EXPECT_NEAR(mean, 1.37, 0.07);
}

TEST_F(PaperRun, ErrorIsIndependentOfPsiAndPhi) {
  for (double noise : {5.0, 10.0}) {
    const auto rows = at(*rows_, noise);
    double lo = 1e9, hi = 0;
    for (const auto& r : rows) {
      lo = std::min(lo, r.mean_tip_error_pct);
      hi = std::max(hi, r.mean_tip_error_pct);
    }
    EXPECT_LT(hi / lo, 2.0) << "noise " << noise << ": mean error " << lo << " .. " << hi << " % of L";
  }
}

TEST_F(PaperRun, ErrorScalesWithTheNoise) {
  double mean5 = 0, mean10 = 0;
  for (const auto& r : at(*rows_, 5.0)) mean5 += r.mean_tip_error_pct;
  for (const auto& r : at(*rows_, 10.0)) mean10 += r.mean_tip_error_pct;
  EXPECT_NEAR(mean10 / mean5, 2.0, 0.25);
}

TEST(Sensitivity, PerChannelNoiseIsSmallerAndSeedsReproduce) {
  // sigma_i = 5/3 % of |q_i| on each channel is at most 5/3 % of |q| (the
  // field-norm reference) on every channel, and well below it on the weak
  // ones: the same configurations, seed and samples give a smaller error.
  SensitivityOptions o;
  o.phi_deg = {90.0};
  o.psi_deg = {-120.0, 0.0, 60.0};
  o.noise_pct = {5.0};
  o.samples = 50;
  o.reference = NoiseReference::kChannel;
  const auto a = sensitivity_analysis(config_I(), o);
  const auto b = sensitivity_analysis(config_I(), o);
  o.reference = NoiseReference::kFieldNorm;
  const auto norm = sensitivity_analysis(config_I(), o);
  ASSERT_EQ(a.size(), 3u);
  ASSERT_EQ(norm.size(), 3u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    std::cout << "psi " << a[i].psi_deg << ": per-channel mean / max " << a[i].mean_tip_error_pct << " / "
              << a[i].max_tip_error_pct << " % of L, field-norm " << norm[i].mean_tip_error_pct << " / "
              << norm[i].max_tip_error_pct << "\n";
    EXPECT_EQ(a[i].max_tip_error_pct, b[i].max_tip_error_pct);
    EXPECT_EQ(a[i].mean_tip_error_pct, b[i].mean_tip_error_pct);
    EXPECT_GT(a[i].mean_tip_error_pct, 0.0);
    EXPECT_LT(a[i].mean_tip_error_pct, norm[i].mean_tip_error_pct) << "psi " << a[i].psi_deg;
    EXPECT_LT(a[i].max_tip_error_pct, norm[i].max_tip_error_pct) << "psi " << a[i].psi_deg;
  }
  o.reference = NoiseReference::kChannel;
  o.seed = 2;
  EXPECT_NE(sensitivity_analysis(config_I(), o)[0].max_tip_error_pct, a[0].max_tip_error_pct);
}

TEST(Sensitivity, OptionsBreakingTheSharedRuleAreRefusedWithOneLine) {
  // The rule ballchain_analyze and the Python package share: the bounds are
  // in, NaN and what lies outside are out, each named with its value.
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  SensitivityOptions o;
  o.noise_pct = {0.0, 1000.0};
  o.samples = 1;
  EXPECT_EQ(sensitivity_options_error(o), "");
  const std::vector<std::pair<std::function<void(SensitivityOptions&)>, std::string>> breaches = {
      {[](SensitivityOptions& b) { b.noise_pct = {5.0, -5.0}; }, "noise_pct: must be in [0, 1000], got -5"},
      {[](SensitivityOptions& b) { b.noise_pct = {1000.5}; }, "noise_pct: must be in [0, 1000], got 1000.5"},
      {[](SensitivityOptions& b) { b.noise_pct = {kNaN}; }, "noise_pct: must be in [0, 1000], got nan"},
      {[](SensitivityOptions& b) { b.samples = 0; }, "samples: must be >= 1, got 0"},
      {[](SensitivityOptions& b) { b.phi_deg = {-kInf}; }, "phi_deg: must be finite, got -inf"},
      {[](SensitivityOptions& b) { b.psi_deg = {0.0, kNaN}; }, "psi_deg: must be finite, got nan"},
  };
  for (const auto& [breach, line] : breaches) {
    SensitivityOptions bad = o;
    breach(bad);
    EXPECT_EQ(sensitivity_options_error(bad), line);
    try {
      sensitivity_analysis(config_I(), bad);
      ADD_FAILURE() << "ran with " << line;
    } catch (const std::invalid_argument& e) {
      EXPECT_EQ(e.what(), line);
    }
  }
}

}  // namespace
}  // namespace ballchain
