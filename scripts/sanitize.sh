#!/usr/bin/env bash
# Builds the project with AddressSanitizer + UndefinedBehaviorSanitizer
# (-DREVDMP_SANITIZE=ON) in build-asan/ and runs the whole gtest suite there.
# Exits non-zero if the build fails, a test fails, or a sanitizer reports
# anything (leaks included) in the test binary or in the CLI it runs.
#
# usage: scripts/sanitize.sh
#
# Environment:
#   REVDMP_DATA_DIR   real data for the real-data tests (passed through);
#                     default ../shared/data from the project root if present
#   GTEST_FILTER      run only some tests: a gtest-style pattern list
#                     (':'-separated, '*' wildcards) turned into ctest -R
#   REVDMP_ASAN_BUILD_DIR  default build-asan/ in the project
#   REVDMP_ASAN_CXX   compiler (default: c++, as the normal build)
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${REVDMP_ASAN_BUILD_DIR:-$ROOT/build-asan}
if [ -z "${REVDMP_DATA_DIR:-}" ] && [ -d "$ROOT/../shared/data" ]; then
  REVDMP_DATA_DIR=$(cd "$ROOT/../shared/data" && pwd)
fi
export REVDMP_DATA_DIR=${REVDMP_DATA_DIR:-}

start=$(date +%s)
log() { printf '== sanitize: %s\n' "$*"; }

# -O1 -g1: ASan's recommended optimisation level, line tables for the
# reports; without -DNDEBUG, so Eigen's and the project's assertions are on
# too (index checks that the Release build compiles out).
log "configuring $BUILD (REVDMP_SANITIZE=ON, -O1 -g1, assertions on)"
cmake -S "$ROOT" -B "$BUILD" -DREVDMP_SANITIZE=ON -DREVDMP_BUILD_PYTHON=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1" \
  -DREVDMP_BUILD_BENCH=OFF -DREVDMP_BUILD_TESTS=ON \
  ${REVDMP_ASAN_CXX:+-DCMAKE_CXX_COMPILER="$REVDMP_ASAN_CXX"} >/dev/null
log "building with -j2"
build_log=$BUILD/sanitize-build.log
if ! cmake --build "$BUILD" -j2 >"$build_log" 2>&1; then
  tail -40 "$build_log" >&2
  log "BUILD FAILED (full log: $build_log)"
  exit 1
fi
built=$(date +%s)

# abort_on_error: a report kills the process (non-zero exit, even in a CLI
# child whose exit code a test checks). detect_leaks: LeakSanitizer at exit.
# log_path: every process (the test binary and every CLI run it spawns)
# writes its ASan / LeakSanitizer reports into $reports/, so a report is
# found even where a test swallows the child's output or exit code: any file
# there fails the stage. UBSan (combined with ASan, GCC 12) ignores log_path
# and prints to stderr: abort_on_error makes a report kill the process with
# SIGABRT (no test expects that exit), and the verbose ctest log (every
# test's output) is searched for "runtime error:".
reports=$BUILD/sanitizer-reports
rm -rf "$reports"
mkdir -p "$reports"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:log_path=$reports/asan${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export UBSAN_OPTIONS="halt_on_error=1:abort_on_error=1:print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"

# One process per test (ctest, as the normal build): both cores, every
# failing test found in one run, and a report aborts only its own test.
# Per-test timeout: 2400 s in the sanitizer build (CMakeLists.txt), 4x the
# normal build's, for ASan's slowdown.
test_log=$BUILD/sanitize-tests.log
[ -n "$REVDMP_DATA_DIR" ] || log "warning: REVDMP_DATA_DIR not set: real-data tests will be skipped"
log "running the suite under ctest -j$(nproc)${GTEST_FILTER:+ (GTEST_FILTER=$GTEST_FILTER)}; log: $test_log"
rc=0
ctest_args=(-j"$(nproc)" --output-on-failure -V)
[ -n "${GTEST_FILTER:-}" ] && ctest_args+=(-R "$(printf '%s' "$GTEST_FILTER" | sed 's/\*/.*/g; s/:/|/g')")
(cd "$BUILD" && ctest "${ctest_args[@]}") >"$test_log" 2>&1 || rc=$?
done_t=$(date +%s)

nreports=$(( $(find "$reports" -type f | wc -l) + $(grep -c 'runtime error: ' "$test_log" || true) ))
summary=$(grep -E 'tests passed|tests failed' "$test_log" | tail -2 || true)
skipped_real=$(grep -cE '\*\*\*Skipped|Test +#[0-9]+: .* Skipped' "$test_log" || true)

echo "$summary"
grep -E '\(Failed\)|\(Timeout\)|\(Subprocess aborted\)|\(SEGFAULT\)' "$test_log" | head -40 || true
if [ "$nreports" != 0 ]; then
  log "sanitizer reports ($nreports: files in $reports, 'runtime error:' lines in $test_log):"
  grep -n 'runtime error: ' "$test_log" | head -10 || true
  for f in $(find "$reports" -type f | head -5); do
    echo "---- $f"
    grep -E '==ERROR: |SUMMARY: |runtime error: |^    #[0-9] ' "$f" | head -20
  done
fi
log "build $((built - start)) s, tests $((done_t - built)) s, total $((done_t - start)) s"
if [ "$rc" != 0 ] || [ "$nreports" != 0 ]; then
  log "FAILED (ctest exit $rc, $nreports sanitizer report(s); log: $test_log)"
  exit 1
fi
if [ -n "$REVDMP_DATA_DIR" ] && [ "$skipped_real" != 0 ]; then
  log "FAILED: $skipped_real real-data test(s) skipped although REVDMP_DATA_DIR=$REVDMP_DATA_DIR"
  exit 1
fi
log "ok: all tests passed, no sanitizer reports"
