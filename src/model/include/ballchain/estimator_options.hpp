// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Options of the shape estimator, with their defaults. A setup file's
// `estimator:` section overrides any of them (see docs/setup.md).
//
// Residual units: the estimator minimises 0.5 |K (q(gamma) - q_meas)|^2.
// Without a region-gain table K = 1 / kDefaultGainScale_T per channel, so
// residuals are in microtesla and the tolerances below are in those units.

#include <string>

#include "ballchain/option_rules.hpp"

namespace ballchain {

struct EstimatorOptions {
  /// Levenberg-Marquardt iteration limit per solve.
  int max_iterations = 50;
  /// Stop when |J^T r|_inf (Jacobi-scaled, residual units) falls below this.
  double gradient_tolerance = 1e-10;
  /// Stop when the step |dgamma| < parameter_tolerance * (|gamma| + tol).
  double parameter_tolerance = 1e-6;
  /// Stop when a step changes the cost by less than this (absolute, residual units^2).
  double function_tolerance = 1e-10;
  /// Cold start: rings of the polar grid over the disk |gamma| <= pi.
  int grid_rings = 12;
  /// Cold start: grid points on the outermost ring (ring i has i/rings of them).
  int grid_outer_points = 48;
  /// Cold start: how many of the best grid points are refined with LM (<= 16).
  int cold_start_candidates = 6;
  /// Algorithm 1 of the paper: re-weighting passes N with the region gains
  /// (used only when the setup has a region_gains table).
  int reweighting_passes = 2;
  /// track(): the warm start is lost when its residual RMS exceeds
  /// sqrt(ratio) times the running RMS of tracked frames (floored at
  /// track_noise_floor_T); a cold start is then tried and the better kept.
  double lost_track_cost_ratio = 25.0;
  double track_noise_floor_T = 1e-6;
  /// Noise standard deviation in tesla of the quietest channels (x, y; the
  /// others scaled by the datasheet noise of their settings), for the covariance;
  /// 0 estimates it from the residual of each solve.
  double noise_T = 0.0;
  /// Two distinct minima are ambiguous when their costs differ by less than
  /// this fraction of the larger (floored at the expected noise cost) and
  /// their tips lie farther apart than ambiguity_tip_distance_m.
  double ambiguity_cost_ratio = 0.1;
  double ambiguity_tip_distance_m = 0.005;

  /// Most cold-start candidates the estimator keeps (fixed-size storage).
  static constexpr int kMaxColdStartCandidates = 16;

  /// True when every option is in range (a NaN is in no range). Otherwise
  /// false, and *error (when given) names the first bad one as
  /// "estimator.KEY: must be ..., got VALUE" (Ceres' Solver::Options::IsValid
  /// style). The one rule, for the setup loader and the estimator.
  bool IsValid(std::string* error = nullptr) const {
    OptionRules r("estimator");
    r.at_least("max_iterations", max_iterations, 1);
    r.at_least("grid_rings", grid_rings, 1);
    r.at_least("grid_outer_points", grid_outer_points, 3);
    r.at_least("cold_start_candidates", cold_start_candidates, 1);
    r.require(cold_start_candidates <= kMaxColdStartCandidates, "cold_start_candidates",
              "at most " + std::to_string(kMaxColdStartCandidates), cold_start_candidates);
    r.at_least("reweighting_passes", reweighting_passes, 0);
    r.at_least("gradient_tolerance", gradient_tolerance, 0.0);
    r.at_least("parameter_tolerance", parameter_tolerance, 0.0);
    r.at_least("function_tolerance", function_tolerance, 0.0);
    r.at_least("lost_track_cost_ratio", lost_track_cost_ratio, 1.0);
    r.at_least("track_noise_floor_T", track_noise_floor_T, 0.0);
    r.at_least("noise_T", noise_T, 0.0);
    r.at_least("ambiguity_cost_ratio", ambiguity_cost_ratio, 0.0);
    r.at_least("ambiguity_tip_distance_m", ambiguity_tip_distance_m, 0.0);
    return r.ok(error);
  }
};

}  // namespace ballchain
