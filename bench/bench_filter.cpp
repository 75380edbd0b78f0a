// SPDX-License-Identifier: BSD-3-Clause
// ShapeFilter timings for the paper's Config I (10 balls, 4 sensors): one
// update() along a hand-like trajectory at the firmware's ~490 frames/s with
// the MLX90393 datasheet noise for its setting (3.04 / 4.63 uT), timed per
// call (median, p99 and max as counters); the IMM (default) and one model;
// a re-initialisation (cold start inside update()); and the offline RTS
// smoother per frame.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <random>
#include <vector>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_filter.hpp"

namespace {

using ballchain::kPi;
using Filter = ballchain::CcShapeFilter<12>;
using Channels = Filter::Channels;

ballchain::Setup paper_setup() { return ballchain::load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"); }

struct Recording {
  std::vector<Channels> q_T;
  std::vector<double> t_s;
};

// 8 s at 2033 us a frame: psi 0.4 -> 1.6 -> 0.4 rad while phi turns, with a
// 1 s hold in the middle; datasheet noise per axis.
const Recording& recording() {
  static const Recording rec = [] {
    const ballchain::CcFieldModel model(rig_model(paper_setup()));
    const ballchain::SensorNoise noise = ballchain::default_sensor_noise_T();
    std::mt19937 rng(1);
    std::normal_distribution<double> unit(0.0, 1.0);
    Recording r;
    const double period_s = 1e-6 * ballchain::mlx90393_measurement_time_us(0, 2);
    for (double t = 0.0; t < 8.0; t += period_s) {
      const double s = t < 3.5 ? t / 3.5 : t < 4.5 ? 1.0 : 1.0 - (t - 4.5) / 3.5;
      Channels q;
      model.evaluate(ballchain::gamma_from_phi_psi(0.8 * std::sin(kPi * s), 0.4 + 1.2 * std::sin(0.5 * kPi * s)), q);
      for (int c = 0; c < 12; ++c) q[c] += (c % 3 == 2 ? noise.sigma_z_T : noise.sigma_xy_T) * unit(rng);
      r.q_T.push_back(q);
      r.t_s.push_back(t);
    }
    return r;
  }();
  return rec;
}

void report_percentiles(benchmark::State& state, std::vector<double>& frame_ns) {
  std::sort(frame_ns.begin(), frame_ns.end());
  state.counters["p50_us"] = frame_ns[frame_ns.size() / 2] * 1e-3;
  state.counters["p99_us"] = frame_ns[frame_ns.size() * 99 / 100] * 1e-3;
  state.counters["max_us"] = frame_ns.back() * 1e-3;
}

void filter_benchmark(benchmark::State& state, const ballchain::FilterOptions& options) {
  Filter filter(rig_model(paper_setup()), options);
  const Recording& rec = recording();
  std::vector<double> frame_ns;
  frame_ns.reserve(1 << 20);
  std::size_t i = 0;
  double lap_s = 0.0;  // the times keep increasing across laps of the recording
  long linearisations = 0;
  for (auto _ : state) {
    const auto start = std::chrono::steady_clock::now();
    const ballchain::FilterEstimate e = filter.update(rec.q_T[i], rec.t_s[i] + lap_s);
    const auto stop = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(e.shape.tip_m);
    linearisations += e.shape.iterations;
    if (frame_ns.size() < frame_ns.capacity()) frame_ns.push_back(std::chrono::duration<double, std::nano>(stop - start).count());
    if (++i == rec.q_T.size()) {
      i = 0;
      lap_s += rec.t_s.back() + 1e-6 * ballchain::mlx90393_measurement_time_us(0, 2);  // the shape ends where it began
    }
  }
  report_percentiles(state, frame_ns);
  state.counters["linearisations"] = benchmark::Counter(linearisations, benchmark::Counter::kAvgIterations);
}

void BM_FilterStepImm(benchmark::State& state) { filter_benchmark(state, ballchain::FilterOptions()); }
BENCHMARK(BM_FilterStepImm);

void BM_FilterStepSingleModel(benchmark::State& state) {
  ballchain::FilterOptions options;
  options.adaptive = false;
  filter_benchmark(state, options);
}
BENCHMARK(BM_FilterStepSingleModel);

// update() that re-initialises every time (reset() before it): the cold start.
void BM_FilterReinitialise(benchmark::State& state) {
  Filter filter(rig_model(paper_setup()));
  const Recording& rec = recording();
  std::size_t i = 0;
  double t = 0.0;
  for (auto _ : state) {
    filter.reset();
    const ballchain::FilterEstimate e = filter.update(rec.q_T[i], t);
    benchmark::DoNotOptimize(e.shape.tip_m);
    i = (i + 97) % rec.q_T.size();
    t += 1e-3;
  }
}
BENCHMARK(BM_FilterReinitialise);

// Offline: filter and RTS-smooth the whole recording (3,935 frames).
void BM_FilterAndSmoothRecording(benchmark::State& state) {
  const ballchain::Setup setup = paper_setup();
  const Recording& rec = recording();
  for (auto _ : state) {
    const std::vector<ballchain::FilterEstimate> s = ballchain::filter_and_smooth<ballchain::ConstantCurvature, 12>(rig_model(setup), rec.q_T, rec.t_s);
    benchmark::DoNotOptimize(s.back().shape.tip_m);
  }
  state.counters["frames"] = static_cast<double>(rec.q_T.size());
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(rec.q_T.size()), benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_FilterAndSmoothRecording)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
