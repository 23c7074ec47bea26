#!/usr/bin/env bash
# The main job: installs what is missing, builds Release, then runs the
# paper's experiments (experiments/configs/*.toml: accuracy, reversibility,
# goal generalisation, perturbation, speed profiles, orientation (poses),
# simulated insertion with error recovery, the paper's Figs. 1-2, two sweeps)
# on the data the project ships (data/, synthetic) and, when present, on the
# real demonstrations in
# ../shared/data (or $REVDMP_DATA_DIR, or the data directories given as
# arguments); then the analysis (figures, tables) and the report
# paper/build/report.pdf. Also prints the quick per-file table of
# `revdmp demo` (results/demo.txt).
#
#   scripts/main.sh [DATA_DIR...]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
. scripts/data_dir.sh
paths=(data)
if [ $# -gt 0 ]; then
  for d in "$@"; do
    if [ -d "$d/lasa" ] || [ -d "$d/robot3d" ]; then
      [ -d "$d/lasa" ] && paths+=("$d/lasa")
      [ -d "$d/robot3d" ] && paths+=("$d/robot3d")
    else
      paths+=("$d")
    fi
  done
elif [ -n "${REVDMP_DATA_DIR:-}" ]; then
  paths+=("$REVDMP_DATA_DIR/lasa" "$REVDMP_DATA_DIR/robot3d")
fi
mkdir -p results
build/bin/revdmp demo "${paths[@]}" > results/demo.txt.tmp
mv results/demo.txt.tmp results/demo.txt
echo "main: per-file table written to results/demo.txt"
scripts/experiments.sh "$@"
