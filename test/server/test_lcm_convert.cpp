// SPDX-License-Identifier: BSD-3-Clause
// LCM adapters, in process over memq://: a decoded frame and an estimate go
// through encode, the provider and decode with every field intact.
#include <gtest/gtest.h>

#include <lcm/lcm-cpp.hpp>

#include <cmath>

#include "ballchain/lcm/convert.hpp"
#include "ballchain/shape_filter.hpp"
#include "ballchain/setup.hpp"

namespace {

struct Sink {
  std::vector<ballchain::raw_field_t> raw;
  std::vector<ballchain::shape_t> shape;
  void on_raw(const ::lcm::ReceiveBuffer*, const std::string&, const ballchain::raw_field_t* m) { raw.push_back(*m); }
  void on_shape(const ::lcm::ReceiveBuffer*, const std::string&, const ballchain::shape_t* m) { shape.push_back(*m); }
};

TEST(LcmConvert, RawFieldSurvivesMemq) {
  ::lcm::LCM lcm("memq://");
  ASSERT_TRUE(lcm.good());
  Sink sink;
  const ballchain::lcm::Channels ch("UNIT_");
  EXPECT_EQ(ch.raw, "UNIT_RAW");
  lcm.subscribe(ch.raw, &Sink::on_raw, &sink);
  ballchain::io::RawField f;
  f.host_utime = 1700000000123456;
  f.board_utime = 0x100000800ll;
  f.seq = 0xFFFFFFFFu;  // wraps to -1 in int32: documented two's complement
  f.num_sensors = 2;
  f.field_T[0] = {1e-6, -2e-6, 3e-6};
  f.field_T[1] = {4e-6, 5e-6, -6e-6};
  f.sensor_status[1] = 6;  // saturated
  f.sample_utime[0] = 0x100000800ll - 789;
  f.sample_utime[1] = 0x100000800ll - 25;
  const ballchain::raw_field_t msg = ballchain::lcm::to_message(f);
  lcm.publish(ch.raw, &msg);
  ASSERT_GT(lcm.handleTimeout(100), 0);
  ASSERT_EQ(sink.raw.size(), 1u);
  const auto& r = sink.raw[0];
  EXPECT_EQ(r.utime, f.host_utime);
  EXPECT_EQ(r.board_utime, f.board_utime);
  EXPECT_EQ(r.seq, -1);
  ASSERT_EQ(r.num_sensors, 2);
  EXPECT_EQ(r.field_T[1][2], -6e-6);
  EXPECT_EQ(r.field_T[0][1], -2e-6);
  EXPECT_EQ(r.sensor_status[1], 6);
  ASSERT_EQ(r.sample_utime.size(), 2u);
  EXPECT_EQ(r.sample_utime[0], 0x100000800ll - 789);
  EXPECT_EQ(r.sample_utime[1], 0x100000800ll - 25);
}

TEST(LcmConvert, StatusCarriesSaturatedSamples) {
  ::lcm::LCM lcm("memq://");
  ASSERT_TRUE(lcm.good());
  struct StatusSink {
    std::vector<ballchain::status_t> got;
    void on(const ::lcm::ReceiveBuffer*, const std::string&, const ballchain::status_t* m) { got.push_back(*m); }
  } sink;
  lcm.subscribe("ST", &StatusSink::on, &sink);
  ballchain::status_t st{};
  st.device = "/dev/null";
  st.frames_bad_crc = 3;
  st.samples_saturated = 1234567890123ll;
  lcm.publish("ST", &st);
  ASSERT_GT(lcm.handleTimeout(100), 0);
  ASSERT_EQ(sink.got.size(), 1u);
  EXPECT_EQ(sink.got[0].samples_saturated, 1234567890123ll);
  EXPECT_EQ(sink.got[0].frames_bad_crc, 3);
}

TEST(LcmConvert, TruthShapeHasTheModelsBallsAndTip) {
  const ballchain::Setup setup = ballchain::load_setup(std::string(BALLCHAIN_CALIB_DIR) + "/paper_config_I.yaml");
  const ballchain::CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d gamma = ballchain::gamma_from_phi_psi(0.5, 1.0);
  ::lcm::LCM lcm("memq://");
  Sink sink;
  lcm.subscribe("S", &Sink::on_shape, &sink);
  const ballchain::shape_t msg = ballchain::lcm::truth_message(model, gamma, 42, 7);
  lcm.publish("S", &msg);
  ASSERT_GT(lcm.handleTimeout(100), 0);
  ASSERT_EQ(sink.shape.size(), 1u);
  const auto& s = sink.shape[0];
  EXPECT_EQ(s.seq, 7);
  EXPECT_EQ(s.utime, 42);
  EXPECT_NEAR(s.phi_rad, 0.5, 1e-12);
  EXPECT_NEAR(s.psi_rad, 1.0, 1e-12);
  ASSERT_EQ(s.num_balls, 10);
  const Eigen::Vector3d tip = model.tip_m(gamma);
  for (int a = 0; a < 3; ++a) {
    EXPECT_DOUBLE_EQ(s.tip_m[a], tip[a]);
    EXPECT_DOUBLE_EQ(s.ball_m[9][a], tip[a]);
  }
  // The model and its parameters: truth is CC's gamma, exactly known.
  EXPECT_EQ(s.model, "constant_curvature");
  ASSERT_EQ(s.num_params, 2);
  EXPECT_EQ(s.params[0], gamma.x());
  EXPECT_EQ(s.params[1], gamma.y());
  EXPECT_EQ(s.params_std[0], 0.0);
  EXPECT_EQ(s.params_rate[1], 0.0);
  // Config I, straight down from 150 mm: ball 1 is one diameter below p0.
  const ballchain::shape_t straight = ballchain::lcm::truth_message(model, Eigen::Vector2d::Zero(), 0, 0);
  EXPECT_NEAR(straight.ball_m[0][2], 0.150 - 0.00635, 1e-12);
  EXPECT_NEAR(straight.tip_m[2], 0.150 - 0.0635, 1e-12);
}

TEST(LcmConvert, StatusTextSpeaksTheLibrarysWords) {
  ballchain::shape_t m{};
  m.source = ballchain::lcm::kSourcePerFrame;
  for (int s : {0, 1, 2, 4, 5, 6, 7}) {
    m.status = static_cast<std::int8_t>(s);
    EXPECT_STREQ(ballchain::lcm::status_text(m), to_string(static_cast<ballchain::EstimateStatus>(s)));
  }
  m.status = 0;
  m.lost_track_recovered = true;
  EXPECT_STREQ(ballchain::lcm::status_text(m), "recovered");
  m.status = 3;  // retired: no version sends it
  EXPECT_STREQ(ballchain::lcm::status_text(m), "unknown");
  m.source = ballchain::lcm::kSourceFilter;
  m.status = 0;
  for (int f = 0; f <= 6; ++f) {  // every FilterStatus, not-initialised and time fault included
    m.filter_status = static_cast<std::int8_t>(f);
    EXPECT_EQ(std::string(ballchain::lcm::status_text(m)),
              std::string("filter: ") + to_string(static_cast<ballchain::FilterStatus>(f)));
  }
  m.filter_status = 0;
  m.status = 5;  // the estimate's verdict first
  EXPECT_STREQ(ballchain::lcm::status_text(m), "filter: model_mismatch");
  m.status = 0;
  m.filter_status = 42;
  EXPECT_STREQ(ballchain::lcm::status_text(m), "filter: unknown");
}

TEST(LcmConvert, AFilterEstimateCarriesItsParametersTheirSpreadAndRates) {
  const ballchain::RigModel rig = rig_model(ballchain::load_setup(std::string(BALLCHAIN_CALIB_DIR) + "/paper_config_I.yaml"));
  const ballchain::CcFieldModel model(rig);
  ballchain::CcShapeFilter<12> filter(rig);
  ballchain::FilterEstimate f;
  for (int k = 0; k < 20; ++k) {
    const Eigen::Vector2d gamma = ballchain::gamma_from_phi_psi(0.5, 1.0 + 0.01 * k);
    Eigen::Matrix<double, 12, 1> q = model.field_T(gamma);
    for (int j = 0; j < 4; ++j) q.segment<3>(3 * j) += rig.sensors[j].offset_T;
    f = filter.update(q, 0.002 * k);
  }
  ASSERT_TRUE(f.shape.covariance_known);
  const ballchain::shape_t m = ballchain::lcm::to_message(f, 0, 0, 0);
  EXPECT_EQ(m.model, "constant_curvature");
  ASSERT_EQ(m.num_params, 2);
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(m.params[i], f.shape.params[i]);
    EXPECT_EQ(m.gamma[i], f.shape.params[i]);
    EXPECT_DOUBLE_EQ(m.params_std[i], std::sqrt(f.shape.params_cov(i, i)));
    EXPECT_EQ(m.params_rate[i], f.params_rate[i]);
    EXPECT_EQ(m.gamma_rate[i], f.params_rate[i]);
  }
  EXPECT_GT(std::hypot(m.params_rate[0], m.params_rate[1]), 1.0);  // psi rises at 5 rad/s
  // A step with no state (a time fault without a solve): no rate, none invented.
  ballchain::FilterEstimate bare;
  bare.shape = f.shape;
  const ballchain::shape_t b = ballchain::lcm::to_message(bare, 0, 0, 0);
  ASSERT_EQ(b.params_rate.size(), 2u);
  EXPECT_EQ(b.params_rate[0], 0.0);
  EXPECT_EQ(b.gamma_rate[1], 0.0);
  // An unknown covariance goes out as -1, never a number that reads as certain.
  ballchain::ShapeEstimate unknown = f.shape;
  unknown.covariance_known = false;
  EXPECT_EQ(ballchain::lcm::to_message(unknown, 0, 0, 0).params_std[0], -1.0);
}

}  // namespace

// A received message is not trusted: lcm-gen's decoder resizes to the count
// field first, so a count of -1 throws out of it (and out of LCM's dispatch
// in a typed subscription); decode_checked says kMalformed instead.
TEST(LcmConvert, DecodeCheckedRefusesBadCounts) {
  auto encoded = [](const auto& m) {
    std::vector<std::uint8_t> buffer(static_cast<std::size_t>(m.getEncodedSize()));
    EXPECT_EQ(m.encode(buffer.data(), 0, static_cast<int>(buffer.size())), static_cast<int>(buffer.size()));
    return buffer;
  };
  ballchain::shape_t good{};  // lcm-gen's types leave members uninitialised
  good.num_balls = 2;
  good.ball_m = {{0.0, 0.1, 0.2}, {0.3, 0.4, 0.5}};
  good.seq = 42;
  std::vector<std::uint8_t> bytes = encoded(good);
  ballchain::shape_t out{};
  ASSERT_EQ(ballchain::lcm::decode_checked(bytes.data(), static_cast<int>(bytes.size()), out),
            ballchain::lcm::Decoded::kOk);
  EXPECT_EQ(out.seq, 42);
  EXPECT_EQ(out.ball_m, good.ball_m);
  EXPECT_EQ(ballchain::lcm::decode_checked(bytes.data(), static_cast<int>(bytes.size()) - 5, out),
            ballchain::lcm::Decoded::kUndecodable);

  // A count of -1: patch num_balls (int16, big-endian, after the 8-byte
  // fingerprint and utime, seq, gamma, phi, psi, tip: byte 76) of a valid one.
  ballchain::shape_t empty{};
  bytes = encoded(empty);
  bytes[76] = bytes[77] = 0xFF;
  EXPECT_ANY_THROW(out.decode(bytes.data(), 0, static_cast<int>(bytes.size())));
  EXPECT_EQ(ballchain::lcm::decode_checked(bytes.data(), static_cast<int>(bytes.size()), out),
            ballchain::lcm::Decoded::kMalformed);

  ballchain::shape_t too_many{};
  too_many.num_balls = static_cast<std::int16_t>(ballchain::lcm::kMaxBallsInMessage + 1);
  too_many.ball_m = std::vector<std::vector<double>>(too_many.num_balls, std::vector<double>(3, 0.0));
  bytes = encoded(too_many);
  EXPECT_EQ(ballchain::lcm::decode_checked(bytes.data(), static_cast<int>(bytes.size()), out),
            ballchain::lcm::Decoded::kMalformed);

  // raw_field_t: num_sensors (int8) after the fingerprint, utime, board_utime, seq: byte 28.
  ballchain::raw_field_t raw{};
  bytes = encoded(raw);
  bytes[28] = 0xFD;  // -3
  EXPECT_EQ(ballchain::lcm::decode_checked(bytes.data(), static_cast<int>(bytes.size()), raw),
            ballchain::lcm::Decoded::kMalformed);
}
