// SPDX-License-Identifier: BSD-3-Clause
// Measurement model q(gamma) and its analytic Jacobian: against ceres::Jet
// autodiff (1e-9 relative) and central differences (1e-6), at random gammas,
// at |gamma| < 1e-8, near pi, and with rotated sensors; q against a plain sum
// of dipoles.

#include "ballchain/field_model.hpp"

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "ballchain/setup.hpp"

namespace ballchain {
namespace {

ballchain::Setup paper_config(const char* name) { return load_setup(std::string(BALLCHAIN_CALIB_DIR "/") + name); }

ballchain::Setup with_rotated_sensors(ballchain::Setup setup, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  for (SensorSpec& s : setup.sensors) {
    s.world_R_sensor = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
  }
  return setup;
}

std::vector<Eigen::Vector2d> test_gammas() {
  std::vector<Eigen::Vector2d> gammas;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> angle(-kPi, kPi), radius(0.0, kPi);
  for (int i = 0; i < 40; ++i) {
    const double a = angle(rng);
    gammas.push_back(radius(rng) * Eigen::Vector2d(std::cos(a), std::sin(a)));
  }
  for (double r : {0.0, 1e-12, 3e-9, 9e-9, kPi - 1e-6, kPi}) {
    for (double a : {0.3, 2.0, -2.5}) gammas.push_back(r * Eigen::Vector2d(std::cos(a), std::sin(a)));
  }
  return gammas;
}

double max_relative(const Eigen::MatrixXd& got, const Eigen::MatrixXd& ref) {
  return (got - ref).cwiseAbs().maxCoeff() / ref.cwiseAbs().maxCoeff();
}

class FieldModelTest : public ::testing::TestWithParam<int> {
 protected:
  ballchain::Setup setup() const {
    switch (GetParam()) {
      case 0: return paper_config("paper_config_I.yaml");
      case 1: return paper_config("paper_config_II.yaml");
      default: return with_rotated_sensors(paper_config("paper_config_I.yaml"), 5);
    }
  }
};

TEST_P(FieldModelTest, FieldIsTheSumOfBallDipolesInSensorFrames) {
  const ballchain::Setup s = setup();
  const CcFieldModel model(rig_model(s));
  for (const Eigen::Vector2d& gamma : test_gammas()) {
    const Eigen::VectorXd q = model.field_T(gamma);
    const Eigen::Matrix3Xd balls = model.ball_positions_m(gamma);
    // Moments from finite differences of the ball positions (t_k = dp_k / d).
    Eigen::Vector3d previous = s.world_T_base.translation();
    Eigen::VectorXd expected = Eigen::VectorXd::Zero(q.size());
    for (int k = 0; k < s.chain.num_balls; ++k) {
      const Eigen::Vector3d t = (balls.col(k) - previous) / s.chain.ball_diameter_m;
      previous = balls.col(k);
      for (int j = 0; j < s.num_sensors(); ++j) {
        expected.segment<3>(3 * j) += s.sensors[j].world_R_sensor.transpose() *
            dipole_field_T<double>(s.sensors[j].world_p_sensor_m - balls.col(k), s.chain.moment_Am2[k] * t);
      }
    }
    EXPECT_LT(max_relative(q, expected), 1e-12) << "gamma " << gamma.transpose();
  }
}

TEST_P(FieldModelTest, JacobianMatchesJetAutodiff) {
  const CcFieldModel model(rig_model(setup()));
  using Jet = ceres::Jet<double, 2>;
  for (const Eigen::Vector2d& gamma : test_gammas()) {
    Eigen::MatrixX2d J;
    model.field_T(gamma, &J);
    const Vector2<Jet> gamma_jet(Jet(gamma.x(), 0), Jet(gamma.y(), 1));
    Eigen::Matrix<Jet, Eigen::Dynamic, 1> q_jet(model.num_channels());
    model.evaluate(gamma_jet, q_jet);
    Eigen::MatrixX2d J_jet(model.num_channels(), 2);
    for (int i = 0; i < model.num_channels(); ++i) J_jet.row(i) = q_jet[i].v.transpose();
    ASSERT_TRUE(J_jet.allFinite()) << "gamma " << gamma.transpose();
    EXPECT_LT(max_relative(J, J_jet), 1e-9) << "gamma " << gamma.transpose();
  }
}

TEST_P(FieldModelTest, JacobianMatchesCentralDifferences) {
  const CcFieldModel model(rig_model(setup()));
  const double h = 1e-6;
  for (const Eigen::Vector2d& gamma : test_gammas()) {
    Eigen::MatrixX2d J;
    model.field_T(gamma, &J);
    Eigen::MatrixX2d J_numeric(model.num_channels(), 2);
    for (int c = 0; c < 2; ++c) {
      const Eigen::Vector2d dg = h * Eigen::Vector2d::Unit(c);
      J_numeric.col(c) = (model.field_T(gamma + dg) - model.field_T(gamma - dg)) / (2 * h);
    }
    EXPECT_LT(max_relative(J, J_numeric), 1e-6) << "gamma " << gamma.transpose();
  }
}

TEST_P(FieldModelTest, FixedSizeAndDynamicEvaluationsAgree) {
  const CcFieldModel model(rig_model(setup()));
  const Eigen::Vector2d gamma(0.4, -1.1);
  Eigen::Matrix<double, 12, 1> q_fixed;
  Eigen::Matrix<double, 12, 2> J_fixed;
  model.evaluate(gamma, q_fixed, &J_fixed);
  Eigen::MatrixX2d J;
  const Eigen::VectorXd q = model.field_T(gamma, &J);
  EXPECT_EQ((q - q_fixed).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ((J - J_fixed).cwiseAbs().maxCoeff(), 0.0);
}

TEST_P(FieldModelTest, TipJacobianMatchesCentralDifferences) {
  const CcFieldModel model(rig_model(setup()));
  for (const Eigen::Vector2d& gamma : test_gammas()) {
    Eigen::Matrix<double, 3, 2> J;
    model.tip_m(gamma, &J);
    for (int c = 0; c < 2; ++c) {
      const Eigen::Vector2d dg = 1e-6 * Eigen::Vector2d::Unit(c);
      const Eigen::Vector3d numeric = (model.tip_m(gamma + dg) - model.tip_m(gamma - dg)) / 2e-6;
      EXPECT_LT((J.col(c) - numeric).norm(), 1e-9);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(PaperSetups, FieldModelTest, ::testing::Values(0, 1, 2),
                         [](const ::testing::TestParamInfo<int>& info) {
                           return std::string(info.param == 0 ? "ConfigI" : info.param == 1 ? "ConfigII"
                                                                                            : "RotatedSensors");
                         });

TEST(FieldModel, MagnitudeOfThePaperSetup) {
  // Straight chain of Config I: the field at the sensors is a few hundred uT
  // (the nearest ball is 86.5 mm up, 40.5 mm aside), well inside the
  // MLX90393's range. A sanity check of units, not of the formula.
  const CcFieldModel model(rig_model(paper_config("paper_config_I.yaml")));
  const Eigen::VectorXd q = model.field_T(Eigen::Vector2d::Zero());
  EXPECT_GT(q.cwiseAbs().maxCoeff(), 50e-6);
  EXPECT_LT(q.cwiseAbs().maxCoeff(), 5e-3);
}

}  // namespace
}  // namespace ballchain
