// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// SimavrBoard: the real firmware ELF running in simavr (ATmega328P, 16 MHz)
// with simulated MLX90393s on its TWI bus and its UART as a byte callback.
// Single-threaded: the emulator advances only inside run_until(). Throws
// std::runtime_error at construction when the ELF cannot be loaded.
//
// The TWI master is emulated here, not by simavr 1.6 (whose TWI takes 1 us
// per "TWI cycle" and no time for a START): the board takes over TWCR, TWDR
// and TWSR and runs the ATmega328P master state machine (status codes 0x08,
// 0x10, 0x18, 0x20, 0x28, 0x30, 0x40, 0x48, 0x50, 0x58, 0xF8; TWINT raised
// through simavr's TWI vector, 24). Every operation takes the bus time of
// the SCL frequency f = F_CPU / (16 + 2 * TWBR * 4^TWPS), read from the
// registers when the operation starts: START (or repeated START) 1 bit
// time, each address or data byte 9 (8 bits + ACK), STOP 1 (TWSTO reads 1
// until then, as Wire's twi_stop() busy-waits for). At 400 kHz: 2.5 us per
// bit, 22.5 us per byte. The sensors see each event at the emulated time it
// ends on the bus: the address (on_start) and each byte at the end of its
// 9th bit, the STOP (on_stop, where a command executes) at its end.
//
// Bus fault: hold_sda_low() makes a slave hold SDA low (a sensor reset in
// the middle of a byte): no TWI operation completes (TWINT never rises, as
// the master cannot make a START while SDA is low) and PC4 (SDA) reads low.
// While the TWI is off (TWEN 0) the board follows PORTC/DDRC as an
// open-drain bus with pull-ups (a line is low only while its pin is an
// output driving 0), counts the SCL pulses and the STOPs the firmware makes
// by hand, and the slave lets SDA go at the SCL falling edge that ends its
// last clock.
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "mlx90393_model.hpp"

struct avr_t;
struct avr_irq_t;
struct avr_twi_t;

namespace ballchain::sim {

class SimavrBoard {
 public:
  /// Called for every byte the firmware transmits, with the emulated time
  /// (seconds since reset) at which it left the UART.
  using UartSink = std::function<void(uint8_t byte, double t_s)>;

  /// One operation on the bus (with set_bus_log(true)).
  struct BusEvent {
    enum Kind : uint8_t { kStart, kRepeatedStart, kAddress, kWrite, kRead, kStop };
    Kind kind;
    double t_begin_s, t_end_s;
    uint8_t byte;  ///< address byte (7-bit address << 1 | R), data byte
    bool ack;      ///< address/data ACKed (for kRead: ACK sent by the master)
  };
  /// One transaction: from its START (or repeated START) to its STOP (or the
  /// next repeated START), with set_bus_log(true).
  struct BusTransaction {
    double t_start_s = 0, t_end_s = 0;
    uint8_t address = 0;  ///< 7-bit
    bool read = false;
    bool acked = false;   ///< address ACKed
    uint8_t data_bytes = 0;
    bool stopped = false; ///< ended by a STOP
  };

  SimavrBoard(const std::string& elf_path, const std::vector<uint8_t>& sensor_addresses, uint32_t seed = 1);
  ~SimavrBoard();
  SimavrBoard(const SimavrBoard&) = delete;
  SimavrBoard& operator=(const SimavrBoard&) = delete;

  int num_sensors() const { return static_cast<int>(sensors_.size()); }
  Mlx90393Model& sensor(int i) { return *sensors_[i]; }
  const Mlx90393Model& sensor(int i) const { return *sensors_[i]; }
  void set_uart_sink(UartSink sink) { sink_ = std::move(sink); }
  /// Queues bytes for the firmware's UART receiver (one every 20 us unless
  /// set_uart_rx_gap() says otherwise).
  void send_to_board(const uint8_t* data, size_t n);
  /// The time between two queued bytes on the firmware's RX line (at least
  /// one UART byte time at 1 Mbaud, 10 us): 1 / rate for a steady stream.
  void set_uart_rx_gap(double gap_s);
  /// Bytes queued by send_to_board() not yet delivered.
  size_t uart_rx_pending() const { return to_board_.size(); }

  /// Runs the CPU until emulated time t_s. False if the firmware crashed or
  /// stopped.
  bool run_until(double t_s);
  double now_s() const;

  // ---- bus timing ----
  /// SCL frequency the registers give now (F_CPU / (16 + 2 TWBR 4^TWPS)).
  double scl_hz() const;
  /// I2C bytes seen (address and data), for timing reports.
  uint64_t i2c_bytes() const { return i2c_bytes_; }
  /// Transactions (START or repeated START to STOP) so far.
  uint64_t i2c_transactions() const { return transactions_; }
  /// Total time the master owned the bus (START .. STOP) since reset, up to
  /// now: busy(t1) - busy(t0) over t1 - t0 is the bus utilisation.
  double bus_busy_s() const;
  /// Records every bus operation and transaction (off by default: the
  /// records grow by ~4000 transactions per emulated second).
  void set_bus_log(bool on) { bus_log_ = on; }
  const std::vector<BusEvent>& bus_events() const { return events_; }
  const std::vector<BusTransaction>& bus_transactions() const { return txns_; }

  // ---- bus fault: a slave holding SDA low ----
  /// One period with the TWI off (TWEN 1 -> 0 -> 1), e.g. a bus clear.
  struct BusClear {
    double t_off_s = 0, t_on_s = -1;  ///< t_on_s < 0 while the TWI is still off
    bool sda_held_at_off = false;      ///< a slave held SDA low when the TWI went off
    int scl_pulses = 0;                ///< SCL low -> high made by the master
    int stops = 0;                     ///< SDA rising (master released it) while SCL high
    bool released = false;             ///< the slave let SDA go in this period
  };
  /// From now on a slave holds SDA low; it lets go after `clocks_to_release`
  /// SCL clocks made with the TWI off (at the falling edge ending the last
  /// one), never if < 0.
  void hold_sda_low(int clocks_to_release);
  bool sda_held() const { return sda_held_; }
  /// SCL pulses (low -> high, TWI off) since the last hold_sda_low().
  int hold_scl_pulses() const { return hold_pulses_; }
  /// STOPs (SDA rising while SCL high, TWI off) since the last hold_sda_low().
  int hold_stops() const { return hold_stops_; }
  /// Every TWI-off period since reset (starting with a TWEN 1 -> 0).
  const std::vector<BusClear>& bus_clears() const { return clears_; }

  // ---- board clock ----
  /// Emulated time at which the firmware's Timer0 started (micros() = 0);
  /// negative before init() ran.
  double micros_origin_s() const { return micros_origin_s_; }
  /// Emulated time of the firmware's micros() value `us` (the 4 us tick
  /// that reads `us`), taking the wrap nearest before now.
  double board_time_s(uint32_t us) const;

 private:
  enum class TwiOp : uint8_t { kNone, kStart, kAddress, kWrite, kRead, kStop };
  static void on_uart(avr_irq_t* irq, uint32_t value, void* param);
  static void on_tccr0b(avr_irq_t* irq, uint32_t value, void* param);
  static void twcr_write(avr_t* avr, uint16_t addr, uint8_t v, void* param);
  static void twdr_write(avr_t* avr, uint16_t addr, uint8_t v, void* param);
  static void twsr_write(avr_t* avr, uint16_t addr, uint8_t v, void* param);
  static uint64_t twi_done(avr_t* avr, uint64_t when, void* param);
  void twi_control(uint8_t v);
  void twi_start_op(TwiOp op, int bits, uint8_t byte, bool ack);
  void twi_complete();
  void twi_disable();
  void twi_status(uint8_t status, bool interrupt);
  static void on_port_c(avr_irq_t* irq, uint32_t value, void* param);
  void update_lines();
  void set_sda_pin();
  uint32_t bit_cycles() const;
  void log_event(BusEvent::Kind k, uint8_t byte, bool ack);
  void begin_transaction(double t_s);
  void end_transaction(double t_s, bool stopped);

  avr_t* avr_ = nullptr;
  avr_twi_t* twi_ = nullptr;
  uint16_t r_twbr_ = 0, r_twsr_ = 0, r_twdr_ = 0, r_twcr_ = 0;
  avr_irq_t* uart_in_ = nullptr;
  std::vector<std::unique_ptr<Mlx90393Model>> sensors_;
  Mlx90393Model* selected_ = nullptr;
  UartSink sink_;
  std::deque<uint8_t> to_board_;
  uint64_t last_inject_cycle_ = 0;
  uint64_t inject_gap_cycles_ = 320;  // 20 us
  uint64_t i2c_bytes_ = 0;
  uint64_t transactions_ = 0;

  // TWI master state
  TwiOp op_ = TwiOp::kNone;
  uint8_t op_byte_ = 0;
  bool op_ack_ = false;          // kRead: ACK to send
  bool op_then_start_ = false;   // kStop with TWSTA: START after the STOP
  uint64_t op_begin_cycle_ = 0, op_end_cycle_ = 0;
  bool bus_owned_ = false;
  uint64_t txn_begin_cycle_ = 0;
  BusTransaction txn_;
  double busy_s_ = 0.0;
  bool bus_log_ = false;
  std::vector<BusEvent> events_;
  std::vector<BusTransaction> txns_;

  double micros_origin_s_ = -1.0;

  // Bus fault and the lines while the TWI is off.
  uint16_t r_portc_ = 0, r_ddrc_ = 0;
  avr_irq_t* sda_pin_ = nullptr;
  bool sda_held_ = false;
  int hold_release_after_ = -1;
  int hold_pulses_ = 0, hold_stops_ = 0;
  bool release_at_fall_ = false;  // the last clock is high: SDA goes at its falling edge
  bool twi_off_ = false;          // after a TWEN 1 -> 0, until TWEN is set again
  bool scl_ = true, sda_ = true;  // bus levels while the TWI is off
  std::vector<BusClear> clears_;
};

}  // namespace ballchain::sim
