"""psys.run and psys.scale against the command line: the same numbers bit for bit,
the same summary fields, the same error messages."""
import math
import re
import os
import pickle

import numpy as np
import pytest

import psys
from conftest import assert_refused_as_cli, cli_error, read_csv, read_json, run_cli

# Timings differ from run to run; everything else must be identical.
TIMINGS = {"wall_seconds", "seconds_per_step"}
# Fields only a run with --out has (the files' own bookkeeping).
OUTPUT_ONLY = {"checkpoint", "frames", "resumed_from", "output_error", "interrupted_by"}

CASES = [
    ("octagon", dict(steps=500)),
    ("octagon", dict(integrator="midpoint", steps=300, dt=0.002)),
    ("octagon", dict(integrator="euler", steps=2000, dt=0.02)),  # blows up
    ("chain", dict(integrator="verlet", duration=0.25, set={"spring_stiffness": 500.0}, collisions="impulse")),
    ("jelly", dict(n=64, steps=40, energy_every=7, newton=2)),  # the preset's implicit-euler
    ("gas", dict(n=100, integrator="verlet", steps=150, reorder_every=50, threads=1)),
    ("circle", dict(integrator="symplectic-euler", steps=200, external="center", area=False, repulsion="off")),
]


def cli_args(scene, opts, out):
    args = ["run", scene, "--out", out, "-q"]
    for k, v in opts.items():
        if k == "set":
            for name, value in v.items():
                args += ["--set", f"{name}={value!r}"]
        elif isinstance(v, bool):
            args += [f"--{k.replace('_', '-')}", "on" if v else "off"]
        else:
            args += [f"--{k.replace('_', '-')}", str(v)]
    return args


@pytest.mark.parametrize("scene,opts", CASES, ids=[f"{s}-{i}" for i, (s, _) in enumerate(CASES)])
def test_run_equals_the_cli_bit_for_bit(tmp_path, scene, opts):
    out = str(tmp_path / "out")
    run_cli(cli_args(scene, opts, out))
    cli = read_json(os.path.join(out, "summary.json"))
    py = psys.run(scene, **opts)

    # final.csv and energy.csv, every bit.
    final = read_csv(os.path.join(out, "final.csv"))
    assert len(final) == len(py["final"])
    for row, mine in zip(final, py["final"]):
        for k in ("id", "x", "y", "vx", "vy"):
            assert float(mine[k]) == row[k], (k, row, mine)
    energies = read_csv(os.path.join(out, "energy.csv"))
    assert [int(r["step"]) for r in energies] == list(py["energies"]["step"])
    for k in ("time", "kinetic", "potential", "total"):
        assert [r[k] for r in energies] == list(py["energies"][k]), k

    # summary.json: the same fields with the same values.
    mine = {k: v for k, v in py.items() if k not in ("energies", "final")}
    assert set(cli) - OUTPUT_ONLY == set(mine)
    for k in set(mine) - TIMINGS:
        assert mine[k] == cli[k], k
    if scene == "octagon" and opts.get("integrator") == "euler":
        assert py["blew_up"] and py["blow_up"]["step"] > 0


def test_run_takes_a_scene_object_and_a_path(tmp_path):
    path = str(tmp_path / "octagon.json")
    psys.preset("octagon").save(path)
    by_name = psys.run("octagon", steps=200, integrator="verlet")
    by_path = psys.run(path, steps=200, integrator="verlet")
    by_scene = psys.run(psys.load_scene(path), steps=200, integrator="verlet")
    by_pickle = psys.run(pickle.loads(pickle.dumps(psys.preset("octagon"))), steps=200, integrator="verlet")
    for r in (by_path, by_scene, by_pickle):
        assert np.array_equal(r["final"], by_name["final"])
        assert r["final_energy"] == by_name["final_energy"]
    # --set on a Scene re-resolves the elements as it does for a file.
    a = psys.run(path, steps=100, set={"spring_stiffness": 300.0})
    b = psys.run(psys.load_scene(path), steps=100, set={"spring_stiffness": 300.0})
    c = psys.run(psys.preset("octagon").with_parameters(spring_stiffness=300.0), steps=100)
    assert np.array_equal(a["final"], b["final"]) and np.array_equal(a["final"], c["final"])


# Bad input: the CLI's message, word for word.
BAD = [
    (["octagon", "--dt", "-1"], dict(scene="octagon", dt=-1.0)),
    (["octagon", "--steps", "-5"], dict(scene="octagon", steps=-5)),
    (["octagon", "--integrator", "rk9"], dict(scene="octagon", integrator="rk9")),
    (["octagon", "--set", "time_step=-1"], dict(scene="octagon", set={"time_step": -1.0})),
    (["octagon", "--set", "bogus=1"], dict(scene="octagon", set={"bogus": 1.0})),
    (["nosuch"], dict(scene="nosuch")),
    (["jelly", "--n", "2"], dict(scene="jelly", n=2)),
    (["octagon", "--n", "100"], dict(scene="octagon", n=100)),
    (["octagon", "--threads", "5000"], dict(scene="octagon", threads=5000)),
    (["octagon", "--preconditioner", "ilu"], dict(scene="octagon", preconditioner="ilu")),
    (["octagon", "--external", "up"], dict(scene="octagon", external="up")),
    (["octagon", "--area", "maybe"], dict(scene="octagon", area="maybe")),
    (["octagon", "--energy-every", "-1"], dict(scene="octagon", energy_every=-1)),
    (["octagon", "--newton", "0"], dict(scene="octagon", newton=0)),
    (["octagon", "--newton", "201"], dict(scene="octagon", newton=201)),
    (["octagon", "--newton", "often"], dict(scene="octagon", newton="often")),
    (["octagon", "--newton-tolerance", "0"], dict(scene="octagon", newton_tolerance=0.0)),
    (["octagon", "--newton-tolerance", "nan"], dict(scene="octagon", newton_tolerance=float("nan"))),
    (["octagon", "--duration", "1e12"], dict(scene="octagon", duration=1e12)),
    (["octagon", "--duration", "nan"], dict(scene="octagon", duration=float("nan"))),
    (["octagon", "--duration", "-1"], dict(scene="octagon", duration=-1.0)),
    (["octagon", "--grain", "0"], dict(scene="octagon", grain=0)),
    (["octagon", "--reorder-every", "-1"], dict(scene="octagon", reorder_every=-1)),
    (["octagon", "--max-memory", "-1"], dict(scene="octagon", max_memory=-1.0)),
    (["octagon", "--matrix-precision", "half"], dict(scene="octagon", matrix_precision="half")),
    (["octagon", "--warm-start", "guess"], dict(scene="octagon", warm_start="guess")),
    (["jelly", "--n", "1000000", "--max-memory", "0.01"], dict(scene="jelly", n=1000000, max_memory=0.01)),
    # Several bad values: both front-ends report the same one first (the
    # request's order: steps, dt, threads, energy, engine, integrator, then the scene).
    (["octagon", "--dt", "-1", "--steps", "-5"], dict(scene="octagon", dt=-1.0, steps=-5)),
    (["octagon", "--integrator", "rk9", "--threads", "5000"], dict(scene="octagon", integrator="rk9", threads=5000)),
    (["nosuch", "--integrator", "rk9"], dict(scene="nosuch", integrator="rk9")),
    (["nosuch", "--preconditioner", "ilu", "--energy-every", "-1"],
     dict(scene="nosuch", preconditioner="ilu", energy_every=-1)),
    (["jelly", "--n", "2", "--newton", "0"], dict(scene="jelly", n=2, newton=0)),
]


@pytest.mark.parametrize("args,kwargs", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_raises_value_error_with_the_cli_message(args, kwargs):
    kwargs = dict(kwargs)
    assert_refused_as_cli(["run", *args], psys.run, kwargs.pop("scene"), **kwargs)


def test_bad_scene_file_message(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"version": 1, "particles": [{"x": [0, 0], "mass": -1}]}')
    expected = cli_error(["run", str(path)])
    with pytest.raises(ValueError) as e:
        psys.load_scene(str(path))
    assert str(e.value) == expected
    with pytest.raises(ValueError) as e:
        psys.run(str(path))
    assert str(e.value) == expected


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="unexpected keyword argument 'stepz'"):
        psys.run("octagon", stepz=10)
    with pytest.raises(TypeError):
        psys.run("octagon", steps="many")


def test_simulation_bad_values():
    scene = psys.preset("octagon")
    for kwargs, option in ((dict(dt=0.0), "--dt"), (dict(integrator="rk9"), "--integrator"),
                           (dict(threads=-1), "--threads"), (dict(warm_start="hot"), "--warm-start")):
        with pytest.raises(ValueError, match="^" + option):
            psys.Simulation(scene, **kwargs)
    sim = psys.Simulation(scene)
    sim.dt = 0.002
    sim.step(10)
    assert sim.time == pytest.approx(0.02, abs=1e-15)
    for bad in (0.0, -1.0, float("nan"), 20.0):
        with pytest.raises(ValueError):
            sim.dt = bad
    with pytest.raises(ValueError) as e:
        psys.Simulation(scene, dt=20.0)
    assert str(e.value) == cli_error(["run", "octagon", "--dt", "20"])
    with pytest.raises(ValueError, match="no such preset"):
        psys.preset("nosuch")
    with pytest.raises(ValueError, match="^--external"):
        scene.external = "sideways"
    with pytest.raises(ValueError, match="^--set: spring_stiffness: must be >= 0"):
        scene.with_parameters(spring_stiffness=-1.0)


def test_blow_up_raises_with_step_particle_reason_and_rolls_back():
    sim = psys.Simulation(psys.preset("octagon"), integrator="euler", dt=0.02)
    with pytest.raises(psys.BlowUp) as e:
        sim.step(5000)
    b = e.value
    assert isinstance(b, RuntimeError)
    assert b.step > 1 and b.reason and b.particle >= 0 and b.particle_id >= 0
    assert str(b).startswith(f"blow-up at step {b.step} ")
    assert sim.steps == b.step - 1 == b.last_good_step  # rolled back to the last good state
    assert np.isfinite(sim.x).all() and np.isfinite(sim.v).all()
    assert sim.blow_up["step"] == b.step
    with pytest.raises(psys.BlowUp):  # and refuses to go on
        sim.step()
    # The same blow-up as psys.run reports (and summary.json).
    r = psys.run("octagon", integrator="euler", dt=0.02, steps=5000)
    assert r["blew_up"] and r["blow_up"]["step"] == b.step and r["blow_up"]["reason"] == b.reason
    assert r["blow_up"]["particle"] == b.particle_id


def test_simulation_equals_run():
    r = psys.run("octagon", integrator="midpoint", steps=400)
    sim = psys.Simulation(psys.preset("octagon"), integrator="midpoint")
    for _ in range(4):
        sim.step(100)
    assert np.array_equal(sim.x[:, 0], r["final"]["x"]) and np.array_equal(sim.v[:, 1], r["final"]["vy"])
    assert sim.energy() == r["final_energy"]
    assert sim.time == r["time"] and sim.steps == 400


def test_checkpoint_and_resume_continue_bit_identically(tmp_path):
    sim = psys.Simulation(psys.preset("jelly", n=64), newton=1)
    sim.step(20)
    path = str(tmp_path / "ck.bin")
    sim.checkpoint(path)
    sim.step(20)
    again = psys.resume(path)
    assert again.steps == 20 and again.integrator == "implicit-euler"
    again.step(20)
    assert np.array_equal(again.x, sim.x) and np.array_equal(again.v, sim.v)
    assert again.solver["cg_iterations_total"] == sim.solver["cg_iterations_total"]
    with pytest.raises(ValueError):
        psys.resume(str(tmp_path / "missing.bin"))


def test_energy_profile_solver_forces():
    sim = psys.Simulation(psys.preset("jelly", n=64), profile=True)
    sim.step(5)
    e = sim.energy()
    assert set(e) == {"kinetic", "potential", "total", "potential_by_force"}
    assert e["total"] == e["kinetic"] + e["potential"]
    p = sim.profile()
    assert p["steps"] == 5 and "phases" in p
    assert sim.solver["steps"] == 5 and sim.solver["cg_iterations_total"] > 0
    f = sim.forces()
    assert f.shape == (64, 2) and f.flags.owndata
    with pytest.raises(ValueError):
        psys.Simulation(psys.preset("octagon")).profile()


def test_newton_default_counts_and_bad_types():
    jelly = psys.preset("jelly", n=400, set={"time_step": 0.05})
    auto = psys.run(jelly, steps=10)["solver"]
    assert auto["newton_iterations"] == "auto"
    assert auto["linear_solves"] >= 10 and auto["line_search_evaluations"] > 0
    assert auto["newton_unconverged_steps"] == 0
    one = psys.run(jelly, steps=10, newton=1)["solver"]
    assert one["newton_iterations"] == 1 and one["linear_solves"] == 10 and one["line_search_evaluations"] == 0
    sim = psys.Simulation(jelly, newton=3)
    sim.step(5)
    assert sim.solver["linear_solves_max"] <= 3
    for bad in (True, 2.5, None, [3]):
        with pytest.raises(TypeError, match="newton"):
            psys.Simulation(jelly, newton=bad)
    with pytest.raises(TypeError, match="newton"):
        psys.run(jelly, steps=1, newton=True)


def test_scene_attributes():
    s = psys.preset("jelly", n=100, set={"spring_damping": 0.5})
    assert s.num_particles == len(s) == 100 and s.recommended_integrator == "implicit-euler"
    assert s.spring_damping == 0.5 and s.parameters["spring_damping"] == 0.5
    assert s.time_step == psys.preset("jelly").time_step
    s.area = False
    s.external = "center"
    assert s.toggles == {"external": "center", "collisions": "force", "area": False, "repulsion": False}
    names = {p["name"] for p in psys.parameters()}
    assert "spring_stiffness" in names and {p["name"] for p in psys.presets()} >= {"octagon", "jelly", "gas"}
    assert "implicit-euler" in psys.integrators()


def test_scale_rows_have_the_cli_columns(tmp_path):
    out = str(tmp_path / "scale.csv")
    run_cli(["scale", "gas", "--n", "64,100", "--steps", "3", "--warmup", "1", "--threads", "1", "--out", out, "-q"])
    with open(out) as f:
        header = f.readline().strip().split(",")
    rows = psys.scale("gas", n=[64, 100], steps=3, warmup=1, threads=1)
    assert list(rows.dtype.names) == header
    assert list(rows["particles"]) == [64, 100] and (rows["status"] == "ok").all()
    assert (rows["steps"] == 3).all() and (rows["seconds_per_step"] > 0).all()
    with pytest.raises(ValueError) as e:
        psys.scale("octagon", n=10)
    assert str(e.value) == cli_error(["scale", "octagon", "--n", "10"])
    with pytest.raises(ValueError) as e:
        psys.scale("gas", n="10,x")
    assert str(e.value) == cli_error(["scale", "gas", "--n", "10,x"])


# psys.scale's bad values, alone and several at once: the message psys scale
# prints, for the value its plan meets first (set= is checked where --set is).
SCALE_BAD = [
    (["--n", "100", "--steps", "0"], dict(n=100, steps=0)),
    (["--n", "100", "--set", "spring_stiffness=nan"], dict(n=100, set={"spring_stiffness": float("nan")})),
    (["--n", "100", "--set", "bogus=1"], dict(n=100, set={"bogus": 1.0})),
    (["--n", "100", "--set", "k"], dict(n=100, set=["k"])),
    (["--n", "100", "--steps", "0", "--set", "spring_stiffness=inf"],
     dict(n=100, steps=0, set={"spring_stiffness": float("inf")})),
    (["--n", "100", "--dt", "-1", "--set", "k"], dict(n=100, dt=-1.0, set="k")),
    (["--n", "2", "--warmup", "-1"], dict(n=2, warmup=-1)),
]


@pytest.mark.parametrize("args,kwargs", SCALE_BAD, ids=[" ".join(a) for a, _ in SCALE_BAD])
def test_scale_bad_input_raises_value_error_with_the_cli_message(args, kwargs):
    assert_refused_as_cli(["scale", "jelly", *args], psys.scale, "jelly", **kwargs)


def test_checkpoint_and_save_refuse_paths_that_cannot_take_the_file(tmp_path):
    # A bad path is a ValueError naming it, like the reads' (psys.resume), and
    # nothing is left behind: no temporary beside the directory.
    sim = psys.Simulation(psys.preset("octagon"))
    (tmp_path / "adir").mkdir()
    cases = {tmp_path / "adir": "is a directory", tmp_path / "missing" / "ck.bin": "does not exist",
             "/proc/ck.bin": "cannot be written"}
    for bad, why in cases.items():
        with pytest.raises(ValueError, match="^checkpoint: .*" + why):
            sim.checkpoint(str(bad))
        with pytest.raises(ValueError, match="^save: .*" + why):
            psys.preset("octagon").save(str(bad))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir"]
    assert list((tmp_path / "adir").iterdir()) == []
