"""Timing of the Python binding against the same calls in C++, in one run.

    .venv/bin/python python/bench/bench_python.py [--bench build/bin/revdmp_bench] [--repeats 5] [--json out.json]

Needs REVDMP_DATA_DIR (LASA Angle). Python side: best of --repeats timings
(process CPU time, time.process_time, as Google Benchmark's cpu_time: wall
time on a shared machine includes other jobs), each a loop of many calls, of
  step     System.step(dt) per call, RK4, dt = 1 ms, the 2-DOF N = 50 Angle
           model (Python's loop included: what a control loop pays), and
           System.run(n, dt) per step (the loop in C++);
  rollout  revdmp.rollout of Angle, N = 50, outputs at the demonstration's
           1000 time stamps, RK4 h = 1 ms and CVODE BDF rtol 1e-8;
  learn    revdmp.learn(Angle, basis=50) (least squares).
C++ side: revdmp_bench (Google Benchmark, Release) with a filter selecting
the same operations (BM_RdmpStepRk4/D:2/N:50, BM_RolloutRdmpAngle/integrator:0
and :2, BM_LearnRdmpAngle/ls0_lwr1:0/N:50), run from this script before and
after the Python timings; the table shows the faster C++ figure.
Both sides use the programs' allocator policy (revdmp.retain_freed_memory()).
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

import revdmp

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
FILTER = ("BM_RdmpStepRk4/D:2/N:50$|BM_RolloutRdmpAngle/integrator:(0|2)$|BM_LearnRdmpAngle/ls0_lwr1:0/N:50$")


def best(fn, calls, repeats):
    """Best per-call time [us] over repeats of `calls` calls of fn(count)."""
    out = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn(calls)
        out.append((time.process_time() - t0) / calls * 1e6)
    return min(out), float(np.median(out))


def cpp(bench, repeats):
    r = subprocess.run([bench, f"--benchmark_filter={FILTER}", f"--benchmark_repetitions={repeats}",
                        "--benchmark_report_aggregates_only=false", "--benchmark_format=json"],
                       capture_output=True, text=True, check=True)
    data = json.loads(r.stdout)
    res = {}
    for b in data["benchmarks"]:
        if b.get("run_type") != "iteration":
            continue
        name = b["run_name"] if "run_name" in b else b["name"]
        unit = {"ns": 1e-3, "us": 1.0, "ms": 1e3}[b["time_unit"]]
        res.setdefault(name, []).append(b["cpu_time"] * unit)
    return {k: min(v) for k, v in res.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", default=os.path.join(REPO, "build", "bin", "revdmp_bench"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json")
    a = ap.parse_args()
    data = os.environ.get("REVDMP_DATA_DIR")
    if not data:
        sys.exit("bench_python: set REVDMP_DATA_DIR (LASA Angle)")
    revdmp.retain_freed_memory()

    cpp_before = cpp(a.bench, a.repeats) if os.access(a.bench, os.X_OK) else {}

    demo = revdmp.load_demonstration(os.path.join(data, "lasa", "Angle.mat"))
    model = revdmp.learn(demo, basis=50)
    T = model.duration
    period = int(T / 1e-3)

    sys_ = model.system(integrator="rk4")

    def steps(n):
        step = sys_.step
        done = 0
        while done < n:  # restart at the phase's end, as the C++ fixture does
            k = min(period, n - done)
            sys_.reset()
            for _ in range(k):
                step(0.001)
            done += k

    def runs(n):
        done = 0
        while done < n:
            k = min(period, n - done)
            sys_.reset()
            sys_.run(k, 0.001)
            done += k

    times = demo.t - demo.t[0]

    def rollout_rk4(n):
        for _ in range(n):
            revdmp.rollout(model, 0.001, output_times=times, integrator="rk4", step=0.001)

    def rollout_cvode(n):
        for _ in range(n):
            revdmp.rollout(model, 0.001, output_times=times)

    def learn(n):
        for _ in range(n):
            revdmp.learn(demo, basis=50)

    py = {
        "step": best(steps, 200_000, a.repeats),
        "run": best(runs, 200_000, a.repeats),
        "rollout_rk4": best(rollout_rk4, 200, a.repeats),
        "rollout_cvode": best(rollout_cvode, 50, a.repeats),
        "learn": best(learn, 500, a.repeats),
    }
    cpp_after = cpp(a.bench, a.repeats) if os.access(a.bench, os.X_OK) else {}
    cmin = {k: min(cpp_before.get(k, np.inf), cpp_after.get(k, np.inf)) for k in set(cpp_before) | set(cpp_after)}
    rows = [("step(dt) per call, RK4 1 ms", "step", "BM_RdmpStepRk4/D:2/N:50"),
            ("run(n, dt) per step, RK4 1 ms", "run", "BM_RdmpStepRk4/D:2/N:50"),
            ("rollout Angle, RK4 1 ms", "rollout_rk4", "BM_RolloutRdmpAngle/integrator:2"),
            ("rollout Angle, CVODE BDF", "rollout_cvode", "BM_RolloutRdmpAngle/integrator:0"),
            ("learn Angle, N = 50, ls", "learn", "BM_LearnRdmpAngle/ls0_lwr1:0/N:50")]
    print(f"{'operation':34s} {'Python best':>12s} {'median':>10s} {'C++ best':>10s} {'ratio':>7s}   [us]")
    out = []
    for label, key, cname in rows:
        b, med = py[key]
        c = cmin.get(cname, float("nan"))
        print(f"{label:34s} {b:12.3f} {med:10.3f} {c:10.3f} {b / c:7.3f}")
        out.append(dict(operation=label, python_best_us=b, python_median_us=med, cpp_best_us=c, cpp_benchmark=cname,
                        cpp_before_us=cpp_before.get(cname), cpp_after_us=cpp_after.get(cname)))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
