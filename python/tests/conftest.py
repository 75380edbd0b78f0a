# SPDX-License-Identifier: BSD-3-Clause
"""Shared fixtures: the shipped setups, the repository, the C++ tools."""
import os

import numpy as np
import pytest

import ballchain as bc

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="session")
def setup_I():
    return bc.load_setup(bc.calib_file("paper_config_I.yaml"))


@pytest.fixture(scope="session")
def setup_II():
    return bc.load_setup(bc.calib_file("paper_config_II.yaml"))


@pytest.fixture(scope="session")
def analyze_cli():
    """ballchain_analyze of the C++ build (scripts/test.sh builds it before the Python tests)."""
    build = os.environ.get("BALLCHAIN_BUILD_DIR", os.path.join(REPO, "build", "release"))
    path = os.path.join(build, "apps", "ballchain_analyze", "ballchain_analyze")
    if not os.access(path, os.X_OK):
        pytest.fail("no %s: build the C++ tree first (cmake --preset release && cmake --build --preset release), "
                    "or set BALLCHAIN_BUILD_DIR" % path)
    return path


def sweep(duration_s=2.0, rate_hz=500.0, phi_rad=0.6, psi_max_rad=2.0):
    """A smooth bend and release: times (n,) and shapes gamma (n, 2)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    psi = psi_max_rad * 0.5 * (1.0 - np.cos(2.0 * np.pi * t / duration_s))
    phi = phi_rad + 0.3 * np.sin(2.0 * np.pi * t / duration_s)
    gammas = np.stack([-psi * np.sin(phi), psi * np.cos(phi)], axis=1)
    return t, gammas


def noisy(setup, q, seed=1):
    """q plus white noise at each channel's sigma (the datasheet's)."""
    rng = np.random.default_rng(seed)
    return q + rng.standard_normal(q.shape) * setup.channel_sigma_T
