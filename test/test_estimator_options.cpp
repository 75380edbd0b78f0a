// SPDX-License-Identifier: BSD-3-Clause
// EstimatorOptions::IsValid: the one rule behind the setup loader and the
// estimator's constructor (they used to check different ranges).

#include "ballchain/estimator_options.hpp"

#include <gtest/gtest.h>

#include <limits>
#include <string>

#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"

namespace ballchain {
namespace {

const std::string kConfigI = std::string(BALLCHAIN_CALIB_DIR) + "/paper_config_I.yaml";

TEST(EstimatorOptions, DefaultsAreValid) {
  std::string why = "untouched";
  EXPECT_TRUE(EstimatorOptions().IsValid(&why));
  EXPECT_EQ(why, "");
}

TEST(EstimatorOptions, NamesTheFirstBadOption) {
  struct Case {
    void (*spoil)(EstimatorOptions&);
    const char* message;
  };
  const Case cases[] = {
      {[](EstimatorOptions& o) { o.max_iterations = 0; }, "estimator.max_iterations: must be at least 1, got 0"},
      {[](EstimatorOptions& o) { o.grid_outer_points = 2; }, "estimator.grid_outer_points: must be at least 3, got 2"},
      {[](EstimatorOptions& o) { o.cold_start_candidates = 17; },
       "estimator.cold_start_candidates: must be at most 16, got 17"},
      {[](EstimatorOptions& o) { o.reweighting_passes = -1; }, "estimator.reweighting_passes: must be at least 0, got -1"},
      {[](EstimatorOptions& o) { o.lost_track_cost_ratio = 0.5; },
       "estimator.lost_track_cost_ratio: must be at least 1, got 0.5"},
      {[](EstimatorOptions& o) { o.noise_T = std::numeric_limits<double>::quiet_NaN(); }, "estimator.noise_T: must be at least 0, got nan"},
  };
  for (const Case& c : cases) {
    EstimatorOptions o;
    c.spoil(o);
    std::string why;
    EXPECT_FALSE(o.IsValid(&why));
    EXPECT_EQ(why, c.message);
    EXPECT_FALSE(o.IsValid());  // the message is optional
  }
}

TEST(EstimatorOptions, LoaderAndEstimatorApplyTheSameRule) {
  ballchain::Setup setup = load_setup(kConfigI);
  setup.estimator.grid_rings = 0;
  std::string why;
  ASSERT_FALSE(setup.estimator.IsValid(&why));
  try {
    validate_setup(setup, "rig.yaml");
    FAIL() << "validate_setup accepted grid_rings 0";
  } catch (const SetupError& e) {
    EXPECT_EQ(std::string(e.what()), "rig.yaml: " + why);
  }
  try {
    CcShapeEstimator<> estimator(rig_model(setup));
    FAIL() << "the estimator accepted grid_rings 0";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()), why);
  }
}

}  // namespace
}  // namespace ballchain
