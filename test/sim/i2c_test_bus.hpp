// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// TimedBus: drives one Mlx90393Model as a 400 kHz I2C master does, with the
// bus time of every condition and byte: START 1 bit, each address or data
// byte 9 bits (8 + ACK), STOP 1 bit; 2.5 us per bit. The device sees the
// address at the end of the address byte, each byte at its end and the STOP
// at its end, as SimavrBoard delivers them. Header-only, for the host tests.
#include <cstdint>
#include <vector>

#include "mlx90393_model.hpp"

namespace ballchain::sim::test {

class TimedBus {
 public:
  static constexpr double kBit_s = 2.5e-6;  // 400 kHz

  explicit TimedBus(Mlx90393Model& dev, double t0_s = 0.01) : dev_(dev), t_s(t0_s) {}

  /// Duration of a write transaction of n bytes (START .. end of STOP).
  static double write_time_s(size_t n) { return (1 + 9 * (1 + n) + 1) * kBit_s; }
  static double read_time_s(size_t n) { return write_time_s(n); }

  /// START, address+W, bytes, STOP. False on any NACK (then STOP as Wire does).
  bool write(const std::vector<uint8_t>& bytes) {
    t_s += kBit_s;  // START
    t_s += 9 * kBit_s;
    bool ok = dev_.on_start(false, t_s);
    for (size_t i = 0; ok && i < bytes.size(); ++i) {
      t_s += 9 * kBit_s;
      ok = dev_.on_write(bytes[i], t_s);
    }
    t_s += kBit_s;  // STOP: the command executes here
    dev_.on_stop(t_s);
    return ok;
  }
  /// START, address+R, n bytes, STOP. Empty on an address NACK.
  std::vector<uint8_t> read(size_t n) {
    t_s += kBit_s;
    t_s += 9 * kBit_s;
    std::vector<uint8_t> out;
    if (dev_.on_start(true, t_s)) {
      for (size_t i = 0; i < n; ++i) {
        t_s += 9 * kBit_s;
        out.push_back(dev_.on_read(t_s));
      }
    }
    t_s += kBit_s;
    dev_.on_stop(t_s);
    return out;
  }
  /// Writes a command whose STOP ends exactly at t_exec_s (>= now), then
  /// reads its reply of n bytes.
  std::vector<uint8_t> command_at(double t_exec_s, const std::vector<uint8_t>& cmd, size_t reply_n) {
    const double begin = t_exec_s - write_time_s(cmd.size());
    if (begin > t_s) t_s = begin;
    write(cmd);
    return read(reply_n);
  }
  std::vector<uint8_t> command(const std::vector<uint8_t>& cmd, size_t reply_n) {
    write(cmd);
    return read(reply_n);
  }
  void wait(double dt_s) { t_s += dt_s; }

 private:
  Mlx90393Model& dev_;

 public:
  double t_s;
};

}  // namespace ballchain::sim::test
