#!/usr/bin/env bash
# Installs what revdmp needs on a fresh Debian 12 machine (as root, or with
# sudo), then configures and builds the Release build in build/.
# Idempotent: packages already installed are not touched.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(build-essential cmake pkg-config git
  libeigen3-dev libsundials-dev libmatio-dev zlib1g-dev nlohmann-json3-dev libcli11-dev
  libceres-dev coinor-libipopt-dev libnlopt-cxx-dev libtomlplusplus-dev
  libgtest-dev libbenchmark-dev
  python3 python3-dev python3-venv python3-numpy python3-matplotlib python3-pandas python3-pytest
  pybind11-dev python3-pybind11  # the Python package (python/, docs/python.md)
  libmujoco-dev libqhull-dev  # MuJoCo; its CMake target names /usr/include/libqhull_r (libqhull-dev)
  clang-14 libclang-rt-14-dev  # clang-14 + libFuzzer/ASan runtimes: scripts/fuzz.sh
  slurmctld slurmd slurm-client munge)  # the local cluster of scripts/test_slurm.sh
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

BUILD_TYPE="${BUILD_TYPE:-Release}"
cmake -S . -B build -DCMAKE_BUILD_TYPE="$BUILD_TYPE" ${CMAKE_EXTRA_ARGS:-} >/dev/null
cmake --build build -j"$(nproc)"

# The Python package: .venv/ on Debian's interpreter, seeing its numpy,
# matplotlib and pandas (--system-site-packages), with revdmp installed into
# its site-packages by CMake (docs/python.md).
ROOT=$(pwd)
# shellcheck source=scripts/python_env.sh
source scripts/python_env.sh
revdmp_python_env "$ROOT/build"
