// SPDX-License-Identifier: BSD-3-Clause
// ballchain_analyze observability, sensitivity, experiment, tare, calibrate:
// the docs/design.md section 7 contract (JSON lines, --csv, exit codes, one-line
// errors naming the file, no partial output files) end to end.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <utility>
#include <tuple>
#include <sys/wait.h>
#include <unistd.h>

#include "ballchain/analysis.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "analyze_cli_runner.hpp"

namespace ballchain {
namespace {

constexpr double kDeg = kRadPerDeg;
const std::string kConfigI = BALLCHAIN_CALIB_DIR "/paper_config_I.yaml";

using ballchain::testing::CliRun;
using ballchain::testing::temp_path;
CliRun run(const std::string& args) { return ballchain::testing::run_analyze(args); }

std::vector<nlohmann::json> lines(const std::string& text) {
  std::vector<nlohmann::json> out;
  std::stringstream s(text);
  std::string line;
  while (std::getline(s, line)) {
    if (!line.empty()) out.push_back(nlohmann::json::parse(line));
  }
  return out;
}

bool exists(const std::string& path) { return std::ifstream(path).good(); }

TEST(ObservabilityCli, OneObjectPerGridPointBothEndsIncluded) {
  const CliRun r = run("observability --setup " + kConfigI + " --phi-step-deg 90 --psi-step-deg 90");
  ASSERT_EQ(r.code, 0) << r.err;
  const auto rows = lines(r.out);
  ASSERT_EQ(rows.size(), 5u * 3u);
  EXPECT_EQ(rows[0]["phi_deg"], -180.0);
  EXPECT_EQ(rows[4]["phi_deg"], 180.0);
  EXPECT_EQ(rows[14]["psi_deg"], 180.0);
  EXPECT_GT(rows[0]["chi_pct"].get<double>(), 99.0);
  const CliRun csv = run("observability --setup " + kConfigI + " --phi-step-deg 90 --psi-step-deg 90 --csv");
  EXPECT_EQ(csv.out.substr(0, csv.out.find('\n')), "phi_deg,psi_deg,chi_pct");
  EXPECT_EQ(run("observability --setup " + kConfigI + " --phi-step-deg -1").code, 2);
  const CliRun missing = run("observability --setup /nonexistent.yaml");
  EXPECT_EQ(missing.code, 2);
  EXPECT_NE(missing.err.find("/nonexistent.yaml"), std::string::npos);
}

TEST(SensitivityCli, ThePapersTableReproducibleWithSeedAndProgressOnStderr) {
  const std::string args = "sensitivity --setup " + kConfigI + " --noise-pct 0,5 --samples 5 --seed 3";
  const CliRun a = run(args), b = run(args);
  ASSERT_EQ(a.code, 0) << a.err;
  EXPECT_EQ(a.out, b.out);
  const auto rows = lines(a.out);
  ASSERT_EQ(rows.size(), 3u * 13u * 2u);
  for (const char* key : {"phi_deg", "psi_deg", "noise_pct", "max_tip_error_pct", "mean_tip_error_pct"}) {
    EXPECT_TRUE(rows[0].contains(key)) << key;
  }
  EXPECT_LT(rows[0]["max_tip_error_pct"].get<double>(), 1e-5);  // 0 % noise
  EXPECT_NE(a.err.find("39/39"), std::string::npos);
  EXPECT_NE(run(args.substr(0, args.size() - 1) + "4").out, a.out);
}

TEST(ExperimentCli, PlanesForBothMethods) {
  const CliRun r = run("experiment --setup " + kConfigI + " --rigs 1 --samples 2 --no-sources --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  const auto rows = lines(r.out);
  ASSERT_EQ(rows.size(), 4u + 2u + 1u);  // planes, moves, the stream
  EXPECT_EQ(rows[0]["method"], "paper");
  EXPECT_EQ(rows[3]["method"], "ballchain");
  EXPECT_EQ(rows[1]["plane_deg"], 90.0);
  EXPECT_EQ(rows[4]["record"], "moves");
  EXPECT_EQ(rows[6]["record"], "stream");
  // The firmware default (OSR 0, DIG_FILT 2): 1 / 2033 us, 3.04 / 4.63 uT.
  EXPECT_NEAR(rows[6]["frame_rate_hz"].get<double>(), 1e6 / 2033.0, 1e-9);
  EXPECT_NEAR(rows[6]["noise_xy_uT"].get<double>(), 3.04, 1e-12);
  EXPECT_NEAR(rows[6]["noise_z_uT"].get<double>(), 4.63, 1e-12);
  EXPECT_GT(rows[0]["mean_tip_error_mm"].get<double>(), 0.0);
  EXPECT_GT(rows[0]["filtered_mean_tip_error_mm"].get<double>(), 0.0);
  EXPECT_GT(rows[0]["smoothed_mean_tip_error_mm"].get<double>(), 0.0);
}

// Frames from a rig with a background and weak magnets, written as CSV.
struct Data {
  std::string tare_csv = temp_path("tare.csv"), calib_csv = temp_path("calib.csv");
  Data() {
    const ballchain::Setup nominal = load_setup(kConfigI);
    ballchain::Setup truth = nominal;
    for (double& mu : truth.chain.moment_Am2) mu *= 0.92;
    truth.world_T_base.translation() += Eigen::Vector3d(1e-3, -2e-3, 2e-3);
    for (int j = 0; j < 4; ++j) truth.sensors[j].offset_T = Eigen::Vector3d(20e-6, -5e-6 * j, 40e-6);
    const SimulatedRig rig(truth, RigErrorModel());
    std::mt19937_64 rng(1);
    std::vector<FieldSample> empty, labelled;
    for (int i = 0; i < 50; ++i) empty.push_back({std::nullopt, std::nullopt, rig.empty_frame(rng), 0, std::nullopt});
    for (const Eigen::Vector2d& deg : paper_experiment_grid_deg()) {
      for (int s = 0; s < 3; ++s) {
        labelled.push_back(
            {deg[0], deg[1], rig.frame(gamma_from_phi_psi(deg[0] * kDeg, deg[1] * kDeg), rng), 0, std::nullopt});
      }
    }
    write_field_csv(tare_csv, empty, 4);
    write_field_csv(calib_csv, labelled, 4);
  }
  ~Data() {
    std::remove(tare_csv.c_str());
    std::remove(calib_csv.c_str());
  }
  Data(const Data&) = delete;
  Data& operator=(const Data&) = delete;
};

TEST(TareCli, WritesASetupWithTheOffsetsAndReportsThem) {
  const Data d;
  const std::string out = temp_path("tared.yaml");
  const CliRun r = run("tare --setup " + kConfigI + " --data " + d.tare_csv + " --out " + out);
  ASSERT_EQ(r.code, 0) << r.err;
  const auto rows = lines(r.out);
  ASSERT_EQ(rows.size(), 5u);
  EXPECT_EQ(rows[0]["sensor"], "s0");
  EXPECT_GT(rows[4]["residual_rms_before_T"].get<double>(), rows[4]["residual_rms_after_T"].get<double>());
  const ballchain::Setup tared = load_setup(out);
  EXPECT_NEAR(tared.sensors[0].offset_T.z(), 40e-6, 1e-6);
  // The measured noise: the rig reads at the datasheet's 3.04 / 4.63 uT
  // (firmware default); the std of 50 readings scatters by sigma / sqrt(98).
  for (int j = 0; j < 4; ++j) {
    ASSERT_TRUE(tared.sensors[j].noise_T.has_value()) << j;
    for (int a = 0; a < 3; ++a) {
      const double sigma = a == 2 ? 4.63e-6 : 3.04e-6;
      EXPECT_NEAR((*tared.sensors[j].noise_T)[a], sigma, 4 * sigma / std::sqrt(98.0)) << j << a;
      EXPECT_EQ(rows[j]["noise_T"][a].get<double>(), (*tared.sensors[j].noise_T)[a]);
      EXPECT_DOUBLE_EQ(rows[j]["datasheet_noise_T"][a].get<double>(), sigma);
    }
  }
  // --csv keeps the residual report (on every sensor row: one CSV header).
  const CliRun csv = run("tare --setup " + kConfigI + " --data " + d.tare_csv + " --out " + out + " --csv");
  ASSERT_EQ(csv.code, 0) << csv.err;
  const std::string header = csv.out.substr(0, csv.out.find('\n'));
  EXPECT_NE(header.find("residual_rms_before_T"), std::string::npos) << header;
  EXPECT_NE(header.find("residual_rms_after_T"), std::string::npos) << header;
  EXPECT_EQ(std::count(csv.out.begin(), csv.out.end(), '\n'), 1 + 4);
  std::remove(out.c_str());

  // A labelled row is not a frame with the chain absent: exit 2, the error
  // names the file and its line (comments and blank lines count), no file.
  const std::string mixed_csv = temp_path("mixed.csv");
  {
    std::ifstream in(d.tare_csv);
    std::vector<std::string> rows;
    for (std::string line; std::getline(in, line);) rows.push_back(line);
    ASSERT_EQ(rows[3].substr(0, 2), ",,");
    std::ofstream f(mixed_csv);
    f << rows[0] << "\n# chain absent\n\n" << rows[1] << "\n" << rows[2] << "\n0,30" << rows[3].substr(1) << "\n";
  }
  const std::string bad = temp_path("bad_tare.yaml");
  const CliRun refused = run("tare --setup " + kConfigI + " --data " + mixed_csv + " --out " + bad);
  EXPECT_EQ(refused.code, 2);
  EXPECT_NE(refused.err.find(mixed_csv + ": line 6: labelled"), std::string::npos) << refused.err;
  EXPECT_TRUE(refused.out.empty()) << refused.out;
  EXPECT_FALSE(exists(bad));
  EXPECT_FALSE(exists(bad + ".tmp"));
  std::remove(mixed_csv.c_str());

  // An output that cannot be written is a runtime failure: exit 1, one line.
  const std::string unwritable = temp_path("no_such_dir") + "/tared.yaml";
  const CliRun failed = run("tare --setup " + kConfigI + " --data " + d.tare_csv + " --out " + unwritable);
  EXPECT_EQ(failed.code, 1) << failed.err;
  EXPECT_NE(failed.err.find(unwritable), std::string::npos) << failed.err;
  EXPECT_EQ(std::count(failed.err.begin(), failed.err.end(), '\n'), 1) << failed.err;
  EXPECT_TRUE(failed.out.empty()) << failed.out;
}

TEST(CalibrateCli, FitsEverythingByDefaultAndRefusesOneShape) {
  const Data d;
  const std::string out = temp_path("calibrated.yaml");
  const CliRun r = run("calibrate --setup " + kConfigI + " --data " + d.calib_csv + " --out " + out);
  ASSERT_EQ(r.code, 0) << r.err;
  const auto rows = lines(r.out);
  ASSERT_EQ(rows.size(), 1u + 12u + 6u + 1u);
  EXPECT_EQ(rows[0]["parameter"], "moment_scale");
  EXPECT_NEAR(rows[0]["value"].get<double>(), 0.92, 4 * rows[0]["std"].get<double>());
  const auto& summary = rows.back();
  EXPECT_EQ(summary["frames"], 105);
  EXPECT_FALSE(summary.contains("region_gains"));  // not by default (docs/accuracy.md)
  EXPECT_GT(summary["residual_rms_before_T"].get<double>(), 3 * summary["residual_rms_after_T"].get<double>());
  const ballchain::Setup calibrated = load_setup(out);  // --setup accepts it
  EXPECT_TRUE(calibrated.region_gains.empty());
  EXPECT_NEAR(calibrated.world_T_base.translation().z(), 0.152, 0.5e-3);
  std::remove(out.c_str());
  // --region-gains: the paper's table (25 distinct shapes) on top.
  const CliRun with_gains =
      run("calibrate --setup " + kConfigI + " --data " + d.calib_csv + " --out " + out + " --region-gains");
  ASSERT_EQ(with_gains.code, 0) << with_gains.err;
  EXPECT_EQ(lines(with_gains.out).back()["region_gains"], 25);
  EXPECT_EQ(load_setup(out).region_gains.size(), 25u);
  std::remove(out.c_str());

  // Only the gains (the paper's calibration), from the estimate command's view.
  const std::string gains = temp_path("gains.yaml");
  ASSERT_EQ(run("calibrate --setup " + kConfigI + " --data " + d.calib_csv + " --out " + gains + " --fit gains").code, 0);
  EXPECT_EQ(load_setup(gains).chain.moment_Am2[0], load_setup(kConfigI).chain.moment_Am2[0]);
  EXPECT_EQ(load_setup(gains).region_gains.size(), 25u);
  std::remove(gains.c_str());

  // --csv keeps the residual before and after, on every parameter row.
  const std::string csv_out = temp_path("calibrated_csv.yaml");
  const CliRun csv = run("calibrate --setup " + kConfigI + " --data " + d.calib_csv + " --out " + csv_out + " --csv");
  ASSERT_EQ(csv.code, 0) << csv.err;
  const std::string header = csv.out.substr(0, csv.out.find('\n'));
  EXPECT_EQ(header.rfind("parameter,unit,initial,value,std", 0), 0u) << header;
  EXPECT_NE(header.find("residual_rms_before_T"), std::string::npos) << header;
  EXPECT_NE(header.find("residual_rms_after_T"), std::string::npos) << header;
  EXPECT_EQ(std::count(csv.out.begin(), csv.out.end(), '\n'), 1 + 19);
  std::remove(csv_out.c_str());

  // All frames at one shape: exit 2, a message naming the file, no output.
  const std::string one_csv = temp_path("one_shape.csv");
  {
    std::vector<FieldSample> all = read_field_csv(d.calib_csv, 4);
    std::vector<FieldSample> one(all.begin() + 6, all.begin() + 9);
    write_field_csv(one_csv, one, 4);
  }
  const std::string refused_out = temp_path("refused.yaml");
  const CliRun refused = run("calibrate --setup " + kConfigI + " --data " + one_csv + " --out " + refused_out);
  EXPECT_EQ(refused.code, 2);
  EXPECT_TRUE(refused.out.empty()) << "no parameter records before a failure: " << refused.out;
  EXPECT_NE(refused.err.find(one_csv), std::string::npos) << refused.err;
  EXPECT_NE(refused.err.find("cannot identify"), std::string::npos) << refused.err;
  EXPECT_EQ(std::count(refused.err.begin(), refused.err.end(), '\n'), 1);
  EXPECT_FALSE(exists(refused_out));
  const CliRun unlabelled = run("calibrate --setup " + kConfigI + " --data " + d.tare_csv + " --out " + refused_out);
  EXPECT_EQ(unlabelled.code, 2);
  EXPECT_NE(unlabelled.err.find(d.tare_csv + ": line 2: not labelled"), std::string::npos) << unlabelled.err;
  EXPECT_EQ(run("calibrate --setup " + kConfigI + " --data " + d.calib_csv + " --out " + refused_out + " --fit wings").code, 2);
  EXPECT_FALSE(exists(refused_out));
  // A good fit with an output that cannot be written: exit 1, nothing on
  // stdout (the records are printed only after the file is written).
  const std::string unwritable = temp_path("no_such_dir") + "/calibrated.yaml";
  const CliRun failed = run("calibrate --setup " + kConfigI + " --data " + d.calib_csv + " --out " + unwritable);
  EXPECT_EQ(failed.code, 1) << failed.err;
  EXPECT_NE(failed.err.find(unwritable), std::string::npos) << failed.err;
  EXPECT_EQ(std::count(failed.err.begin(), failed.err.end(), '\n'), 1) << failed.err;
  EXPECT_TRUE(failed.out.empty()) << failed.out;
  std::remove(one_csv.c_str());
  std::remove(d.tare_csv.c_str());
  std::remove(d.calib_csv.c_str());
}

// `settings`: one object per allowed (OSR, DIG_FILT), then the
// recommendation, which is the row with the lowest filtered mean; --csv has
// the 29 rows with a recommended column.
TEST(SettingsCli, OneObjectPerAllowedSettingThenTheRecommendation) {
  const std::string args = "settings --setup " + kConfigI + " --motion sweep --speed-rad-s 2 --runs 1 --duration-s 1.5";
  const CliRun r = run(args);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.err, "");
  const auto rows = lines(r.out);
  ASSERT_EQ(rows.size(), 29u + 1u);
  double best = 1e9;
  int best_osr = -1, best_dig_filt = -1, recommended = 0;
  for (std::size_t i = 0; i < 29; ++i) {
    const auto& row = rows[i];
    EXPECT_EQ(row["record"], "setting");
    const int osr = row["osr"], dig_filt = row["dig_filt"];
    EXPECT_FALSE((osr == 0 && dig_filt < 2) || (osr == 1 && dig_filt == 0)) << osr << " " << dig_filt;
    const int us = 220 + 360 + 3 * (67 + 64 * (1 << osr) * (2 + (1 << dig_filt))) + 100;
    EXPECT_EQ(row["measurement_time_us"], us);
    EXPECT_DOUBLE_EQ(row["frame_rate_hz"].get<double>(), 1e6 / us);
    for (const char* key : {"sigma_xy_uT", "sigma_z_uT", "per_frame_mean_tip_error_mm", "filtered_mean_tip_error_mm",
                            "filtered_max_tip_error_mm", "current", "recommended"}) {
      EXPECT_TRUE(row.contains(key)) << key;
    }
    EXPECT_EQ(row["current"].get<bool>(), osr == 0 && dig_filt == 2);
    recommended += row["recommended"].get<bool>() ? 1 : 0;
    if (row["filtered_mean_tip_error_mm"].get<double>() < best) {
      best = row["filtered_mean_tip_error_mm"];
      best_osr = osr;
      best_dig_filt = dig_filt;
    }
  }
  EXPECT_EQ(recommended, 1);
  const auto& rec = rows.back();
  EXPECT_EQ(rec["record"], "recommendation");
  EXPECT_EQ(rec["osr"], best_osr);
  EXPECT_EQ(rec["dig_filt"], best_dig_filt);
  EXPECT_EQ(rec["filtered_mean_tip_error_mm"].get<double>(), best);
  EXPECT_EQ(rec["current_osr"], 0);
  EXPECT_EQ(rec["current_dig_filt"], 2);
  EXPECT_EQ(rec["setup_yaml"], "settings: {osr: " + std::to_string(best_osr) + ", dig_filt: " +
                                   std::to_string(best_dig_filt) + "}");
  EXPECT_EQ(run(args).out, r.out);  // seeded

  const CliRun csv = run(args + " --csv");
  ASSERT_EQ(csv.code, 0) << csv.err;
  EXPECT_EQ(csv.out.substr(0, csv.out.find('\n')).rfind("osr,dig_filt,measurement_time_us,frame_rate_hz,", 0), 0u);
  EXPECT_EQ(std::count(csv.out.begin(), csv.out.end(), '\n'), 1 + 29);
  {
    std::stringstream text(csv.out);
    std::string line;
    std::getline(text, line);
    std::vector<std::string> header;
    for (std::stringstream h(line); std::getline(h, line, ',');) header.push_back(line);
    const auto column = std::find(header.begin(), header.end(), "recommended") - header.begin();
    ASSERT_LT(column, static_cast<long>(header.size()));
    int trues = 0, rows_read = 0;
    while (std::getline(text, line)) {
      std::vector<std::string> cells;
      for (std::stringstream c(line); std::getline(c, line, ',');) cells.push_back(line);
      ASSERT_EQ(cells.size(), header.size());
      trues += cells[column] == "true" ? 1 : 0;
      ++rows_read;
    }
    EXPECT_EQ(rows_read, 29);
    EXPECT_EQ(trues, 1);
  }

  for (const std::string& bad : {std::string(" --motion wave"), std::string(" --speed-rad-s 0"), std::string(" --runs 0")}) {
    const CliRun refused = run("settings --setup " + kConfigI + bad);
    EXPECT_EQ(refused.code, 2) << bad;
    EXPECT_TRUE(refused.out.empty()) << bad;
    EXPECT_EQ(std::count(refused.err.begin(), refused.err.end(), '\n'), 1) << refused.err;
  }
  const CliRun missing = run("settings --setup /nonexistent.yaml");
  EXPECT_EQ(missing.code, 2);
  EXPECT_NE(missing.err.find("/nonexistent.yaml"), std::string::npos);
}

// ---------------------------------------------------------------------------
// Issue 15: ranges checked (NaN fails every one), bounded grids, and tare and
// calibrate that refuse garbage unless --force.

// One line on stderr, exit 2, nothing on stdout.
void expect_usage_error(const std::string& args) {
  const CliRun r = run(args);
  EXPECT_EQ(r.code, 2) << args << ": " << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
  EXPECT_TRUE(r.out.empty()) << args << ": " << r.out.substr(0, 200);
}

TEST(RangesCli, NanInfAndOutOfRangeNumbersAreRefused) {
  for (const char* v : {"nan", "inf", "1e308", "-400"}) expect_usage_error("field --setup " + kConfigI + " --phi-deg " + v + " --psi-deg 10");
  for (const char* v : {"nan", "-inf", "1000"}) expect_usage_error("field --setup " + kConfigI + " --phi-deg 0 --psi-deg " + v);
  expect_usage_error("sensitivity --setup " + kConfigI + " --noise-pct nan --samples 1 --quiet");
  expect_usage_error("sensitivity --setup " + kConfigI + " --noise-pct 5,inf --samples 1 --quiet");
  // Grids: an int overflow (1e-9) crashed, 1e-3 built 6e10 points first.
  for (const char* step : {"1e-9", "1e-3", "nan"}) {
    expect_usage_error("observability --setup " + kConfigI + " --phi-step-deg " + step);
    expect_usage_error("observability --setup " + kConfigI + " --psi-step-deg " + step);
  }
  // Labels of 1e308 or psi 1000 are not shapes.
  const std::string csv = temp_path("bad_labels.csv");
  const ballchain::Setup setup = load_setup(kConfigI);
  const CcFieldModel model(rig_model(setup));
  for (const std::pair<double, double>& label : {std::pair<double, double>{1e308, 30.0}, {0.0, 1000.0}, {0.0, -1.0}}) {
    write_field_csv(csv, {{0.0, 30.0, model.field_T(gamma_from_phi_psi(0.0, 30 * kDeg)), 0, std::nullopt},
                          {label.first, label.second, model.field_T(gamma_from_phi_psi(0.0, 30 * kDeg)), 0, std::nullopt}},
                    4);
    expect_usage_error("estimate --setup " + kConfigI + " --data " + csv);
    expect_usage_error("calibrate --setup " + kConfigI + " --data " + csv + " --out " + temp_path("never.yaml"));
  }
  std::remove(csv.c_str());
}

TEST(TareCli, RefusesAChainPresentOrSaturatedTareUnlessForced) {
  const ballchain::Setup setup = load_setup(kConfigI);
  const SimulatedRig rig(setup, RigErrorModel());
  std::mt19937_64 rng(4);
  const std::string csv = temp_path("present.csv"), out = temp_path("present.yaml");
  for (int variant = 0; variant < 3; ++variant) {
    std::vector<FieldSample> frames;
    for (int i = 0; i < 40; ++i) {
      // 0: the chain present and moving; 1: a 60 mT reading; 2: a 1e308 cell.
      Eigen::VectorXd q = variant == 0 ? rig.frame(gamma_from_phi_psi(0.1 * i, 0.5 + 0.02 * i), rng) : rig.empty_frame(rng);
      if (variant == 1 && i == 3) q[4] = 60e-3;
      if (variant == 2 && i == 3) q[4] = 1e308;
      frames.push_back({std::nullopt, std::nullopt, q, 0, std::nullopt});
    }
    write_field_csv(csv, frames, 4);
    std::remove(out.c_str());
    const CliRun refused = run("tare --setup " + kConfigI + " --data " + csv + " --out " + out);
    EXPECT_EQ(refused.code, 1) << variant << ": " << refused.err;
    EXPECT_NE(refused.err.find("not written"), std::string::npos) << refused.err;
    EXPECT_FALSE(exists(out)) << variant;
    const CliRun forced = run("tare --setup " + kConfigI + " --data " + csv + " --out " + out + " --force");
    ASSERT_EQ(forced.code, 0) << variant << ": " << forced.err;
    // A dropped reading never becomes the offset (1e308 gave 2e+306).
    if (variant > 0) {
      EXPECT_LT(load_setup(out).sensors[1].offset_T.cwiseAbs().maxCoeff(), 1e-3) << variant;
    }
  }
  std::remove(csv.c_str());
  std::remove(out.c_str());
}

TEST(CalibrateCli, RefusesAFitBeyondTheNoiseNamingTheWorstFrames) {
  const Data d;
  const std::string out = temp_path("garbage.yaml"), csv = temp_path("garbage.csv");
  std::vector<FieldSample> rows = read_field_csv(d.calib_csv, 4);
  // 1: one cell of 1e308 (a SIGSEGV once): dropped, the fit goes on.
  std::vector<FieldSample> one_cell = rows;
  one_cell[10].field_T[4] = 1e308;
  write_field_csv(csv, one_cell, 4);
  const CliRun dropped = run("calibrate --setup " + kConfigI + " --data " + csv + " --out " + out);
  ASSERT_EQ(dropped.code, 0) << dropped.err;
  EXPECT_EQ(lines(dropped.out).back()["saturated_readings"], 1);
  std::remove(out.c_str());
  // 2: random fields at the labels, and 3: labels shuffled.
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> field(-400e-6, 400e-6);
  std::vector<FieldSample> random = rows, shuffled = rows;
  for (FieldSample& r : random) {
    for (int i = 0; i < r.field_T.size(); ++i) r.field_T[i] = field(rng);
  }
  std::vector<std::pair<double, double>> labels;
  for (const FieldSample& r : rows) labels.emplace_back(*r.phi_deg, *r.psi_deg);
  std::shuffle(labels.begin(), labels.end(), rng);
  for (std::size_t k = 0; k < shuffled.size(); ++k) std::tie(shuffled[k].phi_deg, shuffled[k].psi_deg) = labels[k];
  // Random fields: refused either way (here the fit's moment went negative:
  // exit 2; with a positive one the residual test below: exit 1).
  write_field_csv(csv, random, 4);
  const CliRun noise = run("calibrate --setup " + kConfigI + " --data " + csv + " --out " + out);
  EXPECT_NE(noise.code, 0) << noise.err;
  EXPECT_FALSE(exists(out));
  for (const auto& garbage : {shuffled}) {
    write_field_csv(csv, garbage, 4);
    const CliRun refused = run("calibrate --setup " + kConfigI + " --data " + csv + " --out " + out);
    EXPECT_EQ(refused.code, 1) << refused.err;
    EXPECT_NE(refused.err.find("x the sensor noise"), std::string::npos) << refused.err;
    EXPECT_EQ(std::count(refused.err.begin(), refused.err.end(), '\n'), 1 + 3 + 1) << refused.err;
    EXPECT_NE(refused.err.find(csv + ": line "), std::string::npos) << refused.err;
    EXPECT_TRUE(refused.out.empty());
    EXPECT_FALSE(exists(out));
    const CliRun forced = run("calibrate --setup " + kConfigI + " --data " + csv + " --out " + out + " --force");
    EXPECT_EQ(forced.code, 0) << forced.err;
    EXPECT_TRUE(exists(out));
    std::remove(out.c_str());
  }
  std::remove(csv.c_str());
}

}  // namespace
}  // namespace ballchain
