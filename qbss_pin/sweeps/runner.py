"""Run a sweep on local processes or on a Dask cluster, streaming one tidy table.

``run_sweep(spec, out)`` (``qbss-pin sweep SPEC``) expands the sweep file into runs
(:mod:`qbss_pin.sweeps.spec`), skips the runs the table in ``out`` already holds, and runs the
others:

- ``workers=1``: one after the other in this process;
- ``workers=N``: on ``N`` local workers, this process and ``N - 1`` child processes
  (:class:`concurrent.futures.ProcessPoolExecutor`; each takes run after run); this process
  runs its share between recording the others' rows. On Linux, when this process runs no
  other thread, the children are forked from it once it has loaded the simulation stack
  (they start in milliseconds, warm); otherwise (macOS, Windows, a Jupyter kernel, any
  other thread) they are spawned, and each imports the package and loads the compiled
  kernels (one to two seconds) while this process works (:func:`_start_method`);
- ``scheduler=ADDRESS``: on a Dask distributed cluster (``tcp://host:8786``), or
  ``scheduler="local"``: on a Dask ``LocalCluster`` of ``workers`` processes started here.
  Needs the ``dask`` extra (``pip install "qbss_pin[dask]"``).

Every backend runs the same function on the same picklable task, so the tables they give
are identical for the same sweep file. A run that fails (unreachable path, singular arm,
inconsistent parameters, diverged simulation) is a row like any other, with its status and
error; it does not stop the sweep. Output folder::

    out/sweeps/NAME/
      spec.toml        the sweep file as given
      sweep.json       fingerprint, columns, counts, backend, state (running, partial,
                       interrupted, stopped or complete)
      results.csv      the tidy table, one row per run (see :mod:`qbss_pin.sweeps.table`)
      timing.csv       run_id, wall time [s] and worker of each run (not deterministic, so
                       kept out of the table)
      summary/         figures and success-rate table (:mod:`qbss_pin.sweeps.summary`)

Interrupting (Ctrl-C) keeps every finished row; running the same command again resumes with
the runs that are missing. ``retry_failed`` reruns the runs recorded as ``failed`` too;
``force`` starts the folder over.
"""

from __future__ import annotations

import collections
import contextlib
import json
import multiprocessing
import os
import platform
import queue
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qbss_pin.sweeps.cell_variation import CellVariation
from qbss_pin.sweeps.spec import (
    ROTATION_METRIC,
    TRACKING_METRIC,
    RunTask,
    SweepError,
    SweepSpec,
)
from qbss_pin.sweeps.table import AppendOnlyTable, format_value, read_rows
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import write_text_atomic
from qbss_pin.utils.forking import end_workers, fork_is_safe, held_signals, release_signals
from qbss_pin.utils.interrupts import reraise_interrupt

#: Columns of every table before the parameters.
ID_COLUMNS = ("run_id", "controller", "grid_index", "sample", "sample_seed")
#: Columns after the parameters and before the metrics.
STATUS_COLUMNS = ("status", "stable", "success", "error_kind", "error_message", "warnings")
TIMING_COLUMNS = ("run_id", "wall_time_s", "worker")
#: Values of the ``status`` column.
STATUSES = ("completed", "diverged", "failed")
#: Dask settings of the LocalCluster that ``scheduler="local"`` starts. Dask's nanny sets
#: ``MALLOC_TRIM_THRESHOLD_=65536`` in its workers, which makes glibc hand memory back to the
#: system at almost every free (the simulation allocates many small arrays), and the worker's
#: statistical profiler samples the running thread's stack every 10 ms; with both, a run
#: took 10-20 % longer in a worker than in a plain process (benchmarks/bench_sweep.py).
#: The health checks run every 20 ms (event-loop tick), 100 ms (nanny memory monitor) and
#: 500 ms (system monitor) in the scheduler, the nannies and the workers: an idle 2-worker
#: cluster took 0.91 s of CPU per 10 s, taken from the runs on a machine whose cores the
#: workers fill; at 1 s, 1 s and 5 s it takes 0.13 s.
LOCAL_CLUSTER_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
}
#: Version of the output folder layout (``sweep.json``).
LAYOUT_VERSION = 1


def table_columns(spec: SweepSpec) -> list[str]:
    """Header of the sweep's table: ids, parameters, status, metrics."""
    return [*ID_COLUMNS, *spec.parameters, *STATUS_COLUMNS, *spec.metrics]


# ---------------------------------------------------------------------- one run
def execute_run(
    task: RunTask,
    metrics: Sequence[str],
    tracking_bound: float,
    rotation_bound: float | None = None,
) -> dict[str, Any]:
    """Run one task and return its table row and timing (what every worker executes).

    Success: the run completed with a finite :data:`~qbss_pin.sweeps.spec.TRACKING_METRIC`
    at most ``tracking_bound`` [m] and, with a ``rotation_bound`` [rad], a
    :data:`~qbss_pin.sweeps.spec.ROTATION_METRIC` at most that.

    Never raises for a failing run (except ``KeyboardInterrupt``): the error goes into the
    row as ``status = "failed"`` with the exception's class and message.

    Returns:
        ``{"row": {column: text}, "wall_time_s": float, "worker": "host:pid"}``.
    """
    from qbss_pin.model.cell_description import load_cell_description
    from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
    from qbss_pin.studies.metrics import run_metrics
    from qbss_pin.studies.scenario import with_values
    from qbss_pin.studies.study import run_controller

    start = time.perf_counter()
    values = dict(task.values)
    row: dict[str, str] = {
        "run_id": str(task.run_id),
        "controller": task.controller,
        "grid_index": str(task.grid_index),
        "sample": str(task.sample),
        "sample_seed": str(task.sample_seed),
        **{name: format_value(value) for name, value in task.values},
    }
    measured: dict[str, Any] = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            settings = {k: v for k, v in values.items() if not k.startswith("cell.")}
            scenario = task.scenario
            noise = scenario.plant.noise
            if task.noise_seed is not None and (
                noise.joint_angle_std or noise.twist_std or noise.force_std
            ):
                settings = {"plant.noise.seed": task.noise_seed, **settings}
            scenario = with_values(scenario, settings, f"sweep run {task.run_id}")
            cell_values = {k[len("cell.") :]: v for k, v in values.items() if k.startswith("cell.")}
            plant_cell = None
            if cell_values:
                variation = CellVariation.from_values(cell_values, seed=task.seed_key)
                load = load_spatial_cell_description if scenario.spatial else load_cell_description
                plant_cell = variation.build(load(scenario.cell))
            result = run_controller(
                scenario, task.controller, progress=False, plant_cell=plant_cell
            )
            measured = run_metrics(result)
            status = "completed" if result.completed else "diverged"
            error_kind = measured.get("failure_kind") or ""
            error_message = measured.get("failure_message") or ""
        except Exception as exc:  # a failing run is a result, not the end of the sweep
            reraise_interrupt(exc)  # unless it is a Ctrl-C that a compiled kernel caught
            status, error_kind, error_message = "failed", type(exc).__name__, str(exc)
    tracking = measured.get(TRACKING_METRIC)
    stable = status == "completed" and tracking is not None
    success = bool(stable and tracking <= tracking_bound)
    if rotation_bound is not None:
        rotation = measured.get(ROTATION_METRIC)
        success = success and rotation is not None and rotation <= rotation_bound
    row.update(
        status=status,
        stable=format_value(stable),
        success=format_value(success),
        error_kind=error_kind,
        error_message=format_value(error_message),
        warnings=format_value(" | ".join(dict.fromkeys(str(w.message) for w in caught))),
    )
    for name in metrics:
        row[name] = format_value(measured.get(name))
    return {
        "row": row,
        "wall_time_s": time.perf_counter() - start,
        "worker": f"{platform.node()}:{os.getpid()}",
    }


# ---------------------------------------------------------------------- backends
Outcome = dict[str, Any]
RunFunction = Callable[[RunTask], Outcome]


@dataclass(frozen=True)
class _Job:
    """``execute_run`` with the sweep's metrics and bound bound in (picklable).

    ``factories`` are the registered controllers of the sweep (``(name, factory)``), which
    a worker process registers before its first run (a spawned worker or a Dask worker
    does not share this process's registry).
    """

    metrics: tuple[str, ...]
    tracking_bound: float
    factories: tuple[tuple[str, Callable[..., Any]], ...] = ()
    rotation_bound: float | None = None

    def __call__(self, task: RunTask) -> Outcome:
        if self.factories:
            from qbss_pin.studies.builders import register_controller

            for name, factory in self.factories:
                register_controller(name, factory, replace=True)
        return execute_run(task, self.metrics, self.tracking_bound, self.rotation_bound)


def _serial(tasks: Sequence[RunTask], job: RunFunction) -> Iterator[Outcome]:
    for task in tasks:
        yield job(task)


def _warm_worker() -> None:
    """Worker start-up: import the simulation stack and load its compiled kernels.

    A 10 ms run of each controller on the paper scenario loads the kernels of the
    continuous-time hot path from Numba's cache (about 0.3-0.4 s, once per process), which
    the worker's first run would otherwise pay. Once per process (a forked child inherits
    it). Never raises: it is only a warm-up.
    """
    global _warmed
    if _warmed:
        return
    from qbss_pin.studies.scenario import CONTROLLERS, load_scenario, with_horizon
    from qbss_pin.studies.study import run_controller

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            scenario = with_horizon(load_scenario("paper"), 0.01)
            for name in CONTROLLERS:
                run_controller(scenario, name, progress=False)
        except Exception as exc:  # a failed warm-up costs only speed
            reraise_interrupt(exc)
            return
    _warmed = True


#: Whether :func:`_warm_worker` has run in this process.
_warmed = False


def _forked_child() -> None:
    """Start of a forked worker: SIGTERM back to its default, as in a spawned worker.

    The child inherits this process's handlers, and ``qbss-pin sweep`` turns SIGTERM into
    ``KeyboardInterrupt``; a worker should just end instead (the sweep process records
    what it was told and stops the others).
    """
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    release_signals()  # forked while this process held them (see _processes)


def _start_method() -> str:
    """How local workers start: ``"fork"`` where that is safe, ``"spawn"`` elsewhere.

    A forked child is a copy of this process with the package imported and its compiled
    kernels loaded: it starts in about 10 ms instead of the 1-2 s a spawned one spends
    importing Pinocchio, SciPy and Numba and loading the kernels from Numba's cache (on 48
    ten-second runs on two workers, that start-up was 5-10 % of the wall time). Forking is
    safe only from a process with a single thread (a lock held by another thread at the
    fork stays locked forever in the child) and on Linux (macOS system libraries do not
    support it); anywhere else, or when this process runs any other thread (a Jupyter
    kernel, a Meshcat server, a progress monitor), children are spawned. Both give the same
    table: a run depends only on its task.
    """
    return "fork" if fork_is_safe() else "spawn"


def _processes(tasks: Sequence[RunTask], job: RunFunction, workers: int) -> _PoolOutcomes:
    """``workers`` local workers: this process and ``workers - 1`` child processes.

    This process loads the simulation stack, then starts the children before the first
    outcome is asked for (so before any progress bar's thread exists): forked from it, or
    spawned (:func:`_start_method`). Each child holds one task at a time and gets the next
    the moment it hands in the last (:class:`_PoolOutcomes`); this process runs the other
    tasks between recording the children's rows, so no core sits idle, a spawned child's
    start-up overlaps work, and the sweep ends at most one run after its last task starts.
    """
    _warm_worker()  # this process's share needs it anyway; forked children inherit it
    method = _start_method()
    pool = ProcessPoolExecutor(
        workers - 1,
        mp_context=multiprocessing.get_context(method),
        initializer=_forked_child if method == "fork" else _warm_worker,
    )
    outcomes = _PoolOutcomes(pool, tasks, job)
    try:
        # a fork pool forks all its children at its first task (a Ctrl-C then is held)
        with held_signals() if method == "fork" else contextlib.nullcontext():
            for _ in range(workers - 1):
                outcomes.feed()
    except BaseException:
        outcomes.close()
        raise
    return outcomes


class _PoolOutcomes:
    """The outcomes of a pool's children and of this process's share, as they finish.

    The tasks wait in one queue. A child's task, when done, puts the next one in the pool
    from the pool's own thread (a done-callback), so a child never waits for this process
    to finish its own run; this process takes a task whenever no child's outcome is waiting
    to be recorded. Iterate for the outcomes; :meth:`close` (also when the iteration never
    began) cancels what the pool holds and lets the children go.
    """

    def __init__(self, pool: ProcessPoolExecutor, tasks: Sequence[RunTask], job: RunFunction):
        self._pool = pool
        self._job = job
        self._pending = collections.deque(tasks)
        self._remaining = len(tasks)  # outcomes not yet handed out
        self._lock = threading.Lock()  # the pending queue and the closed flag
        self._closed = False
        self._done: queue.SimpleQueue[Future] = queue.SimpleQueue()

    def _take(self) -> RunTask | None:
        with self._lock:
            return None if self._closed or not self._pending else self._pending.popleft()

    def feed(self) -> None:
        """Put the next pending task (if any) in the pool."""
        task = self._take()
        if task is None:
            return
        try:
            future = self._pool.submit(self._job, task)
        except RuntimeError:  # the pool was shut down meanwhile (close)
            return
        future.add_done_callback(self._handed_in)

    def _handed_in(self, future: Future) -> None:
        """Done-callback (the pool's thread): queue the outcome, give the child its next.

        A child interrupted by Ctrl-C (its run raised ``KeyboardInterrupt``) gets no next
        task: this process, interrupted too, is about to close the pool, and a run handed
        to the child meanwhile would hold this process's exit until that run ended.
        """
        self._done.put(future)
        if not future.cancelled() and not isinstance(future.exception(), KeyboardInterrupt):
            self.feed()

    def __iter__(self) -> Iterator[Outcome]:
        try:
            while self._remaining:
                try:
                    future = self._done.get_nowait()
                except queue.Empty:
                    task = self._take()
                    if task is not None:
                        self._remaining -= 1
                        yield self._job(task)  # this process's share
                        continue
                    future = self._done.get()  # nothing left to take: wait for a child
                self._remaining -= 1
                yield _pool_result(future)
        finally:
            self.close()

    def close(self) -> None:
        """Cancel the tasks the pool holds and let the children exit (idempotent).

        Closed before every outcome was handed out (Ctrl-C, SIGTERM, an error), the runs
        still in the children will not be recorded: the children are ended at once rather
        than left to finish them. A Ctrl-C at a terminal reaches them anyway; a signal to
        this process alone (``kill -INT``, or a command served by ``qbss-pin serve``, whose
        process ends without waiting for its pool) would otherwise leave them running.
        """
        with self._lock:
            self._closed = True
        if self._remaining > 0:
            end_workers(self._pool)
        self._pool.shutdown(wait=False, cancel_futures=True)


def _pool_result(future: Future) -> Outcome:
    """A spawned worker's outcome; a dead worker stops the sweep (finished rows are kept)."""
    try:
        return future.result()
    except BrokenProcessPool as exc:
        raise SweepError(
            f"a worker process died ({exc}); the finished runs are kept: run the same "
            "command again to resume (a run that kills its worker, e.g. by exhausting "
            "memory, shows up again as the one that stops the pool)"
        ) from exc


def _require_distributed() -> None:
    """Raise a clear error when Dask distributed is not installed."""
    try:
        import distributed  # noqa: F401
    except ImportError as exc:
        raise SweepError(
            "--scheduler needs Dask distributed, which is not installed; install the extra: "
            'pip install "qbss_pin[dask]"'
        ) from exc


def _dask(
    tasks: Sequence[RunTask], job: RunFunction, scheduler: str, workers: int, fingerprint: str
) -> Iterator[Outcome]:
    import dask
    from distributed import Client, LocalCluster
    from distributed import as_completed as dask_as_completed

    with contextlib.ExitStack() as stack:
        if scheduler == "local":
            stack.enter_context(dask.config.set(LOCAL_CLUSTER_CONFIG))
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    silence_logs=40,
                    # Every socket on loopback (scheduler, nannies, workers), no dashboard.
                    # The scheduler's HTTP server (health, metrics) runs even without a
                    # dashboard, on port 8787 by default (a port-only address such as
                    # ":8787" would bind every interface): on 127.0.0.1, on a free port.
                    host="127.0.0.1",
                    dashboard_address=None,
                    worker_dashboard_address=None,
                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            try:
                client = stack.enter_context(Client(scheduler, timeout="20s"))
            except (OSError, TimeoutError) as exc:
                raise SweepError(
                    f"cannot reach the Dask scheduler at {scheduler!r}: {exc}; start one with "
                    "'dask scheduler' and 'dask worker ADDRESS', or use --scheduler local"
                ) from exc
        keys = [f"qbss-sweep-{fingerprint[:12]}-{t.run_id}" for t in tasks]
        futures = client.map(job, tasks, key=keys, pure=False)
        try:
            for future in dask_as_completed(futures):
                yield future.result()
        finally:
            client.cancel(futures)


# ---------------------------------------------------------------------- the sweep
@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes:
        out: The output folder.
        n_runs: Runs of the sweep.
        executed: Runs executed by this call.
        skipped: Runs already in the table (resumed).
        counts: Rows per status (``completed``, ``diverged``, ``failed``).
        successes: Rows with ``success = true``.
        wall_time_s: Wall time of this call [s].

    Examples:
        >>> import pathlib, tempfile
        >>> import qbss_pin as qp
        >>> spec = qp.sweep_from_text('''
        ... scenario = "paper"
        ... controllers = ["observer"]
        ... tracking_bound = 0.1  # [m]
        ... [set]
        ... "simulation.horizon" = 0.05  # [s]
        ... [grid]
        ... "gains.k_v" = [10.0, 20.0]  # [1/s]
        ... ''')
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "sweep"
        >>> first = qp.run_sweep(spec, out, summary=False, progress=False, max_runs=1)
        >>> first.executed, first.skipped, first.n_runs  # stopped after one run
        (1, 0, 2)
        >>> again = qp.run_sweep(spec, out, summary=False, progress=False)  # resumes
        >>> again.executed, again.skipped, again.counts["completed"], again.wall_time_s > 0  # [s]
        (1, 1, 2, True)
    """

    out: Path
    n_runs: int
    executed: int
    skipped: int
    counts: dict[str, int]
    successes: int
    wall_time_s: float

    @property
    def throughput(self) -> float:
        """Runs executed per wall second."""
        return self.executed / self.wall_time_s if self.wall_time_s > 0 else 0.0


class SweepInterrupted(KeyboardInterrupt):
    """The sweep was interrupted; finished rows are on disk (rerun to resume)."""


def default_output(spec: SweepSpec) -> Path:
    """``out/sweeps/NAME``."""
    return Path("out") / "sweeps" / spec.name


@checked_arguments
def run_sweep(
    spec: SweepSpec,
    out: str | Path | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    force: bool = False,
    retry_failed: bool = False,
    progress: bool | None = None,
    summary: bool = True,
    max_runs: int | None = None,
) -> SweepOutcome:
    """Run (or resume) a sweep and write its table, timing and summary.

    Args:
        spec: The sweep (:func:`~qbss_pin.sweeps.spec.load_sweep`).
        out: Output folder (default ``out/sweeps/NAME``).
        workers: Local processes, or the size of ``scheduler="local"``; >= 1.
        scheduler: A Dask scheduler address, ``"local"`` for a Dask ``LocalCluster`` of
            ``workers`` processes, or ``None`` for local processes.
        force: Start over: discard the table in ``out`` (also when made by another file).
        retry_failed: Run again the runs recorded as ``failed`` (``diverged`` ones are a
            result and are kept).
        progress: Progress bar on stderr (``None``: on a terminal only).
        summary: Write ``summary/`` when the last run is recorded.
        max_runs: Run at most this many missing runs, then stop as if interrupted (a
            sweep in slices; ``None``: all).

    Returns:
        What was run and the table's counts.

    Raises:
        SweepError: Bad options, or ``out`` holds the table of another sweep.
        SweepInterrupted: Ctrl-C; the finished rows are kept.

    Examples:
        >>> import pathlib, tempfile
        >>> import qbss_pin as qp
        >>> spec = qp.sweep_from_text('''
        ... scenario = "paper"
        ... controllers = ["observer"]
        ... tracking_bound = 0.1  # [m]
        ... [set]
        ... "simulation.horizon" = 0.05  # [s]
        ... [grid]
        ... "gains.k_v" = [10.0, 20.0]  # [1/s]
        ... ''')
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "sweep"
        >>> outcome = qp.run_sweep(spec, out, workers=1, progress=False, summary=False)
        >>> outcome.n_runs, outcome.counts["completed"], outcome.successes
        (2, 2, 2)
        >>> sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
        ['results.csv', 'spec.toml', 'sweep.json', 'timing.csv']
        >>> qp.read_sweep_table(out)[["gains.k_v", "status"]].values.tolist()
        [[10.0, 'completed'], [20.0, 'completed']]
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise SweepError(f"workers = {workers!r} must be an integer >= 1")
    if max_runs is not None and (isinstance(max_runs, bool) or max_runs < 0):
        raise SweepError(f"max_runs = {max_runs!r} must be an integer >= 0")
    if scheduler is not None:
        _require_distributed()
    from qbss_pin.studies.warmup import ensure_warm

    ensure_warm()  # compile once here (a cold cache), not once per worker
    start = time.perf_counter()
    out = Path(out) if out is not None else default_output(spec)
    with _exclusive(out):
        return _run(spec, out, workers, scheduler, force, retry_failed, progress, summary,
                    max_runs, start)  # fmt: skip


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold ``OUT/.lock`` so that two sweeps never append to one table (POSIX ``flock``)."""
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    with (out / ".lock").open("a") as lock:
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise SweepError(
                f"another qbss-pin sweep is writing to {out} (its lock {out / '.lock'} is "
                "held); wait for it to finish, or choose another --out"
            ) from exc
        try:
            yield
        finally:
            fcntl.flock(lock.fileno(), fcntl.LOCK_UN)


def _run(
    spec: SweepSpec,
    out: Path,
    workers: int,
    scheduler: str | None,
    force: bool,
    retry_failed: bool,
    progress: bool | None,
    summary: bool,
    max_runs: int | None,
    start: float,
) -> SweepOutcome:
    """:func:`run_sweep` with the folder locked."""
    columns = table_columns(spec)
    rows, timings = _resume(spec, out, columns, force, retry_failed)
    tasks = spec.tasks()
    done = {int(r["run_id"]) for r in rows}
    todo = [t for t in tasks if t.run_id not in done]
    if max_runs is not None:
        todo = todo[:max_runs]
    _write_manifest(spec, out, columns, rows, "running", workers, scheduler)
    table = AppendOnlyTable(out / "results.csv", columns, rows)
    timing = AppendOnlyTable(out / "timing.csv", TIMING_COLUMNS, timings)
    job = _Job(
        spec.metrics,
        spec.tracking_bound,
        _factories(spec, workers, scheduler),
        rotation_bound=spec.rotation_bound,
    )
    if scheduler is not None:
        outcomes = _dask(todo, job, scheduler, workers, spec.fingerprint())
    elif workers == 1 or len(todo) <= 1:
        outcomes = _serial(todo, job)
    else:
        outcomes = _processes(todo, job, min(workers, len(todo)))
    bar = _progress_bar(spec, len(done), progress)
    state = "stopped"  # by an error of the backend (a lost scheduler, a broken pool)
    counts = _counts(table.rows)
    try:
        for outcome in outcomes:
            table.append(outcome["row"])
            counts[outcome["row"]["status"]] += 1
            timing.append(
                {
                    "run_id": outcome["row"]["run_id"],
                    "wall_time_s": format_value(float(outcome["wall_time_s"])),
                    "worker": outcome["worker"],
                }
            )
            bar.set_postfix(counts, refresh=False)
            bar.update(1)
        complete = len(table.rows) == spec.n_runs
        state = "complete" if complete else "partial"
    except KeyboardInterrupt as exc:
        state = "interrupted"
        raise SweepInterrupted(
            f"interrupted: {len(table.rows)} of {spec.n_runs} runs are recorded in "
            f"{out / 'results.csv'}; run the same command again to resume"
        ) from exc
    finally:
        with contextlib.suppress(Exception):
            bar.close()
        sort = "run_id" if state == "complete" else None
        table.close(sort_key=sort)
        timing.close(sort_key=sort)
        _write_manifest(spec, out, columns, table.rows, state, workers, scheduler)
        with contextlib.suppress(Exception):
            if hasattr(outcomes, "close"):
                outcomes.close()
    if state == "complete" and summary:
        from qbss_pin.sweeps.summary import write_summary

        write_summary(out)
    return SweepOutcome(
        out=out,
        n_runs=spec.n_runs,
        executed=len(table.rows) - len(rows),
        skipped=len(rows),
        counts=counts,
        successes=sum(r["success"] == "true" for r in table.rows),
        wall_time_s=time.perf_counter() - start,
    )


def _factories(
    spec: SweepSpec, workers: int, scheduler: str | None
) -> tuple[tuple[str, Callable[..., Any]], ...]:
    """The registered controllers the sweep runs, checked to reach other processes.

    Raises:
        SweepError: A factory cannot be pickled for the workers (a lambda, a local function).
    """
    from qbss_pin.studies.builders import registered_factories

    factories = registered_factories(spec.controllers)
    if not factories or (workers == 1 and scheduler is None):
        return factories
    import pickle

    try:
        dumps = pickle.dumps
        if scheduler is not None:
            import cloudpickle  # Dask's serialiser: also lambdas and local functions

            dumps = cloudpickle.dumps
    except ImportError:  # pragma: no cover - Dask brings cloudpickle
        pass
    for name, factory in factories:
        try:
            dumps(factory)
        except Exception as exc:
            raise SweepError(
                f"the factory of controller {name!r} cannot be sent to the sweep's worker "
                f"processes ({type(exc).__name__}: {exc}); define it at the top level of a "
                "module or of your script, or run the sweep with workers=1"
            ) from exc
    return factories


def _counts(rows: Sequence[dict[str, str]]) -> dict[str, int]:
    return {s: sum(r["status"] == s for r in rows) for s in STATUSES}


def _progress_bar(spec: SweepSpec, initial: int, progress: bool | None) -> Any:
    from qbss_pin.utils.progress_bar import progress_bar

    enabled = sys.stderr.isatty() if progress is None else progress
    return progress_bar(
        total=spec.n_runs,
        initial=initial,
        unit="run",
        desc=f"sweep {spec.name}",
        disable=not enabled,
        file=sys.stderr,
        dynamic_ncols=True,
    )


def _resume(
    spec: SweepSpec, out: Path, columns: list[str], force: bool, retry_failed: bool
) -> tuple[list[dict[str, str]], list[dict[str, str]]]:
    """Rows (and timings) already recorded in ``out`` that this call keeps."""
    table_path, manifest_path = out / "results.csv", out / "sweep.json"
    if force or not table_path.exists():
        return [], []
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SweepError(
            f"{out} holds a results.csv but no readable sweep.json ({exc}); it is not a sweep "
            "folder this package wrote: choose another --out, or --force to start over"
        ) from exc
    if manifest.get("fingerprint") != spec.fingerprint():
        raise SweepError(
            f"{out} holds the table of another sweep ({manifest.get('source', '?')}, "
            f"fingerprint {str(manifest.get('fingerprint'))[:12]}; this file's is "
            f"{spec.fingerprint()[:12]}): choose another --out, or --force to start over"
        )
    try:
        rows = read_rows(table_path, columns)
    except ValueError as exc:
        raise SweepError(f"cannot resume: {exc}; use --force to start over") from exc
    if retry_failed:
        rows = [r for r in rows if r["status"] != "failed"]
    kept = {r["run_id"] for r in rows}
    seen: set[str] = set()
    unique = []
    for r in rows:  # a row recorded twice (a crash between two writes) counts once
        if r["run_id"] not in seen:
            seen.add(r["run_id"])
            unique.append(r)
    timing_path = out / "timing.csv"
    timings = []
    if timing_path.exists():
        with contextlib.suppress(ValueError):
            timings = [t for t in read_rows(timing_path, TIMING_COLUMNS) if t["run_id"] in kept]
    return unique, timings


def _write_manifest(
    spec: SweepSpec,
    out: Path,
    columns: list[str],
    rows: Sequence[dict[str, str]],
    state: str,
    workers: int,
    scheduler: str | None,
) -> None:
    from qbss_pin._version import __version__

    out.mkdir(parents=True, exist_ok=True)
    if not (out / "spec.toml").exists() or state == "running":
        write_text_atomic(out / "spec.toml", spec.text)
    manifest = {
        "layout_version": LAYOUT_VERSION,
        "name": spec.name,
        "description": spec.description,
        "source": spec.source,
        "fingerprint": spec.fingerprint(),
        "qbss_pin_version": __version__,
        "state": state,
        "n_runs": spec.n_runs,
        "recorded": len(rows),
        "counts": _counts(rows),
        "successes": sum(r["success"] == "true" for r in rows),
        "controllers": list(spec.controllers),
        "parameters": list(spec.parameters),
        "grid_parameters": [n for n, _ in spec.grid],
        "random_parameters": {n: d.describe() for n, d in spec.random},
        "metrics": list(spec.metrics),
        "tracking_metric": TRACKING_METRIC,
        "tracking_bound_m": spec.tracking_bound,
        **(
            {}
            if spec.rotation_bound is None
            else {"rotation_metric": ROTATION_METRIC, "rotation_bound_rad": spec.rotation_bound}
        ),
        "seed": spec.seed,
        "samples": spec.samples,
        "columns": columns,
        "backend": {"workers": workers, "scheduler": scheduler},
    }
    write_text_atomic(out / "sweep.json", json.dumps(manifest, indent=2) + "\n")


__all__ = [
    "ID_COLUMNS", "STATUSES", "STATUS_COLUMNS", "SweepInterrupted", "SweepOutcome",
    "default_output", "execute_run", "run_sweep", "table_columns",
]  # fmt: skip
