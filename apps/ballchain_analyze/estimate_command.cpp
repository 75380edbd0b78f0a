// SPDX-License-Identifier: BSD-3-Clause
// `estimate`: the shape of every row of a field CSV (docs/analyses.md).
// Per row (cold start, or --track), or the rows as consecutive frames through
// the tracking filter (--filter) or the filter and its smoother (--smooth),
// at the rows' t_s or at --rate-hz. All rows are read and checked before the
// first estimate is printed.

#include <cmath>
#include <iostream>

#include "ballchain/any_estimator.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {

nlohmann::ordered_json estimate_to_json(const ShapeEstimate& e) {
  nlohmann::ordered_json record;
  // The model's own parameters; CC's gamma, phi and psi besides (null for
  // another model), as before the models.
  record["model"] = e.model != nullptr ? nlohmann::ordered_json(e.model->id) : nullptr;
  record["params"] = nlohmann::ordered_json::array();
  record["param_names"] = nlohmann::ordered_json::array();
  record["params_std"] = nlohmann::ordered_json::array();
  const ShapeParams params_std = e.params_std();
  for (Eigen::Index i = 0; i < e.params.size(); ++i) {
    record["params"].push_back(e.params[i]);
    record["param_names"].push_back(e.model != nullptr ? e.model->param_names[i] : "");
    record["params_std"].push_back(e.covariance_known ? nlohmann::ordered_json(params_std[i]) : nullptr);
  }
  if (is_constant_curvature(e.model)) {
    const Eigen::Vector2d gamma = e.params;
    record["gamma"] = to_json(gamma);
    record["phi_deg"] = phi_from_gamma(gamma) * kDegPerRad;
    record["psi_deg"] = psi_from_gamma(gamma) * kDegPerRad;
  } else {
    record["gamma"] = record["phi_deg"] = record["psi_deg"] = nullptr;
  }
  record["tip_m"] = to_json(e.tip_m);
  record["status"] = to_string(e.status);
  record["lost_track_recovered"] = e.lost_track_recovered;
  record["cost"] = e.cost;
  record["iterations"] = e.iterations;
  record["chi"] = e.chi;
  // Unknown (unobservable, overflowed, or no solve): null, never inf/NaN or a
  // 0 that reads as certain.
  record["covariance_known"] = e.covariance_known;
  if (e.covariance_known) {
    record["tip_std_m"] = std::sqrt(e.tip_cov_m2.trace());
  } else {
    record["tip_std_m"] = nullptr;
  }
  record["residual_chi2"] = std::isfinite(e.residual_chi2) ? nlohmann::ordered_json(e.residual_chi2) : nullptr;
  record["residual_chi2_bound"] = e.residual_chi2_bound;
  record["channels_used"] = e.channels_used;
  record["ambiguous"] = e.ambiguous;
  return record;
}

namespace {

// The rows' times: their t_s column, else row / rate_hz.
std::vector<double> sample_times(const std::vector<FieldSample>& samples, double rate_hz) {
  std::vector<double> t(samples.size());
  for (std::size_t row = 0; row < samples.size(); ++row)
    t[row] = samples[row].t_s ? *samples[row].t_s : static_cast<double>(row) / rate_hz;
  return t;
}

nlohmann::ordered_json filter_to_json(const FilterEstimate& f) {
  nlohmann::ordered_json record = estimate_to_json(f.shape);
  record["gamma_rate"] = to_json(f.params_rate);
  record["filter_status"] = to_string(f.status);
  record["gated"] = f.gated;
  return record;
}

}  // namespace

void add_estimate_command(CLI::App& app, Runner& run) {
  struct Options {
    CommonOptions common;
    std::string data_path = "-";
    bool track = false, filter = false, smooth = false;
    double rate_hz = 340.0;
  };
  auto options = std::make_shared<Options>();
  CLI::App* sub = app.add_subcommand("estimate", "Estimate the shape of each row of a field CSV (cold start, --track, --filter or --smooth)");
  add_common_options(*sub, options->common);
  sub->add_option("--data", options->data_path, "Field CSV (docs/design.md, section 4); '-' or absent reads stdin");
  auto* track = sub->add_flag("--track", options->track, "Warm-start each row from the previous one (a stream)");
  auto* filter = sub->add_flag("--filter", options->filter,
                               "The rows are consecutive frames: the tracking filter (ShapeFilter), with the gamma rate");
  auto* smooth = sub->add_flag("--smooth", options->smooth,
                               "The rows are a recording: the filter, then its RTS smoother over all rows");
  track->excludes(filter)->excludes(smooth);
  filter->excludes(smooth);
  // At most 10 kHz (an MLX90393 gives < 700 frames/s): rows closer than the
  // filter's min_step_s would all be time faults.
  sub->add_option("--rate-hz", options->rate_hz, "Frame rate for --filter/--smooth when the CSV has no t_s column")
      ->check(finite_positive(1e4));
  set_work(*sub, run, options->common, [options](const Setup& setup, RecordWriter& writer) {
    const std::vector<FieldSample> samples =
        options->data_path == "-" ? read_field_csv(std::cin, "stdin", setup.num_sensors())
                                  : read_field_csv(options->data_path, setup.num_sensors());
    for (const FieldSample& sample : samples) check_labels(sample, options->data_path == "-" ? "stdin" : options->data_path);
    const CcFieldModel model(rig_model(setup));
    auto write_row = [&](std::size_t row, nlohmann::ordered_json record, const Eigen::Vector3d& tip_m) {
      nlohmann::ordered_json out;
      out["row"] = row;
      if (samples[row].t_s) out["t_s"] = *samples[row].t_s;
      out.update(record);
      if (samples[row].labelled()) {
        const Eigen::Vector2d truth =
            gamma_from_phi_psi(*samples[row].phi_deg * kRadPerDeg, *samples[row].psi_deg * kRadPerDeg);
        out["tip_error_m"] = (tip_m - model.tip_m(truth)).norm();
      }
      writer.write(out);
    };
    if (options->filter || options->smooth) {
      const std::vector<double> t = sample_times(samples, options->rate_hz);
      std::vector<Eigen::VectorXd> q(samples.size());
      for (std::size_t row = 0; row < samples.size(); ++row) q[row] = samples[row].field_T;
      if (options->smooth) {
        const std::vector<FilterEstimate> rows = filter_and_smooth_any(rig_model(setup), q, t);
        for (std::size_t row = 0; row < rows.size(); ++row) write_row(row, filter_to_json(rows[row]), rows[row].shape.tip_m);
        return 0;
      }
      AnyShapeFilter filter(rig_model(setup));  // --filter: forward only, each row as it comes
      for (std::size_t row = 0; row < samples.size(); ++row) {
        const FilterEstimate f = filter.update(q[row], t[row]);
        write_row(row, filter_to_json(f), f.shape.tip_m);
      }
      return 0;
    }
    AnyShapeEstimator estimator(rig_model(setup));
    for (std::size_t row = 0; row < samples.size(); ++row) {
      const FieldSample& sample = samples[row];
      const ShapeEstimate e = options->track ? estimator.track(sample.field_T) : estimator.estimate(sample.field_T);
      write_row(row, estimate_to_json(e), e.tip_m);
    }
    return 0;
  });
}

}  // namespace ballchain::analyze
