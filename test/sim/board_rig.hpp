// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// BoardRig: the real firmware ELF in simavr (SimavrBoard, real I2C bus
// timing) with simulated MLX90393s fed by ballchain's forward model
// (calib/paper_config_I.yaml) plus a background field, the UART decoded into
// frames, and the statistics of a time window: frames/s, per-sensor valid
// samples/s, each valid sample matched to the conversion it came from (the
// model's record of RMs), its decoded field against the forward model at the
// end of that conversion, its sample_utime against that end, the sample age
// and the bus utilisation. Shared by test_simavr_board and
// measure_firmware_rate; no gtest in here.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "ballchain/chain_field_source.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/wire.h"
#include "simavr_board.hpp"

namespace ballchain::sim::test {

constexpr double kDeg = ballchain::kRadPerDeg;

struct Frame {
  uint8_t type;
  std::vector<uint8_t> payload;
  double t_s;  // emulated time of its last byte on the UART
};

struct RigOptions {
  std::string elf = BALLCHAIN_FIRMWARE_ELF;
  BoardTrajectory trajectory;
  std::vector<bool> present = {true, true, true, true};
  bool datasheet_noise = true;
  bool bus_log = false;
  uint32_t seed = 1;
  Eigen::Vector3d background_T = Eigen::Vector3d(20e-6, -5e-6, 40e-6);
  /// Extra field at sensor j (its frame, tesla), e.g. a magnet beyond range.
  std::function<std::array<double, 3>(int j, double t_s)> extra;
};

struct SensorWindowStats {
  int frames = 0, ok = 0, saturated = 0, no_sample = 0, missing = 0, other = 0;
  double valid_per_s = 0;
  int unmatched = 0;   ///< OK samples that no RM delivered before their frame
  int field_bad = 0;   ///< OK samples off the forward model by > quantisation + 5 sigma
  int utime_bad = 0;   ///< OK samples whose sample_utime is not within [-20, +100] us of the conversion end
  int settings_bad = 0;  ///< OK samples whose osr/dig_filt differ from the conversion's
  double utime_err_min_us = 1e9, utime_err_max_us = -1e9;
  double age_mean_us = 0, age_max_us = 0;  ///< frame close (board_utime) - sample_utime
  std::vector<std::string> problems;       ///< the first few, for messages
};

struct WindowStats {
  double t0_s = 0, t1_s = 0;
  int frames = 0;
  double frames_per_s = 0;
  double bus_utilisation = 0;
  std::vector<SensorWindowStats> sensors;
};

class BoardRig {
 public:
  static constexpr double kUtimeEarly_s = 20e-6;   // micros() ticks by 4 us; the firmware may round
  static constexpr double kUtimeLate_s = 100e-6;

  explicit BoardRig(const RigOptions& o = RigOptions())
      : options(o),
        setup(load_setup(std::string(BALLCHAIN_CALIB_DIR) + "/paper_config_I.yaml")),
        model(rig_model(setup)),
        field(std::make_unique<ChainFieldSource>(setup, o.trajectory, o.background_T)) {
    std::vector<uint8_t> addrs;
    for (const auto& s : setup.sensors) addrs.push_back(static_cast<uint8_t>(s.i2c_address));
    board = std::make_unique<SimavrBoard>(o.elf, addrs, o.seed);
    board->set_bus_log(o.bus_log);
    for (int j = 0; j < board->num_sensors(); ++j) {
      Mlx90393Model& m = board->sensor(j);
      m.set_field_source([this, j](double t) {
        auto b = field->field_T(j, t);
        if (options.extra) {
          const auto e = options.extra(j, t);
          for (int a = 0; a < 3; ++a) b[a] += e[a];
        }
        return b;
      });
      m.set_datasheet_noise(o.datasheet_noise);
      if (j < static_cast<int>(o.present.size()) && !o.present[j]) m.set_present(false, 0.0);
    }
    ballchain_wire_decoder_init(&dec, buffer.data(), buffer.size());
    board->set_uart_sink([this](uint8_t b, double t) {
      if (ballchain_wire_decoder_push(&dec, b) == BALLCHAIN_WIRE_OK)
        frames.push_back({dec.type, std::vector<uint8_t>(dec.buffer, dec.buffer + dec.length), t});
    });
  }

  bool run_until(double t_s) { return board->run_until(t_s); }

  void send(uint8_t type, const uint8_t* payload, size_t n) {
    uint8_t frame[BALLCHAIN_WIRE_MAX_FRAME];
    const size_t len = ballchain_wire_encode(type, payload, n, frame, sizeof frame);
    board->send_to_board(frame, len);
  }
  void send_settings(const ballchain_wire_settings_t& s) {
    uint8_t p[BALLCHAIN_WIRE_SETTINGS_SIZE];
    const size_t n = ballchain_wire_pack_settings(&s, p, sizeof p);
    send(BALLCHAIN_WIRE_TYPE_CMD_SET_SETTINGS, p, n);
  }

  /// Forward model + background + extra at sensor j, time t (independent of
  /// the sensors' field source, except for the trajectory's shape at t).
  std::array<double, 3> expected_T(int j, double t_s) const {
    const Eigen::VectorXd q = model.field_T(field->gamma_at(t_s));
    std::array<double, 3> b{q(3 * j) + options.background_T.x(), q(3 * j + 1) + options.background_T.y(),
                            q(3 * j + 2) + options.background_T.z()};
    if (options.extra) {
      const auto e = options.extra(j, t_s);
      for (int a = 0; a < 3; ++a) b[a] += e[a];
    }
    return b;
  }

  struct Data {
    const Frame* frame;
    ballchain_wire_data_t d;
  };
  std::vector<Data> data(double t0_s = 0, double t1_s = 1e9) const {
    std::vector<Data> out;
    for (const auto& f : frames) {
      if (f.type != BALLCHAIN_WIRE_TYPE_DATA || f.t_s < t0_s || f.t_s > t1_s) continue;
      Data x{&f, {}};
      if (ballchain_wire_unpack_data(f.payload.data(), f.payload.size(), &x.d) == 1) out.push_back(x);
    }
    return out;
  }
  std::vector<std::pair<const Frame*, ballchain_wire_info_t>> infos(double t0_s = 0, double t1_s = 1e9) const {
    std::vector<std::pair<const Frame*, ballchain_wire_info_t>> out;
    for (const auto& f : frames) {
      if (f.type != BALLCHAIN_WIRE_TYPE_INFO || f.t_s < t0_s || f.t_s > t1_s) continue;
      ballchain_wire_info_t i{};
      if (ballchain_wire_unpack_info(f.payload.data(), f.payload.size(), &i) == 1) out.emplace_back(&f, i);
    }
    return out;
  }
  std::vector<std::pair<const Frame*, ballchain_wire_error_t>> errors(double t0_s = 0, double t1_s = 1e9) const {
    std::vector<std::pair<const Frame*, ballchain_wire_error_t>> out;
    for (const auto& f : frames) {
      if (f.type != BALLCHAIN_WIRE_TYPE_ERROR || f.t_s < t0_s || f.t_s > t1_s) continue;
      ballchain_wire_error_t e{};
      if (ballchain_wire_unpack_error(f.payload.data(), f.payload.size(), &e) == 1) out.emplace_back(&f, e);
    }
    return out;
  }
  /// DATA frames whose seq is not the previous one + 1 (whole run).
  int seq_gaps() const {
    int gaps = 0;
    int64_t last = -1;
    for (const auto& x : data()) {
      if (last >= 0 && x.d.seq != static_cast<uint32_t>(last + 1)) ++gaps;
      last = x.d.seq;
    }
    return gaps;
  }
  /// Every protocol error of every sensor model, "0x0C: ..." lines.
  std::vector<std::string> protocol_errors() const {
    std::vector<std::string> out;
    for (int j = 0; j < board->num_sensors(); ++j)
      for (const auto& e : board->sensor(j).protocol_errors()) out.push_back(e);
    return out;
  }

  /// The conversion an OK sample of sensor j in a frame came from: the latest
  /// RM of that sensor before the frame's last byte with the same words.
  const Mlx90393Model::Delivery* delivery_of(int j, const ballchain_wire_sample_t& s, double frame_t_s) const {
    const auto& dl = board->sensor(j).deliveries();
    auto it = std::upper_bound(dl.begin(), dl.end(), frame_t_s,
                               [](double t, const Mlx90393Model::Delivery& d) { return t < d.t_read_s; });
    for (int back = 0; back < 16 && it != dl.begin(); ++back) {
      --it;
      if (it->words[0] == s.raw_x && it->words[1] == s.raw_y && it->words[2] == s.raw_z) return &*it;
    }
    return nullptr;
  }

  /// Runs to t1_s (from wherever the board is, <= t0_s) and returns the
  /// statistics of the frames whose last byte falls in [t0_s, t1_s].
  WindowStats run_window(double t0_s, double t1_s) {
    run_until(t0_s);
    const double busy0 = board->bus_busy_s();
    run_until(t1_s);
    const double busy1 = board->bus_busy_s();
    WindowStats w = stats(t0_s, t1_s);
    w.bus_utilisation = (busy1 - busy0) / (t1_s - t0_s);
    return w;
  }

  WindowStats stats(double t0_s, double t1_s) const {
    WindowStats w;
    w.t0_s = t0_s;
    w.t1_s = t1_s;
    const auto ds = data(t0_s, t1_s);
    w.frames = static_cast<int>(ds.size());
    w.frames_per_s = ds.size() / (t1_s - t0_s);
    w.sensors.resize(board->num_sensors());
    for (int j = 0; j < board->num_sensors(); ++j) {
      SensorWindowStats& st = w.sensors[j];
      double age_sum = 0;
      auto problem = [&](const std::string& p) {
        if (st.problems.size() < 4) st.problems.push_back(p);
      };
      for (const auto& x : ds) {
        if (j >= x.d.num_sensors) continue;
        const ballchain_wire_sample_t& s = x.d.sensors[j];
        ++st.frames;
        switch (s.status) {
          case BALLCHAIN_SENSOR_OK:
            ++st.ok;
            break;
          case BALLCHAIN_SENSOR_SATURATED:
            ++st.saturated;
            continue;
          case BALLCHAIN_SENSOR_NO_SAMPLE:
            ++st.no_sample;
            continue;
          case BALLCHAIN_SENSOR_MISSING:
            ++st.missing;
            continue;
          default:
            ++st.other;
            if (st.other == 1) problem("frame seq " + std::to_string(x.d.seq) + ": status " + std::to_string(s.status));
            continue;
        }
        char buf[240];
        const Mlx90393Model::Delivery* d = delivery_of(j, s, x.frame->t_s);
        if (d == nullptr) {
          ++st.unmatched;
          std::snprintf(buf, sizeof buf, "seq %u at %.6f s: OK sample %04X %04X %04X was never read from the sensor",
                        x.d.seq, x.frame->t_s, s.raw_x, s.raw_y, s.raw_z);
          problem(buf);
          continue;
        }
        if (s.osr != d->osr || s.dig_filt != d->dig_filt) {
          ++st.settings_bad;
          std::snprintf(buf, sizeof buf, "seq %u: sample says OSR %d DIG_FILT %d, the conversion had %d %d", x.d.seq,
                        s.osr, s.dig_filt, d->osr, d->dig_filt);
          problem(buf);
        }
        // Field: the forward model at the end of that conversion.
        const auto want = expected_T(j, d->t_end_s);
        const auto sigma_uT = Mlx90393Model::datasheet_noise_uT(d->dig_filt, d->osr);
        const uint16_t raw[3] = {s.raw_x, s.raw_y, s.raw_z};
        const uint8_t res[3] = {s.res_x, s.res_y, s.res_z};
        for (int a = 0; a < 3; ++a) {
          double b = 0;
          const int okc = ballchain_wire_counts_to_tesla(raw[a], static_cast<uint8_t>(a), s.gain_sel, res[a],
                                                         s.hallconf, &b);
          const double step_T = ballchain_wire_sensitivity_nT(static_cast<uint8_t>(a), s.gain_sel, res[a], s.hallconf) * 1e-9;
          const double noise_T = options.datasheet_noise ? 5.0 * (a == 2 ? sigma_uT[1] : sigma_uT[0]) * 1e-6 : 0.0;
          if (okc != 1 || std::abs(b - want[a]) > 0.5 * step_T + noise_T + 1e-12) {
            ++st.field_bad;
            std::snprintf(buf, sizeof buf, "seq %u axis %d: %.3f uT, forward model at the conversion end %.3f uT", x.d.seq,
                          a, b * 1e6, want[a] * 1e6);
            problem(buf);
            break;
          }
        }
        // sample_utime against the true end of the conversion.
        const double err = board->board_time_s(s.sample_utime) - d->t_end_s;
        st.utime_err_min_us = std::min(st.utime_err_min_us, err * 1e6);
        st.utime_err_max_us = std::max(st.utime_err_max_us, err * 1e6);
        if (err < -kUtimeEarly_s || err > kUtimeLate_s) {
          ++st.utime_bad;
          std::snprintf(buf, sizeof buf, "seq %u: sample_utime %u us is %+.1f us from the conversion end (%.6f s)",
                        x.d.seq, s.sample_utime, err * 1e6, d->t_end_s);
          problem(buf);
        }
        const double age = static_cast<double>(static_cast<uint32_t>(x.d.board_utime - s.sample_utime));
        age_sum += age;
        st.age_max_us = std::max(st.age_max_us, age);
      }
      st.valid_per_s = st.ok / (t1_s - t0_s);
      st.age_mean_us = st.ok > 0 ? age_sum / st.ok : 0;
    }
    return w;
  }

  RigOptions options;
  Setup setup;
  CcFieldModel model;
  std::unique_ptr<ChainFieldSource> field;
  std::unique_ptr<SimavrBoard> board;
  std::vector<uint8_t> buffer = std::vector<uint8_t>(BALLCHAIN_WIRE_MAX_PAYLOAD);
  ballchain_wire_decoder_t dec{};
  std::vector<Frame> frames;
};

inline void print_window(const char* name, const WindowStats& w, std::FILE* out = stdout) {
  std::fprintf(out, "[ measured ] %s: %.2f..%.2f s: %d DATA frames, %.1f frames/s, I2C bus %.1f %% busy\n", name,
               w.t0_s, w.t1_s, w.frames, w.frames_per_s, 100.0 * w.bus_utilisation);
  for (size_t j = 0; j < w.sensors.size(); ++j) {
    const auto& s = w.sensors[j];
    std::fprintf(out,
                 "[ measured ]   sensor %zu: OK %d (%.1f/s) NO_SAMPLE %d SATURATED %d MISSING %d other %d; "
                 "sample age mean %.0f max %.0f us; sample_utime - conversion end %+.1f..%+.1f us\n",
                 j, s.ok, s.valid_per_s, s.no_sample, s.saturated, s.missing, s.other, s.age_mean_us, s.age_max_us,
                 s.ok ? s.utime_err_min_us : 0.0, s.ok ? s.utime_err_max_us : 0.0);
  }
}

}  // namespace ballchain::sim::test
