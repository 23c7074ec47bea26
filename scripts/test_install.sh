#!/usr/bin/env bash
# Checks that revdmp can be used from another CMake project, both ways:
#   installed     cmake --install of the build into a temporary prefix, then
#                 examples/cpp/stepper configured with find_package(revdmp)
#                 against that prefix only (CMAKE_PREFIX_PATH), built and run
#                 on data/pick_place.csv; the installed CLI runs too
#   subdirectory  examples/cpp/subdir: the same program with the source tree
#                 added by add_subdirectory(), built and run (revdmp's tests,
#                 benchmarks and install rules stay off in a project that is
#                 not revdmp's own)
# Exits non-zero, saying which step, if anything fails. Everything happens in
# a temporary directory, removed at the end.
#
# usage: scripts/test_install.sh      (after the build: scripts/setup.sh)
#
# Environment:
#   REVDMP_BUILD_DIR   the configured and built tree to install (default build/)
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${REVDMP_BUILD_DIR:-$ROOT/build}
JOBS=$(( $(nproc 2>/dev/null || echo 1) < 2 ? 1 : 2 ))
DEMO=$ROOT/data/pick_place.csv

log() { printf '== test_install: %s\n' "$*"; }
fail() { log "FAILED: $*" >&2; exit 1; }

[ -f "$BUILD/CMakeCache.txt" ] || fail "$BUILD is not a configured build tree (run scripts/setup.sh)"
TMP=$(mktemp -d "${TMPDIR:-/tmp}/revdmp-install.XXXXXX")
trap 'rm -rf "$TMP"' EXIT
PREFIX=$TMP/prefix
# Configure and build quietly; show the log of a step that fails.
run_logged() {  # run_logged NAME COMMAND...
  local name=$1; shift
  "$@" >"$TMP/$name.log" 2>&1 || { tail -40 "$TMP/$name.log" >&2; fail "$name: $*"; }
}
run_example() {  # run_example NAME BINARY: runs the program, which checks its own results
  local out
  out=$("$2" "$DEMO" 2>&1) || { printf '%s\n' "$out" >&2; fail "$1: the example failed"; }
  printf '%s\n' "$out" | sed 's/^/   /'
}

# ------------------------------------------------------------- installed ---
log "installing $BUILD into a temporary prefix"
run_logged install cmake --install "$BUILD" --prefix "$PREFIX"
for f in include/revdmp/revdmp.hpp include/revdmp/fixed_step.hpp include/revdmp/io/demo_io.hpp \
         include/revdmp/solvers/cvode_integrator.hpp include/revdmp/experiments/experiment.hpp \
         lib/cmake/revdmp/revdmpConfig.cmake lib/cmake/revdmp/revdmpConfigVersion.cmake \
         lib/cmake/revdmp/revdmpTargets.cmake lib/librevdmp_core.a lib/librevdmp_experiments.a bin/revdmp; do
  [ -e "$PREFIX/$f" ] || fail "install: $f is missing from the prefix"
done
"$PREFIX/bin/revdmp" --help >/dev/null || fail "install: the installed CLI does not run"

log "examples/cpp/stepper against the installed package"
run_logged configure-installed cmake -S "$ROOT/examples/cpp/stepper" -B "$TMP/installed" \
  -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$PREFIX" -DCMAKE_EXPORT_COMPILE_COMMANDS=ON
grep -q "revdmp_DIR:PATH=$PREFIX/" "$TMP/installed/CMakeCache.txt" ||
  fail "configure-installed: find_package(revdmp) did not take the package from $PREFIX"
# The headers must come from the prefix, not from the source tree.
grep -q -- "-I$PREFIX/include\|-isystem $PREFIX/include" "$TMP/installed/compile_commands.json" ||
  fail "configure-installed: the example is not compiled with $PREFIX/include"
if grep -q -- "$ROOT/src\|$ROOT/solvers\|$ROOT/experiments" "$TMP/installed/compile_commands.json"; then
  fail "configure-installed: the example's compile command names the source tree"
fi
run_logged build-installed cmake --build "$TMP/installed" -j"$JOBS"
run_example installed "$TMP/installed/stepper"

# The version file: the project's own version is found, a newer one is not.
version=$(sed -n 's/^CMAKE_PROJECT_VERSION:STATIC=//p' "$BUILD/CMakeCache.txt")
[ -n "$version" ] || fail "version: no CMAKE_PROJECT_VERSION in $BUILD/CMakeCache.txt"
mkdir -p "$TMP/version"
cat >"$TMP/version/CMakeLists.txt" <<EOF
cmake_minimum_required(VERSION 3.21)
project(revdmp_version_check LANGUAGES CXX)
find_package(revdmp $version EXACT REQUIRED)
find_package(revdmp 99 QUIET)
if(revdmp_FOUND)
  message(FATAL_ERROR "find_package(revdmp 99) accepted revdmp $version")
endif()
EOF
run_logged configure-version cmake -S "$TMP/version" -B "$TMP/version/build" -DCMAKE_PREFIX_PATH="$PREFIX"

# ---------------------------------------------------------- subdirectory ---
log "examples/cpp/subdir: the source tree by add_subdirectory()"
run_logged configure-subdir cmake -S "$ROOT/examples/cpp/subdir" -B "$TMP/subdir" \
  -DCMAKE_BUILD_TYPE=Release -DREVDMP_SOURCE_DIR="$ROOT"
targets=$(cmake --build "$TMP/subdir" --target help)
for t in revdmp_tests revdmp_bench; do
  if printf '%s\n' "$targets" | grep -qw "$t"; then
    fail "configure-subdir: $t is built in a project that only uses revdmp"
  fi
done
if grep -q 'revdmpTargets' "$TMP/subdir/cmake_install.cmake" "$TMP/subdir"/revdmp/cmake_install.cmake 2>/dev/null; then
  fail "configure-subdir: revdmp's install rules are active in a project that only uses revdmp"
fi
run_logged build-subdir cmake --build "$TMP/subdir" -j"$JOBS" --target stepper
run_example subdir "$TMP/subdir/stepper"

log "ok: installed package and add_subdirectory both build and run the example"
