// SPDX-License-Identifier: BSD-3-Clause
// ballchain._ballchain: the C++ library on NumPy arrays (python/ballchain
// re-exports it as `ballchain`). Errors in what the caller passed, including
// a bad setup file, field file or calibration data, are ValueError with the
// library's one-line message; nothing the caller passes aborts the process.
#include <nanobind/nanobind.h>

#include "ballchain/calibration.hpp"
#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "ballchain/version.hpp"
#include "bindings.hpp"

NB_MODULE(_ballchain, m) {
  namespace nb = nanobind;
  m.doc() = "ballchain's C++ core: field model, estimator, filter, analyses and calibration";
  m.attr("__version__") = ballchain::kVersion;
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const ballchain::SetupError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const ballchain::FieldCsvError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const ballchain::CalibrationError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });
  ballchain::python::bind_setup(m);
  ballchain::python::bind_model(m);
  ballchain::python::bind_estimation(m);
  ballchain::python::bind_analysis(m);
}
