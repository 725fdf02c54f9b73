"""Shared helpers of the Python module's tests (run by ctest: tests/CMakeLists.txt
sets PYTHONPATH to the build tree's package and PSYS_BINARY to its psys)."""
import csv
import json
import os
import subprocess

import pytest


def psys_binary():
    path = os.environ.get("PSYS_BINARY")
    if not path or not os.path.exists(path):
        pytest.skip("PSYS_BINARY (the psys program of this build) is not set")
    return path


def run_cli(args, check=True):
    """Runs `psys ARGS`; returns (exit code, stderr)."""
    p = subprocess.run([psys_binary(), *args], capture_output=True, text=True)
    if check and p.returncode not in (0, 3):
        raise AssertionError(f"psys {' '.join(args)} exited {p.returncode}: {p.stderr}")
    return p.returncode, p.stderr


def cli_error(args):
    """The message `psys ARGS` prints after 'psys: error: ' (it must exit 2)."""
    code, err = run_cli(args, check=False)
    assert code == 2, (code, err)
    line = err.strip().splitlines()[-1]
    assert line.startswith("psys: error: "), err
    return line[len("psys: error: "):]


def assert_refused_as_cli(args, function, *call_args, **kwargs):
    """function(*call_args, **kwargs) raises ValueError with `psys ARGS`'s message."""
    expected = cli_error(args)
    with pytest.raises(ValueError) as e:
        function(*call_args, **kwargs)
    assert str(e.value) == expected, args


def read_csv(path):
    """A CSV as a list of dicts of floats (psys writes shortest round-trip doubles)."""
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def read_json(path):
    with open(path) as f:
        return json.load(f)
