// SPDX-License-Identifier: BSD-3-Clause
// `sensitivity`: the paper's Monte Carlo of tip error against noise level
// (docs/design.md sections 2 and 7). Progress on stderr.

#include <iostream>

#include "ballchain/analysis.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {

void add_sensitivity_command(CLI::App& app, Runner& run) {
  struct Options {
    CommonOptions common;
    std::vector<double> noise_pct{0.0, 5.0, 10.0};
    int samples = 100;
    std::uint64_t seed = 1;
    std::string reference = "norm";
    bool quiet = false;
  };
  auto options = std::make_shared<Options>();
  CLI::App* sub = app.add_subcommand(
      "sensitivity",
      "The paper's Monte Carlo: noise of sigma = pct/3 % of the field, (phi, psi) = (j 90, k 30) deg, j = 0..2, "
      "k = -6..6; max and mean tip error in % of the chain length");
  add_common_options(*sub, options->common);
  // Ranges: the library's rule (sensitivity_options_error), the one the Python package applies too.
  sub->add_option("--noise-pct", options->noise_pct,
                  "Noise levels in [0, 1000], comma separated (\"5\" = 3 sigma of 5 %)")
      ->delimiter(',')
      ->capture_default_str();
  sub->add_option("--samples", options->samples, "Noisy samples per configuration and level, >= 1")
      ->capture_default_str();
  sub->add_option("--seed", options->seed, "Random seed (results are reproducible)")->capture_default_str();
  sub->add_option("--noise-reference", options->reference,
                  "norm: sigma = pct/300 |q| on every channel (docs/design.md); channel: pct/300 |q_i| per channel")
      ->check(CLI::IsMember({"norm", "channel"}))
      ->capture_default_str();
  sub->add_flag("--quiet", options->quiet, "No progress on stderr");
  set_work(*sub, run, options->common, [options](const Setup& setup, RecordWriter& out) {
    SensitivityOptions s;
    s.noise_pct = options->noise_pct;
    s.samples = options->samples;
    s.seed = options->seed;
    s.reference = options->reference == "channel" ? NoiseReference::kChannel : NoiseReference::kFieldNorm;
    if (const std::string error = sensitivity_options_error(s); !error.empty()) throw InputError(error);  // exit 2
    if (!options->quiet) {
      s.progress = [](int done, int total) {
        std::cerr << "\rsensitivity: " << done << "/" << total << " configurations" << (done == total ? "\n" : "")
                  << std::flush;
      };
    }
    const std::vector<SensitivityRow> rows = sensitivity_analysis(setup, s);
    for (const SensitivityRow& r : rows) {
      nlohmann::ordered_json record;
      record["phi_deg"] = r.phi_deg;
      record["psi_deg"] = r.psi_deg;
      record["noise_pct"] = r.noise_pct;
      record["max_tip_error_pct"] = r.max_tip_error_pct;
      record["mean_tip_error_pct"] = r.mean_tip_error_pct;
      out.write(record);
    }
    return 0;
  });
}

}  // namespace ballchain::analyze
