// SPDX-License-Identifier: BSD-3-Clause
#include "stream_state.hpp"

namespace ballchain::view {
namespace {

// Only what decodes with sane counts replaces the newest (convert.hpp):
// anything on the group may be sent to us.
template <typename Message>
bool decode(const void* data, int size, std::optional<Message>* out) {
  Message m;
  if (lcm::decode_checked(data, size, m) != lcm::Decoded::kOk) return false;
  *out = std::move(m);
  return true;
}

int ring_index(std::int32_t seq) {
  const int i = static_cast<int>(seq % StreamState::kTruthFrames);
  return i < 0 ? i + StreamState::kTruthFrames : i;
}

}  // namespace

void StreamState::on_message(const std::string& channel, const void* data, int size, std::int64_t now_ns) {
  bool ok = true;
  if (channel == channels_.shape) {
    shape_rate_.tick(now_ns);
    ok = decode(data, size, &shape_);
  } else if (channel == channels_.raw) {
    raw_rate_.tick(now_ns);
    ok = decode(data, size, &raw_);
  } else if (channel == channels_.status) {
    ok = decode(data, size, &status_);
  } else if (channel == channels_.truth) {
    shape_t m;
    ok = lcm::decode_checked(data, size, m) == lcm::Decoded::kOk;
    if (ok) {
      latest_truth_ = ring_index(m.seq);
      truth_[latest_truth_] = std::move(m);
    }
  }
  if (!ok) ++undecodable_;
}

const shape_t* StreamState::truth_of(std::int32_t seq) const {
  const shape_t& t = truth_[ring_index(seq)];
  return latest_truth_ >= 0 && t.seq == seq && t.num_balls > 0 ? &t : nullptr;
}

}  // namespace ballchain::view
