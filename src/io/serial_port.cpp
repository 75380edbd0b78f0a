// SPDX-License-Identifier: BSD-3-Clause
// SerialPort: termios raw 8N1 over a POSIX device, see serial_port.hpp.
#include "ballchain/io/serial_port.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <utility>

namespace ballchain::io {
namespace {

std::string open_error(const std::string& path, int err) {
  switch (err) {
    case ENOENT:
      return path + ": no such device (is the board plugged in? check `ls /dev/ttyACM* /dev/ttyUSB*`)";
    case EACCES:
    case EPERM:
      return path + ": permission denied (add yourself to the device's group: sudo usermod -aG dialout $USER, "
                    "then log in again)";
    case EBUSY:
      return path + ": device busy (another program has it open: check with `fuser " + path + "`)";
    case ENXIO:
    case ENODEV:
      return path + ": device not present (unplugged?)";
    default:
      return path + ": cannot open: " + std::strerror(err);
  }
}

}  // namespace

long baud_to_speed(int baud) {
  switch (baud) {
    case 50: return B50;
    case 75: return B75;
    case 110: return B110;
    case 134: return B134;
    case 150: return B150;
    case 200: return B200;
    case 300: return B300;
    case 600: return B600;
    case 1200: return B1200;
    case 1800: return B1800;
    case 2400: return B2400;
    case 4800: return B4800;
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
#ifdef B460800
    case 460800: return B460800;
    case 500000: return B500000;
    case 576000: return B576000;
    case 921600: return B921600;
    case 1000000: return B1000000;
    case 1152000: return B1152000;
    case 1500000: return B1500000;
    case 2000000: return B2000000;
    case 2500000: return B2500000;
    case 3000000: return B3000000;
    case 3500000: return B3500000;
    case 4000000: return B4000000;
#endif
    default: return -1;
  }
}

SerialPort::~SerialPort() { close(); }

SerialPort::SerialPort(SerialPort&& other) noexcept
    : fd_(std::exchange(other.fd_, -1)) {}

SerialPort& SerialPort::operator=(SerialPort&& other) noexcept {
  if (this != &other) {
    close();
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

void SerialPort::open(const std::string& path, int baud) {
  close();
  const long speed = baud_to_speed(baud);
  if (speed < 0) {
    throw SerialError(path + ": unsupported baud rate " + std::to_string(baud) +
                      " (standard rates 50 .. 4000000, e.g. 115200, 1000000, 2000000)");
  }
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) throw SerialError(open_error(path, errno));
  if (!isatty(fd)) {
    ::close(fd);
    throw SerialError(path + ": not a serial device (not a tty)");
  }
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    ::close(fd);
    throw SerialError(open_error(path, err == EWOULDBLOCK ? EBUSY : err));
  }
  termios tio{};
  if (tcgetattr(fd, &tio) != 0) {
    const int err = errno;
    ::close(fd);
    throw SerialError(path + ": cannot read terminal settings: " + std::strerror(err));
  }
  cfmakeraw(&tio);                     // no echo, no line editing, no CR/LF mapping, 8 bits
  tio.c_cflag &= ~(CSTOPB | PARENB | CRTSCTS);
  tio.c_cflag |= CS8 | CLOCAL | CREAD;  // 8N1, ignore modem lines
  tio.c_iflag &= ~(IXON | IXOFF | IXANY);
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  cfsetispeed(&tio, static_cast<speed_t>(speed));
  cfsetospeed(&tio, static_cast<speed_t>(speed));
  if (tcsetattr(fd, TCSANOW, &tio) != 0) {
    const int err = errno;
    ::close(fd);
    throw SerialError(path + ": cannot set " + std::to_string(baud) + " baud raw 8N1: " + std::strerror(err));
  }
  ioctl(fd, TIOCEXCL);  // further opens fail with EBUSY (not for root; flock covers that)
  tcflush(fd, TCIFLUSH);
  fd_ = fd;
}

void SerialPort::close() {
  if (fd_ >= 0) {
    ioctl(fd_, TIOCNXCL);
    ::close(fd_);
    fd_ = -1;
  }
}

IoResult SerialPort::read(std::uint8_t* buffer, std::size_t capacity, int timeout_ms) {
  IoResult result;
  if (fd_ < 0) {
    result.status = IoStatus::kDisconnected;
    result.error_number = EBADF;
    return result;
  }
  pollfd pfd{fd_, POLLIN, 0};
  const int ready = ::poll(&pfd, 1, timeout_ms);
  if (ready < 0) {
    result.status = errno == EINTR ? IoStatus::kTimeout : IoStatus::kDisconnected;
    result.error_number = errno;
    return result;
  }
  if (ready == 0) return result;  // timeout
  if ((pfd.revents & POLLIN) == 0 && (pfd.revents & (POLLHUP | POLLERR | POLLNVAL)) != 0) {
    result.status = IoStatus::kDisconnected;
    return result;
  }
  const ssize_t n = ::read(fd_, buffer, capacity);
  if (n > 0) {
    result.status = IoStatus::kOk;
    result.bytes = static_cast<std::size_t>(n);
  } else if (n == 0) {
    result.status = IoStatus::kDisconnected;  // end of file: the other end is gone
  } else if (errno == EAGAIN || errno == EINTR) {
    result.status = IoStatus::kTimeout;
  } else {
    result.status = IoStatus::kDisconnected;  // EIO, ENXIO: unplugged or the pty's master closed
    result.error_number = errno;
  }
  return result;
}

IoResult SerialPort::write(const std::uint8_t* data, std::size_t n, int timeout_ms) {
  IoResult result;
  if (fd_ < 0) {
    result.status = IoStatus::kDisconnected;
    result.error_number = EBADF;
    return result;
  }
  std::size_t done = 0;
  while (done < n) {
    const ssize_t w = ::write(fd_, data + done, n - done);
    if (w > 0) {
      done += static_cast<std::size_t>(w);
      continue;
    }
    if (w < 0 && errno != EAGAIN && errno != EINTR) {
      result.status = IoStatus::kDisconnected;
      result.error_number = errno;
      result.bytes = done;
      return result;
    }
    pollfd pfd{fd_, POLLOUT, 0};
    const int ready = ::poll(&pfd, 1, timeout_ms);
    if (ready <= 0) {
      result.bytes = done;
      return result;  // timeout
    }
    if ((pfd.revents & (POLLHUP | POLLERR | POLLNVAL)) != 0 && (pfd.revents & POLLOUT) == 0) {
      result.status = IoStatus::kDisconnected;
      result.bytes = done;
      return result;
    }
  }
  result.status = IoStatus::kOk;
  result.bytes = done;
  return result;
}

}  // namespace ballchain::io
