// SPDX-License-Identifier: BSD-3-Clause
// ballchain_simavr_board: the real firmware ELF in simavr with four simulated
// MLX90393s fed by ballchain's forward model; its UART is exposed on a pty,
// so ballchain_server can read a faithful simulated board.
//
//   ballchain_simavr_board --setup FILE [--phi-deg A --psi-deg B]
//       [--trajectory static|sweep] [--sweep-period-s T] [--noise-uT S | --datasheet-noise]
//       [--earth-uT X,Y,Z] [--seed N] [--elf PATH] [--no-realtime]
//       [--duration-s D]
//
// --trajectory sweep is ballchain_sim's sweep (sweep_gamma, ballchain/trajectory.hpp):
// psi 0 -> 150 deg -> 0 per --sweep-period-s while phi turns 360 deg per
// three periods; --phi-deg / --psi-deg set the static shape.
//
// First stdout line: `pty: PATH`. Runs until killed (SIGINT/SIGTERM exit
// cleanly) or for --duration-s of emulated time. Paced to wall-clock time
// unless --no-realtime. Bytes the reader does not take are buffered up to
// 4 KiB (as a USB-serial adapter would), then dropped (counted on stderr at
// exit), so a reader that connects late gets fresh frames.
#include <fcntl.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <deque>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include "app_support.hpp"
#include "ballchain/chain_field_source.hpp"
#include "ballchain/setup.hpp"
#include "simavr_board.hpp"

namespace {
std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }
constexpr size_t kMaxBuffered = 4096;  // like a USB-serial adapter: stale data stays short
}  // namespace

namespace {

// The datasheet violations the sensor models saw (a read before the data
// was ready, a wrong byte count, ...): one line at exit, with the first.
void report_violations(const ballchain::sim::SimavrBoard& board) {
  std::size_t count = 0;
  std::string first;
  for (int j = 0; j < board.num_sensors(); ++j) {
    const auto& errors = board.sensor(j).protocol_errors();
    if (first.empty() && !errors.empty()) first = errors.front();
    count += errors.size();
  }
  std::cerr << "ballchain_simavr_board: " << count << " datasheet violations by the firmware"
            << (first.empty() ? std::string() : " (first: " + first + ")") << "\n";
}

int run(int argc, char** argv) {
  CLI::App app{"Runs the ballchain firmware in simavr with simulated MLX90393s; UART on a pty"};
  std::string setup_path, elf = BALLCHAIN_FIRMWARE_ELF_DEFAULT, trajectory = "static";
  double phi_deg = 0, psi_deg = 0, noise_uT = 0, sweep_period_s = 10, duration_s = 0;
  std::vector<double> earth_uT = {0, 0, 0};
  uint32_t seed = 1;
  bool no_realtime = false, datasheet_noise = false;
  app.add_option("--setup", setup_path, "setup YAML (sensors, chain, base pose)")->required();
  app.add_option("--phi-deg", phi_deg, "static shape: bending plane, degrees");
  app.add_option("--psi-deg", psi_deg, "static shape: bending angle, degrees");
  app.add_option("--trajectory", trajectory,
                 "static (--phi-deg, --psi-deg), or sweep (ballchain_sim's: psi 0..150 deg and back per "
                 "--sweep-period-s while phi turns 360 deg per 3 periods)")
      ->check(CLI::IsMember({"static", "sweep"}));
  app.add_option("--sweep-period-s", sweep_period_s, "period of psi in the sweep, seconds")
      ->check(CLI::PositiveNumber);
  app.add_option("--noise-uT", noise_uT, "Gaussian noise per axis, microtesla (sigma)")->check(CLI::NonNegativeNumber);
  app.add_flag("--datasheet-noise", datasheet_noise,
               "noise with the MLX90393 datasheet's sigma for the OSR/DIG_FILT in force (instead of --noise-uT)");
  app.add_option("--earth-uT", earth_uT, "background field in every sensor frame, microtesla")->expected(3)->delimiter(',');
  app.add_option("--seed", seed, "noise seed");
  app.add_option("--elf", elf, "firmware ELF");
  app.add_flag("--no-realtime", no_realtime, "run as fast as the emulator can");
  app.add_option("--duration-s", duration_s, "stop after this much emulated time (0: run until killed)");
  if (const int code = ballchain::app::parse_command_line(app, argc, argv, "ballchain_simavr_board");
      code != ballchain::app::kContinue) {
    return code;
  }
  const std::optional<ballchain::Setup> loaded = ballchain::app::load_setup("ballchain_simavr_board", setup_path);
  if (!loaded) return ballchain::app::kExitUsage;
  const ballchain::Setup& setup = *loaded;
  ballchain::BoardTrajectory traj;
  traj.kind = trajectory == "sweep" ? ballchain::BoardTrajectory::Kind::kSweep : ballchain::BoardTrajectory::Kind::kStatic;
  traj.phi_rad = phi_deg * ballchain::kRadPerDeg;
  traj.psi_rad = psi_deg * ballchain::kRadPerDeg;
  traj.sweep_period_s = sweep_period_s;
  const ballchain::ChainFieldSource field(setup, traj,
                                               Eigen::Vector3d(earth_uT[0], earth_uT[1], earth_uT[2]) * 1e-6);
  std::vector<uint8_t> addrs;
  for (const auto& s : setup.sensors) addrs.push_back(static_cast<uint8_t>(s.i2c_address));

  std::unique_ptr<ballchain::sim::SimavrBoard> board;
  try {
    board = std::make_unique<ballchain::sim::SimavrBoard>(elf, addrs, seed);
  } catch (const std::exception& e) {
    std::cerr << e.what() << "\n";
    return 1;
  }
  for (int j = 0; j < board->num_sensors(); ++j) {
    board->sensor(j).set_field_source([&field, j](double t) { return field.field_T(j, t); });
    board->sensor(j).set_noise_T(noise_uT * 1e-6);
    board->sensor(j).set_datasheet_noise(datasheet_noise);
  }

  int master = -1, slave = -1;
  char name[256] = {0};
  if (openpty(&master, &slave, name, nullptr, nullptr) != 0) {
    std::perror("openpty");
    return 1;
  }
  termios tio;
  tcgetattr(slave, &tio);
  cfmakeraw(&tio);
  tcsetattr(slave, TCSANOW, &tio);
  fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
  std::printf("pty: %s\n", name);
  std::fflush(stdout);

  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  std::signal(SIGPIPE, SIG_IGN);

  std::deque<uint8_t> out;
  uint64_t dropped = 0;
  board->set_uart_sink([&](uint8_t b, double) {
    if (out.size() >= kMaxBuffered) {
      ++dropped;
      return;
    }
    out.push_back(b);
  });
  const auto wall0 = std::chrono::steady_clock::now();
  const double kSlice_s = 0.001;
  uint8_t chunk[512];
  while (!g_stop) {
    const double t = board->now_s() + kSlice_s;
    if (!board->run_until(t)) {
      std::cerr << "ballchain_simavr_board: the firmware stopped or crashed at " << board->now_s() << " s\n";
      return 1;
    }
    // Drain to the pty.
    while (!out.empty()) {
      size_t n = 0;
      for (; n < sizeof chunk && n < out.size(); ++n) chunk[n] = out[n];
      const ssize_t w = write(master, chunk, n);
      if (w <= 0) break;
      out.erase(out.begin(), out.begin() + w);
    }
    // Host to board.
    const ssize_t r = read(master, chunk, sizeof chunk);
    if (r > 0) board->send_to_board(chunk, static_cast<size_t>(r));
    if (duration_s > 0 && board->now_s() >= duration_s) break;
    if (!no_realtime) {
      const auto due = wall0 + std::chrono::duration<double>(board->now_s());
      if (due > std::chrono::steady_clock::now()) std::this_thread::sleep_until(due);
    }
  }
  if (dropped > 0) std::cerr << "ballchain_simavr_board: dropped " << dropped << " bytes nobody read\n";
  report_violations(*board);
  close(slave);
  close(master);
  return 0;
}

}  // namespace

// Any exception that escapes is one line and exit 2 (app_support.hpp).
int main(int argc, char** argv) {
  return ballchain::app::run_guarded("ballchain_simavr_board", [&] { return run(argc, argv); });
}
