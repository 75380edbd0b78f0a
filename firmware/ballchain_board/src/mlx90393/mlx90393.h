// SPDX-License-Identifier: BSD-3-Clause
// Driver for one Melexis MLX90393 3-axis magnetometer on I2C.
//
// Datasheet facts used (MLX90393 datasheet; firmware/README.md): commands SB 0x10|zyxt,
// SW 0x20|zyxt, SM 0x30|zyxt, RM 0x40|zyxt, RR 0x50 then reg<<2, WR 0x60 then
// D15..8, D7..0, reg<<2, EX 0x80, HR 0xD0, HS 0xE0, RT 0xF0; every command
// answers a status byte (0x80 burst, 0x40 wake-on-change, 0x20 single
// measurement, 0x10 error, 0x08 single-bit error corrected, 0x04 reset,
// D1:D0 = reply words - 1). RM returns status then T, X, Y, Z (the selected
// ones), big-endian. Register 0x00: HALLCONF[3:0], GAIN_SEL[6:4];
// 0x01: BURST_DATA_RATE[5:0], BURST_SEL[9:6], TCMP_EN[10], EXT_TRG[11],
// WOC_DIFF[12]; 0x02: OSR[1:0], DIG_FILT[4:2], RES_X[6:5], RES_Y[8:7],
// RES_Z[10:9], OSR2[12:11]. (OSR, DIG_FILT) = (0,0), (0,1), (1,0) are
// illegal with HALLCONF 0xC. Wait 1.5 ms after RT; RT answers with the RS
// bit (0x04), which the next command's status still shows.
//
// Timing (datasheet "timing specification"): a measurement is the whole
// sequence T_STBY + T_ACTIVE + m * T_CONVM (+ T_CONVT) + T_CONV_END, with
// T_STBY 220 us, T_ACTIVE 360 us, T_CONV_END 100 us, T_CONVM = 67 + 64 *
// 2^OSR * (2 + 2^DIG_FILT) us per magnetic axis, T_CONVT = 67 + 192 * 2^OSR2
// us: 2033 us for XYZ at OSR 0, DIG_FILT 2. In burst mode with
// BURST_DATA_RATE 0 the sequence repeats back to back. An RM before the
// conversion is done answers ERROR.
//
// Contract: no allocation, no exceptions, every operation returns a Result;
// bus time only (begin() also waits the 1.5 ms reset time; reset_start() and
// configure() split it for callers that must not block). One object per
// sensor.
#pragma once

#include <stdint.h>

#include "i2c_bus.h"

namespace mlx90393 {

enum Command : uint8_t {
  kCmdStartBurst = 0x10,
  kCmdStartWakeOnChange = 0x20,
  kCmdStartSingle = 0x30,
  kCmdReadMeasurement = 0x40,
  kCmdReadRegister = 0x50,
  kCmdWriteRegister = 0x60,
  kCmdExit = 0x80,
  kCmdMemoryRecall = 0xD0,
  kCmdMemoryStore = 0xE0,
  kCmdReset = 0xF0
};

/// zyxt selection bits of SB/SW/SM/RM.
enum Axis : uint8_t { kAxisT = 0x01, kAxisX = 0x02, kAxisY = 0x04, kAxisZ = 0x08, kAxisXYZ = 0x0E };

enum StatusBit : uint8_t {
  kStatusBurst = 0x80,
  kStatusWakeOnChange = 0x40,
  kStatusSingle = 0x20,
  kStatusError = 0x10,
  kStatusSingleErrorCorrected = 0x08,
  kStatusReset = 0x04,
  kStatusWordsMask = 0x03
};

/// Time to wait after RT before the next command, microseconds (datasheet 1.5 ms).
constexpr uint16_t kResetWait_us = 1500;
/// Datasheet measurement sequence around the conversions, microseconds.
constexpr uint16_t kStandby_us = 220;        ///< T_STBY: IDLE to STBY
constexpr uint16_t kActive_us = 360;         ///< T_ACTIVE: STBY to ACTIVE
constexpr uint16_t kConversionEnd_us = 100;  ///< T_CONV_END: end of the analog active mode

/// Measurement settings. Defaults: the fastest legal filter at HALLCONF 0xC
/// (OSR 0, DIG_FILT 2: 451 us per axis, 1.35 ms for x, y, z, which keeps the
/// four-sensor loop above 200 frames/s); GAIN_SEL 7 and RES 0 give the finest
/// step (0.150 uT XY, 0.242 uT Z) with a +-4.9 mT (XY) range, far above the
/// chain's < 1 mT at the array.
struct Settings {
  uint8_t gain_sel = 7;    ///< 0..7
  uint8_t hallconf = 0xC;  ///< 0..15 (0xC is the only one the host converts)
  uint8_t res_x = 0, res_y = 0, res_z = 0;  ///< 0..3
  uint8_t osr = 0;         ///< 0..3
  uint8_t dig_filt = 2;    ///< 0..7
};

/// False for out-of-range fields and the illegal (OSR, DIG_FILT) pairs.
bool settings_valid(const Settings& s);
/// T_CONVM, the conversion of one axis, microseconds: 67 + 64 * 2^OSR *
/// (2 + 2^DIG_FILT). In 32 bits on every target: the AVR's int has 16, and
/// the slowest setting (OSR 3, DIG_FILT 7) needs 17.
constexpr uint32_t axis_conversion_time_us(uint8_t osr, uint8_t dig_filt) {
  return UINT32_C(67) + (UINT32_C(64) << osr) * (UINT32_C(2) + (UINT32_C(1) << dig_filt));
}
// Checked by the compiler of each target (avr-g++ included).
static_assert(axis_conversion_time_us(3, 7) == 66627UL, "T_CONVM at OSR 3, DIG_FILT 7 overflows");

/// Conversion time for the axes in `zyxt` (x, y, z only; T is not timed
/// here), microseconds: n_axes * (67 + 64 * 2^OSR * (2 + 2^DIG_FILT)).
uint32_t conversion_time_us(const Settings& s, uint8_t zyxt);
/// The whole measurement for the x, y, z axes in `zyxt`: T_STBY + T_ACTIVE +
/// conversion_time_us() + T_CONV_END (T is not measured by this firmware).
/// The time from SM (or SB) to the data, and the burst period.
uint32_t measurement_time_us(const Settings& s, uint8_t zyxt);
/// Register words holding `s`, keeping the other bits of `reg0`/`reg2`.
uint16_t reg0_with(uint16_t reg0, const Settings& s);
uint16_t reg2_with(uint16_t reg2, const Settings& s);
/// Register 1 for back-to-back burst conversions of x, y, z: BURST_DATA_RATE
/// 0, BURST_SEL zyx, TCMP_EN, EXT_TRG and WOC_DIFF off; COMM_MODE and
/// TRIG_INT kept.
uint16_t reg1_for_burst(uint16_t reg1);
/// Settings fields read back from register words.
Settings settings_from(uint16_t reg0, uint16_t reg2);

enum class Result : uint8_t {
  kOk = 0,
  kNack,             ///< address not acknowledged (sensor absent)
  kBusError,         ///< data NACK, short read or other bus failure
  kTimeout,          ///< bus timeout
  kStatusError,      ///< status byte had ERROR set, or wrong reply size
  kVerifyMismatch,   ///< register read-back differs from what was written
  kInvalidSettings,  ///< settings_valid() is false; nothing was sent
  kNoResetFlag       ///< after RT, neither RT's answer nor the next one had RS set
};

struct RawSample {
  uint8_t status = 0;
  uint16_t x = 0, y = 0, z = 0;  ///< words as sent (RES 2/3 carry offsets)
};

class Mlx90393 {
 public:
  Mlx90393(I2cBus& bus, uint8_t address) : bus_(bus), address_(address) {}

  /// reset_start(), wait kResetWait_us + 100 us, configure(s).
  Result begin(const Settings& s);
  /// EX then RT. The sensor takes commands again kResetWait_us later.
  Result reset_start();
  /// After reset_start() and its wait: checks that the reset was
  /// acknowledged (RS bit), then writes GAIN_SEL/HALLCONF (reg 0), the burst
  /// setup (reg 1, reg1_for_burst) and OSR, DIG_FILT, RES (reg 2) by
  /// read-modify-write, and reads all three back.
  Result configure(const Settings& s);
  /// As configure(s) without the reset: EX first (leaves burst mode), then
  /// the register writes and read-back. For a settings change at run time.
  Result reconfigure(const Settings& s);
  /// SM for `zyxt`.
  Result start_single(uint8_t zyxt = kAxisXYZ);
  /// SB for `zyxt`: conversions back to back until EX or RT.
  Result start_burst(uint8_t zyxt = kAxisXYZ);
  /// RM for x, y, z; checks the status byte (no ERROR, 3 words). kStatusError
  /// with the ERROR bit in last_status() is also the sensor's answer to an
  /// RM before its conversion is done.
  Result read_xyz(RawSample* out);
  Result exit_mode();
  Result read_register(uint8_t reg, uint16_t* value);
  Result write_register(uint8_t reg, uint16_t value);

  uint8_t address() const { return address_; }
  /// Status byte of the last command that got one.
  uint8_t last_status() const { return last_status_; }
  /// Bus code of the last failure (BusResult numbering).
  uint8_t last_bus_code() const { return last_bus_code_; }
  /// Settings as read back by the last successful begin().
  const Settings& settings() const { return settings_; }

 private:
  /// Writes `n` command bytes, reads `reply_n` bytes (status first).
  Result command(const uint8_t* cmd, uint8_t n, uint8_t* reply, uint8_t reply_n);
  Result from_bus(BusResult r);
  Result write_settings(const Settings& s);

  I2cBus& bus_;
  uint8_t address_;
  uint8_t last_status_ = 0;
  uint8_t last_bus_code_ = 0;
  uint8_t reset_status_ = 0;  // RT's answer
  Settings settings_;
};

}  // namespace mlx90393
