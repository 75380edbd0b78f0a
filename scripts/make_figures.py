#!/usr/bin/env python3
# SPDX-License-Identifier: BSD-3-Clause
"""Figures of the paper's analyses from ballchain_analyze's JSON output.

Runs ballchain_analyze (observability, sensitivity, experiment) on the
paper's two setups, keeps the JSON lines under build/figures-data/, and
draws docs/figures/*.png:

- observability_config_I.png, observability_config_II.png: chi contour maps
  over (phi, psi), as the paper's Fig. 3;
- sensitivity_config_I.png, sensitivity_config_II.png: max tip error against
  psi for each noise level (one panel per bending plane), as its Fig. 4;
- experiment_balls.png: estimated (per frame and filtered) against true
  ball positions of the simulated experiment (first rig, the last hold frame
  at each fixture), both methods;
- settings_config_I.png: predicted filtered (and per-frame) mean tip error
  for every allowed MLX90393 OSR / DIG_FILT and three motions, the frame
  rate on a second axis (`ballchain_analyze settings`).

If the running python lacks matplotlib, the script creates a venv at
build/venv-figures (python3 -m venv; pip install matplotlib numpy) and
re-runs itself with that venv's python.

Usage: scripts/make_figures.py [--analyze PATH] [--seed N] [--only NAME,...]

--only draws a subset: observability, sensitivity, experiment, settings.

--analyze defaults to build/release/apps/ballchain_analyze/ballchain_analyze,
what the `release` CMake preset builds:

    cmake --preset release && cmake --build --preset release --target ballchain_analyze
"""

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import venv_bootstrap  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.join(REPO, "build", "venv-figures")
DATA = os.path.join(REPO, "build", "figures-data")
FIGURES = os.path.join(REPO, "docs", "figures")
# What `cmake --preset release` builds (CMakePresets.json).
DEFAULT_ANALYZE = os.path.join(REPO, "build", "release", "apps", "ballchain_analyze", "ballchain_analyze")
SETUPS = {"I": "calib/paper_config_I.yaml", "II": "calib/paper_config_II.yaml"}


def ensure_matplotlib():
    """Import ["matplotlib", "numpy"], or build the venv and re-exec this script in it."""
    venv_bootstrap.ensure(VENV, ["matplotlib", "numpy"], ["matplotlib", "numpy"])


def run(analyze, args, name):
    """Runs ballchain_analyze, stores its stdout, returns the JSON records."""
    os.makedirs(DATA, exist_ok=True)
    path = os.path.join(DATA, name + ".jsonl")
    out = subprocess.run([analyze] + args, cwd=REPO, check=True, stdout=subprocess.PIPE, text=True).stdout
    with open(path, "w") as f:
        f.write(out)
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def observability_figure(plt, np, rows, config, path):
    phis = sorted({r["phi_deg"] for r in rows})
    psis = sorted({r["psi_deg"] for r in rows})
    chi = np.zeros((len(psis), len(phis)))
    index = {(r["phi_deg"], r["psi_deg"]): r["chi_pct"] for r in rows}
    for i, psi in enumerate(psis):
        for j, phi in enumerate(phis):
            chi[i, j] = index[(phi, psi)]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    cs = ax.contourf(phis, psis, chi, levels=np.arange(0, 101, 5), cmap="viridis")
    lines = ax.contour(phis, psis, chi, levels=[30, 40, 50, 60, 70, 80, 90], colors="white", linewidths=0.6)
    ax.clabel(lines, fmt="%d", fontsize=7)
    fig.colorbar(cs, ax=ax, label="chi = sigma_min / sigma_max  [%]")
    ax.set_xlabel("phi [deg]")
    ax.set_ylabel("psi [deg]")
    ax.set_xticks(range(-180, 181, 45))
    ax.set_title("Observability, Config %s" % config)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def sensitivity_figure(plt, rows, config, path):
    phis = sorted({r["phi_deg"] for r in rows})
    noises = sorted({r["noise_pct"] for r in rows})
    fig, axes = plt.subplots(1, len(phis), figsize=(11, 3.6), sharey=True)
    for ax, phi in zip(axes, phis):
        for noise in noises:
            sel = sorted((r for r in rows if r["phi_deg"] == phi and r["noise_pct"] == noise), key=lambda r: r["psi_deg"])
            ax.plot([r["psi_deg"] for r in sel], [r["max_tip_error_pct"] for r in sel], "o-", ms=3,
                    label="%g %% noise" % noise)
        ax.axhline(5.0, color="grey", lw=0.6, ls="--")
        ax.set_title("phi = %g deg" % phi)
        ax.set_xlabel("psi [deg]")
        ax.set_xticks(range(-180, 181, 60))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("max tip error [% of L]")
    axes[0].legend(fontsize=8)
    fig.suptitle("Sensitivity, Config %s (100 samples per point, sigma = pct/3 %% of |q|)" % config, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# (label, ballchain_analyze settings arguments, colour) of each curve.
SETTINGS_MOTIONS = [
    ("hold", ["--motion", "hold"], "tab:green"),
    ("hand, 1 rad/s", ["--motion", "hand", "--speed-rad-s", "1"], "tab:blue"),
    ("sweep, 3 rad/s", ["--motion", "sweep", "--speed-rad-s", "3"], "tab:red"),
]


def settings_figure(plt, np, curves, path):
    """curves: [(label, colour, rows)], rows of one `settings` run each."""
    first = [r for r in curves[0][2] if r.get("record") == "setting"]
    order = sorted(range(len(first)), key=lambda i: -first[i]["frame_rate_hz"])
    labels = ["%d/%d" % (first[i]["osr"], first[i]["dig_filt"]) for i in order]
    x = np.arange(len(order))
    fig, ax = plt.subplots(figsize=(11, 4.6))
    rate_ax = ax.twinx()
    rate_ax.bar(x, [first[i]["frame_rate_hz"] for i in order], color="0.88", width=0.7, zorder=0)
    rate_ax.set_ylabel("frame rate [frames/s]  (grey bars)")
    rate_ax.set_yscale("log")
    ax.set_zorder(rate_ax.get_zorder() + 1)
    ax.patch.set_visible(False)
    for label, colour, rows in curves:
        settings = [r for r in rows if r.get("record") == "setting"]
        rec = [r for r in rows if r.get("record") == "recommendation"][0]
        f = [settings[i]["filtered_mean_tip_error_mm"] for i in order]
        se = [settings[i]["filtered_mean_tip_error_se_mm"] for i in order]
        pf = [settings[i]["per_frame_mean_tip_error_mm"] for i in order]
        ax.errorbar(x, f, yerr=se, fmt="o-", ms=3, lw=1.0, color=colour, capsize=2, label=label + ", filtered")
        ax.plot(x, pf, ":", lw=1.0, color=colour, label=label + ", per frame")
        best = [k for k, i in enumerate(order)
                if settings[i]["osr"] == rec["osr"] and settings[i]["dig_filt"] == rec["dig_filt"]][0]
        ax.plot([x[best]], [f[best]], "*", ms=13, color=colour, markeredgecolor="black", zorder=5)
    for k, i in enumerate(order):
        if first[i]["current"]:
            ax.axvline(x[k], color="grey", lw=0.6, ls="--")
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=90, fontsize=8)
    ax.set_xlabel("OSR / DIG_FILT (fastest first; dashed: firmware default 0/2)")
    ax.set_ylabel("mean tip error [mm]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3, loc="upper left")
    fig.suptitle("Choosing the MLX90393 setting, Config I (GAIN_SEL 7, datasheet noise; star: recommended, "
                 "lowest filtered mean)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def experiment_figure(plt, np, rows, path):
    shapes = [r for r in rows if r.get("record") == "shape"]
    planes = [r for r in rows if r.get("record") == "plane"]
    fig, axes = plt.subplots(2, 2, figsize=(9, 8))
    for col, method in enumerate(["paper", "ballchain"]):
        for row, (phi_set, axis, label) in enumerate([((0.0, 180.0), 0, "x"), ((90.0, 270.0), 1, "y")]):
            ax = axes[row, col]
            for s in shapes:
                if s["method"] != method or s["phi_deg"] not in phi_set:
                    continue
                t = np.array(s["true_ball_m"]) * 1e3
                e = np.array(s["estimated_ball_m"]) * 1e3
                f = np.array(s["filtered_ball_m"]) * 1e3
                ax.plot(t[:, axis], t[:, 2], "o-", color="black", ms=3, lw=0.8)
                ax.plot(e[:, axis], e[:, 2], "x--", color="tab:red", ms=4, lw=0.8)
                ax.plot(f[:, axis], f[:, 2], "+-", color="tab:blue", ms=4, lw=0.8)
            plane = 0 if row == 0 else 90
            p = [q for q in planes if q["method"] == method and q["plane_deg"] == plane]
            note = "" if not p else ("\nall rigs, mean / max: per frame %.2f / %.2f mm, filtered %.2f / %.2f mm"
                                     % (p[0]["mean_tip_error_mm"], p[0]["max_tip_error_mm"],
                                        p[0]["filtered_mean_tip_error_mm"], p[0]["filtered_max_tip_error_mm"]))
            ax.set_title("%s method, plane phi = %d%s" % (method, plane, note), fontsize=8)
            ax.set_xlabel("%s [mm]" % label)
            ax.set_ylabel("z [mm]")
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
    axes[0, 0].plot([], [], "o-", color="black", label="true")
    axes[0, 0].plot([], [], "x--", color="tab:red", label="per frame")
    axes[0, 0].plot([], [], "+-", color="tab:blue", label="filtered")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Simulated experiment, Config I, datasheet noise at 492 frames/s: true (black), per-frame (red) and "
                 "filtered (blue) balls,\nfirst rig, last frame of each fixture's hold", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--analyze", default=DEFAULT_ANALYZE,
                    help="ballchain_analyze to run (default: the release preset's, %(default)s)")
    ap.add_argument("--seed", default="1")
    ap.add_argument("--only", default="observability,sensitivity,experiment,settings",
                    help="comma-separated subset of: observability, sensitivity, experiment, settings")
    args = ap.parse_args()
    only = set(args.only.split(","))
    if not os.access(args.analyze, os.X_OK):
        sys.exit("%s: not found or not executable; build it with `cmake --preset release && "
                 "cmake --build --preset release --target ballchain_analyze`, or pass --analyze PATH" % args.analyze)
    ensure_matplotlib()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    os.makedirs(FIGURES, exist_ok=True)
    for config, setup in SETUPS.items():
        if "observability" in only:
            rows = run(args.analyze, ["observability", "--setup", setup, "--phi-step-deg", "2", "--psi-step-deg", "2"],
                       "observability_config_" + config)
            observability_figure(plt, np, rows, config, os.path.join(FIGURES, "observability_config_%s.png" % config))
        if "sensitivity" in only:
            rows = run(args.analyze, ["sensitivity", "--setup", setup, "--noise-pct", "0,5,10", "--samples", "100",
                                      "--seed", args.seed, "--quiet"], "sensitivity_config_" + config)
            sensitivity_figure(plt, rows, config, os.path.join(FIGURES, "sensitivity_config_%s.png" % config))
    if "experiment" in only:
        rows = run(args.analyze, ["experiment", "--setup", SETUPS["I"], "--seed", args.seed, "--shapes", "--quiet"],
                   "experiment_config_I")
        experiment_figure(plt, np, rows, os.path.join(FIGURES, "experiment_balls.png"))
    if "settings" in only:
        curves = []
        for label, extra, colour in SETTINGS_MOTIONS:
            name = "settings_config_I_" + label.split(",")[0]
            rows = run(args.analyze, ["settings", "--setup", SETUPS["I"], "--seed", args.seed] + extra, name)
            curves.append((label, colour, rows))
        settings_figure(plt, np, curves, os.path.join(FIGURES, "settings_config_I.png"))
    print("figures in " + FIGURES)


if __name__ == "__main__":
    main()
