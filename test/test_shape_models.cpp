// SPDX-License-Identifier: BSD-3-Clause
// One conformance suite over every shape model (shape_model.hpp), in the
// manner of Ceres' manifold_test_utils.h: the walk's Jacobians against Jets
// and central differences, the field model's against central differences,
// plus/minus inverse, project idempotent and feasible, the boundary chart on
// the bound, seeds feasible, and the estimator and the filter recovering the
// parameters from the model's own field. Models: ConstantCurvature (shipped)
// and CcWithInsertion (kDim 3, a 2-D boundary chart), a test model built on it.
#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "ballchain/calib_files.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"
#include "cc_plus_one.hpp"

namespace ballchain {
namespace {

/// Constant curvature whose chain also slides along the base axis by s (m):
/// x = (gamma_x, gamma_y, s). The disk bound on gamma only; its chart (phi, s).
class CcWithInsertion : public test::CcPlusOne {
 public:
  static constexpr int kDim = 3;
  static constexpr int kBoundaryDim = 2;
  using BoundaryParams = Eigen::Vector2d;

  static const ShapeModelInfo& info() {
    static const char* const names[] = {"gamma_x", "gamma_y", "insertion_m"};
    static const char* const units[] = {"rad", "rad", "m"};
    static const ShapeModelInfo i{"cc_with_insertion", kDim, names, units};
    return i;
  }
  explicit CcWithInsertion(const RigModel& rig) : CcPlusOne(rig), z_base_(rig.world_T_base.linear().col(2)) {}

  template <typename T, typename Visit>
  void walk(const Eigen::Matrix<T, 3, 1>& x, bool with_jacobian, Visit&& visit) const {
    BallPoint<T, 3> ball;
    const Vector3<T> z = z_base_.cast<T>();
    cc_.walk(Eigen::Matrix<T, 2, 1>(x[0], x[1]), with_jacobian, [&](int k, const BallPoint<T, 2>& p) {
      ball.p = p.p + x[2] * z;
      ball.t = p.t;
      if (with_jacobian) {
        ball.J_p_x << p.J_p_x, z;
        ball.J_t_x << p.J_t_x, Vector3<T>::Zero();
      }
      visit(k, static_cast<const BallPoint<T, 3>&>(ball));
    });
  }
  // The insertion drifts slowly; the bend moves as the IMM says.
  ParamMotion motion(int i) const { return i == 2 ? ParamMotion::kSlowWalk : ParamMotion::kShape; }
  BoundaryParams to_boundary(const Params& x) const { return BoundaryParams(phi_from_gamma(x.head<2>()), x[2]); }
  Params from_boundary(const BoundaryParams& y, const Params& anchor, Eigen::Matrix<double, 3, 2>* J) const {
    Eigen::Matrix<double, 2, 1> J_gamma_phi;
    const Eigen::Vector2d g = cc_.from_boundary(ConstantCurvature::BoundaryParams(y[0]), anchor.head<2>(),
                                                J != nullptr ? &J_gamma_phi : nullptr);
    if (J != nullptr) *J << J_gamma_phi, Eigen::Vector2d::Zero(), 0.0, 1.0;
    return Params(g.x(), g.y(), y[1]);
  }
  std::vector<Params> seeds(const EstimatorOptions& o) const {
    std::vector<Params> out;
    for (const Eigen::Vector2d& g : cc_.seeds(o)) {
      for (double s : {-0.01, 0.0, 0.01}) out.emplace_back(g.x(), g.y(), s);
    }
    return out;
  }
  // The analyses' slice: CC's (phi, psi), the insertion held at 0.
  static ShapeSlice slice() { return ConstantCurvature::slice(); }
  Params from_slice(const Eigen::Vector2d& ab) const {
    Params x;
    x << cc_.from_slice(ab), 0.0;
    return x;
  }
  Eigen::Vector2d to_slice(const Params& x) const { return cc_.to_slice(x.head<2>()); }

 private:
  Eigen::Vector3d z_base_;
};
static_assert(check_shape_model<CcWithInsertion>());

RigModel config_i() { return rig_model(load_setup(calib_file("paper_config_I.yaml"))); }

/// A feasible point well inside the bounds (the solvers' basin at the paper's
/// sensor layout: moderate bends).
template <typename M>
typename M::Params random_feasible(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  typename M::Params x;
  for (int i = 0; i < M::kDim; ++i) x[i] = u(rng);
  x.template head<2>() *= 1.2;  // |gamma| <= 1.7 rad
  if constexpr (M::kDim == 3) x[2] *= 0.008;  // +-8 mm
  return x;
}

template <typename M>
class ShapeModelConformance : public ::testing::Test {
 protected:
  RigModel rig = config_i();
  M model{rig};
  std::mt19937 rng{20261219};
};
using Models = ::testing::Types<ConstantCurvature, CcWithInsertion>;
TYPED_TEST_SUITE(ShapeModelConformance, Models);

TYPED_TEST(ShapeModelConformance, WalkJacobiansMatchJetsAndCentralDifferences) {
  using M = TypeParam;
  constexpr int D = M::kDim;
  using Jet = ceres::Jet<double, D>;
  for (int trial = 0; trial < 20; ++trial) {
    const typename M::Params x = random_feasible<M>(this->rng);
    Eigen::Matrix<Jet, D, 1> x_jet;
    for (int i = 0; i < D; ++i) x_jet[i] = Jet(x[i], i);
    std::vector<BallPoint<double, D>> analytic;
    this->model.walk(x, true, [&](int, const BallPoint<double, D>& b) { analytic.push_back(b); });
    ASSERT_EQ(static_cast<int>(analytic.size()), this->model.num_balls());
    this->model.walk(x_jet, false, [&](int k, const BallPoint<Jet, D>& b) {
      for (int r = 0; r < 3; ++r) {
        EXPECT_NEAR(b.p[r].a, analytic[k - 1].p[r], 1e-15);
        for (int c = 0; c < D; ++c) {
          EXPECT_NEAR(b.p[r].v[c], analytic[k - 1].J_p_x(r, c), 1e-12) << "ball " << k;
          EXPECT_NEAR(b.t[r].v[c], analytic[k - 1].J_t_x(r, c), 1e-12) << "ball " << k;
        }
      }
    });
    const double h = 1e-6;
    for (int c = 0; c < D; ++c) {
      typename M::Params xp = x, xm = x;
      xp[c] += h;
      xm[c] -= h;
      std::vector<Eigen::Vector3d> pp, pm;
      this->model.walk(xp, false, [&](int, const BallPoint<double, D>& b) { pp.push_back(b.p); });
      this->model.walk(xm, false, [&](int, const BallPoint<double, D>& b) { pm.push_back(b.p); });
      for (std::size_t k = 0; k < pp.size(); ++k) {
        EXPECT_LT(((pp[k] - pm[k]) / (2 * h) - analytic[k].J_p_x.col(c)).norm(), 1e-8) << "ball " << k + 1;
      }
    }
  }
}

TYPED_TEST(ShapeModelConformance, FieldJacobianMatchesCentralDifferences) {
  using M = TypeParam;
  const FieldModel<M> field(this->rig);
  for (int trial = 0; trial < 10; ++trial) {
    const typename M::Params x = random_feasible<M>(this->rng);
    Eigen::MatrixXd J;
    const Eigen::VectorXd q = field.field_T(x, &J);
    ASSERT_EQ(J.cols(), M::kDim);
    for (int c = 0; c < M::kDim; ++c) {
      const double h = 1e-7;
      typename M::Params xp = x, xm = x;
      xp[c] += h;
      xm[c] -= h;
      const Eigen::VectorXd fd = (field.field_T(xp) - field.field_T(xm)) / (2 * h);
      EXPECT_LT((fd - J.col(c)).norm(), 1e-6 * J.col(c).norm() + 1e-12) << "column " << c;
    }
    EXPECT_TRUE(q.allFinite());
  }
}

TYPED_TEST(ShapeModelConformance, PlusAndMinusAreInverse) {
  using M = TypeParam;
  for (int trial = 0; trial < 20; ++trial) {
    const typename M::Params x = random_feasible<M>(this->rng), d = 0.1 * random_feasible<M>(this->rng);
    EXPECT_LT((this->model.minus(this->model.plus(x, d), x) - d).norm(), 1e-14);
    EXPECT_LT((this->model.plus(x, this->model.minus(x + d, x)) - (x + d)).norm(), 1e-14);
  }
}

TYPED_TEST(ShapeModelConformance, ProjectIsIdempotentAndFeasible) {
  using M = TypeParam;
  for (int trial = 0; trial < 20; ++trial) {
    typename M::Params x = 4.0 * random_feasible<M>(this->rng);  // often outside
    const bool outside = this->model.bound_excess(x, nullptr) > 0.0;
    EXPECT_EQ(this->model.project(x), outside);
    EXPECT_LE(this->model.bound_excess(x, nullptr), 1e-12);
    const typename M::Params once = x;
    EXPECT_FALSE(this->model.project(x));
    EXPECT_EQ(x, once);
    typename M::Params n;
    this->model.bound_excess(x, &n);
    EXPECT_NEAR(n.norm(), 1.0, 1e-12);  // the nearest bound's unit normal
  }
}

TYPED_TEST(ShapeModelConformance, TheBoundaryChartLiesOnTheBound) {
  using M = TypeParam;
  if constexpr (M::kBoundaryDim > 0) {
    for (int trial = 0; trial < 20; ++trial) {
      typename M::Params outside = random_feasible<M>(this->rng);
      outside.template head<2>() = 1.3 * kPi * outside.template head<2>().normalized();
      ASSERT_GT(this->model.bound_excess(outside, nullptr), 0.0);
      const auto y = this->model.to_boundary(outside);
      Eigen::Matrix<double, M::kDim, M::kBoundaryDim> J;
      const typename M::Params on = this->model.from_boundary(y, outside, &J);
      EXPECT_NEAR(this->model.bound_excess(on, nullptr), 0.0, 1e-12);
      for (int c = 0; c < M::kBoundaryDim; ++c) {
        auto yp = y, ym = y;
        yp[c] += 1e-7;
        ym[c] -= 1e-7;
        const typename M::Params fd =
            (this->model.from_boundary(yp, outside, nullptr) - this->model.from_boundary(ym, outside, nullptr)) / 2e-7;
        EXPECT_LT((fd - J.col(c)).norm(), 1e-7);
      }
    }
  }
}

// A model with an analysis slice maps it both ways (CC: (phi, psi) <-> gamma;
// the 3-parameter model holds its insertion at 0 on it).
TYPED_TEST(ShapeModelConformance, TheSliceRoundTrips) {
  using M = TypeParam;
  static_assert(ballchain::detail::has_slice<M>::value, "every model of the suite has a slice");
  const M& model = this->model;
  for (const Eigen::Vector2d& ab : {Eigen::Vector2d(0.3, 1.1), Eigen::Vector2d(-2.5, 0.2), Eigen::Vector2d(1.7, 3.0)}) {
    EXPECT_LT((model.to_slice(model.from_slice(ab)) - ab).norm(), 1e-12) << ab.transpose();
  }
  EXPECT_STRNE(M::slice().names[0], M::slice().names[1]);
}

TYPED_TEST(ShapeModelConformance, SeedsAreFeasibleAndDistinct) {
  const std::vector<typename TypeParam::Params> seeds = this->model.seeds(EstimatorOptions());
  ASSERT_GT(seeds.size(), 10u);
  for (const auto& s : seeds) EXPECT_LE(this->model.bound_excess(s, nullptr), 1e-12);
  EXPECT_GT(this->model.seed_separation(EstimatorOptions()), 0.0);
}

TYPED_TEST(ShapeModelConformance, TheEstimatorRecoversTheParametersFromTheModelsOwnField) {
  using M = TypeParam;
  const FieldModel<M> field(this->rig);
  ShapeEstimator<M, 12> estimator(this->rig);
  for (int trial = 0; trial < 10; ++trial) {
    const typename M::Params x = random_feasible<M>(this->rng);
    Eigen::Matrix<double, 12, 1> q = field.field_T(x);
    for (int j = 0; j < this->rig.num_sensors(); ++j) q.template segment<3>(3 * j) += this->rig.sensors[j].offset_T;
    const ShapeEstimate e = estimator.estimate(q);
    ASSERT_TRUE(e.usable()) << to_string(e.status);
    ASSERT_EQ(e.model, &M::info());
    ASSERT_EQ(e.params.size(), M::kDim);
    ASSERT_EQ(e.params_cov.rows(), M::kDim);
    EXPECT_LT((e.params - x).norm(), 1e-6) << "true " << x.transpose() << ", got " << e.params.transpose();
    const ShapeEstimate t = estimator.track(q);
    EXPECT_LT((t.params - x).norm(), 1e-6);
  }
}

TYPED_TEST(ShapeModelConformance, TheFilterConvergesOnAHeldShape) {
  using M = TypeParam;
  const FieldModel<M> field(this->rig);
  ShapeFilter<M, 12> filter(this->rig);
  const typename M::Params x = random_feasible<M>(this->rng);
  Eigen::Matrix<double, 12, 1> q = field.field_T(x);
  for (int j = 0; j < this->rig.num_sensors(); ++j) q.template segment<3>(3 * j) += this->rig.sensors[j].offset_T;
  std::normal_distribution<double> noise(0.0, 3e-6);
  FilterEstimate f;
  for (int k = 0; k < 200; ++k) {
    Eigen::Matrix<double, 12, 1> qk = q;
    for (int i = 0; i < 12; ++i) qk[i] += noise(this->rng);
    f = filter.update(qk, 0.002 * k);
  }
  ASSERT_EQ(f.status, FilterStatus::kUpdated);
  ASSERT_EQ(f.params_rate.size(), M::kDim);
  ASSERT_EQ(f.state_cov.rows(), 2 * M::kDim);
  const ShapeParams std = f.shape.params_std();
  for (int i = 0; i < M::kDim; ++i) {
    EXPECT_LT(std::abs(f.shape.params[i] - x[i]), 5.0 * std[i] + 1e-9) << M::info().param_names[i];
  }
  if constexpr (detail::has_param_motion<M>::value) {
    // A slow-walk block: its rate held at zero (exactly: the field does not
    // see a rate, and the prediction resets it), its variance the held one.
    for (int i = 0; i < M::kDim; ++i) {
      if (this->model.motion(i) != ParamMotion::kSlowWalk) continue;
      EXPECT_EQ(f.params_rate[i], 0.0);
      EXPECT_NEAR(f.state_cov(M::kDim + i, M::kDim + i), std::pow(FilterOptions().hold_rate_sigma_rad_s, 2), 1e-15);
      EXPECT_EQ(f.state_cov(i, M::kDim + i), 0.0);
    }
  }
}

}  // namespace
}  // namespace ballchain
