#!/usr/bin/env python3
# SPDX-License-Identifier: BSD-3-Clause
"""Speed of the Python package against the peer a Python user would pick.

  1. The field of the ten-ball chain at four sensors for 10,000 shapes:
     FieldModel.field_batch against magpylib (Sphere magnets, the same
     positions and moments), magpylib vectorised over the shapes (one getB
     call with paths: its fastest use) and called per shape (its common use).
     The shapes' geometry for magpylib is prepared outside the timing.
  2. One ShapeEstimator.track() and one ShapeFilter.update() call from
     Python along a noisy run, and one FieldModel.field() call.

Best of --repeat runs each, one thread (pin with taskset -c 0 for one core).

    pip install '.[test]'; python bench/python/bench_vs_magpylib.py [--shapes 10000]
"""
import argparse
import time

import numpy as np

import ballchain as bc


def best_time(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def magpylib_spheres(model, gammas, magpy):
    """One Sphere per ball, its path over all shapes (position and orientation)."""
    from scipy.spatial.transform import Rotation
    balls = np.array([model.balls(g) for g in gammas])      # (n, 10, 3)
    moments = np.array([model.moments(g) for g in gammas])  # (n, 10, 3)
    d = model.chain_length_m / model.num_balls
    volume = np.pi * d ** 3 / 6.0
    spheres = []
    for k in range(model.num_balls):
        m = moments[:, k, :]
        mu = np.linalg.norm(m, axis=1)
        u = m / mu[:, None]
        axis = np.cross(np.array([0.0, 0.0, 1.0]), u)  # rotate z onto u
        s = np.linalg.norm(axis, axis=1)
        angle = np.arctan2(s, u[:, 2])
        rotvec = np.where(s[:, None] > 1e-15, axis / np.maximum(s, 1e-300)[:, None] * angle[:, None],
                          np.where(u[:, 2:3] < 0, [[np.pi, 0.0, 0.0]], [[0.0, 0.0, 0.0]]))
        spheres.append(magpy.magnet.Sphere(polarization=(0.0, 0.0, 4e-7 * np.pi * mu[0] / volume), diameter=d,
                                           position=balls[:, k, :], orientation=Rotation.from_rotvec(rotvec)))
    return spheres, balls, moments, d, volume


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--setup", default=bc.calib_file("paper_config_I.yaml"))
    p.add_argument("--shapes", type=int, default=10000)
    p.add_argument("--per-shape-sample", type=int, default=200, help="shapes for magpylib's per-shape loop")
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    import magpylib as magpy

    setup = bc.load_setup(args.setup)
    model = bc.FieldModel(setup)
    rng = np.random.default_rng(1)
    psi = rng.uniform(0.0, np.pi, args.shapes)
    phi = rng.uniform(-np.pi, np.pi, args.shapes)
    gammas = np.stack([-psi * np.sin(phi), psi * np.cos(phi)], axis=1)
    sensors = np.array([s["position_m"] for s in setup.sensors])

    q = model.field_batch(gammas)
    t_batch = best_time(lambda: model.field_batch(gammas), args.repeat)

    spheres, balls, moments, d, volume = magpylib_spheres(model, gammas, magpy)
    B = magpy.getB(spheres, sensors, sumup=True)  # (n, 4, 3), world frame = the sensors' (identity rotations)
    worst = np.abs(B.reshape(args.shapes, -1) - q).max() / np.abs(q).max()
    t_magpy = best_time(lambda: magpy.getB(spheres, sensors, sumup=True), max(1, args.repeat // 2))

    n_loop = min(args.per_shape_sample, args.shapes)
    per_shape_spheres = [[magpy.magnet.Sphere(polarization=4e-7 * np.pi * moments[i, k] / volume, diameter=d,
                                              position=balls[i, k]) for k in range(model.num_balls)]
                         for i in range(n_loop)]
    t_loop = best_time(lambda: [magpy.getB(s, sensors, sumup=True) for s in per_shape_spheres], 1)

    # A stream as the sensors give it: 4 s at 500 frames/s of a chain bending
    # to psi = 115 deg and back while its plane turns, at the datasheet noise.
    times = np.arange(0.0, 4.0, 2e-3)
    psi_t = 2.0 * 0.5 * (1.0 - np.cos(2.0 * np.pi * times / 4.0))
    phi_t = 0.5 + 1.0 * times / 4.0
    stream_gammas = np.stack([-psi_t * np.sin(phi_t), psi_t * np.cos(phi_t)], axis=1)
    stream = model.field_batch(stream_gammas) + rng.standard_normal((len(times), 12)) * setup.channel_sigma_T
    estimator = bc.ShapeEstimator(setup)
    estimator.estimate(stream[0])
    t_track = best_time(lambda: [estimator.track(x) for x in stream], args.repeat) / len(stream)
    clock = {"t0": 0.0}

    def run_filter(filt):
        clock["t0"] += 10.0  # each repeat later than the last: a new run, not a jump back in time
        for x, tk in zip(stream, times + clock["t0"]):
            filt.update(x, t_s=tk)

    filt = bc.ShapeFilter(setup)
    t_update = best_time(lambda: run_filter(filt), args.repeat) / len(stream)
    g0 = gammas[0]
    t_field = best_time(lambda: [model.field(g0) for _ in range(10000)], args.repeat) / 10000

    us = 1e6
    print("field of %d balls at %d sensors, %d shapes (agree with magpylib to %.1e relative):"
          % (model.num_balls, len(sensors), args.shapes, worst))
    print("  ballchain FieldModel.field_batch   %8.3f us/shape" % (us * t_batch / args.shapes))
    print("  magpylib getB, vectorised (paths)  %8.3f us/shape   %6.0fx slower" %
          (us * t_magpy / args.shapes, t_magpy / t_batch))
    print("  magpylib getB, per shape           %8.1f us/shape   %6.0fx slower" %
          (us * t_loop / n_loop, (t_loop / n_loop) / (t_batch / args.shapes)))
    print("one call from Python:")
    print("  FieldModel.field(gamma)            %8.3f us" % (us * t_field))
    print("  ShapeEstimator.track(q)            %8.3f us (mean over a %d-frame stream)" % (us * t_track, len(stream)))
    print("  ShapeFilter.update(q, t_s)         %8.3f us" % (us * t_update))


if __name__ == "__main__":
    main()
