// SPDX-License-Identifier: BSD-3-Clause
/*
 * ballchain_wire.c: CRC, frame encoder, incremental decoder, payload packing
 * and counts-to-tesla of the board/host protocol. See ballchain_wire.h.
 * Plain C99, no allocation, usable from an ISR-free main loop on AVR.
 */
#include "ballchain_wire.h"

#include <string.h>

#ifdef __AVR__
#include <util/crc16.h>
#endif

uint16_t ballchain_wire_crc16_byte(uint16_t crc, uint8_t byte) {
#ifdef __AVR__
  /* avr-libc's hand-written CRC-CCITT step (poly 0x1021, MSB first): the
   * same function in ~20 cycles instead of ~100 for the bit loop. */
  return _crc_xmodem_update(crc, byte);
#else
  uint8_t bit;
  crc = (uint16_t)(crc ^ ((uint16_t)byte << 8));
  for (bit = 0; bit < 8; ++bit) {
    crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
  }
  return crc;
#endif
}

uint16_t ballchain_wire_crc16(uint16_t crc, const uint8_t* data, size_t n) {
  size_t i;
  for (i = 0; i < n; ++i) crc = ballchain_wire_crc16_byte(crc, data[i]);
  return crc;
}

size_t ballchain_wire_encode(uint8_t type, const uint8_t* payload, size_t payload_len,
                             uint8_t* out, size_t out_capacity) {
  uint16_t crc;
  size_t total = payload_len + BALLCHAIN_WIRE_OVERHEAD;
  if (payload_len > BALLCHAIN_WIRE_MAX_PAYLOAD || out_capacity < total || out == NULL) return 0;
  if (payload_len > 0 && payload == NULL) return 0;
  if (payload_len > 0 && payload != out + BALLCHAIN_WIRE_HEADER_SIZE) {
    memmove(out + BALLCHAIN_WIRE_HEADER_SIZE, payload, payload_len);
  }
  out[0] = BALLCHAIN_WIRE_SYNC0;
  out[1] = BALLCHAIN_WIRE_SYNC1;
  out[2] = BALLCHAIN_WIRE_VERSION;
  out[3] = type;
  out[4] = (uint8_t)payload_len;
  crc = ballchain_wire_crc16(BALLCHAIN_WIRE_CRC_INIT, out + 2, 3u + payload_len);
  out[BALLCHAIN_WIRE_HEADER_SIZE + payload_len] = (uint8_t)(crc & 0xFFu);
  out[BALLCHAIN_WIRE_HEADER_SIZE + payload_len + 1] = (uint8_t)(crc >> 8);
  return total;
}

/* Decoder states. */
enum {
  kHuntSync0 = 0,
  kSync1,
  kVersion,
  kType,
  kLength,
  kPayload,
  kCrcLo,
  kCrcHi
};

/* What one byte did to a candidate. Failures (>= kEvBroken) leave the
 * candidate as it was; the caller restarts it. */
enum {
  kEvNone = 0,
  kEvSkip,    /* hunting, not a sync0: the byte is not part of a frame */
  kEvPayload, /* the byte is payload byte index - 1 */
  kEvOk,
  kEvBroken,  /* bad sync1 */
  kEvBadVersion,
  kEvTooLong,
  kEvBadCrc
};

typedef ballchain_wire_candidate_t cand_t;

static uint8_t step(cand_t* c, uint8_t byte, uint16_t capacity) {
  ++c->pending;
  switch (c->state) {
    case kHuntSync0:
      if (byte == BALLCHAIN_WIRE_SYNC0) {
        c->state = kSync1;
        return kEvNone;
      }
      c->pending = 0;
      return kEvSkip;
    case kSync1:
      if (byte != BALLCHAIN_WIRE_SYNC1) return kEvBroken;
      c->state = kVersion;
      return kEvNone;
    case kVersion:
      if (byte != BALLCHAIN_WIRE_VERSION) return kEvBadVersion;
      c->crc = ballchain_wire_crc16_byte(BALLCHAIN_WIRE_CRC_INIT, byte);
      c->state = kType;
      return kEvNone;
    case kType:
      c->type = byte;
      c->crc = ballchain_wire_crc16_byte(c->crc, byte);
      c->state = kLength;
      return kEvNone;
    case kLength:
      if (byte > capacity) return kEvTooLong;
      c->length = byte;
      c->index = 0;
      c->crc = ballchain_wire_crc16_byte(c->crc, byte);
      c->state = byte == 0 ? kCrcLo : kPayload;
      return kEvNone;
    case kPayload:
      ++c->index;
      c->crc = ballchain_wire_crc16_byte(c->crc, byte);
      if (c->index == c->length) c->state = kCrcLo;
      return kEvPayload;
    case kCrcLo:
      c->crc_rx = byte;
      c->state = kCrcHi;
      return kEvNone;
    case kCrcHi:
    default:
      c->crc_rx = (uint16_t)(c->crc_rx | ((uint16_t)byte << 8));
      c->state = kHuntSync0;
      return c->crc_rx == c->crc ? kEvOk : kEvBadCrc;
  }
}

static void load_current(const ballchain_wire_decoder_t* dec, cand_t* c) {
  c->state = dec->state;
  c->type = dec->type;
  c->length = dec->length;
  c->index = dec->index;
  c->crc = dec->crc;
  c->crc_rx = dec->crc_rx;
  c->pending = dec->pending;
}

static void store_current(ballchain_wire_decoder_t* dec, const cand_t* c) {
  dec->state = c->state;
  dec->type = c->type;
  dec->length = c->length;
  dec->index = c->index;
  dec->crc = c->crc;
  dec->crc_rx = c->crc_rx;
  dec->pending = c->pending;
}

static void reset_candidate(cand_t* c) { memset(c, 0, sizeof(*c)); }

/* Byte q (0 = its sync0) of the current candidate `cur`, q < cur->pending;
 * the last one is the byte being pushed (`live`), which the candidate may
 * not have stored (it failed or ended on it). */
static uint8_t byte_at(const ballchain_wire_decoder_t* dec, const cand_t* cur, uint16_t q, uint8_t live) {
  if (q + 1u == cur->pending) return live;
  switch (q) {
    case 0:
      return BALLCHAIN_WIRE_SYNC0;
    case 1:
      return BALLCHAIN_WIRE_SYNC1;
    case 2:
      return BALLCHAIN_WIRE_VERSION;
    case 3:
      return cur->type;
    case 4:
      return cur->length;
    default:
      /* Payload, then the CRC's low byte (the high one is always live). */
      return q - 5u < cur->length ? dec->buffer[q - 5u] : (uint8_t)(cur->crc_rx & 0xFFu);
  }
}

/* Runs dec->ahead over bytes q_from..pending-1 of `cur`. A failed ahead
 * candidate is dropped and the bytes after its sync0 are scanned again.
 * Returns 1 when ahead holds a good frame that ends on the last (live)
 * byte. A good frame that ended on an earlier byte was nested in a failed
 * ahead candidate; it is passed over (see the header). */
static int feed_ahead(ballchain_wire_decoder_t* dec, const cand_t* cur, uint16_t q_from, uint8_t live) {
  cand_t* a = &dec->ahead;
  uint16_t q;
  for (q = q_from; q < cur->pending; ++q) {
    const uint8_t b = byte_at(dec, cur, q, live);
    const uint8_t ev = step(a, b, dec->capacity);
    if (ev == kEvPayload) {
      /* Payload of ahead is byte q of cur, i.e. buffer[q - 5] while cur is
       * in its payload (already there); keep the two that fall on cur's CRC. */
      const uint16_t r = (uint16_t)(q - 5u);
      if (r >= cur->length && (uint16_t)(r - cur->length) < 2u) dec->ahead_tail[r - cur->length] = b;
    } else if (ev == kEvOk) {
      if (q + 1u == cur->pending) return 1;
      reset_candidate(a);
    } else if (ev >= kEvBroken) {
      const uint16_t start = (uint16_t)(q + 1u - a->pending); /* its sync0 */
      reset_candidate(a);
      q = start; /* the loop resumes at start + 1 */
    }
  }
  return 0;
}

/* Moves ahead's payload (bytes of `cur` from ahead's sync0 + 5 on) to the
 * front of the buffer. */
static void move_ahead_payload(ballchain_wire_decoder_t* dec, const cand_t* cur) {
  const cand_t* a = &dec->ahead;
  const uint16_t start = (uint16_t)(cur->pending - a->pending);
  uint16_t m;
  if (a->pending <= BALLCHAIN_WIRE_HEADER_SIZE) return; /* no payload yet */
  for (m = 0; m < a->index; ++m) {
    const uint16_t r = (uint16_t)(start + m); /* > m: forward copy is safe */
    dec->buffer[m] = r < cur->length ? dec->buffer[r] : dec->ahead_tail[r - cur->length];
  }
}

static void count_failure(ballchain_wire_decoder_t* dec, uint8_t ev) {
  if (ev == kEvBadCrc) dec->stats.frames_bad_crc += 1u;
  if (ev == kEvBadVersion) dec->stats.frames_bad_version += 1u;
  if (ev == kEvTooLong) dec->stats.frames_too_long += 1u;
}

/* ahead holds a good frame ending on this byte: report it, drop `cur`. */
static ballchain_wire_status_t take_ahead_ok(ballchain_wire_decoder_t* dec, cand_t* cur) {
  move_ahead_payload(dec, cur);
  dec->stats.bytes_discarded += (uint32_t)(cur->pending - dec->ahead.pending);
  dec->stats.frames_ok += 1u;
  cur->state = kHuntSync0;
  cur->pending = 0;
  cur->type = dec->ahead.type;
  cur->length = dec->ahead.length;
  store_current(dec, cur);
  reset_candidate(&dec->ahead);
  return BALLCHAIN_WIRE_OK;
}

void ballchain_wire_decoder_init(ballchain_wire_decoder_t* dec, uint8_t* buffer, size_t capacity) {
  memset(dec, 0, sizeof(*dec));
  dec->buffer = buffer;
  dec->capacity = (uint16_t)(capacity > BALLCHAIN_WIRE_MAX_PAYLOAD ? BALLCHAIN_WIRE_MAX_PAYLOAD : capacity);
  dec->state = kHuntSync0;
}

ballchain_wire_status_t ballchain_wire_decoder_push(ballchain_wire_decoder_t* dec, uint8_t byte) {
  cand_t cur;
  uint8_t ev;
  load_current(dec, &cur);
  if (cur.state == kHuntSync0) {
    if (step(&cur, byte, dec->capacity) == kEvSkip) {
      dec->stats.bytes_discarded += 1u;
    } else {
      reset_candidate(&dec->ahead); /* hunts from the next byte on */
    }
    store_current(dec, &cur);
    return BALLCHAIN_WIRE_INCOMPLETE;
  }
  ev = step(&cur, byte, dec->capacity);
  if (ev == kEvPayload) dec->buffer[cur.index - 1u] = byte;
  if (ev == kEvOk) {
    dec->stats.frames_ok += 1u;
    cur.pending = 0;
    store_current(dec, &cur);
    reset_candidate(&dec->ahead);
    return BALLCHAIN_WIRE_OK;
  }
  if (feed_ahead(dec, &cur, (uint16_t)(cur.pending - 1u), byte)) {
    count_failure(dec, ev);
    return take_ahead_ok(dec, &cur);
  }
  if (ev >= kEvBroken) {
    /* Resume from the next sync word inside the bytes consumed: ahead. */
    ballchain_wire_status_t status = BALLCHAIN_WIRE_INCOMPLETE;
    count_failure(dec, ev);
    if (ev == kEvBadCrc) status = BALLCHAIN_WIRE_BAD_CRC;
    if (ev == kEvBadVersion) status = BALLCHAIN_WIRE_BAD_VERSION;
    if (ev == kEvTooLong) status = BALLCHAIN_WIRE_TOO_LONG;
    dec->stats.bytes_discarded += (uint32_t)(cur.pending - dec->ahead.pending);
    move_ahead_payload(dec, &cur);
    cur = dec->ahead;
    reset_candidate(&dec->ahead);
    /* ...and look for the one after it in the same bytes. */
    if (cur.pending > 1u && feed_ahead(dec, &cur, 1u, byte)) {
      /* A good frame nested in it ends on this byte: that is the news. */
      return take_ahead_ok(dec, &cur);
    }
    store_current(dec, &cur);
    return status;
  }
  store_current(dec, &cur);
  return BALLCHAIN_WIRE_INCOMPLETE;
}

/* ---- little-endian helpers ---- */

static void put_u16(uint8_t* p, uint16_t v) {
  p[0] = (uint8_t)(v & 0xFFu);
  p[1] = (uint8_t)(v >> 8);
}
static void put_u32(uint8_t* p, uint32_t v) {
  p[0] = (uint8_t)(v & 0xFFu);
  p[1] = (uint8_t)((v >> 8) & 0xFFu);
  p[2] = (uint8_t)((v >> 16) & 0xFFu);
  p[3] = (uint8_t)(v >> 24);
}
static uint16_t get_u16(const uint8_t* p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static uint32_t get_u32(const uint8_t* p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static uint8_t pack_res(uint8_t x, uint8_t y, uint8_t z) {
  return (uint8_t)((x & 3u) | ((y & 3u) << 2) | ((z & 3u) << 4));
}

/* Sample layout: address, status, mlx_status, GAIN_SEL << 4 | HALLCONF,
 * packed RES, OSR | DIG_FILT << 2, raw x, y, z (u16), sample_utime (u32). */
#define SAMPLE_SIZE 16u

size_t ballchain_wire_pack_data(const ballchain_wire_data_t* d, uint8_t* payload, size_t capacity) {
  size_t n = d->num_sensors, i;
  uint8_t* p = payload;
  if (n > BALLCHAIN_WIRE_MAX_SENSORS || capacity < BALLCHAIN_WIRE_DATA_SIZE(n)) return 0;
  put_u32(p, d->seq);
  put_u32(p + 4, d->board_utime);
  p[8] = (uint8_t)n;
  p += 9;
  for (i = 0; i < n; ++i, p += SAMPLE_SIZE) {
    const ballchain_wire_sample_t* s = &d->sensors[i];
    p[0] = s->address;
    p[1] = s->status;
    p[2] = s->mlx_status;
    p[3] = (uint8_t)(((s->gain_sel & 7u) << 4) | (s->hallconf & 15u));
    p[4] = pack_res(s->res_x, s->res_y, s->res_z);
    p[5] = (uint8_t)((s->osr & 3u) | ((s->dig_filt & 7u) << 2));
    put_u16(p + 6, s->raw_x);
    put_u16(p + 8, s->raw_y);
    put_u16(p + 10, s->raw_z);
    put_u32(p + 12, s->sample_utime);
  }
  return BALLCHAIN_WIRE_DATA_SIZE(n);
}

int ballchain_wire_unpack_data(const uint8_t* payload, size_t len, ballchain_wire_data_t* d) {
  size_t n, i;
  const uint8_t* p = payload;
  if (len < 9) return 0;
  n = payload[8];
  if (n > BALLCHAIN_WIRE_MAX_SENSORS || len < BALLCHAIN_WIRE_DATA_SIZE(n)) return 0;
  memset(d, 0, sizeof(*d));
  d->seq = get_u32(p);
  d->board_utime = get_u32(p + 4);
  d->num_sensors = (uint8_t)n;
  p += 9;
  for (i = 0; i < n; ++i, p += SAMPLE_SIZE) {
    ballchain_wire_sample_t* s = &d->sensors[i];
    s->address = p[0];
    s->status = p[1];
    s->mlx_status = p[2];
    s->gain_sel = (uint8_t)(p[3] >> 4); /* the whole nibble: 8-15 is not a setting, never 0-7 */
    s->hallconf = (uint8_t)(p[3] & 15u);
    s->res_x = (uint8_t)(p[4] & 3u);
    s->res_y = (uint8_t)((p[4] >> 2) & 3u);
    s->res_z = (uint8_t)((p[4] >> 4) & 3u);
    s->osr = (uint8_t)(p[5] & 3u);
    s->dig_filt = (uint8_t)((p[5] >> 2) & 7u);
    s->raw_x = get_u16(p + 6);
    s->raw_y = get_u16(p + 8);
    s->raw_z = get_u16(p + 10);
    s->sample_utime = get_u32(p + 12);
  }
  return 1;
}

size_t ballchain_wire_pack_info(const ballchain_wire_info_t* d, uint8_t* payload, size_t capacity) {
  size_t n = d->num_sensors, i;
  uint8_t* p = payload;
  if (n > BALLCHAIN_WIRE_MAX_SENSORS || capacity < BALLCHAIN_WIRE_INFO_SIZE(n)) return 0;
  p[0] = d->fw_major;
  p[1] = d->fw_minor;
  p[2] = d->fw_patch;
  p[3] = d->protocol_version;
  put_u32(p + 4, d->uart_baud);
  put_u16(p + 8, d->i2c_khz);
  put_u16(p + 10, d->conversion_us);
  put_u32(p + 12, d->board_utime);
  p[16] = (uint8_t)n;
  p[17] = 0;
  p += 18;
  for (i = 0; i < n; ++i, p += 9) {
    const ballchain_wire_info_sensor_t* s = &d->sensors[i];
    p[0] = s->address;
    p[1] = s->status;
    p[2] = s->gain_sel;
    p[3] = s->hallconf;
    p[4] = pack_res(s->res_x, s->res_y, s->res_z);
    p[5] = s->osr;
    p[6] = s->dig_filt;
    put_u16(p + 7, s->period_us);
  }
  return BALLCHAIN_WIRE_INFO_SIZE(n);
}

int ballchain_wire_unpack_info(const uint8_t* payload, size_t len, ballchain_wire_info_t* d) {
  size_t n, i;
  const uint8_t* p = payload;
  if (len < 18) return 0;
  n = payload[16];
  if (n > BALLCHAIN_WIRE_MAX_SENSORS || len < BALLCHAIN_WIRE_INFO_SIZE(n)) return 0;
  memset(d, 0, sizeof(*d));
  d->fw_major = p[0];
  d->fw_minor = p[1];
  d->fw_patch = p[2];
  d->protocol_version = p[3];
  d->uart_baud = get_u32(p + 4);
  d->i2c_khz = get_u16(p + 8);
  d->conversion_us = get_u16(p + 10);
  d->board_utime = get_u32(p + 12);
  d->num_sensors = (uint8_t)n;
  d->reserved = p[17];
  p += 18;
  for (i = 0; i < n; ++i, p += 9) {
    ballchain_wire_info_sensor_t* s = &d->sensors[i];
    s->address = p[0];
    s->status = p[1];
    s->gain_sel = p[2];
    s->hallconf = p[3];
    s->res_x = (uint8_t)(p[4] & 3u);
    s->res_y = (uint8_t)((p[4] >> 2) & 3u);
    s->res_z = (uint8_t)((p[4] >> 4) & 3u);
    s->osr = p[5];
    s->dig_filt = p[6];
    s->period_us = get_u16(p + 7);
  }
  return 1;
}

size_t ballchain_wire_pack_error(const ballchain_wire_error_t* d, uint8_t* payload, size_t capacity) {
  if (capacity < BALLCHAIN_WIRE_ERROR_SIZE) return 0;
  put_u32(payload, d->seq);
  put_u32(payload + 4, d->board_utime);
  payload[8] = d->address;
  payload[9] = d->code;
  payload[10] = d->detail;
  payload[11] = d->failures;
  return BALLCHAIN_WIRE_ERROR_SIZE;
}

int ballchain_wire_unpack_error(const uint8_t* payload, size_t len, ballchain_wire_error_t* d) {
  if (len < BALLCHAIN_WIRE_ERROR_SIZE) return 0;
  d->seq = get_u32(payload);
  d->board_utime = get_u32(payload + 4);
  d->address = payload[8];
  d->code = payload[9];
  d->detail = payload[10];
  d->failures = payload[11];
  return 1;
}

size_t ballchain_wire_pack_settings(const ballchain_wire_settings_t* d, uint8_t* payload, size_t capacity) {
  if (capacity < BALLCHAIN_WIRE_SETTINGS_SIZE) return 0;
  payload[0] = d->address;
  payload[1] = (uint8_t)(((d->gain_sel & 7u) << 4) | (d->hallconf & 15u));
  payload[2] = pack_res(d->res_x, d->res_y, d->res_z);
  payload[3] = d->osr;
  payload[4] = d->dig_filt;
  payload[5] = 0; /* reserved */
  return BALLCHAIN_WIRE_SETTINGS_SIZE;
}

int ballchain_wire_unpack_settings(const uint8_t* payload, size_t len, ballchain_wire_settings_t* d) {
  if (len < BALLCHAIN_WIRE_SETTINGS_SIZE) return 0;
  if ((payload[2] & 0xC0u) != 0) return 0; /* RES bits 6-7 are reserved: not aliased away */
  d->address = payload[0];
  /* The whole nibble: GAIN_SEL 8-15 stays out of range, so that
   * ballchain_wire_settings_allowed() refuses it instead of it becoming 0-7. */
  d->gain_sel = (uint8_t)(payload[1] >> 4);
  d->hallconf = (uint8_t)(payload[1] & 15u);
  d->res_x = (uint8_t)(payload[2] & 3u);
  d->res_y = (uint8_t)((payload[2] >> 2) & 3u);
  d->res_z = (uint8_t)((payload[2] >> 4) & 3u);
  d->osr = payload[3];
  d->dig_filt = payload[4];
  return 1;
}

int ballchain_wire_settings_allowed(const ballchain_wire_settings_t* s) {
  if (s->gain_sel > 7 || s->hallconf != 0x0C || s->res_x > 3 || s->res_y > 3 || s->res_z > 3 || s->osr > 3 ||
      s->dig_filt > 7) {
    return 0;
  }
  /* Datasheet: not allowed at HALLCONF 0xC. */
  if ((s->osr == 0 && s->dig_filt < 2) || (s->osr == 1 && s->dig_filt == 0)) return 0;
  return 1;
}

uint32_t ballchain_wire_measurement_time_us(uint8_t osr, uint8_t dig_filt) {
  if (osr > 3 || dig_filt > 7) return 0;
  return 220u + 360u + 3u * (67u + ((uint32_t)64u << osr) * (2u + ((uint32_t)1u << dig_filt))) + 100u;
}

int ballchain_wire_raw_saturated(uint16_t raw, uint8_t res) {
  switch (res) {
    case 2:
      return raw == 0x0000u || raw == 0xFFFFu;
    case 3:
      return raw == 0x0000u || raw == 0x7FFFu;
    default:
      return raw == 0x7FFFu || raw == 0x8000u;
  }
}

/* ---- counts to tesla ---- */

/* MLX90393 datasheet sensitivity at HALLCONF 0xC, RES 0, in nT/LSB, indexed
 * [axis class: 0 = x and y, 1 = z][GAIN_SEL 0..7]. */
static const uint16_t kSensitivity_nT[2][8] = {
    {751, 601, 451, 376, 300, 250, 200, 150},
    {1210, 968, 726, 605, 484, 403, 323, 242}};

int32_t ballchain_wire_signed_counts(uint16_t raw, uint8_t res) {
  switch (res) {
    case 2:
      return (int32_t)raw - 32768;
    case 3:
      return (int32_t)raw - 16384;
    default:
      return raw >= 0x8000u ? (int32_t)raw - 65536 : (int32_t)raw;
  }
}

uint32_t ballchain_wire_sensitivity_nT(uint8_t axis, uint8_t gain_sel, uint8_t res, uint8_t hallconf) {
  if (hallconf != 0x0C || gain_sel > 7 || res > 3 || axis > 2) return 0;
  return (uint32_t)kSensitivity_nT[axis == 2 ? 1 : 0][gain_sel] << res;
}

int ballchain_wire_counts_to_tesla(uint16_t raw, uint8_t axis, uint8_t gain_sel, uint8_t res,
                                   uint8_t hallconf, double* field_T) {
  const uint32_t s = ballchain_wire_sensitivity_nT(axis, gain_sel, res, hallconf);
  if (s == 0) return 0;
  *field_T = (double)ballchain_wire_signed_counts(raw, res) * (double)s * 1e-9;
  return 1;
}
