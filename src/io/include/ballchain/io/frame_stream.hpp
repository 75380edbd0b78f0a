// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// FrameStream: bytes from the sensor board in, typed frames out.
//
// Wraps the shared wire decoder (ballchain_wire.h, docs/protocol.md, protocol
// version 2): one byte at a time, no allocation, CRC checked, resynchronising
// after garbage. On a DATA frame it converts every sensor's counts to tesla
// with the settings the sample carries (GAIN_SEL, RES, HALLCONF), refuses
// saturated samples (the board's status 6, or a raw word at the limit of its
// RES: the host checks too), unwraps the board's 32-bit clock (the frame's
// close time and every sample's end of conversion) and counts sequence gaps
// (a backward or huge jump is a board reset, not lost frames). Every good
// frame is counted: DATA, INFO, ERROR, malformed, of an unknown type.
// Statistics are 64-bit and only grow.
//
// Not thread-safe; one reader thread. push() is O(1) and never throws.

#include <array>
#include <cstdint>

#include "ballchain/wire.h"

namespace ballchain::io {

/// raw_field_t.sensor_status value when the host cannot convert the counts
/// (a HALLCONF other than 0xC, GAIN_SEL beyond 7). 0..4, 6 and 7 are the
/// board's codes, 5 and 8 the host's.
inline constexpr std::int8_t kSensorUnsupportedSettings = 5;
/// An axis at the limit of its counts (BALLCHAIN_SENSOR_SATURATED): set by the
/// board, or by the host when a raw word hits ballchain_wire_raw_saturated().
inline constexpr std::int8_t kSensorSaturated = BALLCHAIN_SENSOR_SATURATED;
/// The board had no finished conversion of this sensor for the frame.
inline constexpr std::int8_t kSensorNoSample = BALLCHAIN_SENSOR_NO_SAMPLE;
/// Host status: the sample's end of conversion (sample_utime) lies after
/// the frame's close or further before it than sample_age_limit_us(): a
/// board clock or firmware fault; the sample is not used.
inline constexpr std::int8_t kSensorBadSampleTime = 8;
/// A frame closes within 1.5 periods of its first sample and holds each
/// sensor's newest conversion, so a sample is at most about two of its
/// periods old; three, plus a margin for a slow loop, is the limit.
inline constexpr std::int64_t kSampleAgePeriods = 3;
inline constexpr std::int64_t kSampleAgeMargin_us = 5000;
/// The oldest a sample at (OSR, DIG_FILT) may be when its frame closes, us
/// (0 for settings outside the datasheet's fields: no age is plausible).
std::int64_t sample_age_limit_us(std::uint8_t osr, std::uint8_t dig_filt);
inline constexpr int kMaxSensors = BALLCHAIN_WIRE_MAX_SENSORS;
/// The largest forward sequence jump counted as lost frames: two seconds at
/// 500 Hz. A bigger jump (one frame with seq + 0x7FFFFFFE) is not 2^31 lost
/// frames but a board that restarted or a corrupt sequence number.
inline constexpr std::uint32_t kMaxSequenceGap = 1000;

/// One data frame, converted: what raw_field_t carries, plus the host's
/// monotonic arrival time for latency measurement.
struct RawField {
  std::int64_t host_utime = 0;   ///< wall clock at the frame's last byte, us since the epoch
  std::int64_t arrival_ns = 0;   ///< steady clock at the frame's last byte, ns (latency origin)
  /// Board micros() when the board closed the frame (after its last read),
  /// unwrapped across its 32-bit wrap, us; restarts with the board.
  std::int64_t board_utime = 0;
  std::uint32_t seq = 0;
  int num_sensors = 0;
  /// Sensor j's field in its own frame, tesla, board gain applied; NaN when
  /// sensor_status[j] != 0.
  std::array<std::array<double, 3>, kMaxSensors> field_T{};
  std::array<std::int8_t, kMaxSensors> sensor_status{};
  std::array<std::uint8_t, kMaxSensors> address{};
  /// Board clock at the end of sensor j's conversion, unwrapped like
  /// board_utime (same clock and epoch), us. For a sample without a
  /// conversion (board status 1..4 or 7) it is board_utime.
  std::array<std::int64_t, kMaxSensors> sample_utime{};
  /// The OSR and DIG_FILT of sensor j's conversion (register 0x02).
  std::array<std::uint8_t, kMaxSensors> osr{};
  std::array<std::uint8_t, kMaxSensors> dig_filt{};
};

struct StreamStats {
  std::uint64_t bytes_received = 0;
  std::uint64_t frames_ok = 0;          ///< DATA frames with a good CRC
  std::uint64_t info_frames = 0;
  std::uint64_t error_frames = 0;
  /// Frames with a good CRC whose payload does not parse (a DATA frame with
  /// n = 255 sensors, a short INFO, ...): a protocol mismatch.
  std::uint64_t frames_malformed = 0;
  /// Good frames of a type this host does not know (skipped).
  std::uint64_t other_frames = 0;
  std::uint64_t frames_bad_crc = 0;
  std::uint64_t frames_too_long = 0;
  std::uint64_t frames_bad_version = 0;
  /// Data frames missing by sequence gaps of at most kMaxSequenceGap.
  std::uint64_t frames_dropped = 0;
  std::uint64_t bytes_discarded = 0;    ///< bytes not part of a good frame
  /// The sequence went backwards or jumped ahead by more than
  /// kMaxSequenceGap: a board restart (or a foreign stream), not lost frames;
  /// the sequence and the board clock start again from that frame.
  std::uint64_t board_resets = 0;
  /// Sensor samples with a non-zero status other than saturated (missing,
  /// bus, device, config error, unsupported settings, no sample).
  std::uint64_t sensor_errors = 0;
  /// Sensor samples refused as saturated (status 6: flagged by the board, or
  /// a raw word at its RES's limit); never used as a reading.
  std::uint64_t samples_saturated = 0;
  /// Samples refused for their sample_utime (kSensorBadSampleTime).
  std::uint64_t samples_bad_time = 0;
  /// All frames the decoder rejected (what status_t.frames_bad_crc reports).
  std::uint64_t frames_rejected() const { return frames_bad_crc + frames_too_long + frames_bad_version; }
};

enum class StreamEvent {
  kNone = 0,     ///< no frame ended on this byte
  kData,         ///< data() holds a new sample
  kInfo,         ///< info() holds the board's settings
  kError,        ///< error() holds a sensor failure report
  kOther,        ///< a good frame of a type this host does not know (skipped)
  kMalformed,    ///< good CRC but the payload does not parse
  kBadCrc,       ///< a frame was dropped by its CRC
  kTooLong,      ///< a header with an impossible length was dropped
  kBadVersion,   ///< a header of another protocol version was dropped
};

class FrameStream {
 public:
  FrameStream();
  FrameStream(const FrameStream&) = delete;
  FrameStream& operator=(const FrameStream&) = delete;

  /// Feeds one received byte; the times are those of its arrival.
  StreamEvent push(std::uint8_t byte, std::int64_t host_utime, std::int64_t arrival_ns);

  /// A new connection: the decoder resynchronises, sequence tracking restarts
  /// (a gap across a reconnect is not counted) and the last INFO is
  /// forgotten. Statistics are kept.
  void restart();

  const RawField& data() const { return data_; }
  /// The last INFO frame (firmware, settings in force per sensor).
  const ballchain_wire_info_t& info() const { return info_; }
  /// True once an INFO frame arrived since construction or restart().
  bool have_info() const { return have_info_; }
  /// The settings in force of the sensor at `address` per the last INFO
  /// (address set to it), or false when no INFO lists it.
  bool info_settings(std::uint8_t address, ballchain_wire_settings_t* settings) const;
  /// The settings a conversion of the sensor at `address` in the last DATA
  /// frame was made with (its sample's status OK or saturated), or false
  /// when that frame has no conversion of it.
  bool sample_settings(std::uint8_t address, ballchain_wire_settings_t* settings) const;
  const ballchain_wire_error_t& error() const { return error_; }
  /// Version byte of the last rejected header (for "board speaks protocol N").
  std::uint8_t last_bad_version() const { return last_bad_version_; }
  const StreamStats& stats() const { return stats_; }

 private:
  StreamEvent on_frame();
  void convert(const ballchain_wire_data_t& frame, std::int64_t host_utime, std::int64_t arrival_ns);

  std::array<std::uint8_t, BALLCHAIN_WIRE_MAX_PAYLOAD> buffer_{};
  ballchain_wire_decoder_t decoder_{};
  std::uint32_t decoder_discarded_ = 0;  // decoder_.stats.bytes_discarded already counted
  ballchain_wire_data_t wire_data_{};
  RawField data_;
  ballchain_wire_info_t info_{};
  bool have_info_ = false;
  ballchain_wire_error_t error_{};
  StreamStats stats_;
  bool have_seq_ = false;
  std::uint32_t last_seq_ = 0;
  std::uint32_t last_board_utime_ = 0;
  std::int64_t board_utime_unwrapped_ = 0;
  std::uint8_t last_bad_version_ = 0;
  std::uint8_t header_version_ = 0;
  int header_index_ = 0;
};

}  // namespace ballchain::io
