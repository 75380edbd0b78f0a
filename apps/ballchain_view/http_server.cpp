// SPDX-License-Identifier: BSD-3-Clause
#include "http_server.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <functional>
#include <system_error>
#include <thread>

namespace ballchain::view {
namespace {

constexpr std::size_t kMaxRequestBytes = 8192;
// A connection holds one of kMaxConnections from accept on, so one that has
// not sent its request head in time is closed (a browser sends it at once).
// The time shrinks as the slots fill: 1 s while at most half are busy, then
// linearly down to 100 ms when all are. Half-open connections (slowloris)
// then give up their slots every 100 ms, and a real request, queued in the
// kernel behind them, is accepted within a fraction of a second (its head,
// sent right after connecting, is already there).
constexpr std::chrono::milliseconds kHeadTimeoutRelaxed{1000};
constexpr std::chrono::milliseconds kHeadTimeoutFull{100};
constexpr int kRelaxedConnections = HttpServer::kMaxConnections / 2;
// How often a connection waiting for its head looks at the load again: it
// may have risen since the accept.
constexpr std::chrono::milliseconds kHeadRecheck{50};
// The event stream's kernel send buffer (the kernel doubles it): a few
// snapshots. Beyond it a slow browser's send blocks, and the mailbox keeps
// only the newest snapshot: it skips rather than falls behind (the
// autotuned default on loopback queued megabytes, tens of seconds).
constexpr int kStreamSendBufferBytes = 16 * 1024;
// A browser that takes longer than this to accept data is dropped (it
// reconnects by itself when it can: EventSource retries).
constexpr int kSendTimeoutMs = 2000;
constexpr auto kKeepAlivePeriod = std::chrono::seconds(5);

bool send_all(int fd, const char* data, std::size_t size) {
  while (size > 0) {
    const ssize_t n = ::send(fd, data, size, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;  // error, peer gone, or SO_SNDTIMEO expired
    data += n;
    size -= static_cast<std::size_t>(n);
  }
  return true;
}
bool send_all(int fd, const std::string& text) { return send_all(fd, text.data(), text.size()); }

// The time a connection has for its request head while `busy` connections are open.
std::chrono::milliseconds head_timeout(int busy) {
  constexpr int kPressed = HttpServer::kMaxConnections - kRelaxedConnections;
  const int over = std::clamp(busy - kRelaxedConnections, 0, kPressed);
  return kHeadTimeoutRelaxed - (kHeadTimeoutRelaxed - kHeadTimeoutFull) * over / kPressed;
}

// The request line and headers, up to the blank line; empty on timeout
// (head_timeout of the connections open now), close or an oversized request.
std::string read_request_head(int fd, const std::atomic<int>& connections) {
  using std::chrono::milliseconds;
  const auto accepted = std::chrono::steady_clock::now();
  std::string head;
  char buffer[2048];
  while (head.find("\r\n\r\n") == std::string::npos) {
    const auto left = std::chrono::ceil<milliseconds>(accepted + head_timeout(connections.load()) -
                                                      std::chrono::steady_clock::now());
    if (left.count() <= 0 || head.size() > kMaxRequestBytes) return {};
    pollfd p{fd, POLLIN, 0};
    const int ready = ::poll(&p, 1, static_cast<int>(std::min(left, kHeadRecheck).count()));
    if (ready < 0 && errno != EINTR) return {};
    if (ready <= 0) continue;  // the timeout is looked at again
    const ssize_t n = ::recv(fd, buffer, sizeof buffer, 0);
    if (n <= 0) return {};
    head.append(buffer, static_cast<std::size_t>(n));
  }
  return head;
}

// A plain-text answer whose body is the status and, when given, why.
std::string status_response(const char* status, const std::string& reason = {}) {
  const std::string body = std::string(status) + (reason.empty() ? "" : ": " + reason) + "\n";
  return std::string("HTTP/1.1 ") + status + "\r\nContent-Type: text/plain\r\nContent-Length: " +
         std::to_string(body.size()) + "\r\nConnection: close\r\n\r\n" + body;
}

// True when the peer has closed its end (or sent something we never expect).
bool peer_closed(int fd) {
  pollfd p{fd, POLLIN | POLLRDHUP, 0};
  if (::poll(&p, 1, 0) <= 0) return false;
  if (p.revents & (POLLRDHUP | POLLHUP | POLLERR)) return true;
  char byte;
  return ::recv(fd, &byte, 1, MSG_DONTWAIT) == 0;
}

std::string lower_case(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(), [](unsigned char c) { return std::tolower(c); });
  return text;
}

// The value of a request header (case-insensitive name; the first if
// repeated) without surrounding blanks, or empty.
std::string header_value(const std::string& head, const std::string& name) {
  std::size_t at = head.find("\r\n");
  while (at != std::string::npos && at + 2 < head.size()) {
    const std::size_t end = head.find("\r\n", at + 2);
    const std::string line = head.substr(at + 2, end - at - 2);
    const std::size_t colon = line.find(':');
    if (colon == name.size() && std::equal(name.begin(), name.end(), line.begin(), [](char a, char b) {
          return std::tolower(static_cast<unsigned char>(a)) == std::tolower(static_cast<unsigned char>(b));
        })) {
      const std::size_t first = line.find_first_not_of(" \t", colon + 1);
      return first == std::string::npos ? std::string() : line.substr(first, line.find_last_not_of(" \t") + 1 - first);
    }
    at = end;
  }
  return {};
}

}  // namespace

WebFile web_file(std::string content_type, std::string body) {
  char etag[24];
  std::snprintf(etag, sizeof etag, "\"%016zx\"", std::hash<std::string>{}(body));
  return WebFile{std::move(content_type), std::move(body), etag};
}

HttpServer::HttpServer(int listen_fd, WebFiles files, LatestEvent& events, std::vector<std::string> allowed_hosts)
    : listen_fd_(listen_fd), files_(std::move(files)), events_(events) {
  std::string names;
  for (const std::string& host : allowed_hosts) {
    allowed_hosts_.push_back(lower_case(host));
    names += (names.empty() ? "" : ", ") + allowed_hosts_.back();
  }
  forbidden_response_ = status_response("403 Forbidden", "the Host header must be one of " + names +
                                                             " (this machine's names for the view)");
  if (::pipe2(wake_pipe_, O_CLOEXEC) != 0) throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
}

HttpServer::~HttpServer() {
  stop();
  ::close(listen_fd_);
  ::close(wake_pipe_[0]);
  ::close(wake_pipe_[1]);
}

void HttpServer::start() { acceptor_ = std::thread([this] { accept_loop(); }); }

void HttpServer::stop() {
  {
    std::lock_guard<std::mutex> lock(connections_mutex_);  // wait_for_free_slot() cannot miss it
    if (stopping_.exchange(true)) return;
  }
  connection_ended_.notify_all();
  const char byte = 0;
  (void)!::write(wake_pipe_[1], &byte, 1);
  events_.stop();
  if (acceptor_.joinable()) acceptor_.join();
  std::unique_lock<std::mutex> lock(connections_mutex_);
  connection_ended_.wait(lock, [&] { return connections_.load() == 0; });
}

// Accepts only while a slot is free: beyond, connections wait in the
// kernel's accept queue (listen_socket.cpp), in order, instead of being
// refused (a slowloris client reconnecting at once would take every slot
// that frees before a page request could).
void HttpServer::accept_loop() {
  while (wait_for_free_slot()) {
    pollfd p[2] = {{listen_fd_, POLLIN, 0}, {wake_pipe_[0], POLLIN, 0}};
    if (::poll(p, 2, -1) < 0) {
      if (errno == EINTR) continue;
      return;
    }
    if (p[1].revents != 0) return;
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (fd < 0) {
      // Out of descriptors: the listening socket stays readable, so wait
      // rather than spin; otherwise the client gave up already.
      if (errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      continue;
    }
    const timeval send_timeout{kSendTimeoutMs / 1000, (kSendTimeoutMs % 1000) * 1000};
    ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &send_timeout, sizeof send_timeout);
    {
      std::lock_guard<std::mutex> lock(connections_mutex_);
      ++connections_;
    }
    // Detached: stop() waits for the count, each thread ends within its timeouts.
    auto finished = [this, fd] {
      ::close(fd);
      {
        std::lock_guard<std::mutex> lock(connections_mutex_);
        --connections_;
      }
      connection_ended_.notify_all();  // the acceptor waiting for a slot, stop() for the last one
    };
    try {
      std::thread([this, fd, finished] {
        serve(fd);
        finished();
      }).detach();
    } catch (const std::system_error&) {  // no thread to be had: refuse this one
      finished();
    }
  }
}

bool HttpServer::wait_for_free_slot() {
  std::unique_lock<std::mutex> lock(connections_mutex_);
  connection_ended_.wait(lock, [&] { return stopping_.load() || connections_.load() < kMaxConnections; });
  return !stopping_.load();
}

void HttpServer::serve(int fd) {
  const std::string head = read_request_head(fd, connections_);
  const std::size_t line_end = head.find("\r\n");
  const std::size_t sp1 = head.find(' ');
  const std::size_t sp2 = sp1 == std::string::npos ? sp1 : head.find(' ', sp1 + 1);
  if (head.empty() || sp2 == std::string::npos || sp2 > line_end) {
    if (!head.empty()) send_all(fd, status_response("400 Bad Request"));
    return;
  }
  if (!host_allowed(head)) {
    ++foreign_hosts_refused_;
    send_all(fd, forbidden_response_);
    return;
  }
  const std::string method = head.substr(0, sp1);
  std::string path = head.substr(sp1 + 1, sp2 - sp1 - 1);
  path = path.substr(0, path.find('?'));
  if (method != "GET" && method != "HEAD") {
    send_all(fd, status_response("405 Method Not Allowed"));
    return;
  }
  if (path == "/events" && method == "GET") {
    if (take_stream_slot()) {
      stream_events(fd);
      --stream_clients_;
    } else {
      send_all(fd, status_response("503 Service Unavailable",
                                   "at most " + std::to_string(kMaxStreams) + " event streams (the other " +
                                       std::to_string(kMaxConnections - kMaxStreams) +
                                       " connections are kept for the page's files)"));
    }
    return;
  }
  if (path == "/") path = "/index.html";
  const auto it = files_.find(path);
  if (it == files_.end()) {
    send_all(fd, status_response("404 Not Found"));
    return;
  }
  const WebFile& file = it->second;
  // no-cache: the browser asks every time, and keeps its copy on a 304.
  if (!file.etag.empty() && header_value(head, "If-None-Match") == file.etag) {
    send_all(fd, "HTTP/1.1 304 Not Modified\r\nETag: " + file.etag +
                     "\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n");
    return;
  }
  const std::string header = "HTTP/1.1 200 OK\r\nContent-Type: " + file.content_type +
                             "\r\nContent-Length: " + std::to_string(file.body.size()) + "\r\nETag: " + file.etag +
                             "\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n";
  if (send_all(fd, header) && method == "GET") send_all(fd, file.body);
}

// DNS rebinding: a page of another site whose name has been re-pointed at
// 127.0.0.1 reaches this socket, but its browser sends that name as Host.
bool HttpServer::host_allowed(const std::string& head) const {
  const std::string host = lower_case(header_value(head, "Host"));
  return std::find(allowed_hosts_.begin(), allowed_hosts_.end(), host) != allowed_hosts_.end();
}

bool HttpServer::take_stream_slot() {
  std::lock_guard<std::mutex> lock(connections_mutex_);
  if (stream_clients_.load() >= kMaxStreams) return false;
  ++stream_clients_;
  return true;
}

void HttpServer::stream_events(int fd) {
  ::setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &kStreamSendBufferBytes, sizeof kStreamSendBufferBytes);
  // retry: the browser reconnects 1 s after a dropped stream.
  if (!send_all(fd, "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-cache\r\n"
                    "Connection: close\r\n\r\nretry: 1000\n\n")) {
    return;
  }
  ++streams_opened_;
  std::uint64_t version = 0;
  auto last_sent = std::chrono::steady_clock::now();
  while (!stopping_.load() && !peer_closed(fd)) {
    const std::shared_ptr<const std::string> snapshot = events_.wait_newer(&version, std::chrono::milliseconds(500));
    bool ok = true;
    if (snapshot) {
      ok = send_all(fd, "data: " + *snapshot + "\n\n");
      last_sent = std::chrono::steady_clock::now();
    } else if (std::chrono::steady_clock::now() - last_sent > kKeepAlivePeriod) {
      ok = send_all(fd, ": keep-alive\n\n");  // finds a vanished peer while the stream is idle
      last_sent = std::chrono::steady_clock::now();
    }
    if (!ok) break;
  }
}

}  // namespace ballchain::view
