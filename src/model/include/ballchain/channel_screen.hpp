// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The one rule for which channels of a sample are used, and what is
// measured on them: the estimator, the filter, the tare, the region gains
// and the model identification all apply it. A channel is used when its
// reading is finite, below its sensor's range_T in magnitude (at the range
// an axis is saturated: its counts are at their limit, the field beyond
// them) and not excluded by the caller; its measurement is the reading minus
// the setup's offset_T. Vocabulary: a *used* channel passes this screen; a
// *usable* estimate is one that may be used (ShapeEstimate::usable()).

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "ballchain/rig_model.hpp"

namespace ballchain {

/// Why a channel's reading is not used (kUsed: it is).
enum class ChannelDrop : std::uint8_t { kUsed = 0, kNotFinite, kSaturated, kExcluded };

/// The screen of one reading (tesla) of a channel of range `range_T`.
inline ChannelDrop channel_drop(double raw_T, double range_T) {
  if (!std::isfinite(raw_T)) return ChannelDrop::kNotFinite;
  if (std::abs(raw_T) >= range_T) return ChannelDrop::kSaturated;
  return ChannelDrop::kUsed;
}

/// The channels a screen dropped, bit i for channel i (the first 64).
struct ChannelDrops {
  std::uint64_t not_finite = 0, saturated = 0, excluded = 0;
};

/// The screen over a rig's channels, with their offsets and ranges. Sized
/// at construction; screen() does not allocate.
template <int N = Eigen::Dynamic>
class ChannelScreen {
 public:
  using Channels = Eigen::Matrix<double, N, 1>;

  /// Throws std::invalid_argument, "WHO: sensor J: ...", when a value would turn
  /// every drop test and weight into NaN: offset_T not finite, range_T not
  /// positive, sigma_T not positive and finite.
  ChannelScreen(const RigModel& rig, const std::string& who) {
    const int n = rig.num_channels();
    if (N != Eigen::Dynamic && n != N) {
      throw std::invalid_argument(who + ": " + std::to_string(N) + " channels, the rig has " + std::to_string(n));
    }
    offset_T_.resize(n);
    range_T_.resize(n);
    for (int j = 0; j < rig.num_sensors(); ++j) {
      const SensorModel& s = rig.sensors[j];
      if (!s.offset_T.allFinite() || !(s.range_T > 0.0) || !(s.sigma_T.array() > 0.0).all() ||
          !s.sigma_T.allFinite()) {
        throw std::invalid_argument(who + ": sensor " + std::to_string(j) +
                                    ": offset_T must be finite, range_T and sigma_T positive and finite");
      }
      offset_T_.template segment<3>(3 * j) = s.offset_T;
      range_T_.template segment<3>(3 * j).setConstant(s.range_T);
    }
  }

  int num_channels() const { return static_cast<int>(offset_T_.size()); }
  const Channels& offset_T() const { return offset_T_; }
  const Channels& range_T() const { return range_T_; }

  /// Screens one sample `raw_T` (sensor frames, tesla, as read): used[i] is
  /// 1 for a used channel and 0 for a dropped one, z_T[i] the reading less
  /// its offset (0 when dropped). Bit i of `exclude` drops channel i too.
  /// Returns the number of channels used.
  int screen(const Channels& raw_T, std::uint64_t exclude, Channels& z_T, Channels& used, ChannelDrops& drops) const {
    drops = ChannelDrops{};
    int count = 0;
    for (int i = 0; i < num_channels(); ++i) {
      const std::uint64_t bit = i < 64 ? (std::uint64_t{1} << i) : 0;
      ChannelDrop d = channel_drop(raw_T[i], range_T_[i]);
      if (d == ChannelDrop::kUsed && (exclude & bit) != 0) d = ChannelDrop::kExcluded;
      switch (d) {
        case ChannelDrop::kNotFinite: drops.not_finite |= bit; break;
        case ChannelDrop::kSaturated: drops.saturated |= bit; break;
        case ChannelDrop::kExcluded: drops.excluded |= bit; break;
        case ChannelDrop::kUsed: break;
      }
      const bool ok = d == ChannelDrop::kUsed;
      used[i] = ok ? 1.0 : 0.0;
      z_T[i] = ok ? raw_T[i] - offset_T_[i] : 0.0;
      count += ok ? 1 : 0;
    }
    return count;
  }

 private:
  Channels offset_T_, range_T_;
};

}  // namespace ballchain
