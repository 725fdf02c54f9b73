"""sim.x / sim.v are views of the engine's arrays, not copies."""
import gc

import numpy as np
import pytest

import psys


def address(a):
    return a.__array_interface__["data"][0]


def test_shape_dtype_strides():
    sim = psys.Simulation(psys.preset("octagon"))
    for a in (sim.x, sim.v):
        assert a.shape == (9, 2) and a.dtype == np.float64 and a.strides == (16, 8)
        assert not a.flags.owndata and a.flags.writeable
    assert sim.ids.dtype == np.int32 and list(sim.ids) == list(range(9))
    assert sim.mass.shape == (9,) and sim.locked.dtype == np.bool_
    assert sim.springs.shape == (16, 2) and sim.triangles.shape == (8, 3)
    for a in (sim.ids, sim.mass, sim.radius, sim.locked, sim.springs, sim.triangles):
        assert not a.flags.writeable
        with pytest.raises(ValueError):
            a[0] = 0


def test_same_buffer_across_steps_and_the_view_follows_the_engine():
    sim = psys.Simulation(psys.preset("octagon"), integrator="verlet")
    x, v = sim.x, sim.v
    ax, av = address(x), address(v)
    before = x.copy()
    sim.step(100)
    assert address(sim.x) == ax and address(sim.v) == av
    assert not np.array_equal(x, before)  # the old view sees the new state
    assert np.array_equal(x, sim.x) and np.array_equal(v, sim.v)
    assert np.array_equal(x, sim.scene.x)


def test_writes_reach_the_engine():
    # One particle at rest, gravity only (and viscous damping, zero at rest):
    # symplectic Euler from x0 moves it to x0 + h (h g) exactly.
    sim = psys.Simulation(psys.preset("origin"), integrator="symplectic-euler")
    sim.x[0] = (0.25, 0.5)
    sim.v[0] = (0.0, 0.0)
    h, g = sim.dt, sim.scene.gravity
    sim.step()
    v1 = 0.0 + h * (-g)
    assert sim.v[0, 1] == pytest.approx(v1, rel=1e-12)
    assert sim.x[0, 0] == 0.25 and sim.x[0, 1] == pytest.approx(0.5 + h * v1, rel=1e-12)
    # Velocity writes too: thrown sideways, it moves sideways.
    sim.v[0, 0] = 2.0
    sim.step()
    assert sim.x[0, 0] > 0.25


def test_assigning_a_whole_array_copies_into_the_same_buffer():
    sim = psys.Simulation(psys.preset("octagon"))
    x = sim.x
    ax = address(x)
    flipped = x[::-1].copy()
    sim.x = x[::-1]  # a view of the very buffer it is copied into
    assert address(sim.x) == ax and np.array_equal(x, flipped)
    sim.v = np.zeros((9, 2))
    assert (sim.v == 0).all()
    with pytest.raises(ValueError, match="expected an array of shape"):
        sim.x = np.zeros((3, 2))


def test_energy_sees_written_positions():
    sim = psys.Simulation(psys.preset("origin"))
    e0 = sim.energy()["potential_by_force"]["gravity"]
    sim.x[0, 1] += 0.5
    e1 = sim.energy()["potential_by_force"]["gravity"]
    assert e1 - e0 == pytest.approx(sim.mass[0] * sim.scene.gravity * 0.5)


def test_reorder_permutes_in_place():
    sim = psys.Simulation(psys.preset("gas", n=100), integrator="verlet", reorder_every=0)
    sim.step(5)
    x = sim.x
    ax = address(x)
    by_id = {int(i): tuple(p) for i, p in zip(sim.ids, x)}
    sim.reorder()
    assert sim.reorders == 1
    assert address(sim.x) == ax
    assert sorted(sim.ids) == list(range(100)) and list(sim.ids) != list(range(100))
    assert {int(i): tuple(p) for i, p in zip(sim.ids, x)} == by_id  # rows moved, ids with them


def test_views_survive_automatic_reorders():
    sim = psys.Simulation(psys.preset("gas", n=100), integrator="verlet", reorder_every=10)
    x = sim.x
    ax = address(x)
    sim.step(30)
    assert sim.reorders == 3 and address(sim.x) == ax and np.array_equal(x, sim.x)


def test_a_view_keeps_the_simulation_alive():
    sim = psys.Simulation(psys.preset("octagon"))
    sim.step(10)
    x = sim.x
    expected = x.copy()
    del sim
    gc.collect()
    assert np.array_equal(x, expected)
    assert x.base is not None


def test_blow_up_rollback_writes_into_the_same_buffer():
    sim = psys.Simulation(psys.preset("octagon"), integrator="euler", dt=0.05)
    x = sim.x
    ax = address(x)
    with pytest.raises(psys.BlowUp):
        sim.step(10000)
    assert address(sim.x) == ax and np.isfinite(x).all()


def test_scene_views():
    s = psys.preset("triangle")
    assert s.x.shape == (3, 2) and s.x.base is not None
    s.x[0, 0] = 0.125
    assert s.copy().x[0, 0] == 0.125
    s.x = np.zeros((3, 2))
    assert (s.x == 0).all()
    with pytest.raises(ValueError):
        s.x = np.zeros((2, 2))
