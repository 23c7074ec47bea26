#!/usr/bin/env bash
# The test command: installs what is missing, builds Release, runs every test.
# Real-data tests read ../shared/data (or $REVDMP_DATA_DIR); with
# REVDMP_REQUIRE_DATA=1 a run in which they were skipped fails.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
. scripts/data_dir.sh
echo "test: REVDMP_DATA_DIR=${REVDMP_DATA_DIR:-<unset: real-data tests will be skipped>}"
log=$(mktemp)
trap 'rm -f "$log"' EXIT
set +e
(cd build && ctest -j"$(nproc)" --output-on-failure --timeout 900) 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
set -e
if [ "$status" -ne 0 ]; then exit "$status"; fi
if [ "${REVDMP_REQUIRE_DATA:-0}" = "1" ] && grep -q "Skipped" "$log"; then
  echo "test: FAILED: real-data tests were skipped (REVDMP_DATA_DIR=${REVDMP_DATA_DIR:-unset})"
  exit 1
fi
