// SPDX-License-Identifier: BSD-3-Clause
// The simulated experiment: rigs with errors, calibrated the paper's way and
// ballchain's, then a stream through the fixtures (ballchain/analysis.hpp).

#include "ballchain/analysis.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "ballchain/calibration.hpp"
#include "ballchain/constants.hpp"
#include "ballchain/chain_kinematics.hpp"
#include "ballchain/channel_noise.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"
#include "ballchain/trajectory.hpp"
#include "analysed_model.hpp"

namespace ballchain {

// Tip error statistics

void TipErrorStats::add(double error_m) {
  ++count;
  mean_m += (error_m - mean_m) / count;
  max_m = std::max(max_m, error_m);
}

void TipErrorStats::merge(const TipErrorStats& other) {
  if (other.count == 0) return;
  mean_m = (mean_m * count + other.mean_m * other.count) / (count + other.count);
  count += other.count;
  max_m = std::max(max_m, other.max_m);
}

void EstimatorErrors::merge(const EstimatorErrors& other) {
  per_frame.merge(other.per_frame);
  filtered.merge(other.filtered);
  smoothed.merge(other.smoothed);
}

namespace {

// The experiment

// Per method: plane -> errors at the hold frames; the moves; per fixture.
struct RunErrors {
  std::map<std::string, std::map<int, EstimatorErrors>> by_plane;
  std::map<std::string, EstimatorErrors> moves;
  std::vector<ShapeResult> shapes;
};

int plane_of(double phi_deg) {
  const int j = static_cast<int>(std::lround(phi_deg / 90.0));
  return (j % 2 == 0) ? 0 : 90;
}

// The fixtures of paper_experiment_grid_deg (j-major, 7 psi each) in the
// order the test stream visits them: psi up on the first phi, down on the
// next, ...
std::vector<int> visiting_order() {
  std::vector<int> order;
  for (int j = 0; j <= 4; ++j) {
    for (int k = 0; k <= 6; ++k) order.push_back(7 * j + (j % 2 == 0 ? k : 6 - k));
  }
  return order;
}

ShapePath fixture_path(const std::vector<Eigen::Vector2d>& grid_deg, const ExperimentOptions& o) {
  const std::vector<int> order = visiting_order();
  ShapePath path(grid_deg[order[0]] * kRadPerDeg);
  path.hold(o.hold_s, order[0]);
  for (std::size_t i = 1; i < order.size(); ++i) {
    const Eigen::Vector2d to = grid_deg[order[i]] * kRadPerDeg;
    path.move(to, std::max(o.min_move_s, (to - path.end()).norm() / o.move_speed_rad_s));
    path.hold(o.hold_s, order[i]);
  }
  return path;
}

// One rig: tare, calibrate both ways, then one stream through the fixtures,
// estimated per frame, filtered and smoothed by each method.
void run_one_rig(const Setup& nominal, const RigErrorModel& errors, const ExperimentOptions& options, std::uint64_t stream,
                 bool keep_shapes, RunErrors& out, int* frames_out) {
  std::seed_seq seq{static_cast<std::uint64_t>(options.seed), stream};
  std::mt19937_64 rng(seq);
  SimulatedRig rig(nominal, errors, rng);
  const FieldModel<detail::AnalysedModel> truth_model(rig_model(rig.truth()));
  const detail::AnalysedModel& shape = truth_model.shape_model();

  std::vector<Eigen::VectorXd> empty;
  for (int i = 0; i < options.tare_frames; ++i) empty.push_back(rig.empty_frame(rng));
  Setup tared = nominal;
  apply_tare(tared, compute_tare(nominal, empty));

  const std::vector<Eigen::Vector2d> grid = paper_experiment_grid_deg();
  std::vector<LabelledFrame> calibration;
  for (const Eigen::Vector2d& shape_deg : grid) {
    const Eigen::Vector2d gamma = detail::slice_params(shape, shape_deg[0], shape_deg[1]);
    for (int s = 0; s < options.samples; ++s) calibration.push_back({gamma, rig.frame(gamma, rng)});
  }
  // The paper's method: nominal model, tare, region gains, Algorithm 1 (N = 2).
  Setup paper = tared;
  paper.region_gains = compute_region_gains(tared, calibration);
  paper.estimator.reweighting_passes = 2;
  // ballchain's: identify the model (moment, offsets, base pose, and the
  // sensor poses with IdentifyOptions' default priors of 0.5 mm and 1 deg).
  IdentifyOptions identify;
  identify.sensor_position = options.identify_sensor_poses;
  identify.sensor_orientation = options.identify_sensor_poses;
  const Setup calibrated = identify_model(tared, calibration, identify).setup;

  // The test stream.
  rig.start_run(rng);
  const ShapePath path = fixture_path(grid, options);
  const double period_s = 1e-6 * frame_period_us(nominal);
  std::uniform_real_distribution<double> jitter(-20e-6, 20e-6);
  std::vector<Eigen::VectorXd> frames;
  std::vector<double> times;
  std::vector<Eigen::Vector2d> truth;
  std::vector<int> fixture;
  for (double t = 0.0; t <= path.duration(); t += period_s + jitter(rng)) {
    int segment = 0;
    const Eigen::Vector2d phi_psi = path.at(t, &segment);
    const Eigen::Vector2d gamma = shape.from_slice(phi_psi);
    frames.push_back(rig.frame(gamma, rng));
    times.push_back(t);
    truth.push_back(gamma);
    fixture.push_back(path.segments()[segment].fixture);
  }
  if (frames_out != nullptr) *frames_out = static_cast<int>(frames.size());
  std::vector<Eigen::Vector3d> true_tip(frames.size());
  for (std::size_t k = 0; k < frames.size(); ++k) true_tip[k] = truth_model.tip_m(truth[k]);

  struct Method {
    const char* name;
    const Setup* setup;
  };
  for (const Method& method : {Method{"paper", &paper}, Method{"ballchain", &calibrated}}) {
    ShapeEstimator<detail::AnalysedModel> per_frame(rig_model(*method.setup));
    FilterOptions filter_options;
    filter_options.sigma_T = channel_sigma_T(*method.setup);
    std::vector<FilterEstimate> filtered;
    const std::vector<FilterEstimate> smoothed =
        filter_and_smooth<ballchain::ConstantCurvature, Eigen::Dynamic>(rig_model(*method.setup), frames, times, filter_options, &filtered);
    std::map<int, ShapeResult> shapes;
    for (std::size_t k = 0; k < frames.size(); ++k) {
      const ShapeEstimate e = per_frame.track(frames[k]);
      const double ef = (e.tip_m - true_tip[k]).norm();
      const double eF = (filtered[k].shape.tip_m - true_tip[k]).norm();
      const double eS = (smoothed[k].shape.tip_m - true_tip[k]).norm();
      EstimatorErrors* into = nullptr;
      const int f = fixture[k];
      if (f < 0) {
        into = &out.moves[method.name];
      } else {
        into = &out.by_plane[method.name][plane_of(grid[f][0])];
      }
      into->per_frame.add(ef);
      into->filtered.add(eF);
      into->smoothed.add(eS);
      if (f >= 0 && keep_shapes) {
        ShapeResult& shape = shapes[f];
        shape.method = method.name;
        shape.phi_deg = grid[f][0];
        shape.psi_deg = grid[f][1];
        shape.errors.per_frame.add(ef);
        shape.errors.filtered.add(eF);
        shape.errors.smoothed.add(eS);
        // The last hold frame wins.
        shape.true_ball_m = truth_model.ball_positions_m(truth[k]);
        shape.estimated_ball_m = e.ball_m;
        shape.filtered_ball_m = filtered[k].shape.ball_m;
        shape.smoothed_ball_m = smoothed[k].shape.ball_m;
      }
    }
    for (auto& entry : shapes) out.shapes.push_back(entry.second);
  }
}

RunErrors run_rigs(const Setup& nominal, const RigErrorModel& errors, const ExperimentOptions& options,
                   std::uint64_t stream_base, bool keep_shapes, int* frames_out) {
  RunErrors out;
  for (int r = 0; r < options.rigs; ++r) {
    run_one_rig(nominal, errors, options, stream_base + static_cast<std::uint64_t>(r), keep_shapes && r == 0, out,
                r == 0 ? frames_out : nullptr);
  }
  return out;
}

EstimatorErrors all_holds(const RunErrors& run, const std::string& method) {
  EstimatorErrors e;
  for (const auto& plane : run.by_plane.at(method)) e.merge(plane.second);
  return e;
}

}  // namespace

ExperimentResult run_experiment(const Setup& nominal, const ExperimentOptions& options) {
  detail::check_analysed_model(nominal, "experiment");
  if (std::string why; !options.IsValid(&why)) throw std::invalid_argument(why);
  ExperimentResult result;
  result.chain_length_m = nominal.chain.length_m();
  result.frame_period_s = 1e-6 * frame_period_us(nominal);
  if (options.progress) options.progress("all error sources");
  const RunErrors all = run_rigs(nominal, options.errors, options, 0, options.keep_shapes, &result.frames_per_rig);
  for (const char* method : {"paper", "ballchain"}) {
    for (int plane : {0, 90}) {
      PlaneResult p;
      p.method = method;
      p.plane_deg = plane;
      p.errors = all.by_plane.at(method).at(plane);
      result.planes.push_back(p);
    }
  }
  for (const char* method : {"paper", "ballchain"}) {
    MoveResult m;
    m.method = method;
    if (all.moves.count(method) > 0) m.errors = all.moves.at(method);
    result.moves.push_back(m);
  }
  result.shapes = all.shapes;
  if (options.per_source) {
    std::uint64_t stream = 1000;
    for (const std::string& source : RigErrorModel::source_names()) {
      if (options.progress) options.progress("only " + source);
      const RunErrors one = run_rigs(nominal, options.errors.only(source), options, stream, false, nullptr);
      stream += 1000;
      for (const char* method : {"paper", "ballchain"}) {
        SourceResult s;
        s.source = source;
        s.method = method;
        s.errors = all_holds(one, method);
        result.sources.push_back(s);
      }
    }
    for (const char* method : {"paper", "ballchain"}) {
      for (const char* estimator : {"per_frame", "filtered"}) {
        double best = -1.0;
        DominantSource d;
        d.method = method;
        d.estimator = estimator;
        for (const SourceResult& s : result.sources) {
          const double mean = std::string(estimator) == "filtered" ? s.errors.filtered.mean_m : s.errors.per_frame.mean_m;
          if (s.method == method && mean > best) {
            best = mean;
            d.source = s.source;
          }
        }
        result.dominant.push_back(d);
      }
    }
  }
  return result;
}

}  // namespace ballchain
