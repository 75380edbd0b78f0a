# SPDX-License-Identifier: BSD-3-Clause
"""ShapeEstimator and ShapeFilter on a simulated run at the datasheet noise."""
import numpy as np
import pytest

import ballchain as bc
from conftest import noisy, sweep


@pytest.fixture(scope="module")
def run_I(setup_I):
    t, gammas = sweep()
    model = bc.FieldModel(setup_I)
    truth_tip = np.array([model.tip(g) for g in gammas])
    q = noisy(setup_I, model.field_batch(gammas))
    return t, gammas, truth_tip, q


def test_estimate_recovers_the_shape_without_noise(setup_I):
    model = bc.FieldModel(setup_I)
    estimator = bc.ShapeEstimator(setup_I)
    for phi, psi in ((0.0, 0.5), (1.0, 1.5), (-2.5, 2.8)):
        gamma = bc.gamma_from_phi_psi(phi, psi)
        e = estimator.estimate(model.field(gamma))
        assert e.status == "converged" and e.usable
        np.testing.assert_allclose(e.gamma, gamma, atol=1e-6)
        np.testing.assert_allclose(e.tip_m, model.tip(gamma), atol=1e-8)
        assert e.balls_m.shape == (10, 3)
        assert e.phi == pytest.approx(np.arctan2(-e.gamma[0], e.gamma[1]))
        assert e.psi == pytest.approx(np.linalg.norm(e.gamma))
        assert e.cold_start and e.iterations > 0 and 0 < e.chi <= 1


def test_an_estimate_names_its_model_and_parameters(setup_I):
    model = bc.FieldModel(setup_I)
    estimator, filt = bc.ShapeEstimator(setup_I), bc.ShapeFilter(setup_I)
    gamma = bc.gamma_from_phi_psi(0.4, 1.2)
    e = estimator.estimate(model.field(gamma))
    assert e.model == "constant_curvature" and e.param_names == ["gamma_x", "gamma_y"]
    np.testing.assert_array_equal(e.params, e.gamma)
    assert e.params_cov.shape == (2, 2) and e.params_std.shape == (2,)
    np.testing.assert_allclose(e.params_std, np.sqrt(np.diag(e.params_cov)))
    f = filt.update(model.field(gamma), t_s=0.0)
    assert f.model == "constant_curvature" and f.params_rate.shape == (2,)
    # Nothing known: infinite spread, never a 0 that reads as certain.
    bad = estimator.estimate(np.full(12, np.nan))
    assert bad.status == "invalid_input" and np.all(np.isinf(bad.params_std))


def test_track_follows_a_noisy_run(setup_I, run_I):
    t, gammas, truth_tip, q = run_I
    estimator = bc.ShapeEstimator(setup_I)
    errors, inside = [], 0
    for k in range(len(t)):
        e = estimator.track(q[k])
        assert e.usable, (k, e)
        errors.append(np.linalg.norm(e.tip_m - truth_tip[k]))
        # The covariance is honest: the shape error inside the 3-sigma ellipse
        # (chi-square, 2 dof, 99.7 %) as often as it should be.
        err = e.gamma - gammas[k]
        inside += err @ np.linalg.solve(e.gamma_cov, err) < 11.6
    length = setup_I.chain_length_m
    assert np.mean(errors) < 0.03 * length  # the paper: 1-3 % of the length at 5-10 % noise
    assert inside / len(t) > 0.98


def test_filter_beats_the_per_frame_estimate(setup_I, run_I):
    t, gammas, truth_tip, q = run_I
    estimator, filt = bc.ShapeEstimator(setup_I), bc.ShapeFilter(setup_I)
    per_frame, filtered = [], []
    for k in range(len(t)):
        e = estimator.track(q[k])
        f = filt.update(q[k], t_s=t[k])
        assert isinstance(f, bc.Estimate) and isinstance(f, bc.FilterEstimate)
        assert f.gamma_rate.shape == (2,) and f.state_cov.shape == (4, 4)
        per_frame.append(np.linalg.norm(e.tip_m - truth_tip[k]))
        filtered.append(np.linalg.norm(f.tip_m - truth_tip[k]))
    assert f.filter_status in ("updated", "gated")
    skip = 50  # the filter's start-up
    assert np.mean(filtered[skip:]) < 0.8 * np.mean(per_frame[skip:])
    # The rate is the derivative of the true shape (finite differences), to within its noise.
    true_rate = np.gradient(gammas, t, axis=0)[-100]
    assert np.linalg.norm(f.gamma_rate - np.gradient(gammas, t, axis=0)[-1]) < 0.5 * np.abs(true_rate).max() + 0.5


def test_filter_and_smooth_arrays(setup_I, run_I):
    t, gammas, truth_tip, q = run_I
    run = bc.filter_and_smooth(setup_I, q, t)
    for name in ("filtered", "smoothed"):
        r = run[name]
        assert r["gamma"].shape == (len(t), 2) and r["tip_m"].shape == (len(t), 3)
        assert r["tip_cov_m2"].shape == (len(t), 3, 3) and r["initialised"].dtype == bool
        assert len(r["filter_status"]) == len(t)
    err = {k: np.linalg.norm(run[k]["tip_m"] - truth_tip, axis=1)[50:].mean() for k in ("filtered", "smoothed")}
    assert err["smoothed"] < err["filtered"]
    # The batch filter is the same filter as update() frame by frame.
    filt = bc.ShapeFilter(setup_I)
    for k in range(20):
        f = filt.update(q[k], t_s=t[k])
    np.testing.assert_allclose(run["filtered"]["gamma"][19], f.gamma, rtol=1e-12)


def test_statuses_for_bad_frames(setup_I):
    estimator = bc.ShapeEstimator(setup_I)
    model = bc.FieldModel(setup_I)
    assert estimator.estimate(np.full(12, np.nan)).status == "invalid_input"
    assert estimator.estimate(np.zeros(12)).status == "no_signal"
    q = model.field([0.2, 0.4])
    q[3:6] = np.nan  # one sensor missing: still an estimate, that sensor dropped
    e = estimator.estimate(q)
    assert e.usable and e.dropped_channels == [3, 4, 5] and e.channels_used == 9
    assert estimator.estimate(-model.field([0.2, 0.4])).status == "model_mismatch"


def test_a_rig_of_five_sensors_runs_the_dynamic_estimator(setup_I):
    """Not four sensors: the dynamic-size estimator and filter, same answers."""
    extra = "  - {name: s4, i2c_address: 0x10, position_m: [0.02, 0.02, 0.0], rotation: [[0, -1, 0], [1, 0, 0], [0, 0, 1]]}\n"
    five = bc.parse_setup(setup_I.to_yaml().replace("sensors:\n", "sensors:\n" + extra, 1), "five.yaml")
    assert five.num_sensors == 5 and five.num_channels == 15
    model = bc.FieldModel(five)
    gamma = bc.gamma_from_phi_psi(-0.8, 1.4)
    estimator, filt = bc.ShapeEstimator(five), bc.ShapeFilter(five)
    assert estimator.num_channels == 15 and filt.num_channels == 15
    e = estimator.estimate(model.field(gamma))
    assert e.usable and np.allclose(e.gamma, gamma, atol=1e-6)
    f = filt.update(model.field(gamma), t_s=0.0)
    assert f.filter_status == "initialised" and np.allclose(f.gamma, gamma, atol=1e-6)
    with pytest.raises(ValueError, match=r"q: expected shape \(15,\)"):
        estimator.track(model.field(gamma)[:12])


def test_readings_carry_the_setups_offsets(setup_I):
    """field() is the chain's field alone; a sensor reads it plus its offset, which the
    estimator subtracts (a tared setup: every offset non-zero)."""
    rng = np.random.default_rng(11)
    background = rng.normal(0.0, 30e-6, 12)
    tared = bc.tare(setup_I, noisy(setup_I, np.tile(background, (300, 1)), seed=12))["setup"]
    offsets = np.concatenate([s["offset_T"] for s in tared.sensors])
    model = bc.FieldModel(tared)
    gamma = bc.gamma_from_phi_psi(0.4, 1.1)
    np.testing.assert_array_equal(model.field(gamma), bc.FieldModel(setup_I).field(gamma))
    e = bc.ShapeEstimator(tared).estimate(model.field(gamma) + offsets)
    assert e.usable and np.allclose(e.gamma, gamma, atol=1e-6)
    assert bc.ShapeEstimator(tared).estimate(model.field(gamma)).status == "model_mismatch"
