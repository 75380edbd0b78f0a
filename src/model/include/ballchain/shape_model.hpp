// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The shape model: how a few parameters x place the chain's balls. The one
// seam between "which shape" and everything that estimates it: FieldModel<M>,
// ShapeEstimator<M, N> and ShapeFilter<M, N> are written once over any type M
// that satisfies the concept below (checked at compile time by
// check_shape_model<M>(), the C++17 stand-in for a C++20 concept).
// docs/shape_models.md shows how to write one; models/ holds those the
// library ships (models/constant_curvature.hpp: the paper's one section).
//
// A shape model M provides, all in SI units (metres, radians):
//
//   static constexpr int kDim;           // parameters, 1..kMaxShapeParams
//   using Params = Eigen::Matrix<double, kDim, 1>;
//   static const ShapeModelInfo& info(); // id, parameter names and units
//   explicit M(const RigModel& rig);     // the chain and base of a rig
//   int num_balls() const;               // = rig.chain.num_balls
//
//   template <typename T, typename Visit>
//   void walk(const Eigen::Matrix<T, kDim, 1>& x, bool with_jacobian, Visit&& visit) const;
//     Calls visit(k, const BallPoint<T, kDim>&) for ball k = 1..n, base to
//     tip: the ball's centre p and unit tangent t (its magnetisation
//     direction) in world coordinates, base pose included, and, when
//     with_jacobian, J_p_x = dp/dx and J_t_x = dt/dx (3 x kDim). T is double
//     or ceres::Jet (the tests differentiate walk with Jets), so walk must be
//     smooth wherever it is used, and must not allocate.
//
//   Params plus(const Params& x, const Params& delta) const;
//   Params minus(const Params& y, const Params& x) const;
//     The perturbation convention, as Ceres' Manifold: x' = plus(x, delta),
//     delta = minus(x', x), minus(plus(x, d), x) = d. Today every shipped
//     model is a vector space (+ and -); a rotation block would use exp/log.
//     Estimator and filter step and difference only through these.
//
//   double bound_excess(const Params& x, Params* outward_normal) const;
//     How far x lies outside the model's feasible set (< 0 inside; an
//     unbounded model returns -infinity, so nothing is ever on its bound),
//     and, when asked, the outward unit normal of the nearest bound (0 for
//     an unbounded model): the filter projects its state onto that bound in
//     its covariance metric and removes a rate that points out through it.
//   bool project(Params& x) const;
//     Moves x onto the feasible set when outside (idempotent); true if moved.
//
//   static constexpr int kBoundaryDim;   // 0: no bound, or bounds that are points; else kDim - 1
//   using BoundaryParams = Eigen::Matrix<double, kBoundaryDim, 1>;  (kBoundaryDim > 0)
//   BoundaryParams to_boundary(const Params& x) const;
//   Params from_boundary(const BoundaryParams& y, const Params& anchor,
//                        Eigen::Matrix<double, kDim, kBoundaryDim>* J_x_y) const;
//     The boundary chart: when an unconstrained solve ends outside, the
//     estimator re-solves on the bound in these coordinates (anchor: the
//     outside point, naming the bound). CC: the circle |gamma| = pi in phi.
//     With kBoundaryDim 0 the estimator projects the point onto the bound.
//
//   ParamMotion motion(int i) const;     (optional)
//     How the filter moves parameter i between frames: kShape (absent: all)
//     by the IMM's hold / slow / fast models; kSlowWalk, for a block that
//     drifts (a base, an insertion), a random walk of
//     FilterOptions::slow_walk_psd in every mode, its rate held at zero.
//
//   std::vector<Params> seeds(const EstimatorOptions& options) const;
//   double seed_separation(const EstimatorOptions& options) const;
//     Start-up only: the cold start scores every seed and refines the best
//     few that lie at least seed_separation apart (Euclidean, parameter units).
//
//   bool prior(Params& mean, Eigen::Matrix<double, kDim, kDim>& sqrt_information) const;
//                                                       (optional)
//     A Gaussian prior on x: S (minus(x, mean)) ~ N(0, I), S the square-root
//     information (S^T S = covariance^-1; a zero row: no prior on that
//     direction). The estimator's solves add it as kDim residuals weighed
//     against one sigma of the quietest channel, and its covariance, chi and
//     status count it, so a parameter the field alone does not fix (an
//     insertion far from the sensors) is held at the prior, not left
//     unobservable. Its Jacobian takes minus as the identity locally (exact
//     for vector spaces). False: no prior for this rig. The filter's update
//     does not add it (its state's history is its prior); its cold starts do.
//
//   static ShapeSlice slice();                          (optional, with the two below)
//   Params from_slice(const Eigen::Vector2d& ab) const;
//   Eigen::Vector2d to_slice(const Params& x) const;
//     A named 2-D slice of the parameters, the plane the analyses work in
//     (the observability map, the sensitivity grid, the experiment's and the
//     settings predictor's paths): x at slice coordinates (a, b), in radians
//     or metres, and back. CC: (phi, psi), the paper's figures. A model with
//     more parameters says in its documentation where it holds the others.

#include <Eigen/Core>
#include <type_traits>
#include <utility>
#include <vector>

#include "ballchain/dipole.hpp"
#include "ballchain/estimator_options.hpp"

namespace ballchain {

struct RigModel;

/// Parameters any shipped or user model may have (fixed-capacity results).
inline constexpr int kMaxShapeParams = 12;
/// Longest chain (stack buffers, fixed-capacity ball arrays in results).
inline constexpr int kMaxBalls = 128;

/// What files, messages and people call a model and its parameters.
struct ShapeModelInfo {
  const char* id;                  ///< e.g. "constant_curvature" (setup's shape_model.type)
  int dim;                         ///< = M::kDim
  const char* const* param_names;  ///< dim names, [A-Za-z0-9_] (CSV columns, LCM, Python)
  const char* const* param_units;  ///< dim units ("rad", "m", ...)
};

/// The names of a model's 2-D slice (M::slice(), optional): the analyses'
/// tables print coordinate i as column NAMES[i]_TABLE_UNIT.
struct ShapeSlice {
  const char* names[2];    ///< e.g. {"phi", "psi"}
  const char* table_unit;  ///< "deg" (radians, printed in degrees) or "m"
};

/// How the filter moves one parameter between frames (M::motion(i), optional).
enum class ParamMotion { kShape, kSlowWalk };

/// One ball of a walk along the chain, world coordinates.
template <typename T, int kDim>
struct BallPoint {
  Vector3<T> p;                     ///< centre, m
  Vector3<T> t;                     ///< unit tangent = magnetisation direction
  Eigen::Matrix<T, 3, kDim> J_p_x;  ///< dp/dx (with_jacobian only)
  Eigen::Matrix<T, 3, kDim> J_t_x;  ///< dt/dx (with_jacobian only)
};

/// Fixed-capacity parameter vector and covariance: no heap, no template
/// parameter (ShapeEstimate crosses into files, LCM and Python).
using ShapeParams = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxShapeParams, 1>;
using ShapeParamsCov =
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kMaxShapeParams, kMaxShapeParams>;

namespace detail {

/// Visitor with which the trait probes walk().
struct WalkProbe {
  template <typename Point>
  void operator()(int, const Point&) const {}
};

template <typename M, typename = void>
struct has_dim : std::false_type {};
template <typename M>
struct has_dim<M, std::void_t<decltype(M::kDim)>> : std::true_type {};

template <typename M, typename = void>
struct has_boundary_dim : std::false_type {};
template <typename M>
struct has_boundary_dim<M, std::void_t<decltype(M::kBoundaryDim)>> : std::true_type {};

template <typename M, typename = void>
struct has_params : std::false_type {};
template <typename M>
struct has_params<M, std::void_t<typename M::Params>>
    : std::is_same<typename M::Params, Eigen::Matrix<double, M::kDim, 1>> {};

template <typename M, typename = void>
struct has_info : std::false_type {};
template <typename M>
struct has_info<M, std::void_t<decltype(M::info())>>
    : std::is_convertible<decltype(M::info()), const ShapeModelInfo&> {};

template <typename M, typename = void>
struct has_num_balls : std::false_type {};
template <typename M>
struct has_num_balls<M, std::void_t<decltype(std::declval<const M&>().num_balls())>>
    : std::is_convertible<decltype(std::declval<const M&>().num_balls()), int> {};

template <typename M, typename = void>
struct has_walk : std::false_type {};
template <typename M>
struct has_walk<M, std::void_t<decltype(std::declval<const M&>().walk(std::declval<const typename M::Params&>(), true,
                                                                      std::declval<WalkProbe&>()))>> : std::true_type {};

template <typename M, typename = void>
struct has_plus_minus : std::false_type {};
template <typename M>
struct has_plus_minus<M, std::void_t<decltype(std::declval<const M&>().plus(std::declval<const typename M::Params&>(),
                                                                            std::declval<const typename M::Params&>())),
                                     decltype(std::declval<const M&>().minus(std::declval<const typename M::Params&>(),
                                                                             std::declval<const typename M::Params&>()))>>
    : std::true_type {};

template <typename M, typename = void>
struct has_bounds : std::false_type {};
template <typename M>
struct has_bounds<M, std::void_t<decltype(std::declval<const M&>().bound_excess(std::declval<const typename M::Params&>(),
                                                                                std::declval<typename M::Params*>())),
                                 decltype(std::declval<const M&>().project(std::declval<typename M::Params&>()))>>
    : std::true_type {};

template <typename M, typename = void>
struct has_param_motion : std::false_type {};
template <typename M>
struct has_param_motion<M, std::void_t<decltype(std::declval<const M&>().motion(0))>>
    : std::is_same<decltype(std::declval<const M&>().motion(0)), ParamMotion> {};

template <typename M, typename = void>
struct has_seeds : std::false_type {};
template <typename M>
struct has_seeds<M, std::void_t<decltype(std::declval<const M&>().seeds(std::declval<const EstimatorOptions&>())),
                                decltype(std::declval<const M&>().seed_separation(std::declval<const EstimatorOptions&>()))>>
    : std::is_same<decltype(std::declval<const M&>().seeds(std::declval<const EstimatorOptions&>())),
                   std::vector<typename M::Params>> {};

template <typename M, typename = void>
struct has_boundary_chart : std::false_type {};
template <typename M>
struct has_boundary_chart<
    M, std::void_t<typename M::BoundaryParams,
                   decltype(std::declval<const M&>().to_boundary(std::declval<const typename M::Params&>())),
                   decltype(std::declval<const M&>().from_boundary(
                       std::declval<const typename M::BoundaryParams&>(), std::declval<const typename M::Params&>(),
                       std::declval<Eigen::Matrix<double, M::kDim, M::kBoundaryDim>*>()))>> : std::true_type {};

/// The optional prior: bool prior(Params& mean, Matrix<kDim, kDim>& S) const.
template <typename M, typename = void>
struct has_prior : std::false_type {};
template <typename M>
struct has_prior<M, std::void_t<decltype(std::declval<const M&>().prior(
                        std::declval<typename M::Params&>(), std::declval<Eigen::Matrix<double, M::kDim, M::kDim>&>()))>>
    : std::is_convertible<decltype(std::declval<const M&>().prior(
                              std::declval<typename M::Params&>(),
                              std::declval<Eigen::Matrix<double, M::kDim, M::kDim>&>())),
                          bool> {};

/// The optional slice: slice(), from_slice(ab) and to_slice(x), all three.
template <typename M, typename = void>
struct has_slice : std::false_type {};
template <typename M>
struct has_slice<
    M, std::void_t<decltype(M::slice()),
                   decltype(std::declval<const M&>().from_slice(std::declval<const Eigen::Vector2d&>())),
                   decltype(std::declval<const M&>().to_slice(std::declval<const typename M::Params&>()))>>
    : std::bool_constant<std::is_same_v<decltype(M::slice()), ShapeSlice> &&
                         std::is_convertible_v<decltype(std::declval<const M&>().from_slice(
                                                   std::declval<const Eigen::Vector2d&>())),
                                               typename M::Params>> {};

}  // namespace detail

/// Checks M against the concept at compile time; each failure names what
/// M lacks. FieldModel<M> calls it, so a user's model is checked where used.
template <typename M>
constexpr bool check_shape_model() {
  static_assert(detail::has_dim<M>::value, "shape model: needs static constexpr int kDim");
  static_assert(detail::has_dim<M>::value && M::kDim >= 1 && M::kDim <= kMaxShapeParams,
                "shape model: kDim must be 1..kMaxShapeParams");
  static_assert(detail::has_params<M>::value, "shape model: needs using Params = Eigen::Matrix<double, kDim, 1>");
  static_assert(detail::has_info<M>::value, "shape model: needs static const ShapeModelInfo& info()");
  static_assert(std::is_constructible<M, const RigModel&>::value, "shape model: needs explicit M(const RigModel&)");
  static_assert(detail::has_num_balls<M>::value, "shape model: needs int num_balls() const");
  static_assert(detail::has_walk<M>::value,
                "shape model: needs template <typename T, typename Visit> void walk(x, bool with_jacobian, Visit&&) const");
  static_assert(detail::has_plus_minus<M>::value, "shape model: needs Params plus(x, delta) and minus(y, x) const");
  static_assert(detail::has_bounds<M>::value,
                "shape model: needs double bound_excess(const Params&, Params*) and bool project(Params&) const");
  static_assert(detail::has_seeds<M>::value,
                "shape model: needs std::vector<Params> seeds(const EstimatorOptions&) and "
                "double seed_separation(const EstimatorOptions&) const");
  static_assert(detail::has_boundary_dim<M>::value,
                "shape model: needs static constexpr int kBoundaryDim (0: no bound or point bounds)");
  if constexpr (detail::has_boundary_dim<M>::value && detail::has_dim<M>::value) {
    static_assert(M::kBoundaryDim == 0 || M::kBoundaryDim == M::kDim - 1, "shape model: kBoundaryDim is 0 or kDim - 1");
    if constexpr (M::kBoundaryDim > 0) {
      static_assert(detail::has_boundary_chart<M>::value,
                    "shape model: a bounded model needs BoundaryParams, to_boundary(x) and "
                    "from_boundary(y, anchor, J_x_y) const");
    }
  }
  return true;
}

}  // namespace ballchain
