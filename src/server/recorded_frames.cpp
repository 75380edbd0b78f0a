// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/server/recorded_frames.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "ballchain/lcm/decode_checked.hpp"
#include "ballchain/raw_field_t.hpp"

namespace ballchain::server {

RecordedFrames::RecordedFrames(std::vector<int> addresses) : addresses_(std::move(addresses)) {}

RecordedFrames::Result RecordedFrames::convert(const void* data, int size, std::int64_t arrival_ns,
                                               QueuedFrame* out) {
  raw_field_t raw;
  switch (lcm::decode_checked(data, size, raw)) {
    case lcm::Decoded::kOk: break;
    case lcm::Decoded::kUndecodable: return Result::kUndecodable;
    case lcm::Decoded::kMalformed: return Result::kMalformed;
  }
  // Times within 2^56 us (2,000 years) of the epoch: the clock arithmetic
  // (differences, the mean of the sample times) cannot overflow.
  constexpr std::int64_t kTimeLimitUs = std::int64_t{1} << 56;
  auto sane = [](std::int64_t t) { return t > -kTimeLimitUs && t < kTimeLimitUs; };
  if (!sane(raw.utime) || !sane(raw.board_utime)) return Result::kMalformed;
  for (std::int64_t t : raw.sample_utime) {
    if (!sane(t)) return Result::kMalformed;
  }
  QueuedFrame q;
  io::RawField& f = q.raw;
  f.host_utime = raw.utime;
  f.arrival_ns = arrival_ns;
  f.board_utime = raw.board_utime;
  f.seq = static_cast<std::uint32_t>(raw.seq);
  f.num_sensors = raw.num_sensors;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  for (int j = 0; j < f.num_sensors; ++j) {
    std::int8_t status = raw.sensor_status[j];
    // A status-0 sample that is not finite is no reading either (live, the
    // host's conversion never makes one).
    if (status == 0 && !(std::isfinite(raw.field_T[j][0]) && std::isfinite(raw.field_T[j][1]) &&
                         std::isfinite(raw.field_T[j][2]))) {
      status = io::kSensorNoSample;
    }
    for (int a = 0; a < 3; ++a) f.field_T[j][a] = status == 0 ? raw.field_T[j][a] : kNaN;
    f.sensor_status[j] = status;
    f.sample_utime[j] = raw.sample_utime[j];
    f.address[j] = addresses_.empty()
                       ? 0
                       : static_cast<std::uint8_t>(addresses_[std::min<std::size_t>(j, addresses_.size() - 1)]);
    saturated_ += status == io::kSensorSaturated;
  }
  if (have_board_ && f.board_utime < last_board_utime_) clock_.reset();
  have_board_ = true;
  last_board_utime_ = f.board_utime;
  clock_.observe(f.host_utime, f.board_utime);
  q.board_to_steady_us = clock_.offset_us() + (f.arrival_ns / 1000 - f.host_utime);
  *out = q;
  return Result::kFrame;
}

}  // namespace ballchain::server
