// SPDX-License-Identifier: BSD-3-Clause
// ballchain_simavr_board as a user runs it: first stdout line `pty: PATH`,
// the pty carries valid frames (DATA with continuous seq, >= 95 % of the
// samples OK, the rest at most NO_SAMPLE) at the firmware's rate. The rate is measured on the frames' own clock
// (board_utime, emulated time), never on the wall clock: ctest runs tests in
// parallel on busy cores and the emulator may fall behind real time.
//
// --trajectory sweep bends the chain as ballchain_sim's sweep does
// (sweep_gamma, ballchain/trajectory.hpp): the per-frame estimate of the frames
// on the pty follows psi from straight to 150 deg and back, not a constant.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <termios.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/wire.h"
#include "ballchain/trajectory.hpp"

namespace {

// The tool started with the command line `cmd` (stdout to a pipe); the first
// line it prints names its pty, opened raw here. ASSERTs inside: call it
// through ASSERT_NO_FATAL_FAILURE.
struct RunningTool {
  pid_t pid = -1;
  FILE* out = nullptr;
  int fd = -1;
};

void start_tool(const std::string& cmd, RunningTool* tool) {
  int pipefd[2];
  ASSERT_EQ(pipe(pipefd), 0);
  tool->pid = fork();
  ASSERT_GE(tool->pid, 0);
  if (tool->pid == 0) {
    dup2(pipefd[1], 1);
    close(pipefd[0]);
    execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  close(pipefd[1]);
  tool->out = fdopen(pipefd[0], "r");
  char line[512] = {0};
  ASSERT_NE(fgets(line, sizeof line, tool->out), nullptr);
  const std::string first(line);
  ASSERT_EQ(first.rfind("pty: ", 0), 0u) << first;
  const std::string path = first.substr(5, first.find('\n') - 5);
  tool->fd = open(path.c_str(), O_RDWR | O_NOCTTY);
  ASSERT_GE(tool->fd, 0) << path;
  termios tio;
  tcgetattr(tool->fd, &tio);
  cfmakeraw(&tio);
  tcsetattr(tool->fd, TCSANOW, &tio);
}

}  // namespace

TEST(SimavrTool, PrintsItsPtyFirstAndStreamsFramesThere) {
  const std::string cmd = std::string(BALLCHAIN_SIMAVR_TOOL) + " --setup " + BALLCHAIN_CALIB_DIR +
                          "/paper_config_I.yaml --phi-deg 0 --psi-deg 45 --noise-uT 0.5 --duration-s 3";
  RunningTool tool;
  ASSERT_NO_FATAL_FAILURE(start_tool(cmd, &tool));
  const pid_t pid = tool.pid;
  FILE* out = tool.out;
  const int fd = tool.fd;

  std::vector<uint8_t> buf(BALLCHAIN_WIRE_MAX_PAYLOAD);
  ballchain_wire_decoder_t dec;
  ballchain_wire_decoder_init(&dec, buf.data(), buf.size());
  int data_frames = 0, samples = 0, ok = 0, bad_status = 0;
  int64_t last_seq = -1;
  bool continuous = true;
  uint32_t first_utime = 0, last_utime = 0;
  // Until the frames span 1 s of board time; the deadline only stops a hung
  // tool (the tool itself stops after 3 s of emulated time).
  constexpr double kSpan_s = 1.0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  uint8_t chunk[4096];
  bool done = false;
  while (!done && std::chrono::steady_clock::now() < deadline) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) <= 0) continue;
    const ssize_t n = read(fd, chunk, sizeof chunk);
    if (n <= 0) break;
    for (ssize_t i = 0; i < n; ++i) {
      if (ballchain_wire_decoder_push(&dec, chunk[i]) != BALLCHAIN_WIRE_OK) continue;
      if (dec.type != BALLCHAIN_WIRE_TYPE_DATA) continue;
      ballchain_wire_data_t d;
      ASSERT_EQ(ballchain_wire_unpack_data(dec.buffer, dec.length, &d), 1);
      if (last_seq >= 0 && d.seq != static_cast<uint32_t>(last_seq + 1)) continuous = false;
      last_seq = d.seq;
      if (data_frames == 0) first_utime = d.board_utime;
      last_utime = d.board_utime;
      ++data_frames;
      for (int j = 0; j < d.num_sensors; ++j) {
        ++samples;
        if (d.sensors[j].status == BALLCHAIN_SENSOR_OK) ++ok;
        else if (d.sensors[j].status != BALLCHAIN_SENSOR_NO_SAMPLE) ++bad_status;
      }
      if ((last_utime - first_utime) * 1e-6 >= kSpan_s) done = true;
    }
  }
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  close(fd);
  fclose(out);
  ASSERT_TRUE(done) << "frames spanning " << kSpan_s << " s of board time before the tool ended or the deadline; got "
                    << data_frames << " data frames";
  EXPECT_TRUE(continuous) << "a reader that keeps up loses no frame";
  EXPECT_EQ(dec.stats.frames_bad_crc, 0u);
  EXPECT_GE(ok, 0.95 * samples) << ok << " of " << samples << " samples OK";
  EXPECT_EQ(bad_status, 0) << "every sensor is present: only OK or NO_SAMPLE";
  // At most one frame per datasheet sequence (2033 us at the defaults: 492
  // frames/s) of board time.
  const double rate_hz = (data_frames - 1) / ((last_utime - first_utime) * 1e-6);
  std::printf("[ measured ] %d data frames over %.3f s of board time: %.1f frames/s\n", data_frames,
              (last_utime - first_utime) * 1e-6, rate_hz);
  EXPECT_GE(rate_hz, 200.0);
  EXPECT_LE(rate_hz, 800.0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "clean exit on SIGTERM";
}

// The demo's `--simavr` run (--trajectory sweep, no --psi-deg) once showed a
// straight chain whose phi jumped at random: the sweep only turned phi at
// the default psi 0. Now the sweep is ballchain_sim's; the estimates from
// the tool's frames must cover psi from near 0 to near 150 deg and follow
// sweep_gamma at each sample's time.
TEST(SimavrTool, SweepBendsTheChainLikeBallchainSim) {
  constexpr double kPeriod_s = 2.0, kDeg = ballchain::kRadPerDeg;
  const std::string setup_path = std::string(BALLCHAIN_CALIB_DIR) + "/paper_config_I.yaml";
  const std::string cmd = std::string(BALLCHAIN_SIMAVR_TOOL) + " --setup " + setup_path +
                          " --trajectory sweep --sweep-period-s 2 --noise-uT 0.5 --duration-s 2.6";
  const ballchain::Setup setup = ballchain::load_setup(setup_path);
  ASSERT_EQ(setup.num_sensors(), 4);
  ballchain::CcShapeEstimator<12> estimator(ballchain::rig_model(setup));

  RunningTool tool;
  ASSERT_NO_FATAL_FAILURE(start_tool(cmd, &tool));
  const pid_t pid = tool.pid;
  FILE* out = tool.out;
  const int fd = tool.fd;

  std::vector<uint8_t> buf(BALLCHAIN_WIRE_MAX_PAYLOAD);
  ballchain_wire_decoder_t dec;
  ballchain_wire_decoder_init(&dec, buf.data(), buf.size());
  int frames = 0, estimated = 0;
  double psi_min = 1e9, psi_max = -1e9, last_t_s = 0;
  std::vector<double> psi_err_deg;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  uint8_t chunk[4096];
  bool done = false;
  // Until 2.2 s of board time: more than one period of psi (0 -> 150 deg at 1 s -> 0 at 2 s).
  while (!done && std::chrono::steady_clock::now() < deadline) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) <= 0) continue;
    const ssize_t n = read(fd, chunk, sizeof chunk);
    if (n <= 0) break;
    for (ssize_t i = 0; i < n && !done; ++i) {
      if (ballchain_wire_decoder_push(&dec, chunk[i]) != BALLCHAIN_WIRE_OK) continue;
      if (dec.type != BALLCHAIN_WIRE_TYPE_DATA) continue;
      ballchain_wire_data_t d;
      ASSERT_EQ(ballchain_wire_unpack_data(dec.buffer, dec.length, &d), 1);
      ++frames;
      last_t_s = d.board_utime * 1e-6;
      if (last_t_s >= 2.2) done = true;
      if (d.num_sensors != 4) continue;
      Eigen::Matrix<double, 12, 1> q;
      double t_sum_s = 0;
      bool all_ok = true;
      for (int j = 0; j < 4 && all_ok; ++j) {
        const ballchain_wire_sample_t& s = d.sensors[j];
        all_ok = s.status == BALLCHAIN_SENSOR_OK;
        const uint16_t raw[3] = {s.raw_x, s.raw_y, s.raw_z};
        const uint8_t res[3] = {s.res_x, s.res_y, s.res_z};
        for (int a = 0; a < 3 && all_ok; ++a) {
          all_ok = ballchain_wire_counts_to_tesla(raw[a], static_cast<uint8_t>(a), s.gain_sel, res[a], s.hallconf,
                                                  &q(3 * j + a)) == 1;
        }
        t_sum_s += s.sample_utime * 1e-6;
      }
      if (!all_ok) continue;
      const ballchain::ShapeEstimate e = estimator.track(q);
      if (!e.usable()) continue;
      ++estimated;
      const double psi = ballchain::psi_from_gamma(e.params);
      psi_min = std::min(psi_min, psi);
      psi_max = std::max(psi_max, psi);
      const double psi_true = ballchain::sweep_gamma(t_sum_s / 4, kPeriod_s).norm();
      psi_err_deg.push_back(std::abs(psi - psi_true) / kDeg);
    }
  }
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  close(fd);
  fclose(out);
  ASSERT_TRUE(done) << "frames up to 2.2 s of board time; got " << frames << " frames up to " << last_t_s << " s";
  ASSERT_GT(estimated, 200) << "usable estimates of " << frames << " frames";
  std::sort(psi_err_deg.begin(), psi_err_deg.end());
  const double median_err = psi_err_deg[psi_err_deg.size() / 2];
  const double p95_err = psi_err_deg[psi_err_deg.size() * 95 / 100];
  std::printf("[ measured ] %d frames, %d estimates over %.2f s: psi %.1f..%.1f deg, |psi - sweep| median %.2f, "
              "p95 %.2f deg\n",
              frames, estimated, last_t_s, psi_min / kDeg, psi_max / kDeg, median_err, p95_err);
  EXPECT_LT(psi_min, 20 * kDeg) << "the sweep starts (and returns to) straight";
  EXPECT_GT(psi_max, 130 * kDeg) << "the sweep bends the chain to 150 deg; a constant psi fails here";
  EXPECT_LT(median_err, 3.0) << "the estimates follow sweep_gamma(t), the sweep of ballchain_sim";
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "clean exit on SIGTERM";
}
