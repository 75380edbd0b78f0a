// SPDX-License-Identifier: BSD-3-Clause
// The real-time contract of ShapeFilter::update(): no heap allocation, in
// any build. Counted with allocation_counter.hpp (replaced operator
// new/delete and malloc; sanitizer hooks under ASan), which, unlike Eigen's
// malloc guard, NDEBUG does not compile out; its self-test
// (AllocationCounter.SeesEveryForm) runs in this program too.

#include <gtest/gtest.h>

#include <cstddef>
#include <limits>
#include <random>
#include <vector>

#include "allocation_counter.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/shape_filter.hpp"

namespace ballchain {
namespace {

using Counting = ballchain::testing::AllocationCounter;

template <int N>
void run_without_heap(const FilterOptions& options) {
  const Setup setup = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  CcShapeFilter<N> filter(rig_model(setup), options);
  const CcFieldModel& model = filter.model();
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 3e-6);
  // A sweep to the bend limit and beyond, an outlier, a NaN sensor, a
  // frozen clock (time faults, then a re-initialisation), a jump
  // (re-initialisation by rejections), a time gap (re-initialisation), a
  // frame with too few channels.
  std::vector<typename CcShapeFilter<N>::Channels> q;
  std::vector<double> t;
  for (int i = 0; i < 400; ++i) {
    typename CcShapeFilter<N>::Channels s(12);
    double psi = std::min(3.3, 0.4 + 0.01 * i), phi = 0.3;
    if (i >= 300) {
      psi = 1.0;
      phi = 0.3 + kPi;
    }
    model.evaluate(gamma_from_phi_psi(phi, psi), s);
    for (int c = 0; c < 12; ++c) s[c] += noise(rng);
    if (i == 100) s.template segment<3>(6).array() += 500e-6;
    if (i >= 150 && i < 200) s.template segment<3>(3).setConstant(std::numeric_limits<double>::quiet_NaN());
    if (i == 250) s.setConstant(std::numeric_limits<double>::quiet_NaN());
    q.push_back(s);
    t.push_back(i >= 200 && i < 220 ? t.back() : i * 2.033e-3 + (i >= 350 ? 1.0 : 0.0));
  }
  const FilterEstimate first = filter.update(q[0], t[0]);
  ASSERT_EQ(first.status, FilterStatus::kInitialised);
  int gated = 0, reinit = 0, predicted = 0, boundary = 0, nis_high = 0, time_faults = 0;
  long allocations = 0;
  {
    Counting c;
    for (std::size_t i = 1; i < q.size(); ++i) {
      const FilterEstimate e = filter.update(q[i], t[i], i == 120 ? 0x7 : 0);
      gated += e.gated;
      reinit += e.reinitialised;
      nis_high += e.reinit_cause == FilterReinitCause::kNisHigh;
      predicted += e.status == FilterStatus::kPredicted;
      time_faults += e.status == FilterStatus::kTimeFault;
      boundary += psi_from_gamma(e.shape.params) > kPi - 1e-4;
    }
    filter.reset();
    const FilterEstimate again = filter.update(q[0], 10.0);
    reinit += again.reinitialised;
    allocations = c.count();
  }
  EXPECT_EQ(allocations, 0) << "update() allocated";
  if (options.gate_innovations) {
    EXPECT_GE(gated, 1);
  } else {
    EXPECT_GE(nis_high, 1);  // the running-NIS check's cold start ran too
  }
  EXPECT_GE(reinit, 4);  // after the frozen clock, the jump, the gap, reset()
  EXPECT_EQ(time_faults, 20);
  EXPECT_EQ(predicted, 1);
  EXPECT_GE(boundary, 10);
}

TEST(NoMalloc, FixedSizeImm) { run_without_heap<12>(FilterOptions()); }
TEST(NoMalloc, DynamicSizeImm) { run_without_heap<Eigen::Dynamic>(FilterOptions()); }
TEST(NoMalloc, FixedSizeImmGateOff) {
  FilterOptions o;
  o.gate_innovations = false;
  run_without_heap<12>(o);
}
TEST(NoMalloc, FixedSizeSingleModel) {
  FilterOptions o;
  o.adaptive = false;
  run_without_heap<12>(o);
}

}  // namespace
}  // namespace ballchain
