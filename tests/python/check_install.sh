#!/usr/bin/env bash
# `cmake --install` of this build into a temporary prefix, then `import psys`
# from there (not from the build tree) and a short run.
# Usage: check_install.sh BUILD_DIR PYTHON INSTALL_DIR (PSYS_PYTHON_INSTALL_DIR)
set -euo pipefail
build=$1 python=$2 dir=$3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cmake --install "$build" --prefix "$work/prefix" >/dev/null
case "$dir" in /*) site=$dir ;; *) site="$work/prefix/$dir" ;; esac
cd "$work"
PYTHONPATH="$site" "$python" -c "
import sys, psys
assert psys.__file__.startswith('$site'), psys.__file__
r = psys.run('octagon', steps=10)
assert r['steps'] == 10 and not r['blew_up']
print('installed psys ok:', psys.__file__)
"
