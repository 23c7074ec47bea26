#!/usr/bin/env bash
# The fitting comparison analysis/fit_report.md: lwr, ls, ceres-target and
# ceres-trajectory at N = 10, 20, 50 on every LASA shape (all 7
# demonstrations, one model each, plus one model for all 7) and on every
# robot3d file, evaluated with CVODE (rtol 1e-8); then the ceres-trajectory
# fitting-time benchmark (bench/bench_fit.cpp).
#
#   scripts/fit_report.sh
#
# Environment (the defaults are the full report; every setting used is
# written into the report):
#   REVDMP_DATA_DIR  data root with lasa/ and robot3d/ (default ../shared/data)
#   REVDMP_BUILD_DIR build directory (default build/; revdmp and
#                    revdmp_bench_fit are built there if missing)
#   JOBS             fits in parallel (default: all cores)
#   LASA_DEMOS       LASA demonstrations with a model each: all (default),
#                    indices i,j,... or a range i-j; several selections
#                    separated by spaces ("0-2 3-6") run as separate stages
#   ROBOT_DEMOS      robot3d demonstrations per file, same syntax, several
#                    selections as separate stages too (default all)
#   MULTI_METHODS    methods of the one-model-per-shape fits (default
#                    ls,ceres-target,ceres-trajectory)
#   FIT_ITERATIONS   Ceres iteration limit per stage (default: CeresFitOptions'
#                    100)
#   OUT              intermediate CSVs (default results/fit_report/)
#   FIT_REPORT_SKIP_BENCH=1  keep the benchmark JSON already in OUT
# A stage whose CSV is already in OUT (from an interrupted run with the same
# settings) is not rerun; delete OUT to start afresh.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
# shellcheck source=scripts/data_dir.sh
source scripts/data_dir.sh
BUILD=${REVDMP_BUILD_DIR:-$ROOT/build}
JOBS=${JOBS:-$(nproc)}
ROBOT_DEMOS=${ROBOT_DEMOS:-all}
OUT=${OUT:-$ROOT/results/fit_report}
# shellcheck source=scripts/python_env.sh
source scripts/python_env.sh   # revdmp_python_env: PY = .venv/bin/python with revdmp (the report's statistics)
T0=$(date +%s)
log() { printf '[fit_report %5ds] %s\n' $(( $(date +%s) - T0 )) "$*" >&2; }

if [ -z "${REVDMP_DATA_DIR:-}" ] || [ ! -d "$REVDMP_DATA_DIR/lasa" ] || [ ! -d "$REVDMP_DATA_DIR/robot3d" ]; then
  echo "fit_report.sh: error: REVDMP_DATA_DIR must name the data root with lasa/ and robot3d/ (got '${REVDMP_DATA_DIR:-}')" >&2
  exit 2
fi
if [ ! -x "$BUILD/bin/revdmp" ] || { [ "${FIT_REPORT_SKIP_BENCH:-0}" != 1 ] && [ ! -x "$BUILD/bin/revdmp_bench_fit" ]; }; then
  cmake -S "$ROOT" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$BUILD" -j"$JOBS" --target revdmp revdmp_bench_fit
fi
revdmp_python_env "$BUILD"
mkdir -p "$OUT"
BIN=$BUILD/bin/revdmp
LASA_DEMOS=${LASA_DEMOS:-all}
MULTI_METHODS=${MULTI_METHODS:-ls,ceres-target,ceres-trajectory}
CERES=()
if [ -n "${FIT_ITERATIONS:-}" ]; then CERES+=(--fit-iterations "$FIT_ITERATIONS"); fi
# Settings every stage in OUT must share (the demonstration selections are
# in the stage names instead).
COMMON="MULTI_METHODS=$MULTI_METHODS FIT_ITERATIONS=${FIT_ITERATIONS:-100} JOBS=$JOBS"
if [ -f "$OUT/settings.txt" ] && [ "$(cat "$OUT/settings.txt")" != "$COMMON" ]; then
  echo "fit_report.sh: error: $OUT holds a run with other settings ($(cat "$OUT/settings.txt")); delete it or set OUT" >&2
  exit 2
fi
echo "$COMMON" > "$OUT/settings.txt"

# stage NAME ARGS...: one fit-report run into $OUT/NAME.csv, timed, skipped if done.
stage() {
  local name=$1; shift
  if [ -f "$OUT/$name.csv" ]; then log "$name: kept from an earlier run"; return; fi
  log "$name: $*"
  local t; t=$(date +%s)
  "$BIN" fit-report "$@" -o "$OUT/$name.csv" --basis 10,20,50 --jobs "$JOBS" "${CERES[@]}"
  echo "$name: $(( $(date +%s) - t )) s wall with --jobs $JOBS, binary $BIN (built $(date -u -r "$BIN" +%Y-%m-%dT%H:%M:%SZ)); revdmp fit-report $*" > "$OUT/$name.time"
}

# The two Cshape files have no dt: 100 Hz (as the tests assume); the
# recordings have gaps (jumps): re-timed (--glitches repair).
for sel in $ROBOT_DEMOS; do
  stage "robot3d_$sel" "$REVDMP_DATA_DIR"/robot3d/*.mat --demos "$sel" --rate 100 --glitches repair
done
for sel in $LASA_DEMOS; do
  stage "lasa_single_$sel" "$REVDMP_DATA_DIR"/lasa/*.mat --demos "$sel"
done
stage lasa_multi "$REVDMP_DATA_DIR"/lasa/*.mat --demos all --multi --no-single --methods "$MULTI_METHODS"

if [ "${FIT_REPORT_SKIP_BENCH:-0}" != 1 ] || [ ! -f "$OUT/bench_fit.json" ]; then
  log "benchmark: ceres-trajectory, 3 DOF, N = 50"
  "$BUILD/bin/revdmp_bench_fit" --benchmark_out="$OUT/bench_fit.json" --benchmark_out_format=json \
    --benchmark_report_aggregates_only=true
fi

{
  echo "report assembled $(date -u +%Y-%m-%dT%H:%M:%SZ) at commit $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- src solvers experiments cli || echo ' (with uncommitted changes to the library or the CLI)'); the stages below may have run earlier (kept CSVs)"
  echo "host: $(nproc) CPUs (shared), load average at the end: $(cut -d' ' -f1-3 /proc/loadavg)"
  lasa="" robot=""
  for sel in $LASA_DEMOS; do lasa="$lasa${lasa:+,}$sel"; done
  for sel in $ROBOT_DEMOS; do robot="$robot${robot:+,}$sel"; done
  echo "settings: LASA_DEMOS=$lasa ROBOT_DEMOS=$robot $COMMON"
  for sel in $ROBOT_DEMOS; do cat "$OUT/robot3d_$sel.time"; done
  for sel in $LASA_DEMOS; do cat "$OUT/lasa_single_$sel.time"; done
  cat "$OUT"/lasa_multi.time
} > "$OUT/meta.txt"
LASA_CSV=() ROBOT_CSV=()
for sel in $LASA_DEMOS; do LASA_CSV+=("$OUT/lasa_single_$sel.csv"); done
for sel in $ROBOT_DEMOS; do ROBOT_CSV+=("$OUT/robot3d_$sel.csv"); done
"$PY" analysis/fit_report.py --lasa "${LASA_CSV[@]}" "$OUT/lasa_multi.csv" --robot "${ROBOT_CSV[@]}" --bench "$OUT/bench_fit.json" \
  --meta "$OUT/meta.txt" -o analysis/fit_report.md
log "wrote analysis/fit_report.md"
