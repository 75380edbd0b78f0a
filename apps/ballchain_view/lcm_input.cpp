// SPDX-License-Identifier: BSD-3-Clause
#include "lcm_input.hpp"

#include <sys/stat.h>

namespace ballchain::view {
namespace {

constexpr std::int64_t kMaxPauseUs = 1000000;  // as ballchain_server's replay

}  // namespace

LiveInput::LiveInput(const std::string& url, const ::ballchain::lcm::Channels& channels, StreamState& state)
    : lcm_(url), state_(state) {
  if (!lcm_.good()) throw InputError("cannot start LCM" + (url.empty() ? "" : " on " + url) + " (see docs/host.md)");
  for (const std::string* channel : {&channels.shape, &channels.raw, &channels.status, &channels.truth}) {
    lcm_.subscribe(*channel, &LiveInput::on_message, this);
  }
}

void LiveInput::handle(int timeout_ms) { lcm_.handleTimeout(timeout_ms); }

void LiveInput::on_message(const ::lcm::ReceiveBuffer* buffer, const std::string& channel) {
  state_.on_message(channel, buffer->data, static_cast<int>(buffer->data_size), ::ballchain::lcm::steady_ns());
}

LogReplay::LogReplay(const std::string& path, StreamState& state) : path_(path), state_(state) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
    throw InputError(path + ": cannot read the lcm-logger file (not a regular file)");
  }
  log_ = std::make_unique<::lcm::LogFile>(path, "r");
  if (!log_->good()) throw InputError(path + ": cannot read the lcm-logger file");
  next_ = log_->readNextEvent();
  if (next_ == nullptr) {
    throw InputError(path + ": not an lcm log (no lcm-logger event in its " + std::to_string(st.st_size) + " bytes)");
  }
}

bool LogReplay::advance(std::int64_t now_ns) {
  while (next_ != nullptr) {
    const std::int64_t t_us = next_->timestamp;
    const bool jump = anchor_ns_ < 0 || t_us < anchor_log_utime_ ||
                      t_us - anchor_log_utime_ > (now_ns - anchor_ns_) / 1000 + kMaxPauseUs;
    if (jump) {  // the first event, or the log's clock jumped: pace on from here
      anchor_log_utime_ = t_us;
      anchor_ns_ = now_ns;
    } else if (anchor_ns_ + (t_us - anchor_log_utime_) * 1000 > now_ns) {
      return true;  // not due yet
    }
    state_.on_message(next_->channel, next_->data, next_->datalen, now_ns);
    ++events_;
    next_ = log_->readNextEvent();
  }
  return false;
}

}  // namespace ballchain::view
