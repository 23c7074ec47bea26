#!/usr/bin/env bash
# Traversal time of the fastest speed profile (`revdmp profile`) against the
# constant lambda of `revdmp tune` on every LASA shape and robot3d file
# (first demonstration each), velocity limits at 90 / 70 / 50 % of each DOF's
# peak speed on the nominal path, forwards and backwards, with lambda free and
# capped at 1 (never faster than demonstrated). Writes
# results/profile/profile_table.csv and results/profile/profile_table.md
# (docs/profile.md quotes it), and the figure of one profile
# (results/profile/fig_profile.png, analysis/profile_figure.py).
#
# usage: scripts/profile_report.sh
# Environment:
#   REVDMP_DATA_DIR   real data (default ../shared/data beside the checkout)
#   REVDMP_BIN        the binary (default build/bin/revdmp)
#   PROFILE_LEVELS    default "90 70 50" (percent)
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=scripts/data_dir.sh
source scripts/data_dir.sh
if [ -z "${REVDMP_DATA_DIR:-}" ] || [ ! -d "$REVDMP_DATA_DIR/lasa" ]; then
  echo "profile_report.sh: the real data was not found; set REVDMP_DATA_DIR" >&2
  exit 2
fi
BIN="${REVDMP_BIN:-build/bin/revdmp}"
[ -x "$BIN" ] || { echo "profile_report.sh: $BIN not found (build the revdmp target)" >&2; exit 2; }
OUT=results/profile
mkdir -p "$OUT"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
export BIN WORK OUT REVDMP_DATA_DIR PROFILE_LEVELS="${PROFILE_LEVELS:-90 70 50}"
/usr/bin/python3 - <<'PY'
import csv, glob, os, re, statistics, subprocess, sys
BIN, WORK, OUT, DATA = os.environ["BIN"], os.environ["WORK"], os.environ["OUT"], os.environ["REVDMP_DATA_DIR"]
levels = os.environ["PROFILE_LEVELS"].split()
files = sorted(glob.glob(f"{DATA}/lasa/*.mat")) + sorted(glob.glob(f"{DATA}/robot3d/*.mat"))
def run(args):
    r = subprocess.run([BIN] + args, capture_output=True, text=True)
    return r.returncode, r.stdout + r.stderr
rows = []
for f in files:
    name = os.path.splitext(os.path.basename(f))[0]
    model = f"{WORK}/{name}.json"
    # The robot3d Cshape files have no dt: 100 Hz, as experiments/configs.
    # robot3d: glitches repaired as in experiments/configs.
    code, out = run(["learn", f, "-o", model] + (["--rate", "100"] if "Cshape" in name else [])
                    + (["--glitches", "repair"] if "/robot3d/" in f else []))
    if code != 0:
        print(f"{name}: learn failed: {out.strip()}", file=sys.stderr); continue
    for level in levels:
        for direction in ("forward", "backward"):
            rec = {"demo": name, "set": "lasa" if "/lasa/" in f else "robot3d", "level_pct": level, "direction": direction}
            for cap, tag in (("", "free"), ("1", "capped")):
                args = ["profile", model, "-o", f"{WORK}/p.json", "--vmax", f"{level}%", "--direction", direction]
                if cap: args += ["--max-speed", cap]
                code, out = run(args)
                if code != 0:
                    rec[f"status_{tag}"] = f"exit {code}"; continue
                t = float(re.search(r"traversal time ([0-9.eE+-]+) s", out).group(1))
                m = re.search(r"constant lambda = ([0-9.eE+-]+) .*?: ([0-9.eE+-]+) s; time saved ([0-9.eE+-]+) %", out)
                ms = float(re.search(r"planned in ([0-9.]+) ms", out).group(1))
                rec.update({"nominal_s": re.search(r"lambda = 1: ([0-9.eE+-]+) s", out).group(1),
                            "lambda_const": m.group(1), "t_const_s": m.group(2),
                            f"t_{tag}_s": f"{t:.6g}", f"saved_{tag}_pct": m.group(3), f"plan_{tag}_ms": f"{ms:.2f}",
                            f"status_{tag}": re.search(r"grid points, (\w+)", out).group(1)})
            rows.append(rec)
    print(f"{name} done", file=sys.stderr)
keys = ["demo", "set", "level_pct", "direction", "nominal_s", "lambda_const", "t_const_s", "t_free_s", "saved_free_pct",
        "t_capped_s", "saved_capped_pct", "plan_free_ms", "plan_capped_ms", "status_free", "status_capped"]
with open(f"{OUT}/profile_table.csv", "w", newline="") as fh:
    w = csv.DictWriter(fh, fieldnames=keys); w.writeheader()
    for r in rows: w.writerow({k: r.get(k, "") for k in keys})
with open(f"{OUT}/profile_table.md", "w") as fh:
    fh.write("| data | level | direction | n | time saved, lambda free (median [min, max]) | time saved, lambda <= 1 (median [min, max]) | plan ms (median) |\n|---|---|---|---|---|---|---|\n")
    for s in ("lasa", "robot3d"):
        for level in levels:
            for d in ("forward", "backward"):
                sel = [r for r in rows if r["set"] == s and r["level_pct"] == level and r["direction"] == d and "saved_free_pct" in r and "saved_capped_pct" in r]
                if not sel: continue
                a = [float(r["saved_free_pct"]) for r in sel]; b = [float(r["saved_capped_pct"]) for r in sel]
                p = [float(r["plan_free_ms"]) for r in sel]
                fh.write(f"| {s} | {level} % | {d} | {len(sel)} | {statistics.median(a):.1f} [{min(a):.1f}, {max(a):.1f}] | "
                         f"{statistics.median(b):.1f} [{min(b):.1f}, {max(b):.1f}] | {statistics.median(p):.1f} |\n")
    bad = [r for r in rows if r.get("status_free") != "optimal" or r.get("status_capped") != "optimal"]
    fh.write(f"\n{len(rows)} rows; {len(bad)} not optimal: " + ", ".join(f"{r['demo']} {r['level_pct']} % {r['direction']} ({r.get('status_free')}/{r.get('status_capped')})" for r in bad) + "\n")
print(open(f"{OUT}/profile_table.md").read())
PY
# The figure of one profile: Angle (LASA), velocity limits at 70 %, acceleration
# limits at 50 % of the path's peaks (docs/profile.md, paper Fig. profile).
"$BIN" learn "$REVDMP_DATA_DIR/lasa/Angle.mat" -o "$WORK/angle.json" > /dev/null
"$BIN" profile "$WORK/angle.json" -o "$WORK/angle_profile.json" --vmax 70% --amax 50% > "$OUT/angle_profile.txt"
"$BIN" rollout "$WORK/angle.json" --speed-profile "$WORK/angle_profile.json" -o "$WORK/angle_traj.csv" --dt 0.001 > /dev/null
/usr/bin/python3 analysis/profile_figure.py "$WORK/angle_profile.json" "$WORK/angle_traj.csv" "$OUT"
echo "profile_report.sh: $OUT/fig_profile.png"
