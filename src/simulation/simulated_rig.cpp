// SPDX-License-Identifier: BSD-3-Clause
// A rig whose truth differs from its setup file (ballchain/simulated_rig.hpp).

#include "ballchain/simulated_rig.hpp"

#include <cmath>
#include <stdexcept>

#include "ballchain/channel_noise.hpp"
#include "ballchain/so3.hpp"

namespace ballchain {
namespace {

Eigen::Vector3d normal3(std::mt19937_64& rng, double sigma) {
  std::normal_distribution<double> n(0.0, 1.0);
  const double x = n(rng), y = n(rng), z = n(rng);
  return sigma * Eigen::Vector3d(x, y, z);
}

}  // namespace

RigErrorModel RigErrorModel::none() {
  RigErrorModel e;
  e.noise_xy_T = e.noise_z_T = e.lsb_xy_T = e.lsb_z_T = 0.0;
  e.sensor_position_sigma_m = e.sensor_rotation_sigma_rad = 0.0;
  e.moment_chain_sigma = e.moment_ball_sigma = 0.0;
  e.base_position_sigma_m = e.base_rotation_sigma_rad = 0.0;
  e.earth_field_T = e.board_offset_sigma_T = e.background_drift_sigma_T = 0.0;
  return e;
}

const std::vector<std::string>& RigErrorModel::source_names() {
  static const std::vector<std::string> names{"sensor_noise",  "sensor_position", "sensor_orientation",
                                              "magnet_moment", "base_pose",       "background_residual"};
  return names;
}

RigErrorModel RigErrorModel::only(const std::string& source) const {
  RigErrorModel e = none();
  e.earth_field_T = earth_field_T;
  e.board_offset_sigma_T = board_offset_sigma_T;
  if (source == "sensor_noise") {
    e.noise_xy_T = noise_xy_T;
    e.noise_z_T = noise_z_T;
    e.lsb_xy_T = lsb_xy_T;
    e.lsb_z_T = lsb_z_T;
  } else if (source == "sensor_position") {
    e.sensor_position_sigma_m = sensor_position_sigma_m;
  } else if (source == "sensor_orientation") {
    e.sensor_rotation_sigma_rad = sensor_rotation_sigma_rad;
  } else if (source == "magnet_moment") {
    e.moment_chain_sigma = moment_chain_sigma;
    e.moment_ball_sigma = moment_ball_sigma;
  } else if (source == "base_pose") {
    e.base_position_sigma_m = base_position_sigma_m;
    e.base_rotation_sigma_rad = base_rotation_sigma_rad;
  } else if (source == "background_residual") {
    e.background_drift_sigma_T = background_drift_sigma_T;
  } else {
    throw std::invalid_argument("unknown error source '" + source + "'");
  }
  return e;
}

namespace {
// Per channel: the datasheet's value (from) unless the model fixes one for
// x/y and one for z.
Eigen::VectorXd per_channel(Eigen::VectorXd from, const std::optional<double>& xy, const std::optional<double>& z) {
  for (int i = 0; i < from.size(); ++i) {
    const std::optional<double>& v = i % 3 == 2 ? z : xy;
    if (v) from[i] = *v;
  }
  return from;
}
}  // namespace

Eigen::VectorXd RigErrorModel::noise_T(const Setup& setup) const {
  return per_channel(datasheet_noise_T(setup), noise_xy_T, noise_z_T);
}

Eigen::VectorXd RigErrorModel::lsb_T(const Setup& setup) const {
  return per_channel(reading_lsb_T(setup), lsb_xy_T, lsb_z_T);
}

namespace {

Setup draw_truth(const Setup& nominal, const RigErrorModel& e, std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Setup truth = nominal;
  const double chain_factor = 1.0 + e.moment_chain_sigma * normal(rng);
  for (double& mu : truth.chain.moment_Am2) mu *= chain_factor * (1.0 + e.moment_ball_sigma * normal(rng));
  truth.world_T_base.translation() += normal3(rng, e.base_position_sigma_m);
  truth.world_T_base.linear() = exp_so3(normal3(rng, e.base_rotation_sigma_rad)) * nominal.world_T_base.linear();
  for (SensorSpec& s : truth.sensors) {
    s.world_p_sensor_m += normal3(rng, e.sensor_position_sigma_m);
    s.world_R_sensor = exp_so3(normal3(rng, e.sensor_rotation_sigma_rad)) * s.world_R_sensor;
  }
  // Earth's field: one world vector in a random direction.
  Eigen::Vector3d earth = normal3(rng, 1.0);
  earth = earth.norm() > 0 ? Eigen::Vector3d(e.earth_field_T * earth.normalized()) : Eigen::Vector3d::Zero();
  for (SensorSpec& s : truth.sensors) s.offset_T = s.world_R_sensor.transpose() * earth + normal3(rng, e.board_offset_sigma_T);
  return truth;
}

}  // namespace

SimulatedRig::SimulatedRig(const Setup& nominal, const RigErrorModel& errors, std::mt19937_64& rng)
    : SimulatedRig(draw_truth(nominal, errors, rng), errors) {}

SimulatedRig::SimulatedRig(const Setup& truth, const RigErrorModel& sensor_errors)
    : truth_(truth), model_(rig_model(truth)), errors_(sensor_errors) {
  for (const std::optional<double>* v : {&errors_.noise_xy_T, &errors_.noise_z_T, &errors_.lsb_xy_T, &errors_.lsb_z_T}) {
    if (*v && !(**v >= 0.0 && std::isfinite(**v))) throw std::invalid_argument("rig noise and LSB must be >= 0 and finite");
  }
  noise_T_ = errors_.noise_T(truth);
  lsb_T_ = errors_.lsb_T(truth);
  background_T_.resize(truth.num_channels());
  for (int j = 0; j < truth.num_sensors(); ++j) background_T_.segment<3>(3 * j) = truth.sensors[j].offset_T;
  drift_T_ = Eigen::VectorXd::Zero(truth.num_channels());
}

void SimulatedRig::start_run(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int i = 0; i < drift_T_.size(); ++i) drift_T_[i] = errors_.background_drift_sigma_T * normal(rng);
}

Eigen::VectorXd SimulatedRig::read(const Eigen::VectorXd& field_T, std::mt19937_64& rng) const {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::VectorXd out(field_T.size());
  for (int i = 0; i < field_T.size(); ++i) {
    double v = field_T[i] + background_T_[i] + drift_T_[i] + noise_T_[i] * normal(rng);
    if (lsb_T_[i] > 0.0) v = lsb_T_[i] * std::round(v / lsb_T_[i]);
    out[i] = v;
  }
  return out;
}

Eigen::VectorXd SimulatedRig::frame(const Eigen::Vector2d& gamma, std::mt19937_64& rng) const {
  return read(model_.field_T(gamma), rng);
}

Eigen::VectorXd SimulatedRig::empty_frame(std::mt19937_64& rng) const {
  return read(Eigen::VectorXd::Zero(truth_.num_channels()), rng);
}

std::vector<Eigen::Vector2d> paper_experiment_grid_deg() {
  std::vector<Eigen::Vector2d> grid;
  for (int j = 0; j <= 4; ++j) {
    for (int k = 0; k <= 6; ++k) grid.emplace_back(90.0 * j, 30.0 * k);
  }
  return grid;
}

}  // namespace ballchain
