// SPDX-License-Identifier: BSD-3-Clause
// `observability`: chi = sigma_min / sigma_max of J over the (phi, psi) grid
// (docs/design.md sections 2 and 7).

#include <iostream>

#include "ballchain/analysis.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {

void add_observability_command(CLI::App& app, Runner& run) {
  struct Options {
    CommonOptions common;
    double phi_step_deg = 5.0;
    double psi_step_deg = 5.0;
  };
  auto options = std::make_shared<Options>();
  CLI::App* sub = app.add_subcommand(
      "observability", "Reciprocal condition number chi of J over phi in [-180, 180], psi in [0, 180] (ends included)");
  add_common_options(*sub, options->common);
  sub->add_option("--phi-step-deg", options->phi_step_deg, "Grid step of phi, degrees")
      ->check(finite_positive(360.0))
      ->capture_default_str();
  sub->add_option("--psi-step-deg", options->psi_step_deg, "Grid step of psi, degrees")
      ->check(finite_positive(360.0))
      ->capture_default_str();
  set_work(*sub, run, options->common, [options](const Setup& setup, RecordWriter& out) {
    std::vector<ObservabilityPoint> grid;
    try {
      grid = observability_grid(setup, options->phi_step_deg, options->psi_step_deg);
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());  // a grid too fine is bad usage: exit 2
    }
    for (const ObservabilityPoint& p : grid) {
      nlohmann::ordered_json record;
      record["phi_deg"] = p.phi_deg;
      record["psi_deg"] = p.psi_deg;
      record["chi_pct"] = p.chi_pct;
      out.write(record);
    }
    return 0;
  });
}

}  // namespace ballchain::analyze
