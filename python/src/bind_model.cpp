// SPDX-License-Identifier: BSD-3-Clause
// FieldModel: the chain's field at the sensors, its Jacobian, the chain's
// shape; the (phi, psi) <-> gamma maps.
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/pair.h>

#include "arrays.hpp"
#include "ballchain/chain_kinematics.hpp"
#include "ballchain/field_model.hpp"
#include "ballchain/setup.hpp"
#include "bindings.hpp"
#include "py_field_model.hpp"

namespace ballchain::python {

using namespace nb::literals;


namespace {

Eigen::Vector2d gamma_arg(ArrayLike gamma) { return vector_arg(gamma, "gamma", 2, Finite::kRequired); }

nb::object field(const PyFieldModel& model, ArrayLike gamma_obj, bool jacobian) {
  const Eigen::Vector2d gamma = gamma_arg(gamma_obj);
  if (!jacobian) return nb::cast(model.field_T(gamma));
  Eigen::MatrixXd J;
  Eigen::VectorXd q = model.field_T(gamma, J);
  return nb::make_tuple(std::move(q), std::move(J));
}

RowMatrix field_batch(const PyFieldModel& model, ArrayLike gammas_obj) {
  const RowMatrix gammas = matrix_arg(gammas_obj, "gammas", -1, 2, Finite::kRequired);
  RowMatrix q(gammas.rows(), model.num_channels());
  nb::gil_scoped_release release;
  for (Eigen::Index i = 0; i < gammas.rows(); ++i) {
    // Row-major: row i is contiguous, the model writes it in place.
    Eigen::Map<Eigen::VectorXd> q_row(q.row(i).data(), q.cols());
    model.evaluate(Eigen::Vector2d(gammas.row(i).transpose()), q_row);
  }
  return q;
}

nb::object tip(const PyFieldModel& model, ArrayLike gamma_obj, bool jacobian) {
  const Eigen::Vector2d gamma = gamma_arg(gamma_obj);
  if (!jacobian) return nb::cast(model.tip_m(gamma));
  Eigen::Matrix<double, 3, 2> J;
  Eigen::Vector3d p = model.tip_m(gamma, J);
  return nb::make_tuple(p, J);
}

}  // namespace

void bind_model(nb::module_& m) {
  nb::class_<PyFieldModel>(m, "FieldModel",
                           "The chain's field at the sensors as a function of its shape gamma (rad, (2,)), with "
                           "the analytic Jacobian; the ball centres and the tip.")
      .def("__init__", [](PyFieldModel* self, const Setup& setup) { new (self) PyFieldModel(rig_model(setup)); },
           "setup"_a)
      .def("field", &field, "gamma"_a, "jacobian"_a = false,
           nb::sig("def field(self, gamma: numpy.typing.ArrayLike, jacobian: bool = False) -> "
                   "numpy.typing.NDArray[numpy.float64] | "
                   "tuple[numpy.typing.NDArray[numpy.float64], numpy.typing.NDArray[numpy.float64]]"),
           "q(gamma), tesla, in each sensor's frame ((3 m,)): the chain's field alone (a sensor reads it plus "
           "its offset_T); with jacobian=True the tuple (q, J), J = dq/dgamma (3 m, 2).")
      .def("field_batch", &field_batch, "gammas"_a,
           "q for each row of gammas (n, 2): (n, 3 m), computed without the GIL.")
      .def("tip", &tip, "gamma"_a, "jacobian"_a = false,
           nb::sig("def tip(self, gamma: numpy.typing.ArrayLike, jacobian: bool = False) -> "
                   "numpy.typing.NDArray[numpy.float64] | "
                   "tuple[numpy.typing.NDArray[numpy.float64], numpy.typing.NDArray[numpy.float64]]"),
           "The tip (last ball's centre), world frame, m ((3,)); with jacobian=True (tip, dtip/dgamma (3, 2)).")
      .def("balls",
           [](const PyFieldModel& model, ArrayLike gamma) {
             return RowMatrix(model.ball_positions_m(gamma_arg(gamma)).transpose());
           },
           "gamma"_a, "Ball centres p_1..p_n, world frame, m: (num_balls, 3); the last is the tip.")
      .def("moments",
           [](const PyFieldModel& model, ArrayLike gamma) { return model.moments_Am2(gamma_arg(gamma)); },
           "gamma"_a, "Ball dipole moments, world frame, A m^2: (num_balls, 3), along the chain's tangent.")
      // Lambdas, not &FieldModel::...: nanobind casts `self` to the bound class.
      .def_prop_ro("num_balls", [](const PyFieldModel& model) { return model.num_balls(); })
      .def_prop_ro("num_sensors", [](const PyFieldModel& model) { return model.num_sensors(); })
      .def_prop_ro("num_channels", [](const PyFieldModel& model) { return model.num_channels(); })
      .def_prop_ro("chain_length_m", [](const PyFieldModel& model) { return model.chain_length_m(); });

  m.def("gamma_from_phi_psi", &gamma_from_phi_psi, "phi_rad"_a, "psi_rad"_a,
        "gamma = psi (-sin phi, cos phi): psi the total bending angle, phi the bending plane.");
  m.def("phi_psi_from_gamma",
        [](ArrayLike gamma_obj) {
          const Eigen::Vector2d gamma = gamma_arg(gamma_obj);
          return std::make_pair(phi_from_gamma(gamma), psi_from_gamma(gamma));
        },
        "gamma"_a, "(phi_rad, psi_rad) of gamma; phi in (-pi, pi], 0 for the straight chain.");
}

}  // namespace ballchain::python
