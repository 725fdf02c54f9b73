"""psys: a data-oriented 2D particle and mass-spring simulator, from Python.

    import psys
    sim = psys.Simulation(psys.preset("octagon"), integrator="verlet")
    sim.step(1000)                  # the GIL is released while it steps
    sim.x[0] += (0.0, 0.1)          # sim.x, sim.v: (n, 2) views of the engine's arrays
    print(sim.time, sim.energy()["total"])

    summary = psys.run("octagon", integrator="midpoint", steps=2000)   # as `psys run`
    summary["final_energy"]["total"], summary["energies"]["total"]

    rows = psys.scale("gas", n=[1000, 4000], steps=20)                 # as `psys scale`
    results = psys.sweep([dict(scene="octagon", dt=h) for h in (1e-3, 2e-3)], client=None)

Bad values raise ValueError with the message `psys run` prints; a blow-up in
Simulation.step raises psys.BlowUp. See docs/python.md.
"""
from . import _psys
from ._psys import (BlowUp, Scene, Simulation, __version__, integrators, load_scene, parameters, preset, presets,
                    resume, scene_from_json)
from ._sweep import TaskError, sweep
from ._tables import frame, rows_to_array
from . import _tables

__all__ = ["BlowUp", "Scene", "Simulation", "TaskError", "frame", "integrators", "load_scene", "parameters", "preset", "presets",
           "resume", "run", "scale", "scene_from_json", "sweep"]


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
