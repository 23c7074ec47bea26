#!/usr/bin/env bash
# Builds revdmp in Release, runs the Google Benchmark suite (bench/), the
# work-precision program and the streamed-rollout memory measurement, and
# writes the report (Markdown table, scaling plots, work-precision diagram,
# memory plot; PDF and PNG) into results/bench/, and the paper's copy (the
# targets table bench_targets.tex, the machine line bench_machine.tex and
# fig_bench_*.pdf/.png) into paper/generated/ (tracked: the paper's Speed
# section shows the last run made with this script).
#
# usage: scripts/bench.sh [extra Google Benchmark arguments]
#   e.g. scripts/bench.sh --benchmark_filter='BM_RdmpStep.*'
#
# Environment:
#   REVDMP_DATA_DIR         real data (lasa/*.mat); default ../shared/data from
#                           the project root if it exists. Without it the
#                           benchmarks on LASA data (Angle, sweep) are skipped
#                           and the work-precision diagram is not made.
#   REVDMP_BENCH_BUILD_DIR  default build-bench/ in the project
#   REVDMP_BENCH_REPS       repetitions per benchmark (default 5; medians are reported)
#   REVDMP_BENCH_MIN_TIME   minimum seconds per repetition (default 0.2)
#   REVDMP_BENCH_SKIP_EXTRA set to 1 to skip work-precision and memory runs
#   REVDMP_BENCH_PROCESSES  fresh processes that repeat the step and learning
#                           targets (default 3; 0: none)
#
# Installs with apt-get (Debian 12, as root) what is missing: Google
# Benchmark (libbenchmark-dev), and numpy + matplotlib for Debian's own
# /usr/bin/python3. The report runs with the repository's .venv/bin/python
# (on /usr/bin/python3, not the first python3 on PATH), which gets the
# revdmp package of the bench build (scripts/python_env.sh).
#
# The machine is shared: timing noise is real. Every benchmark is repeated
# and the median taken; the load average at the start is in the report.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$(pwd)"
# shellcheck source=scripts/data_dir.sh
source scripts/data_dir.sh

BUILD="${REVDMP_BENCH_BUILD_DIR:-$ROOT/build-bench}"
REPS="${REVDMP_BENCH_REPS:-5}"
MIN_TIME="${REVDMP_BENCH_MIN_TIME:-0.2}"
OUT="$ROOT/results/bench"

need_apt=()
if [ ! -e /usr/include/benchmark/benchmark.h ]; then need_apt+=(libbenchmark-dev); fi
if ! /usr/bin/python3 -c 'import numpy, matplotlib' 2>/dev/null; then need_apt+=(python3-numpy python3-matplotlib); fi
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "bench.sh: installing ${need_apt[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q >/dev/null
  apt-get install -y -q "${need_apt[@]}" >/dev/null
fi

cmake -S "$ROOT" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DREVDMP_BUILD_BENCH=ON >/dev/null
cmake --build "$BUILD" -j"$(nproc)" --target revdmp_bench revdmp_bench_fit revdmp_work_precision revdmp_stream_memory
mkdir -p "$OUT"
rm -f "$OUT"/targets_*.json "$OUT"/calibration_*.json

echo "bench.sh: load average before the run: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
# The machine's speed before and after the suite (bench/bench_calibration.cpp:
# a chain of dependent multiply-adds, page faults); the report prints both.
calibrate() {
  "$BUILD/bin/revdmp_bench" --benchmark_filter='^BM_Calibration' \
    --benchmark_out="$OUT/$1" --benchmark_out_format=json \
    --benchmark_repetitions="$REPS" --benchmark_min_time="$MIN_TIME" \
    --benchmark_display_aggregates_only=true >/dev/null
}
calibrate calibration_start.json
"$BUILD/bin/revdmp_bench" \
  --benchmark_out="$OUT/bench.json" --benchmark_out_format=json \
  --benchmark_repetitions="$REPS" --benchmark_min_time="$MIN_TIME" \
  --benchmark_display_aggregates_only=true "$@"
# The per-step and learning targets again in fresh processes: a process's
# speed on this virtual machine depends on where its memory landed (the same
# binary, back to back: learning 103-107 us in some processes, 136-147 us in
# others, the clock unchanged), so one process is not enough to call a
# target met. The report judges on the slowest process.
for i in $(seq "${REVDMP_BENCH_PROCESSES:-3}"); do
  "$BUILD/bin/revdmp_bench" \
    --benchmark_filter='^BM_RdmpStepRk4/D:(2|7)/N:50$|^BM_RdmpStepRk4Angle$|^BM_LearnRdmpAngle/ls0_lwr1:0/N:50$' \
    --benchmark_out="$OUT/targets_$i.json" --benchmark_out_format=json \
    --benchmark_repetitions="$REPS" --benchmark_min_time="$MIN_TIME" \
    --benchmark_display_aggregates_only=true >/dev/null
done
calibrate calibration_end.json

if [ "${REVDMP_BENCH_SKIP_EXTRA:-0}" != 1 ]; then
  if [ -n "${REVDMP_DATA_DIR:-}" ] && [ -f "$REVDMP_DATA_DIR/lasa/Angle.mat" ]; then
    "$BUILD/bin/revdmp_work_precision" "$OUT/work_precision.csv"
  else
    echo "bench.sh: REVDMP_DATA_DIR/lasa/Angle.mat not found: no work-precision diagram" >&2
  fi
  "$BUILD/bin/revdmp_stream_memory" --out "$OUT/stream_memory.csv"
  # The solvers: Ceres fitting (seconds per fit) and gain tuning with Ipopt
  # and NLopt, one solve per repetition.
  "$BUILD/bin/revdmp_bench_fit" --benchmark_out="$OUT/bench_fit.json" --benchmark_out_format=json \
    --benchmark_display_aggregates_only=true
fi

# shellcheck source=scripts/python_env.sh
source scripts/python_env.sh
revdmp_python_env "$BUILD"
"$PY" analysis/bench_report.py "$OUT/bench.json" --out "$OUT/" --paper "$ROOT/paper/generated"
echo "bench.sh: report in $OUT/bench_table.md; targets table and plots for the paper in paper/generated/" >&2
