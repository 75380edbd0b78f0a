// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Rotation vectors.

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace ballchain {

/// The rotation matrix exp([w]x) of a rotation vector w (axis w / |w|,
/// angle |w| rad); the identity for w = 0. Used for every small rotation
/// correction (rig errors, identified base and sensor rotations).
inline Eigen::Matrix3d exp_so3(const Eigen::Vector3d& w) {
  const double a = w.norm();
  return a > 0.0 ? Eigen::AngleAxisd(a, w / a).toRotationMatrix() : Eigen::Matrix3d::Identity();
}

}  // namespace ballchain
