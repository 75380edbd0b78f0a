// SPDX-License-Identifier: BSD-3-Clause
// Writes the golden replay (golden_replay.hpp): the seeded recording and
// today's estimates of it. Not a test; run it only when the estimates are
// meant to change, and say why in the commit:
//   build/release/test/golden/make_golden_replay
#include <cmath>
#include <cstdio>
#include <random>

#include "ballchain/simulated_rig.hpp"
#include "golden_replay.hpp"

namespace {

using ballchain::FieldSample;

double smoothstep(double s) {
  s = std::clamp(s, 0.0, 1.0);
  return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
}

// A hand's motion over 3 s: phi and psi sweep, then psi bends 0.8 rad in
// 0.3 s (a quick move) from t = 2 s.
Eigen::Vector2d shape_at(double t_s, double* phi_rad, double* psi_rad) {
  *phi_rad = 0.8 * std::sin(0.9 * t_s);
  *psi_rad = 0.9 + 0.5 * std::sin(1.7 * t_s) + 0.8 * smoothstep((t_s - 2.0) / 0.3);
  return ballchain::gamma_from_phi_psi(*phi_rad, *psi_rad);
}

// 340 frames/s with +-20 us of jitter; the datasheet's noise and
// quantisation; sensor 2 missing (NaN) for 20 frames from frame 500.
std::vector<FieldSample> record(const ballchain::Setup& setup) {
  ballchain::RigErrorModel errors = ballchain::RigErrorModel().only("sensor_noise");
  errors.earth_field_T = 0.0;
  errors.board_offset_sigma_T = 0.0;
  const ballchain::SimulatedRig rig(setup, errors);
  std::mt19937_64 rng(20261219);
  std::uniform_real_distribution<double> jitter(-20e-6, 20e-6);
  std::vector<FieldSample> frames;
  for (double t = 0.0; t < 3.0; t += 1.0 / 340.0 + jitter(rng)) {
    double phi = 0, psi = 0;
    FieldSample f;
    f.field_T = rig.frame(shape_at(t, &phi, &psi), rng);
    if (frames.size() >= 500 && frames.size() < 520) f.field_T.segment(6, 3).setConstant(std::nan(""));
    f.phi_deg = phi / ballchain::kRadPerDeg;
    f.psi_deg = psi / ballchain::kRadPerDeg;
    f.t_s = t;
    frames.push_back(f);
  }
  return frames;
}

}  // namespace

int main() {
  namespace golden = ballchain::golden;
  const ballchain::Setup setup = ballchain::load_setup(golden::setup_path());
  ballchain::write_field_csv(golden::recording_path(), record(setup), setup.num_sensors());
  // Estimated from the file as written (and read back), as the test does.
  const auto frames = ballchain::read_field_csv(golden::recording_path(), setup.num_sensors());
  const golden::Estimates e = golden::estimate(setup, frames);
  golden::write(golden::estimates_path("track"), e.track);
  golden::write(golden::estimates_path("filter"), e.filter);
  golden::write(golden::estimates_path("smooth"), e.smooth);
  std::printf("make_golden_replay: %zu frames to %s and its estimates\n", frames.size(),
              golden::recording_path().c_str());
  return 0;
}
