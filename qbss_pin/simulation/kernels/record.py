"""The compiled writer of one recorded row (:class:`~qbss_pin.simulation.record_table.RecordTable`).

The row layout (the columns of the table and their order) is
:data:`qbss_pin.simulation.record_table.COLUMNS`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]


@njit(cache=True)
def write_row(
    row: Array,
    state_row: Array,
    t: float,
    Y: Array,
    xdd_o: Array,
    x_d: Array,
    xd_d: Array,
    xdd_d: Array,
    q: Array,
    qd: Array,
    voltages: Array,
    voltage_commands: Array,
    tau: Array,
    tau_d: Array,
    F: Array,
    F_I: Array,
    closure_residual: float,
) -> None:  # pragma: no cover - compiled
    """One row of the table (the layout of the module docstring), in one call.

    The controller state (``Y[12:]``) goes to ``state_row``.

    Numba unboxes each array argument for about 80 ns, a NumPy slice assignment takes about
    500 ns: one call writes the 16 fields for less than a third of their assignments.
    """
    row[0] = t
    for k in range(3):
        row[1 + k] = Y[k]  # x_o
        row[4 + k] = Y[3 + k]  # xd_o
        row[7 + k] = xdd_o[k]
        row[10 + k] = x_d[k]
        row[13 + k] = xd_d[k]
        row[16 + k] = xdd_d[k]
    for k in range(6):
        row[19 + k] = q[k]
        row[25 + k] = qd[k]
        row[31 + k] = Y[6 + k]  # currents
        row[37 + k] = voltages[k]
        row[43 + k] = voltage_commands[k]
        row[49 + k] = tau[k]
        row[55 + k] = tau_d[k]
        row[61 + k] = F[k]
        row[67 + k] = F_I[k]
    row[73] = closure_residual
    for k in range(Y.shape[0] - 12):
        state_row[k] = Y[12 + k]  # controller state


@njit(cache=True)
def unwrap_rows(p: Array) -> Array:  # pragma: no cover - compiled
    """``numpy.unwrap(p, axis=0)`` of angles ``p`` (n, m) [rad], bit for bit, in one pass.

    NumPy's steps, column by column: the difference ``d`` of two rows, taken to
    ``(d + pi) mod 2 pi - pi`` (``+pi`` where that gives ``-pi`` for ``d > 0``), its change
    from ``d`` (0 where ``|d| < pi``) summed down the rows and added to ``p``; without
    NumPy's five temporaries of ``p``'s size.
    """
    n, m = p.shape
    up = p.copy()
    period = 2.0 * np.pi
    high = period / 2.0
    for j in range(m):
        correction = 0.0
        for i in range(1, n):
            d = p[i, j] - p[i - 1, j]
            dmod = (d + high) % period - high  # numpy.mod: the sign of the period
            if dmod == -high and d > 0.0:
                dmod = high
            change = dmod - d
            if abs(d) < high:
                change = 0.0
            correction += change
            up[i, j] = p[i, j] + correction
    return up
