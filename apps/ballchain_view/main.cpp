// SPDX-License-Identifier: BSD-3-Clause
// ballchain_view: the live 3D view in the browser (docs/view.md). Serves the
// page on 127.0.0.1 and pushes to it, --rate-hz times a second, a snapshot
// of the newest SHAPE, RAW, STATUS and TRUTH (live from LCM, or from an
// lcm-logger file with --replay). LCM is read on the main thread, the
// browsers are served on the HTTP server's threads (http_server.hpp): the
// one hands the other only the newest snapshot, so nothing a browser does
// reaches the LCM side, and ballchain_server, a process apart, never waits
// for the view. Runs until SIGINT/SIGTERM (or --duration-s).
#include <CLI/CLI.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <optional>
#include <string>
#include <thread>

#include "app_support.hpp"
#include "ballchain/lcm/convert.hpp"
#include "http_server.hpp"
#include "lcm_input.hpp"
#include "listen_socket.hpp"
#include "snapshot.hpp"
#include "web_files.hpp"

namespace {

constexpr const char* kProgram = "ballchain_view";
std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop.store(true); }

struct Options {
  std::string setup_path, lcm_url, prefix = "BALLCHAIN_", replay;
  int port = 8090, listen_fd = -1;
  double rate_hz = 40, chi_warn = 0.1, duration_s = 0;
};

int run(int argc, char** argv) {
  using ballchain::app::kExitRuntime;
  CLI::App app{"ballchain_view: the live 3D view of the chain in the browser (docs/view.md)"};
  Options o;
  app.add_option("--setup", o.setup_path, "setup file (sensor poses, the chain, the model's field)")->required();
  auto* port = app.add_option("--port", o.port, "TCP port on 127.0.0.1 (0: any free one)")
                   ->capture_default_str()
                   ->check(CLI::Range(0, 65535));
  app.add_option("--listen-fd", o.listen_fd, "serve on this already listening socket instead of --port")
      ->check(CLI::NonNegativeNumber)
      ->excludes(port);
  app.add_option("--lcm-url", o.lcm_url, "LCM provider URL");
  app.add_option("--channel-prefix", o.prefix, "channel prefix of the server (and the sim's TRUTH)")
      ->capture_default_str();
  app.add_option("--replay", o.replay, "play this lcm-logger file at its recorded pace instead of live LCM");
  app.add_option("--rate-hz", o.rate_hz, "snapshots pushed to the page per second")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 120.0));
  app.add_option("--chi-warn", o.chi_warn, "the page warns when chi is below this (weak observability)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--duration-s", o.duration_s, "stop after this many seconds (0: until Ctrl-C)")
      ->check(CLI::NonNegativeNumber);
  if (const int code = ballchain::app::parse_command_line(app, argc, argv, kProgram);
      code != ballchain::app::kContinue) {
    return code;
  }
  if (!ballchain::lcm::Channels::prefix_fits(o.prefix)) {
    return ballchain::app::usage_error(kProgram, "--channel-prefix: at most " +
                                                     std::to_string(ballchain::lcm::Channels::kMaxPrefixLength) +
                                                     " characters");
  }
  const std::optional<ballchain::Setup> setup = ballchain::app::load_setup(kProgram, o.setup_path);
  if (!setup) return ballchain::app::kExitUsage;

  const ballchain::lcm::Channels channels(o.prefix);
  ballchain::view::StreamState state(channels);
  std::optional<ballchain::view::LiveInput> live;
  std::optional<ballchain::view::LogReplay> replay;
  int listen_fd = -1;
  ballchain::view::BoundAddress address;
  ballchain::view::WebFiles files;
  try {
    // The inputs first: a bad log or LCM fails before a port is taken.
    if (o.replay.empty()) {
      live.emplace(o.lcm_url, channels, state);
    } else {
      replay.emplace(o.replay, state);
    }
    files = ballchain::view::load_web_files(ballchain::view::find_web_dir());
    listen_fd = o.listen_fd >= 0 ? ballchain::view::adopt_listening_socket(o.listen_fd)
                                 : ballchain::view::listen_on_loopback(o.port);
    address = ballchain::view::bound_address(listen_fd);  // the port --port 0 or the handed-in socket has
  } catch (const std::runtime_error& e) {  // InputError, ListenError, the page's files
    std::fprintf(stderr, "%s: %s\n", kProgram, e.what());
    return kExitRuntime;
  }
  const ballchain::view::Snapshots snapshots(
      *setup, {o.chi_warn, o.rate_hz, o.replay.empty() ? "live LCM, prefix " + o.prefix : "replay of " + o.replay});
  files["/scene.json"] = ballchain::view::web_file("application/json", ballchain::view::json_text(snapshots.scene()));

  ballchain::view::LatestEvent events;
  ballchain::view::HttpServer server(listen_fd, std::move(files), events, ballchain::view::host_names(address));
  server.start();
  std::printf("view: http://%s:%d/\n", address.host.c_str(), address.port);
  std::fflush(stdout);
  ballchain::lcm::on_stop_signals(on_signal);

  const std::int64_t start_ns = ballchain::lcm::steady_ns();
  const auto period_ns = static_cast<std::int64_t>(1e9 / o.rate_hz);
  std::int64_t next_ns = start_ns;
  long pushed = 0;
  bool replay_ended = false;
  while (!g_stop.load()) {
    std::int64_t now = ballchain::lcm::steady_ns();
    if (o.duration_s > 0 && now - start_ns > o.duration_s * 1e9) break;
    // Until the next snapshot is due (rounded up: no spinning), at most 10 ms.
    const int wait_ms = static_cast<int>(std::clamp<std::int64_t>((next_ns - now + 999999) / 1000000, 0, 10));
    if (live) {
      live->handle(wait_ms);
    } else {
      if (!replay_ended && !replay->advance(now)) {
        replay_ended = true;  // keep serving the last state until stopped
        std::fprintf(stderr, "%s: replayed %llu events from %s\n", kProgram,
                     static_cast<unsigned long long>(replay->events()), o.replay.c_str());
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(std::max(wait_ms, 1)));
    }
    now = ballchain::lcm::steady_ns();
    if (now < next_ns) continue;
    next_ns = std::max(next_ns + period_ns, now);  // after a stall, no burst to catch up
    if (server.stream_clients() == 0) continue;    // nobody watching: no snapshot work
    events.publish(snapshots.snapshot(state, (now - start_ns) * 1e-9, now));
    ++pushed;
  }
  server.stop();
  if (state.undecodable() > 0) {
    std::fprintf(stderr, "%s: %llu messages did not decode as ballchain's types (recorded before protocol 2?)\n",
                 kProgram, static_cast<unsigned long long>(state.undecodable()));
  }
  std::fprintf(stderr, "%s: stopped: %ld snapshots pushed, %ld page streams opened, %ld requests refused (Host)\n",
               kProgram, pushed, server.streams_opened(), server.foreign_hosts_refused());
  return ballchain::app::kExitOk;
}

}  // namespace

// Any exception that escapes is one line and exit 2 (app_support.hpp).
int main(int argc, char** argv) { return ballchain::app::run_guarded(kProgram, [&] { return run(argc, argv); }); }
