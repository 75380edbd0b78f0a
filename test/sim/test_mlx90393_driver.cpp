// SPDX-License-Identifier: BSD-3-Clause
// The firmware's MLX90393 driver compiled for the host against a fake I2C
// bus. The bus records every transaction (checked against the datasheet's
// command bytes) and forwards it to the simulated sensor with 400 kHz bus
// timing (START 1 bit, 9 bits per byte, STOP 1 bit; the command executes at
// the STOP); a fake clock advances with delays and with that bus time.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "mlx90393.h"
#include "mlx90393_model.hpp"

namespace {

using mlx90393::BusResult;
using mlx90393::Result;

class FakeBus final : public mlx90393::I2cBus {
 public:
  static constexpr double kBit_s = 2.5e-6;  // 400 kHz
  explicit FakeBus(ballchain::sim::Mlx90393Model& dev) : dev_(dev) {}
  BusResult write(uint8_t address, const uint8_t* data, uint8_t n) override {
    writes.emplace_back(data, data + n);
    t_s += 10 * kBit_s;  // START + address byte
    BusResult r = BusResult::kOk;
    if (address != dev_.address() || !dev_.on_start(false, t_s)) {
      r = BusResult::kAddressNack;
    } else {
      for (uint8_t i = 0; i < n; ++i) {
        t_s += 9 * kBit_s;
        if (!dev_.on_write(data[i], t_s)) {
          r = BusResult::kDataNack;
          break;
        }
      }
    }
    t_s += kBit_s;  // STOP
    dev_.on_stop(t_s);
    return r;
  }
  BusResult read(uint8_t address, uint8_t* data, uint8_t n) override {
    t_s += 10 * kBit_s;
    BusResult r = BusResult::kOk;
    if (address != dev_.address() || !dev_.on_start(true, t_s)) {
      r = BusResult::kAddressNack;
    } else {
      for (uint8_t i = 0; i < n; ++i) {
        t_s += 9 * kBit_s;
        data[i] = dev_.on_read(t_s);
      }
    }
    t_s += kBit_s;
    dev_.on_stop(t_s);
    return r;
  }
  void delay_us(uint16_t us) override { t_s += us * 1e-6; }

  double t_s = 0.01;
  std::vector<std::vector<uint8_t>> writes;

 private:
  ballchain::sim::Mlx90393Model& dev_;
};

/// Waits (from the end of the SM's read) the model's whole datasheet
/// sequence (T_STBY + T_ACTIVE + 3 T_CONVM + T_CONV_END, see
/// test_mlx90393_model.cpp), whatever the driver's conversion_time_us() says.
void wait_conversion(FakeBus& bus, const ballchain::sim::Mlx90393Model& dev) {
  bus.delay_us(static_cast<uint16_t>(std::ceil(dev.conversion_time_s(mlx90393::kAxisXYZ) * 1e6)));
}

TEST(Mlx90393Driver, ConversionTimeIsTheDatasheetFormula) {
  mlx90393::Settings s;  // OSR 0, DIG_FILT 2
  EXPECT_EQ(mlx90393::conversion_time_us(s, mlx90393::kAxisXYZ), 3u * (67 + 64 * 1 * (2 + 4)));
  s.osr = 3;
  s.dig_filt = 7;
  EXPECT_EQ(mlx90393::conversion_time_us(s, mlx90393::kAxisX), 67u + 64u * 8u * (2u + 128u));
}

TEST(Mlx90393Driver, IllegalFilterPairsAreRejectedWithoutBusTraffic) {
  ballchain::sim::Mlx90393Model dev(0x0C);
  FakeBus bus(dev);
  mlx90393::Mlx90393 mlx(bus, 0x0C);
  const int illegal[3][2] = {{0, 0}, {0, 1}, {1, 0}};
  for (const auto& p : illegal) {
    mlx90393::Settings s;
    s.osr = static_cast<uint8_t>(p[0]);
    s.dig_filt = static_cast<uint8_t>(p[1]);
    EXPECT_FALSE(mlx90393::settings_valid(s));
    EXPECT_EQ(mlx.begin(s), Result::kInvalidSettings);
  }
  EXPECT_TRUE(bus.writes.empty());
  mlx90393::Settings ok;
  ok.osr = 1;
  ok.dig_filt = 1;
  EXPECT_TRUE(mlx90393::settings_valid(ok));
}

TEST(Mlx90393Driver, BeginSendsTheDatasheetSequenceAndConfigures) {
  ballchain::sim::Mlx90393Model dev(0x0D);
  FakeBus bus(dev);
  mlx90393::Mlx90393 mlx(bus, 0x0D);
  mlx90393::Settings s;
  s.gain_sel = 5;
  s.res_x = 1;
  s.res_y = 2;
  s.res_z = 3;
  s.osr = 1;
  s.dig_filt = 3;
  ASSERT_EQ(mlx.begin(s), Result::kOk);
  ASSERT_GE(bus.writes.size(), 4u);
  EXPECT_EQ(bus.writes[0], std::vector<uint8_t>({0x80}));  // EX
  EXPECT_EQ(bus.writes[1], std::vector<uint8_t>({0xF0}));  // RT
  // Register words by hand: reg 0 = GAIN_SEL 5 << 4 | HALLCONF 0xC = 0x005C;
  // reg 2 = OSR 1 | DIG_FILT 3 << 2 | RES_X 1 << 5 | RES_Y 2 << 7 | RES_Z 3 << 9.
  EXPECT_EQ(dev.reg(0), 0x005C);
  EXPECT_EQ(dev.reg(2), 1 | (3 << 2) | (1 << 5) | (2 << 7) | (3 << 9));
  bool wrote_reg0 = false;
  for (const auto& w : bus.writes)
    if (w == std::vector<uint8_t>({0x60, 0x00, 0x5C, 0x00})) wrote_reg0 = true;  // WR D15..8 D7..0 reg<<2
  EXPECT_TRUE(wrote_reg0);
  EXPECT_EQ(mlx.settings().gain_sel, 5);
  EXPECT_EQ(mlx.settings().res_z, 3);
  EXPECT_TRUE(dev.protocol_errors().empty()) << dev.protocol_errors()[0];
}

TEST(Mlx90393Driver, BeginSetsRegister1ForBurstAndKeepsItsOtherBits) {
  ballchain::sim::Mlx90393Model dev(0x0C);
  // A previous user left TCMP_EN (bit 10), EXT_TRG (11), WOC_DIFF (12), a
  // burst data rate of 5 and BURST_SEL t only; COMM_MODE (bits 14:13) = 3.
  dev.poke_register(1, (3u << 13) | (1u << 12) | (1u << 11) | (1u << 10) | (0x1u << 6) | 5u);
  FakeBus bus(dev);
  mlx90393::Mlx90393 mlx(bus, 0x0C);
  // reconfigure(): the settings change at run time (no RT, which would load
  // the power-up values).
  ASSERT_EQ(mlx.reconfigure(mlx90393::Settings{}), Result::kOk);
  // BURST_DATA_RATE 0, BURST_SEL zyx (0xE << 6), TCMP_EN/EXT_TRG/WOC_DIFF 0,
  // COMM_MODE kept.
  EXPECT_EQ(dev.reg(1), (3u << 13) | (0xEu << 6));
}

TEST(Mlx90393Driver, AResetWithoutTheRsBitIsRefused) {
  ballchain::sim::Mlx90393Model dev(0x0C);
  dev.set_fault_no_reset_flag(true);
  FakeBus bus(dev);
  mlx90393::Mlx90393 mlx(bus, 0x0C);
  EXPECT_EQ(mlx.begin(mlx90393::Settings{}), Result::kNoResetFlag);
}

TEST(Mlx90393Driver, ARegister1ThatDoesNotTakeTheWriteIsAVerifyMismatch) {
  ballchain::sim::Mlx90393Model dev(0x0C);
  dev.set_fault_write_ignored(1);
  FakeBus bus(dev);
  mlx90393::Mlx90393 mlx(bus, 0x0C);
  EXPECT_EQ(mlx.begin(mlx90393::Settings{}), Result::kVerifyMismatch);
}

TEST(Mlx90393Driver, MeasuresWithGainAndResolutionApplied) {
  ballchain::sim::Mlx90393Model dev(0x0C);
  dev.set_field_source([](double) { return std::array<double, 3>{30e-6, -45e-6, 121e-6}; });
  FakeBus bus(dev);
  mlx90393::Mlx90393 mlx(bus, 0x0C);
  mlx90393::Settings s;  // GAIN_SEL 7, RES 0: 0.150 / 0.242 uT per LSB
  ASSERT_EQ(mlx.begin(s), Result::kOk);
  ASSERT_EQ(mlx.start_single(), Result::kOk);
  EXPECT_EQ(bus.writes.back(), std::vector<uint8_t>({0x3E}));  // SM zyx
  wait_conversion(bus, dev);
  mlx90393::RawSample raw;
  ASSERT_EQ(mlx.read_xyz(&raw), Result::kOk);
  EXPECT_EQ(bus.writes.back(), std::vector<uint8_t>({0x4E}));  // RM zyx
  EXPECT_EQ(raw.status & 0x03, 2);                             // three words
  EXPECT_EQ(static_cast<int16_t>(raw.x), 200);                 // 30 / 0.150
  EXPECT_EQ(static_cast<int16_t>(raw.y), -300);                // -45 / 0.150
  EXPECT_EQ(static_cast<int16_t>(raw.z), 500);                 // 121 / 0.242
  // RES 2 on x: offset 32768, step 0.600 uT -> 32768 + 50.
  s.res_x = 2;
  ASSERT_EQ(mlx.begin(s), Result::kOk);
  ASSERT_EQ(mlx.start_single(), Result::kOk);
  wait_conversion(bus, dev);
  ASSERT_EQ(mlx.read_xyz(&raw), Result::kOk);
  EXPECT_EQ(raw.x, 32768 + 50);
  EXPECT_TRUE(dev.protocol_errors().empty());
}

TEST(Mlx90393Driver, ReadingBeforeTheConversionEndsIsAStatusError) {
  ballchain::sim::Mlx90393Model dev(0x0C);
  FakeBus bus(dev);
  mlx90393::Mlx90393 mlx(bus, 0x0C);
  ASSERT_EQ(mlx.begin(mlx90393::Settings()), Result::kOk);
  ASSERT_EQ(mlx.start_single(), Result::kOk);
  mlx90393::RawSample raw;
  EXPECT_EQ(mlx.read_xyz(&raw), Result::kStatusError);
  EXPECT_TRUE(raw.status & 0x10);
  EXPECT_FALSE(dev.protocol_errors().empty()) << "the model flags the early read";
  EXPECT_EQ(dev.early_rm(), 1u);
}

TEST(Mlx90393Driver, AbsentSensorIsANack) {
  ballchain::sim::Mlx90393Model dev(0x0C);
  dev.set_present(false);
  FakeBus bus(dev);
  mlx90393::Mlx90393 mlx(bus, 0x0C);
  EXPECT_EQ(mlx.begin(mlx90393::Settings()), Result::kNack);
  EXPECT_EQ(mlx.last_bus_code(), static_cast<uint8_t>(BusResult::kAddressNack));
}

}  // namespace
