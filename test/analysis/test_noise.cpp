// SPDX-License-Identifier: BSD-3-Clause
// Sensor noise from the MLX90393 datasheet at each sensor's settings, and
// measured by the tare: the setup's per-sensor noise_T (read strictly,
// written back), the rig's readings, the tare's estimate, the calibration's
// default noise. References: the datasheet's numbers typed in here (not read
// from sensor_noise.hpp), sampling statistics of Gaussian noise.

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "ballchain/analysis.hpp"
#include "ballchain/calibration.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {
namespace {

const char* const kTwoSensors = R"(
chain: {num_balls: 10, ball_diameter_m: 0.00635, remanence_T: 1.32}
world_T_base: {position_m: [0, 0, 0.150], rotation: [[1, 0, 0], [0, -1, 0], [0, 0, -1]]}
settings: {osr: 2, dig_filt: 4}
sensors:
  - {name: s0, i2c_address: 0x0C, position_m: [0.0405, 0, 0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
     settings: {res: [1, 1, 2]}}
  - {name: s1, i2c_address: 0x0D, position_m: [0, 0.0405, 0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
     settings: {dig_filt: 7}NOISE}
)";

std::string two_sensors(const std::string& noise) {
  std::string text = kTwoSensors;
  text.replace(text.find("NOISE"), 5, noise);
  return text;
}

TEST(SetupNoise, ReadWrittenBackAndStrictlyValidated) {
  const ballchain::Setup none = parse_setup(two_sensors(""), "x.yaml");
  EXPECT_FALSE(none.sensors[1].noise_T.has_value());
  const ballchain::Setup s = parse_setup(two_sensors(", noise_T: [2.5e-6, 2.6e-6, 4.1e-6]"), "x.yaml");
  ASSERT_TRUE(s.sensors[1].noise_T.has_value());
  EXPECT_EQ(*s.sensors[1].noise_T, Eigen::Vector3d(2.5e-6, 2.6e-6, 4.1e-6));
  EXPECT_FALSE(s.sensors[0].noise_T.has_value());
  // Written back exactly, and only where it is set.
  const ballchain::Setup back = parse_setup(setup_to_yaml(s), "back.yaml");
  ASSERT_TRUE(back.sensors[1].noise_T.has_value());
  EXPECT_EQ(*back.sensors[1].noise_T, *s.sensors[1].noise_T);
  EXPECT_FALSE(back.sensors[0].noise_T.has_value());
  // (estimator.noise_T is the other key of that name.)
  auto count = [](const std::string& text) {
    int n = 0;
    for (std::size_t at = text.find("noise_T:"); at != std::string::npos; at = text.find("noise_T:", at + 1)) ++n;
    return n;
  };
  EXPECT_EQ(count(setup_to_yaml(none)), 1);
  EXPECT_EQ(count(setup_to_yaml(s)), 2);

  auto error = [](const std::string& noise) {
    try {
      parse_setup(two_sensors(noise), "x.yaml");
    } catch (const SetupError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_EQ(error(", noise_T: [2e-6, 0, 4e-6]"),
            "x.yaml: sensors[1].noise_T[1]: must be a positive finite RMS noise in tesla, got 0");
  EXPECT_EQ(error(", noise_T: [2e-6, 3e-6, -4e-6]"),
            "x.yaml: sensors[1].noise_T[2]: must be a positive finite RMS noise in tesla, got -4e-06");
  EXPECT_EQ(error(", noise_T: [2e-6, 3e-6]"), "x.yaml: sensors[1].noise_T: expected 3 numbers, got 2");
  EXPECT_EQ(error(", noise_T: [2e-6, abc, 3e-6]"), "x.yaml: sensors[1].noise_T[1]: expected a number, got 'abc'");
  EXPECT_EQ(error(", noise_T: [.nan, 3e-6, 3e-6]"), "x.yaml: sensors[1].noise_T[0]: not a finite number ('.nan')");
  EXPECT_EQ(error(", noise_T: 3e-6"), "x.yaml: sensors[1].noise_T: expected a list of numbers");
  EXPECT_EQ(error(", range_T: 0.01, noise_T: [2e-6, 0.01, 3e-6]"),
            "x.yaml: sensors[1].noise_T[1]: must be below the sensor's range_T (0.01 T), got 0.01");
  // Setups built in code are held to the same rule.
  ballchain::Setup bad = s;
  bad.sensors[0].noise_T = Eigen::Vector3d(1e-6, std::nan(""), 1e-6);
  EXPECT_THROW(validate_setup(bad, "code"), SetupError);
}

TEST(SetupNoise, DatasheetAtEachSensorsSettingsOrTheMeasuredNoise) {
  const ballchain::Setup s = parse_setup(two_sensors(""), "x.yaml");
  // s0: GAIN_SEL 7, OSR 2, DIG_FILT 4: 0.80 / 1.23 uT; s1: OSR 2, DIG_FILT 7:
  // 0.30 / 0.47 uT (datasheet noise figures).
  const Eigen::VectorXd d = datasheet_noise_T(s);
  const double expected[6] = {0.80e-6, 0.80e-6, 1.23e-6, 0.30e-6, 0.30e-6, 0.47e-6};
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(d[i], expected[i], 1e-15) << i;
  // No settings: the firmware default GAIN_SEL 7, OSR 0, DIG_FILT 2.
  const ballchain::Setup paper = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  const Eigen::VectorXd p = datasheet_noise_T(paper);
  for (int i = 0; i < 12; ++i) EXPECT_NEAR(p[i], i % 3 == 2 ? 4.63e-6 : 3.04e-6, 1e-15) << i;
  EXPECT_EQ(frame_period_us(paper), 2033);
  // The slowest sensor sets the frame: OSR 2, DIG_FILT 7,
  // 220 + 360 + 3 (67 + 64 * 4 * (2 + 128)) + 100 us.
  EXPECT_EQ(frame_period_us(s), 220 + 360 + 3 * (67 + 64 * 4 * 130) + 100);
  // LSB: 0.150 / 0.242 uT at GAIN_SEL 7, RES 0, doubled per RES step.
  const Eigen::VectorXd lsb = reading_lsb_T(s);
  const double lsb_expected[6] = {0.300e-6, 0.300e-6, 0.968e-6, 0.150e-6, 0.150e-6, 0.242e-6};
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(lsb[i], lsb_expected[i], 1e-15) << i;
  // A measured noise wins for its sensor only.
  const ballchain::Setup measured = parse_setup(two_sensors(", noise_T: [2.5e-6, 2.6e-6, 4.1e-6]"), "x.yaml");
  const Eigen::VectorXd r = channel_sigma_T(measured);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(r[i], d[i]);
  EXPECT_EQ(r.segment<3>(3), Eigen::Vector3d(2.5e-6, 2.6e-6, 4.1e-6));
}

// Sample standard deviation of one channel over frames.
double channel_std(const std::vector<Eigen::VectorXd>& frames, int i) {
  double sum = 0, sum2 = 0;
  for (const Eigen::VectorXd& f : frames) sum += f[i];
  const double mean = sum / frames.size();
  for (const Eigen::VectorXd& f : frames) sum2 += (f[i] - mean) * (f[i] - mean);
  return std::sqrt(sum2 / (frames.size() - 1));
}

TEST(SimulatedRigNoise, ReadsAtTheDatasheetNoiseAndLsbOfEachSensorsSettings) {
  const ballchain::Setup s = parse_setup(two_sensors(""), "x.yaml");
  RigErrorModel e = RigErrorModel::none();
  e.noise_xy_T = e.noise_z_T = e.lsb_xy_T = e.lsb_z_T = std::nullopt;  // from the settings
  const SimulatedRig rig(s, e);
  std::mt19937_64 rng(3);
  std::vector<Eigen::VectorXd> frames;
  for (int k = 0; k < 4000; ++k) frames.push_back(rig.empty_frame(rng));
  const double sigma[6] = {0.80e-6, 0.80e-6, 1.23e-6, 0.30e-6, 0.30e-6, 0.47e-6};
  const double lsb[6] = {0.300e-6, 0.300e-6, 0.968e-6, 0.150e-6, 0.150e-6, 0.242e-6};
  for (int i = 0; i < 6; ++i) {
    // Rounding adds LSB^2 / 12 of variance; the sample std of 4000 readings
    // scatters by 1.1 %.
    const double expected = std::sqrt(sigma[i] * sigma[i] + lsb[i] * lsb[i] / 12);
    EXPECT_NEAR(channel_std(frames, i), expected, 0.05 * expected) << i;
    for (int k = 0; k < 50; ++k) {
      const double steps = frames[k][i] / lsb[i];
      EXPECT_NEAR(steps, std::round(steps), 1e-6) << i;
    }
  }
  // The default RigErrorModel reads the paper's setup at 3.04 / 4.63 uT.
  const ballchain::Setup paper = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  const SimulatedRig default_rig(paper, RigErrorModel());
  EXPECT_NEAR(default_rig.noise_T()[0], 3.04e-6, 1e-15);
  EXPECT_NEAR(default_rig.noise_T()[2], 4.63e-6, 1e-15);
  EXPECT_NEAR(default_rig.lsb_T()[5], 0.242e-6, 1e-15);
  // A fixed value overrides the table on every sensor; 0 turns it off.
  RigErrorModel fixed;
  fixed.noise_xy_T = 1e-6;
  fixed.lsb_z_T = 0.0;
  const SimulatedRig fixed_rig(s, fixed);
  EXPECT_EQ(fixed_rig.noise_T()[3], 1e-6);
  EXPECT_NEAR(fixed_rig.noise_T()[5], 0.47e-6, 1e-15);
  EXPECT_EQ(fixed_rig.lsb_T()[2], 0.0);
  EXPECT_EQ(RigErrorModel().only("sensor_noise").noise_T(s), datasheet_noise_T(s));
  EXPECT_EQ(RigErrorModel().only("base_pose").noise_T(s), Eigen::VectorXd::Zero(6));
}

TEST(TareNoise, TheMeasuredNoiseGoesIntoTheSetup) {
  const ballchain::Setup paper = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  RigErrorModel e = RigErrorModel::none();
  e.noise_xy_T = e.noise_z_T = e.lsb_xy_T = e.lsb_z_T = std::nullopt;
  e.board_offset_sigma_T = 5e-6;
  std::mt19937_64 rng(5);
  const SimulatedRig rig(paper, e, rng);
  std::vector<Eigen::VectorXd> frames;
  for (int k = 0; k < 400; ++k) frames.push_back(rig.empty_frame(rng));
  frames[3][7] = NAN;
  const TareResult t = compute_tare(paper, frames);
  ballchain::Setup tared = paper;
  apply_tare(tared, t);
  for (int j = 0; j < 4; ++j) {
    ASSERT_TRUE(tared.sensors[j].noise_T.has_value()) << j;
    for (int a = 0; a < 3; ++a) {
      // 3.04 / 4.63 uT (datasheet at the firmware default) with LSB^2 / 12;
      // the sample std of 400 scatters by sigma / sqrt(2 * 399).
      const double sigma = a == 2 ? 4.63e-6 : 3.04e-6, lsb = a == 2 ? 0.242e-6 : 0.150e-6;
      const double expected = std::sqrt(sigma * sigma + lsb * lsb / 12);
      EXPECT_NEAR((*tared.sensors[j].noise_T)[a], expected, 4 * expected / std::sqrt(2 * 399.0)) << j << a;
    }
  }
  // Through the file and back.
  const ballchain::Setup back = parse_setup(setup_to_yaml(tared), "tared.yaml");
  EXPECT_EQ(*back.sensors[2].noise_T, *tared.sensors[2].noise_T);
  // The noise the calibration assumes is now the measured one.
  EXPECT_EQ(channel_sigma_T(back).segment<3>(6), *tared.sensors[2].noise_T);

  // Readings that never change (no noise) give the quantisation's LSB /
  // sqrt(12), not 0; one frame gives no estimate and keeps what was there.
  const SimulatedRig quiet(paper, RigErrorModel::none(), rng);
  const TareResult q = compute_tare(paper, std::vector<Eigen::VectorXd>(5, quiet.empty_frame(rng)));
  ASSERT_TRUE(q.noise_T[0].has_value());
  EXPECT_NEAR((*q.noise_T[0])[0], 0.150e-6 / std::sqrt(12.0), 1e-15);
  EXPECT_NEAR((*q.noise_T[0])[2], 0.242e-6 / std::sqrt(12.0), 1e-15);
  ballchain::Setup once = tared;
  const TareResult single = compute_tare(paper, {frames[0]});
  EXPECT_FALSE(single.noise_T[1].has_value());
  apply_tare(once, single);
  EXPECT_EQ(*once.sensors[1].noise_T, *tared.sensors[1].noise_T);
  EXPECT_EQ(once.sensors[1].offset_T, single.offset_T[1]);
}

// IdentifyOptions::noise_T = 0 (default) weighs the priors against the RMS
// of the setup's reading noise: 3.65 uT at the datasheet default
// (sqrt((3.04^2 + 3.04^2 + 4.63^2) / 3)), or the tare's noise_T.
TEST(IdentifyNoise, DefaultIsTheSetupsReadingNoise) {
  const ballchain::Setup paper = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  ballchain::Setup truth = paper;
  truth.world_T_base.translation() += Eigen::Vector3d(1e-3, -1e-3, 0.5e-3);
  for (double& mu : truth.chain.moment_Am2) mu *= 0.95;
  const SimulatedRig rig(truth, RigErrorModel());
  std::mt19937_64 rng(9);
  std::vector<LabelledFrame> frames;
  for (const Eigen::Vector2d& deg : paper_experiment_grid_deg()) {
    const Eigen::Vector2d g = gamma_from_phi_psi(deg[0] * kRadPerDeg, deg[1] * kRadPerDeg);
    for (int k = 0; k < 3; ++k) frames.push_back({g, rig.frame(g, rng)});
  }
  IdentifyOptions poses;
  poses.sensor_position = poses.sensor_orientation = true;
  IdentifyOptions typed = poses;
  typed.noise_T = std::sqrt((3.04 * 3.04 * 2 + 4.63 * 4.63) / 3) * 1e-6;
  const IdentifyResult a = identify_model(paper, frames, poses), b = identify_model(paper, frames, typed);
  ASSERT_EQ(a.parameters.size(), b.parameters.size());
  for (std::size_t i = 0; i < a.parameters.size(); ++i) {
    EXPECT_NEAR(a.parameters[i].value, b.parameters[i].value, 1e-9 * (1 + std::abs(b.parameters[i].value)));
    EXPECT_NEAR(a.parameters[i].std, b.parameters[i].std, 1e-6 * b.parameters[i].std) << a.parameters[i].name;
  }
  // A measured noise (noise_T on every sensor, twice the datasheet's) is the
  // same as giving its RMS; the uncertainties grow with it.
  ballchain::Setup noisy = paper;
  for (SensorSpec& s : noisy.sensors) s.noise_T = 2 * Eigen::Vector3d(3.04e-6, 3.04e-6, 4.63e-6);
  IdentifyOptions doubled = typed;
  doubled.noise_T = 2 * typed.noise_T;
  const IdentifyResult c = identify_model(noisy, frames, poses), d = identify_model(paper, frames, doubled);
  for (std::size_t i = 0; i < c.parameters.size(); ++i) {
    EXPECT_NEAR(c.parameters[i].std, d.parameters[i].std, 1e-6 * d.parameters[i].std) << c.parameters[i].name;
  }
  ASSERT_EQ(c.parameters[0].name, "moment_scale");
  EXPECT_GT(c.parameters[0].std, 1.3 * a.parameters[0].std);
}

}  // namespace
}  // namespace ballchain
