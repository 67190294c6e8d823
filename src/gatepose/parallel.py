"""One way to run many independent tasks: in-process, on a process pool, or on Dask.

:func:`run_tasks` maps a picklable module-level function over a list of tasks and
returns the results in task order, with a tqdm progress bar (items done, rate, time
left). The same call runs

- in this process (``workers=1``, no ``scheduler``),
- on a ``spawn`` process pool (``workers > 1``; spawn, not fork, so no GL context,
  thread or lock of the parent leaks into a worker),
- on a Dask distributed cluster (``scheduler`` = its address, e.g.
  ``tcp://10.0.0.5:8786``, or a ``distributed.Client``); dask is imported only then.

Determinism is the caller's job: each task must carry its own seed (e.g.
``(seed, index)``), so the result never depends on where or in which order it ran.
"""

from __future__ import annotations

import logging
from typing import Any, Callable, Sequence

from gatepose.errors import ConfigError, MissingDependencyError

__all__ = ["run_tasks"]

log = logging.getLogger(__name__)


def _bar(total: int, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc or "tasks", unit="item", smoothing=0.1, mininterval=0.5,
                dynamic_ncols=True)


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int = 1,
              scheduler: Any = None, desc: str = "") -> list:
    """``[fn(t) for t in tasks]``, possibly in parallel; results in task order.

    Args:
        fn: a module-level (picklable) function of one task.
        tasks: the tasks (picklable).
        workers: processes for the local pool (1 = run here); ignored with ``scheduler``.
        scheduler: Dask scheduler address (str) or a ``distributed.Client``.
        desc: progress-bar label.

    Raises:
        ConfigError: ``workers < 1`` or a scheduler that cannot be reached.
        The first exception raised by ``fn`` is re-raised (remaining tasks are cancelled).
    """
    tasks = list(tasks)
    if int(workers) < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if not tasks:
        return []
    if scheduler is not None:
        return _run_dask(fn, tasks, scheduler, desc)
    if int(workers) == 1 or len(tasks) == 1:
        out = []
        with _bar(len(tasks), desc) as bar:
            for t in tasks:
                out.append(fn(t))
                bar.update(1)
        return out
    return _run_pool(fn, tasks, int(workers), desc)


def _exit_with_parent(parent_pid: int, period_s: float = 1.0) -> None:
    """Pool-worker initializer: a daemon thread ends the worker once its parent is gone.

    A parent killed by SIGKILL (or SIGTERM's default action) never shuts its pool down;
    its spawn workers would otherwise wait on their call queue for ever."""
    import os
    import threading
    import time

    def watch():
        while True:
            time.sleep(period_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def _run_pool(fn, tasks, workers, desc):
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list = [None] * len(tasks)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx,
                             initializer=_exit_with_parent, initargs=(os.getpid(),)) as pool:
        futs = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
        try:
            with _bar(len(tasks), desc) as bar:
                for f in as_completed(futs):
                    results[futs[f]] = f.result()
                    bar.update(1)
        except BaseException:
            for f in futs:
                f.cancel()
            for proc in list(getattr(pool, "_processes", {}).values()):  # don't wait for running tasks
                proc.terminate()
            raise
    return results


def _run_dask(fn, tasks, scheduler, desc):
    try:
        from distributed import Client, as_completed
    except ImportError as e:
        raise MissingDependencyError("--scheduler needs dask distributed (pip install 'gatepose[dask]')") from e
    own = False
    if isinstance(scheduler, str):
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as e:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect ({e})") from None
        own = True
    else:
        client = scheduler
    try:
        futs = client.map(fn, tasks, pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        results: list = [None] * len(tasks)
        with _bar(len(tasks), desc) as bar:
            for f in as_completed(futs):
                results[index[f.key]] = f.result()
                bar.update(1)
        return results
    finally:
        if own:
            client.close()
