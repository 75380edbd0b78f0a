// SPDX-License-Identifier: BSD-3-Clause
// ballchain_monitor: the demo's live view. Subscribes to PREFIX SHAPE (the
// filter's estimate by default), SHAPE_FRAME (the per-frame estimate, when
// the server publishes it), TRUTH and STATUS and prints, a few times a
// second, the newest estimate against the truth of the same frame (when a
// simulated board publishes it): phi, psi, tip, tip error in mm and % of the
// chain length (and the per-frame estimate's error beside it), frame and
// estimate rates, latency. At the end, the error of each. Runs until
// SIGINT/SIGTERM (or --duration-s).
#include <CLI/CLI.hpp>
#include <lcm/lcm-cpp.hpp>

#include <atomic>
#include <cmath>
#include <csignal>
#include <cstring>
#include <cstdio>
#include <map>
#include <optional>
#include <string>

#include "ballchain/constants.hpp"
#include "app_support.hpp"
#include "ballchain/lcm/convert.hpp"
#include "ballchain/setup.hpp"

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop.store(true); }
using ballchain::kDegPerRad;

// Tip error against the truth of the same frame, over the run.
struct ErrorStats {
  std::uint64_t count = 0, matched = 0;
  double sum_err2_m2 = 0, max_err_m = 0, last_err_m = -1;
};

struct View {
  ballchain::shape_t shape;
  bool have_shape = false;
  std::map<std::int32_t, ballchain::shape_t> truth;  // recent truth by seq
  ballchain::status_t status;
  bool have_status = false;
  ErrorStats shape_err, frame_err;  // SHAPE, SHAPE_FRAME

  // Raw-buffer handlers: a typed subscription's decoder would throw out of
  // LCM's dispatch on a message with a negative count (convert.hpp).
  template <typename Message>
  static bool decode(const ::lcm::ReceiveBuffer* rbuf, Message& m) {
    return ballchain::lcm::decode_checked(rbuf->data, static_cast<int>(rbuf->data_size), m) ==
           ballchain::lcm::Decoded::kOk;
  }
  void on_shape(const ::lcm::ReceiveBuffer* rbuf, const std::string&) {
    ballchain::shape_t m;
    if (!decode(rbuf, m)) return;
    shape = m;
    have_shape = true;
    count(m, shape_err);
  }
  void on_frame(const ::lcm::ReceiveBuffer* rbuf, const std::string&) {
    ballchain::shape_t m;
    if (decode(rbuf, m)) count(m, frame_err);
  }
  void count(const ballchain::shape_t& m, ErrorStats& s) const {
    ++s.count;
    const auto it = truth.find(m.seq);
    if (it == truth.end()) return;
    const double e = error_m(m, it->second);
    s.sum_err2_m2 += e * e;
    s.max_err_m = std::max(s.max_err_m, e);
    s.last_err_m = e;
    ++s.matched;
  }
  void on_truth(const ::lcm::ReceiveBuffer* rbuf, const std::string&) {
    ballchain::shape_t m;
    if (!decode(rbuf, m)) return;
    truth[m.seq] = std::move(m);
    while (truth.size() > 4096) truth.erase(truth.begin());
  }
  void on_status(const ::lcm::ReceiveBuffer* rbuf, const std::string&) {
    ballchain::status_t m;
    if (!decode(rbuf, m)) return;
    status = std::move(m);
    have_status = true;
  }
  static double error_m(const ballchain::shape_t& a, const ballchain::shape_t& b) {
    return std::sqrt(std::pow(a.tip_m[0] - b.tip_m[0], 2) + std::pow(a.tip_m[1] - b.tip_m[1], 2) +
                     std::pow(a.tip_m[2] - b.tip_m[2], 2));
  }
};

}  // namespace

namespace {

int run(int argc, char** argv) {
  CLI::App app{"ballchain_monitor: live estimates against the truth"};
  std::string lcm_url, prefix = "BALLCHAIN_", setup_path;
  double rate_hz = 4, duration_s = 0;
  app.add_option("--setup", setup_path, "setup file (for the chain length)")->required();
  app.add_option("--lcm-url", lcm_url, "LCM provider URL");
  app.add_option("--channel-prefix", prefix, "channel prefix")->capture_default_str();
  app.add_option("--rate-hz", rate_hz, "lines per second")->capture_default_str()->check(CLI::Range(0.1, 100.0));
  app.add_option("--duration-s", duration_s, "stop after this many seconds (0: until Ctrl-C)");
  if (const int code = ballchain::app::parse_command_line(app, argc, argv, "ballchain_monitor");
      code != ballchain::app::kContinue) {
    return code;
  }
  const std::optional<ballchain::Setup> setup = ballchain::app::load_setup("ballchain_monitor", setup_path);
  if (!setup) return ballchain::app::kExitUsage;
  const double length_m = setup->chain.length_m();
  ::lcm::LCM lcm(lcm_url);
  if (!lcm.good()) {
    std::fprintf(stderr, "ballchain_monitor: cannot start LCM (see docs/host.md)\n");
    return 1;
  }
  ballchain::lcm::on_stop_signals(on_signal);

  View v;
  const ballchain::lcm::Channels ch(prefix);
  lcm.subscribe(ch.shape, &View::on_shape, &v);
  lcm.subscribe(ch.shape_frame, &View::on_frame, &v);
  lcm.subscribe(ch.truth, &View::on_truth, &v);
  lcm.subscribe(ch.status, &View::on_status, &v);
  const std::int64_t start_ns = ballchain::lcm::steady_ns();
  std::int64_t next_ns = start_ns;
  int lines = 0;
  while (!g_stop.load()) {
    lcm.handleTimeout(10);
    const std::int64_t now = ballchain::lcm::steady_ns();
    if (duration_s > 0 && now - start_ns > duration_s * 1e9) break;
    if (now < next_ns) continue;
    next_ns = now + static_cast<std::int64_t>(1e9 / rate_hz);
    if (!v.have_shape) {
      if (now - start_ns > 3e9 && lines == 0) {
        std::printf("waiting for %s ... (is ballchain_server running on this LCM URL?)\n", ch.shape.c_str());
        lines = -1;
      }
      continue;
    }
    if (lines <= 0 || lines % 20 == 0) {
      std::printf("%6s | %15s | %15s | %24s | %16s | %7s %7s | %12s | %s\n", "t (s)", "phi est/true deg",
                  "psi est/true deg", "tip est (mm, world)", "tip err mm (% L)", "frm/s", "est/s", "lat p50/max us",
                  "status");
      if (lines < 0) lines = 0;
    }
    ++lines;
    const ballchain::shape_t& s = v.shape;
    const auto it = v.truth.find(s.seq);
    char phi[32], psi[32], err[48];
    if (it != v.truth.end()) {
      const double e = View::error_m(s, it->second);
      std::snprintf(phi, sizeof phi, "%7.1f %7.1f", s.phi_rad * kDegPerRad, it->second.phi_rad * kDegPerRad);
      std::snprintf(psi, sizeof psi, "%7.1f %7.1f", s.psi_rad * kDegPerRad, it->second.psi_rad * kDegPerRad);
      std::snprintf(err, sizeof err, "%6.2f (%5.2f%%)", 1e3 * e, 100 * e / length_m);
      if (v.frame_err.last_err_m >= 0) {
        const std::size_t n = std::strlen(err);
        std::snprintf(err + n, sizeof err - n, " frame %.2f", 1e3 * v.frame_err.last_err_m);
      }
    } else {
      std::snprintf(phi, sizeof phi, "%7.1f     n/a", s.phi_rad * kDegPerRad);
      std::snprintf(psi, sizeof psi, "%7.1f     n/a", s.psi_rad * kDegPerRad);
      std::snprintf(err, sizeof err, "%16s", "no truth");
    }
    char saturated[48] = "";
    if (v.have_status && v.status.samples_saturated > 0) {
      std::snprintf(saturated, sizeof saturated, ", %lld saturated samples",
                    static_cast<long long>(v.status.samples_saturated));
    }
    std::printf("%6.1f | %s | %s | %7.1f %7.1f %8.1f | %16s | %7.0f %7.0f | %5.0f %6.0f | %s%s%s\n",
                (now - start_ns) * 1e-9, phi, psi, 1e3 * s.tip_m[0], 1e3 * s.tip_m[1], 1e3 * s.tip_m[2], err,
                v.have_status ? v.status.frame_rate_hz : 0.0, v.have_status ? v.status.estimate_rate_hz : 0.0,
                v.have_status ? v.status.latency_p50_us : 0.0, v.have_status ? v.status.latency_max_us : 0.0,
                ballchain::lcm::status_text(s), v.have_status && !v.status.device_connected ? ", DEVICE DISCONNECTED" : "",
                saturated);
    std::fflush(stdout);
  }
  auto summary = [&](const char* what, const ErrorStats& e) {
    if (e.matched > 0) {
      const double rms = std::sqrt(e.sum_err2_m2 / e.matched);
      std::printf("monitor: %s: %llu estimates, %llu with truth: tip error rms %.2f mm (%.2f%% of L), max %.2f mm\n",
                  what, static_cast<unsigned long long>(e.count), static_cast<unsigned long long>(e.matched), 1e3 * rms,
                  100 * rms / length_m, 1e3 * e.max_err_m);
    } else {
      std::printf("monitor: %s: %llu estimates\n", what, static_cast<unsigned long long>(e.count));
    }
  };
  summary(v.shape.source == ballchain::lcm::kSourceFilter ? "filter (SHAPE)" : "SHAPE", v.shape_err);
  if (v.frame_err.count > 0) summary("per-frame (SHAPE_FRAME)", v.frame_err);
  return 0;
}

}  // namespace

// Any exception that escapes is one line and exit 2 (app_support.hpp).
int main(int argc, char** argv) {
  return ballchain::app::run_guarded("ballchain_monitor", [&] { return run(argc, argv); });
}
