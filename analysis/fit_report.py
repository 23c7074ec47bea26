#!/usr/bin/env python3
"""Fitting-method comparison: analysis/fit_report.md from the CSVs of
`revdmp fit-report` (scripts/fit_report.sh runs both).

usage: fit_report.py --lasa LASA.csv... --robot ROBOT.csv... [--bench BENCH.json]
                     [--meta META.txt] -o analysis/fit_report.md

Several CSVs per dataset (runs of different demonstrations or methods) are
merged; a (file, model, demo, method, N) that occurs twice is an error.

Per demonstration, the rollout error over its DOFs is
  RMSE = sqrt(mean over DOFs of RMSE_j^2)   (RMSE_j in % of DOF j's range)
  max  = max over DOFs and samples of |error| (% of range).
Per dataset (one LASA shape, one robot3d file) and method: the mean RMSE over
its demonstrations, the worst max, and the mean fitting time (means of the
finite values: revdmp.stats.mean; run with .venv/bin/python).
"""
import argparse
import csv
import json
import math
import os
import sys
from collections import defaultdict

from revdmp.stats import mean

METHODS = ["lwr", "ls", "ceres-target", "ceres-trajectory"]
SHORT = {"lwr": "lwr", "ls": "ls", "ceres-target": "c-tgt", "ceres-trajectory": "c-traj"}
# Slack of the "never worse than ls" check: the fit minimises the RK4 rollout
# at the sample spacing, the report evaluates with CVODE (rtol 1e-8).
NEVER_WORSE_SLACK = 1e-3
# "Clearly lower": at most this fraction of the ls error.
CLEARLY_LOWER = 0.5
# The fit's step check flags a model above this ratio (revdmp::kStepCheckRatio).
STEP_CHECK_RATIO = 2.0


def fail(msg):
    sys.stderr.write("fit_report.py: error: %s\n" % msg)
    sys.exit(2)


def load(paths):
    """{(file, model, demo, method, N): record} with per-DOF lists."""
    out = {}
    for path in paths:
        load_one(path, out)
    return out


def load_one(path, out):
    if not os.path.exists(path):
        fail("%s does not exist" % path)
    seen = set()
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        fail("%s has no rows" % path)
    need = ["file", "model", "demo", "method", "basis", "dof", "rmse_pct", "max_pct", "fit_seconds",
            "converged", "iterations", "fit_error_pct", "status"]
    for c in need:
        if c not in rows[0]:
            fail("%s: column '%s' missing" % (path, c))
    for r in rows:
        key = (r["file"], r["model"], int(r["demo"]), r["method"], int(r["basis"]))
        if key in out and key not in seen:
            fail("%s: %s occurs in an earlier CSV too" % (path, key))
        seen.add(key)
        # step_check_pct: since the step check (CSVs before it have no such column).
        rec = out.setdefault(key, {"rmse": [], "max": [], "seconds": float(r["fit_seconds"]),
                                   "converged": r["converged"] == "1", "iterations": int(r["iterations"]),
                                   "fit_error": float(r["fit_error_pct"]),
                                   "step_check": float(r.get("step_check_pct") or -1.0),
                                   "status": r["status"]})
        rec["rmse"].append(float(r["rmse_pct"]))
        rec["max"].append(float(r["max_pct"]))
    for key in seen:
        rec = out[key]
        ok = rec["status"] == "ok" and all(math.isfinite(v) for v in rec["rmse"] + rec["max"])
        rec["ok"] = ok
        rec["total_rmse"] = math.sqrt(sum(v * v for v in rec["rmse"]) / len(rec["rmse"])) if ok else float("nan")
        rec["total_max"] = max(rec["max"]) if ok else float("nan")


def fmt(v, digits=3):
    if not math.isfinite(v):
        return "n/a"
    if v == 0:
        return "0"
    if abs(v) >= 100:
        return "%.0f" % v
    return "%.*g" % (digits, v)


class Dataset:
    def __init__(self, data):
        self.data = data
        self.files = sorted({k[0] for k in data})
        self.bases = sorted({k[4] for k in data})
        self.methods = [m for m in METHODS if any(k[3] == m for k in data)]

    def singles(self, f, m, n):
        return [v for k, v in sorted(self.data.items()) if k[0] == f and k[1] == "single" and k[3] == m and k[4] == n]

    def single(self, f, d, m, n):
        return self.data.get((f, "single", d, m, n))

    def demos(self, f):
        return sorted({k[2] for k in self.data if k[0] == f and k[1] == "single"})

    def multi(self, f, m, n):
        return [v for k, v in sorted(self.data.items()) if k[0] == f and k[1] == "multi" and k[3] == m and k[4] == n]

    def agg(self, recs):
        return (mean([r["total_rmse"] for r in recs]),
                max([r["total_max"] for r in recs if r["ok"]], default=float("nan")),
                mean([r["seconds"] for r in recs]))


def overall_table(ds, title):
    lines = ["| N | method | mean RMSE % | median RMSE % | worst max % | mean fit time s | max fit time s | not converged | failed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for n in ds.bases:
        for m in ds.methods:
            recs = [r for f in ds.files for r in ds.singles(f, m, n)]
            rm = sorted(r["total_rmse"] for r in recs if r["ok"])
            med = rm[len(rm) // 2] if rm else float("nan")
            lines.append("| %d | %s | %s | %s | %s | %s | %s | %d | %d |" % (
                n, m, fmt(mean(rm)), fmt(med), fmt(max([r["total_max"] for r in recs if r["ok"]], default=float("nan"))),
                fmt(mean([r["seconds"] for r in recs])), fmt(max(r["seconds"] for r in recs)),
                sum(1 for r in recs if not r["converged"] and m.startswith("ceres")),
                sum(1 for r in recs if not r["ok"])))
    return "\n".join(["### %s: every demonstration run, one model each" % title, ""] + lines + [""])


def per_file_table(ds, n, label):
    head = "| %s | demos | " % label + " | ".join("%s RMSE / max %%" % SHORT[m] for m in ds.methods) + \
           " | " + " | ".join("%s s" % SHORT[m] for m in ds.methods) + " |"
    lines = ["#### N = %d" % n, "", head, "|" + "---|" * (2 + 2 * len(ds.methods))]
    for f in ds.files:
        cells, times = [], []
        for m in ds.methods:
            rm, mx, sec = ds.agg(ds.singles(f, m, n))
            cells.append("%s / %s" % (fmt(rm), fmt(mx)))
            times.append(fmt(sec, 2))
        lines.append("| %s | %d | %s | %s |" % (os.path.splitext(f)[0], len(ds.demos(f)), " | ".join(cells), " | ".join(times)))
    return "\n".join(lines + [""])


def never_worse(ds):
    """Per (file, demo, N): ceres-trajectory vs ls, with the CVODE evaluation."""
    checked, worse, ratios = 0, [], []
    for f in ds.files:
        for d in ds.demos(f):
            for n in ds.bases:
                a, b = ds.single(f, d, "ls", n), ds.single(f, d, "ceres-trajectory", n)
                if not a or not b or not a["ok"] or not b["ok"]:
                    continue
                checked += 1
                ratios.append(b["total_rmse"] / a["total_rmse"] if a["total_rmse"] > 0 else 1.0)
                if b["total_rmse"] > a["total_rmse"] * (1 + NEVER_WORSE_SLACK):
                    worse.append((f, d, n, a["total_rmse"], b["total_rmse"]))
    return checked, worse, ratios


def step_check(ds):
    """Per N, the ceres-trajectory fits whose CVODE error is far from their
    own RK4 error, and those the fit's step check (the model's note) flags."""
    lines = ["| N | fits | flagged by the step check | CVODE RMSE > %g x the fit's error | both | worse than ls | "
             "worse than ls and flagged |" % STEP_CHECK_RATIO, "|---|---|---|---|---|---|---|"]
    have = False
    for n in ds.bases:
        fits = flagged = far = both = worse = worse_flagged = 0
        for f in ds.files:
            for d in ds.demos(f):
                a, b = ds.single(f, d, "ls", n), ds.single(f, d, "ceres-trajectory", n)
                if not b or not b["ok"] or b["fit_error"] <= 0:
                    continue
                fits += 1
                have = have or b["step_check"] >= 0
                fl = b["step_check"] > STEP_CHECK_RATIO * b["fit_error"]
                fa = b["total_rmse"] > STEP_CHECK_RATIO * b["fit_error"]
                wo = bool(a and a["ok"] and b["total_rmse"] > a["total_rmse"] * (1 + NEVER_WORSE_SLACK))
                flagged += fl
                far += fa
                both += fl and fa
                worse += wo
                worse_flagged += wo and fl
        if fits:
            lines.append("| %d | %d | %d | %d | %d | %d | %d |" % (n, fits, flagged, far, both, worse, worse_flagged))
    if not have:
        return ""
    return "\n".join(["**The fit's step check** (formulation.md §8.9: the fitted model rolled out with RK4 steps a quarter as "
                      "long; flagged above %g x the fit's own error), against the CVODE evaluation:" % STEP_CHECK_RATIO,
                      ""] + lines + [""])


def compare(ds, n_ls, n_tr):
    """Per demonstration: ceres-trajectory at N = n_tr against ls at N = n_ls.
    Returns (pairs, no worse, at most CLEARLY_LOWER of ls, ratio of the mean
    RMSEs, median per-demonstration ratio)."""
    tot, no_worse, clearly, rs, a_all, b_all = 0, 0, 0, [], [], []
    for f in ds.files:
        for d in ds.demos(f):
            a, b = ds.single(f, d, "ls", n_ls), ds.single(f, d, "ceres-trajectory", n_tr)
            if not a or not b or not a["ok"] or not b["ok"]:
                continue
            tot += 1
            no_worse += b["total_rmse"] <= a["total_rmse"]
            clearly += b["total_rmse"] <= CLEARLY_LOWER * a["total_rmse"]
            rs.append(b["total_rmse"] / a["total_rmse"])
            a_all.append(a["total_rmse"])
            b_all.append(b["total_rmse"])
    rs.sort()
    return tot, no_worse, clearly, mean(b_all) / mean(a_all) if a_all else float("nan"), rs[len(rs) // 2] if rs else float("nan")


def claim(ds):
    """Half the basis functions, or clearly lower at the same N."""
    lines = ["| comparison | demos | ceres-trajectory no worse than ls | at most %.0f%% of ls | ratio of mean RMSE | median per-demo ratio |" % (100 * CLEARLY_LOWER),
             "|---|---|---|---|---|---|"]
    pairs = [(nh, nf) for nh in ds.bases for nf in ds.bases if 2 * nh <= nf] + [(n, n) for n in ds.bases]
    for n_tr, n_ls in pairs:
        tot, nw, cl, ratio, med = compare(ds, n_ls, n_tr)
        lines.append("| ceres-trajectory N=%d vs ls N=%d | %d | %d (%.0f%%) | %d (%.0f%%) | %s | %s |" % (
            n_tr, n_ls, tot, nw, 100.0 * nw / max(tot, 1), cl, 100.0 * cl / max(tot, 1), fmt(ratio), fmt(med)))
    return "\n".join(lines + [""])


def verdict(ds, title):
    """The claim in words, from the same numbers as the table."""
    same = []
    for n in ds.bases:
        tot, nw, cl, ratio, med = compare(ds, n, n)
        same.append("N=%d: median ratio %s, %d of %d at most half" % (n, fmt(med), cl, tot))
    half = []
    for nh in ds.bases:
        for nf in ds.bases:
            if 2 * nh <= nf:
                tot, nw, cl, ratio, med = compare(ds, nf, nh)
                half.append("N=%d vs ls N=%d: no worse on %d of %d (median ratio %s)" % (nh, nf, nw, tot, fmt(med)))
    return ("*In words (%s)*: at the same N, ceres-trajectory's RMSE relative to ls's: %s. With at most half the basis "
            "functions: %s.\n" % (title, "; ".join(same), "; ".join(half)))


def multi_table(ds):
    ms = [m for m in ds.methods if any(ds.multi(f, m, n) for f in ds.files for n in ds.bases)]
    if not ms:
        return ""
    out = ["## One model for the 7 demonstrations of each shape", "",
           "FitRdmpToDemonstrations: the model's frame is the demonstrations' mean start, goal, range and duration; "
           "each demonstration is reproduced from its own start to its own goal at lambda_i = T / T_i (CVODE, rtol "
           "1e-8) and compared with itself. Cells: mean over the 7 demonstrations of the RMSE % / worst max %; in "
           "brackets the same for the one-demonstration models of that shape that were run (same method and N; see "
           "Restricted above). Time: the whole fit.", ""]
    for n in ds.bases:
        out += ["#### N = %d" % n, "",
                "| shape | " + " | ".join("%s multi (single)" % SHORT[m] for m in ms) + " | " + " | ".join("%s s" % SHORT[m] for m in ms) + " |",
                "|" + "---|" * (1 + 2 * len(ms))]
        tot = defaultdict(list)
        for f in ds.files:
            cells, times = [], []
            for m in ms:
                recs = ds.multi(f, m, n)
                rm, mx, sec = ds.agg(recs) if recs else (float("nan"),) * 3
                srm, smx, _ = ds.agg(ds.singles(f, m, n))
                tot[m].append(rm)
                tot[m + "s"].append(srm)
                cells.append("%s / %s (%s / %s)" % (fmt(rm), fmt(mx), fmt(srm), fmt(smx)))
                times.append(fmt(sec, 2))
            out.append("| %s | %s | %s |" % (os.path.splitext(f)[0], " | ".join(cells), " | ".join(times)))
        out.append("| **mean** | %s | |" % " | ".join("%s (%s)" % (fmt(mean(tot[m])), fmt(mean(tot[m + "s"]))) for m in ms))
        out.append("")
        if "ls" in ms and "ceres-trajectory" in ms:
            better = sum(1 for a, b in zip(tot["ls"], tot["ceres-trajectory"]) if b <= a)
            out.append("*In words (N = %d)*: one model for the 7 demonstrations reproduces them with a mean RMSE of %s %% "
                       "(ls) and %s %% (ceres-trajectory), against %s %% and %s %% for one model per demonstration; "
                       "ceres-trajectory lowers the mean RMSE of the multi-demonstration model on %d of %d shapes "
                       "(its objective is the sum of squares over all 7, not this mean)." % (
                           n, fmt(mean(tot["ls"])), fmt(mean(tot["ceres-trajectory"])), fmt(mean(tot["lss"])),
                           fmt(mean(tot["ceres-trajectorys"])), better, len(tot["ls"])))
            out.append("")
    return "\n".join(out)


def failures(ds, label):
    bad = [(k, v) for k, v in sorted(ds.data.items()) if not v["ok"]]
    if not bad:
        return "No fit or rollout failed on %s.\n" % label
    lines = ["Failed on %s (%d):" % (label, len(bad)), ""]
    for k, v in bad[:30]:
        lines.append("- %s %s #%d %s N=%d: %s" % (k[0], k[1], k[2], k[3], k[4], v["status"]))
    return "\n".join(lines + [""])


def bench_section(path):
    if not path or not os.path.exists(path):
        return "## Fitting time benchmark\n\nNot run (no benchmark JSON given).\n"
    with open(path) as f:
        j = json.load(f)
    ctx = j.get("context", {})
    lines = ["## Fitting time benchmark (bench/bench_fit.cpp)", "",
             "`build/bin/revdmp_bench_fit` (Google Benchmark, one fit per repetition, 2 repetitions, median shown; the "
             "Debian Google Benchmark library is a debug build, which affects only its harness). wall: real time "
             "while the machine was shared (see the load); CPU: the process's CPU time, the figure that does not "
             "depend on the load. "
             "Host: %s CPUs, load average at the start %s. Default CeresFitOptions (weights, centres and widths free, "
             "at most 100 iterations per stage, stall test 0.1 %% over 10 iterations)." % (
                 ctx.get("num_cpus", "?"), ", ".join("%.2f" % x for x in ctx.get("load_avg", [])) or "?"), "",
             "| benchmark | K | D | wall s | CPU s | iterations | converged | RMS % start -> final |", "|---|---|---|---|---|---|---|---|"]
    for b in j.get("benchmarks", []):
        if b.get("aggregate_name") != "median" and b.get("run_type") == "aggregate":
            continue
        if b.get("run_type") == "iteration" and any(x.get("run_name") == b.get("run_name") and x.get("run_type") == "aggregate"
                                                    for x in j["benchmarks"]):
            continue
        if "error_occurred" in b and b["error_occurred"]:
            lines.append("| %s | skipped: %s | | | | | | |" % (b["name"], b.get("error_message", "")))
            continue
        unit = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}[b.get("time_unit", "ns")]
        lines.append("| %s | %d | %d | %s | %s | %d | %s | %s -> %s |" % (
            b["name"].replace("/iterations:1/repeats:2/process_time/real_time_median", "").replace("/real_time", ""), b.get("K", 0), b.get("D", 0), fmt(b["real_time"] * unit), fmt(b["cpu_time"] * unit),
            b.get("iterations", 0) if "iterations" in b and b.get("run_type") == "iteration" else int(b.get("iterations", 0)),
            "yes" if b.get("converged", 0) >= 0.5 else "no", fmt(b.get("rms_pct_start", float("nan"))),
            fmt(b.get("rms_pct_final", float("nan")))))
    return "\n".join(lines + [""])


def selection(text):
    """The indices of a --demos text ("all" -> None), several joined by ','."""
    if text == "all":
        return None
    out = set()
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-", 1)
            out.update(range(int(a), int(b) + 1))
        elif part:
            out.add(int(part))
    return out


def restrictions(meta):
    """What the run left out, in words, from the settings line of META."""
    st = {}
    for line in meta.splitlines():
        if line.startswith("settings:"):
            for item in line[len("settings:"):].split():
                if "=" in item:
                    k, v = item.split("=", 1)
                    st[k] = v
    out = []
    lasa = selection(st.get("LASA_DEMOS", "all"))
    if lasa is not None and lasa != set(range(7)):
        out.append("LASA: only demonstrations %s (0-based) of each of the 30 shapes have a model of their own (the "
                   "issue asks for all 7); the one-model-per-shape fits use all 7." % st["LASA_DEMOS"])
    if st.get("ROBOT_DEMOS", "all") != "all":
        out.append("robot3d: only demonstrations %s (0-based) of each of the 6 files (of 9 to 21 per file; 83 in all)."
                   % st["ROBOT_DEMOS"])
    if st.get("MULTI_METHODS", "ls,ceres-target,ceres-trajectory") != "ls,ceres-target,ceres-trajectory":
        out.append("One model per shape: methods %s only." % st["MULTI_METHODS"])
    it = st.get("FIT_ITERATIONS", "100")
    if not it.startswith("100"):
        out.append("Ceres stopped after at most %s Levenberg-Marquardt iterations per stage (default 100), so nearly "
                   "every Ceres fit below is marked not converged (column 'not converged'): its error is what %s "
                   "iterations reach, an upper bound of what the method reaches with the default limit." % (it, it))
    if not out:
        return "Nothing was restricted: every demonstration, every method, the default iteration limit.\n"
    return "**Restricted** (the 2-core machine was shared with three other builds, load average 7-10; the full run " \
           "did not fit in the time available):\n\n" + "\n".join("- " + x for x in out) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lasa", required=True, nargs="+")
    ap.add_argument("--robot", required=True, nargs="+")
    ap.add_argument("--bench")
    ap.add_argument("--meta")
    ap.add_argument("-o", "--output", required=True)
    a = ap.parse_args()
    lasa, robot = Dataset(load(a.lasa)), Dataset(load(a.robot))
    meta = open(a.meta).read().strip() if a.meta and os.path.exists(a.meta) else ""
    out = ["# Fitting methods compared: lwr, ls, ceres-target, ceres-trajectory", "",
           "Generated by `scripts/fit_report.sh` (`revdmp fit-report` + `analysis/fit_report.py`); do not edit by hand.", ""]
    if meta:
        out += ["```", meta, "```", ""]
        out.append(restrictions(meta))
    out += ["Reversible DMP with the default options (two forcing terms, stabilised, normalised LDE, option B, range "
            "amplitude); N basis functions. Every demonstration gets its own model, rolled out from its start to its "
            "goal with CVODE (BDF, rtol 1e-8, atol 1e-10) at its own time stamps. Per demonstration: RMSE = "
            "sqrt(mean over DOFs of RMSE_j^2), max = the largest error over DOFs and samples, both in % of each DOF's "
            "range. Per dataset: the mean RMSE over its demonstrations, the worst max, the mean fit time (wall clock, "
            "one thread per fit, several fits in parallel on a shared 2-core machine: times are inflated by the load). "
            "ceres-target and ceres-trajectory start from ls and vary weights, centres and widths (CeresFitOptions "
            "defaults but for the iteration limit stated above).", ""]
    for ds, title, label in ((lasa, "LASA", "shape"), (robot, "robot3d", "file")):
        out.append("## %s" % title)
        out.append("")
        out.append(overall_table(ds, title))
        checked, worse, ratios = never_worse(ds)
        rs = sorted(ratios)
        out.append("**ceres-trajectory never worse than its ls start** (CVODE evaluation, slack %g relative): checked on %d "
                   "(demonstration, N) pairs; worse on %d. Ratio ceres-trajectory / ls RMSE: median %s, worst %s, best %s." % (
                       NEVER_WORSE_SLACK, checked, len(worse), fmt(rs[len(rs) // 2]) if rs else "n/a",
                       fmt(rs[-1]) if rs else "n/a", fmt(rs[0]) if rs else "n/a"))
        for f, d, n, e1, e2 in worse[:20]:
            out.append("- %s #%d N=%d: ls %s %%, ceres-trajectory %s %%" % (f, d, n, fmt(e1, 4), fmt(e2, 4)))
        out.append("")
        out.append(step_check(ds))
        out.append("**The claim** (\"the same error with at most half the basis functions, or clearly lower error at the "
                   "same N\"), per demonstration:")
        out.append("")
        out.append(claim(ds))
        out.append(verdict(ds, title))
        out.append(failures(ds, title))
        out.append("### %s per %s (mean RMSE %% / worst max %%; mean fit time)" % (title, label))
        out.append("")
        for n in ds.bases:
            out.append(per_file_table(ds, n, label))
    out.append(multi_table(lasa))
    out.append(bench_section(a.bench))
    text = "\n".join(out).rstrip() + "\n"
    tmp = a.output + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, a.output)


if __name__ == "__main__":
    main()
