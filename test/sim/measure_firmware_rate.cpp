// SPDX-License-Identifier: BSD-3-Clause
// measure_firmware_rate: the firmware ELF in simavr with real I2C bus timing
// and datasheet-timed MLX90393 models (test/sim/board_rig.hpp), per
// scenario: DATA frames/s, valid samples/s of each sensor, I2C bus
// utilisation, sample age (frame close - sample_utime) mean and max, and the
// share of valid samples whose sample_utime is not within [-20, +100] us of
// the true end of their conversion, all in emulated time. A measurement, not a test (firmware/README.md, "Measured
// rate").
//
//   measure_firmware_rate [--seconds S] [--elf PATH]
//   (default 3 s per scenario after 0.5 s, the ELF of this build tree)
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

#include "board_rig.hpp"

namespace {

using ballchain::sim::test::BoardRig;
using ballchain::sim::test::kDeg;
using ballchain::sim::test::RigOptions;
using ballchain::sim::test::WindowStats;

struct Scenario {
  const char* name;
  std::vector<bool> present;
  std::function<void(BoardRig&)> at_settle;  // run at the settle time
};

void row(const char* name, const WindowStats& w) {
  std::printf("| %s | %.1f | ", name, w.frames_per_s);
  for (size_t j = 0; j < w.sensors.size(); ++j)
    std::printf("%s%.0f", j ? " / " : "", w.sensors[j].valid_per_s);
  double mean = 0, mx = 0;
  int n = 0, off = 0;
  for (const auto& s : w.sensors) {
    if (s.ok > 0) mean += s.age_mean_us * s.ok, n += s.ok, mx = std::max(mx, s.age_max_us);
    off += s.utime_bad;
  }
  std::printf(" | %.1f %% | %.0f / %.0f | %.1f %% |\n", 100 * w.bus_utilisation, n ? mean / n : 0.0, mx,
              n ? 100.0 * off / n : 0.0);
}

}  // namespace

int main(int argc, char** argv) {
  double seconds = 3.0;
  std::string elf = BALLCHAIN_FIRMWARE_ELF;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--seconds") == 0 && i + 1 < argc) {
      seconds = std::atof(argv[++i]);
    } else if (std::strcmp(argv[i], "--elf") == 0 && i + 1 < argc) {
      elf = argv[++i];
    } else {
      std::fprintf(stderr, "usage: %s [--seconds S] [--elf PATH]\n", argv[0]);
      return 2;
    }
  }
  constexpr double kSettle_s = 0.5;
  const std::vector<Scenario> scenarios = {
      {"four sensors", {true, true, true, true}, nullptr},
      {"0x0E absent from the start", {true, true, false, true}, nullptr},
      {"0x0D removed at the settle time", {true, true, true, true},
       [](BoardRig& r) { r.board->sensor(1).set_present(false, r.board->now_s()); }},
      {"0x0C, 0x0F removed at the settle time", {true, true, true, true},
       [](BoardRig& r) {
         r.board->sensor(0).set_present(false, r.board->now_s());
         r.board->sensor(3).set_present(false, r.board->now_s());
       }},
      {"only 0x0E", {false, false, true, false}, nullptr},
      {"no sensor", {false, false, false, false}, nullptr},
      {"four sensors, OSR 1 / DIG_FILT 4", {true, true, true, true},
       [](BoardRig& r) {
         ballchain_wire_settings_t s{};
         s.gain_sel = 7;
         s.hallconf = 0xC;
         s.osr = 1;
         s.dig_filt = 4;
         r.send_settings(s);
       }},
  };
  std::printf("firmware: %s\n%.1f s of emulated time per scenario after %.1f s (+0.1 s after a change)\n\n",
              elf.c_str(), seconds, kSettle_s);
  std::printf("| scenario | DATA frames/s | valid samples/s 0x0C / 0x0D / 0x0E / 0x0F | I2C bus busy | sample age mean / max (us) | sample_utime outside [-20, +100] us of the conversion end |\n");
  std::printf("| --- | --- | --- | --- | --- | --- |\n");
  std::vector<std::pair<std::string, WindowStats>> details;
  for (const auto& sc : scenarios) {
    RigOptions o;
    o.elf = elf;
    o.trajectory.phi_rad = 90 * kDeg;
    o.trajectory.psi_rad = 60 * kDeg;
    o.present = sc.present;
    BoardRig rig(o);
    double t0 = kSettle_s;
    if (sc.at_settle) {
      rig.run_until(kSettle_s);
      sc.at_settle(rig);
      t0 += 0.1;
    }
    const WindowStats w = rig.run_window(t0, t0 + seconds);
    row(sc.name, w);
    details.emplace_back(sc.name, w);
    const auto errs = rig.protocol_errors();
    if (!errs.empty()) std::printf("|   (%zu protocol errors, first: %s) | | | | | |\n", errs.size(), errs[0].c_str());
  }
  std::printf("\n");
  for (const auto& d : details) ballchain::sim::test::print_window(d.first.c_str(), d.second);
  return 0;
}
