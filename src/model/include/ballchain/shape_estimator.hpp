// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// ShapeEstimator<M, N>: the parameters x of the chain's shape model M
// (shape_model.hpp; ConstantCurvature's gamma by default) from one field
// sample q_meas.
//
//   minimise 0.5 |K (q(x) - (q_meas - offsets))|^2  over M's feasible set
//
// with K diagonal per channel (0 drops a channel; docs/estimator.md). The
// base gain weighs each channel by 1/sigma of the setup's noise model
// (channel_noise.hpp: the datasheet noise of each sensor's settings, z being
// noisier than x and y), scaled so that the quietest channels have
// 1 / kDefaultGainScale_T: residuals stay in microtesla at their noise.
//
// - track(q): warm start from the previous estimate, Levenberg-Marquardt on
//   ceres::TinySolver with the model's analytic Jacobian; a minimum outside
//   the model's bound is re-solved on the bound in its boundary chart (CC:
//   |gamma| = pi, phi only). Detects a lost track (failed solve, residual
//   jump, stuck on the bound) and then falls back to a cold start by itself.
// - estimate(q): cold start. Scores the model's seeds (CC: a polar grid over
//   the disk), precomputed at construction, refines the best few with LM,
//   returns the best; reports a second distinct minimum of near-equal cost
//   as ambiguity.
// - Algorithm 1 of the paper: with a region_gains table in the setup, after
//   a solve take the nearest centre's gains K_k and solve again, N passes.
//
// Latency and allocation contract: track() and estimate() never allocate
// (all buffers are members sized at construction; a test counts the heap
// allocations of both). kNumChannels = 3 m fixes the sizes at compile time
// (12 for the paper's four sensors); Eigen::Dynamic works for any array.
// Not thread-safe: one estimator per stream. Depends on Eigen and Ceres only.

#include <ceres/tiny_solver.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "ballchain/channel_screen.hpp"
#include "ballchain/estimate_types.hpp"
#include "ballchain/estimator_options.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/rig_model.hpp"
#include "ballchain/shape_model.hpp"
#include "ballchain/statistics.hpp"

namespace ballchain {

template <typename M = ConstantCurvature, int kNumChannels = Eigen::Dynamic>
class ShapeEstimator {
 public:
  using ShapeModel = M;
  using Channels = Eigen::Matrix<double, kNumChannels, 1>;
  static constexpr int kDim = M::kDim;
  using Params = typename M::Params;
  using ParamsCov = Eigen::Matrix<double, kDim, kDim>;
  /// A solve needs at least this many channels used (kDim unknowns + 1).
  static constexpr int kMinChannelsUsed = kDim + 1;

  /// Throws std::invalid_argument when kNumChannels does not match the setup,
  /// the rig has no sensor, a sensor's range, sigma or offset is not a
  /// finite (positive) number, or the options are out of range (start-up only).
  explicit ShapeEstimator(const RigModel& rig) : ShapeEstimator(rig, rig.estimator) {}
  ShapeEstimator(const RigModel& rig, const EstimatorOptions& options) : ShapeEstimator(rig, M(rig), options) {}
  /// With a shape model built by the caller (a model with its own settings).
  ShapeEstimator(const RigModel& rig, M model, const EstimatorOptions& options);

  /// Warm-started estimate along a stream of samples (sensor frames, tesla,
  /// raw: the setup's offsets are subtracted here). Both throw
  /// std::invalid_argument for a vector that is not num_channels() long.
  [[nodiscard]] ShapeEstimate track(const Channels& q_meas_T);
  /// Cold start with no prior; also resets the track to its result.
  [[nodiscard]] ShapeEstimate estimate(const Channels& q_meas_T);

  /// True when q_T (offsets removed) is weaker than the chain's weakest
  /// field on the channels where used != 0 (kNoSignal). No allocation.
  bool no_signal(const Channels& q_T, const Channels& used) const;
  /// Chi-square bound of the mismatch test for `dof` degrees of freedom.
  double mismatch_bound(int dof) const { return mismatch_bound_[std::max(0, std::min(dof, num_channels_))]; }
  /// Per-channel noise sigma the residual test uses, tesla.
  const Channels& channel_sigma_T() const { return sigma_T_; }

  const FieldModel<M>& model() const { return model_; }
  const M& shape_model() const { return model_.shape_model(); }
  /// The model's prior information S^T S (parameter units^-2; zero without
  /// a prior): the filter counts it in its observability test.
  const ParamsCov& prior_information() const { return prior_information_; }
  int num_channels() const { return num_channels_; }
  /// Seeds scored by the cold start.
  int grid_size() const { return static_cast<int>(grid_q_T_.cols()); }

 private:
  static constexpr int kMaxCandidates = EstimatorOptions::kMaxColdStartCandidates;
  static constexpr int kBoundaryDim = M::kBoundaryDim;
  // A model's optional prior adds kDim residuals after the channels.
  static constexpr bool kHasPrior = detail::has_prior<M>::value;
  static constexpr int kPriorRows = kHasPrior ? kDim : 0;
  static constexpr int kNumResiduals = kNumChannels == Eigen::Dynamic ? Eigen::Dynamic : kNumChannels + kPriorRows;
  // The prior in residual units: rows W S (minus(x, mean)), W = one sigma of
  // the quietest channel in residual units (its gain times its sigma).
  struct Prior {
    Params mean = Params::Zero();
    ParamsCov S = ParamsCov::Zero();  // W times the model's square-root information
    double weight = 0.0;              // W
    // 0.5 |S minus(x, mean)|^2: the prior's part of a solve's cost.
    double cost(const M& model, const Params& x) const {
      if constexpr (kHasPrior) return 0.5 * (S * model.minus(x, mean)).squaredNorm();
      return 0.0;
    }
  };

  // Residuals of TinySolver, f = K (q(x) - q_meas). Interior (P = kDim): the
  // parameters are x itself. Boundary (P = kBoundaryDim): the coordinates of
  // M's boundary chart (CC: |gamma| = pi, the chain bent fully, the one
  // parameter phi). The field is smooth beyond the bound, so the interior
  // solve runs unconstrained and the boundary solve takes over when it ends
  // outside.
  struct ModelCache {
    // The last evaluation with a Jacobian (unweighted), so finish() need not
    // evaluate again at the solution.
    Params x = Params::Constant(std::numeric_limits<double>::quiet_NaN());
    Channels q_T;
    Eigen::Matrix<double, kNumChannels, kDim> J_q_x;
  };
  template <int kNumParameters>
  struct Residual {
    using Scalar = double;
    enum { NUM_RESIDUALS = kNumResiduals, NUM_PARAMETERS = kNumParameters };
    const FieldModel<M>* model = nullptr;
    const Channels* q_meas_T = nullptr;
    const Channels* gain = nullptr;
    const Params* anchor = nullptr;  // boundary: the outside point naming the bound
    const Prior* prior = nullptr;
    ModelCache* cache = nullptr;
    int num_channels = 0;
    int NumResiduals() const { return num_channels + kPriorRows; }
    int NumParameters() const { return kNumParameters; }
    bool operator()(const double* x, double* residuals, double* jacobian) const;
  };
  struct NoBoundarySolver {};
  using InteriorSolver = ceres::TinySolver<Residual<kDim>>;
  using BoundarySolver =
      std::conditional_t<(kBoundaryDim > 0), ceres::TinySolver<Residual<(kBoundaryDim > 0 ? kBoundaryDim : 1)>>,
                         NoBoundarySolver>;

  struct Solve {
    Params x;
    const Channels* gain = nullptr;  // the gain this solve minimised under
    double cost = 0.0;               // its cost, under that gain
    int iterations = 0;
    bool converged = false;
    bool finite = false;
  };

  template <int P>
  Residual<P> make_residual() {
    Residual<P> r;
    r.model = &model_;
    r.q_meas_T = &q_T_;
    r.gain = &gain_;
    r.anchor = &anchor_;
    r.cache = &cache_;
    r.prior = &prior_;
    r.num_channels = num_channels_;
    return r;
  }
  template <typename SolverOptions>
  void configure(SolverOptions& o) const {
    o.max_num_iterations = options_.max_iterations;
    o.gradient_tolerance = options_.gradient_tolerance;
    o.parameter_tolerance = options_.parameter_tolerance;
    o.function_tolerance = options_.function_tolerance;
    o.cost_threshold = 0.0;
  }
  // Before any member is sized from the rig (a fixed-size channel vector
  // must not be resized to another size).
  static const RigModel& checked(const RigModel& rig) {
    if (kNumChannels != Eigen::Dynamic && kNumChannels != rig.num_channels()) {
      throw std::invalid_argument("ShapeEstimator<" + std::to_string(kNumChannels) + ">: the rig has " +
                                  std::to_string(rig.num_channels()) + " channels");
    }
    if (rig.num_sensors() < 1) throw std::invalid_argument("ShapeEstimator: the rig has no sensor");
    return rig;
  }
  // The channel screen (channel_screen.hpp); returns the number of channels used.
  int prepare(const Channels& q_meas_T, ShapeEstimate& out);
  Solve solve_from(const Params& x0, const Channels& gain);
  // The solve's cost at x (under gain_), for a point the model projected.
  double current_cost(const Params& x);
  // Base solve, then Algorithm 1's passes when the setup has region gains.
  Solve solve_with_reweighting(const Params& x0);
  // Cost under the base gain: the one metric on which solves that used
  // different region gains can be compared.
  double base_cost(const Params& x);
  int used_count(const Channels& gain) const { return (gain.cwiseProduct(screened_).array() != 0.0).count(); }
  const Channels& region_gain_near(const Params& x) const;
  ShapeEstimate cold_start(ShapeEstimate out);
  void finish(const Solve& solve, ShapeEstimate& out);
  ShapeEstimate invalid(ShapeEstimate out, EstimateStatus status) const;
  void check_size(const Channels& q_meas_T) const;
  bool on_boundary(const Params& x) const {
    return shape_model().bound_excess(x, nullptr) > -1e-9 * std::max(1.0, x.norm());
  }
  void set_params(const Params& x, ShapeEstimate& out) const {
    out.model = &M::info();
    out.params = x;
  }

  FieldModel<M> model_;
  EstimatorOptions options_;
  int num_channels_;
  ChannelScreen<kNumChannels> screen_;
  Channels base_gain_;               // 1 / kDefaultGainScale_T * noise_ratio_^-1 per channel
  Channels noise_ratio_;             // sigma_i / min sigma of the noise model (>= 1)
  Channels sigma_T_;                 // channel sigma in force: noise_T * noise_ratio_, else the rig's
  std::vector<double> mismatch_bound_;  // chi-square quantile by dof, sized at construction
  double min_grid_energy_ = 0.0;      // least |q / sigma|^2 over all channels and seeds
  std::vector<Params> region_centres_;
  std::vector<Channels> region_gains_;
  Eigen::Matrix<double, kNumChannels, Eigen::Dynamic> grid_q_T_;  // q at each seed
  std::vector<Params> grid_x_;                                    // the model's seeds
  double seed_separation_ = 0.0;
  Eigen::VectorXd grid_cost_;  // scratch of the cold start, one per seed
  Prior prior_;                // zero unless the model has one
  ParamsCov prior_information_ = ParamsCov::Zero();
  Eigen::VectorXd grid_prior_cost_;  // 2 Prior::cost of each seed (the cold start's sums of squares); prior only

  // Per-call scratch (members, so nothing is allocated per call).
  Channels q_T_;        // measurement with offsets removed, dropped channels 0
  Channels screened_;   // 1 for a channel the screen passed, 0 for a dropped one
  Channels used_;       // screened and of non-zero gain in the final solve
  Channels gain_;       // gain of the current solve, masked by screened_
  Channels q_model_T_;
  Eigen::Matrix<double, kNumChannels, kDim> J_q_x_;
  Params anchor_ = Params::Zero();
  ModelCache cache_;
  InteriorSolver interior_solver_;
  BoundarySolver boundary_solver_;

  bool has_track_ = false;
  Params track_x_ = Params::Zero();
  double track_rms_T_ = 0.0;  // running residual RMS of tracked frames
};

// ---------------------------------------------------------------------------
// Implementation


template <typename M, int N>
template <int P>
bool ShapeEstimator<M, N>::Residual<P>::operator()(const double* y, double* residuals, double* jacobian) const {
  // P == kDim: y = x. Otherwise y are the boundary chart's coordinates.
  constexpr bool kInterior = P == kDim;
  Eigen::Matrix<double, kDim, P> J_x_y;
  Params x;
  if constexpr (kInterior) {
    x = Eigen::Map<const Params>(y);
  } else {
    x = model->shape_model().from_boundary(Eigen::Map<const Eigen::Matrix<double, P, 1>>(y), *anchor,
                                           jacobian != nullptr ? &J_x_y : nullptr);
  }
  Eigen::Map<Channels> r(residuals, num_channels);
  const int rows = num_channels + kPriorRows;  // the Jacobian's leading dimension
  if (jacobian != nullptr) {
    model->evaluate(x, r, &cache->J_q_x);
    cache->x = x;
    cache->q_T = r;
    for (int i = 0; i < num_channels; ++i) {  // row by row: no temporaries
      const Eigen::Matrix<double, 1, kDim> row = (*gain)[i] * cache->J_q_x.row(i);
      if constexpr (kInterior) {
        for (int c = 0; c < kDim; ++c) jacobian[c * rows + i] = row[c];
      } else {
        for (int c = 0; c < P; ++c) jacobian[c * rows + i] = row.dot(J_x_y.col(c));
      }
    }
  } else {
    model->evaluate(x, r);
  }
  r = gain->cwiseProduct(r - *q_meas_T);
  if constexpr (kHasPrior) {
    const Params d = prior->S * model->shape_model().minus(x, prior->mean);
    for (int k = 0; k < kDim; ++k) residuals[num_channels + k] = d[k];
    if (jacobian != nullptr) {
      for (int k = 0; k < kDim; ++k) {
        if constexpr (kInterior) {
          for (int c = 0; c < kDim; ++c) jacobian[c * rows + num_channels + k] = prior->S(k, c);
        } else {
          for (int c = 0; c < P; ++c) jacobian[c * rows + num_channels + k] = prior->S.row(k).dot(J_x_y.col(c));
        }
      }
    }
    if (!d.allFinite()) return false;
  }
  return r.allFinite();
}

template <typename M, int N>
ShapeEstimator<M, N>::ShapeEstimator(const RigModel& rig, M model, const EstimatorOptions& options)
    : model_(rig, std::move(model)), options_(options), num_channels_(rig.num_channels()), screen_(checked(rig), "ShapeEstimator") {
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument(why);
  if (!std::isfinite(options_.noise_T)) throw std::invalid_argument("estimator.noise_T: must be finite");
  const int n = num_channels_;
  const Eigen::VectorXd sigma = rig.channel_sigma_T();
  noise_ratio_ = sigma / sigma.minCoeff();
  base_gain_ = noise_ratio_.cwiseInverse() / kDefaultGainScale_T;
  sigma_T_ = options_.noise_T > 0.0 ? Channels(options_.noise_T * noise_ratio_) : Channels(sigma);
  if constexpr (kHasPrior) {
    Params mean;
    ParamsCov S;
    if (shape_model().prior(mean, S)) {
      if (!mean.allFinite() || !S.allFinite()) {
        throw std::invalid_argument(std::string("ShapeEstimator: the prior of ") + M::info().id + " is not finite");
      }
      prior_.weight = (options_.noise_T > 0.0 ? options_.noise_T : sigma.minCoeff()) / kDefaultGainScale_T;
      prior_.mean = mean;
      prior_.S = prior_.weight * S;
      prior_information_ = S.transpose() * S;
    }
  }
  mismatch_bound_.assign(n + 1, 0.0);
  for (int k = 1; k <= n; ++k) mismatch_bound_[k] = detail::chi_square_quantile_upper(k, kMismatchTailProbability);
  for (const RegionGain& g : rig.region_gains) {
    // Algorithm 1's table is indexed by the paper's gamma: constant curvature only.
    if constexpr (std::is_same_v<M, ConstantCurvature>) {
      region_centres_.push_back(g.gamma);
      region_gains_.push_back(g.gain);
    } else {
      throw std::invalid_argument(std::string("ShapeEstimator: region_gains are constant curvature's (gamma), the "
                                              "model is ") +
                                  M::info().id);
    }
  }
  grid_x_ = shape_model().seeds(options_);
  seed_separation_ = shape_model().seed_separation(options_);
  if (grid_x_.empty()) throw std::invalid_argument(std::string("ShapeEstimator: the model ") + M::info().id + " gave no seeds");
  grid_q_T_.resize(n, static_cast<Eigen::Index>(grid_x_.size()));
  for (std::size_t g = 0; g < grid_x_.size(); ++g) {
    Channels q(n);
    model_.evaluate(grid_x_[g], q);
    grid_q_T_.col(static_cast<Eigen::Index>(g)) = q;
  }
  grid_cost_.resize(grid_q_T_.cols());
  if constexpr (kHasPrior) {
    grid_prior_cost_.resize(grid_q_T_.cols());
    for (std::size_t g = 0; g < grid_x_.size(); ++g) grid_prior_cost_[g] = 2.0 * prior_.cost(shape_model(), grid_x_[g]);
  }
  min_grid_energy_ = std::numeric_limits<double>::infinity();
  for (Eigen::Index g = 0; g < grid_q_T_.cols(); ++g) {
    const double e = grid_q_T_.col(g).cwiseQuotient(sigma_T_).squaredNorm();
    if (e == e) min_grid_energy_ = std::min(min_grid_energy_, e);  // NaN: a sensor on a ball centre
  }
  q_T_.resize(n);
  screened_.resize(n);
  used_.resize(n);
  gain_.resize(n);
  q_model_T_.resize(n);
  J_q_x_.resize(n, kDim);
  cache_.q_T.resize(n);
  cache_.J_q_x.resize(n, kDim);
  configure(interior_solver_.options);
  // Size both solvers' buffers now (dynamic sizes allocate on first use), so
  // no later call allocates, whichever path it takes.
  q_T_ = grid_q_T_.col(0);
  screened_.setOnes();
  gain_ = base_gain_;
  Params x = grid_x_[0];
  interior_solver_.Solve(make_residual<kDim>(), &x);
  if constexpr (kBoundaryDim > 0) {
    configure(boundary_solver_.options);
    anchor_ = grid_x_[0];
    typename M::BoundaryParams y = shape_model().to_boundary(anchor_);
    boundary_solver_.Solve(make_residual<kBoundaryDim>(), &y);
  }
}

template <typename M, int N>
int ShapeEstimator<M, N>::prepare(const Channels& q_meas_T, ShapeEstimate& out) {
  ChannelDrops drops;
  const int used = screen_.screen(q_meas_T, 0, q_T_, screened_, drops);
  out.dropped_not_finite = drops.not_finite;
  out.dropped_saturated = drops.saturated;
  out.channels_used = used;
  return used;
}

template <typename M, int N>
typename ShapeEstimator<M, N>::Solve ShapeEstimator<M, N>::solve_from(const Params& x0, const Channels& gain) {
  gain_ = gain.cwiseProduct(screened_);
  Solve s;
  s.gain = &gain;
  Params x = x0;
  const auto& interior = interior_solver_.Solve(make_residual<kDim>(), &x);
  s.iterations = interior.iterations;
  if (!(shape_model().bound_excess(x, nullptr) > 0.0)) {
    s.x = x;
    s.cost = interior.final_cost;
    s.converged = interior.status != InteriorSolver::HIT_MAX_ITERATIONS;
  } else if constexpr (kBoundaryDim > 0) {
    // Ended outside the feasible set: the constrained minimum is on its bound.
    anchor_ = x;
    typename M::BoundaryParams y = shape_model().to_boundary(x);
    const auto& boundary = boundary_solver_.Solve(make_residual<kBoundaryDim>(), &y);
    s.iterations += boundary.iterations;
    s.x = shape_model().from_boundary(y, anchor_, nullptr);
    s.cost = boundary.final_cost;
    s.converged = boundary.status != BoundarySolver::HIT_MAX_ITERATIONS;
  } else {
    // A bound of no extent (kBoundaryDim 0): its one point.
    shape_model().project(x);
    s.x = x;
    s.cost = current_cost(x);
    s.converged = interior.status != InteriorSolver::HIT_MAX_ITERATIONS;
  }
  s.finite = std::isfinite(s.cost) && s.x.allFinite();
  return s;
}

template <typename M, int N>
double ShapeEstimator<M, N>::current_cost(const Params& x) {
  model_.evaluate(x, q_model_T_);
  return 0.5 * gain_.cwiseProduct(q_model_T_ - q_T_).squaredNorm() + prior_.cost(shape_model(), x);
}

template <typename M, int N>
const typename ShapeEstimator<M, N>::Channels& ShapeEstimator<M, N>::region_gain_near(const Params& x) const {
  std::size_t best = 0;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < region_centres_.size(); ++k) {
    const double d2 = (region_centres_[k] - x).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      best = k;
    }
  }
  return region_gains_[best];
}

template <typename M, int N>
typename ShapeEstimator<M, N>::Solve ShapeEstimator<M, N>::solve_with_reweighting(const Params& x0) {
  Solve s = solve_from(x0, base_gain_);
  if (region_gains_.empty() || !s.finite) return s;
  const int base_iterations = s.iterations;
  int iterations = base_iterations;
  for (int pass = 0; pass < options_.reweighting_passes; ++pass) {
    const Channels& region_gain = region_gain_near(s.x);
    // A region that zeroes all but a few of the channels used cannot
    // determine the shape: keep the previous solve.
    if (used_count(region_gain) < kMinChannelsUsed) break;
    const Solve next = solve_from(s.x, region_gain);
    iterations += next.iterations;
    if (!next.finite) break;
    s = next;
  }
  s.iterations = iterations;
  return s;
}

template <typename M, int N>
double ShapeEstimator<M, N>::base_cost(const Params& x) {
  model_.evaluate(x, q_model_T_);
  double cost = 0.0;
  for (int i = 0; i < num_channels_; ++i) {
    const double r = base_gain_[i] * screened_[i] * (q_model_T_[i] - q_T_[i]);
    cost += r * r;
  }
  return 0.5 * cost + prior_.cost(shape_model(), x);
}

template <typename M, int N>
void ShapeEstimator<M, N>::finish(const Solve& solve, ShapeEstimate& out) {
  set_params(solve.x, out);
  Eigen::Matrix<double, 3, kDim> J_tip_x;
  model_.ball_positions_m(solve.x, out.ball_m, &J_tip_x);
  out.tip_m = out.ball_m.col(model_.num_balls() - 1);
  out.cost = solve.cost;

  // Gain of the final solve (a region's when Algorithm 1 ran); channels it
  // zeroes do not count as used.
  gain_ = solve.gain->cwiseProduct(screened_);
  for (int i = 0; i < num_channels_; ++i) used_[i] = gain_[i] != 0.0 ? 1.0 : 0.0;
  out.channels_used = static_cast<int>(used_.sum());
  if (cache_.x == solve.x) {
    q_model_T_ = cache_.q_T;
    J_q_x_ = cache_.J_q_x;
  } else {
    model_.evaluate(solve.x, q_model_T_, &J_q_x_);
  }
  const int dof = std::max(1, out.channels_used - kDim);
  const double residual_ss_T2 = (used_.cwiseProduct(q_model_T_ - q_T_)).squaredNorm();
  out.residual_rms_T = std::sqrt(residual_ss_T2 / std::max(1, out.channels_used));
  // Noise sigma_i = sigma * noise_ratio_i: sigma (that of the quietest
  // channels) given, or estimated from the residual in those units.
  const double weighted_ss_T2 = (used_.cwiseProduct(q_model_T_ - q_T_).cwiseQuotient(noise_ratio_)).squaredNorm();
  const double sigma_T = options_.noise_T > 0.0 ? options_.noise_T : std::sqrt(weighted_ss_T2 / dof);
  out.noise_T = sigma_T;
  // Weighted least squares with noise sigma_i on channel i:
  //   Cov = sigma^2 A^-1 (J^T K^4 R^2 J) A^-1,  A = J^T K^2 J,  R = diag(noise_ratio_)
  // (= sigma^2 (J^T J)^-1 for uniform K and R). Summed over G = K J / s with
  // s = max |K J|, so a huge moment cannot overflow A (chi is scale-free):
  //   Cov = sigma^2 / s^2 A'^-1 B' A'^-1,  A' = G^T G,  B' = G^T (K R)^2 G.
  // A prior adds its rows W S to A; their noise is W (one sigma of the
  // quietest channel in residual units), a term of its own in the covariance.
  double s = 0.0;
  for (int i = 0; i < num_channels_; ++i) s = std::max(s, std::abs(gain_[i]) * J_q_x_.row(i).cwiseAbs().maxCoeff());
  if constexpr (kHasPrior) s = std::max(s, prior_.S.cwiseAbs().maxCoeff());
  ParamsCov A = ParamsCov::Zero(), B = ParamsCov::Zero();
  if (s > 0.0 && std::isfinite(s)) {
    for (int i = 0; i < num_channels_; ++i) {  // sums of rank-1 terms: no temporaries
      const Eigen::Matrix<double, 1, kDim> G_i = (gain_[i] / s) * J_q_x_.row(i);
      const ParamsCov GtG_i = G_i.transpose() * G_i;
      const double kr = gain_[i] * noise_ratio_[i];
      A += GtG_i;
      B += kr * kr * GtG_i;
    }
    if constexpr (kHasPrior) A += (prior_.S / s).transpose() * (prior_.S / s);
  }
  out.chi = detail::reciprocal_condition(A);
  const double det = A.determinant();
  out.covariance_known = false;
  if (out.chi > 1e-12 && std::isfinite(det) && det > 0.0) {
    const ParamsCov A_inv = A.inverse();
    ParamsCov cov = (sigma_T / s) * (sigma_T / s) * A_inv * B * A_inv;
    if constexpr (kHasPrior) {
      // The prior's rows W S have noise W (not sigma_T): their own term.
      const ParamsCov G_p = prior_.S / s;
      cov += (prior_.weight / s) * (prior_.weight / s) * A_inv * G_p.transpose() * G_p * A_inv;
    }
    out.params_cov = cov;
    out.tip_cov_m2 = J_tip_x * cov * J_tip_x.transpose();
    out.covariance_known = cov.allFinite() && out.tip_cov_m2.allFinite();
  }
  if (!std::isfinite(out.chi)) out.chi = 0.0;
  // Residual test against the noise model in force (not against this
  // frame's own residual): impossible under the noise -> model mismatch.
  double chi2 = 0.0;
  for (int i = 0; i < num_channels_; ++i) {
    const double r = used_[i] * (q_model_T_[i] - q_T_[i]) / sigma_T_[i];
    chi2 += r * r;
  }
  out.residual_chi2 = chi2;
  out.residual_chi2_bound = mismatch_bound(out.channels_used - kDim);
  if (!out.covariance_known) {
    // Nothing (or nothing finite) is known about the error: infinite, never zero.
    out.params_cov = Params::Constant(std::numeric_limits<double>::infinity()).asDiagonal();
    out.tip_cov_m2 = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()).asDiagonal();
    out.status = EstimateStatus::kUnobservable;
  } else if (!(chi2 <= out.residual_chi2_bound) && out.channels_used > kDim) {
    out.status = EstimateStatus::kModelMismatch;
  } else {
    out.status = solve.converged ? EstimateStatus::kConverged : EstimateStatus::kIterationLimit;
  }
}

template <typename M, int N>
ShapeEstimate ShapeEstimator<M, N>::invalid(ShapeEstimate out, EstimateStatus status) const {
  out.status = status;
  set_params(has_track_ ? track_x_ : Params::Zero(), out);
  model_.ball_positions_m(Params(out.params), out.ball_m);
  out.tip_m = out.ball_m.col(model_.num_balls() - 1);
  out.cost = 0.0;
  out.chi = 0.0;
  out.params_cov.setZero(kDim, kDim);
  out.tip_cov_m2.setZero();
  out.covariance_known = false;
  return out;
}

template <typename M, int N>
void ShapeEstimator<M, N>::check_size(const Channels& q_meas_T) const {
  // One compare; only the error path allocates (the message).
  if (q_meas_T.size() != num_channels_) {
    throw std::invalid_argument("ShapeEstimator: got " + std::to_string(q_meas_T.size()) + " channels, the rig has " +
                                std::to_string(num_channels_));
  }
}

template <typename M, int N>
bool ShapeEstimator<M, N>::no_signal(const Channels& q_T, const Channels& used) const {
  double energy = 0.0;
  for (int i = 0; i < num_channels_; ++i) {
    const double v = used[i] != 0.0 ? q_T[i] / sigma_T_[i] : 0.0;
    energy += v * v;
  }
  // Half the weakest amplitude (a quarter of the energy). Cheap test first:
  // the weakest over all channels bounds the weakest over the used ones.
  if (!(energy < 0.25 * min_grid_energy_)) return false;
  for (Eigen::Index g = 0; g < grid_q_T_.cols(); ++g) {
    double e = 0.0;
    for (int i = 0; i < num_channels_; ++i) {
      const double v = used[i] != 0.0 ? grid_q_T_(i, g) / sigma_T_[i] : 0.0;
      e += v * v;
    }
    if (!(energy < 0.25 * e)) return false;
  }
  return true;
}

template <typename M, int N>
ShapeEstimate ShapeEstimator<M, N>::cold_start(ShapeEstimate out) {
  out.cold_start = true;
  // Score every grid point, then pick the best few that are not neighbours
  // of a better pick (non-maximum suppression), so the candidates cover
  // distinct basins instead of clustering in the best one.
  gain_ = base_gain_.cwiseProduct(screened_);
  for (Eigen::Index g = 0; g < grid_q_T_.cols(); ++g) {
    double cost = 0.0;
    for (int i = 0; i < num_channels_; ++i) {
      const double r = gain_[i] * (grid_q_T_(i, g) - q_T_[i]);
      cost += r * r;
    }
    if constexpr (kHasPrior) cost += grid_prior_cost_[g];
    grid_cost_[g] = cost == cost ? cost : std::numeric_limits<double>::infinity();
  }
  const double suppression_radius = seed_separation_;
  int best_index[kMaxCandidates];
  int kept = 0;
  while (kept < options_.cold_start_candidates) {
    int best = -1;
    for (Eigen::Index g = 0; g < grid_cost_.size(); ++g) {
      if (!(grid_cost_[g] < (best < 0 ? std::numeric_limits<double>::infinity() : grid_cost_[best]))) continue;
      bool suppressed = false;
      for (int c = 0; c < kept && !suppressed; ++c) {
        suppressed = (grid_x_[g] - grid_x_[best_index[c]]).norm() < suppression_radius;
      }
      if (!suppressed) best = static_cast<int>(g);
    }
    if (best < 0) break;
    best_index[kept++] = best;
  }
  // Refine each candidate. Solves may have used different region gains
  // (Algorithm 1), so minima are ranked, deduplicated and judged ambiguous
  // on their cost under the base gain.
  Solve minima[kMaxCandidates];
  double rank_cost[kMaxCandidates];
  Eigen::Vector3d tip_m[kMaxCandidates];
  int num_minima = 0;
  for (int c = 0; c < kept; ++c) {
    const Solve s = solve_with_reweighting(grid_x_[best_index[c]]);
    out.iterations += s.iterations;
    if (!s.finite) continue;
    const double cost = base_cost(s.x);
    const Eigen::Vector3d tip = model_.tip_m(s.x);
    bool duplicate = false;
    for (int k = 0; k < num_minima && !duplicate; ++k) {
      duplicate = (tip_m[k] - tip).norm() < options_.ambiguity_tip_distance_m;
      if (duplicate && cost < rank_cost[k]) {
        minima[k] = s;
        rank_cost[k] = cost;
        tip_m[k] = tip;
      }
    }
    if (!duplicate) {
      minima[num_minima] = s;
      tip_m[num_minima] = tip;
      rank_cost[num_minima++] = cost;
    }
  }
  if (num_minima == 0) return invalid(out, EstimateStatus::kSolverFailure);
  int order[kMaxCandidates];
  for (int k = 0; k < num_minima; ++k) order[k] = k;
  std::sort(order, order + num_minima, [&](int a, int b) { return rank_cost[a] < rank_cost[b]; });
  finish(minima[order[0]], out);
  if (num_minima > 1) {
    out.runner_up_params = minima[order[1]].x;
    // Near-equal: within the ratio of the larger cost, floored at the cost
    // that noise of the current level would give (base-gain units, uT^2).
    const double sigma_units = out.noise_T / kDefaultGainScale_T;
    const double noise_cost = 0.5 * out.channels_used * sigma_units * sigma_units;
    const double best = rank_cost[order[0]], second = rank_cost[order[1]];
    out.ambiguous = second - best <= options_.ambiguity_cost_ratio * std::max({second, noise_cost, 1e-12});
  } else {
    out.runner_up_params = out.params;
    out.ambiguous = false;
  }
  return out;
}

template <typename M, int N>
ShapeEstimate ShapeEstimator<M, N>::estimate(const Channels& q_meas_T) {
  check_size(q_meas_T);
  ShapeEstimate out;
  if (prepare(q_meas_T, out) < kMinChannelsUsed) return invalid(out, EstimateStatus::kInvalidInput);
  if (no_signal(q_T_, screened_)) return invalid(out, EstimateStatus::kNoSignal);
  out = cold_start(out);
  if (out.status != EstimateStatus::kSolverFailure) {
    has_track_ = true;
    track_x_ = out.params;
    track_rms_T_ = out.residual_rms_T;
  }
  return out;
}

template <typename M, int N>
ShapeEstimate ShapeEstimator<M, N>::track(const Channels& q_meas_T) {
  check_size(q_meas_T);
  if (!has_track_) return estimate(q_meas_T);
  ShapeEstimate out;
  if (prepare(q_meas_T, out) < kMinChannelsUsed) return invalid(out, EstimateStatus::kInvalidInput);
  if (no_signal(q_T_, screened_)) return invalid(out, EstimateStatus::kNoSignal);
  const Solve warm = solve_with_reweighting(track_x_);
  ShapeEstimate result = out;
  result.iterations = warm.iterations;
  if (warm.finite) finish(warm, result);
  // Lost: no finite solve, a residual far above the running level or
  // impossible under the noise, or stuck on the boundary with a residual
  // well above it.
  const double reference_rms = std::max(track_rms_T_, options_.track_noise_floor_T);
  const double ratio = warm.finite ? (result.residual_rms_T * result.residual_rms_T) / (reference_rms * reference_rms)
                                   : std::numeric_limits<double>::infinity();
  const bool lost = ratio > options_.lost_track_cost_ratio || (on_boundary(warm.x) && ratio > 4.0) ||
                    (warm.finite && result.status == EstimateStatus::kModelMismatch);
  if (lost) {
    ShapeEstimate cold = cold_start(out);
    cold.iterations += warm.iterations;
    const bool cold_better = cold.status != EstimateStatus::kSolverFailure &&
                             (!warm.finite || cold.residual_rms_T < result.residual_rms_T * (1.0 - 1e-9));
    if (cold_better) {
      cold.lost_track_recovered = true;
      result = cold;
    } else if (!warm.finite) {
      return invalid(out, EstimateStatus::kSolverFailure);
    }
  }
  track_x_ = result.params;
  // A mismatched frame says nothing of the rig's residual level.
  if (result.status == EstimateStatus::kModelMismatch) return result;
  // Running residual level: a slow average, so one noisy frame cannot raise
  // the threshold much, and a recovered frame restarts it.
  track_rms_T_ = (lost || track_rms_T_ == 0.0) ? result.residual_rms_T : 0.9 * track_rms_T_ + 0.1 * result.residual_rms_T;
  return result;
}

// Compiled once in the ballchain::model library (estimator_instances.cpp);
// define BALLCHAIN_HEADER_ONLY to instantiate them in your own code instead.
#ifndef BALLCHAIN_HEADER_ONLY
extern template class ShapeEstimator<ConstantCurvature, Eigen::Dynamic>;
extern template class ShapeEstimator<ConstantCurvature, 12>;
#endif

/// The paper's estimator: one constant-curvature section (parameters gamma).
template <int kNumChannels = Eigen::Dynamic>
using CcShapeEstimator = ShapeEstimator<ConstantCurvature, kNumChannels>;

}  // namespace ballchain
