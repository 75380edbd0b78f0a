// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The golden replay (PX4-ECL's way of changing an estimator safely): a
// seeded, committed recording of field frames with their times
// (test/data/golden/cc_hand_run.csv) and the committed estimates of it,
// per frame (track), filtered and smoothed. test_golden_replay recomputes
// them with today's code and compares within kGolden*; make_golden_replay
// writes both (run it only when a change of the estimates is intended, and
// say why in the commit). Shared by the two programs.
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"

namespace ballchain::golden {

/// What is compared of each estimate.
struct Row {
  double t_s = 0;
  Eigen::Vector2d gamma = Eigen::Vector2d::Zero();
  Eigen::Vector3d tip_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d tip_std_m = Eigen::Vector3d::Zero();  ///< sqrt of tip_cov_m2's diagonal
  int status = 0;         ///< EstimateStatus
  int filter_status = -1; ///< FilterStatus, -1 for the per-frame estimate and the smoother
};

/// Agreement a change must keep (Release and the sanitizer build alike:
/// summation order may differ in the last bits, which the solver's
/// iterations carry to ~1e-12; the noise in the recording is ~1e-3 m).
inline constexpr double kGoldenGammaRad = 1e-7;
inline constexpr double kGoldenTipM = 1e-7;
inline constexpr double kGoldenRelativeStd = 1e-6;

inline std::string data_dir() { return std::string(BALLCHAIN_TEST_DATA_DIR) + "/golden"; }
inline std::string setup_path() { return std::string(BALLCHAIN_CALIB_DIR) + "/paper_config_I.yaml"; }
inline std::string recording_path() { return data_dir() + "/cc_hand_run.csv"; }
inline std::string estimates_path(const std::string& kind) { return data_dir() + "/cc_hand_run_" + kind + ".csv"; }

inline Row row_of(double t_s, const ShapeEstimate& e, int filter_status) {
  Row r;
  r.t_s = t_s;
  r.gamma = e.params;
  r.tip_m = e.tip_m;
  r.tip_std_m = e.tip_cov_m2.diagonal().cwiseMax(0.0).cwiseSqrt();
  r.status = static_cast<int>(e.status);
  r.filter_status = filter_status;
  return r;
}

struct Estimates {
  std::vector<Row> track, filter, smooth;
};

/// Today's estimates of the recording (Config I, four sensors: the
/// fixed-size instantiations the server runs).
inline Estimates estimate(const Setup& setup, const std::vector<FieldSample>& frames) {
  using Channels = Eigen::Matrix<double, 12, 1>;
  const RigModel rig = rig_model(setup);
  CcShapeEstimator<12> estimator(rig);
  std::vector<Channels> q(frames.size());
  std::vector<double> t(frames.size());
  Estimates out;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    q[k] = frames[k].field_T;
    t[k] = frames[k].t_s.value_or(0.0);
    out.track.push_back(row_of(t[k], estimator.track(q[k]), -1));
  }
  std::vector<FilterEstimate> filtered;
  const std::vector<FilterEstimate> smoothed = filter_and_smooth<ballchain::ConstantCurvature, 12>(rig, q, t, FilterOptions(), &filtered);
  for (std::size_t k = 0; k < frames.size(); ++k) {
    out.filter.push_back(row_of(t[k], filtered[k].shape, static_cast<int>(filtered[k].status)));
    out.smooth.push_back(row_of(t[k], smoothed[k].shape, -1));
  }
  return out;
}

inline const char* kHeader = "t_s,gamma_x,gamma_y,tip_x_m,tip_y_m,tip_z_m,tip_std_x_m,tip_std_y_m,tip_std_z_m,status,filter_status";

inline void write(const std::string& path, const std::vector<Row>& rows) {
  std::ofstream out(path);
  out << kHeader << "\n";
  char line[512];
  for (const Row& r : rows) {
    std::snprintf(line, sizeof line, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d\n", r.t_s, r.gamma.x(),
                  r.gamma.y(), r.tip_m.x(), r.tip_m.y(), r.tip_m.z(), r.tip_std_m.x(), r.tip_std_m.y(), r.tip_std_m.z(),
                  r.status, r.filter_status);
    out << line;
  }
  if (!out) throw std::runtime_error(path + ": cannot write");
}

inline std::vector<Row> read(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot read");
  std::string line;
  std::getline(in, line);
  if (line != kHeader) throw std::runtime_error(path + ": not a golden estimates file (header)");
  std::vector<Row> rows;
  while (std::getline(in, line)) {
    Row r;
    char comma;
    std::istringstream s(line);
    s >> r.t_s >> comma >> r.gamma.x() >> comma >> r.gamma.y() >> comma >> r.tip_m.x() >> comma >> r.tip_m.y() >>
        comma >> r.tip_m.z() >> comma >> r.tip_std_m.x() >> comma >> r.tip_std_m.y() >> comma >> r.tip_std_m.z() >>
        comma >> r.status >> comma >> r.filter_status;
    if (!s) throw std::runtime_error(path + ": line " + std::to_string(rows.size() + 2) + " does not parse");
    rows.push_back(r);
  }
  return rows;
}

}  // namespace ballchain::golden
