// SPDX-License-Identifier: BSD-3-Clause
// The real-time contract: track() and estimate() allocate nothing, in any
// build. Counted with allocation_counter.hpp (replaced operator new/delete
// and malloc; sanitizer hooks under ASan), which, unlike Eigen's malloc
// guard, is not compiled out by NDEBUG and sees std:: containers too.
#include <gtest/gtest.h>

#include <limits>
#include <vector>

#include "allocation_counter.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"

namespace ballchain {
namespace {

using ballchain::testing::AllocationCounter;

template <int N>
void run_without_heap(const ballchain::Setup& setup) {
  CcShapeEstimator<N> estimator(rig_model(setup));
  const CcFieldModel& model = estimator.model();
  // A sweep out to psi = 180 deg (boundary solves), a jump back (lost track,
  // cold start inside track()), and a NaN channel.
  std::vector<typename CcShapeEstimator<N>::Channels> samples;
  for (int i = 0; i < 50; ++i) {
    typename CcShapeEstimator<N>::Channels q(12);
    const double psi = i < 40 ? std::min(kPi, 0.085 * i) : 2.6;
    const double phi = i < 40 ? 0.05 * i : 0.3 + kPi;  // then the other side
    model.evaluate(gamma_from_phi_psi(phi, psi), q);
    if (i >= 36 && i < 40) model.evaluate(gamma_from_phi_psi(0.05 * i, kPi + 0.1), q);  // beyond the bound
    samples.push_back(q);
  }
  samples[30][3] = std::numeric_limits<double>::quiet_NaN();
  int converged = 0, recovered = 0, on_boundary = 0, cold_starts = 0;
  long track_allocations = 0, estimate_allocations = 0;
  ShapeEstimate cold;
  {
    AllocationCounter counter;  // from the first call on (its cold start too)
    for (const auto& q : samples) {
      const ShapeEstimate e = estimator.track(q);
      converged += e.status == EstimateStatus::kConverged;
      recovered += e.lost_track_recovered;
      cold_starts += e.cold_start;
      on_boundary += psi_from_gamma(e.params) > kPi - 1e-12;
    }
    track_allocations = counter.count();
  }
  {
    AllocationCounter counter;
    cold = estimator.estimate(samples[45]);
    estimate_allocations = counter.count();
  }
  EXPECT_EQ(track_allocations, 0) << "track() allocated";
  EXPECT_EQ(estimate_allocations, 0) << "estimate() allocated";
  EXPECT_EQ(converged, 50);
  // The first track() ran the cold start inside track(), under the counter.
  EXPECT_GE(cold_starts, 1);
  // Without a gain table the jump is detected as a lost track: the cold-start
  // fallback ran under the counter too.
  if (setup.region_gains.empty()) {
    EXPECT_GE(recovered, 1);
    EXPECT_GE(cold_starts, 2);
  }
  EXPECT_GE(on_boundary, 4);
  EXPECT_EQ(cold.status, EstimateStatus::kConverged);
  EXPECT_TRUE(cold.cold_start);
}

ballchain::Setup config_I() { return load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"); }

ballchain::Setup with_region_gains() {
  ballchain::Setup setup = config_I();
  for (int k = 0; k <= 6; ++k) {
    setup.region_gains.push_back({gamma_from_phi_psi(0.0, k * kPi / 6), Eigen::VectorXd::Constant(12, 2e6)});
  }
  return setup;
}

TEST(NoMalloc, FixedSizeTrackAndEstimate) { run_without_heap<12>(config_I()); }
TEST(NoMalloc, FixedSizeWithAlgorithm1) { run_without_heap<12>(with_region_gains()); }
TEST(NoMalloc, DynamicSizeTrackAndEstimate) { run_without_heap<Eigen::Dynamic>(config_I()); }
TEST(NoMalloc, DynamicSizeWithAlgorithm1) { run_without_heap<Eigen::Dynamic>(with_region_gains()); }

}  // namespace
}  // namespace ballchain
