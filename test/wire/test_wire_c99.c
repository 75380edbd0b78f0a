// SPDX-License-Identifier: BSD-3-Clause
/* Compiled with -std=c99 -Wall -Wextra -Wpedantic -Werror: the wire header
 * is plain C99, protocol 2's additions included. */
#include "ballchain/wire.h"

int ballchain_wire_c99_probe(void);
int ballchain_wire_c99_probe(void) {
  uint8_t buf[BALLCHAIN_WIRE_MAX_PAYLOAD];
  uint8_t cmd[BALLCHAIN_WIRE_SETTINGS_SIZE];
  ballchain_wire_decoder_t dec;
  ballchain_wire_settings_t set = {0, 7, 0x0C, 0, 0, 0, 0, 2};
  ballchain_wire_sample_t sample = {0x0C, BALLCHAIN_SENSOR_SATURATED, 0, 7, 0x0C, 0, 0, 0, 0, 2, 0x7FFF, 0, 0, 1u};
  ballchain_wire_info_sensor_t entry = {0x0C, BALLCHAIN_SENSOR_NO_SAMPLE, 7, 0x0C, 0, 0, 0, 0, 2, 2033u};
  int r;
  ballchain_wire_decoder_init(&dec, buf, sizeof buf);
  r = (int)ballchain_wire_decoder_push(&dec, BALLCHAIN_WIRE_SYNC0);
  r += (int)ballchain_wire_pack_settings(&set, cmd, sizeof cmd);
  r += ballchain_wire_unpack_settings(cmd, sizeof cmd, &set);
  r += ballchain_wire_settings_allowed(&set);
  r += ballchain_wire_raw_saturated(sample.raw_x, sample.res_x);
  r += (int)(sample.sample_utime + entry.period_us);
  return r + BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS + BALLCHAIN_ERROR_BAD_SETTINGS + BALLCHAIN_ERROR_BUS_CLEARED;
}
