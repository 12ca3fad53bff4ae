"""Continuous time (the paper's setting): the controller inside the ODE, a stiff solver.

The internal-force loop makes the system stiff (eigenvalues near -5e5 1/s with
``K_I = 100``, DESIGN section 9), so the default solver is the implicit BDF with the
structured Jacobian of :class:`~qbss_pin.simulation.loop._Loop`. The run is stepped by hand:
every accepted step is checked, the recorded samples come from each step's interpolant
(in batches, :class:`_PendingRecords`), and a solver failure is explained by the plant's or
the controller's failure behind it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import integrate

from qbss_pin.errors import (
    IntegrationError,
    LoopClosureError,
    NonFiniteStateError,
    SimulationError,
    SingularityError,
    UnreachablePoseError,
)
from qbss_pin.plant.cooperative_plant import (
    POSE,
)
from qbss_pin.simulation.bdf import CompiledBDF
from qbss_pin.simulation.loop import (
    _Loop,
)
from qbss_pin.simulation.options import (
    _IMPLICIT,
    SimulationOptions,
)
from qbss_pin.simulation.progress import _Progress

Array = NDArray[np.float64]


def _run_continuous(
    loop: _Loop, Y0: Array, options: SimulationOptions, progress: _Progress
) -> None:
    t_final = options.t_final
    grid = np.linspace(0.0, t_final, round(t_final * options.output_rate) + 1)
    solver_class = _solver_class(options.method)
    kwargs: dict[str, Any] = {
        "rtol": options.rtol,
        "atol": options.atol,
        "max_step": options.max_step,
    }
    if options.method in _IMPLICIT and options.structured_jacobian:
        kwargs["jac"] = loop.jacobian
    solver = solver_class(loop.rhs, 0.0, Y0, t_final, **kwargs)
    loop.record(0.0, Y0)
    pending = _PendingRecords(loop)
    failure: SimulationError | None = None
    try:
        _integrate(loop, solver, grid, options, progress, pending)
    except SimulationError as exc:
        failure = exc
    # the samples before the failure first: one of them may fail earlier, and so stop the run
    pending.flush()
    if failure is not None:
        raise failure


class _PendingRecords:
    """Recorded samples of the continuous mode, evaluated in batches of :data:`_BATCH`.

    A record between solver steps costs more than the same record among others: the solver's
    and the record's code and data evict each other from the processor's caches. Taken in
    batches, the records and the steps each run warm (about a tenth of a run; see
    docs/performance.md). The results are the same: each sample is evaluated at its own
    ``(t, Y)``, in order, and a run that fails flushes the batch before it stops, so a failure
    at an earlier sample still stops the run there, with the same partial result.
    """

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop
        self.samples: list[tuple[float, Array]] = []

    def add(self, t: float, Y: Array) -> None:
        """Record ``(t, Y)`` (``Y`` is kept, not copied) with the next batch."""
        self.samples.append((t, Y))
        if len(self.samples) >= _BATCH:
            self.flush()

    def flush(self) -> None:
        """Record the samples of this batch, in order (raises as :meth:`_Loop.record`)."""
        samples, self.samples = self.samples, []
        record = self.loop.record
        for t, Y in samples:
            record(t, Y)


#: Recorded samples per batch in continuous mode (0.5 s of a 200 Hz recording).
_BATCH = 100


def _integrate(
    loop: _Loop,
    solver: integrate.OdeSolver,
    grid: Array,
    options: SimulationOptions,
    progress: _Progress,
    pending: _PendingRecords,
) -> None:
    """Step ``solver`` to its end, checking each step; the output times go to ``pending``."""
    tiny_steps = 0
    next_index = 1
    while solver.status == "running":
        try:
            message = solver.step()
        except (ValueError, ZeroDivisionError, FloatingPointError, np.linalg.LinAlgError) as exc:
            # SciPy's LU refuses NaN Jacobians: report what became non-finite, and when.
            _raise_solver_failure(loop, solver.t, f"{type(exc).__name__}: {exc}")
        if solver.status == "failed":
            _raise_solver_failure(loop, solver.t, message)
        loop.check_state(solver.t, solver.y)
        loop.check_reach(solver.t, solver.y)
        tiny_steps = tiny_steps + 1 if solver.step_size < options.min_step else 0
        if solver.status == "running" and tiny_steps >= _STALLED_STEPS:
            _raise_stalled(loop, solver.t, solver.y, solver.step_size)
        loop.smallest_step = min(loop.smallest_step, solver.step_size or math.inf)
        if next_index < len(grid) and grid[next_index] <= solver.t:
            stop = next_index
            while stop < len(grid) and grid[stop] <= solver.t:
                stop += 1
            times = grid[next_index:stop]
            # one evaluation of the step's interpolant at all its output times, one row each
            dense = solver.dense_output()
            rows = dense.rows(times) if hasattr(dense, "rows") else dense(times).T
            for t_rec, Y_rec in zip(times, rows, strict=True):  # rows: a fresh array
                pending.add(float(t_rec), solver.y.copy() if t_rec == solver.t else Y_rec)
            next_index = stop
        progress.update(solver.t)


def _solver_class(method: str) -> type[integrate.OdeSolver]:
    """The solver class of ``SimulationOptions.method``."""
    if method == "BDF":
        return CompiledBDF
    if method == "scipy-BDF":
        return integrate.BDF
    return getattr(integrate, method)


#: Consecutive accepted steps below ``min_step`` after which the solver counts as stalled.
_STALLED_STEPS = 50


def _raise_stalled(loop: _Loop, t: float, Y: Array, step: float) -> None:
    """Explain a stalled solver: an arm at the edge of its workspace, else the last failure."""
    spatial = getattr(loop, "condition_numbers", None)  # the spatial loop's (its own IK)
    if spatial is not None:
        cond = spatial(Y)
    else:
        cell = loop.plant.cell
        cond = cell.jacobian_condition_numbers(cell.ik(Y[POSE]))
    arm = int(np.argmax(cond)) + 1
    stalled = f"the {loop.options.method} solver's steps shrank to {step:.3g} s"
    if np.max(cond) > 100.0:
        raise SingularityError(
            f"arm {arm} is at the edge of its workspace at t = {t:.6g} s (Jacobian condition "
            f"number {np.max(cond):.3g}); {stalled}",
            t,
            f"arm {arm} Jacobian",
        )
    _raise_solver_failure(loop, t, stalled)


def _raise_solver_failure(loop: _Loop, t: float, message: str | None) -> None:
    """Raise the specific error behind a solver failure (the plant's, else the solver's).

    A plant failure or a non-finite derivative met at a trial state counts only if it is
    recent (within ten maximal steps of the failure): the solver recovers from earlier ones.
    """
    window = 10.0 * loop.options.max_step
    stopped = f"the {loop.options.method} solver stopped at t = {t:.6g} s: {message}"
    failure = (
        loop.last_failure if loop.last_failure and t - loop.last_failure[0] <= window else None
    )
    nonfinite = (
        loop.last_nonfinite
        if loop.last_nonfinite and t - loop.last_nonfinite[0] <= window
        else None
    )
    if failure is not None:
        t_fail, exc = failure
        if isinstance(exc, UnreachablePoseError):
            raise LoopClosureError(
                f"loop closure lost near t = {t_fail:.6g} s: {exc} ({stopped})",
                t_fail,
                f"arm {exc.arm} reach",
            )
        raise SingularityError(
            f"singular configuration near t = {t_fail:.6g} s: {exc} ({stopped})",
            t_fail,
            f"arm {exc.arm} Jacobian",
        )
    if nonfinite is not None:
        t_nan, quantity = nonfinite
        if t_nan <= t:
            raise NonFiniteStateError(
                f"the {quantity} became non-finite at t = {t_nan:.6g} s ({stopped})",
                t_nan,
                quantity,
            )
        # met at a trial state of a step the solver did not accept: the run ends where the
        # solver stopped, which is what the message and the error's time give
        raise NonFiniteStateError(
            f"the {quantity} became non-finite after t = {t:.6g} s, in a trial step to "
            f"t = {t_nan:.6g} s that the solver did not accept ({stopped})",
            t,
            quantity,
        )
    raise IntegrationError(
        f"the {loop.options.method} solver failed at t = {t:.6g} s: {message}", t, "solver"
    )


def continuous_noise_warning(noise_rate: float, t_final: float) -> str:
    """The warning for sensor noise in a continuous-time run (noise at ``noise_rate`` [Hz]).

    The noise is piecewise constant, so the right-hand side jumps at every new sample; the
    implicit solver has to cut its steps down at each jump (on the paper scenario with
    ``force_std = 0.1 N``: 19 s of wall time per simulated second on this 2-core machine,
    against 0.03 s without noise).
    """
    jumps = math.floor(t_final * noise_rate + 1e-9)
    return (
        f"sensor noise in continuous time: the readings jump {jumps} times in this run (a new "
        f"noise sample every {1e3 / noise_rate:.3g} ms), and the solver has to restart its "
        f"steps at each jump, so the run is much slower than without noise (about 20 s of wall "
        f"time per simulated second on a 2-core machine). A real controller sees this noise "
        f"once per sample: mode = 'sampled' with rate = {noise_rate:g} runs it that way"
    )
