// SPDX-License-Identifier: BSD-3-Clause
// libFuzzer target: the wire decoder (ballchain_wire.c) and the host's
// FrameStream on arbitrary bytes. Invariants checked on every input:
// no crash or sanitizer report; a reported frame fits the buffer; counters
// add up (every byte is part of a good frame, discarded or still pending);
// converted fields are finite exactly when the sensor status is 0 (saturated
// samples are not); sample times lie near their frame's close; a decoded
// DATA frame re-encodes to a frame that decodes to the same payload, a
// SET_SETTINGS command re-packs to its bytes. Seeds: the protocol 2 golden
// frames of test/data/wire (run_fuzz.cmake).
//   fuzz_wire_decoder -runs=10000000 corpus/      (docs/reliability.md)
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>

#include "ballchain/io/frame_stream.hpp"
#include "ballchain/wire.h"

#define CHECK(cond)          \
  do {                       \
    if (!(cond)) __builtin_trap(); \
  } while (0)

namespace {

void check_data_roundtrip(const ballchain_wire_data_t& d) {
  std::uint8_t payload[BALLCHAIN_WIRE_MAX_PAYLOAD], frame[BALLCHAIN_WIRE_MAX_FRAME], buf[BALLCHAIN_WIRE_MAX_PAYLOAD];
  const std::size_t len = ballchain_wire_pack_data(&d, payload, sizeof payload);
  CHECK(len == BALLCHAIN_WIRE_DATA_SIZE(d.num_sensors));
  const std::size_t n = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_DATA, payload, len, frame, sizeof frame);
  CHECK(n == len + BALLCHAIN_WIRE_OVERHEAD);
  ballchain_wire_decoder_t dec;
  ballchain_wire_decoder_init(&dec, buf, sizeof buf);
  int ok = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const ballchain_wire_status_t s = ballchain_wire_decoder_push(&dec, frame[i]);
    if (s == BALLCHAIN_WIRE_OK) {
      CHECK(i + 1 == n);
      CHECK(dec.length == len && std::memcmp(dec.buffer, payload, len) == 0);
      ++ok;
    } else {
      CHECK(s == BALLCHAIN_WIRE_INCOMPLETE);
    }
  }
  CHECK(ok == 1);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  // 1. The C decoder with a buffer capacity chosen by the input (the
  //    firmware uses 8 bytes, the host 240).
  const std::size_t capacity = 1 + data[0] % BALLCHAIN_WIRE_MAX_PAYLOAD;
  std::uint8_t buffer[BALLCHAIN_WIRE_MAX_PAYLOAD + 16];
  std::memset(buffer + capacity, 0xA5, sizeof buffer - capacity);  // canary past the capacity
  ballchain_wire_decoder_t dec;
  ballchain_wire_decoder_init(&dec, buffer, capacity);
  std::size_t good_bytes = 0;
  for (std::size_t i = 1; i < size; ++i) {
    const ballchain_wire_status_t s = ballchain_wire_decoder_push(&dec, data[i]);
    CHECK(s >= BALLCHAIN_WIRE_INCOMPLETE && s <= BALLCHAIN_WIRE_BAD_VERSION);
    if (s == BALLCHAIN_WIRE_OK) {
      CHECK(dec.length <= capacity);
      good_bytes += dec.length + BALLCHAIN_WIRE_OVERHEAD;
      ballchain_wire_data_t d;
      ballchain_wire_info_t info;
      ballchain_wire_error_t err;
      if (dec.type == BALLCHAIN_WIRE_TYPE_DATA && ballchain_wire_unpack_data(dec.buffer, dec.length, &d)) {
        CHECK(d.num_sensors <= BALLCHAIN_WIRE_MAX_SENSORS);
        CHECK(BALLCHAIN_WIRE_DATA_SIZE(d.num_sensors) <= dec.length);
        check_data_roundtrip(d);
      }
      if (dec.type == BALLCHAIN_WIRE_TYPE_INFO && ballchain_wire_unpack_info(dec.buffer, dec.length, &info)) {
        CHECK(info.num_sensors <= BALLCHAIN_WIRE_MAX_SENSORS);
      }
      if (dec.type == BALLCHAIN_WIRE_TYPE_ERROR) (void)ballchain_wire_unpack_error(dec.buffer, dec.length, &err);
      ballchain_wire_settings_t set;
      if (dec.type == BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS &&
          ballchain_wire_unpack_settings(dec.buffer, dec.length, &set)) {
        // Re-packing gives the same bytes, less the bits no field holds.
        std::uint8_t out[BALLCHAIN_WIRE_SETTINGS_SIZE];
        CHECK(ballchain_wire_pack_settings(&set, out, sizeof out) == BALLCHAIN_WIRE_SETTINGS_SIZE);
        CHECK(out[0] == dec.buffer[0] && out[1] == (dec.buffer[1] & 0x7F) && out[2] == (dec.buffer[2] & 0x3F) &&
              out[3] == dec.buffer[3] && out[4] == dec.buffer[4] && out[5] == 0);
        (void)ballchain_wire_settings_allowed(&set);
      }
    }
  }
  for (std::size_t i = capacity; i < sizeof buffer; ++i) CHECK(buffer[i] == 0xA5);
  CHECK(dec.stats.frames_ok * BALLCHAIN_WIRE_OVERHEAD <= size);
  // Every byte is in a good frame, discarded, or part of a frame still open.
  CHECK(good_bytes + dec.stats.bytes_discarded <= size - 1);
  CHECK(size - 1 - good_bytes - dec.stats.bytes_discarded <= BALLCHAIN_WIRE_MAX_FRAME);

  // 2. The host's FrameStream (full-size buffer, conversion, statistics).
  static ballchain::io::FrameStream* stream = new ballchain::io::FrameStream();
  stream->restart();
  const std::uint64_t before_ok = stream->stats().frames_ok;
  const std::uint64_t before_received = stream->stats().bytes_received;
  for (std::size_t i = 0; i < size; ++i) {
    const ballchain::io::StreamEvent e = stream->push(data[i], 0, 0);
    if (e == ballchain::io::StreamEvent::kData) {
      const ballchain::io::RawField& f = stream->data();
      CHECK(f.num_sensors >= 0 && f.num_sensors <= ballchain::io::kMaxSensors);
      for (int j = 0; j < f.num_sensors; ++j) {
        // A sample's end of conversion is within 2^31 us of its frame's close.
        CHECK(f.sample_utime[j] - f.board_utime <= 0x7FFFFFFFll && f.board_utime - f.sample_utime[j] <= 0x80000000ll);
        for (int a = 0; a < 3; ++a) {
          CHECK(std::isfinite(f.field_T[j][a]) == (f.sensor_status[j] == 0));
          if (f.sensor_status[j] == 0) CHECK(std::fabs(f.field_T[j][a]) < 0.1);  // < 100 mT at any setting
        }
      }
    }
  }
  CHECK(stream->stats().bytes_received - before_received == size);
  CHECK(stream->stats().frames_ok - before_ok <= size / BALLCHAIN_WIRE_DATA_SIZE(0));
  return 0;
}
