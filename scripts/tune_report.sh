#!/usr/bin/env bash
# Compares the gain-tuning solvers of `revdmp tune` (Ipopt, NLopt SLSQP, MMA,
# COBYLA) on real demonstrations under two velocity-limit levels and writes
# the report analysis/tune_report.md (raw summaries in results/tune/).
#
# For every file (its first or every demonstration): `revdmp tune --dry-run` gives the
# peak speed per DOF of the default-gain model (dense CVODE rollout, forward
# and reverse); each level sets v_max,j = level * peak_j; each solver then
# tunes alpha_z, m, alpha_y and the time scale lambda (the weights refitted by
# least squares inside) with `--summary`. Every run's exit status, summary
# JSON, log and CPU time (/usr/bin/time) are kept.
#
# usage: scripts/tune_report.sh
# Environment:
#   REVDMP_DATA_DIR     real data (default ../shared/data beside the checkout)
#   REVDMP_BIN          the binary (default build/bin/revdmp; built if missing)
#   TUNE_LEVELS         limit levels (default "0.9 0.7")
#   TUNE_SOLVERS        default "ipopt nlopt-slsqp nlopt-mma nlopt-cobyla"
#   TUNE_LASA           LASA shapes (default: all 30)
#   TUNE_ROBOT          robot3d files (default: all 6)
#   TUNE_DEMOS          first (default: the first demonstration of each file) or
#                       all (every demonstration; runs are named FILE@INDEX)
#   TUNE_JOBS           parallel runs (default 2)
#   TUNE_FREE           free gains (default alpha_z,m,alpha_y,lambda)
#   TUNE_NOTE           a sentence copied into the report (e.g. why a subset)
#   TUNE_RESUME         1: keep results/tune and make only the runs without an
#                       exit status (after an interrupted run, same settings)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$(pwd)"
# shellcheck source=scripts/data_dir.sh
source scripts/data_dir.sh
if [ -z "${REVDMP_DATA_DIR:-}" ] || [ ! -d "$REVDMP_DATA_DIR/lasa" ]; then
  echo "tune_report.sh: the real data was not found; set REVDMP_DATA_DIR" >&2
  exit 2
fi
BIN="${REVDMP_BIN:-$ROOT/build/bin/revdmp}"
if [ ! -x "$BIN" ]; then
  cmake -S "$ROOT" -B "$ROOT/build" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$ROOT/build" -j2 --target revdmp
fi
LEVELS="${TUNE_LEVELS:-0.9 0.7}"
SOLVERS="${TUNE_SOLVERS:-ipopt nlopt-slsqp nlopt-mma nlopt-cobyla}"
LASA="${TUNE_LASA:-$(cd "$REVDMP_DATA_DIR/lasa" && ls ./*.mat | sed 's#^\./##; s#\.mat$##' | tr '\n' ' ')}"
ROBOT="${TUNE_ROBOT:-$(cd "$REVDMP_DATA_DIR/robot3d" && ls ./*.mat | sed 's#^\./##; s#\.mat$##' | tr '\n' ' ')}"
JOBS="${TUNE_JOBS:-2}"
DEMOS="${TUNE_DEMOS:-first}"
case "$DEMOS" in first|all) ;; *) echo "tune_report.sh: TUNE_DEMOS must be first or all, not '$DEMOS'" >&2; exit 2 ;; esac
FREE="${TUNE_FREE:-alpha_z,m,alpha_y,lambda}"
OUT="$ROOT/results/tune"
RESUME="${TUNE_RESUME:-0}"
if [ "$RESUME" = 1 ] && [ -f "$OUT/meta.txt" ]; then
  echo "tune_report.sh: resuming $OUT" >&2
else
  RESUME=0
  rm -rf "$OUT"
fi
mkdir -p "$OUT"

# name|file|extra flags (robot3d: jumps re-timed, 100 Hz for the two Cshape
# files without dt, as in the real-data tests)
targets=()
# add_targets NAME FILE EXTRA: the file's first demonstration, or each of them
# (the count from the CLI's own out-of-range message).
add_targets() {
  if [ "$DEMOS" = first ]; then targets+=("$1|$2|$3"); return; fi
  local n
  # shellcheck disable=SC2086
  n=$({ "$BIN" tune "$2" $3 -o "$OUT/count.unused.json" --vmax 1 --index 1000000 --dry-run 2>&1 || true; } |
      sed -n 's/.*(it holds \([0-9][0-9]*\):.*/\1/p')
  if [ -z "$n" ]; then echo "tune_report.sh: could not count the demonstrations of $2" >&2; exit 1; fi
  for ((i = 0; i < n; i++)); do targets+=("$1@$i|$2|$3 --index $i"); done
}
for s in $LASA; do add_targets "lasa_$s" "$REVDMP_DATA_DIR/lasa/$s.mat" ""; done
for s in $ROBOT; do add_targets "robot3d_$s" "$REVDMP_DATA_DIR/robot3d/$s.mat" "--glitches repair --rate 100"; done

echo "tune_report.sh: load average at the start: $(cut -d' ' -f1-3 /proc/loadavg); $(nproc) cores; $JOBS parallel runs" >&2
if [ "$RESUME" = 1 ]; then
  # The settings must be those of the interrupted run.
  for key in levels solvers free demos; do
    case $key in levels) v=$LEVELS ;; solvers) v=$SOLVERS ;; free) v=$FREE ;; demos) v=$DEMOS ;; esac
    if [ "$(sed -n "s/^$key //p" "$OUT/meta.txt")" != "$v" ]; then
      echo "tune_report.sh: cannot resume: $key differs from the interrupted run's" >&2; exit 2
    fi
  done
  grep -v '^finished \|^load_average_end ' "$OUT/meta.txt" > "$OUT/meta.txt.tmp"
  echo "resumed $(date -u +%Y-%m-%dT%H:%M:%SZ)" >> "$OUT/meta.txt.tmp"
  mv "$OUT/meta.txt.tmp" "$OUT/meta.txt"
else
{
  echo "started $(date -u +%Y-%m-%dT%H:%M:%SZ)"
  echo "load_average_start $(cut -d' ' -f1-3 /proc/loadavg)"
  echo "cores $(nproc)"
  echo "jobs $JOBS"
  echo "demos $DEMOS"
  echo "levels $LEVELS"
  echo "solvers $SOLVERS"
  echo "free $FREE"
  echo "note ${TUNE_NOTE:-}"
  echo "commit $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo unknown)"
} > "$OUT/meta.txt"
fi

# 1. Default-gain peak speeds.
commands="$OUT/commands.txt"
: > "$commands"
for t in "${targets[@]}"; do
  IFS='|' read -r name file extra <<< "$t"
  dofs=$(case "$name" in robot3d_*) echo 1,1,1 ;; *) echo 1,1 ;; esac)
  # shellcheck disable=SC2086
  [ "$RESUME" = 1 ] && [ -f "$OUT/$name.dry.json" ] ||
  "$BIN" tune "$file" -o "$OUT/$name.unused.json" --vmax "$dofs" $extra --dry-run --summary "$OUT/$name.dry.json" \
    > "$OUT/$name.dry.log" 2>&1 || { echo "tune_report.sh: dry run failed for $name:" >&2; cat "$OUT/$name.dry.log" >&2; exit 1; }
  for level in $LEVELS; do
    vmax=$(/usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(','.join('%.9g' % ($level * v) for v in d['initial_peak_speed']))" "$OUT/$name.dry.json")
    for solver in $SOLVERS; do
      run="$name.$level.$solver"
      [ "$RESUME" = 1 ] && [ -f "$OUT/$run.rc" ] && continue
      echo "cd '$OUT' && /usr/bin/time -f '%U %S' -o '$run.cpu' '$BIN' tune '$file' $extra -o '$run.model.json' --vmax $vmax --free $FREE --solver $solver --summary '$run.summary.json' > '$run.log' 2>&1; echo \$? > '$run.rc'" >> "$commands"
    done
  done
done

# 2. The runs.
echo "tune_report.sh: $(wc -l < "$commands") runs" >&2
tr '\n' '\0' < "$commands" | xargs -0 -P "$JOBS" -n 1 sh -c 'eval "$1"' run
echo "finished $(date -u +%Y-%m-%dT%H:%M:%SZ)" >> "$OUT/meta.txt"
echo "load_average_end $(cut -d' ' -f1-3 /proc/loadavg)" >> "$OUT/meta.txt"

# 3. The report.
# shellcheck source=scripts/python_env.sh
source "$ROOT/scripts/python_env.sh"
revdmp_python_env "$ROOT/build"   # PY: .venv/bin/python with revdmp (the report's statistics)
"$PY" "$ROOT/analysis/tune_report.py" "$OUT" "$ROOT/analysis/tune_report.md"
echo "tune_report.sh: wrote analysis/tune_report.md" >&2
