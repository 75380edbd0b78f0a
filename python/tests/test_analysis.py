# SPDX-License-Identifier: BSD-3-Clause
"""The analyses and calibration from Python, against the paper and the truth."""
import subprocess

import numpy as np
import pytest

import ballchain as bc
from conftest import noisy


def test_observability_matches_the_paper(setup_I, setup_II):
    for setup in (setup_I, setup_II):
        grid = bc.observability(setup, phi_step_deg=30.0, psi_step_deg=30.0)
        assert grid["phi_deg"].shape == grid["psi_deg"].shape == grid["chi_pct"].shape == (13 * 7,)
        assert np.all((grid["chi_pct"] >= 0) & (grid["chi_pct"] <= 100))
    # The paper's Fig. 3 checkpoints: Config I ~100 % straight, 30-40 % at psi = 180 for
    # any phi; Config II 50-60 % straight.
    grid = bc.observability(setup_I, phi_step_deg=30.0, psi_step_deg=30.0)
    assert grid["chi_pct"][grid["psi_deg"] == 0.0].min() > 99.0
    at_180 = grid["chi_pct"][grid["psi_deg"] == 180.0]
    assert 30.0 < at_180.min() and at_180.max() < 40.0
    grid = bc.observability(setup_II, phi_step_deg=30.0, psi_step_deg=30.0)
    assert 50.0 < grid["chi_pct"][grid["psi_deg"] == 0.0].mean() < 60.0
    model = bc.FieldModel(setup_I)
    assert bc.observability_chi(model, [0.0, 0.0]) == pytest.approx(1.0, abs=0.01)


def test_sensitivity_small_run(setup_I):
    rows = bc.sensitivity(setup_I, noise_pct=[0.0, 5.0], samples=5, phi_deg=[0.0], psi_deg=[90.0])
    assert list(rows["noise_pct"]) == [0.0, 5.0]
    assert rows["max_tip_error_pct"][0] < 1e-3 < rows["max_tip_error_pct"][1] < 10.0


# The rules of ballchain_analyze sensitivity, one line each, naming the value.
REFUSED_SENSITIVITY = [
    ({"noise_pct": [-5]}, "noise_pct: must be in [0, 1000], got -5"),
    ({"noise_pct": [5, np.nan]}, "noise_pct: must be in [0, 1000], got nan"),
    ({"noise_pct": [1001]}, "noise_pct: must be in [0, 1000], got 1001"),
    ({"samples": 0}, "samples: must be >= 1, got 0"),
    ({"phi_deg": [np.inf]}, "phi_deg: must be finite, got inf"),
    ({"psi_deg": [np.nan]}, "psi_deg: must be finite, got nan"),
]


@pytest.mark.parametrize("kwargs, line", REFUSED_SENSITIVITY, ids=[line for _, line in REFUSED_SENSITIVITY])
def test_sensitivity_refuses_what_the_cli_refuses(setup_I, kwargs, line):
    args = dict(samples=1, phi_deg=[0.0], psi_deg=[90.0])
    args.update(kwargs)
    with pytest.raises(ValueError) as refused:
        bc.sensitivity(setup_I, **args)
    assert str(refused.value) == line


REFUSED_BY_THE_CLI = [(["--noise-pct", "-5"], "noise_pct: must be in [0, 1000], got -5"),
                      (["--noise-pct", "5,nan"], "noise_pct: must be in [0, 1000], got nan"),
                      (["--samples", "0"], "samples: must be >= 1, got 0")]


@pytest.mark.parametrize("cli_args, line", REFUSED_BY_THE_CLI, ids=[" ".join(a) for a, _ in REFUSED_BY_THE_CLI])
def test_the_cli_refuses_sensitivity_with_the_same_line(analyze_cli, cli_args, line):
    out = subprocess.run([analyze_cli, "sensitivity", "--setup", bc.calib_file("paper_config_I.yaml"), "--quiet",
                          *cli_args], capture_output=True, text=True)
    assert (out.returncode, out.stdout, out.stderr) == (2, "", "ballchain_analyze: %s\n" % line)


def test_tare_finds_the_background(setup_I):
    rng = np.random.default_rng(5)
    background = rng.normal(0.0, 20e-6, 12)
    frames = noisy(setup_I, np.tile(background, (200, 1)), seed=6)
    result = bc.tare(setup_I, frames)
    np.testing.assert_allclose(result["offset_T"].ravel(), background, atol=1.5e-6)
    assert result["warnings"] == [] and result["frames"] == 200
    np.testing.assert_allclose(np.array([s["offset_T"] for s in result["setup"].sensors]).ravel(),
                               result["offset_T"].ravel())
    # The chain left in place: the spread is far above the noise, and tare says so.
    model = bc.FieldModel(setup_I)
    moving = model.field_batch(np.linspace([0.0, 0.5], [0.5, 1.0], 50))
    assert bc.tare(setup_I, moving)["warnings"]


def test_calibrate_recovers_a_moment_error(setup_I):
    true_setup = bc.parse_setup(setup_I.to_yaml().replace("remanence_T: 1.32", "remanence_T: 1.26")
                                if "remanence_T" in setup_I.to_yaml() else setup_I.to_yaml(), "true")
    truth = bc.FieldModel(true_setup)
    scale = true_setup.moment_Am2[0] / setup_I.moment_Am2[0]
    gammas = np.array([bc.gamma_from_phi_psi(phi, psi) for phi in np.radians([0, 90, 180, 270])
                       for psi in np.radians([20, 60, 100, 140])])
    frames = noisy(setup_I, np.repeat(truth.field_batch(gammas), 10, axis=0), seed=9)
    result = bc.calibrate(setup_I, np.repeat(gammas, 10, axis=0), frames)
    assert result["accepted"] and result["residual_noise_ratio"] < 1.3
    moment = {p["name"]: p for p in result["parameters"]}["moment_scale"]
    assert moment["value"] == pytest.approx(scale, abs=3 * moment["std"] + 1e-3)
    np.testing.assert_allclose(result["setup"].moment_Am2, true_setup.moment_Am2, rtol=5e-3)
    # Shuffled labels: the fit cannot explain the data; calibrate refuses it
    # (not accepted, or no physical fit at all).
    try:
        assert not bc.calibrate(setup_I, np.repeat(gammas[::-1], 10, axis=0), frames)["accepted"]
    except ValueError as e:
        assert str(e).startswith("calibrate:")
