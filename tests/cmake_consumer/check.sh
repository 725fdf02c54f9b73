#!/usr/bin/env bash
# Builds tests/cmake_consumer against psys both ways: find_package(psys CONFIG) on
# an install of this build (built, linked and run), and add_subdirectory() of the
# source tree (configured and its source compiled, not linked).
# Usage: check.sh SOURCE_DIR BUILD_DIR MODE
set -euo pipefail
src=$1 build=$2 mode=$3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if [ "$mode" = find_package ]; then
  cmake --install "$build" --prefix "$work/prefix" >/dev/null
  cmake -S "$src/tests/cmake_consumer" -B "$work/b" -G Ninja -DCMAKE_PREFIX_PATH="$work/prefix" >/dev/null
  cmake --build "$work/b" >/dev/null
  "$work/b/consumer"
else
  # add_subdirectory: the consumer's source compiled with what psys::engine gives
  # its users (include directories, definitions, the C++ standard). Linking would
  # compile a second copy of the engine; the find_package mode links and runs.
  cmake -S "$src/tests/cmake_consumer" -B "$work/b" -G Ninja -DPSYS_MODE=subdirectory -DPSYS_SOURCE_DIR="$src" >/dev/null
  cmake --build "$work/b" --target CMakeFiles/consumer.dir/main.cpp.o >/dev/null
  echo "consumer ok (compiled against add_subdirectory's psys::engine)"
fi
