// SPDX-License-Identifier: BSD-3-Clause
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
// SET_SETTINGS), --reset-on-settings (restart instead of applying them),
// --info-claims-settings (INFO states them, the samples keep the old ones),
// --sample-utime-fault (sensor 0's sample_utime 0, or 30 min ahead), and
// --freeze-clock-after-s (micros() stops).
#include <CLI/CLI.hpp>
#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <sys/stat.h>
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
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/lcm/convert.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/trajectory.hpp"
#include "ballchain/wire.h"
#include "app_support.hpp"

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop.store(true); }

using ballchain::kPi;
using ballchain::kRadPerDeg;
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

// --link replaces only what ballchain_sim makes: a symlink to a pty (a
// stale one from an earlier run included). Anything else at that path is the
// user's: a file, a folder, a device, a link elsewhere.
bool is_pty_link(const std::string& path, std::string* target = nullptr) {
  struct stat st {};
  if (::lstat(path.c_str(), &st) != 0 || !S_ISLNK(st.st_mode)) return false;
  char buf[4096];
  const ssize_t n = ::readlink(path.c_str(), buf, sizeof buf - 1);
  if (n <= 0) return false;
  const std::string to(buf, static_cast<std::size_t>(n));
  if (target != nullptr) *target = to;
  return to.rfind("/dev/pts/", 0) == 0;
}

/// Empty when --link may be made at `link`; else the one-line reason.
std::string link_problem(const std::string& link) {
  struct stat st {};
  if (link.empty() || ::lstat(link.c_str(), &st) != 0) return "";
  if (is_pty_link(link)) return "";
  return "--link " + link + ": exists and is not a link to a pty (ballchain_sim replaces only its own links; "
         "remove it or choose another path)";
}

bool update_link(const std::string& link, const std::string& target) {
  if (link.empty()) return true;
  const std::string problem = link_problem(link);  // again: the path may have been taken since the start
  if (!problem.empty()) {
    std::fprintf(stderr, "ballchain_sim: %s\n", problem.c_str());
    return false;
  }
  // A name of its own for the new link (symlink() never replaces), renamed
  // over the old link so the path always resolves.
  const std::string tmp = link + ".tmp." + std::to_string(::getpid());
  if (::symlink(target.c_str(), tmp.c_str()) != 0) {
    std::fprintf(stderr, "ballchain_sim: %s: cannot make the symlink: %s\n", link.c_str(), std::strerror(errno));
    return false;
  }
  if (::rename(tmp.c_str(), link.c_str()) != 0) {
    std::fprintf(stderr, "ballchain_sim: %s: cannot make the symlink: %s\n", link.c_str(), std::strerror(errno));
    ::unlink(tmp.c_str());
    return false;
  }
  return true;
}

/// Removes `link` only while it is the link this run made (to `target`).
void remove_link(const std::string& link, const std::string& target) {
  std::string to;
  if (!link.empty() && is_pty_link(link, &to) && to == target) ::unlink(link.c_str());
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

constexpr const char* kProgram = "ballchain_sim";

struct Options {
  std::string setup_path, lcm_url, prefix = "BALLCHAIN_", trajectory = "sweep", link;
  double rate_hz = 500, phi_deg = 0, psi_deg = 60, noise_uT = 1.0, sweep_period_s = 10, duration_s = 0;
  double reopen_after_s = 0, reopen_gap_s = 0.3, reset_after_s = 0, freeze_clock_after_s = 0;
  std::string sample_utime_fault;
  std::uint64_t seed = 1, frames = 0;
  int garbage_every = 0, bad_crc_every = 0;
  bool no_truth = false, ignore_settings = false, refuse_settings = false, reset_on_settings = false;
  bool info_claims_settings = false;
};

void add_options(CLI::App& app, Options& o) {
  app.add_option("--setup", o.setup_path, "setup file (YAML)")->required();
  app.add_option("--rate-hz", o.rate_hz, "frames per second")->capture_default_str()->check(CLI::Range(1.0, 20000.0));
  app.add_option("--trajectory", o.trajectory, "sweep: psi 0..150 deg and back while phi turns; static")
      ->capture_default_str()
      ->check(CLI::IsMember({"sweep", "static"}));
  app.add_option("--phi-deg", o.phi_deg, "static shape: bending plane")->capture_default_str();
  app.add_option("--psi-deg", o.psi_deg, "static shape: bending angle")->capture_default_str()->check(
      CLI::Range(0.0, 180.0));
  app.add_option("--sweep-period-s", o.sweep_period_s, "period of psi in the sweep")->capture_default_str();
  app.add_option("--noise-uT", o.noise_uT, "Gaussian noise per axis, microtesla (before quantisation)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1000.0));
  app.add_option("--seed", o.seed, "noise seed")->capture_default_str();
  app.add_option("--lcm-url", o.lcm_url, "LCM provider URL for the truth (default: LCM's)");
  app.add_option("--channel-prefix", o.prefix, "truth goes on PREFIX + TRUTH")->capture_default_str();
  app.add_flag("--no-truth", o.no_truth, "do not publish the ground truth (no LCM)");
  app.add_option("--link", o.link, "also make this symlink to the pty (kept across --reopen-after-s)");
  app.add_option("--frames", o.frames, "stop after this many frames (0: run until killed)");
  app.add_option("--duration-s", o.duration_s, "stop after this many seconds (0: run until killed)");
  app.add_option("--reopen-after-s", o.reopen_after_s, "test hook: close the pty after S s and open a new one");
  app.add_option("--garbage-every", o.garbage_every, "test hook: random garbage bytes before every Nth frame");
  app.add_option("--bad-crc-every", o.bad_crc_every, "test hook: corrupt the CRC of every Nth frame");
  app.add_option("--reset-after-s", o.reset_after_s,
                 "test hook: the board restarts after S s (sequence, clock and settings from scratch)");
  auto* ignore = app.add_flag("--ignore-settings", o.ignore_settings,
                              "test hook: answer SET_SETTINGS with INFO but keep the old settings");
  auto* refuse = app.add_flag("--refuse-settings", o.refuse_settings,
                              "test hook: answer every SET_SETTINGS with ERROR BAD_SETTINGS")
                     ->excludes(ignore);
  app.add_flag("--reset-on-settings", o.reset_on_settings,
               "test hook: the board restarts on every SET_SETTINGS instead of applying it")
      ->excludes(ignore)
      ->excludes(refuse);
  app.add_flag("--info-claims-settings", o.info_claims_settings,
               "test hook: INFO states the settings of SET_SETTINGS, the samples keep (and carry) the old ones")
      ->excludes(ignore);
  app.add_option("--sample-utime-fault", o.sample_utime_fault,
                 "test hook: sensor 0's sample_utime is 0 (zero) or 30 min after the frame (future)")
      ->check(CLI::IsMember({"zero", "future"}));
  app.add_option("--freeze-clock-after-s", o.freeze_clock_after_s,
                 "test hook: the board's micros() stops after S s (frames go on)");
}

/// LCM for the ground truth, or null (--no-truth, or LCM cannot start).
std::unique_ptr<::lcm::LCM> start_truth_lcm(const Options& o) {
  if (o.no_truth) return nullptr;
  auto lcm = std::make_unique<::lcm::LCM>(o.lcm_url);
  if (!lcm->good()) {
    std::fprintf(stderr, "ballchain_sim: cannot start LCM on '%s'; running without ground truth "
                         "(see docs/host.md)\n", o.lcm_url.c_str());
    return nullptr;
  }
  return lcm;
}

/// A new pty, --link pointed at it and "pty: PATH" on stdout: at start and
/// after each --reopen-after-s. False (reported) when any step fails.
bool open_and_announce(Pty& pty, const std::string& link) {
  std::string error;
  if (!pty.open_pty(&error)) {
    std::fprintf(stderr, "ballchain_sim: %s\n", error.c_str());
    return false;
  }
  if (!update_link(link, pty.path)) return false;
  std::printf("pty: %s\n", pty.path.c_str());
  std::fflush(stdout);
  return true;
}

/// The simulated board: its sensors' settings, clock and sequence, the
/// bytes waiting for the reader, and the host commands it answers.
class Board {
 public:
  Board(const Options& o, const ballchain::Setup& setup, std::unique_ptr<::lcm::LCM> lcm)
      : o_(o),
        setup_(setup),
        model_(rig_model(setup)),
        channels_(o.prefix),
        lcm_(std::move(lcm)),
        rng_(o.seed),
        noise_(0.0, o.noise_uT * 1e-6),
        m_(setup.num_sensors()),
        sensors_(m_),
        period_ns_(static_cast<std::int64_t>(1e9 / o.rate_hz)),
        // The end of sensor j's conversion, before the frame closes: the
        // sensors are read one after another, the last just before the close.
        read_step_us_(std::min<std::int64_t>(25, static_cast<std::int64_t>(1.0 / o.rate_hz * 1e6 / (2 * m_)))),
        q_(setup.num_channels()) {
    pending_.reserve(1 << 16);
    reset_sensors();
    data_.num_sensors = static_cast<std::uint8_t>(m_);
    ballchain_wire_decoder_init(&cmd_decoder_, cmd_buffer_, sizeof cmd_buffer_);
  }

  /// Runs until a stop signal, --frames or --duration-s; false (reported)
  /// when the pty cannot be reopened.
  bool run(Pty& pty);
  /// The summary on stderr at the end.
  void report() const;

 private:
  void reset_sensors();
  void queue(const std::uint8_t* bytes, std::size_t n);
  std::uint32_t board_utime(std::int64_t now_ns) const {
    if (freeze_ns_ > 0) now_ns = std::min(now_ns, freeze_ns_);
    // (A frame due just before a restart is stamped at the restart.)
    return static_cast<std::uint32_t>(std::max<std::int64_t>(0, now_ns - board_start_ns_) / 1000);
  }
  void restart(std::int64_t now_ns);
  void send(std::uint8_t type, std::size_t payload_length);
  void send_error(std::uint8_t address, std::uint8_t code, std::uint8_t detail, std::int64_t now_ns);
  void send_info(std::int64_t now_ns);
  void on_set_settings(const std::uint8_t* p, std::size_t len, std::int64_t now_ns);
  void read_commands(int fd, std::int64_t now_ns);
  Eigen::Vector2d shape_at(double t_s) const;
  void send_frame(std::int64_t now_ns, double t_s);
  bool unplug_and_replug(Pty& pty);
  void flush_and_sleep(int fd);

  const Options& o_;
  const ballchain::Setup& setup_;
  const ballchain::CcFieldModel model_;
  const ballchain::lcm::Channels channels_;
  std::unique_ptr<::lcm::LCM> lcm_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> noise_;
  std::uniform_int_distribution<int> byte_dist_{0, 255}, garbage_len_{1, 24};
  const int m_;
  std::vector<SimSensor> sensors_;
  const std::int64_t period_ns_;
  const std::int64_t read_step_us_;
  std::int64_t board_start_ns_ = 0;  // the board's micros() counts from here (restarts on --reset-after-s)
  std::int64_t freeze_ns_ = 0;       // --freeze-clock-after-s: micros() stops here
  std::vector<SimSensor> sampled_;   // --info-claims-settings: what the samples keep
  std::int64_t next_ns_ = 0, next_info_ns_ = 0;
  bool info_requested_ = true;
  std::vector<std::uint8_t> pending_;  // bytes the pty did not take yet
  std::uint64_t seq_ = 0, frames_sent_ = 0, dropped_ = 0, settings_commands_ = 0, settings_refused_ = 0;
  ballchain_wire_data_t data_{};
  Eigen::VectorXd q_;
  std::uint8_t payload_[BALLCHAIN_WIRE_MAX_PAYLOAD], frame_[BALLCHAIN_WIRE_MAX_FRAME], rx_[256];
  std::uint8_t cmd_buffer_[16];
  ballchain_wire_decoder_t cmd_decoder_;
};

void Board::reset_sensors() {
  for (int j = 0; j < m_; ++j) {
    sensors_[j] = SimSensor{};
    sensors_[j].address = static_cast<std::uint8_t>(setup_.sensors[j].i2c_address);
  }
  sampled_ = sensors_;
}

// The board restarts (watchdog, brown-out): sequence, clock and settings
// from scratch.
void Board::restart(std::int64_t now_ns) {
  seq_ = 0;
  board_start_ns_ = now_ns;
  reset_sensors();
  info_requested_ = true;
  std::fprintf(stderr, "ballchain_sim: board reset (sequence, clock and settings restart)\n");
}

void Board::queue(const std::uint8_t* bytes, std::size_t n) {
  if (pending_.size() + n > (1u << 20)) {  // 1 MB: the reader is gone or stalled for seconds
    ++dropped_;
    return;
  }
  pending_.insert(pending_.end(), bytes, bytes + n);
}

// Frames payload_[0, payload_length) as `type` and queues it.
void Board::send(std::uint8_t type, std::size_t payload_length) {
  const std::size_t size = ballchain_wire_encode(type, payload_, payload_length, frame_, sizeof frame_);
  queue(frame_, size);
}

void Board::send_error(std::uint8_t address, std::uint8_t code, std::uint8_t detail, std::int64_t now_ns) {
  ballchain_wire_error_t e{};
  e.seq = static_cast<std::uint32_t>(seq_);
  e.board_utime = board_utime(now_ns);
  e.address = address;
  e.code = code;
  e.detail = detail;
  send(BALLCHAIN_WIRE_TYPE_ERROR, ballchain_wire_pack_error(&e, payload_, sizeof payload_));
}

void Board::send_info(std::int64_t now_ns) {
  ballchain_wire_info_t info{};
  info.fw_major = 0;
  info.fw_minor = 2;
  info.fw_patch = 0;
  info.protocol_version = BALLCHAIN_WIRE_VERSION;
  info.uart_baud = 1000000;
  info.i2c_khz = 400;
  info.board_utime = board_utime(now_ns);
  info.num_sensors = data_.num_sensors;
  int longest_us = 0;
  for (int j = 0; j < m_; ++j) {
    ballchain_wire_info_sensor_t& s = info.sensors[j];
    const SimSensor& x = sensors_[j];
    s.address = x.address;
    s.status = BALLCHAIN_SENSOR_OK;
    put_settings(s, x);
    s.period_us = static_cast<std::uint16_t>(std::min(65535, x.period_us()));
    longest_us = std::max(longest_us, x.period_us());
  }
  info.conversion_us = static_cast<std::uint16_t>(std::min(65535, longest_us));
  send(BALLCHAIN_WIRE_TYPE_INFO, ballchain_wire_pack_info(&info, payload_, sizeof payload_));
}

// CMD_SET_SETTINGS: validated like the firmware; refused -> ERROR
// BAD_SETTINGS (detail 1: an address no sensor has), accepted -> INFO.
void Board::on_set_settings(const std::uint8_t* p, std::size_t len, std::int64_t now_ns) {
  ++settings_commands_;
  ballchain_wire_settings_t c{};
  bool known = false;
  const bool parsed = ballchain_wire_unpack_settings(p, len, &c) != 0;
  for (const SimSensor& x : sensors_) known = known || c.address == 0 || x.address == c.address;
  if (!parsed || o_.refuse_settings || !ballchain_wire_settings_allowed(&c) || !known) {
    ++settings_refused_;
    std::fprintf(stderr, "ballchain_sim: SET_SETTINGS %s refused\n", describe(c).c_str());
    send_error(c.address, BALLCHAIN_ERROR_BAD_SETTINGS, known ? 0 : 1, now_ns);
    return;
  }
  if (o_.reset_on_settings) {
    std::fprintf(stderr, "ballchain_sim: SET_SETTINGS %s: restarting (--reset-on-settings)\n", describe(c).c_str());
    restart(now_ns);
    return;
  }
  if (!o_.ignore_settings) {
    for (SimSensor& x : sensors_) {
      if (c.address != 0 && x.address != c.address) continue;
      x.gain_sel = c.gain_sel;
      x.hallconf = c.hallconf;
      x.res[0] = c.res_x;
      x.res[1] = c.res_y;
      x.res[2] = c.res_z;
      x.osr = c.osr;
      x.dig_filt = c.dig_filt;
    }
    if (!o_.info_claims_settings) sampled_ = sensors_;
  }
  std::fprintf(stderr, "ballchain_sim: SET_SETTINGS %s %s\n", describe(c).c_str(),
               o_.ignore_settings ? "ignored (--ignore-settings)" : "applied");
  send_info(now_ns);  // the answer: one INFO per accepted command
}

// Host commands (QUERY_INFO, RESET_SENSORS, SET_SETTINGS).
void Board::read_commands(int fd, std::int64_t now_ns) {
  for (;;) {
    const ssize_t n = ::read(fd, rx_, sizeof rx_);
    if (n <= 0) break;
    for (ssize_t i = 0; i < n; ++i) {
      if (ballchain_wire_decoder_push(&cmd_decoder_, rx_[i]) != BALLCHAIN_WIRE_OK) continue;
      switch (cmd_decoder_.type) {
        case BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO:
        case BALLCHAIN_WIRE_TYPE_CMD_RESET_SENSORS:
          info_requested_ = true;
          break;
        case BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS:
          on_set_settings(cmd_decoder_.buffer, cmd_decoder_.length, now_ns);
          break;
        default:
          break;
      }
    }
  }
}

Eigen::Vector2d Board::shape_at(double t_s) const {
  if (o_.trajectory == "static") {
    return ballchain::gamma_from_phi_psi(o_.phi_deg * ballchain::kRadPerDeg, o_.psi_deg * ballchain::kRadPerDeg);
  }
  return ballchain::sweep_gamma(t_s, o_.sweep_period_s);
}

// One DATA frame of the shape at t_s (with the test hooks' garbage and bad
// CRCs), and its truth on LCM.
void Board::send_frame(std::int64_t now_ns, double t_s) {
  const Eigen::Vector2d gamma = shape_at(t_s);
  model_.evaluate(gamma, q_);
  data_.seq = static_cast<std::uint32_t>(seq_);
  data_.board_utime = board_utime(now_ns);
  for (int j = 0; j < m_; ++j) {
    ballchain_wire_sample_t& s = data_.sensors[j];
    const SimSensor& x = sampled_[j];
    s.address = x.address;
    s.mlx_status = 0x22;
    put_settings(s, x);
    s.sample_utime = data_.board_utime - static_cast<std::uint32_t>(read_step_us_ * (m_ - j));
    if (j == 0 && !o_.sample_utime_fault.empty()) {
      s.sample_utime = o_.sample_utime_fault == "zero" ? 0u : data_.board_utime + 1800u * 1000000u;
    }
    bool saturated = false;
    std::uint16_t* raw[3] = {&s.raw_x, &s.raw_y, &s.raw_z};
    for (int a = 0; a < 3; ++a) {
      const double field_T = q_[3 * j + a] + setup_.sensors[j].offset_T[a] + noise_(rng_);
      *raw[a] = to_counts(field_T, a, x, &saturated);
    }
    s.status = saturated ? BALLCHAIN_SENSOR_SATURATED : BALLCHAIN_SENSOR_OK;
  }
  const std::size_t len = ballchain_wire_pack_data(&data_, payload_, sizeof payload_);
  const std::size_t size = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_DATA, payload_, len, frame_, sizeof frame_);
  const int garbage_every = o_.garbage_every, bad_crc_every = o_.bad_crc_every;
  if (garbage_every > 0 && seq_ % garbage_every == static_cast<std::uint64_t>(garbage_every / 2)) {
    std::uint8_t junk[32];
    const int n = garbage_len_(rng_);
    for (int i = 0; i < n; ++i) junk[i] = static_cast<std::uint8_t>(byte_dist_(rng_));
    queue(junk, n);
  }
  if (bad_crc_every > 0 && seq_ % bad_crc_every == static_cast<std::uint64_t>(bad_crc_every - 1)) {
    frame_[size - 1] ^= 0x5A;
  }
  queue(frame_, size);
  if (lcm_) {
    const ballchain::shape_t truth =
        ballchain::lcm::truth_message(model_, gamma, ballchain::lcm::wall_utime(), static_cast<std::int32_t>(seq_));
    lcm_->publish(channels_.truth, &truth);
  }
  ++seq_;
  ++frames_sent_;
}

// --reopen-after-s: unplug (close the pty, drop the link), wait, plug in
// again on a new pty.
bool Board::unplug_and_replug(Pty& pty) {
  pty.close_pty();
  pending_.clear();
  std::fprintf(stderr, "ballchain_sim: closed the pty (unplug); reopening in %.1f s\n", o_.reopen_gap_s);
  remove_link(o_.link, pty.path);
  timespec gap{static_cast<time_t>(o_.reopen_gap_s), static_cast<long>(std::fmod(o_.reopen_gap_s, 1.0) * 1e9)};
  nanosleep(&gap, nullptr);
  if (!open_and_announce(pty, o_.link)) return false;
  next_ns_ = steady_ns();
  info_requested_ = true;
  return true;
}

// Flushes what the pty takes (keeps the rest for later), then sleeps until
// the next frame (or 1 ms when bytes wait for the reader) or a command.
void Board::flush_and_sleep(int fd) {
  if (!pending_.empty()) {
    const ssize_t w = ::write(fd, pending_.data(), pending_.size());
    if (w > 0) pending_.erase(pending_.begin(), pending_.begin() + w);
  }
  const std::int64_t wake_ns = pending_.empty() ? next_ns_ : std::min(next_ns_, steady_ns() + 1000000);
  const std::int64_t sleep_ns = wake_ns - steady_ns();
  if (sleep_ns > 0) {
    pollfd pfd{fd, static_cast<short>(POLLIN | (pending_.empty() ? 0 : POLLOUT)), 0};
    timespec ts{static_cast<time_t>(sleep_ns / 1000000000), static_cast<long>(sleep_ns % 1000000000)};
    ppoll(&pfd, 1, &ts, nullptr);
  }
}

bool Board::run(Pty& pty) {
  const std::int64_t start_ns = steady_ns();
  board_start_ns_ = next_ns_ = next_info_ns_ = start_ns;
  bool reopened = o_.reopen_after_s <= 0, reset_done = o_.reset_after_s <= 0;
  while (!g_stop.load()) {
    if (o_.frames > 0 && frames_sent_ >= o_.frames) break;
    const std::int64_t now_ns = steady_ns();
    const double t_s = (now_ns - start_ns) * 1e-9;
    if (o_.duration_s > 0 && t_s >= o_.duration_s) break;
    if (!reopened && t_s >= o_.reopen_after_s) {
      reopened = true;
      if (!unplug_and_replug(pty)) return false;
      continue;
    }
    if (!reset_done && t_s >= o_.reset_after_s) {
      reset_done = true;
      restart(now_ns);
    }
    if (freeze_ns_ == 0 && o_.freeze_clock_after_s > 0 && t_s >= o_.freeze_clock_after_s) {
      freeze_ns_ = now_ns;
      std::fprintf(stderr, "ballchain_sim: the board clock stops (--freeze-clock-after-s)\n");
    }
    read_commands(pty.master, now_ns);
    if (now_ns >= next_ns_) {
      // Stamped (board clock, truth) when it was due, not when a loaded host
      // got to send it: a board's frames are a conversion period apart on its
      // clock however late they reach the host (catching up, two frames sent
      // microseconds apart would otherwise read as a stalled clock).
      send_frame(next_ns_, (next_ns_ - start_ns) * 1e-9);
      next_ns_ += period_ns_;
      if (now_ns - next_ns_ > 100 * period_ns_ + 100000000) next_ns_ = now_ns;  // far behind: skip ahead
    }
    if (info_requested_ || now_ns >= next_info_ns_) {
      send_info(now_ns);
      info_requested_ = false;
      next_info_ns_ = now_ns + 1000000000;
    }
    flush_and_sleep(pty.master);
  }
  return true;
}

void Board::report() const {
  if (settings_commands_ > 0) {
    std::fprintf(stderr, "ballchain_sim: %llu SET_SETTINGS commands (%llu refused)\n",
                 static_cast<unsigned long long>(settings_commands_),
                 static_cast<unsigned long long>(settings_refused_));
  }
  std::fprintf(stderr, "ballchain_sim: stopped after %llu frames (%llu dropped: the reader did not keep up)\n",
               static_cast<unsigned long long>(frames_sent_), static_cast<unsigned long long>(dropped_));
}

int run(int argc, char** argv) {
  namespace app = ballchain::app;
  CLI::App cli{"ballchain_sim: a simulated ballchain sensor board on a pty"};
  Options o;
  add_options(cli, o);
  if (const int code = app::parse_command_line(cli, argc, argv, kProgram); code != app::kContinue) return code;
  if (const std::string problem = link_problem(o.link); !problem.empty()) {
    std::fprintf(stderr, "ballchain_sim: %s\n", problem.c_str());
    return app::kExitUsage;
  }
  if (!ballchain::lcm::Channels::prefix_fits(o.prefix)) {
    std::fprintf(stderr, "ballchain_sim: --channel-prefix: at most %zu characters (LCM channel names are <= 63)\n",
                 ballchain::lcm::Channels::kMaxPrefixLength);
    return app::kExitUsage;
  }
  const std::optional<ballchain::Setup> setup = app::load_setup(kProgram, o.setup_path);
  if (!setup) return app::kExitUsage;
  if (setup->num_sensors() > static_cast<int>(BALLCHAIN_WIRE_MAX_SENSORS)) {
    std::fprintf(stderr, "ballchain_sim: %s: %d sensors, a frame carries at most %u\n", o.setup_path.c_str(),
                 setup->num_sensors(), BALLCHAIN_WIRE_MAX_SENSORS);
    return app::kExitUsage;
  }
  Board board(o, *setup, start_truth_lcm(o));

  ballchain::lcm::on_stop_signals(on_signal);
  std::signal(SIGPIPE, SIG_IGN);

  Pty pty;
  if (!open_and_announce(pty, o.link) || !board.run(pty)) {
    remove_link(o.link, pty.path);
    return app::kExitRuntime;
  }
  board.report();
  pty.close_pty();
  remove_link(o.link, pty.path);
  return app::kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  return ballchain::app::run_guarded(kProgram, [&] { return run(argc, argv); });
}
