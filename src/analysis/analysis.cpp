// SPDX-License-Identifier: BSD-3-Clause
// The paper's analyses and the simulated experiment (ballchain/analysis.hpp).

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

namespace ballchain {
namespace {

// Points of inclusive_range(lo, hi, step), in double: no int overflow.
double inclusive_range_size(double lo, double hi, double step) { return std::floor((hi - lo) / step + 1e-9) + 2.0; }

std::vector<double> inclusive_range(double lo, double hi, double step) {
  if (!(step > 0.0) || !(inclusive_range_size(lo, hi, step) <= 1e7)) throw std::invalid_argument("grid step too small");
  std::vector<double> v;
  const int n = static_cast<int>(std::floor((hi - lo) / step + 1e-9));
  for (int i = 0; i <= n; ++i) v.push_back(lo + i * step);
  if (hi - v.back() > 1e-9) v.push_back(hi);
  return v;
}

std::string number_text(double value) {
  std::ostringstream text;  // -5, 1001, nan, inf: as a user would type them
  text << value;
  return text.str();
}

// "name: must be <rule>, got <the first value that breaks it>"; empty when none does.
template <typename Keeps>
std::string first_breach(const char* name, const std::vector<double>& values, Keeps keeps, const std::string& rule) {
  for (double value : values) {
    if (!keeps(value)) return std::string(name) + ": must be " + rule + ", got " + number_text(value);
  }
  return {};
}

}  // namespace

// ---------------------------------------------------------------------------
// Observability

double observability_chi(const CcFieldModel& model, const Eigen::Vector2d& gamma) {
  Eigen::MatrixX2d J;
  model.field_T(gamma, &J);
  return detail::reciprocal_condition(J.transpose() * J);
}

std::vector<ObservabilityPoint> observability_grid(const Setup& setup, double phi_step_deg, double psi_step_deg) {
  if (!(phi_step_deg > 0.0) || !(psi_step_deg > 0.0)) throw std::invalid_argument("grid steps must be positive");
  // Refuse before building anything: the grid is kept whole until printed.
  const double points = inclusive_range_size(-180.0, 180.0, phi_step_deg) * inclusive_range_size(0.0, 180.0, psi_step_deg);
  if (!(points <= kMaxObservabilityGridPoints)) {
    std::ostringstream why;
    why << "observability: a grid of " << points << " points (at most " << kMaxObservabilityGridPoints
        << "): use larger --phi-step-deg / --psi-step-deg";
    throw std::invalid_argument(why.str());
  }
  const CcFieldModel model(rig_model(setup));
  std::vector<ObservabilityPoint> out;
  for (double psi : inclusive_range(0.0, 180.0, psi_step_deg)) {
    for (double phi : inclusive_range(-180.0, 180.0, phi_step_deg)) {
      ObservabilityPoint p;
      p.phi_deg = phi;
      p.psi_deg = psi;
      p.chi_pct = 100.0 * observability_chi(model, gamma_from_phi_psi(phi * kRadPerDeg, psi * kRadPerDeg));
      out.push_back(p);
    }
  }
  return out;
}

// ---------------------------------------------------------------------------
// Sensitivity

std::string sensitivity_options_error(const SensitivityOptions& options) {
  const auto noise_level = [](double pct) { return pct >= 0.0 && pct <= kMaxSensitivityNoisePct; };  // NaN fails
  const auto finite = [](double value) { return std::isfinite(value); };
  const std::string noise_range = "in [0, " + number_text(kMaxSensitivityNoisePct) + "]";
  if (std::string e = first_breach("noise_pct", options.noise_pct, noise_level, noise_range); !e.empty()) return e;
  if (options.samples < 1) return "samples: must be >= 1, got " + std::to_string(options.samples);
  if (std::string e = first_breach("phi_deg", options.phi_deg, finite, "finite"); !e.empty()) return e;
  return first_breach("psi_deg", options.psi_deg, finite, "finite");
}

bool SensitivityOptions::IsValid(std::string* error) const {
  const std::string why = sensitivity_options_error(*this);
  if (error != nullptr) *error = why;
  return why.empty();
}

std::vector<SensitivityRow> sensitivity_analysis(const Setup& setup, const SensitivityOptions& options) {
  if (const std::string error = sensitivity_options_error(options); !error.empty()) throw std::invalid_argument(error);
  // The Monte Carlo's noise is the same on x, y and z (a fraction of |q|, or
  // of each |q_i| regardless of axis): the estimator is told so (equal
  // noise_T on every axis, hence uniform channel weights, as the paper's
  // estimator without region gains), not the datasheet's z / xy ratio.
  Setup uniform = setup;
  for (SensorSpec& s : uniform.sensors) s.noise_T = Eigen::Vector3d::Constant(1e-6);
  CcShapeEstimator<> estimator(rig_model(uniform));
  const CcFieldModel& model = estimator.model();
  const double length_m = model.chain_length_m();
  std::vector<SensitivityRow> rows;
  const int total = static_cast<int>(options.phi_deg.size() * options.psi_deg.size());
  int config = 0;
  for (double phi : options.phi_deg) {
    for (double psi : options.psi_deg) {
      const Eigen::Vector2d gamma = gamma_from_phi_psi(phi * kRadPerDeg, psi * kRadPerDeg);
      const Eigen::VectorXd q = model.field_T(gamma);
      const Eigen::Vector3d tip = model.tip_m(gamma);
      for (std::size_t l = 0; l < options.noise_pct.size(); ++l) {
        std::seed_seq seq{static_cast<std::uint64_t>(options.seed), static_cast<std::uint64_t>(config),
                          static_cast<std::uint64_t>(l)};
        std::mt19937_64 rng(seq);
        std::normal_distribution<double> normal(0.0, 1.0);
        const double fraction = options.noise_pct[l] / 300.0;
        double max_e = 0.0, sum_e = 0.0;
        for (int s = 0; s < options.samples; ++s) {
          Eigen::VectorXd noisy = q;
          for (int i = 0; i < q.size(); ++i) {
            const double sigma = fraction * (options.reference == NoiseReference::kChannel ? std::abs(q[i]) : q.norm());
            noisy[i] += sigma * normal(rng);
          }
          const ShapeEstimate e = estimator.estimate(noisy);
          const double err = (e.tip_m - tip).norm();
          max_e = std::max(max_e, err);
          sum_e += err;
        }
        SensitivityRow row;
        row.phi_deg = phi;
        row.psi_deg = psi;
        row.noise_pct = options.noise_pct[l];
        row.max_tip_error_pct = 100.0 * max_e / length_m;
        row.mean_tip_error_pct = 100.0 * sum_e / options.samples / length_m;
        rows.push_back(row);
      }
      ++config;
      if (options.progress) options.progress(config, total);
    }
  }
  return rows;
}

// ---------------------------------------------------------------------------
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

double min_jerk(double s) { return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s); }

// A path of (phi, psi), rad: minimum-jerk moves and holds, back to back.
class Path {
 public:
  struct Segment {
    double t0 = 0.0, t1 = 0.0;
    Eigen::Vector2d from = Eigen::Vector2d::Zero(), to = Eigen::Vector2d::Zero();
    int fixture = -1;  // a hold at this fixture; -1: a move (or an unnamed hold)
  };

  explicit Path(const Eigen::Vector2d& start) : end_(start) {}
  void hold(double duration_s, int fixture = -1) { add(end_, duration_s, fixture); }
  void move(const Eigen::Vector2d& to, double duration_s) { add(to, duration_s, -1); }
  double duration() const { return segments_.empty() ? 0.0 : segments_.back().t1; }
  const Eigen::Vector2d& end() const { return end_; }
  const std::vector<Segment>& segments() const { return segments_; }

  /// (phi, psi) at time t (clamped to the path), and the segment index.
  Eigen::Vector2d at(double t, int* segment = nullptr) const {
    auto it = std::lower_bound(segments_.begin(), segments_.end(), t,
                               [](const Segment& s, double time) { return s.t1 < time; });
    if (it == segments_.end()) --it;
    if (segment != nullptr) *segment = static_cast<int>(it - segments_.begin());
    const double span = it->t1 - it->t0;
    const double u = span > 0.0 ? std::clamp((t - it->t0) / span, 0.0, 1.0) : 1.0;
    return it->from + min_jerk(u) * (it->to - it->from);
  }

 private:
  void add(const Eigen::Vector2d& to, double duration_s, int fixture) {
    Segment s;
    s.t0 = duration();
    s.t1 = s.t0 + duration_s;
    s.from = end_;
    s.to = to;
    s.fixture = fixture;
    segments_.push_back(s);
    end_ = to;
  }

  Eigen::Vector2d end_;
  std::vector<Segment> segments_;
};

// ---------------------------------------------------------------------------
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

Path fixture_path(const std::vector<Eigen::Vector2d>& grid_deg, const ExperimentOptions& o) {
  const std::vector<int> order = visiting_order();
  Path path(grid_deg[order[0]] * kRadPerDeg);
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
  const CcFieldModel truth_model(rig_model(rig.truth()));

  std::vector<Eigen::VectorXd> empty;
  for (int i = 0; i < options.tare_frames; ++i) empty.push_back(rig.empty_frame(rng));
  Setup tared = nominal;
  apply_tare(tared, compute_tare(nominal, empty));

  const std::vector<Eigen::Vector2d> grid = paper_experiment_grid_deg();
  std::vector<LabelledFrame> calibration;
  for (const Eigen::Vector2d& shape_deg : grid) {
    const Eigen::Vector2d gamma = gamma_from_phi_psi(shape_deg[0] * kRadPerDeg, shape_deg[1] * kRadPerDeg);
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
  const Path path = fixture_path(grid, options);
  const double period_s = 1e-6 * frame_period_us(nominal);
  std::uniform_real_distribution<double> jitter(-20e-6, 20e-6);
  std::vector<Eigen::VectorXd> frames;
  std::vector<double> times;
  std::vector<Eigen::Vector2d> truth;
  std::vector<int> fixture;
  for (double t = 0.0; t <= path.duration(); t += period_s + jitter(rng)) {
    int segment = 0;
    const Eigen::Vector2d phi_psi = path.at(t, &segment);
    const Eigen::Vector2d gamma = gamma_from_phi_psi(phi_psi[0], phi_psi[1]);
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
    CcShapeEstimator<> per_frame(rig_model(*method.setup));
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

// ---------------------------------------------------------------------------
// Choosing the MLX90393 setting

const char* to_string(Motion motion) {
  switch (motion) {
    case Motion::kHold:
      return "hold";
    case Motion::kSweep:
      return "sweep";
    case Motion::kHand:
      return "hand";
  }
  return "?";
}

Motion parse_motion(const std::string& name) {
  for (Motion m : {Motion::kHold, Motion::kSweep, Motion::kHand}) {
    if (name == to_string(m)) return m;
  }
  throw std::invalid_argument("unknown motion '" + name + "' (hold, sweep or hand)");
}

namespace {

// (phi, psi) of one run of a motion, rad, over [0, duration_s].
std::function<Eigen::Vector2d(double)> make_motion(const SettingsOptions& o, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double phi0 = -kPi + 2.0 * kPi * uniform(rng);
  switch (o.motion) {
    case Motion::kHold: {
      const Eigen::Vector2d at(phi0, 0.3 + 2.2 * uniform(rng));
      return [at](double) { return at; };
    }
    case Motion::kSweep: {
      const double amplitude = 0.9, centre = 1.3, phase = 2.0 * kPi * uniform(rng);
      const double omega = o.speed_rad_s / amplitude;
      return [=](double t) { return Eigen::Vector2d(phi0, centre + amplitude * std::sin(omega * t + phase)); };
    }
    case Motion::kHand:
      break;
  }
  auto path = std::make_shared<Path>(Eigen::Vector2d(phi0, 0.4 + 1.8 * uniform(rng)));
  path->hold(0.2 + 0.6 * uniform(rng));
  while (path->duration() < o.duration_s) {
    const Eigen::Vector2d step(-0.8 + 1.6 * uniform(rng), -0.8 + 1.6 * uniform(rng));
    Eigen::Vector2d to = path->end() + step;
    to[1] = std::clamp(to[1], 0.2, 2.6);
    // Minimum jerk peaks at 1.875 times its mean rate.
    path->move(to, std::max(0.05, 1.875 * (to - path->end()).norm() / o.speed_rad_s));
    path->hold(0.2 + 0.6 * uniform(rng));
  }
  return [path](double t) { return path->at(t); };
}

}  // namespace

SettingsResult predict_settings(const Setup& setup, const SettingsOptions& o) {
  if (std::string why; !o.IsValid(&why)) throw std::invalid_argument(why);
  const CcFieldModel model(rig_model(setup));
  Eigen::VectorXd offset(setup.num_channels());
  for (int j = 0; j < setup.num_sensors(); ++j) offset.segment<3>(3 * j) = setup.sensors[j].offset_T;

  // The runs' motions and the true tip on the evaluation grid: the same for
  // every setting.
  std::vector<std::function<Eigen::Vector2d(double)>> motions;
  std::vector<double> eval_t;
  for (double t = o.warmup_s; t <= o.duration_s + 1e-12; t += o.eval_period_s) eval_t.push_back(t);
  std::vector<std::vector<Eigen::Vector3d>> eval_tip(o.runs);
  for (int r = 0; r < o.runs; ++r) {
    std::seed_seq seq{static_cast<std::uint64_t>(o.seed), static_cast<std::uint64_t>(r), std::uint64_t{0x5e771}};
    std::mt19937_64 rng(seq);
    motions.push_back(make_motion(o, rng));
    for (double t : eval_t) {
      const Eigen::Vector2d pp = motions[r](t);
      eval_tip[r].push_back(model.tip_m(gamma_from_phi_psi(pp[0], pp[1])));
    }
  }

  const SensorSettings own = setup.sensors.front().settings_in_force();
  SettingsResult result;
  result.chain_length_m = setup.chain.length_m();
  for (int osr = 0; osr <= 3; ++osr) {
    for (int dig_filt = 0; dig_filt <= 7; ++dig_filt) {
      if (!mlx90393_allowed_at_hallconf_0xC(osr, dig_filt)) continue;
      // The setup at this setting; a measured noise_T was measured at
      // another one: dropped, the datasheet's for this setting instead.
      Setup candidate = setup;
      for (SensorSpec& s : candidate.sensors) {
        SensorSettings c = s.settings_in_force();
        c.osr = osr;
        c.dig_filt = dig_filt;
        s.settings = c;
        s.noise_T.reset();
      }
      const Eigen::VectorXd sigma = datasheet_noise_T(candidate);
      const Eigen::VectorXd lsb = reading_lsb_T(candidate);
      SettingPrediction p;
      p.osr = osr;
      p.dig_filt = dig_filt;
      p.measurement_time_us = frame_period_us(candidate);
      p.frame_rate_hz = 1e6 / p.measurement_time_us;
      p.sigma_xy_T = sigma[0];
      p.sigma_z_T = sigma[2];
      p.current = osr == own.osr && dig_filt == own.dig_filt;
      const double T = 1e-6 * p.measurement_time_us;
      const int frames = static_cast<int>(std::floor(o.duration_s / T + 1e-9));
      p.frames = frames;
      FilterOptions filter_options;
      filter_options.sigma_T = sigma;
      TipErrorStats per_frame_all, filtered_all;
      std::vector<double> run_means;
      for (int r = 0; r < o.runs; ++r) {
        std::seed_seq seq{static_cast<std::uint64_t>(o.seed), static_cast<std::uint64_t>(r),
                          static_cast<std::uint64_t>(osr), static_cast<std::uint64_t>(dig_filt), std::uint64_t{1}};
        std::mt19937_64 rng(seq);
        std::normal_distribution<double> normal(0.0, 1.0);
        CcShapeEstimator<> per_frame(rig_model(candidate));
        CcShapeFilter<> filter(rig_model(candidate), filter_options);
        std::vector<Eigen::Vector3d> tip_track(frames), tip_filter(frames);
        for (int k = 0; k < frames; ++k) {
          const double t_mid = (k + 0.5) * T;
          const Eigen::Vector2d pp = motions[r](t_mid);
          Eigen::VectorXd q = model.field_T(gamma_from_phi_psi(pp[0], pp[1])) + offset;
          for (int i = 0; i < q.size(); ++i) {
            q[i] += sigma[i] * normal(rng);
            q[i] = lsb[i] * std::round(q[i] / lsb[i]);
          }
          tip_track[k] = per_frame.track(q).tip_m;
          tip_filter[k] = filter.update(q, t_mid).shape.tip_m;
        }
        TipErrorStats per_frame_run, filtered_run;
        for (std::size_t i = 0; i < eval_t.size(); ++i) {
          // The last frame completed by now: (k + 1) T <= t.
          const int k = static_cast<int>(std::floor(eval_t[i] / T + 1e-9)) - 1;
          if (k < 0 || k >= frames) continue;
          per_frame_run.add((tip_track[k] - eval_tip[r][i]).norm());
          filtered_run.add((tip_filter[k] - eval_tip[r][i]).norm());
        }
        run_means.push_back(filtered_run.mean_m);
        per_frame_all.merge(per_frame_run);
        filtered_all.merge(filtered_run);
      }
      p.per_frame_mean_tip_error_m = per_frame_all.mean_m;
      p.filtered_mean_tip_error_m = filtered_all.mean_m;
      p.filtered_max_tip_error_m = filtered_all.max_m;
      if (o.runs > 1) {
        double ss = 0.0;
        for (double m : run_means) ss += (m - filtered_all.mean_m) * (m - filtered_all.mean_m);
        p.filtered_mean_tip_error_se_m = std::sqrt(ss / (o.runs - 1) / o.runs);
      }
      if (p.current) result.current = static_cast<int>(result.settings.size());
      result.settings.push_back(p);
    }
  }
  for (std::size_t i = 0; i < result.settings.size(); ++i) {
    if (result.recommended < 0 ||
        result.settings[i].filtered_mean_tip_error_m < result.settings[result.recommended].filtered_mean_tip_error_m) {
      result.recommended = static_cast<int>(i);
    }
  }
  return result;
}

}  // namespace ballchain
