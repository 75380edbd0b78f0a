// SPDX-License-Identifier: BSD-3-Clause
// The golden replay (golden_replay.hpp): today's per-frame, filtered and
// smoothed estimates of the committed recording equal the committed ones,
// row by row: the same statuses, gamma and tip within 1e-7 (rad, m), the
// tip's sigma within 1e-6 of itself. A refactoring that is meant to change
// nothing must keep this passing; one that changes the estimates
// regenerates the files with make_golden_replay and says why.
#include <gtest/gtest.h>

#include "golden_replay.hpp"

namespace {

namespace golden = ballchain::golden;

class GoldenReplay : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const ballchain::Setup setup = ballchain::load_setup(golden::setup_path());
    frames_ = ballchain::read_field_csv(golden::recording_path(), setup.num_sensors());
    today_ = golden::estimate(setup, frames_);
  }
  static void expect_same(const std::string& kind, const std::vector<golden::Row>& today) {
    const std::vector<golden::Row> committed = golden::read(golden::estimates_path(kind));
    ASSERT_EQ(today.size(), committed.size()) << kind;
    int differ = 0;
    for (std::size_t k = 0; k < today.size() && differ < 5; ++k) {
      const golden::Row& a = today[k];
      const golden::Row& b = committed[k];
      const bool same = a.status == b.status && a.filter_status == b.filter_status &&
                        (a.gamma - b.gamma).cwiseAbs().maxCoeff() <= golden::kGoldenGammaRad &&
                        (a.tip_m - b.tip_m).cwiseAbs().maxCoeff() <= golden::kGoldenTipM &&
                        ((a.tip_std_m - b.tip_std_m).array().abs() <=
                         golden::kGoldenRelativeStd * b.tip_std_m.array().abs() + 1e-15)
                            .all();
      if (same) continue;
      ++differ;
      ADD_FAILURE() << kind << " row " << k << " (t " << b.t_s << " s): status " << a.status << "/" << a.filter_status
                    << " (golden " << b.status << "/" << b.filter_status << "), gamma " << a.gamma.transpose()
                    << " (golden " << b.gamma.transpose() << "), tip " << a.tip_m.transpose() << " (golden "
                    << b.tip_m.transpose() << "), tip sigma " << a.tip_std_m.transpose() << " (golden "
                    << b.tip_std_m.transpose() << ")";
    }
  }
  static std::vector<ballchain::FieldSample> frames_;
  static golden::Estimates today_;
};
std::vector<ballchain::FieldSample> GoldenReplay::frames_;
golden::Estimates GoldenReplay::today_;

TEST_F(GoldenReplay, TheRecordingIsTheCommittedOne) {
  ASSERT_EQ(frames_.size(), 1020u);
  for (const auto& f : frames_) ASSERT_TRUE(f.t_s.has_value() && f.labelled());
}

TEST_F(GoldenReplay, PerFrameEstimatesAreTheCommittedOnes) { expect_same("track", today_.track); }
TEST_F(GoldenReplay, FilteredEstimatesAreTheCommittedOnes) { expect_same("filter", today_.filter); }
TEST_F(GoldenReplay, SmoothedEstimatesAreTheCommittedOnes) { expect_same("smooth", today_.smooth); }

}  // namespace
