// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The shape model the analyses run on and its named 2-D slice (private to
// ballchain::analysis). Every analysis works in the slice's coordinates
// (shape_model.hpp: ShapeSlice; constant curvature's (phi, psi), so the
// tables and figures are the paper's) and converts to the model's
// parameters here, once. The calibrations and the simulated rig they use
// are constant curvature's, so a setup of another model is refused.

#include <Eigen/Core>
#include <cstring>
#include <stdexcept>
#include <string>

#include "ballchain/constants.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/setup.hpp"

namespace ballchain::detail {

using AnalysedModel = ConstantCurvature;
static_assert(has_slice<AnalysedModel>::value, "the analysed model needs a slice (shape_model.hpp)");

/// SI units (rad, m) per unit of the tables (deg for angles).
inline double slice_si_per_table_unit() {
  return std::strcmp(AnalysedModel::slice().table_unit, "deg") == 0 ? kRadPerDeg : 1.0;
}

/// The model's parameters at slice coordinates given in the tables' unit
/// (CC: phi_deg, psi_deg -> gamma).
inline AnalysedModel::Params slice_params(const AnalysedModel& model, double a, double b) {
  const double si = slice_si_per_table_unit();
  return model.from_slice(Eigen::Vector2d(a * si, b * si));
}

/// Throws std::invalid_argument "WHAT: ..." unless the setup's shape model
/// is the analysed one.
inline void check_analysed_model(const Setup& setup, const char* what) {
  if (setup.shape_model.type == AnalysedModel::info().id) return;
  const ShapeSlice s = AnalysedModel::slice();
  throw std::invalid_argument(std::string(what) + ": the analyses run on " + AnalysedModel::info().id + "'s (" +
                              s.names[0] + ", " + s.names[1] + ") slice; the setup's shape model is " +
                              setup.shape_model.type);
}

}  // namespace ballchain::detail
