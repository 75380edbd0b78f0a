# SPDX-License-Identifier: BSD-3-Clause
"""FieldModel against independent references: magpylib's vectors (test/data),
magpylib live on the ten-ball chain, the C++ program, finite differences."""
import csv
import json
import os
import subprocess

import numpy as np
import pytest

import ballchain as bc
from conftest import REPO


def single_ball_setup(ball_m, moment_Am2, sensor_m, diameter_m=0.00635):
    """A one-ball chain whose ball sits at ball_m with moment moment_Am2 (straight
    chain: ball 1 is one diameter along z_B from the base), one sensor at sensor_m."""
    u = moment_Am2 / np.linalg.norm(moment_Am2)
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, u)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(u, x), u], axis=1)  # columns x_B, y_B, z_B = u
    base = ball_m - diameter_m * u
    vec = lambda v: "[%r, %r, %r]" % tuple(float(x) for x in v)
    rows = lambda M: "[" + ", ".join(vec(r) for r in M) + "]"
    return bc.parse_setup(
        "name: one_ball\n"
        "chain: {num_balls: 1, ball_diameter_m: %r, moment_Am2: %r}\n"
        "world_T_base: {position_m: %s, rotation: %s}\n"
        "sensors:\n  - {name: s0, i2c_address: 12, position_m: %s, rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}\n"
        % (diameter_m, float(np.linalg.norm(moment_Am2)), vec(base), rows(R), vec(sensor_m)),
        "one_ball")


def test_field_equals_magpylib_reference_vectors():
    path = os.path.join(REPO, "test", "data", "dipole_magpylib.csv")
    with open(path) as f:
        rows = [r for r in csv.reader(line for line in f if not line.startswith("#"))][1:]
    assert len(rows) == 210
    worst = 0.0
    for r in rows:
        v = np.array([float(x) for x in r])
        model = bc.FieldModel(single_ball_setup(v[0:3], v[3:6], v[6:9]))
        q = model.field([0.0, 0.0])
        worst = max(worst, np.linalg.norm(q - v[9:12]) / np.linalg.norm(v[9:12]))
    assert worst < 1e-9, worst


def test_chain_field_equals_magpylib_spheres(setup_I):
    magpy = pytest.importorskip("magpylib")
    model = bc.FieldModel(setup_I)
    mu0 = 4e-7 * np.pi
    d = setup_I.ball_diameter_m
    volume = np.pi * d ** 3 / 6.0
    sensors = np.array([s["position_m"] for s in setup_I.sensors])
    for gamma in ([0.0, 0.0], [0.4, -0.9], [-1.5, 2.2], bc.gamma_from_phi_psi(2.0, np.pi)):
        balls, moments = model.balls(gamma), model.moments(gamma)
        spheres = [magpy.magnet.Sphere(polarization=mu0 * m / volume, diameter=d, position=p)
                   for p, m in zip(balls, moments)]
        B = magpy.getB(spheres, sensors, sumup=True)  # world frame; the sensors' rotations are identity
        np.testing.assert_allclose(model.field(gamma), B.ravel(), rtol=1e-9, atol=1e-15)


def test_field_and_jacobian_equal_the_cpp_program(setup_I, analyze_cli):
    model = bc.FieldModel(setup_I)
    for phi_deg, psi_deg in ((30.0, 90.0), (-120.0, 15.0), (170.0, 180.0)):
        out = subprocess.run([analyze_cli, "field", "--setup", bc.calib_file("paper_config_I.yaml"),
                              "--phi-deg", repr(phi_deg), "--psi-deg", repr(psi_deg), "--jacobian"],
                             check=True, capture_output=True, text=True).stdout
        ref = json.loads(out)
        gamma = bc.gamma_from_phi_psi(np.radians(phi_deg), np.radians(psi_deg))
        np.testing.assert_allclose(gamma, ref["gamma"], rtol=1e-12, atol=1e-15)
        q, J = model.field(gamma, jacobian=True)
        np.testing.assert_allclose(q, np.ravel(ref["field_T"]), rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(J, np.array(ref["jacobian"]), rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(model.tip(gamma), ref["tip_m"], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(model.balls(gamma), np.array(ref["ball_m"]), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("gamma", [[0.3, -0.2], [1e-4, 2e-4], [-2.0, 1.9]])
def test_jacobians_equal_central_differences(setup_II, gamma):
    model = bc.FieldModel(setup_II)
    gamma = np.array(gamma)
    q, J = model.field(gamma, jacobian=True)
    tip, J_tip = model.tip(gamma, jacobian=True)
    h = 1e-6
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        np.testing.assert_allclose(J[:, k], (model.field(gamma + e) - model.field(gamma - e)) / (2 * h),
                                   rtol=1e-5, atol=1e-9 * np.abs(q).max())
        np.testing.assert_allclose(J_tip[:, k], (model.tip(gamma + e) - model.tip(gamma - e)) / (2 * h),
                                   rtol=1e-5, atol=1e-10)


def test_field_batch_equals_field(setup_I):
    model = bc.FieldModel(setup_I)
    gammas = np.random.default_rng(3).uniform(-2.0, 2.0, (257, 2))
    Q = model.field_batch(gammas)
    assert Q.shape == (257, 12) and Q.dtype == np.float64
    for i in (0, 100, 256):
        np.testing.assert_array_equal(Q[i], model.field(gammas[i]))
    # Any array-like: a list of rows, a float32 array, a Fortran-ordered one.
    np.testing.assert_array_equal(model.field_batch(gammas[:3].tolist()), Q[:3])
    np.testing.assert_array_equal(model.field_batch(np.asfortranarray(gammas[:5])), Q[:5])


def test_shape_helpers(setup_I):
    model = bc.FieldModel(setup_I)
    gamma = bc.gamma_from_phi_psi(0.7, 1.2)
    phi, psi = bc.phi_psi_from_gamma(gamma)
    assert phi == pytest.approx(0.7) and psi == pytest.approx(1.2)
    balls = model.balls(gamma)
    assert balls.shape == (10, 3)
    np.testing.assert_array_equal(balls[-1], model.tip(gamma))
    # Neighbouring balls touch: each centre one diameter from the last (the first from the base).
    steps = np.linalg.norm(np.diff(np.vstack([setup_I.world_T_base[:3, 3], balls]), axis=0), axis=1)
    np.testing.assert_allclose(steps, setup_I.ball_diameter_m, rtol=1e-12)
    assert model.num_balls == 10 and model.num_channels == 12
    assert model.chain_length_m == pytest.approx(0.0635)
    assert np.allclose(np.linalg.norm(model.moments(gamma), axis=1), setup_I.moment_Am2)


def test_field_batch_releases_the_gil(setup_I):
    """Another Python thread keeps running while field_batch computes: its rate
    during the call is a good part of its rate while the main thread sleeps
    (holding the GIL, the call would stall it but for one switch interval)."""
    import threading
    import time
    model = bc.FieldModel(setup_I)
    gammas = np.random.default_rng(4).uniform(-2.0, 2.0, (1_000_000, 2))
    state = {"spins": 0, "stop": False}

    def spin():
        while not state["stop"]:
            state["spins"] += 1

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        s0, t0 = state["spins"], time.perf_counter()
        time.sleep(0.1)
        free_rate = (state["spins"] - s0) / (time.perf_counter() - t0)
        s0, t0 = state["spins"], time.perf_counter()
        model.field_batch(gammas)  # ~0.3 s of C++
        during_rate = (state["spins"] - s0) / (time.perf_counter() - t0)
    finally:
        state["stop"] = True
        spinner.join()
    assert during_rate > 0.3 * free_rate, (during_rate, free_rate)
