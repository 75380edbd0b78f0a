// SPDX-License-Identifier: BSD-3-Clause
// `tare`: frames with the chain absent -> per-sensor background offsets and
// each channel's noise (its standard deviation, `noise_T`), written into a
// complete setup file (docs/design.md sections 4 and 7, docs/setup.md).

#include <iostream>
#include <string>

#include "ballchain/analysis.hpp"
#include "ballchain/atomic_file.hpp"
#include "ballchain/calibration.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {

void add_tare_command(CLI::App& app, Runner& run) {
  struct Options {
    CommonOptions common;
    std::string data_path;
    std::string out_path;
    bool force = false;
  };
  auto options = std::make_shared<Options>();
  CLI::App* sub = app.add_subcommand(
      "tare", "Per-sensor background offsets and reading noise (noise_T) from frames with the chain absent");
  add_common_options(*sub, options->common);
  sub->add_option("--data", options->data_path, "Field CSV of frames with the chain absent (labels empty)")->required();
  sub->add_option("--out", options->out_path, "Setup file to write (the input setup with the offsets and noise)")
      ->required();
  sub->add_flag("--force", options->force,
                "Write the setup even when the tare looks wrong (spread far above the sensor noise, saturated readings)");
  set_work(*sub, run, options->common, [options](Setup& setup, RecordWriter& out) {
    const std::vector<FieldSample> samples = read_field_csv(options->data_path, setup.num_sensors());
    std::vector<Eigen::VectorXd> frames;
    for (const FieldSample& sample : samples) {
      if (sample.labelled()) {
        throw InputError(options->data_path, "line " + std::to_string(sample.line) +
                                                 ": labelled (phi_deg, psi_deg given); tare takes frames with the "
                                                 "chain absent, labels empty");
      }
      frames.push_back(sample.field_T);
    }
    TareResult tare;
    try {
      tare = compute_tare(setup, frames);
    } catch (const CalibrationError& e) {
      throw InputError(options->data_path, e.what());
    }
    // A tare taken with the chain present (or a field that moved) would be
    // written as offsets and noise no later run can undo: refuse it.
    const std::vector<std::string> warnings = tare_warnings(setup, tare);
    for (const std::string& w : warnings) std::cerr << "ballchain_analyze: " << w << "\n";
    if (!warnings.empty() && !options->force) {
      std::cerr << "ballchain_analyze: tare: " << options->out_path << " not written (--force writes it anyway)\n";
      return 1;
    }
    apply_tare(setup, tare);
    write_calibrated_setup(setup, options->out_path);  // FileWriteError: exit 1, the input was fine
    // The report, after the file is written: with --csv the residual
    // columns repeat on every sensor row (CSV has one header).
    const Eigen::VectorXd datasheet = datasheet_noise_T(setup);
    for (int j = 0; j < setup.num_sensors(); ++j) {
      nlohmann::ordered_json r;
      r["sensor"] = setup.sensors[j].name;
      r["offset_T"] = to_json(tare.offset_T[j]);
      r["std_T"] = to_json(tare.std_T[j]);
      if (tare.noise_T[j]) r["noise_T"] = to_json(*tare.noise_T[j]);
      // The datasheet's figure at the sensor's settings, for comparison.
      r["datasheet_noise_T"] = to_json(datasheet.segment<3>(3 * j));
      if (options->common.csv) {
        r["frames"] = tare.frames;
        r["residual_rms_before_T"] = tare.rms_before_T;
        r["residual_rms_after_T"] = tare.rms_after_T;
      }
      out.write(r);
    }
    if (!options->common.csv) {
      nlohmann::ordered_json r;
      r["frames"] = tare.frames;
      r["residual_rms_before_T"] = tare.rms_before_T;
      r["residual_rms_after_T"] = tare.rms_after_T;
      r["out"] = options->out_path;
      out.write(r);
    }
    return 0;
  });
}

}  // namespace ballchain::analyze
