// SPDX-License-Identifier: BSD-3-Clause
// SerialPort on real ptys: raw 8N1 (every byte value passes unchanged),
// timeouts, hangup detection, busy/missing/not-a-tty errors.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <stdlib.h>
#include <unistd.h>

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "ballchain/io/serial_port.hpp"

namespace {

using ballchain::io::IoStatus;
using ballchain::io::SerialError;
using ballchain::io::SerialPort;

struct Master {
  int fd = -1;
  std::string slave;
  Master() {
    fd = posix_openpt(O_RDWR | O_NOCTTY);
    EXPECT_GE(fd, 0);
    EXPECT_EQ(grantpt(fd), 0);
    EXPECT_EQ(unlockpt(fd), 0);
    slave = ptsname(fd);
  }
  ~Master() {
    if (fd >= 0) close(fd);
  }
};

std::string open_error(const std::string& path, int baud = 1000000) {
  SerialPort port;
  try {
    port.open(path, baud);
  } catch (const SerialError& e) {
    return e.what();
  }
  return "";
}

TEST(SerialPort, MissingDeviceIsAOneLineErrorNamingIt) {
  const std::string msg = open_error("/dev/ttyBALLCHAIN_NONE");
  EXPECT_NE(msg.find("/dev/ttyBALLCHAIN_NONE: no such device"), std::string::npos) << msg;
  EXPECT_EQ(msg.find('\n'), std::string::npos);
}

TEST(SerialPort, NotATtyAndBadBaudAreRefused) {
  EXPECT_NE(open_error("/dev/null").find("not a serial device"), std::string::npos);
  Master m;
  EXPECT_NE(open_error(m.slave, 123456).find("unsupported baud rate 123456"), std::string::npos);
  EXPECT_EQ(ballchain::io::baud_to_speed(77), -1);
}

TEST(SerialPort, EveryByteValuePassesUnchangedAtTwoMegabaud) {
  Master m;
  SerialPort port;
  port.open(m.slave, 2000000);
  std::vector<std::uint8_t> sent;
  for (int rep = 0; rep < 4; ++rep) {
    for (int b = 0; b < 256; ++b) sent.push_back(static_cast<std::uint8_t>(b));  // includes ^C, ^S, CR, LF, EOF
  }
  ASSERT_EQ(write(m.fd, sent.data(), sent.size()), static_cast<ssize_t>(sent.size()));
  std::vector<std::uint8_t> got;
  std::uint8_t buf[512];
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
  while (got.size() < sent.size() && std::chrono::steady_clock::now() < deadline) {
    const auto r = port.read(buf, sizeof buf, 100);
    ASSERT_NE(r.status, IoStatus::kDisconnected);
    got.insert(got.end(), buf, buf + r.bytes);
  }
  EXPECT_EQ(got, sent);
  // And the other way (host -> board commands).
  const std::uint8_t cmd[3] = {0xBA, 0x0D, 0x11};
  ASSERT_EQ(port.write(cmd, 3, 100).status, IoStatus::kOk);
  std::uint8_t back[3] = {};
  ASSERT_EQ(read(m.fd, back, 3), 3);
  EXPECT_EQ(back[1], 0x0D);
}

TEST(SerialPort, ReadTimesOutWhenNothingArrives) {
  Master m;
  SerialPort port;
  port.open(m.slave, 1000000);
  std::uint8_t buf[16];
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = port.read(buf, sizeof buf, 30);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.status, IoStatus::kTimeout);
  EXPECT_GE(ms, 25.0);
  EXPECT_LT(ms, 500.0);
}

TEST(SerialPort, ClosingTheOtherEndIsADisconnect) {
  auto m = std::make_unique<Master>();
  SerialPort port;
  port.open(m->slave, 1000000);
  const std::uint8_t byte = 0x42;
  ASSERT_EQ(write(m->fd, &byte, 1), 1);
  std::uint8_t buf[16];
  EXPECT_EQ(port.read(buf, sizeof buf, 500).status, IoStatus::kOk);
  const std::string path = m->slave;
  m.reset();  // unplug
  IoStatus status = IoStatus::kTimeout;
  for (int i = 0; i < 20 && status != IoStatus::kDisconnected; ++i) status = port.read(buf, sizeof buf, 50).status;
  EXPECT_EQ(status, IoStatus::kDisconnected);
  port.close();
  EXPECT_FALSE(port.is_open());
  SerialPort again;  // the device is gone
  EXPECT_THROW(again.open(path, 1000000), SerialError);
}

TEST(SerialPort, ASecondReaderIsToldTheDeviceIsBusy) {
  Master m;
  SerialPort first;
  first.open(m.slave, 1000000);
  const std::string msg = open_error(m.slave);
  EXPECT_NE(msg.find("busy"), std::string::npos) << msg;
  first.close();
  EXPECT_EQ(open_error(m.slave), "");  // free again
}

}  // namespace
