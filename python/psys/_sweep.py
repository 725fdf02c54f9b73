"""psys.sweep: many runs at once, locally or on a Dask cluster."""
import concurrent.futures


def run_task(task):
    """One task of a sweep: psys.run(**task), or psys.scale(**task) with command="scale".
    A module-level function, so that Dask sends it to workers by name."""
    import psys
    if not isinstance(task, dict):
        raise TypeError(f"sweep: a task is a dict of psys.run's keyword arguments, found {task!r}")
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


class TaskError(Exception):
    """A task of psys.sweep failed: `index` (its position in the list), `task` (its
    dict) and `error` (the exception it raised, also its __cause__)."""

    def __init__(self, index, task, error):
        super().__init__(f"sweep task {index} {task!r}: {type(error).__name__}: {error}")
        self.index = index
        self.task = task
        self.error = error

    def __reduce__(self):
        return (TaskError, (self.index, self.task, self.error))


def _describe(index, task, error):
    """The exception a failed task raises from sweep: its own type where it can be
    rebuilt with the task named in its message (ValueError, TypeError, ...), with
    `index`, `task` and `error` attributes; TaskError otherwise."""
    if isinstance(error, TaskError):
        return error
    message = f"sweep task {index} {task!r}: {error}"
    try:
        named = type(error)(message)
    except Exception:
        named = None
    if named is None or type(named) is not type(error) or str(named) != message:
        named = TaskError(index, task, error)
    named.index, named.task, named.error = index, task, error
    named.__cause__ = error
    return named


def sweep(tasks, client=None, workers=1, errors="raise"):
    """Runs `tasks` (a list of dicts of psys.run's keyword arguments, each with its
    'scene'; command='scale' makes a task a psys.scale) and returns their results
    in the order given.

    client: a dask.distributed.Client: each task is one whole simulation on one
    worker (psys is imported there: the workers need it on their path), the
    results gathered as dicts. None: locally, `workers` tasks at a time on
    threads (the engine releases the GIL; 1: one after another).

    errors: "raise" (default): a task that fails (bad input) raises, once every
    task has finished, the first failure's exception with the task named in its
    message ("sweep task 1 {...}: --dt: must be ...") and as its attributes
    index, task and error; "return": the list holds that exception in the
    failed task's place and the other results.

    Ctrl-C (KeyboardInterrupt) stops the sweep within about 0.1 s: the running
    local tasks are interrupted, pending ones cancelled, and on Dask the futures
    cancelled.
    """
    if errors not in ("raise", "return"):
        raise ValueError(f"sweep: errors={errors!r} (expected 'raise' or 'return')")
    tasks = list(tasks)
    for i, t in enumerate(tasks):
        if not isinstance(t, dict):
            raise TypeError(f"sweep task {i}: a task is a dict of psys.run's keyword arguments, found {t!r}")
    tasks = [dict(t) for t in tasks]
    if workers is None:
        workers = 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"sweep: workers={workers!r} (expected a whole number >= 1)")
    outcomes = _run_on_dask(client, tasks) if client is not None else _run_locally(tasks, workers)
    results = []
    for i, (ok, value) in enumerate(outcomes):
        if ok:
            results.append(value)
            continue
        named = _describe(i, tasks[i], value)
        if errors == "raise":
            raise named
        results.append(named)
    return results


def _outcome(task):
    try:
        return True, run_task(task)
    except Exception as e:  # a task's failure is its result; KeyboardInterrupt is not
        return False, e


def _run_locally(tasks, workers):
    if workers == 1:
        return [_outcome(t) for t in tasks]
    from . import _psys
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=workers)
    try:
        futures = [pool.submit(_outcome, t) for t in tasks]
        outcomes = [f.result() for f in futures]
    except BaseException:
        # Worker threads see no signals: stop their step loops, drop what has not started.
        _psys._interrupt_all()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return outcomes


def _run_on_dask(client, tasks):
    futures = client.map(run_task, tasks, pure=False)
    try:
        outcomes = []
        for f in futures:
            try:
                outcomes.append((True, f.result()))
            except Exception as e:
                outcomes.append((False, e))
        return outcomes
    except BaseException:
        client.cancel(futures)
        raise
