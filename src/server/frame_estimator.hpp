// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The server's estimator: the per-frame estimator or the tracking filter of
// the setup's shape model, each giving a SHAPE message (private to
// ballchain::server; the worker thread's).

#include <cstdint>
#include <optional>

#include "ballchain/any_estimator.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_t.hpp"

namespace ballchain::server::detail {

struct EstimatorFrame {
  const double* q_T = nullptr;  ///< 3 m channels, sensor frames, tesla; NaN = dropped (missing, saturated)
  /// When the field was measured: the mean end of conversion of the samples
  /// used, board clock mapped to the host's steady clock, seconds (for a
  /// temporal filter; the single-frame estimator does not use it).
  double sample_time_s = 0.0;
  std::uint32_t seq = 0;
};

/// AnyShapeEstimator or AnyShapeFilter, built from the setup.
class FrameEstimator {
 public:
  FrameEstimator(const Setup& setup, bool filter);
  /// Estimates the frame; `out` is the message (utime, seq, latency unset).
  /// The filter steps on the samples' times (frame.sample_time_s).
  EstimateStatus estimate(const EstimatorFrame& frame, shape_t& out);

 private:
  std::optional<AnyShapeEstimator> estimator_;
  std::optional<AnyShapeFilter> filter_;
};

}  // namespace ballchain::server::detail
