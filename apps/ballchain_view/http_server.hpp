// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The page's HTTP server, on its own threads: GET of the page's files (held
// in memory) and GET /events, a Server-Sent Events stream of the newest
// snapshot (LatestEvent). One thread accepts; each connection has its own
// thread with send and receive timeouts, so a slow, closed or reloaded
// browser tab only ever costs its own thread, never the LCM thread, and the
// view is a process apart from ballchain_server. HTTP/1.1 with
// "Connection: close" after each file: all a local page needs.

#include <atomic>
#include <condition_variable>
#include <map>
#include <mutex>
#include <string>
#include <thread>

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
  /// Takes ownership of `listen_fd` (a listening TCP socket).
  HttpServer(int listen_fd, WebFiles files, LatestEvent& events);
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

  /// Most connections served at once; more get 503 (a runaway client cannot
  /// make threads without bound).
  static constexpr int kMaxConnections = 32;

 private:
  void accept_loop();
  void serve(int fd);
  void stream_events(int fd);

  int listen_fd_;
  int wake_pipe_[2] = {-1, -1};
  WebFiles files_;
  LatestEvent& events_;
  std::thread acceptor_;
  std::atomic<bool> stopping_{false};
  std::atomic<int> stream_clients_{0};
  std::atomic<long> streams_opened_{0};
  std::mutex connections_mutex_;
  std::condition_variable connections_done_;
  int connections_ = 0;
};

}  // namespace ballchain::view
