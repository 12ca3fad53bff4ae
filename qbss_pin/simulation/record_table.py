"""The recorded samples of a run: one row of floats per sample, in a table that grows.

The engine records 200 samples per simulated second by default, each about 100 numbers. A
row is written in place (no dictionary, no per-field array) and the columns become the
arrays of a :class:`~qbss_pin.simulation.result.SimulationResult` once, at the end (internal).

Row layout: ``t``, then the fields of :data:`~qbss_pin.simulation.result.ARRAY_FIELDS` in their
order (``closure_residual`` one column). The controller state (``n_states``) has a table of
its own, whose rows are the result's ``controller_states`` as they are (no copy: 3 MB in a
20 s paper run). The controller's signals are kept by name, one array per sample, since a
controller chooses their shapes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.simulation.kernels.record import write_row
from qbss_pin.simulation.result import ARRAY_FIELDS

Array = NDArray[np.float64]


def _column_slices() -> dict[str, slice]:
    columns, start = {}, 1
    for name, shape in ARRAY_FIELDS.items():
        size = math.prod(shape)
        columns[name] = slice(start, start + size)
        start += size
    return columns


#: Columns of each field of :data:`~qbss_pin.simulation.result.ARRAY_FIELDS` (column 0 is ``t``).
COLUMNS = _column_slices()
#: Columns of a row (the controller state is in a table of its own).
STATES = COLUMNS["closure_residual"].stop

_NAN3 = np.full(3, np.nan)
_NAN3.setflags(write=False)


# the layout that write_row writes
assert [(name, c.start) for name, c in COLUMNS.items()] == [
    ("x_o", 1), ("xd_o", 4), ("xdd_o", 7), ("x_d", 10), ("xd_d", 13), ("xdd_d", 16), ("q", 19),
    ("qd", 25), ("currents", 31), ("voltages", 37), ("voltage_commands", 43), ("tau", 49),
    ("tau_d", 55), ("F", 61), ("F_I", 67), ("closure_residual", 73),
] and STATES == 74  # fmt: skip


class RecordTable:
    """The recorded samples of one run.

    Args:
        n_states: Number of controller states (the last columns of a row).
        controller: The controller's name, for error messages.
        capacity: Rows to reserve (the expected number of samples); the table doubles when
            it runs out.
    """

    def __init__(self, n_states: int, controller: str, capacity: int = 1024) -> None:
        self.n_states = n_states
        self.controller = controller
        self._data = np.empty((max(1, capacity), STATES))
        self._states = np.empty((max(1, capacity), n_states))
        self._rows = 0
        self._signals: dict[str, list[Array]] = {}
        self._signal_shapes: dict[str, tuple[int, ...]] = {}

    def __len__(self) -> int:
        """Number of recorded samples."""
        return self._rows

    def append(
        self,
        t: float,
        Y: Array,
        xdd_o: Any,
        reference: tuple[Array, Array, Array] | None,
        q: Any,
        qd: Any,
        voltages: Any,
        voltage_commands: Any,
        tau: Any,
        tau_d: Any,
        F: Any,
        F_I: Any,
        closure_residual: float,
        signals: dict[str, Any],
    ) -> None:
        """Write one sample: the loop state ``Y = [x_o, xd_o, I, z]`` and what was evaluated.

        Every value is copied. Units and shapes as in
        :data:`~qbss_pin.simulation.result.ARRAY_FIELDS`.

        Raises:
            ParameterError: A value has the wrong shape; a signal is missing or changed its
                shape since the first sample.
        """
        if reference:
            x_d, xd_d, xdd_d = reference
            reference = (_vector("x_d", x_d, 3), _vector("xd_d", xd_d, 3),
                         _vector("xdd_d", xdd_d, 3))  # fmt: skip
        self._append(
            t, _vector("loop state", Y, 12 + self.n_states), _vector("xdd_o", xdd_o, 3),
            reference, _vector("q", q, 6), _vector("qd", qd, 6), _vector("voltages", voltages, 6),
            _vector("voltage_commands", voltage_commands, 6), _vector("tau", tau, 6),
            _vector("tau_d", tau_d, 6), _vector("F", F, 6), _vector("F_I", F_I, 6),
            float(closure_residual), signals,
        )  # fmt: skip

    def _append(
        self,
        t: float,
        Y: Array,
        xdd_o: Array,
        reference: tuple[Array, Array, Array] | None,
        q: Array,
        qd: Array,
        voltages: Array,
        voltage_commands: Array,
        tau: Array,
        tau_d: Array,
        F: Array,
        F_I: Array,
        closure_residual: float,
        signals: dict[str, Any],
    ) -> None:
        """:meth:`append` of values known to be float64 arrays of their shapes (unchecked)."""
        if self._rows == len(self._data):
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
            self._states = np.concatenate([self._states, np.empty_like(self._states)])
        x_d, xd_d, xdd_d = reference if reference else (_NAN3, _NAN3, _NAN3)
        write_row(self._data[self._rows], self._states[self._rows], t, Y, xdd_o, x_d, xd_d,
                  xdd_d, q, qd, voltages, voltage_commands, tau, tau_d, F, F_I,
                  closure_residual)  # fmt: skip
        if self._rows:
            self._append_signals(t, signals)
        else:
            self._first_signals(signals)
        self._rows += 1

    def _first_signals(self, signals: dict[str, Any]) -> None:
        """The first sample's signals set the names and the shapes."""
        values = {k: np.array(s, dtype=float, ndmin=1) for k, s in signals.items()}
        self._signal_shapes = {k: v.shape for k, v in values.items()}
        self._signals = {k: [v] for k, v in values.items()}

    def _append_signals(self, t: float, signals: dict[str, Any]) -> None:
        """A later sample's signals: the same names, each with its first shape (copied)."""
        values = []
        for name, shape in self._signal_shapes.items():
            try:
                value = np.array(signals[name], dtype=float, ndmin=1)
            except KeyError:
                raise ParameterError(
                    f"controller {self.controller!r} recorded no signal {name!r} at t = {t:.6g} "
                    f"s; it did at the first sample (signals: {', '.join(self._signal_shapes)})"
                ) from None
            if value.shape != shape:
                raise ParameterError(
                    f"controller {self.controller!r}: signal {name!r} has shape {value.shape} at "
                    f"t = {t:.6g} s, {shape} at the first sample; a signal keeps its shape"
                )
            values.append(value)
        for store, value in zip(self._signals.values(), values, strict=True):
            store.append(value)

    def arrays(self) -> tuple[dict[str, Array], Array, dict[str, Array]]:
        """``(fields, controller_states, signals)``: the columns as contiguous arrays.

        ``fields`` has ``t`` and every field of :data:`~qbss_pin.simulation.result.ARRAY_FIELDS`
        (``(n,) + shape``), ``controller_states`` is ``(n, n_states)``, ``signals`` ``(n, k)``
        by name (``(n,) + shape`` of each signal).
        """
        n = self._rows
        data = self._data[:n]
        fields: dict[str, Array] = {"t": data[:, 0].copy()}
        for name, shape in ARRAY_FIELDS.items():
            fields[name] = np.ascontiguousarray(data[:, COLUMNS[name]]).reshape((n, *shape))
        # the rows as they are when the table is full (a later row grows it into a new one)
        states = self._states if n == len(self._states) else self._states[:n].copy()
        signals = {name: _stacked(values) for name, values in self._signals.items()}
        return fields, states, signals


def _stacked(values: list[Array]) -> Array:
    """``np.array(values)`` of arrays of one shape, in a third of its time (4000 samples)."""
    if not values:
        return np.array(values)
    return np.concatenate(values).reshape((len(values), *values[0].shape))


def _vector(name: str, value: Any, size: int) -> Array:
    """``value`` as a float64 array of shape ``(size,)`` (a controller's output may be a list)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (size,):
        return value
    array = np.asarray(value, dtype=float)
    if array.shape != (size,):
        raise ParameterError(f"a recorded sample's {name}: shape {array.shape}, expected ({size},)")
    return array
