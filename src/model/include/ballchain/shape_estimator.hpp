// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// ShapeEstimator: the chain's shape gamma from one field sample q_meas.
//
//   minimise 0.5 |K (q(gamma) - (q_meas - offsets))|^2  over |gamma| <= pi
//
// with K diagonal per channel (0 drops a channel; docs/estimator.md). The
// base gain weighs each channel by 1/sigma of the setup's noise model
// (channel_noise.hpp: the datasheet noise of each sensor's settings, z being
// noisier than x and y), scaled so that the quietest channels have
// 1 / kDefaultGainScale_T: residuals stay in microtesla at their noise.
//
// - track(q): warm start from the previous estimate, Levenberg-Marquardt on
//   ceres::TinySolver with the model's analytic Jacobian; a minimum beyond
//   |gamma| = pi is re-solved on the boundary (phi only). Detects a lost
//   track (failed solve, residual jump, stuck on the |gamma| = pi boundary)
//   and then falls back to a cold start by itself.
// - estimate(q): cold start. Scores a grid over the disk precomputed at
//   construction, refines the best few with LM, returns the best; reports
//   a second distinct minimum of near-equal cost as ambiguity.
// - Algorithm 1 of the paper: with a region_gains table in the setup, after
//   a solve take the nearest centre's gains K_k and solve again, N passes.
//
// Latency and allocation contract: track() and estimate() never allocate
// (all buffers are members sized at construction; a test runs them under
// Eigen's malloc guard). kNumChannels = 3 m fixes the sizes at compile time
// (12 for the paper's four sensors); Eigen::Dynamic works for any array.
// Not thread-safe: one estimator per stream. Depends on Eigen and Ceres only.

#include <ceres/tiny_solver.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/estimator_options.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/rig_model.hpp"

namespace ballchain {

/// Default channel gain: residuals in microtesla (1 / 1e-6 T).
inline constexpr double kDefaultGainScale_T = 1e-6;
/// A solve needs at least this many usable channels (2 unknowns + 1).
inline constexpr int kMinUsableChannels = 3;

enum class EstimateStatus : std::int8_t {
  /// LM stopped on a tolerance (gradient, step size, cost change or cost).
  kConverged = 0,
  /// LM used options.max_iterations without meeting a tolerance; the result
  /// is the best point it found.
  kIterationLimit = 1,
  /// Fewer than kMinUsableChannels channels were finite, unsaturated and of
  /// non-zero gain. gamma is the previous estimate (straight if none); the
  /// track is kept; cost, covariance and chi are 0.
  kInvalidInput = 2,
  // 3 is retired (0.1's kLostTrackRecovered: now ShapeEstimate::lost_track_recovered,
  // beside the status of the solve that recovered).
  /// The model gave a non-finite field at every candidate (a sensor on a
  /// ball centre); gamma is the previous estimate.
  kSolverFailure = 4,
  /// The residual is impossible under the noise model: the chi-square of
  /// the residual weighted by each channel's sigma exceeds its quantile at
  /// kMismatchTailProbability (dof = channels used - 2). Wrong setup,
  /// miscalibration, a disturbed field; the best fit is returned.
  kModelMismatch = 5,
  /// The field is weaker than any shape of the chain makes (under half the
  /// weakest over the cold-start grid, noise-weighted): the chain is absent
  /// or the sensors dead. Previous estimate returned, track kept; no solve.
  kNoSignal = 6,
  /// The data do not determine the shape: chi ~ 0 (no field changes with
  /// gamma) or the covariance overflows. gamma_cov and tip_cov_m2 are
  /// infinite on the diagonal and covariance_known is false.
  kUnobservable = 7,
};

/// False-alarm probability of the kModelMismatch test on frames that fit
/// the noise model (a residual this unlikely is called a mismatch).
inline constexpr double kMismatchTailProbability = 1e-4;

const char* to_string(EstimateStatus status);

struct ShapeEstimate {
  EstimateStatus status = EstimateStatus::kInvalidInput;
  /// The one test of "this estimate may be used": the solve converged (on a
  /// warm start, a cold start or a recovery). Server, monitor and tests share it.
  bool usable() const { return status == EstimateStatus::kConverged; }
  Eigen::Vector2d gamma = Eigen::Vector2d::Zero();
  double phi_rad = 0.0;
  double psi_rad = 0.0;
  Eigen::Vector3d tip_m = Eigen::Vector3d::Zero();
  /// Ball centres p_1..p_n, world frame (3 x n; fixed capacity, no heap).
  Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::ColMajor, 3, FieldModel::kMaxBalls> ball_m;
  /// 0.5 |K (q(gamma) - q_meas)|^2 at the solution, residual units (uT^2 by default).
  double cost = 0.0;
  /// RMS over used channels of q(gamma) - q_meas, tesla.
  double residual_rms_T = 0.0;
  /// LM iterations, summed over all solves behind this estimate.
  int iterations = 0;
  /// Reciprocal condition number sigma_min / sigma_max of K J at the solution.
  double chi = 0.0;
  /// Covariance of gamma (rad^2) and of the tip (m^2), from the weighted
  /// normal equations and the noise level below.
  Eigen::Matrix2d gamma_cov = Eigen::Matrix2d::Zero();
  Eigen::Matrix3d tip_cov_m2 = Eigen::Matrix3d::Zero();
  /// The covariances above are finite numbers from this solve. False for
  /// kInvalidInput, kSolverFailure, kNoSignal (zeros there) and
  /// kUnobservable (infinite): writers print them as unknown.
  bool covariance_known = false;
  /// Sum over used channels of (residual / channel sigma in force)^2 and the
  /// bound it was held against (kModelMismatch above it).
  double residual_chi2 = 0.0, residual_chi2_bound = 0.0;
  /// Noise standard deviation used for the covariance, tesla, that of the
  /// quietest channels (x, y; the others scaled by the noise model,
  /// channel_noise.hpp): options.noise_T, or estimated from this solve's residual.
  double noise_T = 0.0;
  int channels_used = 0;
  /// Channels dropped from this estimate, bit i for channel i (first 64):
  /// not finite (NaN, inf), or saturated (|value| >= the sensor's range_T).
  std::uint64_t dropped_not_finite = 0, dropped_saturated = 0;
  /// This result came from the cold start (estimate(), or track()'s fallback).
  bool cold_start = false;
  /// track() judged the warm start lost and the cold start found a better
  /// minimum, which is returned (the track continues from it); `status` is
  /// that solve's.
  bool lost_track_recovered = false;
  /// A second, distinct minimum has near-equal cost (cold start only).
  bool ambiguous = false;
  Eigen::Vector2d runner_up_gamma = Eigen::Vector2d::Zero();
};

template <int kNumChannels = Eigen::Dynamic>
class ShapeEstimator {
 public:
  using Channels = Eigen::Matrix<double, kNumChannels, 1>;

  /// Throws std::invalid_argument when kNumChannels does not match the setup,
  /// the rig has no sensor, a sensor's range, sigma or offset is not a
  /// finite (positive) number, or the options are out of range (start-up only).
  explicit ShapeEstimator(const RigModel& rig) : ShapeEstimator(rig, rig.estimator) {}
  ShapeEstimator(const RigModel& rig, const EstimatorOptions& options);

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

  const FieldModel& model() const { return model_; }
  int num_channels() const { return num_channels_; }
  /// Grid points scored by the cold start.
  int grid_size() const { return static_cast<int>(grid_q_T_.cols()); }

 private:
  static constexpr int kMaxCandidates = EstimatorOptions::kMaxColdStartCandidates;

  // Residuals of TinySolver, f = K (q(gamma) - q_meas). Interior: the
  // parameters are gamma itself. Boundary (|gamma| = pi, the chain bent
  // fully): the one parameter is phi, gamma = pi (-sin phi, cos phi). The
  // model is smooth beyond pi, so the interior solve runs unconstrained and
  // the boundary solve takes over when it ends outside the disk.
  struct ModelCache {
    // The last evaluation with a Jacobian (unweighted), so finish() need not
    // evaluate again at the solution.
    Eigen::Vector2d gamma = Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
    Channels q_T;
    Eigen::Matrix<double, kNumChannels, 2> J_q_gamma;
  };
  template <int kNumParameters>
  struct Residual {
    using Scalar = double;
    enum { NUM_RESIDUALS = kNumChannels, NUM_PARAMETERS = kNumParameters };
    const FieldModel* model = nullptr;
    const Channels* q_meas_T = nullptr;
    const Channels* gain = nullptr;
    ModelCache* cache = nullptr;
    int num_channels = 0;
    int NumResiduals() const { return num_channels; }
    int NumParameters() const { return kNumParameters; }
    bool operator()(const double* x, double* residuals, double* jacobian) const;
  };
  using InteriorSolver = ceres::TinySolver<Residual<2>>;
  using BoundarySolver = ceres::TinySolver<Residual<1>>;

  struct Solve {
    Eigen::Vector2d gamma;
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
    r.cache = &cache_;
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
  static Eigen::Vector2d boundary_gamma(double phi_rad) { return gamma_from_phi_psi(phi_rad, kPi); }
  // Channel preparation: offsets, drops; returns the number of usable channels.
  int prepare(const Channels& q_meas_T, ShapeEstimate& out);
  Solve solve_from(const Eigen::Vector2d& gamma0, const Channels& gain);
  // Base solve, then Algorithm 1's passes when the setup has region gains.
  Solve solve_with_reweighting(const Eigen::Vector2d& gamma0);
  // Cost under the base gain: the one metric on which solves that used
  // different region gains can be compared.
  double base_cost(const Eigen::Vector2d& gamma);
  int usable_count(const Channels& gain) const { return (gain.cwiseProduct(usable_).array() != 0.0).count(); }
  const Channels& region_gain_near(const Eigen::Vector2d& gamma) const;
  ShapeEstimate cold_start(ShapeEstimate out);
  void finish(const Solve& solve, ShapeEstimate& out);
  ShapeEstimate invalid(ShapeEstimate out, EstimateStatus status) const;
  void check_size(const Channels& q_meas_T) const;
  static bool on_boundary(const Eigen::Vector2d& gamma) { return gamma.norm() > kPi * (1.0 - 1e-9); }

  FieldModel model_;
  EstimatorOptions options_;
  int num_channels_;
  Channels offset_T_;
  Channels range_T_;
  Channels base_gain_;               // 1 / kDefaultGainScale_T * noise_ratio_^-1 per channel
  Channels noise_ratio_;             // sigma_i / min sigma of the noise model (>= 1)
  Channels sigma_T_;                 // channel sigma in force: noise_T * noise_ratio_, else the rig's
  std::vector<double> mismatch_bound_;  // chi-square quantile by dof, sized at construction
  Eigen::VectorXd grid_energy_;      // |q / sigma|^2 over all channels at each grid point
  double min_grid_energy_ = 0.0;
  std::vector<Eigen::Vector2d> region_centres_;
  std::vector<Channels> region_gains_;
  Eigen::Matrix<double, kNumChannels, Eigen::Dynamic> grid_q_T_;  // q at each grid point
  std::vector<Eigen::Vector2d> grid_gamma_;
  Eigen::VectorXd grid_cost_;  // scratch of the cold start, one per grid point

  // Per-call scratch (members, so nothing is allocated per call).
  Channels q_T_;        // measurement with offsets removed, dropped channels 0
  Channels usable_;     // 1 for a usable channel, 0 for a dropped one
  Channels used_;       // usable and of non-zero gain in the final solve
  Channels gain_;       // gain of the current solve, masked by usable_
  Channels q_model_T_;
  Eigen::Matrix<double, kNumChannels, 2> J_q_gamma_;
  ModelCache cache_;
  InteriorSolver interior_solver_;
  BoundarySolver boundary_solver_;

  bool has_track_ = false;
  Eigen::Vector2d track_gamma_ = Eigen::Vector2d::Zero();
  double track_rms_T_ = 0.0;  // running residual RMS of tracked frames
};

// ---------------------------------------------------------------------------
// Implementation

inline const char* to_string(EstimateStatus status) {
  switch (status) {
    case EstimateStatus::kConverged: return "converged";
    case EstimateStatus::kIterationLimit: return "iteration_limit";
    case EstimateStatus::kInvalidInput: return "invalid_input";
    case EstimateStatus::kSolverFailure: return "solver_failure";
    case EstimateStatus::kModelMismatch: return "model_mismatch";
    case EstimateStatus::kNoSignal: return "no_signal";
    case EstimateStatus::kUnobservable: return "unobservable";
  }
  return "unknown";
}

namespace detail {

/// sigma_min / sigma_max of a matrix with two columns, from its 2x2 Gram matrix.
inline double reciprocal_condition(const Eigen::Matrix2d& gram) {
  const double half_trace = 0.5 * gram.trace();
  const double det = gram.determinant();
  const double disc = std::sqrt(std::max(0.0, half_trace * half_trace - det));
  const double lambda_max = half_trace + disc;
  const double lambda_min = std::max(0.0, half_trace - disc);
  return lambda_max > 0.0 ? std::sqrt(lambda_min / lambda_max) : 0.0;
}

/// Regularised upper incomplete gamma Q(a, x) (series / continued fraction).
inline double gamma_q(double a, double x) {
  if (x <= 0.0) return 1.0;
  const double log_prefix = -x + a * std::log(x) - std::lgamma(a);
  if (x < a + 1.0) {
    double term = 1.0 / a, sum = term;
    for (int n = 1; n < 1000; ++n) {
      term *= x / (a + n);
      sum += term;
      if (std::abs(term) < std::abs(sum) * 1e-16) break;
    }
    return 1.0 - sum * std::exp(log_prefix);
  }
  const double tiny = 1e-300;
  double b = x + 1.0 - a, c = 1.0 / tiny, d = 1.0 / b, h = d;
  for (int i = 1; i < 1000; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < tiny) d = tiny;
    c = b + an / c;
    if (std::abs(c) < tiny) c = tiny;
    d = 1.0 / d;
    const double delta = d * c;
    h *= delta;
    if (std::abs(delta - 1.0) < 1e-16) break;
  }
  return std::exp(log_prefix) * h;
}

/// x with P(chi^2_dof > x) = tail (bisection; start-up only).
inline double chi_square_quantile_upper(int dof, double tail) {
  if (dof <= 0) return 0.0;
  double lo = 0.0, hi = 10.0 * dof + 200.0;
  while (gamma_q(0.5 * dof, 0.5 * hi) > tail && hi < 1e7) hi *= 2.0;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (gamma_q(0.5 * dof, 0.5 * mid) > tail ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

}  // namespace detail

template <int N>
template <int P>
bool ShapeEstimator<N>::Residual<P>::operator()(const double* x, double* residuals, double* jacobian) const {
  // P == 2: x = gamma. P == 1: x = phi on the boundary circle.
  const Eigen::Vector2d gamma = P == 2 ? Eigen::Vector2d(x[0], x[1]) : boundary_gamma(x[0]);
  Eigen::Map<Channels> r(residuals, num_channels);
  if (jacobian != nullptr) {
    model->evaluate(gamma, r, &cache->J_q_gamma);
    cache->gamma = gamma;
    cache->q_T = r;
    const Eigen::RowVector2d dgamma_dphi = kPi * Eigen::RowVector2d(-std::cos(x[0]), -std::sin(x[0]));
    for (int i = 0; i < num_channels; ++i) {  // row by row: no temporaries
      const Eigen::RowVector2d row = (*gain)[i] * cache->J_q_gamma.row(i);
      if (P == 2) {
        jacobian[i] = row[0];
        jacobian[num_channels + i] = row[1];
      } else {
        jacobian[i] = row.dot(dgamma_dphi);
      }
    }
  } else {
    model->evaluate(gamma, r);
  }
  r = gain->cwiseProduct(r - *q_meas_T);
  return r.allFinite();
}

template <int N>
ShapeEstimator<N>::ShapeEstimator(const RigModel& rig, const EstimatorOptions& options)
    : model_(rig), options_(options), num_channels_(rig.num_channels()) {
  if (N != Eigen::Dynamic && N != num_channels_) {
    throw std::invalid_argument("ShapeEstimator<" + std::to_string(N) + ">: the rig has " +
                                std::to_string(num_channels_) + " channels");
  }
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument(why);
  if (!std::isfinite(options_.noise_T)) throw std::invalid_argument("estimator.noise_T: must be finite");
  if (rig.num_sensors() < 1) throw std::invalid_argument("ShapeEstimator: the rig has no sensor");
  const int n = num_channels_;
  offset_T_.resize(n);
  range_T_.resize(n);
  for (int j = 0; j < rig.num_sensors(); ++j) {
    const SensorModel& s = rig.sensors[j];
    // A non-finite or non-positive value here would turn every drop test and
    // weight into NaN: refuse it at start-up.
    if (!s.offset_T.allFinite() || !(s.range_T > 0.0) || !(s.sigma_T.array() > 0.0).all() || !s.sigma_T.allFinite()) {
      throw std::invalid_argument("ShapeEstimator: sensor " + std::to_string(j) +
                                  ": offset_T must be finite, range_T and sigma_T positive and finite");
    }
    offset_T_.template segment<3>(3 * j) = s.offset_T;
    range_T_.template segment<3>(3 * j).setConstant(s.range_T);
  }
  const Eigen::VectorXd sigma = rig.channel_sigma_T();
  noise_ratio_ = sigma / sigma.minCoeff();
  base_gain_ = noise_ratio_.cwiseInverse() / kDefaultGainScale_T;
  sigma_T_ = options_.noise_T > 0.0 ? Channels(options_.noise_T * noise_ratio_) : Channels(sigma);
  mismatch_bound_.assign(n + 1, 0.0);
  for (int k = 1; k <= n; ++k) mismatch_bound_[k] = detail::chi_square_quantile_upper(k, kMismatchTailProbability);
  for (const RegionGain& g : rig.region_gains) {
    region_centres_.push_back(g.gamma);
    region_gains_.push_back(g.gain);
  }
  // Polar grid: the centre, then ring i (rho = pi i / R) with
  // max(3, outer * i / R) points, staggered by half a step on odd rings.
  grid_gamma_.push_back(Eigen::Vector2d::Zero());
  for (int i = 1; i <= options_.grid_rings; ++i) {
    const double rho = kPi * i / options_.grid_rings;
    const int points = std::max(3, options_.grid_outer_points * i / options_.grid_rings);
    for (int p = 0; p < points; ++p) {
      const double angle = 2.0 * kPi * (p + 0.5 * (i % 2)) / points;
      grid_gamma_.push_back(rho * Eigen::Vector2d(std::cos(angle), std::sin(angle)));
    }
  }
  grid_q_T_.resize(n, static_cast<Eigen::Index>(grid_gamma_.size()));
  for (std::size_t g = 0; g < grid_gamma_.size(); ++g) {
    Channels q(n);
    model_.evaluate(grid_gamma_[g], q);
    grid_q_T_.col(static_cast<Eigen::Index>(g)) = q;
  }
  grid_cost_.resize(grid_q_T_.cols());
  grid_energy_.resize(grid_q_T_.cols());
  for (Eigen::Index g = 0; g < grid_q_T_.cols(); ++g) {
    const double e = grid_q_T_.col(g).cwiseQuotient(sigma_T_).squaredNorm();
    grid_energy_[g] = e == e ? e : std::numeric_limits<double>::infinity();  // a sensor on a ball centre
  }
  min_grid_energy_ = grid_energy_.minCoeff();
  q_T_.resize(n);
  usable_.resize(n);
  used_.resize(n);
  gain_.resize(n);
  q_model_T_.resize(n);
  J_q_gamma_.resize(n, 2);
  cache_.q_T.resize(n);
  cache_.J_q_gamma.resize(n, 2);
  configure(interior_solver_.options);
  configure(boundary_solver_.options);
  // Size both solvers' buffers now (dynamic sizes allocate on first use), so
  // no later call allocates, whichever path it takes.
  q_T_ = grid_q_T_.col(0);
  usable_.setOnes();
  gain_ = base_gain_;
  Eigen::Vector2d x = Eigen::Vector2d::Zero();
  Eigen::Matrix<double, 1, 1> phi = Eigen::Matrix<double, 1, 1>::Zero();
  interior_solver_.Solve(make_residual<2>(), &x);
  boundary_solver_.Solve(make_residual<1>(), &phi);
}

template <int N>
int ShapeEstimator<N>::prepare(const Channels& q_meas_T, ShapeEstimate& out) {
  int used = 0;
  out.dropped_not_finite = 0;
  out.dropped_saturated = 0;
  for (int i = 0; i < num_channels_; ++i) {
    const double raw = q_meas_T[i];
    const std::uint64_t bit = i < 64 ? (std::uint64_t{1} << i) : 0;
    bool ok = true;
    if (!std::isfinite(raw)) {
      out.dropped_not_finite |= bit;
      ok = false;
    } else if (std::abs(raw) >= range_T_[i]) {
      out.dropped_saturated |= bit;
      ok = false;
    }
    usable_[i] = ok ? 1.0 : 0.0;
    q_T_[i] = ok ? raw - offset_T_[i] : 0.0;
    used += ok ? 1 : 0;
  }
  out.channels_used = used;
  return used;
}

template <int N>
typename ShapeEstimator<N>::Solve ShapeEstimator<N>::solve_from(const Eigen::Vector2d& gamma0, const Channels& gain) {
  gain_ = gain.cwiseProduct(usable_);
  Solve s;
  s.gain = &gain;
  Eigen::Vector2d x = gamma0;
  const auto& interior = interior_solver_.Solve(make_residual<2>(), &x);
  s.iterations = interior.iterations;
  if (x.norm() <= kPi) {
    s.gamma = x;
    s.cost = interior.final_cost;
    s.converged = interior.status != InteriorSolver::HIT_MAX_ITERATIONS;
  } else {
    // Ended outside the workspace: the constrained minimum is on the circle.
    Eigen::Matrix<double, 1, 1> phi(phi_from_gamma(x));
    const auto& boundary = boundary_solver_.Solve(make_residual<1>(), &phi);
    s.iterations += boundary.iterations;
    s.gamma = boundary_gamma(phi[0]);
    s.cost = boundary.final_cost;
    s.converged = boundary.status != BoundarySolver::HIT_MAX_ITERATIONS;
  }
  s.finite = std::isfinite(s.cost) && s.gamma.allFinite();
  return s;
}

template <int N>
const typename ShapeEstimator<N>::Channels& ShapeEstimator<N>::region_gain_near(const Eigen::Vector2d& gamma) const {
  std::size_t best = 0;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < region_centres_.size(); ++k) {
    const double d2 = (region_centres_[k] - gamma).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      best = k;
    }
  }
  return region_gains_[best];
}

template <int N>
typename ShapeEstimator<N>::Solve ShapeEstimator<N>::solve_with_reweighting(const Eigen::Vector2d& gamma0) {
  Solve s = solve_from(gamma0, base_gain_);
  if (region_gains_.empty() || !s.finite) return s;
  const int base_iterations = s.iterations;
  int iterations = base_iterations;
  for (int pass = 0; pass < options_.reweighting_passes; ++pass) {
    const Channels& region_gain = region_gain_near(s.gamma);
    // A region that zeroes all but a few of the usable channels cannot
    // determine the shape: keep the previous solve.
    if (usable_count(region_gain) < kMinUsableChannels) break;
    const Solve next = solve_from(s.gamma, region_gain);
    iterations += next.iterations;
    if (!next.finite) break;
    s = next;
  }
  s.iterations = iterations;
  return s;
}

template <int N>
double ShapeEstimator<N>::base_cost(const Eigen::Vector2d& gamma) {
  model_.evaluate(gamma, q_model_T_);
  double cost = 0.0;
  for (int i = 0; i < num_channels_; ++i) {
    const double r = base_gain_[i] * usable_[i] * (q_model_T_[i] - q_T_[i]);
    cost += r * r;
  }
  return 0.5 * cost;
}

template <int N>
void ShapeEstimator<N>::finish(const Solve& solve, ShapeEstimate& out) {
  out.gamma = solve.gamma;
  out.psi_rad = psi_from_gamma(solve.gamma);
  out.phi_rad = phi_from_gamma(solve.gamma);
  Eigen::Matrix<double, 3, 2> J_tip_gamma;
  model_.ball_positions_m(solve.gamma, out.ball_m, &J_tip_gamma);
  out.tip_m = out.ball_m.col(model_.num_balls() - 1);
  out.cost = solve.cost;

  // Gain of the final solve (a region's when Algorithm 1 ran); channels it
  // zeroes do not count as used.
  gain_ = solve.gain->cwiseProduct(usable_);
  for (int i = 0; i < num_channels_; ++i) used_[i] = gain_[i] != 0.0 ? 1.0 : 0.0;
  out.channels_used = static_cast<int>(used_.sum());
  if (cache_.gamma == solve.gamma) {
    q_model_T_ = cache_.q_T;
    J_q_gamma_ = cache_.J_q_gamma;
  } else {
    model_.evaluate(solve.gamma, q_model_T_, &J_q_gamma_);
  }
  const int dof = std::max(1, out.channels_used - 2);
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
  double s = 0.0;
  for (int i = 0; i < num_channels_; ++i) s = std::max(s, std::abs(gain_[i]) * J_q_gamma_.row(i).cwiseAbs().maxCoeff());
  Eigen::Matrix2d A = Eigen::Matrix2d::Zero(), B = Eigen::Matrix2d::Zero();
  if (s > 0.0 && std::isfinite(s)) {
    for (int i = 0; i < num_channels_; ++i) {  // sums of rank-1 terms: no temporaries
      const Eigen::RowVector2d G_i = (gain_[i] / s) * J_q_gamma_.row(i);
      const Eigen::Matrix2d GtG_i = G_i.transpose() * G_i;
      const double kr = gain_[i] * noise_ratio_[i];
      A += GtG_i;
      B += kr * kr * GtG_i;
    }
  }
  out.chi = detail::reciprocal_condition(A);
  const double det = A.determinant();
  out.covariance_known = false;
  if (out.chi > 1e-12 && std::isfinite(det) && det > 0.0) {
    const Eigen::Matrix2d A_inv = A.inverse();
    out.gamma_cov = (sigma_T / s) * (sigma_T / s) * A_inv * B * A_inv;
    out.tip_cov_m2 = J_tip_gamma * out.gamma_cov * J_tip_gamma.transpose();
    out.covariance_known = out.gamma_cov.allFinite() && out.tip_cov_m2.allFinite();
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
  out.residual_chi2_bound = mismatch_bound(out.channels_used - 2);
  if (!out.covariance_known) {
    // Nothing (or nothing finite) is known about the error: infinite, never zero.
    out.gamma_cov = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity()).asDiagonal();
    out.tip_cov_m2 = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()).asDiagonal();
    out.status = EstimateStatus::kUnobservable;
  } else if (!(chi2 <= out.residual_chi2_bound) && out.channels_used > 2) {
    out.status = EstimateStatus::kModelMismatch;
  } else {
    out.status = solve.converged ? EstimateStatus::kConverged : EstimateStatus::kIterationLimit;
  }
}

template <int N>
ShapeEstimate ShapeEstimator<N>::invalid(ShapeEstimate out, EstimateStatus status) const {
  out.status = status;
  out.gamma = has_track_ ? track_gamma_ : Eigen::Vector2d::Zero();
  out.psi_rad = psi_from_gamma(out.gamma);
  out.phi_rad = phi_from_gamma(out.gamma);
  model_.ball_positions_m(out.gamma, out.ball_m);
  out.tip_m = out.ball_m.col(model_.num_balls() - 1);
  out.cost = 0.0;
  out.chi = 0.0;
  out.gamma_cov.setZero();
  out.tip_cov_m2.setZero();
  out.covariance_known = false;
  return out;
}

template <int N>
void ShapeEstimator<N>::check_size(const Channels& q_meas_T) const {
  // One compare; only the error path allocates (the message).
  if (q_meas_T.size() != num_channels_) {
    throw std::invalid_argument("ShapeEstimator: got " + std::to_string(q_meas_T.size()) + " channels, the rig has " +
                                std::to_string(num_channels_));
  }
}

template <int N>
bool ShapeEstimator<N>::no_signal(const Channels& q_T, const Channels& used) const {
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

template <int N>
ShapeEstimate ShapeEstimator<N>::cold_start(ShapeEstimate out) {
  out.cold_start = true;
  // Score every grid point, then pick the best few that are not neighbours
  // of a better pick (non-maximum suppression), so the candidates cover
  // distinct basins instead of clustering in the best one.
  gain_ = base_gain_.cwiseProduct(usable_);
  for (Eigen::Index g = 0; g < grid_q_T_.cols(); ++g) {
    double cost = 0.0;
    for (int i = 0; i < num_channels_; ++i) {
      const double r = gain_[i] * (grid_q_T_(i, g) - q_T_[i]);
      cost += r * r;
    }
    grid_cost_[g] = cost == cost ? cost : std::numeric_limits<double>::infinity();
  }
  const double suppression_radius = 1.5 * kPi / options_.grid_rings;
  int best_index[kMaxCandidates];
  int kept = 0;
  while (kept < options_.cold_start_candidates) {
    int best = -1;
    for (Eigen::Index g = 0; g < grid_cost_.size(); ++g) {
      if (!(grid_cost_[g] < (best < 0 ? std::numeric_limits<double>::infinity() : grid_cost_[best]))) continue;
      bool suppressed = false;
      for (int c = 0; c < kept && !suppressed; ++c) {
        suppressed = (grid_gamma_[g] - grid_gamma_[best_index[c]]).norm() < suppression_radius;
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
    const Solve s = solve_with_reweighting(grid_gamma_[best_index[c]]);
    out.iterations += s.iterations;
    if (!s.finite) continue;
    const double cost = base_cost(s.gamma);
    const Eigen::Vector3d tip = model_.tip_m(s.gamma);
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
    out.runner_up_gamma = minima[order[1]].gamma;
    // Near-equal: within the ratio of the larger cost, floored at the cost
    // that noise of the current level would give (base-gain units, uT^2).
    const double sigma_units = out.noise_T / kDefaultGainScale_T;
    const double noise_cost = 0.5 * out.channels_used * sigma_units * sigma_units;
    const double best = rank_cost[order[0]], second = rank_cost[order[1]];
    out.ambiguous = second - best <= options_.ambiguity_cost_ratio * std::max({second, noise_cost, 1e-12});
  } else {
    out.runner_up_gamma = out.gamma;
    out.ambiguous = false;
  }
  return out;
}

template <int N>
ShapeEstimate ShapeEstimator<N>::estimate(const Channels& q_meas_T) {
  check_size(q_meas_T);
  ShapeEstimate out;
  if (prepare(q_meas_T, out) < kMinUsableChannels) return invalid(out, EstimateStatus::kInvalidInput);
  if (no_signal(q_T_, usable_)) return invalid(out, EstimateStatus::kNoSignal);
  out = cold_start(out);
  if (out.status != EstimateStatus::kSolverFailure) {
    has_track_ = true;
    track_gamma_ = out.gamma;
    track_rms_T_ = out.residual_rms_T;
  }
  return out;
}

template <int N>
ShapeEstimate ShapeEstimator<N>::track(const Channels& q_meas_T) {
  check_size(q_meas_T);
  if (!has_track_) return estimate(q_meas_T);
  ShapeEstimate out;
  if (prepare(q_meas_T, out) < kMinUsableChannels) return invalid(out, EstimateStatus::kInvalidInput);
  if (no_signal(q_T_, usable_)) return invalid(out, EstimateStatus::kNoSignal);
  const Solve warm = solve_with_reweighting(track_gamma_);
  ShapeEstimate result = out;
  result.iterations = warm.iterations;
  if (warm.finite) finish(warm, result);
  // Lost: no finite solve, a residual far above the running level or
  // impossible under the noise, or stuck on the boundary with a residual
  // well above it.
  const double reference_rms = std::max(track_rms_T_, options_.track_noise_floor_T);
  const double ratio = warm.finite ? (result.residual_rms_T * result.residual_rms_T) / (reference_rms * reference_rms)
                                   : std::numeric_limits<double>::infinity();
  const bool lost = ratio > options_.lost_track_cost_ratio || (on_boundary(warm.gamma) && ratio > 4.0) ||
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
  track_gamma_ = result.gamma;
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
extern template class ShapeEstimator<Eigen::Dynamic>;
extern template class ShapeEstimator<12>;
#endif

}  // namespace ballchain
