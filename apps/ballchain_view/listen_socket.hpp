// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The page's TCP listening socket: bound here on 127.0.0.1, or handed in
// already bound (--listen-fd: scripts/demo.sh binds it in the host's network
// namespace and runs the view inside the demo's private one, so the host's
// browser reaches the page while LCM stays in the namespace).

#include <stdexcept>
#include <string>
#include <vector>

namespace ballchain::view {

/// A failure the user can act on, one line (e.g. "127.0.0.1:8090: address already in use").
class ListenError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Binds and listens on 127.0.0.1:port (0: any free port); the fd is close-on-exec.
int listen_on_loopback(int port);
/// Checks that `fd` is an open, listening TCP socket, makes it close-on-exec
/// and gives it this program's accept queue.
int adopt_listening_socket(int fd);

/// Where a listening socket is, as a browser on this machine names it.
struct BoundAddress {
  std::string host;  ///< "127.0.0.1", "[::1]": the bound address; a wildcard one's loopback address
  int port = 0;
};
/// getsockname() of an IPv4 or IPv6 socket; a ListenError for any other.
BoundAddress bound_address(int fd);
/// The Host header values that name this socket (lower case): 127.0.0.1,
/// localhost, [::1] and the bound address, each with ":PORT" (also without
/// it on port 80, where a browser leaves it out).
std::vector<std::string> host_names(const BoundAddress& address);

}  // namespace ballchain::view
