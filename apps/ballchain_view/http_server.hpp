// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The page's HTTP server, on its own threads: GET of the page's files (held
// in memory) and GET /events, a Server-Sent Events stream of the newest
// snapshot (LatestEvent). One thread accepts; each connection has its own
// thread with send and receive timeouts, so a slow, closed or reloaded
// browser tab only ever costs its own thread, never the LCM thread, and the
// view is a process apart from ballchain_server. HTTP/1.1 with
// "Connection: close" after each file: all a local page needs. Only the
// Host names of this machine for the socket are served (DNS rebinding), and
// half-open connections and event streams cannot take every connection
// (docs/view.md, "Connections and the Host check").

#include <atomic>
#include <condition_variable>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "latest_event.hpp"

namespace ballchain::view {

struct WebFile {
  std::string content_type;
  std::string body;
  /// The body's hash: a reloaded page is answered 304 and the browser reuses
  /// what it has already parsed and compiled (three.js is 2 MB of script).
  std::string etag;
};
/// A WebFile with its ETag.
WebFile web_file(std::string content_type, std::string body);
/// Served files by URL path ("/index.html", "/view.js", ...); "/" is "/index.html".
using WebFiles = std::map<std::string, WebFile>;

class HttpServer {
 public:
  /// Takes ownership of `listen_fd` (a listening TCP socket). Requests whose
  /// Host header (case-insensitive) is none of `allowed_hosts` get 403.
  HttpServer(int listen_fd, WebFiles files, LatestEvent& events, std::vector<std::string> allowed_hosts);
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  /// Starts the accepting thread.
  void start();
  /// Stops accepting, ends every stream and waits for the connections' threads.
  void stop();
  /// Browsers connected to /events now.
  int stream_clients() const { return stream_clients_.load(); }
  /// Streams opened since start (a reload opens a new one).
  long streams_opened() const { return streams_opened_.load(); }
  /// Requests answered 403 for their Host header since start.
  long foreign_hosts_refused() const { return foreign_hosts_refused_.load(); }

  /// Most connections served at once, one thread each (a runaway client
  /// cannot make threads without bound); more wait in the listening
  /// socket's accept queue until one ends.
  static constexpr int kMaxConnections = 32;
  /// Most of them that may be event streams: the rest stay for the page's
  /// files (a reload, a new tab). A stream beyond gets 503.
  static constexpr int kMaxStreams = 24;

 private:
  void accept_loop();
  bool wait_for_free_slot();
  void serve(int fd);
  bool host_allowed(const std::string& head) const;
  bool take_stream_slot();
  void stream_events(int fd);

  int listen_fd_;
  int wake_pipe_[2] = {-1, -1};
  WebFiles files_;
  LatestEvent& events_;
  std::vector<std::string> allowed_hosts_;  // lower case
  std::string forbidden_response_;          // 403, naming them
  std::thread acceptor_;
  std::atomic<bool> stopping_{false};
  std::atomic<int> stream_clients_{0};
  std::atomic<long> streams_opened_{0};
  std::atomic<long> foreign_hosts_refused_{0};
  std::mutex connections_mutex_;
  std::condition_variable connection_ended_;
  std::atomic<int> connections_{0};  // changed under connections_mutex_; read by the request-head timeout
};

}  // namespace ballchain::view
