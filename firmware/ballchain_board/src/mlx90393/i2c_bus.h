// SPDX-License-Identifier: BSD-3-Clause
// I2cBus: the few bus operations the MLX90393 driver needs, so the same
// driver runs on the board (Arduino Wire, see src/board/wire_i2c_bus.h) and on
// the host against a fake bus (test/sim/test_mlx90393_driver.cpp).
// No allocation, no exceptions; every call reports success.
#pragma once

#include <stdint.h>

namespace mlx90393 {

/// Bus outcome, numbered as Arduino Wire's endTransmission() codes.
enum class BusResult : uint8_t {
  kOk = 0,
  kTooLong = 1,       ///< more bytes than the bus buffer holds
  kAddressNack = 2,   ///< nobody acknowledged the address
  kDataNack = 3,      ///< a data byte was not acknowledged
  kOther = 4,         ///< other bus error (lost arbitration, ...)
  kTimeout = 5,       ///< the bus hung longer than the configured timeout
  kShortRead = 6      ///< fewer bytes arrived than requested
};

class I2cBus {
 public:
  /// Writes n bytes to 7-bit `address` then STOP.
  virtual BusResult write(uint8_t address, const uint8_t* data, uint8_t n) = 0;
  /// Reads exactly n bytes from 7-bit `address` (START, address+R, n bytes, STOP).
  virtual BusResult read(uint8_t address, uint8_t* data, uint8_t n) = 0;
  /// Busy-waits at least `us` microseconds.
  virtual void delay_us(uint16_t us) = 0;

 protected:
  ~I2cBus() = default;
};

}  // namespace mlx90393
