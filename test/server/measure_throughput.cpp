// SPDX-License-Identifier: BSD-3-Clause
// measure_throughput: ballchain_sim -> pty -> ballchain_server -> LCM -> here,
// at each rate for a few seconds; prints one line per rate: frames, drops,
// skipped estimates, server latency (frame arrival -> publish) p50/p99/max
// and end-to-end latency (sim writes the frame -> this process has the
// shape) p50/p99. Run it inside netns_run.sh (udpm on loopback).
//   measure_throughput --rates 500,1000,2000,3000,5000 --seconds 5 [--check]
// --check: exit 1 unless every rate has zero drops, >= 99% of frames
// estimated and server p99 <= 5 ms (lenient: ctest runs it beside others);
// --attempts N retries a failing rate up to N times (a loaded machine).
#include <signal.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <lcm/lcm-cpp.hpp>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "collector.hpp"
#include "process.hpp"

namespace {

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * (v.size() - 1))];
}

std::uint64_t field(const std::string& text, const std::string& name) {
  std::smatch m;
  if (std::regex_search(text, m, std::regex(name + " ([0-9]+)"))) return std::stoull(m[1]);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<int> rates = {500, 1000, 2000, 3000, 5000};
  double seconds = 5;
  bool check = false;
  int attempts = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--rates" && i + 1 < argc) {
      rates.clear();
      std::stringstream ss(argv[++i]);
      std::string r;
      while (std::getline(ss, r, ',')) rates.push_back(std::stoi(r));
    } else if (a == "--seconds" && i + 1 < argc) {
      seconds = std::stod(argv[++i]);
    } else if (a == "--attempts" && i + 1 < argc) {
      attempts = std::max(1, std::stoi(argv[++i]));
    } else if (a == "--check") {
      check = true;
    } else {
      std::fprintf(stderr, "usage: measure_throughput [--rates R1,R2] [--seconds S] [--check]\n");
      return 2;
    }
  }
  if (std::getenv("BALLCHAIN_TEST_NO_MULTICAST") != nullptr) {
    std::printf("skipped: no network namespace and no multicast route\n");
    return 0;
  }
  const std::string setup = std::string(BALLCHAIN_CALIB_DIR) + "/paper_config_I.yaml";
  const std::string dir = ballchain::test::make_temp_dir();
  bool ok = true;
  std::printf("%8s %9s %8s %8s %9s | %s | %s\n", "rate_hz", "frames", "dropped", "skipped", "estimated",
              "server latency p50/p99/max us", "sim->subscriber p50/p99 us");
  int index = 0;
  std::vector<int> schedule;  // each rate up to `attempts` times until it passes
  for (int rate : rates) schedule.push_back(rate);
  int attempt = 1;
  for (std::size_t k = 0; k < schedule.size(); ++k) {
    const int rate = schedule[k];
    const std::string url = "udpm://239.255.76.67:" + std::to_string(7900 + index) + "?ttl=0";
    const std::string prefix = "BENCH" + std::to_string(index++) + "_";
    ::lcm::LCM lcm(url);
    ballchain::test::Collector c(lcm, prefix);
    const std::string device = dir + "/board";
    ballchain::test::Process sim({BALLCHAIN_SIM_EXE, "--setup", setup, "--rate-hz", std::to_string(rate), "--link",
                                  device, "--lcm-url", url, "--channel-prefix", prefix},
                                 dir + "/sim.err");
    if (sim.read_line(5000).rfind("pty:", 0) != 0) {
      std::fprintf(stderr, "measure_throughput: ballchain_sim did not start\n");
      return 1;
    }
    ballchain::test::Process server({BALLCHAIN_SERVER_EXE, "--setup", setup, "--device", device, "--lcm-url", url,
                                     "--channel-prefix", prefix},
                                    dir + "/server.err");
    ballchain::test::spin(lcm, seconds);
    server.signal(SIGINT);
    const int code = server.wait(5000);
    ballchain::test::spin(lcm, 0.05);
    sim.signal(SIGTERM);
    sim.wait(5000);
    const std::string err = ballchain::test::read_file(dir + "/server.err");
    const std::string line = err.substr(std::min(err.find("stopped:"), err.size()));
    const std::uint64_t frames = field(line, "frames_ok"), dropped = field(line, "frames_dropped");
    const std::uint64_t skipped = field(line, "skipped frames"), estimates = field(line, "estimates");
    const double p50 = static_cast<double>(field(line, "latency p50")), p99 = static_cast<double>(field(line, "p99"));
    const double lmax = static_cast<double>(field(line, "max"));
    std::vector<double> e2e;
    for (const auto& s : c.shapes) {
      auto it = c.truth_utime.find(s.msg.seq);
      if (it != c.truth_utime.end()) e2e.push_back(static_cast<double>(s.receive_utime - it->second));
    }
    const double fraction = frames > 0 ? static_cast<double>(estimates) / frames : 0.0;
    std::printf("%8d %9llu %8llu %8llu %8.2f%% | %9.0f %6.0f %7.0f       | %8.0f %6.0f\n", rate,
                static_cast<unsigned long long>(frames), static_cast<unsigned long long>(dropped),
                static_cast<unsigned long long>(skipped), 100 * fraction, p50, p99, lmax, percentile(e2e, 0.5),
                percentile(e2e, 0.99));
    std::fflush(stdout);
    const bool good = code == 0 && frames > 0.9 * rate * seconds && dropped == 0 && fraction >= 0.99 && p99 <= 5000;
    if (!good && attempt < attempts) {  // a loaded machine: try again
      schedule.insert(schedule.begin() + static_cast<long>(k) + 1, rate);
      ++attempt;
      continue;
    }
    attempt = 1;
    if (!good) {
      std::fprintf(stderr, "rate %d failed (server exit %d): %s\n", rate, code, err.c_str());
      ok = false;
    }
  }
  std::system(("rm -rf " + dir).c_str());
  return (check && !ok) ? 1 : 0;
}
