# Sourced by the scripts: sets REVDMP_DATA_DIR to the shared real data
# (../shared/data beside the checkout) when it is not set and that exists.
if [ -z "${REVDMP_DATA_DIR:-}" ]; then
  for d in "$(pwd)/../shared/data" "$(pwd)/../../shared/data"; do
    if [ -d "$d/lasa" ]; then export REVDMP_DATA_DIR="$(cd "$d" && pwd)"; break; fi
  done
fi
