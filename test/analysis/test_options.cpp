// SPDX-License-Identifier: BSD-3-Clause
// IsValid() of every options struct of the core layers says its first bad
// option one way (OptionRules): "PREFIX.KEY: must be RULE, got VALUE", and
// the function taking the options refuses them with that line.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "ballchain/analysis.hpp"
#include "ballchain/calib_files.hpp"
#include "ballchain/calibration.hpp"
#include "ballchain/estimator_options.hpp"
#include "ballchain/option_rules.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_filter.hpp"

namespace ballchain {
namespace {

template <typename Options>
std::string why(const Options& o) {
  std::string error = "untouched";
  EXPECT_FALSE(o.IsValid(&error));
  return error;
}

TEST(OptionRules, TheFirstBreachIsTheOneSaid) {
  OptionRules r("demo");
  r.positive("a", 1.0).at_least("b", 2, 3).positive("c", -1.0);
  std::string error;
  EXPECT_FALSE(r.ok(&error));
  EXPECT_EQ(error, "demo.b: must be at least 3, got 2");
  EXPECT_FALSE(OptionRules("demo").positive("nan", std::nan("")).ok(&error));
  EXPECT_EQ(error, "demo.nan: must be positive, got nan");
  EXPECT_TRUE(OptionRules("demo").positive("a", 1.0).ok(&error));
  EXPECT_EQ(error, "");
}

TEST(OptionRules, EveryOptionsStructHasItsDefaultsValid) {
  EXPECT_TRUE(EstimatorOptions().IsValid());
  EXPECT_TRUE(FilterOptions().IsValid());
  EXPECT_TRUE(RegionGainOptions().IsValid());
  EXPECT_TRUE(IdentifyOptions().IsValid());
  EXPECT_TRUE(SensitivityOptions().IsValid());
  EXPECT_TRUE(ExperimentOptions().IsValid());
  EXPECT_TRUE(SettingsOptions().IsValid());
}

TEST(OptionRules, EachStructNamesItsFirstBadOption) {
  EstimatorOptions e;
  e.grid_rings = 0;
  EXPECT_EQ(why(e), "estimator.grid_rings: must be at least 1, got 0");
  RegionGainOptions g;
  g.floor_T = 0.0;
  EXPECT_EQ(why(g), "region_gains.floor_T: must be positive and finite, got 0");
  IdentifyOptions i;
  i.base_rotation_prior_rad = -1.0;
  EXPECT_EQ(why(i), "calibrate.base_rotation_prior_rad: must be positive (infinity: no prior), got -1");
  i = IdentifyOptions();
  i.noise_T = std::numeric_limits<double>::infinity();
  EXPECT_EQ(why(i), "calibrate.noise_T: must be at least 0 and finite (0: from the setup), got inf");
  i = IdentifyOptions();
  i.max_iterations = 0;
  EXPECT_EQ(why(i), "calibrate.max_iterations: must be at least 1, got 0");
  ExperimentOptions x;
  x.tare_frames = 0;
  EXPECT_EQ(why(x), "experiment.tare_frames: must be at least 1, got 0");
  x = ExperimentOptions();
  x.hold_s = std::nan("");
  EXPECT_EQ(why(x), "experiment.hold_s: must be positive, got nan");
  SettingsOptions s;
  s.warmup_s = 0.1;
  EXPECT_EQ(why(s), "settings.warmup_s: must be at least 0.25 (the slowest setting's first frame), got 0.1");
  s = SettingsOptions();
  s.motion = Motion::kSweep;
  s.speed_rad_s = 0.0;
  EXPECT_EQ(why(s), "settings.speed_rad_s: must be positive for a sweep or hand motion, got 0");
  s.motion = Motion::kHold;
  EXPECT_TRUE(s.IsValid());
  SensitivityOptions n;
  n.samples = 0;
  EXPECT_EQ(why(n), "samples: must be >= 1, got 0");  // the CLI's and Python's rule, unprefixed
}

// call() throws Error with exactly `message`.
template <typename Error, typename Call>
void expect_refused(Call call, const char* message) {
  try {
    call();
    ADD_FAILURE() << "no error; expected " << message;
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), message);
  }
}

TEST(OptionRules, TheFunctionsRefuseBadOptionsWithThatLine) {
  const ballchain::Setup setup = load_setup(calib_file("paper_config_I.yaml"));
  ExperimentOptions x;
  x.rigs = 0;
  expect_refused<std::invalid_argument>([&] { run_experiment(setup, x); }, "experiment.rigs: must be at least 1, got 0");
  SettingsOptions s;
  s.eval_period_s = 0.0;
  expect_refused<std::invalid_argument>([&] { predict_settings(setup, s); },
                                        "settings.eval_period_s: must be positive, got 0");
  RegionGainOptions g;
  g.floor_T = -1.0;
  expect_refused<CalibrationError>([&] { compute_region_gains(setup, {}, g); },
                                   "region_gains.floor_T: must be positive and finite, got -1");
}

}  // namespace
}  // namespace ballchain
