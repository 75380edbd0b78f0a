// SPDX-License-Identifier: BSD-3-Clause
#include "listen_socket.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

namespace ballchain::view {
namespace {

// Connections wait here, in the kernel, while every one of the HTTP
// server's slots is busy (http_server.cpp): room for a slowloris' 48
// half-open connections and the page's requests behind them.
constexpr int kBacklog = 128;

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
  int domain = 0;
  size = sizeof domain;
  if (::getsockopt(fd, SOL_SOCKET, SO_DOMAIN, &domain, &size) != 0 || (domain != AF_INET && domain != AF_INET6)) {
    throw ListenError("--listen-fd " + std::to_string(fd) + ": not a TCP socket (IPv4 or IPv6)");
  }
  ::fcntl(fd, F_SETFD, FD_CLOEXEC);
  // listen() again only sets the queue's length (scripts/demo.sh's is 16).
  if (::listen(fd, kBacklog) != 0) {
    throw ListenError("--listen-fd " + std::to_string(fd) + ": " + std::strerror(errno));
  }
  return fd;
}

BoundAddress bound_address(int fd) {
  sockaddr_storage storage{};
  socklen_t size = sizeof storage;
  if (::getsockname(fd, reinterpret_cast<sockaddr*>(&storage), &size) != 0) {
    throw ListenError(std::string("getsockname: ") + std::strerror(errno));
  }
  char text[INET6_ADDRSTRLEN] = "";
  if (storage.ss_family == AF_INET) {
    const auto& v4 = reinterpret_cast<const sockaddr_in&>(storage);
    const bool wildcard = v4.sin_addr.s_addr == htonl(INADDR_ANY);
    ::inet_ntop(AF_INET, &v4.sin_addr, text, sizeof text);
    return {wildcard ? "127.0.0.1" : text, ntohs(v4.sin_port)};
  }
  if (storage.ss_family == AF_INET6) {
    const auto& v6 = reinterpret_cast<const sockaddr_in6&>(storage);
    const bool wildcard = IN6_IS_ADDR_UNSPECIFIED(&v6.sin6_addr);
    ::inet_ntop(AF_INET6, &v6.sin6_addr, text, sizeof text);
    return {wildcard ? "[::1]" : "[" + std::string(text) + "]", ntohs(v6.sin6_port)};
  }
  throw ListenError("the listening socket is not a TCP/IP one (address family " +
                    std::to_string(storage.ss_family) + ")");
}

std::vector<std::string> host_names(const BoundAddress& address) {
  const std::string names[] = {"127.0.0.1", "localhost", "[::1]", address.host};  // inet_ntop: lower case
  std::vector<std::string> hosts;
  for (const std::string& name : names) {
    if (std::find(std::begin(names), &name, name) != &name) continue;  // the bound address is one of the three
    hosts.push_back(name + ":" + std::to_string(address.port));
    if (address.port == 80) hosts.push_back(name);  // a browser leaves out the default port
  }
  return hosts;
}

}  // namespace ballchain::view
