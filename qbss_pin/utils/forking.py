"""When it is safe to fork this process, running tasks in forked children, and a warm helper.

A forked child is a copy of this process: it starts in milliseconds with everything this
process imported and computed, and needs nothing pickled. It is safe only on Linux and
only from a process that runs a single thread (a lock held by another thread at the fork
stays locked forever in the child); a Jupyter kernel, a Meshcat server thread or a progress
monitor rule it out. Callers fall back to doing the work here.

- :func:`run_forked` runs a batch of tasks in forked children, one per core.
- :class:`WarmHelper` is a child forked *now*, which prepares itself (imports a library,
  fills its caches) on an idle core while this process goes on, and later runs a batch of
  tasks in children forked from it: they start with what it prepared. A study starts one
  before its simulations, so that Matplotlib is imported while they run, not after.

Every child ends with its parent (Linux: ``prctl(PR_SET_PDEATHSIG)``), so an interrupted
or killed study leaves no process behind.

Foundation layer: imports nothing of the package.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any


def fork_is_safe() -> bool:
    """Whether this process may fork workers (Linux, fork available, a single thread)."""
    forkable = (
        sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
    )
    return forkable and threading.active_count() == 1


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the system reports it)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


#: The signals :func:`held_signals` holds: Ctrl-C and the stop requests a command honours.
HELD_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM, signal.SIGHUP})


@contextlib.contextmanager
def held_signals() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM/SIGHUP while this process forks; they arrive when it ends.

    Python runs the at-fork hooks of the libraries it has loaded (``logging``'s, for one)
    in this process just before and after a fork; a Ctrl-C handled there raises its
    ``KeyboardInterrupt`` inside the hook, where Python prints it as ignored and goes on: a
    served ``qbss-pin run`` interrupted while it forked its runs' children ran to its end
    (9 of 40 Ctrl-C given 0-1 s after its first line). Held (the thread's signal mask), the
    signal is delivered as the block ends, and raises in this code. A child forked
    meanwhile starts with them held too: unless it leaves the block itself (after
    ``os.fork``), it calls :func:`release_signals` (a pool's initializer does).
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def release_signals() -> None:
    """In a child forked within :func:`held_signals`: receive those signals again."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, HELD_SIGNALS)


#: ``prctl`` option: the signal this process gets when its parent ends (Linux).
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """Linux: end this (forked) process with SIGTERM when its parent ends; now if it has.

    :mod:`qbss_pin.viewer.launcher` has its own copy: it runs by path, without the package.
    """
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent ended before the prctl: we were reparented
        os._exit(1)


def _start_child(parent_pid: int) -> None:
    """A forked worker: it ends with its parent, and quietly on Ctrl-C (the parent reports).

    Its garbage collector leaves the inherited objects alone (``gc.freeze``): they are the
    parent's, and with Pinocchio, Numba and Matplotlib loaded there are millions of them;
    every full collection would walk them all (and copy the pages it touches), a third of
    a figure's drawing time.
    """
    gc.freeze()
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    release_signals()  # forked within held_signals


#: The tasks of the current :func:`run_forked` call, read by the forked children.
_TASKS: Sequence[Callable[[], Any]] = ()


def _run_task(index: int) -> Any:
    return _TASKS[index]()


def run_forked(
    tasks: Sequence[Callable[[], Any]],
    workers: int | None = None,
    on_result: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """Run ``tasks`` (callables without arguments) in forked children; return their results.

    The children inherit the tasks (closures over this process's data: nothing is pickled
    on the way in; the results are pickled on the way back). Tasks are handed out in the
    order given, so put the longest first. When forking is not safe (:func:`fork_is_safe`),
    or there is one task or one core, the tasks run here, one after the other.

    Args:
        tasks: The work.
        workers: Child processes (default: the usable cores, at most ``len(tasks)``).
        on_result: Called here with ``(index, result)`` as each task ends, in the order
            they end (e.g. to report progress); not called for a task that raised.

    Returns:
        The tasks' results, in the order of ``tasks``. An exception in a task is raised
        here (the first one in task order, after every task has ended).
    """
    global _TASKS
    n = min(len(tasks), workers or usable_cores())
    if n <= 1 or not fork_is_safe():
        results = []
        for k, task in enumerate(tasks):
            results.append(task())
            if on_result is not None:
                on_result(k, results[-1])
        return results
    _TASKS = tasks
    pool = ProcessPoolExecutor(
        n,
        mp_context=multiprocessing.get_context("fork"),
        initializer=_start_child,
        initargs=(os.getpid(),),
    )
    try:
        with held_signals():  # the first submit forks the children
            futures = [pool.submit(_run_task, k) for k in range(len(tasks))]
        index = {future: k for k, future in enumerate(futures)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=index.__getitem__):
                if on_result is not None and future.exception() is None:
                    on_result(index[future], future.result())
        return [future.result() for future in futures]
    except BaseException:
        # Ctrl-C or an error here: stop the children now rather than wait for their tasks
        # (a signal given to this process alone, as a served command gets it, reaches no child)
        end_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        _TASKS = ()


def end_workers(pool: ProcessPoolExecutor) -> None:
    """Send SIGTERM to the worker processes of ``pool`` now, whatever they are running.

    For a pool whose remaining results will not be used (Ctrl-C, an error): shutting it
    down would wait for the tasks in its workers, which a signal given to this process
    alone never reaches. Call it before ``pool.shutdown``, which forgets the workers.
    """
    for pid in list(getattr(pool, "_processes", None) or {}):  # pid -> process
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGTERM)


class WarmHelper:
    """A child forked now, warmed on an idle core, that later runs a batch of tasks.

    ``warm`` runs in the child at once (for example importing Matplotlib and drawing one
    small figure, so that fonts and parsers are loaded), while this process goes on with
    its own work. :meth:`run` then sends the child a batch of tasks, which it runs with
    :func:`run_forked`: its children start warm. The tasks travel pickled, so they must be
    module-level functions, or :func:`functools.partial` objects of them with picklable
    arguments; their results come back pickled.

    A helper runs one batch. It ends with :meth:`close` (or the ``with`` block), with this
    process, or when this process closes its end of the pipe. It needs :func:`fork_is_safe`.

    Args:
        warm: What the child does first; an exception there is ignored (the tasks then
            pay for it themselves). It may return further steps (callables without
            arguments), optional preparation: the child runs them one by one until the
            tasks arrive, so that they never wait for it.

    Examples:
        >>> import functools, math
        >>> with WarmHelper(warm=lambda: None) as helper:  # doctest: +SKIP
        ...     helper.run([functools.partial(math.sqrt, 4.0), functools.partial(abs, -3)])
        [2.0, 3]
    """

    def __init__(self, warm: Callable[[], Iterable[Callable[[], Any]] | None]) -> None:
        if not fork_is_safe():
            raise RuntimeError("WarmHelper needs a single-threaded Linux process (fork_is_safe)")
        parent_pid = os.getpid()
        self._conn, child_end = multiprocessing.Pipe()
        # os.fork, not multiprocessing.Process: a multiprocessing child may not have
        # children of its own when daemonic, and a non-daemonic one is joined at exit
        with held_signals():
            self._pid = os.fork()
        if self._pid == 0:  # the helper
            code = 0
            try:
                self._conn.close()
                _serve(child_end, warm, parent_pid)
            except BaseException:  # whatever happens, never return into the caller
                code = 1
            finally:
                os._exit(code)
        child_end.close()
        self._used = False
        self._exit_code: int | None = None

    def run(self, tasks: Sequence[Callable[[], Any]]) -> list[Any]:
        """Run ``tasks`` in the helper's forked children; their results, in task order.

        Raises:
            RuntimeError: The helper already ran a batch, or it ended without an answer.
            Exception: The first exception a task raised (after every task has ended).
        """
        if self._used:
            raise RuntimeError("a WarmHelper runs one batch of tasks")
        self._used = True
        self._conn.send(list(tasks))
        try:
            ok, value = self._conn.recv()
        except EOFError:
            raise RuntimeError("the warm helper process ended without an answer") from None
        if not ok:
            raise value
        return value

    def close(self) -> None:
        """End the helper (at once if it is still warming or waiting) and reap it."""
        if self._exit_code is not None:
            return
        self._conn.close()  # the helper's recv sees the end of the pipe and returns
        for _ in range(100):  # up to 1 s, then stop it
            pid, status = os.waitpid(self._pid, os.WNOHANG)
            if pid:
                self._exit_code = os.waitstatus_to_exitcode(status)
                return
            time.sleep(0.01)
        with contextlib.suppress(ProcessLookupError):
            os.kill(self._pid, signal.SIGTERM)
        self._exit_code = os.waitstatus_to_exitcode(os.waitpid(self._pid, 0)[1])

    def __enter__(self) -> WarmHelper:
        """The helper itself."""
        return self

    def __exit__(self, *exc_info: object) -> None:
        """:meth:`close` it."""
        self.close()


def _serve(conn: Any, warm: Callable[[], Any], parent_pid: int) -> None:
    """The helper's life: warm up, wait for one batch, run it, answer, end."""
    _start_child(parent_pid)
    more: Iterable[Callable[[], Any]] = ()
    with contextlib.suppress(Exception):
        more = warm() or ()
    for step in more:  # optional preparation, while the tasks have not come
        if conn.poll():
            break
        with contextlib.suppress(Exception):
            step()
    try:
        tasks = conn.recv()
    except (EOFError, OSError):  # the parent closed its end: nothing to do
        return
    try:
        answer: tuple[bool, Any] = (True, run_forked(tasks))
    except Exception as exc:
        answer = (False, exc)
    with contextlib.suppress(BrokenPipeError, OSError):
        conn.send(answer)
