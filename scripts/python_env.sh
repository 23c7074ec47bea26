# shellcheck shell=bash
# Sourced by the scripts that run Python (setup.sh, experiments.sh and the
# report scripts): revdmp_python_env [BUILD] makes sure the repository's
# .venv/ (Debian's /usr/bin/python3 with --system-site-packages: numpy,
# matplotlib, pandas) exists and holds the revdmp package of BUILD (default
# build/; the module target _revdmp is built if it is out of date), then
# sets PY to .venv/bin/python. The analysis scripts import revdmp.results and
# revdmp.stats (docs/python.md). Needs ROOT (the repository root).
revdmp_python_env() {
  local build=${1:-$ROOT/build} site log
  if [ ! -f "$build/CMakeCache.txt" ]; then
    cmake -S "$ROOT" -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
  fi
  log=$(mktemp)
  if ! cmake --build "$build" -j"${JOBS:-$(nproc)}" --target _revdmp > "$log" 2>&1; then
    cat "$log" >&2
    rm -f "$log"
    echo "python_env: building the Python module (target _revdmp in $build) failed; is pybind11-dev installed" \
         "and REVDMP_BUILD_PYTHON on? (scripts/setup.sh installs the packages)" >&2
    return 1
  fi
  rm -f "$log"
  if [ ! -x "$ROOT/.venv/bin/python" ]; then
    /usr/bin/python3 -m venv --system-site-packages "$ROOT/.venv"
  fi
  site=$("$ROOT/.venv/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['platlib'])")
  cmake --install "$build" --component python --prefix "$site" >/dev/null
  if ! (cd / && "$ROOT/.venv/bin/python" -c "import revdmp"); then
    echo "python_env: $ROOT/.venv/bin/python cannot import revdmp" >&2
    return 1
  fi
  # shellcheck disable=SC2034  # PY is the caller's
  PY=$ROOT/.venv/bin/python
}
