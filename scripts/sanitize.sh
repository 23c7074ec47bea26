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
#   GTEST_FILTER      run only some tests (gtest's own variable), e.g. to stay
#                     inside a CI time budget: GTEST_FILTER='-RealData*'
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

log "configuring $BUILD (REVDMP_SANITIZE=ON, RelWithDebInfo)"
cmake -S "$ROOT" -B "$BUILD" -DREVDMP_SANITIZE=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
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
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"

test_log=$BUILD/sanitize-tests.log
[ -n "$REVDMP_DATA_DIR" ] || log "warning: REVDMP_DATA_DIR not set: real-data tests will be skipped"
log "running $BUILD/bin/revdmp_tests${GTEST_FILTER:+ (GTEST_FILTER=$GTEST_FILTER)}; log: $test_log"
rc=0
(cd "$BUILD" && ./bin/revdmp_tests --gtest_color=no) >"$test_log" 2>&1 || rc=$?
done_t=$(date +%s)

# Reports from processes whose output reaches the log (the test binary, CLI
# runs whose stderr is not captured) even if their exit code was swallowed.
reports=$(grep -cE '^(==[0-9]+==ERROR: (Address|Leak|UndefinedBehavior)Sanitizer|SUMMARY: (Address|Leak|UndefinedBehavior)Sanitizer)|runtime error: ' "$test_log" || true)
summary=$(grep -E '^\[  (PASSED|FAILED|SKIPPED) +\]|tests? ran' "$test_log" | head -5 || true)
skipped_real=$(grep -c 'REAL DATA SKIPPED' "$test_log" || true)

echo "$summary"
grep -E '^\[  FAILED  \]' "$test_log" | sort -u | head -40 || true
if [ "$reports" != 0 ]; then
  grep -nE '==ERROR: |SUMMARY: |runtime error: ' "$test_log" | head -20
fi
log "build $((built - start)) s, tests $((done_t - built)) s, total $((done_t - start)) s"
if [ "$rc" != 0 ] || [ "$reports" != 0 ]; then
  log "FAILED (test binary exit $rc, $reports sanitizer report line(s); log: $test_log)"
  exit 1
fi
if [ -n "$REVDMP_DATA_DIR" ] && [ "$skipped_real" != 0 ]; then
  log "FAILED: $skipped_real real-data test(s) skipped although REVDMP_DATA_DIR=$REVDMP_DATA_DIR"
  exit 1
fi
log "ok: all tests passed, no sanitizer reports"
