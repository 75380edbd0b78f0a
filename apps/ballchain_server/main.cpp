// SPDX-License-Identifier: BSD-3-Clause
// ballchain_server: reads the sensor board, estimates the chain's shape and
// publishes BALLCHAIN_RAW, BALLCHAIN_SHAPE and BALLCHAIN_STATUS on LCM
// (docs/design.md section 6, docs/host.md).
//
// Exit codes: 0 clean stop (SIGINT/SIGTERM, end of a replay); 1 runtime
// failure (device cannot be opened, LCM cannot start, a replay with nothing
// on its channel); 2 bad usage or setup.
#include <CLI/CLI.hpp>
#include <lcm/lcm-cpp.hpp>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <optional>
#include <string>

#include "app_support.hpp"
#include "ballchain/lcm/convert.hpp"
#include "ballchain/server/server.hpp"
#include "ballchain/setup.hpp"

namespace {

std::atomic<bool> g_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free, "the signal handler needs a lock-free flag");

void on_signal(int) { g_stop.store(true); }

int run(int argc, char** argv) {
  CLI::App app{"ballchain_server: sensor board -> shape estimates on LCM"};
  std::string setup_path, lcm_url;
  ballchain::server::ServerOptions options;
  app.add_option("--setup", setup_path, "setup file (YAML), e.g. calib/paper_config_I.yaml")->required();
  auto* device = app.add_option("--device", options.device, "serial device, e.g. /dev/ttyACM0 or a pty");
  app.add_option("--baud", options.baud, "baud rate (the firmware uses 1000000)")->capture_default_str();
  std::string estimator = "filter";
  app.add_option("--estimator", estimator,
                 "what SHAPE carries: filter (the tracking filter on the samples' times, docs/filter.md) or frame "
                 "(the per-frame estimate)")
      ->check(CLI::IsMember({"filter", "frame"}))
      ->capture_default_str();
  app.add_flag("--per-frame-channel", options.per_frame_channel,
               "with the filter, also publish the per-frame estimate on PREFIX + SHAPE_FRAME");
  app.add_option("--lcm-url", lcm_url, "LCM provider URL (default: LCM's, udpm://239.255.76.67:7667?ttl=0)");
  app.add_option("--channel-prefix", options.channel_prefix, "channel names are PREFIX + RAW, SHAPE, STATUS")
      ->capture_default_str();
  app.add_option("--status-period-s", options.status_period_s, "seconds between STATUS messages")
      ->capture_default_str()
      ->check(CLI::Range(0.01, 3600.0));
  auto* replay = app.add_option("--replay", options.replay_log,
                                "re-estimate the raw_field_t of this lcm-logger file (channel --replay-channel) "
                                "instead of reading a device");
  app.add_option("--replay-channel", options.replay_channel,
                 "the channel of the log to replay, whatever --channel-prefix (the output) is")
      ->capture_default_str()
      ->needs(replay);
  auto* lcm_input = app.add_option("--lcm-input", options.lcm_input,
                                   "take raw_field_t from this LCM channel instead of a device (e.g. from "
                                   "lcm-logplayer); RAW is not republished");
  device->excludes(replay);
  lcm_input->excludes(device);
  lcm_input->excludes(replay);
  app.add_option("--replay-speed", options.replay_speed, "replay pace: 1 as recorded, 0 as fast as possible")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1e6));
  app.add_option("--max-backlog-us", options.max_backlog_us,
                 "skip queued frames older than this when the estimator falls behind")
      ->capture_default_str()
      ->check(CLI::Range(0, 10000000));
  if (const int code = ballchain::app::parse_command_line(app, argc, argv, "ballchain_server");
      code != ballchain::app::kContinue) {
    return code;
  }
  if (options.device.empty() && options.replay_log.empty() && options.lcm_input.empty()) {
    return ballchain::app::usage_error("ballchain_server",
                                       CLI::RequiredError("--device (or --replay, or --lcm-input)").what());
  }
  options.estimator = estimator == "frame" ? ballchain::server::EstimatorKind::kPerFrame
                                           : ballchain::server::EstimatorKind::kFilter;
  if (!ballchain::lcm::Channels::prefix_fits(options.channel_prefix)) {
    std::fprintf(stderr, "ballchain_server: --channel-prefix: at most %zu characters (LCM channel names are <= 63)\n",
                 ballchain::lcm::Channels::kMaxPrefixLength);
    return 2;
  }
  if (!options.lcm_input.empty()) {  // reading what it publishes would feed its own output back
    const ballchain::lcm::Channels out(options.channel_prefix);
    for (const std::string* c : {&out.shape, &out.shape_frame, &out.status}) {
      if (options.lcm_input == *c) {
        std::fprintf(stderr, "ballchain_server: --lcm-input %s is one of the server's own output channels "
                             "(change --channel-prefix)\n", c->c_str());
        return 2;
      }
    }
  }

  const std::optional<ballchain::Setup> loaded = ballchain::app::load_setup("ballchain_server", setup_path);
  if (!loaded) return ballchain::app::kExitUsage;
  const ballchain::Setup& setup = *loaded;

  ::lcm::LCM lcm(lcm_url);
  if (!lcm.good()) {
    std::fprintf(stderr,
                 "ballchain_server: cannot start LCM on '%s' (no multicast route? see docs/host.md: "
                 "sudo ip route add 224.0.0.0/4 dev lo)\n",
                 lcm_url.empty() ? "default udpm" : lcm_url.c_str());
    return 1;
  }

  ballchain::lcm::on_stop_signals(on_signal);
  std::signal(SIGPIPE, SIG_IGN);

  try {
    ballchain::server::Server server(setup, options, lcm);
    const int code = server.run(g_stop);
    if (code == 0) std::fprintf(stderr, "ballchain_server: stopped: %s\n", server.summary_line().c_str());
    return code;
  } catch (const std::exception& e) {  // start-up only (estimator construction)
    std::fprintf(stderr, "ballchain_server: %s\n", e.what());
    return 2;
  }
}

}  // namespace

int main(int argc, char** argv) {
  return ballchain::app::run_guarded("ballchain_server", [&] { return run(argc, argv); });
}
