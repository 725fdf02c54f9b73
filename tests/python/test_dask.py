"""psys.sweep on a Dask LocalCluster (2 worker processes on localhost) gives the
same results as the same runs done directly."""
import numpy as np
import pytest

import psys

distributed = pytest.importorskip("distributed")

TIMINGS = {"wall_seconds", "seconds_per_step"}


def tasks():
    return [
        dict(scene="octagon", integrator=i, steps=300, energy_every=10)
        for i in ("euler", "symplectic-euler", "midpoint", "verlet", "implicit-euler")
    ] + [
        dict(scene="jelly", n=64, steps=20, threads=1),
        dict(scene=psys.preset("chain").with_parameters(spring_stiffness=200.0), steps=200),  # a Scene, pickled
        dict(scene="octagon", integrator="euler", dt=0.02, steps=3000),  # blows up
    ]


def same(a, b):
    assert set(a) == set(b)
    for k in set(a) - TIMINGS:
        if isinstance(a[k], np.ndarray):
            assert np.array_equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                                       dashboard_address=None, silence_logs=40)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_dask_sweep_equals_the_direct_runs(client):
    direct = [psys.run(t.pop("scene"), **t) for t in tasks()]
    local = psys.sweep(tasks())
    remote = psys.sweep(tasks(), client=client)
    assert len(remote) == len(direct) == len(local)
    for d, l, r in zip(direct, local, remote):
        same(d, l)
        same(d, r)
    assert remote[-1]["blew_up"] and not remote[0]["blew_up"]
    # Both workers took part (each task is a whole run on one of them).
    assert len(client.scheduler_info()["workers"]) == 2


def test_dask_sweep_of_scaling_runs(client):
    t = [dict(command="scale", scene="gas", n=[64, 100], steps=2, warmup=0, threads=1)]
    (rows,) = psys.sweep(t, client=client)
    assert list(rows["particles"]) == [64, 100] and (rows["status"] == "ok").all()


def test_local_sweep_on_threads_equals_serial():
    serial = psys.sweep(tasks()[:4])
    threaded = psys.sweep(tasks()[:4], workers=2)
    for a, b in zip(serial, threaded):
        same(a, b)


def test_task_errors_are_raised(client):
    with pytest.raises(ValueError, match="--dt"):
        psys.sweep([dict(scene="octagon", dt=-1.0)])
    with pytest.raises(ValueError, match="--dt"):
        psys.sweep([dict(scene="octagon", dt=-1.0)], client=client)
    with pytest.raises(ValueError, match="needs a 'scene'"):
        psys.sweep([dict(steps=10)])


def test_a_failing_task_on_dask_is_named_and_the_others_kept(client):
    good = dict(scene="octagon", steps=5, threads=1)
    tasks = [good, dict(scene="octagon", dt=-1.0), good]
    with pytest.raises(ValueError, match=r"sweep task 1 .*--dt") as e:
        psys.sweep(tasks, client=client)
    assert e.value.index == 1 and e.value.task == tasks[1]
    results = psys.sweep(tasks, client=client, errors="return")
    assert isinstance(results[1], ValueError) and "sweep task 1" in str(results[1])
    same(results[0], results[2])
    assert results[0]["steps"] == 5


def test_dask_accuracy_equals_the_local_study(client):
    study = dict(integrators=["midpoint", "verlet"], dt_range=(1e-3, 4e-3), points=3, duration=0.5)
    local = psys.accuracy("circle", **study)
    remote = psys.accuracy("circle", client=client, **study)
    timing = set(psys._psys._AccuracyStudy.timing_columns())
    assert len(local) == len(remote) == 6
    for a, b in zip(local, remote):
        assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
