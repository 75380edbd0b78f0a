// SPDX-License-Identifier: BSD-3-Clause
// ShapeEstimator timings for the paper's Config I (10 balls, 4 sensors):
// track() along a 1 kHz trajectory with 1 uT noise (median and p99 of the
// per-frame time as counters), the cold start, Algorithm 1 with N = 2, and
// for reference the same warm-started solve through ceres::Problem.

#include <benchmark/benchmark.h>
#include <ceres/ceres.h>

#include <algorithm>
#include <chrono>
#include <random>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"

namespace {

using ballchain::kPi;
using Estimator = ballchain::CcShapeEstimator<12>;
using Channels = Estimator::Channels;

ballchain::Setup paper_setup() { return ballchain::load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"); }

// psi sweeps 0 -> 180 deg and back while phi turns, sampled at 1 kHz for
// 4 s, with 1 uT white noise per channel (the MLX90393's order of noise).
const std::vector<Channels>& trajectory_samples() {
  static const std::vector<Channels> samples = [] {
    const ballchain::CcFieldModel model(rig_model(paper_setup()));
    std::mt19937 rng(1);
    std::normal_distribution<double> noise(0.0, 1e-6);
    std::vector<Channels> out;
    const int n = 4000;
    for (int i = 0; i < n; ++i) {
      const double t = static_cast<double>(i) / n;
      Channels q;
      model.evaluate(ballchain::gamma_from_phi_psi(2.0 * kPi * t, kPi * std::sin(kPi * t)), q);
      for (int c = 0; c < 12; ++c) q[c] += noise(rng);
      out.push_back(q);
    }
    return out;
  }();
  return samples;
}

void report_percentiles(benchmark::State& state, std::vector<double>& frame_ns) {
  std::sort(frame_ns.begin(), frame_ns.end());
  state.counters["p50_us"] = frame_ns[frame_ns.size() / 2] * 1e-3;
  state.counters["p99_us"] = frame_ns[frame_ns.size() * 99 / 100] * 1e-3;
  state.counters["max_us"] = frame_ns.back() * 1e-3;
}

void track_benchmark(benchmark::State& state, const ballchain::Setup& setup) {
  Estimator estimator(rig_model(setup));
  const auto& samples = trajectory_samples();
  std::vector<double> frame_ns;
  frame_ns.reserve(1 << 20);
  std::size_t i = 0;
  int iterations = 0;
  for (auto _ : state) {
    const auto start = std::chrono::steady_clock::now();
    const ballchain::ShapeEstimate e = estimator.track(samples[i]);
    const auto stop = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(e.tip_m);
    iterations += e.iterations;
    if (frame_ns.size() < frame_ns.capacity()) frame_ns.push_back(std::chrono::duration<double, std::nano>(stop - start).count());
    i = (i + 1) % samples.size();
  }
  report_percentiles(state, frame_ns);
  state.counters["lm_iterations"] = benchmark::Counter(iterations, benchmark::Counter::kAvgIterations);
}

void BM_Track(benchmark::State& state) { track_benchmark(state, paper_setup()); }
BENCHMARK(BM_Track);

// Algorithm 1 with N = 2 over a table of 37 regions (the paper's grid).
void BM_TrackAlgorithm1(benchmark::State& state) {
  ballchain::Setup setup = paper_setup();
  setup.estimator.reweighting_passes = 2;
  for (int j = 0; j < 4; ++j) {
    for (int k = (j == 0 ? 0 : 1); k <= 6; ++k) {
      ballchain::RegionGain g;
      g.gamma = ballchain::gamma_from_phi_psi(j * kPi / 2, k * kPi / 6);
      g.gain = Eigen::VectorXd::Constant(12, 1e6).cwiseProduct(Eigen::VectorXd::LinSpaced(12, 0.5, 1.5));
      setup.region_gains.push_back(g);
    }
  }
  track_benchmark(state, setup);
}
BENCHMARK(BM_TrackAlgorithm1);

void BM_ColdStart(benchmark::State& state) {
  Estimator estimator(rig_model(paper_setup()));
  const auto& samples = trajectory_samples();
  std::vector<double> frame_ns;
  frame_ns.reserve(1 << 16);
  std::size_t i = 0;
  for (auto _ : state) {
    const auto start = std::chrono::steady_clock::now();
    const ballchain::ShapeEstimate e = estimator.estimate(samples[i]);
    const auto stop = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(e.tip_m);
    if (frame_ns.size() < frame_ns.capacity()) frame_ns.push_back(std::chrono::duration<double, std::nano>(stop - start).count());
    i = (i + 97) % samples.size();
  }
  report_percentiles(state, frame_ns);
}
BENCHMARK(BM_ColdStart);

// The same weighted residual as ShapeEstimator's, as a Ceres cost function
// with the analytic Jacobian.
class FieldCost : public ceres::SizedCostFunction<12, 2> {
 public:
  FieldCost(const ballchain::CcFieldModel& model, const Channels& q_meas) : model_(model), q_meas_(q_meas) {}
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const Eigen::Vector2d gamma(parameters[0][0], parameters[0][1]);
    Eigen::Map<Channels> r(residuals);
    if (jacobians != nullptr && jacobians[0] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 12, 2, Eigen::RowMajor>> J(jacobians[0]);
      Eigen::Matrix<double, 12, 2> J_col;
      model_.evaluate(gamma, r, &J_col);
      J = J_col / ballchain::kDefaultGainScale_T;
    } else {
      model_.evaluate(gamma, r);
    }
    r = (r - q_meas_) / ballchain::kDefaultGainScale_T;
    return true;
  }

 private:
  const ballchain::CcFieldModel& model_;
  Channels q_meas_;
};

void BM_CeresProblemWarmStart(benchmark::State& state) {
  const ballchain::CcFieldModel model(rig_model(paper_setup()));
  const auto& samples = trajectory_samples();
  Estimator reference(rig_model(paper_setup()));
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.logging_type = ceres::SILENT;
  options.minimizer_progress_to_stdout = false;
  std::size_t i = 0;
  Eigen::Vector2d gamma = reference.estimate(samples[0]).params;
  for (auto _ : state) {
    ceres::Problem problem;
    problem.AddResidualBlock(new FieldCost(model, samples[i]), nullptr, gamma.data());
    ceres::Solver::Summary summary;
    ceres::Solve(options, &problem, &summary);
    benchmark::DoNotOptimize(gamma);
    i = (i + 1) % samples.size();
  }
}
BENCHMARK(BM_CeresProblemWarmStart);

}  // namespace

BENCHMARK_MAIN();
