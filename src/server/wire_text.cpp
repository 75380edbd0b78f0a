// SPDX-License-Identifier: BSD-3-Clause
#include "wire_text.hpp"

#include <cstdio>

#include "ballchain/io/frame_stream.hpp"

namespace ballchain::server::detail {

const char* sensor_status_name(int status) {
  switch (status) {
    case BALLCHAIN_SENSOR_MISSING: return "missing (address not acknowledged)";
    case BALLCHAIN_SENSOR_BUS_ERROR: return "bus error or timeout";
    case BALLCHAIN_SENSOR_DEVICE_ERROR: return "device error (status byte ERROR)";
    case BALLCHAIN_SENSOR_CONFIG_ERROR: return "configuration error (register read-back mismatch)";
    case io::kSensorUnsupportedSettings: return "unsupported settings (HALLCONF is not 0xC)";
    case BALLCHAIN_SENSOR_SATURATED: return "saturated (an axis at the limit of its counts: the field is beyond its GAIN_SEL/RES range)";
    case BALLCHAIN_SENSOR_NO_SAMPLE: return "no sample (no conversion finished in time for the frame)";
    case io::kSensorBadSampleTime: return "sample time outside its frame (sample_utime after the frame's close or several conversion periods before it: a board clock or firmware fault)";
    default: return "unknown status";
  }
}

const char* error_code_name(int code) {
  switch (code) {
    case BALLCHAIN_ERROR_NACK: return "address not acknowledged";
    case BALLCHAIN_ERROR_TIMEOUT: return "I2C timeout";
    case BALLCHAIN_ERROR_BUS: return "I2C bus error";
    case BALLCHAIN_ERROR_STATUS: return "status byte ERROR";
    case BALLCHAIN_ERROR_CONFIG_VERIFY: return "register read-back mismatch";
    case BALLCHAIN_ERROR_RECOVERED: return "recovered";
    case BALLCHAIN_ERROR_BAD_SETTINGS: return "settings refused";
    case BALLCHAIN_ERROR_BUS_CLEARED: return "I2C bus cleared (SDA was held low)";
    default: return "unknown error";
  }
}

std::string hex2(int v) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "0x%02X", v & 0xFF);
  return buf;
}


}  // namespace ballchain::server::detail
