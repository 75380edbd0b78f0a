// SPDX-License-Identifier: BSD-3-Clause
#include "listen_socket.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace ballchain::view {
namespace {

constexpr int kBacklog = 16;

std::string address_name(int port) { return "127.0.0.1:" + std::to_string(port); }

}  // namespace

int listen_on_loopback(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw ListenError(std::string("cannot create a TCP socket: ") + std::strerror(errno));
  // A restarted view gets its port back at once (no TIME_WAIT wait).
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&address), sizeof address) != 0 || ::listen(fd, kBacklog) != 0) {
    const int error = errno;
    ::close(fd);
    throw ListenError(address_name(port) + ": " + std::strerror(error) +
                      (error == EADDRINUSE ? " (another program has the port: choose one with --port)" : ""));
  }
  return fd;
}

int adopt_listening_socket(int fd) {
  int accepting = 0;
  socklen_t size = sizeof accepting;
  if (::fcntl(fd, F_GETFD) < 0) throw ListenError("--listen-fd " + std::to_string(fd) + ": not an open file descriptor");
  if (::getsockopt(fd, SOL_SOCKET, SO_ACCEPTCONN, &accepting, &size) != 0 || accepting == 0) {
    throw ListenError("--listen-fd " + std::to_string(fd) + ": not a listening socket");
  }
  ::fcntl(fd, F_SETFD, FD_CLOEXEC);
  return fd;
}

int bound_port(int fd) {
  sockaddr_in address{};
  socklen_t size = sizeof address;
  if (::getsockname(fd, reinterpret_cast<sockaddr*>(&address), &size) != 0 || address.sin_family != AF_INET) return -1;
  return ntohs(address.sin_port);
}

}  // namespace ballchain::view
