// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The page's TCP listening socket: bound here on 127.0.0.1, or handed in
// already bound (--listen-fd: scripts/demo.sh binds it in the host's network
// namespace and runs the view inside the demo's private one, so the host's
// browser reaches the page while LCM stays in the namespace).

#include <stdexcept>
#include <string>

namespace ballchain::view {

/// A failure the user can act on, one line (e.g. "127.0.0.1:8090: address already in use").
class ListenError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Binds and listens on 127.0.0.1:port (0: any free port); the fd is close-on-exec.
int listen_on_loopback(int port);
/// Checks that `fd` is an open, listening TCP socket and makes it close-on-exec.
int adopt_listening_socket(int fd);
/// The port a listening socket is bound to.
int bound_port(int fd);

}  // namespace ballchain::view
