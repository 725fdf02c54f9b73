"""psys.stability against `psys stability`: the same study (stability.csv and
energy.csv written back from psys.stability's results are the command line's,
byte for byte), the same error messages, Ctrl-C and the GIL as psys.scale's."""
import _thread
import math
import threading
import time

import numpy as np
import pytest

import psys
from conftest import assert_refused_as_cli, run_cli

COLUMNS = ["integrator", "bracket", "stable_dt", "unstable_dt", "runs", "E0", "E_end", "E_max", "unstable_because"]

CASES = [
    # found (euler, verlet) and stable at the top of the range (implicit-euler)
    ("octagon", dict(integrators=["euler", "verlet", "implicit-euler"], dt_range=(1e-4, 0.5), duration=0.5,
                     ratio=1.05)),
    # unstable at the bottom of the range (euler: empty cells), --plot-dt, --set, text forms of the lists
    ("octagon", dict(integrators="euler,rk4", dt_range="0.01:0.5", duration=0.3, ratio=1.2, plot_dt=0.002,
                     set={"spring_stiffness": 300.0}, max_growth=0.4, end_growth=0.02)),
    # a sized preset, two threads
    ("jelly", dict(n=64, integrators=["symplectic-euler", "implicit-euler"], dt_range=(1e-3, 0.05), duration=0.2,
                   ratio=1.5, threads=2)),
]


def cli_args(scene, opts, out):
    args = ["stability", str(scene), "--out", str(out), "-q"]
    for k, v in opts.items():
        if k == "set":
            for name, value in v.items():
                args += ["--set", f"{name}={value!r}"]
        elif k == "integrators" and not isinstance(v, str):
            args += ["--integrators", ",".join(v)]
        elif k == "dt_range" and not isinstance(v, str):
            args += ["--dt-range", f"{v[0]!r}:{v[1]!r}"]
        else:
            args += [f"--{k.replace('_', '-')}", str(v)]
    return args


def quoted(text):
    """A CSV field as psys writes it (csv_quote)."""
    return '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n') else text


def cell(value, digits):
    """A value of psys.stability as its CSV cell: %.6g (energy.csv: %.9g), NaN empty."""
    if isinstance(value, str):
        return quoted(value)
    if isinstance(value, int):
        return str(value)
    return "" if math.isnan(value) else "%.*g" % (digits, value)


def limits_csv(study):
    lines = [",".join(COLUMNS)]
    lines += [",".join(cell(row[k], 6) for k in COLUMNS) for row in study["limits"]]
    return "\n".join(lines) + "\n"


def energy_csv(study):
    lines = ["integrator,dt,time,energy"]
    lines += [",".join([str(r["integrator"]), cell(float(r["dt"]), 9), cell(float(r["time"]), 9),
                        cell(float(r["energy"]), 9)]) for r in study["energies"]]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("scene,opts", CASES, ids=[f"{s}-{i}" for i, (s, _) in enumerate(CASES)])
def test_study_equals_the_cli_byte_for_byte(tmp_path, scene, opts):
    out = tmp_path / "out"
    run_cli(cli_args(scene, opts, out))
    study = psys.stability(scene, **opts)
    assert set(study) == {"limits", "shared_dt", "energies"}
    assert [list(row) for row in study["limits"]] == [COLUMNS] * len(study["limits"])
    assert limits_csv(study) == (out / "stability.csv").read_text()
    assert energy_csv(study) == (out / "energy.csv").read_text()
    # The energy series: every integrator's, at the shared step, from t = 0.
    names = [row["integrator"] for row in study["limits"]]
    e = study["energies"]
    assert list(e.dtype.names) == ["integrator", "dt", "time", "energy"]
    assert list(dict.fromkeys(e["integrator"])) == names
    assert (e["dt"] == study["shared_dt"]).all()
    assert [float(e["time"][e["integrator"] == n][0]) for n in names] == [0.0] * len(names)
    if "plot_dt" in opts:
        assert study["shared_dt"] == opts["plot_dt"]


def test_a_scene_file_as_a_path(tmp_path):
    path = tmp_path / "octagon.json"
    psys.preset("octagon").save(str(path))
    opts = dict(integrators=["verlet"], dt_range=(1e-3, 0.02), duration=0.3, ratio=1.2)
    by_name = psys.stability("octagon", **opts)
    by_path = psys.stability(path, **opts)
    assert by_name["limits"][0]["bracket"] == "found"
    assert repr(by_path["limits"]) == repr(by_name["limits"])  # every float's digits (NaN is no equal of itself)
    assert np.array_equal(by_path["energies"], by_name["energies"])
    with pytest.raises(TypeError, match="must be a preset name or a scene file's path"):
        psys.stability(psys.preset("octagon"), **opts)


# Bad input: the command line's message, word for word.
BAD = [
    (["--integrators", "rk9"], dict(integrators="rk9")),
    (["--integrators", "euler,rk9"], dict(integrators=["euler", "rk9"])),
    (["--integrators", "euler,,verlet"], dict(integrators="euler,,verlet")),
    (["--dt-range", "0.1:0.01"], dict(dt_range=(0.1, 0.01))),
    (["--dt-range", "0:1"], dict(dt_range=(0, 1))),
    (["--dt-range", "1e-3"], dict(dt_range="1e-3")),
    (["--dt-range", "1e-3:20"], dict(dt_range=(1e-3, 20.0))),
    (["--duration", "-1"], dict(duration=-1.0)),
    (["--duration", "1e9"], dict(duration=1e9)),
    (["--max-growth", "-1"], dict(max_growth=-1.0)),
    (["--end-growth", "nan"], dict(end_growth=float("nan"))),
    (["--ratio", "1"], dict(ratio=1.0)),
    (["--ratio", "3"], dict(ratio=3)),
    (["--plot-dt", "1e-9"], dict(plot_dt=1e-9)),
    (["--plot-dt", "20"], dict(plot_dt=20.0)),
    (["--threads", "5000"], dict(threads=5000)),
    (["--set", "bogus=1"], dict(set={"bogus": 1.0})),
    (["--set", "time_step=-1"], dict(set=["time_step=-1"])),
    (["--set", "spring_stiffness=nan"], dict(set={"spring_stiffness": float("nan")})),
    (["--set", "spring_stiffness=-inf"], dict(set={"spring_stiffness": float("-inf")})),
    (["--set", "spring_stiffness"], dict(set="spring_stiffness")),
    # Several bad values: the one the command line's plan meets first.
    (["--set", "spring_stiffness=inf", "--threads", "5000"], dict(set={"spring_stiffness": float("inf")}, threads=5000)),
    (["--set", "x", "--ratio", "1"], dict(set=["x"], ratio=1.0)),
    (["--set", "bogus=1", "--duration", "-1"], dict(set={"bogus": 1.0}, duration=-1.0)),
]


@pytest.mark.parametrize("args,kwargs", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_raises_value_error_with_the_cli_message(args, kwargs):
    assert_refused_as_cli(["stability", "octagon", *args], psys.stability, "octagon", **kwargs)


def test_bad_scene_messages():
    for args, scene, kwargs in [(["nosuch"], "nosuch", {}), (["jelly", "--n", "2"], "jelly", dict(n=2)),
                                (["octagon", "--n", "100"], "octagon", dict(n=100)), ([""], "", {})]:
        assert_refused_as_cli(["stability", *args], psys.stability, scene, **kwargs)


def test_unknown_keyword_and_wrong_types_are_type_errors():
    with pytest.raises(TypeError, match="unexpected keyword argument 'integrator'"):
        psys.stability("octagon", integrator="verlet")  # the option is --integrators
    with pytest.raises(TypeError, match="unexpected keyword argument 'out'"):
        psys.stability("octagon", out="o")
    with pytest.raises(TypeError, match="duration="):
        psys.stability("octagon", duration="long")
    with pytest.raises(TypeError, match="dt_range="):
        psys.stability("octagon", dt_range=(1e-3, "x"))
    with pytest.raises(TypeError, match="dt_range="):
        psys.stability("octagon", dt_range=0.01)
    with pytest.raises(ValueError, match="two numbers"):
        psys.stability("octagon", dt_range=(1e-3, 1e-2, 1e-1))


def test_ctrl_c_stops_the_study():
    timer = threading.Timer(0.2, _thread.interrupt_main)
    start = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            psys.stability("octagon", dt_range=(1e-7, 1.0), duration=10.0, threads=1)  # minutes
    finally:
        timer.cancel()
    assert time.perf_counter() - start < 5.0


def test_the_gil_is_released_while_it_runs():
    ticks = []
    done = threading.Event()

    def study():
        try:
            psys.stability("octagon", integrators=["verlet"], dt_range=(5e-6, 0.05), duration=2.0, threads=1)
        finally:
            done.set()

    worker = threading.Thread(target=study)
    worker.start()
    t0 = time.perf_counter()
    while not done.is_set():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    elapsed = time.perf_counter() - t0
    worker.join()
    # Held for the whole study (about 0.5 s), the loop would not tick while it runs.
    assert elapsed > 0.1 and len(ticks) > 50 * elapsed, (len(ticks), elapsed)
