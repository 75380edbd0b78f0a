// SPDX-License-Identifier: BSD-3-Clause
// The paper's analyses (observability, sensitivity) and calibration (tare,
// calibrate), arrays and plain dicts out. The long ones run without the GIL.
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <limits>

#include "arrays.hpp"
#include "ballchain/analysis.hpp"
#include "ballchain/calibration.hpp"
#include "bindings.hpp"
#include "py_field_model.hpp"

namespace ballchain::python {

using namespace nb::literals;

namespace {

nb::dict observability(const Setup& setup, double phi_step_deg, double psi_step_deg) {
  std::vector<ObservabilityPoint> grid;
  {
    nb::gil_scoped_release release;
    grid = observability_grid(setup, phi_step_deg, psi_step_deg);
  }
  const Eigen::Index n = static_cast<Eigen::Index>(grid.size());
  Eigen::VectorXd phi(n), psi(n), chi(n);
  for (Eigen::Index i = 0; i < n; ++i) phi[i] = grid[i].phi_deg, psi[i] = grid[i].psi_deg, chi[i] = grid[i].chi_pct;
  nb::dict d;
  d["phi_deg"] = phi;
  d["psi_deg"] = psi;
  d["chi_pct"] = chi;
  return d;
}

nb::dict sensitivity(const Setup& setup, const std::vector<double>& noise_pct, int samples, std::uint64_t seed,
                     const std::vector<double>& phi_deg, const std::vector<double>& psi_deg,
                     const std::string& reference) {
  SensitivityOptions o;
  o.noise_pct = noise_pct;
  o.phi_deg = phi_deg;
  o.psi_deg = psi_deg;
  o.samples = samples;
  o.seed = seed;
  if (reference != "field_norm" && reference != "channel") {
    raise_value_error("reference", "'field_norm' or 'channel', got '" + reference + "'");
  }
  o.reference = reference == "channel" ? NoiseReference::kChannel : NoiseReference::kFieldNorm;
  // The rule ballchain_analyze applies, and its line.
  if (const std::string error = sensitivity_options_error(o); !error.empty()) throw nb::value_error(error.c_str());
  std::vector<SensitivityRow> rows;
  {
    nb::gil_scoped_release release;
    rows = sensitivity_analysis(setup, o);
  }
  const Eigen::Index n = static_cast<Eigen::Index>(rows.size());
  Eigen::VectorXd phi(n), psi(n), noise(n), max_pct(n), mean_pct(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    phi[i] = rows[i].phi_deg, psi[i] = rows[i].psi_deg, noise[i] = rows[i].noise_pct;
    max_pct[i] = rows[i].max_tip_error_pct, mean_pct[i] = rows[i].mean_tip_error_pct;
  }
  nb::dict d;
  d["phi_deg"] = phi;
  d["psi_deg"] = psi;
  d["noise_pct"] = noise;
  d["max_tip_error_pct"] = max_pct;
  d["mean_tip_error_pct"] = mean_pct;
  return d;
}

// Frames (n, 3 m) as the vectors the calibration takes; NaN is a missing reading.
std::vector<Eigen::VectorXd> frame_rows(const Setup& setup, ArrayLike frames_obj) {
  const RowMatrix frames = matrix_arg(frames_obj, "frames", -1, setup.num_channels(), Finite::kAllowNaN);
  std::vector<Eigen::VectorXd> out(frames.rows());
  for (Eigen::Index i = 0; i < frames.rows(); ++i) out[i] = frames.row(i).transpose();
  return out;
}

RowMatrix rows_of(const std::vector<Eigen::Vector3d>& v) {
  RowMatrix out(v.size(), 3);
  for (size_t i = 0; i < v.size(); ++i) out.row(i) = v[i].transpose();
  return out;
}

nb::dict tare(const Setup& setup, ArrayLike frames_obj, double max_spread_ratio) {
  const std::vector<Eigen::VectorXd> frames = frame_rows(setup, frames_obj);
  const TareResult t = compute_tare(setup, frames);
  std::vector<Eigen::Vector3d> noise;
  for (const auto& n : t.noise_T) noise.push_back(n.value_or(Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN())));
  Setup tared = setup;
  apply_tare(tared, t);
  nb::dict d;
  d["setup"] = tared;
  d["offset_T"] = rows_of(t.offset_T);
  d["std_T"] = rows_of(t.std_T);
  d["noise_T"] = rows_of(noise);
  d["frames"] = t.frames;
  d["rms_before_T"] = t.rms_before_T;
  d["rms_after_T"] = t.rms_after_T;
  d["saturated_readings"] = t.saturated_readings;
  d["warnings"] = tare_warnings(setup, t, max_spread_ratio);
  return d;
}

// options by value: the fit reads them without the GIL, while Python may change the object.
nb::dict calibrate(const Setup& setup, ArrayLike gammas_obj, ArrayLike frames_obj, IdentifyOptions options) {
  const std::vector<Eigen::VectorXd> frames = frame_rows(setup, frames_obj);
  const RowMatrix gammas = matrix_arg(gammas_obj, "gammas", static_cast<Eigen::Index>(frames.size()), 2, Finite::kRequired);
  std::vector<LabelledFrame> labelled(frames.size());
  for (size_t i = 0; i < frames.size(); ++i) labelled[i] = {gammas.row(i).transpose(), frames[i]};
  IdentifyResult r;
  {
    nb::gil_scoped_release release;
    r = identify_model(setup, labelled, options);
  }
  nb::list parameters, worst;
  for (const IdentifiedParameter& p : r.parameters) {
    nb::dict entry;
    entry["name"] = p.name;
    entry["unit"] = p.unit;
    entry["initial"] = p.initial;
    entry["value"] = p.value;
    entry["std"] = p.std;
    parameters.append(entry);
  }
  for (const auto& w : r.worst_frames) {
    nb::dict entry;
    entry["frame"] = w.frame;
    entry["noise_ratio"] = w.noise_ratio;
    worst.append(entry);
  }
  nb::dict d;
  d["setup"] = r.setup;
  d["parameters"] = parameters;
  d["frames"] = r.frames;
  d["shapes"] = r.shapes;
  d["iterations"] = r.iterations;
  d["rms_before_T"] = r.rms_before_T;
  d["rms_after_T"] = r.rms_after_T;
  d["residual_noise_ratio"] = r.residual_noise_ratio;
  // What ballchain_analyze calibrate accepts (it refuses to write above this).
  d["accepted"] = r.residual_noise_ratio <= kCalibrationResidualLimit;
  d["worst_frames"] = worst;
  d["saturated_readings"] = r.saturated_readings;
  return d;
}

}  // namespace

void bind_analysis(nb::module_& m) {
  m.def("observability", &observability, "setup"_a, "phi_step_deg"_a = 5.0, "psi_step_deg"_a = 5.0,
        "chi (% of sigma_min / sigma_max of dq/dgamma) over phi in [-180, 180], psi in [0, 180] deg: "
        "{'phi_deg', 'psi_deg', 'chi_pct'} arrays, psi-major.");
  m.def("observability_chi",
        [](const PyFieldModel& model, ArrayLike gamma) {
          return observability_chi(model, vector_arg(gamma, "gamma", 2, Finite::kRequired));
        },
        "model"_a, "gamma"_a, "chi in [0, 1] at gamma.");
  m.def("sensitivity", &sensitivity, "setup"_a, "noise_pct"_a = std::vector<double>{0.0, 5.0, 10.0},
        "samples"_a = 100, "seed"_a = 1, "phi_deg"_a = std::vector<double>{0.0, 90.0, 180.0},
        "psi_deg"_a = SensitivityOptions().psi_deg, "reference"_a = "field_norm",
        "The paper's sensitivity study: tip error (% of the chain length) under noise, per shape and noise "
        "level: arrays phi_deg, psi_deg, noise_pct, max_tip_error_pct, mean_tip_error_pct.");

  nb::class_<IdentifyOptions>(m, "CalibrateOptions", "What calibrate identifies (ballchain/calibration.hpp).")
      .def(nb::init<>())
      .def_rw("moment", &IdentifyOptions::moment)
      .def_rw("per_ball_moment", &IdentifyOptions::per_ball_moment)
      .def_rw("offsets", &IdentifyOptions::offsets)
      .def_rw("base_position", &IdentifyOptions::base_position)
      .def_rw("base_orientation", &IdentifyOptions::base_orientation)
      .def_rw("sensor_position", &IdentifyOptions::sensor_position)
      .def_rw("sensor_orientation", &IdentifyOptions::sensor_orientation)
      .def_rw("noise_T", &IdentifyOptions::noise_T)
      .def_rw("huber_T", &IdentifyOptions::huber_T)
      .def_rw("max_iterations", &IdentifyOptions::max_iterations);
  m.def("tare", &tare, "setup"_a, "frames"_a, "max_spread_ratio"_a = 3.0,
        "Offsets from frames (n, 3 m) taken with the chain removed: {'setup' (tared), 'offset_T', 'std_T', "
        "'noise_T' (m, 3), 'frames', 'rms_before_T', 'rms_after_T', 'saturated_readings', 'warnings'}. "
        "A non-empty 'warnings' is why ballchain_analyze tare would refuse.");
  m.def("calibrate", &calibrate, "setup"_a, "gammas"_a, "frames"_a, "options"_a = IdentifyOptions(),
        "Identifies the model (moment, offsets, base pose, ...) from frames (n, 3 m) at known shapes gammas "
        "(n, 2): {'setup' (calibrated), 'parameters' (list of dicts), 'residual_noise_ratio', 'accepted', "
        "'worst_frames', 'rms_before_T', 'rms_after_T', 'frames', 'shapes', 'iterations', "
        "'saturated_readings'}.");
}

}  // namespace ballchain::python
