# SPDX-License-Identifier: BSD-3-Clause
"""The package: version, stubs, files, messages; errors as ValueError."""
import ast
import os
import re

import numpy as np
import pytest

import ballchain as bc
from conftest import REPO


def test_version_is_the_cmake_project_version():
    with open(os.path.join(REPO, "CMakeLists.txt")) as f:
        version = re.search(r"project\(ballchain VERSION ([0-9.]+)", f.read()).group(1)
    assert bc.__version__ == version


def test_stubs_ship_with_the_package():
    folder = os.path.dirname(bc.__file__)
    assert os.path.isfile(os.path.join(folder, "py.typed"))
    with open(os.path.join(folder, "_ballchain.pyi")) as f:
        stubs = f.read()
    ast.parse(stubs)  # valid Python, as editors and type checkers read it
    for name in ("class FieldModel", "def field_batch", "class ShapeFilter", "def track", "def load_setup",
                 "gamma: numpy.typing.ArrayLike"):
        assert name in stubs, name


def test_lcm_messages_round_trip():
    from ballchain.msg import raw_field_t, shape_t, status_t
    s = shape_t()
    s.seq, s.num_balls, s.ball_m = 7, 2, [[0.0, 0.1, 0.2], [0.3, 0.4, 0.5]]
    s.gamma = [0.1, -0.2]
    back = shape_t.decode(s.encode())
    assert back.seq == 7 and [list(b) for b in back.ball_m] == s.ball_m and list(back.gamma) == s.gamma
    assert raw_field_t._get_packed_fingerprint() != shape_t._get_packed_fingerprint() != status_t._get_packed_fingerprint()


def test_calib_file_names_what_ships():
    assert bc.calib_file("paper_config_II.yaml").endswith("paper_config_II.yaml")
    with pytest.raises(ValueError, match="paper_config_I.yaml"):
        bc.calib_file("nope.yaml")


def test_bad_setups_are_value_errors(tmp_path):
    with pytest.raises(ValueError, match="cannot open"):
        bc.load_setup(str(tmp_path / "missing.yaml"))
    with pytest.raises(ValueError, match="chain.num_balls"):
        bc.parse_setup("name: x\nchain: {num_balls: -3, ball_diameter_m: 0.006, remanence_T: 1.3}\n", "bad.yaml")
    with pytest.raises(ValueError, match="bad.yaml"):
        bc.parse_setup("chain: [", "bad.yaml")


def test_wrong_arrays_are_value_errors(setup_I):
    model, estimator, filt = bc.FieldModel(setup_I), bc.ShapeEstimator(setup_I), bc.ShapeFilter(setup_I)
    cases = [
        (lambda: model.field([0.1, 0.2, 0.3]), r"gamma: expected shape \(2,\), got \(3,\)"),
        (lambda: model.field([np.nan, 0.0]), "gamma: entry 0 is not finite"),
        (lambda: model.field("straight"), "gamma: not an array of numbers"),
        (lambda: model.field_batch(np.zeros((4, 3))), r"gammas: expected shape \(n, 2\), got \(4, 3\)"),
        (lambda: model.field_batch(np.zeros((0, 2))), "gammas: no rows"),
        (lambda: estimator.track(np.zeros(11)), r"q: expected shape \(12,\), got \(11,\)"),
        (lambda: estimator.estimate(np.zeros((2, 12))), r"q: expected shape \(12,\), got \(2, 12\)"),
        (lambda: filt.update(np.zeros(12), t_s=np.inf), "t_s: not finite"),
        (lambda: bc.filter_and_smooth(setup_I, np.zeros((5, 12)), np.zeros(4)), r"t_s: expected shape \(5,\)"),
        (lambda: bc.observability(setup_I, phi_step_deg=0.0), "step"),
        (lambda: bc.sensitivity(setup_I, samples=0), "samples: must be >= 1"),
        (lambda: bc.sensitivity(setup_I, reference="bogus"), "reference"),
        (lambda: bc.tare(setup_I, np.zeros((3, 9))), r"frames: expected shape \(n, 12\)"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError, match=message):
            call()


def test_bad_filter_options_are_value_errors(setup_I):
    options = bc.FilterOptions()
    options.max_gap_s = -1.0
    with pytest.raises(ValueError, match="filter.max_gap_s: must be positive, got -1"):
        bc.ShapeFilter(setup_I, options)
    options = bc.FilterOptions()
    assert options.min_step_s == pytest.approx(1e-5)
    options.min_step_s = 0.0
    with pytest.raises(ValueError, match="filter.min_step_s: must be positive, got 0"):
        bc.ShapeFilter(setup_I, options)


def test_a_frozen_clock_is_a_time_fault(setup_I):
    model = bc.FieldModel(setup_I)
    q = model.field(bc.gamma_from_phi_psi(0.5, 1.0))
    f = bc.ShapeFilter(setup_I)
    statuses = [f.update(q, t_s=1.0).filter_status for _ in range(3)]
    assert statuses == ["initialised", "time_fault", "time_fault"]


def test_field_csv_round_trip(tmp_path, setup_I):
    model = bc.FieldModel(setup_I)
    q = model.field_batch([[0.0, 0.0], [0.3, 0.1], [1.0, -1.0]])
    q[1, 4] = np.nan  # a missing reading survives the round trip
    path = str(tmp_path / "fields.csv")
    bc.write_field_csv(path, q, phi_deg=[0.0, np.nan, 45.0], psi_deg=[0.0, np.nan, 80.0], t_s=[0.0, 0.002, 0.004])
    back = bc.read_field_csv(path, num_sensors=4)
    np.testing.assert_array_equal(back["field_T"], q)
    np.testing.assert_array_equal(back["t_s"], [0.0, 0.002, 0.004])
    assert np.isnan(back["phi_deg"][1]) and back["psi_deg"][2] == 80.0
    assert list(back["line"]) == [2, 3, 4]
    with pytest.raises(ValueError, match="fields.csv"):
        bc.read_field_csv(path, num_sensors=3)
    with pytest.raises(ValueError, match="phi_deg and psi_deg together"):
        bc.write_field_csv(path, q, phi_deg=[0.0, 0.0, 0.0])
