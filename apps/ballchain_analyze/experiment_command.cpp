// SPDX-License-Identifier: BSD-3-Clause
// `experiment`: a simulated run of the paper's experiment (its grid of
// fixtures) on rigs drawn from a stated error model, read at the MLX90393
// datasheet noise of the setup's settings and frame rate; the paper's method
// and ballchain's side by side, per plane, per frame, filtered and smoothed,
// and which error source dominates (docs/design.md section 7, docs/accuracy.md).

#include <iostream>

#include "ballchain/analysis.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {
namespace {

// Per-frame (no prefix), filtered_ and smoothed_ columns: mean and max in
// mm and (with a chain length) in % of it.
void put_errors(nlohmann::ordered_json& r, const EstimatorErrors& e, double length_m) {
  const std::pair<const char*, const TipErrorStats*> columns[] = {
      {"", &e.per_frame}, {"filtered_", &e.filtered}, {"smoothed_", &e.smoothed}};
  for (const auto& c : columns) {
    const std::string p = c.first;
    r[p + "mean_tip_error_mm"] = c.second->mean_m * 1e3;
    r[p + "max_tip_error_mm"] = c.second->max_m * 1e3;
    if (length_m > 0.0) {
      r[p + "mean_tip_error_pct"] = 100.0 * c.second->mean_m / length_m;
      r[p + "max_tip_error_pct"] = 100.0 * c.second->max_m / length_m;
    }
  }
  r["estimates"] = e.per_frame.count;
}

struct ExperimentCommandOptions {
  CommonOptions common;
  ExperimentOptions experiment;
  bool no_sources = false;
  bool shapes = false;
  bool quiet = false;
  bool no_sensor_poses = false;
  // Error model in friendly units (defaults: RigErrorModel's). The noise
  // and LSB default to the datasheet's at the setup's settings, so they
  // count only when given.
  double noise_xy_uT = 0, noise_z_uT = 0, sensor_position_mm, sensor_rotation_deg, moment_chain_pct, moment_ball_pct,
         base_position_mm, base_rotation_deg, earth_uT, board_offset_uT, drift_uT;
  CLI::Option *noise_xy = nullptr, *noise_z = nullptr;
  bool no_quantisation = false;

  ExperimentCommandOptions() {
    const RigErrorModel d;
    sensor_position_mm = d.sensor_position_sigma_m * 1e3;
    sensor_rotation_deg = d.sensor_rotation_sigma_rad * kDegPerRad;
    moment_chain_pct = d.moment_chain_sigma * 100.0;
    moment_ball_pct = d.moment_ball_sigma * 100.0;
    base_position_mm = d.base_position_sigma_m * 1e3;
    base_rotation_deg = d.base_rotation_sigma_rad * kDegPerRad;
    earth_uT = d.earth_field_T * 1e6;
    board_offset_uT = d.board_offset_sigma_T * 1e6;
    drift_uT = d.background_drift_sigma_T * 1e6;
  }
};

void add_error_model_options(CLI::App& sub, ExperimentCommandOptions& o) {
  const CLI::Validator nonneg = finite_range(0.0, 1e6);  // uT, mm, deg: finite, not negative
  o.noise_xy = sub.add_option("--noise-xy-uT", o.noise_xy_uT,
                              "MLX90393 RMS noise, x and y (default: the datasheet's at the setup's settings)")
                   ->check(nonneg);
  o.noise_z =
      sub.add_option("--noise-z-uT", o.noise_z_uT, "MLX90393 RMS noise, z (default: the datasheet's)")->check(nonneg);
  sub.add_flag("--no-quantisation", o.no_quantisation, "Do not round readings to the LSB");
  sub.add_option("--sensor-position-mm", o.sensor_position_mm, "Sensor placement sigma per axis")
      ->check(nonneg)
      ->capture_default_str();
  sub.add_option("--sensor-rotation-deg", o.sensor_rotation_deg, "Sensor orientation sigma per axis")
      ->check(nonneg)
      ->capture_default_str();
  sub.add_option("--moment-chain-pct", o.moment_chain_pct, "Chain moment tolerance (sigma)")
      ->check(nonneg)
      ->capture_default_str();
  sub.add_option("--moment-ball-pct", o.moment_ball_pct, "Per-ball moment tolerance (sigma)")
      ->check(nonneg)
      ->capture_default_str();
  sub.add_option("--base-position-mm", o.base_position_mm, "Base mount position sigma per axis")
      ->check(nonneg)
      ->capture_default_str();
  sub.add_option("--base-rotation-deg", o.base_rotation_deg, "Base mount rotation sigma per axis")
      ->check(nonneg)
      ->capture_default_str();
  sub.add_option("--earth-uT", o.earth_uT, "Earth's field magnitude")->check(nonneg)->capture_default_str();
  sub.add_option("--board-offset-uT", o.board_offset_uT, "Board offset sigma per axis")->check(nonneg)->capture_default_str();
  sub.add_option("--drift-uT", o.drift_uT, "Background drift after the tare, sigma per channel")
      ->check(nonneg)
      ->capture_default_str();
}

// The options in run_experiment's units.
ExperimentOptions experiment_options(const ExperimentCommandOptions& o) {
  ExperimentOptions x = o.experiment;
  RigErrorModel& e = x.errors;
  if (o.noise_xy->count() > 0) e.noise_xy_T = o.noise_xy_uT * 1e-6;
  if (o.noise_z->count() > 0) e.noise_z_T = o.noise_z_uT * 1e-6;
  if (o.no_quantisation) e.lsb_xy_T = e.lsb_z_T = 0.0;
  e.sensor_position_sigma_m = o.sensor_position_mm * 1e-3;
  e.sensor_rotation_sigma_rad = o.sensor_rotation_deg * kRadPerDeg;
  e.moment_chain_sigma = o.moment_chain_pct / 100.0;
  e.moment_ball_sigma = o.moment_ball_pct / 100.0;
  e.base_position_sigma_m = o.base_position_mm * 1e-3;
  e.base_rotation_sigma_rad = o.base_rotation_deg * kRadPerDeg;
  e.earth_field_T = o.earth_uT * 1e-6;
  e.board_offset_sigma_T = o.board_offset_uT * 1e-6;
  e.background_drift_sigma_T = o.drift_uT * 1e-6;
  x.per_source = !o.no_sources && !o.common.csv;
  x.identify_sensor_poses = !o.no_sensor_poses;
  x.keep_shapes = o.shapes && !o.common.csv;
  if (!o.quiet) x.progress = [](const std::string& what) { std::cerr << "experiment: " << what << "\n"; };
  return x;
}

// Everything after the plane table (JSON lines only): the moves, the test
// stream, the one-source runs, the dominant sources and the shapes.
void write_details(const ExperimentResult& result, const Eigen::VectorXd& sigma, RecordWriter& out) {
  const double L = result.chain_length_m;
  for (const MoveResult& m : result.moves) {
    nlohmann::ordered_json r;
    r["record"] = "moves";
    r["method"] = m.method;
    put_errors(r, m.errors, L);
    out.write(r);
  }
  {
    nlohmann::ordered_json r;
    r["record"] = "stream";
    r["frame_rate_hz"] = 1.0 / result.frame_period_s;
    r["frames_per_rig"] = result.frames_per_rig;
    r["noise_xy_uT"] = sigma[0] * 1e6;
    r["noise_z_uT"] = sigma[2] * 1e6;
    r["chain_length_mm"] = L * 1e3;
    out.write(r);
  }
  for (const SourceResult& s : result.sources) {
    nlohmann::ordered_json r;
    r["record"] = "source";
    r["source"] = s.source;
    r["method"] = s.method;
    put_errors(r, s.errors, 0.0);
    out.write(r);
  }
  for (const DominantSource& dominant : result.dominant) {
    nlohmann::ordered_json r;
    r["record"] = "dominant_source";
    r["method"] = dominant.method;
    r["estimator"] = dominant.estimator;
    r["source"] = dominant.source;
    out.write(r);
  }
  for (const ShapeResult& s : result.shapes) {
    nlohmann::ordered_json r;
    r["record"] = "shape";
    r["method"] = s.method;
    r["phi_deg"] = s.phi_deg;
    r["psi_deg"] = s.psi_deg;
    r["mean_tip_error_mm"] = s.errors.per_frame.mean_m * 1e3;
    r["filtered_mean_tip_error_mm"] = s.errors.filtered.mean_m * 1e3;
    r["smoothed_mean_tip_error_mm"] = s.errors.smoothed.mean_m * 1e3;
    r["true_ball_m"] = to_json_columns(s.true_ball_m);
    r["estimated_ball_m"] = to_json_columns(s.estimated_ball_m);
    r["filtered_ball_m"] = to_json_columns(s.filtered_ball_m);
    r["smoothed_ball_m"] = to_json_columns(s.smoothed_ball_m);
    out.write(r);
  }
}

}  // namespace

void add_experiment_command(CLI::App& app, Runner& run) {
  auto o = std::make_shared<ExperimentCommandOptions>();
  CLI::App* sub = app.add_subcommand(
      "experiment",
      "Simulated run of the paper's experiment with a stated error model at the datasheet noise and frame rate of "
      "the setup's settings: paper's method vs ballchain's calibrated method, mean and max tip error per plane per "
      "frame, filtered and smoothed, dominant error source (--csv: the plane table only)");
  add_common_options(*sub, o->common);
  sub->add_option("--rigs", o->experiment.rigs, "Independent rigs drawn from the error model")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--samples", o->experiment.samples, "Calibration frames per fixture")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--hold-s", o->experiment.hold_s, "Test stream: hold at each fixture, s")
      ->check(finite_positive(3600.0))
      ->capture_default_str();
  sub->add_option("--move-speed-rad-s", o->experiment.move_speed_rad_s,
                  "Test stream: mean rate of (phi, psi) between fixtures, rad/s")
      ->check(finite_positive(100.0))
      ->capture_default_str();
  sub->add_option("--seed", o->experiment.seed, "Random seed")->capture_default_str();
  sub->add_flag("--no-sources", o->no_sources, "Skip the one-source-at-a-time runs");
  sub->add_flag("--shapes", o->shapes, "Also print, per shape of the first rig, true and estimated ball positions");
  sub->add_flag("--quiet", o->quiet, "No progress on stderr");
  sub->add_flag("--no-sensor-poses", o->no_sensor_poses,
                "ballchain's method without identifying sensor positions and orientations");
  add_error_model_options(*sub, *o);
  set_work(*sub, run, o->common, [o](const Setup& setup, RecordWriter& out) {
    const ExperimentOptions x = experiment_options(*o);
    const ExperimentResult result = run_experiment(setup, x);
    for (const PlaneResult& p : result.planes) {
      nlohmann::ordered_json r;
      if (!o->common.csv) r["record"] = "plane";
      r["method"] = p.method;
      r["plane_deg"] = p.plane_deg;
      put_errors(r, p.errors, result.chain_length_m);
      out.write(r);
    }
    if (!o->common.csv) write_details(result, x.errors.noise_T(setup), out);
    return 0;
  });
}

}  // namespace ballchain::analyze
