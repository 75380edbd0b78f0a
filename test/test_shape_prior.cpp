// SPDX-License-Identifier: BSD-3-Clause
// A shape model's optional prior (shape_model.hpp): the estimator adds it as
// residuals, counts it in the covariance and the status. The test model is
// the paper's constant curvature plus the chain's roll about its own axis, a
// parameter no sensor can see (each ball's moment lies along the tangent,
// whatever the roll): without a prior the estimate is unobservable; with
// one it is held at the prior's mean with the prior's uncertainty, and the
// bend is estimated as before.
#include <gtest/gtest.h>

#include <cmath>

#include "ballchain/calib_files.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"
#include "cc_plus_one.hpp"

namespace ballchain {
namespace {

constexpr double kRollMean = 0.5, kRollSigma = 0.1;

template <bool kWithPrior>
class CcWithRoll : public test::CcPlusOne {
 public:
  static constexpr int kDim = 3;
  static constexpr int kBoundaryDim = 0;  // projected onto |gamma| <= pi
  static const ShapeModelInfo& info() {
    static const char* const names[] = {"gamma_x", "gamma_y", "roll"};
    static const char* const units[] = {"rad", "rad", "rad"};
    static const ShapeModelInfo i{"cc_with_roll", kDim, names, units};
    return i;
  }
  explicit CcWithRoll(const RigModel& rig) : CcPlusOne(rig) {}
  template <typename T, typename Visit>
  void walk(const Eigen::Matrix<T, 3, 1>& x, bool with_jacobian, Visit&& visit) const {
    BallPoint<T, 3> ball;
    cc_.walk(Eigen::Matrix<T, 2, 1>(x[0], x[1]), with_jacobian, [&](int k, const BallPoint<T, 2>& p) {
      ball.p = p.p;
      ball.t = p.t;
      if (with_jacobian) {
        ball.J_p_x << p.J_p_x, Vector3<T>::Zero();
        ball.J_t_x << p.J_t_x, Vector3<T>::Zero();
      }
      visit(k, static_cast<const BallPoint<T, 3>&>(ball));
    });
  }
  std::vector<Params> seeds(const EstimatorOptions& o) const {
    std::vector<Params> out;
    for (const Eigen::Vector2d& g : cc_.seeds(o)) out.emplace_back(g.x(), g.y(), 0.0);
    return out;
  }

  // The roll: N(kRollMean, kRollSigma^2); no prior on the bend.
  template <bool kEnabled = kWithPrior, typename = std::enable_if_t<kEnabled>>
  bool prior(Params& mean, Eigen::Matrix3d& sqrt_information) const {
    mean << 0.0, 0.0, kRollMean;
    sqrt_information = Eigen::Vector3d(0.0, 0.0, 1.0 / kRollSigma).asDiagonal();
    return true;
  }
};

static_assert(check_shape_model<CcWithRoll<true>>());
static_assert(detail::has_prior<CcWithRoll<true>>::value);
static_assert(!detail::has_prior<CcWithRoll<false>>::value);
static_assert(!detail::has_prior<ConstantCurvature>::value);

RigModel config_i() { return rig_model(load_setup(calib_file("paper_config_I.yaml"))); }

Eigen::VectorXd field_at(const RigModel& rig, const Eigen::Vector2d& gamma) {
  return FieldModel<ConstantCurvature>(rig).field_T(gamma);
}

TEST(ShapePrior, WithoutOneAnInvisibleParameterIsUnobservable) {
  const RigModel rig = config_i();
  ShapeEstimator<CcWithRoll<false>> estimator(rig);
  const ShapeEstimate e = estimator.estimate(field_at(rig, gamma_from_phi_psi(0.4, 1.0)));
  EXPECT_EQ(e.status, EstimateStatus::kUnobservable);
  EXPECT_FALSE(e.covariance_known);
}

TEST(ShapePrior, HoldsTheInvisibleParameterAtItsMeanWithItsUncertainty) {
  const RigModel rig = config_i();
  const Eigen::Vector2d gamma = gamma_from_phi_psi(0.4, 1.0);
  const Eigen::VectorXd q = field_at(rig, gamma);
  for (const double noise_T : {0.0, 3e-6}) {  // the noise estimated, or given
    EstimatorOptions options;
    options.noise_T = noise_T;
    ShapeEstimator<CcWithRoll<true>> estimator(rig, CcWithRoll<true>(rig), options);
    CcShapeEstimator<> cc(rig, ConstantCurvature(rig), options);
    const ShapeEstimate e = estimator.estimate(q), reference = cc.estimate(q);
    ASSERT_EQ(e.status, EstimateStatus::kConverged) << to_string(e.status);
    ASSERT_TRUE(e.covariance_known);
    EXPECT_LT((e.params.head<2>() - gamma).norm(), 1e-6);
    EXPECT_NEAR(e.params[2], kRollMean, 1e-9);
    const ShapeParams std = e.params_std();
    EXPECT_NEAR(std[2], kRollSigma, 1e-6 * kRollSigma);
    // The bend's uncertainty is the data's alone, as without the roll (at a
    // given noise; an estimated one has a degree of freedom less here).
    if (noise_T > 0.0) {
      EXPECT_NEAR(std[0], reference.params_std()[0], 1e-6 * reference.params_std()[0]);
    }
    EXPECT_NEAR(e.params_cov(0, 2), 0.0, 1e-12);
    EXPECT_GT(e.chi, 0.0);
  }
}

TEST(ShapePrior, ATightPriorOnTheBendOutweighsTheField) {
  // The same model with a tight prior on the bend too: the estimate moves
  // to the prior's mean, away from what the field says.
  struct TightBend : CcWithRoll<true> {
    using CcWithRoll<true>::CcWithRoll;
    bool prior(Params& mean, Eigen::Matrix3d& S) const {
      mean << 0.2, -0.3, kRollMean;
      S = Eigen::Vector3d(1e4, 1e4, 1.0 / kRollSigma).asDiagonal();  // the bend: 0.1 mrad
      return true;
    }
  };
  const RigModel rig = config_i();
  ShapeEstimator<TightBend> estimator(rig);
  const ShapeEstimate e = estimator.estimate(field_at(rig, gamma_from_phi_psi(0.4, 1.0)));
  EXPECT_LT((e.params.head<2>() - Eigen::Vector2d(0.2, -0.3)).norm(), 1e-3);
  // The field disagrees by far more than its noise: a mismatch, said so.
  EXPECT_EQ(e.status, EstimateStatus::kModelMismatch);
}

TEST(ShapePrior, TheFiltersColdStartHoldsItToo) {
  const RigModel rig = config_i();
  ShapeFilter<CcWithRoll<true>> filter(rig);
  const Eigen::VectorXd q = field_at(rig, gamma_from_phi_psi(-0.7, 0.8));
  FilterEstimate f = filter.update(q, 0.0);
  // The cold start's state: the roll at the prior's mean with its sigma,
  // the bend with the data's (not the wide default of an unobservable state).
  ASSERT_TRUE(f.shape.covariance_known);
  EXPECT_NEAR(f.shape.params[2], kRollMean, 1e-9);
  EXPECT_NEAR(f.shape.params_std()[2], kRollSigma, 1e-3 * kRollSigma);
  CcShapeFilter<> cc(rig);
  const ShapeParams cc_std = cc.update(q, 0.0).shape.params_std();
  EXPECT_NEAR(f.shape.params_std()[0], cc_std[0], 1e-6 * cc_std[0]);  // as without the roll
  EXPECT_NEAR(f.shape.params_std()[1], cc_std[1], 1e-6 * cc_std[1]);
  for (int k = 1; k < 20; ++k) f = filter.update(q, 0.002 * k);
  EXPECT_TRUE(f.shape.usable()) << to_string(f.shape.status);
  EXPECT_NEAR(f.shape.params[2], kRollMean, 1e-6);
  EXPECT_LT((f.shape.params.head<2>() - gamma_from_phi_psi(-0.7, 0.8)).norm(), 1e-4);
}

}  // namespace
}  // namespace ballchain
