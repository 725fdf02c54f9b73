#!/usr/bin/env bash
# Installs what is missing, configures build/release on first use and builds the
# given targets (default: all). The build's output is shown only if it fails.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/tools/install-deps.sh"
cd "$root"
log="$root/build/build.log"
mkdir -p "$root/build"
if [ ! -f build/release/build.ninja ]; then
  echo "psys: configuring build/release (first use)" >&2
  cmake --preset release >"$log" 2>&1 || { cat "$log" >&2; exit 1; }
fi
targets=()
for t in "$@"; do targets+=(--target "$t"); done
if ! cmake --build build/release "${targets[@]}" >"$log" 2>&1; then
  cat "$log" >&2
  exit 1
fi
