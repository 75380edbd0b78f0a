// SPDX-License-Identifier: BSD-3-Clause
// ballchain::Setup files: the paper's setups load with docs/design.md's numbers; every
// malformed or incomplete file fails with one line naming file and field.

#include "ballchain/atomic_file.hpp"
#include "ballchain/dipole.hpp"
#include "ballchain/any_estimator.hpp"
#include "ballchain/setup.hpp"

#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <regex>
#include <string>
#include <vector>

namespace ballchain {
namespace {

const std::string kValid = R"(
name: test
chain: {num_balls: 10, ball_diameter_m: 0.00635, remanence_T: 1.32}
world_T_base: {position_m: [0, 0, 0.15], rotation: [[1, 0, 0], [0, -1, 0], [0, 0, -1]]}
sensors:
  - {name: s0, i2c_address: 0x0C, position_m: [0.0405, 0, 0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
  - {name: s1, i2c_address: 0x0D, position_m: [0, 0.0405, 0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
)";

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return text.replace(pos, from.size(), to);
}

// Expects parse_setup to throw one line "src.yaml: <field>: ..." matching `what`.
void expect_error(const std::string& yaml, const std::string& field, const std::string& what) {
  try {
    parse_setup(yaml, "src.yaml");
    ADD_FAILURE() << "no error for field " << field;
  } catch (const SetupError& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    EXPECT_EQ(message.rfind("src.yaml: " + field + ": ", 0), 0u) << message;
    EXPECT_TRUE(std::regex_search(message, std::regex(what))) << message;
  }
}

TEST(SetupFile, PaperConfigsHaveDesignNumbers) {
  for (const char* name : {"paper_config_I.yaml", "paper_config_II.yaml"}) {
    const ballchain::Setup s = load_setup(std::string(BALLCHAIN_CALIB_DIR "/") + name);
    EXPECT_EQ(s.chain.num_balls, 10);
    EXPECT_DOUBLE_EQ(s.chain.ball_diameter_m, 0.00635);
    // mu = Br V / mu0 = 1.32 * pi * 0.00635^3 / 6 / (4 pi 1e-7) = 0.1408 A m^2.
    EXPECT_NEAR(s.chain.moment_Am2[0], 0.1408, 5e-5);
    EXPECT_NEAR(s.chain.length_m(), 0.0635, 1e-15);
    ASSERT_EQ(s.num_sensors(), 4);
    for (int j = 0; j < 4; ++j) {
      EXPECT_LT((s.sensors[j].world_p_sensor_m -
                 0.0405 * Eigen::Vector3d(std::cos(j * kPi / 2), std::sin(j * kPi / 2), 0)).norm(), 1e-15);
      EXPECT_EQ(s.sensors[j].i2c_address, 0x0C + j);
      EXPECT_TRUE(s.sensors[j].world_R_sensor.isIdentity());
    }
    EXPECT_EQ(s.world_T_base.translation(), Eigen::Vector3d(0, 0, 0.15));
  }
  const ballchain::Setup one = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  EXPECT_TRUE(one.world_T_base.linear().isApprox(Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix()));
  const ballchain::Setup two = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_II.yaml");
  EXPECT_EQ(two.world_T_base.linear().col(0), Eigen::Vector3d(0, 0, -1));
  EXPECT_EQ(two.world_T_base.linear().col(1), Eigen::Vector3d(0, 1, 0));
  EXPECT_EQ(two.world_T_base.linear().col(2), Eigen::Vector3d(1, 0, 0));
}

TEST(SetupFile, MissingFileIsOneLine) {
  try {
    load_setup("/nonexistent/setup.yaml");
    ADD_FAILURE();
  } catch (const SetupError& e) {
    EXPECT_STREQ(e.what(), "/nonexistent/setup.yaml: cannot open setup file");
  }
}

TEST(SetupFile, MissingKeys) {
  expect_error(replace(kValid, "num_balls: 10, ", ""), "chain.num_balls", "missing");
  expect_error(replace(kValid, "ball_diameter_m: 0.00635, ", ""), "chain.ball_diameter_m", "missing");
  expect_error(replace(kValid, ", remanence_T: 1.32", ""), "chain", "exactly one of remanence_T or moment_Am2");
  expect_error(replace(kValid, "position_m: [0, 0, 0.15], ", ""), "world_T_base.position_m", "missing");
  expect_error(replace(kValid, "name: s0, ", ""), "sensors[0].name", "missing");
  expect_error(replace(kValid, "i2c_address: 0x0D, ", ""), "sensors[1].i2c_address", "missing");
  expect_error("name: x\n", "chain", "missing");
}

TEST(SetupFile, WrongTypes) {
  expect_error(replace(kValid, "num_balls: 10", "num_balls: ten"), "chain.num_balls", "expected an integer, got 'ten'");
  expect_error(replace(kValid, "num_balls: 10", "num_balls: 2.5"), "chain.num_balls", "expected an integer");
  expect_error(replace(kValid, "remanence_T: 1.32", "remanence_T: [1]"), "chain.remanence_T", "expected a number");
  expect_error(replace(kValid, "[0.0405, 0, 0]", "[0.0405, 0]"), "sensors[0].position_m", "expected 3 numbers, got 2");
  expect_error(replace(kValid, "[0.0405, 0, 0]", "[0.0405, x, 0]"), "sensors[0].position_m[1]",
               "expected a number, got 'x'");
  expect_error(replace(kValid, "sensors:", "sensors: 3\nunused:"), "unused", "unknown key");
  expect_error(replace(kValid, "name: test", "name: test\nchian: 1"), "chian", "unknown key");
  expect_error("[1, 2]", "(top level)", "expected a mapping");
  expect_error("chain: {num_balls: [1}", "line 1", "not valid YAML");
}

TEST(SetupFile, NonFiniteNumbers) {
  expect_error(replace(kValid, "remanence_T: 1.32", "remanence_T: .nan"), "chain.remanence_T", "not a finite number");
  expect_error(replace(kValid, "[0, 0, 0.15]", "[0, .inf, 0.15]"), "world_T_base.position_m[1]", "not a finite");
}

TEST(SetupFile, PhysicalInvariants) {
  expect_error(replace(kValid, "num_balls: 10", "num_balls: 0"), "chain.num_balls", "at least 1, got 0");
  expect_error(replace(kValid, "ball_diameter_m: 0.00635", "ball_diameter_m: -0.001"), "chain.ball_diameter_m",
               "positive");
  expect_error(replace(kValid, "remanence_T: 1.32", "moment_Am2: [0.1, 0.1]"), "chain.moment_Am2",
               "expected 10 numbers, got 2");
  expect_error(replace(kValid, "[[1, 0, 0], [0, -1, 0], [0, 0, -1]]", "[[1, 0, 0], [0, 1.1, 0], [0, 0, 1]]"),
               "world_T_base.rotation", "not orthonormal");
  expect_error(replace(kValid, "[[1, 0, 0], [0, -1, 0], [0, 0, -1]]", "[[1, 0, 0], [0, 1, 0], [0, 0, -1]]"),
               "world_T_base.rotation", "reflection");
  expect_error(replace(kValid, "[0.0405, 0, 0], rotation: [[1, 0, 0]", "[0.0405, 0, 0], rotation: [[2, 0, 0]"),
               "sensors[0].rotation", "not orthonormal");
  // The straight chain's third ball is at z = 0.15 - 3 d = 0.13095 m.
  expect_error(replace(kValid, "[0, 0.0405, 0]", "[0, 0.001, 0.13095]"), "sensors[1].position_m",
               "inside ball 3 of the chain at phi 0 deg, psi 0 deg");
  expect_error(replace(kValid, "name: s1", "name: s0"), "sensors[1].name", "duplicate");
  // Names become ROS topics and frame ids: letters, digits, '_' and '-' only
  // ("../../evil topic" made /ballchain/../../evil topic/field).
  expect_error(replace(kValid, "name: s1", "name: \"../../evil topic\""), "sensors[1].name",
               "sensor name '../../evil topic' may hold letters, digits, '_' and '-' only");
  expect_error(replace(kValid, "name: s1", "name: \"s\\0x\""), "sensors[1].name", "may hold letters");
  expect_error(replace(kValid, "name: s1", "name: \"\""), "sensors[1].name", "empty sensor name");
  expect_error(replace(kValid, "name: s1", "name: " + std::string(33, 'a')), "sensors[1].name",
               "longer than 32 characters");
  expect_error(replace(kValid, "0x0D", "0x0C"), "sensors[1].i2c_address", "duplicate");
  expect_error(replace(kValid, "0x0D", "200"), "sensors[1].i2c_address", "7-bit");
}

TEST(SetupFile, TheShapeModelBlockIsOptionalAndChecked) {
  // Absent: constant curvature, what every older file means.
  EXPECT_EQ(parse_setup(kValid, "src.yaml").shape_model.type, "constant_curvature");
  const ballchain::Setup s = parse_setup(kValid + "shape_model: {type: constant_curvature}\n", "src.yaml");
  EXPECT_EQ(s.shape_model.type, "constant_curvature");
  EXPECT_EQ(ballchain::rig_model(s).shape_model.type, "constant_curvature");
  expect_error(kValid + "shape_model: {type: two_sections}\n", "shape_model.type",
               "unknown model 'two_sections' \\(known: constant_curvature\\)");
  expect_error(kValid + "shape_model: {kind: constant_curvature}\n", "shape_model.kind", "unknown key \\(allowed: type\\)");
  expect_error(kValid + "shape_model: {}\n", "shape_model.type", "missing");
  // An unknown model built in code is refused where the estimator is built.
  ballchain::RigModel rig = ballchain::rig_model(s);
  rig.shape_model.type = "two_sections";
  try {
    ballchain::AnyShapeEstimator estimator(rig);
    ADD_FAILURE() << "no error for an unknown model";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "shape_model.type: unknown model 'two_sections' (known: constant_curvature)");
  }
}

TEST(SetupFile, EstimatorOptionsAndRegionGains) {
  const ballchain::Setup s = parse_setup(kValid + "estimator: {max_iterations: 7, noise_T: 1.0e-6}\n"
                                      "region_gains:\n  - {gamma: [0.1, 0.2], gain: [1, 1, 1, 2, 2, 2]}\n",
                              "src.yaml");
  EXPECT_EQ(s.estimator.max_iterations, 7);
  EXPECT_EQ(s.estimator.noise_T, 1e-6);
  EXPECT_EQ(s.estimator.grid_rings, EstimatorOptions().grid_rings);
  ASSERT_EQ(s.region_gains.size(), 1u);
  EXPECT_EQ(s.region_gains[0].gain[3], 2.0);
  expect_error(kValid + "estimator: {max_iteration: 7}\n", "estimator.max_iteration", "unknown key");
  expect_error(kValid + "estimator: {max_iterations: 0}\n", "estimator.max_iterations", "at least 1, got 0");
  expect_error(kValid + "estimator: {cold_start_candidates: 40}\n", "estimator.cold_start_candidates", "at most 16");
  expect_error(kValid + "estimator: {noise_T: -1e-6}\n", "estimator.noise_T", "at least 0");
  expect_error(kValid + "estimator: {grid_rings: many}\n", "estimator.grid_rings", "expected an integer");
  expect_error(kValid + "region_gains:\n  - {gamma: [0.1, 0.2], gain: [1, 1]}\n", "region_gains[0].gain",
               "expected 6 gains");
}

TEST(SetupFile, WrittenFileReadsBackTheSame) {
  ballchain::Setup s = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_II.yaml");
  s.sensors[2].offset_T = Eigen::Vector3d(1e-5, -2e-5, 4.5e-5);
  s.chain.moment_Am2[3] = 0.13;
  s.estimator.reweighting_passes = 3;
  s.region_gains.push_back({Eigen::Vector2d(0.5, -0.25), Eigen::VectorXd::Constant(12, 1e4)});
  const std::string path = ::testing::TempDir() + "/roundtrip.yaml";
  save_setup(s, path);
  const ballchain::Setup r = load_setup(path);
  EXPECT_EQ(r.name, s.name);
  EXPECT_EQ(r.chain.moment_Am2, s.chain.moment_Am2);
  EXPECT_TRUE(r.world_T_base.isApprox(s.world_T_base, 0.0));
  EXPECT_EQ(r.sensors[2].offset_T, s.sensors[2].offset_T);
  EXPECT_EQ(r.sensors[3].i2c_address, 0x0F);
  EXPECT_EQ(r.estimator.reweighting_passes, 3);
  ASSERT_EQ(r.region_gains.size(), 1u);
  EXPECT_EQ(r.region_gains[0].gain, s.region_gains[0].gain);
  EXPECT_EQ(setup_to_yaml(r), setup_to_yaml(s));
  std::remove(path.c_str());
}

TEST(SetupSettings, AbsentMeansNoneAndTheFirmwareDefaults) {
  const ballchain::Setup s = parse_setup(kValid, "src.yaml");
  for (const auto& sensor : s.sensors) EXPECT_FALSE(sensor.settings.has_value());
  // The defaults a sensor gets once any `settings:` names it: the firmware's.
  const SensorSettings d;
  EXPECT_EQ(d.gain_sel, 7);
  EXPECT_EQ(d.hallconf, 0xC);
  EXPECT_EQ(d.res, (std::array<int, 3>{0, 0, 0}));
  EXPECT_EQ(d.osr, 0);
  EXPECT_EQ(d.dig_filt, 2);
  EXPECT_EQ(d.period_us(), 2033);  // 220 + 360 + 3 (67 + 64 (2 + 4)) + 100
}

TEST(SetupSettings, TopLevelForEverySensorAndPerSensorKeysOverIt) {
  const std::string yaml = replace(kValid, "name: s1, ", "name: s1, settings: {res: [1, 2, 3], dig_filt: 4}, ") +
                           "settings: {gain_sel: 5, res: 1, osr: 1, dig_filt: 3}\n";
  const ballchain::Setup s = parse_setup(yaml, "src.yaml");
  ASSERT_TRUE(s.sensors[0].settings.has_value());
  const SensorSettings& a = *s.sensors[0].settings;
  EXPECT_EQ(a.gain_sel, 5);
  EXPECT_EQ(a.hallconf, 0xC);
  EXPECT_EQ(a.res, (std::array<int, 3>{1, 1, 1}));
  EXPECT_EQ(a.osr, 1);
  EXPECT_EQ(a.dig_filt, 3);
  ASSERT_TRUE(s.sensors[1].settings.has_value());
  const SensorSettings& b = *s.sensors[1].settings;  // its own res and dig_filt, the rest from the top level
  EXPECT_EQ(b.gain_sel, 5);
  EXPECT_EQ(b.res, (std::array<int, 3>{1, 2, 3}));
  EXPECT_EQ(b.osr, 1);
  EXPECT_EQ(b.dig_filt, 4);
  EXPECT_EQ(b.period_us(), 220 + 360 + 3 * (67 + 64 * 2 * (2 + 16)) + 100);
  // Only a per-sensor map: that sensor gets it over the firmware defaults,
  // the other none.
  const std::string own = replace(kValid, "name: s1, ", "name: s1, settings: {osr: 2}, ");
  const ballchain::Setup t = parse_setup(own, "src.yaml");
  EXPECT_FALSE(t.sensors[0].settings.has_value());
  ASSERT_TRUE(t.sensors[1].settings.has_value());
  EXPECT_EQ(*t.sensors[1].settings, (SensorSettings{7, 0xC, {0, 0, 0}, 2, 2}));
}

TEST(SetupSettings, KeysTypesAndRangesAreOneLineErrors) {
  expect_error(kValid + "settings: {gain: 5}\n", "settings.gain", "unknown key");
  expect_error(kValid + "settings: {gain_sel: 8}\n", "settings.gain_sel", "must be 0..7, got 8");
  expect_error(kValid + "settings: {gain_sel: -1}\n", "settings.gain_sel", "must be 0..7, got -1");
  expect_error(kValid + "settings: {gain_sel: high}\n", "settings.gain_sel", "expected an integer, got 'high'");
  expect_error(kValid + "settings: {osr: 4}\n", "settings.osr", "must be 0..3, got 4");
  expect_error(kValid + "settings: {osr: 1.5}\n", "settings.osr", "expected an integer");
  expect_error(kValid + "settings: {dig_filt: 8}\n", "settings.dig_filt", "must be 0..7, got 8");
  expect_error(kValid + "settings: {res: 4}\n", "settings.res", "must be 0..3, got 4");
  expect_error(kValid + "settings: {res: [0, 1]}\n", "settings.res", "expected one integer or 3");
  expect_error(kValid + "settings: {res: [0, 1, 9]}\n", "settings.res[2]", "must be 0..3, got 9");
  expect_error(kValid + "settings: {res: {x: 1}}\n", "settings.res", "expected an integer 0..3 or \\[x, y, z\\]");
  expect_error(kValid + "settings: {hallconf: 0}\n", "settings.hallconf", "fixed at 0xC");
  expect_error(kValid + "settings: 7\n", "settings", "expected a mapping");
  expect_error(replace(kValid, "name: s1, ", "name: s1, settings: {osr: 9}, "), "sensors[1].settings.osr",
               "must be 0..3, got 9");
  expect_error(replace(kValid, "name: s1, ", "name: s1, settings: {rate: 9}, "), "sensors[1].settings.rate",
               "unknown key");
}

TEST(SetupSettings, TheDatasheetsForbiddenOsrDigFiltPairsAreRejectedAtLoad) {
  // HALLCONF 0xC: (OSR, DIG_FILT) = (0, 0), (0, 1), (1, 0) are not permitted.
  for (const auto& pair : {std::pair<int, int>{0, 0}, {0, 1}, {1, 0}}) {
    const std::string map = "{osr: " + std::to_string(pair.first) + ", dig_filt: " + std::to_string(pair.second) + "}";
    const std::string what = "OSR " + std::to_string(pair.first) + " with DIG_FILT " + std::to_string(pair.second) +
                             " is not allowed at HALLCONF 0xC";
    expect_error(kValid + "settings: " + map + "\n", "settings", what);
    expect_error(replace(kValid, "name: s0, ", "name: s0, settings: " + map + ", "), "sensors[0].settings",
                 what);
  }
  // DIG_FILT 1 alone is forbidden with the default OSR 0.
  expect_error(kValid + "settings: {dig_filt: 1}\n", "settings", "OSR 0 with DIG_FILT 1");
  // A per-sensor override that makes the merged pair forbidden names the sensor.
  expect_error(replace(kValid, "name: s1, ", "name: s1, settings: {dig_filt: 0}, ") + "settings: {osr: 1}\n",
               "sensors[1].settings", "OSR 1 with DIG_FILT 0");
  // ... and overrides that make every sensor's pair allowed are fine.
  const ballchain::Setup ok = parse_setup(
      replace(replace(kValid, "name: s0, ", "name: s0, settings: {dig_filt: 2}, "), "name: s1, ",
              "name: s1, settings: {dig_filt: 2}, ") +
          "settings: {dig_filt: 1}\n",
      "src.yaml");
  EXPECT_EQ(ok.sensors[0].settings->dig_filt, 2);
  // Setups built in code are checked too.
  ballchain::Setup code = parse_setup(kValid, "code");
  code.sensors[1].settings = SensorSettings{7, 0xC, {0, 0, 0}, 1, 0};
  try {
    validate_setup(code, "code");
    ADD_FAILURE();
  } catch (const SetupError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("code: sensors[1].settings: OSR 1 with DIG_FILT 0", 0), 0u) << e.what();
  }
  code.sensors[1].settings = SensorSettings{7, 0x0, {0, 0, 0}, 0, 2};
  EXPECT_THROW(validate_setup(code, "code"), SetupError);
}

TEST(SetupSettings, RuleOverEveryCombinationIsTheDatasheetList) {
  int allowed = 0;
  for (int g = -1; g <= 8; ++g) {
    for (int h : {0x0, 0xB, 0xC, 0xD}) {
      for (int r = -1; r <= 4; ++r) {
        for (int osr = -1; osr <= 4; ++osr) {
          for (int df = -1; df <= 8; ++df) {
            const SensorSettings s{g, h, {r, 0, 3}, osr, df};
            const bool in_range = g >= 0 && g <= 7 && h == 0xC && r >= 0 && r <= 3 && osr >= 0 && osr <= 3 &&
                                  df >= 0 && df <= 7;
            const bool forbidden = (osr == 0 && df == 0) || (osr == 0 && df == 1) || (osr == 1 && df == 0);
            ASSERT_EQ(sensor_settings_allowed(s), in_range && !forbidden)
                << g << " " << h << " " << r << " " << osr << " " << df << ": " << sensor_settings_problem(s);
            allowed += in_range && !forbidden;
          }
        }
      }
    }
  }
  EXPECT_EQ(allowed, 8 * 4 * 29);
}

TEST(SetupSettings, WrittenFileKeepsEverySensorsSettings) {
  ballchain::Setup s = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  s.sensors[0].settings = SensorSettings{5, 0xC, {1, 1, 2}, 1, 1};
  s.sensors[3].settings = SensorSettings{};
  const ballchain::Setup r = parse_setup(setup_to_yaml(s), "written");
  EXPECT_EQ(r.sensors[0].settings, s.sensors[0].settings);
  EXPECT_FALSE(r.sensors[1].settings.has_value());
  EXPECT_FALSE(r.sensors[2].settings.has_value());
  EXPECT_EQ(r.sensors[3].settings, SensorSettings{});
  EXPECT_EQ(setup_to_yaml(r), setup_to_yaml(s));
}

// A fresh, empty folder of this test's own (ctest runs tests in parallel).
std::filesystem::path fresh_folder() {
  const std::filesystem::path dir = std::filesystem::path(::testing::TempDir()) /
                                    (std::string("setup_") + ::testing::UnitTest::GetInstance()->current_test_info()->name());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

std::vector<std::string> names_in(const std::filesystem::path& dir) {
  std::vector<std::string> names;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) names.push_back(entry.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string contents_of(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

TEST(SetupFile, FailedRenameLeavesNoPartialFile) {
  // The target is a folder (which root cannot overwrite either): refused
  // before anything is written. Nothing of the write may be left behind.
  const ballchain::Setup s = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  const std::filesystem::path dir = fresh_folder();
  const std::filesystem::path target = dir / "out.yaml";
  std::filesystem::create_directory(target);
  std::ofstream(target / "keep.txt") << "kept";
  EXPECT_THROW(save_setup(s, target.string()), SetupError);
  EXPECT_EQ(names_in(dir), std::vector<std::string>{"out.yaml"}) << "a partial file was left";
  EXPECT_TRUE(std::filesystem::is_directory(target));
  EXPECT_EQ(names_in(target), std::vector<std::string>{"keep.txt"});
  EXPECT_EQ(contents_of(target / "keep.txt"), "kept");
  std::filesystem::remove_all(dir);
}

TEST(SetupFile, FailedWriteLeavesTheOriginalUntouched) {
  // An existing setup file, and a write that cannot create its temporary
  // file (PATH.tmp, atomic_file.hpp, is taken by a folder): the original
  // keeps every byte.
  const ballchain::Setup s = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  const std::filesystem::path dir = fresh_folder();
  const std::filesystem::path target = dir / "setup.yaml";
  const std::string original = "# the original, not a setup: only its bytes matter\nname: kept\n";
  std::ofstream(target, std::ios::binary) << original;
  std::filesystem::create_directory(dir / "setup.yaml.tmp");
  EXPECT_THROW(save_setup(s, target.string()), SetupError);
  EXPECT_EQ(contents_of(target), original);
  EXPECT_EQ(names_in(dir), (std::vector<std::string>{"setup.yaml", "setup.yaml.tmp"}));
  EXPECT_TRUE(std::filesystem::is_empty(dir / "setup.yaml.tmp"));
  // Once the way is clear the same call replaces it.
  std::filesystem::remove(dir / "setup.yaml.tmp");
  save_setup(s, target.string());
  EXPECT_EQ(setup_to_yaml(load_setup(target.string())), setup_to_yaml(s));
  EXPECT_EQ(names_in(dir), std::vector<std::string>{"setup.yaml"});
  std::filesystem::remove_all(dir);
}


// --- Hostile input: no abort, no unbounded allocation or read ------------

TEST(SetupFile, CountsAreCheckedBeforeAnythingIsAllocated) {
  // 2147483647 balls: the moments were allocated (bad_alloc) before the
  // limit was checked.
  const std::string chain = "chain: {num_balls: 10, ball_diameter_m: 0.00635, remanence_T: 1.32}";
  expect_error(replace(kValid, chain, "chain: {num_balls: 2147483647, ball_diameter_m: 0.00635, remanence_T: 1.32}"),
               "chain.num_balls", "at most 128 balls are supported, got 2147483647");
  expect_error(replace(kValid, chain, "chain: {num_balls: 2147483647, ball_diameter_m: 0.00635, moment_Am2: 0.1}"),
               "chain.num_balls", "at most 128 balls");
  // More sensors than there are 7-bit addresses.
  std::string many = "sensors:\n";
  for (int j = 0; j < 129; ++j) {
    many += "  - {name: s" + std::to_string(j) + ", i2c_address: " + std::to_string(j) +
            ", position_m: [0.0405, 0, 0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}\n";
  }
  expect_error(kValid.substr(0, kValid.find("sensors:")) + many, "sensors", "at most 128 sensors .*got 129");
}

TEST(SetupFile, AKeyThatIsNotAPlainNameIsOneLineNotAnException) {
  // `? [a, b]: 3` (a list as a key) threw YAML::TypedBadConversion out of
  // parse_setup: ballchain_server and ballchain_sim aborted.
  expect_error("? [a, b]\n: 3\n" + kValid, "(top level)", "a key that is not a plain name \\(line 1\\)");
  expect_error(replace(kValid, "{num_balls: 10,", "{? {x: 1} : 2, num_balls: 10,"), "chain",
               "a key that is not a plain name");
  expect_error(replace(kValid, "{name: s0,", "{? [n] : s0, name: s0,"), "sensors[0]", "not a plain name");
}

TEST(SetupFile, OnlyARegularFileOfBoundedSizeIsRead) {
  // /dev/zero was read without bound (then bad_alloc).
  auto expect_load_error = [](const std::string& path, const std::string& message) {
    try {
      load_setup(path);
      ADD_FAILURE() << "no error for " << path;
    } catch (const SetupError& e) {
      EXPECT_EQ(std::string(e.what()), path + ": " + message);
    }
  };
  expect_load_error("/dev/zero", "not a regular file (a character device)");
  const std::filesystem::path dir = fresh_folder();
  expect_load_error(dir.string(), "not a regular file (a folder)");
  const std::string fifo = (dir / "fifo.yaml").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  expect_load_error(fifo, "not a regular file (a pipe)");  // and the open did not wait for a writer
  const std::string big = (dir / "big.yaml").string();
  {
    std::ofstream f(big, std::ios::binary);
    f << kValid << std::string(kMaxSetupFileBytes, '#') << "\n";
  }
  expect_load_error(big, "larger than 1048576 bytes, the limit for setup file");
  // Just under the limit still loads.
  {
    std::ofstream f(big, std::ios::binary | std::ios::trunc);
    f << kValid << "#" << std::string(kMaxSetupFileBytes - kValid.size() - 2, ' ') << "\n";
  }
  EXPECT_EQ(load_setup(big).num_sensors(), 2);
  std::filesystem::remove_all(dir);
}

// --- Outputs replace only regular files ----------------------------------

TEST(AtomicWrite, ADeviceIsWrittenStraightAndStaysADevice) {
  // As root, /dev/null became a regular file (PATH.tmp renamed over it).
  // Root gets a null device of its own in the test's folder, so that a
  // broken build cannot destroy the system's; anyone else cannot replace
  // /dev/null and writes to it.
  const ballchain::Setup s = parse_setup(kValid, "src.yaml");
  const std::filesystem::path dir = fresh_folder();
  std::string device = (dir / "null").string();
  if (::mknod(device.c_str(), S_IFCHR | 0666, ::makedev(1, 3)) != 0) device = "/dev/null";
  save_setup(s, device);
  struct stat st {};
  ASSERT_EQ(::lstat(device.c_str(), &st), 0);
  EXPECT_TRUE(S_ISCHR(st.st_mode)) << device << " is no longer a character device";
  EXPECT_NE(::access((device + ".tmp").c_str(), F_OK), 0) << "a temporary file was left beside " << device;
  // /dev/stdout into a pipe: a magic link to "pipe:[N]", which has no name
  // to resolve; written straight.
  int fds[2];
  ASSERT_EQ(::pipe(fds), 0);
  write_file_atomically("/proc/self/fd/" + std::to_string(fds[1]), "through the pipe");
  ::close(fds[1]);
  char buf[64] = {};
  EXPECT_EQ(::read(fds[0], buf, sizeof buf - 1), 16);
  EXPECT_STREQ(buf, "through the pipe");
  ::close(fds[0]);
  std::filesystem::remove_all(dir);
}

TEST(AtomicWrite, ASymlinkIsKeptAndItsTargetWrittenAtomically) {
  const ballchain::Setup s = parse_setup(kValid, "src.yaml");
  const std::filesystem::path dir = fresh_folder();
  std::filesystem::create_directory(dir / "real");
  std::ofstream(dir / "real" / "setup.yaml") << "old\n";
  std::filesystem::permissions(dir / "real" / "setup.yaml", std::filesystem::perms(0640));
  std::filesystem::create_symlink("real/setup.yaml", dir / "link.yaml");  // relative, as `ln -s` makes them
  std::filesystem::create_symlink(dir / "link.yaml", dir / "link2.yaml");   // and a chain of two
  save_setup(s, (dir / "link2.yaml").string());
  EXPECT_TRUE(std::filesystem::is_symlink(dir / "link.yaml"));
  EXPECT_TRUE(std::filesystem::is_symlink(dir / "link2.yaml"));
  EXPECT_EQ(std::filesystem::read_symlink(dir / "link.yaml"), "real/setup.yaml");
  EXPECT_EQ(setup_to_yaml(load_setup((dir / "real" / "setup.yaml").string())), setup_to_yaml(s));
  EXPECT_EQ(std::filesystem::status(dir / "real" / "setup.yaml").permissions(), std::filesystem::perms(0640))
      << "the replaced file's permissions are kept";
  EXPECT_EQ(names_in(dir), (std::vector<std::string>{"link.yaml", "link2.yaml", "real"}));
  EXPECT_EQ(names_in(dir / "real"), std::vector<std::string>{"setup.yaml"});
  // A dangling link: its target is created, the link kept.
  std::filesystem::create_symlink("real/new.yaml", dir / "dangling.yaml");
  save_setup(s, (dir / "dangling.yaml").string());
  EXPECT_TRUE(std::filesystem::is_symlink(dir / "dangling.yaml"));
  EXPECT_EQ(setup_to_yaml(load_setup((dir / "real" / "new.yaml").string())), setup_to_yaml(s));
  std::filesystem::remove_all(dir);
}

TEST(AtomicWrite, AFolderIsAOneLineErrorAndATakenTemporaryNameIsNotFollowed) {
  const ballchain::Setup s = parse_setup(kValid, "src.yaml");
  const std::filesystem::path dir = fresh_folder();
  try {
    save_setup(s, dir.string());
    ADD_FAILURE() << "wrote over a folder";
  } catch (const SetupError& e) {
    EXPECT_EQ(std::string(e.what()), dir.string() + ": is a folder, not a file");
  }
  // PATH.tmp is a symlink to someone's file: the write must not go through it.
  std::ofstream(dir / "victim") << "victim";
  std::filesystem::create_symlink(dir / "victim", dir / "out.yaml.tmp");
  EXPECT_THROW(save_setup(s, (dir / "out.yaml").string()), SetupError);
  EXPECT_EQ(contents_of(dir / "victim"), "victim");
  EXPECT_FALSE(std::filesystem::exists(dir / "out.yaml"));
  // A regular PATH.tmp is the leftover of an interrupted write: replaced.
  std::filesystem::remove(dir / "out.yaml.tmp");
  std::ofstream(dir / "out.yaml.tmp") << "partial";
  save_setup(s, (dir / "out.yaml").string());
  EXPECT_EQ(names_in(dir), (std::vector<std::string>{"out.yaml", "victim"}));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace ballchain
