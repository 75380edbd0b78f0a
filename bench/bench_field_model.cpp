// SPDX-License-Identifier: BSD-3-Clause
// q(gamma) and q plus J_q_gamma for the paper's Config I (10 balls, 4
// sensors), fixed-size outputs as the estimator uses them.

#include <benchmark/benchmark.h>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"

namespace {

const ballchain::CcFieldModel& paper_model() {
  static const ballchain::CcFieldModel model(ballchain::rig_model(ballchain::load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml")));
  return model;
}

void BM_Field(benchmark::State& state) {
  const auto& model = paper_model();
  Eigen::Vector2d gamma = ballchain::gamma_from_phi_psi(0.5, 1.2);
  Eigen::Matrix<double, 12, 1> q;
  for (auto _ : state) {
    benchmark::DoNotOptimize(gamma);
    model.evaluate(gamma, q);
    benchmark::DoNotOptimize(q);
  }
}
BENCHMARK(BM_Field);

void BM_FieldAndJacobian(benchmark::State& state) {
  const auto& model = paper_model();
  Eigen::Vector2d gamma = ballchain::gamma_from_phi_psi(0.5, 1.2);
  Eigen::Matrix<double, 12, 1> q;
  Eigen::Matrix<double, 12, 2> J;
  for (auto _ : state) {
    benchmark::DoNotOptimize(gamma);
    model.evaluate(gamma, q, &J);
    benchmark::DoNotOptimize(q);
    benchmark::DoNotOptimize(J);
  }
}
BENCHMARK(BM_FieldAndJacobian);

}  // namespace

BENCHMARK_MAIN();
