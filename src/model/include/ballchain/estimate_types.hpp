// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// What the estimator returns, whatever the shape model: the status words,
// and ShapeEstimate (no template parameter, fixed capacity, no heap), which
// crosses into files, LCM messages and Python.

#include <Eigen/Core>
#include <cstdint>
#include <limits>

#include "ballchain/shape_model.hpp"

namespace ballchain {

/// Default channel gain: residuals in microtesla (1 / 1e-6 T).
inline constexpr double kDefaultGainScale_T = 1e-6;
/// A solve of a model with kDim parameters needs at least kDim + 1 channels
/// used (channel_screen.hpp) (ShapeEstimator<M, N>::kMinChannelsUsed); this is CC's (2 + 1).
inline constexpr int kMinChannelsUsed = 3;

enum class EstimateStatus : std::int8_t {
  /// LM stopped on a tolerance (gradient, step size, cost change or cost).
  kConverged = 0,
  /// LM used options.max_iterations without meeting a tolerance; the result
  /// is the best point it found.
  kIterationLimit = 1,
  /// Fewer than kMinChannelsUsed channels were finite, unsaturated and of
  /// non-zero gain. params is the previous estimate (straight if none); the
  /// track is kept; cost, covariance and chi are 0.
  kInvalidInput = 2,
  // 3 is retired (0.1's kLostTrackRecovered: now ShapeEstimate::lost_track_recovered,
  // beside the status of the solve that recovered).
  /// The model gave a non-finite field at every candidate (a sensor on a
  /// ball centre); params is the previous estimate.
  kSolverFailure = 4,
  /// The residual is impossible under the noise model: the chi-square of
  /// the residual weighted by each channel's sigma exceeds its quantile at
  /// kMismatchTailProbability (dof = channels used - kDim). Wrong setup,
  /// miscalibration, a disturbed field; the best fit is returned.
  kModelMismatch = 5,
  /// The field is weaker than any shape of the chain makes (under half the
  /// weakest over the cold-start seeds, noise-weighted): the chain is absent
  /// or the sensors dead. Previous estimate returned, track kept; no solve.
  kNoSignal = 6,
  /// The data do not determine the shape: chi ~ 0 (the field does not
  /// change along some direction of the parameters) or the covariance
  /// overflows. params_cov and tip_cov_m2 are
  /// infinite on the diagonal and covariance_known is false.
  kUnobservable = 7,
};

/// False-alarm probability of the kModelMismatch test on frames that fit
/// the noise model (a residual this unlikely is called a mismatch).
inline constexpr double kMismatchTailProbability = 1e-4;

const char* to_string(EstimateStatus status);

/// The estimate may be used: the solve converged (on a warm start, a cold
/// start or a recovery). The one test; server, monitor, view and tests share it.
constexpr bool usable(EstimateStatus status) { return status == EstimateStatus::kConverged; }
/// The solve gave a shape, usable or not (an iteration limit, a mismatch, an
/// unobservable fit): not a bad input, a solver failure or an absent chain.
/// The filter re-initialises only from such a solve.
constexpr bool gives_shape(EstimateStatus status) {
  return status != EstimateStatus::kInvalidInput && status != EstimateStatus::kSolverFailure &&
         status != EstimateStatus::kNoSignal;
}

struct ShapeEstimate {
  EstimateStatus status = EstimateStatus::kInvalidInput;
  /// The estimate may be used (ballchain::usable(status)).
  bool usable() const { return ballchain::usable(status); }
  /// The shape model (id, parameter names and units; static storage) and
  /// its parameters x, model->dim entries in the model's units (CC: gamma,
  /// rad; phi_from_gamma / psi_from_gamma give its angles).
  const ShapeModelInfo* model = nullptr;
  ShapeParams params;
  Eigen::Vector3d tip_m = Eigen::Vector3d::Zero();
  /// Ball centres p_1..p_n, world frame (3 x n; fixed capacity, no heap).
  Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::ColMajor, 3, kMaxBalls> ball_m;
  /// 0.5 |K (q(x) - q_meas)|^2 at the solution, residual units (uT^2 by
  /// default), plus the prior's part for a model with one (shape_model.hpp).
  double cost = 0.0;
  /// RMS over used channels of q(x) - q_meas, tesla.
  double residual_rms_T = 0.0;
  /// LM iterations, summed over all solves behind this estimate.
  int iterations = 0;
  /// Reciprocal condition number sigma_min / sigma_max of K J at the solution.
  double chi = 0.0;
  /// Covariance of params (model units squared; dim x dim) and of the tip
  /// (m^2), from the weighted normal equations and the noise level below.
  ShapeParamsCov params_cov;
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
  ShapeParams runner_up_params;

  /// Standard deviation of each parameter (sqrt of params_cov's diagonal;
  /// infinite when the covariance is not known, never a 0 that reads as certain).
  ShapeParams params_std() const {
    if (!covariance_known || params_cov.rows() != params.size()) {
      return ShapeParams::Constant(params.size(), std::numeric_limits<double>::infinity());
    }
    return params_cov.diagonal().cwiseMax(0.0).cwiseSqrt();
  }
};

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

}  // namespace ballchain
