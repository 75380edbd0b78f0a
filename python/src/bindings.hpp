// SPDX-License-Identifier: BSD-3-Clause
// The parts of the module ballchain._ballchain, one file each.
#pragma once

#include <nanobind/nanobind.h>

namespace ballchain::python {

namespace nb = nanobind;

void bind_setup(nb::module_& m);       // Setup, load_setup, parse_setup, field CSV files
void bind_model(nb::module_& m);       // CcFieldModel, gamma <-> (phi, psi)
void bind_estimation(nb::module_& m);  // Estimate, ShapeEstimator, FilterOptions, ShapeFilter
void bind_analysis(nb::module_& m);    // observability, sensitivity, tare, calibrate

}  // namespace ballchain::python
