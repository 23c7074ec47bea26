#!/usr/bin/env python3
"""Report of the revdmp benchmark suite (scripts/bench.sh).

usage: .venv/bin/python analysis/bench_report.py results/bench/bench.json --out results/bench/
           [--work-precision FILE.csv] [--memory FILE.csv]

Reads the Google Benchmark JSON (all repetitions and their aggregates) and,
if present beside it (or given), work_precision.csv (bench/work_precision.cpp)
and stream_memory.csv (bench/stream_memory.cpp), and calibration_start.json /
calibration_end.json (the machine's speed before and after the suite, from
scripts/bench.sh; printed with the machine) and targets_<i>.json (the step
and learning targets again, each in a fresh process: a target counts as met
only if every process's median meets it). Writes into --out:

  bench_table.md        the machine and load, the targets of the issue (met or
                        not), every benchmark (medians of the repetitions:
                        wall and CPU time, CPU time's coefficient of variation,
                        counters), scaling slopes, work-precision table and
                        the integrator to use for each accuracy, memory table
  scaling.pdf/.png      step time against N and against DOF, learning time
                        against samples (log-log, with a slope-1 guide)
  work_precision.pdf/.png  error against RHS evaluations and against time
  memory.pdf/.png       peak RSS against rollout length (streamed vs stored)

Targets are judged on the median CPU time of single-threaded benchmarks (on a
shared machine the wall time also counts the time the process waited for a
core) and on the median wall time of the sweep (which is about wall time).
Needs numpy and matplotlib (Debian: python3-numpy, python3-matplotlib).
"""

import argparse
import glob
import json
import math
import os
import sys

import numpy as np
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from revdmp.results import read_rows  # noqa: E402

UNIT = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}
STANDARD_KEYS = {
    "name", "family_index", "per_family_instance_index", "run_name", "run_type", "repetitions",
    "repetition_index", "threads", "iterations", "real_time", "cpu_time", "time_unit", "aggregate_name",
    "aggregate_unit", "label", "error_occurred", "error_message", "items_per_second", "bytes_per_second",
}


def parse_name(run_name):
    """'BM_X/D:2/N:50/iterations:1/real_time' -> ('BM_X', {'D': 2, 'N': 50})."""
    parts = run_name.split("/")
    args = {}
    for p in parts[1:]:
        if ":" in p:
            k, v = p.split(":", 1)
            if k in ("iterations", "repeats", "threads", "min_time"):
                continue
            try:
                args[k] = int(v)
            except ValueError:
                args[k] = v
    return parts[0], args


class Run:
    """Medians (and CV) of one benchmark instance over its repetitions."""

    def __init__(self, run_name):
        self.run_name = run_name
        self.family, self.args = parse_name(run_name)
        self.real = []  # seconds, per repetition
        self.cpu = []
        self.iterations = []
        self.counters = {}
        self.label = ""
        self.error = None
        self.items_per_second = []

    @property
    def real_median(self):
        return float(np.median(self.real)) if self.real else float("nan")

    @property
    def cpu_median(self):
        return float(np.median(self.cpu)) if self.cpu else float("nan")

    @property
    def cpu_cv(self):
        if len(self.cpu) < 2:
            return float("nan")
        return float(np.std(self.cpu, ddof=1) / np.mean(self.cpu))

    def counter(self, key, default=float("nan")):
        v = self.counters.get(key)
        return float(np.median(v)) if v else default


def load_runs(path):
    with open(path) as f:
        data = json.load(f)
    runs = {}
    order = []
    for b in data.get("benchmarks", []):
        rn = b.get("run_name", b["name"])
        if rn not in runs:
            runs[rn] = Run(rn)
            order.append(rn)
        r = runs[rn]
        if b.get("error_occurred"):
            r.error = b.get("error_message", "error")
            continue
        if b.get("run_type") == "aggregate":
            continue  # recomputed from the repetitions
        u = UNIT[b.get("time_unit", "ns")]
        r.real.append(b["real_time"] * u)
        r.cpu.append(b["cpu_time"] * u)
        r.iterations.append(b["iterations"])
        r.label = b.get("label", "")
        if "items_per_second" in b:
            r.items_per_second.append(b["items_per_second"])
        for k, v in b.items():
            if k not in STANDARD_KEYS and isinstance(v, (int, float)):
                r.counters.setdefault(k, []).append(v)
    return data.get("context", {}), [runs[n] for n in order]


def fmt_time(s):
    if s is None or not math.isfinite(s):
        return "-"
    if s < 1e-6:
        return f"{s * 1e9:.1f} ns"
    if s < 1e-3:
        return f"{s * 1e6:.2f} us"
    if s < 1.0:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.3f} s"


def fmt_num(v):
    if v is None or not math.isfinite(v):
        return "-"
    if v == int(v) and abs(v) < 1e7:
        return str(int(v))
    return f"{v:.4g}"


def find(runs, family, **args):
    for r in runs:
        if r.family == family and all(r.args.get(k) == v for k, v in args.items()):
            return r
    return None


def series(runs, family, xkey, **fixed):
    pts = []
    for r in runs:
        if r.family != family or r.error or not r.cpu:
            continue
        if any(r.args.get(k) != v for k, v in fixed.items()):
            continue
        if xkey in r.args:
            pts.append((r.args[xkey], r.cpu_median))
    pts.sort()
    return np.array([p[0] for p in pts], float), np.array([p[1] for p in pts], float)


def loglog_slope(x, y, xmin=None):
    m = np.isfinite(y) & (y > 0)
    if xmin is not None:
        m &= x >= xmin
    if m.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[m]), np.log(y[m]), 1)[0])


def worst_jump(x, y):
    """Largest growth of the per-unit cost y/x between consecutive points
    (1 = linear; > 2 would be a cliff)."""
    if len(x) < 2:
        return float("nan")
    per = y / x
    return float(np.max(per[1:] / per[:-1]))


def save(fig, out, stem):
    for ext in ("pdf", "png"):
        fig.savefig(os.path.join(out, f"{stem}.{ext}"), dpi=130, bbox_inches="tight")
    plt.close(fig)


# ------------------------------------------------------------------ scaling --

def scaling(runs, out, md):
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.3))
    rows = []

    def plot(a, x, y, label, marker):
        if len(x):
            a.loglog(x, y * 1e6, marker + "-", label=label)

    def guide(a, x, y):
        if len(x):
            a.loglog(x, y[0] * 1e6 * x / x[0], "k:", lw=0.8, label="slope 1 (linear)")

    # (a) step time against N at D = 2
    for fam, lab, mk in (("BM_RdmpStepRk4", "rdmp rk4 step", "o"), ("BM_DmpStepRk4", "dmp rk4 step", "s")):
        x, y = series(runs, fam, "N", D=2)
        plot(ax[0], x, y, lab, mk)
        rows.append((f"{lab}, D = 2", "N", x, y))
    x, y = series(runs, "BM_BasisEvaluate", "N")
    plot(ax[0], x, y, "basis Evaluate", "^")
    rows.append(("basis Evaluate", "N", x, y))
    guide(ax[0], *series(runs, "BM_RdmpStepRk4", "N", D=2))
    ax[0].set(xlabel="basis functions N", ylabel="CPU time [us] (median)", title="step time vs N (D = 2)")

    # (b) step time against D at N = 50
    for fam, lab, mk in (("BM_RdmpStepRk4", "rdmp rk4 step", "o"), ("BM_DmpStepRk4", "dmp rk4 step", "s")):
        x, y = series(runs, fam, "D", N=50)
        plot(ax[1], x, y, lab, mk)
        rows.append((f"{lab}, N = 50", "D", x, y))
    guide(ax[1], *series(runs, "BM_RdmpStepRk4", "D", N=50))
    ax[1].set(xlabel="DOF D", ylabel="CPU time [us] (median)", title="step time vs DOF (N = 50)")

    # (c) learning time against K
    for fam, m, lab, mk in (("BM_LearnRdmpSamples", 0, "rdmp ls", "o"), ("BM_LearnRdmpSamples", 1, "rdmp lwr", "v"),
                            ("BM_LearnDmpSamples", 0, "dmp ls", "s")):
        x, y = series(runs, fam, "K", ls0_lwr1=m)
        plot(ax[2], x, y, lab, mk)
        rows.append((f"learn {lab}, D = 2, N = 50", "K", x, y))
    guide(ax[2], *series(runs, "BM_LearnRdmpSamples", "K", ls0_lwr1=0))
    ax[2].set(xlabel="samples K", ylabel="CPU time [us] (median)", title="learning time vs samples (D = 2, N = 50)")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    save(fig, out, "scaling")

    md.append("## Scaling\n")
    md.append("Log-log slope of the median CPU time (1 = linear; < 1: the fixed costs still dominate) and the "
              "largest growth of the cost per unit between consecutive points (a cliff would show as > 2). "
              "Plots: `scaling.pdf` / `scaling.png`.\n")
    md.append("| curve | x | points | slope (all) | slope (upper half) | worst per-unit jump |")
    md.append("|---|---|---|---|---|---|")
    for name, xk, x, y in rows:
        if not len(x):
            continue
        half = x[len(x) // 2] if len(x) > 2 else None
        pts = ", ".join(f"{fmt_num(a)}: {fmt_time(b)}" for a, b in zip(x, y))
        md.append(f"| {name} | {xk} | {pts} | {loglog_slope(x, y):.2f} | {loglog_slope(x, y, half):.2f} | "
                  f"{worst_jump(x, y):.2f} |")
    md.append("")
    return rows


# ---------------------------------------------------------- work-precision --

def work_precision(path, out, md):
    rows = read_rows(path)  # numeric cells as float (param, rhs, jac, steps, time_us, max_err, rms_err)
    models = sorted({r["model"] for r in rows}, key=lambda m: (m != "rdmp", m))
    integrators = ["cvode-bdf", "cvode-adams", "rk4", "euler"]
    style = {"cvode-bdf": "o-", "cvode-adams": "s-", "rk4": "^-", "euler": "v-"}
    fig, ax = plt.subplots(len(models), 2, figsize=(12, 4.5 * len(models)), squeeze=False)
    for i, m in enumerate(models):
        for integ in integrators:
            pts = [r for r in rows if r["model"] == m and r["integrator"] == integ]
            if not pts:
                continue
            err = np.array([max(r["max_err"], 1e-17) for r in pts])
            for j, key, scale in ((0, "rhs", 1.0), (1, "time_us", 1e-3)):
                xs = np.array([r[key] * scale for r in pts])
                ax[i][j].loglog(xs, err, style[integ], label=integ, ms=4)
                for r, xv, ev in zip(pts, xs, err):
                    txt = f"{r['param']:g}" if integ.startswith("cvode") else f"{r['param'] * 1e3:g}ms"
                    ax[i][j].annotate(txt, (xv, ev), fontsize=6, alpha=0.7, xytext=(2, 2),
                                      textcoords="offset points")
        d = [r for r in rows if r["model"] == m and r["integrator"] == "cvode-bdf" and abs(r["param"] - 1e-8) < 1e-20]
        for j, key, scale in ((0, "rhs", 1.0), (1, "time_us", 1e-3)):
            if d:
                ax[i][j].loglog([d[0][key] * scale], [max(d[0]["max_err"], 1e-17)], "r*", ms=14,
                                label="default: cvode-bdf rtol 1e-8")
            ax[i][j].set(xlabel="right-hand-side evaluations" if j == 0 else "time per rollout [ms] (median)",
                         ylabel="max |y - y_ref| / range", title=f"{m}: Angle rollout, N = 50")
            ax[i][j].grid(True, which="both", alpha=0.3)
            ax[i][j].legend(fontsize=8)
    save(fig, out, "work_precision")

    md.append("## Work-precision (Angle rollout)\n")
    md.append("LASA Angle demo 0 (2 DOF, 2.45 s), models learned with N = 50 (least squares); outputs at every 10th "
              "time stamp. Error: max over outputs and DOFs of |y - y_ref| / range; reference CVODE BDF at "
              "rtol = 1e-12 (atol 1e-14). CVODE at atol = rtol / 100. Time: median of >= 5 rollouts. Diagram: "
              "`work_precision.pdf` / `work_precision.png`.\n")
    for m in models:
        md.append(f"### {m}\n")
        md.append("| integrator | rtol / h | RHS evals | Jacobians | steps | time | max error | RMS error |")
        md.append("|---|---|---|---|---|---|---|---|")
        for integ in integrators:
            for r in (r for r in rows if r["model"] == m and r["integrator"] == integ):
                p = f"rtol {r['param']:g}" if integ.startswith("cvode") else f"h {r['param'] * 1e3:g} ms"
                md.append(f"| {integ} | {p} | {fmt_num(r['rhs'])} | {fmt_num(r['jac'])} | {fmt_num(r['steps'])} | "
                          f"{fmt_time(r['time_us'] * 1e-6)} | {r['max_err']:.2e} | {r['rms_err']:.2e} |")
        md.append("")
        md.append(f"Cheapest setting (by time) that reaches each accuracy, {m}:\n")
        md.append("| max error <= | fastest | its time | its RHS evals | fewest RHS evals |")
        md.append("|---|---|---|---|---|")
        for tol in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-8, 1e-10):
            ok = [r for r in rows if r["model"] == m and r["max_err"] <= tol]
            if not ok:
                md.append(f"| {tol:g} | none | - | - | - |")
                continue
            best = min(ok, key=lambda r: r["time_us"])
            few = min(ok, key=lambda r: r["rhs"])

            def name(r):
                return (f"{r['integrator']} rtol {r['param']:g}" if r["integrator"].startswith("cvode")
                        else f"{r['integrator']} h {r['param'] * 1e3:g} ms")
            md.append(f"| {tol:g} | {name(best)} | {fmt_time(best['time_us'] * 1e-6)} | {fmt_num(best['rhs'])} | "
                      f"{name(few)} ({fmt_num(few['rhs'])}) |")
        md.append("")


# ------------------------------------------------------------------ memory --

def memory(path, out, md):
    rows = read_rows(path)
    for r in rows:
        r["steps"] = int(r["steps"])
        r["peak_rss_kb"] = int(r["peak_rss_kb"])
        r["seconds"] = float(r["seconds"])
    fig, ax = plt.subplots(figsize=(6.5, 4.3))
    for mode, mk in (("stream", "o-"), ("store", "s-")):
        pts = sorted((r["steps"], r["peak_rss_kb"] / 1024.0) for r in rows if r["mode"] == mode)
        if pts:
            ax.semilogx([p[0] for p in pts], [p[1] for p in pts], mk,
                        label={"stream": "Step() loop, nothing stored", "store": "Rollout(), trajectory stored"}[mode])
    base = [r for r in rows if r["mode"] == "none"]
    if base:
        ax.axhline(base[0]["peak_rss_kb"] / 1024.0, color="k", ls=":", lw=0.8, label="set-up only (0 steps)")
    ax.set(xlabel="RK4 steps (h = 1 ms)", ylabel="peak RSS [MiB]", title="memory of a long rollout (rdmp, 2 DOF, N = 50)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, out, "memory")
    md.append("## Memory of a streamed rollout\n")
    md.append("Peak RSS (getrusage ru_maxrss) of a fresh process per row: `stream` = FixedStepIntegrator::Step "
              "in a loop, speed +1 / -1 alternating every T, nothing stored; `store` = Rollout() keeping the "
              "trajectory, for contrast. Plot: `memory.pdf` / `memory.png`.\n")
    md.append("| mode | steps | peak RSS | time | time per step |")
    md.append("|---|---|---|---|---|")
    for r in rows:
        per = r["seconds"] / r["steps"] if r["steps"] else float("nan")
        md.append(f"| {r['mode']} | {r['steps']} | {r['peak_rss_kb'] / 1024.0:.2f} MiB | {fmt_time(r['seconds'])} | "
                  f"{fmt_time(per)} |")
    stream = [r["peak_rss_kb"] for r in rows if r["mode"] == "stream"]
    md.append("")
    if stream:
        md.append(f"Streamed: peak RSS from {min(stream) / 1024:.2f} to {max(stream) / 1024:.2f} MiB over "
                  f"{min(r['steps'] for r in rows if r['mode'] == 'stream')} to "
                  f"{max(r['steps'] for r in rows if r['mode'] == 'stream')} steps "
                  f"(spread {(max(stream) - min(stream)) / 1024:.2f} MiB).\n")
    return stream


# ------------------------------------------------------------------- main --

def run_table(md, runs, detailed):
    """Markdown rows, one per benchmark: medians of wall and CPU time and the
    counters; `detailed` adds the CPU time's CV and the iteration count."""
    extra = ["CPU CV", "iterations"] if detailed else []
    cols = ["benchmark", "label", "wall", "CPU"] + extra + ["counters"]
    md.append("| " + " | ".join(cols) + " |")
    md.append("|" + "---|" * len(cols))
    for r in runs:
        if r.error:
            md.append(f"| `{r.run_name}` | skipped: {r.error} |" + " |" * (len(cols) - 2))
            continue
        ctr = ", ".join(f"{k}={fmt_num(r.counter(k))}" for k in sorted(r.counters) if k not in ("D", "N", "K"))
        cells = [f"`{r.run_name}`", r.label, fmt_time(r.real_median), fmt_time(r.cpu_median)]
        if detailed:
            cells += [f"{r.cpu_cv * 100:.1f} %", str(int(np.median(r.iterations))) if r.iterations else "-"]
        md.append("| " + " | ".join(cells + [ctr]) + " |")


def tex_escape(t):
    t = str(t)
    for a, b in (("\\", "\\textbackslash{}"), ("&", "\\&"), ("%", "\\%"), ("_", "\\_"), ("#", "\\#"),
                 (">=", "$\\geq$"), ("<=", "$\\leq$"), ("~", "\\textasciitilde{}")):
        t = t.replace(a, b)
    return t


def calibration_line(here, runs):
    """The machine's speed at the start of the run, during it and at its end
    (bench/bench_calibration.cpp: a chain of dependent multiply-adds, time
    per operation, and page faults, time per page; calibration_start.json /
    calibration_end.json written by scripts/bench.sh around the suite), or
    None without any reading."""
    def per_unit(rs, family, unit):
        r = find(rs, family)
        if r is None or r.error or not r.cpu:
            return None
        n = r.counter(unit)
        # The page-fault one is mostly kernel time: judged on wall time.
        t = r.real_median if family == "BM_CalibrationPageFaults" else r.cpu_median
        return t / n if math.isfinite(n) and n > 0 else None
    readings = []  # (when, [per op, per page])
    sources = [("before", os.path.join(here, "calibration_start.json")), ("during", None),
               ("after", os.path.join(here, "calibration_end.json"))]
    for when, path in sources:
        if path is not None and not os.path.exists(path):
            continue
        rs = runs if path is None else load_runs(path)[1]
        vals = [per_unit(rs, "BM_CalibrationChain", "ops"), per_unit(rs, "BM_CalibrationPageFaults", "pages")]
        if any(v is not None for v in vals):
            readings.append((when, vals))
    if not readings:
        return None
    parts = []
    for idx, (name, unit, scale) in enumerate((("dependent multiply-add", "ns", 1e9), ("page fault", "us", 1e6))):
        vals = [(when, v[idx]) for when, v in readings if v[idx] is not None]
        if not vals:
            continue
        text = f"{name} {', '.join(f'{v * scale:.2f} {unit} {when}' for when, v in vals)}"
        if len(vals) > 1:
            xs = [v for _, v in vals]
            text += f" (spread {100.0 * (max(xs) / min(xs) - 1.0):.0f} %)"
        parts.append(text)
    return "machine speed before, during and after the suite (fixed workloads, lower is faster): " + "; ".join(parts)


def write_paper(paper, out, ctx, reps, rows, calibration=None):
    """bench_targets.tex (booktabs rows with the machine in a caption line)
    and copies of the plots as fig_bench_<name>.pdf/.png in `paper`."""
    import shutil
    os.makedirs(paper, exist_ok=True)
    la = ctx.get("load_avg", [])
    lines = ["% generated by analysis/bench_report.py from Google Benchmark JSON; do not edit",
             "\\begin{tabular}{lrrl}", "\\toprule", "target & measured (median) & limit & met \\\\", "\\midrule"]
    for desc, val, lim, ok in rows:
        lines.append(f"{tex_escape(desc)} & {tex_escape(val)} & {tex_escape(lim)} & {ok} \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    tmp = os.path.join(paper, "bench_targets.tex.tmp")
    with open(tmp, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(tmp, os.path.join(paper, "bench_targets.tex"))
    meta = (f"{ctx.get('date', '?')[:10]}, {ctx.get('num_cpus', '?')} CPUs at {ctx.get('mhz_per_cpu', '?')} MHz, "
            f"load average {la[0]:.2f} at the start, " if la else f"{ctx.get('date', '?')[:10]}, ") + \
           (f"{reps} repetitions per benchmark, vector kernels {ctx.get('revdmp_simd', '?')}, "
            f"allocator: {ctx.get('revdmp_malloc', '?')}")
    if calibration:
        meta += "; " + calibration
    tmp = os.path.join(paper, "bench_machine.tex.tmp")
    with open(tmp, "w") as f:
        f.write(tex_escape(meta) + "\n")
    os.replace(tmp, os.path.join(paper, "bench_machine.tex"))
    for stem in ("scaling", "work_precision", "memory"):
        for ext in ("pdf", "png"):
            src = os.path.join(out, f"{stem}.{ext}")
            if os.path.exists(src):
                shutil.copyfile(src, os.path.join(paper, f"fig_bench_{stem}.{ext}"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("bench_json")
    ap.add_argument("--out", default=".")
    ap.add_argument("--work-precision", default=None)
    ap.add_argument("--memory", default=None)
    ap.add_argument("--paper", default=None,
                    help="also write the targets table (bench_targets.tex) and the scaling and "
                         "work-precision plots (fig_bench_*.pdf/.png) into this directory "
                         "(paper/generated)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    here = os.path.dirname(os.path.abspath(a.bench_json))
    wp = a.work_precision or os.path.join(here, "work_precision.csv")
    mem = a.memory or os.path.join(here, "stream_memory.csv")

    ctx, runs = load_runs(a.bench_json)
    md = ["# revdmp benchmark report\n"]
    la = ctx.get("load_avg", [])
    md.append(f"- date: {ctx.get('date', '?')}")
    md.append(f"- host: {ctx.get('host_name', '?')}, {ctx.get('num_cpus', '?')} CPUs at "
              f"{ctx.get('mhz_per_cpu', '?')} MHz (shared machine)")
    md.append(f"- load average at the start: {', '.join(f'{x:.2f}' for x in la) if la else '?'}")
    md.append(f"- Google Benchmark library build: {ctx.get('library_build_type', '?')}; revdmp: Release (-O3); "
              f"vector kernels: {ctx.get('revdmp_simd', '?')} (the same results on either, src/revdmp/simd.hpp); "
              f"allocator: {ctx.get('revdmp_malloc', '?')} (src/revdmp/workflow/memory_policy.hpp)")
    reps = max((len(r.cpu) for r in runs), default=0)
    calibration = calibration_line(here, runs)
    if calibration:
        md.append(f"- {calibration}")
    md.append(f"- repetitions per benchmark: {reps}; every time below is the median over them\n")

    # Targets of the issue.
    md.append("## Targets\n")
    md.append("| target | benchmark | measured (median) | limit | met |")
    md.append("|---|---|---|---|---|")
    met_all = []

    tex_rows = []  # (target, measured, limit, met) for the paper

    # The same targets repeated in fresh processes (targets_<i>.json from
    # scripts/bench.sh): each process's median, for the verdict.
    process_medians = {}
    for path in sorted(glob.glob(os.path.join(here, "targets_*.json"))):
        for r in load_runs(path)[1]:
            if not r.error and r.cpu:
                process_medians.setdefault(r.run_name, []).append(r.cpu_median)

    def target(desc, run, value, limit, better="<=", show=fmt_time):
        if run is None or run.error or not math.isfinite(value):
            md.append(f"| {desc} | {run.run_name if run else '-'} | not measured "
                      f"({run.error if run and run.error else 'missing'}) | {show(limit)} | ? |")
            tex_rows.append((desc, "not measured", f"{better} {show(limit)}", "?"))
            return
        ok = value <= limit if better == "<=" else value >= limit
        met_all.append(ok)
        # The spread over the repetitions: a target whose limit lies inside it
        # is met by the median only ("borderline"), not by every repetition.
        shown, verdict = show(value), "yes" if ok else "NO"
        reps_cpu = [x for x in (run.cpu or []) if math.isfinite(x)]
        if value == run.cpu_median and len(reps_cpu) > 1:
            lo_, hi_ = min(reps_cpu), max(reps_cpu)
            shown = f"{show(value)} (CV {run.cpu_cv * 100:.0f} %, {show(lo_)} to {show(hi_)})"
            if ok and not (hi_ <= limit if better == "<=" else lo_ >= limit):
                verdict = "borderline"
            others = process_medians.get(run.run_name, [])
            if others:
                meds = [value] + others
                shown += f"; medians of {len(meds)} processes {show(min(meds))} to {show(max(meds))}"
                if ok and not all(m <= limit if better == "<=" else m >= limit for m in meds):
                    verdict = "borderline"
        md.append(f"| {desc} | `{run.run_name}` | {shown} | {better} {show(limit)} | {verdict} |")
        tex_rows.append((desc, shown, f"{better} {show(limit)}", verdict if verdict != "NO" else "no"))

    for run, lim, desc in ((find(runs, "BM_RdmpStepRk4", D=2, N=50), 0.5e-6, "RK4 step, rdmp, 2 DOF, N = 50 (CPU)"),
                           (find(runs, "BM_RdmpStepRk4Angle"), 0.5e-6, "RK4 step, rdmp, Angle (2 DOF), N = 50 (CPU)"),
                           (find(runs, "BM_RdmpStepRk4", D=7, N=50), 1e-6, "RK4 step, rdmp, 7 DOF, N = 50 (CPU)"),
                           (find(runs, "BM_LearnRdmpAngle", ls0_lwr1=0, N=50), 0.2e-3,
                            "learning rdmp (ls), Angle 1000 x 2, N = 50 (CPU)")):
        target(desc, run, run.cpu_median if run else float("nan"), lim)
    s1, s2 = find(runs, "BM_Sweep", workers=1), find(runs, "BM_Sweep", workers=2)
    load = find(runs, "BM_LoadLasa30")
    target("1000-point sweep, 2 workers (wall)", s2, s2.real_median if s2 else float("nan"), 5.0)
    if s1 and s2 and s1.real and s2.real:
        ratio = s1.real_median / s2.real_median
        met_all.append(ratio >= 1.8)
        md.append(f"| sweep throughput 2 workers / 1 worker (wall) | `BM_Sweep` | {ratio:.2f}x | >= 1.8x | "
                  f"{'yes' if ratio >= 1.8 else 'NO'} |")
        tex_rows.append(("sweep throughput, 2 workers / 1 worker (wall)", f"{ratio:.2f}x", ">= 1.8x",
                         "yes" if ratio >= 1.8 else "no"))
    cv = find(runs, "BM_RolloutRdmpAngle", integrator=0)
    if cv and cv.cpu:
        md.append(f"| Angle rollout through CVODE (BDF, rtol 1e-8), rdmp | `{cv.run_name}` | "
                  f"{fmt_time(cv.cpu_median)} CPU, {fmt_time(cv.real_median)} wall, "
                  f"{fmt_num(cv.counter('rhs'))} RHS evals, {fmt_num(cv.counter('steps'))} steps | measured | - |")
    if cv and cv.cpu:
        tex_rows.append(("Angle rollout, CVODE BDF, rtol 1e-8 (CPU)",
                         f"{fmt_time(cv.cpu_median)}, {fmt_num(cv.counter('rhs'))} RHS", "measured", "-"))
    # Scaling without a cliff: the cost per unit (per sample, per basis
    # function, per DOF) grows by at most k_cliff between consecutive points
    # of a curve (linear growth keeps it at 1; a per-unit cost that doubles
    # from one point to the next is a cliff, whatever its cause).
    k_cliff = 2.0
    for fam, xkey, fixed, desc in (("BM_LearnRdmpSamples", "K", {"ls0_lwr1": 0}, "learning rdmp (ls) vs samples"),
                                   ("BM_LearnDmpSamples", "K", {"ls0_lwr1": 0}, "learning dmp (ls) vs samples"),
                                   ("BM_RdmpStepRk4", "N", {"D": 2}, "RK4 step vs basis functions"),
                                   ("BM_RdmpStepRk4", "D", {"N": 50}, "RK4 step vs DOF")):
        x, y = series(runs, fam, xkey, **fixed)
        if len(x) < 2:
            continue
        j = worst_jump(x, y)
        ok = j <= k_cliff
        met_all.append(ok)
        span = f"{fmt_num(x[0])} to {fmt_num(x[-1])}"
        md.append(f"| no cliff: {desc} ({xkey} {span}), worst growth of the per-unit cost between points | "
                  f"`{fam}` | {j:.2f}x | <= {k_cliff:.0f}x | {'yes' if ok else 'NO'} |")
        tex_rows.append((f"no cliff: {desc} ({xkey} {span})", f"{j:.2f}x", f"<= {k_cliff:.0f}x", "yes" if ok else "no"))
    # A streamed rollout's memory independent of its length: the peak RSS of
    # the streamed runs (1e3 to 1e7 steps) within k_flat_mib of each other
    # (page and allocator granularity; a stored trajectory of the longest
    # length would need (D + 1) doubles per step, hundreds of MiB).
    k_flat_mib = 1.0
    if os.path.exists(mem):
        stream = sorted((int(r["steps"]), int(r["peak_rss_kb"])) for r in read_rows(mem) if r["mode"] == "stream")
        if len(stream) > 1:
            growth = (max(r for _, r in stream) - min(r for _, r in stream)) / 1024.0
            ok = growth <= k_flat_mib
            met_all.append(ok)
            span = f"{fmt_num(stream[0][0])} to {fmt_num(stream[-1][0])} steps"
            md.append(f"| streamed rollout memory independent of length ({span}): peak RSS spread | "
                      f"`revdmp_stream_memory` | {growth:.2f} MiB | <= {k_flat_mib:.0f} MiB | {'yes' if ok else 'NO'} |")
            tex_rows.append((f"streamed rollout memory, {span} (peak RSS spread)", f"{growth:.2f} MiB",
                             f"<= {k_flat_mib:.0f} MiB", "yes" if ok else "no"))
    md.append("")
    if s1 and s2 and s1.real and s2.real:
        md.append(f"Sweep: 1 worker {fmt_time(s1.real_median)}, 2 workers {fmt_time(s2.real_median)} wall "
                  f"(loading the 30 LASA files once: {fmt_time(load.real_median) if load and load.real else '-'}); "
                  f"worst reproduction RMSE over the points {fmt_num(s2.counter('worst_rmse_pct'))} % of range, "
                  f"failures {fmt_num(s2.counter('failures'))}.\n")
    md.append("Reference context from the issue: dmpbbo (C++) about 8 us and movement_primitives about 27 us per "
              "RK4 step on the same task.\n")

    scaling(runs, a.out, md)
    if os.path.exists(wp):
        work_precision(wp, a.out, md)
    else:
        md.append(f"(no work-precision data: {wp} missing)\n")
    if os.path.exists(mem):
        memory(mem, a.out, md)
    else:
        md.append(f"(no memory data: {mem} missing)\n")

    fit_json = os.path.join(here, "bench_fit.json")
    if os.path.exists(fit_json):
        _, fruns = load_runs(fit_json)
        md.append("## Solvers (revdmp_bench_fit: Ceres fitting, Ipopt / NLopt gain tuning)\n")
        md.append("One solve per repetition; wall and process CPU time (threads included).\n")
        run_table(md, fruns, detailed=False)
        md.append("")

    md.append("## All benchmarks\n")
    md.append("Medians over the repetitions; CV = coefficient of variation of the CPU time across them.\n")
    run_table(md, runs, detailed=True)
    md.append("")
    with open(os.path.join(a.out, "bench_table.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    if a.paper:
        write_paper(a.paper, a.out, ctx, reps, tex_rows, calibration)
    print(f"wrote {os.path.join(a.out, 'bench_table.md')} and the plots; targets met: "
          f"{sum(met_all)} of {len(met_all)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
