// SPDX-License-Identifier: BSD-3-Clause
// FrameStream: wire decoder + counts to tesla + stream statistics.
#include "ballchain/io/frame_stream.hpp"

#include <limits>

namespace ballchain::io {

FrameStream::FrameStream() { restart(); }

void FrameStream::restart() {
  ballchain_wire_decoder_init(&decoder_, buffer_.data(), buffer_.size());
  decoder_discarded_ = 0;
  have_seq_ = false;
  have_info_ = false;
  header_index_ = 0;
}

namespace {
// The settings fields of an INFO sensor entry or a DATA sample (same names).
template <typename WireSensor>
ballchain_wire_settings_t settings_of(const WireSensor& s) {
  ballchain_wire_settings_t out{};
  out.address = s.address;
  out.gain_sel = s.gain_sel;
  out.hallconf = s.hallconf;
  out.res_x = s.res_x;
  out.res_y = s.res_y;
  out.res_z = s.res_z;
  out.osr = s.osr;
  out.dig_filt = s.dig_filt;
  return out;
}
}  // namespace

bool FrameStream::info_settings(std::uint8_t address, ballchain_wire_settings_t* settings) const {
  if (!have_info_) return false;
  for (int j = 0; j < info_.num_sensors; ++j) {
    if (info_.sensors[j].address != address) continue;
    *settings = settings_of(info_.sensors[j]);
    return true;
  }
  return false;
}

bool FrameStream::sample_settings(std::uint8_t address, ballchain_wire_settings_t* settings) const {
  if (!have_seq_) return false;
  for (int j = 0; j < wire_data_.num_sensors; ++j) {
    const ballchain_wire_sample_t& s = wire_data_.sensors[j];
    if (s.address != address) continue;
    if (s.status != BALLCHAIN_SENSOR_OK && s.status != BALLCHAIN_SENSOR_SATURATED) return false;
    *settings = settings_of(s);
    return true;
  }
  return false;
}

StreamEvent FrameStream::push(std::uint8_t byte, std::int64_t host_utime, std::int64_t arrival_ns) {
  ++stats_.bytes_received;
  // Remember the version byte of the header being received (the decoder
  // does not expose it), for the "board speaks protocol N" message.
  if (header_index_ == 0 && byte == BALLCHAIN_WIRE_SYNC0) {
    header_index_ = 1;
  } else if (header_index_ == 1) {
    header_index_ = byte == BALLCHAIN_WIRE_SYNC1 ? 2 : (byte == BALLCHAIN_WIRE_SYNC0 ? 1 : 0);
  } else if (header_index_ == 2) {
    header_version_ = byte;
    header_index_ = 0;
  } else {
    header_index_ = 0;
  }
  const ballchain_wire_status_t status = ballchain_wire_decoder_push(&decoder_, byte);
  const std::uint32_t discarded = decoder_.stats.bytes_discarded;
  stats_.bytes_discarded += static_cast<std::uint32_t>(discarded - decoder_discarded_);
  decoder_discarded_ = discarded;
  switch (status) {
    case BALLCHAIN_WIRE_INCOMPLETE: return StreamEvent::kNone;
    case BALLCHAIN_WIRE_BAD_CRC: ++stats_.frames_bad_crc; return StreamEvent::kBadCrc;
    case BALLCHAIN_WIRE_TOO_LONG: ++stats_.frames_too_long; return StreamEvent::kTooLong;
    case BALLCHAIN_WIRE_BAD_VERSION:
      ++stats_.frames_bad_version;
      last_bad_version_ = header_version_;
      return StreamEvent::kBadVersion;
    case BALLCHAIN_WIRE_OK: break;
  }
  if (decoder_.type == BALLCHAIN_WIRE_TYPE_DATA) {
    if (!ballchain_wire_unpack_data(decoder_.buffer, decoder_.length, &wire_data_)) {
      ++stats_.frames_malformed;
      return StreamEvent::kMalformed;
    }
    convert(wire_data_, host_utime, arrival_ns);
    ++stats_.frames_ok;
    return StreamEvent::kData;
  }
  return on_frame();
}

StreamEvent FrameStream::on_frame() {
  switch (decoder_.type) {
    case BALLCHAIN_WIRE_TYPE_INFO:
      if (!ballchain_wire_unpack_info(decoder_.buffer, decoder_.length, &info_)) break;
      have_info_ = true;
      ++stats_.info_frames;
      return StreamEvent::kInfo;
    case BALLCHAIN_WIRE_TYPE_ERROR:
      if (!ballchain_wire_unpack_error(decoder_.buffer, decoder_.length, &error_)) break;
      ++stats_.error_frames;
      return StreamEvent::kError;
    default:
      ++stats_.other_frames;
      return StreamEvent::kOther;
  }
  ++stats_.frames_malformed;
  return StreamEvent::kMalformed;
}

std::int64_t sample_age_limit_us(std::uint8_t osr, std::uint8_t dig_filt) {
  const std::int64_t period_us = ballchain_wire_measurement_time_us(osr, dig_filt);
  return period_us == 0 ? 0 : kSampleAgePeriods * period_us + kSampleAgeMargin_us;
}

void FrameStream::convert(const ballchain_wire_data_t& frame, std::int64_t host_utime, std::int64_t arrival_ns) {
  // Sequence gaps: a forward jump of at most kMaxSequenceGap is lost
  // frames (across the 32-bit wrap too); a backward or bigger jump is a
  // board restart (its clock restarts too), else one corrupt seq would
  // count 2^31 lost frames, and the return to the old sequence as many again.
  bool reset = !have_seq_;
  if (have_seq_) {
    const std::uint32_t gap = frame.seq - (last_seq_ + 1u);
    if (gap != 0) {
      if (gap <= kMaxSequenceGap) {
        stats_.frames_dropped += gap;
      } else {
        ++stats_.board_resets;
        reset = true;
      }
    }
  }
  if (reset) {
    board_utime_unwrapped_ = frame.board_utime;
  } else {
    board_utime_unwrapped_ += static_cast<std::uint32_t>(frame.board_utime - last_board_utime_);
  }
  have_seq_ = true;
  last_seq_ = frame.seq;
  last_board_utime_ = frame.board_utime;

  data_.host_utime = host_utime;
  data_.arrival_ns = arrival_ns;
  data_.board_utime = board_utime_unwrapped_;
  data_.seq = frame.seq;
  data_.num_sensors = frame.num_sensors;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  for (int j = 0; j < frame.num_sensors; ++j) {
    const ballchain_wire_sample_t& s = frame.sensors[j];
    data_.address[j] = s.address;
    data_.osr[j] = s.osr;
    data_.dig_filt[j] = s.dig_filt;
    std::int8_t status = static_cast<std::int8_t>(s.status);
    // The sample's end of conversion, on the unwrapped clock: it lies a
    // little before the frame's close (a signed 32-bit difference); one
    // outside sample_time_window_us() is not believed.
    const bool converted = status == BALLCHAIN_SENSOR_OK || status == BALLCHAIN_SENSOR_SATURATED;
    const std::int64_t age_us = static_cast<std::int32_t>(frame.board_utime - s.sample_utime);
    data_.sample_utime[j] = board_utime_unwrapped_;
    if (converted && (age_us < 0 || age_us > sample_age_limit_us(s.osr, s.dig_filt))) {
      status = kSensorBadSampleTime;
    } else if (converted) {
      data_.sample_utime[j] = board_utime_unwrapped_ - age_us;
    }
    const std::uint16_t raw[3] = {s.raw_x, s.raw_y, s.raw_z};
    const std::uint8_t res[3] = {s.res_x, s.res_y, s.res_z};
    for (int axis = 0; axis < 3; ++axis) {
      double field_T = kNaN;
      if (status == 0 && !ballchain_wire_counts_to_tesla(raw[axis], static_cast<std::uint8_t>(axis), s.gain_sel,
                                                         res[axis], s.hallconf, &field_T)) {
        status = kSensorUnsupportedSettings;
      }
      data_.field_T[j][axis] = field_T;
    }
    // A word at the limit of its range is not a reading, whatever the board
    // said (another firmware may not check).
    if (status == 0) {
      for (int axis = 0; axis < 3; ++axis) {
        if (ballchain_wire_raw_saturated(raw[axis], res[axis])) status = kSensorSaturated;
      }
    }
    if (status != 0) {
      data_.field_T[j] = {kNaN, kNaN, kNaN};
      if (status == kSensorSaturated) {
        ++stats_.samples_saturated;
      } else if (status == kSensorBadSampleTime) {
        ++stats_.samples_bad_time;
      } else {
        ++stats_.sensor_errors;
      }
    }
    data_.sensor_status[j] = status;
  }
}

}  // namespace ballchain::io
