// SPDX-License-Identifier: BSD-3-Clause
// `ballchain_analyze estimate --filter / --smooth` as a real process: the rows
// of a field CSV as consecutive frames (t_s column or --rate-hz), a slow
// sweep in Config I at the datasheet noise. Expectations from the simulated
// truth: the filter's mean tip error well below the per-frame estimate's,
// the smoother's below the filter's, the gamma rate that of the sweep.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "analyze_cli_runner.hpp"
#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/setup.hpp"

namespace ballchain {
namespace {

using ballchain::testing::run_analyze;

const std::string kConfigI = BALLCHAIN_CALIB_DIR "/paper_config_I.yaml";
constexpr double kRateHz = 492.0;
constexpr int kFrames = 400;
// The sweep: phi turns at 0.5 rad/s at psi 60 deg.
constexpr double kPhiRate = 0.5, kPsi = kPi / 3;

Eigen::Vector2d truth_gamma(double t) { return gamma_from_phi_psi(0.3 + kPhiRate * t, kPsi); }

// Writes the sweep with datasheet noise (default settings), with or without
// t_s; the rows' t_s advance by time_step_s (the true frame period by default).
std::string write_sweep(const std::string& name, bool with_time, double time_step_s = 1.0 / kRateHz) {
  const Setup setup = load_setup(kConfigI);
  const CcFieldModel model(rig_model(setup));
  const SensorNoise noise = default_sensor_noise_T();
  std::mt19937 rng(7);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<FieldSample> samples;
  for (int k = 0; k < kFrames; ++k) {
    const double t = k / kRateHz;
    FieldSample s;
    s.field_T = model.field_T(truth_gamma(t));
    for (Eigen::Index i = 0; i < s.field_T.size(); ++i)
      s.field_T[i] += (i % 3 == 2 ? noise.sigma_z_T : noise.sigma_xy_T) * n01(rng);
    s.phi_deg = phi_from_gamma(truth_gamma(t)) * kDegPerRad;
    s.psi_deg = kPsi * kDegPerRad;
    if (with_time) s.t_s = k * time_step_s;
    samples.push_back(s);
  }
  const std::string path = ballchain::testing::temp_path(name);
  write_field_csv(path, samples, setup.num_sensors());
  return path;
}

std::vector<nlohmann::json> rows_of(const std::string& out) {
  std::vector<nlohmann::json> rows;
  std::istringstream lines(out);
  for (std::string line; std::getline(lines, line);) rows.push_back(nlohmann::json::parse(line));
  return rows;
}

// Mean tip error over the rows after the first 50 (the filter's start).
double mean_tip_error(const std::vector<nlohmann::json>& rows) {
  double sum = 0.0;
  int n = 0;
  for (std::size_t k = 50; k < rows.size(); ++k, ++n) sum += rows[k]["tip_error_m"].get<double>();
  return sum / n;
}

TEST(AnalyzeFilterCli, FilterAndSmootherBeatThePerFrameEstimateOnATimedSweep) {
  const std::string path = write_sweep("sweep_timed.csv", true);
  const auto track = run_analyze("estimate --track --setup " + kConfigI + " --data " + path);
  const auto filter = run_analyze("estimate --filter --setup " + kConfigI + " --data " + path);
  const auto smooth = run_analyze("estimate --smooth --setup " + kConfigI + " --data " + path);
  ASSERT_EQ(track.code, 0) << track.err;
  ASSERT_EQ(filter.code, 0) << filter.err;
  ASSERT_EQ(smooth.code, 0) << smooth.err;
  const auto t_rows = rows_of(track.out), f_rows = rows_of(filter.out), s_rows = rows_of(smooth.out);
  ASSERT_EQ(t_rows.size(), static_cast<std::size_t>(kFrames));
  ASSERT_EQ(f_rows.size(), static_cast<std::size_t>(kFrames));
  ASSERT_EQ(s_rows.size(), static_cast<std::size_t>(kFrames));
  const double e_track = mean_tip_error(t_rows), e_filter = mean_tip_error(f_rows), e_smooth = mean_tip_error(s_rows);
  std::printf("[ measured ] mean tip error: per frame %.3f mm, filter %.3f mm, smoother %.3f mm\n", e_track * 1e3,
              e_filter * 1e3, e_smooth * 1e3);
  EXPECT_LT(e_filter, 0.5 * e_track);
  EXPECT_LT(e_smooth, e_filter);
  // The rows keep their time and carry the gamma rate of the sweep.
  const nlohmann::json& last = f_rows.back();
  EXPECT_NEAR(last["t_s"].get<double>(), (kFrames - 1) / kRateHz, 1e-12);
  ASSERT_TRUE(last.contains("gamma_rate"));
  // Mean over the second half against the truth's rate at its middle (the
  // sweep turns slowly: the rate is nearly constant there).
  Eigen::Vector2d rate = Eigen::Vector2d::Zero();
  for (int k = kFrames / 2; k < kFrames; ++k)
    rate += Eigen::Vector2d(f_rows[k]["gamma_rate"][0].get<double>(), f_rows[k]["gamma_rate"][1].get<double>());
  rate /= kFrames / 2;
  const double t_mid = 0.75 * kFrames / kRateHz;
  const Eigen::Vector2d rate_truth = (truth_gamma(t_mid + 1e-4) - truth_gamma(t_mid - 1e-4)) / 2e-4;
  EXPECT_LT((rate - rate_truth).norm(), 0.2 * rate_truth.norm()) << rate.transpose() << " vs " << rate_truth.transpose();
  EXPECT_EQ(last["filter_status"].get<std::string>(), "updated");
  std::remove(path.c_str());
}

TEST(AnalyzeFilterCli, WithoutATimeColumnRateHzGivesTheTimes) {
  const std::string timed = write_sweep("sweep_t.csv", true), untimed = write_sweep("sweep_u.csv", false);
  const auto a = run_analyze("estimate --filter --setup " + kConfigI + " --data " + timed);
  const auto b = run_analyze("estimate --filter --rate-hz 492 --setup " + kConfigI + " --data " + untimed);
  const auto c = run_analyze("estimate --filter --setup " + kConfigI + " --data " + untimed);  // 340 Hz default
  ASSERT_EQ(a.code, 0) << a.err;
  ASSERT_EQ(b.code, 0) << b.err;
  ASSERT_EQ(c.code, 0) << c.err;
  const auto ra = rows_of(a.out), rb = rows_of(b.out), rc = rows_of(c.out);
  ASSERT_EQ(ra.size(), rb.size());
  // Same times, same frames: the same rates; the wrong (default) rate gives
  // another one (the sweep looks 492/340 times slower).
  EXPECT_NEAR(ra.back()["gamma_rate"][0].get<double>(), rb.back()["gamma_rate"][0].get<double>(), 1e-9);
  EXPECT_GT(std::abs(ra.back()["gamma_rate"][0].get<double>() - rc.back()["gamma_rate"][0].get<double>()), 1e-3);
  EXPECT_FALSE(rb.back().contains("t_s"));
  std::remove(timed.c_str());
  std::remove(untimed.c_str());
}

// A clock that barely advances (t_s + 1e-300 s a row: a board timer that
// stopped, a recording whose times lost their resolution) is a time fault:
// after the first row, every row says so and carries its own per-frame
// estimate; the rows reported converged stay within 3 sigma of their own
// tip_std_m (a consistent estimator: ~0.3 % beyond). Filter and smoother.
TEST(AnalyzeFilterCli, FrozenClockRowsAreTimeFaultsAndHonest) {
  const std::string path = write_sweep("sweep_frozen.csv", true, 1e-300);
  for (const char* mode : {"--filter", "--smooth"}) {
    const auto r = run_analyze(std::string("estimate ") + mode + " --setup " + kConfigI + " --data " + path);
    ASSERT_EQ(r.code, 0) << r.err;
    const auto rows = rows_of(r.out);
    ASSERT_EQ(rows.size(), static_cast<std::size_t>(kFrames));
    int converged = 0, beyond = 0, faults = 0;
    double error_sum = 0.0;
    for (const nlohmann::json& row : rows) {
      faults += row["filter_status"].get<std::string>() == "time_fault";
      if (row["status"].get<std::string>() != "converged") continue;
      ++converged;
      const double error = row["tip_error_m"].get<double>();
      error_sum += error;
      beyond += error > 3.0 * row["tip_std_m"].get<double>();
    }
    std::printf("[ measured ] %s, t_s + 1e-300 s a row: %d of %d rows time faults, %d converged, mean tip error %.3f mm, "
                "%d beyond 3 sigma\n",
                mode, faults, kFrames, converged, 1e3 * error_sum / std::max(converged, 1), beyond);
    EXPECT_EQ(faults, kFrames - 1) << mode;
    EXPECT_EQ(rows.front()["filter_status"].get<std::string>(), "initialised") << mode;
    EXPECT_GT(converged, kFrames / 2) << mode;
    EXPECT_LE(beyond, 0.03 * converged) << mode;
  }
  std::remove(path.c_str());
}

TEST(AnalyzeFilterCli, FilterExcludesTrackAndSmooth) {
  const auto r = run_analyze("estimate --filter --track --setup " + kConfigI + " --data /dev/null");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.err.find("excludes"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace ballchain
