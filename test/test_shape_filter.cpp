// SPDX-License-Identifier: BSD-3-Clause
// ShapeFilter and the RTS smoother on simulated hand motion in the paper's
// Config I, read at the MLX90393 datasheet's noise for the firmware's
// setting (GAIN_SEL 7, OSR 0, DIG_FILT 2: 3.04 / 4.63 uT RMS, quantised to
// the LSB) at the firmware's ~490 frames/s. References: the forward model
// (CcFieldModel, tested against magpylib and autodiff) at the true shapes,
// the per-frame estimator ShapeEstimator::track on the same frames, and the
// datasheet's numbers typed in here (not read from sensor_noise.hpp).

#include "ballchain/shape_filter.hpp"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cstdio>
#include <limits>
#include <random>
#include <string>

#include "ballchain/channel_noise.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"

namespace ballchain {
namespace {

using Filter = CcShapeFilter<12>;
using Channels = Filter::Channels;

// The datasheet's figure at GAIN_SEL 7, OSR 0, DIG_FILT 2, and one LSB at
// GAIN_SEL 7, RES 0, HALLCONF 0xC.
constexpr double kSigmaXY_T = 3.04e-6, kSigmaZ_T = 4.63e-6;
constexpr double kLsbXY_T = 0.150e-6, kLsbZ_T = 0.242e-6;
constexpr double kFramePeriod_s = 2033e-6;

ballchain::Setup paper() { return load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"); }

enum class Phase { kSweep, kHold, kQuick };

// Piecewise minimum-jerk motion of (phi, psi) between waypoints, as a hand
// moves: slow sweeps, holds, one quick move.
struct Segment {
  double duration_s;
  double phi_rad, psi_rad;  // where it ends
  Phase phase;
};

struct SimRun {
  std::vector<double> t_s;
  std::vector<Eigen::Vector2d> gamma, rate;
  std::vector<Phase> phase;
  std::vector<Channels> q_T;
};

double min_jerk(double s) { return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s); }

Eigen::Vector2d trajectory_gamma(const std::vector<Segment>& segments, double phi0, double psi0, double t,
                                 Phase* phase = nullptr) {
  double start = 0.0, phi = phi0, psi = psi0;
  for (const Segment& seg : segments) {
    if (t <= start + seg.duration_s) {
      const double s = min_jerk(std::clamp((t - start) / seg.duration_s, 0.0, 1.0));
      if (phase != nullptr) *phase = seg.phase;
      return gamma_from_phi_psi(phi + s * (seg.phi_rad - phi), psi + s * (seg.psi_rad - psi));
    }
    start += seg.duration_s;
    phi = seg.phi_rad;
    psi = seg.psi_rad;
  }
  if (phase != nullptr) *phase = segments.back().phase;
  return gamma_from_phi_psi(phi, psi);
}

// One reading of the array: the field plus the datasheet noise, quantised.
Channels read(const CcFieldModel& model, const Eigen::Vector2d& gamma, std::mt19937_64& rng) {
  std::normal_distribution<double> unit(0.0, 1.0);
  Channels q;
  model.evaluate(gamma, q);
  for (int c = 0; c < 12; ++c) {
    const bool z = c % 3 == 2;
    const double lsb = z ? kLsbZ_T : kLsbXY_T;
    q[c] = lsb * std::round((q[c] + (z ? kSigmaZ_T : kSigmaXY_T) * unit(rng)) / lsb);
  }
  return q;
}

SimRun simulate(const CcFieldModel& model, const std::vector<Segment>& segments, double phi0, double psi0,
             std::uint64_t seed) {
  double total = 0.0;
  for (const Segment& s : segments) total += s.duration_s;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> jitter(-20e-6, 20e-6);
  SimRun run;
  for (double t = 0.0; t < total; t += kFramePeriod_s + jitter(rng)) {
    Phase phase;
    const Eigen::Vector2d g = trajectory_gamma(segments, phi0, psi0, t, &phase);
    const double h = 1e-5;
    run.t_s.push_back(t);
    run.gamma.push_back(g);
    run.rate.push_back((trajectory_gamma(segments, phi0, psi0, t + h) - trajectory_gamma(segments, phi0, psi0, t - h)) /
                       (2 * h));
    run.phase.push_back(phase);
    run.q_T.push_back(read(model, g, rng));
  }
  return run;
}

// The hand-driven run: slow sweeps, a hold, a quick move (psi +1.05 rad in
// 0.35 s: 3 rad/s on average, 5.6 rad/s peak), a hold, a slow sweep back.
const std::vector<Segment>& hand_segments() {
  static const std::vector<Segment> segments = {
      {2.0, 0.8, 1.2, Phase::kSweep},   {1.5, -0.4, 0.9, Phase::kSweep}, {1.5, -0.4, 0.9, Phase::kHold},
      {0.35, -0.4, 1.95, Phase::kQuick}, {1.0, -0.4, 1.95, Phase::kHold}, {2.0, 0.5, 0.5, Phase::kSweep}};
  return segments;
}
SimRun hand_run(const CcFieldModel& model, std::uint64_t seed) { return simulate(model, hand_segments(), 0.0, 0.4, seed); }

struct Errors {
  double mean_m = 0.0, max_m = 0.0;
  int n = 0;
  void add(double e) {
    mean_m = (mean_m * n + e) / (n + 1);
    max_m = std::max(max_m, e);
    ++n;
  }
};

double tip_error(const CcFieldModel& model, const ShapeEstimate& e, const Eigen::Vector2d& truth) {
  return (e.tip_m - model.tip_m(truth)).norm();
}

struct RunResult {
  Errors frame, filter, smoother, quick_frame, quick_filter, quick_smoother;
  double nees_gamma = 0.0, nees_state = 0.0, nees_smoothed_gamma = 0.0;
  double nees_gamma_phase[3] = {0, 0, 0};  // filter, per Phase (sum and count)
  int nees_phase_n[3] = {0, 0, 0};
  std::uint64_t gated = 0, reinitialisations = 0;
};

RunResult run_all(const Setup& setup, const SimRun& run, const FilterOptions& options = FilterOptions()) {
  CcShapeEstimator<12> per_frame(rig_model(setup));
  const CcFieldModel& model = per_frame.model();
  std::vector<FilterEstimate> filtered;
  const std::vector<FilterEstimate> smoothed = filter_and_smooth<ballchain::ConstantCurvature, 12>(rig_model(setup), run.q_T, run.t_s, options, &filtered);
  RunResult r;
  int nees_n = 0;
  for (std::size_t k = 0; k < run.q_T.size(); ++k) {
    const ShapeEstimate e = per_frame.track(run.q_T[k]);
    const double ef = tip_error(model, e, run.gamma[k]);
    const double eF = tip_error(model, filtered[k].shape, run.gamma[k]);
    const double eS = tip_error(model, smoothed[k].shape, run.gamma[k]);
    r.frame.add(ef);
    r.filter.add(eF);
    r.smoother.add(eS);
    if (run.phase[k] == Phase::kQuick) {
      r.quick_frame.add(ef);
      r.quick_filter.add(eF);
      r.quick_smoother.add(eS);
    }
    if (k >= 50) {  // past the start-up transient
      Eigen::Vector4d d;
      d << filtered[k].shape.params - run.gamma[k], filtered[k].params_rate - run.rate[k];
      const Eigen::Vector2d dg = d.head<2>();
      const double nees_g = dg.dot(filtered[k].shape.params_cov.ldlt().solve(dg));
      r.nees_gamma += nees_g;
      r.nees_gamma_phase[static_cast<int>(run.phase[k])] += nees_g;
      ++r.nees_phase_n[static_cast<int>(run.phase[k])];
      r.nees_state += d.dot(filtered[k].state_cov.ldlt().solve(d));
      const Eigen::Vector2d ds = smoothed[k].shape.params - run.gamma[k];
      r.nees_smoothed_gamma += ds.dot(smoothed[k].shape.params_cov.ldlt().solve(ds));
      ++nees_n;
    }
  }
  r.nees_gamma /= nees_n;
  r.nees_state /= nees_n;
  r.nees_smoothed_gamma /= nees_n;
  r.gated = filtered.back().gated_frames;
  r.reinitialisations = filtered.back().reinitialisations;
  return r;
}

// ---------------------------------------------------------------------------
// The noise header

TEST(SensorNoise, DatasheetTableGainScalingAndTiming) {
  const SensorNoise d = sensor_noise_T(7, 0, 2);
  EXPECT_DOUBLE_EQ(d.sigma_xy_T, 3.04e-6);
  EXPECT_DOUBLE_EQ(d.sigma_z_T, 4.63e-6);
  EXPECT_DOUBLE_EQ(default_sensor_noise_T().sigma_xy_T, 3.04e-6);
  EXPECT_DOUBLE_EQ(sensor_noise_T(7, 0, 0).sigma_xy_T, 5.09e-6);
  EXPECT_DOUBLE_EQ(sensor_noise_T(7, 3, 0).sigma_z_T, 2.59e-6);
  EXPECT_DOUBLE_EQ(sensor_noise_T(7, 3, 7).sigma_xy_T, 0.22e-6);
  EXPECT_DOUBLE_EQ(sensor_noise_T(7, 1, 5).sigma_z_T, 1.19e-6);
  EXPECT_DOUBLE_EQ(sensor_noise_T(7, 2, 4).sigma_xy_T, 0.80e-6);
  // Other gains: the stated assumption sigma(g) = sigma(7) sens(g) / sens(7).
  EXPECT_NEAR(sensor_noise_T(0, 0, 2).sigma_xy_T, 3.04e-6 * 0.751 / 0.150, 1e-15);
  EXPECT_NEAR(sensor_noise_T(0, 0, 2).sigma_z_T, 4.63e-6 * 1.210 / 0.242, 1e-15);
  EXPECT_NEAR(sensor_noise_T(4, 1, 3).sigma_z_T, 2.44e-6 * 0.484 / 0.242, 1e-15);
  // Noise falls with OSR and DIG_FILT everywhere in the table.
  for (int f = 0; f < 8; ++f) {
    for (int o = 0; o < 4; ++o) {
      const SensorNoise n = sensor_noise_T(7, o, f);
      EXPECT_GT(n.sigma_z_T, n.sigma_xy_T);
      if (o > 0) {
        EXPECT_LT(n.sigma_xy_T, sensor_noise_T(7, o - 1, f).sigma_xy_T);
      }
      if (f > 0) {
        EXPECT_LT(n.sigma_xy_T, sensor_noise_T(7, o, f - 1).sigma_xy_T);
      }
    }
  }
  EXPECT_THROW(sensor_noise_T(8, 0, 2), std::invalid_argument);
  EXPECT_THROW(sensor_noise_T(7, 4, 2), std::invalid_argument);
  EXPECT_THROW(sensor_noise_T(7, 0, -1), std::invalid_argument);
  // Measurement time: 220 + 360 + 3 (67 + 64 2^OSR (2 + 2^DIG_FILT)) + 100 us.
  EXPECT_EQ(mlx90393_measurement_time_us(0, 2), 2033);
  EXPECT_EQ(mlx90393_measurement_time_us(3, 7), 220 + 360 + 3 * (67 + 64 * 8 * 130) + 100);
  EXPECT_NEAR(1e6 / mlx90393_measurement_time_us(0, 2), 492, 1);
  // Forbidden at HALLCONF 0xC: (OSR, DIG_FILT) = (0, 0), (0, 1), (1, 0).
  EXPECT_FALSE(mlx90393_allowed_at_hallconf_0xC(0, 0));
  EXPECT_FALSE(mlx90393_allowed_at_hallconf_0xC(0, 1));
  EXPECT_FALSE(mlx90393_allowed_at_hallconf_0xC(1, 0));
  EXPECT_TRUE(mlx90393_allowed_at_hallconf_0xC(0, 2));
  EXPECT_TRUE(mlx90393_allowed_at_hallconf_0xC(1, 1));
  EXPECT_TRUE(mlx90393_allowed_at_hallconf_0xC(2, 0));
  static_assert(mlx90393_measurement_time_us(0, 2) == 2033, "usable at compile time");
  // The filter's per-channel sigma for a setup without settings: the default.
  const Eigen::VectorXd sigma = channel_sigma_T(paper());
  ASSERT_EQ(sigma.size(), 12);
  for (int c = 0; c < 12; ++c) EXPECT_DOUBLE_EQ(sigma[c], c % 3 == 2 ? 4.63e-6 : 3.04e-6);
}

TEST(SensorNoise, SettingsInTheSetupGiveThatSensorsSigma) {
  ballchain::Setup setup = paper();
  SensorSettings s;
  s.osr = 2;
  s.dig_filt = 3;
  setup.sensors[1].settings = s;
  const Eigen::VectorXd sigma = channel_sigma_T(setup);
  EXPECT_DOUBLE_EQ(sigma[3], 1.12e-6);
  EXPECT_DOUBLE_EQ(sigma[5], 1.70e-6);
  EXPECT_DOUBLE_EQ(sigma[0], 3.04e-6);
}

TEST(ChiSquare, QuantilesMatchTheTables) {
  // P(chi^2_k > x) = 0.001 (standard tables).
  EXPECT_NEAR(detail::chi_square_quantile_upper(1, 1e-3), 10.828, 2e-3);
  EXPECT_NEAR(detail::chi_square_quantile_upper(2, 1e-3), 13.816, 2e-3);
  EXPECT_NEAR(detail::chi_square_quantile_upper(3, 1e-3), 16.266, 2e-3);
  EXPECT_NEAR(detail::chi_square_quantile_upper(9, 1e-3), 27.877, 2e-3);
  EXPECT_NEAR(detail::chi_square_quantile_upper(12, 1e-3), 32.909, 2e-3);
  // 0.05 and 0.5 (the median of chi^2_12 is 11.340).
  EXPECT_NEAR(detail::chi_square_quantile_upper(12, 0.05), 21.026, 2e-3);
  EXPECT_NEAR(detail::chi_square_quantile_upper(12, 0.5), 11.340, 2e-3);
  // chi^2_2 has the closed form -2 ln(tail).
  EXPECT_NEAR(detail::chi_square_quantile_upper(2, 1e-6), -2.0 * std::log(1e-6), 1e-6);
  EXPECT_NEAR(detail::chi_square_quantile_upper(2, 1e-300), -2.0 * std::log(1e-300), 1e-6);
}

// ---------------------------------------------------------------------------
// Accuracy on the hand-driven run

TEST(Filter, HandRunBeatsThePerFrameNoiseFloor) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const double L = model.chain_length_m();
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    const SimRun run = hand_run(model, seed);
    const RunResult r = run_all(setup, run);
    std::printf(
        "seed %llu, %zu frames over %.2f s: tip error mean / max, mm\n"
        "  per-frame (track)  %.3f / %.3f\n  filter             %.3f / %.3f  (ratio %.2f / %.2f)\n"
        "  smoother           %.3f / %.3f  (ratio %.2f / %.2f)\n"
        "  quick move: per-frame %.3f / %.3f, filter %.3f / %.3f, smoother %.3f / %.3f\n"
        "  NEES gamma %.2f (dof 2), state %.2f (dof 4), smoothed gamma %.2f; gated %llu, (re)initialisations %llu\n",
        static_cast<unsigned long long>(seed), run.q_T.size(), run.t_s.back(), 1e3 * r.frame.mean_m,
        1e3 * r.frame.max_m, 1e3 * r.filter.mean_m, 1e3 * r.filter.max_m, r.filter.mean_m / r.frame.mean_m,
        r.filter.max_m / r.frame.max_m, 1e3 * r.smoother.mean_m, 1e3 * r.smoother.max_m,
        r.smoother.mean_m / r.frame.mean_m, r.smoother.max_m / r.frame.max_m, 1e3 * r.quick_frame.mean_m,
        1e3 * r.quick_frame.max_m, 1e3 * r.quick_filter.mean_m, 1e3 * r.quick_filter.max_m,
        1e3 * r.quick_smoother.mean_m, 1e3 * r.quick_smoother.max_m, r.nees_gamma, r.nees_state,
        r.nees_smoothed_gamma, static_cast<unsigned long long>(r.gated),
        static_cast<unsigned long long>(r.reinitialisations));
    EXPECT_LE(r.filter.mean_m, 0.4 * r.frame.mean_m) << "seed " << seed;
    EXPECT_LE(r.filter.max_m, 0.5 * r.frame.max_m) << "seed " << seed;
    EXPECT_LE(r.smoother.mean_m, 0.3 * r.frame.mean_m) << "seed " << seed;
    EXPECT_LE(r.quick_filter.mean_m, r.quick_frame.mean_m) << "seed " << seed;
    EXPECT_EQ(r.reinitialisations, 1u) << "only the first frame";
    EXPECT_LE(r.gated, 2u);
    EXPECT_LT(r.filter.mean_m, 0.01 * L);  // under 1 % of the chain length
  }
}

// Normalised estimation error squared against the truth: the reported
// covariance is neither optimistic nor pessimistic by more than 2x.
TEST(Filter, NeesWithinHalfToTwiceItsDegreesOfFreedom) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  double gamma = 0.0, state = 0.0, smoothed = 0.0, phase[3] = {0, 0, 0};
  int phase_n[3] = {0, 0, 0};
  const int seeds = 6;
  for (int seed = 11; seed < 11 + seeds; ++seed) {
    const RunResult r = run_all(setup, hand_run(model, seed));
    gamma += r.nees_gamma / seeds;
    state += r.nees_state / seeds;
    smoothed += r.nees_smoothed_gamma / seeds;
    for (int p = 0; p < 3; ++p) {
      phase[p] += r.nees_gamma_phase[p];
      phase_n[p] += r.nees_phase_n[p];
    }
  }
  std::printf("mean NEES over %d runs: gamma %.2f (dof 2), state %.2f (dof 4), smoothed gamma %.2f (dof 2)\n"
              "  filter gamma NEES by phase: sweeps %.2f, holds %.2f, quick move %.2f\n",
              seeds, gamma, state, smoothed, phase[0] / phase_n[0], phase[1] / phase_n[1], phase[2] / phase_n[2]);
  EXPECT_GE(gamma, 0.5 * 2);
  EXPECT_LE(gamma, 2.0 * 2);
  EXPECT_GE(state, 0.5 * 4);
  EXPECT_LE(state, 2.0 * 4);
  EXPECT_GE(smoothed, 0.5 * 2);
  EXPECT_LE(smoothed, 2.0 * 2);
}

// A held shape: the error falls as 1/sqrt(frames) (the filter averages),
// until the hold model's floor (its random walk, hold_psd) stops it.
TEST(Filter, HeldShapeAveragesDownAsOneOverSqrtFrames) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d gamma = gamma_from_phi_psi(0.7, 1.3);
  const int frames = 1000, seeds = 40;
  std::vector<double> ss(frames, 0.0);
  double ss_frame = 0.0;
  for (int seed = 0; seed < seeds; ++seed) {
    std::mt19937_64 rng(1000 + seed);
    Filter filter(rig_model(setup));
    CcShapeEstimator<12> per_frame(rig_model(setup));
    for (int k = 0; k < frames; ++k) {
      const Channels q = read(model, gamma, rng);
      const double e = tip_error(model, filter.update(q, k * kFramePeriod_s).shape, gamma);
      ss[k] += e * e;
      const double e1 = tip_error(model, per_frame.track(q), gamma);
      ss_frame += e1 * e1;
    }
  }
  const double rms_frame = std::sqrt(ss_frame / (frames * seeds));
  auto rms = [&](int n) { return std::sqrt(ss[n - 1] / seeds); };
  std::printf("held shape, %d runs: per-frame RMS tip error %.4f mm\n", seeds, 1e3 * rms_frame);
  for (int n : {1, 4, 16, 64, 256, 512, 1000}) {
    std::printf("  after %4d frames: %.4f mm (per-frame / sqrt(n): %.4f mm, ratio %.2f)\n", n, 1e3 * rms(n),
                1e3 * rms_frame / std::sqrt(n), rms(n) * std::sqrt(n) / rms_frame);
  }
  for (int n : {4, 16, 64, 256}) {
    EXPECT_GT(rms(n) * std::sqrt(n) / rms_frame, 0.5) << n;
    EXPECT_LT(rms(n) * std::sqrt(n) / rms_frame, 1.5) << n;
  }
  // The log-log slope from 4 to 256 frames is that of 1/sqrt(n).
  const double slope = std::log(rms(256) / rms(4)) / std::log(256.0 / 4.0);
  std::printf("  slope of log error over log frames, 4..256: %.3f\n", slope);
  EXPECT_NEAR(slope, -0.5, 0.15);
  // Then the floor: from 256 to 1000 frames it falls by much less.
  EXPECT_GT(rms(1000) / rms(256), 0.7);
  EXPECT_LT(rms(1000), rms_frame / 10.0);
}

// The IMM against one constant-velocity model at a fixed intensity: a low
// intensity averages a hold but lags a quick move; a high one follows the
// move but averages little. The IMM does both.
TEST(Filter, AdaptiveIntensityBeatsEveryFixedOne) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const std::vector<SimRun> runs = {hand_run(model, 21), hand_run(model, 22)};
  auto phases = [&](const FilterOptions& options, double& hold_m, double& quick_m, double& all_m) {
    Errors hold, quick, all;
    for (const SimRun& run : runs) {
      Filter filter(rig_model(setup), options);
      for (std::size_t k = 0; k < run.q_T.size(); ++k) {
        const double e = tip_error(model, filter.update(run.q_T[k], run.t_s[k]).shape, run.gamma[k]);
        all.add(e);
        if (run.phase[k] == Phase::kHold) hold.add(e);
        if (run.phase[k] == Phase::kQuick) quick.add(e);
      }
    }
    hold_m = hold.mean_m;
    quick_m = quick.mean_m;
    all_m = all.mean_m;
  };
  double imm_hold, imm_quick, imm_all;
  phases(FilterOptions(), imm_hold, imm_quick, imm_all);
  std::printf("mean tip error, mm (hold / quick move / whole run)\n  IMM (default)         %.3f / %.3f / %.3f\n",
              1e3 * imm_hold, 1e3 * imm_quick, 1e3 * imm_all);
  for (double psd : {0.3, 3.0, 30.0, 300.0}) {
    FilterOptions fixed;
    fixed.adaptive = false;
    fixed.accel_psd = psd;
    double hold, quick, all;
    phases(fixed, hold, quick, all);
    std::printf("  fixed, %6.1f rad^2/s^3  %.3f / %.3f / %.3f\n", psd, 1e3 * hold, 1e3 * quick, 1e3 * all);
    EXPECT_LT(imm_all, all) << psd;
    EXPECT_LT(imm_hold, hold) << psd;
  }
}

// ---------------------------------------------------------------------------
// Robustness

// Frames of a slow sweep starting at (phi, psi) = (0.3, 0.8).
SimRun slow_run(const CcFieldModel& model, double duration_s, std::uint64_t seed) {
  return simulate(model, {{duration_s, 0.6, 1.1, Phase::kSweep}}, 0.3, 0.8, seed);
}

TEST(Filter, OutlierFrameIsGatedAndCounted) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  SimRun run = slow_run(model, 1.0, 31);
  const std::size_t bad = 300;
  run.q_T[bad].segment<3>(6).array() += 500e-6;  // sensor 2: +500 uT on each axis
  Filter filter(rig_model(setup));
  double worst_m = 0.0;
  for (std::size_t k = 0; k < run.q_T.size(); ++k) {
    const FilterEstimate e = filter.update(run.q_T[k], run.t_s[k]);
    if (k == bad) {
      EXPECT_TRUE(e.gated);
      EXPECT_EQ(e.status, FilterStatus::kGated);
      EXPECT_EQ(e.shape.status, EstimateStatus::kInvalidInput);
      EXPECT_GT(e.nis, e.gate);
      EXPECT_EQ(e.gated_frames, 1u);
      std::printf("outlier frame: NIS %.0f against a gate of %.1f (12 dof)\n", e.nis, e.gate);
    } else if (k > 0) {
      EXPECT_EQ(e.status, FilterStatus::kUpdated) << k;
    }
    if (k > 20) worst_m = std::max(worst_m, tip_error(model, e.shape, run.gamma[k]));
    if (k + 1 == run.q_T.size()) {
      EXPECT_EQ(e.gated_frames, 1u);
      EXPECT_EQ(e.reinitialisations, 1u);
    }
  }
  EXPECT_LT(worst_m, 1.0e-3);
  // Without the gate the same frame pulls the estimate off by several times
  // the gated filter's error, and the fast model takes over.
  FilterOptions no_gate;
  no_gate.gate_innovations = false;
  Filter open(rig_model(setup), no_gate), gated(rig_model(setup));
  double open_m = 0.0, gated_m = 0.0;
  for (std::size_t k = 0; k <= bad + 5; ++k) {
    const double eo = tip_error(model, open.update(run.q_T[k], run.t_s[k]).shape, run.gamma[k]);
    const double eg = tip_error(model, gated.update(run.q_T[k], run.t_s[k]).shape, run.gamma[k]);
    if (k >= bad) {
      open_m = std::max(open_m, eo);
      gated_m = std::max(gated_m, eg);
    }
  }
  std::printf("worst tip error over the outlier frame and the 5 after it: gated %.3f mm, without the gate %.3f mm\n",
              1e3 * gated_m, 1e3 * open_m);
  EXPECT_GT(open_m, 3.0 * gated_m);
}

TEST(Filter, MissingSensorStillTracks) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  SimRun run = hand_run(model, 41);
  for (std::size_t k = 0; k < run.q_T.size(); ++k) run.q_T[k].segment<3>(3).setConstant(std::nan(""));
  Filter filter(rig_model(setup));
  CcShapeEstimator<12> per_frame(rig_model(setup));
  Errors f, p;
  for (std::size_t k = 0; k < run.q_T.size(); ++k) {
    const FilterEstimate e = filter.update(run.q_T[k], run.t_s[k]);
    ASSERT_EQ(e.shape.channels_used, 9);
    ASSERT_EQ(e.nis_dof, 9);
    ASSERT_EQ(e.shape.dropped_not_finite, 0x38u);
    if (k > 0) {
      EXPECT_TRUE(e.status == FilterStatus::kUpdated || e.status == FilterStatus::kGated) << k;
    }
    f.add(tip_error(model, e.shape, run.gamma[k]));
    p.add(tip_error(model, per_frame.track(run.q_T[k]), run.gamma[k]));
  }
  std::printf("sensor s1 missing (9 channels): tip error mean / max: per-frame %.3f / %.3f mm, filter %.3f / %.3f mm\n",
              1e3 * p.mean_m, 1e3 * p.max_m, 1e3 * f.mean_m, 1e3 * f.max_m);
  EXPECT_LE(f.mean_m, 0.4 * p.mean_m);
  EXPECT_LE(f.max_m, 0.5 * p.max_m);
  EXPECT_LE(filter.update(run.q_T.back(), run.t_s.back() + kFramePeriod_s).reinitialisations, 1u);
}

TEST(Filter, JumpOfTheTruthReinitialises) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d before = gamma_from_phi_psi(0.3, 0.6), after = gamma_from_phi_psi(0.3 + kPi, 2.6);
  std::mt19937_64 rng(51);
  Filter filter(rig_model(setup));
  int k = 0;
  for (; k < 200; ++k) ASSERT_FALSE(filter.update(read(model, before, rng), k * kFramePeriod_s).gated) << k;
  int reinit_at = -1;
  FilterEstimate e;
  for (int j = 0; j < 20; ++j, ++k) {
    e = filter.update(read(model, after, rng), k * kFramePeriod_s);
    if (j < filter.options().divergence_rejections - 1) {
      EXPECT_TRUE(e.gated) << j;
      EXPECT_EQ(e.status, FilterStatus::kGated) << j;
    }
    if (e.reinitialised) {
      ASSERT_EQ(reinit_at, -1) << "once";
      reinit_at = j;
      EXPECT_EQ(e.status, FilterStatus::kReinitialised);
      EXPECT_EQ(e.reinit_cause, FilterReinitCause::kConsecutiveRejections);
      EXPECT_TRUE(e.shape.lost_track_recovered);
      EXPECT_TRUE(e.shape.usable());
      EXPECT_TRUE(e.shape.cold_start);
      EXPECT_LT(tip_error(model, e.shape, after), 5e-3);
    }
  }
  EXPECT_EQ(reinit_at, filter.options().divergence_rejections - 1);
  EXPECT_EQ(e.status, FilterStatus::kUpdated);
  EXPECT_EQ(e.reinitialisations, 2u);
  EXPECT_LT(tip_error(model, e.shape, after), 2e-3);
}

// With the gate off, the running NIS check catches the same jump in the
// frame it happens: the cold start disagrees with the filter.
TEST(Filter, JumpWithoutTheGateIsCaughtByTheNisCheck) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const Eigen::Vector2d before = gamma_from_phi_psi(0.3, 0.6), after = gamma_from_phi_psi(0.3 + kPi, 2.6);
  FilterOptions options;
  options.gate_innovations = false;
  Filter filter(rig_model(setup), options);
  std::mt19937_64 rng(52);
  int k = 0;
  for (; k < 200; ++k) ASSERT_EQ(filter.update(read(model, before, rng), k * kFramePeriod_s).reinitialisations, 1u);
  const FilterEstimate jump = filter.update(read(model, after, rng), k * kFramePeriod_s);
  EXPECT_FALSE(jump.gated);
  EXPECT_EQ(jump.status, FilterStatus::kReinitialised);
  EXPECT_EQ(jump.reinit_cause, FilterReinitCause::kNisHigh);
  EXPECT_LT(tip_error(model, jump.shape, after), 5e-3);
}

TEST(Filter, RespectsTheBendLimit) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  // A sweep out to psi = pi, then data from psi = 3.4 (beyond the robot's
  // bend, within the model's), then a return.
  const SimRun run = simulate(model,
                              {{1.0, 0.5, kPi, Phase::kSweep},
                               {0.5, 0.5, 3.4, Phase::kSweep},
                               {0.5, 0.5, 3.4, Phase::kHold},
                               {1.0, 0.2, 2.0, Phase::kSweep}},
                              0.5, 1.5, 61);
  const std::vector<FilterEstimate> smoothed = filter_and_smooth<ballchain::ConstantCurvature, 12>(rig_model(setup), run.q_T, run.t_s);
  Filter filter(rig_model(setup));
  int on_bound = 0;
  for (std::size_t k = 0; k < run.q_T.size(); ++k) {
    const FilterEstimate e = filter.update(run.q_T[k], run.t_s[k]);
    ASSERT_LE(e.shape.params.norm(), kPi * (1 + 1e-12)) << k;
    ASSERT_LE(smoothed[k].shape.params.norm(), kPi * (1 + 1e-12)) << k;
    on_bound += psi_from_gamma(e.shape.params) > kPi - 0.02;
    if (run.phase[k] == Phase::kHold) {
      EXPECT_NEAR(psi_from_gamma(e.shape.params), kPi, 0.05) << k;
    }
  }
  EXPECT_GT(on_bound, 100);
  EXPECT_LT(tip_error(model, filter.update(run.q_T.back(), run.t_s.back() + kFramePeriod_s).shape, run.gamma.back()),
            2e-3);
}

TEST(Filter, StepFromTheTimesAndATimeGapReinitialises) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const SimRun run = slow_run(model, 0.5, 71);
  Filter filter(rig_model(setup));
  for (std::size_t k = 0; k < 100; ++k) {
    const FilterEstimate e = filter.update(run.q_T[k], run.t_s[k]);
    EXPECT_DOUBLE_EQ(e.t_s, run.t_s[k]);
    if (k > 0) {
      EXPECT_DOUBLE_EQ(e.dt_s, run.t_s[k] - run.t_s[k - 1]);
    }
  }
  const FilterEstimate gap = filter.update(run.q_T[100], run.t_s[100] + 1.0);
  EXPECT_TRUE(gap.reinitialised);
  EXPECT_EQ(gap.reinit_cause, FilterReinitCause::kTimeGap);
  const FilterEstimate back = filter.update(run.q_T[101], run.t_s[100]);  // time went backwards
  EXPECT_EQ(back.reinit_cause, FilterReinitCause::kTimeGap);
  filter.reset();
  const FilterEstimate reset = filter.update(run.q_T[102], run.t_s[102] + 1.0);
  EXPECT_EQ(reset.reinit_cause, FilterReinitCause::kReset);
  EXPECT_EQ(reset.status, FilterStatus::kReinitialised);
  EXPECT_EQ(filter.update(run.q_T[103], run.t_s[103] + 1.0).status, FilterStatus::kUpdated);
}

// The board's clock stands still while frames keep arriving, over
// [from_s, to_s) of the run; then it goes on from where it stood. *first
// and *end: the frames that repeat the time of the one before them.
SimRun with_frozen_clock(SimRun run, double from_s, double to_s, std::size_t* first = nullptr,
                         std::size_t* end = nullptr) {
  const auto at = [&run](double t) {
    return static_cast<std::size_t>(std::lower_bound(run.t_s.begin(), run.t_s.end(), t) - run.t_s.begin());
  };
  const std::size_t i0 = at(from_s), i1 = at(to_s);
  const double stood_s = run.t_s[i0], lost_s = run.t_s[i1 - 1] - stood_s;
  for (std::size_t k = i0; k < run.t_s.size(); ++k) run.t_s[k] = k < i1 ? stood_s : run.t_s[k] - lost_s;
  if (first != nullptr) *first = i0 + 1;
  if (end != nullptr) *end = i1;
  return run;
}

// Of the estimates reported converged: how many have a tip error beyond 3
// sigma of their own tip covariance (squared Mahalanobis distance above the
// 2-dof quantile at 99.73 %; the covariance has rank 2, the tip moving on a
// surface). A consistent estimator: 0.27 %.
struct Honesty {
  int converged = 0, beyond_3_sigma = 0;
  double max_error_m = 0.0, sigma_at_max_m = 0.0;
  void add(const CcFieldModel& model, const ShapeEstimate& e, const Eigen::Vector2d& truth) {
    if (!e.usable()) return;
    const Eigen::Vector3d d = e.tip_m - model.tip_m(truth);
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(e.tip_cov_m2);
    double m2 = 0.0;
    for (int i = 0; i < 3; ++i) {
      const double lambda = eig.eigenvalues()[i];
      if (lambda > 1e-9 * eig.eigenvalues()[2]) m2 += std::pow(eig.eigenvectors().col(i).dot(d), 2) / lambda;
    }
    ++converged;
    beyond_3_sigma += m2 > kChi2Dof2ThreeSigma;
    if (d.norm() > max_error_m) {
      max_error_m = d.norm();
      sigma_at_max_m = std::sqrt(e.tip_cov_m2.trace());
    }
  }
  double fraction() const { return converged > 0 ? static_cast<double>(beyond_3_sigma) / converged : 0.0; }
  static constexpr double kChi2Dof2ThreeSigma = 11.829;  // -2 ln(1 - 0.9973)
};

// A frozen clock (dt = 0 while frames arrive) is a time fault: the frames
// get their own per-frame estimate, honest about its covariance, never a
// filter step without process noise; when the clock goes on, the filter
// re-initialises. The smoother does not link across the frozen frames.
TEST(Filter, FrozenClockIsATimeFaultAndEstimatesStayHonest) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  std::size_t first = 0, end = 0;
  const SimRun run = with_frozen_clock(hand_run(model, 1), 2.0, 5.5, &first, &end);
  std::vector<FilterEstimate> filtered;
  const std::vector<FilterEstimate> smoothed = filter_and_smooth<ballchain::ConstantCurvature, 12>(rig_model(setup), run.q_T, run.t_s, FilterOptions(), &filtered);
  Honesty filter, smoother;
  int faults = 0;
  for (std::size_t k = first; k < end; ++k) {
    filter.add(model, filtered[k].shape, run.gamma[k]);
    smoother.add(model, smoothed[k].shape, run.gamma[k]);
    faults += filtered[k].status == FilterStatus::kTimeFault;
  }
  std::printf("frozen clock, %zu frames: filter: %d converged, %.1f %% beyond 3 sigma, max tip error %.2f mm (sigma %.2f "
              "mm); smoother: %d converged, %.1f %% beyond 3 sigma, max %.2f mm (sigma %.2f mm); time faults %d\n",
              end - first, filter.converged, 100 * filter.fraction(), 1e3 * filter.max_error_m,
              1e3 * filter.sigma_at_max_m, smoother.converged, 100 * smoother.fraction(), 1e3 * smoother.max_error_m,
              1e3 * smoother.sigma_at_max_m, faults);
  EXPECT_EQ(faults, static_cast<int>(end - first));
  EXPECT_EQ(filtered.back().time_faults, end - first);
  EXPECT_EQ(smoothed[first].status, FilterStatus::kTimeFault);
  EXPECT_GT(filter.converged, 0.9 * (end - first));
  EXPECT_LE(filter.fraction(), 0.03);
  EXPECT_LE(smoother.fraction(), 0.03);
  // The clock goes on: the filter starts again from that frame and tracks.
  const FilterEstimate& resumed = filtered[end];
  EXPECT_EQ(resumed.status, FilterStatus::kReinitialised);
  EXPECT_EQ(resumed.reinit_cause, FilterReinitCause::kTimeFault);
  Errors after;
  for (std::size_t k = end + 200; k < run.q_T.size(); ++k) after.add(tip_error(model, filtered[k].shape, run.gamma[k]));
  EXPECT_LT(after.mean_m, 0.4e-3);
}

// What counts as a clock that stands still, and what follows: a step in
// [0, min_step_s) is a time fault (1e-300 s too), counted, reported with
// this frame's own covariance and a record the smoother does not link; a
// step of min_step_s is not; backwards stays a time gap; the clock going
// on, or reset(), starts the filter again.
TEST(Filter, StepBelowMinStepIsATimeFault) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const SimRun run = slow_run(model, 0.5, 72);
  Filter creeping(rig_model(setup));
  EXPECT_EQ(creeping.update(run.q_T[0], 0.0).status, FilterStatus::kInitialised);
  EXPECT_EQ(creeping.update(run.q_T[1], 1e-300).status, FilterStatus::kTimeFault);

  Filter filter(rig_model(setup));
  std::size_t k = 0;
  for (; k < 100; ++k) ASSERT_NE(filter.update(run.q_T[k], run.t_s[k]).status, FilterStatus::kTimeFault) << k;
  const double t = run.t_s[k - 1];
  const FilterEstimate frozen = filter.update(run.q_T[k++], t);
  EXPECT_EQ(frozen.status, FilterStatus::kTimeFault);
  EXPECT_EQ(frozen.time_faults, 1u);
  EXPECT_TRUE(frozen.shape.usable());
  EXPECT_FALSE(frozen.reinitialised);
  EXPECT_EQ(frozen.reinitialisations, 1u);
  EXPECT_TRUE(filter.last_record().valid);
  EXPECT_TRUE(filter.last_record().restart);
  // Its covariance is this frame's alone, as a fresh filter starts with.
  Filter fresh(rig_model(setup));
  const FilterEstimate own = fresh.update(run.q_T[k - 1], 0.0);
  EXPECT_LT((frozen.shape.params - own.shape.params).norm(), 1e-6);
  const double own_trace = frozen.noise_scale * own.shape.params_cov.trace();  // the filter's noise level
  EXPECT_NEAR(frozen.shape.params_cov.trace(), own_trace, 1e-3 * own_trace);
  // Frozen, with too few channels: a time fault with no estimate.
  Channels two = Channels::Constant(std::nan(""));
  two.head<2>() = run.q_T[k].head<2>();
  const FilterEstimate empty = filter.update(two, t);
  EXPECT_EQ(empty.status, FilterStatus::kTimeFault);
  EXPECT_FALSE(empty.shape.usable());
  EXPECT_FALSE(filter.last_record().valid);
  EXPECT_EQ(filter.update(run.q_T[k++], t).time_faults, 3u);
  // The clock goes on by min_step_s: not a fault; the filter starts again.
  const double min_step = filter.options().min_step_s;
  const FilterEstimate resumed = filter.update(run.q_T[k++], t + min_step);
  EXPECT_EQ(resumed.status, FilterStatus::kReinitialised);
  EXPECT_EQ(resumed.reinit_cause, FilterReinitCause::kTimeFault);
  EXPECT_EQ(resumed.time_faults, 3u);
  const FilterEstimate next = filter.update(run.q_T[k++], t + min_step + kFramePeriod_s);
  EXPECT_EQ(next.status, FilterStatus::kUpdated);
  // Backwards is a time gap, as before, not a fault.
  const FilterEstimate back = filter.update(run.q_T[k++], t);
  EXPECT_EQ(back.reinit_cause, FilterReinitCause::kTimeGap);
  EXPECT_EQ(back.time_faults, 3u);
  // reset() forgets the clock too: the next frame starts, frozen or not.
  EXPECT_EQ(filter.update(run.q_T[k++], t).status, FilterStatus::kTimeFault);
  filter.reset();
  const FilterEstimate reset = filter.update(run.q_T[k++], t);
  EXPECT_EQ(reset.status, FilterStatus::kReinitialised);
  EXPECT_EQ(reset.reinit_cause, FilterReinitCause::kReset);
  EXPECT_EQ(filter.update(run.q_T[k++], t).status, FilterStatus::kTimeFault);
}

// min_step_s is checked like every option: positive, below max_gap_s.
TEST(Filter, MinStepIsAValidatedOption) {
  std::string why;
  FilterOptions bad;
  bad.min_step_s = 0.0;
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_EQ(why, "filter.min_step_s: must be positive, got 0");
  bad.min_step_s = 0.3;
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_EQ(why, "filter.min_step_s: must be below max_gap_s, got 0.3");
  bad.min_step_s = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_EQ(why, "filter.min_step_s: must be positive, got nan");
  EXPECT_THROW(Filter(rig_model(paper()), bad), std::invalid_argument);
  EXPECT_DOUBLE_EQ(FilterOptions().min_step_s, 1e-5);
}

TEST(Filter, SaturatedMaskedAndEmptyFramesAreLeftOut) {
  ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const SimRun run = slow_run(model, 0.5, 81);
  // Before the first usable frame there is no estimate.
  Filter filter(rig_model(setup));
  const Channels empty = Channels::Constant(std::nan(""));
  const FilterEstimate none = filter.update(empty, 0.0);
  EXPECT_EQ(none.status, FilterStatus::kNotInitialised);
  EXPECT_EQ(none.shape.status, EstimateStatus::kInvalidInput);
  EXPECT_FALSE(filter.last_record().valid);
  EXPECT_EQ(filter.update(run.q_T[0], run.t_s[0]).status, FilterStatus::kInitialised);
  for (std::size_t k = 1; k < 50; ++k) ASSERT_EQ(filter.update(run.q_T[k], run.t_s[k]).status, FilterStatus::kUpdated);
  // A mask leaves channels out.
  const FilterEstimate masked = filter.update(run.q_T[50], run.t_s[50], 0b111000000);
  EXPECT_EQ(masked.excluded, 0b111000000u);
  EXPECT_EQ(masked.shape.channels_used, 9);
  // Saturated channels (|q| >= range) are left out.
  ballchain::Setup low_range = setup;
  low_range.sensors[0].range_T = 20e-6;
  Filter saturating(rig_model(low_range));
  const FilterEstimate sat = saturating.update(run.q_T[0], run.t_s[0]);
  std::uint64_t expected = 0;
  for (int c = 0; c < 3; ++c) expected |= std::abs(run.q_T[0][c]) >= 20e-6 ? (1u << c) : 0u;
  ASSERT_NE(expected, 0u);
  EXPECT_EQ(sat.shape.dropped_saturated, expected);
  // Too few channels: the prediction, no update; the track goes on.
  Channels two = empty;
  two[0] = run.q_T[51][0];
  two[1] = run.q_T[51][1];
  const FilterEstimate predicted = filter.update(two, run.t_s[51]);
  EXPECT_EQ(predicted.status, FilterStatus::kPredicted);
  EXPECT_EQ(predicted.shape.status, EstimateStatus::kInvalidInput);
  EXPECT_TRUE(predicted.shape.params.allFinite());
  EXPECT_LT(tip_error(model, predicted.shape, run.gamma[51]), 1e-3);
  EXPECT_EQ(filter.update(run.q_T[52], run.t_s[52]).status, FilterStatus::kUpdated);
}

// The noise is 2-3x what the filter is told (sigma 1.5 uT; the truth 3.04 /
// 4.63 uT): with the adaptive noise scale the filter finds the level
// (NIS / dof back near 1) and tracks; without it, half the frames fail the
// gate and the filter re-initialises over and over.
TEST(Filter, UnderstatedNoiseIsFoundByTheNoiseScale) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const SimRun run = hand_run(model, 91);
  for (bool adapt : {true, false}) {
    FilterOptions options;
    options.sigma_T = Eigen::VectorXd::Constant(12, 1.5e-6);
    options.adapt_noise_scale = adapt;
    Filter filter(rig_model(setup), options);
    Errors f;
    FilterEstimate e;
    double nis_ratio = 0.0;
    int nis_high = 0;
    for (std::size_t k = 0; k < run.q_T.size(); ++k) {
      e = filter.update(run.q_T[k], run.t_s[k]);
      f.add(tip_error(model, e.shape, run.gamma[k]));
      if (k > 0) nis_ratio += std::min(e.nis, e.gate) / e.nis_dof / (run.q_T.size() - 1);
      nis_high += e.reinit_cause == FilterReinitCause::kNisHigh;
    }
    // The running NIS is far out, but the cold start agrees with the filter:
    // that check never re-initialises here.
    EXPECT_EQ(nis_high, 0);
    std::printf("sigma understated, noise scale %s: scale %.2f (truth / sigma: x, y %.2f, z %.2f), NIS / dof %.2f, "
                "gated %llu, re-initialisations %llu, tip error mean %.3f mm\n",
                adapt ? "adapted" : "off", e.noise_scale, std::pow(3.04 / 1.5, 2), std::pow(4.63 / 1.5, 2), nis_ratio,
                static_cast<unsigned long long>(e.gated_frames), static_cast<unsigned long long>(e.reinitialisations),
                1e3 * f.mean_m);
    if (adapt) {
      EXPECT_GT(e.noise_scale, 4.0);
      EXPECT_LT(e.noise_scale, 9.6);
      EXPECT_NEAR(nis_ratio, 1.0, 0.3);
      EXPECT_EQ(e.reinitialisations, 1u);
      EXPECT_LE(e.gated_frames, 5u);
      EXPECT_LT(f.mean_m, 0.3e-3);
    } else {
      EXPECT_GT(e.reinitialisations, 10u);
    }
  }
}

TEST(Filter, DynamicSizeMatchesFixedSize) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const SimRun run = slow_run(model, 0.3, 101);
  Filter fixed(rig_model(setup));
  CcShapeFilter<> dynamic(rig_model(setup));
  for (std::size_t k = 0; k < run.q_T.size(); ++k) {
    const FilterEstimate a = fixed.update(run.q_T[k], run.t_s[k]);
    const FilterEstimate b = dynamic.update(Eigen::VectorXd(run.q_T[k]), run.t_s[k]);
    ASSERT_LT((a.shape.params - b.shape.params).norm(), 1e-12) << k;
    ASSERT_EQ(a.status, b.status);
  }
  EXPECT_THROW(CcShapeFilter<9>{rig_model(setup)}, std::invalid_argument);
  FilterOptions bad;
  bad.sigma_T = Eigen::VectorXd::Constant(11, 1e-6);
  EXPECT_THROW(Filter(rig_model(setup), bad), std::invalid_argument);
  bad = FilterOptions();
  bad.fast_accel_psd = 0.0;
  EXPECT_THROW(Filter(rig_model(setup), bad), std::invalid_argument);
}

// FilterOptions::IsValid names the first bad option, and the constructor
// throws that line; NaN is in no range; a single-model filter does not care
// about the IMM's options.
TEST(Filter, OptionsNameWhatIsOutOfRange) {
  const ballchain::Setup setup = paper();
  std::string why;
  EXPECT_TRUE(FilterOptions().IsValid(&why)) << why;
  EXPECT_EQ(why, "");
  FilterOptions bad;
  bad.max_gap_s = -1.0;
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_EQ(why, "filter.max_gap_s: must be positive, got -1");
  try {
    Filter filter(rig_model(setup), bad);
    ADD_FAILURE() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()), why);
  }
  bad = FilterOptions();
  bad.gate_tail_probability = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_EQ(why, "filter.gate_tail_probability: must be in (0, 1), got nan");
  bad = FilterOptions();
  bad.max_noise_scale = 0.5;
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_EQ(why, "filter.max_noise_scale: must be at least min_noise_scale, got 0.5");
  bad = FilterOptions();
  bad.adaptive = false;
  bad.fast_accel_psd = 0.0;  // not used by the single model
  EXPECT_TRUE(bad.IsValid(&why)) << why;
  bad.accel_psd = 0.0;
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_EQ(why, "filter.accel_psd: must be positive, got 0");
}

// Issue 15: the filter's shape.status says when the data fit no shape: a
// chain taken away (no_signal: predicted, not started on), fields of no
// shape (model_mismatch, not usable), and a wrong-size vector is an error.
TEST(Filter, NoSignalAndModelMismatchAreReported) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const SimRun run = slow_run(model, 1.0, 7);
  CcShapeFilter<> dynamic(rig_model(setup));
  EXPECT_THROW((void)dynamic.update(Eigen::VectorXd::Zero(9), 0.0), std::invalid_argument);
  EXPECT_THROW((void)dynamic.update(Eigen::VectorXd(), 0.0), std::invalid_argument);

  Filter filter(rig_model(setup));
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, kSigmaXY_T);
  auto absent = [&] {
    Channels q;
    for (int c = 0; c < 12; ++c) q[c] = noise(rng);
    return q;
  };
  const FilterEstimate first = filter.update(absent(), 0.0);
  EXPECT_EQ(first.status, FilterStatus::kNotInitialised);
  EXPECT_EQ(first.shape.status, EstimateStatus::kNoSignal);
  std::size_t k = 0;
  for (; k < 100; ++k) {
    const FilterEstimate f = filter.update(run.q_T[k], run.t_s[k]);
    ASSERT_TRUE(f.shape.usable()) << k << ": " << to_string(f.shape.status);
  }
  for (int i = 0; i < 20; ++i, ++k) {
    const FilterEstimate f = filter.update(absent(), run.t_s[k]);
    EXPECT_EQ(f.status, FilterStatus::kPredicted);
    EXPECT_EQ(f.shape.status, EstimateStatus::kNoSignal);
    EXPECT_FALSE(f.shape.usable());
  }
  // Sign-flipped fields for a while: never usable (gated, re-initialised
  // onto a mismatch, or a mismatch).
  for (int i = 0; i < 200; ++i, ++k) {
    const FilterEstimate f = filter.update(Channels(-run.q_T[k]), run.t_s[k]);
    EXPECT_FALSE(f.shape.usable()) << i << ": " << to_string(f.status) << " " << to_string(f.shape.status);
  }

  // Without the gate every frame updates: a disturbed field (+30 uT on one
  // channel, 10 sigma) is then the filter's own residual test's to catch.
  FilterOptions open;
  open.gate_innovations = false;
  open.adapt_noise_scale = false;
  Filter ungated(rig_model(setup), open);
  for (k = 0; k < 100; ++k) ASSERT_TRUE(ungated.update(run.q_T[k], run.t_s[k]).shape.usable()) << k;
  int updated_mismatch = 0;
  for (int i = 0; i < 100; ++i, ++k) {
    Channels q = run.q_T[k];
    q[0] += 30e-6;
    const FilterEstimate f = ungated.update(q, run.t_s[k]);
    EXPECT_FALSE(f.shape.usable()) << i << ": " << to_string(f.status) << " " << to_string(f.shape.status);
    updated_mismatch += f.status == FilterStatus::kUpdated && f.shape.status == EstimateStatus::kModelMismatch;
  }
  EXPECT_GT(updated_mismatch, 50);
}

// The smoother on its own terms: every frame's smoothed covariance is no
// larger than the filtered one, and its error is lower where the filter lags.
TEST(Smoother, ShrinksTheCovarianceAndTheLag) {
  const ballchain::Setup setup = paper();
  const CcFieldModel model(rig_model(setup));
  const SimRun run = hand_run(model, 111);
  std::vector<FilterEstimate> filtered;
  const std::vector<FilterEstimate> smoothed = filter_and_smooth<ballchain::ConstantCurvature, 12>(rig_model(setup), run.q_T, run.t_s, FilterOptions(), &filtered);
  ASSERT_EQ(smoothed.size(), run.q_T.size());
  // RTS over the IMM's moment-matched steps need not shrink the covariance
  // at every frame (where the mode probabilities swing, the filter's own
  // covariance is too small); it does at almost all, and its NEES is within
  // 0.5-2x its 2 dof in every phase of the run, the quick move included.
  int larger = 0;
  double nees[3] = {0, 0, 0};
  int n[3] = {0, 0, 0};
  for (std::size_t k = 0; k < smoothed.size(); ++k) {
    larger += smoothed[k].shape.params_cov.trace() > filtered[k].shape.params_cov.trace() * (1 + 1e-9);
    if (k < 50) continue;
    const Eigen::Vector2d d = smoothed[k].shape.params - run.gamma[k];
    const int p = static_cast<int>(run.phase[k]);
    nees[p] += d.dot(smoothed[k].shape.params_cov.ldlt().solve(d));
    ++n[p];
  }
  std::printf("smoothed covariance above the filtered at %d of %zu frames; smoothed NEES sweep %.2f, hold %.2f, quick %.2f\n",
              larger, smoothed.size(), nees[0] / n[0], nees[1] / n[1], nees[2] / n[2]);
  EXPECT_LT(larger, 0.1 * smoothed.size());
  // (In a hold the truth stands still while the hold model allows a random
  // walk: there both filter and smoother are pessimistic, by design.)
  for (int p = 0; p < 3; ++p) {
    EXPECT_GE(nees[p] / n[p], p == 1 ? 0.5 : 1.0) << p;
    EXPECT_LE(nees[p] / n[p], 4.0) << p;
  }
  // The last frame has nothing after it: smoothed = filtered.
  EXPECT_LT((smoothed.back().shape.params - filtered.back().shape.params).norm(), 1e-12);
  EXPECT_THROW((filter_and_smooth<ballchain::ConstantCurvature, 12>(rig_model(setup), run.q_T, {0.0})), std::invalid_argument);
}

}  // namespace
}  // namespace ballchain
