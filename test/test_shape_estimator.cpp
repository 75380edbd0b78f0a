// SPDX-License-Identifier: BSD-3-Clause
// ShapeEstimator: cold start over the whole workspace of both paper setups,
// tracking a 1 kHz trajectory, covariance against Monte Carlo, lost-track
// recovery, Algorithm 1, the |gamma| <= pi bound, every bad-input case.
// References: the forward model (independently tested against magpylib and
// autodiff) and the true shapes that generated the data.

#include "ballchain/shape_estimator.hpp"

#include <gtest/gtest.h>

#include <random>
#include <sstream>

#include "ballchain/setup.hpp"
#include "ballchain/simulated_rig.hpp"

namespace ballchain {
namespace {

// J with each row scaled by 1/sigma of its axis at the firmware's default
// settings (datasheet noise figures: 3.04 uT x, y; 4.63 uT z), relative to x, y.
Eigen::MatrixX2d datasheet_weighted(Eigen::MatrixX2d J) {
  for (Eigen::Index i = 0; i < J.rows(); ++i)
    if (i % 3 == 2) J.row(i) *= 3.04 / 4.63;
  return J;
}

using Estimator = CcShapeEstimator<12>;
using Channels = Estimator::Channels;

ballchain::Setup paper(const char* name) { return load_setup(std::string(BALLCHAIN_CALIB_DIR "/") + name); }

Channels field(const CcFieldModel& model, const Eigen::Vector2d& gamma) {
  Channels q;
  model.evaluate(gamma, q);
  return q;
}

void expect_all_finite(const ShapeEstimate& e) {
  EXPECT_TRUE(e.params.allFinite() && e.tip_m.allFinite() && e.ball_m.allFinite() && e.params_cov.allFinite() &&
              e.tip_cov_m2.allFinite() && std::isfinite(e.cost) && std::isfinite(e.chi) &&
              std::isfinite(phi_from_gamma(e.params)) && std::isfinite(psi_from_gamma(e.params)) && std::isfinite(e.noise_T));
}

class ColdStart : public ::testing::TestWithParam<const char*> {};

TEST_P(ColdStart, RecoversTheTipOverTheWholeWorkspace) {
  const ballchain::Setup setup = paper(GetParam());
  Estimator estimator(rig_model(setup));
  const CcFieldModel& model = estimator.model();
  int total = 0, ambiguous = 0;
  std::vector<std::string> misses;
  for (int psi_deg = 0; psi_deg <= 180; psi_deg += 4) {
    for (int phi_deg = -180; phi_deg < 180; phi_deg += (psi_deg == 0 ? 360 : 4)) {
      const Eigen::Vector2d gamma = gamma_from_phi_psi(phi_deg * kRadPerDeg, psi_deg * kRadPerDeg);
      const ShapeEstimate e = estimator.estimate(field(model, gamma));
      ++total;
      ambiguous += e.ambiguous;
      const double error_m = (e.tip_m - model.tip_m(gamma)).norm();
      if (error_m >= 1e-6 || e.status != EstimateStatus::kConverged) {
        std::ostringstream s;
        s << "phi " << phi_deg << " psi " << psi_deg << ": tip error " << error_m << " m, status "
          << to_string(e.status) << ", cost " << e.cost << ", ambiguous " << e.ambiguous;
        misses.push_back(s.str());
      }
    }
  }
  for (const std::string& m : misses) std::cout << "  miss: " << m << "\n";
  std::cout << GetParam() << ": " << total - static_cast<int>(misses.size()) << " of " << total
            << " shapes recovered to < 1e-6 m (grid of " << estimator.grid_size() << " points); " << ambiguous
            << " flagged ambiguous\n";
  EXPECT_GE(total - static_cast<double>(misses.size()), 0.999 * total);
}

INSTANTIATE_TEST_SUITE_P(PaperSetups, ColdStart, ::testing::Values("paper_config_I.yaml", "paper_config_II.yaml"),
                         [](const auto& info) { return std::string(info.index == 0 ? "ConfigI" : "ConfigII"); });

// psi sweeps 0 -> 180 deg while phi turns twice, 5 s at 1 kHz.
Eigen::Vector2d trajectory(int i, int n) {
  const double t = static_cast<double>(i) / n;
  return gamma_from_phi_psi(4.0 * kPi * t, kPi * t);
}

TEST(Track, FollowsASmoothTrajectoryExactly) {
  Estimator estimator(rig_model(paper("paper_config_I.yaml")));
  const CcFieldModel& model = estimator.model();
  const int n = 5000;
  double worst_m = 0.0;
  int max_iterations = 0;
  for (int i = 0; i <= n; ++i) {
    const Eigen::Vector2d gamma = trajectory(i, n);
    const ShapeEstimate e = estimator.track(field(model, gamma));
    ASSERT_EQ(e.status, EstimateStatus::kConverged) << "frame " << i;
    ASSERT_EQ(e.cold_start, i == 0) << "frame " << i;
    worst_m = std::max(worst_m, (e.tip_m - model.tip_m(gamma)).norm());
    if (i > 0) max_iterations = std::max(max_iterations, e.iterations);
  }
  std::cout << "worst tip error " << worst_m << " m, most LM iterations per frame " << max_iterations << "\n";
  EXPECT_LT(worst_m, 1e-6);
}

TEST(Track, ErrorsAgreeWithTheReportedCovariance) {
  ballchain::Setup setup = paper("paper_config_I.yaml");
  setup.estimator.noise_T = 1e-6;
  Estimator estimator(rig_model(setup));
  const CcFieldModel& model = estimator.model();
  std::mt19937 rng(42);
  std::normal_distribution<double> noise(0.0, 1e-6);
  const int n = 4000;
  double sum_gamma = 0.0, sum_tip = 0.0;
  int tip_samples = 0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d gamma = trajectory(i, n);
    Channels q = field(model, gamma);
    for (int c = 0; c < 12; ++c) q[c] += noise(rng);
    const ShapeEstimate e = estimator.track(q);
    ASSERT_NE(e.status, EstimateStatus::kInvalidInput);
    ASSERT_FALSE(e.lost_track_recovered) << "frame " << i;
    const Eigen::Vector2d dg = e.params - gamma;
    sum_gamma += dg.dot(e.params_cov.ldlt().solve(dg)) / 2.0;
    // The tip covariance is rank 2 (a 2-parameter shape): project onto its range.
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(e.tip_cov_m2);
    const Eigen::Vector3d dt = e.tip_m - model.tip_m(gamma);
    double m2 = 0.0;
    for (int k = 1; k < 3; ++k) m2 += std::pow(eig.eigenvectors().col(k).dot(dt), 2) / eig.eigenvalues()[k];
    if (eig.eigenvalues()[1] > 1e-6 * eig.eigenvalues()[2]) {
      sum_tip += m2 / 2.0;
      ++tip_samples;
    }
  }
  const double gamma_ms = sum_gamma / n, tip_ms = sum_tip / tip_samples;
  std::cout << "normalised mean square error: gamma " << gamma_ms << ", tip " << tip_ms << " (" << tip_samples
            << " samples)\n";
  EXPECT_NEAR(gamma_ms, 1.0, 0.2);
  EXPECT_NEAR(tip_ms, 1.0, 0.2);
}

TEST(Track, RecoversFromAJumpWithinOneFrame) {
  Estimator estimator(rig_model(paper("paper_config_I.yaml")));
  const CcFieldModel& model = estimator.model();
  const Eigen::Vector2d before = gamma_from_phi_psi(0.3, 0.6);
  const Eigen::Vector2d after = gamma_from_phi_psi(0.3 + kPi, 2.6);  // the other side, bent far
  for (int i = 0; i < 20; ++i) ASSERT_EQ(estimator.track(field(model, before)).status, EstimateStatus::kConverged);
  const ShapeEstimate jump = estimator.track(field(model, after));
  EXPECT_TRUE(jump.lost_track_recovered);
  EXPECT_EQ(jump.status, EstimateStatus::kConverged);
  EXPECT_TRUE(jump.usable());
  EXPECT_TRUE(jump.cold_start);
  EXPECT_LT((jump.tip_m - model.tip_m(after)).norm(), 1e-6);
  const ShapeEstimate next = estimator.track(field(model, after));
  EXPECT_EQ(next.status, EstimateStatus::kConverged);
  EXPECT_FALSE(next.cold_start);
  EXPECT_LT((next.tip_m - model.tip_m(after)).norm(), 1e-6);
}

TEST(Estimate, RespectsTheBendLimit) {
  Estimator estimator(rig_model(paper("paper_config_I.yaml")));
  const CcFieldModel& model = estimator.model();
  // Exactly at psi = 180 deg: recovered on the boundary.
  const Eigen::Vector2d at_limit = gamma_from_phi_psi(1.0, kPi);
  const ShapeEstimate e = estimator.estimate(field(model, at_limit));
  EXPECT_LE(e.params.norm(), kPi);
  EXPECT_LT((e.tip_m - model.tip_m(at_limit)).norm(), 1e-6);
  // Data from a shape the model allows but the robot cannot (psi = 200 deg):
  // the estimate stays on the boundary.
  for (double phi : {0.0, 2.0, -2.5}) {
    const ShapeEstimate beyond = estimator.estimate(field(model, gamma_from_phi_psi(phi, 200.0 * kRadPerDeg)));
    EXPECT_LE(beyond.params.norm(), kPi * (1 + 1e-15));
    EXPECT_LE(estimator.track(field(model, gamma_from_phi_psi(phi, 3.4))).params.norm(), kPi * (1 + 1e-15));
  }
}

TEST(Estimate, ReportsCostIterationsChiAndBalls) {
  Estimator estimator(rig_model(paper("paper_config_I.yaml")));
  const CcFieldModel& model = estimator.model();
  const Eigen::Vector2d gamma = gamma_from_phi_psi(0.7, 1.1);
  const ShapeEstimate e = estimator.estimate(field(model, gamma));
  EXPECT_EQ(e.status, EstimateStatus::kConverged);
  EXPECT_NEAR(phi_from_gamma(e.params), 0.7, 1e-8);
  EXPECT_NEAR(psi_from_gamma(e.params), 1.1, 1e-8);
  EXPECT_LT(e.cost, 1e-12);
  EXPECT_GT(e.iterations, 0);
  EXPECT_EQ(e.channels_used, 12);
  ASSERT_EQ(e.ball_m.cols(), 10);
  EXPECT_LT((e.ball_m - model.ball_positions_m(gamma)).norm(), 1e-6);
  EXPECT_EQ(e.ball_m.col(9), e.tip_m);
  // chi of the weighted Jacobian K J: the base gain weighs each channel by
  // 1/sigma of the datasheet noise at the default settings (3.04 uT x, y;
  // 4.63 uT z).
  Eigen::MatrixX2d J;
  model.field_T(e.params, &J);
  Eigen::JacobiSVD<Eigen::MatrixX2d> svd(datasheet_weighted(J));
  EXPECT_NEAR(e.chi, svd.singularValues()[1] / svd.singularValues()[0], 1e-9);
  EXPECT_FALSE(e.ambiguous);
}

// A genuine ambiguity: with only the y and z axes of the sensors in the plane
// x_W = 0, a shape and its mirror image through that plane (phi -> 180 - phi
// in Config I, whose x_B = x_W) give identical measurements.
TEST(Estimate, FlagsAGenuineAmbiguity) {
  Estimator estimator(rig_model(paper("paper_config_I.yaml")));
  const CcFieldModel& model = estimator.model();
  const Eigen::Vector2d gamma = gamma_from_phi_psi(0.3, 1.2);
  const Eigen::Vector2d mirror = gamma_from_phi_psi(kPi - 0.3, 1.2);
  Channels q = field(model, gamma);
  const Channels q_mirror = field(model, mirror);
  for (int c : {4, 5, 10, 11}) EXPECT_NEAR(q[c], q_mirror[c], 1e-12 * q.norm()) << "channel " << c;
  EXPECT_GT(std::abs(q[3] - q_mirror[3]), 1e-6) << "the x channels tell them apart";
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int c : {0, 1, 2, 3, 6, 7, 8, 9}) q[c] = nan;  // keep s1 (y, z) and s3 (y, z)
  const ShapeEstimate e = estimator.estimate(q);
  EXPECT_TRUE(e.ambiguous);
  const Eigen::Vector3d tip_a = model.tip_m(gamma), tip_b = model.tip_m(mirror);
  const Eigen::Vector3d runner_up_tip = model.tip_m(e.runner_up_params);
  const bool found_both = ((e.tip_m - tip_a).norm() < 1e-6 && (runner_up_tip - tip_b).norm() < 1e-6) ||
                          ((e.tip_m - tip_b).norm() < 1e-6 && (runner_up_tip - tip_a).norm() < 1e-6);
  EXPECT_TRUE(found_both) << "estimate " << e.tip_m.transpose() << ", runner-up " << runner_up_tip.transpose();
  // With every channel the mirror is distinguishable again.
  EXPECT_FALSE(estimator.estimate(field(model, gamma)).ambiguous);
}

TEST(BadInput, NonFiniteChannelsAreDroppedAndReported) {
  Estimator estimator(rig_model(paper("paper_config_I.yaml")));
  const CcFieldModel& model = estimator.model();
  const Eigen::Vector2d gamma = gamma_from_phi_psi(-1.0, 1.5);
  Channels q = field(model, gamma);
  q[4] = std::numeric_limits<double>::quiet_NaN();
  q[7] = std::numeric_limits<double>::infinity();
  for (bool tracking : {false, true}) {
    const ShapeEstimate e = tracking ? estimator.track(q) : estimator.estimate(q);
    EXPECT_EQ(e.status, EstimateStatus::kConverged);
    EXPECT_EQ(e.channels_used, 10);
    EXPECT_EQ(e.dropped_not_finite, (1u << 4) | (1u << 7));
    EXPECT_LT((e.tip_m - model.tip_m(gamma)).norm(), 1e-6);
    expect_all_finite(e);
  }
}

TEST(BadInput, SaturatedChannelsAreDropped) {
  ballchain::Setup setup = paper("paper_config_I.yaml");
  setup.sensors[1].range_T = 50e-6;  // sensor 1 saturates on the strong axes
  Estimator estimator(rig_model(setup));
  const CcFieldModel& model = estimator.model();
  const Eigen::Vector2d gamma = gamma_from_phi_psi(kPi / 2, 0.8);
  const Channels q = field(model, gamma);
  const ShapeEstimate e = estimator.estimate(q);
  std::uint64_t expected = 0;
  for (int c = 3; c < 6; ++c) expected |= std::abs(q[c]) >= 50e-6 ? (1u << c) : 0u;
  ASSERT_NE(expected, 0u);
  EXPECT_EQ(e.dropped_saturated, expected);
  EXPECT_LT((e.tip_m - model.tip_m(gamma)).norm(), 1e-6);
}

TEST(BadInput, TooFewChannelsIsInvalidInputAndKeepsTheTrack) {
  Estimator estimator(rig_model(paper("paper_config_I.yaml")));
  const CcFieldModel& model = estimator.model();
  const Eigen::Vector2d gamma = gamma_from_phi_psi(0.4, 0.9);
  ASSERT_EQ(estimator.track(field(model, gamma)).status, EstimateStatus::kConverged);
  Channels q = Channels::Constant(std::numeric_limits<double>::quiet_NaN());
  q[0] = 1e-5;
  q[1] = 1e-5;
  for (bool tracking : {false, true}) {
    const ShapeEstimate e = tracking ? estimator.track(q) : estimator.estimate(q);
    EXPECT_EQ(e.status, EstimateStatus::kInvalidInput);
    EXPECT_EQ(e.channels_used, 2);
    EXPECT_LT((e.params - gamma).norm(), 1e-8);  // the previous estimate
    expect_all_finite(e);
  }
  EXPECT_EQ(estimator.track(field(model, gamma)).status, EstimateStatus::kConverged);
}

TEST(BadInput, OffsetsFromTheSetupAreSubtracted) {
  ballchain::Setup setup = paper("paper_config_I.yaml");
  setup.sensors[2].offset_T = Eigen::Vector3d(20e-6, -35e-6, 48e-6);  // Earth field
  Estimator estimator(rig_model(setup));
  const Eigen::Vector2d gamma = gamma_from_phi_psi(2.0, 1.3);
  Channels q = field(estimator.model(), gamma);
  q.segment<3>(6) += setup.sensors[2].offset_T;
  EXPECT_LT((estimator.estimate(q).tip_m - estimator.model().tip_m(gamma)).norm(), 1e-6);
}

// Algorithm 1: after the base solve, the nearest region's gains are used.
// A region whose gains zero a corrupted channel recovers the exact shape; the
// base solve alone cannot.
TEST(Algorithm1, RegionGainsReweightTheSolve) {
  ballchain::Setup setup = paper("paper_config_I.yaml");
  const Eigen::Vector2d gamma = gamma_from_phi_psi(0.5, 1.0);
  RegionGain region;
  region.gamma = gamma_from_phi_psi(0.5, 0.9);
  region.gain = Eigen::VectorXd::Constant(12, 1e6);
  region.gain[5] = 0.0;
  RegionGain far_away{gamma_from_phi_psi(-2.5, 3.0), Eigen::VectorXd::Constant(12, 1e6)};
  setup.region_gains = {far_away, region};
  const CcFieldModel model(rig_model(setup));
  Channels q = field(model, gamma);
  q[5] += 30e-6;  // one channel off by 30 uT
  for (int passes : {0, 2}) {
    setup.estimator.reweighting_passes = passes;
    Estimator estimator(rig_model(setup));
    const ShapeEstimate e = estimator.estimate(q);
    const double error_m = (e.tip_m - model.tip_m(gamma)).norm();
    if (passes == 0) {
      EXPECT_GT(error_m, 1e-4) << "the corrupted channel should bias the base solve";
    } else {
      EXPECT_LT(error_m, 1e-6);
    }
  }
}

// Region gains that differ by orders of magnitude between regions (as
// calibrated gains K_k = 1/e_M do): candidates refined under different gains
// must still be ranked on one metric, so the cold start stays exact.
ballchain::Setup with_uneven_region_gains(ballchain::Setup setup) {
  for (int j = 0; j < 4; ++j) {
    for (int k = (j == 0 ? 0 : 1); k <= 6; ++k) {
      RegionGain g;
      g.gamma = gamma_from_phi_psi(j * kPi / 2, k * kPi / 6);
      g.gain = Eigen::VectorXd::LinSpaced(12, 0.2, 3.0) * std::pow(10.0, 4 + (j + k) % 4);
      setup.region_gains.push_back(g);
    }
  }
  return setup;
}

TEST(Algorithm1, ColdStartRanksMinimaUnderOneMetric) {
  Estimator estimator(rig_model(with_uneven_region_gains(paper("paper_config_I.yaml"))));
  Estimator uniform(rig_model(paper("paper_config_I.yaml")));
  const CcFieldModel& model = estimator.model();
  std::mt19937 rng(9);
  std::normal_distribution<double> noise(0.0, 1e-6);
  double worst_m = 0.0;
  for (int psi_deg = 10; psi_deg <= 170; psi_deg += 20) {
    for (int phi_deg = -170; phi_deg < 180; phi_deg += 20) {
      const Eigen::Vector2d gamma = gamma_from_phi_psi(phi_deg * kRadPerDeg, psi_deg * kRadPerDeg);
      const Channels exact = field(model, gamma);
      const ShapeEstimate e = estimator.estimate(exact);
      EXPECT_EQ(e.status, EstimateStatus::kConverged) << "phi " << phi_deg << " psi " << psi_deg;
      EXPECT_TRUE(e.cold_start) << "phi " << phi_deg << " psi " << psi_deg;
      EXPECT_LT((e.tip_m - model.tip_m(gamma)).norm(), 1e-6) << "phi " << phi_deg << " psi " << psi_deg;
      EXPECT_FALSE(e.ambiguous) << "phi " << phi_deg << " psi " << psi_deg;
      // With 1 uT noise the reweighted estimate stays in the true basin:
      // within a few noise-widths of the uniform-gain estimate's error.
      Channels q = exact;
      for (int c = 0; c < 12; ++c) q[c] += noise(rng);
      const ShapeEstimate noisy = estimator.estimate(q);
      const ShapeEstimate plain = uniform.estimate(q);
      const double error_m = (noisy.tip_m - model.tip_m(gamma)).norm();
      const double uniform_error_m = (plain.tip_m - model.tip_m(gamma)).norm();
      EXPECT_EQ(noisy.status, EstimateStatus::kConverged) << "phi " << phi_deg << " psi " << psi_deg;
      EXPECT_LT(error_m, 4.0 * uniform_error_m + 1e-3) << "phi " << phi_deg << " psi " << psi_deg;
      // The region gains were applied (Algorithm 1 ran): on noisy data a
      // different weighting moves the minimum off the uniform-gain one.
      EXPECT_GT((noisy.params - plain.params).norm(), 1e-9)
          << "phi " << phi_deg << " psi " << psi_deg << ": the uneven region gains changed nothing";
      worst_m = std::max(worst_m, error_m);
    }
  }
  std::cout << "worst tip error with 1 uT noise and uneven region gains: " << worst_m << " m\n";
}

TEST(Algorithm1, ReportsTheGainOfTheFinalSolve) {
  ballchain::Setup setup = with_uneven_region_gains(paper("paper_config_I.yaml"));
  setup.region_gains[3].gain[7] = 0.0;  // this region drops channel 7
  const Eigen::Vector2d gamma = setup.region_gains[3].gamma + Eigen::Vector2d(0.01, -0.02);
  const CcFieldModel model(rig_model(setup));
  Eigen::MatrixX2d J;
  const Channels q = field(model, gamma);
  model.field_T(gamma, &J);
  // N = 0: the solve used the base gain (1/sigma of the datasheet noise);
  // chi is that of the weighted Jacobian.
  setup.estimator.reweighting_passes = 0;
  const ShapeEstimate base = Estimator(rig_model(setup)).estimate(q);
  Eigen::JacobiSVD<Eigen::MatrixX2d> svd(datasheet_weighted(J));
  EXPECT_NEAR(base.chi, svd.singularValues()[1] / svd.singularValues()[0], 1e-6);
  EXPECT_EQ(base.channels_used, 12);
  // N = 2: the final solve used region 3's gains, which drop channel 7.
  setup.estimator.reweighting_passes = 2;
  const ShapeEstimate reweighted = Estimator(rig_model(setup)).estimate(q);
  EXPECT_EQ(reweighted.channels_used, 11);
  const Eigen::VectorXd k = setup.region_gains[3].gain;
  const Eigen::MatrixX2d KJ = k.asDiagonal() * J;
  Eigen::JacobiSVD<Eigen::MatrixX2d> svd_k(KJ);
  EXPECT_NEAR(reweighted.chi, svd_k.singularValues()[1] / svd_k.singularValues()[0], 1e-6);
  EXPECT_LT((reweighted.tip_m - model.tip_m(gamma)).norm(), 1e-6);
}

TEST(Dynamic, DynamicSizeMatchesFixedSize) {
  const ballchain::Setup setup = paper("paper_config_II.yaml");
  Estimator fixed(rig_model(setup));
  CcShapeEstimator<> dynamic(rig_model(setup));
  const Eigen::Vector2d gamma = gamma_from_phi_psi(-0.8, 2.2);
  const Channels q = field(fixed.model(), gamma);
  const ShapeEstimate a = fixed.estimate(q);
  const ShapeEstimate b = dynamic.estimate(Eigen::VectorXd(q));
  EXPECT_LT((a.params - b.params).norm(), 1e-12);
  EXPECT_EQ(a.status, b.status);
  EXPECT_THROW(CcShapeEstimator<9>{rig_model(setup)}, std::invalid_argument);
}

// ---------------------------------------------------------------------------
// Honest under bad input (issue 15): wrong sizes, bad rigs, and statuses that
// say when the data do not fit the noise model.

TEST(Honest, AWrongSizeVectorIsAnError) {
  CcShapeEstimator<> estimator(rig_model(paper("paper_config_I.yaml")));
  const Eigen::VectorXd short_q = Eigen::VectorXd::Constant(9, 1e-5), empty(0);
  EXPECT_THROW((void)estimator.track(short_q), std::invalid_argument);
  EXPECT_THROW((void)estimator.estimate(short_q), std::invalid_argument);
  EXPECT_THROW((void)estimator.track(empty), std::invalid_argument);
  EXPECT_THROW((void)estimator.estimate(empty), std::invalid_argument);
}

TEST(Honest, AnUnvalidatedRigIsRefused) {
  const RigModel good = rig_model(paper("paper_config_I.yaml"));
  auto refused = [&](auto change) {
    RigModel rig = good;
    change(rig);
    EXPECT_THROW(CcFieldModel{rig}, std::invalid_argument);
    EXPECT_THROW(CcShapeEstimator<>{rig}, std::invalid_argument);
  };
  refused([](RigModel& r) {  // 200 balls: beyond the stack buffers
    r.chain.num_balls = 200;
    r.chain.moment_Am2.assign(200, r.chain.moment_Am2[0]);
  });
  refused([](RigModel& r) {
    r.chain.num_balls = 0;
    r.chain.moment_Am2.clear();
  });
  refused([](RigModel& r) { r.chain.num_balls = -3; });
  refused([](RigModel& r) { r.chain.moment_Am2.pop_back(); });
  refused([](RigModel& r) { r.chain.ball_diameter_m = std::nan(""); });
  refused([](RigModel& r) { r.chain.ball_diameter_m = -0.01; });
  refused([](RigModel& r) { r.chain.moment_Am2[2] = std::numeric_limits<double>::infinity(); });
  refused([](RigModel& r) { r.chain.moment_Am2[2] = 0.0; });
  refused([](RigModel& r) { r.world_T_base.translation().x() = std::nan(""); });
  refused([](RigModel& r) { r.sensors[1].world_p_sensor_m.y() = std::nan(""); });
  RigModel rig = good;
  rig.sensors[0].range_T = std::nan("");
  EXPECT_THROW(CcShapeEstimator<>{rig}, std::invalid_argument);
  rig = good;
  rig.sensors[0].sigma_T.x() = 0.0;
  EXPECT_THROW(CcShapeEstimator<>{rig}, std::invalid_argument);
  rig = good;
  rig.sensors.clear();
  EXPECT_THROW(CcShapeEstimator<>{rig}, std::invalid_argument);
}

TEST(Honest, NoChainIsNoSignal) {
  ballchain::Setup setup = paper("paper_config_I.yaml");
  setup.sensors[2].offset_T = Eigen::Vector3d(20e-6, -30e-6, 40e-6);
  Estimator estimator(rig_model(setup));
  const Eigen::Vector2d gamma = gamma_from_phi_psi(0.7, 1.3);
  Channels q = field(estimator.model(), gamma);
  q.segment<3>(6) += setup.sensors[2].offset_T;
  ASSERT_TRUE(estimator.track(q).usable());
  // The chain taken away: the readings are the background alone (+ noise).
  Channels absent = Channels::Zero();
  absent.segment<3>(6) = setup.sensors[2].offset_T;
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 3e-6);
  for (int k = 0; k < 20; ++k) {
    Channels a = absent;
    for (int c = 0; c < 12; ++c) a[c] += noise(rng);
    const ShapeEstimate e = k % 2 ? estimator.track(a) : estimator.estimate(a);
    EXPECT_EQ(e.status, EstimateStatus::kNoSignal) << to_string(e.status);
    EXPECT_FALSE(e.usable());
    EXPECT_FALSE(e.covariance_known);
  }
  // The track was kept: the chain's return continues it.
  const ShapeEstimate back = estimator.track(q);
  EXPECT_TRUE(back.usable());
  EXPECT_FALSE(back.cold_start);
  EXPECT_LT((back.tip_m - estimator.model().tip_m(gamma)).norm(), 1e-6);
}

TEST(Honest, FieldsNoShapeMakesAreAModelMismatch) {
  for (const char* name : {"paper_config_I.yaml", "paper_config_II.yaml"}) {
    Estimator estimator(rig_model(paper(name)));
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> angle(-kPi, kPi), bend(0.3, 2.8), random_field(-300e-6, 300e-6);
    const int n = 30;
    int random_flagged = 0, flipped_flagged = 0;
    auto mismatch = [&](const Channels& bad) {
      const ShapeEstimate e = estimator.estimate(bad);
      const ShapeEstimate t = estimator.track(bad);
      return e.status == EstimateStatus::kModelMismatch && t.status == EstimateStatus::kModelMismatch &&
             e.residual_chi2 > e.residual_chi2_bound && !e.usable() && !t.usable();
    };
    for (int k = 0; k < n; ++k) {
      const Channels q = field(estimator.model(), gamma_from_phi_psi(angle(rng), bend(rng)));
      Channels r;
      for (int c = 0; c < 12; ++c) r[c] = random_field(rng);
      random_flagged += mismatch(r);
      flipped_flagged += mismatch(-q);
    }
    std::cout << name << ": model_mismatch on " << random_flagged << " of " << n << " random fields, "
              << flipped_flagged << " of " << n << " sign-flipped\n";
    EXPECT_EQ(random_flagged, n) << name;
    // A flipped field can be another shape's (a chain bent back on itself
    // points its moments the other way): most, not all.
    EXPECT_GE(flipped_flagged, n * 8 / 10) << name;
    // x1000: every channel beyond range_T, dropped; not a shape either.
    const Channels q = field(estimator.model(), gamma_from_phi_psi(0.4, 1.0));
    EXPECT_FALSE(estimator.estimate(1000.0 * q).usable());
  }
}

TEST(Honest, NothingObservableIsInfinitelyUncertain) {
  RigModel rig = rig_model(paper("paper_config_I.yaml"));
  rig.world_T_base.translation() = Eigen::Vector3d(1e300, 0.0, 0.0);
  Estimator estimator(rig);
  const ShapeEstimate e = estimator.estimate(Channels::Zero());
  EXPECT_FALSE(e.usable()) << to_string(e.status);
  EXPECT_FALSE(e.covariance_known);
  EXPECT_EQ(e.status, EstimateStatus::kUnobservable) << to_string(e.status);
  EXPECT_EQ(e.tip_cov_m2(0, 0), std::numeric_limits<double>::infinity());
  EXPECT_EQ(e.chi, 0.0);
}

TEST(Honest, OverflowingCovarianceIsUnknownNotANumber) {
  ballchain::Setup setup = paper("paper_config_I.yaml");
  setup.estimator.noise_T = 1e300;
  Estimator huge_noise(rig_model(setup));
  const Channels q = field(huge_noise.model(), gamma_from_phi_psi(0.4, 1.0));
  const ShapeEstimate e = huge_noise.estimate(q);
  EXPECT_FALSE(e.covariance_known);
  EXPECT_FALSE(e.usable());
  EXPECT_FALSE(e.tip_cov_m2.hasNaN());
  // A moment of 1e300 (chi was null on every frame): K J overflowed A, and
  // the cost overflows too: chi stays a number, the estimate is not usable.
  RigModel rig = rig_model(paper("paper_config_I.yaml"));
  for (double& mu : rig.chain.moment_Am2) mu = 1e300;
  CcShapeEstimator<> strong(rig);
  const ShapeEstimate s = strong.estimate(Eigen::VectorXd(q));
  EXPECT_TRUE(std::isfinite(s.chi)) << s.chi;
  EXPECT_FALSE(s.usable()) << to_string(s.status);
  EXPECT_FALSE(s.tip_cov_m2.hasNaN());
}

// The false-alarm rate of the residual test on frames that fit the model:
// simulated at the datasheet noise and quantisation (a perfect geometry),
// shapes uniform over the disk, tracked and cold-started. Stated in
// docs/estimator.md.
TEST(Honest, FalseAlarmRateAtTheDatasheetNoiseIsBelowOnePercent) {
  for (const char* name : {"paper_config_I.yaml", "paper_config_II.yaml"}) {
    const ballchain::Setup setup = paper(name);
    const SimulatedRig rig(setup, RigErrorModel().only("sensor_noise"));
    ballchain::Setup tared = setup;
    for (std::size_t j = 0; j < tared.sensors.size(); ++j) tared.sensors[j].offset_T = rig.background_T().segment<3>(3 * j);
    Estimator estimator(rig_model(tared));
    std::mt19937_64 rng(2024);
    std::uniform_real_distribution<double> angle(-kPi, kPi), u(0.0, 1.0);
    const int n = 5000;
    int alarms = 0, unusable = 0;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector2d gamma = gamma_from_phi_psi(angle(rng), kPi * std::sqrt(u(rng)) * 0.999);
      const Channels q = rig.frame(gamma, rng);
      const ShapeEstimate e = k % 2 ? estimator.track(q) : estimator.estimate(q);
      alarms += e.status == EstimateStatus::kModelMismatch;
      unusable += !e.usable();
    }
    const double rate = static_cast<double>(alarms) / n;
    std::cout << name << ": model_mismatch on " << alarms << " of " << n << " frames (" << 100.0 * rate
              << " %), not usable " << unusable << "\n";
    EXPECT_LE(rate, 0.01) << name;
    EXPECT_LE(unusable, n / 100) << name;
  }
}

}  // namespace
}  // namespace ballchain
