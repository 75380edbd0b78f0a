// SPDX-License-Identifier: BSD-3-Clause
/*
 * ballchain_wire.h: the one definition of the byte stream between the sensor
 * board and the host (docs/protocol.md).
 *
 * Compiled unchanged by avr-gcc for the firmware (the Arduino IDE builds the
 * sketch's src/ folder) and by the host compilers (CMake target
 * ballchain::wire, `#include "ballchain/wire.h"`). C99 and C++17 clean, no
 * dependency beyond <stdint.h>/<stddef.h>, no allocation, no global state.
 *
 * Frame (all multi-byte fields little-endian, CRC included):
 *
 *   0xBA 0x11 | version | type | length | payload[length] | crc16 (LE)
 *
 * crc16 is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no
 * final xor; check value 0x29B1 for "123456789") over version, type, length
 * and payload. length <= BALLCHAIN_WIRE_MAX_PAYLOAD.
 *
 * Versioning: `version` changes only for incompatible changes. Compatible
 * changes append fields at the end of a payload (readers accept a payload
 * longer than they know and ignore the tail) or add frame types (readers
 * skip unknown types).
 */
#ifndef BALLCHAIN_WIRE_H
#define BALLCHAIN_WIRE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BALLCHAIN_WIRE_SYNC0 0xBAu
#define BALLCHAIN_WIRE_SYNC1 0x11u
#define BALLCHAIN_WIRE_VERSION 2u
/** sync0 sync1 version type length */
#define BALLCHAIN_WIRE_HEADER_SIZE 5u
#define BALLCHAIN_WIRE_CRC_SIZE 2u
#define BALLCHAIN_WIRE_OVERHEAD (BALLCHAIN_WIRE_HEADER_SIZE + BALLCHAIN_WIRE_CRC_SIZE)
/** Largest payload any reader must accept; lengths 241..255 are invalid. */
#define BALLCHAIN_WIRE_MAX_PAYLOAD 240u
#define BALLCHAIN_WIRE_MAX_FRAME (BALLCHAIN_WIRE_MAX_PAYLOAD + BALLCHAIN_WIRE_OVERHEAD)
/** Most sensors one data frame can carry. */
#define BALLCHAIN_WIRE_MAX_SENSORS 8u

/** Frame types. Board to host: 0x01..0x0F; host to board: 0x10..0x1F. */
enum {
  BALLCHAIN_WIRE_TYPE_DATA = 0x01,  /**< one measurement of every sensor */
  BALLCHAIN_WIRE_TYPE_INFO = 0x02,  /**< firmware version and settings */
  BALLCHAIN_WIRE_TYPE_ERROR = 0x03, /**< a sensor is missing or failing */
  BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO = 0x10, /**< empty payload: send INFO now */
  BALLCHAIN_WIRE_TYPE_CMD_RESET_SENSORS = 0x11, /**< empty payload: re-initialise every sensor */
  BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS = 0x12 /**< ballchain_wire_settings_t: answered by INFO, or ERROR if refused */
};

/** Per-sensor status in data and info frames (0 = ok, as raw_field_t). */
enum {
  BALLCHAIN_SENSOR_OK = 0,          /**< counts are a fresh measurement */
  BALLCHAIN_SENSOR_MISSING = 1,     /**< no ACK on its address (absent, unpowered) */
  BALLCHAIN_SENSOR_BUS_ERROR = 2,   /**< I2C timeout or data NACK */
  BALLCHAIN_SENSOR_DEVICE_ERROR = 3,/**< the sensor's status byte had ERROR set */
  BALLCHAIN_SENSOR_CONFIG_ERROR = 4,/**< register read-back differs from what was written */
  /* 5 and 8 are the host's (raw_field_t: "unsupported settings", "sample time
   * outside its frame's window"); never sent by a board. */
  BALLCHAIN_SENSOR_SATURATED = 6,   /**< an axis at the limit of its counts: the field is beyond the range */
  BALLCHAIN_SENSOR_NO_SAMPLE = 7    /**< working, but no conversion finished in time for this frame */
};

/** Error codes of an error frame (what failed). */
enum {
  BALLCHAIN_ERROR_NACK = 1,           /**< address not acknowledged */
  BALLCHAIN_ERROR_TIMEOUT = 2,        /**< Wire timeout (bus held) */
  BALLCHAIN_ERROR_BUS = 3,            /**< data NACK or other Wire error */
  BALLCHAIN_ERROR_STATUS = 4,         /**< status byte ERROR bit set */
  BALLCHAIN_ERROR_CONFIG_VERIFY = 5,  /**< read-back mismatch after a register write */
  BALLCHAIN_ERROR_RECOVERED = 6,      /**< the sensor works again after a retry */
  BALLCHAIN_ERROR_BAD_SETTINGS = 7,   /**< a SET_SETTINGS command was refused; the old settings stay */
  BALLCHAIN_ERROR_BUS_CLEARED = 8     /**< SDA was held low: 9 SCL pulses and a STOP were sent */
};

/* ---- CRC ---------------------------------------------------------------- */

#define BALLCHAIN_WIRE_CRC_INIT 0xFFFFu
/** CRC-16/CCITT-FALSE update over n bytes, starting from `crc`. */
uint16_t ballchain_wire_crc16(uint16_t crc, const uint8_t* data, size_t n);
/** One byte of the same CRC. */
uint16_t ballchain_wire_crc16_byte(uint16_t crc, uint8_t byte);

/* ---- Encoder ------------------------------------------------------------ */

/**
 * Writes a whole frame (header, payload, CRC) into `out`.
 * Returns the frame size, or 0 when payload_len > BALLCHAIN_WIRE_MAX_PAYLOAD
 * or out_capacity < payload_len + BALLCHAIN_WIRE_OVERHEAD. `payload` may be
 * NULL when payload_len is 0, and may point into out + HEADER_SIZE (in place).
 */
size_t ballchain_wire_encode(uint8_t type, const uint8_t* payload, size_t payload_len,
                             uint8_t* out, size_t out_capacity);

/* ---- Decoder ------------------------------------------------------------ */

/** Result of pushing one byte into the decoder. */
typedef enum {
  /** No complete frame yet (also while discarding garbage). */
  BALLCHAIN_WIRE_INCOMPLETE = 0,
  /** A frame with a valid CRC and this protocol version ended on this byte;
   *  decoder.type / payload / length are valid until the next push. */
  BALLCHAIN_WIRE_OK = 1,
  /** A frame ended on this byte but its CRC did not match; dropped. */
  BALLCHAIN_WIRE_BAD_CRC = 2,
  /** The length byte exceeded the decoder's buffer (or MAX_PAYLOAD); the
   *  header is dropped and hunting for sync restarts. */
  BALLCHAIN_WIRE_TOO_LONG = 3,
  /** A header's version byte was not BALLCHAIN_WIRE_VERSION; dropped
   *  (garbage, or a board speaking another protocol version). */
  BALLCHAIN_WIRE_BAD_VERSION = 4
} ballchain_wire_status_t;

/** Counters since init; they only grow (wrap at 2^32). */
typedef struct {
  uint32_t frames_ok;
  uint32_t frames_bad_crc;
  uint32_t frames_too_long;
  uint32_t frames_bad_version;
  /** Bytes that were not part of a good frame (garbage, broken frames). */
  uint32_t bytes_discarded;
} ballchain_wire_stats_t;

/** One candidate frame being parsed (internal to the decoder). */
typedef struct {
  uint8_t state;
  uint8_t type;
  uint8_t length;
  uint8_t index;
  uint16_t crc;
  uint16_t crc_rx;
  uint16_t pending; /**< bytes of this candidate so far, its sync0 included */
} ballchain_wire_candidate_t;

/**
 * Incremental frame decoder: feed one byte at a time, never allocates.
 * Payload bytes go into a caller-owned buffer (capacity <= MAX_PAYLOAD
 * decides the longest frame accepted; the host uses MAX_PAYLOAD, the
 * firmware a few bytes for commands). Treat the fields as read-only.
 *
 * Resynchronisation: a false header (garbage that reads BA 11 02 t len, or
 * a frame whose length byte was hit) takes the next `len` + 2 bytes as its
 * own. So that it cannot swallow the good frames inside them, a second
 * candidate (`ahead`) hunts for the next sync word in every byte after the
 * current candidate's sync0, header bytes included:
 *  - a good frame that ends inside the current candidate is reported (OK)
 *    on its own last byte, as if the false header had not been there, and
 *    the current candidate is dropped;
 *  - when the current candidate fails (bad sync1, BAD_VERSION, TOO_LONG,
 *    BAD_CRC), decoding resumes from `ahead`, i.e. from the next sync word
 *    inside the bytes already consumed (its payload is moved to the front of
 *    the buffer), and `ahead` rescans the rest of them (header fields,
 *    buffer) for the sync word after that;
 *  - when `ahead` itself fails, it rescans the bytes after its own sync0.
 * Every byte is therefore re-examined, one status per pushed byte, without
 * a queue. A good frame can still be lost only when it lies entirely inside
 * a second false candidate that starts inside the first one (two false
 * headers within one frame length). Statistics count the current
 * candidate only: bytes_discarded counts the bytes that were not part of a
 * good frame, once each, when they are given up.
 */
typedef struct {
  uint8_t* buffer;
  uint16_t capacity;
  /* The current candidate (same fields as ballchain_wire_candidate_t, kept
   * at top level: type, length and buffer are the reported frame). */
  uint8_t state;
  uint8_t type;
  uint8_t length;
  uint8_t index;
  uint16_t crc;
  uint16_t crc_rx;
  uint16_t pending; /**< bytes of the current candidate frame so far */
  ballchain_wire_stats_t stats;
  /** The next candidate inside the current one's bytes (see above). */
  ballchain_wire_candidate_t ahead;
  /** ahead's payload bytes that fall on the current candidate's CRC. */
  uint8_t ahead_tail[2];
} ballchain_wire_decoder_t;

/** Prepares `dec`; `buffer` must outlive it. capacity above MAX_PAYLOAD is
 *  clamped. */
void ballchain_wire_decoder_init(ballchain_wire_decoder_t* dec, uint8_t* buffer, size_t capacity);
/** Pushes one received byte. */
ballchain_wire_status_t ballchain_wire_decoder_push(ballchain_wire_decoder_t* dec, uint8_t byte);

/* ---- Typed payloads -------------------------------------------------------
 * pack_* return the payload length written (0 if `capacity` is too small or
 * the struct is invalid); unpack_* return 1 on success, 0 when the payload is
 * shorter than its declared content or a count is out of range. */

/** One sensor's sample in a data frame (16 bytes on the wire). */
typedef struct {
  uint8_t address;     /**< 7-bit I2C address */
  uint8_t status;      /**< BALLCHAIN_SENSOR_* */
  uint8_t mlx_status;  /**< the sensor's own status byte from RM */
  uint8_t gain_sel;    /**< GAIN_SEL 0..7 (register 0x00 bits 6:4) */
  uint8_t hallconf;    /**< HALLCONF 0..15 (register 0x00 bits 3:0) */
  uint8_t res_x, res_y, res_z; /**< RES_* 0..3 (register 0x02) */
  uint8_t osr, dig_filt;       /**< OSR 0..3, DIG_FILT 0..7 (register 0x02) of this conversion */
  uint16_t raw_x, raw_y, raw_z; /**< words exactly as the sensor sent them */
  uint32_t sample_utime; /**< board micros() at the end of this conversion; wraps */
} ballchain_wire_sample_t;

/** Data frame payload: 9 + 16 * num_sensors bytes. */
typedef struct {
  uint32_t seq;          /**< +1 per data frame, from 0 at reset; wraps */
  uint32_t board_utime;  /**< board micros() when the frame was closed (after its last read); wraps */
  uint8_t num_sensors;
  ballchain_wire_sample_t sensors[BALLCHAIN_WIRE_MAX_SENSORS];
} ballchain_wire_data_t;
#define BALLCHAIN_WIRE_DATA_SIZE(n) (9u + 16u * (n))

/** One sensor's settings in an info frame (9 bytes on the wire). */
typedef struct {
  uint8_t address;
  uint8_t status;   /**< BALLCHAIN_SENSOR_* */
  uint8_t gain_sel, hallconf, res_x, res_y, res_z;
  uint8_t osr, dig_filt; /**< register 0x02 OSR[1:0], DIG_FILT[4:2] */
  uint16_t period_us;    /**< time between two conversions at these settings (datasheet sequence) */
} ballchain_wire_info_sensor_t;

/** Info frame payload: 18 + 9 * num_sensors bytes. */
typedef struct {
  uint8_t fw_major, fw_minor, fw_patch;
  uint8_t protocol_version;
  uint32_t uart_baud;
  uint16_t i2c_khz;
  uint16_t conversion_us;  /**< the longest period_us of the sensors: one DATA frame per this time */
  uint32_t board_utime;
  uint8_t num_sensors;
  uint8_t reserved;        /**< 0 */
  ballchain_wire_info_sensor_t sensors[BALLCHAIN_WIRE_MAX_SENSORS];
} ballchain_wire_info_t;
#define BALLCHAIN_WIRE_INFO_SIZE(n) (18u + 9u * (n))

/** Error frame payload: 12 bytes. */
typedef struct {
  uint32_t seq;         /**< data frame sequence number when it happened */
  uint32_t board_utime;
  uint8_t address;      /**< sensor's 7-bit address */
  uint8_t code;         /**< BALLCHAIN_ERROR_* */
  uint8_t detail;       /**< Wire error code or the sensor's status byte */
  uint8_t failures;     /**< consecutive failures, saturates at 255 */
} ballchain_wire_error_t;
#define BALLCHAIN_WIRE_ERROR_SIZE 12u

/** CMD_SET_SETTINGS payload, 6 bytes: address, GAIN_SEL << 4 | HALLCONF,
 *  packed RES (as in DATA), OSR, DIG_FILT, 0. The settings of one sensor, or of
 *  every sensor when address is 0. The board refuses (ERROR
 *  BALLCHAIN_ERROR_BAD_SETTINGS, old settings kept) what
 *  ballchain_wire_settings_allowed() refuses. */
typedef struct {
  uint8_t address;  /**< 7-bit I2C address, 0 = every sensor */
  uint8_t gain_sel, hallconf, res_x, res_y, res_z, osr, dig_filt;
} ballchain_wire_settings_t;
#define BALLCHAIN_WIRE_SETTINGS_SIZE 6u

size_t ballchain_wire_pack_settings(const ballchain_wire_settings_t* d, uint8_t* payload, size_t capacity);
/** 0 when the payload is short or sets RES's reserved bits 6-7 (the board
 *  answers ERROR BAD_SETTINGS); GAIN_SEL is the whole upper nibble, so 8-15
 *  reach ballchain_wire_settings_allowed() as they are and are refused. */
int ballchain_wire_unpack_settings(const uint8_t* payload, size_t len, ballchain_wire_settings_t* d);
/**
 * 1 when the MLX90393 accepts these settings and the host can convert their
 * counts: fields in range, HALLCONF 0xC, and not one of the (OSR, DIG_FILT)
 * pairs the datasheet forbids at HALLCONF 0xC: (0,0), (0,1), (1,0).
 */
int ballchain_wire_settings_allowed(const ballchain_wire_settings_t* s);
/**
 * The MLX90393's x, y, z measurement sequence at (OSR, DIG_FILT), the burst
 * period: T_STBY + T_ACTIVE + 3 (67 + 64 2^OSR (2 + 2^DIG_FILT)) + T_CONV_END
 * = 220 + 360 + 3 T_CONVM + 100 us (2033 at OSR 0 / DIG_FILT 2, 200561 at
 * OSR 3 / DIG_FILT 7), in 32 bits on every target; 0 for OSR > 3 or
 * DIG_FILT > 7.
 */
uint32_t ballchain_wire_measurement_time_us(uint8_t osr, uint8_t dig_filt);
/**
 * 1 when a raw word sits at the limit of its RES's range (RES 0/1: 0x7FFF or
 * 0x8000; RES 2: 0x0000 or 0xFFFF; RES 3: 0x0000 or 0x7FFF): the field is
 * beyond what this setting measures and the word is not a reading.
 */
int ballchain_wire_raw_saturated(uint16_t raw, uint8_t res);

size_t ballchain_wire_pack_data(const ballchain_wire_data_t* d, uint8_t* payload, size_t capacity);
int ballchain_wire_unpack_data(const uint8_t* payload, size_t len, ballchain_wire_data_t* d);
size_t ballchain_wire_pack_info(const ballchain_wire_info_t* d, uint8_t* payload, size_t capacity);
int ballchain_wire_unpack_info(const uint8_t* payload, size_t len, ballchain_wire_info_t* d);
size_t ballchain_wire_pack_error(const ballchain_wire_error_t* d, uint8_t* payload, size_t capacity);
int ballchain_wire_unpack_error(const uint8_t* payload, size_t len, ballchain_wire_error_t* d);

/* ---- Counts to tesla (MLX90393 datasheet, HALLCONF 0xC) ------------------ */

/** axis: 0 = x, 1 = y, 2 = z */
/**
 * Signed counts from a raw word: RES 0 and 1 are two's complement, RES 2 has
 * an offset of 32768 and RES 3 of 16384. Returns the signed count.
 */
int32_t ballchain_wire_signed_counts(uint16_t raw, uint8_t res);
/**
 * Sensitivity in nanotesla per LSB (integer: datasheet uT/LSB * 1000) for
 * HALLCONF 0xC: XY 751 601 451 376 300 250 200 150 and Z 1210 968 726 605
 * 484 403 323 242 for GAIN_SEL 0..7, doubled per RES step. Returns 0 for
 * an unsupported HALLCONF, gain, res or axis.
 */
uint32_t ballchain_wire_sensitivity_nT(uint8_t axis, uint8_t gain_sel, uint8_t res, uint8_t hallconf);
/**
 * Field in tesla on one axis: signed counts * sensitivity. Returns 1 and
 * writes *field_T, or 0 (and leaves it) when the settings are unsupported.
 */
int ballchain_wire_counts_to_tesla(uint16_t raw, uint8_t axis, uint8_t gain_sel, uint8_t res,
                                   uint8_t hallconf, double* field_T);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* BALLCHAIN_WIRE_H */
