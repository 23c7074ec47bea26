"""The figure of one speed profile (docs/profile.md, paper Fig. profile): lambda(t) from the
profile file's knots (`revdmp profile`), and each DOF's |velocity| / vmax and |acceleration| /
amax along the executed trajectory (`revdmp rollout --speed-profile`, finite differences of
its CSV, non-uniform at the last sample).

    /usr/bin/python3 analysis/profile_figure.py PROFILE.json TRAJ.csv OUT_DIR

Writes OUT_DIR/fig_profile.pdf and .png. Runs with Debian's python3 (numpy, matplotlib).
"""
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def main(argv):
    if len(argv) != 4:
        sys.exit("usage: profile_figure.py PROFILE.json TRAJ.csv OUT_DIR")
    prof_path, traj_path, out = argv[1:]
    with open(prof_path) as fh:
        p = json.load(fh)
    data = np.genfromtxt(traj_path, delimiter=",", names=True)
    names = p["dof_names"]
    t = data[data.dtype.names[0]]
    vmax = np.asarray(p["limits"]["vmax"], dtype=float)
    amax = np.asarray(p["limits"]["amax"], dtype=float) if p["limits"]["amax"] else None
    if len(t) < 3 or len(names) != len(vmax):
        sys.exit(f"{traj_path}: too few samples, or DOFs that do not match {prof_path}")
    fig, axes = plt.subplots(3 if amax is not None else 2, 1, figsize=(6.4, 6.4), sharex=True)
    axes[0].plot(p["time"], p["lambda"], color="k")
    axes[0].set_ylabel(r"$\lambda$")
    axes[0].set_title(f"traversal {p['traversal_time']:.3f} s (demonstrated timing {p['length']:.3f} s)")
    d1, d2 = t[1:-1] - t[:-2], t[2:] - t[1:-1]
    for j, name in enumerate(names):
        y = data[name]
        v = (y[2:] - y[:-2]) / (d1 + d2)
        axes[1].plot(t[1:-1], np.abs(v) / vmax[j], label=name)
        if amax is not None:
            a = 2.0 * ((y[2:] - y[1:-1]) / d2 - (y[1:-1] - y[:-2]) / d1) / (d1 + d2)
            axes[2].plot(t[1:-1], np.abs(a) / amax[j], label=name)
    axes[1].set_ylabel(r"$|\dot y_j| / v_{\max,j}$")
    if amax is not None:
        axes[2].set_ylabel(r"$|\ddot y_j| / a_{\max,j}$")
    for ax in axes[1:]:
        ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
        ax.set_ylim(0, 1.15)
        ax.legend(loc="lower right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    os.makedirs(out, exist_ok=True)
    fig.savefig(os.path.join(out, "fig_profile.pdf"), bbox_inches="tight")
    fig.savefig(os.path.join(out, "fig_profile.png"), dpi=150, bbox_inches="tight")


if __name__ == "__main__":
    main(sys.argv)
