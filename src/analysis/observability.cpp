// SPDX-License-Identifier: BSD-3-Clause
// The observability map chi over the model's slice, (phi, psi) (the paper's
// Fig. 3; ballchain/analysis.hpp).

#include "ballchain/analysis.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "ballchain/calibration.hpp"
#include "ballchain/constants.hpp"
#include "ballchain/chain_kinematics.hpp"
#include "ballchain/channel_noise.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"
#include "analysed_model.hpp"

namespace ballchain {

namespace {

// Points of inclusive_range(lo, hi, step), in double: no int overflow.
double inclusive_range_size(double lo, double hi, double step) { return std::floor((hi - lo) / step + 1e-9) + 2.0; }

std::vector<double> inclusive_range(double lo, double hi, double step) {
  if (!(step > 0.0) || !(inclusive_range_size(lo, hi, step) <= 1e7)) throw std::invalid_argument("grid step too small");
  std::vector<double> v;
  const int n = static_cast<int>(std::floor((hi - lo) / step + 1e-9));
  for (int i = 0; i <= n; ++i) v.push_back(lo + i * step);
  if (hi - v.back() > 1e-9) v.push_back(hi);
  return v;
}

}  // namespace


std::vector<ObservabilityPoint> observability_grid(const Setup& setup, double phi_step_deg, double psi_step_deg) {
  if (!(phi_step_deg > 0.0) || !(psi_step_deg > 0.0)) throw std::invalid_argument("grid steps must be positive");
  // Refuse before building anything: the grid is kept whole until printed.
  const double points = inclusive_range_size(-180.0, 180.0, phi_step_deg) * inclusive_range_size(0.0, 180.0, psi_step_deg);
  if (!(points <= kMaxObservabilityGridPoints)) {
    std::ostringstream why;
    why << "observability: a grid of " << points << " points (at most " << kMaxObservabilityGridPoints
        << "): use larger --phi-step-deg / --psi-step-deg";
    throw std::invalid_argument(why.str());
  }
  detail::check_analysed_model(setup, "observability");
  const FieldModel<detail::AnalysedModel> model(rig_model(setup));
  std::vector<ObservabilityPoint> out;
  for (double psi : inclusive_range(0.0, 180.0, psi_step_deg)) {
    for (double phi : inclusive_range(-180.0, 180.0, phi_step_deg)) {
      ObservabilityPoint p;
      p.phi_deg = phi;
      p.psi_deg = psi;
      p.chi_pct = 100.0 * observability_chi(model, detail::slice_params(model.shape_model(), phi, psi));
      out.push_back(p);
    }
  }
  return out;
}

}  // namespace ballchain
