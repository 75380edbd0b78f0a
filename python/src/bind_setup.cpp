// SPDX-License-Identifier: BSD-3-Clause
// Setup (the YAML setup file) and the field CSV files.
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <limits>

#include "arrays.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "bindings.hpp"

namespace ballchain::python {

using namespace nb::literals;

namespace {

// As setup files (one sensor per 7-bit I2C address).
constexpr int kMaxCsvSensors = 128;

nb::dict sensor_dict(const SensorSpec& spec, const SensorModel& model) {
  nb::dict d;
  d["name"] = spec.name;
  d["i2c_address"] = spec.i2c_address;
  d["position_m"] = Eigen::Vector3d(spec.world_p_sensor_m);
  d["rotation"] = Eigen::Matrix3d(spec.world_R_sensor);
  d["offset_T"] = Eigen::Vector3d(spec.offset_T);
  d["range_T"] = spec.range_T;
  d["noise_T"] = Eigen::Vector3d(model.sigma_T);  // the one in force (file or datasheet)
  return d;
}

nb::list sensors(const Setup& setup) {
  const RigModel rig = rig_model(setup);
  nb::list out;
  for (int j = 0; j < setup.num_sensors(); ++j) out.append(sensor_dict(setup.sensors[j], rig.sensors[j]));
  return out;
}

// Optional per-sample column: NaN marks "absent" (no label, no time).
std::optional<double> optional_entry(const std::optional<Eigen::VectorXd>& column, Eigen::Index i) {
  if (!column || std::isnan((*column)[i])) return std::nullopt;
  return (*column)[i];
}

nb::dict field_csv_dict(const std::vector<FieldSample>& samples, int num_sensors) {
  const Eigen::Index n = static_cast<Eigen::Index>(samples.size());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  RowMatrix field(n, 3 * num_sensors);
  Eigen::VectorXd phi(n), psi(n), t(n);
  Eigen::VectorXi line(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const FieldSample& s = samples[i];
    field.row(i) = s.field_T.transpose();
    phi[i] = s.phi_deg.value_or(nan);
    psi[i] = s.psi_deg.value_or(nan);
    t[i] = s.t_s.value_or(nan);
    line[i] = s.line;
  }
  nb::dict d;
  d["field_T"] = field;
  d["phi_deg"] = phi;
  d["psi_deg"] = psi;
  d["t_s"] = t;
  d["line"] = line;
  return d;
}

void write_csv(const std::string& path, ArrayLike field_T, ArrayLike phi_deg, ArrayLike psi_deg, ArrayLike t_s) {
  const RowMatrix field = matrix_arg(field_T, "field_T", -1, -1, Finite::kAllowNaN);
  if (field.cols() == 0 || field.cols() % 3 != 0) {
    raise_value_error("field_T", "needs 3 columns per sensor, got " + std::to_string(field.cols()));
  }
  const int num_sensors = static_cast<int>(field.cols() / 3);
  const Eigen::Index n = field.rows();
  if (phi_deg.is_none() != psi_deg.is_none()) raise_value_error("phi_deg", "give phi_deg and psi_deg together");
  std::optional<Eigen::VectorXd> phi, psi, t;
  if (!phi_deg.is_none()) {
    phi = vector_arg(phi_deg, "phi_deg", n, Finite::kAllowNaN);
    psi = vector_arg(psi_deg, "psi_deg", n, Finite::kAllowNaN);
    // NaN: unlabelled; an infinite label would make a file read_field_csv refuses.
    for (Eigen::Index i = 0; i < n; ++i) {
      if (std::isinf((*phi)[i]) || std::isinf((*psi)[i])) {
        raise_value_error("phi_deg", "row " + std::to_string(i) + ": a label is infinite (NaN leaves a row unlabelled)");
      }
    }
  }
  if (!t_s.is_none()) t = vector_arg(t_s, "t_s", n, Finite::kRequired);
  std::vector<FieldSample> samples(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    samples[i].field_T = field.row(i).transpose();
    samples[i].phi_deg = optional_entry(phi, i);
    samples[i].psi_deg = optional_entry(psi, i);
    if (samples[i].phi_deg.has_value() != samples[i].psi_deg.has_value()) {
      raise_value_error("phi_deg", "row " + std::to_string(i) + " has one of phi_deg, psi_deg only");
    }
    samples[i].t_s = optional_entry(t, i);
  }
  write_field_csv(path, samples, num_sensors);
}

}  // namespace

void bind_setup(nb::module_& m) {
  nb::class_<Setup>(m, "Setup",
                    "A rig: the chain, its base, the sensors and the estimator options (the YAML setup file).")
      .def_ro("name", &Setup::name)
      .def_prop_ro("num_sensors", &Setup::num_sensors)
      .def_prop_ro("num_channels", &Setup::num_channels)
      .def_prop_ro("num_balls", [](const Setup& s) { return s.chain.num_balls; })
      .def_prop_ro("ball_diameter_m", [](const Setup& s) { return s.chain.ball_diameter_m; })
      .def_prop_ro("chain_length_m", [](const Setup& s) { return s.chain.length_m(); })
      .def_prop_ro("moment_Am2",
                   [](const Setup& s) { return Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(
                                            s.chain.moment_Am2.data(), s.chain.moment_Am2.size())); },
                   "Per-ball dipole moment, A m^2 (num_balls,).")
      .def_prop_ro("world_T_base", [](const Setup& s) { return Eigen::Matrix4d(s.world_T_base.matrix()); },
                   "Base pose in the world frame, 4 x 4 homogeneous.")
      .def_prop_ro("sensors", &sensors,
                   "One dict per sensor: name, i2c_address, position_m (3,), rotation (3, 3; sensor to world), "
                   "offset_T (3,), range_T, noise_T (3,; the noise in force).")
      .def_prop_ro("channel_sigma_T", [](const Setup& s) { return rig_model(s).channel_sigma_T(); },
                   "Noise sigma per channel, tesla (num_channels,; sensor-major x, y, z).")
      .def_prop_ro("frame_period_us", [](const Setup& s) { return frame_period_us(s); },
                   "The sensors' frame period at their settings, microseconds.")
      .def("to_yaml", &setup_to_yaml, "The setup as YAML text (what save() writes).")
      .def("save", [](const Setup& s, const std::string& path) { save_setup(s, path); }, "path"_a,
           "Writes the setup file (atomically: a symlink's target, never a directory or a device).")
      .def("__repr__", [](const Setup& s) {
        return "Setup('" + s.name + "', " + std::to_string(s.chain.num_balls) + " balls, " +
               std::to_string(s.num_sensors()) + " sensors)";
      });

  m.def("load_setup", &load_setup, "path"_a,
        "Reads and validates a setup file. ValueError names the file, the field and the problem.");
  m.def("parse_setup", &parse_setup, "yaml_text"_a, "source"_a = "<string>",
        "A setup from YAML text; `source` names it in errors.");

  m.def("read_field_csv",
        [](const std::string& path, int num_sensors) {
          if (num_sensors < 1 || num_sensors > kMaxCsvSensors) {
            raise_value_error("num_sensors", "must be 1.." + std::to_string(kMaxCsvSensors));
          }
          return field_csv_dict(read_field_csv(path, num_sensors), num_sensors);
        },
        "path"_a, "num_sensors"_a = 4,
        "A field CSV file as a dict of arrays: field_T (n, 3 num_sensors), phi_deg, psi_deg (n,; NaN when "
        "unlabelled), t_s (n,; NaN without a time column), line (n,; the file's line numbers).");
  m.def("write_field_csv", &write_csv, "path"_a, "field_T"_a, "phi_deg"_a = nb::none(), "psi_deg"_a = nb::none(),
        "t_s"_a = nb::none(),
        "Writes a field CSV file (read by read_field_csv and ballchain_analyze); field_T is (n, 3 m) for m "
        "sensors. NaN in phi_deg/psi_deg leaves a row unlabelled; t_s, when given, for every row.");
}

}  // namespace ballchain::python
