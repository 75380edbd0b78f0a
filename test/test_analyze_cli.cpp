// SPDX-License-Identifier: BSD-3-Clause
// ballchain_analyze's command-line contract (docs/design.md section 7), run as a
// real process: JSON shape and values, exit codes, one-line errors.

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"
#include "analyze_cli_runner.hpp"

namespace ballchain {
namespace {

using ProcessResult = ballchain::testing::CliRun;
using ballchain::testing::run_analyze;

const std::string kConfigI = BALLCHAIN_CALIB_DIR "/paper_config_I.yaml";

TEST(AnalyzeCli, FieldPrintsDesignJson) {
  const ProcessResult r = run_analyze("field --setup " + kConfigI + " --phi-deg 30 --psi-deg 90 --jacobian");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.err, "");
  const nlohmann::json j = nlohmann::json::parse(r.out);
  for (const char* key : {"gamma", "field_T", "tip_m", "ball_m", "jacobian"}) EXPECT_TRUE(j.contains(key)) << key;
  ASSERT_EQ(j["field_T"].size(), 4u);
  ASSERT_EQ(j["ball_m"].size(), 10u);
  ASSERT_EQ(j["jacobian"].size(), 12u);
  ASSERT_EQ(j["jacobian"][0].size(), 2u);
  const Eigen::Vector2d gamma = gamma_from_phi_psi(kPi / 6, kPi / 2);
  EXPECT_NEAR(j["gamma"][0].get<double>(), gamma.x(), 1e-15);
  EXPECT_NEAR(j["gamma"][1].get<double>(), gamma.y(), 1e-15);
  const CcFieldModel model(rig_model(load_setup(kConfigI)));
  Eigen::MatrixX2d J;
  const Eigen::VectorXd q = model.field_T(gamma, &J);
  for (int s = 0; s < 4; ++s) {
    for (int a = 0; a < 3; ++a) EXPECT_EQ(j["field_T"][s][a].get<double>(), q[3 * s + a]);
  }
  for (int row = 0; row < 12; ++row) {
    EXPECT_EQ(j["jacobian"][row][0].get<double>(), J(row, 0));
    EXPECT_EQ(j["jacobian"][row][1].get<double>(), J(row, 1));
  }
  EXPECT_EQ(j["tip_m"][2].get<double>(), j["ball_m"][9][2].get<double>());
}

TEST(AnalyzeCli, StraightChainTipAndCsv) {
  const ProcessResult r = run_analyze("field --setup " + kConfigI + " --phi-deg 0 --psi-deg 0 --csv");
  ASSERT_EQ(r.code, 0) << r.err;
  std::stringstream lines(r.out);
  std::string header, row;
  std::getline(lines, header);
  std::getline(lines, row);
  EXPECT_EQ(header.rfind("gamma_0,gamma_1,field_T_0_0,", 0), 0u) << header;
  EXPECT_NE(header.find("tip_m_2"), std::string::npos);
  const nlohmann::json j = nlohmann::json::parse(run_analyze("field --setup " + kConfigI + " --phi-deg 0 --psi-deg 0").out);
  EXPECT_NEAR(j["tip_m"][2].get<double>(), 0.150 - 0.0635, 1e-15);
}

void expect_usage_error(const std::string& args, const std::string& mentions, int code = 2) {
  const ProcessResult r = run_analyze(args);
  EXPECT_EQ(r.code, code) << args;
  EXPECT_EQ(r.out, "") << args;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_NE(r.err.find(mentions), std::string::npos) << r.err;
}

TEST(AnalyzeCli, BadUsageIsOneLineAndExitTwo) {
  expect_usage_error("", "subcommand");
  expect_usage_error("frobnicate --setup x", "frobnicate");
  expect_usage_error("field --phi-deg 0 --psi-deg 0", "--setup");
  expect_usage_error("field --setup " + kConfigI + " --phi-deg 0 --psi-deg 200", "--psi-deg");
  expect_usage_error("field --setup /no/such.yaml --phi-deg 0 --psi-deg 0", "/no/such.yaml: cannot open setup file");
}

// A labelled CSV from the forward model: estimate recovers each row's tip.
TEST(AnalyzeCli, EstimateReadsTheFieldCsv) {
  const ballchain::Setup setup = load_setup(kConfigI);
  const CcFieldModel model(rig_model(setup));
  std::vector<FieldSample> samples;
  for (int k = 0; k <= 6; ++k) {
    const double phi = 90.0 * (k % 3), psi = 30.0 * k;
    samples.push_back({phi, psi, model.field_T(gamma_from_phi_psi(phi * kRadPerDeg, psi * kRadPerDeg)), 0, {}});
  }
  samples.push_back({std::nullopt, std::nullopt, samples[3].field_T, 0, {}});
  const std::string path = ballchain::testing::temp_path("estimate_input.csv");
  write_field_csv(path, samples, 4);
  for (const char* mode : {"", " --track"}) {
    const ProcessResult r = run_analyze("estimate --setup " + kConfigI + " --data " + path + mode);
    ASSERT_EQ(r.code, 0) << r.err;
    std::stringstream lines(r.out);
    std::string line;
    int row = 0;
    while (std::getline(lines, line)) {
      const nlohmann::json j = nlohmann::json::parse(line);
      EXPECT_EQ(j["row"].get<int>(), row);
      // Rows jump by 30-90 deg: tracking may lose and recover; both are exact.
      const std::string status = j["status"].get<std::string>();
      EXPECT_EQ(status, "converged");
      if (std::string(mode).empty()) {
        EXPECT_FALSE(j["lost_track_recovered"].get<bool>());
      }
      for (const char* key : {"gamma", "phi_deg", "psi_deg", "tip_m", "cost", "iterations"}) EXPECT_TRUE(j.contains(key));
      // The model and its parameters: CC's params are gamma.
      EXPECT_EQ(j["model"], "constant_curvature");
      EXPECT_EQ(j["param_names"], nlohmann::json::parse(R"(["gamma_x", "gamma_y"])"));
      ASSERT_EQ(j["params"].size(), 2u);
      EXPECT_EQ(j["params"][0].get<double>(), j["gamma"][0].get<double>());
      EXPECT_EQ(j["params"][1].get<double>(), j["gamma"][1].get<double>());
      ASSERT_EQ(j["params_std"].size(), 2u);
      if (row < 7) {
        EXPECT_LT(j["tip_error_m"].get<double>(), 1e-6) << line;
        if (row > 0) {
          // within the estimator's own stop (a step of 1e-6 relative, 6e-5 deg)
          EXPECT_NEAR(j["psi_deg"].get<double>(), 30.0 * row, 1e-4);
        }
      } else {
        EXPECT_FALSE(j.contains("tip_error_m"));
      }
      ++row;
    }
    EXPECT_EQ(row, 8);
  }
  std::remove(path.c_str());
}

TEST(AnalyzeCli, EstimateRejectsABadRowBeforePrintingAnything) {
  const std::string path = ballchain::testing::temp_path("estimate_bad.csv");
  std::ofstream(path) << field_csv_header(4) << "\n" << "0,0"
                      << ",1e-5,1e-5,1e-5,1e-5,1e-5,1e-5,1e-5,1e-5,1e-5,1e-5,1e-5,1e-5\n"
                      << "0,0,1e-5,1e-5,1e-5\n";
  expect_usage_error("estimate --setup " + kConfigI + " --data " + path, path + ": line 3: expected 14 columns, got 5");
  std::remove(path.c_str());
}

TEST(AnalyzeCli, HelpListsSubcommands) {
  const ProcessResult r = run_analyze("--help");
  EXPECT_EQ(r.code, 0);
  for (const char* sub :
       {"field", "estimate", "observability", "sensitivity", "experiment", "tare", "calibrate", "settings"}) {
    EXPECT_NE(r.out.find(sub), std::string::npos) << sub;
  }
}

}  // namespace
}  // namespace ballchain
