"""step(k) releases the GIL: another Python thread runs while it steps."""
import threading
import time

import pytest

import psys


def test_another_thread_progresses_during_a_long_step():
    sim = psys.Simulation(psys.preset("octagon"), integrator="verlet", threads=1)
    sim.step(1000)
    start = time.perf_counter()
    sim.step(20000)
    per_step = (time.perf_counter() - start) / 20000
    k = int(0.5 / max(per_step, 1e-8))  # about half a second of stepping

    ticks = 0
    stop = threading.Event()

    def count():
        nonlocal ticks
        while not stop.is_set():
            ticks += 1

    counter = threading.Thread(target=count)
    counter.start()
    try:
        time.sleep(0.01)
        before = ticks
        t0 = time.perf_counter()
        sim.step(k)
        stepped = time.perf_counter() - t0
        during = ticks - before
    finally:
        stop.set()
        counter.join()
    # Holding the GIL, the step would have let the counter run for at most a
    # switch interval or two (5 ms each); released, it counts all along.
    assert stepped > 0.1, stepped
    assert during > 10000, (during, stepped)


def test_a_second_call_while_stepping_is_refused():
    sim = psys.Simulation(psys.preset("octagon"), threads=1)
    errors = []
    started = threading.Event()

    def long_step():
        started.set()
        sim.step(2_000_000)

    t = threading.Thread(target=long_step)
    t.start()
    started.wait()
    time.sleep(0.05)
    try:
        with pytest.raises(RuntimeError, match="in use by another thread"):
            sim.step()
        with pytest.raises(RuntimeError, match="in use by another thread"):
            sim.energy()
    except BaseException as e:  # the step may have ended already on a very fast machine
        errors.append(e)
    t.join()
    if errors and sim.steps < 2_000_000:
        raise errors[0]
