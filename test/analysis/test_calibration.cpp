// SPDX-License-Identifier: BSD-3-Clause
// Calibration on synthetic rigs whose truth differs from the setup file:
// weaker magnets, Earth's field plus board offsets, a base shifted by a few
// millimetres and tilted by about a degree, MLX90393 noise and quantisation.
// Truth is generated here with fixed seeds; the references are that truth
// and the paper's numbers (2.9 % mean, 11.2 % max tip error, measured).

#include "ballchain/calibration.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <limits>
#include <random>

#include "ballchain/analysis.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/so3.hpp"

namespace ballchain {
namespace {

constexpr double kDeg = kRadPerDeg;

ballchain::Setup config_I() { return load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"); }

// The perturbed rig of the issue, with its truth spelled out.
struct Rig {
  ballchain::Setup nominal = config_I();
  ballchain::Setup truth = nominal;
  double moment_scale = 0.9;  // weaker magnets than N42 nominal
  Eigen::Vector3d base_shift_m{2.0e-3, -3.0e-3, 1.5e-3};
  Eigen::Vector3d base_w_rad = Eigen::Vector3d(0.8, -0.6, 0.3) * kDeg;  // ~1 degree
  Eigen::Vector3d earth_world_T{20e-6, -5e-6, 45e-6};
  std::vector<Eigen::Vector3d> board_T{{4e-6, -6e-6, 3e-6}, {-2e-6, 5e-6, -7e-6}, {6e-6, 1e-6, 2e-6}, {-3e-6, -4e-6, 8e-6}};
  std::vector<double> ball_scale;  // optional per-ball factors on top
  // Optional sensor pose errors (world frame): p_sj += dp, R_sj = exp(w) R_sj.
  std::vector<Eigen::Vector3d> sensor_dp_m, sensor_w_rad;

  SimulatedRig build(const RigErrorModel& sensor) {
    for (std::size_t k = 0; k < truth.chain.moment_Am2.size(); ++k) {
      truth.chain.moment_Am2[k] = nominal.chain.moment_Am2[k] * moment_scale * (ball_scale.empty() ? 1.0 : ball_scale[k]);
    }
    truth.world_T_base.translation() = nominal.world_T_base.translation() + base_shift_m;
    truth.world_T_base.linear() = exp_so3(base_w_rad) * nominal.world_T_base.linear();
    for (int j = 0; j < truth.num_sensors() && !sensor_dp_m.empty(); ++j) {
      truth.sensors[j].world_p_sensor_m = nominal.sensors[j].world_p_sensor_m + sensor_dp_m[j];
      truth.sensors[j].world_R_sensor = exp_so3(sensor_w_rad[j]) * nominal.sensors[j].world_R_sensor;
    }
    for (int j = 0; j < truth.num_sensors(); ++j) {
      truth.sensors[j].offset_T = truth.sensors[j].world_R_sensor.transpose() * earth_world_T + board_T[j];
    }
    return SimulatedRig(truth, sensor);
  }
};

std::vector<LabelledFrame> grid_frames(const SimulatedRig& rig, std::mt19937_64& rng, int samples) {
  std::vector<LabelledFrame> frames;
  for (const Eigen::Vector2d& deg : paper_experiment_grid_deg()) {
    const Eigen::Vector2d gamma = gamma_from_phi_psi(deg[0] * kDeg, deg[1] * kDeg);
    for (int s = 0; s < samples; ++s) frames.push_back({gamma, rig.frame(gamma, rng)});
  }
  return frames;
}

ballchain::Setup tared(const Setup& nominal, const SimulatedRig& rig, std::mt19937_64& rng) {
  std::vector<Eigen::VectorXd> empty;
  for (int i = 0; i < 100; ++i) empty.push_back(rig.empty_frame(rng));
  ballchain::Setup s = nominal;
  apply_tare(s, compute_tare(nominal, empty));
  return s;
}

struct HeldOut {
  double mean_pct = 0, max_pct = 0;
};

// Random held-out shapes (not on the calibration grid), each measured for
// `frames` frames; the estimate is of their average (a static shape), or of
// each frame when frames_per_estimate = 1.
HeldOut held_out(const Setup& setup, const SimulatedRig& rig, int shapes, int frames, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> phi(-kPi, kPi), u(0.0, 1.0);
  CcShapeEstimator<> estimator(rig_model(setup));
  const CcFieldModel truth(rig_model(rig.truth()));
  const double L = setup.chain.length_m();
  HeldOut h;
  for (int i = 0; i < shapes; ++i) {
    const Eigen::Vector2d gamma = gamma_from_phi_psi(phi(rng), kPi * u(rng));
    Eigen::VectorXd q = Eigen::VectorXd::Zero(setup.num_channels());
    for (int f = 0; f < frames; ++f) q += rig.frame(gamma, rng) / frames;
    const double e = 100.0 * (estimator.estimate(q).tip_m - truth.tip_m(gamma)).norm() / L;
    h.mean_pct += e / shapes;
    h.max_pct = std::max(h.max_pct, e);
  }
  return h;
}

TEST(Tare, RecoversTheBackgroundToTheNoiseOfTheMean) {
  Rig r;
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(11);
  std::vector<Eigen::VectorXd> empty;
  for (int i = 0; i < 200; ++i) empty.push_back(rig.empty_frame(rng));
  empty[5][4] = NAN;  // a missing reading is skipped
  const TareResult t = compute_tare(r.nominal, empty);
  EXPECT_EQ(t.frames, 200);
  for (int j = 0; j < 4; ++j) {
    for (int a = 0; a < 3; ++a) {
      // The MLX90393 datasheet at the firmware default (GAIN_SEL 7, OSR 0,
      // DIG_FILT 2): 3.04 uT x, y and 4.63 uT z.
      const double noise = a == 2 ? 4.63e-6 : 3.04e-6;
      EXPECT_NEAR(t.offset_T[j][a], r.truth.sensors[j].offset_T[a], 4 * noise / std::sqrt(200.0) + 0.1e-6);
      // The sample standard deviation of 200 readings scatters by sigma / sqrt(2 * 199).
      EXPECT_NEAR(t.std_T[j][a], noise, 4 * noise / std::sqrt(2 * 199.0));
      ASSERT_TRUE(t.noise_T[j].has_value());
      EXPECT_EQ((*t.noise_T[j])[a], t.std_T[j][a]);
    }
  }
  EXPECT_GT(t.rms_before_T, 20e-6);
  EXPECT_LT(t.rms_after_T, 4.5e-6);
  EXPECT_THROW(compute_tare(r.nominal, {}), CalibrationError);
}

TEST(RegionGains, AreTheInverseOfTheMaximumDeviationPerChannel) {
  const ballchain::Setup setup = config_I();
  const CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d g1 = gamma_from_phi_psi(0, 60 * kDeg), g2 = gamma_from_phi_psi(90 * kDeg, 30 * kDeg);
  std::vector<LabelledFrame> frames;
  Eigen::VectorXd d1 = Eigen::VectorXd::LinSpaced(12, 1e-6, 12e-6), d2 = Eigen::VectorXd::Constant(12, 2e-6);
  frames.push_back({g1, model.field_T(g1) + d1});
  frames.push_back({g1, model.field_T(g1) - 0.5 * d1});
  frames.push_back({g2, model.field_T(g2) - d2});
  frames.push_back({g2 + Eigen::Vector2d(1e-9, 0), model.field_T(g2) + Eigen::VectorXd::Constant(12, 0.01e-6)});
  const auto gains = compute_region_gains(setup, frames);
  ASSERT_EQ(gains.size(), 2u);
  for (int i = 0; i < 12; ++i) {
    EXPECT_NEAR(gains[0].gain[i], 1.0 / d1[i], 1e-6 / d1[i]);
    EXPECT_NEAR(gains[1].gain[i], 1.0 / 2e-6, 1e-3);
  }
  // The floor bounds the gain of a channel the model fits exactly.
  const auto exact = compute_region_gains(setup, {{g1, model.field_T(g1)}});
  EXPECT_NEAR(exact[0].gain[0], 1.0 / 0.1e-6, 1.0);
}

TEST(RegionGains, AChannelNeverReadAtAShapeIsDroppedNotTrustedMost) {
  const ballchain::Setup setup = config_I();
  const CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d g1 = gamma_from_phi_psi(0, 60 * kDeg), g2 = gamma_from_phi_psi(90 * kDeg, 30 * kDeg);
  const Eigen::VectorXd d = Eigen::VectorXd::Constant(12, 3e-6);
  std::vector<LabelledFrame> frames{{g1, model.field_T(g1) + d}, {g1, model.field_T(g1) - d}, {g2, model.field_T(g2) + d}};
  frames[0].field_T[4] = frames[1].field_T[4] = NAN;  // s1 y never read at g1
  frames[0].field_T[7] = NAN;                          // s2 y read once at g1
  const auto gains = compute_region_gains(setup, frames);
  ASSERT_EQ(gains.size(), 2u);
  EXPECT_EQ(gains[0].gain[4], 0.0);  // dropped (the floor would have given 1e7, the maximum)
  EXPECT_NEAR(gains[0].gain[7], 1.0 / 3e-6, 1.0);
  EXPECT_NEAR(gains[0].gain[0], 1.0 / 3e-6, 1.0);
  EXPECT_NEAR(gains[1].gain[4], 1.0 / 3e-6, 1.0);  // read at g2
}

// The region gains screen the readings as the estimator does (one channel
// screen): a reading at the sensor's range is dropped there, not measured.
TEST(RegionGains, ASaturatedReadingIsDroppedAsTheEstimatorDropsIt) {
  const ballchain::Setup setup = config_I();
  const CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d g1 = gamma_from_phi_psi(0, 60 * kDeg);
  const Eigen::VectorXd d = Eigen::VectorXd::Constant(12, 3e-6);
  std::vector<LabelledFrame> frames{{g1, model.field_T(g1) + d}, {g1, model.field_T(g1) - d}};
  frames[1].field_T[5] = setup.sensors[1].range_T;  // s1 z at its limit: saturated
  frames[0].field_T[8] = -2.0 * setup.sensors[2].range_T;
  frames[1].field_T[8] = setup.sensors[2].range_T;  // s2 z never read within range
  const auto gains = compute_region_gains(setup, frames);
  ASSERT_EQ(gains.size(), 1u);
  EXPECT_NEAR(gains[0].gain[5], 1.0 / 3e-6, 1.0);  // from the other frame alone
  EXPECT_EQ(gains[0].gain[8], 0.0);                 // dropped at this shape
  EXPECT_NEAR(gains[0].gain[0], 1.0 / 3e-6, 1.0);
}

// The main case: calibrate on the paper's grid, then held-out shapes.
TEST(Identify, PerturbedRigParametersWithinTheirUncertaintyAndHeldOutAtTheNoiseFloor) {
  Rig r;
  const SimulatedRig rig = r.build(RigErrorModel());  // MLX90393 noise and quantisation
  std::mt19937_64 rng(2024);
  const ballchain::Setup tare = tared(r.nominal, rig, rng);
  const std::vector<LabelledFrame> frames = grid_frames(rig, rng, 10);
  const IdentifyResult id = identify_model(tare, frames);
  EXPECT_EQ(id.shapes, 25);  // 35 fixtures; psi = 0 (5) and phi = 0/360 (6) coincide
  EXPECT_EQ(id.parameters.size(), 1u + 12u + 6u);

  std::cout << "residual RMS before " << id.rms_before_T * 1e6 << " uT, after " << id.rms_after_T * 1e6 << " uT\n";
  auto check = [](const IdentifiedParameter& p, double truth) {
    std::cout << "  " << p.name << ": " << p.value << " +- " << p.std << " (truth " << truth << ", z "
              << (p.value - truth) / p.std << ")\n";
    EXPECT_GT(p.std, 0.0) << p.name;
    EXPECT_LT(std::abs(p.value - truth), 3.0 * p.std) << p.name;
  };
  int i = 0;
  check(id.parameters[i++], r.moment_scale);
  for (int j = 0; j < 4; ++j) {
    for (int a = 0; a < 3; ++a) check(id.parameters[i++], r.truth.sensors[j].offset_T[a]);
  }
  for (int a = 0; a < 3; ++a) check(id.parameters[i++], r.base_shift_m[a]);
  for (int a = 0; a < 3; ++a) check(id.parameters[i++], r.base_w_rad[a]);
  // The residual is the datasheet noise at the firmware default: RMS over
  // the axes of 3.04, 3.04, 4.63 uT = 3.65 uT.
  EXPECT_NEAR(id.rms_after_T, std::sqrt((2 * 3.04 * 3.04 + 4.63 * 4.63) / 3) * 1e-6, 0.1e-6);
  EXPECT_GT(id.rms_before_T, 2 * id.rms_after_T);

  const double L = r.nominal.chain.length_m();
  const HeldOut uncalibrated = held_out(r.nominal, rig, 40, 10, 99);
  ballchain::Setup paper = tare;
  paper.region_gains = compute_region_gains(tare, frames);
  const HeldOut gains_only = held_out(paper, rig, 40, 10, 99);
  const HeldOut oracle = held_out(rig.truth(), rig, 40, 10, 99);  // the true model: the noise floor
  const HeldOut calibrated = held_out(id.setup, rig, 40, 10, 99);
  // The identified model plus the paper's region gains fitted to the same
  // calibration frames (what `calibrate` wrote by default before; now
  // --region-gains): the gains are 1 / max |residual|, i.e. fitted to the
  // noise once the model is right.
  ballchain::Setup identified_gains = id.setup;
  identified_gains.region_gains = compute_region_gains(id.setup, frames);
  const HeldOut calibrated_gains = held_out(identified_gains, rig, 40, 10, 99);
  const HeldOut calibrated_gains_single = held_out(identified_gains, rig, 40, 1, 99);
  const HeldOut calibrated_30 = held_out(id.setup, rig, 40, 30, 99);
  const HeldOut calibrated_60 = held_out(id.setup, rig, 40, 60, 99);
  const HeldOut calibrated_single = held_out(id.setup, rig, 40, 1, 99);
  const HeldOut oracle_single = held_out(rig.truth(), rig, 40, 1, 99);
  std::cout << "held-out tip error, % of L = " << L * 1e3 << " mm (mean / max), 10-frame averages:\n"
            << "  uncalibrated (nominal, no tare): " << uncalibrated.mean_pct << " / " << uncalibrated.max_pct << "\n"
            << "  paper (tare + region gains, Algorithm 1): " << gains_only.mean_pct << " / " << gains_only.max_pct << "\n"
            << "  ballchain (identified model): " << calibrated.mean_pct << " / " << calibrated.max_pct << "\n"
            << "  ballchain + region gains: " << calibrated_gains.mean_pct << " / " << calibrated_gains.max_pct << "\n"
            << "  true model (noise floor): " << oracle.mean_pct << " / " << oracle.max_pct << "\n"
            << "  ballchain, 30-frame averages: " << calibrated_30.mean_pct << " / " << calibrated_30.max_pct << "\n"
            << "  ballchain, 60-frame averages: " << calibrated_60.mean_pct << " / " << calibrated_60.max_pct << "\n"
            << "  ballchain, single frames: " << calibrated_single.mean_pct << " / " << calibrated_single.max_pct << "\n"
            << "  ballchain + region gains, single frames: " << calibrated_gains_single.mean_pct << " / "
            << calibrated_gains_single.max_pct << "\n"
            << "  true model, single frames: " << oracle_single.mean_pct << " / " << oracle_single.max_pct << "\n";
  EXPECT_GT(uncalibrated.mean_pct, 10.0);  // tens of percent of L
  EXPECT_LT(calibrated.mean_pct, gains_only.mean_pct / 3);
  // At the noise floor: within 10 % of what the true model gives (same
  // shapes, same noise draws).
  EXPECT_LT(calibrated.mean_pct, 1.1 * oracle.mean_pct);
  // Region gains on top of the identified model: worse on these averages
  // (documented 1.14 against 0.97 %; RegionGains.OnAnIdentifiedModel* over
  // ten calibrations).
  EXPECT_GT(calibrated_gains.mean_pct, calibrated.mean_pct);
  // The target (mean <= 0.5 %, max <= 1.5 % of L) on a static shape:
  // 60-frame averages (0.12 s at 492 frames/s) meet the mean on this rig
  // (documented 0.41 %; 30 frames: 0.50 %) but not the max (1.80 %).
  EXPECT_LE(calibrated_60.mean_pct, 0.5);
  EXPECT_GT(calibrated_60.max_pct, 1.5);
  // Single frames at the firmware's default setting do not meet the target,
  // and the true model does not either: the sensor noise is the floor. The
  // held-out runs draw the same shapes and the same noise for every setup,
  // so calibrated and true model differ by the model error alone (< 10 %).
  // Documented (docs/accuracy.md): 3.88 / 15.0 %. Margins: room for another
  // draw of the 40 shapes (their mean scatters as the errors' spread /
  // sqrt(40)); the max of 40 is a tail statistic, so it gets 30 %.
  EXPECT_GT(oracle_single.mean_pct, 4 * 0.5);
  EXPECT_GT(oracle_single.max_pct, 4 * 1.5);
  EXPECT_LT(calibrated_single.mean_pct, 1.1 * oracle_single.mean_pct);
  EXPECT_NEAR(calibrated_single.mean_pct, 3.88, 0.25 * 3.88);
  EXPECT_NEAR(calibrated_single.max_pct, 15.0, 0.3 * 15.0);
}

// The rig of the issue plus sensors off their drawing by 0.1-0.5 mm and
// 0.2-0.9 deg per axis (of the order of the priors, 0.5 mm and 1 deg).
Rig rig_with_sensor_errors() {
  Rig r;
  r.sensor_dp_m = {Eigen::Vector3d(0.4, -0.3, 0.2) * 1e-3, Eigen::Vector3d(-0.2, 0.5, -0.3) * 1e-3,
                   Eigen::Vector3d(0.3, 0.2, 0.4) * 1e-3, Eigen::Vector3d(-0.5, -0.1, 0.1) * 1e-3};
  r.sensor_w_rad = {Eigen::Vector3d(0.6, -0.4, 0.8) * kDeg, Eigen::Vector3d(-0.7, 0.3, -0.5) * kDeg,
                    Eigen::Vector3d(0.2, 0.9, 0.4) * kDeg, Eigen::Vector3d(-0.5, -0.6, 0.3) * kDeg};
  return r;
}

IdentifyOptions with_sensor_poses() {
  IdentifyOptions o;
  o.sensor_position = o.sensor_orientation = true;
  return o;
}

const IdentifiedParameter& parameter(const IdentifyResult& id, const std::string& name) {
  for (const IdentifiedParameter& p : id.parameters) {
    if (p.name == name) return p;
  }
  throw std::runtime_error("no parameter " + name);
}

double rotation_angle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle();
}

// RMS over all finite channels of q_meas - offset - q(gamma), from the setup
// alone: what identify_model's residual report must equal.
double data_rms_T(const Setup& setup, const std::vector<LabelledFrame>& frames) {
  const CcFieldModel model(rig_model(setup));
  double sum2 = 0.0;
  int count = 0;
  for (const LabelledFrame& f : frames) {
    const Eigen::VectorXd q = model.field_T(f.gamma);
    for (int i = 0; i < q.size(); ++i) {
      const double r = f.field_T[i] - setup.sensors[i / 3].offset_T[i % 3] - q[i];
      if (!std::isfinite(r)) continue;
      sum2 += r * r;
      ++count;
    }
  }
  return std::sqrt(sum2 / count);
}

TEST(Identify, SensorPosesMoveTowardTheTruthWithinTheirUncertainty) {
  Rig r = rig_with_sensor_errors();
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(77);
  const ballchain::Setup tare = tared(r.nominal, rig, rng);
  const IdentifyResult id = identify_model(tare, grid_frames(rig, rng, 10), with_sensor_poses());
  ASSERT_EQ(id.parameters.size(), 1u + 12u + 6u + 24u);
  double position_before = 0, position_after = 0, rotation_before = 0, rotation_after = 0;
  for (int j = 0; j < 4; ++j) {
    const std::string s = "s" + std::to_string(j);
    for (int a = 0; a < 3; ++a) {
      const IdentifiedParameter& p = parameter(id, s + ".position_" + "xyz"[a] + "_m");
      const IdentifiedParameter& w = parameter(id, s + ".rotation_" + "xyz"[a] + "_rad");
      EXPECT_GT(p.std, 0.0);
      EXPECT_LT(p.std, 0.5e-3);  // the data add to the prior
      EXPECT_LT(std::abs(p.value - r.sensor_dp_m[j][a]), 3.0 * p.std) << p.name << " " << p.value << " +- " << p.std;
      EXPECT_LT(std::abs(w.value - r.sensor_w_rad[j][a]), 3.0 * w.std) << w.name << " " << w.value << " +- " << w.std;
      // The setup carries the correction.
      EXPECT_NEAR(id.setup.sensors[j].world_p_sensor_m[a], tare.sensors[j].world_p_sensor_m[a] + p.value, 1e-12);
      EXPECT_NEAR(id.sensor_w_rad[j][a], w.value, 1e-12);
    }
    EXPECT_TRUE(id.setup.sensors[j].world_R_sensor.isApprox(exp_so3(id.sensor_w_rad[j]) * tare.sensors[j].world_R_sensor,
                                                            1e-12));
    const SensorSpec& truth = r.truth.sensors[j];
    position_before += (tare.sensors[j].world_p_sensor_m - truth.world_p_sensor_m).squaredNorm();
    position_after += (id.setup.sensors[j].world_p_sensor_m - truth.world_p_sensor_m).squaredNorm();
    rotation_before += std::pow(rotation_angle(tare.sensors[j].world_R_sensor, truth.world_R_sensor), 2);
    rotation_after += std::pow(rotation_angle(id.setup.sensors[j].world_R_sensor, truth.world_R_sensor), 2);
  }
  std::cout << "sensor position error RMS " << std::sqrt(position_before / 4) * 1e3 << " -> "
            << std::sqrt(position_after / 4) * 1e3 << " mm, rotation " << std::sqrt(rotation_before / 4) / kDeg << " -> "
            << std::sqrt(rotation_after / 4) / kDeg << " deg\n";
  EXPECT_LT(position_after, 0.5 * position_before);
  EXPECT_LT(rotation_after, 0.5 * rotation_before);
  // The calibrated setup explains the data to the noise (3.65 uT RMS).
  EXPECT_LT(id.rms_after_T, 3.8e-6);
}

TEST(Identify, ResidualReportIsOfTheDataAloneAndMatchesTheSetups) {
  Rig r = rig_with_sensor_errors();
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(78);
  const ballchain::Setup tare = tared(r.nominal, rig, rng);
  const std::vector<LabelledFrame> frames = grid_frames(rig, rng, 4);
  for (const bool poses : {false, true}) {  // with priors (poses) and without
    const IdentifyResult id = identify_model(tare, frames, poses ? with_sensor_poses() : IdentifyOptions());
    EXPECT_NEAR(id.rms_before_T, data_rms_T(tare, frames), 1e-6 * id.rms_before_T) << poses;
    EXPECT_NEAR(id.rms_after_T, data_rms_T(id.setup, frames), 1e-6 * id.rms_after_T) << poses;
  }
}

// A good fit must not make the priors vanish: on noise-free data (the fit
// is exact) the sensor poses are still fixed by their priors, not by a
// pseudo-inverse, and their uncertainty is not zero.
TEST(Identify, PriorsKeepTheirWeightWhenTheFitIsExact) {
  Rig r;
  const SimulatedRig rig = r.build(RigErrorModel::none());
  std::mt19937_64 rng(79);
  const IdentifyResult id = identify_model(tared(r.nominal, rig, rng), grid_frames(rig, rng, 1), with_sensor_poses());
  EXPECT_LT(id.rms_after_T, 0.02e-6);  // exact but for the priors' pull (1 % of the noise they assume)
  for (int j = 0; j < 4; ++j) {
    for (const char* a : {"x", "y", "z"}) {
      const IdentifiedParameter& p = parameter(id, "s" + std::to_string(j) + ".position_" + a + "_m");
      EXPECT_GT(p.std, 0.02e-3) << p.name;  // the common motion is known to the prior's 0.5 mm / 2, not to 0
      EXPECT_LT(p.std, 0.5e-3) << p.name;
      EXPECT_LT(std::abs(p.value), 3.0 * p.std) << p.name;  // the truth: no sensor error
    }
  }
  // The base is found; the priors shift it along the common-motion gauge
  // by ~0.1 mm (a common rotation of ~0.5 mrad about the origin, 150 mm away).
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(parameter(id, std::string("base.position_") + "xyz"[a] + "_m").value, r.base_shift_m[a], 0.2e-3);
  }
}

// Without priors the common motion of sensors and base is a null direction
// of the data: refused, naming the parameters, not hidden by a pseudo-inverse.
TEST(Identify, RefusesSensorPosesWithoutPriors) {
  Rig r = rig_with_sensor_errors();
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(80);
  const ballchain::Setup tare = tared(r.nominal, rig, rng);
  IdentifyOptions o = with_sensor_poses();
  o.sensor_position_prior_m = o.sensor_rotation_prior_rad = o.base_position_prior_m = o.base_rotation_prior_rad =
      std::numeric_limits<double>::infinity();
  try {
    identify_model(tare, grid_frames(rig, rng, 2), o);
    FAIL() << "identify_model accepted sensor poses without priors";
  } catch (const CalibrationError& e) {
    const std::string what = e.what();
    std::cout << what << "\n";
    EXPECT_NE(what.find("cannot identify"), std::string::npos) << what;
    EXPECT_TRUE(what.find("position") != std::string::npos || what.find("rotation") != std::string::npos) << what;
  }
  o.sensor_position_prior_m = 0.0;
  EXPECT_THROW(identify_model(tare, grid_frames(rig, rng, 1), o), CalibrationError);
}

TEST(Identify, PerBallMomentsWithinTheirUncertainty) {
  Rig r;
  r.ball_scale = {1.02, 0.99, 1.01, 0.97, 1.03, 1.0, 0.98, 1.02, 0.99, 1.01};
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(5);
  const ballchain::Setup tare = tared(r.nominal, rig, rng);
  IdentifyOptions o;
  o.per_ball_moment = true;
  const IdentifyResult id = identify_model(tare, grid_frames(rig, rng, 10), o);
  ASSERT_EQ(id.parameters.size(), 10u + 12u + 6u);
  for (int k = 0; k < 10; ++k) {
    const IdentifiedParameter& p = id.parameters[k];
    const double truth = r.moment_scale * r.ball_scale[k];
    EXPECT_LT(std::abs(p.value - truth), 3.0 * p.std) << p.name << " " << p.value << " +- " << p.std << " truth " << truth;
    EXPECT_NEAR(id.setup.chain.moment_Am2[k], r.truth.chain.moment_Am2[k], 4 * p.std * r.nominal.chain.moment_Am2[k]);
  }
}

TEST(Identify, RefusesFramesAtOneShapeNamingWhatItCannotIdentify) {
  Rig r;
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(3);
  const Eigen::Vector2d gamma = gamma_from_phi_psi(0.0, 60 * kDeg);
  std::vector<LabelledFrame> frames;
  for (int s = 0; s < 50; ++s) frames.push_back({gamma, rig.frame(gamma, rng)});
  try {
    identify_model(r.nominal, frames);
    FAIL() << "identify_model accepted frames at one shape";
  } catch (const CalibrationError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("cannot identify"), std::string::npos) << what;
    EXPECT_NE(what.find("1 distinct shape"), std::string::npos) << what;
  }
  // The same frames do identify the offsets alone... no: 12 offsets from 12
  // channels leave nothing for the shape; but the moment alone is fine.
  IdentifyOptions moment_only;
  moment_only.offsets = moment_only.base_position = moment_only.base_orientation = false;
  EXPECT_NO_THROW(identify_model(r.nominal, frames, moment_only));
  EXPECT_THROW(identify_model(r.nominal, {}), CalibrationError);
}

// Region gains K_k = diag(e_M)^-1 fitted, on an identified model, to the
// calibration frames: with the model right, e_M is the largest of a few
// noise draws per channel, so the gains are noisy channel weights. Ten
// calibrations of the rig (seeds 1..10), 200 held-out shapes each.
struct GainsComparison {
  double identified_pct = 0, with_gains_pct = 0;  // mean over the calibrations
  int gains_worse = 0, calibrations = 0;
};

GainsComparison compare_gains(int samples_per_fixture, int frames_per_estimate) {
  GainsComparison c;
  for (std::uint64_t seed = 1; seed <= 10; ++seed) {
    Rig r;
    const SimulatedRig rig = r.build(RigErrorModel());
    std::mt19937_64 rng(seed);
    const ballchain::Setup tare = tared(r.nominal, rig, rng);
    const std::vector<LabelledFrame> frames = grid_frames(rig, rng, samples_per_fixture);
    const IdentifyResult id = identify_model(tare, frames);
    ballchain::Setup gains = id.setup;
    gains.region_gains = compute_region_gains(id.setup, frames);
    const double a = held_out(id.setup, rig, 200, frames_per_estimate, seed + 7).mean_pct;
    const double b = held_out(gains, rig, 200, frames_per_estimate, seed + 7).mean_pct;
    c.identified_pct += a / 10;
    c.with_gains_pct += b / 10;
    c.gains_worse += b > a;
    ++c.calibrations;
  }
  std::cout << samples_per_fixture << " calibration frames a fixture, " << frames_per_estimate
            << "-frame estimates: identified " << c.identified_pct << " % of L, with region gains " << c.with_gains_pct
            << " %, gains worse in " << c.gains_worse << " of " << c.calibrations << "\n";
  return c;
}

TEST(RegionGains, OnAnIdentifiedModelFittedToTheNoiseTheyMakeHeldOutErrorWorse) {
  // The paper's protocol: 10 frames a fixture. Documented: 1.191 against
  // 1.275 % of L, worse in 10 of 10.
  const GainsComparison paper = compare_gains(10, 10);
  EXPECT_GT(paper.with_gains_pct, paper.identified_pct);
  EXPECT_GE(paper.gains_worse, 8);
  // With 40 frames a fixture the maximum settles near a fixed multiple of
  // each channel's sigma and the gains become ~1 / sigma weights, which the
  // estimator already applies (the noise model, channel_noise.hpp): they
  // still do not help. Documented: 3.032 against 3.097 %, worse in 9 of 10.
  // (With uniform weights, before the estimator weighed by sigma, they did:
  // 3.229 against 3.098 %.)
  const GainsComparison many = compare_gains(40, 1);
  EXPECT_GT(many.with_gains_pct, many.identified_pct);
  EXPECT_GE(many.gains_worse, 7);
}

// ---------------------------------------------------------------------------
// Issue 15: calibration that refuses garbage.

TEST(Tare, DropsReadingsBeyondRangeAndWarnsWhenTheSpreadIsNotNoise) {
  Rig r;
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(12);
  std::vector<Eigen::VectorXd> empty;
  for (int i = 0; i < 100; ++i) empty.push_back(rig.empty_frame(rng));
  EXPECT_TRUE(tare_warnings(r.nominal, compute_tare(r.nominal, empty)).empty());
  // One 1e308 cell and one 60 mT reading: dropped (not averaged into the
  // offset), counted and warned about.
  std::vector<Eigen::VectorXd> bad = empty;
  bad[3][2] = 1e308;
  bad[7][5] = 60e-3;
  const TareResult t = compute_tare(r.nominal, bad);
  EXPECT_EQ(t.saturated_readings, 2);
  EXPECT_NEAR(t.offset_T[0][2], r.truth.sensors[0].offset_T[2], 3e-6);
  EXPECT_NEAR(t.offset_T[1][2], r.truth.sensors[1].offset_T[2], 3e-6);
  EXPECT_EQ(tare_warnings(r.nominal, t).size(), 1u);
  // The chain still present (moving): spreads of tens of uT.
  std::vector<Eigen::VectorXd> present;
  for (int i = 0; i < 100; ++i) present.push_back(rig.frame(gamma_from_phi_psi(0.05 * i, 0.3 + 0.01 * i), rng));
  const std::vector<std::string> w = tare_warnings(r.nominal, compute_tare(r.nominal, present));
  ASSERT_FALSE(w.empty());
  std::cout << w.size() << " warnings, first: " << w.front() << "\n";
  EXPECT_NE(w.front().find("x the datasheet noise"), std::string::npos) << w.front();
}

TEST(Identify, TheResidualIsJudgedAgainstTheNoiseModel) {
  Rig r = rig_with_sensor_errors();  // sensor poses off and not fitted: model error the fit leaves
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(77);
  const ballchain::Setup tare = tared(r.nominal, rig, rng);
  const std::vector<LabelledFrame> frames = grid_frames(rig, rng, 3);
  const IdentifyResult good = identify_model(tare, frames);
  std::cout << "good fit: " << good.residual_noise_ratio << "x the noise\n";
  EXPECT_LT(good.residual_noise_ratio, 2.0);
  EXPECT_GT(good.residual_noise_ratio, 0.8);
  ASSERT_EQ(good.worst_frames.size(), 3u);
  EXPECT_GE(good.worst_frames[0].noise_ratio, good.worst_frames[2].noise_ratio);

  // Random fields at the labels.
  std::vector<LabelledFrame> random = frames;
  std::uniform_real_distribution<double> field(-400e-6, 400e-6);
  for (LabelledFrame& f : random) {
    for (int i = 0; i < f.field_T.size(); ++i) f.field_T[i] = field(rng);
  }
  const IdentifyResult garbage = identify_model(tare, random);
  std::cout << "random fields: " << garbage.residual_noise_ratio << "x the noise, moment scale "
            << garbage.parameters[0].value << "\n";
  EXPECT_GT(garbage.residual_noise_ratio, kCalibrationResidualLimit);

  // The labels shuffled between frames.
  std::vector<LabelledFrame> shuffled = frames;
  std::vector<Eigen::Vector2d> labels;
  for (const LabelledFrame& f : frames) labels.push_back(f.gamma);
  std::shuffle(labels.begin(), labels.end(), rng);
  for (std::size_t k = 0; k < shuffled.size(); ++k) shuffled[k].gamma = labels[k];
  const IdentifyResult wrong = identify_model(tare, shuffled);
  std::cout << "shuffled labels: " << wrong.residual_noise_ratio << "x the noise, RMS " << wrong.rms_after_T * 1e6
            << " uT\n";
  EXPECT_GT(wrong.residual_noise_ratio, kCalibrationResidualLimit);

  // One frame with a wrong label is the worst frame.
  std::vector<LabelledFrame> one_bad = frames;
  one_bad[40].gamma = gamma_from_phi_psi(2.0, 2.5);
  const IdentifyResult named = identify_model(tare, one_bad);
  ASSERT_FALSE(named.worst_frames.empty());
  EXPECT_EQ(named.worst_frames[0].frame, 40);
}

TEST(Identify, ReadingsAtOrBeyondRangeAreDroppedNotFitted) {
  Rig r;
  const SimulatedRig rig = r.build(RigErrorModel());
  std::mt19937_64 rng(78);
  const ballchain::Setup tare = tared(r.nominal, rig, rng);
  std::vector<LabelledFrame> frames = grid_frames(rig, rng, 4);
  frames.resize(120);
  const IdentifyResult clean = identify_model(tare, frames);
  // 120 good rows plus one cell of 1e308 (a SIGSEGV once), and a 60 mT one.
  frames.push_back(frames[5]);
  frames.back().field_T[4] = 1e308;
  frames.push_back(frames[6]);
  frames.back().field_T[7] = 60e-3;
  const IdentifyResult id = identify_model(tare, frames);
  EXPECT_EQ(id.saturated_readings, 2);
  EXPECT_NEAR(id.parameters[0].value, clean.parameters[0].value, 3 * clean.parameters[0].std);
  EXPECT_LT(id.residual_noise_ratio, 2.0);
  for (const IdentifiedParameter& p : id.parameters) EXPECT_TRUE(std::isfinite(p.value) && std::isfinite(p.std)) << p.name;
}

}  // namespace
}  // namespace ballchain
