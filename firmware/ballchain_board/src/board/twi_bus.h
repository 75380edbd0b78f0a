// SPDX-License-Identifier: BSD-3-Clause
// TwiBus: mlx90393::I2cBus on the ATmega328P's TWI, interrupt-driven, with
// the waiting done by the caller (board only).
//
// Why not Arduino Wire: Wire blocks its caller for the whole transaction, and
// HardwareSerial takes an interrupt per UART byte; at 490 frames/s of four
// sensors the two cost more CPU than the sensors leave between conversions.
// Here the TWI interrupt advances the transaction byte by byte, and while
// the bus is busy the caller runs `idle` (the UART pump), so bus time and
// UART time overlap.
//
// Each transaction ends with STOP (the MLX90393 keeps its reply across
// STOP/START). Every transaction is bounded by the timeout; after a timeout,
// a slave holding SDA low (reset mid-byte) is freed with the standard bus
// clear: up to 9 SCL pulses until SDA is released, then a STOP; the TWI
// restarts.
#pragma once

#include <stdint.h>

#include "../mlx90393/i2c_bus.h"

class TwiBus final : public mlx90393::I2cBus {
 public:
  using IdleHook = void (*)();

  /// TWI master at `hz` (F_CPU / (16 + 2 TWBR), prescaler 1), each
  /// transaction bounded by `timeout_us`; `idle` runs while the bus is busy.
  void begin(uint32_t hz, uint16_t timeout_us, IdleHook idle);

  mlx90393::BusResult write(uint8_t address, const uint8_t* data, uint8_t n) override;
  mlx90393::BusResult read(uint8_t address, uint8_t* data, uint8_t n) override;
  void delay_us(uint16_t us) override;

  /// True once after a bus clear was needed (SDA was held low after a timeout).
  bool take_bus_cleared();
  /// micros() when the last write() had sent its STOP: the moment a command
  /// (SB, SM) starts its measurement in the slave.
  uint32_t last_write_end_us() const { return last_write_end_us_; }

 private:
  mlx90393::BusResult run(uint8_t sla, uint8_t* data, uint8_t n);
  void enable();
  void clear_if_stuck();

  uint32_t hz_ = 400000;
  uint16_t timeout_us_ = 2000;
  IdleHook idle_ = nullptr;
  bool cleared_ = false;
  uint32_t last_write_end_us_ = 0;
};
