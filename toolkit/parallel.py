"""Run independent tasks in this process, a local process pool or on a Dask cluster.

The one way Monte Carlo campaigns and fleet replays scale out: the results come back in
the order of the tasks whatever finished first, so the bits are the same on every backend.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

from toolkit.errors import ConfigError, ToolkitError


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    done: Callable[[], None] = lambda: None,
) -> list[Any]:
    """``[fn(*t) for t in tasks]``, in task order; ``done()`` after each task finishes.

    ``scheduler`` (``tcp://HOST:PORT``): an existing Dask cluster; else ``workers``
    processes (spawned; default: the cores), or this process when one worker or one task.
    ``fn`` must be importable by name for the pool and the cluster.
    """
    results: dict[int, Any] = {}
    if scheduler is not None:
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise ConfigError(
                "--scheduler needs Dask: pip install 'toolkit[cluster]' (dask[distributed])"
            ) from None
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            # ValueError/TypeError: an address Dask cannot parse (e.g. no port)
            raise ToolkitError(
                f"--scheduler {scheduler}: cannot connect ({exc}); give an address like "
                "tcp://HOST:8786 of a running Dask scheduler"
            ) from None
        try:
            futs = [client.submit(fn, *t, pure=False) for t in tasks]
            index = {f.key: i for i, f in enumerate(futs)}
            for fut in as_completed(futs):
                results[index[fut.key]] = fut.result()
                done()
        finally:
            client.close()
    elif workers == 1 or len(tasks) <= 1:
        for i, t in enumerate(tasks):
            results[i] = fn(*t)
            done()
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        n = min(workers or os.cpu_count() or 1, len(tasks))
        with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) as ex:
            pending = {ex.submit(fn, *t): i for i, t in enumerate(tasks)}
            for fut in as_completed(pending):
                results[pending[fut]] = fut.result()
                done()
    return [results[i] for i in range(len(tasks))]


__all__ = ["run_tasks"]
