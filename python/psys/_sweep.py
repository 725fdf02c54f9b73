"""psys.sweep: many runs at once, locally or on a Dask cluster."""
import concurrent.futures


def run_task(task):
    """One task of a sweep: psys.run(**task), or psys.scale(**task) with command="scale".
    A module-level function, so that Dask sends it to workers by name."""
    import psys
    task = dict(task)
    command = task.pop("command", "run")
    if "scene" not in task:
        raise ValueError("sweep: every task needs a 'scene' (a preset name, a scene file or a psys.Scene)")
    scene = task.pop("scene")
    if command == "run":
        return psys.run(scene, **task)
    if command == "scale":
        return psys.scale(scene, **task)
    raise ValueError(f"sweep: unknown command {command!r} (expected 'run' or 'scale')")


def sweep(tasks, client=None, workers=1):
    """Runs `tasks` (a list of dicts of psys.run's keyword arguments, each with its
    'scene'; command='scale' makes a task a psys.scale) and returns their results
    in the order given.

    client: a dask.distributed.Client: each task is one whole simulation on one
    worker (psys is imported there: the workers need it on their path), the
    results gathered as dicts. None: locally, `workers` tasks at a time on
    threads (the engine releases the GIL; 1: one after another).
    A task that fails (bad input) raises its exception here.
    """
    tasks = [dict(t) for t in tasks]
    if client is not None:
        futures = client.map(run_task, tasks, pure=False)
        return client.gather(futures)
    if workers is None or workers <= 1:
        return [run_task(t) for t in tasks]
    with concurrent.futures.ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run_task, tasks))
