// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The words the server's log lines use for the wire's codes (private to
// ballchain::server).

#include <string>

namespace ballchain::server::detail {

/// "0x0C": an I2C address or a detail byte.
std::string hex2(int v);
/// What a DATA frame's sensor_status means (BALLCHAIN_SENSOR_*, io's own).
const char* sensor_status_name(int status);
/// What an ERROR frame's code means (BALLCHAIN_ERROR_*).
const char* error_code_name(int code);

}  // namespace ballchain::server::detail
