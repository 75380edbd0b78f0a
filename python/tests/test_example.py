# SPDX-License-Identifier: BSD-3-Clause
"""examples/python/simulate_and_estimate.py runs and draws its figure."""
import os
import re
import subprocess
import sys

from conftest import REPO


def test_example_simulates_estimates_and_plots(tmp_path):
    figure = tmp_path / "figure.png"
    out = subprocess.run([sys.executable, os.path.join(REPO, "examples", "python", "simulate_and_estimate.py"),
                          "--duration-s", "1.0", "--out", str(figure)], capture_output=True, text=True, check=True)
    per_frame, filtered = map(float, re.search(r"([0-9.]+) mm per frame, ([0-9.]+) mm filtered", out.stdout).groups())
    assert filtered < per_frame < 3.0
    with open(figure, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert figure.stat().st_size > 20000
