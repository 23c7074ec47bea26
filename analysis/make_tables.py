#!/usr/bin/env python3
"""Tables from the results directories: LaTeX booktabs (NAME.tex, for the
paper) and Markdown (NAME.md, and all of them in results_summary.md).

    .venv/bin/python analysis/make_tables.py RESULTS_DIR OUT_DIR

Every number is recomputed from the per-run metric files (metrics/<kind>.csv,
loaded by revdmp.results), not from the summaries, so that the tables can
group by data set; medians and quantiles are revdmp.stats'.
"""
import os
import sys

from revdmp.results import load_results, read_rows
from revdmp.stats import median, quantile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import load_labels, MODEL_ORDER, TableWriter, dataset_of, exists, label  # noqa: E402


def metrics(res, exp, kind=None):
    """The rows of RES/EXP/metrics/KIND.csv (KIND defaults to EXP), or None."""
    d = os.path.join(res, exp)
    if not os.path.isdir(d):
        return None
    r = load_results(d)
    return r.rows(kind or exp) if r.has(kind or exp) else None


def models_in(rows):
    return [m for m in MODEL_ORDER if any(r["model"] == m for r in rows)]


def tab_accuracy(res):
    rows = metrics(res, "accuracy")
    if rows is None:
        return []
    worst = {}
    for r in rows:
        k = (r["demo"], r["model"], r["direction"])
        w = worst.setdefault(k, {"rmse": 0.0, "max": 0.0, "end": 0.0})
        w["rmse"] = max(w["rmse"], r["rmse_pct"])
        w["max"] = max(w["max"], r["max_pct"])
        w["end"] = max(w["end"], r["end_pct"])
    sets = [s for s in ("shipped", "LASA", "robot3d") if any(dataset_of(k[0]) == s for k in worst)]
    header = ["model", "direction"]
    for s in sets:
        n = len({k[0] for k in worst if dataset_of(k[0]) == s})
        header += ["%s (%d) median" % (s, n), "p90"]
    header += ["max error, median", "end error, median"]
    t = TableWriter("tab_accuracy", header,
                    "Reproduction error (worst DOF per demonstration, % of its range): RMSE per data set; max and "
                    "end-point error over all demonstrations. Backward: the time-reversed demonstration from rest at the goal.")
    for m in models_in(rows):
        for dr in ("forward", "backward"):
            ks = [k for k in worst if k[1] == m and k[2] == dr]
            if not ks:
                continue
            cells = [label(m), dr]
            for s in sets:
                v = [worst[k]["rmse"] for k in ks if dataset_of(k[0]) == s]
                cells += [median(v), quantile(v, 0.9)]
            cells += [median([worst[k]["max"] for k in ks]), median([worst[k]["end"] for k in ks])]
            t.add(cells)
    return [t]


def tab_reversibility(res):
    rows = metrics(res, "reversibility")
    if rows is None:
        return []
    fr = sorted({r["fraction"] for r in rows})
    header = ["model"] + ["retrace at %g%%" % (100 * f) for f in fr] + ["back to y0 (100%)", "failed runs"]
    t = TableWriter("tab_reversibility", header,
                    "Reversal: median (p90) of the retrace error, the largest distance of the backward path from the "
                    "forward path (% of range, normalised Euclidean), and of the final distance to y0.")
    for m in models_in(rows):
        rr = [r for r in rows if r["model"] == m]
        cells = [label(m)]
        for f in fr:
            v = [r["retrace_pct"] for r in rr if r["fraction"] == f]
            cells.append("%s (%s)" % (fmt2(median(v)), fmt2(quantile(v, 0.9))))
        v = [r["back_to_start_pct"] for r in rr if r["fraction"] == fr[-1]]
        cells.append("%s (%s)" % (fmt2(median(v)), fmt2(quantile(v, 0.9))))
        cells.append(str(sum(1 for r in rr if r["status"] != "ok")))
        t.add(cells)
    return [t]


def fmt2(v):
    from common import fmt
    return fmt(v, latex=False)


def tab_generalisation(res):
    rows = metrics(res, "generalisation")
    if rows is None:
        return []
    kinds = sorted({(r["goal_kind"], r["goal_size"]) for r in rows})
    header = ["model"] + ["end, %s %g" % k for k in kinds] + ["deviation, %s %g" % k for k in kinds] + \
             ["overshoot p90", "peak-speed ratio"]
    t = TableWriter("tab_generalisation", header,
                    "New goals: median end-point error at 1.5 T and median of the max deviation from the affinely "
                    "transformed demonstration (% of range); p90 of the overshoot beyond its bounding box; median "
                    "peak-speed ratio.")
    for m in models_in(rows):
        rr = [r for r in rows if r["model"] == m]
        cells = [label(m)]
        cells += [median([r["end_pct"] for r in rr if (r["goal_kind"], r["goal_size"]) == k]) for k in kinds]
        cells += [median([r["deviation_pct"] for r in rr if (r["goal_kind"], r["goal_size"]) == k]) for k in kinds]
        cells += [quantile([r["overshoot_pct"] for r in rr], 0.9), median([r["peak_speed_ratio"] for r in rr])]
        t.add(cells)
    return [t]


def tab_perturbation(res):
    rows = metrics(res, "perturbation")
    if rows is None:
        return []
    t = TableWriter("tab_perturbation",
                    ["model", "push during", "runs", "not recovered", "recovery [T] median", "p90",
                     "peak deviation median", "end deviation median"],
                    "A push of 10% of each DOF's range: recovery time (deviation from the unpushed run below 1% of "
                    "the range for good), peak and final deviation (% of range).")
    for m in models_in(rows):
        for ph in ("forward", "backward"):
            rr = [r for r in rows if r["model"] == m and r["phase"] == ph]
            if not rr:
                continue
            rec = [r["recovery_T"] for r in rr]
            t.add([label(m), ph, str(len(rr)), str(sum(1 for v in rec if v == float("inf"))), median(rec),
                   quantile(rec, 0.9), median([r["peak_deviation_pct"] for r in rr]),
                   median([r["end_deviation_pct"] for r in rr])])
    return [t]


def tab_speed(res):
    rows = metrics(res, "speed")
    if rows is None:
        return []
    t = TableWriter("tab_speed", ["model", "invariance max, median", "p90", "max", "halt drift, median", "end error, median"],
                    "Slow down, halt, reverse, resume: time-scaling invariance error |y(t) - y_nominal(tau(t))| "
                    "(worst DOF, max over the run, % of range), drift while halted and end-point error.")
    for m in models_in(rows):
        rr = [r for r in rows if r["model"] == m]
        v = [r["invariance_max_pct"] for r in rr]
        t.add([label(m), median(v), quantile(v, 0.9), max(v), median([r["halt_drift_pct"] for r in rr]),
               median([r["end_pct"] for r in rr])])
    return [t]


def tab_recovery(res):
    rows = metrics(res, "recovery")
    if rows is None:
        return []
    t = TableWriter("tab_recovery",
                    ["strategy", "trials", "success rate", "time median [s]", "time p90 [s]", "attempts mean",
                     "damage", "attempts exhausted", "time limit", "max force [N]"],
                    "Simulated insertion with jams: success rate and time to success over the seeded trials "
                    "(every strategy meets the same holes and jams).")
    for m in models_in(rows):
        rr = [r for r in rows if r["model"] == m]
        times = [r["time_s"] for r in rr if r["success"] == 1]
        t.add([label(m), str(len(rr)), sum(r["success"] for r in rr) / len(rr), median(times), quantile(times, 0.9),
               sum(r["attempts"] for r in rr) / len(rr),
               str(sum(1 for r in rr if str(r["reason"]).startswith("damage"))),
               str(sum(1 for r in rr if r["reason"] == "attempts exhausted")),
               str(sum(1 for r in rr if r["reason"] == "time limit")), max(r["max_force_N"] for r in rr)])
    return [t]


# ---- the MuJoCo peg-in-hole (recovery_mujoco) and the alpha_y T sweeps ----

MUJOCO_RUNS = (("recovery_mujoco", ""), ("recovery_mujoco_large", "_large"))


def tab_recovery_mujoco(res):
    """Per variant and strategy: success rate and median retreat deviation at
    every retreat; damage and time over all retreats. One table per results
    directory present: the main job's (recovery_mujoco) and the larger run
    (recovery_mujoco_large, docs/mujoco.md)."""
    tables = []
    for exp, suffix in MUJOCO_RUNS:
        rows = metrics(res, exp, "recovery_mujoco")
        if rows is None:
            continue
        retreats = list(dict.fromkeys(r["retreat"] for r in rows))
        n = len([r for r in rows if (r["variant"], r["retreat"], r["model"]) ==
                 (rows[0]["variant"], rows[0]["retreat"], rows[0]["model"])])
        t = TableWriter("tab_recovery_mujoco" + suffix,
                        ["variant", "strategy"] + ["%s: success (dev. mm)" % str(x) for x in retreats] +
                        ["damage", "time median [s]"],
                        "MuJoCo peg-in-hole, %d seeded trials per strategy, variant and retreat (the same holes for "
                        "every strategy): success rate and, in brackets, the median largest distance [mm] of the "
                        "retreat from the taught path; damaged trials and median time to success over all "
                        "retreats." % n)
        for v in ("open_loop", "coupled"):
            for m in models_in(rows):
                rr = [r for r in rows if r["variant"] == v and r["model"] == m]
                if not rr:
                    continue
                cells = [v.replace("_", " "), label(m)]
                for x in retreats:
                    c = [r for r in rr if r["retreat"] == x]
                    cells.append("%.0f%% (%s)" % (100.0 * sum(r["success"] for r in c) / len(c),
                                                  fmt2(median([r["retreat_dev_mm"] for r in c]))))
                cells += [str(sum(int(r["damage"]) for r in rr)), median([r["time_s"] for r in rr if r["success"] == 1])]
                t.add(cells)
        tables.append(t)
    return tables


def sweep_rows(res, name):
    p = os.path.join(res, name, "sweep.csv")
    return read_rows(p) if os.path.exists(p) else None


ALPHA = "rdmp.alpha_y_times_duration"


def insertion_rates(rows, model, variant, alpha):
    """Success rate of one sweep point over its retreats (trial-weighted)."""
    c = [r for r in rows if r["model"] == model and r["variant"] == variant and r[ALPHA] == alpha]
    n = sum(r["trials"] for r in c)
    return sum(r["success_rate"] * r["trials"] for r in c) / n if n else float("nan"), int(n)


def tab_sweep_rdmp_stiffness(res):
    """The stiffness trade-off: per alpha_y T, forward RMSE (accuracy sweep),
    pushed forward runs not recovered and their recovery time (perturbation
    sweep), insertion success open loop and coupled (insertion sweep; the
    larger run's if present as sweep_rdmp_stiffness_insertion_large)."""
    acc = sweep_rows(res, "sweep_rdmp_stiffness_accuracy")
    per = sweep_rows(res, "sweep_rdmp_stiffness_perturbation")
    tables = []
    for suffix in ("", "_large"):
        ins = sweep_rows(res, "sweep_rdmp_stiffness_insertion" + suffix)
        if suffix and ins is None:
            continue
        if acc is None and per is None and ins is None:
            continue
        alphas = sorted({r[ALPHA] for r in (acc or []) + (per or []) + (ins or [])})
        n_ins = ""
        if ins:
            one = [r for r in ins if r[ALPHA] == alphas[0] and r["model"] == ins[0]["model"] and
                   r["variant"] == ins[0]["variant"] and r["retreat"] == ins[0]["retreat"]]
            n_ins = "%d trials per retreat, retreats %s" % (one[0]["trials"], ", ".join(
                str(x) for x in dict.fromkeys(r["retreat"] for r in ins)))
        t = TableWriter("tab_sweep_rdmp_stiffness" + suffix,
                        ["model", "alpha_y T", "fwd RMSE median [%]", "fwd pushes not recovered",
                         "fwd recovery [T] median", "bwd pushes not recovered", "bwd recovery [T] median",
                         "insertion success open loop", "coupled"],
                        "The reversible DMP's LDE gain: forward reproduction RMSE (worst DOF, median), pushed "
                        "forward and backward runs not back within 1%% of the unpushed run (of all runs) and the "
                        "median recovery time, and the MuJoCo insertion's success rate (%s)." % (n_ins or "not run"))
        for m in ("rdmp_single", "rdmp_two"):
            for a in alphas:
                cells = [label(m), "%g" % a]
                ra = [r for r in (acc or []) if r["model"] == m and r["direction"] == "forward" and r[ALPHA] == a]
                cells.append(ra[0]["rmse_pct_median"] if ra else float("nan"))
                for ph in ("forward", "backward"):
                    rp = [r for r in (per or []) if r["model"] == m and r["phase"] == ph and r[ALPHA] == a]
                    cells += (["%d/%d" % (rp[0]["not_recovered"], rp[0]["runs"]), rp[0]["recovery_T_median"]]
                              if rp else ["-", float("nan")])
                for v in ("open_loop", "coupled"):
                    rate, n = insertion_rates(ins or [], m, v, a)
                    cells.append("%.0f%% of %d" % (100 * rate, n) if n else "-")
                t.add(cells)
        tables.append(t)
    return tables


def tab_orientation(res):
    rows = metrics(res, "orientation")
    if rows is None:
        return []
    gp = os.path.join(res, "orientation", "metrics", "orientation_goals.csv")
    goals = read_rows(gp) if os.path.exists(gp) else []
    angles = sorted({g["goal_angle_deg"] for g in goals})
    header = ["data", "model", "demos", "orientation RMSE median [deg]", "max", "max error, max [deg]",
              "retrace median [deg]", "max", "from rest at goal: RMSE median [deg]", "max"]
    header += ["goal %g deg, max [deg]" % a for a in angles] + ["position RMSE median [%]", "runs with a failure"]
    t = TableWriter("tab_orientation", header,
                    "Poses: orientation error (angle of q_demo^-1 q) of the forward reproduction; retrace after "
                    "lambda = -1 at T from the state reached (the quaternion DMP's naive reversal); backward from "
                    "rest at the goal against the time-reversed demonstration; angle to new goal orientations at T "
                    "(the demonstrated goal turned about each axis of its frame); worst-DOF position RMSE (% of range).")
    models = sorted({r["model"] for r in rows}, key=lambda m: (m != "pose", m))
    for s in sorted({dataset_of(r["demo"]) for r in rows}, key=lambda s: (s == "shipped", s)):
        for m in models:
            rr = [r for r in rows if r["model"] == m and dataset_of(r["demo"]) == s]
            if not rr:
                continue
            cells = [s, label(m), str(len(rr)), median([r["orient_rmse_deg"] for r in rr]),
                     max(r["orient_rmse_deg"] for r in rr), max(r["orient_max_deg"] for r in rr),
                     median([r["retrace_deg"] for r in rr]), max(r["retrace_deg"] for r in rr),
                     median([r["backward_rmse_deg"] for r in rr]), max(r["backward_rmse_deg"] for r in rr)]
            for a in angles:
                v = [g["angle_at_T_deg"] for g in goals
                     if g["model"] == m and g["goal_angle_deg"] == a and dataset_of(g["demo"]) == s]
                cells.append(max(v) if v else float("nan"))
            cells += [median([r["pos_rmse_pct"] for r in rr]), str(sum(1 for r in rr if r["status"] != "ok"))]
            t.add(cells)
    return [t]


PROFILE_LEVELS = ((0.9, "Ninety"), (0.7, "Seventy"), (0.5, "Fifty"))
PROFILE_SETS = (("velocity", "V"), ("velocity+acceleration", "A"))


def profile_key(r):
    """(data set, limits, level, direction, "inf" or "1": lambda free or capped)."""
    cap = "inf" if r["max_speed"] == float("inf") else "%g" % r["max_speed"]
    return dataset_of(r["demo"]), r["limits"], r["level"], r["direction"], cap


def profile_groups(res):
    """The profile experiment's rows grouped by (data set, limits, level,
    direction, max_speed), and its timing rows by the same key; None if it
    did not run."""
    rows = metrics(res, "profile")
    if rows is None:
        return None, None
    timing = metrics(res, "profile", "profile_timing") or []
    g, tg = {}, {}
    for r in rows:
        if not r["limits"]:
            continue  # learning failed (status says why)
        g.setdefault(profile_key(r), []).append(r)
    for r in timing:
        tg.setdefault(profile_key(r), []).append(r)
    return g, tg


def spread(v):
    return "%.1f [%.1f, %.1f]" % (median(v), min(v), max(v)) if v else "-"


def tab_profile(res):
    g, tg = profile_groups(res)
    if g is None:
        return []
    t = TableWriter("tab_profile", ["data", "limits", "level", "demos", "saved, free: forward", "backward",
                                    "saved, lambda <= 1: forward", "backward", "acc. binds [% of grid]",
                                    "plan [ms]", "not optimal"],
                    "Time saved by the fastest speed profile against the constant lambda meeting the same limits "
                    "(tune's slow-down), % of its traversal time, median [min, max] over the demonstrations; limits "
                    "at the level times each DOF's peak speed (and peak acceleration, middle 90 % of the path). "
                    "Acceleration binds: share of the grid where an acceleration limit binds (free, forward, median). "
                    "Plan: wall-clock time of one plan, path included (free, forward, median; the machine's load "
                    "included). Not optimal: profiles whose dense check did not pass (of 4 per demonstration).",
                    align="lllrllllrrr")
    sets = [s for s in ("LASA", "robot3d", "shipped") if any(k[0] == s for k in g)]
    for ds in sets:
        for lim, _ in PROFILE_SETS:
            for level, _ in PROFILE_LEVELS:
                key = lambda d, c: (ds, lim, level, d, c)  # noqa: E731
                ff = g.get(key("forward", "inf"), [])
                if not ff:
                    continue
                cells = [ds, lim, "%g %%" % (100 * level), str(len(ff))]
                for c in ("inf", "1"):
                    for d in ("forward", "backward"):
                        cells.append(spread([r["saved_pct"] for r in g.get(key(d, c), [])]))
                ab = [r["acceleration_binds_pct"] for r in ff]
                cells.append(median(ab) if lim != "velocity" else "-")
                cells.append(median([r["plan_ms"] for r in tg.get(key("forward", "inf"), [])]) if tg else "-")
                bad = sum(1 for d in ("forward", "backward") for c in ("inf", "1")
                          for r in g.get(key(d, c), []) if r["status"] != "optimal")
                cells.append(str(bad))
                t.add(cells)
    return [t]


def tab_profile_jerk(res):
    rows = metrics(res, "profile", "profile_jerk")
    if not rows:
        return []
    r0 = rows[0]
    t = TableWriter("tab_profile_jerk", ["demonstration", "direction", "acc. only [s]", "with jerk [s]", "added [%]",
                                         "rests at kinks", "largest ratio - 1", "plan [s]", "status"],
                    "Jerk limits (profile.jerk_demos): velocity and acceleration limits at %g %% of the path's peaks, "
                    "the jerk limit at %g %% of the nominal path's peak jerk, n = %d, forwards and backwards. "
                    "Acc. only: the reachability plan of the same grid (no jerk limit); added: the jerk limit's cost "
                    "in traversal time; rests at kinks: knots at rest where the path crosses the stabilised LDE's "
                    "kink (formulation 12.8); largest ratio: of |v|/vmax, |a|/amax, |j|/jmax at the planner's dense "
                    "check; plan: wall clock (the machine's load included)."
                    % (100 * r0["level"], 100 * r0["jerk_fraction"], r0["intervals"]),
                    align="llrrrrrrl")
    for r in rows:
        worst = max(r["velocity_ratio"], r["acceleration_ratio"], r["jerk_ratio"])
        t.add([r["demo"], r["direction"], r["t_accel_s"], r["t_jerk_s"], "%.1f" % r["added_pct"],
               "%d" % r["kink_rests"], "%.1e" % (worst - 1.0) if worst > 1 else "0", "%.1f" % r["seconds"],
               r["status"].split(":")[0]])
    return [t]


def findings_profile(res, m, put):
    """The profile experiment's numbers in the text (\\fProf...)."""
    g, tg = profile_groups(res)
    if g is None:
        return
    rows = [r for v in g.values() for r in v]
    for ds, dname in (("LASA", "Lasa"), ("robot3d", "Robot")):
        demos = {r["demo"] for r in rows if dataset_of(r["demo"]) == ds}
        put("fProfDemos" + dname, str(len(demos)))
        for lim, lname in PROFILE_SETS:
            for c, cname in (("inf", "Free"), ("1", "Cap")):
                for level, vname in PROFILE_LEVELS:
                    v = [r["saved_pct"] for r in g.get((ds, lim, level, "forward", c), [])]
                    put("fProf%s%s%s%s" % (lname, cname, vname, dname), "%.1f" % median(v) if v else "n/a")
                    put("fProf%s%s%s%sMin" % (lname, cname, vname, dname), "%.1f" % min(v) if v else "n/a")
                    put("fProf%s%s%s%sMax" % (lname, cname, vname, dname), "%.1f" % max(v) if v else "n/a")
    gap = max((abs(median([r["saved_pct"] for r in g[k]]) -
                   median([r["saved_pct"] for r in g.get(k[:3] + ("backward",) + k[4:], g[k])])))
              for k in g if k[3] == "forward")
    put("fProfFwdBwdGap", "%.1f" % gap)
    put("fProfCases", str(len(rows)))
    bad = [r for r in rows if r["status"] != "optimal"]
    put("fProfNotOptimal", str(len(bad)))
    put("fProfRefinedPlans", str(sum(1 for r in rows if float(r.get("refinements", 0)) > 0)))
    put("fProfInexactWorst", "%.1e" % max(r["max_violation"] - 1.0 for r in bad) if bad else "0")
    acc = [r for r in rows if r["limits"] == "velocity+acceleration"]
    put("fProfConstRatio", median([r["const_ratio_everywhere"] for r in acc]))
    put("fProfConstLambdaAcc", "%.2f" % max(r["lambda_const"] / r["level"] for r in acc))
    for level, vname in PROFILE_LEVELS:
        v = [r["acceleration_binds_pct"] for r in acc if r["level"] == level and r["max_speed"] == float("inf")
             and r["direction"] == "forward"]
        e = [r["acceleration_binds_ends_pct"] for r in acc if r["level"] == level and r["max_speed"] == float("inf")
             and r["direction"] == "forward"]
        put("fProfABind" + vname, "%.0f" % median(v) if v else "n/a")
        put("fProfABindEnds" + vname, "%.0f" % median(e) if e else "n/a")
    if tg:
        for lim, lname in PROFILE_SETS:
            v = [r["plan_ms"] for k, rr in tg.items() if k[1] == lim for r in rr]
            put("fProfPlan" + lname, "%.1f" % median(v))
            put("fProfPlan" + lname + "Pninety", "%.1f" % quantile(v, 0.9))
    chk = metrics(res, "profile", "profile_check") or []
    if chk:
        ok = [r for r in chk if r["status"] == "ok"]
        worst = max(max(r["velocity_ratio"], r["acceleration_ratio"]) for r in ok) if ok else float("nan")
        put("fProfCheckRuns", str(len(chk)))
        put("fProfCheckFailed", str(len(chk) - len(ok)))
        put("fProfCheckOver", str(sum(1 for r in ok if max(r["velocity_ratio"], r["acceleration_ratio"]) > 1 + 1e-6)))
        # The verification (docs/profile.md "Verified plans"): first grids above 1e-6, refined.
        put("fProfCheckFirstOver", str(sum(1 for r in chk if float(r.get("first_worst", "nan")) > 1 + 1e-6)))
        put("fProfCheckSamples", "%d" % round((float(chk[0]["samples"]) - 1) / float(chk[0]["intervals"])))
        put("fProfCheckWorst", "%.1e" % (worst - 1.0) if worst > 1 else "0")
        put("fProfCheckLevel", "%g" % (100 * chk[0]["level"]))
    jerk = metrics(res, "profile", "profile_jerk") or []
    if jerk:
        ok = [r for r in jerk if r["status"] == "optimal"]
        added = [r["added_pct"] for r in ok]
        put("fProfJerkPlans", str(len(jerk)))
        put("fProfJerkOptimal", str(len(ok)))
        put("fProfJerkDemos", str(len({r["demo"] for r in jerk})))
        put("fProfJerkFraction", "%g" % (100 * jerk[0]["jerk_fraction"]))
        put("fProfJerkIntervals", "%d" % jerk[0]["intervals"])
        put("fProfJerkAddedMin", "%.0f" % min(added) if added else "n/a")
        put("fProfJerkAddedMax", "%.0f" % max(added) if added else "n/a")
        put("fProfJerkRestsMin", "%d" % min(r["kink_rests"] for r in ok) if ok else "n/a")
        put("fProfJerkRestsMax", "%d" % max(r["kink_rests"] for r in ok) if ok else "n/a")
        worst = max((max(r["velocity_ratio"], r["acceleration_ratio"], r["jerk_ratio"]) for r in ok), default=float("nan"))
        put("fProfJerkWorst", "%.1e" % (worst - 1.0) if worst > 1 else "0")
        put("fProfJerkSecondsMax", "%.0f" % max(r["seconds"] for r in jerk))
    else:
        for k in ("Plans", "Optimal", "Demos", "Fraction", "Intervals", "AddedMin", "AddedMax", "RestsMin", "RestsMax",
                  "Worst", "SecondsMax"):
            put("fProfJerk" + k, "n/a")


def tab_escape(res):
    rows = metrics(res, "figures", "escape")
    if rows is None:
        return []
    rows = [r for r in rows if r["variant"] == "lde" and r["status"] != "ok"]
    t = TableWriter("tab_escape", ["LDE from", "direction", "escape detected at [s]", "closed form [s]"],
                    "Finite escape of the raw LDE (10), g = 5, y0 = 1 (detected at 10 ranges from [y0, g]).")
    for r in rows:
        t.add([r["y_start"], r["direction"], r["t_end_or_failure"], r["t_escape_closed_form"]])
    return [t]


def tab_runs(res):
    t = TableWriter("tab_runs", ["experiment", "kind", "demonstrations", "run time [s]", "commit", "dirty"],
                    "The runs behind the tables (provenance.json of each results directory).")
    # Every results directory with a provenance.json: the main job's in its order, then any other.
    first = ("figures", "accuracy", "reversibility", "generalisation", "perturbation", "speed", "recovery",
             "recovery_mujoco", "orientation", "profile")
    others = sorted(d for d in os.listdir(res) if d not in first and os.path.isdir(os.path.join(res, d)))
    for exp in first + tuple(others):
        if not exists(res, exp, "provenance.json"):
            continue
        r = load_results(os.path.join(res, exp))
        prov = r.provenance
        n = "-"
        for line in r.notes:
            if line.startswith("demonstrations: "):
                n = line.split(": ")[1].strip()
        kind = r.config["experiment"]["kind"]
        t.add([exp, kind, n, prov.get("run_time_s", float("nan")), prov["git"]["commit"][:10],
               "yes" if prov["git"]["dirty"] else "no"])
    return [t]


def findings(res, out):
    """LaTeX macros with the headline numbers quoted in the paper's text
    (\\newcommand{\\fAccRdmpTwo}{...}); "n/a" where an experiment is missing."""
    from common import fmt
    m = {}

    def put(name, value):
        m[name] = fmt(value, latex=True) if not isinstance(value, str) else value

    acc = metrics(res, "accuracy")
    if acc:
        worst = {}
        for r in acc:
            k = (r["demo"], r["model"], r["direction"])
            worst[k] = max(worst.get(k, 0.0), r["rmse_pct"])
        put("fNumDemos", str(len({k[0] for k in worst})))
        for model, dr, name in [("dmp", "forward", "fAccDmp"), ("rdmp_two", "forward", "fAccRdmpTwo"),
                                ("rdmp_two", "backward", "fAccRdmpTwoBack"), ("sd", "forward", "fAccSd"),
                                ("sd", "backward", "fAccSdBack"), ("dmp_naive", "backward", "fAccNaiveBack"),
                                ("rdmp_single", "backward", "fAccSingleBack"), ("dmp_pair", "backward", "fAccPairBack")]:
            v = [w for k, w in worst.items() if k[1] == model and k[2] == dr]
            put(name, median(v) if v else "n/a")
            put(name + "Pninety", quantile(v, 0.9) if v else "n/a")
    rev = metrics(res, "reversibility")
    if rev:
        for model, name in [("rdmp_two", "fRevRdmpTwo"), ("rdmp_single", "fRevSingle"), ("dmp_pair", "fRevPair"),
                            ("dmp_naive", "fRevNaive"), ("sd", "fRevSd")]:
            for f, suffix in [(0.5, "Half"), (1.0, "Full")]:
                v = [r["retrace_pct"] for r in rev if r["model"] == model and r["fraction"] == f]
                put(name + suffix, median(v) if v else "n/a")
                put(name + suffix + "Pninety", quantile(v, 0.9) if v else "n/a")
    rec = metrics(res, "recovery")
    if rec:
        for model, name in [("rdmp_two", "fRecRdmpTwo"), ("dmp_pair", "fRecPair"), ("dmp_naive", "fRecNaive"),
                            ("sd", "fRecSd"), ("rdmp_single", "fRecSingle")]:
            rr = [r for r in rec if r["model"] == model]
            if not rr:
                continue
            put(name + "Rate", "%.0f\\%%" % (100.0 * sum(r["success"] for r in rr) / len(rr)))
            put(name + "Time", median([r["time_s"] for r in rr if r["success"] == 1]))
        put("fRecTrials", str(len([r for r in rec if r["model"] == rec[0]["model"]])))
    ori = metrics(res, "orientation")
    if ori:
        real = [r for r in ori if dataset_of(r["demo"]) == "ur_pose"] or ori
        gp = os.path.join(res, "orientation", "metrics", "orientation_goals.csv")
        goals = [g for g in read_rows(gp) if g["demo"] in {r["demo"] for r in real}] if os.path.exists(gp) else []
        put("fOriDemos", str(len({r["demo"] for r in real})))
        put("fOriData", "ur\\_pose" if real is not ori else "shipped")
        for model, name in [("pose", "fOriPose"), ("quaternion-dmp", "fOriQdmp")]:
            rr = [r for r in real if r["model"] == model]
            if not rr:
                continue
            put(name + "Rmse", max(r["orient_rmse_deg"] for r in rr))
            put(name + "Max", max(r["orient_max_deg"] for r in rr))
            put(name + "Retrace", median([r["retrace_deg"] for r in rr]))
            put(name + "RetraceMax", max(r["retrace_deg"] for r in rr))
            put(name + "Back", median([r["backward_rmse_deg"] for r in rr]))
            put(name + "BackMax", max(r["backward_rmse_deg"] for r in rr))
            put(name + "BackFailed", str(sum(1 for r in rr if r["backward_rmse_deg"] == float("inf"))))
            v = [g["angle_at_T_deg"] for g in goals if g["model"] == model]
            put(name + "Goal", max(v) if v else "n/a")
    findings_profile(res, m, put)
    names = ["fNumDemos", "fAccDmp", "fAccRdmpTwo", "fAccRdmpTwoBack", "fAccSd", "fAccSdBack", "fAccNaiveBack",
             "fAccSingleBack", "fAccPairBack", "fRecTrials"]
    for base in ["fRevRdmpTwo", "fRevSingle", "fRevPair", "fRevNaive", "fRevSd"]:
        names += [base + s for s in ("Half", "Full", "HalfPninety", "FullPninety")]
    for base in ["fRecRdmpTwo", "fRecPair", "fRecNaive", "fRecSd", "fRecSingle"]:
        names += [base + "Rate", base + "Time"]
    names += ["fOriDemos", "fOriData"]
    for base in ["fOriPose", "fOriQdmp"]:
        names += [base + s for s in ("Rmse", "Max", "Retrace", "RetraceMax", "Back", "BackMax", "BackFailed", "Goal")]
    names += sorted(k for k in m if k.startswith("fProf"))
    for n in names:
        m.setdefault(n, "n/a")
    with open(os.path.join(out, "findings.tex"), "w") as f:
        f.write("%% Generated by analysis/make_tables.py: headline numbers quoted in the text.\n")
        for n in names:
            f.write("\\newcommand{\\%s}{%s}\n" % (n, m[n]))
    print("  wrote findings.tex")


MUJOCO_MACROS = [("dmp_naive", "Naive"), ("dmp_pair", "Pair"), ("rdmp_single", "Single"), ("rdmp_two", "RdmpTwo"),
                 ("sd", "Sd")]


def findings_mujoco(res, out):
    """findings_mujoco.tex (the main job's run, recovery_mujoco) and, if the
    larger run of docs/mujoco.md is present, findings_mujoco_large.tex (tracked;
    the paper prefers it): the MuJoCo insertion's numbers quoted in the text.
    Per variant and strategy the success rate over all retreats
    (\\fMjOpenRdmpTwo, \\fMjCoupledRdmpTwo, ...), the damaged trials (...Damage),
    the median retreat deviation [mm] (...Dev); the trials per cell
    (\\fMjTrials), the cells (\\fMjCells) and the run (\\fMjRun)."""
    from common import fmt
    for exp, suffix in MUJOCO_RUNS:
        rows = metrics(res, exp, "recovery_mujoco")
        if rows is None and suffix:
            continue
        rows = rows or []
        cells = {}
        for r in rows:
            cells.setdefault((r["variant"], r["retreat"], r["model"]), []).append(r)
        m = {"fMjTrials": str(len(next(iter(cells.values())))) if cells else "n/a", "fMjCells": str(len(cells)),
             "fMjRun": exp.replace("_", r"\_") if rows else "n/a"}
        for v, vname in (("open_loop", "Open"), ("coupled", "Coupled")):
            for model, name in MUJOCO_MACROS:
                rr = [r for r in rows if r["variant"] == v and r["model"] == model]
                key = "fMj%s%s" % (vname, name)
                if not rr:
                    for extra in ("", "Damage", "Dev"):
                        m[key + extra] = "n/a"
                    continue
                m[key] = "%.0f\\%%" % (100.0 * sum(r["success"] for r in rr) / len(rr))
                m[key + "Damage"] = str(sum(int(r["damage"]) for r in rr))
                m[key + "Dev"] = fmt(median([r["retreat_dev_mm"] for r in rr]), latex=True)
        name = "findings_mujoco%s.tex" % suffix
        with open(os.path.join(out, name), "w") as f:
            f.write("%% Generated by analysis/make_tables.py from %s: the MuJoCo insertion's numbers in the text.\n" %
                    (exp if rows else "no run"))
            for k in sorted(m):
                f.write("\\newcommand{\\%s}{%s}\n" % (k, m[k]))
        print("  wrote %s" % name)

def main():
    if len(sys.argv) != 3:
        print(__doc__)
        sys.exit(2)
    res, out = sys.argv[1], sys.argv[2]
    load_labels(res)
    md = ["# Results summary", "", "Generated by analysis/make_tables.py from %s." % os.path.abspath(res), ""]
    for f in (tab_accuracy, tab_reversibility, tab_generalisation, tab_perturbation, tab_speed, tab_recovery,
              tab_recovery_mujoco, tab_sweep_rdmp_stiffness, tab_orientation, tab_profile, tab_profile_jerk, tab_escape,
              tab_runs):
        for t in f(res):
            t.write(out)
            md += ["**%s**" % t.caption, "", open(os.path.join(out, t.name + ".md")).read().split("\n\n", 1)[1], ""]
            print("  wrote %s.{tex,md}" % t.name)
    with open(os.path.join(out, "results_summary.md"), "w") as f:
        f.write("\n".join(md))
    print("  wrote results_summary.md")
    findings(res, out)
    findings_mujoco(res, out)


if __name__ == "__main__":
    main()
