// SPDX-License-Identifier: BSD-3-Clause
// An outside project: one call into every installed component, each checked.
#include <ballchain/analysis.hpp>
#include <ballchain/calib_files.hpp>
#include <ballchain/calibration.hpp>
#include <ballchain/field_model.hpp>
#include <ballchain/io/serial_port.hpp>
#include <ballchain/setup.hpp>
#include <ballchain/simulated_rig.hpp>
#include <ballchain/version.hpp>
#include <ballchain/wire.h>

#include <cmath>
#include <cstring>
#include <iostream>
#include <random>

int main() {
  int failures = 0;
  auto check = [&failures](bool ok, const char* what) {
    if (!ok) {
      std::cerr << "consumer: " << what << " failed\n";
      ++failures;
    }
  };
  check(std::strcmp(ballchain::kVersion, BALLCHAIN_VERSION_STRING) == 0 && BALLCHAIN_VERSION_MAJOR >= 0, "version");
  // setup: the installed setup files, found by the library and by CMake.
  check(ballchain::calib_dir() == CALIB_DIR, "calib_dir() is the installed share/ballchain/calib");
  const ballchain::Setup setup = ballchain::load_setup(ballchain::calib_file("paper_config_I.yaml"));
  // model: Config I's chain points down from 150 mm, L = 63.5 mm.
  const ballchain::CcFieldModel model(ballchain::rig_model(setup));
  check(std::abs(model.tip_m(Eigen::Vector2d::Zero()).z() - (0.150 - setup.chain.length_m())) < 1e-12, "model tip");
  // simulation + calibration: a tare of a noiseless rig finds its background.
  ballchain::Setup truth = setup;
  truth.sensors[0].offset_T = Eigen::Vector3d(1e-5, -2e-5, 3e-5);
  const ballchain::SimulatedRig rig(truth, ballchain::RigErrorModel::none());
  std::mt19937_64 rng(1);
  const ballchain::TareResult tare = ballchain::compute_tare(setup, {rig.empty_frame(rng), rig.empty_frame(rng)});
  check((tare.offset_T[0] - truth.sensors[0].offset_T).norm() < 1e-12, "simulation + tare");
  // analysis
  const double chi = ballchain::observability_chi(model, ballchain::gamma_from_phi_psi(0.3, 1.0));
  check(chi > 0.0 && chi <= 1.0, "observability");
  // io + wire: a missing device is a one-line SerialError; the wire library frames a payload.
  bool refused = false;
  try {
    ballchain::io::SerialPort port;
    port.open("/nonexistent/ttyACM9", 115200);
  } catch (const ballchain::io::SerialError& e) {
    refused = std::strstr(e.what(), "/nonexistent/ttyACM9") != nullptr;
  }
  check(refused, "io: SerialError names the device");
  std::uint8_t frame[64];
  const std::uint8_t payload[2] = {1, 2};
  check(ballchain_wire_encode(0x01, payload, sizeof payload, frame, sizeof frame) > sizeof payload, "wire encode");
  std::cout << "ballchain " << ballchain::kVersion << ": every component answered, " << failures << " failures\n";
  return failures == 0 ? 0 : 1;
}
