// SPDX-License-Identifier: BSD-3-Clause
// Scenario tests of the real firmware ELF in simavr with real I2C bus timing
// (SimavrBoard) and four simulated MLX90393 that follow the datasheet's
// timing (Mlx90393Model): fields from ballchain's forward model
// (calib/paper_config_I.yaml) plus a background, datasheet noise on unless
// said otherwise. Everything is measured in emulated time, never wall time.
//
// In every window (>= 2 s after a settle time for the presence scenarios),
// for each present sensor (BoardRig::stats, board_rig.hpp):
//  - >= 95 % of DATA frames carry status OK (NO_SAMPLE is not valid);
//  - each OK sample is a conversion the sensor delivered (same words, read
//    before the frame), its decoded field is the forward model at the end of
//    that conversion within half a step + 5 datasheet sigma, and its
//    sample_utime is within [-20, +100] us of that end;
//  - no protocol error in any sensor model (RM polling in burst mode is not
//    one);
// and rates: four sensors at OSR 0 / DIG_FILT 2 >= 440 DATA frames/s; fewer
// sensors >= 400 valid samples/s each; no sensor: <= 50 DATA frames/s.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "board_rig.hpp"

namespace {

using ballchain::sim::Mlx90393Model;
using ballchain::sim::SimavrBoard;
using ballchain::BoardTrajectory;
using ballchain::sim::test::BoardRig;
using ballchain::sim::test::kDeg;
using ballchain::sim::test::print_window;
using ballchain::sim::test::RigOptions;
using ballchain::sim::test::WindowStats;

constexpr uint8_t kAddr[4] = {0x0C, 0x0D, 0x0E, 0x0F};
// Datasheet sequence (T_STBY + T_ACTIVE + 3 T_CONVM + T_CONV_END), us.
constexpr double kPeriodDefault_us = 2033;  // OSR 0, DIG_FILT 2
constexpr double kPeriodOsr1Df4_us = 7793;  // OSR 1, DIG_FILT 4

RigOptions static_options(const std::vector<bool>& present = {true, true, true, true}) {
  RigOptions o;
  o.trajectory.phi_rad = 90 * kDeg;
  o.trajectory.psi_rad = 60 * kDeg;
  o.present = present;
  return o;
}

std::string problems(const WindowStats& w, int j) {
  std::string s;
  for (const auto& p : w.sensors[j].problems) s += "\n    " + p;
  return s;
}

// The per-sensor checks of a window for a present sensor; at most
// `max_utime_bad` of the OK samples may carry a sample_utime off their
// conversion's end (0 but under a flood of input, see there).
void expect_valid(const WindowStats& w, int j, double min_valid_per_s, double max_utime_bad = 0) {
  const auto& s = w.sensors[j];
  ASSERT_GT(s.frames, 0) << "sensor " << j << ": no DATA frame in the window";
  EXPECT_GE(s.ok, 0.95 * s.frames) << "sensor " << j << ": " << s.ok << " of " << s.frames
                                   << " frames OK (NO_SAMPLE " << s.no_sample << ", SATURATED " << s.saturated
                                   << ", MISSING " << s.missing << ", other " << s.other << ")" << problems(w, j);
  EXPECT_GE(s.valid_per_s, min_valid_per_s) << "sensor " << j;
  EXPECT_EQ(s.unmatched, 0) << "sensor " << j << ": OK samples no conversion delivered" << problems(w, j);
  EXPECT_EQ(s.field_bad, 0) << "sensor " << j << ": fields off the forward model" << problems(w, j);
  EXPECT_LE(s.utime_bad, max_utime_bad * s.ok) << "sensor " << j << ": sample_utime off the conversion end (min "
                            << s.utime_err_min_us << " us, max " << s.utime_err_max_us << " us)" << problems(w, j);
  EXPECT_EQ(s.settings_bad, 0) << "sensor " << j << problems(w, j);
}

void expect_no_protocol_errors(const BoardRig& rig) {
  const auto errs = rig.protocol_errors();
  EXPECT_TRUE(errs.empty()) << errs.size() << " protocol errors in the sensor models, first: "
                            << (errs.empty() ? "" : errs[0]);
}

void expect_clean_stream(const BoardRig& rig) {
  EXPECT_EQ(rig.dec.stats.frames_bad_crc, 0u);
  EXPECT_EQ(rig.dec.stats.bytes_discarded, 0u);
  EXPECT_EQ(rig.seq_gaps(), 0) << "DATA seq continuous";
}

void record(const WindowStats& w) {
  ::testing::Test::RecordProperty("frames_per_s", std::to_string(w.frames_per_s));
  ::testing::Test::RecordProperty("bus_utilisation", std::to_string(w.bus_utilisation));
}

TEST(SimavrBoard, AllFourUpStreamAtLeast440FramesPerSecond) {
  BoardRig rig(static_options());
  const WindowStats w = rig.run_window(0.5, 2.5);
  print_window("four sensors", w);
  record(w);
  ASSERT_FALSE(rig.frames.empty());
  EXPECT_EQ(rig.frames[0].type, BALLCHAIN_WIRE_TYPE_INFO) << "INFO first";
  const auto infos = rig.infos();
  ASSERT_FALSE(infos.empty());
  const auto& info = infos.front().second;
  EXPECT_EQ(info.protocol_version, 2);
  EXPECT_EQ(info.i2c_khz, 400);
  ASSERT_EQ(info.num_sensors, 4);
  for (int j = 0; j < 4; ++j) {
    EXPECT_EQ(info.sensors[j].address, kAddr[j]);
    EXPECT_TRUE(info.sensors[j].status == BALLCHAIN_SENSOR_OK || info.sensors[j].status == BALLCHAIN_SENSOR_NO_SAMPLE)
        << "sensor " << j << " working at start: " << int(info.sensors[j].status);
    EXPECT_EQ(info.sensors[j].osr, 0);
    EXPECT_EQ(info.sensors[j].dig_filt, 2);
    EXPECT_NEAR(info.sensors[j].period_us, kPeriodDefault_us, 1.0) << "the datasheet sequence";
  }
  EXPECT_GE(w.frames_per_s, 440.0);
  for (int j = 0; j < 4; ++j) expect_valid(w, j, 400.0);
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
  EXPECT_TRUE(rig.errors().empty()) << "no ERROR frame with every sensor up";
}

TEST(SimavrBoard, OneSensorAbsentFromTheStart) {
  BoardRig rig(static_options({true, true, false, true}));
  const WindowStats w = rig.run_window(0.5, 2.5);
  print_window("0x0E absent", w);
  record(w);
  for (int j : {0, 1, 3}) expect_valid(w, j, 400.0);
  EXPECT_EQ(w.sensors[2].missing, w.sensors[2].frames) << "0x0E MISSING in every frame";
  bool nack = false;
  for (const auto& e : rig.errors()) nack |= e.second.address == 0x0E && e.second.code == BALLCHAIN_ERROR_NACK;
  EXPECT_TRUE(nack) << "an ERROR frame NACK for 0x0E";
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

// A sensor whose reset is not acknowledged (RS bit) or whose register 1
// does not take the burst setup is never used: DEVICE_ERROR / CONFIG_ERROR
// in every frame and an ERROR frame, while the others stream.
TEST(SimavrBoard, ASensorFailingItsStartUpChecksIsFlaggedNotUsed) {
  BoardRig rig(static_options());
  rig.board->sensor(1).set_fault_no_reset_flag(true);  // 0x0D
  rig.board->sensor(3).set_fault_write_ignored(1);     // 0x0F
  const WindowStats w = rig.run_window(0.5, 2.5);
  print_window("0x0D without RS, 0x0F register 1 stuck", w);
  for (int j : {0, 2}) expect_valid(w, j, 400.0);
  EXPECT_EQ(w.sensors[1].ok, 0);
  EXPECT_EQ(w.sensors[3].ok, 0);
  bool status = false, verify = false;
  for (const auto& e : rig.errors()) {
    status |= e.second.address == 0x0D && e.second.code == BALLCHAIN_ERROR_STATUS;
    verify |= e.second.address == 0x0F && e.second.code == BALLCHAIN_ERROR_CONFIG_VERIFY;
  }
  EXPECT_TRUE(status) << "an ERROR frame STATUS for 0x0D";
  EXPECT_TRUE(verify) << "an ERROR frame CONFIG_VERIFY for 0x0F";
  for (const auto& x : rig.data(0.5)) {
    EXPECT_EQ(x.d.sensors[1].status, BALLCHAIN_SENSOR_DEVICE_ERROR);
    EXPECT_EQ(x.d.sensors[3].status, BALLCHAIN_SENSOR_CONFIG_ERROR);
  }
}

TEST(SimavrBoard, OneSensorRemovedMidRun) {
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.5));
  rig.board->sensor(1).set_present(false, rig.board->now_s());  // 0x0D
  const WindowStats w = rig.run_window(0.6, 2.6);
  print_window("0x0D removed at 0.5 s", w);
  record(w);
  for (int j : {0, 2, 3}) expect_valid(w, j, 400.0);
  EXPECT_EQ(w.sensors[1].ok, 0) << "0x0D never OK once removed";
  bool reported = false;
  for (const auto& e : rig.errors(0.5))
    reported |= e.second.address == 0x0D && (e.second.code == BALLCHAIN_ERROR_NACK || e.second.code == BALLCHAIN_ERROR_BUS);
  EXPECT_TRUE(reported) << "an ERROR frame for 0x0D";
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

TEST(SimavrBoard, TwoSensorsRemovedMidRun) {
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.5));
  rig.board->sensor(0).set_present(false, rig.board->now_s());
  rig.board->sensor(3).set_present(false, rig.board->now_s());
  const WindowStats w = rig.run_window(0.6, 2.6);
  print_window("0x0C, 0x0F removed at 0.5 s", w);
  record(w);
  for (int j : {1, 2}) expect_valid(w, j, 400.0);
  EXPECT_EQ(w.sensors[0].ok, 0);
  EXPECT_EQ(w.sensors[3].ok, 0);
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

TEST(SimavrBoard, OnlyOneSensorPresent) {
  BoardRig rig(static_options({false, false, true, false}));
  const WindowStats w = rig.run_window(0.5, 2.5);
  print_window("only 0x0E", w);
  record(w);
  expect_valid(w, 2, 400.0);
  for (int j : {0, 1, 3}) EXPECT_EQ(w.sensors[j].missing, w.sensors[j].frames) << j;
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

TEST(SimavrBoard, NoSensorPresentPacesDataFramesAtMost50PerSecond) {
  BoardRig rig(static_options({false, false, false, false}));
  const WindowStats w = rig.run_window(0.5, 2.5);
  print_window("no sensor", w);
  record(w);
  EXPECT_LE(w.frames_per_s, 50.0);
  EXPECT_GE(w.frames, 2) << "DATA frames keep coming, flagged";
  for (int j = 0; j < 4; ++j) EXPECT_EQ(w.sensors[j].missing, w.sensors[j].frames) << j;
  expect_clean_stream(rig);
}

// The first OK frame of a sensor that comes back carries a fresh
// conversion (read after it came back, the forward model's field), not
// zeros or a stale sample.
TEST(SimavrBoard, RemovedSensorReturnsWithAFreshSample) {
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.5));
  const double t_remove = rig.board->now_s();
  rig.board->sensor(2).set_present(false, t_remove);  // 0x0E
  ASSERT_TRUE(rig.run_until(1.0));
  const double t_back = rig.board->now_s();
  rig.board->sensor(2).set_present(true, t_back);
  // Up to the first OK frame of 0x0E (the firmware's retry period), at most 2.5 s.
  const BoardRig::Data* first_ok = nullptr;
  std::vector<BoardRig::Data> back;
  for (double t = t_back + 0.05; t < t_back + 2.5 && first_ok == nullptr; t += 0.05) {
    ASSERT_TRUE(rig.run_until(t));
    back = rig.data(t_back);
    for (const auto& x : back)
      if (x.d.sensors[2].status == BALLCHAIN_SENSOR_OK) {
        first_ok = &x;
        break;
      }
  }
  ASSERT_NE(first_ok, nullptr) << "0x0E OK again within 2.5 s of its return";
  const double t_first = first_ok->frame->t_s;
  std::printf("[ measured ] 0x0E back at %.3f s, first OK frame at %.3f s (seq %u)\n", t_back, t_first,
              first_ok->d.seq);
  const auto& s = first_ok->d.sensors[2];
  EXPECT_FALSE(s.raw_x == 0 && s.raw_y == 0 && s.raw_z == 0) << "not zeros";
  const Mlx90393Model::Delivery* d = rig.delivery_of(2, s, t_first);
  ASSERT_NE(d, nullptr) << "the first OK sample was read from the sensor";
  EXPECT_GT(d->t_read_s, t_back) << "read after the sensor came back";
  EXPECT_GT(d->t_end_s, t_back) << "converted after the sensor came back";
  const WindowStats one = rig.stats(t_first, t_first);
  EXPECT_EQ(one.sensors[2].ok, 1);
  EXPECT_EQ(one.sensors[2].field_bad, 0) << problems(one, 2);
  EXPECT_EQ(one.sensors[2].utime_bad, 0) << problems(one, 2);
  bool recovered = false;
  for (const auto& e : rig.errors(t_back)) recovered |= e.second.address == 0x0E && e.second.code == BALLCHAIN_ERROR_RECOVERED;
  EXPECT_TRUE(recovered) << "ERROR RECOVERED for 0x0E";

  // The others all along; 0x0E over 2 s after a 0.1 s settle.
  const WindowStats w = rig.run_window(t_first + 0.1, t_first + 2.1);
  print_window("0x0E back", w);
  const WindowStats others = rig.stats(t_remove, t_first + 2.1);
  for (int j : {0, 1, 3}) expect_valid(others, j, 400.0);
  expect_valid(w, 2, 400.0);
  const WindowStats gone = rig.stats(t_remove + 0.05, t_back);
  EXPECT_EQ(gone.sensors[2].ok, 0) << "never OK while absent";
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

TEST(SimavrBoard, AFieldBeyondTheRangeIsFlaggedSaturated) {
  RigOptions o = static_options();
  // 40 mT on x of 0x0C: beyond the +-4.9 mT of GAIN_SEL 7 / RES 0.
  o.extra = [](int j, double) { return std::array<double, 3>{j == 0 ? 40e-3 : 0.0, 0, 0}; };
  BoardRig rig(o);
  const WindowStats w = rig.run_window(0.3, 1.3);
  print_window("40 mT on 0x0C x", w);
  const auto& s0 = w.sensors[0];
  EXPECT_GE(s0.saturated, 0.95 * s0.frames) << s0.saturated << " of " << s0.frames << " frames SATURATED (OK "
                                            << s0.ok << ")";
  EXPECT_EQ(s0.ok, 0) << "a saturated word is never OK";
  for (const auto& x : rig.data(0.3, 1.3))
    if (x.d.sensors[0].status == BALLCHAIN_SENSOR_SATURATED) {
      EXPECT_EQ(x.d.sensors[0].raw_x, 0x7FFF);
    }
  for (int j : {1, 2, 3}) expect_valid(w, j, 400.0);
  expect_no_protocol_errors(rig);
}

TEST(SimavrBoard, SetSettingsIsAnsweredByInfoAndChangesTheRate) {
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.5));
  ballchain_wire_settings_t set{};
  set.address = 0;  // every sensor
  set.gain_sel = 7;
  set.hallconf = 0xC;
  set.osr = 1;
  set.dig_filt = 4;
  ASSERT_EQ(ballchain_wire_settings_allowed(&set), 1);
  const double t_cmd = rig.board->now_s();
  rig.send_settings(set);
  ASSERT_TRUE(rig.run_until(t_cmd + 0.1));
  const auto infos = rig.infos(t_cmd);
  ASSERT_FALSE(infos.empty()) << "INFO answers SET_SETTINGS";
  const double t_info = infos.front().first->t_s;
  EXPECT_LT(t_info - t_cmd, 0.05);
  const auto& info = infos.front().second;
  ASSERT_EQ(info.num_sensors, 4);
  for (int j = 0; j < 4; ++j) {
    EXPECT_EQ(info.sensors[j].osr, 1) << j;
    EXPECT_EQ(info.sensors[j].dig_filt, 4) << j;
    EXPECT_NEAR(info.sensors[j].period_us, kPeriodOsr1Df4_us, 1.0) << j;
  }
  EXPECT_NEAR(info.conversion_us, kPeriodOsr1Df4_us, 1.0);

  // DATA at the datasheet rate of OSR 1 / DIG_FILT 4: 1e6 / 7793 = 128.3/s.
  const double rate = 1e6 / kPeriodOsr1Df4_us;
  const WindowStats w = rig.run_window(t_info + 0.1, t_info + 1.1);
  print_window("OSR 1, DIG_FILT 4", w);
  record(w);
  EXPECT_GE(w.frames_per_s, 0.95 * rate);
  EXPECT_LE(w.frames_per_s, 1.05 * rate);
  for (int j = 0; j < 4; ++j) expect_valid(w, j, 0.93 * rate);
  for (const auto& x : rig.data(t_info + 0.1))
    for (int j = 0; j < 4; ++j)
      if (x.d.sensors[j].status == BALLCHAIN_SENSOR_OK) {
        EXPECT_EQ(x.d.sensors[j].osr, 1);
        EXPECT_EQ(x.d.sensors[j].dig_filt, 4);
      }

  // A forbidden pair: ERROR BAD_SETTINGS, the old settings stay.
  ballchain_wire_settings_t bad = set;
  bad.osr = 0;
  bad.dig_filt = 1;
  ASSERT_EQ(ballchain_wire_settings_allowed(&bad), 0);
  const double t_bad = rig.board->now_s();
  rig.send_settings(bad);
  ASSERT_TRUE(rig.run_until(t_bad + 0.1));
  bool refused = false;
  for (const auto& e : rig.errors(t_bad))
    refused |= e.second.code == BALLCHAIN_ERROR_BAD_SETTINGS && e.first->t_s - t_bad < 0.05;
  EXPECT_TRUE(refused) << "ERROR BAD_SETTINGS within 50 ms";
  rig.send(BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO, nullptr, 0);
  const WindowStats after = rig.run_window(t_bad + 0.1, t_bad + 0.6);
  EXPECT_GE(after.frames_per_s, 0.95 * rate);
  EXPECT_LE(after.frames_per_s, 1.05 * rate);
  for (int j = 0; j < 4; ++j) expect_valid(after, j, 0.93 * rate);
  const auto infos_after = rig.infos(t_bad);
  ASSERT_FALSE(infos_after.empty()) << "QUERY_INFO answered";
  for (const auto& i : infos_after)
    for (int j = 0; j < 4; ++j) {
      EXPECT_EQ(i.second.sensors[j].osr, 1);
      EXPECT_EQ(i.second.sensors[j].dig_filt, 4);
    }
  for (const auto& x : rig.data(t_bad))
    for (int j = 0; j < 4; ++j)
      if (x.d.sensors[j].status == BALLCHAIN_SENSOR_OK) {
        EXPECT_EQ(x.d.sensors[j].dig_filt, 4);
      }
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

// The bus itself: every START, byte and STOP takes the time of the SCL
// frequency the firmware programmed (400 kHz: 2.5 us per bit, 22.5 us per
// byte), and the sensors see each event when it ends on the bus.
TEST(SimavrBoard, I2cOperationsTakeTheirBusTimeAt400kHz) {
  RigOptions o = static_options();
  o.bus_log = true;
  BoardRig rig(o);
  for (int j = 0; j < 4; ++j) rig.board->sensor(j).set_event_log(true);
  const WindowStats w = rig.run_window(0.2, 0.4);
  EXPECT_NEAR(rig.board->scl_hz(), 400e3, 400e3 * 0.005) << "TWBR/TWPS give 400 kHz";
  const double bit = 1.0 / 400e3;
  int starts = 0, bytes = 0, stops = 0, off = 0;
  for (const auto& e : rig.board->bus_events()) {
    const double d = e.t_end_s - e.t_begin_s;
    const int bits = (e.kind == SimavrBoard::BusEvent::kStart || e.kind == SimavrBoard::BusEvent::kRepeatedStart ||
                      e.kind == SimavrBoard::BusEvent::kStop)
                         ? 1
                         : 9;
    (bits == 1 ? (e.kind == SimavrBoard::BusEvent::kStop ? stops : starts) : bytes) += 1;
    if (std::abs(d - bits * bit) > 0.01 * bits * bit) {
      if (off++ < 3) ADD_FAILURE() << "bus event kind " << int(e.kind) << " took " << d * 1e6 << " us, want "
                                   << bits * bit * 1e6 << " us";
    }
  }
  EXPECT_GT(starts, 1000);
  EXPECT_GT(bytes, 4000);
  EXPECT_EQ(off, 0);
  // Transactions: an RM reply read (address + 7 bytes) has 1 + 8 * 9 + 1 =
  // 74 bit times of bus time (185 us) plus the firmware's reaction between
  // operations; a 1-byte command write 20 (50 us).
  double rd_sum = 0, rd_max = 0, wr_sum = 0;
  int rd = 0, wr = 0;
  for (const auto& t : rig.board->bus_transactions()) {
    if (!t.stopped || !t.acked) continue;
    const double d = t.t_end_s - t.t_start_s;
    if (t.read && t.data_bytes == 7) {
      EXPECT_GE(d, 74 * bit * 0.99);
      rd_sum += d, rd_max = std::max(rd_max, d), ++rd;
    } else if (!t.read && t.data_bytes == 1) {
      EXPECT_GE(d, 20 * bit * 0.99);
      wr_sum += d, ++wr;
    }
  }
  ASSERT_GT(rd, 100);
  std::printf("[ measured ] RM reply read: mean %.1f us, max %.1f us (bus time 185.0 us); 1-byte write mean %.1f us "
              "(50.0 us); bus %.1f %% busy\n",
              rd_sum / rd * 1e6, rd_max * 1e6, wr ? wr_sum / wr * 1e6 : 0.0, 100 * w.bus_utilisation);
  // The sensors see the bus events at their end on the bus: each model event
  // time is the end of a bus operation, and a command byte comes at least
  // one byte time after its address.
  std::vector<double> ends;
  for (const auto& e : rig.board->bus_events()) ends.push_back(e.t_end_s);
  std::sort(ends.begin(), ends.end());
  int unmatched = 0, fast = 0, checked = 0;
  for (int j = 0; j < 4; ++j) {
    const auto& ev = rig.board->sensor(j).events();
    for (size_t k = 0; k < ev.size(); ++k) {
      if (ev[k].t_s < 0.2) continue;
      const auto it = std::lower_bound(ends.begin(), ends.end(), ev[k].t_s - 1e-9);
      if (it == ends.end() || std::abs(*it - ev[k].t_s) > 1e-9) ++unmatched;
      if (k > 0 && ev[k].kind == Mlx90393Model::Event::kWrite && ev[k - 1].kind == Mlx90393Model::Event::kStart) {
        ++checked;
        if (ev[k].t_s - ev[k - 1].t_s < 9 * bit * 0.99) ++fast;
      }
    }
  }
  EXPECT_GT(checked, 100);
  EXPECT_EQ(unmatched, 0);
  EXPECT_EQ(fast, 0);
  EXPECT_GT(w.bus_utilisation, 0.05);
  EXPECT_LT(w.bus_utilisation, 1.0);
}

// A moving shape (the sweep, sweep_gamma, at 0.5 s per period: psi 0 -> 150
// deg at 0.75 s -> 0 at 1 s while phi turns 240 deg/s): every OK sample
// equals the forward model at the end of its own conversion (no noise here,
// so within half a step), and QUERY_INFO is answered within 20 ms. The
// window stays clear of the straight chain at t = 0.5 and 1 s: there the
// field stands still, noise-free conversions repeat the same words and a
// sample cannot be told from its neighbours' conversions (at 1 s per period,
// phi turns too slowly at the top of psi for the same reason).
TEST(SimavrBoard, FollowsASweepSampledAtEachConversionsEnd) {
  RigOptions o;
  o.trajectory.kind = BoardTrajectory::Kind::kSweep;
  o.trajectory.sweep_period_s = 0.5;
  o.datasheet_noise = false;
  BoardRig rig(o);
  ASSERT_TRUE(rig.run_until(0.3));
  const double t_cmd = rig.board->now_s();
  rig.send(BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO, nullptr, 0);
  const WindowStats w = rig.run_window(0.55, 0.95);
  print_window("sweep", w);
  bool answered = false;
  for (const auto& i : rig.infos(t_cmd)) answered |= i.first->t_s < t_cmd + 0.02;
  EXPECT_TRUE(answered) << "INFO within 20 ms of QUERY_INFO";
  for (int j = 0; j < 4; ++j) expect_valid(w, j, 400.0);
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

// Regression: RESET_SENSORS re-initialises every sensor (RT drops what was
// converting); afterwards every sensor streams OK again, nothing is flagged
// as an error.
TEST(SimavrBoard, ResetSensorsKeepsEverySensorOk) {
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.2));
  for (int rep = 0; rep < 3; ++rep) {
    rig.send(BALLCHAIN_WIRE_TYPE_CMD_RESET_SENSORS, nullptr, 0);
    ASSERT_TRUE(rig.run_until(rig.board->now_s() + 0.1));
  }
  EXPECT_EQ(rig.infos().size(), 4u) << "INFO at start and after each of the three resets";
  const WindowStats w = rig.run_window(0.2, 0.8);
  for (int j = 0; j < 4; ++j) {
    EXPECT_EQ(w.sensors[j].other + w.sensors[j].missing + w.sensors[j].saturated, 0)
        << "sensor " << j << ": only OK or NO_SAMPLE around resets" << problems(w, j);
    EXPECT_GE(w.sensors[j].ok, 0.9 * w.sensors[j].frames) << j;
    EXPECT_EQ(w.sensors[j].unmatched + w.sensors[j].field_bad + w.sensors[j].utime_bad, 0) << problems(w, j);
  }
  EXPECT_TRUE(rig.errors().empty());
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

// A slave holding SDA low (a sensor reset in the middle of a byte): the
// transaction in progress never completes; after its 2 ms timeout the
// firmware turns the TWI off, clocks SCL by hand (at most 9 pulses) until
// SDA is released, makes a STOP, turns the TWI on again and reports ERROR
// BUS_CLEARED; every sensor is back to OK soon after. A slave that never
// lets go: at most 9 pulses per attempt, no STOP possible, and the frames
// keep coming with the sensors flagged.
TEST(SimavrBoard, ASlaveHoldingSdaLowIsFreedByTheBusClear) {
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.5));
  const double t_hold = rig.board->now_s();
  const size_t clears_before = rig.board->bus_clears().size();
  rig.board->hold_sda_low(5);
  ASSERT_TRUE(rig.run_until(t_hold + 0.05)) << "no crash";
  EXPECT_FALSE(rig.board->sda_held()) << "the slave let SDA go after its 5 clocks";
  const int pulses = rig.board->hold_scl_pulses();
  EXPECT_GE(pulses, 5) << "SCL pulses made to free SDA";
  EXPECT_LE(pulses, 9);
  EXPECT_GE(rig.board->hold_stops(), 1) << "a STOP (SDA rising while SCL high) after SDA was released";
  const auto& clears = rig.board->bus_clears();
  ASSERT_GT(clears.size(), clears_before) << "the TWI was turned off to clear the bus";
  const auto& c = clears[clears_before];
  EXPECT_TRUE(c.sda_held_at_off);
  EXPECT_TRUE(c.released);
  EXPECT_EQ(c.stops, 1);
  EXPECT_GE(c.t_on_s, c.t_off_s) << "the TWI on again";
  EXPECT_LT(c.t_off_s - t_hold, 0.005) << "the 2 ms timeout of the transaction in progress";
  double t_err = -1;
  for (const auto& e : rig.errors(t_hold))
    if (e.second.code == BALLCHAIN_ERROR_BUS_CLEARED && e.second.address == 0 && t_err < 0) t_err = e.first->t_s;
  EXPECT_GE(t_err, 0) << "an ERROR frame BUS_CLEARED (address 0)";
  std::printf("[ measured ] SDA held at %.4f s: TWI off at %.4f s, %d SCL pulses, %d STOP, TWI on at %.4f s, "
              "ERROR BUS_CLEARED at %.4f s; %zu TWI-off periods in 50 ms\n",
              t_hold, c.t_off_s, c.scl_pulses, c.stops, c.t_on_s, t_err, clears.size() - clears_before);
  const WindowStats w = rig.run_window(t_hold + 1.5, t_hold + 2.5);
  print_window("after the bus clear", w);
  for (int j = 0; j < 4; ++j) expect_valid(w, j, 400.0);
  EXPECT_EQ(rig.board->bus_clears().size(), clears_before + 1) << "one bus clear";
  expect_clean_stream(rig);
  // The stuck transaction may have been the read of a reply: the next
  // command to that sensor then comes with its reply unread (one model
  // complaint, "new command while the previous reply was not read").
  const auto perr = rig.protocol_errors();
  EXPECT_LE(perr.size(), 1u) << (perr.empty() ? "" : perr[0]);
}

TEST(SimavrBoard, ADeadSlaveHoldingSdaLowDoesNotHangTheBoard) {
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.5));
  const double t_hold = rig.board->now_s();
  const size_t clears_before = rig.board->bus_clears().size();
  rig.board->hold_sda_low(-1);  // never lets go
  ASSERT_TRUE(rig.run_until(t_hold + 2.5)) << "no crash";
  EXPECT_TRUE(rig.board->sda_held());
  const auto& clears = rig.board->bus_clears();
  ASSERT_GT(clears.size(), clears_before + 1) << "bus clears keep being tried";
  int over = 0, stops = 0;
  for (size_t k = clears_before; k < clears.size(); ++k) {
    over += clears[k].scl_pulses > 9;
    stops += clears[k].stops;
    EXPECT_GE(clears[k].scl_pulses, 9) << "SDA stays low: all 9 pulses (attempt " << k - clears_before << ")";
  }
  EXPECT_EQ(over, 0) << "at most 9 SCL pulses per attempt";
  EXPECT_EQ(stops, 0) << "no STOP can be made while SDA is held";
  const auto ds = rig.data(t_hold + 0.1);
  ASSERT_GE(ds.size(), 2u) << "DATA frames keep coming";
  double gap = 0;
  for (size_t k = 1; k < ds.size(); ++k) gap = std::max(gap, ds[k].frame->t_s - ds[k - 1].frame->t_s);
  EXPECT_LT(gap, 0.1) << "no hang: the longest gap between DATA frames";
  for (const auto& x : ds)
    for (int j = 0; j < 4; ++j) EXPECT_NE(x.d.sensors[j].status, BALLCHAIN_SENSOR_OK) << "seq " << x.d.seq << " sensor " << j;
  int cleared = 0;
  for (const auto& e : rig.errors(t_hold)) cleared += e.second.code == BALLCHAIN_ERROR_BUS_CLEARED;
  EXPECT_GE(cleared, 1);
  std::printf("[ measured ] dead slave: %zu bus clears in 2.5 s, %zu DATA frames after 0.1 s (longest gap %.1f ms), "
              "%d ERROR BUS_CLEARED\n",
              clears.size() - clears_before, ds.size(), gap * 1e3, cleared);
  EXPECT_EQ(rig.dec.stats.frames_bad_crc, 0u);
  EXPECT_EQ(rig.seq_gaps(), 0);
}


// ---- every legal setting, and input that never stops ----------------------

// The datasheet's measurement sequence for x, y, z at (OSR, DIG_FILT):
// T_STBY + T_ACTIVE + 3 T_CONVM + T_CONV_END, in double (the firmware's
// 16-bit arithmetic once wrapped at OSR 3 / DIG_FILT 7: 66560 -> 1024).
double datasheet_period_us(int osr, int dig_filt) {
  return 220 + 360 + 3 * (67 + 64.0 * std::pow(2, osr) * (2 + std::pow(2, dig_filt))) + 100;
}

struct OsrDigFilt {
  int osr, dig_filt;
};
std::vector<OsrDigFilt> allowed_pairs() {
  std::vector<OsrDigFilt> out;
  for (int osr = 0; osr <= 3; ++osr)
    for (int df = 0; df <= 7; ++df) {
      ballchain_wire_settings_t s{};
      s.gain_sel = 7;
      s.hallconf = 0xC;
      s.osr = static_cast<uint8_t>(osr);
      s.dig_filt = static_cast<uint8_t>(df);
      if (ballchain_wire_settings_allowed(&s) == 1) out.push_back({osr, df});
    }
  return out;
}

class EverySetting : public ::testing::TestWithParam<OsrDigFilt> {};

// Each of the 29 pairs the datasheet allows at HALLCONF 0xC, set by
// SET_SETTINGS: INFO states the datasheet period (16-bit field: 65535 for
// longer), and every sensor delivers one OK sample per period at those
// settings, as the DATA frames do. The slow settings run a few periods only
// (4 or more, at least 0.2 s).
TEST_P(EverySetting, EverySensorDeliversAtItsDatasheetPeriod) {
  const OsrDigFilt p = GetParam();
  const double period_s = datasheet_period_us(p.osr, p.dig_filt) * 1e-6;
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.3));
  ballchain_wire_settings_t set{};
  set.gain_sel = 7;
  set.hallconf = 0xC;
  set.osr = static_cast<uint8_t>(p.osr);
  set.dig_filt = static_cast<uint8_t>(p.dig_filt);
  const double t_cmd = rig.board->now_s();
  rig.send_settings(set);
  ASSERT_TRUE(rig.run_until(t_cmd + 0.05));
  const auto infos = rig.infos(t_cmd);
  ASSERT_FALSE(infos.empty()) << "INFO answers SET_SETTINGS";
  for (int j = 0; j < 4; ++j) {
    EXPECT_EQ(infos.front().second.sensors[j].osr, p.osr);
    EXPECT_EQ(infos.front().second.sensors[j].dig_filt, p.dig_filt);
    EXPECT_NEAR(infos.front().second.sensors[j].period_us, std::min(65535.0, period_s * 1e6), 1.0) << j;
  }
  // Settled after the new SB (aligned: up to a period) and a first sample;
  // the window holds k or k + 1 frames.
  const int k = std::max(4, static_cast<int>(std::ceil(0.2 / period_s)));
  const double t0 = t_cmd + 3 * period_s + 0.02, t1 = t0 + (k + 0.5) * period_s;
  const WindowStats w = rig.run_window(t0, t1);
  print_window(("OSR " + std::to_string(p.osr) + ", DIG_FILT " + std::to_string(p.dig_filt)).c_str(), w);
  EXPECT_GE(w.frames, k);
  EXPECT_LE(w.frames, k + 1);
  for (int j = 0; j < 4; ++j) {
    expect_valid(w, j, 0.95 * k / (t1 - t0));
    EXPECT_EQ(w.sensors[j].ok, w.frames) << "sensor " << j << ": every frame OK";
  }
  for (const auto& x : rig.data(t0, t1))
    for (int j = 0; j < 4; ++j) {
      EXPECT_EQ(x.d.sensors[j].osr, p.osr);
      EXPECT_EQ(x.d.sensors[j].dig_filt, p.dig_filt);
    }
  EXPECT_TRUE(rig.errors(t_cmd).empty()) << "no ERROR frame after the settings";
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

INSTANTIATE_TEST_SUITE_P(SimavrBoard, EverySetting, ::testing::ValuesIn(allowed_pairs()),
                         [](const ::testing::TestParamInfo<OsrDigFilt>& i) {
                           return "Osr" + std::to_string(i.param.osr) + "DigFilt" + std::to_string(i.param.dig_filt);
                         });

// Bytes arriving steadily on RX at `bytes_per_s` from 0.5 s to the end of the
// window [0.7, 2.7] s: `fill(i)` gives byte i.
WindowStats run_with_input(BoardRig& rig, double bytes_per_s, const std::function<uint8_t(size_t)>& fill) {
  EXPECT_TRUE(rig.run_until(0.5));
  const auto n = static_cast<size_t>(bytes_per_s * 2.3);
  std::vector<uint8_t> bytes(n);
  for (size_t i = 0; i < n; ++i) bytes[i] = fill(i);
  rig.board->set_uart_rx_gap(1.0 / bytes_per_s);
  rig.board->send_to_board(bytes.data(), bytes.size());
  const WindowStats w = rig.run_window(0.7, 2.7);
  EXPECT_GT(rig.board->uart_rx_pending(), 0u) << "the input lasted the whole window";
  return w;
}

// Under a flood of input the RX interrupts and the decoding lengthen some
// sensors' period estimate (kPeriodStep_us per "not ready" answer, never
// shortened), their reads drift behind the conversions and about one
// sample in 250 is stamped one period early: allowed here up to 1 %.
constexpr double kUtimeBadUnderInput = 0.01;

// 45 kB/s of random bytes (what a terminal echoing the board's ~40 kB/s
// sends back) leave the four sensors at their rate: the firmware decodes a
// bounded number of input bytes per loop pass (2). Before that bound: 12
// frames/s.
TEST(SimavrBoard, GarbageInputAt45kBPerSecondKeeps440FramesPerSecond) {
  BoardRig rig(static_options());
  uint32_t state = 12345;
  const WindowStats w = run_with_input(rig, 45000, [&](size_t) {
    state = state * 1664525u + 1013904223u;
    return static_cast<uint8_t>(state >> 24);
  });
  print_window("45 kB/s of garbage on RX", w);
  record(w);
  EXPECT_TRUE(rig.errors().empty()) << "no ERROR frame: the sensors never failed";
  EXPECT_GE(w.frames_per_s, 440.0);
  for (int j = 0; j < 4; ++j) expect_valid(w, j, 400.0, kUtimeBadUnderInput);
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

// A flood of valid QUERY_INFO commands at 45 kB/s (more than the decoder
// takes: the UART drops what does not fit, so most are lost): DATA keeps its
// rate, the INFO answers are at most one per 5 ms (an INFO is 63 bytes: one
// per query would need 350 kB/s of a 100 kB/s line), and a query after the
// flood is answered at once.
TEST(SimavrBoard, AQueryInfoFloodDoesNotCrowdOutDataAndTheBoardAnswersAfterIt) {
  BoardRig rig(static_options());
  uint8_t query[BALLCHAIN_WIRE_MAX_FRAME];
  const size_t len = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO, nullptr, 0, query, sizeof query);
  const WindowStats w = run_with_input(rig, 45000, [&](size_t i) { return query[i % len]; });
  print_window("45 kB/s of QUERY_INFO on RX", w);
  EXPECT_LE(rig.infos(w.t0_s, w.t1_s).size(), (w.t1_s - w.t0_s) / 0.005 + 2) << "at most one INFO per 5 ms";
  EXPECT_GE(w.frames_per_s, 440.0);
  for (int j = 0; j < 4; ++j) expect_valid(w, j, 400.0, kUtimeBadUnderInput);
  ASSERT_TRUE(rig.run_until(3.0));
  ASSERT_EQ(rig.board->uart_rx_pending(), 0u) << "the flood is over";
  rig.board->set_uart_rx_gap(20e-6);
  rig.send(BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO, nullptr, 0);
  ASSERT_TRUE(rig.run_until(3.02));
  EXPECT_EQ(rig.infos(3.0, 3.02).size(), 1u) << "the query after the flood is answered within 20 ms";
  expect_clean_stream(rig);
  expect_no_protocol_errors(rig);
}

// SET_SETTINGS with GAIN_SEL 8-15 in its nibble or RES's reserved bits 6-7
// set is refused (ERROR BAD_SETTINGS, old settings kept), not aliased to
// GAIN_SEL 0-7 (0x8C used to arrive as GAIN_SEL 0, five times coarser).
TEST(SimavrBoard, SettingsOutsideTheirFieldsAreRefusedNotAliased) {
  BoardRig rig(static_options());
  ASSERT_TRUE(rig.run_until(0.3));
  ballchain_wire_settings_t ok{};
  ok.gain_sel = 7;
  ok.hallconf = 0xC;
  ok.osr = 0;
  ok.dig_filt = 2;
  uint8_t payload[BALLCHAIN_WIRE_SETTINGS_SIZE];
  ballchain_wire_pack_settings(&ok, payload, sizeof payload);
  uint8_t gain_8[BALLCHAIN_WIRE_SETTINGS_SIZE], res_bits[BALLCHAIN_WIRE_SETTINGS_SIZE];
  std::copy(payload, payload + sizeof payload, gain_8);
  std::copy(payload, payload + sizeof payload, res_bits);
  gain_8[1] = 0x8C;    // GAIN_SEL 8, HALLCONF 0xC
  res_bits[2] = 0x40;  // a reserved RES bit
  for (const uint8_t* p : {gain_8, res_bits}) {
    const double t = rig.board->now_s();
    rig.send(BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS, p, BALLCHAIN_WIRE_SETTINGS_SIZE);
    ASSERT_TRUE(rig.run_until(t + 0.1));
    int refused = 0;
    for (const auto& e : rig.errors(t)) refused += e.second.code == BALLCHAIN_ERROR_BAD_SETTINGS ? 1 : 0;
    EXPECT_EQ(refused, 1) << "payload byte 1 0x" << std::hex << int(p[1]) << ", byte 2 0x" << int(p[2]);
  }
  const WindowStats w = rig.run_window(0.6, 1.0);
  for (const auto& x : rig.data(0.6, 1.0))
    for (int j = 0; j < 4; ++j) EXPECT_EQ(x.d.sensors[j].gain_sel, 7) << "the old GAIN_SEL stays";
  for (int j = 0; j < 4; ++j) expect_valid(w, j, 400.0);
  expect_no_protocol_errors(rig);
}

}  // namespace
