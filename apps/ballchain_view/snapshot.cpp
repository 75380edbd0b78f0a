// SPDX-License-Identifier: BSD-3-Clause
#include "snapshot.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>

namespace ballchain::view {
namespace {

using nlohmann::json;

json vec(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }
json vec(const double (&v)[3]) { return json::array({v[0], v[1], v[2]}); }

json matrix(const Eigen::Matrix3d& R) {
  json rows = json::array();
  for (int i = 0; i < 3; ++i) rows.push_back(json::array({R(i, 0), R(i, 1), R(i, 2)}));
  return rows;
}

// The message's parameters (the first num_params entries; std -1: unknown).
json params(const std::vector<double>& v, int n) {
  json out = json::array();
  for (int i = 0; i < n && i < static_cast<int>(v.size()); ++i) out.push_back(v[i]);
  return out;
}

json balls(const shape_t& m) {
  json out = json::array();
  for (const std::vector<double>& p : m.ball_m) out.push_back(json::array({p[0], p[1], p[2]}));
  return out;
}

// The 3-sigma ellipsoid of the tip: semi-axes and their directions (the
// columns of R), or null when the covariance is unknown (status 7: -1 on the
// diagonal), zero (statuses 2, 4, 6) or not finite.
json ellipsoid(const shape_t& m) {
  Eigen::Matrix3d cov;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) cov(i, j) = m.tip_cov_m2[i][j];
  if (!cov.allFinite() || !(cov.trace() > 0.0) || cov.diagonal().minCoeff() < 0.0) return nullptr;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(0.5 * (cov + cov.transpose()));
  Eigen::Matrix3d R = eig.eigenvectors();
  if (R.determinant() < 0) R.col(2) = -R.col(2);  // a rotation, as three.js wants
  const Eigen::Vector3d semi_axes_m = 3.0 * eig.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  return json{{"semi_axes_m", vec(semi_axes_m)}, {"R", matrix(R)}};
}

json shape_json(const shape_t& m) {
  return json{{"seq", m.seq},
              {"utime", m.utime},
              {"model", m.model},
              {"params", params(m.params, m.num_params)},
              {"params_std", params(m.params_std, m.num_params)},
              {"phi_rad", m.phi_rad},
              {"psi_rad", m.psi_rad},
              {"tip_m", vec(m.tip_m)},
              {"balls_m", balls(m)},
              {"chi", m.chi},
              {"status", m.status},
              {"status_text", ::ballchain::lcm::status_text(m)},
              {"usable", ::ballchain::lcm::usable(m)},
              {"latency_us", m.latency_us},
              {"ellipsoid", ellipsoid(m)}};
}

json status_json(const status_t& s) {
  return json{{"utime", s.utime},
              {"device_connected", s.device_connected},
              {"device", s.device},
              {"frames_ok", s.frames_ok},
              {"frames_dropped", s.frames_dropped},
              {"frame_rate_hz", s.frame_rate_hz},
              {"estimate_rate_hz", s.estimate_rate_hz},
              {"latency_p50_us", s.latency_p50_us},
              {"latency_max_us", s.latency_max_us},
              {"samples_saturated", s.samples_saturated}};
}

}  // namespace

Snapshots::Snapshots(const Setup& setup, SceneOptions options)
    : setup_(setup), options_(std::move(options)), model_(rig_model(setup)) {}

json Snapshots::scene() const {
  json sensors = json::array();
  for (const SensorSpec& s : setup_.sensors) {
    sensors.push_back(json{{"name", s.name}, {"p_m", vec(s.world_p_sensor_m)}, {"R", matrix(s.world_R_sensor)}});
  }
  return json{{"setup", setup_.name},
              {"num_balls", setup_.chain.num_balls},
              {"ball_diameter_m", setup_.chain.ball_diameter_m},
              {"chain_length_m", setup_.chain.length_m()},
              {"base_p_m", vec(setup_.world_T_base.translation())},
              {"base_R", matrix(setup_.world_T_base.linear())},
              {"sensors", sensors},
              {"chi_warn", options_.chi_warn},
              {"rate_hz", options_.rate_hz},
              {"source", options_.source}};
}

// Per sensor, world frame, uT: the measured field less the setup's offset
// (what the estimator fits) and the model's field at the estimate. The RAW
// stream lists the sensors in the setup's order (as ballchain_sim and a
// board wired for the setup send them).
json Snapshots::sensors_json(const StreamState& state) const {
  const int m = setup_.num_sensors();
  // The model's field at the estimate's parameters, when the estimate is of
  // the model the view draws (constant curvature).
  using Model = decltype(model_);
  Eigen::VectorXd model_T;
  const shape_t* shape = state.shape() ? &*state.shape() : nullptr;
  if (shape != nullptr && shape->status != static_cast<std::int8_t>(EstimateStatus::kInvalidInput) &&
      shape->model == Model::ShapeModel::info().id && shape->num_params == Model::kDim &&
      static_cast<int>(shape->params.size()) >= Model::kDim) {
    model_T = model_.field_T(Eigen::Map<const Model::Params>(shape->params.data()));
  }
  const raw_field_t* raw = state.raw() && state.raw()->num_sensors == m ? &*state.raw() : nullptr;
  json out = json::array();
  for (int j = 0; j < m; ++j) {
    const SensorSpec& s = setup_.sensors[j];
    json sensor{{"measured_uT", nullptr}, {"model_uT", nullptr}, {"status", raw ? raw->sensor_status[j] : -1}};
    if (raw && raw->sensor_status[j] == 0) {
      const Eigen::Vector3d q(raw->field_T[j][0], raw->field_T[j][1], raw->field_T[j][2]);
      sensor["measured_uT"] = vec(1e6 * (s.world_R_sensor * (q - s.offset_T)));
    }
    if (model_T.size() == 3 * m && model_T.allFinite()) {
      sensor["model_uT"] = vec(1e6 * (s.world_R_sensor * model_T.segment<3>(3 * j)));
    }
    out.push_back(std::move(sensor));
  }
  return out;
}

std::string Snapshots::snapshot(const StreamState& state, double t_s, std::int64_t now_ns) const {
  json j{{"t_s", t_s},
         {"shape", nullptr},
         {"truth", nullptr},
         {"tip_error_m", nullptr},
         {"status", nullptr},
         {"raw_seq", state.raw() ? json(state.raw()->seq) : json(nullptr)},
         {"shape_rx_hz", state.shape_rate_hz(now_ns)},
         {"raw_rx_hz", state.raw_rate_hz(now_ns)}};
  const shape_t* truth = state.latest_truth();
  if (state.shape()) {
    const shape_t& s = *state.shape();
    j["shape"] = shape_json(s);
    if (const shape_t* same_frame = state.truth_of(s.seq)) {
      truth = same_frame;
      j["tip_error_m"] = std::sqrt(std::pow(s.tip_m[0] - truth->tip_m[0], 2) + std::pow(s.tip_m[1] - truth->tip_m[1], 2) +
                                   std::pow(s.tip_m[2] - truth->tip_m[2], 2));
    }
  }
  if (truth != nullptr) {
    j["truth"] = json{{"seq", truth->seq},
                      {"phi_rad", truth->phi_rad},
                      {"psi_rad", truth->psi_rad},
                      {"tip_m", vec(truth->tip_m)},
                      {"balls_m", balls(*truth)}};
  }
  j["sensors"] = sensors_json(state);
  if (state.status()) j["status"] = status_json(*state.status());
  return json_text(j);
}

std::string json_text(const nlohmann::json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

}  // namespace ballchain::view
