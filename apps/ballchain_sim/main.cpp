// ballchain_sim: a simulated sensor board (wire protocol 2, docs/protocol.md).
//
// Writes the firmware's DATA frames (the shared encoder, ballchain_wire.h)
// to a pty at --rate-hz: the field of each sensor from the forward model
// along a trajectory, plus the setup's background offsets, plus Gaussian
// noise, quantised to MLX90393 counts at each sensor's settings (the
// firmware defaults GAIN_SEL 7, HALLCONF 0xC, RES 0, OSR 0, DIG_FILT 2 until
// the host sends CMD_SET_SETTINGS: 0.150 uT per LSB on x and y, 0.242 uT on
// z, doubled per RES step). A count beyond the range of its RES is clamped
// at the limit and the sample flagged saturated (status 6). Each sample
// carries the board time of the end of its conversion (sample_utime), a few
// tens of microseconds before the frame's close (board_utime).
// INFO at start, once a second, on QUERY_INFO, RESET_SENSORS and an
// accepted SET_SETTINGS (per-sensor settings and period_us from the datasheet
// sequence, conversion_us the longest); a refused SET_SETTINGS
// (ballchain_wire_settings_allowed, or an address no sensor has) is answered
// by ERROR BAD_SETTINGS and changes nothing.
// The ground truth goes on LCM as shape_t on PREFIX TRUTH with the frame's
// sequence number. First stdout line: `pty: PATH`. Runs until SIGINT/SIGTERM
// (or --frames / --duration-s).
//
// Test hooks: --link (a symlink to the pty that survives --reopen-after-s),
// --garbage-every, --bad-crc-every, --reset-after-s (the board restarts:
// sequence, clock and settings from scratch), --ignore-settings (accept
// SET_SETTINGS but keep the old settings), --refuse-settings (refuse every
// SET_SETTINGS).
#include <CLI/CLI.hpp>
#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <lcm/lcm-cpp.hpp>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/lcm/convert.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/wire.h"

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop.store(true); }

constexpr double kPi = 3.14159265358979323846;
/// One simulated MLX90393's settings (the firmware's defaults at start).
struct SimSensor {
  std::uint8_t address = 0;
  std::uint8_t gain_sel = 7, hallconf = 0xC, res[3] = {0, 0, 0}, osr = 0, dig_filt = 2;
  /// The datasheet conversion sequence at these settings, us.
  int period_us() const { return ballchain::mlx90393_measurement_time_us(osr, dig_filt); }
};

// The settings fields of a DATA sample or an INFO sensor entry (same names).
template <typename WireSensor>
void put_settings(WireSensor& s, const SimSensor& x) {
  s.gain_sel = x.gain_sel;
  s.hallconf = x.hallconf;
  s.res_x = x.res[0];
  s.res_y = x.res[1];
  s.res_z = x.res[2];
  s.osr = x.osr;
  s.dig_filt = x.dig_filt;
}

/// A pty whose master this process writes; the slave is held open too, so
/// its settings (raw) stay and a reader may come and go.
struct Pty {
  int master = -1;
  int slave = -1;
  std::string path;

  bool open_pty(std::string* error) {
    master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) {
      *error = std::string("cannot create a pty: ") + std::strerror(errno);
      return false;
    }
    path = ptsname(master);
    slave = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (slave < 0) {
      *error = path + ": cannot open the pty's slave: " + std::strerror(errno);
      return false;
    }
    termios tio{};
    tcgetattr(slave, &tio);
    cfmakeraw(&tio);
    cfsetispeed(&tio, B1000000);
    cfsetospeed(&tio, B1000000);
    tcsetattr(slave, TCSANOW, &tio);
    return true;
  }
  void close_pty() {
    if (slave >= 0) ::close(slave);
    if (master >= 0) ::close(master);
    slave = master = -1;
  }
};

bool update_link(const std::string& link, const std::string& target) {
  if (link.empty()) return true;
  const std::string tmp = link + ".tmp";
  ::unlink(tmp.c_str());
  if (::symlink(target.c_str(), tmp.c_str()) != 0 || ::rename(tmp.c_str(), link.c_str()) != 0) {
    std::fprintf(stderr, "ballchain_sim: %s: cannot make the symlink: %s\n", link.c_str(), std::strerror(errno));
    return false;
  }
  return true;
}

std::int64_t steady_ns() { return ballchain::lcm::steady_ns(); }

/// The raw word of a field in tesla at the sensor's GAIN_SEL and RES,
/// clamped at the limits of the RES's output (RES 0/1 two's complement
/// -32768..32767; RES 2 0..65535, offset 32768; RES 3 0..32767, offset
/// 16384). *saturated is set when the word sits at a limit.
std::uint16_t to_counts(double field_T, int axis, const SimSensor& s, bool* saturated) {
  const std::uint8_t res = s.res[axis];
  const double lsb_T =
      ballchain_wire_sensitivity_nT(static_cast<std::uint8_t>(axis), s.gain_sel, res, s.hallconf) * 1e-9;
  const double offset = res == 2 ? 32768.0 : (res == 3 ? 16384.0 : 0.0);
  const double lo = res <= 1 ? -32768.0 : 0.0, hi = res <= 1 ? 32767.0 : (res == 2 ? 65535.0 : 32767.0);
  const double counts = std::min(hi, std::max(lo, std::round(field_T / lsb_T) + offset));
  const std::uint16_t word = res <= 1 ? static_cast<std::uint16_t>(static_cast<std::int16_t>(counts))
                                      : static_cast<std::uint16_t>(counts);
  if (ballchain_wire_raw_saturated(word, res)) *saturated = true;
  return word;
}

std::string describe(const ballchain_wire_settings_t& c) {
  char buf[128];
  std::snprintf(buf, sizeof buf, "address 0x%02X: GAIN_SEL %d, HALLCONF 0x%X, RES %d/%d/%d, OSR %d, DIG_FILT %d",
                c.address, c.gain_sel, c.hallconf, c.res_x, c.res_y, c.res_z, c.osr, c.dig_filt);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"ballchain_sim: a simulated ballchain sensor board on a pty"};
  std::string setup_path, lcm_url, prefix = "BALLCHAIN_", trajectory = "sweep", link;
  double rate_hz = 500, phi_deg = 0, psi_deg = 60, noise_uT = 1.0, sweep_period_s = 10, duration_s = 0;
  double reopen_after_s = 0, reopen_gap_s = 0.3, reset_after_s = 0;
  std::uint64_t seed = 1, frames = 0;
  int garbage_every = 0, bad_crc_every = 0;
  bool no_truth = false, ignore_settings = false, refuse_settings = false;
  app.add_option("--setup", setup_path, "setup file (YAML)")->required();
  app.add_option("--rate-hz", rate_hz, "frames per second")->capture_default_str()->check(CLI::Range(1.0, 20000.0));
  app.add_option("--trajectory", trajectory, "sweep: psi 0..150 deg and back while phi turns; static")
      ->capture_default_str()
      ->check(CLI::IsMember({"sweep", "static"}));
  app.add_option("--phi-deg", phi_deg, "static shape: bending plane")->capture_default_str();
  app.add_option("--psi-deg", psi_deg, "static shape: bending angle")->capture_default_str()->check(
      CLI::Range(0.0, 180.0));
  app.add_option("--sweep-period-s", sweep_period_s, "period of psi in the sweep")->capture_default_str();
  app.add_option("--noise-uT", noise_uT, "Gaussian noise per axis, microtesla (before quantisation)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1000.0));
  app.add_option("--seed", seed, "noise seed")->capture_default_str();
  app.add_option("--lcm-url", lcm_url, "LCM provider URL for the truth (default: LCM's)");
  app.add_option("--channel-prefix", prefix, "truth goes on PREFIX + TRUTH")->capture_default_str();
  app.add_flag("--no-truth", no_truth, "do not publish the ground truth (no LCM)");
  app.add_option("--link", link, "also make this symlink to the pty (kept across --reopen-after-s)");
  app.add_option("--frames", frames, "stop after this many frames (0: run until killed)");
  app.add_option("--duration-s", duration_s, "stop after this many seconds (0: run until killed)");
  app.add_option("--reopen-after-s", reopen_after_s, "test hook: close the pty after S s and open a new one");
  app.add_option("--garbage-every", garbage_every, "test hook: random garbage bytes before every Nth frame");
  app.add_option("--bad-crc-every", bad_crc_every, "test hook: corrupt the CRC of every Nth frame");
  app.add_option("--reset-after-s", reset_after_s,
                 "test hook: the board restarts after S s (sequence, clock and settings from scratch)");
  auto* ignore = app.add_flag("--ignore-settings", ignore_settings,
                              "test hook: answer SET_SETTINGS with INFO but keep the old settings");
  app.add_flag("--refuse-settings", refuse_settings, "test hook: answer every SET_SETTINGS with ERROR BAD_SETTINGS")
      ->excludes(ignore);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::fprintf(stderr, "ballchain_sim: %s (see --help)\n", e.what());
    return 2;
  }
  if (!ballchain::lcm::Channels::prefix_fits(prefix)) {
    std::fprintf(stderr, "ballchain_sim: --channel-prefix: at most %zu characters (LCM channel names are <= 63)\n",
                 ballchain::lcm::Channels::kMaxPrefixLength);
    return 2;
  }
  ballchain::Setup setup;
  try {
    setup = ballchain::load_setup(setup_path);
  } catch (const ballchain::SetupError& e) {
    std::fprintf(stderr, "ballchain_sim: %s\n", e.what());
    return 2;
  }
  if (setup.num_sensors() > static_cast<int>(BALLCHAIN_WIRE_MAX_SENSORS)) {
    std::fprintf(stderr, "ballchain_sim: %s: %d sensors, a frame carries at most %u\n", setup_path.c_str(),
                 setup.num_sensors(), BALLCHAIN_WIRE_MAX_SENSORS);
    return 2;
  }
  const ballchain::FieldModel model(rig_model(setup));
  const ballchain::lcm::Channels channels(prefix);
  std::unique_ptr<::lcm::LCM> lcm;
  if (!no_truth) {
    lcm = std::make_unique<::lcm::LCM>(lcm_url);
    if (!lcm->good()) {
      std::fprintf(stderr, "ballchain_sim: cannot start LCM on '%s'; running without ground truth "
                           "(see docs/host.md)\n", lcm_url.c_str());
      lcm.reset();
    }
  }

  ballchain::lcm::on_stop_signals(on_signal);
  std::signal(SIGPIPE, SIG_IGN);

  Pty pty;
  std::string error;
  if (!pty.open_pty(&error)) {
    std::fprintf(stderr, "ballchain_sim: %s\n", error.c_str());
    return 1;
  }
  if (!update_link(link, pty.path)) return 1;
  std::printf("pty: %s\n", pty.path.c_str());
  std::fflush(stdout);

  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_uT * 1e-6);
  std::uniform_int_distribution<int> byte_dist(0, 255), garbage_len(1, 24);
  const double period_s = 1.0 / rate_hz;
  const std::int64_t period_ns = static_cast<std::int64_t>(1e9 / rate_hz);
  const std::int64_t start_ns = steady_ns();
  std::int64_t board_start_ns = start_ns;  // the board's micros() counts from here (restarts on --reset-after-s)
  std::int64_t next_ns = start_ns, next_info_ns = start_ns;
  bool reopened = reopen_after_s <= 0, reset_done = reset_after_s <= 0;
  bool info_requested = true;
  std::vector<std::uint8_t> pending;  // bytes the pty did not take yet
  pending.reserve(1 << 16);
  std::uint64_t seq = 0, frames_sent = 0, dropped = 0, settings_commands = 0, settings_refused = 0;
  const int m = setup.num_sensors();
  std::vector<SimSensor> sensors(m);
  auto reset_sensors = [&] {
    for (int j = 0; j < m; ++j) {
      sensors[j] = SimSensor{};
      sensors[j].address = static_cast<std::uint8_t>(setup.sensors[j].i2c_address);
    }
  };
  reset_sensors();
  // The end of sensor j's conversion, before the frame closes: the sensors
  // are read one after another, the last just before the close.
  const std::int64_t read_step_us = std::min<std::int64_t>(25, static_cast<std::int64_t>(period_s * 1e6 / (2 * m)));
  ballchain_wire_data_t data{};
  data.num_sensors = static_cast<std::uint8_t>(m);
  Eigen::VectorXd q(setup.num_channels());
  std::uint8_t payload[BALLCHAIN_WIRE_MAX_PAYLOAD], frame[BALLCHAIN_WIRE_MAX_FRAME], rx[256];
  std::uint8_t cmd_buffer[16];
  ballchain_wire_decoder_t cmd_decoder;
  ballchain_wire_decoder_init(&cmd_decoder, cmd_buffer, sizeof cmd_buffer);

  auto queue = [&](const std::uint8_t* bytes, std::size_t n) {
    if (pending.size() + n > (1u << 20)) {  // 1 MB: the reader is gone or stalled for seconds
      ++dropped;
      return;
    }
    pending.insert(pending.end(), bytes, bytes + n);
  };
  auto board_utime = [&](std::int64_t now_ns) { return static_cast<std::uint32_t>((now_ns - board_start_ns) / 1000); };
  auto send_error = [&](std::uint8_t address, std::uint8_t code, std::uint8_t detail, std::int64_t now_ns) {
    ballchain_wire_error_t e{};
    e.seq = static_cast<std::uint32_t>(seq);
    e.board_utime = board_utime(now_ns);
    e.address = address;
    e.code = code;
    e.detail = detail;
    const std::size_t len = ballchain_wire_pack_error(&e, payload, sizeof payload);
    const std::size_t size = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_ERROR, payload, len, frame, sizeof frame);
    queue(frame, size);
  };
  auto send_info = [&](std::int64_t now_ns) {
    ballchain_wire_info_t info{};
    info.fw_major = 0;
    info.fw_minor = 2;
    info.fw_patch = 0;
    info.protocol_version = BALLCHAIN_WIRE_VERSION;
    info.uart_baud = 1000000;
    info.i2c_khz = 400;
    info.board_utime = board_utime(now_ns);
    info.num_sensors = data.num_sensors;
    int longest_us = 0;
    for (int j = 0; j < m; ++j) {
      ballchain_wire_info_sensor_t& s = info.sensors[j];
      const SimSensor& x = sensors[j];
      s.address = x.address;
      s.status = BALLCHAIN_SENSOR_OK;
      put_settings(s, x);
      s.period_us = static_cast<std::uint16_t>(std::min(65535, x.period_us()));
      longest_us = std::max(longest_us, x.period_us());
    }
    info.conversion_us = static_cast<std::uint16_t>(std::min(65535, longest_us));
    const std::size_t len = ballchain_wire_pack_info(&info, payload, sizeof payload);
    const std::size_t size = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_INFO, payload, len, frame, sizeof frame);
    queue(frame, size);
  };
  // CMD_SET_SETTINGS: validated like the firmware; refused -> ERROR
  // BAD_SETTINGS (detail 1: an address no sensor has), accepted -> INFO.
  auto on_set_settings = [&](const std::uint8_t* p, std::size_t len, std::int64_t now_ns) {
    ++settings_commands;
    ballchain_wire_settings_t c{};
    bool known = false;
    const bool parsed = ballchain_wire_unpack_settings(p, len, &c) != 0;
    for (const SimSensor& x : sensors) known = known || c.address == 0 || x.address == c.address;
    if (!parsed || refuse_settings || !ballchain_wire_settings_allowed(&c) || !known) {
      ++settings_refused;
      std::fprintf(stderr, "ballchain_sim: SET_SETTINGS %s refused\n", describe(c).c_str());
      send_error(c.address, BALLCHAIN_ERROR_BAD_SETTINGS, known ? 0 : 1, now_ns);
      return;
    }
    if (!ignore_settings) {
      for (SimSensor& x : sensors) {
        if (c.address != 0 && x.address != c.address) continue;
        x.gain_sel = c.gain_sel;
        x.hallconf = c.hallconf;
        x.res[0] = c.res_x;
        x.res[1] = c.res_y;
        x.res[2] = c.res_z;
        x.osr = c.osr;
        x.dig_filt = c.dig_filt;
      }
    }
    std::fprintf(stderr, "ballchain_sim: SET_SETTINGS %s %s\n", describe(c).c_str(),
                 ignore_settings ? "ignored (--ignore-settings)" : "applied");
    send_info(now_ns);  // the answer: one INFO per accepted command
  };

  while (!g_stop.load()) {
    if (frames > 0 && frames_sent >= frames) break;
    const std::int64_t now_ns = steady_ns();
    const double t_s = (now_ns - start_ns) * 1e-9;
    if (duration_s > 0 && t_s >= duration_s) break;
    if (!reopened && t_s >= reopen_after_s) {  // unplug, then plug in again
      reopened = true;
      pty.close_pty();
      pending.clear();
      std::fprintf(stderr, "ballchain_sim: closed the pty (unplug); reopening in %.1f s\n", reopen_gap_s);
      ::unlink(link.c_str());
      timespec gap{static_cast<time_t>(reopen_gap_s), static_cast<long>(std::fmod(reopen_gap_s, 1.0) * 1e9)};
      nanosleep(&gap, nullptr);
      if (!pty.open_pty(&error)) {
        std::fprintf(stderr, "ballchain_sim: %s\n", error.c_str());
        return 1;
      }
      if (!update_link(link, pty.path)) return 1;
      std::printf("pty: %s\n", pty.path.c_str());
      std::fflush(stdout);
      next_ns = steady_ns();
      info_requested = true;
      continue;
    }
    if (!reset_done && t_s >= reset_after_s) {  // the board restarts (watchdog, brown-out)
      reset_done = true;
      seq = 0;
      board_start_ns = now_ns;
      reset_sensors();
      info_requested = true;
      std::fprintf(stderr, "ballchain_sim: board reset (sequence, clock and settings restart)\n");
    }
    // Host commands (QUERY_INFO, RESET_SENSORS, SET_SETTINGS).
    for (;;) {
      const ssize_t n = ::read(pty.master, rx, sizeof rx);
      if (n <= 0) break;
      for (ssize_t i = 0; i < n; ++i) {
        if (ballchain_wire_decoder_push(&cmd_decoder, rx[i]) != BALLCHAIN_WIRE_OK) continue;
        switch (cmd_decoder.type) {
          case BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO:
          case BALLCHAIN_WIRE_TYPE_CMD_RESET_SENSORS:
            info_requested = true;
            break;
          case BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS:
            on_set_settings(cmd_decoder.buffer, cmd_decoder.length, now_ns);
            break;
          default:
            break;
        }
      }
    }
    if (now_ns >= next_ns) {
      // Shape at this time.
      Eigen::Vector2d gamma;
      if (trajectory == "static") {
        gamma = ballchain::gamma_from_phi_psi(phi_deg * kPi / 180, psi_deg * kPi / 180);
      } else {
        const double psi = (150.0 * kPi / 180) * 0.5 * (1.0 - std::cos(2 * kPi * t_s / sweep_period_s));
        const double phi = 2 * kPi * t_s / (3.0 * sweep_period_s);
        gamma = ballchain::gamma_from_phi_psi(phi, psi);
      }
      model.evaluate(gamma, q);
      data.seq = static_cast<std::uint32_t>(seq);
      data.board_utime = board_utime(now_ns);
      for (int j = 0; j < m; ++j) {
        ballchain_wire_sample_t& s = data.sensors[j];
        const SimSensor& x = sensors[j];
        s.address = x.address;
        s.mlx_status = 0x22;
        put_settings(s, x);
        s.sample_utime = data.board_utime - static_cast<std::uint32_t>(read_step_us * (m - j));
        bool saturated = false;
        std::uint16_t* raw[3] = {&s.raw_x, &s.raw_y, &s.raw_z};
        for (int a = 0; a < 3; ++a) {
          const double field_T = q[3 * j + a] + setup.sensors[j].offset_T[a] + noise(rng);
          *raw[a] = to_counts(field_T, a, x, &saturated);
        }
        s.status = saturated ? BALLCHAIN_SENSOR_SATURATED : BALLCHAIN_SENSOR_OK;
      }
      const std::size_t len = ballchain_wire_pack_data(&data, payload, sizeof payload);
      std::size_t size = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_DATA, payload, len, frame, sizeof frame);
      if (garbage_every > 0 && seq % garbage_every == static_cast<std::uint64_t>(garbage_every / 2)) {
        std::uint8_t junk[32];
        const int n = garbage_len(rng);
        for (int i = 0; i < n; ++i) junk[i] = static_cast<std::uint8_t>(byte_dist(rng));
        queue(junk, n);
      }
      if (bad_crc_every > 0 && seq % bad_crc_every == static_cast<std::uint64_t>(bad_crc_every - 1)) {
        frame[size - 1] ^= 0x5A;
      }
      queue(frame, size);
      if (lcm) {
        const ballchain::shape_t truth =
            ballchain::lcm::truth_message(model, gamma, ballchain::lcm::wall_utime(), static_cast<std::int32_t>(seq));
        lcm->publish(channels.truth, &truth);
      }
      ++seq;
      ++frames_sent;
      next_ns += period_ns;
      if (now_ns - next_ns > 100 * period_ns + 100000000) next_ns = now_ns;  // far behind: skip ahead
    }
    if (info_requested || now_ns >= next_info_ns) {
      send_info(now_ns);
      info_requested = false;
      next_info_ns = now_ns + 1000000000;
    }
    // Flush what the pty takes; keep the rest for later.
    if (!pending.empty()) {
      const ssize_t w = ::write(pty.master, pending.data(), pending.size());
      if (w > 0) pending.erase(pending.begin(), pending.begin() + w);
    }
    // Sleep until the next frame (or 1 ms when bytes wait for the reader).
    const std::int64_t wake_ns = pending.empty() ? next_ns : std::min(next_ns, steady_ns() + 1000000);
    const std::int64_t sleep_ns = wake_ns - steady_ns();
    if (sleep_ns > 0) {
      pollfd pfd{pty.master, static_cast<short>(POLLIN | (pending.empty() ? 0 : POLLOUT)), 0};
      timespec ts{static_cast<time_t>(sleep_ns / 1000000000), static_cast<long>(sleep_ns % 1000000000)};
      ppoll(&pfd, 1, &ts, nullptr);
    }
  }
  if (settings_commands > 0) {
    std::fprintf(stderr, "ballchain_sim: %llu SET_SETTINGS commands (%llu refused)\n",
                 static_cast<unsigned long long>(settings_commands), static_cast<unsigned long long>(settings_refused));
  }
  std::fprintf(stderr, "ballchain_sim: stopped after %llu frames (%llu dropped: the reader did not keep up)\n",
               static_cast<unsigned long long>(frames_sent), static_cast<unsigned long long>(dropped));
  pty.close_pty();
  if (!link.empty()) ::unlink(link.c_str());
  return 0;
}
