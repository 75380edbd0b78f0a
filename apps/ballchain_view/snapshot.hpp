// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// What the page draws, as JSON. scene(): the fixed part, once per page load
// (/scene.json: the chain's ball count and diameter, the base frame, each
// sensor's pose). snapshot(): one line per pushed event (SSE data), the
// newest estimate with its tip's 3-sigma ellipsoid, the truth of the same
// frame and the tip error, each sensor's measured field (offset removed)
// beside the model's field at the estimate, both in the world frame in uT,
// and the server's STATUS. Distances in metres, angles in radians.

#include <string>

#include <nlohmann/json.hpp>

#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"
#include "stream_state.hpp"

namespace ballchain::view {

struct SceneOptions {
  double chi_warn = 0.1;       ///< chi below this: the page warns (weakly observable shape)
  double rate_hz = 40;         ///< snapshots per second
  std::string source;          ///< where the data come from, for the page's title line
};

/// One line of JSON. Invalid UTF-8 (a device name, a setup's names: bytes
/// from outside) becomes U+FFFD instead of nlohmann's type_error.316.
std::string json_text(const nlohmann::json& j);

class Snapshots {
 public:
  Snapshots(const Setup& setup, SceneOptions options);

  nlohmann::json scene() const;
  /// The snapshot of `state` at view time `t_s`; one line of JSON.
  std::string snapshot(const StreamState& state, double t_s, std::int64_t now_ns) const;

 private:
  nlohmann::json sensors_json(const StreamState& state) const;

  Setup setup_;
  SceneOptions options_;
  CcFieldModel model_;
};

}  // namespace ballchain::view
