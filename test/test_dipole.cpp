// SPDX-License-Identifier: BSD-3-Clause
// Dipole field against magpylib (independent implementation; vectors made by
// scripts/make_dipole_vectors.py), against the textbook closed forms on the
// axis and in the equatorial plane, and its Jacobians against ceres::Jet.

#include "ballchain/dipole.hpp"

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

namespace ballchain {
namespace {

struct MagpylibCase {
  Eigen::Vector3d ball_m, moment_Am2, sensor_m, B_T;
};

std::vector<MagpylibCase> read_magpylib_cases() {
  std::ifstream file(BALLCHAIN_TEST_DATA_DIR "/dipole_magpylib.csv");
  std::vector<MagpylibCase> cases;
  std::string line;
  bool header_seen = false;
  while (std::getline(file, line)) {
    if (line.empty() || line[0] == '#') continue;
    if (!header_seen) {
      header_seen = true;
      continue;
    }
    std::stringstream row(line);
    double v[12];
    for (double& x : v) {
      std::string cell;
      std::getline(row, cell, ',');
      x = std::stod(cell);
    }
    cases.push_back({Eigen::Vector3d(v[0], v[1], v[2]), Eigen::Vector3d(v[3], v[4], v[5]),
                     Eigen::Vector3d(v[6], v[7], v[8]), Eigen::Vector3d(v[9], v[10], v[11])});
  }
  return cases;
}

TEST(Dipole, AgreesWithMagpylibSphere) {
  const std::vector<MagpylibCase> cases = read_magpylib_cases();
  ASSERT_GE(cases.size(), 200u) << "test/data/dipole_magpylib.csv missing or short";
  double worst = 0.0;
  for (const MagpylibCase& c : cases) {
    const Eigen::Vector3d B = dipole_field_T<double>(c.sensor_m - c.ball_m, c.moment_Am2);
    const double rel = (B - c.B_T).norm() / c.B_T.norm();
    worst = std::max(worst, rel);
    EXPECT_LT(rel, 1e-12) << "ball " << c.ball_m.transpose() << " sensor " << c.sensor_m.transpose();
  }
  std::cout << "worst relative difference to magpylib over " << cases.size() << " cases: " << worst << "\n";
}

TEST(Dipole, ClosedFormOnAxisAndEquator) {
  const double mu = 0.1408;
  const Eigen::Vector3d m(0.0, 0.0, mu);
  for (double z : {0.01, 0.0405, 0.15}) {
    // On the axis: B = mu0/(4 pi) 2 m / z^3, along m.
    const Eigen::Vector3d B_axis = dipole_field_T<double>(Eigen::Vector3d(0, 0, -z), m);
    EXPECT_NEAR(B_axis.z(), 2e-7 * mu / (z * z * z), 1e-15 * std::abs(B_axis.z()));
    EXPECT_EQ(B_axis.x(), 0.0);
    // Equatorial plane: B = -mu0/(4 pi) m / r^3, antiparallel to m.
    const Eigen::Vector3d B_eq = dipole_field_T<double>(Eigen::Vector3d(z * 0.6, z * 0.8, 0.0), m);
    EXPECT_NEAR(B_eq.z(), -1e-7 * mu / (z * z * z), 1e-15 * std::abs(B_eq.z()));
    EXPECT_NEAR(B_eq.head<2>().norm(), 0.0, 1e-15 * std::abs(B_eq.z()));
  }
}

TEST(Dipole, JacobiansMatchJetAutodiff) {
  using Jet = ceres::Jet<double, 6>;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.1, 0.1);
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::Vector3d r(u(rng), u(rng), u(rng) + 0.2);
    const Eigen::Vector3d m(u(rng), u(rng), u(rng));
    Vector3<Jet> r_jet, m_jet;
    for (int i = 0; i < 3; ++i) {
      r_jet[i] = Jet(r[i], i);
      m_jet[i] = Jet(m[i], 3 + i);
    }
    const Vector3<Jet> B_jet = dipole_field_T<Jet>(r_jet, m_jet);
    Matrix3<double> J_B_r, J_B_m;
    const Eigen::Vector3d B = dipole_field_T<double>(r, m, &J_B_r, &J_B_m);
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(B[i], B_jet[i].a, 1e-15 * B.norm());
      for (int k = 0; k < 3; ++k) {
        EXPECT_NEAR(J_B_r(i, k), B_jet[i].v[k], 1e-12 * J_B_r.norm());
        EXPECT_NEAR(J_B_m(i, k), B_jet[i].v[3 + k], 1e-12 * J_B_m.norm());
      }
    }
    // The kernel as the chain model calls it: two perturbation columns at
    // once, row-major, accumulated onto what is already there.
    using Cols = Eigen::Matrix<double, 3, 2, Eigen::RowMajor>;
    const Cols V = Cols::Random(), W = Cols::Random(), before = Cols::Random();
    Cols dB = before;
    add_dipole_jacobian_unscaled(dipole_terms(r, m), r, m, V, W, dB);
    const Cols expected = J_B_r * V + J_B_m * W;
    EXPECT_LT((kMu0Over4Pi * (dB - before) - expected).norm(), 1e-13 * expected.norm());
  }
}

}  // namespace
}  // namespace ballchain
