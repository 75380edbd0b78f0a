// SPDX-License-Identifier: BSD-3-Clause
// OptionalJacobian: the model's Jacobian output parameter is optional and
// size-checked, whatever the target's storage.

#include "ballchain/optional_jacobian.hpp"

#include <gtest/gtest.h>

#include <stdexcept>

#include "ballchain/calib_files.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {
namespace {

CcFieldModel config_i() { return CcFieldModel(rig_model(load_setup(calib_file("paper_config_I.yaml")))); }

TEST(OptionalJacobian, NoneMeansNotWanted) {
  using J32 = OptionalJacobian<3, 2>;
  EXPECT_FALSE(static_cast<bool>(J32()));
  EXPECT_FALSE(static_cast<bool>(J32(nullptr)));
  Eigen::Matrix<double, 3, 2>* none = nullptr;
  EXPECT_FALSE(static_cast<bool>(J32(none)));
  Eigen::Matrix<double, 3, 2> J;
  EXPECT_TRUE(static_cast<bool>(J32(J)));
  EXPECT_TRUE(static_cast<bool>(J32(&J)));
}

TEST(OptionalJacobian, EveryStorageGetsTheSameJacobian) {
  const CcFieldModel model = config_i();
  const Eigen::Vector2d gamma(0.4, -0.7);
  Eigen::MatrixX2d J_dynamic;  // resized
  const Eigen::VectorXd q = model.field_T(gamma, J_dynamic);
  ASSERT_EQ(J_dynamic.rows(), 12);
  Eigen::Matrix<double, 12, 2> J_col;
  Eigen::Matrix<double, 12, 2, Eigen::RowMajor> J_row;
  Eigen::Matrix<double, 12, 1> q_fixed;
  model.evaluate(gamma, q_fixed, &J_col);
  model.evaluate(gamma, q_fixed, J_row);
  EXPECT_EQ((J_col - J_dynamic).norm(), 0.0);
  EXPECT_EQ((J_row - J_dynamic).norm(), 0.0);
  EXPECT_EQ((q_fixed - q).norm(), 0.0);
  EXPECT_GT(J_dynamic.norm(), 0.0);
}

TEST(OptionalJacobian, AWrongSizeIsAnErrorNotAnOverrun) {
  const CcFieldModel model = config_i();
  const Eigen::Vector2d gamma(0.4, -0.7);
  Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::ColMajor, 9, 2> too_small;  // fixed capacity 9 < 12
  Eigen::Matrix<double, 12, 1> q;
  EXPECT_THROW(model.evaluate(gamma, q, too_small), std::invalid_argument);
  Eigen::VectorXd q_short(9);
  EXPECT_THROW(model.evaluate(gamma, q_short), std::invalid_argument);
}

}  // namespace
}  // namespace ballchain
