// SPDX-License-Identifier: BSD-3-Clause
// ballchain_board: reads four MLX90393 magnetometers (I2C 0x0C..0x0F) at the
// sensors' own rate and streams one DATA frame per measurement round over the
// UART at 1,000,000 baud (docs/protocol.md, firmware/README.md).
//
// Each sensor runs in burst mode (SB): it converts back to back, one result
// every measurement_time_us() of its settings (2033 us at OSR 0, DIG_FILT 2).
// The firmware keeps a deadline per sensor, the predicted end of its next
// conversion, and reads it (RM) only then; an RM answered with ERROR before
// the data is ready is retried shortly after, not counted as a failure, and
// moves that sensor's deadline. A frame closes when every working sensor has
// delivered its newest sample (each stamped with its end of conversion), or
// one period after it opened, so a missing or failing sensor never holds the
// others back. A sensor that fails kFailuresBeforeDown times in a row is
// re-initialised once a second, without blocking the others (the reset wait
// is a deadline too); it joins the frames with its first fresh sample. While
// no sensor works, DATA frames are paced at kIdleFramePeriod_ms.
//
// Host commands: QUERY_INFO, RESET_SENSORS, SET_SETTINGS (all sensors or
// one; refused with an ERROR frame when the datasheet forbids the
// combination, the old settings staying). INFO at start, once a second and
// after commands (one answer per 5 ms however many arrive). At most
// kCommandBytesPerLoop input bytes are decoded per loop pass, so input at
// any rate leaves the sensors served.
//
// Board: ATmega328P 16 MHz (Uno, Nano). Builds in the Arduino IDE (the src/
// folder is compiled with the sketch) and headless with arduino-mk (Makefile).
#include <Arduino.h>

#include "src/board/twi_bus.h"
#include "src/mlx90393/mlx90393.h"
#include "src/wire/ballchain_wire.h"

namespace {

constexpr uint8_t kFwMajor = 2, kFwMinor = 0, kFwPatch = 0;
constexpr uint32_t kUartBaud = 1000000;      // exact at 16 MHz (U2X, UBRR 1)
constexpr uint32_t kI2cHz = 400000;          // MLX90393 fast mode
constexpr uint16_t kBusTimeout_us = 2000;    // per bus step; a step takes <= 23 us
constexpr uint8_t kNumSensors = 4;
const uint8_t kAddresses[kNumSensors] = {0x0C, 0x0D, 0x0E, 0x0F};
constexpr uint8_t kFailuresBeforeDown = 3;
constexpr uint16_t kRetryPeriod_ms = 1000;
constexpr uint16_t kInfoPeriod_ms = 1000;
constexpr uint8_t kIdleFramePeriod_ms = 20;  // <= 50 empty frames/s while no sensor works
// After the datasheet's 1.5 ms reset time: margin for the sensor's oscillator.
constexpr uint16_t kResetMargin_us = 100;
// An RM answered "not ready" is retried this much later; the end of that
// conversion lies within the last step, so its time is the retry's minus
// half a step.
constexpr uint16_t kNotReadyRetry_us = 40;
// Each "not ready" answer lengthens that sensor's period by this much (up to
// a quarter more than the datasheet's), so a sensor whose oscillator is slow
// is soon read only after its conversions end.
constexpr uint16_t kPeriodStep_us = 8;
// Sensor i's conversions end i * kStagger_us after sensor 0's: about what an
// RM takes with the firmware's turns between bytes (~350 us at 400 kHz), so
// the four are read back to back, each as its data arrives, and a frame
// closes ~1.4 ms into the 2 ms period.
constexpr uint16_t kStagger_us = 350;
// From the start of an SB transaction to its STOP (START, address, command,
// STOP: 20 bit times at 400 kHz, plus the interrupt's turns).
constexpr uint16_t kCommandLead_us = 60;
constexpr uint16_t kTxStallPolls = 2000;  // >= 4 cycles each: > 0.5 ms
// Host bytes decoded per main-loop pass: a loop pass takes tens of
// microseconds when no sensor is due, so this keeps up with any command
// rate a host needs while bounding the time taken from the sensors (at
// 45 kB/s of input: 8 bytes per pass gave 420 frames/s, 2 give 457).
constexpr uint8_t kCommandBytesPerLoop = 2;
// INFO answers to commands are at least this far apart (<= 200 INFO/s, an
// eighth of the UART), coalescing a burst of commands into one answer.
constexpr uint16_t kInfoAnswerGap_us = 5000;

// Where a sensor is in its life cycle.
enum class Phase : uint8_t {
  kDown,       // not answering: re-initialised at retry_ms
  kResetting,  // RT sent at since_us; configured after the reset time
  kArming,     // configured; SB at due_us, in step with the others (aligned_sb_time)
  kStarting,   // burst running, first sample not read yet: not in frames yet
  kLive        // delivering samples: every frame waits for it
};

struct Sensor {
  Phase phase = Phase::kResetting;
  uint8_t status = BALLCHAIN_SENSOR_NO_SAMPLE;  // last failure, reported while not live
  uint8_t failures = 0;       // consecutive, saturating
  bool failed_before = false; // for the RECOVERED report
  uint32_t since_us = 0;      // kResetting: RT time
  uint32_t due_us = 0;        // kArming: SB time; kStarting/kLive: predicted end of the next conversion
  uint32_t not_ready_since_us = 0;  // first "not ready" answer for this conversion
  uint32_t not_ready_stop_us = 0;   // its latest one's RM STOP: the conversion ended after it
  bool not_ready = false;
  // 32 bits: the slowest settings take 200 ms (OSR 3, DIG_FILT 7).
  uint32_t nominal_period_us = 0;  // measurement_time_us() of the settings in force
  uint32_t period_us = 0;     // nominal, lengthened by "not ready" answers
  uint32_t retry_ms = 0;
  bool aligned = false;       // kArming: due_us is the SB time in step with the others
  mlx90393::Settings settings;  // requested (defaults documented in mlx90393.h)
};

TwiBus bus;
mlx90393::Mlx90393 devices[kNumSensors] = {{bus, kAddresses[0]}, {bus, kAddresses[1]},
                                            {bus, kAddresses[2]}, {bus, kAddresses[3]}};
Sensor sensors[kNumSensors];

// The frame being collected: a slot per sensor, filled by its newest result.
ballchain_wire_data_t frame;
bool filled[kNumSensors];
bool frame_open = false;
uint32_t frame_opened_us = 0;
uint32_t last_frame_ms = 0;
uint32_t seq = 0;
uint32_t last_info_ms = 0;
uint32_t last_info_us = 0;
bool info_wanted = false;  // a command asked for INFO (maybe_send_info)

// Transmission: frames are encoded in tx_frame, queued whole in txq and
// written to the UART data register one byte at a time by pump_tx(), from
// the main loop and while the I2C bus is busy (no interrupt per byte; see
// src/board/twi_bus.h). 256 bytes: uint8_t indices wrap by themselves.
uint8_t tx_frame[BALLCHAIN_WIRE_DATA_SIZE(kNumSensors) + BALLCHAIN_WIRE_OVERHEAD];
uint8_t txq[256];
uint8_t txq_head = 0, txq_tail = 0;
uint8_t rx_payload[BALLCHAIN_WIRE_SETTINGS_SIZE + 2];
ballchain_wire_decoder_t rx_decoder;

bool due(uint32_t now, uint32_t t) { return static_cast<int32_t>(now - t) >= 0; }

uint16_t tx_stalled_polls = 0;

// One byte to the UART when its data register is empty. Called every few
// microseconds (a byte takes 10 us), so it must stay cheap: no clock read.
// Also after kTxStallPolls polls without UDRE (far more than 10 us, so the
// register is empty by then): simavr 1.6 clears UDRE when Serial.begin()
// writes UCSR0A, which the real USART ignores, and raises it again only after
// a byte is written.
void pump_tx() {
  if (txq_head == txq_tail) return;
  if (!(UCSR0A & _BV(UDRE0)) && ++tx_stalled_polls < kTxStallPolls) return;
  UDR0 = txq[txq_tail++];
  tx_stalled_polls = 0;
}

uint8_t* tx_payload() { return tx_frame + BALLCHAIN_WIRE_HEADER_SIZE; }
constexpr size_t kTxPayloadCapacity = sizeof tx_frame - BALLCHAIN_WIRE_OVERHEAD;

// Encodes the payload in tx_frame and queues the frame (waiting, while
// pumping, only if the queue is too full for it).
void send_payload(uint8_t type, size_t payload_len) {
  const uint8_t n = static_cast<uint8_t>(ballchain_wire_encode(type, tx_frame + BALLCHAIN_WIRE_HEADER_SIZE,
                                                               payload_len, tx_frame, sizeof tx_frame));
  while (static_cast<uint8_t>(txq_tail - txq_head - 1) < n) pump_tx();
  for (uint8_t k = 0; k < n; ++k) txq[txq_head++] = tx_frame[k];
}

uint8_t sensor_status_of(mlx90393::Result r) {
  switch (r) {
    case mlx90393::Result::kOk:
      return BALLCHAIN_SENSOR_OK;
    case mlx90393::Result::kNack:
      return BALLCHAIN_SENSOR_MISSING;
    case mlx90393::Result::kStatusError:
    case mlx90393::Result::kNoResetFlag:
      return BALLCHAIN_SENSOR_DEVICE_ERROR;
    case mlx90393::Result::kVerifyMismatch:
    case mlx90393::Result::kInvalidSettings:
      return BALLCHAIN_SENSOR_CONFIG_ERROR;
    default:
      return BALLCHAIN_SENSOR_BUS_ERROR;
  }
}

uint8_t error_code_of(mlx90393::Result r) {
  switch (r) {
    case mlx90393::Result::kNack:
      return BALLCHAIN_ERROR_NACK;
    case mlx90393::Result::kTimeout:
      return BALLCHAIN_ERROR_TIMEOUT;
    case mlx90393::Result::kStatusError:
    case mlx90393::Result::kNoResetFlag:
      return BALLCHAIN_ERROR_STATUS;
    case mlx90393::Result::kVerifyMismatch:
    case mlx90393::Result::kInvalidSettings:
      return BALLCHAIN_ERROR_CONFIG_VERIFY;
    default:
      return BALLCHAIN_ERROR_BUS;
  }
}

// The settings fields of a DATA sample or an INFO sensor entry (same names).
template <typename WireSensor>
void fill_settings(WireSensor& s, const mlx90393::Settings& set) {
  s.gain_sel = set.gain_sel;
  s.hallconf = set.hallconf;
  s.res_x = set.res_x;
  s.res_y = set.res_y;
  s.res_z = set.res_z;
  s.osr = set.osr;
  s.dig_filt = set.dig_filt;
}

void send_error(uint8_t address, uint8_t code, uint8_t detail, uint8_t failures) {
  ballchain_wire_error_t e;
  e.seq = seq;
  e.board_utime = micros();
  e.address = address;
  e.code = code;
  e.detail = detail;
  e.failures = failures;
  uint8_t* payload = tx_payload();
  send_payload(BALLCHAIN_WIRE_TYPE_ERROR, ballchain_wire_pack_error(&e, payload, kTxPayloadCapacity));
}

void send_info() {
  ballchain_wire_info_t info;
  info.fw_major = kFwMajor;
  info.fw_minor = kFwMinor;
  info.fw_patch = kFwPatch;
  info.protocol_version = BALLCHAIN_WIRE_VERSION;
  info.uart_baud = kUartBaud;
  info.i2c_khz = kI2cHz / 1000;
  info.conversion_us = 0;
  info.board_utime = micros();
  info.num_sensors = kNumSensors;
  info.reserved = 0;
  for (uint8_t i = 0; i < kNumSensors; ++i) {
    const Sensor& st = sensors[i];
    const bool configured = st.phase == Phase::kArming || st.phase == Phase::kStarting || st.phase == Phase::kLive;
    const mlx90393::Settings& s = configured ? devices[i].settings() : st.settings;
    ballchain_wire_info_sensor_t& o = info.sensors[i];
    o.address = kAddresses[i];
    o.status = st.phase == Phase::kLive ? static_cast<uint8_t>(BALLCHAIN_SENSOR_OK) : st.status;
    fill_settings(o, s);
    // The wire fields are 16 bits: longer periods are sent as 65535.
    const uint16_t period = st.period_us > 0xFFFFu ? 0xFFFFu : static_cast<uint16_t>(st.period_us);
    o.period_us = period;
    if (period > info.conversion_us) info.conversion_us = period;
  }
  uint8_t* payload = tx_payload();
  send_payload(BALLCHAIN_WIRE_TYPE_INFO, ballchain_wire_pack_info(&info, payload, kTxPayloadCapacity));
}

void go_down(uint8_t i) {
  Sensor& st = sensors[i];
  st.phase = Phase::kDown;
  st.retry_ms = millis() + kRetryPeriod_ms;
}

// One failed operation. Reported in an ERROR frame the first time and when
// the sensor goes down; the sensor stays in the frames until then.
void note_failure(uint8_t i, mlx90393::Result r) {
  Sensor& st = sensors[i];
  st.status = sensor_status_of(r);
  st.failed_before = true;
  if (st.failures < 255) ++st.failures;
  const bool first = st.failures == 1;
  const bool setting_up = st.phase == Phase::kResetting || st.phase == Phase::kDown;
  if (setting_up || st.failures >= kFailuresBeforeDown) go_down(i);
  const uint8_t detail = (r == mlx90393::Result::kStatusError || r == mlx90393::Result::kNoResetFlag)
                             ? devices[i].last_status()
                             : devices[i].last_bus_code();
  if (first || st.phase == Phase::kDown) send_error(kAddresses[i], error_code_of(r), detail, st.failures);
}

// EX + RT; configure() follows after the reset time (service_sensor).
void start_reset(uint8_t i) {
  Sensor& st = sensors[i];
  st.phase = Phase::kResetting;
  filled[i] = false;
  const mlx90393::Result r = devices[i].reset_start();
  st.since_us = micros();
  if (r != mlx90393::Result::kOk) note_failure(i, r);
}

// Burst with the settings in force; the first result is one period away.
void start_burst(uint8_t i) {
  Sensor& st = sensors[i];
  const mlx90393::Result r = devices[i].start_burst(mlx90393::kAxisXYZ);
  if (r != mlx90393::Result::kOk) {
    note_failure(i, r);
    if (st.phase != Phase::kDown) go_down(i);
    return;
  }
  // The conversions start at the SB's STOP, before its answer was read.
  st.due_us = bus.last_write_end_us() + st.period_us;
  st.not_ready = false;
  st.phase = Phase::kStarting;
}

// Sensor i is configured: it starts (SB) at the next service, in step with
// the others (aligned_sb_time).
void arm(uint8_t i) {
  Sensor& st = sensors[i];
  st.nominal_period_us =
      mlx90393::measurement_time_us(devices[i].settings(), mlx90393::kAxisXYZ);
  st.period_us = st.nominal_period_us;
  st.phase = Phase::kArming;
  st.aligned = false;
  st.due_us = micros();
}

// The time to send sensor i's SB so that its conversions end kStagger_us *
// (i - j) after those of a running sensor j with the same period (a frame's
// samples then come one RM apart): the first such time still ahead. False
// when no sensor runs at that period.
bool aligned_sb_time(uint8_t i, uint32_t now, uint32_t* sb_us) {
  const uint32_t period = sensors[i].nominal_period_us;
  for (uint8_t j = 0; j < kNumSensors; ++j) {
    const Sensor& o = sensors[j];
    if (j == i || (o.phase != Phase::kStarting && o.phase != Phase::kLive) || o.nominal_period_us != period) continue;
    // o's next end, moved to slot i, minus the sequence and the SB's lead.
    uint32_t sb = o.due_us + static_cast<uint32_t>(static_cast<int32_t>(i - j) * kStagger_us) - period -
                  kCommandLead_us;
    while (!due(sb, now + 20)) sb += period;
    *sb_us = sb;
    return true;
  }
  return false;
}

void configure_and_start(uint8_t i) {
  const mlx90393::Result r = devices[i].configure(sensors[i].settings);
  if (r != mlx90393::Result::kOk) {
    note_failure(i, r);
    return;
  }
  arm(i);
}

// Stores a result in sensor i's slot of the open frame (the newest wins).
void fill_slot(uint8_t i, uint8_t status, const mlx90393::RawSample* raw, uint32_t sample_utime) {
  ballchain_wire_sample_t& s = frame.sensors[i];
  s.address = kAddresses[i];
  s.status = status;
  fill_settings(s, devices[i].settings());
  s.mlx_status = raw != nullptr ? raw->status : 0;
  s.raw_x = raw != nullptr ? raw->x : 0;
  s.raw_y = raw != nullptr ? raw->y : 0;
  s.raw_z = raw != nullptr ? raw->z : 0;
  s.sample_utime = sample_utime;
  filled[i] = true;
  if (!frame_open) {
    frame_open = true;
    frame_opened_us = micros();
  }
}

bool any_saturated(const mlx90393::RawSample& raw, const mlx90393::Settings& set) {
  return ballchain_wire_raw_saturated(raw.x, set.res_x) || ballchain_wire_raw_saturated(raw.y, set.res_y) ||
         ballchain_wire_raw_saturated(raw.z, set.res_z);
}

void send_frame();

// The sensor whose sample starts a round: the lowest-numbered live one among
// those with the longest period (conversions are aligned in index order,
// aligned_sb_time), or kNumSensors if none is live.
uint8_t round_leader() {
  uint8_t leader = kNumSensors;
  for (uint8_t i = 0; i < kNumSensors; ++i) {
    if (sensors[i].phase != Phase::kLive) continue;
    if (leader == kNumSensors || sensors[i].period_us > sensors[leader].period_us) leader = i;
  }
  return leader;
}

// The leader's new sample belongs to a new round: a frame that already
// holds the others' samples goes out first (the missing ones as
// NO_SAMPLE). Without this, a sensor that starts after the others' round
// began would keep every later frame a round apart.
void start_round_if_leader(uint8_t i) {
  if (!frame_open || filled[i] || i != round_leader()) return;
  send_frame();
}

// RM at (or after) the predicted end of conversion.
void read_sensor(uint8_t i, uint32_t now) {
  Sensor& st = sensors[i];
  mlx90393::RawSample raw;
  const mlx90393::Result r = devices[i].read_xyz(&raw);
  // The sensor took the RM at the STOP of its command: what it answered is
  // what was done by then.
  const uint32_t rm_us = bus.last_write_end_us();
  const bool not_ready = r == mlx90393::Result::kStatusError && (raw.status & mlx90393::kStatusError) != 0;
  if (not_ready && !(st.not_ready && now - st.not_ready_since_us > st.period_us)) {
    // Still converting (the sensor's clock is a little slower than ours):
    // retry soon. Only a whole period of "not ready" is a failure.
    if (!st.not_ready) st.not_ready_since_us = now;
    st.not_ready = true;
    st.not_ready_stop_us = rm_us;
    st.due_us = now + kNotReadyRetry_us;
    if (st.period_us < st.nominal_period_us + st.nominal_period_us / 4u) st.period_us += kPeriodStep_us;
    return;
  }
  if (r != mlx90393::Result::kOk) {
    st.not_ready = false;
    st.due_us += st.period_us;
    if (due(now, st.due_us)) st.due_us = now + st.period_us;
    note_failure(i, r);
    if (st.phase == Phase::kLive) fill_slot(i, st.status, nullptr, now);
    return;
  }
  // The conversion read ended at the deadline, or, when "not ready"
  // answers moved the deadline, between the last of them and this RM; when
  // the RM came late by whole periods, at the last deadline it passed.
  uint32_t end_us;
  if (st.not_ready) {
    end_us = st.not_ready_stop_us + (rm_us - st.not_ready_stop_us) / 2;
  } else {
    end_us = st.due_us;
    while (static_cast<int32_t>(rm_us - end_us) >= static_cast<int32_t>(st.period_us)) end_us += st.period_us;
  }
  st.not_ready = false;
  st.due_us = end_us + st.period_us;
  st.failures = 0;
  st.status = BALLCHAIN_SENSOR_OK;
  const bool recovered = st.phase == Phase::kStarting && st.failed_before;
  st.phase = Phase::kLive;
  st.failed_before = false;
  start_round_if_leader(i);
  const mlx90393::Settings& set = devices[i].settings();
  fill_slot(i, any_saturated(raw, set) ? static_cast<uint8_t>(BALLCHAIN_SENSOR_SATURATED)
                                       : static_cast<uint8_t>(BALLCHAIN_SENSOR_OK),
            &raw, end_us);
  if (recovered) send_error(kAddresses[i], BALLCHAIN_ERROR_RECOVERED, 0, 0);
}

void service_sensor(uint8_t i) {
  Sensor& st = sensors[i];
  const uint32_t now = micros();
  switch (st.phase) {
    case Phase::kDown:
      if (due(millis(), st.retry_ms)) start_reset(i);
      break;
    case Phase::kResetting:
      if (now - st.since_us >= mlx90393::kResetWait_us + kResetMargin_us) configure_and_start(i);
      break;
    case Phase::kArming:
      if (!due(now, st.due_us)) break;
      if (!st.aligned) {
        st.aligned = true;
        if (aligned_sb_time(i, now, &st.due_us)) break;
      }
      start_burst(i);
      break;
    case Phase::kStarting:
    case Phase::kLive:
      if (due(now, st.due_us)) read_sensor(i, now);
      break;
  }
}

uint32_t longest_live_period() {
  uint32_t p = 0;
  for (uint8_t i = 0; i < kNumSensors; ++i)
    if (sensors[i].phase == Phase::kLive && sensors[i].period_us > p) p = sensors[i].period_us;
  return p;
}

// Sends the frame when every live sensor has a result in it, or 1.5 periods
// after it opened (a live sensor without a result is NO_SAMPLE; sensors run
// at the same period, so this happens only when one stops answering), or,
// while no sensor is live, every kIdleFramePeriod_ms.
void maybe_send_frame() {
  const uint32_t now = micros();
  const uint32_t period = longest_live_period();
  bool complete = frame_open;
  for (uint8_t i = 0; i < kNumSensors; ++i)
    if (sensors[i].phase == Phase::kLive && !filled[i]) complete = false;
  const bool timed_out = frame_open && now - frame_opened_us >= period + period / 2u;
  const bool idle = period == 0 && millis() - last_frame_ms >= kIdleFramePeriod_ms;
  if (complete || timed_out || idle) send_frame();
}

void send_frame() {
  const uint32_t now = micros();
  frame.seq = seq++;
  frame.num_sensors = kNumSensors;
  for (uint8_t i = 0; i < kNumSensors; ++i) {
    if (filled[i]) continue;
    const Sensor& st = sensors[i];
    ballchain_wire_sample_t& s = frame.sensors[i];
    s.address = kAddresses[i];
    // Not live: its last failure; live, starting up or restarted by new
    // settings: no sample.
    s.status = st.status == BALLCHAIN_SENSOR_OK || st.phase == Phase::kLive
                   ? static_cast<uint8_t>(BALLCHAIN_SENSOR_NO_SAMPLE)
                   : st.status;
    fill_settings(s, st.settings);
    s.mlx_status = 0;
    s.raw_x = s.raw_y = s.raw_z = 0;
    s.sample_utime = now;
  }
  frame.board_utime = micros();
  uint8_t* payload = tx_payload();
  send_payload(BALLCHAIN_WIRE_TYPE_DATA, ballchain_wire_pack_data(&frame, payload, kTxPayloadCapacity));
  for (uint8_t i = 0; i < kNumSensors; ++i) filled[i] = false;
  frame_open = false;
  last_frame_ms = millis();
}

void reset_all() {
  for (uint8_t i = 0; i < kNumSensors; ++i) start_reset(i);
}

// SET_SETTINGS: every target sensor that works is reconfigured now (EX,
// registers, SB); the others take the settings when they come back.
void apply_settings(const ballchain_wire_settings_t& w) {
  bool known = w.address == 0;
  for (uint8_t i = 0; i < kNumSensors; ++i) known = known || kAddresses[i] == w.address;
  if (!known || !ballchain_wire_settings_allowed(&w)) {
    send_error(w.address, BALLCHAIN_ERROR_BAD_SETTINGS, 0, 0);
    return;
  }
  for (uint8_t i = 0; i < kNumSensors; ++i) {
    if (w.address != 0 && w.address != kAddresses[i]) continue;
    Sensor& st = sensors[i];
    st.settings.gain_sel = w.gain_sel;
    st.settings.hallconf = w.hallconf;
    st.settings.res_x = w.res_x;
    st.settings.res_y = w.res_y;
    st.settings.res_z = w.res_z;
    st.settings.osr = w.osr;
    st.settings.dig_filt = w.dig_filt;
    if (st.phase != Phase::kArming && st.phase != Phase::kStarting && st.phase != Phase::kLive) continue;
    filled[i] = false;  // a result at the old settings does not go out with the new ones
    const mlx90393::Result r = devices[i].reconfigure(st.settings);
    if (r != mlx90393::Result::kOk) {
      note_failure(i, r);
      go_down(i);
      continue;
    }
    arm(i);
  }
}

// Takes at most kCommandBytesPerLoop bytes from the UART, so that a stream
// of input (garbage, a command flood, or the board's own output echoed back
// by a terminal) never keeps the sensors waiting: what does not fit in the
// 64-byte receive buffer meanwhile is dropped by the UART driver.
void poll_commands() {
  for (uint8_t taken = 0; taken < kCommandBytesPerLoop && Serial.available() > 0; ++taken) {
    const uint8_t b = static_cast<uint8_t>(Serial.read());
    if (ballchain_wire_decoder_push(&rx_decoder, b) != BALLCHAIN_WIRE_OK) continue;
    ballchain_wire_settings_t w;
    switch (rx_decoder.type) {
      case BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO:
        info_wanted = true;
        break;
      case BALLCHAIN_WIRE_TYPE_CMD_RESET_SENSORS:
        reset_all();
        info_wanted = true;
        break;
      case BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS:
        if (!ballchain_wire_unpack_settings(rx_decoder.buffer, rx_decoder.length, &w)) {
          send_error(rx_decoder.length > 0 ? rx_decoder.buffer[0] : 0, BALLCHAIN_ERROR_BAD_SETTINGS, 0, 0);
          break;
        }
        apply_settings(w);
        info_wanted = true;
        break;
      default:
        break;
    }
  }
}

}  // namespace

void setup() {
  Serial.begin(kUartBaud);
  bus.begin(kI2cHz, kBusTimeout_us, &pump_tx);
  ballchain_wire_decoder_init(&rx_decoder, rx_payload, sizeof rx_payload);
  delay(5);  // MLX90393 power-up
  for (uint8_t i = 0; i < kNumSensors; ++i) {
    sensors[i].nominal_period_us =
        mlx90393::measurement_time_us(sensors[i].settings, mlx90393::kAxisXYZ);
    sensors[i].period_us = sensors[i].nominal_period_us;
  }
  reset_all();
  send_info();
  last_info_ms = millis();
  last_frame_ms = last_info_ms;
}

// The INFO that answers commands, at most one per kInfoAnswerGap_us however
// many arrive (a flood of commands must not crowd DATA off the UART), and
// the periodic one.
void maybe_send_info() {
  const uint32_t now_us = micros();
  const bool periodic = millis() - last_info_ms >= kInfoPeriod_ms;
  const bool answer = info_wanted && now_us - last_info_us >= kInfoAnswerGap_us;
  if (!periodic && !answer) return;
  send_info();
  info_wanted = false;
  last_info_us = now_us;
  last_info_ms = millis();
}

void loop() {
  poll_commands();
  pump_tx();
  maybe_send_info();
  for (uint8_t i = 0; i < kNumSensors; ++i) service_sensor(i);
  if (bus.take_bus_cleared()) send_error(0, BALLCHAIN_ERROR_BUS_CLEARED, 0, 0);
  maybe_send_frame();
}
