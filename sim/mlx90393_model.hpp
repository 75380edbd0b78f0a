// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Mlx90393Model: a simulated Melexis MLX90393 as an I2C slave, driven by bus
// events (start, byte written, byte read, stop) with the emulated time at
// which each happens on the bus. Independent of simavr, so the host driver
// and model tests use it behind a fake bus too.
//
// Datasheet behaviour: commands EX, RT, SB, SW, SM, RM, RR, WR, HR, HS with
// their status bytes; registers 0x00..0x3F (reg 0 GAIN_SEL, HALLCONF; reg 1
// BURST_SEL, BURST_DATA_RATE; reg 2 RES_XYZ, OSR, DIG_FILT, OSR2) applied to
// the counts and to the timing; the reply to a command is kept across
// STOP/START until it is read.
//
// Timing (constants and their sources in mlx90393_model.cpp): a command is
// executed at the STOP (or repeated START) that ends its write transaction.
// A conversion, single (SM) or one of a burst (SB), takes the whole sequence
//   T_seq = T_STBY + T_ACTIVE + m * T_CONVM [+ T_CONVT] + T_CONV_END
//   T_CONVM = 67 + 64 * 2^OSR * (2 + 2^DIG_FILT) us per magnetic axis,
//   T_CONVT = 67 + 192 * 2^OSR2 us when T is selected,
// with T_STBY 220 us, T_ACTIVE 360 us, T_CONV_END 100 us (XYZ at OSR 0,
// DIG_FILT 2: 220 + 360 + 3 * 451 + 100 = 2033 us). Every conversion samples
// the field (and the noise) at its own end time.
//  - Single mode: RM before the end of the conversion answers ERROR (0x10)
//    and no data, and is a protocol error; SM while a measurement is pending
//    (started and not yet read, finished or not) is rejected (ERROR, counted).
//  - Burst mode (SB 0x10|zyxt; zyxt = 0 takes BURST_SEL, reg 1 bits 9:6):
//    conversion k (k = 0, 1, ...) ends at t_SB + T_seq + k * period, with
//    period = T_seq + BURST_DATA_RATE (reg 1 bits 5:0) * 20 ms. The model's
//    reading of data-ready: RM returns the newest completed conversion if
//    one completed since the last successful RM, otherwise ERROR and no
//    data. Polling is legitimate in burst mode, so an RM without new data
//    is counted (burst_rm_without_data()) but is NOT a protocol error. EX
//    (and RT) leave burst mode. Settings are taken when SB/SM executes.
//  - "No data": the reply has the ERROR bit, D1:D0 = 0, and as many 0x00
//    bytes as the words asked for (a master reading the full length gets
//    zeros, not a protocol error).
// Counts: sensitivity from the datasheet table (HALLCONF 0xC) times 2^RES;
// saturation clamps at -32768..32767 for RES 0/1, 0..65535 (offset 32768)
// for RES 2, 0..32767 (offset 16384) for RES 3.
// Noise: none by default; set_noise_T() adds a fixed sigma; with
// set_datasheet_noise(true) each conversion gets Gaussian noise with the
// datasheet's RMS figure for the (DIG_FILT, OSR) in force (see
// datasheet_noise_uT()).
//
// Protocol-error checks: every deviation from what a correct master does
// (unknown command, wrong byte count, read without a pending reply, read
// past the reply, command before the reset time is over, RM before the end
// of a single conversion or without a measurement, SM/SB while another
// measurement or mode is running, SM/SB with an illegal OSR/DIG_FILT pair,
// a reply left unread) is counted and described in protocol_errors().
#include <array>
#include <cstdint>
#include <deque>
#include <functional>
#include <random>
#include <string>
#include <vector>

namespace ballchain::sim {

class Mlx90393Model {
 public:
  /// Field at the sensor, in its own frame, tesla, at time t_s.
  using FieldSource = std::function<std::array<double, 3>(double t_s)>;

  /// One conversion handed to the master by a successful RM.
  struct Delivery {
    double t_read_s = 0;      ///< when the RM command executed (STOP of its write)
    double t_start_s = 0;     ///< when the sequence started (SM, or SB for the first of a burst)
    double t_end_s = 0;       ///< end of this conversion (the field and noise are sampled here)
    bool burst = false;
    uint64_t index = 0;       ///< conversion number within its burst (0 for single)
    uint8_t zyxt = 0;         ///< axes read
    uint8_t osr = 0, dig_filt = 0;
    std::array<double, 3> field_T{};   ///< noise-free field at t_end_s
    std::array<uint16_t, 3> words{};   ///< x, y, z words as sent
  };

  /// One bus event as the device saw it (only with set_event_log(true)).
  struct Event {
    enum Kind : uint8_t { kStart, kWrite, kRead, kStop };
    Kind kind;
    double t_s;
    uint8_t byte;  ///< address byte for kStart, data otherwise
  };

  explicit Mlx90393Model(uint8_t address, uint32_t seed = 1);

  uint8_t address() const { return address_; }
  void set_field_source(FieldSource f) { field_ = std::move(f); }
  /// Fixed Gaussian noise on every axis of every conversion, tesla (sigma).
  /// Ignored while set_datasheet_noise(true).
  void set_noise_T(double sigma_T) { noise_T_ = sigma_T; }
  /// Gaussian noise with the datasheet's sigma for the settings in force.
  void set_datasheet_noise(bool on) { datasheet_noise_ = on; }
  bool datasheet_noise() const { return datasheet_noise_; }
  /// Absent: the address is not acknowledged. Coming back is a power-up
  /// (registers to defaults, reset flag set, 1.5 ms before the first
  /// command).
  void set_present(bool present, double t_s = 0.0);
  bool present() const { return present_; }
  /// Faults a real part can have, for the tests of the master's checks: RT
  /// never sets the RS bit; writes to register `reg` are ignored (its
  /// read-back then differs from what was written).
  void set_fault_no_reset_flag(bool on) { fault_no_reset_flag_ = on; }
  void set_fault_write_ignored(int reg) { fault_write_ignored_reg_ = reg; }
  /// Sets a register as a previous user left it (power-up values otherwise).
  void poke_register(uint8_t r, uint16_t value) { regs_[r & 0x3F] = value; }

  // ---- bus events ----
  /// START (or repeated START) with this device's address; returns ACK.
  bool on_start(bool read, double t_s);
  /// A byte written by the master; returns ACK.
  bool on_write(uint8_t byte, double t_s);
  /// A byte read by the master.
  uint8_t on_read(double t_s);
  /// STOP, or the end of this device's transaction (another address).
  void on_stop(double t_s);

  // ---- datasheet numbers ----
  /// Whole sequence of one conversion of `zyxt` (T_STBY + T_ACTIVE + m *
  /// T_CONVM [+ T_CONVT] + T_CONV_END), seconds.
  static double sequence_time_s(uint8_t zyxt, int osr, int dig_filt, int osr2);
  /// The same at the current register settings.
  double conversion_time_s(uint8_t zyxt) const;
  /// Burst period at the current settings: sequence + BURST_DATA_RATE * 20 ms.
  double burst_period_s(uint8_t zyxt) const;
  /// Sensitivity in uT/LSB (datasheet table, HALLCONF 0xC; 0 otherwise).
  static double sensitivity_uT(int axis, int gain_sel, int res, int hallconf);
  /// Datasheet RMS noise at GAIN_SEL 7, uT: {x and y, z} for DIG_FILT 0..7,
  /// OSR 0..3 (read off the datasheet's noise figures; their HALLCONF is not
  /// stated). The same uT figure is used at every GAIN_SEL and RES.
  static std::array<double, 2> datasheet_noise_uT(int dig_filt, int osr);

  // ---- inspection ----
  uint16_t reg(uint8_t r) const { return regs_[r & 0x3F]; }
  bool in_burst() const { return mode_ == Mode::kBurst; }
  const std::vector<std::string>& protocol_errors() const { return errors_; }
  /// Conversions completed, as of the last bus event (or update()).
  uint64_t conversions() const { return conversions_; }
  /// Successful RMs.
  uint64_t reads() const { return reads_; }
  /// SMs rejected (measurement pending, burst/wake-on-change, illegal).
  uint64_t rejected_sm() const { return rejected_sm_; }
  /// RMs before the end of a single conversion (protocol errors).
  uint64_t early_rm() const { return early_rm_; }
  /// RMs in burst mode with no new conversion (ERROR, not protocol errors).
  uint64_t burst_rm_without_data() const { return burst_rm_no_data_; }
  /// End time of the newest completed conversion (< 0: none yet).
  double last_conversion_end_s() const { return last_conversion_end_s_; }
  /// Brings the conversion bookkeeping to time t_s without a bus event.
  void update(double t_s);
  /// Every successful RM, oldest first (the newest kMaxDeliveries).
  const std::deque<Delivery>& deliveries() const { return deliveries_; }
  static constexpr size_t kMaxDeliveries = 1u << 16;
  /// Bus events seen (start with address, bytes, stop), if enabled.
  void set_event_log(bool on) { log_events_ = on; }
  const std::vector<Event>& events() const { return events_; }
  /// The field and counts of the newest completed conversion (x, y, z).
  std::array<double, 3> last_field_T() const { return last_field_T_; }
  std::array<uint16_t, 3> last_words() const { return last_words_; }

 private:
  enum class Mode { kIdle, kSingle, kBurst, kWakeOnChange };
  struct Conversion {  // settings captured when SM/SB executed
    uint8_t zyxt = 0;
    int osr = 0, dig_filt = 0, gain = 7, hallconf = 0xC;
    std::array<int, 3> res{};
  };
  void power_up(double t_s);
  void execute(double t_s);
  /// One method per command of execute(); each sets the reply.
  bool expect_length(size_t n, double t_s);
  void command_exit(uint8_t zyxt, double t_s);
  bool command_reset(uint8_t zyxt, double t_s);
  void command_start_burst(uint8_t zyxt, double t_s);
  void command_start_wake_on_change(double t_s);
  void command_start_single(uint8_t zyxt, double t_s);
  bool measurement_ready(uint8_t zyxt, double t_s, Delivery* d);
  void command_read_measurement(uint8_t zyxt, double t_s);
  void command_read_register(uint8_t zyxt, double t_s);
  void command_write_register(uint8_t zyxt, double t_s);
  void error(const std::string& what, double t_s);
  void reply_status(uint8_t extra);
  void reply_no_data(uint8_t zyxt);
  void reply_data(uint8_t zyxt, const Delivery& d);
  uint8_t status_bits() const;
  uint16_t to_word(double field_T, int axis, const Conversion& c) const;
  bool config_legal() const;
  Conversion capture(uint8_t zyxt) const;
  /// Field + noise at t_end quantised with `c`: fills last_*.
  void convert(double t_end_s, const Conversion& c);
  void log(Event::Kind k, double t, uint8_t b);

  uint8_t address_;
  bool present_ = true;
  FieldSource field_;
  double noise_T_ = 0.0;
  bool datasheet_noise_ = false;
  std::mt19937 rng_;
  std::array<uint16_t, 64> regs_{};

  // transaction state
  bool in_write_ = false;
  bool in_read_ = false;
  std::array<uint8_t, 8> cmd_{};
  size_t cmd_len_ = 0;
  bool cmd_overflow_ = false;
  std::array<uint8_t, 9> reply_{};
  size_t reply_len_ = 0;
  size_t reply_pos_ = 0;
  bool reply_pending_ = false;

  // device state
  Mode mode_ = Mode::kIdle;
  bool reset_flag_ = true;
  bool fault_no_reset_flag_ = false;
  int fault_write_ignored_reg_ = -1;
  double reset_done_s_ = 0.0;
  Conversion conv_;            // settings of the single measurement / burst in force
  // single measurement
  bool sm_pending_ = false;    // started, not yet read
  bool sm_converted_ = false;  // its conversion has completed (data in last_*)
  double sm_start_s_ = 0.0;
  double sm_end_s_ = 0.0;
  // burst
  double burst_start_s_ = 0.0;
  double burst_first_end_s_ = 0.0;
  double burst_period_s_ = 0.0;
  int64_t burst_done_k_ = -1;  // newest completed conversion index
  int64_t burst_read_k_ = -1;  // newest delivered conversion index
  // newest completed conversion
  double last_conversion_end_s_ = -1.0;
  std::array<double, 3> last_field_T_{};
  std::array<uint16_t, 3> last_words_{};
  std::array<uint16_t, 4> data_words_{};  // T, X, Y, Z
  uint64_t conversions_ = 0;
  uint64_t reads_ = 0;
  uint64_t rejected_sm_ = 0;
  uint64_t early_rm_ = 0;
  uint64_t burst_rm_no_data_ = 0;
  std::deque<Delivery> deliveries_;
  bool log_events_ = false;
  std::vector<Event> events_;
  std::vector<std::string> errors_;
};

}  // namespace ballchain::sim
