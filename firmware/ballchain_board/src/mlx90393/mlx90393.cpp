// SPDX-License-Identifier: BSD-3-Clause
// MLX90393 driver: see mlx90393.h.
#include "mlx90393.h"

namespace mlx90393 {

namespace {
// Register numbers and field positions (datasheet memory map).
constexpr uint8_t kReg0 = 0x00;
constexpr uint8_t kReg1 = 0x01;
constexpr uint8_t kReg2 = 0x02;
// Register 1 fields cleared for burst: BURST_DATA_RATE[5:0], BURST_SEL[9:6],
// TCMP_EN[10], EXT_TRG[11], WOC_DIFF[12].
constexpr uint16_t kReg1BurstMask = 0x1FFF;
constexpr uint8_t kBurstSelShift = 6;
constexpr uint16_t kHallconfMask = 0x000F;  // reg 0 [3:0]
constexpr uint8_t kGainShift = 4;           // reg 0 [6:4]
constexpr uint16_t kGainMask = 0x0070;
constexpr uint16_t kOsrMask = 0x0003;       // reg 2 [1:0]
constexpr uint8_t kDigFiltShift = 2;        // reg 2 [4:2]
constexpr uint16_t kDigFiltMask = 0x001C;
constexpr uint8_t kResXShift = 5;           // reg 2 [6:5], [8:7], [10:9]
constexpr uint16_t kResMask = 0x07E0;
}  // namespace

bool settings_valid(const Settings& s) {
  if (s.gain_sel > 7 || s.hallconf > 15 || s.res_x > 3 || s.res_y > 3 || s.res_z > 3 || s.osr > 3 ||
      s.dig_filt > 7) {
    return false;
  }
  if (s.hallconf == 0xC && ((s.osr == 0 && s.dig_filt < 2) || (s.osr == 1 && s.dig_filt == 0))) return false;
  return true;
}

uint32_t conversion_time_us(const Settings& s, uint8_t zyxt) {
  uint8_t axes = 0;
  if (zyxt & kAxisX) ++axes;
  if (zyxt & kAxisY) ++axes;
  if (zyxt & kAxisZ) ++axes;
  return axes * axis_conversion_time_us(s.osr, s.dig_filt);
}

uint32_t measurement_time_us(const Settings& s, uint8_t zyxt) {
  return kStandby_us + kActive_us + conversion_time_us(s, zyxt) + kConversionEnd_us;
}

uint16_t reg1_for_burst(uint16_t reg1) {
  return static_cast<uint16_t>((reg1 & ~kReg1BurstMask) | ((kAxisXYZ & 0x0F) << kBurstSelShift));
}

uint16_t reg0_with(uint16_t reg0, const Settings& s) {
  reg0 = static_cast<uint16_t>(reg0 & ~(kHallconfMask | kGainMask));
  return static_cast<uint16_t>(reg0 | (s.hallconf & 0x0F) | ((s.gain_sel & 0x07) << kGainShift));
}

uint16_t reg2_with(uint16_t reg2, const Settings& s) {
  reg2 = static_cast<uint16_t>(reg2 & ~(kOsrMask | kDigFiltMask | kResMask));
  return static_cast<uint16_t>(reg2 | (s.osr & 0x03) | ((s.dig_filt & 0x07) << kDigFiltShift) |
                               ((s.res_x & 0x03) << kResXShift) | ((s.res_y & 0x03) << (kResXShift + 2)) |
                               ((s.res_z & 0x03) << (kResXShift + 4)));
}

Settings settings_from(uint16_t reg0, uint16_t reg2) {
  Settings s;
  s.hallconf = static_cast<uint8_t>(reg0 & kHallconfMask);
  s.gain_sel = static_cast<uint8_t>((reg0 & kGainMask) >> kGainShift);
  s.osr = static_cast<uint8_t>(reg2 & kOsrMask);
  s.dig_filt = static_cast<uint8_t>((reg2 & kDigFiltMask) >> kDigFiltShift);
  s.res_x = static_cast<uint8_t>((reg2 >> kResXShift) & 0x03);
  s.res_y = static_cast<uint8_t>((reg2 >> (kResXShift + 2)) & 0x03);
  s.res_z = static_cast<uint8_t>((reg2 >> (kResXShift + 4)) & 0x03);
  return s;
}

Result Mlx90393::from_bus(BusResult r) {
  last_bus_code_ = static_cast<uint8_t>(r);
  switch (r) {
    case BusResult::kOk:
      return Result::kOk;
    case BusResult::kAddressNack:
      return Result::kNack;
    case BusResult::kTimeout:
      return Result::kTimeout;
    default:
      return Result::kBusError;
  }
}

Result Mlx90393::command(const uint8_t* cmd, uint8_t n, uint8_t* reply, uint8_t reply_n) {
  Result r = from_bus(bus_.write(address_, cmd, n));
  if (r != Result::kOk) return r;
  r = from_bus(bus_.read(address_, reply, reply_n));
  if (r != Result::kOk) return r;
  last_status_ = reply[0];
  if (reply[0] & kStatusError) return Result::kStatusError;
  return Result::kOk;
}

Result Mlx90393::exit_mode() {
  const uint8_t cmd = kCmdExit;
  uint8_t st = 0;
  return command(&cmd, 1, &st, 1);
}

Result Mlx90393::read_register(uint8_t reg, uint16_t* value) {
  const uint8_t cmd[2] = {kCmdReadRegister, static_cast<uint8_t>(reg << 2)};
  uint8_t reply[3] = {0, 0, 0};
  const Result r = command(cmd, 2, reply, 3);
  if (r != Result::kOk) return r;
  if ((reply[0] & kStatusWordsMask) != 0) return Result::kStatusError;  // one word: D1:D0 = 0
  *value = static_cast<uint16_t>((reply[1] << 8) | reply[2]);
  return Result::kOk;
}

Result Mlx90393::write_register(uint8_t reg, uint16_t value) {
  const uint8_t cmd[4] = {kCmdWriteRegister, static_cast<uint8_t>(value >> 8), static_cast<uint8_t>(value & 0xFF),
                          static_cast<uint8_t>(reg << 2)};
  uint8_t st = 0;
  return command(cmd, 4, &st, 1);
}

Result Mlx90393::begin(const Settings& s) {
  if (!settings_valid(s)) return Result::kInvalidSettings;
  const Result r = reset_start();
  if (r != Result::kOk) return r;
  bus_.delay_us(kResetWait_us + 100);  // datasheet 1.5 ms, plus margin
  return configure(s);
}

Result Mlx90393::reset_start() {
  Result r = exit_mode();
  if (r != Result::kOk) return r;
  const uint8_t cmd = kCmdReset;
  uint8_t st = 0;
  r = command(&cmd, 1, &st, 1);
  reset_status_ = st;
  return r;
}

Result Mlx90393::configure(const Settings& s) {
  if (!settings_valid(s)) return Result::kInvalidSettings;
  uint16_t reg0 = 0;
  const Result r = read_register(kReg0, &reg0);
  if (r != Result::kOk) return r;
  if (((reset_status_ | last_status_) & kStatusReset) == 0) return Result::kNoResetFlag;
  return write_settings(s);
}

Result Mlx90393::reconfigure(const Settings& s) {
  if (!settings_valid(s)) return Result::kInvalidSettings;
  const Result r = exit_mode();
  if (r != Result::kOk) return r;
  return write_settings(s);
}

Result Mlx90393::write_settings(const Settings& s) {
  Result r;
  uint16_t reg0 = 0, reg1 = 0, reg2 = 0;
  if ((r = read_register(kReg0, &reg0)) != Result::kOk) return r;
  if ((r = read_register(kReg1, &reg1)) != Result::kOk) return r;
  if ((r = read_register(kReg2, &reg2)) != Result::kOk) return r;
  const uint16_t want0 = reg0_with(reg0, s);
  const uint16_t want1 = reg1_for_burst(reg1);
  const uint16_t want2 = reg2_with(reg2, s);
  if ((r = write_register(kReg0, want0)) != Result::kOk) return r;
  if ((r = write_register(kReg1, want1)) != Result::kOk) return r;
  if ((r = write_register(kReg2, want2)) != Result::kOk) return r;
  if ((r = read_register(kReg0, &reg0)) != Result::kOk) return r;
  if ((r = read_register(kReg1, &reg1)) != Result::kOk) return r;
  if ((r = read_register(kReg2, &reg2)) != Result::kOk) return r;
  if (reg0 != want0 || reg1 != want1 || reg2 != want2) return Result::kVerifyMismatch;
  settings_ = settings_from(reg0, reg2);
  return Result::kOk;
}

Result Mlx90393::start_single(uint8_t zyxt) {
  const uint8_t cmd = static_cast<uint8_t>(kCmdStartSingle | (zyxt & 0x0F));
  uint8_t st = 0;
  return command(&cmd, 1, &st, 1);
}

Result Mlx90393::start_burst(uint8_t zyxt) {
  const uint8_t cmd = static_cast<uint8_t>(kCmdStartBurst | (zyxt & 0x0F));
  uint8_t st = 0;
  return command(&cmd, 1, &st, 1);
}

Result Mlx90393::read_xyz(RawSample* out) {
  const uint8_t cmd = static_cast<uint8_t>(kCmdReadMeasurement | kAxisXYZ);
  uint8_t reply[7] = {0, 0, 0, 0, 0, 0, 0};
  const Result r = command(&cmd, 1, reply, 7);
  out->status = reply[0];
  if (r != Result::kOk) return r;
  if ((reply[0] & kStatusWordsMask) != 2) return Result::kStatusError;  // three words
  out->x = static_cast<uint16_t>((reply[1] << 8) | reply[2]);
  out->y = static_cast<uint16_t>((reply[3] << 8) | reply[4]);
  out->z = static_cast<uint16_t>((reply[5] << 8) | reply[6]);
  return Result::kOk;
}

}  // namespace mlx90393
