// SPDX-License-Identifier: BSD-3-Clause
// The replay: the raw_field_t events of an lcm-logger file re-estimated in
// order, paced by the log's timestamps (or as fast as they go).

#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <set>
#include <string>
#include <thread>

#include <lcm/lcm-cpp.hpp>

#include "ballchain/lcm/convert.hpp"
#include "ballchain/server/recorded_frames.hpp"
#include "reader.hpp"
#include "worker.hpp"

namespace ballchain::server::detail {
namespace {

using lcm::steady_ns;

// Sleeps until steady `due_ns`, in slices, so `stop` (SIGINT) is seen
// within 50 ms. False when stopped.
bool sleep_until(std::int64_t due_ns, const std::atomic<bool>& stop) {
  for (;;) {
    if (stop.load(std::memory_order_relaxed)) return false;
    const std::int64_t left = due_ns - steady_ns();
    if (left <= 0) return true;
    std::this_thread::sleep_for(std::chrono::nanoseconds(std::min<std::int64_t>(left, 50000000)));
  }
}

}  // namespace

/// Re-estimates the raw_field_t events on c.options.replay_channel of a log.
/// A log with none is an error that names the channels it does have (the
/// output prefix never renames the input); a file in which LCM finds no
/// event at all is "not an lcm log". Malformed events are skipped and
/// counted (frames_malformed).
int replay_log(const ReaderContext& c, Worker& worker, const std::atomic<bool>& stop) {
  struct stat st {};
  if (::stat(c.options.replay_log.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
    c.log.line(c.options.replay_log + ": cannot read the lcm-logger file (not a regular file)");
    return 1;
  }
  ::lcm::LogFile log_file(c.options.replay_log, "r");
  if (!log_file.good()) {
    c.log.line(c.options.replay_log + ": cannot read the lcm-logger file");
    return 1;
  }
  c.counts.update([](SourceCounts& s) { s.connected = true; });
  const std::string& channel = c.options.replay_channel;
  constexpr std::size_t kMaxChannelNames = 16;  // named in the error; a hostile log has any number
  std::set<std::string> other_channels;
  std::uint64_t events = 0, decoded = 0, undecodable = 0, malformed = 0;
  bool paced = false;
  std::int64_t anchor_log_utime = 0, anchor_ns = 0;
  const std::int64_t max_pause_ns = static_cast<std::int64_t>(kMaxReplayPauseS * 1e9);
  RecordedFrames frames(setup_addresses(c.setup));
  while (!stop.load(std::memory_order_relaxed)) {
    const ::lcm::LogEvent* event = log_file.readNextEvent();
    if (event == nullptr) break;
    ++events;
    if (event->channel != channel) {
      if (other_channels.size() < kMaxChannelNames) other_channels.insert(event->channel);
      continue;
    }
    if (c.options.replay_speed > 0) {  // pace by the log's timestamps
      const std::int64_t now = steady_ns();
      // In double: hostile timestamps must not overflow the arithmetic.
      const double due_ns = paced ? static_cast<double>(anchor_ns) +
                                        (static_cast<double>(event->timestamp) - anchor_log_utime) * 1000.0 /
                                            c.options.replay_speed
                                  : static_cast<double>(now);
      // A jump forward beyond kMaxReplayPauseS, or back in time: pace on
      // from this event instead of waiting (10^15 us would be 30 years).
      if (!paced || due_ns < static_cast<double>(now) - max_pause_ns ||
          due_ns > static_cast<double>(now) + max_pause_ns) {
        paced = true;
        anchor_log_utime = event->timestamp;
        anchor_ns = now;
      } else if (!sleep_until(static_cast<std::int64_t>(due_ns), stop)) {
        break;
      }
    }
    QueuedFrame q;
    const RecordedFrames::Result r = frames.convert(event->data, event->datalen, steady_ns(), &q);
    if (r == RecordedFrames::Result::kUndecodable) {
      ++undecodable;
      continue;
    }
    if (r == RecordedFrames::Result::kMalformed) {
      ++malformed;
      c.counts.update([](SourceCounts& s) { ++s.stream.frames_malformed; });
      c.log.print("replay-malformed", c.options.replay_log + ": skipped a malformed raw_field_t event (" +
                                          std::to_string(malformed) + " so far; e.g. num_sensors out of range)");
      continue;
    }
    ++decoded;
    c.counts.update([&](SourceCounts& s) {
        ++s.stream.frames_ok;
        s.stream.samples_saturated = frames.samples_saturated();
      });
    worker.estimate_and_publish(q);
  }
  if (decoded == 0 && !stop.load(std::memory_order_relaxed)) {
    if (events == 0 && st.st_size > 0) {  // LCM found no event header in the whole file
      c.log.line(c.options.replay_log + ": not an lcm log (no lcm-logger event in its " + std::to_string(st.st_size) +
                 " bytes)");
      return 1;
    }
    std::string line = c.options.replay_log + ": no raw_field_t to replay on " + channel;
    if (undecodable > 0 || malformed > 0) {
      line += " (" + std::to_string(undecodable + malformed) +
              " events did not decode as raw_field_t or were malformed: recorded before protocol 2?)";
    } else if (other_channels.empty()) {
      line += ": the log has no events";
    } else {
      line += "; the log has ";
      for (auto it = other_channels.begin(); it != other_channels.end(); ++it) {
        line += (it == other_channels.begin() ? "" : ", ") + *it;
      }
      if (other_channels.size() == kMaxChannelNames) line += ", ...";
      line += " (choose one with --replay-channel)";
    }
    c.log.line(line);
    return 1;
  }
  if (undecodable > 0) {
    c.log.line(c.options.replay_log + ": " + std::to_string(undecodable) + " " + channel +
               " events did not decode as raw_field_t");
  }
  if (malformed > 0) {
    c.log.line(c.options.replay_log + ": " + std::to_string(malformed) + " malformed " + channel +
               " events skipped");
  }
  c.log.line("replayed " + std::to_string(decoded) + " frames from " + c.options.replay_log + " (" + channel + ")");
  worker.publish_status(steady_ns());
  return 0;
}

}  // namespace ballchain::server::detail
