// SPDX-License-Identifier: BSD-3-Clause
// The simulated MLX90393 against the datasheet's numbers: the whole
// measurement sequence (T_STBY + T_ACTIVE + m * T_CONVM [+ T_CONVT] +
// T_CONV_END), single and burst mode, data-ready, saturation per RES and the
// datasheet noise. Driven by a 400 kHz timed bus (i2c_test_bus.hpp); every
// expected number is written out from the datasheet formulas here.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "i2c_test_bus.hpp"
#include "mlx90393_model.hpp"

namespace {

using ballchain::sim::Mlx90393Model;
using ballchain::sim::test::TimedBus;

constexpr uint8_t kAddr = 0x0C;
constexpr uint8_t kErrorBit = 0x10;

// reg 2 word: OSR[1:0], DIG_FILT[4:2], RES_X[6:5], RES_Y[8:7], RES_Z[10:9], OSR2[12:11].
uint16_t reg2(int osr, int df, int res = 0, int osr2 = 0) {
  return static_cast<uint16_t>(osr | (df << 2) | (res << 5) | (res << 7) | (res << 9) | (osr2 << 11));
}

void write_reg(TimedBus& bus, uint8_t r, uint16_t v) {
  const auto st = bus.command({0x60, static_cast<uint8_t>(v >> 8), static_cast<uint8_t>(v & 0xFF),
                               static_cast<uint8_t>(r << 2)},
                              1);
  ASSERT_EQ(st.size(), 1u);
  ASSERT_EQ(st[0] & kErrorBit, 0) << "WR reg " << int(r);
}

uint16_t word(const std::vector<uint8_t>& reply, int i) {
  return static_cast<uint16_t>((reply[1 + 2 * i] << 8) | reply[2 + 2 * i]);
}

struct Fixture {
  Mlx90393Model dev{kAddr, 7};
  TimedBus bus{dev};
  explicit Fixture(uint16_t r2 = reg2(0, 2), uint16_t r1 = 0) {
    write_reg(bus, 2, r2);
    write_reg(bus, 1, r1);
  }
  /// Time at which the STOP of an SM/SB written now executes it.
  double start(uint8_t cmd) {
    bus.write({cmd});
    const double t = bus.t_s;
    const auto st = bus.read(1);
    EXPECT_EQ(st.at(0) & kErrorBit, 0) << "command 0x" << std::hex << int(cmd) << " refused";
    return t;
  }
};

TEST(Mlx90393Model, SequenceTimeIsTheDatasheetSum) {
  // XYZ, OSR 0, DIG_FILT 2: 220 + 360 + 3 * (67 + 64 * 1 * (2 + 4)) + 100 = 2033 us.
  EXPECT_NEAR(Mlx90393Model::sequence_time_s(0x0E, 0, 2, 0), 2033e-6, 1e-12);
  // XYZ, OSR 1, DIG_FILT 4: 220 + 360 + 3 * (67 + 64 * 2 * 18) + 100 = 7793 us.
  EXPECT_NEAR(Mlx90393Model::sequence_time_s(0x0E, 1, 4, 0), 7793e-6, 1e-12);
  // + T at OSR2 0: + 67 + 192 = 8052 us; at OSR2 2: + 67 + 768 = 8628 us.
  EXPECT_NEAR(Mlx90393Model::sequence_time_s(0x0F, 1, 4, 0), 8052e-6, 1e-12);
  EXPECT_NEAR(Mlx90393Model::sequence_time_s(0x0F, 1, 4, 2), 8628e-6, 1e-12);
  // One axis, OSR 3, DIG_FILT 7: 220 + 360 + (67 + 64 * 8 * 130) + 100 = 67307 us.
  EXPECT_NEAR(Mlx90393Model::sequence_time_s(0x02, 3, 7, 0), 67307e-6, 1e-12);
}

TEST(Mlx90393Model, SingleMeasurementIsReadyAfterTheWholeSequence) {
  Fixture f;
  f.dev.set_field_source([](double) { return std::array<double, 3>{30e-6, -45e-6, 121e-6}; });
  const double t0 = f.start(0x3E);  // SM xyz
  // RM executed 2032 us after the SM: ERROR, no data, a protocol error.
  auto r = f.bus.command_at(t0 + 2032e-6, {0x4E}, 7);
  ASSERT_EQ(r.size(), 7u);
  EXPECT_TRUE(r[0] & kErrorBit);
  EXPECT_EQ(r[0] & 0x03, 0) << "no data words";
  for (int i = 1; i < 7; ++i) EXPECT_EQ(r[i], 0);
  EXPECT_EQ(f.dev.early_rm(), 1u);
  EXPECT_EQ(f.dev.protocol_errors().size(), 1u);
  // 2034 us after: data, three words, single-mode bit.
  r = f.bus.command_at(t0 + 2034e-6, {0x4E}, 7);
  ASSERT_EQ(r.size(), 7u);
  EXPECT_EQ(r[0] & (kErrorBit | 0x03), 0x02);
  EXPECT_TRUE(r[0] & 0x20);
  EXPECT_EQ(static_cast<int16_t>(word(r, 0)), 200);   // 30 / 0.150
  EXPECT_EQ(static_cast<int16_t>(word(r, 1)), -300);  // -45 / 0.150
  EXPECT_EQ(static_cast<int16_t>(word(r, 2)), 500);   // 121 / 0.242
  EXPECT_NEAR(f.dev.last_conversion_end_s(), t0 + 2033e-6, 1e-12);
  ASSERT_EQ(f.dev.deliveries().size(), 1u);
  EXPECT_NEAR(f.dev.deliveries()[0].t_end_s, t0 + 2033e-6, 1e-12);
  EXPECT_NEAR(f.dev.deliveries()[0].t_start_s, t0, 1e-12);
  EXPECT_EQ(f.dev.conversions(), 1u);
  EXPECT_EQ(f.dev.reads(), 1u);
  EXPECT_EQ(f.dev.protocol_errors().size(), 1u) << "only the early RM";
  // A second RM without SM: no measurement.
  r = f.bus.command({0x4E}, 7);
  EXPECT_TRUE(r[0] & kErrorBit);
  EXPECT_EQ(f.dev.protocol_errors().size(), 2u);
}

TEST(Mlx90393Model, OtherSettingsAndTemperatureFollowTheFormula) {
  // OSR 1, DIG_FILT 4, OSR2 0, with T: 8052 us (see SequenceTimeIsTheDatasheetSum).
  Fixture f(reg2(1, 4));
  const double t0 = f.start(0x3F);
  auto r = f.bus.command_at(t0 + 8051e-6, {0x4F}, 9);
  EXPECT_TRUE(r.at(0) & kErrorBit);
  r = f.bus.command_at(t0 + 8053e-6, {0x4F}, 9);
  ASSERT_EQ(r.size(), 9u);
  EXPECT_EQ(r[0] & (kErrorBit | 0x03), 0x03) << "four words";
  EXPECT_EQ(word(r, 0), 46244) << "T at 25 C";
  EXPECT_NEAR(f.dev.last_conversion_end_s(), t0 + 8052e-6, 1e-12);
  // Without T at the same settings: 7793 us.
  const double t1 = f.start(0x3E);
  EXPECT_TRUE(f.bus.command_at(t1 + 7792e-6, {0x4E}, 7).at(0) & kErrorBit);
  EXPECT_FALSE(f.bus.command_at(t1 + 7794e-6, {0x4E}, 7).at(0) & kErrorBit);
  EXPECT_EQ(f.dev.early_rm(), 2u);
}

TEST(Mlx90393Model, TheFieldIsSampledAtTheEndOfTheConversion) {
  Fixture f;
  // x ramps 1 uT per ms: the value at the end differs from the start by 2 uT.
  f.dev.set_field_source([](double t) { return std::array<double, 3>{t * 1e-3, 0, 0}; });
  const double t0 = f.start(0x3E);
  const auto r = f.bus.command_at(t0 + 3e-3, {0x4E}, 7);
  const double t_end = t0 + 2033e-6;
  EXPECT_EQ(static_cast<int16_t>(word(r, 0)), std::lround(t_end * 1e-3 * 1e6 / 0.150));
  EXPECT_NEAR(f.dev.deliveries().back().field_T[0], t_end * 1e-3, 1e-15);
}

TEST(Mlx90393Model, SmWhileAMeasurementIsPendingIsRejected) {
  Fixture f;
  const double t0 = f.start(0x3E);
  // Still converting.
  auto st = f.bus.command_at(t0 + 500e-6, {0x3E}, 1);
  EXPECT_TRUE(st.at(0) & kErrorBit);
  EXPECT_EQ(f.dev.rejected_sm(), 1u);
  // Converted but not read.
  st = f.bus.command_at(t0 + 2500e-6, {0x3E}, 1);
  EXPECT_TRUE(st.at(0) & kErrorBit);
  EXPECT_EQ(f.dev.rejected_sm(), 2u);
  EXPECT_EQ(f.dev.protocol_errors().size(), 2u);
  // The first measurement is intact: its end is still t0 + 2033 us.
  f.bus.command({0x4E}, 7);
  EXPECT_NEAR(f.dev.deliveries().back().t_end_s, t0 + 2033e-6, 1e-12);
  // Read: a new SM is accepted.
  st = f.bus.command({0x3E}, 1);
  EXPECT_FALSE(st.at(0) & kErrorBit);
  EXPECT_EQ(f.dev.rejected_sm(), 2u);
  EXPECT_EQ(f.dev.protocol_errors().size(), 2u);
}

TEST(Mlx90393Model, BurstRepeatsEverySequenceAndPollingIsNoProtocolError) {
  Fixture f;  // BURST_DATA_RATE 0: period = the sequence, 2033 us
  f.dev.set_field_source([](double t) { return std::array<double, 3>{t * 1e-3, 0, 0}; });
  const double t0 = f.start(0x1E);  // SB xyz
  EXPECT_TRUE(f.dev.in_burst());
  auto r = f.bus.command_at(t0 + 2032e-6, {0x4E}, 7);
  EXPECT_TRUE(r.at(0) & kErrorBit) << "first conversion not done";
  EXPECT_TRUE(r[0] & 0x80) << "burst bit";
  EXPECT_EQ(f.dev.burst_rm_without_data(), 1u);
  r = f.bus.command_at(t0 + 2034e-6, {0x4E}, 7);
  EXPECT_EQ(r.at(0) & (kErrorBit | 0x83), 0x82);
  EXPECT_NEAR(f.dev.deliveries().back().t_end_s, t0 + 2033e-6, 1e-12);
  // Polled again before the next one: no data, still no protocol error.
  r = f.bus.command_at(t0 + 2300e-6, {0x4E}, 7);
  EXPECT_TRUE(r.at(0) & kErrorBit);
  EXPECT_EQ(f.dev.burst_rm_without_data(), 2u);
  // Second conversion at t0 + 2 * 2033 us.
  EXPECT_TRUE(f.bus.command_at(t0 + 2 * 2033e-6 - 1e-6, {0x4E}, 7).at(0) & kErrorBit);
  r = f.bus.command_at(t0 + 2 * 2033e-6 + 1e-6, {0x4E}, 7);
  EXPECT_FALSE(r.at(0) & kErrorBit);
  EXPECT_NEAR(f.dev.deliveries().back().t_end_s, t0 + 2 * 2033e-6, 1e-12);
  EXPECT_EQ(f.dev.deliveries().back().index, 1u);
  // Skip three: RM returns the newest (index 4, end t0 + 5 * 2033 us),
  // sampled at its own end.
  r = f.bus.command_at(t0 + 5 * 2033e-6 + 100e-6, {0x4E}, 7);
  EXPECT_FALSE(r.at(0) & kErrorBit);
  EXPECT_EQ(f.dev.deliveries().back().index, 4u);
  EXPECT_NEAR(f.dev.deliveries().back().t_end_s, t0 + 5 * 2033e-6, 1e-12);
  EXPECT_EQ(static_cast<int16_t>(word(r, 0)), std::lround((t0 + 5 * 2033e-6) * 1e-3 * 1e6 / 0.150));
  EXPECT_EQ(f.dev.conversions(), 5u);
  EXPECT_EQ(f.dev.burst_rm_without_data(), 3u);
  EXPECT_EQ(f.dev.early_rm(), 0u);
  EXPECT_TRUE(f.dev.protocol_errors().empty()) << f.dev.protocol_errors()[0];
  // SM in burst is rejected; EX leaves burst; RM then has no measurement.
  EXPECT_TRUE(f.bus.command({0x3E}, 1).at(0) & kErrorBit);
  EXPECT_EQ(f.dev.rejected_sm(), 1u);
  const auto st = f.bus.command({0x80}, 1);
  EXPECT_FALSE(st.at(0) & 0x80);
  EXPECT_FALSE(f.dev.in_burst());
  EXPECT_TRUE(f.bus.command({0x4E}, 7).at(0) & kErrorBit);
  EXPECT_EQ(f.dev.protocol_errors().size(), 2u) << "SM in burst, RM after EX";
}

TEST(Mlx90393Model, BurstDataRateAddsTwentyMsSteps) {
  // BURST_DATA_RATE 5 (reg 1 bits 5:0): period = 2033 us + 100 ms.
  Fixture f(reg2(0, 2), 5);
  const double t0 = f.start(0x1E);
  EXPECT_NEAR(f.dev.burst_period_s(0x0E), 2033e-6 + 0.1, 1e-12);
  EXPECT_FALSE(f.bus.command_at(t0 + 2034e-6, {0x4E}, 7).at(0) & kErrorBit);
  const double t1 = t0 + 2033e-6 + 0.1 + 2033e-6;
  EXPECT_TRUE(f.bus.command_at(t1 - 1e-6, {0x4E}, 7).at(0) & kErrorBit);
  EXPECT_FALSE(f.bus.command_at(t1 + 1e-6, {0x4E}, 7).at(0) & kErrorBit);
  EXPECT_NEAR(f.dev.deliveries().back().t_end_s, t1, 1e-12);
  EXPECT_TRUE(f.dev.protocol_errors().empty());
}

TEST(Mlx90393Model, BurstSelInRegister1ChoosesTheAxesOfSbZero) {
  // BURST_SEL (reg 1 bits 9:6) = z y x (0b1110): SB 0x10 converts xyz.
  Fixture f(reg2(0, 2), 0x0E << 6);
  const double t0 = f.start(0x10);
  EXPECT_FALSE(f.bus.command_at(t0 + 2034e-6, {0x4E}, 7).at(0) & kErrorBit);
  EXPECT_NEAR(f.dev.last_conversion_end_s(), t0 + 2033e-6, 1e-12);
  EXPECT_TRUE(f.dev.protocol_errors().empty());
  // BURST_SEL x only: RM of x, y, z asks for axes the burst does not convert.
  Fixture g(reg2(0, 2), 0x02 << 6);
  const double t1 = g.start(0x10);
  // One axis: 220 + 360 + 451 + 100 = 1131 us.
  EXPECT_FALSE(g.bus.command_at(t1 + 1132e-6, {0x42}, 3).at(0) & kErrorBit);
  EXPECT_TRUE(g.bus.command({0x4E}, 7).at(0) & kErrorBit);
  EXPECT_EQ(g.dev.protocol_errors().size(), 1u);
}

TEST(Mlx90393Model, CountsSaturateAtTheLimitsOfEachRes) {
  struct Case {
    int res;
    uint16_t hi, lo;
  } cases[] = {{0, 0x7FFF, 0x8000}, {1, 0x7FFF, 0x8000}, {2, 0xFFFF, 0x0000}, {3, 0x7FFF, 0x0000}};
  for (const auto& c : cases) {
    Fixture f(reg2(0, 2, c.res));
    f.dev.set_field_source([](double) { return std::array<double, 3>{40e-3, -40e-3, 1e-6}; });
    const double t0 = f.start(0x3E);
    const auto r = f.bus.command_at(t0 + 2100e-6, {0x4E}, 7);
    EXPECT_EQ(word(r, 0), c.hi) << "RES " << c.res;
    EXPECT_EQ(word(r, 1), c.lo) << "RES " << c.res;
    EXPECT_TRUE(f.dev.protocol_errors().empty());
  }
  // Just inside the range at RES 0 (GAIN 7: 0.150 uT/LSB): 4.9 mT -> 32667.
  Fixture f;
  f.dev.set_field_source([](double) { return std::array<double, 3>{4.9e-3, 0, 0}; });
  const double t0 = f.start(0x3E);
  EXPECT_EQ(static_cast<int16_t>(word(f.bus.command_at(t0 + 2100e-6, {0x4E}, 7), 0)), 32667);
}

// Sample standard deviation of the decoded field (uT) over n burst
// conversions at a constant field, with Sheppard's correction for the
// quantisation step.
std::array<double, 3> measured_sigma_uT(TimedBus& bus, int osr, int df, int n) {
  write_reg(bus, 2, reg2(osr, df));
  bus.command({0x1E}, 1);
  const double t0 = bus.t_s;
  const double period = Mlx90393Model::sequence_time_s(0x0E, osr, df, 0);
  std::array<double, 3> sum{}, sum2{};
  const double step[3] = {0.150, 0.150, 0.242};
  for (int k = 0; k < n; ++k) {
    const auto r = bus.command_at(t0 + (k + 1) * period + 300e-6, {0x4E}, 7);
    EXPECT_FALSE(r.at(0) & kErrorBit);
    for (int a = 0; a < 3; ++a) {
      const double v = static_cast<int16_t>(word(r, a)) * step[a];
      sum[a] += v;
      sum2[a] += v * v;
    }
  }
  bus.command({0x80}, 1);
  std::array<double, 3> s{};
  for (int a = 0; a < 3; ++a) {
    const double mean = sum[a] / n;
    const double var = (sum2[a] - n * mean * mean) / (n - 1) - step[a] * step[a] / 12.0;
    s[a] = std::sqrt(var);
  }
  return s;
}

TEST(Mlx90393Model, DatasheetNoiseHasTheTablesSigma) {
  Mlx90393Model dev(kAddr, 12345);
  dev.set_field_source([](double) { return std::array<double, 3>{100e-6, -50e-6, 200e-6}; });
  dev.set_datasheet_noise(true);
  TimedBus bus(dev);
  // (OSR, DIG_FILT) -> datasheet sigma xy / z in uT.
  struct Case {
    int osr, df;
    double xy, z;
  } cases[] = {{0, 2, 3.04, 4.63}, {1, 4, 1.13, 1.79}, {3, 7, 0.22, 0.39}, {2, 5, 0.55, 0.90}};
  constexpr int kN = 3000;  // relative standard error of sigma: 1 / sqrt(2 n) = 1.3 %
  for (const auto& c : cases) {
    const auto table = Mlx90393Model::datasheet_noise_uT(c.df, c.osr);
    EXPECT_DOUBLE_EQ(table[0], c.xy);
    EXPECT_DOUBLE_EQ(table[1], c.z);
    const auto s = measured_sigma_uT(bus, c.osr, c.df, kN);
    EXPECT_NEAR(s[0], c.xy, 0.06 * c.xy) << "OSR " << c.osr << " DIG_FILT " << c.df;
    EXPECT_NEAR(s[1], c.xy, 0.06 * c.xy) << "OSR " << c.osr << " DIG_FILT " << c.df;
    EXPECT_NEAR(s[2], c.z, 0.06 * c.z) << "OSR " << c.osr << " DIG_FILT " << c.df;
  }
  EXPECT_TRUE(dev.protocol_errors().empty()) << dev.protocol_errors()[0];
  // The fixed-sigma alternative.
  Mlx90393Model fixed(kAddr, 99);
  fixed.set_field_source([](double) { return std::array<double, 3>{0, 0, 0}; });
  fixed.set_noise_T(2e-6);
  TimedBus bus2(fixed);
  const auto s = measured_sigma_uT(bus2, 0, 2, kN);
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(s[a], 2.0, 0.12) << a;
}

TEST(Mlx90393Model, ResetSetsRsInItsReplyAndTheNext) {
  Fixture f;
  auto st = f.bus.command({0xF0}, 1);
  EXPECT_TRUE(st.at(0) & 0x04);
  f.bus.wait(1.6e-3);
  st = f.bus.command({0x80}, 1);
  EXPECT_TRUE(st.at(0) & 0x04) << "the next reply still has RS";
  st = f.bus.command({0x80}, 1);
  EXPECT_FALSE(st.at(0) & 0x04);
  EXPECT_EQ(f.dev.reg(2), 0) << "registers back to power-on";
  EXPECT_TRUE(f.dev.protocol_errors().empty());
}

TEST(Mlx90393Model, ACommandDuringTheResetTimeIsAProtocolError) {
  Fixture f;
  f.bus.command({0xF0}, 1);
  f.bus.command({0x80}, 1);  // ~0.1 ms after RT
  EXPECT_EQ(f.dev.protocol_errors().size(), 1u);
}

}  // namespace
