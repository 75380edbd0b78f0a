// SPDX-License-Identifier: BSD-3-Clause
// The paper's region gains (section V-A), from labelled frames.

#include <algorithm>
#include <cmath>

#include "ballchain/calibration.hpp"
#include "ballchain/channel_screen.hpp"
#include "ballchain/field_model.hpp"
#include "labelled_frames.hpp"

namespace ballchain {

using detail::check_frames;
using detail::shape_index;

std::vector<RegionGain> compute_region_gains(const Setup& setup, const std::vector<LabelledFrame>& frames,
                                             const RegionGainOptions& options) {
  if (std::string why; !options.IsValid(&why)) throw CalibrationError(why);
  check_frames(setup, frames, "region gains");
  const RigModel rig = rig_model(setup);
  const CcFieldModel model(rig);
  // A validated setup always passes; one built in code gets the calibration's error.
  const ChannelScreen<> screen = [&] {
    try {
      return ChannelScreen<>(rig, "region gains");
    } catch (const std::invalid_argument& e) {
      throw CalibrationError(e.what());
    }
  }();
  const int n = setup.num_channels();
  Eigen::VectorXd z_T(n), used(n);
  ChannelDrops drops;
  std::vector<Eigen::Vector2d> centres;
  const std::vector<int> index = shape_index(frames, &centres);
  std::vector<Eigen::VectorXd> e_max(centres.size(), Eigen::VectorXd::Zero(n));
  std::vector<Eigen::VectorXi> finite(centres.size(), Eigen::VectorXi::Zero(n));
  std::vector<Eigen::VectorXd> q_model;
  for (const Eigen::Vector2d& c : centres) q_model.push_back(model.field_T(c));
  for (std::size_t f = 0; f < frames.size(); ++f) {
    const int k = index[f];
    screen.screen(frames[f].field_T, 0, z_T, used, drops);
    for (int i = 0; i < n; ++i) {
      const double e = std::abs(z_T[i] - q_model[k][i]);
      if (used[i] == 0.0 || !std::isfinite(e)) continue;  // dropped by the screen; a model NaN
      e_max[k][i] = std::max(e_max[k][i], e);
      ++finite[k][i];
    }
  }
  std::vector<RegionGain> gains;
  for (std::size_t k = 0; k < centres.size(); ++k) {
    RegionGain g;
    g.gamma = centres[k];
    g.gain = e_max[k].cwiseMax(options.floor_T).cwiseInverse();
    // A channel never read at this shape says nothing about its confidence:
    // drop it (gain 0) rather than trust it most (the floor's maximum gain).
    for (int i = 0; i < n; ++i) {
      if (finite[k][i] == 0) g.gain[i] = 0.0;
    }
    gains.push_back(g);
  }
  return gains;
}

}  // namespace ballchain
