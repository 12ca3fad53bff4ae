"""When it is safe to fork this process, and a small helper that runs tasks in forked children.

A forked child is a copy of this process: it starts in milliseconds with everything this
process imported and computed, and needs nothing pickled. It is safe only on Linux and
only from a process that runs a single thread (a lock held by another thread at the fork
stays locked forever in the child); a Jupyter kernel, a Meshcat server thread or a progress
monitor rule it out. Callers fall back to doing the work here.

Foundation layer: imports nothing of the package.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any


def fork_is_safe() -> bool:
    """Whether this process may fork workers (Linux, fork available, a single thread)."""
    forkable = (
        sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
    )
    return forkable and threading.active_count() == 1


#: The tasks of the current :func:`run_forked` call, read by the forked children.
_TASKS: Sequence[Callable[[], Any]] = ()


def _run_task(index: int) -> Any:
    return _TASKS[index]()


def run_forked(tasks: Sequence[Callable[[], Any]], workers: int | None = None) -> list[Any]:
    """Run ``tasks`` (callables without arguments) in forked children; return their results.

    The children inherit the tasks (closures over this process's data: nothing is pickled
    on the way in; the results are pickled on the way back). Tasks are handed out in the
    order given, so put the longest first. When forking is not safe (:func:`fork_is_safe`),
    or there is one task or one core, the tasks run here, one after the other.

    Args:
        tasks: The work.
        workers: Child processes (default: the usable cores, at most ``len(tasks)``).

    Returns:
        The tasks' results, in the order of ``tasks``. An exception in a task is raised
        here (the first one, after every task has ended).
    """
    global _TASKS
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    n = min(len(tasks), workers or cores or 1)
    if n <= 1 or not fork_is_safe():
        return [task() for task in tasks]
    _TASKS = tasks
    try:
        with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("fork")) as pool:
            futures = [pool.submit(_run_task, k) for k in range(len(tasks))]
            return [future.result() for future in futures]
    finally:
        _TASKS = ()
