// SPDX-License-Identifier: BSD-3-Clause
// End to end over real ptys: ballchain_sim -> ballchain_server -> LCM -> this
// test, in processes, with udpm on loopback (run inside a private network
// namespace by netns_run.sh). Each test has its own port and prefix.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <sys/stat.h>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <lcm/lcm-cpp.hpp>
#include <random>
#include <string>
#include <thread>

#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/wire.h"
#include "collector.hpp"
#include "process.hpp"

namespace {

using ballchain::test::Collector;
using ballchain::test::Process;

const std::string kSetup = std::string(BALLCHAIN_CALIB_DIR) + "/paper_config_I.yaml";

class ServerE2E : public ::testing::Test {
 protected:
  void SetUp() override {
    if (std::getenv("BALLCHAIN_TEST_NO_MULTICAST") != nullptr) {
      GTEST_SKIP() << "no network namespace and no multicast route: see docs/host.md";
    }
    dir_ = ballchain::test::make_temp_dir();
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const int port = 7700 + static_cast<int>(std::hash<std::string>{}(info->name()) % 200) + getpid() % 50;
    url_ = "udpm://239.255.76.67:" + std::to_string(port) + "?ttl=0";
    prefix_ = "T" + std::to_string(std::hash<std::string>{}(info->name()) % 100000) + "_";
    device_ = dir_ + "/board";
    setup_path_ = kSetup;
  }
  void TearDown() override {
    if (!dir_.empty()) std::system(("rm -rf " + dir_).c_str());
  }

  std::unique_ptr<Process> start_sim(std::vector<std::string> extra) {
    std::vector<std::string> argv = {BALLCHAIN_SIM_EXE, "--setup", setup_path_, "--lcm-url", url_,
                                     "--channel-prefix", prefix_, "--link", device_};
    argv.insert(argv.end(), extra.begin(), extra.end());
    auto sim = std::make_unique<Process>(argv, dir_ + "/sim.err");
    const std::string line = sim->read_line(5000);
    EXPECT_EQ(line.rfind("pty: /dev/pts/", 0), 0u) << line;
    return sim;
  }
  std::unique_ptr<Process> start_server(std::vector<std::string> extra = {}) {
    std::vector<std::string> argv = {BALLCHAIN_SERVER_EXE, "--setup", setup_path_, "--device", device_,
                                     "--lcm-url", url_, "--channel-prefix", prefix_};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return std::make_unique<Process>(argv, dir_ + "/server.err");
  }
  std::unique_ptr<Process> start_server_with(std::vector<std::string> args) {
    std::vector<std::string> argv = {BALLCHAIN_SERVER_EXE, "--setup", setup_path_, "--lcm-url", url_,
                                     "--channel-prefix", prefix_};
    argv.insert(argv.end(), args.begin(), args.end());
    return std::make_unique<Process>(argv, dir_ + "/server.err");
  }
  std::string server_stderr() const { return ballchain::test::read_file(dir_ + "/server.err"); }
  std::string sim_stderr() const { return ballchain::test::read_file(dir_ + "/sim.err"); }
  /// Config I with `edit` applied, written to a file the sim and the server read.
  template <typename Edit>
  void use_setup(Edit edit) {
    ballchain::Setup setup = ballchain::load_setup(kSetup);
    edit(setup);
    setup_path_ = dir_ + "/setup.yaml";
    ballchain::save_setup(setup, setup_path_);
  }
  /// Runs sim and server for `seconds` (LCM handled meanwhile) with the sim's extra arguments.
  void run(::lcm::LCM& lcm, std::vector<std::string> sim_args, double seconds) {
    auto sim = start_sim(std::move(sim_args));
    auto server = start_server({"--status-period-s", "0.25"});
    ballchain::test::spin(lcm, seconds);
    server->signal(SIGINT);
    EXPECT_EQ(server->wait(5000), 0) << server_stderr();
    ballchain::test::spin(lcm, 0.1);
    sim->signal(SIGTERM);
    EXPECT_EQ(sim->wait(5000), 0);
  }

  std::string dir_, url_, prefix_, device_, setup_path_;
};

struct TipErrors {
  int matched = 0;
  double rms_m = 0, max_m = 0, mean_nees = 0, mean_sigma_m = 0;
};

// The tip's error against the truth of the same frame, and its NEES under
// the reported tip covariance (rank 2, two shape parameters: pseudo-inverse).
void tip_error_and_nees(const ballchain::shape_t& m, const ballchain::shape_t& truth, Eigen::Vector3d* d,
                        double* nees) {
  *d = Eigen::Vector3d(m.tip_m[0] - truth.tip_m[0], m.tip_m[1] - truth.tip_m[1], m.tip_m[2] - truth.tip_m[2]);
  Eigen::Matrix3d cov;
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) cov(r, k) = m.tip_cov_m2[r][k];
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  *nees = 0;
  for (int i = 0; i < 3; ++i) {
    const double lambda = eig.eigenvalues()[i];
    const double proj = eig.eigenvectors().col(i).dot(*d);
    if (lambda > 1e-6 * eig.eigenvalues().maxCoeff()) *nees += proj * proj / lambda;
  }
}

TipErrors tip_errors(const Collector& c, const std::vector<Collector::Received>& shapes) {
  TipErrors e;
  for (const auto& s : shapes) {
    auto it = c.truth.find(s.msg.seq);
    if (it == c.truth.end()) continue;
    Eigen::Vector3d d;
    double nees = 0;
    tip_error_and_nees(s.msg, it->second, &d, &nees);
    const double trace = s.msg.tip_cov_m2[0][0] + s.msg.tip_cov_m2[1][1] + s.msg.tip_cov_m2[2][2];
    ++e.matched;
    e.rms_m += d.squaredNorm();
    e.max_m = std::max(e.max_m, d.norm());
    e.mean_nees += nees;
    e.mean_sigma_m += std::sqrt(trace);
  }
  if (e.matched > 0) {
    e.rms_m = std::sqrt(e.rms_m / e.matched);
    e.mean_nees /= e.matched;
    e.mean_sigma_m /= e.matched;
  }
  return e;
}
TipErrors tip_errors(const Collector& c) { return tip_errors(c, c.shapes); }

TEST_F(ServerE2E, EstimatesAtLeast95PercentOfFramesAt500HzWithTipErrorsAsTheNoisePredicts) {
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  auto sim = start_sim({"--rate-hz", "500", "--trajectory", "sweep", "--sweep-period-s", "4", "--noise-uT", "1"});
  auto server = start_server();
  ballchain::test::spin(lcm, 4.2);
  server->signal(SIGINT);
  EXPECT_EQ(server->wait(5000), 0) << server_stderr();
  ballchain::test::spin(lcm, 0.1);
  sim->signal(SIGTERM);
  EXPECT_EQ(sim->wait(5000), 0);

  ASSERT_GT(c.shapes.size(), 100u) << server_stderr();
  // Frames the board sent while the server ran: from the first to the last
  // estimated sequence number.
  std::int32_t first = c.shapes.front().msg.seq, last = first;
  for (const auto& s : c.shapes) last = std::max(last, s.msg.seq);
  const double sent = last - first + 1;
  EXPECT_GE(c.shapes.size() / sent, 0.95) << c.shapes.size() << " of " << sent;
  EXPECT_GE(sent, 0.9 * 500 * 3.5);  // the rate was really ~500 Hz

  int converged = 0;
  for (const auto& s : c.shapes) converged += ballchain::lcm::usable(s.msg);
  EXPECT_GE(converged, static_cast<int>(0.99 * c.shapes.size()));

  const TipErrors e = tip_errors(c);
  ASSERT_GT(e.matched, static_cast<int>(0.9 * c.shapes.size()));
  // 1 uT of noise (plus 0.15-0.24 uT quantisation) on 12 channels: the
  // predicted tip sigma is ~0.5 mm along the sweep; the errors must match
  // the covariance (NEES of a 2-dof Gaussian averages 2) and their RMS stay
  // below a millimetre.
  EXPECT_LT(e.rms_m, 1e-3) << "rms " << e.rms_m;
  EXPECT_LT(e.mean_nees, 6.0) << "mean NEES " << e.mean_nees << ", rms " << e.rms_m << ", sigma " << e.mean_sigma_m;
  EXPECT_GT(e.mean_nees, 0.3);
  std::printf("e2e 500 Hz: %zu estimates of %.0f frames, tip rms %.3f mm max %.3f mm, predicted sigma %.3f mm, "
              "mean NEES %.2f\n", c.shapes.size(), sent, 1e3 * e.rms_m, 1e3 * e.max_m, 1e3 * e.mean_sigma_m,
              e.mean_nees);

  // Status: once a second, counts right.
  ASSERT_GE(c.status.size(), 3u);
  const ballchain::status_t& st = c.status.back();
  EXPECT_TRUE(st.device_connected);
  EXPECT_EQ(st.device, device_);
  EXPECT_EQ(st.frames_rejected, 0);
  EXPECT_EQ(st.frames_bad_crc, 0);
  EXPECT_EQ(st.frames_malformed, 0);
  EXPECT_EQ(st.frames_dropped, 0);
  EXPECT_EQ(st.bytes_discarded, 0);
  EXPECT_NEAR(static_cast<double>(st.frames_ok), static_cast<double>(c.raw_seq.size()), 2.0);
  EXPECT_NEAR(static_cast<double>(st.frames_ok), sent, 3.0);
  const ballchain::status_t& mid = c.status[c.status.size() - 2];
  EXPECT_NEAR(mid.frame_rate_hz, 500.0, 25.0);
  EXPECT_NEAR(mid.estimate_rate_hz, 500.0, 50.0);
  EXPECT_GT(mid.latency_p50_us, 0.0);
  EXPECT_LT(mid.latency_p50_us, 2000.0);
  EXPECT_EQ(st.samples_saturated, 0);
  // Time: shape_t.utime is when the field was measured. The sim stamps its
  // truth when it closes the frame; its four conversions end 100, 75, 50
  // and 25 us before that (mean 62.5 us); the mapping through the running
  // minimum of (arrival - close) adds the smallest pty delay.
  std::vector<double> lead_us, age_gap_us;
  for (const auto& s : c.shapes) {
    auto it = c.truth_utime.find(s.msg.seq);
    if (it == c.truth_utime.end()) continue;
    lead_us.push_back(static_cast<double>(s.msg.utime - it->second));
    // latency_us runs from utime to the publish call: no later than the
    // subscriber's receipt.
    age_gap_us.push_back(static_cast<double>(s.receive_utime - s.msg.utime - s.msg.latency_us));
  }
  ASSERT_GT(lead_us.size(), 100u);
  std::sort(lead_us.begin(), lead_us.end());
  std::sort(age_gap_us.begin(), age_gap_us.end());
  const double lead_p50 = lead_us[lead_us.size() / 2];
  EXPECT_GT(lead_p50, -62.5 - 100) << "shape utime minus truth utime, median us";
  EXPECT_LT(lead_p50, -62.5 + 500) << "shape utime minus truth utime, median us";
  EXPECT_GE(age_gap_us[age_gap_us.size() / 20], -100.0) << "latency_us exceeds receive - utime";
  EXPECT_LT(age_gap_us[age_gap_us.size() / 2], 2000.0);
  const std::string err = server_stderr();
  EXPECT_NE(err.find("ballchain_server: stopped: frames_ok"), std::string::npos) << err;
  // The setup names no settings: the server sends none.
  EXPECT_EQ(sim_stderr().find("SET_SETTINGS"), std::string::npos) << sim_stderr();
  EXPECT_EQ(err.find("settings"), std::string::npos) << err;
}

// SHAPE carries the tracking filter's estimate (source 1, its status and
// gamma rate, on the samples' times); --per-frame-channel adds the per-frame
// estimate on SHAPE_FRAME; at the datasheet's 3 uT noise the filter's tip
// error is well below the per-frame one, and its covariance honest.
TEST_F(ServerE2E, ShapeIsTheFilterAndShapeFrameThePerFrameEstimate) {
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  auto sim = start_sim({"--rate-hz", "500", "--trajectory", "sweep", "--sweep-period-s", "8", "--noise-uT", "3"});
  auto server = start_server({"--per-frame-channel"});
  ballchain::test::spin(lcm, 3.5);
  server->signal(SIGINT);
  EXPECT_EQ(server->wait(5000), 0) << server_stderr();
  ballchain::test::spin(lcm, 0.1);
  sim->signal(SIGTERM);
  EXPECT_EQ(sim->wait(5000), 0);
  ASSERT_GT(c.shapes.size(), 1000u);
  ASSERT_GT(c.frame_shapes.size(), 1000u);
  std::size_t updated = 0, moving = 0;
  for (const auto& s : c.shapes) {
    EXPECT_EQ(s.msg.source, ballchain::lcm::kSourceFilter);
    if (s.msg.filter_status == 0) ++updated;
    if (std::hypot(s.msg.gamma_rate[0], s.msg.gamma_rate[1]) > 0.1) ++moving;  // the sweep: ~0.8 rad/s
  }
  for (const auto& s : c.frame_shapes) {
    EXPECT_EQ(s.msg.source, ballchain::lcm::kSourcePerFrame);
    EXPECT_EQ(s.msg.filter_status, -1);
  }
  EXPECT_GT(updated, 95 * c.shapes.size() / 100);
  EXPECT_GT(moving, 80 * c.shapes.size() / 100);
  const TipErrors filter = tip_errors(c), frame = tip_errors(c, c.frame_shapes);
  std::printf("[ measured ] tip error rms: filter %.3f mm (NEES %.2f), per-frame %.3f mm (NEES %.2f)\n",
              1e3 * filter.rms_m, filter.mean_nees, 1e3 * frame.rms_m, frame.mean_nees);
  ASSERT_GT(filter.matched, 1000);
  EXPECT_LT(filter.rms_m, 0.6 * frame.rms_m);
  EXPECT_LT(filter.mean_nees, 2.0 * 2);  // 2 degrees of freedom: within 2x
  EXPECT_GT(filter.mean_nees, 0.5 * 2 / 2);
}

TEST_F(ServerE2E, EstimatorFrameKeepsThePerFrameEstimateOnShape) {
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  auto sim = start_sim({"--rate-hz", "500", "--trajectory", "static", "--noise-uT", "1"});
  auto server = start_server({"--estimator", "frame"});
  ballchain::test::spin(lcm, 1.0);
  server->signal(SIGINT);
  EXPECT_EQ(server->wait(5000), 0) << server_stderr();
  sim->signal(SIGTERM);
  EXPECT_EQ(sim->wait(5000), 0);
  ASSERT_GT(c.shapes.size(), 100u);
  for (const auto& s : c.shapes) EXPECT_EQ(s.msg.source, ballchain::lcm::kSourcePerFrame);
  EXPECT_TRUE(c.frame_shapes.empty());
}

TEST_F(ServerE2E, SetupSettingsAreSentOnceForAllSensorsAndConfirmed) {
  use_setup([](ballchain::Setup& s) {
    for (auto& sensor : s.sensors) sensor.settings = ballchain::SensorSettings{5, 0xC, {1, 1, 2}, 1, 1};
  });
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  run(lcm, {"--rate-hz", "500", "--trajectory", "sweep", "--noise-uT", "1"}, 2.5);
  const std::string sim = sim_stderr(), err = server_stderr();
  // One command, address 0, the setup's settings, accepted.
  EXPECT_NE(sim.find("SET_SETTINGS address 0x00: GAIN_SEL 5, HALLCONF 0xC, RES 1/1/2, OSR 1, DIG_FILT 1 applied"),
            std::string::npos) << sim;
  EXPECT_NE(sim.find("1 SET_SETTINGS commands (0 refused)"), std::string::npos) << sim;
  EXPECT_NE(err.find("board confirms the setup's sensor settings (4 sensors, 1 command)"), std::string::npos) << err;
  EXPECT_EQ(err.find("differ"), std::string::npos) << err;
  // Counts at the new settings convert right: the estimates still track.
  ASSERT_GT(c.shapes.size(), 500u);
  const TipErrors e = tip_errors(c);
  EXPECT_LT(e.rms_m, 1.5e-3) << "rms " << e.rms_m;
}

TEST_F(ServerE2E, PerSensorSettingsAreOneCommandEachAndResentAfterABoardReset) {
  use_setup([](ballchain::Setup& s) {
    for (int j = 0; j < s.num_sensors(); ++j) {
      s.sensors[j].settings = ballchain::SensorSettings{7, 0xC, {0, 0, 0}, 0, 2 + j};
    }
  });
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  run(lcm, {"--rate-hz", "500", "--trajectory", "static", "--reset-after-s", "1.0"}, 2.5);
  const std::string sim = sim_stderr(), err = server_stderr();
  // Four commands at the start, four again after the board restarted.
  EXPECT_NE(sim.find("8 SET_SETTINGS commands (0 refused)"), std::string::npos) << sim;
  EXPECT_NE(sim.find("SET_SETTINGS address 0x0F: GAIN_SEL 7, HALLCONF 0xC, RES 0/0/0, OSR 0, DIG_FILT 5 applied"),
            std::string::npos) << sim;
  EXPECT_NE(err.find("the board restarted"), std::string::npos) << err;
  EXPECT_NE(err.find("board confirms the setup's sensor settings (4 sensors, 4 commands)"), std::string::npos) << err;
  // The clock mapping restarts with the board's clock: estimates after the
  // reset carry times that go on from those before it.
  ASSERT_GT(c.shapes.size(), 600u);
  std::int64_t max_step = 0, min_step = 1 << 30;
  for (std::size_t i = 1; i < c.shapes.size(); ++i) {
    const std::int64_t step = c.shapes[i].msg.utime - c.shapes[i - 1].msg.utime;
    max_step = std::max(max_step, step);
    min_step = std::min(min_step, step);
  }
  EXPECT_LT(max_step, 100000) << "a jump in shape utime";
  EXPECT_GT(min_step, -100000) << "shape utime went back";
}

TEST_F(ServerE2E, SettingsTheBoardIgnoresAreOneLinePerSensorAndRetried) {
  use_setup([](ballchain::Setup& s) {
    for (auto& sensor : s.sensors) sensor.settings = ballchain::SensorSettings{7, 0xC, {0, 0, 0}, 2, 3};
  });
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  run(lcm, {"--rate-hz", "200", "--trajectory", "static", "--ignore-settings"}, 3.0);
  const std::string sim = sim_stderr(), err = server_stderr();
  EXPECT_NE(err.find("sensor 0x0C (s0): settings in force differ from the setup: OSR 0 (setup 2), DIG_FILT 2 "
                     "(setup 3); retrying (attempt 2 of 4)"),
            std::string::npos) << err;
  EXPECT_NE(err.find("sensor 0x0F (s3): settings in force differ"), std::string::npos) << err;
  EXPECT_NE(err.find("gave up after 4 attempts"), std::string::npos) << err;
  EXPECT_NE(sim.find("4 SET_SETTINGS commands (0 refused)"), std::string::npos) << sim;
  // Retries are rate-limited: the first line of each sensor, then the final one.
  std::size_t lines = 0;
  for (std::size_t at = err.find("0x0C (s0): settings in force"); at != std::string::npos;
       at = err.find("0x0C (s0): settings in force", at + 1)) {
    ++lines;
  }
  EXPECT_EQ(lines, 2u) << err;
  EXPECT_GT(c.shapes.size(), 200u);  // estimates go on meanwhile
}

// A board that restarts on every SET_SETTINGS (a brown-out when the sensors
// reconfigure, say) gets kMaxAttempts commands on a connection, then one
// line, and the server estimates on with the board's own settings. Before:
// the attempt count restarted with every board reset, 324 resets in 8 s.
TEST_F(ServerE2E, ABoardThatRestartsOnEverySettingsCommandIsGivenUpOn) {
  use_setup([](ballchain::Setup& s) {
    for (auto& sensor : s.sensors) sensor.settings = ballchain::SensorSettings{7, 0xC, {0, 0, 0}, 1, 4};
  });
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  run(lcm, {"--rate-hz", "200", "--trajectory", "static", "--reset-on-settings"}, 3.0);
  const std::string sim = sim_stderr(), err = server_stderr();
  EXPECT_NE(sim.find("4 SET_SETTINGS commands"), std::string::npos) << sim;
  // Normally "the board restarted after each of 4 settings commands"; on a
  // loaded machine one command may go unanswered for the 500 ms and be
  // retried without a restart ("restarted 3 times while ...").
  EXPECT_NE(err.find("no more are sent on this connection; estimating with the settings the board delivers"),
            std::string::npos)
      << err;
  ASSERT_FALSE(c.status.empty());
  EXPECT_GE(c.status.back().board_resets, 3);
  EXPECT_LE(c.status.back().board_resets, 4) << "no restart after the server gave up";
  EXPECT_GT(c.shapes.size(), 300u) << "estimates go on";
}

// Sample times outside their frame are refused and counted (STATUS
// samples_bad_time); the estimate uses the other sensors, and its time and
// latency stay those of the good samples. Before: sample_utime 0 moved
// shape_t.utime seconds into the past, board_utime + 30 min gave latency_us
// -449999711.
TEST_F(ServerE2E, SampleTimesOutsideTheirFrameAreRefusedAndCounted) {
  for (const char* fault : {"zero", "future"}) {
    SCOPED_TRACE(fault);
    ::lcm::LCM lcm(url_);
    ASSERT_TRUE(lcm.good());
    Collector c(lcm, prefix_);
    run(lcm, {"--rate-hz", "200", "--trajectory", "static", "--sample-utime-fault", fault}, 1.5);
    ASSERT_GT(c.shapes.size(), 150u);
    ASSERT_FALSE(c.status.empty());
    // (the last STATUS may go out before the last few frames are counted)
    EXPECT_GE(c.status.back().samples_bad_time, static_cast<std::int64_t>(c.shapes.size()) - 10);
    for (const auto& s : c.shapes) {
      ASSERT_GE(s.msg.latency_us, 0) << "seq " << s.msg.seq;
      ASSERT_LT(s.msg.latency_us, 100000) << "seq " << s.msg.seq;
      const auto truth = c.truth_utime.find(s.msg.seq);
      if (truth != c.truth_utime.end()) {
        ASSERT_LT(std::abs(s.msg.utime - truth->second), 50000) << "shape utime against the sim's frame time";
      }
    }
    EXPECT_NE(server_stderr().find("sensor 0x0C: sample time outside its frame"), std::string::npos)
        << server_stderr();
  }
}

// An INFO that states the setup's settings while the samples carry others
// is not believed: the first converted samples after the confirmation are
// compared, and what differs is said. Before: "confirmed", and nothing.
TEST_F(ServerE2E, AnInfoTheSamplesContradictIsNotBelieved) {
  use_setup([](ballchain::Setup& s) {
    for (auto& sensor : s.sensors) sensor.settings = ballchain::SensorSettings{7, 0xC, {0, 0, 0}, 2, 3};
  });
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  run(lcm, {"--rate-hz", "200", "--trajectory", "static", "--info-claims-settings"}, 1.5);
  const std::string err = server_stderr();
  EXPECT_NE(err.find("board confirms the setup's sensor settings"), std::string::npos) << err;
  for (const char* who : {"sensor 0x0C (s0)", "sensor 0x0F (s3)"}) {
    EXPECT_NE(err.find(std::string(who) + ": its samples carry other settings than the board's INFO confirmed: OSR 0 "
                                          "(setup 2), DIG_FILT 2 (setup 3)"),
              std::string::npos)
        << err;
  }
  EXPECT_GT(c.shapes.size(), 150u);
}

// A board clock that stops while frames go on is a time fault: counted in
// STATUS (time_faults), one line, shapes stamped with their arrival (utime
// goes on), and the filter does not step on frozen times: its converged
// estimates stay within their sigma. Before: confident and wrong (tip errors
// up to 13 mm against 0.22 mm reported, half the converged frames beyond 3
// sigma).
TEST_F(ServerE2E, AFrozenBoardClockIsATimeFaultAndTheEstimatesStayHonest) {
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  run(lcm, {"--rate-hz", "340", "--trajectory", "sweep", "--sweep-period-s", "4", "--noise-uT", "3",
            "--freeze-clock-after-s", "0.8"},
      3.0);
  ASSERT_FALSE(c.status.empty());
  EXPECT_GT(c.status.back().time_faults, 500) << "about 340/s after 0.8 s";
  EXPECT_NE(server_stderr().find("the board's clock does not advance"), std::string::npos) << server_stderr();
  ASSERT_GT(c.shapes.size(), 600u);
  int late = 0, converged = 0, beyond_3_sigma = 0;
  for (std::size_t i = 1; i < c.shapes.size(); ++i) {
    const auto& m = c.shapes[i].msg;
    ASSERT_GT(m.utime, c.shapes[i - 1].msg.utime - 20000) << "shape utime goes on";
    const auto truth = c.truth.find(m.seq);
    if (truth == c.truth.end() || c.truth_utime.at(m.seq) - c.truth_utime.begin()->second < 1200000) continue;
    ++late;
    if (m.status != 0) continue;
    ++converged;
    Eigen::Vector3d d;
    double nees = 0;
    tip_error_and_nees(m, truth->second, &d, &nees);
    if (nees > 3 * 3 * 2) ++beyond_3_sigma;  // NEES of 2 dof beyond 3 sigma's worth
  }
  ASSERT_GT(late, 300);
  EXPECT_LE(beyond_3_sigma, 0.05 * converged) << beyond_3_sigma << " of " << converged << " converged frames";
}

// The slowest legal setting (OSR 3, DIG_FILT 7: 200.6 ms per conversion)
// end to end: the firmware ELF in simavr with datasheet-timed sensors,
// ballchain_server sending the setup's settings; 0 datasheet violations and
// converged estimates of the static shape. Before: the firmware's 16-bit
// arithmetic waited 3.95 ms, every read answered ERROR, 0 estimates.
TEST_F(ServerE2E, TheSlowestSettingRunsEndToEndOnTheFirmwareInSimavr) {
  if (std::string(BALLCHAIN_SIMAVR_TOOL).empty()) GTEST_SKIP() << "the simavr board is not built";
  use_setup([](ballchain::Setup& s) {
    for (auto& sensor : s.sensors) sensor.settings = ballchain::SensorSettings{7, 0xC, {0, 0, 0}, 3, 7};
  });
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  Process tool({BALLCHAIN_SIMAVR_TOOL, "--setup", setup_path_, "--trajectory", "static", "--phi-deg", "30",
                "--psi-deg", "60", "--datasheet-noise"},
               dir_ + "/tool.err");
  const std::string line = tool.read_line(10000);
  ASSERT_EQ(line.rfind("pty: ", 0), 0u) << line;
  device_ = line.substr(5);
  auto server = start_server({"--status-period-s", "0.5"});
  ballchain::test::spin(lcm, 5.0);
  server->signal(SIGINT);
  EXPECT_EQ(server->wait(5000), 0) << server_stderr();
  tool.signal(SIGTERM);
  EXPECT_EQ(tool.wait(5000), 0);
  const std::string err = server_stderr(), tool_err = ballchain::test::read_file(dir_ + "/tool.err");
  EXPECT_NE(err.find("board confirms the setup's sensor settings"), std::string::npos) << err;
  EXPECT_NE(tool_err.find(" 0 datasheet violations by the firmware"), std::string::npos) << tool_err;
  const ballchain::Setup setup = ballchain::load_setup(setup_path_);
  const ballchain::CcFieldModel model(ballchain::rig_model(setup));
  const Eigen::Vector3d tip = model.tip_m(ballchain::gamma_from_phi_psi(30 * ballchain::kRadPerDeg,
                                                                        60 * ballchain::kRadPerDeg));
  int converged = 0;
  for (const auto& s : c.shapes) {
    if (s.msg.status != 0) continue;
    ++converged;
    const Eigen::Vector3d got(s.msg.tip_m[0], s.msg.tip_m[1], s.msg.tip_m[2]);
    EXPECT_LT((got - tip).norm(), 0.05 * model.chain_length_m()) << "seq " << s.msg.seq;
  }
  // 5 frames/s, the first after the settings took effect (~0.5 s).
  EXPECT_GE(converged, 15) << c.shapes.size() << " shapes\n" << err;
}

TEST_F(ServerE2E, SettingsTheBoardRefusesAreReportedAndRetried) {
  use_setup([](ballchain::Setup& s) { s.sensors[1].settings = ballchain::SensorSettings{6, 0xC, {0, 0, 0}, 0, 3}; });
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  run(lcm, {"--rate-hz", "200", "--trajectory", "static", "--refuse-settings"}, 3.0);
  const std::string sim = sim_stderr(), err = server_stderr();
  EXPECT_NE(err.find("board refused the settings for sensor 0x0D (s1) (ERROR BAD_SETTINGS): GAIN_SEL 6, HALLCONF "
                     "0xC, RES 0/0/0, OSR 0, DIG_FILT 3; it keeps its old settings; retrying (attempt 2 of 4)"),
            std::string::npos) << err;
  EXPECT_NE(err.find("gave up after 4 attempts"), std::string::npos) << err;
  EXPECT_NE(sim.find("4 SET_SETTINGS commands (4 refused)"), std::string::npos) << sim;
}

TEST_F(ServerE2E, SaturatedSamplesAreDroppedAndCountedUntilTheSettingsWidenTheRange) {
  // 10 mT of background on sensor 3's x: beyond GAIN_SEL 7 RES 0
  // (32767 x 0.150 uT = 4.9 mT), within RES 2 (4 x 4.9 mT).
  use_setup([](ballchain::Setup& s) { s.sensors[3].offset_T = Eigen::Vector3d(0.010, 0, 0); });
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  {
    Collector c(lcm, prefix_);
    run(lcm, {"--rate-hz", "500", "--trajectory", "sweep", "--noise-uT", "1"}, 2.2);
    ASSERT_GE(c.status.size(), 2u);
    const ballchain::status_t& st = c.status.back();
    // Every frame's sensor 3 is saturated, dropped, counted.
    EXPECT_GT(st.frames_ok, 500);
    EXPECT_EQ(st.samples_saturated, st.frames_ok);
    EXPECT_NE(server_stderr().find("sensor 0x0F: saturated"), std::string::npos) << server_stderr();
    EXPECT_NE(server_stderr().find("samples_saturated"), std::string::npos);
    // The three others still give estimates.
    EXPECT_GE(static_cast<double>(c.shapes.size()), 0.9 * st.frames_ok);
    const TipErrors e = tip_errors(c);
    EXPECT_LT(e.rms_m, 3e-3) << "rms " << e.rms_m;
  }
  use_setup([](ballchain::Setup& s) {
    s.sensors[3].offset_T = Eigen::Vector3d(0.010, 0, 0);
    s.sensors[3].settings = ballchain::SensorSettings{7, 0xC, {2, 2, 2}, 0, 2};
  });
  prefix_ += "B";
  Collector c(lcm, prefix_);
  run(lcm, {"--rate-hz", "500", "--trajectory", "sweep", "--noise-uT", "1"}, 2.2);
  ASSERT_GE(c.status.size(), 2u);
  const ballchain::status_t& st = c.status.back();
  // Only the frames before the settings took effect are saturated.
  EXPECT_LT(st.samples_saturated, 50) << server_stderr();
  EXPECT_NE(server_stderr().find("board confirms the setup's sensor settings (1 sensor, 1 command)"),
            std::string::npos) << server_stderr();
  const TipErrors e = tip_errors(c);
  EXPECT_LT(e.rms_m, 1.5e-3) << "rms " << e.rms_m;
}

TEST_F(ServerE2E, PtyClosedAndReopenedMidStreamIsReportedAndTheStreamResumes) {
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  auto sim = start_sim({"--rate-hz", "500", "--trajectory", "static", "--reopen-after-s", "1.2"});
  auto server = start_server({"--status-period-s", "0.1"});
  ballchain::test::spin(lcm, 3.0);
  server->signal(SIGTERM);
  EXPECT_EQ(server->wait(5000), 0);
  sim->signal(SIGTERM);
  sim->wait(5000);

  // Status went connected -> disconnected -> connected.
  int phase = 0;
  for (const auto& s : c.status) {
    if (phase == 0 && s.device_connected) phase = 1;
    if (phase == 1 && !s.device_connected) phase = 2;
    if (phase == 2 && s.device_connected) phase = 3;
  }
  EXPECT_EQ(phase, 3) << server_stderr();
  // Estimates before and after the reopen.
  ASSERT_FALSE(c.shapes.empty());
  const std::int64_t t0 = c.shapes.front().msg.utime;
  int before = 0, after = 0;
  for (const auto& s : c.shapes) (s.msg.utime - t0 < 1000000 ? before : after)++;
  EXPECT_GT(before, 200);
  EXPECT_GT(after, 300);
  const std::string err = server_stderr();
  EXPECT_NE(err.find("device disconnected"), std::string::npos) << err;
  EXPECT_NE(err.find("reconnected"), std::string::npos) << err;
  EXPECT_NE(err.find("reconnects 1"), std::string::npos) << err;
}

TEST_F(ServerE2E, GarbageAndBadCrcFramesAreCountedAndEstimatesContinue) {
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  auto sim = start_sim({"--rate-hz", "500", "--trajectory", "sweep", "--garbage-every", "10", "--bad-crc-every",
                        "25"});
  auto server = start_server();
  ballchain::test::spin(lcm, 3.2);
  server->signal(SIGINT);
  EXPECT_EQ(server->wait(5000), 0) << server_stderr();
  sim->signal(SIGTERM);
  sim->wait(5000);

  ASSERT_GE(c.status.size(), 2u);
  const ballchain::status_t& st = c.status.back();
  // Every 25th frame has a bad CRC: ~4% of the frames, each a sequence gap.
  const double frames = static_cast<double>(st.frames_ok + st.frames_dropped);
  EXPECT_GT(st.frames_bad_crc, 0.03 * frames) << st.frames_bad_crc << " of " << frames;
  EXPECT_GE(st.frames_dropped, st.frames_bad_crc - 2);
  EXPECT_GT(st.bytes_discarded, st.frames_bad_crc * 60);  // broken frames plus the garbage
  // The bad CRCs are rejected frames; the garbage (random bytes) may add
  // frames with an impossible header, but a good CRC by chance (1 in 65536)
  // that then does not parse is not expected.
  EXPECT_GE(st.frames_rejected, st.frames_bad_crc);
  EXPECT_EQ(st.frames_malformed, 0);
  EXPECT_GT(st.frames_ok, 0.9 * frames);
  // Estimates for the good frames, to the end.
  EXPECT_GE(static_cast<double>(c.shapes.size()), 0.9 * st.frames_ok);
  const TipErrors e = tip_errors(c);
  EXPECT_LT(e.rms_m, 1e-3);
  EXPECT_NE(server_stderr().find("frames rejected (bad CRC"), std::string::npos) << server_stderr();
}

TEST_F(ServerE2E, NonexistentDeviceIsOneClearLineAndExitCode1) {
  Process server({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--device", dir_ + "/ttyNONE", "--lcm-url", url_},
                 dir_ + "/server.err");
  EXPECT_EQ(server.wait(5000), 1);
  const std::string err = server_stderr();
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_NE(err.find(dir_ + "/ttyNONE: no such device"), std::string::npos) << err;
}

/// A four-sensor raw_field_t of the model at `gamma`, seq `i`, 2 ms apart.
ballchain::raw_field_t raw_at(const ballchain::CcFieldModel& model, const Eigen::Vector2d& gamma, int i) {
  const Eigen::VectorXd q = model.field_T(gamma);
  ballchain::raw_field_t raw;
  raw.utime = 1000000 + 2000 * i;
  raw.board_utime = 2000 * i;
  raw.seq = i;
  raw.num_sensors = 4;
  raw.field_T.assign(4, std::vector<double>(3));
  raw.sensor_status.assign(4, 0);
  raw.sample_utime.assign(4, raw.board_utime - 100);
  for (int k = 0; k < 12; ++k) raw.field_T[k / 3][k % 3] = q[k];
  return raw;
}

TEST_F(ServerE2E, BadUsageAndBadSetupExitWith2) {
  Process no_device({BALLCHAIN_SERVER_EXE, "--setup", kSetup}, dir_ + "/a.err");
  EXPECT_EQ(no_device.wait(5000), 2);
  Process bad_setup({BALLCHAIN_SERVER_EXE, "--setup", dir_ + "/none.yaml", "--device", "/dev/null"}, dir_ + "/b.err");
  EXPECT_EQ(bad_setup.wait(5000), 2);
  EXPECT_NE(ballchain::test::read_file(dir_ + "/b.err").find("none.yaml"), std::string::npos);
}

/// A log of 300 raw_field_t on `channel` as lcm-logger writes it, from the
/// model plus 1 uT noise; returns the true tips by seq. Every 10th frame
/// (seq % 10 == 5) has sensor 0 saturated.
std::vector<Eigen::Vector3d> write_raw_log(const std::string& log_path, const std::string& channel) {
  const ballchain::Setup setup = ballchain::load_setup(kSetup);
  const ballchain::CcFieldModel model(rig_model(setup));
  std::vector<Eigen::Vector3d> tips;
  ::lcm::LogFile log(log_path, "w");
  EXPECT_TRUE(log.good());
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 1e-6);
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector2d gamma = ballchain::gamma_from_phi_psi(0.01 * i, 0.5 + 0.003 * i);
    tips.push_back(model.tip_m(gamma));
    ballchain::raw_field_t raw = raw_at(model, gamma, i);
    // Conversions end 400, 300, 200, 100 us before the frame closes; the
    // host received it 0 us (frame 0) or up to 700 us later.
    raw.utime += (i * 37) % 700;
    raw.sample_utime = {raw.board_utime - 400, raw.board_utime - 300, raw.board_utime - 200, raw.board_utime - 100};
    for (int k = 0; k < 12; ++k) raw.field_T[k / 3][k % 3] += noise(rng);
    if (i % 10 == 5) {  // sensor 0 saturated: dropped from the estimate and from the mean time
      raw.sensor_status[0] = 6;
      for (int a = 0; a < 3; ++a) raw.field_T[0][a] = std::numeric_limits<double>::quiet_NaN();
    }
    std::vector<std::uint8_t> buf(raw.getEncodedSize());
    raw.encode(buf.data(), 0, static_cast<int>(buf.size()));
    ::lcm::LogEvent ev;
    ev.eventnum = i;
    ev.timestamp = raw.utime;
    ev.channel = channel;
    ev.datalen = static_cast<std::int32_t>(buf.size());
    ev.data = buf.data();
    EXPECT_EQ(log.writeEvent(&ev), 0);
  }
  return tips;
}

/// Handles LCM until `c` holds `shapes` estimates (or 10 s went by).
void receive(::lcm::LCM& lcm, const Collector& c, std::size_t shapes) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (c.shapes.size() < shapes && std::chrono::steady_clock::now() < end) lcm.handleTimeout(20);
  ballchain::test::spin(lcm, 0.1);  // and whatever else is on the way
}

/// The estimates of write_raw_log()'s frames: on the model, at the recorded
/// measurement times.
void expect_estimates_of_the_log(const Collector& c, const std::vector<Eigen::Vector3d>& tips) {
  double max_err = 0, sum2 = 0;
  for (const auto& s : c.shapes) {
    const Eigen::Vector3d tip(s.msg.tip_m[0], s.msg.tip_m[1], s.msg.tip_m[2]);
    max_err = std::max(max_err, (tip - tips[s.msg.seq]).norm());
    sum2 += (tip - tips[s.msg.seq]).squaredNorm();
    // Board time 0 is host time 1,000,000 (the fastest frame, frame 0):
    // utime is the mean end of conversion of the sensors used.
    const int mean_before_close_us = s.msg.seq % 10 == 5 ? 200 : 250;
    EXPECT_EQ(s.msg.utime, 1000000 + 2000 * s.msg.seq - mean_before_close_us) << s.msg.seq;
  }
  // 1 uT noise: sub-millimetre on average (the 500 Hz test checks the
  // errors against the covariance).
  EXPECT_LT(std::sqrt(sum2 / c.shapes.size()), 0.5e-3);
  EXPECT_LT(max_err, 2.5e-3);
}

// docs/host.md, "Record and re-estimate": the log holds BALLCHAIN_RAW, the
// replay publishes under another prefix (which must not rename the input).
TEST_F(ServerE2E, ReplaysAnLcmLogOfRawFieldsThroughTheEstimator) {
  const std::string log_path = dir_ + "/raw.lcmlog";
  const std::vector<Eigen::Vector3d> tips = write_raw_log(log_path, "BALLCHAIN_RAW");
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  Process server({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--replay", log_path, "--lcm-url", url_,
                  "--channel-prefix", prefix_}, dir_ + "/server.err");
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (c.shapes.size() < 300 && std::chrono::steady_clock::now() < end) lcm.handleTimeout(20);
  EXPECT_EQ(server.wait(5000), 0) << server_stderr();
  ASSERT_EQ(c.shapes.size(), 300u) << server_stderr();
  expect_estimates_of_the_log(c, tips);
  EXPECT_NE(server_stderr().find("replayed 300 frames from " + log_path + " (BALLCHAIN_RAW)"), std::string::npos)
      << server_stderr();
  ballchain::test::spin(lcm, 0.2);  // the final STATUS
  ASSERT_FALSE(c.status.empty());
  EXPECT_EQ(c.status.back().samples_saturated, 30);
  EXPECT_EQ(c.status.back().device, log_path);
}

TEST_F(ServerE2E, ReplayChannelChoosesTheLogsChannel) {
  const std::string log_path = dir_ + "/raw.lcmlog";
  write_raw_log(log_path, "RIG2_RAW");
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  Process server({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--replay", log_path, "--replay-channel", "RIG2_RAW",
                  "--lcm-url", url_, "--channel-prefix", prefix_}, dir_ + "/server.err");
  receive(lcm, c, 300);  // as they come, or the socket's buffer overflows
  EXPECT_EQ(server.wait(10000), 0) << server_stderr();
  EXPECT_EQ(c.shapes.size(), 300u) << server_stderr();
  EXPECT_NE(server_stderr().find("replayed 300 frames"), std::string::npos) << server_stderr();
}

// A replay that matched nothing used to say "replayed 0 frames" and exit 0.
TEST_F(ServerE2E, AReplayThatMatchesNothingIsExitCode1NamingTheLogsChannels) {
  const std::string log_path = dir_ + "/raw.lcmlog";
  write_raw_log(log_path, "RE_RAW");
  {
    ::lcm::LogFile log(log_path, "a");
    ASSERT_TRUE(log.good());
    std::uint8_t byte = 0;
    ::lcm::LogEvent ev;
    ev.eventnum = 300;
    ev.timestamp = 2000000;
    ev.channel = "BALLCHAIN_STATUS";
    ev.datalen = 1;
    ev.data = &byte;
    ASSERT_EQ(log.writeEvent(&ev), 0);
  }
  Process server({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--replay", log_path, "--replay-speed", "0",
                  "--lcm-url", url_, "--channel-prefix", prefix_}, dir_ + "/server.err");
  EXPECT_EQ(server.wait(10000), 1);
  const std::string err = server_stderr();
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_NE(err.find(log_path + ": no raw_field_t to replay on BALLCHAIN_RAW; the log has BALLCHAIN_STATUS, RE_RAW "
                     "(choose one with --replay-channel)"),
            std::string::npos) << err;
}

// docs/host.md, the recording itself: lcm-logger records a live server's
// BALLCHAIN_RAW; the replay under another prefix re-estimates every frame.
TEST_F(ServerE2E, ARecordingOfALiveServerByLcmLoggerReplaysUnderAnotherPrefix) {
  if (std::string(BALLCHAIN_LCM_LOGGER).empty()) GTEST_SKIP() << "lcm-logger is not installed";
  const std::string log_path = dir_ + "/run1.lcmlog";
  auto sim = start_sim({"--rate-hz", "200", "--trajectory", "sweep", "--noise-uT", "1"});
  Process server({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--device", device_, "--lcm-url", url_},
                 dir_ + "/live.err");
  Process logger({BALLCHAIN_LCM_LOGGER, "-c", "BALLCHAIN_RAW", "--lcm-url=" + url_, "-q", log_path},
                 dir_ + "/logger.err");
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  logger.signal(SIGINT);
  EXPECT_EQ(logger.wait(5000), 0) << ballchain::test::read_file(dir_ + "/logger.err");
  server.signal(SIGINT);
  EXPECT_EQ(server.wait(5000), 0) << ballchain::test::read_file(dir_ + "/live.err");
  sim->signal(SIGTERM);
  sim->wait(5000);
  int recorded = 0;
  {
    ::lcm::LogFile log(log_path, "r");
    ASSERT_TRUE(log.good());
    for (const ::lcm::LogEvent* ev = log.readNextEvent(); ev != nullptr; ev = log.readNextEvent()) {
      EXPECT_EQ(ev->channel, "BALLCHAIN_RAW");
      ++recorded;
    }
  }
  ASSERT_GT(recorded, 150);
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  const std::string re_prefix = "RE" + prefix_;
  Collector c(lcm, re_prefix), live(lcm, "BALLCHAIN_");
  Process replay({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--replay", log_path, "--replay-speed", "2",
                  "--lcm-url", url_, "--channel-prefix", re_prefix}, dir_ + "/server.err");
  receive(lcm, c, recorded);
  EXPECT_EQ(replay.wait(10000), 0) << server_stderr();
  EXPECT_EQ(c.shapes.size(), static_cast<std::size_t>(recorded)) << server_stderr();
  EXPECT_TRUE(live.shapes.empty());  // the replay publishes only under its prefix
  EXPECT_NE(server_stderr().find("replayed " + std::to_string(recorded) + " frames"), std::string::npos)
      << server_stderr();
  int converged = 0;
  for (const auto& s : c.shapes) converged += ballchain::lcm::usable(s.msg);
  EXPECT_GE(converged, recorded - 2);
}

// docs/host.md, "Feed it from LCM": lcm-logplayer plays a log on LCM, the
// server takes raw_field_t from that channel instead of a device.
TEST_F(ServerE2E, LcmInputTakesRawFieldsFromLcmLogplayer) {
  if (std::string(BALLCHAIN_LCM_LOGPLAYER).empty()) GTEST_SKIP() << "lcm-logplayer is not installed";
  const std::string log_path = dir_ + "/run1.lcmlog";
  const std::vector<Eigen::Vector3d> tips = write_raw_log(log_path, "BALLCHAIN_RAW");
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  // Every frame of the log is checked: a scheduling hiccup of the loaded
  // test machine must not make the worker skip one as stale (the backlog
  // rule is tested with the serial input).
  auto server =
      start_server_with({"--lcm-input", "BALLCHAIN_RAW", "--status-period-s", "0.2", "--max-backlog-us", "1000000"});
  ballchain::test::spin(lcm, 0.5);  // subscribed
  Process player({BALLCHAIN_LCM_LOGPLAYER, "--lcm-url=" + url_, log_path}, dir_ + "/player.err");
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (c.shapes.size() < 300 && std::chrono::steady_clock::now() < end) lcm.handleTimeout(20);
  EXPECT_EQ(player.wait(5000), 0) << ballchain::test::read_file(dir_ + "/player.err");
  ballchain::test::spin(lcm, 0.3);
  server->signal(SIGINT);
  EXPECT_EQ(server->wait(5000), 0) << server_stderr();
  ASSERT_EQ(c.shapes.size(), 300u) << server_stderr();
  expect_estimates_of_the_log(c, tips);
  EXPECT_TRUE(c.raw_seq.empty()) << "LCM input is not republished on RAW";
  ASSERT_FALSE(c.status.empty());
  EXPECT_EQ(c.status.back().device, "lcm:BALLCHAIN_RAW");
  EXPECT_EQ(c.status.back().frames_ok, 300);
  EXPECT_EQ(c.status.back().samples_saturated, 30);
  const std::string err = server_stderr();
  EXPECT_NE(err.find("reading raw_field_t from LCM channel BALLCHAIN_RAW"), std::string::npos) << err;
  EXPECT_NE(err.find("stopped: frames_ok 300"), std::string::npos) << err;
  // Ctrl-C interrupts LCM's wait: not a failure to report.
  EXPECT_EQ(err.find("receiving failed"), std::string::npos) << err;
}

TEST_F(ServerE2E, LcmInputOnTheServersOwnOutputIsBadUsage) {
  Process server({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--lcm-input", "X_SHAPE", "--channel-prefix", "X_"},
                 dir_ + "/server.err");
  EXPECT_EQ(server.wait(5000), 2);
  EXPECT_NE(server_stderr().find("--lcm-input X_SHAPE is one of the server's own output channels"),
            std::string::npos) << server_stderr();
  Process both({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--lcm-input", "BALLCHAIN_RAW", "--device", "/dev/null"},
               dir_ + "/b.err");
  EXPECT_EQ(both.wait(5000), 2);
}


// --- Hostile input (issue 15) ---------------------------------------------

/// `text` in a file of the test's folder; returns its path.
std::string write_text(const std::string& dir, const std::string& name, const std::string& text) {
  const std::string path = dir + "/" + name;
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// A key that is a list aborted both programs on an uncaught
// YAML::TypedBadConversion; 2^31 - 1 balls on bad_alloc; /dev/zero was read
// without bound.
TEST_F(ServerE2E, HostileSetupsAreOneLineAndExitCode2ForTheServerAndTheSim) {
  const std::string good = ballchain::test::read_file(kSetup);
  std::string huge = good;
  const std::size_t at = huge.find("num_balls: 10");
  ASSERT_NE(at, std::string::npos);
  huge.replace(at, 13, "num_balls: 2147483647");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {write_text(dir_, "key.yaml", "? [a, b]\n: 3\n" + good), "a key that is not a plain name"},
      {write_text(dir_, "huge.yaml", huge), "chain.num_balls: at most 128 balls"},
      {"/dev/zero", "not a regular file"},
      {dir_, "not a regular file (a folder)"},
  };
  for (const auto& [path, what] : cases) {
    for (const char* exe : {BALLCHAIN_SERVER_EXE, BALLCHAIN_SIM_EXE}) {
      const bool server = std::string(exe) == BALLCHAIN_SERVER_EXE;
      Process p({exe, "--setup", path, server ? "--device" : "--no-truth", server ? "/dev/null" : "--no-truth"},
                dir_ + "/p.err");
      EXPECT_EQ(p.wait(10000), 2) << exe << " " << path;
      const std::string err = ballchain::test::read_file(dir_ + "/p.err");
      EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << exe << ": " << err;
      EXPECT_NE(err.find(path + ": "), std::string::npos) << exe << ": " << err;
      EXPECT_NE(err.find(what), std::string::npos) << exe << ": " << err;
      EXPECT_EQ(err.find("Logging before InitGoogleLogging"), std::string::npos) << err;
    }
  }
}

// --link replaced an existing file with a symlink and deleted it at exit.
TEST_F(ServerE2E, SimLinkNeverReplacesOrRemovesWhatItDidNotMake) {
  const std::string file = write_text(dir_, "precious", "keep me");
  const std::string elsewhere = dir_ + "/to_elsewhere";
  ASSERT_EQ(::symlink(file.c_str(), elsewhere.c_str()), 0);
  for (const std::string& taken : {file, elsewhere, dir_}) {
    Process sim({BALLCHAIN_SIM_EXE, "--setup", kSetup, "--no-truth", "--duration-s", "0.2", "--link", taken},
                dir_ + "/sim.err");
    EXPECT_EQ(sim.wait(5000), 2) << taken;
    const std::string err = sim_stderr();
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    EXPECT_NE(err.find("--link " + taken + ": exists and is not a link to a pty"), std::string::npos) << err;
  }
  EXPECT_EQ(ballchain::test::read_file(file), "keep me");
  char target[256] = {};
  ASSERT_GT(::readlink(elsewhere.c_str(), target, sizeof target - 1), 0);
  EXPECT_EQ(std::string(target), file);
  // A stale link to a pty (an earlier run killed) is replaced, and the link
  // this run made is removed at exit.
  const std::string stale = dir_ + "/stale";
  ASSERT_EQ(::symlink("/dev/pts/99999", stale.c_str()), 0);
  Process sim({BALLCHAIN_SIM_EXE, "--setup", kSetup, "--no-truth", "--duration-s", "0.3", "--link", stale},
              dir_ + "/sim.err");
  const std::string line = sim.read_line(5000);
  ASSERT_EQ(line.rfind("pty: /dev/pts/", 0), 0u) << line << sim_stderr();
  char made[256] = {};
  ASSERT_GT(::readlink(stale.c_str(), made, sizeof made - 1), 0);
  EXPECT_EQ(std::string(made), line.substr(5));
  EXPECT_EQ(sim.wait(5000), 0) << sim_stderr();
  struct stat st {};
  EXPECT_NE(::lstat(stale.c_str(), &st), 0) << "the link it made is left behind";
  // The link it made, replaced meanwhile by a file: the file stays.
  const std::string swapped = dir_ + "/swapped";
  Process sim2({BALLCHAIN_SIM_EXE, "--setup", kSetup, "--no-truth", "--duration-s", "0.5", "--link", swapped},
               dir_ + "/sim.err");
  ASSERT_EQ(sim2.read_line(5000).rfind("pty: ", 0), 0u) << sim_stderr();
  ASSERT_EQ(::unlink(swapped.c_str()), 0);
  write_text(dir_, "swapped", "not the sim's");
  EXPECT_EQ(sim2.wait(5000), 0) << sim_stderr();
  EXPECT_EQ(ballchain::test::read_file(swapped), "not the sim's");
}

/// One lcm-logger event of `raw` on BALLCHAIN_RAW.
/// `negative_count`: num_sensors -1 on the wire (an encoder cannot size
/// that; patched after the fingerprint, utime, board_utime and seq).
void write_event(::lcm::LogFile& log, ballchain::raw_field_t& raw, std::int64_t timestamp, std::int64_t n,
                 bool negative_count = false) {
  std::vector<std::uint8_t> buf(static_cast<std::size_t>(raw.getEncodedSize()));
  ASSERT_GT(raw.encode(buf.data(), 0, static_cast<int>(buf.size())), 0);
  if (negative_count) {
    ASSERT_EQ(buf[28], 0);
    buf[28] = 0xFF;
  }
  ::lcm::LogEvent ev;
  ev.eventnum = n;
  ev.timestamp = timestamp;
  ev.channel = "BALLCHAIN_RAW";
  ev.datalen = static_cast<std::int32_t>(buf.size());
  ev.data = buf.data();
  ASSERT_EQ(log.writeEvent(&ev), 0);
}

// A raw event with num_sensors -1 ended the replay (rc 2); a sample with
// status 3 and finite fields was used in replay (live, it is NaN).
TEST_F(ServerE2E, ReplaySkipsAndCountsMalformedEventsAndNeverUsesAFlaggedSample) {
  const ballchain::Setup setup = ballchain::load_setup(kSetup);
  const ballchain::CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d gamma = ballchain::gamma_from_phi_psi(0.3, 0.8);
  const std::string log_path = dir_ + "/raw.lcmlog";
  {
    ::lcm::LogFile log(log_path, "w");
    ASSERT_TRUE(log.good());
    for (int i = 0; i < 20; ++i) {
      ballchain::raw_field_t raw = raw_at(model, gamma, i);
      const bool broken = i == 7;  // num_sensors -1: the decoder would resize to SIZE_MAX
      if (broken) {
        raw.num_sensors = 0;
        raw.field_T.clear();
        raw.sensor_status.clear();
        raw.sample_utime.clear();
      }
      if (i == 9) {  // 9 sensors: more than a frame carries
        raw.num_sensors = 9;
        raw.field_T.assign(9, std::vector<double>(3, 1e-5));
        raw.sensor_status.assign(9, 0);
        raw.sample_utime.assign(9, raw.board_utime);
      }
      if (i == 12) {  // sensor 1 flagged as a device error, with a "reading" of 1 T
        raw.sensor_status[1] = 3;
        for (int a = 0; a < 3; ++a) raw.field_T[1][a] = 1.0;
      }
      write_event(log, raw, raw.utime, i, broken);
    }
  }
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  Process server({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--replay", log_path, "--estimator", "frame",
                  "--lcm-url", url_, "--channel-prefix", prefix_}, dir_ + "/server.err");
  receive(lcm, c, 18);
  EXPECT_EQ(server.wait(10000), 0) << server_stderr();
  const std::string err = server_stderr();
  EXPECT_NE(err.find("2 malformed BALLCHAIN_RAW events skipped"), std::string::npos) << err;
  EXPECT_NE(err.find("replayed 18 frames"), std::string::npos) << err;
  ASSERT_EQ(c.shapes.size(), 18u) << err;
  const Eigen::Vector3d truth = model.tip_m(gamma);
  for (const auto& shape : c.shapes) {
    const Eigen::Vector3d tip(shape.msg.tip_m[0], shape.msg.tip_m[1], shape.msg.tip_m[2]);
    EXPECT_LT((tip - truth).norm(), 1e-3) << "frame " << shape.msg.seq << " used the flagged sample";
  }
  ballchain::test::spin(lcm, 0.2);
  ASSERT_FALSE(c.status.empty());
  EXPECT_EQ(c.status.back().frames_malformed, 2);
  EXPECT_EQ(c.status.back().frames_ok, 18);
}

// A 10^15 us jump in the log's times made the replay sleep for 30 years,
// deaf to SIGINT.
TEST_F(ServerE2E, ReplayPacingNeverHangsAndAlwaysHonoursSigint) {
  const ballchain::Setup setup = ballchain::load_setup(kSetup);
  const ballchain::CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d gamma = ballchain::gamma_from_phi_psi(0.3, 0.8);
  const std::string jump_log = dir_ + "/jump.lcmlog", slow_log = dir_ + "/slow.lcmlog";
  {
    ::lcm::LogFile jump(jump_log, "w"), slow(slow_log, "w");
    ASSERT_TRUE(jump.good() && slow.good());
    for (int i = 0; i < 20; ++i) {
      ballchain::raw_field_t raw = raw_at(model, gamma, i);
      write_event(jump, raw, raw.utime + (i >= 10 ? 1000000000000000 : 0), i);
      write_event(slow, raw, 1000000 * static_cast<std::int64_t>(i), i);  // one a second
    }
  }
  const auto start = std::chrono::steady_clock::now();
  Process jump({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--replay", jump_log, "--lcm-url", url_,
                "--channel-prefix", prefix_}, dir_ + "/server.err");
  EXPECT_EQ(jump.wait(5000), 0) << server_stderr();
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(3));
  EXPECT_NE(server_stderr().find("replayed 20 frames"), std::string::npos) << server_stderr();
  // Paced at one frame a second: SIGINT in the middle ends it at once.
  Process slow({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--replay", slow_log, "--lcm-url", url_,
                "--channel-prefix", prefix_}, dir_ + "/slow.err");
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const auto sent = std::chrono::steady_clock::now();
  slow.signal(SIGINT);
  EXPECT_EQ(slow.wait(5000), 0) << ballchain::test::read_file(dir_ + "/slow.err");
  EXPECT_LT(std::chrono::steady_clock::now() - sent, std::chrono::milliseconds(500));
}

// 100 kB of random bytes "replayed 0 frames" with rc 0.
TEST_F(ServerE2E, AFileThatIsNotAnLcmLogIsSaidSoWithExitCode1) {
  std::string bytes(100000, '\0');
  std::mt19937 rng(15);
  for (char& b : bytes) b = static_cast<char>(rng());
  const std::string path = write_text(dir_, "random.lcmlog", bytes);
  Process server({BALLCHAIN_SERVER_EXE, "--setup", kSetup, "--replay", path, "--replay-speed", "0", "--lcm-url",
                  url_, "--channel-prefix", prefix_}, dir_ + "/server.err");
  EXPECT_EQ(server.wait(10000), 1);
  const std::string err = server_stderr();
  EXPECT_NE(err.find(path + ": not an lcm log"), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
}


/// A frame of `type` around `payload`, as the board would send it.
std::string wire_frame(std::uint8_t type, const std::vector<std::uint8_t>& payload) {
  std::uint8_t frame[BALLCHAIN_WIRE_MAX_FRAME];
  const std::size_t n = ballchain_wire_encode(type, payload.data(), payload.size(), frame, sizeof frame);
  return std::string(reinterpret_cast<const char*>(frame), n);
}

std::string data_frame(std::uint32_t seq) {
  ballchain_wire_data_t d{};
  d.seq = seq;
  d.board_utime = 2000u * seq;
  d.num_sensors = 4;
  for (int j = 0; j < 4; ++j) {
    d.sensors[j].address = static_cast<std::uint8_t>(0x0C + j);
    d.sensors[j].gain_sel = 7;
    d.sensors[j].hallconf = 0xC;
    d.sensors[j].raw_x = 100;
    d.sensors[j].dig_filt = 2;
    d.sensors[j].sample_utime = d.board_utime - 100;
  }
  std::vector<std::uint8_t> payload(BALLCHAIN_WIRE_MAX_PAYLOAD);
  payload.resize(ballchain_wire_pack_data(&d, payload.data(), payload.size()));
  return wire_frame(BALLCHAIN_WIRE_TYPE_DATA, payload);
}

std::string error_frame(std::uint8_t address, std::uint8_t code) {
  ballchain_wire_error_t e{};
  e.address = address;
  e.code = code;
  std::vector<std::uint8_t> payload(BALLCHAIN_WIRE_MAX_PAYLOAD);
  payload.resize(ballchain_wire_pack_error(&e, payload.data(), payload.size()));
  return wire_frame(BALLCHAIN_WIRE_TYPE_ERROR, payload);
}

// Counters that misled: one frame with seq + 0x7FFFFFFE added 2^31 to
// frames_dropped (and the return as much again); malformed, unknown, INFO and
// ERROR frames were counted nowhere; ERROR frames for addresses the setup
// lacks were not protocol errors; 2,048 ERROR frames gave 2,048 lines.
TEST_F(ServerE2E, CountersSayWhatTheBoardSentAndAFloodIsAFewLines) {
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  ASSERT_GE(master, 0);
  ASSERT_EQ(::grantpt(master), 0);
  ASSERT_EQ(::unlockpt(master), 0);
  ASSERT_EQ(::symlink(::ptsname(master), device_.c_str()), 0);
  ::lcm::LCM lcm(url_);
  ASSERT_TRUE(lcm.good());
  Collector c(lcm, prefix_);
  auto server = start_server({"--status-period-s", "0.25"});
  ballchain::test::spin(lcm, 0.5);  // the server opens the pty
  std::string stream;
  for (std::uint32_t seq = 0; seq < 10; ++seq) stream += data_frame(seq);
  stream += data_frame(9 + 0x7FFFFFFEu);  // one corrupt sequence number
  for (std::uint32_t seq = 10; seq < 20; ++seq) stream += data_frame(seq);
  std::vector<std::uint8_t> bad(BALLCHAIN_WIRE_DATA_SIZE(4), 0);
  bad[8] = 255;  // n = 255 sensors
  stream += wire_frame(BALLCHAIN_WIRE_TYPE_DATA, bad);
  stream += wire_frame(0x7E, {1, 2, 3});  // a type this host does not know
  std::mt19937 rng(2048);
  int unknown_address = 0;
  for (int i = 0; i < 2048; ++i) {
    const std::uint8_t address = static_cast<std::uint8_t>(1 + rng() % 127);
    unknown_address += address < 0x0C || address > 0x0F;
    stream += error_frame(address, static_cast<std::uint8_t>(1 + rng() % 200));
  }
  for (std::size_t off = 0; off < stream.size();) {
    const ssize_t n = ::write(master, stream.data() + off, std::min<std::size_t>(4096, stream.size() - off));
    ASSERT_GT(n, 0);
    off += static_cast<std::size_t>(n);
    ballchain::test::spin(lcm, 0.005);
  }
  ballchain::test::spin(lcm, 1.0);
  server->signal(SIGINT);
  EXPECT_EQ(server->wait(5000), 0) << server_stderr();
  ballchain::test::spin(lcm, 0.2);
  ::close(master);
  ASSERT_FALSE(c.status.empty());
  const ballchain::status_t& st = c.status.back();
  EXPECT_EQ(st.frames_ok, 21);
  EXPECT_EQ(st.frames_dropped, 0);
  EXPECT_EQ(st.board_resets, 2);
  EXPECT_EQ(st.frames_malformed, 1);
  EXPECT_EQ(st.frames_unknown, 1);
  EXPECT_EQ(st.error_frames, 2048);
  EXPECT_EQ(st.protocol_errors, unknown_address);
  const std::string err = server_stderr();
  EXPECT_LT(std::count(err.begin(), err.end(), '\n'), 30) << err;
  EXPECT_NE(err.find("board_resets 2"), std::string::npos) << err;
}

}  // namespace
