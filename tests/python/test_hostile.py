"""The Python module against hostile use: objects made without their
constructor, arbitrary arguments and states (Hypothesis), limits, concurrent
use, Ctrl-C, what save / pickle / checkpoint keep, messages, and sweeps whose
tasks fail. Every call must return or raise an Exception: never crash, hang or
read without end."""
import math
import os
import pickle
import signal
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import psys
from conftest import cli_error

# No example database in the source tree: each run draws its examples afresh.
settings.register_profile("psys", database=None)
settings.load_profile("psys")

# ---------------------------------------------------------------------------
# Objects made by __new__ without __init__ (a segfault before).


def _members(cls):
    return [n for n in dir(cls) if not n.startswith("__") or n in ("__repr__", "__len__", "__getstate__")]


@pytest.mark.parametrize("cls", [psys.Simulation, psys.Scene])
def test_every_member_of_an_uninitialised_object_raises(cls):
    obj = cls.__new__(cls)
    tried = 0
    for name in _members(cls):
        attr = getattr(type(obj), name, None)
        if isinstance(attr, property):
            with pytest.raises(TypeError, match="never initialised"):
                getattr(obj, name)
            tried += 1
        elif callable(attr):
            # Called with what it would take: any failure must be an exception.
            for args in ((), (1,), ("x",), (psys.preset("single"),)):
                try:
                    attr(obj, *args)
                except TypeError:
                    pass
            tried += 1
    assert tried > 10
    with pytest.raises(TypeError, match="never initialised"):
        repr(obj)
    with pytest.raises(TypeError, match="never initialised"):
        len(obj)


def test_an_uninitialised_scene_is_refused_where_a_scene_is_taken():
    bad = psys.Scene.__new__(psys.Scene)
    for call in (lambda: psys.Simulation(bad), lambda: psys.run(bad, steps=1), lambda: pickle.dumps(bad),
                 lambda: bad.to_json(), lambda: bad.copy(), lambda: psys.sweep([dict(scene=bad, steps=1)])):
        with pytest.raises(TypeError, match="never initialised"):
            call()


# ---------------------------------------------------------------------------
# Arbitrary arguments and states: an exception or a result, never a crash.

values = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-2**70, max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.binary(max_size=8), st.lists(st.integers(-3, 3), max_size=3),
    st.dictionaries(st.text(max_size=6), st.floats(), max_size=2),
    st.sampled_from(["auto", "gravity", "on", "off", "impulse", "amg", "", "\x00", "é", "../x", "/dev/zero",
                     "octagon", "jelly", "-1", "1e308", "nan"]))

SIM_METHODS = ["step", "energy", "forces", "reorder", "checkpoint", "profile"]
SIM_SETTERS = ["dt", "x", "v", "external", "collisions", "area", "repulsion"]
SCENE_SETTERS = ["name", "x", "v", "external", "collisions", "area", "repulsion"]


@settings(max_examples=200, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(preset=st.sampled_from(["single", "chain", "octagon", "triangle", "gas", "bodies"]),
       ops=st.lists(st.tuples(st.sampled_from(SIM_METHODS + SIM_SETTERS + ["scene", "view"]), values),
                    min_size=1, max_size=8))
def test_a_simulation_survives_arbitrary_calls(tmp_path_factory, preset, ops):
    scene = psys.preset(preset, n=64) if preset in ("gas", "bodies") else psys.preset(preset)
    sim = psys.Simulation(scene, threads=1)
    d = tmp_path_factory.mktemp("ops")
    for op, arg in ops:
        try:
            if op == "step":
                sim.step(arg % 21 if isinstance(arg, int) and not isinstance(arg, bool) and arg > 0 else arg)
            elif op == "checkpoint":
                # Into the test's directory only: arbitrary text becomes a name inside it.
                target = (str(d / "c.bin") if arg is None else f"{d}/{arg}" if isinstance(arg, str) and arg else
                          os.fsencode(str(d)) + b"/" + arg if isinstance(arg, bytes) and arg else arg)
                sim.checkpoint(target)
                if arg is None:
                    psys.resume(str(d / "c.bin"), threads=1)
            elif op == "scene":
                pickle.loads(pickle.dumps(sim.scene))
            elif op == "view":
                sim.x[...] = arg if isinstance(arg, float) else 0.5
            elif op in SIM_METHODS:
                getattr(sim, op)(arg)  # step, checkpoint handled above: none of these writes a file
            else:
                setattr(sim, op, arg)
        except psys.BlowUp:
            pass
        except Exception as e:  # bad input: a Python exception with a message
            assert isinstance(e, (ValueError, TypeError, RuntimeError, OverflowError)), repr(e)
            assert "PYBIND11" not in str(e)
    repr(sim)


@settings(max_examples=150, deadline=None, database=None)
@given(setter=st.sampled_from(SCENE_SETTERS), value=values, op=st.sampled_from(["save", "pickle", "run", "json"]))
def test_a_scene_survives_arbitrary_states(tmp_path_factory, setter, value, op):
    s = psys.preset("chain")
    try:
        if setter in ("x", "v") and isinstance(value, float):
            getattr(s, setter)[1] = value
        else:
            setattr(s, setter, value)
    except (ValueError, TypeError):
        pass
    path = str(tmp_path_factory.mktemp("scene") / "s.json")
    try:
        if op == "save":
            s.save(path)
            back = psys.load_scene(path)
            assert back.to_json() == s.to_json()
        elif op == "pickle":
            back = pickle.loads(pickle.dumps(s))
            assert back.to_json() == s.to_json()
        elif op == "run":
            psys.run(s, steps=2, threads=1)
        else:
            psys.scene_from_json(s.to_json())
    except (ValueError, TypeError):
        pass
    assert not os.path.exists(path) or op == "save"


@settings(max_examples=150, deadline=None, database=None)
@given(kwargs=st.dictionaries(st.sampled_from(
    ["integrator", "dt", "steps", "duration", "n", "threads", "set", "external", "collisions", "area", "repulsion",
     "energy_every", "profile", "preconditioner", "newton", "newton_tolerance", "matrix_precision", "warm_start",
     "reorder_every", "max_memory", "grain", "serial_below", "bogus"]), values, max_size=4),
    scene=st.one_of(st.sampled_from(["octagon", "gas", "jelly", "chain", "nonexistent"]), values))
def test_run_survives_arbitrary_arguments(scene, kwargs):
    kwargs.setdefault("steps", 2)
    kwargs.pop("duration", None)
    # Valid but costly values kept small (the test is about bad ones).
    for key, low, high in (("steps", None, 20), ("n", None, 300), ("threads", None, 2), ("newton", None, 4),
                           ("grain", 64, None), ("serial_below", None, 10**6)):
        v = kwargs.get(key)
        if isinstance(v, int) and not isinstance(v, bool):
            if high is not None and v > high:
                kwargs[key] = high
            if low is not None and 0 < v < low:
                kwargs[key] = low
    try:
        r = psys.run(scene, **kwargs)
        assert r["steps"] >= 0
    except (ValueError, TypeError) as e:
        assert "PYBIND11" not in str(e) and str(e)


# ---------------------------------------------------------------------------
# Limits applied as the command line applies them.


def test_resume_reads_a_device_only_to_the_limit():
    t = time.monotonic()
    for path in ("/dev/zero", "/dev/urandom"):
        with pytest.raises(ValueError, match=path):
            psys.resume(path, max_memory=0.01)
    assert time.monotonic() - t < 60  # bounded (reading /dev/zero without end never returns)


def test_memory_limits_are_checked_and_cover_the_energy_rows():
    with pytest.raises(ValueError, match="energy_every"):
        psys.run("origin", steps=3_000_000, energy_every=1, max_memory=0.01)
    assert psys.run("origin", steps=3000, energy_every=1, max_memory=0.01)["steps"] == 3000
    for bad in (-1, float("nan"), float("inf"), 2.0**21):
        with pytest.raises(ValueError, match="max_memory"):
            psys.load_scene("/nonexistent.json", max_memory=bad)
        with pytest.raises(ValueError, match="max_memory"):
            psys.resume("/nonexistent.bin", max_memory=bad)
        with pytest.raises(ValueError, match="max-memory|max_memory"):
            psys.run("octagon", steps=1, max_memory=bad)


# ---------------------------------------------------------------------------
# Every member guarded while a step runs in another thread.


def test_every_member_raises_while_another_thread_steps():
    sim = psys.Simulation(psys.preset("bodies", n=3000), reorder_every=1, threads=1)
    members = ["scene", "time", "steps", "dt", "solver", "blow_up", "x", "v", "ids", "mass", "integrator", "threads",
               "reorders", "external", "repulsion"]
    refused = {m: 0 for m in members}
    errors = []

    def stepper():
        try:
            sim.step(400)
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    t = threading.Thread(target=stepper)
    t.start()
    while t.is_alive():
        for m in members:
            try:
                value = getattr(sim, m)
            except RuntimeError as e:
                assert "in use by another thread" in str(e)
                refused[m] += 1
                continue
            if m == "scene":  # a copy taken between steps is whole
                assert len(set(value.ids.tolist())) == len(value)
        try:
            len(sim)
        except RuntimeError:
            pass
        assert "psys.Simulation" in repr(sim)
    t.join()
    assert not errors
    assert sum(refused.values()) > 0
    # Between steps, every member answers.
    for m in members:
        getattr(sim, m)
    assert len(set(sim.scene.ids.tolist())) == len(sim)


# ---------------------------------------------------------------------------
# Ctrl-C answered within a bounded time, whatever a step costs.


def _interrupt_after(seconds):
    timer = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    return timer


def test_ctrl_c_stops_a_long_step_promptly():
    sim = psys.Simulation(psys.preset("jelly", n=16384), threads=1)
    sim.step(1)  # the first step's set-up out of the way
    start = time.monotonic()
    _interrupt_after(0.3)
    with pytest.raises(KeyboardInterrupt):
        sim.step(10**7)
    # About a step (~10-60 ms here, more under sanitizers) plus 0.05 s after the
    # signal; checking every 1024 steps took about 17 s on this scene.
    assert time.monotonic() - start < 5.0
    steps = sim.steps
    sim.step(1)  # usable afterwards
    assert sim.steps == steps + 1


def test_ctrl_c_stops_a_run_and_a_threaded_sweep_promptly():
    start = time.monotonic()
    _interrupt_after(0.3)
    with pytest.raises(KeyboardInterrupt):
        psys.run("jelly", n=16384, steps=10**6, threads=1, energy_every=0)
    assert time.monotonic() - start < 5.0
    tasks = [dict(scene="jelly", n=16384, steps=10**6, threads=1, energy_every=0) for _ in range(4)]
    start = time.monotonic()
    _interrupt_after(0.5)
    with pytest.raises(KeyboardInterrupt):
        psys.sweep(tasks, workers=2)
    assert time.monotonic() - start < 5.0


# ---------------------------------------------------------------------------
# What is saved is what was simulated: refused, or kept exactly.


def test_a_velocity_on_a_locked_particle_is_refused_everywhere(tmp_path):
    s = psys.preset("chain")
    assert s.locked[0]
    s.v[0] = (10, 10)
    path = tmp_path / "chain.json"
    for call in (lambda: s.save(path), lambda: pickle.dumps(s), lambda: psys.run(s, steps=3),
                 lambda: psys.Simulation(s)):
        with pytest.raises(ValueError, match=r"particles\[0\]\.v.*locked"):
            call()
    assert not path.exists()
    sim = psys.Simulation(psys.preset("chain"))
    sim.v[0] = (1, 0)
    with pytest.raises(ValueError, match="locked"):
        sim.checkpoint(tmp_path / "c.bin")
    assert not (tmp_path / "c.bin").exists()


def test_states_resume_would_refuse_are_not_written(tmp_path):
    for name, row, value, match in (("octagon", 2, (1e6, 0), "escape_radius"), ("octagon", 0, (np.nan, 0), "finite"),
                                    ("gas", 5, (np.inf, 1), "finite")):
        sim = psys.Simulation(psys.preset(name, n=64) if name == "gas" else psys.preset(name))
        sim.x[row] = value
        with pytest.raises(ValueError, match=match):
            sim.checkpoint(tmp_path / "c.bin")
        assert not (tmp_path / "c.bin").exists()
        s = psys.preset(name, n=64) if name == "gas" else psys.preset(name)
        s.x[row] = value
        with pytest.raises(ValueError, match=match):
            s.save(tmp_path / "s.json")
        with pytest.raises(ValueError, match=match):
            pickle.dumps(s)
        assert not (tmp_path / "s.json").exists()


def test_pickling_and_saving_keep_what_is_simulated(tmp_path):
    s = psys.preset("chain")
    s.v[3] = (0.25, -1.5)
    s.x[2] += (1e-3, 0)
    s.name = "moved chain"
    s.save(tmp_path / "c.json")
    runs = [psys.run(t, steps=200) for t in (s, pickle.loads(pickle.dumps(s)), psys.load_scene(tmp_path / "c.json"))]
    for r in runs[1:]:
        assert np.array_equal(r["final"]["x"], runs[0]["final"]["x"])
        assert np.array_equal(r["final"]["vx"], runs[0]["final"]["vx"])


# ---------------------------------------------------------------------------
# Messages that say what is wrong.


def test_messages_name_the_problem_in_printable_text(tmp_path):
    with pytest.raises(ValueError) as e:
        psys.scene_from_json("é")
    assert str(e.value) and "\\xc3" in str(e.value)
    with pytest.raises(ValueError, match=r"gas\\x00"):
        psys.preset("gas\x00")
    with pytest.raises(ValueError, match=r"\\x1b"):
        psys.preset("\x1b]0;title\x07")
    bad_name = os.fsdecode(b"/tmp/\xff\xfe-no-such.json")
    with pytest.raises(ValueError, match="no such file"):
        psys.load_scene(bad_name)
    for call, what in ((lambda: psys.Simulation(psys.preset("octagon")).checkpoint(""), "checkpoint"),
                       (lambda: psys.preset("octagon").save(""), "save")):
        with pytest.raises(ValueError, match=f"{what}: empty path"):
            call()
    for bad in ([5], [None], 5, {1: 2.0}, {"gravity": "a"}, {"gravity": None}, {"gravity": True}):
        with pytest.raises(TypeError, match="set") as e:
            psys.run("octagon", set=bad, steps=1)
        assert "PYBIND11" not in str(e.value)
    for bad in (None, 5, 1.5, ["octagon"], b"octagon"):
        with pytest.raises(TypeError, match="scene"):
            psys.run(bad, steps=1)


def test_a_blow_up_message_says_a_force_is_not_finite():
    sim = psys.Simulation(psys.preset("octagon"))
    sim.x[0] = (np.nan, 0)
    with pytest.raises(psys.BlowUp) as e:
        sim.step(1)
    assert "nan N" not in str(e.value)


def test_a_nul_byte_ends_no_scene_file(tmp_path):
    text = psys.preset("octagon").to_json()
    for tail in ("\0garbage", "\0", "\0{}"):
        with pytest.raises(ValueError, match="NUL"):
            psys.scene_from_json(text + tail)
        path = tmp_path / "nul.json"
        path.write_bytes((text + tail).encode())
        with pytest.raises(ValueError, match="NUL"):
            psys.load_scene(path)
        assert "NUL" in cli_error(["run", str(path), "--steps", "1", "--out", str(tmp_path / "o")])
        assert not (tmp_path / "o").exists()


def test_derived_parameter_overflow_is_bad_input(tmp_path):
    for sets in (["repulsion_radius=1.7e308"], ["repulsion_radius=1e308", "repulsion_skin=1"],
                 ["repulsion_radius=1e200"]):
        name = sets[0].split("=")[0]
        with pytest.raises(ValueError, match=f"parameters.{name}"):
            psys.run("gas", n=200, set=sets, steps=1)
        args = ["run", "gas", "--n", "200", "--steps", "1", "--out", str(tmp_path / "o")]
        for s in sets:
            args += ["--set", s]
        message = cli_error(args)
        assert f"parameters.{name}" in message and "internal" not in message
        assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------
# Sweeps name the failing task and can return the others.


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_task_is_named_and_the_others_kept(workers):
    good = dict(scene="octagon", steps=5)
    tasks = [good, dict(scene="octagon", dt=-1), good, dict(scene="nonexistent-preset")]
    with pytest.raises(ValueError) as e:
        psys.sweep(tasks, workers=workers)
    assert "sweep task 1" in str(e.value) and "--dt" in str(e.value) and "'dt': -1" in str(e.value)
    assert e.value.index == 1 and e.value.task == tasks[1]
    results = psys.sweep(tasks, workers=workers, errors="return")
    assert [isinstance(r, Exception) for r in results] == [False, True, False, True]
    assert results[0]["steps"] == 5 and results[2]["final_energy"] == results[0]["final_energy"]
    assert "sweep task 3" in str(results[3])
    for bad in ([5], ["octagon"], [dict(steps=1)]):
        with pytest.raises((TypeError, ValueError), match="task"):
            psys.sweep(bad)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers"):
            psys.sweep([good], workers=bad)
    with pytest.raises(ValueError, match="errors"):
        psys.sweep([good], errors="ignore")


def test_the_command_line_prints_no_control_characters(tmp_path):
    from conftest import run_cli
    s = psys.preset("octagon")
    s.name = "evil\x1b]0;title\x07\x1b[2J"
    s.save(tmp_path / "evil.json")
    for args in (["\x1b[2Jbogus"], ["run", str(tmp_path / "evil.json"), "--steps", "2"],
                 ["run", "octagon", "--bogus\x1b[2J"], ["run", "gas\x1b[2J", "--steps", "1"],
                 ["run", "octagon", "--steps", "1", "--set", "gravity\x07=1"]):
        code, err = run_cli(args, check=False)
        assert "\x1b" not in err and "\x07" not in err, (args, err)
        assert "\\x1b" in err or "\\x07" in err, (args, err)
