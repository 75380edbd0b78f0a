// SPDX-License-Identifier: BSD-3-Clause
// The LCM input: raw_field_t from another process (a recorder, a second
// daemon, a test) into the ring, as the serial reader does with the board's.

#include <chrono>
#include <string>
#include <thread>

#include <lcm/lcm-cpp.hpp>

#include "ballchain/lcm/convert.hpp"
#include "ballchain/server/recorded_frames.hpp"
#include "reader.hpp"

namespace ballchain::server::detail {

using lcm::steady_ns;

// `device_connected` means a message arrived within the last second.
void read_lcm(::lcm::LCM& lcm, const ReaderContext& c, const std::atomic<bool>& stop) {
  RecordedFrames frames(setup_addresses(c.setup));
  std::int64_t last_message_ns = -1;
  std::uint64_t undecodable = 0;
  struct Handler {
    const ReaderContext& c;
    RecordedFrames& frames;
    std::int64_t& last_message_ns;
    std::uint64_t& undecodable;
    void on_raw(const ::lcm::ReceiveBuffer* rbuf, const std::string& channel) {
      const std::int64_t now = steady_ns();
      last_message_ns = now;
      QueuedFrame q;
      const RecordedFrames::Result r =
          frames.convert(rbuf->data, static_cast<int>(rbuf->data_size), now, &q);
      if (r == RecordedFrames::Result::kUndecodable) {
        ++undecodable;
        c.log.print("lcm-input-undecodable", channel + ": " + std::to_string(undecodable) +
                                                   " messages did not decode as raw_field_t (protocol 2)");
        return;
      }
      if (r == RecordedFrames::Result::kMalformed) {
        const std::uint64_t malformed = c.counts.update([](SourceCounts& s) { return ++s.stream.frames_malformed; });
        c.log.print("lcm-input-malformed", channel + ": " + std::to_string(malformed) +
                                                 " malformed raw_field_t skipped (e.g. num_sensors out of range)");
        return;
      }
      c.counts.update([&](SourceCounts& s) {
        ++s.stream.frames_ok;
        s.stream.samples_saturated = frames.samples_saturated();
        s.connected = true;
      });
      c.ring.push(q);
    }
  } handler{c, frames, last_message_ns, undecodable};
  ::lcm::Subscription* sub = lcm.subscribe(c.options.lcm_input, &Handler::on_raw, &handler);
  while (!stop.load(std::memory_order_relaxed)) {
    if (lcm.handleTimeout(50) < 0 && !stop.load(std::memory_order_relaxed)) {  // a signal (Ctrl-C) is no failure
      c.log.print("lcm-handle", "LCM input " + c.options.lcm_input + ": receiving failed");
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    const bool recent = last_message_ns >= 0 && steady_ns() - last_message_ns < 1000000000;
    c.counts.update([&](SourceCounts& s) { s.connected = recent; });
  }
  lcm.unsubscribe(sub);
}

}  // namespace ballchain::server::detail
