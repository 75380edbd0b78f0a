# SPDX-License-Identifier: BSD-3-Clause
"""ballchain: shape sensing of continuum robots from a chain of magnetic balls.

The C++ library on NumPy arrays (float64; shapes in the docstrings):

    import ballchain as bc
    setup = bc.load_setup(bc.calib_file("paper_config_I.yaml"))
    model = bc.FieldModel(setup)
    q, J = model.field([0.3, 0.2], jacobian=True)     # (12,), (12, 2)
    estimator = bc.ShapeEstimator(setup)
    estimate = estimator.track(q)                     # .phi, .psi, .tip_m, .tip_cov_m2, .status, ...

Errors in what is passed (a wrong shape, NaN where it has no meaning, a bad
setup file) raise ValueError with the reason. The LCM messages of
ballchain_server are `ballchain.msg` (raw_field_t, shape_t, status_t);
`python -m ballchain.rosbag2` converts a recorded LCM log into a ROS 2 bag.
"""
import os as _os

from ._ballchain import (
    CalibrateOptions,
    Estimate,
    FieldModel,
    FilterEstimate,
    FilterOptions,
    Setup,
    ShapeEstimator,
    ShapeFilter,
    __version__,
    calibrate,
    filter_and_smooth,
    gamma_from_phi_psi,
    load_setup,
    observability,
    observability_chi,
    parse_setup,
    phi_psi_from_gamma,
    read_field_csv,
    sensitivity,
    tare,
    write_field_csv,
)

_CALIB_DIR = _os.path.join(_os.path.dirname(_os.path.abspath(__file__)), "calib")


def calib_file(name):
    """Path of a setup file that ships with ballchain (e.g. "paper_config_I.yaml")."""
    path = _os.path.join(_CALIB_DIR, name)
    if not _os.path.isfile(path):
        shipped = ", ".join(sorted(f for f in _os.listdir(_CALIB_DIR) if f.endswith(".yaml")))
        raise ValueError("calib_file: no setup file %r (shipped: %s)" % (name, shipped))
    return path


__all__ = [
    "CalibrateOptions", "Estimate", "FieldModel", "FilterEstimate", "FilterOptions", "Setup",
    "ShapeEstimator", "ShapeFilter", "__version__", "calib_file", "calibrate", "filter_and_smooth",
    "gamma_from_phi_psi", "load_setup", "observability", "observability_chi", "parse_setup",
    "phi_psi_from_gamma", "read_field_csv", "sensitivity", "tare", "write_field_csv",
]
