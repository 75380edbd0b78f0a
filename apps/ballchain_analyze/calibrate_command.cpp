// `calibrate`: labelled frames at known shapes -> model identification
// (moment scale, per-sensor offsets, base pose), and with --region-gains the
// paper's region gains, written into a complete setup file (docs/design.md
// sections 4 and 7). No region gains by default: on an identified model they
// make held-out tip error worse (docs/accuracy.md).

#include <iostream>
#include <set>
#include <sstream>

#include "ballchain/atomic_file.hpp"
#include "ballchain/calibration.hpp"
#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {

void add_calibrate_command(CLI::App& app, Runner& run) {
  struct Options {
    CommonOptions common;
    std::string data_path;
    std::string out_path;
    std::vector<std::string> fit{"moment", "offsets", "base_position", "base_orientation"};
    bool region_gains = false;
    bool per_ball = false;
    double huber_uT = 12.0;
    double gain_floor_uT = 0.1;
  };
  auto options = std::make_shared<Options>();
  CLI::App* sub = app.add_subcommand(
      "calibrate",
      "Model identification (moment, offsets, base pose) from labelled frames; --region-gains adds the paper's gains");
  add_common_options(*sub, options->common);
  sub->add_option("--data", options->data_path, "Field CSV of labelled frames at known shapes")->required();
  sub->add_option("--out", options->out_path, "Calibrated setup file to write")->required();
  sub->add_option("--fit", options->fit,
                  "What to fit, comma separated: moment, offsets, base_position, base_orientation; "
                  "also sensor_position, sensor_orientation (with priors of 0.5 mm, 1 deg; not by default) and "
                  "gains (= --region-gains)")
      ->delimiter(',')
      ->check(CLI::IsMember({"moment", "offsets", "base_position", "base_orientation", "gains", "sensor_position",
                             "sensor_orientation"}))
      ->capture_default_str();
  sub->add_flag("--region-gains", options->region_gains,
                "Also write the paper's region gains (Algorithm 1); off by default: with the model identified they "
                "make held-out tip error worse (docs/accuracy.md)");
  sub->add_flag("--per-ball-moment", options->per_ball, "One moment scale per ball instead of one per chain");
  sub->add_option("--huber-uT", options->huber_uT, "Huber loss scale (0: least squares)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  sub->add_option("--gain-floor-uT", options->gain_floor_uT, "Region gains: e_M is floored at this")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->callback([options, &run] {
    run = [options] {
      const Setup setup = load_setup(options->common.setup_path);
      const std::vector<FieldSample> samples = read_field_csv(options->data_path, setup.num_sensors());
      std::vector<LabelledFrame> frames;
      for (const FieldSample& sample : samples) {
        if (!sample.labelled()) {
          std::cerr << "ballchain_analyze: " << options->data_path << ": line " << sample.line
                    << ": not labelled; calibrate needs phi_deg and psi_deg of every frame\n";
          return 2;
        }
        const double psi = *sample.psi_deg;
        if (psi < 0.0 || psi > 180.0) {
          std::cerr << "ballchain_analyze: " << options->data_path << ": line " << sample.line << ": psi_deg " << psi
                    << " outside [0, 180]\n";
          return 2;
        }
        frames.push_back({gamma_from_phi_psi(*sample.phi_deg * kPi / 180.0, psi * kPi / 180.0), sample.field_T});
      }
      const std::set<std::string> fit(options->fit.begin(), options->fit.end());
      IdentifyOptions id;
      id.moment = fit.count("moment") > 0;
      id.per_ball_moment = options->per_ball;
      id.offsets = fit.count("offsets") > 0;
      id.base_position = fit.count("base_position") > 0;
      id.base_orientation = fit.count("base_orientation") > 0;
      id.sensor_position = fit.count("sensor_position") > 0;
      id.sensor_orientation = fit.count("sensor_orientation") > 0;
      id.huber_T = options->huber_uT * 1e-6;
      const bool identify = id.moment || id.offsets || id.base_position || id.base_orientation || id.sensor_position ||
                            id.sensor_orientation;
      Setup out = setup;
      // Records are kept until the setup file is written: a failed run
      // prints nothing on stdout.
      std::vector<nlohmann::ordered_json> records;
      nlohmann::ordered_json summary;
      summary["frames"] = frames.size();
      summary["shapes"] = count_distinct_shapes(frames);
      try {
        if (identify) {
          const IdentifyResult result = identify_model(setup, frames, id);
          out = result.setup;
          for (const IdentifiedParameter& p : result.parameters) {
            nlohmann::ordered_json r;
            r["parameter"] = p.name;
            r["unit"] = p.unit;
            r["initial"] = p.initial;
            r["value"] = p.value;
            r["std"] = p.std;
            records.push_back(r);
          }
          summary["residual_rms_before_T"] = result.rms_before_T;
          summary["residual_rms_after_T"] = result.rms_after_T;
          summary["iterations"] = result.iterations;
        } else if (frames.empty()) {
          throw CalibrationError("no labelled frames");
        }
        if (fit.count("gains") > 0 || options->region_gains) {
          RegionGainOptions g;
          g.floor_T = options->gain_floor_uT * 1e-6;
          out.region_gains = compute_region_gains(out, frames, g);
          summary["region_gains"] = out.region_gains.size();
        } else {
          out.region_gains.clear();
        }
      } catch (const CalibrationError& e) {
        std::cerr << "ballchain_analyze: " << options->data_path << ": " << e.what() << "\n";
        return 2;
      }
      try {
        write_calibrated_setup(out, options->out_path);
      } catch (const FileWriteError& e) {
        std::cerr << "ballchain_analyze: " << e.what() << "\n";
        return 1;  // a runtime failure: the input was fine
      }
      summary["out"] = options->out_path;
      RecordWriter writer(std::cout, options->common.csv);
      if (options->common.csv) {
        // One CSV header: the summary's residuals repeat on every row.
        if (records.empty()) records.emplace_back();
        for (nlohmann::ordered_json& r : records) {
          for (const char* key : {"frames", "shapes", "residual_rms_before_T", "residual_rms_after_T"}) {
            if (summary.contains(key)) r[key] = summary[key];
          }
          writer.write(r);
        }
      } else {
        for (const nlohmann::ordered_json& r : records) writer.write(r);
        writer.write(summary);
      }
      return 0;
    };
  });
}

}  // namespace ballchain::analyze
