#!/usr/bin/env bash
# Builds tests/cmake_consumer against psys both ways: find_package(psys CONFIG) on
# an install of this build, and add_subdirectory() of the source tree.
# Usage: check.sh SOURCE_DIR BUILD_DIR MODE
set -euo pipefail
src=$1 build=$2 mode=$3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if [ "$mode" = find_package ]; then
  cmake --install "$build" --prefix "$work/prefix" >/dev/null
  cmake -S "$src/tests/cmake_consumer" -B "$work/b" -G Ninja -DCMAKE_PREFIX_PATH="$work/prefix" >/dev/null
else
  cmake -S "$src/tests/cmake_consumer" -B "$work/b" -G Ninja -DPSYS_MODE=subdirectory -DPSYS_SOURCE_DIR="$src" >/dev/null
fi
cmake --build "$work/b" >/dev/null
"$work/b/consumer"
