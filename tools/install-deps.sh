#!/usr/bin/env bash
# Installs, with apt-get, whatever psys needs to build and test that is missing.
# Safe to run again: it does nothing when everything is there. PSYS_WITH_PETSC=1
# adds PETSc (optional, for one benchmark baseline).
set -euo pipefail

packages=(cmake g++ ninja-build pkg-config
          libeigen3-dev libtbb-dev libcli11-dev nlohmann-json3-dev
          libgtest-dev libbenchmark-dev libnanoflann-dev libcairo2-dev zlib1g-dev
          python3 python3-matplotlib python3-scipy libbenchmark-tools
          libglfw3-dev libimgui-dev libgl-dev xvfb xauth xdotool
          pybind11-dev python3-dev python3-numpy python3-pytest python3-distributed python3-hypothesis)
# Opt-in: PETSc for psys_bench_implicit's PETSc baseline (bench/bench_petsc.hpp).
# Nothing else needs it, and with Open MPI and its solvers it is ~120 packages, 280 MB.
if [ "${PSYS_WITH_PETSC:-0}" = 1 ]; then
  packages+=(petsc-dev)
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0

echo "psys: installing ${missing[*]}" >&2
if [ "$(id -u)" -eq 0 ]; then
  sudo=()
elif command -v sudo >/dev/null 2>&1; then
  sudo=(sudo)
else
  echo "psys: please install as root: apt-get install ${missing[*]}" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
"${sudo[@]}" apt-get update -qq
"${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
