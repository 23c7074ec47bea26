#!/usr/bin/env bash
# The test command: installs what is missing, builds Release, runs every test,
# then the installation, cluster and reliability stages:
#   install   examples/cpp/stepper built and run against the build installed into
#             a temporary prefix (find_package(revdmp)), and with the source tree
#             by add_subdirectory (scripts/test_install.sh)
#   slurm     `revdmp sweep --slurm` on a real single-node Slurm cluster that it
#             starts and stops itself (scripts/test_slurm.sh; as root, about 1 min)
#   sanitize  the whole gtest suite built with ASan + UBSan (scripts/sanitize.sh,
#             build-asan/, -O1), with the real data, failing on any report, failed
#             or skipped test (about 25 min on 2 cores, most of it the build)
#   python    the Python package's pytest suite (python/tests) with .venv/bin/python,
#             failing on any failed or skipped test (docs/python.md)
#   fuzz      every libFuzzer target for REVDMP_FUZZ_SECONDS (default 45) from
#             its seed corpus, after replaying the kept regression inputs
#             (scripts/fuzz.sh), failing on any crash, leak, hang or broken
#             property
# Real-data tests read ../shared/data (or $REVDMP_DATA_DIR); with
# REVDMP_REQUIRE_DATA=1 a run in which they were skipped fails.
#
# Environment (local use only; .ci/run clears the SKIP variables):
#   REVDMP_SKIP_SLURM=1      skip the Slurm stage
#   REVDMP_SKIP_SANITIZE=1   skip the sanitizer stage
#   REVDMP_SKIP_FUZZ=1       skip the fuzz stage
#   REVDMP_FUZZ_SECONDS      seconds per fuzz target (default 45)
# The duration of each stage is printed at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
t_start=$(date +%s)
scripts/setup.sh
t_built=$(date +%s)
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
t_tested=$(date +%s)

echo "test: Python stage (.venv/bin/python -m pytest python/tests)"
pylog=$(mktemp)
trap 'rm -f "$log" "$pylog"' EXIT
set +e
.venv/bin/python -m pytest python/tests -q -rs -p no:cacheprovider 2>&1 | tee "$pylog"
status=${PIPESTATUS[0]}
set -e
if [ "$status" -ne 0 ]; then echo "test: FAILED: Python suite (pytest exit $status)"; exit 1; fi
if grep -qE "[0-9]+ skipped" "$pylog"; then
  echo "test: FAILED: Python tests were skipped (REVDMP_DATA_DIR=${REVDMP_DATA_DIR:-unset})"
  exit 1
fi
t_python=$(date +%s)


echo "test: install stage (examples/cpp against the installed package and by add_subdirectory)"
bash scripts/test_install.sh
/usr/bin/python3 scripts/check_readme_cpp.py
t_installed=$(date +%s)

stages="setup+build $((t_built - t_start)) s, tests $((t_tested - t_built)) s, python $((t_python - t_tested)) s"
stages="$stages, install $((t_installed - t_python)) s"
if [ "${REVDMP_SKIP_SLURM:-0}" = 1 ]; then
  echo "test: Slurm stage SKIPPED (REVDMP_SKIP_SLURM=1)"
  stages="$stages, slurm skipped"
else
  echo "test: Slurm stage (single-node cluster, scripts/test_slurm.sh)"
  bash scripts/test_slurm.sh
  t_slurm=$(date +%s)
  stages="$stages, slurm $((t_slurm - t_installed)) s"
  t_installed=$t_slurm
fi
if [ "${REVDMP_SKIP_SANITIZE:-0}" = 1 ]; then
  echo "test: sanitizer stage SKIPPED (REVDMP_SKIP_SANITIZE=1)"
  stages="$stages, sanitize skipped"
else
  echo "test: sanitizer stage (ASan + UBSan, whole suite)"
  bash scripts/sanitize.sh
  t_san=$(date +%s)
  stages="$stages, sanitize $((t_san - t_installed)) s"
fi
t_fuzz0=$(date +%s)
if [ "${REVDMP_SKIP_FUZZ:-0}" = 1 ]; then
  echo "test: fuzz stage SKIPPED (REVDMP_SKIP_FUZZ=1)"
  stages="$stages, fuzz skipped"
else
  echo "test: fuzz stage (${REVDMP_FUZZ_SECONDS:-45} s per target)"
  bash scripts/fuzz.sh "${REVDMP_FUZZ_SECONDS:-45}"
  stages="$stages, fuzz $(($(date +%s) - t_fuzz0)) s"
fi
echo "test: ok ($stages; total $(($(date +%s) - t_start)) s)"
