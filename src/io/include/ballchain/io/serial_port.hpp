// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// SerialPort: a POSIX serial device (USB CDC board, FTDI, or a pty) opened
// raw 8N1, no flow control, read with poll() and a timeout.
//
// - open() throws SerialError with one line naming the device and the cause
//   (missing, busy, permission, not a tty, unsupported baud): start-up only.
// - read()/write() never throw: they return a status. kDisconnected means the
//   device went away (EIO, ENXIO, POLLHUP: unplugged, or the pty's other end
//   closed); close() and try open() again later to reconnect.
// - The port takes an exclusive advisory lock (flock) and TIOCEXCL, so a second
//   reader of the same device is reported as busy instead of stealing bytes.
// Not thread-safe; one owner thread. No allocation after open().

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace ballchain::io {

class SerialError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class IoStatus {
  kOk = 0,          ///< n bytes were transferred (n > 0)
  kTimeout = 1,     ///< nothing arrived (or could be written) within the timeout
  kDisconnected = 2 ///< the device is gone (unplugged, pty closed); reopen later
};

struct IoResult {
  IoStatus status = IoStatus::kTimeout;
  std::size_t bytes = 0;
  int error_number = 0;  ///< errno when status is kDisconnected (0 for a hangup)
};

/// termios speed constant for a baud rate, or -1 when the rate is not one of
/// the POSIX/Linux standard rates (50 .. 4,000,000).
long baud_to_speed(int baud);

class SerialPort {
 public:
  SerialPort() = default;
  ~SerialPort();
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;
  SerialPort(SerialPort&& other) noexcept;
  SerialPort& operator=(SerialPort&& other) noexcept;

  /// Opens `path` at `baud` (raw 8N1, no flow control). Throws SerialError.
  void open(const std::string& path, int baud);
  void close();
  bool is_open() const { return fd_ >= 0; }

  /// Waits up to timeout_ms for bytes, then reads what is there (<= capacity).
  [[nodiscard]] IoResult read(std::uint8_t* buffer, std::size_t capacity, int timeout_ms);
  /// Writes all n bytes, waiting up to timeout_ms in total.
  [[nodiscard]] IoResult write(const std::uint8_t* data, std::size_t n, int timeout_ms);

 private:
  int fd_ = -1;
};

}  // namespace ballchain::io
