#!/usr/bin/env bash
# The main job: installs what is missing, builds Release, then learns,
# reproduces, reverses and generalises on the data the project ships
# (data/, synthetic) and, when present, on the real demonstrations in
# ../shared/data (or $REVDMP_DATA_DIR, or the paths given as arguments),
# printing the errors.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
. scripts/data_dir.sh
paths=(data)
if [ $# -gt 0 ]; then
  paths+=("$@")
elif [ -n "${REVDMP_DATA_DIR:-}" ]; then
  paths+=("$REVDMP_DATA_DIR/lasa" "$REVDMP_DATA_DIR/robot3d")
fi
mkdir -p results
build/bin/revdmp demo "${paths[@]}" | tee results/demo.txt
echo "main: table written to results/demo.txt"
