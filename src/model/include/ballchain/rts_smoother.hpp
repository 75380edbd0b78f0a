// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Offline smoothing (allocates): a Rauch-Tung-Striebel pass over the
// filter's records. ShapeFilter::last_record() gives one per step;
// filter_and_smooth (shape_filter.hpp) runs both passes over a recording.

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <vector>

#include "ballchain/field_model.hpp"
#include "ballchain/filter_types.hpp"

namespace ballchain {

/// Rauch-Tung-Striebel smoother over a run's records (in time order): each
/// smoothed estimate uses every frame of its segment (a segment ends at a
/// re-initialisation). Returns one FilterEstimate per record: state, shape
/// (tip, balls, covariances recomputed from the smoothed state with
/// `model`), status of the record's step; records without an estimate
/// (before the first, or a time fault with no solve) come back with
/// shape.status kInvalidInput. With the IMM, the step between
/// records is the moment-matched Gaussian of the mixture (exact mean and
/// covariance of the prediction and its cross-covariance; the smoother
/// then treats it as Gaussian).
template <typename M>
std::vector<FilterEstimate> rts_smooth(const FieldModel<M>& model,
                                       const std::vector<FilterStepRecordOf<2 * M::kDim>>& records) {
  using Record = FilterStepRecordOf<2 * M::kDim>;
  using State = typename Record::State;
  using StateCov = typename Record::StateCov;
  const std::size_t K = records.size();
  std::vector<State> xs(K);
  std::vector<StateCov> Ps(K);
  for (std::size_t k = K; k-- > 0;) {
    const Record& r = records[k];
    xs[k] = r.x;
    Ps[k] = r.P;
    if (!r.valid || k + 1 == K) continue;
    const Record& next = records[k + 1];
    if (!next.valid || next.restart) continue;
    // G = Cov(x_k, x_k+1 | Z_k) P_pred^-1 (P_pred symmetric: G^T = P_pred^-1 cross^T).
    const Eigen::LDLT<StateCov> ldlt(next.P_pred);
    const StateCov G = ldlt.solve(next.cross.transpose()).transpose();
    if (!G.allFinite()) continue;
    xs[k] = r.x + G * (xs[k + 1] - next.x_pred);
    Ps[k] = r.P + G * (Ps[k + 1] - next.P_pred) * G.transpose();
    Ps[k] = 0.5 * (Ps[k] + Ps[k].transpose());
  }
  std::vector<FilterEstimate> out(K);
  for (std::size_t k = 0; k < K; ++k) {
    FilterEstimate& e = out[k];
    e.t_s = records[k].t_s;
    e.dt_s = records[k].dt_s;
    e.status = records[k].status;  // kNotInitialised, or kTimeFault, when not valid
    e.reinitialised = records[k].valid && (e.status == FilterStatus::kInitialised ||
                                           e.status == FilterStatus::kReinitialised);
    if (!records[k].valid) {
      e.shape.status = EstimateStatus::kInvalidInput;
      continue;
    }
    State x = xs[k];
    typename M::Params p = x.template head<M::kDim>();
    model.shape_model().project(p);
    x.template head<M::kDim>() = p;
    e.shape.status = EstimateStatus::kConverged;
    fill_state<M>(model, x, Ps[k], e);
  }
  return out;
}

}  // namespace ballchain
