// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Adapters between ballchain's types and its LCM messages (package ballchain,
// lcmtypes/ballchain/*.lcm). The estimator core never sees LCM; this is the
// only place that knows both (docs/design.md section 6).

#include <cstdint>
#include <string>

#include <Eigen/Core>

#include "ballchain/field_model.hpp"
#include "ballchain/io/frame_stream.hpp"
#include "ballchain/lcm/decode_checked.hpp"
#include "ballchain/raw_field_t.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_t.hpp"
#include "ballchain/status_t.hpp"

namespace ballchain {
struct FilterEstimate;  // shape_filter.hpp
}

namespace ballchain::lcm {

/// Channel names: prefix + "RAW", "SHAPE", "STATUS", "TRUTH".
struct Channels {
  explicit Channels(const std::string& prefix = "BALLCHAIN_")
      : raw(prefix + "RAW"),
        shape(prefix + "SHAPE"),
        shape_frame(prefix + "SHAPE_FRAME"),
        status(prefix + "STATUS"),
        truth(prefix + "TRUTH") {}
  std::string raw, shape, shape_frame, status, truth;
  /// LCM channel names are at most 63 characters: the longest suffix is 11.
  static constexpr std::size_t kMaxPrefixLength = 63 - 11;
  static bool prefix_fits(const std::string& prefix) { return prefix.size() <= kMaxPrefixLength; }
};

/// Routes SIGINT and SIGTERM to `handler` (which should only set a flag).
void on_stop_signals(void (*handler)(int));

/// Wall clock, microseconds since the Unix epoch.
std::int64_t wall_utime();
/// Monotonic clock, nanoseconds.
std::int64_t steady_ns();

/// A decoded data frame as a raw_field_t.
raw_field_t to_message(const io::RawField& field);
/// An estimate as a shape_t: utime is when its field was measured (host
/// epoch, us), seq the frame's, latency_us from utime to publication.
shape_t to_message(const ShapeEstimate& estimate, std::int64_t utime, std::int32_t seq, std::int32_t latency_us);
/// The filter's estimate: its posterior, filter_status and params_rate (gamma_rate).
shape_t to_message(const FilterEstimate& estimate, std::int64_t utime, std::int32_t seq, std::int32_t latency_us);
/// ShapeEstimate::usable() of a received message: its solve converged.
inline bool usable(const shape_t& m) { return ballchain::usable(static_cast<EstimateStatus>(m.status)); }
/// shape_t.source values.
inline constexpr std::int8_t kSourcePerFrame = 0, kSourceFilter = 1, kSourceTruth = 2;
/// What a received estimate's status says, in the library's words
/// (to_string): the filter's step for a filter estimate, e.g. "filter:
/// gated" (or its verdict, "filter: model_mismatch"); "converged",
/// "recovered" (converged after a lost track), "no_signal", ... otherwise;
/// "unknown" for a code no version has. The monitor's status column and the
/// view's status line.
const char* status_text(const shape_t& m);
/// The ground-truth shape_t of gamma from the model (covariance, cost and
/// latency, chi and iterations 0; status 0).
shape_t truth_message(const CcFieldModel& model, const Eigen::Vector2d& gamma, std::int64_t utime,
                      std::int32_t seq);

}  // namespace ballchain::lcm
