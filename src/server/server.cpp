// SPDX-License-Identifier: BSD-3-Clause
// Server: a reader (serial, LCM input or a log's replay: reader.hpp) and the
// worker thread (worker.hpp: estimate, publish), wired here. See server.hpp
// for the contract.
#include "ballchain/server/server.hpp"

#include <cinttypes>
#include <cstdio>
#include <stdexcept>
#include <thread>

#include "ballchain/io/serial_port.hpp"
#include "ballchain/lcm/convert.hpp"
#include "ballchain/server/frame_ring.hpp"
#include "reader.hpp"
#include "worker.hpp"

namespace ballchain::server {

std::vector<int> detail::setup_addresses(const Setup& setup) {
  std::vector<int> out;
  for (const SensorSpec& s : setup.sensors) out.push_back(s.i2c_address);
  return out;
}

struct Server::Impl {
  Impl(const Setup& s, ServerOptions o, ::lcm::LCM& l)
      : setup(s),
        options(std::move(o)),
        lcm(l),
        channels(options.channel_prefix),
        log(options.log),
        worker(setup, options, lcm, channels, log, ring, counts) {}

  detail::ReaderContext reader_context() { return {setup, options, log, ring, counts}; }

  /// The two threads: `reader` fills the ring until `stop`, the worker
  /// estimates.
  template <typename Reader>
  void run_threads(Reader reader, bool republish_raw) {
    std::thread thread([this, republish_raw] { worker.run(republish_raw); });
    reader();
    ring.close();
    thread.join();
  }

  const Setup setup;
  const ServerOptions options;
  ::lcm::LCM& lcm;
  const lcm::Channels channels;
  RateLimitedLog log;
  FrameRing ring;
  detail::SharedCounts counts;
  detail::Worker worker;  // last: it refers to the members above
};

namespace {
const ServerOptions& checked(const ServerOptions& options) {
  if (std::string why; !options.IsValid(&why)) throw std::invalid_argument(why);
  return options;
}
}  // namespace

Server::Server(const Setup& setup, ServerOptions options, ::lcm::LCM& lcm)
    : impl_(std::make_unique<Impl>(setup, checked(options), lcm)) {}

Server::~Server() = default;  // here, where Impl is complete

int Server::run(const std::atomic<bool>& stop) {
  Impl& s = *impl_;
  if (!s.options.replay_log.empty()) return detail::replay_log(s.reader_context(), s.worker, stop);
  if (!s.options.lcm_input.empty()) {
    s.log.line("reading raw_field_t from LCM channel " + s.options.lcm_input + "; publishing " + s.channels.shape +
               ", " + s.channels.status);
    s.run_threads([&] { detail::read_lcm(s.lcm, s.reader_context(), stop); }, false);
    return 0;
  }
  io::SerialPort port;
  try {
    port.open(s.options.device, s.options.baud);
  } catch (const io::SerialError& e) {
    s.log.line(e.what());
    return 1;
  }
  s.log.line("reading " + s.options.device + " at " + std::to_string(s.options.baud) + " baud; publishing " +
             s.channels.raw + ", " + s.channels.shape + ", " + s.channels.status);
  s.run_threads([&] { detail::read_serial(port, s.reader_context(), stop); }, true);
  return 0;
}

ServerTotals Server::totals() const {
  const Impl& s = *impl_;
  ServerTotals t;
  const detail::SourceCounts source = s.counts.get();
  const io::StreamStats& stream = source.stream;
  t.frames_ok = stream.frames_ok;
  t.frames_rejected = stream.frames_rejected();
  t.frames_bad_crc = stream.frames_bad_crc;
  t.frames_malformed = stream.frames_malformed;
  t.frames_unknown = stream.other_frames;
  t.info_frames = stream.info_frames;
  t.error_frames = stream.error_frames;
  t.board_resets = stream.board_resets;
  t.protocol_errors = source.protocol_errors;
  t.time_faults = source.time_faults;
  t.samples_bad_time = stream.samples_bad_time;
  t.sequence_gaps = stream.frames_dropped;
  t.bytes_discarded = stream.bytes_discarded;
  t.reconnects = source.reconnects;
  t.samples_saturated = stream.samples_saturated;
  t.host_queue_drops = s.ring.drops();
  t.frames_dropped = t.sequence_gaps + t.host_queue_drops;
  const detail::Worker::Totals w = s.worker.totals();
  t.estimates = w.estimates;
  t.skipped = w.skipped;
  t.raw_published = w.raw_published;
  t.estimates_converged = w.converged;
  t.estimates_not_converged = w.not_converged;
  const LatencyStats::Run latency = s.worker.latency();
  t.latency_p50_us = latency.p50_us;
  t.latency_p99_us = latency.p99_us;
  t.latency_max_us = latency.max_us;
  return t;
}

std::string Server::summary_line() const {
  const ServerTotals t = totals();
  char buf[900];
  std::snprintf(buf, sizeof buf,
                "frames_ok %" PRIu64 ", frames_rejected %" PRIu64 " (bad CRC %" PRIu64 "), frames_malformed %" PRIu64
                ", frames_dropped %" PRIu64 " (sequence gaps %" PRIu64 ", host queue %" PRIu64
                "), bytes_discarded %" PRIu64 ", estimates %" PRIu64 " (converged %" PRIu64 ", skipped frames %" PRIu64
                "), reconnects %" PRIu64 ", latency p50 %s p99 %s max %.0f us, samples_saturated %" PRIu64
                ", samples_bad_time %" PRIu64 ", time_faults %" PRIu64 ", board_resets %" PRIu64
                ", frames_unknown %" PRIu64 ", info_frames %" PRIu64 ", error_frames %" PRIu64 " (protocol errors %" PRIu64
                ")",
                t.frames_ok, t.frames_rejected, t.frames_bad_crc, t.frames_malformed, t.frames_dropped,
                t.sequence_gaps, t.host_queue_drops, t.bytes_discarded, t.estimates, t.estimates_converged, t.skipped,
                t.reconnects, LatencyStats::quantile_text(t.latency_p50_us).c_str(),
                LatencyStats::quantile_text(t.latency_p99_us).c_str(), t.latency_max_us, t.samples_saturated,
                t.samples_bad_time, t.time_faults, t.board_resets, t.frames_unknown, t.info_frames, t.error_frames,
                t.protocol_errors);
  return buf;
}

}  // namespace ballchain::server
