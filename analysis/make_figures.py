#!/usr/bin/env python3
"""Figures from the results directories (PDF for the paper, PNG for the README).

    .venv/bin/python analysis/make_figures.py RESULTS_DIR OUT_DIR

RESULTS_DIR holds one directory per experiment (figures, accuracy,
reversibility, generalisation, perturbation, speed, profile, recovery,
recovery_mujoco)
and the sweep directories (sweep_rdmp_gains, sweep_sd_stiffness,
sweep_rdmp_stiffness_*), as scripts/experiments.sh writes them, and
optionally the larger runs of docs/mujoco.md (recovery_mujoco_large,
sweep_rdmp_stiffness_insertion_large: *_large figures). Missing experiments
are skipped with a message.
"""
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from revdmp.results import load_results, read_rows  # noqa: E402
from revdmp.stats import median, quantile  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import load_labels, MODEL_COLORS, MODEL_ORDER, exists, label  # noqa: E402

plt.rcParams.update({"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
                     "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 1.0,
                     "figure.dpi": 150, "savefig.bbox": "tight", "pdf.fonttype": 42})


def save(fig, out, name):
    os.makedirs(out, exist_ok=True)
    fig.savefig(os.path.join(out, name + ".pdf"))
    fig.savefig(os.path.join(out, name + ".png"), dpi=150)
    plt.close(fig)
    print("  wrote %s.{pdf,png}" % name)


def color(m):
    return MODEL_COLORS.get(m, "k")


def dof_columns(rows, lead):
    return [k for k in rows[0].keys() if k not in lead]


def group(rows, *keys):
    g = {}
    for r in rows:
        g.setdefault(tuple(r[k] for k in keys), []).append(r)
    return g


def trajectory_files(res, exp, prefix):
    d = os.path.join(res, exp, "trajectories")
    if not os.path.isdir(d):
        return []
    files = sorted(f for f in os.listdir(d) if f.startswith(prefix) and f.endswith(".csv"))
    return [os.path.join(d, f) for f in files]


def pick_demo_file(files, prefer=("lasa/", "robot3d/", "data/")):
    """The trajectory file of the first demonstration of the preferred data set."""
    for p in prefer:
        for f in files:
            rows = read_rows(f)
            if rows and str(rows[0]["demo"]).startswith(p):
                return f, rows
    if files:
        return files[0], read_rows(files[0])
    return None, None


def clip_box(ax, y, margin=0.35):
    lo, hi = np.nanmin(y, axis=0), np.nanmax(y, axis=0)
    span = np.maximum(hi - lo, 1e-12)
    ax.set_xlim(lo[0] - margin * span[0], hi[0] + margin * span[0])
    if y.shape[1] > 1:
        ax.set_ylim(lo[1] - margin * span[1], hi[1] + margin * span[1])


# ---------------------------------------------------------------------------


def fig_lde(res, out):
    d = os.path.join(res, "figures")
    if not exists(d, "metrics", "lde_field.csv"):
        print("  figures: no results, skipped")
        return
    r = load_results(d)
    field = r.rows("lde_field")
    traj = read_rows(os.path.join(d, "trajectories", "lde_trajectories.csv"))
    y0, g = float(r.config["figures"]["y0"]), float(r.config["figures"]["g"])
    y = np.array([r["y"] for r in field])
    for variant, num, title in [("lde", 1, "LDE (10)"), ("slde", 2, "stabilised LDE (13)-(15)")]:
        fig, ax = plt.subplots(1, 2, figsize=(6.6, 2.4))
        for lam, ls in [("forward", "-"), ("backward", "--")]:
            ax[0].plot(y, [r["%s_%s" % (variant, lam)] for r in field], ls, color="k",
                       label=r"$\lambda = %s1$" % ("+" if lam == "forward" else "-"))
        ax[0].axhline(0, color="0.7", lw=0.6)
        for v, n in [(y0, "$y_0$"), (g, "$g$")]:
            ax[0].axvline(v, color="0.6", lw=0.6, ls=":")
            ax[0].text(v, ax[0].get_ylim()[1] * 0.9, " " + n, fontsize=7)
        ax[0].set_xlabel("$y$")
        ax[0].set_ylabel(r"$\dot y$")
        ax[0].set_title("Fig. %d: %s, $y_0 = %g$, $g = %g$" % (num, title, y0, g))
        ax[0].legend(loc="lower center")
        for (var, lam, ys), rows in sorted(group(traj, "variant", "direction", "y_start").items()):
            if var != variant:
                continue
            t = [r["t"] for r in rows]
            yy = [r["y"] for r in rows]
            c = plt.cm.viridis((ys - (y0 - 1)) / (g - y0 + 2))
            ax[1].plot(t, yy, "-" if lam == "forward" else "--", color=c)
            if t[-1] < 0.99 * max(r["t"] for r in traj):
                ax[1].plot(t[-1], yy[-1], "x", color=c)
        ax[1].set_ylim(y0 - 0.75 * (g - y0), g + 0.75 * (g - y0))
        ax[1].set_xlabel("$t$ [s]")
        ax[1].set_ylabel("$y$")
        ax[1].set_title("forward (solid), backward (dashed)")
        save(fig, out, "fig%d_%s" % (num, variant))


def fig_accuracy(res, out):
    d = os.path.join(res, "accuracy")
    if not exists(d, "metrics", "accuracy.csv"):
        print("  accuracy: no results, skipped")
        return
    rows = load_results(d).rows("accuracy")
    worst = {}
    for r in rows:
        key = (r["demo"], r["model"], r["direction"])
        worst[key] = max(worst.get(key, 0.0), r["rmse_pct"])
    groups = [(m, dr) for m in MODEL_ORDER for dr in ("forward", "backward")
              if any(k[1] == m and k[2] == dr for k in worst)]
    fig, ax = plt.subplots(figsize=(6.6, 2.6))
    data = []
    for m, dr in groups:
        v = np.array([w for k, w in worst.items() if k[1] == m and k[2] == dr])
        data.append(np.clip(v, 1e-4, 1e9))
    bp = ax.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 2}, patch_artist=True)
    for patch, (m, dr) in zip(bp["boxes"], groups):
        patch.set_facecolor(color(m))
        patch.set_alpha(0.6 if dr == "forward" else 0.3)
    ax.set_yscale("log")
    ax.set_xticks(range(1, len(groups) + 1))
    ax.set_xticklabels(["%s\n%s" % (label(m), "fwd" if dr == "forward" else "bwd") for m, dr in groups], fontsize=6)
    ax.set_ylabel("RMSE, worst DOF [% of range]")
    n = len({k[0] for k in worst})
    ax.set_title("Reproduction error per demonstration (%d demonstrations; whiskers 5-95 %%)" % n)
    ax.axhline(1.0, color="0.6", lw=0.6, ls=":")
    save(fig, out, "fig_accuracy_box")

    f, tr = pick_demo_file(trajectory_files(res, "accuracy", "accuracy_"))
    if tr:
        dofs = dof_columns(tr, {"demo", "model", "direction", "t"})
        fig, axes = plt.subplots(1, 2, figsize=(6.6, 2.8))
        for ax, direction in zip(axes, ("forward", "backward")):
            for (m, dr), rr in group(tr, "model", "direction").items():
                if m != "demonstration" and dr != direction:
                    continue
                yy = np.array([[r[c] for c in dofs[:2]] for r in rr])
                ax.plot(yy[:, 0], yy[:, 1], color=color(m), lw=2.5 if m == "demonstration" else 1.0,
                        ls="-" if m == "demonstration" else ("--" if direction == "backward" else "-"),
                        label=label(m), alpha=0.8)
            demo = np.array([[r[c] for c in dofs[:2]] for r in tr if r["model"] == "demonstration"])
            clip_box(ax, demo)
            ax.plot(demo[0, 0], demo[0, 1], "o", color="k", ms=3)
            ax.plot(demo[-1, 0], demo[-1, 1], "*", color="k", ms=5)
            ax.set_xlabel(dofs[0])
            ax.set_ylabel(dofs[1])
            ax.set_title("%s: %s" % (tr[0]["demo"], "forward from o" if direction == "forward"
                                     else "backward from rest at the goal *"))
        axes[0].legend(loc="best", fontsize=6)
        save(fig, out, "fig_accuracy_paths")


def fig_reversibility(res, out):
    d = os.path.join(res, "reversibility")
    if not exists(d, "metrics", "reversibility.csv"):
        print("  reversibility: no results, skipped")
        return
    rows = load_results(d).rows("reversibility")
    fig, ax = plt.subplots(1, 2, figsize=(6.6, 2.5))
    for m in MODEL_ORDER:
        rr = [r for r in rows if r["model"] == m]
        if not rr:
            continue
        fr = sorted({r["fraction"] for r in rr})
        for k, key in enumerate(("retrace_pct", "back_to_start_pct")):
            med = [median([r[key] for r in rr if r["fraction"] == f]) for f in fr]
            p90 = [quantile([r[key] for r in rr if r["fraction"] == f], 0.9) for f in fr]
            ax[k].plot(fr, np.clip(med, 1e-5, 1e9), "o-", color=color(m), label=label(m), ms=3)
            ax[k].plot(fr, np.clip(p90, 1e-5, 1e9), "v:", color=color(m), ms=2)
    for k, t in enumerate(("retrace error (max distance to the forward path)", "distance to $y_0$ at the end")):
        ax[k].set_yscale("log")
        ax[k].set_xlabel("reversal at fraction of the forward run")
        ax[k].set_ylabel("% of range (median o, p90 v)")
        ax[k].set_title(t)
    ax[0].legend(fontsize=6)
    save(fig, out, "fig_reversibility_summary")

    f, tr = pick_demo_file(trajectory_files(res, "reversibility", "reversibility_"))
    if tr:
        dofs = dof_columns(tr, {"demo", "model", "fraction", "t"})
        demo = np.array([[r[c] for c in dofs[:2]] for r in tr if r["model"] == "demonstration"])
        T = max(r["t"] for r in tr if r["model"] == "demonstration")
        models = [m for m in MODEL_ORDER if any(r["model"] == m for r in tr)]
        fig, axes = plt.subplots(1, len(models), figsize=(1.45 * len(models) + 0.4, 1.9), squeeze=False)
        for ax, m in zip(axes[0], models):
            rr = [r for r in tr if r["model"] == m and r["fraction"] == 0.5]
            yy = np.array([[r[c] for c in dofs[:2]] for r in rr])
            t = np.array([r["t"] for r in rr])
            ax.plot(demo[:, 0], demo[:, 1], color="0.8", lw=3)
            fwd = t <= 0.5 * T + 1e-9
            ax.plot(yy[fwd, 0], yy[fwd, 1], color=color(m), lw=1.2)
            ax.plot(yy[~fwd, 0], yy[~fwd, 1], color="k", lw=0.8, ls="--")
            ax.plot(demo[0, 0], demo[0, 1], "o", color="k", ms=3)
            clip_box(ax, demo)
            ax.set_title(label(m), fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
        fig.suptitle("%s: forward to 50 %% (colour), then back (dashed)" % tr[0]["demo"], fontsize=8, y=1.04)
        save(fig, out, "fig_reversibility_paths")


def fig_generalisation(res, out):
    d = os.path.join(res, "generalisation")
    if not exists(d, "metrics", "generalisation.csv"):
        print("  generalisation: no results, skipped")
        return
    rows = load_results(d).rows("generalisation")
    kinds = sorted({(r["goal_kind"], r["goal_size"]) for r in rows})
    models = [m for m in MODEL_ORDER if any(r["model"] == m for r in rows)]
    fig, ax = plt.subplots(1, 2, figsize=(6.6, 2.5))
    width = 0.8 / len(models)
    for k, key in enumerate(("end_pct", "deviation_pct")):
        for i, m in enumerate(models):
            data = [np.clip([r[key] for r in rows if r["model"] == m and (r["goal_kind"], r["goal_size"]) == kk], 1e-5, 1e9)
                    for kk in kinds]
            pos = np.arange(len(kinds)) + (i - (len(models) - 1) / 2) * width
            bp = ax[k].boxplot(data, positions=pos, widths=width * 0.9, whis=(5, 95), showfliers=False, patch_artist=True)
            for b in bp["boxes"]:
                b.set_facecolor(color(m))
                b.set_alpha(0.6)
            ax[k].plot([], [], "s", color=color(m), label=label(m))
        ax[k].set_yscale("log")
        ax[k].set_xticks(range(len(kinds)))
        ax[k].set_xticklabels(["%s %g" % kk for kk in kinds])
        ax[k].set_ylabel("% of range")
    ax[0].set_title("end-point error at 1.5 T")
    ax[1].set_title("max deviation from the transformed demonstration")
    ax[0].legend(fontsize=6)
    save(fig, out, "fig_generalisation_box")

    f, tr = pick_demo_file(trajectory_files(res, "generalisation", "generalisation_"))
    if tr:
        dofs = dof_columns(tr, {"demo", "model", "goal", "t"})
        ms = [m for m in MODEL_ORDER if any(r["model"] == m for r in tr)]
        fig, axes = plt.subplots(1, len(ms), figsize=(1.6 * len(ms) + 0.4, 1.9), squeeze=False)
        ref_all = np.array([[r[c] for c in dofs[:2]] for r in tr if r["model"] == "reference"])
        for ax, m in zip(axes[0], ms):
            for gl, rr in group(tr, "goal").items():
                ref = np.array([[r[c] for c in dofs[:2]] for r in rr if r["model"] == "reference"])
                yy = np.array([[r[c] for c in dofs[:2]] for r in rr if r["model"] == m])
                if len(ref):
                    ax.plot(ref[:, 0], ref[:, 1], color="0.75", lw=2.2)
                if len(yy):
                    ax.plot(yy[:, 0], yy[:, 1], color=color(m), lw=0.9)
            clip_box(ax, ref_all, 0.15)
            ax.set_title(label(m), fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
        fig.suptitle("%s: new goals (grey: transformed demonstration)" % tr[0]["demo"], fontsize=8, y=1.04)
        save(fig, out, "fig_generalisation_paths")


def fig_perturbation(res, out):
    d = os.path.join(res, "perturbation")
    if not exists(d, "metrics", "perturbation.csv"):
        print("  perturbation: no results, skipped")
        return
    f, tr = pick_demo_file(trajectory_files(res, "perturbation", "perturbation_"))
    if not tr:
        return
    dofs = dof_columns(tr, {"demo", "model", "phase", "run", "t"})
    keys = [(m, ph) for m in MODEL_ORDER for ph in ("forward", "backward")
            if any(r["model"] == m and r["phase"] == ph for r in tr)]
    fig, axes = plt.subplots(2, (len(keys) + 1) // 2, figsize=(6.8, 3.2), squeeze=False)
    for ax, (m, ph) in zip(axes.T.flat, keys):
        for run, ls in (("unpushed", "-"), ("pushed", "--")):
            rr = [r for r in tr if r["model"] == m and r["phase"] == ph and r["run"] == run]
            t = np.array([r["t"] for r in rr])
            y = np.array([r[dofs[0]] for r in rr])
            ax.plot(t, y, ls, color=color(m) if run == "pushed" else "0.6", lw=1.0)
        unp = [r[dofs[0]] for r in tr if r["model"] == m and r["phase"] == ph and r["run"] == "unpushed"]
        if unp:
            lo, hi = min(unp), max(unp)
            ax.set_ylim(lo - 0.4 * (hi - lo + 1e-12), hi + 0.4 * (hi - lo + 1e-12))
        ax.set_title("%s, %s" % (label(m), ph), fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in axes.flat[len(keys):]:
        ax.axis("off")
    fig.suptitle("%s, DOF %s: unpushed (grey) and pushed (colour, dashed)" % (tr[0]["demo"], dofs[0]), fontsize=8)
    fig.tight_layout()
    save(fig, out, "fig_perturbation_paths")


def fig_speed(res, out):
    f, tr = pick_demo_file(trajectory_files(res, "speed", "speed_"))
    if not tr:
        print("  speed: no results, skipped")
        return
    dofs = dof_columns(tr, {"demo", "model", "run", "lambda", "tau", "t"})
    models = [m for m in MODEL_ORDER if any(r["model"] == m for r in tr)]
    fig, axes = plt.subplots(2, 1, figsize=(6.6, 3.6), sharex=True, gridspec_kw={"height_ratios": [1, 2]})
    first = [r for r in tr if r["model"] == models[0] and r["run"] == "profiled"]
    axes[0].plot([r["t"] for r in first], [r["lambda"] for r in first], "k", label=r"$\lambda(t)$")
    axes[0].plot([r["t"] for r in first], [r["tau"] for r in first], "k--", label=r"$\tau(t) = \int \lambda$")
    axes[0].legend(fontsize=6, loc="upper left")
    axes[0].set_title("%s: speed profile" % tr[0]["demo"])
    for m in models:
        for run, ls in (("profiled", "-"), ("nominal_at_tau", ":")):
            rr = [r for r in tr if r["model"] == m and r["run"] == run]
            axes[1].plot([r["t"] for r in rr], [r[dofs[0]] for r in rr], ls, color=color(m),
                         label=label(m) if run == "profiled" else None)
    rr = [r[dofs[0]] for r in tr if r["run"] == "nominal_at_tau"]
    lo, hi = min(rr), max(rr)
    axes[1].set_ylim(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo))
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel(dofs[0])
    axes[1].set_title(r"DOF %s: profiled run (solid) and nominal run at $\tau(t)$ (dotted)" % dofs[0])
    axes[1].legend(fontsize=6)
    save(fig, out, "fig_speed")


def fig_profile(res, out):
    """The fastest speed profile on one demonstration (the profile experiment's
    trajectories/profile_0.csv: a CVODE execution of the profile): lambda(t)
    and each DOF's |v|/vmax and |a|/amax, exact from the model's right-hand
    side and Jacobian at each sample."""
    f = os.path.join(res, "profile", "trajectories", "profile_0.csv")
    if not os.path.exists(f):
        print("  profile: no results, skipped")
        return
    tr = read_rows(f)
    r = load_results(os.path.join(res, "profile"))
    what = next((n.split("shows ", 1)[1] for n in r.notes if n.startswith("profile: the figure")), "")
    dofs = [k[len("v_ratio_"):] for k in tr[0] if k.startswith("v_ratio_")]
    t = [x["t"] for x in tr]
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 5.6), sharex=True)
    axes[0].plot(t, [x["lambda"] for x in tr], "k")
    axes[0].set_ylabel(r"$\lambda$")
    axes[0].set_title(what)
    for j, d in enumerate(dofs):
        c = "C%d" % j
        axes[1].plot(t, [x["v_ratio_" + d] for x in tr], color=c, label=d)
        axes[2].plot(t, [x["a_ratio_" + d] for x in tr], color=c, label=d)
    axes[1].set_ylabel(r"$|\dot y_j| / v_{\max,j}$")
    axes[2].set_ylabel(r"$|\ddot y_j| / a_{\max,j}$")
    for ax in axes[1:]:
        ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
        ax.set_ylim(0, 1.15)
        ax.legend(loc="lower right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    save(fig, out, "fig_profile")


def fig_recovery(res, out):
    d = os.path.join(res, "recovery")
    if not exists(d, "metrics", "recovery.csv"):
        print("  recovery: no results, skipped")
        return
    rows = load_results(d).rows("recovery")
    models = [m for m in MODEL_ORDER if any(r["model"] == m for r in rows)]
    fig, ax = plt.subplots(1, 2, figsize=(6.6, 2.4))
    rate = [np.mean([r["success"] for r in rows if r["model"] == m]) for m in models]
    ax[0].bar(range(len(models)), rate, color=[color(m) for m in models])
    ax[0].set_xticks(range(len(models)))
    ax[0].set_xticklabels([label(m) for m in models], rotation=30, ha="right", fontsize=6)
    ax[0].set_ylim(0, 1)
    ax[0].set_ylabel("success rate")
    ax[0].set_title("%d seeded trials per strategy" % len([r for r in rows if r["model"] == models[0]]))
    data = [[r["time_s"] for r in rows if r["model"] == m and r["success"] == 1] for m in models]
    bp = ax[1].boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 2}, patch_artist=True)
    for b, m in zip(bp["boxes"], models):
        b.set_facecolor(color(m))
        b.set_alpha(0.6)
    ax[1].set_xticks(range(1, len(models) + 1))
    ax[1].set_xticklabels([label(m) for m in models], rotation=30, ha="right", fontsize=6)
    ax[1].set_ylabel("time to success [s]")
    ax[1].set_title("successful trials")
    save(fig, out, "fig_recovery_summary")

    files = trajectory_files(res, "recovery", "recovery_")
    if files:
        tr = read_rows(files[0])
        trial = min(r["trial"] for r in tr)
        fig, axes = plt.subplots(2, 1, figsize=(6.6, 3.4), sharex=True)
        zname = [k for k in tr[0].keys() if k == "z"] or [list(tr[0].keys())[-1]]
        for m in models:
            rr = [r for r in tr if r["model"] == m and r["trial"] == trial]
            axes[0].plot([r["t"] for r in rr], [r["force_N"] for r in rr], color=color(m), label=label(m))
            axes[1].plot([r["t"] for r in rr], [r[zname[0]] for r in rr], color=color(m))
        axes[0].set_ylabel("contact force [N]")
        axes[0].set_title("trial %d: force (threshold 5 N) and height of the peg" % trial)
        axes[0].legend(fontsize=6)
        axes[1].set_ylabel("%s [m]" % zname[0])
        axes[1].set_xlabel("t [s]")
        save(fig, out, "fig_recovery_trial")


def fig_sweeps(res, out):
    d = os.path.join(res, "sweep_rdmp_gains")
    if exists(d, "sweep.csv"):
        rows = load_results(d).rows("sweep")
        fig, axes = plt.subplots(1, 2, figsize=(6.6, 2.5))
        for ax, direction in zip(axes, ("forward", "backward")):
            rr = [r for r in rows if r["model"] == "rdmp_two" and r["direction"] == direction]
            xs = sorted({r["rdmp.basis_count"] for r in rr})
            ys = sorted({r["rdmp.alpha_y_times_duration"] for r in rr})
            z = np.full((len(ys), len(xs)), np.nan)
            for r in rr:
                z[ys.index(r["rdmp.alpha_y_times_duration"]), xs.index(r["rdmp.basis_count"])] = r["rmse_pct_p90"]
            im = ax.imshow(np.log10(np.clip(z, 1e-6, None)), origin="lower", aspect="auto", cmap="viridis")
            for i in range(len(ys)):
                for j in range(len(xs)):
                    ax.text(j, i, "%.2g" % z[i, j], ha="center", va="center", fontsize=6, color="w")
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels(["%d" % x for x in xs])
            ax.set_yticks(range(len(ys)))
            ax.set_yticklabels(["%g" % y for y in ys])
            ax.set_xlabel("basis functions")
            ax.set_ylabel(r"$\alpha_y T$")
            ax.set_title("RDMP (two terms), %s: p90 RMSE [%% range]" % direction)
            fig.colorbar(im, ax=ax, label="log10")
        save(fig, out, "fig_sweep_rdmp_gains")
    d = os.path.join(res, "sweep_sd_stiffness")
    if exists(d, "sweep.csv"):
        rows = load_results(d).rows("sweep")
        fig, axes = plt.subplots(1, 2, figsize=(6.6, 2.5))
        for ax, phase in zip(axes, ("forward", "backward")):
            rr = [r for r in rows if r["model"] == "sd" and r["phase"] == phase]
            xs = sorted({r["sd.stiffness"] for r in rr})
            ys = sorted({r["perturbation.push"] for r in rr})
            z = np.full((len(ys), len(xs)), np.nan)
            for r in rr:
                z[ys.index(r["perturbation.push"]), xs.index(r["sd.stiffness"])] = r["recovery_T_median"]
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="magma_r")
            for i in range(len(ys)):
                for j in range(len(xs)):
                    ax.text(j, i, "%.2g" % z[i, j], ha="center", va="center", fontsize=6, color="k")
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels(["%.0f" % x for x in xs])
            ax.set_yticks(range(len(ys)))
            ax.set_yticklabels(["%g" % y for y in ys])
            ax.set_xlabel(r"stiffness $K$ [1/s$^2$]")
            ax.set_ylabel("push [fraction of range]")
            ax.set_title("SD-DMP, push during the %s run:\nmedian recovery time [T]" % phase)
            fig.colorbar(im, ax=ax)
        save(fig, out, "fig_sweep_sd_stiffness")


# ---- the MuJoCo peg-in-hole (recovery_mujoco) ----

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VARIANTS = (("open_loop", "open loop"), ("coupled", "coupled (state set to the measured tip)"))


def taught_path(res, exp):
    """The demonstration the experiment ran on (x, y, z columns), from its resolved config."""
    import re
    cfg = open(os.path.join(res, exp, "config.toml")).read()
    m = re.search(r'paths = \["([^"]+)"', cfg)
    for p in ([m.group(1)] if m else []) + [os.path.join(ROOT, "data", "insertion_125hz.csv")]:
        for cand in (p, os.path.join(ROOT, "experiments", "configs", p)):
            if os.path.isfile(cand):
                return np.loadtxt(cand, delimiter=",", comments="#", skiprows=2)
    return None


def fig_recovery_mujoco(res, out):
    for exp, suffix in (("recovery_mujoco", ""), ("recovery_mujoco_large", "_large")):
        d = os.path.join(res, exp)
        if not exists(d, "metrics", "recovery_mujoco.csv"):
            print("  %s: no results, skipped" % exp)
            continue
        rows = read_rows(os.path.join(d, "metrics", "recovery_mujoco.csv"))
        retreats = list(dict.fromkeys(str(r["retreat"]) for r in rows))
        models = [m for m in MODEL_ORDER if any(r["model"] == m for r in rows)]
        cell = group(rows, "variant", "retreat", "model")
        n = len(next(iter(cell.values())))
        # Success rate against retreat distance, with the binomial standard error.
        fig, axes = plt.subplots(1, 2, figsize=(6.8, 2.6), sharey=True)
        for ax, (v, vname) in zip(axes, VARIANTS):
            for k, m in enumerate(models):
                rate = np.array([np.mean([r["success"] for r in cell.get((v, x, m), [])] or [np.nan]) for x in retreats])
                se = np.sqrt(rate * (1 - rate) / n)
                xs = np.arange(len(retreats)) + (k - (len(models) - 1) / 2) * 0.06
                ax.errorbar(xs, rate, yerr=se, marker="o", ms=3, capsize=2, color=color(m), label=label(m))
            ax.set_xticks(range(len(retreats)))
            ax.set_xticklabels(retreats)
            ax.set_xlabel("retreat target")
            ax.set_ylim(-0.05, 1.05)
            ax.set_title(vname, fontsize=7)
        axes[0].set_ylabel("success rate")
        axes[1].legend(fontsize=6, loc="lower right")
        fig.suptitle("MuJoCo peg-in-hole: %d trials per strategy and retreat (bars: binomial s.e.)" % n, fontsize=8)
        fig.tight_layout()
        save(fig, out, "fig_mujoco_success" + suffix)
        if suffix:
            continue
        files = trajectory_files(res, exp, "recovery_mujoco_")
        if not files:
            continue
        tr = read_rows(files[0])
        # Force and height during one trial with a back-off, per strategy (retreat to the via point).
        for v, _ in reversed(VARIANTS):  # coupled first: where the strategies differ
            pick = [r for r in tr if r["variant"] == v and str(r["retreat"]) == "via"]
            if pick:
                break
        fig, axes = plt.subplots(2, 1, figsize=(6.6, 3.6), sharex=True)
        t_end = 0.0
        for m in models:
            rr = [r for r in pick if r["model"] == m]
            if not rr:
                continue
            t = np.array([r["t"] for r in rr])
            t_end = max(t_end, min(t[-1], 20.0))
            axes[0].plot(t, [r["force_N"] for r in rr], color=color(m), label="%s (trial %d)" % (label(m), rr[0]["trial"]))
            axes[1].plot(t, 1e3 * np.array([r["tip_z"] for r in rr]), color=color(m))
        cfg = open(os.path.join(d, "config.toml")).read()
        thr = [ln.split("=")[1].strip() for ln in cfg.splitlines() if ln.startswith("threshold")]
        axes[0].axhline(float(thr[0]) if thr else 10.0, color="0.5", ls=":", lw=0.8)
        axes[0].set_ylabel("filtered |F| [N]")
        axes[0].set_title("%s, retreat to the via point: contact force (threshold dotted) and tip height, "
                          "first trial with a back-off" % pick[0]["variant"].replace("_", " "), fontsize=7)
        axes[0].legend(fontsize=6, ncol=3)
        axes[1].set_ylabel("tip z [mm]")
        axes[1].set_xlabel("t [s]")
        axes[1].set_xlim(0, t_end)
        save(fig, out, "fig_mujoco_trial")
        # The retreat paths (reference while backing off) against the taught path, x-z plane.
        demo = taught_path(res, exp)
        fig, axes = plt.subplots(2, 2, figsize=(6.8, 5.0), sharex=True, sharey=True)
        for col, (v, vname) in enumerate(VARIANTS):
            for row, x in enumerate(("via", "start")):
                ax = axes[row, col]
                if demo is not None:
                    ax.plot(1e3 * demo[:, 0], 1e3 * demo[:, 2], color="k", lw=2.2, alpha=0.35, label="taught path")
                for m in models:
                    rr = [r for r in tr if r["variant"] == v and str(r["retreat"]) == x and r["model"] == m]
                    # Every back-off of the trial, each drawn separately.
                    seg = []
                    for r in rr + [None]:
                        if r is not None and r["direction"] < 0:
                            seg.append((r["ref_x"], r["ref_z"]))
                        elif seg:
                            a = 1e3 * np.array(seg)
                            ax.plot(a[:, 0], a[:, 1], color=color(m), lw=0.8,
                                    label=label(m) if not ax.get_legend_handles_labels()[1].count(label(m)) else None)
                            seg = []
                ax.set_title("%s, retreat to %s" % (vname, x), fontsize=7)
                if row == 1:
                    ax.set_xlabel("x [mm]")
                if col == 0:
                    ax.set_ylabel("z [mm]")
        axes[0, 0].legend(fontsize=6)
        fig.suptitle("Retreat paths (the primitive's reference while backing off) against the taught path", fontsize=8)
        fig.tight_layout()
        save(fig, out, "fig_mujoco_paths")


def fig_sweep_rdmp_stiffness(res, out):
    """alpha_y T against forward accuracy, push recovery and insertion success."""
    def rows_of(name):
        p = os.path.join(res, name, "sweep.csv")
        return read_rows(p) if os.path.exists(p) else None
    acc, per = rows_of("sweep_rdmp_stiffness_accuracy"), rows_of("sweep_rdmp_stiffness_perturbation")
    ins = rows_of("sweep_rdmp_stiffness_insertion_large") or rows_of("sweep_rdmp_stiffness_insertion")
    if not (acc or per or ins):
        print("  sweep_rdmp_stiffness_*: no results, skipped")
        return
    a_key = "rdmp.alpha_y_times_duration"
    fig, axes = plt.subplots(1, 3, figsize=(7.0, 2.4))
    for m, ls in (("rdmp_single", "--"), ("rdmp_two", "-")):
        if acc:
            rr = sorted((r for r in acc if r["model"] == m and r["direction"] == "forward"), key=lambda r: r[a_key])
            axes[0].plot([r[a_key] for r in rr], [r["rmse_pct_median"] for r in rr], ls, marker="o", ms=3,
                         color=color(m), label=label(m) + " median")
            axes[0].plot([r[a_key] for r in rr], [r["rmse_pct_p90"] for r in rr], ls, marker="^", ms=3,
                         color=color(m), alpha=0.5, label=label(m) + " p90")
        if per:
            for ph, mk in (("forward", "o"), ("backward", "s")):
                rr = sorted((r for r in per if r["model"] == m and r["phase"] == ph), key=lambda r: r[a_key])
                axes[1].plot([r[a_key] for r in rr], [r["not_recovered"] / r["runs"] for r in rr], ls, marker=mk, ms=3,
                             color=color(m), label="%s, %s" % (label(m), ph))
        if ins:
            for v, mk in (("open_loop", "o"), ("coupled", "s")):
                al = sorted({r[a_key] for r in ins})
                rate = []
                for a in al:
                    c = [r for r in ins if r["model"] == m and r["variant"] == v and r[a_key] == a]
                    rate.append(sum(r["success_rate"] * r["trials"] for r in c) / max(1, sum(r["trials"] for r in c)))
                axes[2].plot(al, rate, ls, marker=mk, ms=3, color=color(m), label="%s, %s" % (label(m), v.replace("_", " ")))
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.set_xticks([1, 2, 4, 8, 16, 32])
        ax.set_xticklabels(["1", "2", "4", "8", "16", "32"])
        ax.set_xlabel(r"$\alpha_y T$")
        ax.legend(fontsize=5)
    axes[0].set_yscale("log")
    axes[0].set_title("forward RMSE [% range]")
    axes[1].set_title("pushed runs not recovered")
    if ins:
        n = ins[0]["trials"]
        axes[2].set_title("insertion success (%d trials x %d retreats)" % (
            n, len({r["retreat"] for r in ins})))
    axes[1].set_ylim(-0.03, 1.03)
    axes[2].set_ylim(-0.03, 1.03)
    fig.tight_layout()
    save(fig, out, "fig_sweep_rdmp_stiffness")


def main():
    if len(sys.argv) != 3:
        print(__doc__)
        sys.exit(2)
    res, out = sys.argv[1], sys.argv[2]
    load_labels(res)
    for f in (fig_lde, fig_accuracy, fig_reversibility, fig_generalisation, fig_perturbation, fig_speed, fig_profile,
              fig_recovery, fig_recovery_mujoco, fig_sweeps, fig_sweep_rdmp_stiffness):
        print(f.__name__)
        f(res, out)


if __name__ == "__main__":
    main()
