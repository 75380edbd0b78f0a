#!/usr/bin/env python3
# SPDX-License-Identifier: BSD-3-Clause
"""Generate independent reference vectors for the point-dipole field.

The field of a uniformly magnetised sphere is computed with magpylib
(magpylib.magnet.Sphere), which is an implementation independent of ballchain.
Outside the sphere that field is exactly the point-dipole field of
docs/design.md section 1, so the vectors check ballchain's dipole model.

Output: test/data/dipole_magpylib.csv, one case per row:

    ball_x_m,ball_y_m,ball_z_m,            ball centre (m)
    moment_x_Am2,moment_y_Am2,moment_z_Am2, dipole moment m = Br V / mu0 * u (A m^2)
    sensor_x_m,sensor_y_m,sensor_z_m,      sensor point (m)
    B_x_T,B_y_T,B_z_T                      magpylib's B at the sensor (T)

with V = pi d^3 / 6 and mu0 = 4e-7 pi (so mu0 / (4 pi) = 1e-7 exactly).

Notes on units and constants:
- magpylib >= 5 works in SI (metres, tesla). The sphere's excitation is given
  as `polarization=` J = mu0 M, in tesla; for an ideal magnet J = Br.
- magpylib's B outside the sphere is J * (d/2)^3 / 3 * (3 r (r.u) - u |r|^2) / |r|^5,
  i.e. it depends on J and d only: mu0 cancels. The moment recorded here uses
  mu0 = 4e-7 pi, and the same mu0 must be used to turn it back into a field
  (B = mu0/(4 pi) (3 r (r.m)/|r|^5 - m/|r|^3)); consistency is what matters.
  magpylib exposes `magpylib.mu_0` (scipy's CODATA 2018 value,
  1.25663706212e-6), which differs from 4e-7 pi by about 1.4e-10 relative; the
  script prints the difference and the moment magpylib itself reports
  (`Sphere.dipole_moment`, which uses its own mu_0).

Regenerate from the repository root with:

    python3 scripts/make_dipole_vectors.py

If the running python lacks magpylib, the script creates a venv at
build/venv-magpylib (python3 -m venv; pip install magpylib numpy) and re-runs
itself with that venv's python.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import venv_bootstrap  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.join(REPO, "build", "venv-magpylib")
DEFAULT_OUT = os.path.join(REPO, "test", "data", "dipole_magpylib.csv")

HEADER = (
    "ball_x_m,ball_y_m,ball_z_m,"
    "moment_x_Am2,moment_y_Am2,moment_z_Am2,"
    "sensor_x_m,sensor_y_m,sensor_z_m,"
    "B_x_T,B_y_T,B_z_T"
)


def ensure_magpylib():
    """Import ["magpylib", "numpy"], or build the venv and re-exec this script in it."""
    venv_bootstrap.ensure(VENV, ["magpylib", "numpy"], ["magpylib>=5", "numpy"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=DEFAULT_OUT, help="CSV to write")
    ap.add_argument("--seed", type=int, default=20240611)
    ap.add_argument("--n-random", type=int, default=200)
    args = ap.parse_args()

    ensure_magpylib()
    import magpylib
    import numpy as np

    major = int(magpylib.__version__.split(".")[0])
    if major < 5:
        sys.exit(
            "magpylib %s: need >= 5 (SI units, polarization= in tesla)"
            % magpylib.__version__
        )

    MU0 = 4e-7 * np.pi
    mu0_magpy = getattr(magpylib, "mu_0", None)

    rng = np.random.default_rng(args.seed)

    def unit(v):
        v = np.asarray(v, dtype=float)
        return v / np.linalg.norm(v)

    def random_unit():
        return unit(rng.standard_normal(3))

    # Each case: (centre m, diameter m, Br T, unit direction, sensor m)
    cases = []

    # Random cases.
    for _ in range(args.n_random):
        d = rng.uniform(3e-3, 10e-3)
        centre = rng.uniform(-0.1, 0.1, size=3)  # 0.2 m cube centred at 0
        u = random_unit()
        br = rng.uniform(1.0, 1.45)
        dist = rng.uniform(2.0, 30.0) * d
        sensor = centre + dist * random_unit()
        cases.append((centre, d, br, u, sensor))

    # Hand-placed cases: the paper's N42 ball (d = 6.35 mm, Br = 1.32 T),
    # sensors on the magnetisation axis and in the equatorial plane.
    d0, br0 = 6.35e-3, 1.32
    ez = np.array([0.0, 0.0, 1.0])
    origin = np.zeros(3)
    c1 = np.array([0.0, 0.0, 0.150])  # paper's base height
    u_oblique = unit([1.0, -2.0, 2.0])
    e_perp = unit(np.cross(u_oblique, [1.0, 0.0, 0.0]))  # perpendicular to u_oblique
    hand = [
        # on the axis
        (origin, d0, br0, ez, np.array([0.0, 0.0, 0.02])),
        (origin, d0, br0, ez, np.array([0.0, 0.0, -0.05])),
        (c1, d0, br0, -ez, np.array([0.0, 0.0, 0.0])),  # chain pointing at the array
        (c1, d0, br0, u_oblique, c1 + 0.03 * u_oblique),
        (c1, d0, br0, u_oblique, c1 - 0.1 * u_oblique),
        # in the equatorial plane
        (origin, d0, br0, ez, np.array([0.02, 0.0, 0.0])),
        (origin, d0, br0, ez, np.array([0.0, -0.05, 0.0])),
        (origin, d0, br0, ez, np.array([0.03, 0.04, 0.0])),
        (c1, d0, br0, np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0405, 0.0])),
        (c1, d0, br0, u_oblique, c1 + 0.06 * e_perp),
    ]
    n_axis, n_eq = 5, 5
    cases.extend(hand)

    rows = []
    max_rel = 0.0
    max_rel_comp = 0.0
    max_rel_moment_attr = 0.0
    for centre, d, br, u, sensor in cases:
        r = sensor - centre
        assert np.linalg.norm(r) > d / 2, "sensor inside the sphere"
        sphere = magpylib.magnet.Sphere(
            position=centre, diameter=d, polarization=br * u
        )
        B = np.asarray(sphere.getB(sensor), dtype=float)

        V = np.pi * d**3 / 6.0
        m = br * V / MU0 * u

        # Moment as magpylib reports it (its own mu_0), for the note below.
        if hasattr(sphere, "dipole_moment"):
            mm = np.asarray(sphere.dipole_moment, dtype=float)
            max_rel_moment_attr = max(
                max_rel_moment_attr, np.linalg.norm(mm - m) / np.linalg.norm(m)
            )

        # Inline numpy dipole formula.
        rn = np.linalg.norm(r)
        Bd = MU0 / (4 * np.pi) * (3 * r * np.dot(r, m) / rn**5 - m / rn**3)
        rel = np.linalg.norm(B - Bd) / np.linalg.norm(Bd)
        max_rel = max(max_rel, rel)
        max_rel_comp = max(
            max_rel_comp, np.max(np.abs(B - Bd)) / np.max(np.abs(Bd))
        )
        rows.append(np.concatenate([centre, m, sensor, B]))

    # Hand-placed cases against the textbook closed forms:
    # on axis B = mu0 |m| / (2 pi r^3) u, equatorial B = -mu0 m / (4 pi r^3).
    max_rel_closed = 0.0
    for i, (centre, d, br, u, sensor) in enumerate(hand):
        row = rows[args.n_random + i]
        m, B = row[3:6], row[9:12]
        rvec = sensor - centre
        rn = np.linalg.norm(rvec)
        if i < n_axis:
            Bc = MU0 / (2 * np.pi * rn**3) * np.dot(m, rvec / rn) * (rvec / rn)
            assert np.linalg.norm(np.cross(rvec, u)) < 1e-12 * rn
        else:
            Bc = -MU0 / (4 * np.pi * rn**3) * m
            assert abs(np.dot(rvec, u)) < 1e-12 * rn
        max_rel_closed = max(
            max_rel_closed, np.linalg.norm(B - Bc) / np.linalg.norm(Bc)
        )
    assert n_axis + n_eq == len(hand)

    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    rel_out = os.path.relpath(out, REPO)
    cmd = "python3 scripts/make_dipole_vectors.py"
    if rel_out != os.path.relpath(DEFAULT_OUT, REPO):
        cmd += " --out " + rel_out
    if args.seed != ap.get_default("seed"):
        cmd += " --seed %d" % args.seed
    if args.n_random != ap.get_default("n_random"):
        cmd += " --n-random %d" % args.n_random
    with open(out, "w", newline="\n") as f:
        f.write(
            "# magpylib %s, numpy %s; made by: %s\n"
            % (magpylib.__version__, np.__version__, cmd)
        )
        f.write(
            "# moment = Br*(pi d^3/6)/mu0*u with mu0 = 4e-7*pi; "
            "%d random cases (seed %d) then %d on-axis and %d equatorial\n"
            % (args.n_random, args.seed, n_axis, n_eq)
        )
        f.write(HEADER + "\n")
        for row in rows:
            # "+ 0.0" turns -0.0 into 0.0 so the file has no "-0".
            f.write(",".join("%.17g" % (v + 0.0) for v in row) + "\n")

    print("magpylib %s, numpy %s" % (magpylib.__version__, np.__version__))
    print("wrote %d cases to %s" % (len(rows), rel_out))
    if mu0_magpy is not None:
        print(
            "mu0: 4e-7*pi = %.17g, magpylib.mu_0 = %.17g, relative difference %.3g"
            % (MU0, mu0_magpy, (mu0_magpy - MU0) / MU0)
        )
        print(
            "  (magpylib's B from polarization does not depend on mu0; "
            "Sphere.dipole_moment uses magpylib.mu_0 and differs from the "
            "recorded moment by up to %.3g relative)" % max_rel_moment_attr
        )
    print("max relative difference |B_magpylib - B_dipole| / |B_dipole|: %.3g" % max_rel)
    print("max componentwise difference / max |B_dipole component|:    %.3g" % max_rel_comp)
    print("hand-placed cases vs axial/equatorial closed forms:         %.3g" % max_rel_closed)
    if max_rel > 1e-13 or max_rel_closed > 1e-13:
        sys.exit("FAIL: magpylib and the dipole formula disagree")


if __name__ == "__main__":
    main()
