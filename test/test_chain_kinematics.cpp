// SPDX-License-Identifier: BSD-3-Clause
// Chain kinematics against geometry: the straight chain, the discrete half
// circle at psi = 180 deg, unit tangents, continuity through gamma = 0.

#include "ballchain/chain_kinematics.hpp"

#include <gtest/gtest.h>

#include <random>

#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {
namespace {

ballchain::Setup paper_config(const char* name) { return load_setup(std::string(BALLCHAIN_CALIB_DIR "/") + name); }

TEST(ChainKinematics, StraightChainTipIsLengthAlongBaseAxis) {
  for (const char* file : {"paper_config_I.yaml", "paper_config_II.yaml"}) {
    const ballchain::Setup setup = paper_config(file);
    const CcFieldModel model(rig_model(setup));
    const Eigen::Vector3d z_B = setup.world_T_base.linear().col(2);
    const Eigen::Vector3d expected = setup.world_T_base.translation() + 10 * 0.00635 * z_B;
    EXPECT_LT((model.tip_m(Eigen::Vector2d::Zero()) - expected).norm(), 1e-15) << file;
    const Eigen::Matrix3Xd balls = model.ball_positions_m(Eigen::Vector2d::Zero());
    for (int k = 0; k < 10; ++k) {
      EXPECT_LT((balls.col(k) - (setup.world_T_base.translation() + (k + 1) * 0.00635 * z_B)).norm(), 1e-15);
    }
  }
}

// Equal segments d turning by psi/n each form a polygon inscribed in a circle
// of radius d / (2 sin(psi / 2n)); at psi = pi the base and the tip are
// opposite ends of a diameter.
TEST(ChainKinematics, HalfCircleAtPsi180MatchesChordGeometry) {
  const ballchain::Setup setup = paper_config("paper_config_I.yaml");
  const CcFieldModel model(rig_model(setup));
  const int n = 10;
  const double d = 0.00635;
  const double radius = d / (2.0 * std::sin(kPi / (2.0 * n)));
  for (double phi_deg : {0.0, 90.0, -135.0}) {
    const double phi = phi_deg * kRadPerDeg;
    const Eigen::Vector2d gamma = gamma_from_phi_psi(phi, kPi);
    const Eigen::Matrix3Xd balls = model.ball_positions_m(gamma);
    const Eigen::Vector3d p0 = setup.world_T_base.translation();
    const Eigen::Vector3d tip = balls.col(n - 1);
    EXPECT_NEAR((tip - p0).norm(), 2.0 * radius, 1e-14);
    const Eigen::Vector3d centre = 0.5 * (p0 + tip);
    Eigen::Vector3d previous = p0;
    for (int k = 0; k < n; ++k) {
      EXPECT_NEAR((balls.col(k) - centre).norm(), radius, 1e-14) << "ball " << k + 1;
      EXPECT_NEAR((balls.col(k) - previous).norm(), d, 1e-15);
      previous = balls.col(k);
    }
    // The chord's direction is the mean segment direction, (n+1)/(2n) pi from
    // the base axis toward the bending direction (cos phi, sin phi) in B.
    const double chord_angle = kPi * (n + 1) / (2.0 * n);
    const Eigen::Vector3d chord_B(std::sin(chord_angle) * std::cos(phi), std::sin(chord_angle) * std::sin(phi),
                                  std::cos(chord_angle));
    EXPECT_LT((tip - (p0 + 2.0 * radius * (setup.world_T_base.linear() * chord_B))).norm(), 1e-14);
  }
  // And the continuous limit: the radius tends to L / pi.
  EXPECT_NEAR(radius, 10 * d / kPi, 0.005 * radius);  // (pi/2n) / sin(pi/2n) = 1.004
}

TEST(ChainKinematics, TangentsAreUnitEverywhere) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-kPi, kPi);
  for (int trial = 0; trial < 1000; ++trial) {
    Eigen::Vector2d gamma(u(rng), u(rng));
    if (trial % 3 == 0) gamma *= 1e-3;
    if (gamma.norm() > kPi) gamma *= kPi / gamma.norm();
    for (double a : {0.1, 0.5, 1.0}) EXPECT_NEAR(tangent_in_base(gamma, a).norm(), 1.0, 1e-15);
  }
}

TEST(ChainKinematics, BendDirectionFollowsPhi) {
  // phi = 0 bends toward +x_B, phi = 90 deg toward +y_B.
  const Eigen::Vector3d u0 = tangent_in_base(gamma_from_phi_psi(0.0, 0.5), 1.0);
  const Eigen::Vector3d u90 = tangent_in_base(gamma_from_phi_psi(kPi / 2, 0.5), 1.0);
  EXPECT_NEAR(u0.x(), std::sin(0.5), 1e-15);
  EXPECT_NEAR(u0.y(), 0.0, 1e-15);
  EXPECT_NEAR(u90.y(), std::sin(0.5), 1e-15);
  EXPECT_NEAR(u90.x(), 0.0, 1e-15);
  EXPECT_NEAR(phi_from_gamma(gamma_from_phi_psi(2.0, 1.0)), 2.0, 1e-15);
  EXPECT_NEAR(psi_from_gamma(gamma_from_phi_psi(2.0, 1.0)), 1.0, 1e-15);
}

TEST(ChainKinematics, ContinuousThroughZeroFromEveryDirection) {
  for (int i = 0; i < 36; ++i) {
    const double dir = i * kPi / 18.0;
    for (double eps : {1e-12, 1e-9, 1e-6}) {
      const Eigen::Vector2d gamma = eps * Eigen::Vector2d(std::cos(dir), std::sin(dir));
      Eigen::Matrix<double, 3, 2> J;
      const Eigen::Vector3d u = tangent_in_base(gamma, 1.0, &J);
      // First order: u = e3 + (gamma_y, -gamma_x, 0).
      EXPECT_LT((u - Eigen::Vector3d(gamma.y(), -gamma.x(), 1.0)).norm(), eps * eps);
      Eigen::Matrix<double, 3, 2> J0;
      J0 << 0, 1, -1, 0, 0, 0;
      EXPECT_LT((J - J0).cwiseAbs().maxCoeff(), 2 * eps);
    }
  }
}

TEST(ChainKinematics, SeriesAndClosedFormAgreeAtTheSwitch) {
  for (double side : {-1.0, 1.0}) {
    const double theta = kBendSeriesThreshold * (1.0 + side * 1e-12);
    const BendTerms<double> b = bend_terms(theta * theta);
    EXPECT_NEAR(b.cos_theta, std::cos(theta), 1e-15);
    EXPECT_NEAR(b.sinc_theta, std::sin(theta) / theta, 1e-15);
    // sinc'(t)/t by a high-order reference: -1/3 + t^2/30 - t^4/840 + ...
    const double t2 = theta * theta;
    const double reference = -1.0 / 3 + t2 / 30 - t2 * t2 / 840 + t2 * t2 * t2 / 45360;
    EXPECT_NEAR(b.dsinc_over_theta, reference, 1e-13);
  }
}

}  // namespace
}  // namespace ballchain
