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

    # The other thread notes the time as often as it can. Holding the GIL, the
    # step would let it run at most one switch interval (5 ms) after the call
    # began; released, it goes on all along.
    stamps = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            stamps.append(time.perf_counter())

    counter = threading.Thread(target=count)
    counter.start()
    try:
        time.sleep(0.01)
        t0 = time.perf_counter()
        sim.step(k)
        t1 = time.perf_counter()
    finally:
        stop.set()
        counter.join()
    assert t1 - t0 > 0.1, t1 - t0
    inside = [t for t in stamps if t0 + 0.02 < t < t1 - 0.02]
    assert len(inside) > 100, (len(inside), t1 - t0)
    # and not in one burst: it ran through the whole step
    assert inside[-1] - inside[0] > 0.5 * (t1 - t0 - 0.04), (inside[0] - t0, t1 - inside[-1])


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


def test_ctrl_c_stops_a_long_step_after_a_whole_step():
    import _thread
    sim = psys.Simulation(psys.preset("octagon"), threads=1)
    timer = threading.Timer(0.2, _thread.interrupt_main)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            sim.step(10**9)  # minutes: only the interrupt ends it
    finally:
        timer.cancel()
    assert 0 < sim.steps < 10**9  # stopped between whole steps
    assert sim.time == pytest.approx(sim.steps * sim.dt, rel=1e-9)
    sim.step(10)  # and it goes on from there
