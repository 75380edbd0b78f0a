// SPDX-License-Identifier: BSD-3-Clause
// `calibrate`: labelled frames at known shapes -> model identification
// (moment scale, per-sensor offsets, base pose), and with --region-gains the
// paper's region gains, written into a complete setup file (docs/design.md
// sections 4 and 7). No region gains by default: on an identified model they
// make held-out tip error worse (docs/accuracy.md).

#include <set>
#include <iostream>
#include <optional>
#include <sstream>

#include "ballchain/atomic_file.hpp"
#include "ballchain/calibration.hpp"
#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {
namespace {

struct CalibrateOptions {
  CommonOptions common;
  std::string data_path;
  std::string out_path;
  std::vector<std::string> fit{"moment", "offsets", "base_position", "base_orientation"};
  bool region_gains = false;
  bool per_ball = false;
  double huber_uT = 12.0;
  double gain_floor_uT = 0.1;
  bool force = false;
};

// The field CSV's rows as frames at known shapes; every row must be labelled.
std::vector<LabelledFrame> labelled_frames(const std::vector<FieldSample>& samples, const std::string& path) {
  std::vector<LabelledFrame> frames;
  for (const FieldSample& sample : samples) {
    const std::string line = "line " + std::to_string(sample.line) + ": ";
    if (!sample.labelled()) {
      throw InputError(path, line + "not labelled; calibrate needs phi_deg and psi_deg of every frame");
    }
    check_labels(sample, path);
    frames.push_back({gamma_from_phi_psi(*sample.phi_deg * kRadPerDeg, *sample.psi_deg * kRadPerDeg), sample.field_T});
  }
  return frames;
}

IdentifyOptions identify_options(const CalibrateOptions& o, const std::set<std::string>& fit) {
  IdentifyOptions id;
  id.moment = fit.count("moment") > 0;
  id.per_ball_moment = o.per_ball;
  id.offsets = fit.count("offsets") > 0;
  id.base_position = fit.count("base_position") > 0;
  id.base_orientation = fit.count("base_orientation") > 0;
  id.sensor_position = fit.count("sensor_position") > 0;
  id.sensor_orientation = fit.count("sensor_orientation") > 0;
  id.huber_T = o.huber_uT * 1e-6;
  return id;
}

// The calibrated setup and the report: a record per identified parameter
// and a summary.
struct Calibration {
  Setup setup;
  std::vector<nlohmann::ordered_json> records;
  nlohmann::ordered_json summary;
  /// Set when the fit's residual is beyond the noise model's bound.
  std::optional<IdentifyResult> beyond_noise;
};

// Identification (when anything is fitted), then region gains (when asked
// for). A CalibrationError is bad input: it names the data file.
Calibration calibrate(const Setup& setup, const std::vector<LabelledFrame>& frames, const CalibrateOptions& o) {
  const std::set<std::string> fit(o.fit.begin(), o.fit.end());
  const IdentifyOptions id = identify_options(o, fit);
  const bool identify =
      id.moment || id.offsets || id.base_position || id.base_orientation || id.sensor_position || id.sensor_orientation;
  Calibration c{setup, {}, {}, std::nullopt};
  c.summary["frames"] = frames.size();
  c.summary["shapes"] = count_distinct_shapes(frames);
  try {
    if (identify) {
      const IdentifyResult result = identify_model(setup, frames, id);
      c.setup = result.setup;
      for (const IdentifiedParameter& p : result.parameters) {
        nlohmann::ordered_json r;
        r["parameter"] = p.name;
        r["unit"] = p.unit;
        r["initial"] = p.initial;
        r["value"] = p.value;
        r["std"] = p.std;
        c.records.push_back(r);
      }
      c.summary["residual_rms_before_T"] = result.rms_before_T;
      c.summary["residual_rms_after_T"] = result.rms_after_T;
      c.summary["residual_noise_ratio"] = result.residual_noise_ratio;
      c.summary["saturated_readings"] = result.saturated_readings;
      c.summary["iterations"] = result.iterations;
      if (!(result.residual_noise_ratio <= kCalibrationResidualLimit)) c.beyond_noise = result;
    } else if (frames.empty()) {
      throw CalibrationError("no labelled frames");
    }
    if (fit.count("gains") > 0 || o.region_gains) {
      RegionGainOptions g;
      g.floor_T = o.gain_floor_uT * 1e-6;
      c.setup.region_gains = compute_region_gains(c.setup, frames, g);
      c.summary["region_gains"] = c.setup.region_gains.size();
    } else {
      c.setup.region_gains.clear();
    }
  } catch (const CalibrationError& e) {
    throw InputError(o.data_path, e.what());
  }
  return c;
}

void write_report(Calibration& c, bool csv, RecordWriter& out) {
  if (csv) {
    // One CSV header: the summary's residuals repeat on every row.
    if (c.records.empty()) c.records.emplace_back();
    for (nlohmann::ordered_json& r : c.records) {
      for (const char* key : {"frames", "shapes", "residual_rms_before_T", "residual_rms_after_T"}) {
        if (c.summary.contains(key)) r[key] = c.summary[key];
      }
      out.write(r);
    }
  } else {
    for (const nlohmann::ordered_json& r : c.records) out.write(r);
    out.write(c.summary);
  }
}

}  // namespace

void add_calibrate_command(CLI::App& app, Runner& run) {
  auto options = std::make_shared<CalibrateOptions>();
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
      ->check(finite_range(0.0, 1e5))
      ->capture_default_str();
  sub->add_option("--gain-floor-uT", options->gain_floor_uT, "Region gains: e_M is floored at this")
      ->check(finite_positive(1e5))
      ->capture_default_str();
  sub->add_flag("--force", options->force,
                "Write the setup even when the residual after the fit is beyond the noise model's bound");
  set_work(*sub, run, options->common, [options](const Setup& setup, RecordWriter& out) {
    const std::vector<FieldSample> samples = read_field_csv(options->data_path, setup.num_sensors());
    const std::vector<LabelledFrame> frames = labelled_frames(samples, options->data_path);
    // The report waits until the setup file is written: a failed run prints
    // nothing on stdout. FileWriteError: exit 1, the input was fine.
    Calibration c = calibrate(setup, frames, *options);
    if (c.beyond_noise) {
      // The model cannot explain these data down to the sensor noise (wrong
      // labels, fields from no chain, a disturbed rig): say how far off and
      // where, and write nothing unless forced.
      const IdentifyResult& r = *c.beyond_noise;
      std::ostringstream what;
      what.precision(3);
      what << "calibrate: the residual after the fit is " << r.residual_noise_ratio << "x the sensor noise (RMS "
           << r.rms_after_T * 1e6 << " uT; at most " << kCalibrationResidualLimit << "x): the model does not explain "
           << options->data_path;
      std::cerr << "ballchain_analyze: " << what.str() << "\n";
      for (const IdentifyResult::FrameResidual& w : r.worst_frames) {
        std::ostringstream line;
        line.precision(3);
        line << "ballchain_analyze: calibrate: worst: " << options->data_path << ": line " << samples[w.frame].line
             << ": " << w.noise_ratio << "x the noise";
        std::cerr << line.str() << "\n";
      }
      if (!options->force) {
        std::cerr << "ballchain_analyze: calibrate: " << options->out_path << " not written (--force writes it anyway)\n";
        return 1;
      }
    }
    write_calibrated_setup(c.setup, options->out_path);
    c.summary["out"] = options->out_path;
    write_report(c, options->common.csv, out);
    return 0;
  });
}

}  // namespace ballchain::analyze
