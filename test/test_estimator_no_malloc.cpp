// The real-time contract: track() and estimate() allocate nothing, proven
// with Eigen's malloc guard (EIGEN_RUNTIME_NO_MALLOC, set before Eigen).
#define EIGEN_RUNTIME_NO_MALLOC
#include <gtest/gtest.h>

#include "ballchain/setup.hpp"
#include "ballchain/shape_estimator.hpp"

namespace ballchain {
namespace {

template <int N>
void run_without_heap(const ballchain::Setup& setup) {
  ShapeEstimator<N> estimator(rig_model(setup));
  const FieldModel& model = estimator.model();
  // A sweep out to psi = 180 deg (boundary solves), a jump back (lost track,
  // cold start inside track()), and a NaN channel.
  std::vector<typename ShapeEstimator<N>::Channels> samples;
  for (int i = 0; i < 50; ++i) {
    typename ShapeEstimator<N>::Channels q(12);
    const double psi = i < 40 ? std::min(kPi, 0.085 * i) : 2.6;
    const double phi = i < 40 ? 0.05 * i : 0.3 + kPi;  // then the other side
    model.evaluate(gamma_from_phi_psi(phi, psi), q);
    if (i >= 36 && i < 40) model.evaluate(gamma_from_phi_psi(0.05 * i, kPi + 0.1), q);  // beyond the bound
    samples.push_back(q);
  }
  samples[30][3] = std::numeric_limits<double>::quiet_NaN();
  Eigen::internal::set_is_malloc_allowed(false);  // from the first call on
  int converged = 0, recovered = 0, on_boundary = 0;
  for (const auto& q : samples) {
    const ShapeEstimate e = estimator.track(q);
    converged += e.status == EstimateStatus::kConverged;
    recovered += e.lost_track_recovered;
    on_boundary += e.psi_rad > kPi - 1e-12;
  }
  const ShapeEstimate cold = estimator.estimate(samples[45]);
  Eigen::internal::set_is_malloc_allowed(true);
  EXPECT_EQ(converged, 50);
  // Without a gain table the jump is detected as a lost track, so the
  // cold-start fallback inside track() ran under the guard too.
  if (setup.region_gains.empty()) {
    EXPECT_GE(recovered, 1);
  }
  EXPECT_GE(on_boundary, 4);
  EXPECT_EQ(cold.status, EstimateStatus::kConverged);
}

TEST(NoMalloc, FixedSizeTrackAndEstimate) { run_without_heap<12>(load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml")); }

TEST(NoMalloc, WithAlgorithm1) {
  ballchain::Setup setup = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  for (int k = 0; k <= 6; ++k) {
    setup.region_gains.push_back({gamma_from_phi_psi(0.0, k * kPi / 6), Eigen::VectorXd::Constant(12, 2e6)});
  }
  run_without_heap<12>(setup);
  run_without_heap<Eigen::Dynamic>(setup);
}

TEST(NoMalloc, DynamicSizeTrackAndEstimate) {
  run_without_heap<Eigen::Dynamic>(load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml"));
}

}  // namespace
}  // namespace ballchain
