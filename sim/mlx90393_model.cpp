// SPDX-License-Identifier: BSD-3-Clause
// Simulated MLX90393: see mlx90393_model.hpp.
#include "mlx90393_model.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace ballchain::sim {

namespace {
// Status byte bits (datasheet, "Status byte"): BURST_MODE, WOC_MODE, SM_MODE,
// ERROR, SED (never set here), RS; D1:D0 = number of reply words - 1.
constexpr uint8_t kBurst = 0x80, kWoc = 0x40, kSingle = 0x20, kError = 0x10, kReset = 0x04;

// Sensitivity, HALLCONF 0xC, RES 0, uT/LSB, [xy | z][GAIN_SEL] (datasheet
// table "Sensitivity"; each RES step doubles it).
constexpr double kSensXY_uT[8] = {0.751, 0.601, 0.451, 0.376, 0.300, 0.250, 0.200, 0.150};
constexpr double kSensZ_uT[8] = {1.210, 0.968, 0.726, 0.605, 0.484, 0.403, 0.323, 0.242};

// Timing (datasheet, "Timing specification" and the conversion-time
// formulas of the register section):
//  T_STBY: standby to active (oscillator start-up) before a conversion.
constexpr double kTStby_us = 220.0;
//  T_ACTIVE: active-mode set-up before the first axis.
constexpr double kTActive_us = 360.0;
//  T_CONV_END: end of conversion (data storage) after the last axis.
constexpr double kTConvEnd_us = 100.0;
//  T_CONVM = kConvMBase + kConvMStep * 2^OSR * (2 + 2^DIG_FILT), per
//  magnetic axis.
constexpr double kConvMBase_us = 67.0, kConvMStep_us = 64.0;
//  T_CONVT = kConvTBase + kConvTStep * 2^OSR2 for the temperature.
constexpr double kConvTBase_us = 67.0, kConvTStep_us = 192.0;
//  Burst interval step: T_INTERVAL = BURST_DATA_RATE * 20 ms (register 1).
constexpr double kBurstRateStep_s = 20e-3;
//  Time after RT (and power-up) before the device takes commands.
constexpr double kResetTime_s = 1.5e-3;
// Temperature word at 25 C (datasheet: TREF typ. 46244 LSB).
constexpr uint16_t kTempRaw25C = 46244;

// RMS noise, GAIN_SEL 7, uT, read off the datasheet's noise figures (their
// HALLCONF is not stated): [DIG_FILT][OSR] = {sigma x and y, sigma z}.
constexpr double kNoise_uT[8][4][2] = {
    {{5.09, 7.68}, {3.46, 5.27}, {2.47, 3.76}, {1.72, 2.59}},  // DIG_FILT 0
    {{4.08, 6.14}, {2.82, 4.46}, {2.06, 3.05}, {1.42, 2.28}},  // 1
    {{3.04, 4.63}, {2.21, 3.37}, {1.54, 2.38}, {1.07, 1.64}},  // 2
    {{2.28, 3.52}, {1.57, 2.44}, {1.12, 1.70}, {0.81, 1.23}},  // 3
    {{1.59, 2.48}, {1.13, 1.79}, {0.80, 1.23}, {0.59, 0.88}},  // 4
    {{1.15, 1.72}, {0.81, 1.19}, {0.55, 0.90}, {0.42, 0.64}},  // 5
    {{0.82, 1.25}, {0.60, 0.91}, {0.41, 0.64}, {0.31, 0.51}},  // 6
    {{0.58, 0.92}, {0.42, 0.65}, {0.30, 0.47}, {0.22, 0.39}},  // 7
};

int popcount4(uint8_t v) {
  int n = 0;
  for (int bit = 0; bit < 4; ++bit)
    if (v & (1 << bit)) ++n;
  return n;
}
}  // namespace

Mlx90393Model::Mlx90393Model(uint8_t address, uint32_t seed) : address_(address), rng_(seed) { power_up(0.0); }

void Mlx90393Model::power_up(double t_s) {
  regs_.fill(0);
  regs_[0x00] = 0x007C;  // HALLCONF 0xC, GAIN_SEL 7
  // reg 0x01 = 0: TCMP_EN 0, BURST_SEL 0, BURST_DATA_RATE 0.
  // reg 0x02 = 0: OSR 0 / DIG_FILT 0 is illegal at HALLCONF 0xC, so a
  // master must configure it before measuring.
  mode_ = Mode::kIdle;
  reset_flag_ = true;
  reset_done_s_ = t_s;
  sm_pending_ = sm_converted_ = false;
  burst_done_k_ = burst_read_k_ = -1;
  reply_pending_ = false;
  reply_len_ = reply_pos_ = 0;
  in_write_ = in_read_ = false;
  cmd_len_ = 0;
}

void Mlx90393Model::set_present(bool present, double t_s) {
  update(t_s);
  if (present && !present_) power_up(t_s + kResetTime_s);
  if (!present && present_) {  // power lost: whatever ran stops
    mode_ = Mode::kIdle;
    sm_pending_ = false;
    reply_pending_ = false;
    in_write_ = in_read_ = false;
  }
  present_ = present;
}

void Mlx90393Model::error(const std::string& what, double t_s) {
  char buf[200];
  std::snprintf(buf, sizeof buf, "MLX90393 0x%02X at %.6f s: %s", address_, t_s, what.c_str());
  errors_.emplace_back(buf);
}

void Mlx90393Model::log(Event::Kind k, double t, uint8_t b) {
  if (log_events_) events_.push_back({k, t, b});
}

double Mlx90393Model::sensitivity_uT(int axis, int gain_sel, int res, int hallconf) {
  if (hallconf != 0xC || gain_sel < 0 || gain_sel > 7 || res < 0 || res > 3) return 0.0;
  return (axis == 2 ? kSensZ_uT[gain_sel] : kSensXY_uT[gain_sel]) * (1 << res);
}

std::array<double, 2> Mlx90393Model::datasheet_noise_uT(int dig_filt, int osr) {
  dig_filt = std::clamp(dig_filt, 0, 7);
  osr = std::clamp(osr, 0, 3);
  return {kNoise_uT[dig_filt][osr][0], kNoise_uT[dig_filt][osr][1]};
}

double Mlx90393Model::sequence_time_s(uint8_t zyxt, int osr, int dig_filt, int osr2) {
  const double conv_m_us = kConvMBase_us + kConvMStep_us * (1 << osr) * (2.0 + (1 << dig_filt));
  const int axes = popcount4(zyxt & 0x0E);
  double us = kTStby_us + kTActive_us + axes * conv_m_us + kTConvEnd_us;
  if (zyxt & 0x01) us += kConvTBase_us + kConvTStep_us * (1 << osr2);
  return us * 1e-6;
}

double Mlx90393Model::conversion_time_s(uint8_t zyxt) const {
  return sequence_time_s(zyxt, regs_[2] & 0x03, (regs_[2] >> 2) & 0x07, (regs_[2] >> 11) & 0x03);
}

double Mlx90393Model::burst_period_s(uint8_t zyxt) const {
  return conversion_time_s(zyxt) + (regs_[1] & 0x3F) * kBurstRateStep_s;
}

bool Mlx90393Model::config_legal() const {
  const int hallconf = regs_[0] & 0x0F;
  const int osr = regs_[2] & 0x03;
  const int df = (regs_[2] >> 2) & 0x07;
  if (hallconf == 0xC && ((osr == 0 && df < 2) || (osr == 1 && df == 0))) return false;
  return true;
}

Mlx90393Model::Conversion Mlx90393Model::capture(uint8_t zyxt) const {
  Conversion c;
  c.zyxt = zyxt;
  c.osr = regs_[2] & 0x03;
  c.dig_filt = (regs_[2] >> 2) & 0x07;
  c.gain = (regs_[0] >> 4) & 0x07;
  c.hallconf = regs_[0] & 0x0F;
  for (int a = 0; a < 3; ++a) c.res[a] = (regs_[2] >> (5 + 2 * a)) & 0x03;
  return c;
}

uint16_t Mlx90393Model::to_word(double field_T, int axis, const Conversion& c) const {
  const int res = c.res[axis];
  double sens = sensitivity_uT(axis, c.gain, res, c.hallconf);
  if (sens == 0.0) sens = sensitivity_uT(axis, c.gain, res, 0xC);  // other HALLCONF: same scale here
  const double counts = std::nearbyint(field_T * 1e6 / sens);
  switch (res) {
    case 2:
      return static_cast<uint16_t>(std::clamp(counts + 32768.0, 0.0, 65535.0));
    case 3:
      return static_cast<uint16_t>(std::clamp(counts + 16384.0, 0.0, 32767.0));
    default:
      return static_cast<uint16_t>(static_cast<int16_t>(std::clamp(counts, -32768.0, 32767.0)));
  }
}

void Mlx90393Model::convert(double t_end_s, const Conversion& c) {
  const std::array<double, 3> b = field_ ? field_(t_end_s) : std::array<double, 3>{0, 0, 0};
  std::array<double, 3> sigma_T{noise_T_, noise_T_, noise_T_};
  if (datasheet_noise_) {
    const auto s = datasheet_noise_uT(c.dig_filt, c.osr);
    sigma_T = {s[0] * 1e-6, s[0] * 1e-6, s[1] * 1e-6};
  }
  std::normal_distribution<double> unit(0.0, 1.0);
  for (int a = 0; a < 3; ++a) {
    const double v = b[a] + (sigma_T[a] > 0 ? sigma_T[a] * unit(rng_) : 0.0);
    last_field_T_[a] = b[a];
    last_words_[a] = to_word(v, a, c);
    data_words_[1 + a] = last_words_[a];
  }
  data_words_[0] = kTempRaw25C;
  last_conversion_end_s_ = t_end_s;
}

void Mlx90393Model::update(double t_s) {
  if (mode_ == Mode::kSingle && sm_pending_ && !sm_converted_ && t_s >= sm_end_s_) {
    convert(sm_end_s_, conv_);
    sm_converted_ = true;
    ++conversions_;
  }
  if (mode_ == Mode::kBurst && t_s >= burst_first_end_s_) {
    auto end_of = [&](int64_t k) { return burst_first_end_s_ + static_cast<double>(k) * burst_period_s_; };
    int64_t k = static_cast<int64_t>(std::floor((t_s - burst_first_end_s_) / burst_period_s_));
    while (k > 0 && end_of(k) > t_s) --k;
    while (end_of(k + 1) <= t_s) ++k;
    if (k > burst_done_k_) {
      conversions_ += static_cast<uint64_t>(k - burst_done_k_);
      burst_done_k_ = k;
      convert(end_of(k), conv_);  // only the newest is ever read
    }
  }
}

uint8_t Mlx90393Model::status_bits() const {
  uint8_t s = 0;
  if (mode_ == Mode::kBurst) s |= kBurst;
  if (mode_ == Mode::kWakeOnChange) s |= kWoc;
  if (mode_ == Mode::kSingle) s |= kSingle;
  if (reset_flag_ && !fault_no_reset_flag_) s |= kReset;
  return s;
}

void Mlx90393Model::reply_status(uint8_t extra) {
  reply_[0] = static_cast<uint8_t>(status_bits() | extra);
  reply_len_ = 1;
}

void Mlx90393Model::reply_no_data(uint8_t zyxt) {
  reply_[0] = static_cast<uint8_t>(status_bits() | kError);  // D1:D0 = 0
  reply_len_ = 1;
  for (int w = 0; w < popcount4(zyxt); ++w) {
    reply_[reply_len_++] = 0;
    reply_[reply_len_++] = 0;
  }
}

void Mlx90393Model::reply_data(uint8_t zyxt, const Delivery& d) {
  (void)d;
  reply_[0] = static_cast<uint8_t>(status_bits() | ((popcount4(zyxt) - 1) & 0x03));
  reply_len_ = 1;
  for (int bit = 0; bit < 4; ++bit) {  // T, X, Y, Z order
    if (!(zyxt & (1 << bit))) continue;
    const uint16_t w = data_words_[bit];
    reply_[reply_len_++] = static_cast<uint8_t>(w >> 8);
    reply_[reply_len_++] = static_cast<uint8_t>(w & 0xFF);
  }
}

bool Mlx90393Model::on_start(bool read, double t_s) {
  if (!present_) return false;
  update(t_s);
  log(Event::kStart, t_s, static_cast<uint8_t>((address_ << 1) | (read ? 1 : 0)));
  if (in_write_) on_stop(t_s);  // repeated START ends the write phase
  if (read) {
    if (!reply_pending_) error("read transaction without a pending reply", t_s);
    in_read_ = true;
  } else {
    if (reply_pending_ && reply_pos_ < reply_len_) error("new command while the previous reply was not read", t_s);
    reply_pending_ = false;
    in_read_ = false;
    in_write_ = true;
    cmd_len_ = 0;
    cmd_overflow_ = false;
  }
  return true;
}

bool Mlx90393Model::on_write(uint8_t byte, double t_s) {
  if (!present_) return false;
  update(t_s);
  log(Event::kWrite, t_s, byte);
  if (!in_write_) {
    error("byte written outside a write transaction", t_s);
    return false;
  }
  if (cmd_len_ < cmd_.size()) {
    cmd_[cmd_len_++] = byte;
  } else {
    cmd_overflow_ = true;
  }
  return true;
}

uint8_t Mlx90393Model::on_read(double t_s) {
  if (!present_) return 0xFF;
  update(t_s);
  if (!in_read_ || !reply_pending_) {
    error("byte read without a pending reply", t_s);
    log(Event::kRead, t_s, 0xFF);
    return 0xFF;
  }
  if (reply_pos_ >= reply_len_) {
    error("read past the end of the reply", t_s);
    log(Event::kRead, t_s, 0xFF);
    return 0xFF;
  }
  const uint8_t b = reply_[reply_pos_++];
  if (reply_pos_ == reply_len_) reply_pending_ = false, reply_pos_ = reply_len_ = 0;
  log(Event::kRead, t_s, b);
  return b;
}

void Mlx90393Model::on_stop(double t_s) {
  if (!present_) return;
  update(t_s);
  log(Event::kStop, t_s, 0);
  if (in_write_) {
    in_write_ = false;
    execute(t_s);
  }
  in_read_ = false;
}

void Mlx90393Model::execute(double t_s) {
  if (cmd_len_ == 0) return;  // address probe
  reply_pos_ = 0;
  reply_pending_ = true;
  const uint8_t op = cmd_[0] & 0xF0;
  const uint8_t zyxt = cmd_[0] & 0x0F;
  if (t_s < reset_done_s_) error("command less than 1.5 ms after reset", t_s);
  switch (op) {
    case 0x80: command_exit(zyxt, t_s); break;
    case 0xF0:
      if (command_reset(zyxt, t_s)) return;  // the RS bit stays for the next reply too
      break;
    case 0x10: command_start_burst(zyxt, t_s); break;
    case 0x20: command_start_wake_on_change(t_s); break;
    case 0x30: command_start_single(zyxt, t_s); break;
    case 0x40: command_read_measurement(zyxt, t_s); break;
    case 0x50: command_read_register(zyxt, t_s); break;
    case 0x60: command_write_register(zyxt, t_s); break;
    case 0xD0:  // HR
    case 0xE0:  // HS
      reply_status(expect_length(1, t_s) && zyxt == 0 ? 0 : kError);
      break;
    default: {
      char buf[40];
      std::snprintf(buf, sizeof buf, "unknown command 0x%02X", cmd_[0]);
      error(buf, t_s);
      reply_status(kError);
      break;
    }
  }
  reset_flag_ = false;  // reported once, in the reply of the command after RT
}

bool Mlx90393Model::expect_length(size_t n, double t_s) {
  if (cmd_len_ != n || cmd_overflow_) {
    char buf[80];
    std::snprintf(buf, sizeof buf, "command 0x%02X with %zu bytes, expected %zu", cmd_[0], cmd_len_, n);
    error(buf, t_s);
    return false;
  }
  return true;
}

// EX: leaves burst, wake-on-change and single measurement.
void Mlx90393Model::command_exit(uint8_t zyxt, double t_s) {
  if (!expect_length(1, t_s) || zyxt != 0) {
    reply_status(kError);
    return;
  }
  mode_ = Mode::kIdle;
  sm_pending_ = false;
  reply_status(0);
}

// RT: true when the device reset (its reply and the next carry RS).
bool Mlx90393Model::command_reset(uint8_t zyxt, double t_s) {
  if (!expect_length(1, t_s) || zyxt != 0) {
    reply_status(kError);
    return false;
  }
  power_up(t_s + kResetTime_s);
  reply_pending_ = true;
  reply_status(0);
  return true;
}

// SB: the axes of the command, or BURST_SEL when zyxt is 0.
void Mlx90393Model::command_start_burst(uint8_t zyxt, double t_s) {
  if (!expect_length(1, t_s)) {
    reply_status(kError);
    return;
  }
  const uint8_t axes = zyxt != 0 ? zyxt : static_cast<uint8_t>((regs_[1] >> 6) & 0x0F);
  const char* why = nullptr;
  if (mode_ != Mode::kIdle) {
    why = "SB while a measurement or another mode is running (EX first)";
  } else if (axes == 0) {
    why = "SB with no axis (zyxt 0 and BURST_SEL 0)";
  } else if (!config_legal()) {
    why = "SB with an illegal OSR/DIG_FILT pair at HALLCONF 0xC";
  }
  if (why != nullptr) {
    error(why, t_s);
    reply_status(kError);
    return;
  }
  mode_ = Mode::kBurst;
  conv_ = capture(axes);
  burst_start_s_ = t_s;
  burst_first_end_s_ = t_s + conversion_time_s(axes);
  burst_period_s_ = burst_period_s(axes);
  burst_done_k_ = burst_read_k_ = -1;
  reply_status(0);
}

// SW: accepted, never converts here.
void Mlx90393Model::command_start_wake_on_change(double t_s) {
  if (!expect_length(1, t_s)) {
    reply_status(kError);
    return;
  }
  if (mode_ != Mode::kIdle) {
    error("SW while a measurement or another mode is running", t_s);
    reply_status(kError);
    return;
  }
  mode_ = Mode::kWakeOnChange;
  reply_status(0);
}

// SM: one conversion of zyxt with the settings in force now.
void Mlx90393Model::command_start_single(uint8_t zyxt, double t_s) {
  const char* why = nullptr;
  if (!expect_length(1, t_s)) {
    why = "";  // already reported
  } else if (zyxt == 0) {
    why = "SM with no axis";
  } else if (mode_ == Mode::kBurst || mode_ == Mode::kWakeOnChange) {
    why = "SM in burst or wake-on-change mode";
  } else if (sm_pending_) {
    why = sm_converted_ ? "SM while the previous measurement was not read"
                        : "SM while the previous measurement is still converting";
  } else if (!config_legal()) {
    why = "SM with an illegal OSR/DIG_FILT pair at HALLCONF 0xC";
  }
  if (why != nullptr) {
    if (*why) error(why, t_s);
    ++rejected_sm_;
    reply_status(kError);
    return;
  }
  mode_ = Mode::kSingle;
  conv_ = capture(zyxt);
  sm_pending_ = true;
  sm_converted_ = false;
  sm_start_s_ = t_s;
  sm_end_s_ = t_s + conversion_time_s(zyxt);
  reply_status(0);
}

// Whether an RM of zyxt finds a conversion to deliver; fills what the mode
// knows of it (burst index, start time).
bool Mlx90393Model::measurement_ready(uint8_t zyxt, double t_s, Delivery* d) {
  if (mode_ == Mode::kBurst) {
    if ((zyxt & conv_.zyxt) != zyxt) {
      error("RM of an axis the burst does not convert", t_s);
      return false;
    }
    if (burst_done_k_ <= burst_read_k_) {
      ++burst_rm_no_data_;  // polling: legitimate, not a protocol error
      return false;
    }
    d->burst = true;
    d->index = static_cast<uint64_t>(burst_done_k_);
    d->t_start_s = burst_start_s_;
    burst_read_k_ = burst_done_k_;
    return true;
  }
  if (mode_ != Mode::kSingle || !sm_pending_) {
    error("RM without a measurement", t_s);
    return false;
  }
  if (!sm_converted_) {
    ++early_rm_;
    char buf[120];
    std::snprintf(buf, sizeof buf, "RM %.1f us before the conversion ends", (sm_end_s_ - t_s) * 1e6);
    error(buf, t_s);
    return false;
  }
  if ((zyxt & conv_.zyxt) != zyxt) {
    error("RM of an axis the SM did not measure", t_s);
    return false;
  }
  d->t_start_s = sm_start_s_;
  return true;
}

// RM: the newest conversion (burst) or the single measurement's, once.
void Mlx90393Model::command_read_measurement(uint8_t zyxt, double t_s) {
  if (!expect_length(1, t_s)) {
    reply_status(kError);
    return;
  }
  if (zyxt == 0) {
    error("RM with no axis", t_s);
    reply_status(kError);
    return;
  }
  Delivery d;
  if (!measurement_ready(zyxt, t_s, &d)) {
    reply_no_data(zyxt);
    return;
  }
  d.t_read_s = t_s;
  d.t_end_s = last_conversion_end_s_;
  d.zyxt = zyxt;
  d.osr = static_cast<uint8_t>(conv_.osr);
  d.dig_filt = static_cast<uint8_t>(conv_.dig_filt);
  d.field_T = last_field_T_;
  d.words = last_words_;
  reply_data(zyxt, d);
  if (deliveries_.size() >= kMaxDeliveries) deliveries_.pop_front();
  deliveries_.push_back(d);
  ++reads_;
  if (mode_ == Mode::kSingle) {
    sm_pending_ = false;
    mode_ = Mode::kIdle;
  }
}

// RR: register cmd_[1] >> 2.
void Mlx90393Model::command_read_register(uint8_t zyxt, double t_s) {
  if (!expect_length(2, t_s) || zyxt != 0) {
    reply_status(kError);
    return;
  }
  const uint8_t r = cmd_[1] >> 2;
  reply_status(0);
  reply_[reply_len_++] = static_cast<uint8_t>(regs_[r & 0x3F] >> 8);
  reply_[reply_len_++] = static_cast<uint8_t>(regs_[r & 0x3F] & 0xFF);
}

// WR: cmd_[1..2] into register cmd_[3] >> 2 (unless that write is faulted).
void Mlx90393Model::command_write_register(uint8_t zyxt, double t_s) {
  if (!expect_length(4, t_s) || zyxt != 0) {
    reply_status(kError);
    return;
  }
  const uint8_t r = cmd_[3] >> 2;
  if (static_cast<int>(r & 0x3F) != fault_write_ignored_reg_)
    regs_[r & 0x3F] = static_cast<uint16_t>((cmd_[1] << 8) | cmd_[2]);
  reply_status(0);
}

}  // namespace ballchain::sim
