// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// What the calibrations share about labelled frames (private to
// ballchain::calibration): grouping them by shape, and the checks of their
// size and labels.

#include <Eigen/Core>
#include <vector>

#include "ballchain/labelled_frame.hpp"
#include "ballchain/setup.hpp"

namespace ballchain::detail {

/// Frames whose labels agree to this (rad) are of one shape.
inline constexpr double kSameShapeRad = 1e-6;

/// Each frame's shape (an index into *centres, the distinct labels in order
/// of first appearance).
std::vector<int> shape_index(const std::vector<LabelledFrame>& frames, std::vector<Eigen::Vector2d>* centres);

/// Throws CalibrationError "WHAT: ..." for no frames, a frame of the wrong
/// size, or a label that is not finite.
void check_frames(const Setup& setup, const std::vector<LabelledFrame>& frames, const char* what);

}  // namespace ballchain::detail
