// SPDX-License-Identifier: BSD-3-Clause
// SimavrBoard: see simavr_board.hpp. The TWI master (ATmega328P datasheet,
// chapter "2-wire Serial Interface", master transmitter and receiver modes)
// is emulated here with the bus time of the programmed SCL frequency;
// simavr's own TWI peripheral only lends its interrupt vector (TWINT is its
// "raised" flag) and register addresses.
#include "simavr_board.hpp"

#include <simavr/avr_ioport.h>
#include <simavr/avr_twi.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_interrupts.h>
#include <simavr/sim_io.h>

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

namespace ballchain::sim {

namespace {
constexpr uint32_t kCpuHz = 16000000;
constexpr uint64_t kUartByteCycles = 160;    // 10 bits at 1 Mbaud: the line's limit
constexpr uint16_t kTccr0b = 0x45;            // Timer0 clock select (micros())

// TWCR bits.
constexpr uint8_t kTwint = 0x80, kTwea = 0x40, kTwsta = 0x20, kTwsto = 0x10, kTwwc = 0x08, kTwen = 0x04;
// TWSR status codes (master modes; TWPS in bits 1:0).
constexpr uint8_t kStStart = 0x08, kStRepStart = 0x10;
constexpr uint8_t kStMtSlaAck = 0x18, kStMtSlaNack = 0x20, kStMtDataAck = 0x28, kStMtDataNack = 0x30;
constexpr uint8_t kStMrSlaAck = 0x40, kStMrSlaNack = 0x48, kStMrDataAck = 0x50, kStMrDataNack = 0x58;
constexpr uint8_t kStNoInfo = 0xF8;
// Bus time of each operation, in SCL periods.
constexpr int kStartBits = 1, kByteBits = 9, kStopBits = 1;
// The TWI's pins: SDA PC4, SCL PC5.
constexpr uint8_t kSdaBit = 0x10, kSclBit = 0x20;

// simavr logs to stdout by default; stdout belongs to the tools (`pty: PATH`
// first). Errors go to stderr, the rest is dropped.
void quiet_logger(avr_t*, const int level, const char* format, va_list ap) {
  if (level <= LOG_ERROR && level != LOG_NONE) std::vfprintf(stderr, format, ap);
}
}  // namespace

SimavrBoard::SimavrBoard(const std::string& elf_path, const std::vector<uint8_t>& sensor_addresses, uint32_t seed) {
  avr_global_logger_set(&quiet_logger);
  elf_firmware_t fw;
  std::memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf_path.c_str(), &fw) != 0) {
    throw std::runtime_error(elf_path + ": cannot read the firmware ELF");
  }
  std::strcpy(fw.mmcu, "atmega328p");
  fw.frequency = kCpuHz;
  avr_ = avr_make_mcu_by_name(fw.mmcu);
  if (avr_ == nullptr) throw std::runtime_error("simavr has no atmega328p");
  avr_init(avr_);
  avr_load_firmware(avr_, &fw);
  // avr_load_firmware copied the flash and EEPROM images.
  std::free(fw.flash);
  std::free(fw.eeprom);
  avr_->frequency = kCpuHz;
  avr_->log = 0;

  // UART 0: no console echo, no sleeping while the firmware polls.
  uint32_t flags = 0;
  avr_ioctl(avr_, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(avr_, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_register_notify(avr_io_getirq(avr_, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), &SimavrBoard::on_uart,
                          this);
  uart_in_ = avr_io_getirq(avr_, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);

  // The TWI: take over its control, data and status registers.
  for (avr_io_t* io = avr_->io_port; io != nullptr; io = io->next) {
    if (io->kind != nullptr && std::strcmp(io->kind, "twi") == 0) twi_ = reinterpret_cast<avr_twi_t*>(io);
  }
  if (twi_ == nullptr) throw std::runtime_error("simavr's atmega328p has no TWI");
  r_twbr_ = twi_->r_twbr;
  r_twsr_ = twi_->r_twsr;
  r_twdr_ = twi_->r_twdr;
  r_twcr_ = twi_->r_twcr;
  if (r_twcr_ != 0xBC || r_twdr_ != 0xBB || r_twsr_ != 0xB9 || r_twbr_ != 0xB8 || twi_->twi.vector != 24) {
    throw std::runtime_error("unexpected TWI register map in simavr's atmega328p");
  }
  // TWINT stays set while the ISR runs; software clears it by writing 1.
  twi_->twi.raise_sticky = 1;
  auto take = [&](uint16_t addr, avr_io_write_t w) {
    avr_->io[AVR_DATA_TO_IO(addr)].w.c = w;
    avr_->io[AVR_DATA_TO_IO(addr)].w.param = this;
    avr_->io[AVR_DATA_TO_IO(addr)].r.c = nullptr;  // reads return the register
    avr_->io[AVR_DATA_TO_IO(addr)].r.param = nullptr;
  };
  take(r_twcr_, &SimavrBoard::twcr_write);
  take(r_twdr_, &SimavrBoard::twdr_write);
  take(r_twsr_, &SimavrBoard::twsr_write);
  avr_->data[r_twsr_] = kStNoInfo;
  avr_->data[r_twdr_] = 0xFF;

  // Port C: the TWI's pins, followed while the TWI is off (bus clear).
  for (avr_io_t* io = avr_->io_port; io != nullptr; io = io->next) {
    if (io->kind == nullptr || std::strcmp(io->kind, "port") != 0) continue;
    auto* port = reinterpret_cast<avr_ioport_t*>(io);
    if (port->name != 'C') continue;
    r_portc_ = port->r_port;
    r_ddrc_ = port->r_ddr;
  }
  if (r_portc_ != 0x28 || r_ddrc_ != 0x27) throw std::runtime_error("unexpected port C in simavr's atmega328p");
  sda_pin_ = avr_io_getirq(avr_, AVR_IOCTL_IOPORT_GETIRQ('C'), 4);
  avr_irq_register_notify(avr_iomem_getirq(avr_, r_portc_, nullptr, AVR_IOMEM_IRQ_ALL), &SimavrBoard::on_port_c,
                          this);
  avr_irq_register_notify(avr_iomem_getirq(avr_, r_ddrc_, nullptr, AVR_IOMEM_IRQ_ALL), &SimavrBoard::on_port_c,
                          this);

  // micros() counts from the first write of Timer0's clock select.
  avr_irq_register_notify(avr_iomem_getirq(avr_, kTccr0b, nullptr, AVR_IOMEM_IRQ_ALL), &SimavrBoard::on_tccr0b,
                          this);

  uint32_t s = seed;
  for (uint8_t a : sensor_addresses) sensors_.push_back(std::make_unique<Mlx90393Model>(a, s++));
}

SimavrBoard::~SimavrBoard() {
  if (avr_ != nullptr) avr_terminate(avr_);
}

double SimavrBoard::now_s() const { return static_cast<double>(avr_->cycle) / kCpuHz; }

void SimavrBoard::send_to_board(const uint8_t* data, size_t n) { to_board_.insert(to_board_.end(), data, data + n); }

void SimavrBoard::set_uart_rx_gap(double gap_s) {
  inject_gap_cycles_ = std::max<uint64_t>(kUartByteCycles, static_cast<uint64_t>(std::llround(gap_s * kCpuHz)));
}

bool SimavrBoard::run_until(double t_s) {
  const uint64_t target = static_cast<uint64_t>(t_s * kCpuHz);
  while (avr_->cycle < target) {
    const int state = avr_run(avr_);
    if (state == cpu_Done || state == cpu_Crashed) return false;
    if (!to_board_.empty() && avr_->cycle - last_inject_cycle_ >= inject_gap_cycles_) {
      avr_raise_irq(uart_in_, to_board_.front());
      to_board_.pop_front();
      last_inject_cycle_ = avr_->cycle;
    }
  }
  return true;
}

void SimavrBoard::on_uart(avr_irq_t*, uint32_t value, void* param) {
  auto* self = static_cast<SimavrBoard*>(param);
  if (self->sink_) self->sink_(static_cast<uint8_t>(value & 0xFF), self->now_s());
}

void SimavrBoard::on_tccr0b(avr_irq_t*, uint32_t value, void* param) {
  auto* self = static_cast<SimavrBoard*>(param);
  if (self->micros_origin_s_ < 0 && (value & 0x07) != 0) self->micros_origin_s_ = self->now_s();
}

double SimavrBoard::board_time_s(uint32_t us) const {
  constexpr double kWrap_s = 4294967296e-6;
  double t = (micros_origin_s_ < 0 ? 0.0 : micros_origin_s_) + us * 1e-6;
  while (t + kWrap_s <= now_s()) t += kWrap_s;
  return t;
}

// ---- TWI master ----

uint32_t SimavrBoard::bit_cycles() const {
  const uint32_t twbr = avr_->data[r_twbr_];
  const uint32_t twps = avr_->data[r_twsr_] & 0x03;
  return 16u + 2u * twbr * (1u << (2 * twps));
}

double SimavrBoard::scl_hz() const { return static_cast<double>(kCpuHz) / bit_cycles(); }

double SimavrBoard::bus_busy_s() const {
  return busy_s_ + (bus_owned_ ? now_s() - static_cast<double>(txn_begin_cycle_) / kCpuHz : 0.0);
}

void SimavrBoard::twi_status(uint8_t status, bool interrupt) {
  avr_->data[r_twsr_] = static_cast<uint8_t>(status | (avr_->data[r_twsr_] & 0x03));
  if (interrupt) avr_raise_interrupt(avr_, &twi_->twi);  // sets TWINT, runs the ISR if TWIE
}

void SimavrBoard::log_event(BusEvent::Kind k, uint8_t byte, bool ack) {
  if (!bus_log_) return;
  events_.push_back({k, static_cast<double>(op_begin_cycle_) / kCpuHz, static_cast<double>(op_end_cycle_) / kCpuHz,
                     byte, ack});
}

void SimavrBoard::begin_transaction(double) {
  bus_owned_ = true;
  txn_begin_cycle_ = op_begin_cycle_;
  txn_ = BusTransaction{};
  txn_.t_start_s = static_cast<double>(op_begin_cycle_) / kCpuHz;
  ++transactions_;
}

void SimavrBoard::end_transaction(double t_s, bool stopped) {
  if (!bus_owned_) return;
  busy_s_ += t_s - txn_.t_start_s;
  txn_.t_end_s = t_s;
  txn_.stopped = stopped;
  if (bus_log_) txns_.push_back(txn_);
  bus_owned_ = false;
}

void SimavrBoard::twcr_write(avr_t*, uint16_t, uint8_t v, void* param) { static_cast<SimavrBoard*>(param)->twi_control(v); }

void SimavrBoard::twdr_write(avr_t* avr, uint16_t addr, uint8_t v, void* param) {
  auto* self = static_cast<SimavrBoard*>(param);
  const uint8_t twcr = avr->data[self->r_twcr_];
  if ((twcr & kTwen) && !(twcr & kTwint)) {  // written while TWINT is low: collision, ignored
    avr->data[self->r_twcr_] = static_cast<uint8_t>(twcr | kTwwc);
    return;
  }
  avr->data[addr] = v;
  avr->data[self->r_twcr_] = static_cast<uint8_t>(twcr & ~kTwwc);
}

void SimavrBoard::twsr_write(avr_t* avr, uint16_t addr, uint8_t v, void*) {
  // The status bits are read-only; TWPS (1:0) is writable.
  avr->data[addr] = static_cast<uint8_t>((avr->data[addr] & 0xF8) | (v & 0x03));
}

void SimavrBoard::twi_control(uint8_t v) {
  const uint8_t old = avr_->data[r_twcr_];
  const bool clear_int = (v & kTwint) != 0;  // writing one clears TWINT and starts the next operation
  uint8_t nv = static_cast<uint8_t>((v & ~(kTwint | kTwwc)) | (old & kTwwc));
  if (!clear_int) nv = static_cast<uint8_t>(nv | (old & kTwint));
  if (op_ == TwiOp::kStop) nv = static_cast<uint8_t>(nv | kTwsto);  // until the STOP is on the bus
  avr_->data[r_twcr_] = nv;
  if (clear_int) avr_clear_interrupt(avr_, &twi_->twi);
  if (!(nv & kTwen)) {
    if (old & kTwen) twi_disable();
    return;
  }
  if (!(old & kTwen)) {
    twi_status(kStNoInfo, false);
    if (twi_off_) {
      twi_off_ = false;
      clears_.back().t_on_s = now_s();
    }
  }
  if (!clear_int || op_ != TwiOp::kNone) return;
  const uint8_t status = avr_->data[r_twsr_] & 0xF8;
  if (nv & kTwsto) {
    op_then_start_ = (nv & kTwsta) != 0;
    twi_start_op(TwiOp::kStop, kStopBits, 0, false);
  } else if (nv & kTwsta) {
    twi_start_op(TwiOp::kStart, kStartBits, 0, false);
  } else {
    switch (status) {
      case kStStart:
      case kStRepStart:
        twi_start_op(TwiOp::kAddress, kByteBits, avr_->data[r_twdr_], false);
        break;
      case kStMtSlaAck:
      case kStMtSlaNack:
      case kStMtDataAck:
      case kStMtDataNack:
        twi_start_op(TwiOp::kWrite, kByteBits, avr_->data[r_twdr_], false);
        break;
      case kStMrSlaAck:
      case kStMrDataAck:
        twi_start_op(TwiOp::kRead, kByteBits, 0, (nv & kTwea) != 0);
        break;
      default:  // 0x48, 0x58 need a START or STOP; 0xF8: nothing to do
        break;
    }
  }
}

void SimavrBoard::twi_start_op(TwiOp op, int bits, uint8_t byte, bool ack) {
  op_ = op;
  op_byte_ = byte;
  op_ack_ = ack;
  // Bus time from the registers at the start of the operation.
  const uint64_t cycles = static_cast<uint64_t>(bits) * bit_cycles();
  op_begin_cycle_ = avr_->cycle;
  op_end_cycle_ = avr_->cycle + cycles;
  // SDA held low by a slave: the operation never completes (TWINT stays low).
  if (sda_held_) return;
  avr_cycle_timer_register(avr_, cycles, &SimavrBoard::twi_done, this);
}

uint64_t SimavrBoard::twi_done(avr_t*, uint64_t, void* param) {
  auto* self = static_cast<SimavrBoard*>(param);
  if (!self->sda_held_) self->twi_complete();  // held since it started: stuck
  return 0;
}

void SimavrBoard::twi_complete() {
  const TwiOp op = op_;
  op_ = TwiOp::kNone;
  const double t = static_cast<double>(op_end_cycle_) / kCpuHz;
  switch (op) {
    case TwiOp::kStart: {
      const bool repeated = bus_owned_;
      if (repeated) {
        // The repeated START ends the transaction in progress.
        if (selected_ != nullptr) selected_->on_stop(t);
        selected_ = nullptr;
        end_transaction(static_cast<double>(op_begin_cycle_) / kCpuHz, false);
      }
      begin_transaction(t);
      log_event(repeated ? BusEvent::kRepeatedStart : BusEvent::kStart, 0, true);
      twi_status(repeated ? kStRepStart : kStStart, true);
      break;
    }
    case TwiOp::kAddress: {
      ++i2c_bytes_;
      const uint8_t addr7 = static_cast<uint8_t>(op_byte_ >> 1);
      const bool read = (op_byte_ & 1) != 0;
      Mlx90393Model* target = nullptr;
      for (auto& s : sensors_)
        if (s->address() == addr7) target = s.get();
      const bool ack = target != nullptr && target->on_start(read, t);
      selected_ = ack ? target : nullptr;
      txn_.address = addr7;
      txn_.read = read;
      txn_.acked = ack;
      log_event(BusEvent::kAddress, op_byte_, ack);
      twi_status(read ? (ack ? kStMrSlaAck : kStMrSlaNack) : (ack ? kStMtSlaAck : kStMtSlaNack), true);
      break;
    }
    case TwiOp::kWrite: {
      ++i2c_bytes_;
      ++txn_.data_bytes;
      const bool ack = selected_ != nullptr && selected_->on_write(op_byte_, t);
      log_event(BusEvent::kWrite, op_byte_, ack);
      twi_status(ack ? kStMtDataAck : kStMtDataNack, true);
      break;
    }
    case TwiOp::kRead: {
      ++i2c_bytes_;
      ++txn_.data_bytes;
      const uint8_t b = selected_ != nullptr ? selected_->on_read(t) : 0xFF;  // nobody drives SDA: 0xFF
      avr_->data[r_twdr_] = b;
      log_event(BusEvent::kRead, b, op_ack_);
      twi_status(op_ack_ ? kStMrDataAck : kStMrDataNack, true);
      break;
    }
    case TwiOp::kStop: {
      avr_->data[r_twcr_] = static_cast<uint8_t>(avr_->data[r_twcr_] & ~kTwsto);
      if (selected_ != nullptr) selected_->on_stop(t);
      selected_ = nullptr;
      end_transaction(t, true);
      log_event(BusEvent::kStop, 0, true);
      twi_status(kStNoInfo, false);  // TWINT is not set after a STOP
      if (op_then_start_) {
        op_then_start_ = false;
        twi_start_op(TwiOp::kStart, kStartBits, 0, false);
      }
      break;
    }
    case TwiOp::kNone:
      break;
  }
}

void SimavrBoard::twi_disable() {
  // TWEN cleared: any transfer ends at once and the pins are released (the
  // slave sees the lines go high, taken here as a STOP).
  if (op_ != TwiOp::kNone) avr_cycle_timer_cancel(avr_, &SimavrBoard::twi_done, this);
  op_ = TwiOp::kNone;
  op_then_start_ = false;
  if (selected_ != nullptr) selected_->on_stop(now_s());
  selected_ = nullptr;
  end_transaction(now_s(), false);
  avr_->data[r_twcr_] = static_cast<uint8_t>(avr_->data[r_twcr_] & ~kTwsto);
  twi_status(kStNoInfo, false);
  // From here the pins are port pins: follow the lines.
  twi_off_ = true;
  BusClear c;
  c.t_off_s = now_s();
  c.sda_held_at_off = sda_held_;
  clears_.push_back(c);
  scl_ = true;  // the TWI released both lines
  sda_ = !sda_held_;
  update_lines();
}

// ---- bus fault: a slave holding SDA low ----

void SimavrBoard::hold_sda_low(int clocks_to_release) {
  sda_held_ = true;
  hold_release_after_ = clocks_to_release;
  hold_pulses_ = 0;
  hold_stops_ = 0;
  if (twi_off_) sda_ = false;
  set_sda_pin();
}

void SimavrBoard::set_sda_pin() {
  // simavr 1.6 sets PINx from the pin IRQ, and raises that IRQ again (to 1)
  // on every PORTx/DDRx write while the pull-up is on; an "external" value
  // for the pin takes the pull-up's place, so SDA keeps reading low.
  avr_ioport_external_t e{};
  e.name = 'C';
  e.mask = sda_held_ ? kSdaBit : 0;
  e.value = 0;
  avr_ioctl(avr_, AVR_IOCTL_IOPORT_SET_EXTERNAL('C'), &e);
  const bool master_low = (avr_->data[r_ddrc_] & kSdaBit) && !(avr_->data[r_portc_] & kSdaBit);
  avr_raise_irq(sda_pin_, (sda_held_ || master_low) ? 0 : 1);  // released: the bus pull-up
}

void SimavrBoard::on_port_c(avr_irq_t*, uint32_t, void* param) { static_cast<SimavrBoard*>(param)->update_lines(); }

void SimavrBoard::update_lines() {
  if (!twi_off_) return;  // the TWI drives the pins
  const uint8_t ddr = avr_->data[r_ddrc_], port = avr_->data[r_portc_];
  // Open drain with bus pull-ups: low only while driven low as an output.
  const bool scl = !((ddr & kSclBit) && !(port & kSclBit));
  const bool master_sda_low = (ddr & kSdaBit) && !(port & kSdaBit);
  BusClear& c = clears_.back();
  if (scl && !scl_) {
    ++c.scl_pulses;
    ++hold_pulses_;
  } else if (!scl && scl_ && sda_held_ && hold_release_after_ >= 0 && hold_pulses_ >= hold_release_after_) {
    // The slave's last clock ended: it lets SDA go while SCL is low.
    sda_held_ = false;
    c.released = true;
    set_sda_pin();
  }
  const bool sda = !master_sda_low && !sda_held_;
  if (sda && !sda_ && scl) {  // SDA rising while SCL high: a STOP
    ++c.stops;
    ++hold_stops_;
  }
  scl_ = scl;
  sda_ = sda;
}

}  // namespace ballchain::sim
