// SPDX-License-Identifier: BSD-3-Clause
// libFuzzer target: the replay path of ballchain_server on arbitrary bytes,
// as an lcm-logger file (read by LCM's own LogFile, as --replay does) and as
// one LCM message (--lcm-input), each event through RecordedFrames.
// Invariants: no crash, no sanitizer report (signed overflow included), no
// exception; a converted frame has 0..kMaxSensors sensors, and a sample is a
// finite reading exactly when its status is 0. Seeds: a small log of good
// and broken raw_field_t events (run_fuzz.cmake writes it with
// -DLCM_LOG_SEEDS; see make_seed below).
//   fuzz_replay_log -runs=1000000 corpus_replay/      (docs/reliability.md)
#include <sys/mman.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <lcm/lcm-cpp.hpp>
#include <string>
#include <vector>

#include "ballchain/raw_field_t.hpp"
#include "ballchain/server/recorded_frames.hpp"

#define CHECK(cond)                \
  do {                             \
    if (!(cond)) __builtin_trap(); \
  } while (0)

namespace {

void check_frame(const ballchain::server::QueuedFrame& q) {
  const ballchain::io::RawField& f = q.raw;
  CHECK(f.num_sensors >= 0 && f.num_sensors <= ballchain::io::kMaxSensors);
  for (int j = 0; j < f.num_sensors; ++j) {
    for (int a = 0; a < 3; ++a) CHECK(std::isfinite(f.field_T[j][a]) == (f.sensor_status[j] == 0));
  }
}

void convert(ballchain::server::RecordedFrames& frames, const void* data, int size) {
  ballchain::server::QueuedFrame q;
  if (frames.convert(data, size, 1000000000, &q) == ballchain::server::RecordedFrames::Result::kFrame) {
    check_frame(q);
  }
}

/// Where each input is written as a log file: a memory file (no file is
/// left behind however the fuzzer exits), opened by LogFile by its path.
const std::string& log_path() {
  static const std::string path = [] {
    const int fd = ::memfd_create("fuzz_replay_log", 0);
    if (fd < 0) std::abort();
    return "/proc/self/fd/" + std::to_string(fd);
  }();
  return path;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  ballchain::server::RecordedFrames frames({0x0C, 0x0D, 0x0E, 0x0F});
  convert(frames, data, static_cast<int>(size));  // one LCM message
  // The same bytes as a log file (LogFile reads a path).
  const std::string& path = log_path();
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  ::lcm::LogFile log(path, "r");
  if (!log.good()) return 0;
  for (int n = 0; n < 1000; ++n) {
    const ::lcm::LogEvent* event = log.readNextEvent();
    if (event == nullptr) break;
    convert(frames, event->data, event->datalen);
  }
  return 0;
}

// The seed corpus: written here when BALLCHAIN_FUZZ_SEED_DIR is set
// (run_fuzz.cmake; libFuzzer reads the corpus after this), so it always
// matches the current raw_field_t: good events, a saturated sample and one
// with num_sensors -1.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const char* dir = std::getenv("BALLCHAIN_FUZZ_SEED_DIR");
  if (dir == nullptr) return 0;
  ::lcm::LogFile log(std::string(dir) + "/seed.lcmlog", "w");
  if (!log.good()) return 0;
  for (int i = 0; i < 4; ++i) {
    ballchain::raw_field_t raw;
    raw.utime = 1000000 + 2000 * i;
    raw.board_utime = 2000 * i;
    raw.seq = i;
    raw.num_sensors = static_cast<std::int8_t>(i == 3 ? 0 : 4);
    const std::size_t n = i == 3 ? 0 : 4;
    raw.field_T.assign(n, std::vector<double>{1e-5, -2e-5, 3e-5});
    raw.sensor_status.assign(n, static_cast<std::int8_t>(i == 2 ? 6 : 0));
    raw.sample_utime.assign(n, raw.board_utime - 100);
    std::vector<std::uint8_t> buf(static_cast<std::size_t>(raw.getEncodedSize()));
    raw.encode(buf.data(), 0, static_cast<int>(buf.size()));
    if (i == 3) buf[28] = 0xFF;  // num_sensors -1 (after the fingerprint, utime, board_utime, seq)
    ::lcm::LogEvent ev;
    ev.eventnum = i;
    ev.timestamp = raw.utime;
    ev.channel = "BALLCHAIN_RAW";
    ev.datalen = static_cast<std::int32_t>(buf.size());
    ev.data = buf.data();
    log.writeEvent(&ev);
  }
  return 0;
}
