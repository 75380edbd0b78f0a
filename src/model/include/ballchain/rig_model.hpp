// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// What the field model, the estimator and the filter know about a rig: the
// chain, where its base is, each sensor's pose, background offset, range and
// noise, the region-gain table and the estimator's options. Plain data in SI
// units; no file format. A Setup (setup.hpp, the YAML file) converts to it
// with rig_model(setup), which resolves each sensor's noise.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "ballchain/estimator_options.hpp"

namespace ballchain {

struct ChainSpec {
  int num_balls = 0;
  double ball_diameter_m = 0.0;
  /// Per-ball moment magnitude mu_k, A m^2 (num_balls entries).
  std::vector<double> moment_Am2;
  double length_m() const { return num_balls * ball_diameter_m; }
};

/// One row of the paper's Algorithm 1 table: a centre gamma_k and its
/// per-channel gain K_k (3m entries).
struct RegionGain {
  Eigen::Vector2d gamma = Eigen::Vector2d::Zero();
  Eigen::VectorXd gain;
};

/// One 3-axis sensor as the model sees it.
struct SensorModel {
  Eigen::Vector3d world_p_sensor_m = Eigen::Vector3d::Zero();
  /// Maps sensor coordinates into world coordinates (orthonormal, det +1).
  Eigen::Matrix3d world_R_sensor = Eigen::Matrix3d::Identity();
  /// Background field in the sensor frame, subtracted from raw readings.
  Eigen::Vector3d offset_T = Eigen::Vector3d::Zero();
  /// |reading| >= range_T on an axis counts as saturated.
  double range_T = 0.05;
  /// RMS reading noise per axis (x, y, z), tesla, positive.
  Eigen::Vector3d sigma_T = Eigen::Vector3d::Constant(1e-6);
};

/// Which shape model the rig's chain follows (docs/shape_models.md): the
/// setup's optional `shape_model:` block; absent, constant curvature.
struct ShapeModelSpec {
  /// A ShapeModelInfo id: "constant_curvature" (the one the library ships).
  std::string type = "constant_curvature";
};

struct RigModel {
  ChainSpec chain;
  ShapeModelSpec shape_model;
  Eigen::Isometry3d world_T_base = Eigen::Isometry3d::Identity();
  std::vector<SensorModel> sensors;
  std::vector<RegionGain> region_gains;
  EstimatorOptions estimator;

  int num_sensors() const { return static_cast<int>(sensors.size()); }
  int num_channels() const { return 3 * num_sensors(); }
  /// Per-channel noise sigma, tesla (3m entries, sensor-major x, y, z).
  Eigen::VectorXd channel_sigma_T() const {
    Eigen::VectorXd sigma(num_channels());
    for (int j = 0; j < num_sensors(); ++j) sigma.segment<3>(3 * j) = sensors[j].sigma_T;
    return sigma;
  }
};

}  // namespace ballchain
