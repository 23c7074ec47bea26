#!/usr/bin/env bash
# Runs every experiment config of experiments/configs/ on the shipped data
# (and on the real data when REVDMP_DATA_DIR is set or DATA_DIR arguments are
# given), then the analysis (figures and tables) and the paper build, and
# prints where the PDF is.
#
#   scripts/experiments.sh [DATA_DIR...]
#
# A DATA_DIR with lasa/ or robot3d/ subdirectories is taken as a data root
# (like REVDMP_DATA_DIR); any other directory as a directory of demonstration
# files. Environment: REVDMP_BIN (the revdmp binary; default build/bin/revdmp,
# built if missing), REVDMP_RESULTS (default results/), JOBS (default: all
# cores), REVDMP_SKIP_PAPER=1 (no LaTeX). Missing apt packages (numpy,
# matplotlib, LaTeX, latexmk) are installed when running as root. The
# analysis runs with .venv/bin/python, which gets the revdmp package of
# build/ (scripts/python_env.sh).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BIN=${REVDMP_BIN:-$ROOT/build/bin/revdmp}
OUT=${REVDMP_RESULTS:-$ROOT/results}
JOBS=${JOBS:-$(nproc)}
SYS_PY=/usr/bin/python3   # Debian's python3 with python3-numpy / python3-matplotlib
CONFIGS=$ROOT/experiments/configs
T_START=$(date +%s)

log() { printf '[experiments %4ds] %s\n' $(( $(date +%s) - T_START )) "$*"; }

# ---- packages ----
missing=()
"$SYS_PY" -c 'import numpy' 2>/dev/null || missing+=(python3-numpy)
"$SYS_PY" -c 'import matplotlib' 2>/dev/null || missing+=(python3-matplotlib)
if [ "${REVDMP_SKIP_PAPER:-0}" != 1 ]; then
  command -v latexmk >/dev/null || missing+=(latexmk)
  command -v pdflatex >/dev/null || missing+=(texlive-latex-base)
  for sty in booktabs.sty:texlive-latex-recommended hyperref.sty:texlive-latex-base \
             caption.sty:texlive-latex-recommended float.sty:texlive-latex-recommended \
             microtype.sty:texlive-latex-recommended amsmath.sty:texlive-latex-base; do
    kpsewhich "${sty%%:*}" >/dev/null 2>&1 || missing+=("${sty##*:}")
  done
fi
if [ ${#missing[@]} -gt 0 ]; then
  mapfile -t missing < <(printf '%s\n' "${missing[@]}" | sort -u)
  if [ "$(id -u)" = 0 ]; then
    log "installing ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null ||
      { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null; }
  else
    echo "experiments.sh: missing packages: ${missing[*]} (sudo apt-get install ${missing[*]})" >&2
    exit 1
  fi
fi

# ---- the binary ----
if [ ! -x "$BIN" ]; then
  log "building $BIN"
  cmake -S "$ROOT" -B "$ROOT/build" -DCMAKE_BUILD_TYPE=Release -DREVDMP_BUILD_BENCH=OFF >/dev/null
  cmake --build "$ROOT/build" -j"$JOBS" --target revdmp >/dev/null
fi

# ---- the analysis' interpreter: .venv/bin/python with the revdmp package ----
# (the analysis loads the results and takes its statistics through it)
# shellcheck source=scripts/python_env.sh
source "$ROOT/scripts/python_env.sh"
revdmp_python_env "$ROOT/build"

# ---- data ----
data_args=()
if [ $# -gt 0 ]; then
  data_args=(--data "$ROOT/data")
  for d in "$@"; do
    [ -d "$d" ] || { echo "experiments.sh: '$d' is not a directory" >&2; exit 2; }
    d=$(cd "$d" && pwd)
    if [ -d "$d/lasa" ] || [ -d "$d/robot3d" ]; then
      [ -d "$d/lasa" ] && data_args+=("$d/lasa")
      [ -d "$d/robot3d" ] && data_args+=("$d/robot3d")
      export REVDMP_DATA_DIR=${REVDMP_DATA_DIR:-$d}  # the sweeps' LASA subset
    else
      data_args+=("$d")
    fi
  done
fi
if [ -n "${REVDMP_DATA_DIR:-}" ]; then log "real data: $REVDMP_DATA_DIR"; else log "REVDMP_DATA_DIR not set: shipped data only"; fi
mkdir -p "$OUT"

"$BIN" models --json > "$OUT/models.json.tmp" && mv "$OUT/models.json.tmp" "$OUT/models.json"

# ---- experiments: every config in experiments/configs ----
# A config with a [sweep] table runs as a sweep; one whose [data] has
# fixed = true keeps its own data (the other data is not given to it).
for cfg in "$CONFIGS"/*.toml; do
  name=$(basename "$cfg" .toml)
  if grep -q '^\[sweep\]' "$cfg"; then
    log "sweep $name"
    rm -rf "$OUT/$name"
    "$BIN" sweep "$cfg" --out "$OUT/$name" --jobs "$JOBS" > "$OUT/$name.log"
    continue
  fi
  extra=()
  grep -qE '^fixed *= *true' "$cfg" || extra=("${data_args[@]}")
  log "experiment $name"
  "$BIN" experiment "$cfg" --out "$OUT/$name" --jobs "$JOBS" "${extra[@]}" > "$OUT/$name.log"
done

# ---- analysis ----
log "analysis"
"$PY" "$ROOT/analysis/make_figures.py" "$OUT" "$ROOT/paper/generated"
"$PY" "$ROOT/analysis/make_tables.py" "$OUT" "$ROOT/paper/generated"

# ---- paper ----
if [ "${REVDMP_SKIP_PAPER:-0}" != 1 ]; then
  log "paper"
  (cd "$ROOT/paper" && latexmk -pdf -outdir=build -interaction=nonstopmode -halt-on-error report.tex > "$OUT/paper.log" 2>&1) ||
    { tail -40 "$OUT/paper.log" >&2; echo "experiments.sh: the paper build failed (log: $OUT/paper.log)" >&2; exit 1; }
  log "done: PDF at $ROOT/paper/build/report.pdf"
  echo "$ROOT/paper/build/report.pdf"
else
  log "done (paper skipped); figures and tables in $ROOT/paper/generated"
fi
