// SPDX-License-Identifier: BSD-3-Clause
// TwiBus: see twi_bus.h. The interrupt handler owns the transaction from
// START to STOP; the caller only starts it and waits for `done`.
#include "twi_bus.h"

#include <Arduino.h>
#include <avr/interrupt.h>
#include <util/twi.h>

namespace {

// The transaction in flight, shared with the interrupt handler.
volatile uint8_t* t_data = nullptr;
volatile uint8_t t_len = 0;
volatile uint8_t t_pos = 0;
volatile uint8_t t_sla = 0;
volatile bool t_addressed = false;  // the address byte was acknowledged
volatile bool t_done = true;
volatile mlx90393::BusResult t_result = mlx90393::BusResult::kOk;

constexpr uint8_t kGo = _BV(TWINT) | _BV(TWEN) | _BV(TWIE);
constexpr uint8_t kHalfBit_us = 5;  // bus-clear pulses at 100 kHz: slow enough for any slave

inline void finish(mlx90393::BusResult r) {
  TWCR = _BV(TWINT) | _BV(TWSTO) | _BV(TWEN);  // STOP, interrupt off
  t_result = r;
  t_done = true;
}

// Open-drain by hand: a line is driven low as an output, released as an
// input with the pull-up on.
void release(uint8_t pin) { pinMode(pin, INPUT_PULLUP); }
void drive_low(uint8_t pin) {
  digitalWrite(pin, LOW);
  pinMode(pin, OUTPUT);
}

}  // namespace

ISR(TWI_vect) {
  const uint8_t st = TW_STATUS;
  switch (st) {
    case TW_START:
    case TW_REP_START:
      TWDR = t_sla;
      TWCR = kGo;
      return;
    // Master transmitter. After SLA+W simavr 1.6 reports the data-byte codes
    // (0x28/0x30) instead of 0x18/0x20, so `t_addressed` tells the two apart.
    case TW_MT_SLA_ACK:
    case TW_MT_DATA_ACK:
      t_addressed = true;
      if (t_pos < t_len) {
        TWDR = t_data[t_pos++];
        TWCR = kGo;
      } else {
        finish(mlx90393::BusResult::kOk);
      }
      return;
    case TW_MT_SLA_NACK:
    case TW_MT_DATA_NACK:
      finish(t_addressed ? mlx90393::BusResult::kDataNack : mlx90393::BusResult::kAddressNack);
      return;
    // Master receiver: ACK every byte but the last.
    case TW_MR_SLA_ACK:
      t_addressed = true;
      TWCR = t_len > 1 ? kGo | _BV(TWEA) : kGo;
      return;
    case TW_MR_SLA_NACK:
      finish(mlx90393::BusResult::kAddressNack);
      return;
    case TW_MR_DATA_ACK:
      t_data[t_pos++] = TWDR;
      TWCR = t_pos + 1 < t_len ? kGo | _BV(TWEA) : kGo;
      return;
    case TW_MR_DATA_NACK:
      t_data[t_pos++] = TWDR;
      finish(t_pos == t_len ? mlx90393::BusResult::kOk : mlx90393::BusResult::kShortRead);
      return;
    default:  // arbitration lost, bus error
      finish(mlx90393::BusResult::kOther);
      return;
  }
}

void TwiBus::begin(uint32_t hz, uint16_t timeout_us, IdleHook idle) {
  hz_ = hz;
  timeout_us_ = timeout_us;
  idle_ = idle;
  enable();
}

void TwiBus::enable() {
  TWSR = 0;  // prescaler 1
  TWBR = static_cast<uint8_t>((F_CPU / hz_ - 16) / 2);
  TWCR = _BV(TWEN);
}

mlx90393::BusResult TwiBus::write(uint8_t address, const uint8_t* data, uint8_t n) {
  const mlx90393::BusResult r = run(static_cast<uint8_t>(address << 1 | TW_WRITE), const_cast<uint8_t*>(data), n);
  last_write_end_us_ = micros();
  return r;
}

mlx90393::BusResult TwiBus::read(uint8_t address, uint8_t* data, uint8_t n) {
  return run(static_cast<uint8_t>(address << 1 | TW_READ), data, n);
}

mlx90393::BusResult TwiBus::run(uint8_t sla, uint8_t* data, uint8_t n) {
  t_data = data;
  t_len = n;
  t_pos = 0;
  t_sla = sla;
  t_addressed = false;
  t_done = false;
  const uint32_t t0 = micros();
  TWCR = kGo | _BV(TWSTA);
  uint8_t polls = 0;
  while (!t_done) {
    idle_();
    // The clock only every 16th turn: micros() costs more than the pump.
    if ((++polls & 15u) == 0 && micros() - t0 > timeout_us_) {
      TWCR = 0;
      t_done = true;
      clear_if_stuck();
      return mlx90393::BusResult::kTimeout;
    }
  }
  while (TWCR & _BV(TWSTO)) {  // the STOP on the bus
    idle_();
    if (micros() - t0 > timeout_us_) {
      clear_if_stuck();
      return mlx90393::BusResult::kTimeout;
    }
  }
  return t_result;
}

void TwiBus::delay_us(uint16_t us) {
  const uint32_t t0 = micros();
  while (micros() - t0 < us) idle_();
}

bool TwiBus::take_bus_cleared() {
  const bool c = cleared_;
  cleared_ = false;
  return c;
}

void TwiBus::clear_if_stuck() {
  TWCR = 0;  // TWI off: SDA and SCL are port pins again
  release(SDA);
  release(SCL);
  delayMicroseconds(kHalfBit_us);
  if (digitalRead(SDA) == LOW) {
    cleared_ = true;
    for (uint8_t i = 0; i < 9 && digitalRead(SDA) == LOW; ++i) {
      drive_low(SCL);
      delayMicroseconds(kHalfBit_us);
      release(SCL);
      delayMicroseconds(kHalfBit_us);
    }
    // STOP: SDA rises while SCL is high.
    drive_low(SDA);
    delayMicroseconds(kHalfBit_us);
    release(SDA);
    delayMicroseconds(kHalfBit_us);
  }
  enable();
}
