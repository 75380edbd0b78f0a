// SPDX-License-Identifier: BSD-3-Clause
// `field`: the model's prediction for one shape (docs/design.md section 7).

#include <iostream>

#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {

void add_field_command(CLI::App& app, Runner& run) {
  struct Options {
    CommonOptions common;
    double phi_deg = 0.0;
    double psi_deg = 0.0;
    bool jacobian = false;
  };
  auto options = std::make_shared<Options>();
  CLI::App* sub = app.add_subcommand("field", "Field at each sensor, ball positions and tip for one shape");
  add_common_options(*sub, options->common);
  sub->add_option("--phi-deg", options->phi_deg, "Bending plane phi, degrees, in [-360, 360]")
      ->required()
      ->check(finite_range(-360.0, 360.0));
  sub->add_option("--psi-deg", options->psi_deg, "Bending angle psi, degrees, in [0, 180]")
      ->required()
      ->check(finite_range(0.0, 180.0));
  sub->add_flag("--jacobian", options->jacobian, "Also print dq/dgamma (rows in q order)");
  set_work(*sub, run, options->common, [options](const Setup& setup, RecordWriter& out) {
    const CcFieldModel model(rig_model(setup));
    const Eigen::Vector2d gamma = gamma_from_phi_psi(options->phi_deg * kRadPerDeg, options->psi_deg * kRadPerDeg);
    Eigen::MatrixX2d J;
    const Eigen::VectorXd q = model.field_T(gamma, options->jacobian ? &J : nullptr);
    nlohmann::ordered_json record;
    record["gamma"] = to_json(gamma);
    record["field_T"] = to_json_columns(Eigen::Map<const Eigen::MatrixXd>(q.data(), 3, model.num_sensors()));
    record["tip_m"] = to_json(model.tip_m(gamma));
    record["ball_m"] = to_json_columns(model.ball_positions_m(gamma));
    if (options->jacobian) record["jacobian"] = to_json_rows(J);
    out.write(record);
    return 0;
  });
}

}  // namespace ballchain::analyze
