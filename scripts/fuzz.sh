#!/usr/bin/env bash
# Fuzzes revdmp's parsers with libFuzzer (+ ASan + UBSan):
#   csv             LoadCsv (demonstration CSV), with and without a rate
#   mat             CountDemonstrations + LoadMat (MAT-files), index 0..2, rate 0/100
#   model_json      ModelFromJson, round trip, MakeSystem + Derivatives
#   speed_schedule  SpeedSchedule::Parse, round trip through ToString
#   experiment_config  ParseExperimentConfig (experiment/sweep TOML), resolved
#                   TOML round trip, every point resolvable
# (the properties are in fuzz/fuzz_checks.hpp).
#
# usage: scripts/fuzz.sh [SECONDS_PER_TARGET]        (default 60)
#
# Installs clang and libFuzzer with apt-get if they are missing (Debian 12, as
# root), builds fuzz/ into build-fuzz/, replays the kept regression inputs
# (tests/fuzz_regressions/) and the real MAT-files, fuzzes each target for the
# given time and prints per target the number of executions and the coverage.
# Exits non-zero if any target crashed, leaked, hung, ran out of memory or
# broke a property, printing the path of the input that did it.
#
# Environment:
#   REVDMP_DATA_DIR       real data (LASA, robot3d); default ../shared/data from
#                         the project root if it exists. Its MAT-files are seeds
#                         (as shrunk copies) and replayed whole; they are only
#                         ever copied into the work directory, never into the
#                         project.
#   REVDMP_FUZZ_WORKDIR   corpora, logs and crash files; default
#                         ${TMPDIR:-/tmp}/revdmp-fuzz (kept between runs, so
#                         the corpora grow; must be outside the project)
#   REVDMP_FUZZ_TARGETS   default "csv mat model_json speed_schedule experiment_config"
#   REVDMP_FUZZ_JOBS      targets fuzzed at the same time; default min(2, nproc)
#   REVDMP_FUZZ_BUILD_DIR default build-fuzz/ in the project
#   REVDMP_FUZZ_SEED      libFuzzer's -seed (default 1, so that the test
#                         command's fuzz stage repeats the same mutations up to
#                         timing and a green run stays green; 0 = random, for
#                         exploratory runs)
#   REVDMP_FUZZ_RUNS      1 (default): at most RUNS_OF executions per target
#                         (see below; deterministic with the fixed seed); 0: only
#                         the time limit
#   REVDMP_FUZZ_TIMEOUT   seconds one input may take before it counts as a hang
#                         (default 10; 60 for mat)
set -euo pipefail

SECONDS_PER_TARGET=${1:-60}
if ! [[ "$SECONDS_PER_TARGET" =~ ^[0-9]+$ ]] || [ "$SECONDS_PER_TARGET" -lt 1 ]; then
  echo "usage: $0 [SECONDS_PER_TARGET]   (a positive integer; default 60)" >&2
  exit 2
fi

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${REVDMP_FUZZ_BUILD_DIR:-$ROOT/build-fuzz}
WORK=${REVDMP_FUZZ_WORKDIR:-${TMPDIR:-/tmp}/revdmp-fuzz}
TARGETS=${REVDMP_FUZZ_TARGETS:-"csv mat model_json speed_schedule experiment_config"}
NPROC=$(nproc 2>/dev/null || echo 1)
JOBS=${REVDMP_FUZZ_JOBS:-$(( NPROC < 2 ? 1 : 2 ))}
UNIT_TIMEOUT=${REVDMP_FUZZ_TIMEOUT:-10}
if [ -z "${REVDMP_DATA_DIR:-}" ] && [ -d "$ROOT/../shared/data" ]; then
  REVDMP_DATA_DIR=$(cd "$ROOT/../shared/data" && pwd)
fi
DATA=${REVDMP_DATA_DIR:-}

mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)
case "$WORK/" in
  "$ROOT"/*) echo "fuzz.sh: REVDMP_FUZZ_WORKDIR ($WORK) must be outside the project" \
                  "(it holds copies of the licensed real data)" >&2; exit 2 ;;
esac

log() { printf '== fuzz: %s\n' "$*"; }

# ------------------------------------------------------------- toolchain ---
# clang++-14 (Debian 12's clang-14 package, installed by scripts/setup.sh),
# else an unversioned clang++.
FUZZ_CXX=clang++-14; FUZZ_CC=clang-14
command -v "$FUZZ_CXX" >/dev/null 2>&1 || { FUZZ_CXX=clang++; FUZZ_CC=clang; }
have_libfuzzer() {
  command -v "$FUZZ_CXX" >/dev/null 2>&1 || return 1
  local d; d=$(mktemp -d)
  printf 'extern "C" int LLVMFuzzerTestOneInput(const unsigned char*, unsigned long) { return 0; }\n' > "$d/t.cpp"
  "$FUZZ_CXX" -fsanitize=fuzzer,address,undefined "$d/t.cpp" -o "$d/t" >/dev/null 2>&1
  local rc=$?
  rm -rf "$d"
  return $rc
}

if ! have_libfuzzer; then
  log "clang / libFuzzer not found: installing clang-14 libclang-rt-14-dev"
  if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "fuzz.sh: need clang-14 and libclang-rt-14-dev (scripts/setup.sh, or apt-get install -y clang-14 libclang-rt-14-dev as root)" >&2
    exit 2
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y --no-install-recommends clang-14 libclang-rt-14-dev ||
    { apt-get update && apt-get install -y --no-install-recommends clang-14 libclang-rt-14-dev; }
  FUZZ_CXX=clang++-14; FUZZ_CC=clang-14
  have_libfuzzer || { echo "fuzz.sh: clang++ -fsanitize=fuzzer still does not link" >&2; exit 2; }
fi

# ----------------------------------------------------------------- build ---
log "building the fuzz targets in $BUILD"
if [ ! -f "$BUILD/CMakeCache.txt" ]; then
  CC=$FUZZ_CC CXX=$FUZZ_CXX cmake -S "$ROOT/fuzz" -B "$BUILD" >"$WORK/cmake-configure.log" 2>&1 ||
    { cat "$WORK/cmake-configure.log" >&2; echo "fuzz.sh: cmake configure failed" >&2; exit 2; }
fi
cmake --build "$BUILD" -j2 >"$WORK/cmake-build.log" 2>&1 ||
  { tail -50 "$WORK/cmake-build.log" >&2; echo "fuzz.sh: build failed (full log: $WORK/cmake-build.log)" >&2; exit 2; }
BIN=$BUILD/bin

# libFuzzer seed of round r (a round repeats a run after a known matio timeout).
fuzz_seed() {
  local base=${REVDMP_FUZZ_SEED:-1}
  if [ "$base" = 0 ]; then echo 0; else echo $((base + $1 - 1)); fi
}

# ----------------------------------------------------------------- seeds ---
SEEDS=$WORK/seeds
rm -rf "$SEEDS"
mkdir -p "$SEEDS"/{csv,mat,model_json,speed_schedule,experiment_config} "$WORK/replay/mat"
cp "$ROOT"/fuzz/corpus/csv/* "$ROOT"/data/*.csv "$SEEDS/csv/"
cp "$ROOT"/fuzz/corpus/speed_schedule/* "$SEEDS/speed_schedule/"
cp "$ROOT"/fuzz/corpus/experiment_config/* "$ROOT"/experiments/configs/*.toml "$SEEDS/experiment_config/"
cp "$ROOT"/fuzz/corpus/mat/* "$SEEDS/mat/"
"$BIN/gen_mat_seeds" "$SEEDS/mat" >/dev/null
for csv in "$ROOT"/data/*.csv; do
  mkdir -p "$WORK/tmp-models"
  "$BIN/gen_model_seeds" "$csv" "$WORK/tmp-models" 125 >/dev/null ||
    log "warning: could not learn seed models from $csv"
  for m in "$WORK"/tmp-models/*.json; do [ -f "$m" ] || continue; mv "$m" "$SEEDS/model_json/$(basename "$csv" .csv)-$(basename "$m")"; done
done
rmdir "$WORK/tmp-models"
REAL_MATS=()
if [ -n "$DATA" ] && [ -d "$DATA" ]; then
  while IFS= read -r -d '' f; do REAL_MATS+=("$f"); done < <(find "$DATA" -name '*.mat' -type f -print0 | sort -z)
fi
if [ ${#REAL_MATS[@]} -gt 0 ]; then
  # Whole files are replayed once (too large to fuzz quickly); small copies
  # with the same variables, classes and fields are fuzzing seeds.
  for f in "${REAL_MATS[@]}"; do
    name=$(basename "$(dirname "$f")")-$(basename "$f")
    cp "$f" "$WORK/replay/mat/$name"
    chmod u+w "$WORK/replay/mat/$name"
    "$BIN/gen_mat_seeds" --shrink "$f" "$SEEDS/mat/shrunk-$name" >/dev/null ||
      log "warning: could not shrink $f"
  done
  log "MAT seeds: ${#REAL_MATS[@]} real files from $DATA (shrunk copies in $SEEDS/mat)"
else
  log "warning: REVDMP_DATA_DIR not set / not found: MAT seeds are synthetic only"
fi

declare -A MAX_LEN=([csv]=4096 [mat]=32768 [model_json]=8192 [speed_schedule]=1024 [experiment_config]=4096)
# Per-input time limit (a hang), and the largest malloc that succeeds
# (ASAN max_allocation_size_mb; larger ones return NULL, as on a machine with
# that memory limit). matio 1.5.23 mallocs the sizes a MAT-file declares
# before it finds the data missing (tens of GB from a 1 KB file; it checks for
# NULL), and for a struct it then allocates and walks a table of the declared
# number of fields: with 1.6 GB that takes ~4 s per LoadMat call natively and
# far longer under ASan (which also pays 1/8 of every block in real shadow
# memory). The mat target therefore runs with a 256 MB malloc limit (real
# LASA / robot3d files need < 10 MB) and more time per input. See
# tests/fuzz_regressions/README.md.
declare -A UNIT_TIMEOUT_OF=([csv]=$UNIT_TIMEOUT [mat]=${REVDMP_FUZZ_TIMEOUT:-30}
                            [model_json]=$UNIT_TIMEOUT [speed_schedule]=$UNIT_TIMEOUT
                            [experiment_config]=$UNIT_TIMEOUT)
# Executions per target (libFuzzer -runs) when REVDMP_FUZZ_RUNS is not 0: with
# the fixed seed the stage is then deterministic — the same inputs in the same
# order on every machine, the time limit only cutting a slow machine short —
# so a run that passed here passes in CI. About 20-35 s each on this machine.
# REVDMP_FUZZ_RUNS=0: no execution limit, only the time (exploratory runs).
declare -A RUNS_OF=([csv]=50000 [mat]=15000 [model_json]=150000 [speed_schedule]=800000 [experiment_config]=30000)
declare -A MAX_ALLOC_MB=([csv]=2048 [mat]=256 [model_json]=2048 [speed_schedule]=2048 [experiment_config]=2048)

# The targets write each input to a scratch file under $TMPDIR (fuzz_checks.hpp).
export TMPDIR=$WORK/scratch
rm -rf "$TMPDIR"
mkdir -p "$TMPDIR"
export ASAN_OPTIONS="allocator_may_return_null=1:detect_leaks=1:${ASAN_OPTIONS:-}"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:${UBSAN_OPTIONS:-}"
# allocator_may_return_null=1: a malloc above the limit returns NULL instead of
# aborting (see MAX_ALLOC_MB). libFuzzer's -rss_limit_mb=2048 still reports any
# real memory blow-up.
asan_options_for() { printf '%s:max_allocation_size_mb=%s' "$ASAN_OPTIONS" "${MAX_ALLOC_MB[$1]}"; }

# ---------------------------------------------------------------- replay ---
status=0
mkdir -p "$WORK/logs"
rm -f "$WORK"/logs/*.log "$WORK"/logs/*.rc
for t in $TARGETS; do
  [ -x "$BIN/fuzz_$t" ] || { echo "fuzz.sh: unknown target '$t'" >&2; exit 2; }
  inputs=()
  if [ -d "$ROOT/tests/fuzz_regressions/$t" ]; then
    while IFS= read -r -d '' f; do inputs+=("$f"); done < <(find "$ROOT/tests/fuzz_regressions/$t" -type f -print0 | sort -z)
  fi
  if [ "$t" = mat ] && [ -d "$WORK/replay/mat" ]; then
    while IFS= read -r -d '' f; do inputs+=("$f"); done < <(find "$WORK/replay/mat" -type f -print0 | sort -z)
  fi
  [ ${#inputs[@]} -gt 0 ] || continue
  # shellcheck disable=SC2086
  if ASAN_OPTIONS=$(asan_options_for "$t") "$BIN/fuzz_$t" -timeout="${UNIT_TIMEOUT_OF[$t]}" -rss_limit_mb=2048 "${inputs[@]}" \
       >"$WORK/logs/$t-replay.log" 2>&1; then
    log "$t: replayed ${#inputs[@]} kept/real inputs: ok"
  else
    grep -E "ERROR|VIOLATION|Running:|SUMMARY" "$WORK/logs/$t-replay.log" | tail -20
    log "$t: REPLAY FAILED (log: $WORK/logs/$t-replay.log)"
    status=1
  fi
done

# ------------------------------------------------------------------ fuzz ---
# One target for SECONDS_PER_TARGET. matio's known slowness (see MAX_ALLOC_MB
# above) can still make one input of the mat target time out; a timeout whose
# stack is inside matio / HDF5 is noted as known and fuzzing resumes (the
# corpus persists) for the rest of the time. Anything else ends the target.
run_target() {
  local t=$1 remaining=$SECONDS_PER_TARGET round=0 rc=0 t0 rlog
  local dict=()
  [ -f "$ROOT/fuzz/dict/$t.dict" ] && dict=(-dict="$ROOT/fuzz/dict/$t.dict")
  mkdir -p "$WORK/corpus/$t" "$WORK/artifacts/$t"
  : >"$WORK/logs/$t.log"
  : >"$WORK/logs/$t.known"
  local runs=()
  [ "${REVDMP_FUZZ_RUNS:-1}" != 0 ] && runs=(-runs="${RUNS_OF[$t]}")
  while [ "$remaining" -gt 0 ]; do
    round=$((round + 1))
    rlog=$WORK/logs/$t.round$round.log
    t0=$(date +%s)
    rc=0
    # The outer timeout only guards against libFuzzer itself wedging.
    ASAN_OPTIONS=$(asan_options_for "$t") timeout --kill-after=30 $(( remaining + 120 + 3 * ${UNIT_TIMEOUT_OF[$t]} )) \
      "$BIN/fuzz_$t" -max_total_time="$remaining" -print_final_stats=1 -seed="$(fuzz_seed "$round")" "${runs[@]}" \
        -timeout="${UNIT_TIMEOUT_OF[$t]}" -rss_limit_mb=2048 -max_len="${MAX_LEN[$t]}" "${dict[@]}" \
        -artifact_prefix="$WORK/artifacts/$t/" "$WORK/corpus/$t" "$SEEDS/$t" \
        >"$rlog" 2>&1 || rc=$?
    cat "$rlog" >>"$WORK/logs/$t.log"
    cp "$rlog" "$WORK/logs/$t.last.log"
    rm -f "$rlog"
    [ "$rc" = 0 ] && break
    if grep -q 'ERROR: libFuzzer: timeout' "$WORK/logs/$t.last.log" &&
       sed -n '/ERROR: libFuzzer: timeout/,/SUMMARY/p' "$WORK/logs/$t.last.log" | grep -qE 'lib(matio|hdf5)'; then
      sed -n 's/.*Test unit written to //p' "$WORK/logs/$t.last.log" | tail -1 >>"$WORK/logs/$t.known"
      remaining=$(( remaining - ($(date +%s) - t0) ))
      rc=0
      continue
    fi
    break
  done
  echo "$rc" >"$WORK/logs/$t.rc"
}

log "fuzzing ${TARGETS// /, } for ${SECONDS_PER_TARGET}s each, $JOBS at a time (work dir $WORK)"
running=0
for t in $TARGETS; do
  run_target "$t" &
  running=$((running + 1))
  if [ "$running" -ge "$JOBS" ]; then wait -n || true; running=$((running - 1)); fi
done
wait || true

# --------------------------------------------------------------- summary ---
printf '\n%-16s %12s %8s %8s %8s %8s  %s\n' target executions exec/s cov corpus slowest result
for t in $TARGETS; do
  lg=$WORK/logs/$t.log          # every round
  last=$WORK/logs/$t.last.log   # the round that ended the target
  rc=$(cat "$WORK/logs/$t.rc" 2>/dev/null || echo 99)
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$lg" | awk '{n += $1} END {print n + 0}')
  eps=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$last" | tail -1)
  cov=$(grep -oE ' cov: [0-9]+' "$last" | tail -1 | grep -oE '[0-9]+' || true)
  corp=$(grep -oE ' corp: [0-9]+' "$last" | tail -1 | grep -oE '[0-9]+' || true)
  slowest=$(sed -n 's/^stat::slowest_unit_time_sec: *//p' "$lg" | sort -n | tail -1)
  # slow-unit-* files are information (libFuzzer's -report_slow_units), not failures.
  artifact=$(sed -n 's/.*Test unit written to //p' "$last" | grep -v '/slow-unit-' | tail -1 || true)
  known=$(grep -c . "$WORK/logs/$t.known" || true)
  result=ok
  if [ "$rc" != 0 ]; then
    status=1
    reason=$(grep -m1 -oE 'PROPERTY VIOLATION: .*|ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer): [a-zA-Z0-9 -]+|runtime error: .*' "$last" || true)
    result="FAILED (exit $rc${reason:+: $reason})"
  fi
  [ "$known" != 0 ] && result="$result; $known known matio timeout(s)"
  printf '%-16s %12s %8s %8s %8s %8s  %s\n' "$t" "${execs:-?}" "${eps:-?}" "${cov:-?}" "${corp:-?}" "${slowest:-?}s" "$result"
  if [ "$rc" != 0 ]; then
    printf '    log: %s\n' "$last"
    [ -n "$artifact" ] && printf '    crash input: %s\n    reproduce: %s %s\n' "$artifact" "$BIN/fuzz_$t" "$artifact"
  fi
  if [ "$known" != 0 ]; then
    sed 's/^/    known matio timeout (stack inside matio; tests\/fuzz_regressions\/README.md): /' "$WORK/logs/$t.known"
  fi
  if [ "$t" = mat ] && { [ "$rc" != 0 ] || [ "$known" != 0 ]; }; then
    printf '    note: MAT findings may hold fragments of the licensed real data (shrunk seeds);\n'
    printf '          rebuild such an input from synthetic data before keeping it in tests/fuzz_regressions/.\n'
  fi
done
exit $status
