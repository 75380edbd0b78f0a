// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Subscribes to one prefix's channels and keeps what arrives.
#include <lcm/lcm-cpp.hpp>

#include <chrono>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "ballchain/lcm/convert.hpp"

namespace ballchain::test {

struct Collector {
  struct Received {
    ballchain::shape_t msg;
    std::int64_t receive_utime;
  };
  std::vector<Received> shapes;
  std::vector<Received> frame_shapes;  // SHAPE_FRAME (per-frame estimates beside the filter)
  std::map<std::int32_t, ballchain::shape_t> truth;       // by seq
  std::map<std::int32_t, std::int64_t> truth_utime;       // by seq
  std::vector<ballchain::status_t> status;
  std::vector<std::int32_t> raw_seq;

  Collector(::lcm::LCM& lcm, const std::string& prefix) {
    const ballchain::lcm::Channels c(prefix);
    lcm.subscribe(c.shape, &Collector::on_shape, this);
    lcm.subscribe(c.shape_frame, &Collector::on_frame_shape, this);
    lcm.subscribe(c.truth, &Collector::on_truth, this);
    lcm.subscribe(c.status, &Collector::on_status, this);
    lcm.subscribe(c.raw, &Collector::on_raw, this);
  }
  void on_shape(const ::lcm::ReceiveBuffer*, const std::string&, const ballchain::shape_t* m) {
    shapes.push_back({*m, ballchain::lcm::wall_utime()});
  }
  void on_frame_shape(const ::lcm::ReceiveBuffer*, const std::string&, const ballchain::shape_t* m) {
    frame_shapes.push_back({*m, ballchain::lcm::wall_utime()});
  }
  void on_truth(const ::lcm::ReceiveBuffer*, const std::string&, const ballchain::shape_t* m) {
    truth[m->seq] = *m;
    truth_utime[m->seq] = m->utime;
  }
  void on_status(const ::lcm::ReceiveBuffer*, const std::string&, const ballchain::status_t* m) {
    status.push_back(*m);
  }
  void on_raw(const ::lcm::ReceiveBuffer*, const std::string&, const ballchain::raw_field_t* m) {
    raw_seq.push_back(m->seq);
  }
};

/// Handles LCM messages for `seconds`.
inline void spin(::lcm::LCM& lcm, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) lcm.handleTimeout(20);
}

}  // namespace ballchain::test
