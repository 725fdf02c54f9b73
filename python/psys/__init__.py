"""psys: a data-oriented 2D particle and mass-spring simulator, from Python.

    import psys
    sim = psys.Simulation(psys.preset("octagon"), integrator="verlet")
    sim.step(1000)                  # the GIL is released while it steps
    sim.x[0] += (0.0, 0.1)          # sim.x, sim.v: (n, 2) views of the engine's arrays
    print(sim.time, sim.energy()["total"])

    summary = psys.run("octagon", integrator="midpoint", steps=2000)   # as `psys run`
    summary["final_energy"]["total"], summary["energies"]["total"]

    rows = psys.scale("gas", n=[1000, 4000], steps=20)                 # as `psys scale`
    study = psys.stability("octagon", integrators=["verlet", "rk4"])   # as `psys stability`
    results = psys.sweep([dict(scene="octagon", dt=h) for h in (1e-3, 2e-3)], client=None)
    rows = psys.accuracy("circle", dt_range=(1e-3, 1e-2), points=4)  # as `psys accuracy`

Bad values raise ValueError with the message `psys run` prints; a blow-up in
Simulation.step raises psys.BlowUp. See docs/python.md.
"""
from . import _psys
from ._psys import (BlowUp, Scene, Simulation, __version__, integrators, load_scene, parameters, preset, presets,
                    resume, scene_from_json)
from ._sweep import TaskError, sweep
from ._tables import frame, rows_to_array
from . import _tables

__all__ = ["BlowUp", "Scene", "Simulation", "TaskError", "accuracy", "frame", "integrators", "load_scene", "parameters", "preset", "presets",
           "resume", "run", "scale", "scene_from_json", "stability", "sweep"]


def run(scene, **options):
    """Runs a simulation as `psys run SCENE` does and returns its summary.

    scene: a preset name, a scene file's path or a psys.Scene.
    options, named as psys run's with underscores: integrator, dt, steps (default
    1000), duration, n, threads, set ({name: value} or ["name=value"]), external,
    collisions, area, repulsion (True/False or "on"/"off"), energy_every (default
    1), profile, and the engine options pin_threads, reorder_every, grain,
    serial_below, preconditioner, newton ("auto" or a count), newton_tolerance,
    matrix_precision, warm_start,
    require_convergence, max_memory.

    Returns a dict with summary.json's fields (scene, source, integrator,
    integrator_source, dt, steps_requested, steps, time, particles, ..., threads,
    wall_seconds, seconds_per_step, initial_energy, final_energy, solver
    (implicit-euler), blew_up, blow_up, profile (with profile=True)) plus
    'energies' (energy.csv: step, time, kinetic, potential, total) and 'final'
    (final.csv: id, x, y, vx, vy, in increasing id) as NumPy structured arrays (psys.frame makes
    a pandas DataFrame of them). A blow-up does not raise: blew_up is True and
    blow_up says where, as in summary.json. Bad input raises ValueError.
    """
    summary, energy_rows, ids, x, v = _psys._run(scene, **options)
    summary["energies"] = _tables.energies(energy_rows)
    summary["final"] = _tables.final(ids, x, v)
    return summary


def scale(scene, n, **options):
    """Times a sized preset (jelly, gas, bodies) at each size, integrator and
    thread count, as `psys scale` does, and returns the rows of its CSV as a NumPy
    structured array (full-precision numbers; NaN timings for a run that blew up,
    whose status says why).

    n: a size or a list of sizes; integrator: a name or a list (default: the
    preset's); threads: a count or a list (default 0: all cores); steps (default
    20), warmup (default 2), dt, set, and the engine options of psys.run.
    """
    return rows_to_array(_psys._scale(scene, n=n, **options))


def stability(scene, **options):
    """The stability study of `psys stability SCENE`: for each integrator, the
    largest step at which a run of `duration` stays stable, by bisection on a log
    scale over dt_range; then every integrator at one shared step, its energy
    recorded.

    scene: a preset name or a scene file's path. options, named as psys
    stability's with underscores: integrators (a name, a list or "a,b"; default
    every one), dt_range ((A, B) or "A:B"; default (1e-5, 0.1)), duration
    (default 2), max_growth (0.5), end_growth (0.01), ratio (1.01), plot_dt (the
    shared step; default the largest stable explicit step), n, set ({name:
    value} or ["name=value"]), threads (default 1).

    Returns a dict: 'limits', stability.csv's rows as a list of dicts (the same
    columns; numbers at full precision, an empty cell NaN); 'shared_dt', the
    shared step; 'energies', energy.csv (integrator, dt, time, energy) as a
    NumPy structured array. Bad values raise ValueError with psys stability's
    message.
    """
    limits, shared_dt, names, counts, points = _psys._stability(scene, **options)
    return {"limits": limits, "shared_dt": shared_dt,
            "energies": _tables.stability_energies(names, counts, shared_dt, points)}


def accuracy(scene, integrators=None, dt_range=(1e-4, 1e-2), points=6, duration=1.0, reference=None, repeats=1,
             client=None, workers=1, **options):
    """The work-precision study of `psys accuracy SCENE`: for each integrator
    (default: every one, in the table's order) and each of `points` log-spaced
    steps in dt_range=(A, B), a run to `duration`; returns accuracy.csv's rows as
    a list of dicts (the same columns and values; an empty cell is NaN, and
    wall_per_simulated_second is a timing).

    reference: a final.csv of psys run at the end of `duration` (default: the
    highest-order integrator at a step refined until its error estimate is under
    1% of the smallest error measured). repeats: timed runs of each (integrator,
    step), the median reported. The runs go through psys.sweep (client: a
    dask.distributed.Client spreads them; else `workers` at a time locally).
    options: psys.run's for every run (n, set, the toggles, threads (default 1),
    the engine options). Bad values raise ValueError with psys accuracy's message.
    """
    options = dict(options)
    options.setdefault("threads", 1)
    for key in ("integrator", "dt", "steps", "duration", "energy_every", "profile"):
        if key in options:
            raise TypeError(f"accuracy() sets {key!r} of each run itself")
    study = _psys._AccuracyStudy(scene, integrators, tuple(dt_range), points, duration, reference, repeats, options)
    while not study.done():
        runs = study.next_runs()
        tasks = [dict(options, scene=scene, integrator=r["integrator"], dt=r["dt"], steps=r["steps"], energy_every=0)
                 for r in runs]
        summaries = sweep(tasks, client=client, workers=workers)
        study.add_results([_accuracy_result(s) for s in summaries])
    return study.rows()


def _accuracy_result(summary):
    """What the study takes of a run: (x by id, final energy, blew_up, wall, evaluations, CG iterations)."""
    import numpy as np
    final = summary["final"]
    x = np.column_stack([final["x"], final["y"]])
    evaluations = summary["evaluations"]
    cg = summary.get("solver", {}).get("cg_iterations_total", 0)
    return (x, summary["final_energy"]["total"], summary["blew_up"], summary["wall_seconds"], evaluations["forces"],
            evaluations["jacobians"], cg)
