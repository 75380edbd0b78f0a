// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// What the view knows of the streams: the newest SHAPE, RAW and STATUS, the
// recent TRUTH by sequence number (so the estimate is compared with the
// truth of its own frame, as ballchain_monitor does), and how many of each
// arrived per second. Filled from live LCM or from a log (lcm_input.hpp),
// on one thread; read on the same thread when a snapshot is made.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "ballchain/lcm/convert.hpp"

namespace ballchain::view {

/// Messages per second over the last whole second.
class RateMeter {
 public:
  void tick(std::int64_t now_ns) {
    if (now_ns - window_start_ns_ >= 1000000000) {
      rate_hz_ = window_start_ns_ == 0 ? 0.0 : count_ * 1e9 / static_cast<double>(now_ns - window_start_ns_);
      window_start_ns_ = now_ns;
      count_ = 0;
    }
    ++count_;
  }
  /// 0 once nothing arrived for two seconds.
  double rate_hz(std::int64_t now_ns) const { return now_ns - window_start_ns_ > 2000000000 ? 0.0 : rate_hz_; }

 private:
  std::int64_t window_start_ns_ = 0;
  long count_ = 0;
  double rate_hz_ = 0.0;
};

class StreamState {
 public:
  explicit StreamState(const ::ballchain::lcm::Channels& channels) : channels_(channels), truth_(kTruthFrames) {}

  /// Decodes a message of one of the four channels (others are ignored).
  void on_message(const std::string& channel, const void* data, int size, std::int64_t now_ns);
  /// Messages of the four channels that did not decode as their type (an
  /// older fingerprint: a log recorded before protocol 2, or another program).
  std::uint64_t undecodable() const { return undecodable_; }

  const std::optional<shape_t>& shape() const { return shape_; }
  const std::optional<raw_field_t>& raw() const { return raw_; }
  const std::optional<status_t>& status() const { return status_; }
  /// The truth of frame `seq`, when it is among the recent ones.
  const shape_t* truth_of(std::int32_t seq) const;
  /// The newest truth (drawn when no estimate matches a truth frame).
  const shape_t* latest_truth() const { return latest_truth_ < 0 ? nullptr : &truth_[latest_truth_]; }
  double shape_rate_hz(std::int64_t now_ns) const { return shape_rate_.rate_hz(now_ns); }
  double raw_rate_hz(std::int64_t now_ns) const { return raw_rate_.rate_hz(now_ns); }

  /// Truth frames kept: 2 s at 500 frames/s, far more than the server's lag.
  static constexpr int kTruthFrames = 1024;

 private:
  ::ballchain::lcm::Channels channels_;
  std::optional<shape_t> shape_;
  std::optional<raw_field_t> raw_;
  std::optional<status_t> status_;
  std::vector<shape_t> truth_;  // ring, by seq modulo kTruthFrames
  int latest_truth_ = -1;
  RateMeter shape_rate_, raw_rate_;
  std::uint64_t undecodable_ = 0;
};

}  // namespace ballchain::view
