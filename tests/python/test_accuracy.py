"""psys.accuracy returns the rows of `psys accuracy`'s accuracy.csv (the same
columns and values, the timing aside), its runs made through psys.sweep."""
import csv
import math

import pytest

import psys
from conftest import psys_binary, run_cli

TIMING = set(psys._psys._AccuracyStudy.timing_columns())
STUDY = dict(integrators=["euler", "verlet", "rk4"], dt_range=(1e-3, 4e-3), points=3, duration=0.5)


def cli_rows(tmp_path, *extra):
    out = tmp_path / "acc"
    run_cli(["accuracy", "circle", "--integrators", ",".join(STUDY["integrators"]), "--dt-range",
             f"{STUDY['dt_range'][0]}:{STUDY['dt_range'][1]}", "--points", str(STUDY["points"]), "--duration",
             str(STUDY["duration"]), "-q", "--out", str(out), *extra])
    with open(out / "accuracy.csv", newline="") as f:
        return list(csv.DictReader(f))


def same_cell(text, value):
    """A CSV cell and psys.accuracy's value of it: the same number (empty: NaN) or text."""
    if isinstance(value, str):
        return text == value
    if text == "":
        return isinstance(value, float) and math.isnan(value)
    return float(text) == value and type(value)(text) == value


def assert_same(csv_rows, rows):
    assert len(rows) == len(csv_rows) > 0
    for c, r in zip(csv_rows, rows):
        assert list(r) == list(c)  # the same columns in the same order
        for k in c:
            assert k in TIMING or same_cell(c[k], r[k]), (k, c[k], r[k])
    assert TIMING == {"wall_per_simulated_second"}


def test_rows_equal_the_command_lines(tmp_path):
    psys_binary()
    rows = psys.accuracy("circle", **STUDY)
    assert_same(cli_rows(tmp_path), rows)
    assert {r["integrator"] for r in rows} == set(STUDY["integrators"])
    assert all(r["stable"] == 1 and r["max_error"] > 0 for r in rows)
    assert rows[0]["reference"] == "rk4"


def test_rows_through_a_sweep_on_two_workers(tmp_path):
    psys_binary()
    assert_same(cli_rows(tmp_path), psys.accuracy("circle", workers=2, **STUDY))


def test_rows_against_a_reference_file(tmp_path):
    psys_binary()
    run_cli(["run", "circle", "--integrator", "rk4", "--dt", "1e-4", "--duration", "0.5", "--out", str(tmp_path / "ref")])
    ref = tmp_path / "ref" / "final.csv"
    rows = psys.accuracy("circle", reference=ref, **STUDY)
    assert_same(cli_rows(tmp_path, "--reference", str(ref)), rows)
    assert rows[0]["reference"] == str(ref) and math.isnan(rows[0]["reference_dt"])


def test_a_blow_up_is_an_unstable_row():
    rows = psys.accuracy("octagon", integrators="euler", dt_range=(2e-4, 0.05), points=2, duration=1.0)
    assert [r["stable"] for r in rows] == [1, 0]
    assert math.isnan(rows[1]["max_error"]) and rows[1]["in_fit"] == 0


@pytest.mark.parametrize("bad, option", [
    (dict(points=1), "--points"),
    (dict(dt_range=(0.1, 0.01)), "--dt-range"),
    (dict(integrators=["verlet", "verlet"]), "--integrators"),
    (dict(integrators="rk9"), "--integrators"),
    (dict(repeats=0), "--repeats"),
    (dict(duration=-1.0), "--duration"),
    (dict(reference="/nonexistent/final.csv"), "--reference"),
])
def test_bad_values_raise_naming_the_option(bad, option):
    args = dict(STUDY, **bad)
    with pytest.raises(ValueError, match=option):
        psys.accuracy("circle", **args)


def test_the_study_sets_each_runs_step_itself():
    with pytest.raises(TypeError, match="dt"):
        psys.accuracy("circle", dt=0.01, **STUDY)


def test_a_study_made_without_init_is_refused():
    cls = psys._psys._AccuracyStudy
    study = cls.__new__(cls)
    for name in ("done", "next_runs", "rows", "csv"):
        with pytest.raises(TypeError, match="never initialised"):
            getattr(study, name)()
    with pytest.raises(TypeError, match="never initialised"):
        study.add_results([])
