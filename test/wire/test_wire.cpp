// SPDX-License-Identifier: BSD-3-Clause
// Tests of the board/host wire protocol (ballchain::wire).
//
// Expectations are independent of the C code: golden frames are written by
// test/data/wire/make_golden.py (Python struct + binascii.crc_hqx), the CRC
// check value is the catalogue's 0x29B1, sensitivities are the MLX90393
// datasheet's table, the settings rule is the datasheet's list (written here).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "ballchain/wire.h"

namespace {

using Bytes = std::vector<uint8_t>;

Bytes read_hex(const std::string& name) {
  const std::string path = std::string(BALLCHAIN_WIRE_GOLDEN_DIR) + "/" + name + ".hex";
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  Bytes out;
  std::string tok;
  while (in >> tok) out.push_back(static_cast<uint8_t>(std::stoul(tok, nullptr, 16)));
  return out;
}

struct Decoded {
  ballchain_wire_status_t status;
  uint8_t type;
  Bytes payload;
};

// Feeds bytes and collects every non-INCOMPLETE event.
class Feeder {
 public:
  explicit Feeder(size_t capacity = BALLCHAIN_WIRE_MAX_PAYLOAD) : buffer_(capacity) {
    ballchain_wire_decoder_init(&dec_, buffer_.data(), buffer_.size());
  }
  std::vector<Decoded> push(const Bytes& bytes) {
    std::vector<Decoded> events;
    for (uint8_t b : bytes) {
      const ballchain_wire_status_t s = ballchain_wire_decoder_push(&dec_, b);
      if (s == BALLCHAIN_WIRE_INCOMPLETE) continue;
      Decoded d{s, dec_.type, {}};
      if (s == BALLCHAIN_WIRE_OK) d.payload.assign(dec_.buffer, dec_.buffer + dec_.length);
      events.push_back(d);
    }
    return events;
  }
  const ballchain_wire_stats_t& stats() const { return dec_.stats; }
  uint16_t pending() const { return dec_.pending; }

 private:
  Bytes buffer_;
  ballchain_wire_decoder_t dec_{};
};

std::vector<Decoded> oks(const std::vector<Decoded>& ev) {
  std::vector<Decoded> out;
  for (const auto& e : ev)
    if (e.status == BALLCHAIN_WIRE_OK) out.push_back(e);
  return out;
}

Bytes payload_of(const Bytes& frame) {
  return Bytes(frame.begin() + BALLCHAIN_WIRE_HEADER_SIZE, frame.end() - BALLCHAIN_WIRE_CRC_SIZE);
}

const char* const kGolden[] = {"data_4", "info_4", "error_nack", "cmd_query_info", "cmd_set_settings"};
constexpr size_t kNumGolden = sizeof kGolden / sizeof kGolden[0];

TEST(WireCrc, CheckValueOf123456789Is29B1) {
  const char* s = "123456789";
  EXPECT_EQ(ballchain_wire_crc16(BALLCHAIN_WIRE_CRC_INIT, reinterpret_cast<const uint8_t*>(s), 9), 0x29B1);
}

TEST(WireCrc, ByteAndBlockAgree) {
  const uint8_t data[] = {0x01, 0x02, 0xFF, 0x00};
  uint16_t c = BALLCHAIN_WIRE_CRC_INIT;
  for (uint8_t b : data) c = ballchain_wire_crc16_byte(c, b);
  EXPECT_EQ(c, ballchain_wire_crc16(BALLCHAIN_WIRE_CRC_INIT, data, sizeof data));
}

TEST(WireGolden, EveryGoldenFrameSpeaksVersion2) {
  EXPECT_EQ(BALLCHAIN_WIRE_VERSION, 2u);
  for (const char* name : kGolden) {
    const Bytes frame = read_hex(name);
    ASSERT_GE(frame.size(), BALLCHAIN_WIRE_OVERHEAD) << name;
    EXPECT_EQ(frame[2], 2) << name;
  }
  // Protocol 2 sizes: 16-byte samples, 9-byte INFO entries, 6-byte SET_SETTINGS.
  EXPECT_EQ(BALLCHAIN_WIRE_DATA_SIZE(4), 9u + 16u * 4u);
  EXPECT_EQ(BALLCHAIN_WIRE_INFO_SIZE(4), 18u + 9u * 4u);
  EXPECT_EQ(BALLCHAIN_WIRE_SETTINGS_SIZE, 6u);
}

TEST(WireGolden, DataFrameDecodesToTheValuesItWasWrittenFrom) {
  const Bytes frame = read_hex("data_4");
  ASSERT_EQ(frame.size(), BALLCHAIN_WIRE_OVERHEAD + BALLCHAIN_WIRE_DATA_SIZE(4));
  Feeder f;
  // OK exactly on the last byte.
  for (size_t i = 0; i + 1 < frame.size(); ++i) ASSERT_TRUE(f.push({frame[i]}).empty()) << i;
  const auto ev = f.push({frame.back()});
  ASSERT_EQ(ev.size(), 1u);
  ASSERT_EQ(ev[0].status, BALLCHAIN_WIRE_OK);
  ASSERT_EQ(ev[0].type, BALLCHAIN_WIRE_TYPE_DATA);
  ballchain_wire_data_t d;
  ASSERT_EQ(ballchain_wire_unpack_data(ev[0].payload.data(), ev[0].payload.size(), &d), 1);
  EXPECT_EQ(d.seq, 7u);
  EXPECT_EQ(d.board_utime, 123456789u);
  ASSERT_EQ(d.num_sensors, 4);
  // 0x0C: ok, defaults (GAIN_SEL 7, HALLCONF 0xC, RES 0, OSR 0, DIG_FILT 2).
  EXPECT_EQ(d.sensors[0].address, 0x0C);
  EXPECT_EQ(d.sensors[0].status, BALLCHAIN_SENSOR_OK);
  EXPECT_EQ(d.sensors[0].mlx_status, 0x22);
  EXPECT_EQ(d.sensors[0].gain_sel, 7);
  EXPECT_EQ(d.sensors[0].hallconf, 0x0C);
  EXPECT_EQ(d.sensors[0].osr, 0);
  EXPECT_EQ(d.sensors[0].dig_filt, 2);
  EXPECT_EQ(d.sensors[0].raw_x, 100);
  EXPECT_EQ(d.sensors[0].raw_y, 0xFF38);
  EXPECT_EQ(d.sensors[0].raw_z, 1000);
  EXPECT_EQ(d.sensors[0].sample_utime, 123456000u);
  // 0x0D: saturated, x at the RES 0 limit.
  EXPECT_EQ(d.sensors[1].status, 6);
  EXPECT_EQ(d.sensors[1].raw_x, 0x7FFF);
  EXPECT_EQ(d.sensors[1].raw_y, 0x0123);
  EXPECT_EQ(d.sensors[1].raw_z, 0xFE00);
  EXPECT_EQ(d.sensors[1].sample_utime, 123456250u);
  // 0x0E: no sample this frame.
  EXPECT_EQ(d.sensors[2].address, 0x0E);
  EXPECT_EQ(d.sensors[2].status, 7);
  EXPECT_EQ(d.sensors[2].sample_utime, 0u);
  // 0x0F: RES 2/2/3, OSR 1, DIG_FILT 1.
  EXPECT_EQ(d.sensors[3].res_x, 2);
  EXPECT_EQ(d.sensors[3].res_y, 2);
  EXPECT_EQ(d.sensors[3].res_z, 3);
  EXPECT_EQ(d.sensors[3].osr, 1);
  EXPECT_EQ(d.sensors[3].dig_filt, 1);
  EXPECT_EQ(d.sensors[3].raw_x, 32769);
  EXPECT_EQ(d.sensors[3].raw_y, 32767);
  EXPECT_EQ(d.sensors[3].raw_z, 16386);
  EXPECT_EQ(d.sensors[3].sample_utime, 123456700u);
  // The status codes the board sends (ballchain_wire.h) are the protocol's.
  EXPECT_EQ(BALLCHAIN_SENSOR_SATURATED, 6);
  EXPECT_EQ(BALLCHAIN_SENSOR_NO_SAMPLE, 7);
  // Trailing bytes (a later minor version's appended fields) are ignored.
  Bytes longer = ev[0].payload;
  longer.push_back(0xAA);
  EXPECT_EQ(ballchain_wire_unpack_data(longer.data(), longer.size(), &d), 1);
  // Any shorter payload is rejected.
  for (size_t n = 0; n < ev[0].payload.size(); ++n)
    EXPECT_EQ(ballchain_wire_unpack_data(ev[0].payload.data(), n, &d), 0) << n;
}

TEST(WireGolden, InfoAndErrorFramesDecode) {
  Feeder f;
  auto ev = f.push(read_hex("info_4"));
  ASSERT_EQ(ev.size(), 1u);
  ASSERT_EQ(ev[0].type, BALLCHAIN_WIRE_TYPE_INFO);
  ballchain_wire_info_t info;
  ASSERT_EQ(ballchain_wire_unpack_info(ev[0].payload.data(), ev[0].payload.size(), &info), 1);
  EXPECT_EQ(info.fw_major, 1);
  EXPECT_EQ(info.fw_minor, 1);
  EXPECT_EQ(info.protocol_version, 2);
  EXPECT_EQ(info.uart_baud, 1000000u);
  EXPECT_EQ(info.i2c_khz, 400);
  EXPECT_EQ(info.conversion_us, 2417);
  EXPECT_EQ(info.board_utime, 1000u);
  ASSERT_EQ(info.num_sensors, 4);
  for (int j = 0; j < 3; ++j) {
    EXPECT_EQ(info.sensors[j].address, 0x0C + j);
    EXPECT_EQ(info.sensors[j].status, 0);
    EXPECT_EQ(info.sensors[j].gain_sel, 7);
    EXPECT_EQ(info.sensors[j].hallconf, 0x0C);
    EXPECT_EQ(info.sensors[j].res_x + info.sensors[j].res_y + info.sensors[j].res_z, 0);
    EXPECT_EQ(info.sensors[j].osr, 0);
    EXPECT_EQ(info.sensors[j].dig_filt, 2);
    EXPECT_EQ(info.sensors[j].period_us, 2033);
  }
  EXPECT_EQ(info.sensors[3].address, 0x0F);
  EXPECT_EQ(info.sensors[3].gain_sel, 5);
  EXPECT_EQ(info.sensors[3].res_x, 1);
  EXPECT_EQ(info.sensors[3].res_y, 1);
  EXPECT_EQ(info.sensors[3].res_z, 2);
  EXPECT_EQ(info.sensors[3].osr, 1);
  EXPECT_EQ(info.sensors[3].dig_filt, 1);
  EXPECT_EQ(info.sensors[3].period_us, 2417);
  for (size_t n = 0; n < ev[0].payload.size(); ++n)
    EXPECT_EQ(ballchain_wire_unpack_info(ev[0].payload.data(), n, &info), 0) << n;
  ev = f.push(read_hex("error_nack"));
  ASSERT_EQ(ev.size(), 1u);
  ASSERT_EQ(ev[0].type, BALLCHAIN_WIRE_TYPE_ERROR);
  ballchain_wire_error_t err;
  ASSERT_EQ(ballchain_wire_unpack_error(ev[0].payload.data(), ev[0].payload.size(), &err), 1);
  EXPECT_EQ(err.seq, 42u);
  EXPECT_EQ(err.board_utime, 5000000u);
  EXPECT_EQ(err.address, 0x0E);
  EXPECT_EQ(err.code, BALLCHAIN_ERROR_NACK);
  EXPECT_EQ(err.detail, 2);
  EXPECT_EQ(err.failures, 3);
  ev = f.push(read_hex("cmd_query_info"));
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].type, BALLCHAIN_WIRE_TYPE_CMD_QUERY_INFO);
  EXPECT_TRUE(ev[0].payload.empty());
  EXPECT_EQ(f.stats().frames_ok, 3u);
  EXPECT_EQ(f.stats().bytes_discarded, 0u);
  // The new error codes of protocol 2.
  EXPECT_EQ(BALLCHAIN_ERROR_BAD_SETTINGS, 7);
  EXPECT_EQ(BALLCHAIN_ERROR_BUS_CLEARED, 8);
}

TEST(WireSettings, GoldenSetSettingsFrameUnpacksAndPacksBack) {
  const Bytes frame = read_hex("cmd_set_settings");
  Feeder f;
  const auto ev = f.push(frame);
  ASSERT_EQ(ev.size(), 1u);
  ASSERT_EQ(ev[0].status, BALLCHAIN_WIRE_OK);
  EXPECT_EQ(ev[0].type, 0x12);
  EXPECT_EQ(ev[0].type, BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS);
  ASSERT_EQ(ev[0].payload.size(), 6u);
  ballchain_wire_settings_t s{};
  ASSERT_EQ(ballchain_wire_unpack_settings(ev[0].payload.data(), ev[0].payload.size(), &s), 1);
  EXPECT_EQ(s.address, 0);
  EXPECT_EQ(s.gain_sel, 5);
  EXPECT_EQ(s.hallconf, 0x0C);
  EXPECT_EQ(s.res_x, 1);
  EXPECT_EQ(s.res_y, 1);
  EXPECT_EQ(s.res_z, 2);
  EXPECT_EQ(s.osr, 1);
  EXPECT_EQ(s.dig_filt, 1);
  EXPECT_EQ(ballchain_wire_settings_allowed(&s), 1);
  // The packer writes the script's bytes (and needs 6 bytes of room).
  uint8_t p[16];
  ASSERT_EQ(ballchain_wire_pack_settings(&s, p, sizeof p), 6u);
  EXPECT_EQ(Bytes(p, p + 6), ev[0].payload);
  EXPECT_EQ(ballchain_wire_pack_settings(&s, p, 5), 0u);
  // A shorter payload does not unpack; a longer one does (appended fields).
  for (size_t n = 0; n < 6; ++n) EXPECT_EQ(ballchain_wire_unpack_settings(ev[0].payload.data(), n, &s), 0) << n;
  Bytes longer = ev[0].payload;
  longer.push_back(0x55);
  EXPECT_EQ(ballchain_wire_unpack_settings(longer.data(), longer.size(), &s), 1);
}

// Every bit of a field is read: GAIN_SEL 8-15 (upper nibble) unpacks as
// itself and is refused, RES's reserved bits 6-7 make the payload unpackable
// (the board answers BAD_SETTINGS); before, 0x8C unpacked as GAIN_SEL 0.
TEST(WireSettings, OutOfFieldBitsAreRefusedNotAliased) {
  for (int g = 8; g < 16; ++g) {
    const uint8_t p[BALLCHAIN_WIRE_SETTINGS_SIZE] = {0, static_cast<uint8_t>(g << 4 | 0x0C), 0, 0, 2, 0};
    ballchain_wire_settings_t s{};
    ASSERT_EQ(ballchain_wire_unpack_settings(p, sizeof p, &s), 1);
    EXPECT_EQ(s.gain_sel, g);
    EXPECT_EQ(ballchain_wire_settings_allowed(&s), 0) << "GAIN_SEL " << g;
  }
  for (uint8_t reserved : {uint8_t{0x40}, uint8_t{0x80}, uint8_t{0xC0}}) {
    const uint8_t p[BALLCHAIN_WIRE_SETTINGS_SIZE] = {0, 0x7C, reserved, 0, 2, 0};
    ballchain_wire_settings_t s{};
    EXPECT_EQ(ballchain_wire_unpack_settings(p, sizeof p, &s), 0) << "RES byte 0x" << std::hex << int(reserved);
  }
  // A DATA sample's GAIN_SEL nibble likewise: 8-15 cannot be converted.
  ballchain_wire_data_t d{};
  d.num_sensors = 1;
  d.sensors[0].gain_sel = 7;
  d.sensors[0].hallconf = 0xC;
  uint8_t payload[BALLCHAIN_WIRE_DATA_SIZE(1)];
  ASSERT_EQ(ballchain_wire_pack_data(&d, payload, sizeof payload), sizeof payload);
  payload[9 + 3] = 0x8C;
  ballchain_wire_data_t out{};
  ASSERT_EQ(ballchain_wire_unpack_data(payload, sizeof payload, &out), 1);
  EXPECT_EQ(out.sensors[0].gain_sel, 8);
  double b = 0;
  EXPECT_EQ(ballchain_wire_counts_to_tesla(100, 0, out.sensors[0].gain_sel, 0, 0xC, &b), 0);
}

TEST(WireSettings, PackUnpackRoundTripsEveryValidSetting) {
  for (uint8_t address : {uint8_t{0}, uint8_t{0x0C}, uint8_t{0x7F}}) {
    for (uint8_t g = 0; g < 8; ++g) {
      for (uint8_t r = 0; r < 64; ++r) {
        for (uint8_t osr = 0; osr < 4; ++osr) {
          for (uint8_t df = 0; df < 8; ++df) {
            const ballchain_wire_settings_t in{address, g, 0x0C, static_cast<uint8_t>(r & 3),
                                               static_cast<uint8_t>((r >> 2) & 3), static_cast<uint8_t>(r >> 4), osr,
                                               df};
            uint8_t p[BALLCHAIN_WIRE_SETTINGS_SIZE];
            ASSERT_EQ(ballchain_wire_pack_settings(&in, p, sizeof p), BALLCHAIN_WIRE_SETTINGS_SIZE);
            // Layout by hand: address, GAIN_SEL << 4 | HALLCONF, RES x | y << 2 | z << 4, OSR, DIG_FILT, 0.
            ASSERT_EQ(p[0], address);
            ASSERT_EQ(p[1], (g << 4) | 0x0C);
            ASSERT_EQ(p[2], r);
            ASSERT_EQ(p[3], osr);
            ASSERT_EQ(p[4], df);
            ASSERT_EQ(p[5], 0);
            ballchain_wire_settings_t out{};
            ASSERT_EQ(ballchain_wire_unpack_settings(p, sizeof p, &out), 1);
            ASSERT_EQ(out.address, in.address);
            ASSERT_EQ(out.gain_sel, in.gain_sel);
            ASSERT_EQ(out.hallconf, in.hallconf);
            ASSERT_EQ(out.res_x, in.res_x);
            ASSERT_EQ(out.res_y, in.res_y);
            ASSERT_EQ(out.res_z, in.res_z);
            ASSERT_EQ(out.osr, in.osr);
            ASSERT_EQ(out.dig_filt, in.dig_filt);
          }
        }
      }
    }
  }
}

// MLX90393 datasheet: at HALLCONF 0xC these (OSR, DIG_FILT) pairs are not
// permitted; HALLCONF 0xC is the only one this project converts.
bool datasheet_allows(int gain, int hallconf, int rx, int ry, int rz, int osr, int df) {
  static const int kForbidden[][2] = {{0, 0}, {0, 1}, {1, 0}};
  if (gain < 0 || gain > 7 || hallconf != 12 || osr < 0 || osr > 3 || df < 0 || df > 7) return false;
  for (int r : {rx, ry, rz}) {
    if (r < 0 || r > 3) return false;
  }
  for (const auto& pair : kForbidden) {
    if (osr == pair[0] && df == pair[1]) return false;
  }
  return true;
}

TEST(WireSettings, AllowedIsTheDatasheetRuleOverEveryCombination) {
  int accepted = 0;  // by the code under test, against a closed-form count below
  for (int g = 0; g <= 8; ++g) {
    for (int h = 0; h < 16; ++h) {
      for (int rx = 0; rx <= 4; ++rx) {
        for (int ry = 0; ry <= 4; ++ry) {
          for (int rz = 0; rz <= 4; ++rz) {
            for (int osr = 0; osr <= 4; ++osr) {
              for (int df = 0; df <= 8; ++df) {
                const ballchain_wire_settings_t s{0x0C, static_cast<uint8_t>(g), static_cast<uint8_t>(h),
                                                  static_cast<uint8_t>(rx), static_cast<uint8_t>(ry),
                                                  static_cast<uint8_t>(rz), static_cast<uint8_t>(osr),
                                                  static_cast<uint8_t>(df)};
                const bool expected = datasheet_allows(g, h, rx, ry, rz, osr, df);
                ASSERT_EQ(ballchain_wire_settings_allowed(&s) != 0, expected)
                    << "GAIN_SEL " << g << " HALLCONF " << h << " RES " << rx << ry << rz << " OSR " << osr
                    << " DIG_FILT " << df;
                accepted += ballchain_wire_settings_allowed(&s) != 0;
              }
            }
          }
        }
      }
    }
  }
  // 8 gains x 64 RES x (32 - 3) OSR/DIG_FILT pairs at HALLCONF 0xC only.
  EXPECT_EQ(accepted, 8 * 64 * 29);
  // The address does not matter (0 = every sensor).
  const ballchain_wire_settings_t all{0, 7, 0x0C, 0, 0, 0, 0, 2};
  EXPECT_EQ(ballchain_wire_settings_allowed(&all), 1);
}

TEST(WireSettings, RawSaturatedAtEveryResolution) {
  // The limits of each RES's output (MLX90393 datasheet): RES 0 and 1 are
  // two's complement (-32768..32767), RES 2 unsigned with offset 32768
  // (0..65535), RES 3 unsigned with offset 16384 (0..32767).
  for (int res = 0; res < 4; ++res) {
    std::vector<uint16_t> limits;
    if (res <= 1) limits = {static_cast<uint16_t>(static_cast<int16_t>(-32768)), static_cast<uint16_t>(32767)};
    if (res == 2) limits = {0, 65535};
    if (res == 3) limits = {0, 32767};
    int hits = 0;
    for (int raw = 0; raw <= 0xFFFF; ++raw) {
      const bool expected = std::find(limits.begin(), limits.end(), raw) != limits.end();
      ASSERT_EQ(ballchain_wire_raw_saturated(static_cast<uint16_t>(raw), static_cast<uint8_t>(res)) != 0, expected)
          << "RES " << res << " raw " << raw;
      hits += expected;
    }
    EXPECT_EQ(hits, 2) << "RES " << res;
  }
  // The golden frame's saturated sample is at the RES 0 limit.
  EXPECT_EQ(ballchain_wire_raw_saturated(0x7FFF, 0), 1);
  EXPECT_EQ(ballchain_wire_raw_saturated(0x7FFE, 0), 0);
}

TEST(WireGolden, EncoderReproducesEveryGoldenFrame) {
  for (const char* name : kGolden) {
    const Bytes golden = read_hex(name);
    const Bytes payload = payload_of(golden);
    Bytes out(BALLCHAIN_WIRE_MAX_FRAME);
    const size_t n = ballchain_wire_encode(golden[3], payload.data(), payload.size(), out.data(), out.size());
    out.resize(n);
    EXPECT_EQ(out, golden) << name;
  }
  // The typed packers produce the same payloads as the independent script.
  ballchain_wire_error_t err{42, 5000000, 0x0E, BALLCHAIN_ERROR_NACK, 2, 3};
  uint8_t p[BALLCHAIN_WIRE_MAX_PAYLOAD];
  const size_t n = ballchain_wire_pack_error(&err, p, sizeof p);
  EXPECT_EQ(Bytes(p, p + n), payload_of(read_hex("error_nack")));

  ballchain_wire_data_t d{};
  ballchain_wire_unpack_data(payload_of(read_hex("data_4")).data(), BALLCHAIN_WIRE_DATA_SIZE(4), &d);
  const size_t nd = ballchain_wire_pack_data(&d, p, sizeof p);
  EXPECT_EQ(Bytes(p, p + nd), payload_of(read_hex("data_4")));
  EXPECT_EQ(ballchain_wire_pack_data(&d, p, BALLCHAIN_WIRE_DATA_SIZE(4) - 1), 0u);

  ballchain_wire_info_t info{};
  ballchain_wire_unpack_info(payload_of(read_hex("info_4")).data(), BALLCHAIN_WIRE_INFO_SIZE(4), &info);
  const size_t ni = ballchain_wire_pack_info(&info, p, sizeof p);
  EXPECT_EQ(Bytes(p, p + ni), payload_of(read_hex("info_4")));
  EXPECT_EQ(ballchain_wire_pack_info(&info, p, BALLCHAIN_WIRE_INFO_SIZE(4) - 1), 0u);

  // From fields written here (not decoded first): the golden DATA sample of
  // 0x0C and the SET_SETTINGS command.
  ballchain_wire_data_t one{};
  one.seq = 7;
  one.board_utime = 123456789;
  one.num_sensors = 1;
  one.sensors[0] = {0x0C, 0, 0x22, 7, 0x0C, 0, 0, 0, 0, 2, 100, 0xFF38, 1000, 123456000};
  ASSERT_EQ(ballchain_wire_pack_data(&one, p, sizeof p), BALLCHAIN_WIRE_DATA_SIZE(1));
  const Bytes golden_data = payload_of(read_hex("data_4"));
  EXPECT_EQ(Bytes(p + 9, p + 25), Bytes(golden_data.begin() + 9, golden_data.begin() + 25));
  const ballchain_wire_settings_t set{0, 5, 0x0C, 1, 1, 2, 1, 1};
  const size_t ns = ballchain_wire_pack_settings(&set, p, sizeof p);
  EXPECT_EQ(Bytes(p, p + ns), payload_of(read_hex("cmd_set_settings")));
}

TEST(WireGolden, EncodeInPlaceAndRejectsOversize) {
  Bytes out(BALLCHAIN_WIRE_MAX_FRAME);
  const Bytes golden = read_hex("error_nack");
  const Bytes payload = payload_of(golden);
  std::copy(payload.begin(), payload.end(), out.begin() + BALLCHAIN_WIRE_HEADER_SIZE);
  const size_t n = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_ERROR, out.data() + BALLCHAIN_WIRE_HEADER_SIZE,
                                         payload.size(), out.data(), out.size());
  out.resize(n);
  EXPECT_EQ(out, golden);
  Bytes big(BALLCHAIN_WIRE_MAX_PAYLOAD + 1, 0);
  Bytes dst(BALLCHAIN_WIRE_MAX_FRAME + 8);
  EXPECT_EQ(ballchain_wire_encode(1, big.data(), big.size(), dst.data(), dst.size()), 0u);
  EXPECT_EQ(ballchain_wire_encode(1, big.data(), 10, dst.data(), 10 + BALLCHAIN_WIRE_OVERHEAD - 1), 0u);
}

TEST(WireDecoder, EveryTruncationIsIncompleteAndTheStreamRecovers) {
  const Bytes frame = read_hex("data_4");
  const Bytes payload = payload_of(frame);
  for (size_t k = 0; k < frame.size(); ++k) {
    Feeder f;
    const Bytes prefix(frame.begin(), frame.begin() + k);
    EXPECT_TRUE(f.push(prefix).empty()) << "prefix " << k;
    // A truncated frame takes the next bytes as its own: it can swallow up
    // to BALLCHAIN_WIRE_MAX_FRAME bytes, never more.
    const size_t swallow = (BALLCHAIN_WIRE_MAX_FRAME + frame.size() - 1) / frame.size();
    Bytes stream;
    for (size_t i = 0; i < swallow + 2; ++i) stream.insert(stream.end(), frame.begin(), frame.end());
    const auto good = oks(f.push(stream));
    EXPECT_GE(good.size(), 2u) << "prefix " << k;
    for (const auto& g : good) EXPECT_EQ(g.payload, payload);
  }
}

TEST(WireDecoder, EverySingleBitFlipIsRejected) {
  for (const char* name : kGolden) {
    const Bytes frame = read_hex(name);
    const Bytes payload = payload_of(frame);
    for (size_t bit = 0; bit < frame.size() * 8; ++bit) {
      Bytes bad = frame;
      bad[bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
      Feeder f;
      EXPECT_TRUE(oks(f.push(bad)).empty()) << name << " bit " << bit;
      // Good frames after it: a flipped length byte can swallow up to
      // BALLCHAIN_WIRE_MAX_FRAME bytes; everything after that decodes.
      const size_t swallow = (BALLCHAIN_WIRE_MAX_FRAME + frame.size() - 1) / frame.size();
      const size_t follow = bit / 8 == 4 ? swallow + 2 : 2;
      Bytes stream;
      for (size_t i = 0; i < follow; ++i) stream.insert(stream.end(), frame.begin(), frame.end());
      const auto good = oks(f.push(stream));
      EXPECT_GE(good.size(), 2u) << name << " bit " << bit;
      for (const auto& g : good) EXPECT_EQ(g.payload, payload) << name << " bit " << bit;
      // Flips outside the length byte lose nothing but the flipped frame.
      if (bit / 8 != 4) {
        EXPECT_EQ(good.size(), 2u) << name << " bit " << bit;
      }
    }
  }
}

// Every pushed byte is, once, part of a good frame, discarded, or pending.
void expect_accounted(const Feeder& f, const std::vector<Decoded>& good, size_t pushed) {
  size_t in_frames = 0;
  for (const auto& g : good) in_frames += g.payload.size() + BALLCHAIN_WIRE_OVERHEAD;
  EXPECT_EQ(in_frames + f.stats().bytes_discarded + f.pending(), pushed);
}

Bytes golden_stream(size_t n) {
  Bytes out;
  for (size_t i = 0; i < n; ++i) {
    const Bytes fr = read_hex(kGolden[i % kNumGolden]);
    out.insert(out.end(), fr.begin(), fr.end());
  }
  return out;
}

// Regression: a false header (BA 11 01 t len) in garbage took the next
// len + 2 bytes as its payload and CRC and, on the bad CRC, the good frames
// inside them were lost (up to ~247 bytes).
TEST(WireDecoder, FalseHeaderWithALongLengthLosesNoGoodFrame) {
  const size_t kFollow = 8;
  const Bytes good_stream = golden_stream(kFollow);
  for (int len = 0; len <= static_cast<int>(BALLCHAIN_WIRE_MAX_PAYLOAD); ++len) {
    for (uint8_t type : {uint8_t{0x01}, uint8_t{0x7E}}) {
      Feeder f;
      Bytes stream = {0x00, 0x42, BALLCHAIN_WIRE_SYNC0, BALLCHAIN_WIRE_SYNC1, BALLCHAIN_WIRE_VERSION, type,
                      static_cast<uint8_t>(len)};
      const size_t garbage = stream.size();
      stream.insert(stream.end(), good_stream.begin(), good_stream.end());
      const auto ev = f.push(stream);
      const auto good = oks(ev);
      ASSERT_EQ(good.size(), kFollow) << "len " << len;
      for (size_t i = 0; i < kFollow; ++i) {
        EXPECT_EQ(good[i].payload, payload_of(read_hex(kGolden[i % kNumGolden]))) << "len " << len << " frame " << i;
      }
      EXPECT_EQ(f.stats().frames_ok, kFollow);
      EXPECT_EQ(f.stats().bytes_discarded, garbage) << "len " << len;
      EXPECT_EQ(f.pending(), 0u);
      expect_accounted(f, good, stream.size());
    }
  }
  // The firmware's 8-byte command decoder, with a false header of length 8.
  Feeder small(8);
  Bytes stream = {BALLCHAIN_WIRE_SYNC0, BALLCHAIN_WIRE_SYNC1, BALLCHAIN_WIRE_VERSION, 0x11, 8};
  const Bytes cmd = read_hex("cmd_query_info");
  for (int i = 0; i < 3; ++i) stream.insert(stream.end(), cmd.begin(), cmd.end());
  const auto good = oks(small.push(stream));
  EXPECT_EQ(good.size(), 3u);
  expect_accounted(small, good, stream.size());
}

TEST(WireDecoder, EverySingleBitFlipLosesAtMostTheDamagedFrame) {
  const size_t kFollow = 7;
  for (const char* name : kGolden) {
    const Bytes frame = read_hex(name);
    for (size_t bit = 0; bit < frame.size() * 8; ++bit) {
      Bytes bad = frame;
      bad[bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
      for (size_t cap : {size_t{BALLCHAIN_WIRE_MAX_PAYLOAD}, size_t{64}}) {
        Feeder f(cap);
        Bytes stream = read_hex("error_nack");
        stream.insert(stream.end(), bad.begin(), bad.end());
        const Bytes follow = golden_stream(kFollow);
        stream.insert(stream.end(), follow.begin(), follow.end());
        const auto good = oks(f.push(stream));
        size_t expected = 1;
        for (size_t i = 0; i < kFollow; ++i) expected += read_hex(kGolden[i % kNumGolden]).size() - 7 <= cap ? 1 : 0;
        ASSERT_EQ(good.size(), expected) << name << " bit " << bit << " cap " << cap;
        EXPECT_EQ(good[0].payload, payload_of(read_hex("error_nack")));
        for (size_t i = 1, k = 0; i < good.size(); ++i, ++k) {
          while (read_hex(kGolden[k % kNumGolden]).size() - 7 > cap) ++k;
          EXPECT_EQ(good[i].payload, payload_of(read_hex(kGolden[k % kNumGolden]))) << name << " bit " << bit;
        }
        expect_accounted(f, good, stream.size());
      }
    }
  }
}

// Garbage with false headers of random lengths between random frames.
TEST(WireDecoder, FalseHeadersInGarbageCostNoFrame) {
  std::mt19937 rng(777);
  std::uniform_int_distribution<int> byte(0, 255), gap(0, 40), len(0, 240);
  Bytes stream;
  size_t garbage = 0;
  const int kFrames = 2000;
  for (int i = 0; i < kFrames; ++i) {
    const int n = gap(rng);
    for (int g = 0; g < n; ++g) stream.push_back(static_cast<uint8_t>(byte(rng)));
    garbage += static_cast<size_t>(n);
    if (i % 3 == 0) {
      const Bytes h = {BALLCHAIN_WIRE_SYNC0, BALLCHAIN_WIRE_SYNC1, BALLCHAIN_WIRE_VERSION,
                       static_cast<uint8_t>(byte(rng)), static_cast<uint8_t>(len(rng))};
      stream.insert(stream.end(), h.begin(), h.end());
      garbage += h.size();
    }
    ballchain_wire_data_t d{};
    d.seq = static_cast<uint32_t>(i);
    d.board_utime = static_cast<uint32_t>(rng());
    d.num_sensors = 4;
    for (auto& smp : d.sensors) {
      smp.raw_x = static_cast<uint16_t>(rng());
      smp.raw_y = static_cast<uint16_t>(rng());
      smp.raw_z = static_cast<uint16_t>(rng());
    }
    uint8_t out[BALLCHAIN_WIRE_MAX_FRAME];
    const size_t plen = ballchain_wire_pack_data(&d, out + BALLCHAIN_WIRE_HEADER_SIZE,
                                                 sizeof out - BALLCHAIN_WIRE_OVERHEAD);
    const size_t flen = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_DATA, out + BALLCHAIN_WIRE_HEADER_SIZE, plen,
                                              out, sizeof out);
    stream.insert(stream.end(), out, out + flen);
  }
  Feeder f;
  const auto good = oks(f.push(stream));
  ASSERT_EQ(good.size(), static_cast<size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) {
    ballchain_wire_data_t d;
    ASSERT_EQ(ballchain_wire_unpack_data(good[i].payload.data(), good[i].payload.size(), &d), 1);
    EXPECT_EQ(d.seq, static_cast<uint32_t>(i));
  }
  EXPECT_EQ(f.stats().bytes_discarded, garbage);
  expect_accounted(f, good, stream.size());
}

TEST(WireDecoder, RandomGarbageBetweenFramesCostsNoFrame) {
  std::mt19937 rng(12345);
  std::uniform_int_distribution<int> byte(0, 255), gap(0, 80);
  Bytes stream;
  size_t garbage = 0;
  const int kFrames = 500;
  for (int i = 0; i < kFrames; ++i) {
    const int n = gap(rng);
    for (int g = 0; g < n; ++g) stream.push_back(static_cast<uint8_t>(byte(rng)));
    garbage += static_cast<size_t>(n);
    // Garbage that ends in a sync0 right before the frame, sometimes.
    if (i % 7 == 0) {
      stream.push_back(BALLCHAIN_WIRE_SYNC0);
      ++garbage;
    }
    if (i % 11 == 0) {
      stream.push_back(BALLCHAIN_WIRE_SYNC0);
      stream.push_back(BALLCHAIN_WIRE_SYNC1);
      garbage += 2;
    }
    uint8_t payload[BALLCHAIN_WIRE_ERROR_SIZE];
    ballchain_wire_error_t e{static_cast<uint32_t>(i), 0, 0x0C, 1, 0, 0};
    ballchain_wire_pack_error(&e, payload, sizeof payload);
    uint8_t out[BALLCHAIN_WIRE_MAX_FRAME];
    const size_t len = ballchain_wire_encode(BALLCHAIN_WIRE_TYPE_ERROR, payload, sizeof payload, out, sizeof out);
    stream.insert(stream.end(), out, out + len);
  }
  Feeder f;
  const auto good = oks(f.push(stream));
  ASSERT_EQ(good.size(), static_cast<size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) {
    ballchain_wire_error_t e;
    ASSERT_EQ(ballchain_wire_unpack_error(good[i].payload.data(), good[i].payload.size(), &e), 1);
    EXPECT_EQ(e.seq, static_cast<uint32_t>(i));
  }
  EXPECT_EQ(f.stats().frames_ok, static_cast<uint32_t>(kFrames));
  EXPECT_EQ(f.stats().bytes_discarded, garbage);
}

TEST(WireDecoder, OversizeLengthsAreTooLongAndResync) {
  const Bytes frame = read_hex("error_nack");
  for (int len = BALLCHAIN_WIRE_MAX_PAYLOAD + 1; len <= 255; ++len) {
    Feeder f;
    Bytes stream = {BALLCHAIN_WIRE_SYNC0, BALLCHAIN_WIRE_SYNC1, BALLCHAIN_WIRE_VERSION, 1,
                    static_cast<uint8_t>(len)};
    const auto ev = f.push(stream);
    ASSERT_EQ(ev.size(), 1u);
    EXPECT_EQ(ev[0].status, BALLCHAIN_WIRE_TOO_LONG);
    EXPECT_EQ(oks(f.push(frame)).size(), 1u);
    EXPECT_EQ(f.stats().frames_too_long, 1u);
  }
  // A small buffer (the firmware's command decoder) refuses a data frame.
  Feeder small(8);
  const auto ev = small.push(read_hex("data_4"));
  ASSERT_FALSE(ev.empty());
  EXPECT_EQ(ev[0].status, BALLCHAIN_WIRE_TOO_LONG);
  EXPECT_TRUE(oks(ev).empty());
  EXPECT_EQ(oks(small.push(read_hex("cmd_query_info"))).size(), 1u);
}

TEST(WireDecoder, BadVersionIsReported) {
  Bytes frame = read_hex("error_nack");
  frame[2] = 3;
  Feeder f;
  const auto ev = f.push(frame);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].status, BALLCHAIN_WIRE_BAD_VERSION);
  EXPECT_EQ(f.stats().frames_bad_version, 1u);
  EXPECT_EQ(f.stats().bytes_discarded, frame.size());
}

TEST(WireDecoder, AVersion1BoardsFramesAreBadVersionNotData) {
  // Protocol 1's golden DATA and ERROR frames (11-byte samples), as a board
  // with the old firmware sends them.
  const Bytes v1_data = {0xba, 0x11, 0x01, 0x01, 0x35, 0x07, 0x00, 0x00, 0x00, 0x15, 0xcd, 0x5b, 0x07, 0x04, 0x0c,
                         0x00, 0x22, 0x7c, 0x00, 0x64, 0x00, 0x38, 0xff, 0xe8, 0x03, 0x0d, 0x00, 0x22, 0x7c, 0x00,
                         0x00, 0x80, 0xff, 0x7f, 0x00, 0x00, 0x0e, 0x01, 0x00, 0x7c, 0x00, 0x00, 0x00, 0x00, 0x00,
                         0x00, 0x00, 0x0f, 0x00, 0x22, 0x7c, 0x3a, 0x01, 0x80, 0xff, 0x7f, 0x02, 0x40, 0x1f, 0xd9};
  const Bytes v1_error = {0xba, 0x11, 0x01, 0x03, 0x0c, 0x2a, 0x00, 0x00, 0x00, 0x40,
                          0x4b, 0x4c, 0x00, 0x0e, 0x01, 0x02, 0x03, 0x02, 0xd2};
  Feeder f;
  Bytes stream = v1_data;
  stream.insert(stream.end(), v1_error.begin(), v1_error.end());
  const auto ev = f.push(stream);
  EXPECT_TRUE(oks(ev).empty());
  EXPECT_EQ(f.stats().frames_bad_version, 2u);
  EXPECT_EQ(f.stats().frames_ok, 0u);
}

TEST(WireDecoder, BadCrcIsReportedAndCounted) {
  Bytes frame = read_hex("data_4");
  frame[20] ^= 0x01;
  Feeder f;
  const auto ev = f.push(frame);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].status, BALLCHAIN_WIRE_BAD_CRC);
  EXPECT_EQ(f.stats().frames_bad_crc, 1u);
  EXPECT_EQ(f.stats().bytes_discarded, frame.size());
}

// MLX90393 datasheet: HALLCONF 0xC, uT/LSB at RES 0, doubled per RES step.
TEST(WireConversion, SensitivityIsTheDatasheetTable) {
  const double xy_uT[8] = {0.751, 0.601, 0.451, 0.376, 0.300, 0.250, 0.200, 0.150};
  const double z_uT[8] = {1.210, 0.968, 0.726, 0.605, 0.484, 0.403, 0.323, 0.242};
  for (uint8_t g = 0; g < 8; ++g) {
    for (uint8_t r = 0; r < 4; ++r) {
      EXPECT_NEAR(ballchain_wire_sensitivity_nT(0, g, r, 0xC) * 1e-3, xy_uT[g] * (1 << r), 1e-9);
      EXPECT_NEAR(ballchain_wire_sensitivity_nT(1, g, r, 0xC) * 1e-3, xy_uT[g] * (1 << r), 1e-9);
      EXPECT_NEAR(ballchain_wire_sensitivity_nT(2, g, r, 0xC) * 1e-3, z_uT[g] * (1 << r), 1e-9);
    }
  }
  EXPECT_EQ(ballchain_wire_sensitivity_nT(0, 7, 0, 0x0), 0u);
  EXPECT_EQ(ballchain_wire_sensitivity_nT(3, 7, 0, 0xC), 0u);
  EXPECT_EQ(ballchain_wire_sensitivity_nT(0, 8, 0, 0xC), 0u);
}

TEST(WireConversion, CountsToTeslaHandlesEachResolutionsOffset) {
  double b = 0;
  // RES 0: two's complement. -200 counts x 0.150 uT = -30 uT.
  ASSERT_EQ(ballchain_wire_counts_to_tesla(0xFF38, 0, 7, 0, 0xC, &b), 1);
  EXPECT_NEAR(b, -30e-6, 1e-12);
  // RES 1 also signed: +1000 counts x 0.484 uT (z, gain 7, RES 1).
  ASSERT_EQ(ballchain_wire_counts_to_tesla(1000, 2, 7, 1, 0xC, &b), 1);
  EXPECT_NEAR(b, 484e-6, 1e-12);
  // RES 2: offset 32768. 32769 -> +1 count x 0.601 uT.
  ASSERT_EQ(ballchain_wire_counts_to_tesla(32769, 0, 7, 2, 0xC, &b), 1);
  EXPECT_NEAR(b, 0.600e-6, 1e-12);
  // RES 3: offset 16384. 16382 -> -2 counts x 1.936 uT (z, gain 7).
  ASSERT_EQ(ballchain_wire_counts_to_tesla(16382, 2, 7, 3, 0xC, &b), 1);
  EXPECT_NEAR(b, -2 * 1.936e-6, 1e-12);
  EXPECT_EQ(ballchain_wire_signed_counts(0x8000, 0), -32768);
  EXPECT_EQ(ballchain_wire_signed_counts(0x7FFF, 1), 32767);
  b = 123.0;
  EXPECT_EQ(ballchain_wire_counts_to_tesla(1, 0, 7, 0, 0x0, &b), 0);
  EXPECT_EQ(b, 123.0);
}

}  // namespace
