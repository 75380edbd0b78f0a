#!/usr/bin/env python3
# SPDX-License-Identifier: BSD-3-Clause
"""Simulate a run, estimate it frame by frame and with the filter, and plot.

A chain of Config I bends (psi 0 -> 120 deg -> 0 while its plane turns) in
front of four sensors with the datasheet's noise, at the sensors' 500
frames/s. Each frame is estimated by ShapeEstimator.track() (per frame) and
ShapeFilter.update() (over time); the figure shows the chain at a few
instants (truth and estimate, side view) and both tip errors over time.

    pip install '.[examples]'        # ballchain and matplotlib
    python examples/python/simulate_and_estimate.py [--setup FILE] [--out figure.png]
"""
import argparse

import matplotlib
import numpy as np

import ballchain as bc

matplotlib.use("Agg")  # a file, no window: works over ssh and in CI
import matplotlib.pyplot as plt  # noqa: E402


def simulate(setup, duration_s, seed):
    """Times, true shapes and noisy raw frames at the setup's frame rate."""
    rate_hz = 1e6 / setup.frame_period_us
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    psi = np.radians(120.0) * 0.5 * (1.0 - np.cos(2.0 * np.pi * t / duration_s))
    phi = np.radians(30.0) + np.radians(60.0) * t / duration_s
    gammas = np.stack([-psi * np.sin(phi), psi * np.cos(phi)], axis=1)
    model = bc.FieldModel(setup)
    rng = np.random.default_rng(seed)
    # What the sensors read: the chain's field, each sensor's background
    # (the setup's offsets, which the estimator subtracts) and the noise.
    offsets_T = np.concatenate([s["offset_T"] for s in setup.sensors])
    noise_T = rng.standard_normal((len(t), setup.num_channels)) * setup.channel_sigma_T
    frames = model.field_batch(gammas) + offsets_T + noise_T
    return t, gammas, frames


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--setup", default=bc.calib_file("paper_config_I.yaml"))
    p.add_argument("--duration-s", type=float, default=4.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="simulate_and_estimate.png")
    args = p.parse_args()

    setup = bc.load_setup(args.setup)
    model = bc.FieldModel(setup)
    t, gammas, frames = simulate(setup, args.duration_s, args.seed)
    truth_tip = np.array([model.tip(g) for g in gammas])

    estimator, tracker = bc.ShapeEstimator(setup), bc.ShapeFilter(setup)
    per_frame = [estimator.track(q) for q in frames]
    filtered = [tracker.update(q, t_s=tk) for q, tk in zip(frames, t)]
    err_frame = 1e3 * np.linalg.norm([e.tip_m for e in per_frame] - truth_tip, axis=1)
    err_filter = 1e3 * np.linalg.norm([e.tip_m for e in filtered] - truth_tip, axis=1)
    length_mm = 1e3 * setup.chain_length_m
    print("%d frames of %s: mean tip error %.2f mm per frame, %.2f mm filtered (chain %.1f mm)"
          % (len(t), setup.name, err_frame.mean(), err_filter.mean(), length_mm))

    fig, (ax_chain, ax_err) = plt.subplots(1, 2, figsize=(11, 4.5))
    base = setup.world_T_base[:3, 3]
    for k, colour in zip(np.linspace(0, len(t) // 2, 4).astype(int), plt.cm.viridis(np.linspace(0, 0.9, 4))):
        true_balls = np.vstack([base, model.balls(gammas[k])])
        ax_chain.plot(1e3 * true_balls[:, 0], 1e3 * true_balls[:, 2], "-", color=colour, lw=6, alpha=0.3)
        est = np.vstack([base, filtered[k].balls_m])
        ax_chain.plot(1e3 * est[:, 0], 1e3 * est[:, 2], "o-", color=colour, ms=4, label="t = %.2f s" % t[k])
    sensors = np.array([s["position_m"] for s in setup.sensors])
    ax_chain.plot(1e3 * sensors[:, 0], 1e3 * sensors[:, 2], "ks", label="sensors")
    ax_chain.set(xlabel="x (mm)", ylabel="z (mm)", title="chain: truth (wide) and filter (dots)", aspect="equal")
    ax_chain.legend(fontsize=8)
    ax_err.plot(t, err_frame, lw=0.6, label="per frame (track)")
    ax_err.plot(t, err_filter, lw=1.2, label="filter (update)")
    ax_err.set(xlabel="t (s)", ylabel="tip error (mm)", title="tip error, datasheet noise")
    ax_err.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print("figure: " + args.out)


if __name__ == "__main__":
    main()
