// SPDX-License-Identifier: BSD-3-Clause
#include "settings_sync.hpp"

#include <algorithm>
#include <cstdio>

#include "wire_text.hpp"

namespace ballchain::server::detail {
namespace {

/// The wire form of a setup sensor's settings.
ballchain_wire_settings_t to_wire(const SensorSettings& s, int address) {
  ballchain_wire_settings_t w{};
  w.address = static_cast<std::uint8_t>(address);
  w.gain_sel = static_cast<std::uint8_t>(s.gain_sel);
  w.hallconf = static_cast<std::uint8_t>(s.hallconf);
  w.res_x = static_cast<std::uint8_t>(s.res[0]);
  w.res_y = static_cast<std::uint8_t>(s.res[1]);
  w.res_z = static_cast<std::uint8_t>(s.res[2]);
  w.osr = static_cast<std::uint8_t>(s.osr);
  w.dig_filt = static_cast<std::uint8_t>(s.dig_filt);
  return w;
}

bool same_settings(const ballchain_wire_settings_t& a, const ballchain_wire_settings_t& b) {
  return a.gain_sel == b.gain_sel && a.hallconf == b.hallconf && a.res_x == b.res_x && a.res_y == b.res_y &&
         a.res_z == b.res_z && a.osr == b.osr && a.dig_filt == b.dig_filt;
}

std::string describe(const ballchain_wire_settings_t& s) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "GAIN_SEL %d, HALLCONF 0x%X, RES %d/%d/%d, OSR %d, DIG_FILT %d", s.gain_sel,
                s.hallconf, s.res_x, s.res_y, s.res_z, s.osr, s.dig_filt);
  return buf;
}

/// "OSR 0 (setup 1), DIG_FILT 2 (setup 3)": the fields of `in_force` that
/// differ from `wanted`.
std::string differences(const ballchain_wire_settings_t& in_force, const ballchain_wire_settings_t& wanted) {
  std::string out;
  auto field = [&](const char* name, int have, int want, bool hex = false) {
    if (have == want) return;
    char buf[64];
    if (hex) {
      std::snprintf(buf, sizeof buf, "%s 0x%X (setup 0x%X)", name, have, want);
    } else {
      std::snprintf(buf, sizeof buf, "%s %d (setup %d)", name, have, want);
    }
    out += (out.empty() ? "" : ", ") + std::string(buf);
  };
  field("GAIN_SEL", in_force.gain_sel, wanted.gain_sel);
  field("HALLCONF", in_force.hallconf, wanted.hallconf, true);
  field("RES_X", in_force.res_x, wanted.res_x);
  field("RES_Y", in_force.res_y, wanted.res_y);
  field("RES_Z", in_force.res_z, wanted.res_z);
  field("OSR", in_force.osr, wanted.osr);
  field("DIG_FILT", in_force.dig_filt, wanted.dig_filt);
  return out;
}

}  // namespace

SettingsSync::SettingsSync(const Setup& setup, RateLimitedLog& log) : log_(log) {
  bool all = true;
  for (int j = 0; j < setup.num_sensors(); ++j) {
    const SensorSpec& s = setup.sensors[j];
    if (!s.settings) {
      all = false;
      continue;
    }
    wanted_.push_back({to_wire(*s.settings, s.i2c_address), s.name});
  }
  if (wanted_.empty()) return;
  bool equal = all;
  for (const Wanted& w : wanted_) equal = equal && same_settings(w.settings, wanted_.front().settings);
  if (equal) {
    ballchain_wire_settings_t every = wanted_.front().settings;
    every.address = 0;
    commands_.push_back(every);
  } else {
    for (const Wanted& w : wanted_) commands_.push_back(w.settings);
  }
}

void SettingsSync::start() {
  if (!active()) return;
  attempts_ = 0;
  resets_after_command_ = 0;
  state_ = kArmed;
}

void SettingsSync::on_board_reset() {
  if (!active() || state_ == kGaveUp) return;
  if (state_ == kWaiting) ++resets_after_command_;
  if (attempts_ >= kMaxAttempts) {
    give_up();
    return;
  }
  state_ = kArmed;
}

void SettingsSync::on_data(const io::FrameStream& stream) {
  if (state_ != kDone || data_checked_.size() == wanted_.size()) return;
  for (const Wanted& w : wanted_) {
    if (std::find(data_checked_.begin(), data_checked_.end(), w.settings.address) != data_checked_.end()) continue;
    ballchain_wire_settings_t have{};
    if (!stream.sample_settings(w.settings.address, &have)) continue;  // no conversion of it in this frame
    data_checked_.push_back(w.settings.address);
    if (same_settings(have, w.settings)) continue;
    log_.print("settings-data-" + std::to_string(w.settings.address),
               "sensor " + hex2(w.settings.address) + " (" + w.name +
                   "): its samples carry other settings than the board's INFO confirmed: " +
                   differences(have, w.settings) + " (counts are converted with the settings each sample carries)");
  }
}

void SettingsSync::on_frame(io::SerialPort& port, std::int64_t now_ns) {
  if (state_ == kArmed) send(port, now_ns);
}

void SettingsSync::on_info(const io::FrameStream& stream) {
  if (state_ != kWaiting) return;
  differ_.clear();
  for (const Wanted& w : wanted_) {
    ballchain_wire_settings_t have{};
    const std::string who = "sensor " + hex2(w.settings.address) + " (" + w.name + ")";
    const std::string key = "settings-" + std::to_string(w.settings.address);
    if (!stream.info_settings(w.settings.address, &have)) {
      differ_.push_back({w.settings.address, key, who + ": not in the board's INFO, so its settings cannot be set"});
    } else if (!same_settings(have, w.settings)) {
      differ_.push_back({w.settings.address, key,
                         who + ": settings in force differ from the setup: " + differences(have, w.settings)});
    }
  }
  if (differ_.empty()) {
    state_ = kDone;
    attempts_ = 0;
    resets_after_command_ = 0;
    data_checked_.clear();
    log_.line("board confirms the setup's sensor settings (" + std::to_string(wanted_.size()) + " sensor" +
              (wanted_.size() == 1 ? "" : "s") + ", " + std::to_string(commands_.size()) + " command" +
              (commands_.size() == 1 ? "" : "s") + ")");
  }
}

void SettingsSync::on_error(const ballchain_wire_error_t& e) {
  if (state_ != kWaiting || e.code != BALLCHAIN_ERROR_BAD_SETTINGS) return;
  std::string which = "every sensor";
  std::string settings = describe(commands_.front());
  for (const auto& c : commands_) {
    if (c.address != e.address || e.address == 0) continue;
    which = "sensor " + hex2(e.address);
    for (const Wanted& w : wanted_) {
      if (w.settings.address == e.address) which += " (" + w.name + ")";
    }
    settings = describe(c);
  }
  for (const auto& r : refused_) {
    if (r.address == e.address) return;  // already noted in this attempt
  }
  refused_.push_back({e.address, "settings-refused-" + std::to_string(e.address),
                      "board refused the settings for " + which + " (ERROR BAD_SETTINGS): " + settings +
                          "; it keeps its old settings"});
}

void SettingsSync::poll(io::SerialPort& port, std::int64_t now_ns) {
  if (state_ != kWaiting || now_ns - sent_ns_ < kAnswerNs) return;
  std::vector<Problem> problems = refused_;
  for (const Problem& d : differ_) {  // a refused sensor's old settings are no news
    bool refused = false;
    for (const Problem& r : refused_) refused = refused || r.address == 0 || r.address == d.address;
    if (!refused) problems.push_back(d);
  }
  if (problems.empty()) {  // no INFO and no ERROR since the commands
    problems.push_back({0, "settings-no-answer", "no INFO answered the settings command (CMD_SET_SETTINGS) within " +
                                                     std::to_string(kAnswerNs / 1000000) + " ms"});
  }
  const bool retry = attempts_ < kMaxAttempts;
  const std::string tail = retry ? "; retrying (attempt " + std::to_string(attempts_ + 1) + " of " +
                                       std::to_string(kMaxAttempts) + ")"
                                 : "; gave up after " + std::to_string(kMaxAttempts) +
                                       " attempts (counts are converted with the settings each sample carries)";
  for (const Problem& p : problems) log_.print(p.key + (retry ? "" : "-final"), p.line + tail);
  if (retry) {
    send(port, now_ns);
  } else {
    state_ = kGaveUp;
  }
}

void SettingsSync::give_up() {
  state_ = kGaveUp;
  const std::string n = std::to_string(resets_after_command_);
  log_.print("settings-board-resets",
             resets_after_command_ >= kMaxAttempts
                 ? "the board restarted after each of " + n +
                       " settings commands (CMD_SET_SETTINGS): no more are sent on this connection; estimating "
                       "with the settings the board delivers (each sample carries them)"
                 : "the board restarted " + n + " times while settings commands awaited their answer, " +
                       std::to_string(kMaxAttempts) +
                       " attempts in all: no more are sent on this connection; estimating with the settings "
                       "the board delivers");
}

void SettingsSync::send(io::SerialPort& port, std::int64_t now_ns) {
  for (const ballchain_wire_settings_t& c : commands_) {
    std::uint8_t payload[BALLCHAIN_WIRE_SETTINGS_SIZE], frame[BALLCHAIN_WIRE_SETTINGS_SIZE + BALLCHAIN_WIRE_OVERHEAD];
    const std::size_t len = ballchain_wire_pack_settings(&c, payload, sizeof payload);
    const std::size_t n =
        ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS, payload, len, frame, sizeof frame);
    (void)port.write(frame, n, 10);
  }
  ++attempts_;
  sent_ns_ = now_ns;
  state_ = kWaiting;
  differ_.clear();
  refused_.clear();
}

}  // namespace ballchain::server::detail
