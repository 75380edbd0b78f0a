// SPDX-License-Identifier: BSD-3-Clause
// Adapters between ballchain types and LCM messages.
#include "ballchain/lcm/convert.hpp"

#include <signal.h>
#include <time.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/shape_filter.hpp"

namespace ballchain::lcm {

void on_stop_signals(void (*handler)(int)) {
  struct sigaction sa {};
  sa.sa_handler = handler;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

std::int64_t wall_utime() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000 + ts.tv_nsec / 1000;
}

std::int64_t steady_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

raw_field_t to_message(const io::RawField& field) {
  raw_field_t msg;
  msg.utime = field.host_utime;
  msg.board_utime = field.board_utime;
  msg.seq = static_cast<std::int32_t>(field.seq);
  msg.num_sensors = static_cast<std::int8_t>(field.num_sensors);
  msg.field_T.assign(field.num_sensors, std::vector<double>(3, 0.0));
  msg.sensor_status.resize(field.num_sensors);
  msg.sample_utime.resize(field.num_sensors);
  for (int j = 0; j < field.num_sensors; ++j) {
    for (int a = 0; a < 3; ++a) msg.field_T[j][a] = field.field_T[j][a];
    msg.sensor_status[j] = field.sensor_status[j];
    msg.sample_utime[j] = field.sample_utime[j];
  }
  return msg;
}

namespace {

template <typename Balls>
void fill_balls(shape_t& msg, const Balls& ball_m) {
  msg.num_balls = static_cast<std::int16_t>(ball_m.cols());
  msg.ball_m.assign(ball_m.cols(), std::vector<double>(3, 0.0));
  for (Eigen::Index k = 0; k < ball_m.cols(); ++k) {
    for (int a = 0; a < 3; ++a) msg.ball_m[k][a] = ball_m(a, k);
  }
}

// The model's parameters, and CC's gamma, phi and psi (0 for another model).
void fill_params(shape_t& msg, const ShapeEstimate& e) {
  msg.model = e.model != nullptr ? e.model->id : "";
  msg.num_params = static_cast<std::int8_t>(e.params.size());
  msg.params.assign(e.params.data(), e.params.data() + e.params.size());
  // Unknown (infinite) goes out as -1, as the tip covariance does.
  const ShapeParams params_std = e.params_std();
  msg.params_std.resize(msg.num_params);
  for (int i = 0; i < msg.num_params; ++i) msg.params_std[i] = std::isfinite(params_std[i]) ? params_std[i] : -1.0;
  msg.gamma[0] = msg.gamma[1] = msg.phi_rad = msg.psi_rad = 0.0;
  if (is_constant_curvature(e.model)) {
    const Eigen::Vector2d gamma = e.params;
    msg.gamma[0] = gamma.x();
    msg.gamma[1] = gamma.y();
    msg.phi_rad = phi_from_gamma(gamma);
    msg.psi_rad = psi_from_gamma(gamma);
  }
}

}  // namespace

shape_t to_message(const ShapeEstimate& e, std::int64_t utime, std::int32_t seq, std::int32_t latency_us) {
  shape_t msg;
  msg.utime = utime;
  msg.seq = seq;
  fill_params(msg, e);
  for (int a = 0; a < 3; ++a) msg.tip_m[a] = e.tip_m[a];
  fill_balls(msg, e.ball_m);
  // An infinite (unknown) covariance goes out as -1 on the diagonal: never
  // a non-finite number on the wire, never a 0 that reads as certainty.
  const bool unknown = !e.tip_cov_m2.allFinite();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) msg.tip_cov_m2[r][c] = unknown ? (r == c ? -1.0 : 0.0) : e.tip_cov_m2(r, c);
  }
  msg.chi = std::isfinite(e.chi) ? e.chi : 0.0;
  msg.cost = std::isfinite(e.cost) ? e.cost : -1.0;
  msg.iterations = static_cast<std::int16_t>(std::min(e.iterations, 32767));
  msg.status = static_cast<std::int8_t>(e.status);
  msg.lost_track_recovered = e.lost_track_recovered;
  msg.latency_us = latency_us;
  msg.source = kSourcePerFrame;
  msg.filter_status = -1;
  msg.gamma_rate[0] = msg.gamma_rate[1] = 0.0;
  msg.params_rate.assign(msg.num_params, 0.0);
  return msg;
}

shape_t to_message(const FilterEstimate& f, std::int64_t utime, std::int32_t seq, std::int32_t latency_us) {
  shape_t msg = to_message(f.shape, utime, seq, latency_us);
  msg.source = kSourceFilter;
  msg.filter_status = static_cast<std::int8_t>(f.status);
  for (int i = 0; i < msg.num_params && i < f.params_rate.size(); ++i) msg.params_rate[i] = f.params_rate[i];
  if (is_constant_curvature(f.shape.model) && f.params_rate.size() == 2) {
    msg.gamma_rate[0] = f.params_rate[0];
    msg.gamma_rate[1] = f.params_rate[1];
  }
  return msg;
}

shape_t truth_message(const CcFieldModel& model, const Eigen::Vector2d& gamma, std::int64_t utime, std::int32_t seq) {
  ShapeEstimate e;
  e.status = EstimateStatus::kConverged;
  e.covariance_known = true;  // the truth: exactly known (0)
  e.model = &ConstantCurvature::info();
  e.params = gamma;
  e.params_cov.setZero(2, 2);
  e.tip_m = model.tip_m(gamma);
  model.ball_positions_m(gamma, e.ball_m);
  shape_t msg = to_message(e, utime, seq, 0);
  msg.iterations = 0;
  msg.source = kSourceTruth;
  return msg;
}

namespace {

// The library's status words (to_string of EstimateStatus and FilterStatus),
// a filter estimate's prefixed "filter: ": built once, static storage.
struct StatusWords {
  static constexpr int kCodes = 16;
  std::string estimate[kCodes], filter_estimate[kCodes], filter[kCodes];
  StatusWords() {
    for (int c = 0; c < kCodes; ++c) {
      estimate[c] = to_string(static_cast<EstimateStatus>(c));
      filter_estimate[c] = "filter: " + estimate[c];
      filter[c] = std::string("filter: ") + to_string(static_cast<FilterStatus>(c));
    }
  }
};

const StatusWords& status_words() {
  static const StatusWords words;
  return words;
}

bool in_range(int code) { return code >= 0 && code < StatusWords::kCodes; }

}  // namespace

const char* status_text(const shape_t& m) {
  const StatusWords& w = status_words();
  if (m.source == kSourceFilter) {
    // The estimate's verdict first: a filter step on data that fit no shape.
    const auto status = static_cast<EstimateStatus>(m.status);
    if (status == EstimateStatus::kModelMismatch || status == EstimateStatus::kNoSignal ||
        status == EstimateStatus::kUnobservable) {
      return w.filter_estimate[m.status].c_str();
    }
    return in_range(m.filter_status) ? w.filter[m.filter_status].c_str() : "filter: unknown";
  }
  if (m.status == static_cast<std::int8_t>(EstimateStatus::kConverged) && m.lost_track_recovered) return "recovered";
  return in_range(m.status) ? w.estimate[m.status].c_str() : "unknown";
}

static_assert(kMaxBallsInMessage == kMaxBalls, "decode_checked.hpp: the model's ball limit");
static_assert(kMaxParamsInMessage == kMaxShapeParams, "decode_checked.hpp: the model's parameter limit");

}  // namespace ballchain::lcm
