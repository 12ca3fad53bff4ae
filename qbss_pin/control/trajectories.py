"""Desired object trajectories with exact analytic first and second derivatives.

A trajectory is any object with ``evaluate(t) -> (x_d, xd_d, xdd_d)``, three arrays (3,)
[m, m, rad], [m/s, m/s, rad/s], [m/s^2, m/s^2, rad/s^2]. Shipped:

- :class:`Lemniscate` (``lemniscate``, the default): the paper's path (85) with the y
  denominator read as ``1 + sin(t)^2`` (DESIGN section 4: almost surely a misprint);
- :class:`PaperPrintedPath` (``paper-printed``): (85) exactly as printed,
  ``y_d = 1.65 + 0.5 sin t cos t / (1 + sin(t + 4) sin t)``.

Both have ``x_d = 0.5 cos(t + 4) / (1 + sin(t)^2)`` and ``phi_d = 0``; the centre and the
amplitudes are fields, so a user can move or scale them. Both also have ``write_into(t,
out)``, the same values written into the rows of ``out`` (3, 3): the compiled closed loop
(:mod:`qbss_pin.simulation.kernels.loop`) writes them straight into its workspace.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.control.kernels import figure_eight_into, figure_eight_rows
from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]


class Trajectory(Protocol):
    """A desired object trajectory.

    Any object with ``evaluate(t)`` returning ``(x_d, xd_d, xdd_d)`` at time ``t`` [s], three
    arrays (3,) in [m, m, rad], [m/s, m/s, rad/s] and [m/s^2, m/s^2, rad/s^2], is a
    trajectory: no base class is needed. (The shipped ones also have a ``name``.)

    Examples:
        >>> import math
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> class Circle:
        ...     # A circle of radius r [m] about (0, 1.65) m at w [rad/s], phi_d = 0.
        ...
        ...     def __init__(self, r=0.1, w=1.0):
        ...         self.r, self.w = r, w
        ...
        ...     def evaluate(self, t):
        ...         r, w = self.r, self.w
        ...         c, s = math.cos(w * t), math.sin(w * t)
        ...         pose = np.array([r * c, 1.65 + r * s, 0.0])  # [m, m, rad]
        ...         twist = np.array([-r * w * s, r * w * c, 0.0])  # [m/s, m/s, rad/s]
        ...         accel = np.array([-r * w * w * c, -r * w * w * s, 0.0])  # [m/s^2, ...]
        ...         return pose, twist, accel
        >>> circle = Circle()
        >>> circle.evaluate(0.0)[0].tolist()
        [0.1, 1.65, 0.0]
        >>> cell = qp.build_cell(qp.load_scenario("paper"))
        >>> plant = qp.CooperativePlant(cell)
        >>> y0 = plant.initial_state(circle.evaluate(0.0)[0])  # start on the path, at rest
        >>> options = qp.SimulationOptions(t_final=0.05)  # [s]
        >>> qp.simulate(plant, qp.TaskSpacePID(cell, circle), y0, options).completed
        True
    """

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        """Return ``(x_d, xd_d, xdd_d)`` at time ``t`` [s]."""
        ...


def _figure_eight(
    t: float, phase: float, printed: bool, center: tuple[float, float],
    amplitude: tuple[float, float],
) -> tuple[Array, Array, Array]:  # fmt: skip
    """Pose, twist and acceleration (3,) each of the path (85) (see :func:`figure_eight_into`)."""
    out = np.empty((3, 3))
    figure_eight_into(
        float(t), phase, printed, center[0], center[1], amplitude[0], amplitude[1], out
    )
    return out[0], out[1], out[2]


def _figure_eight_rows(
    times: ArrayLike, phase: float, printed: bool, center: tuple[float, float],
    amplitude: tuple[float, float], out: Array,
) -> None:  # fmt: skip
    """:func:`_figure_eight` at each of ``times`` (n,) [s], into ``out`` (n, 3, 3)."""
    grid = np.ascontiguousarray(times, dtype=float)
    if grid.ndim != 1 or out.shape != (len(grid), 3, 3):
        raise ParameterError(
            f"times must be a vector (n,) and out (n, 3, 3); got {grid.shape} and {out.shape}"
        )
    figure_eight_rows(grid, phase, printed, center[0], center[1], amplitude[0], amplitude[1], out)


def _write_figure_eight(
    t: float, phase: float, printed: bool, center: tuple[float, float],
    amplitude: tuple[float, float], out: Array,
) -> None:  # fmt: skip
    """:func:`_figure_eight` written into the rows of ``out`` (3, 3)."""
    figure_eight_into(
        float(t), phase, printed, center[0], center[1], amplitude[0], amplitude[1], out
    )


@checked_arguments
@dataclass(frozen=True)
class Lemniscate:
    """Figure-eight lemniscate: (85) with the y denominator read as ``1 + sin(t)^2`` (default).

    ``x_d = cx + ax cos(t + 4) / (1 + sin^2 t)``,
    ``y_d = cy + ay sin t cos t / (1 + sin^2 t)``, ``phi_d = 0``.

    Attributes:
        center: ``(cx, cy)`` [m]; default (0, 1.65).
        amplitude: ``(ax, ay)`` [m]; default (0.5, 0.5).
        phase: The ``4`` in ``cos(t + 4)`` [rad].

    Examples:
        >>> import qbss_pin as qp
        >>> path = qp.Lemniscate(center=(0.0, 1.5), amplitude=(0.3, 0.3))  # [m], [m]
        >>> x_d, xd_d, xdd_d = path.evaluate(0.0)
        >>> x_d.round(4).tolist(), xd_d.round(4).tolist()  # [m, m, rad], [m/s, m/s, rad/s]
        ([-0.1961, 1.5, 0.0], [0.227, 0.3, 0.0])
    """

    center: tuple[float, float] = (0.0, 1.65)
    amplitude: tuple[float, float] = (0.5, 0.5)
    phase: float = 4.0
    name: str = "lemniscate"

    def __post_init__(self) -> None:
        """Validate that every field is finite."""
        _check_finite(self.name, [*self.center, *self.amplitude, self.phase])

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        """Return ``(x_d, xd_d, xdd_d)`` at time ``t`` [s] (exact derivatives)."""
        return _figure_eight(t, self.phase, False, self.center, self.amplitude)

    def write_into(self, t: float, out: Array) -> None:
        """:meth:`evaluate` at ``t`` [s] written into the rows of ``out`` (3, 3)."""
        _write_figure_eight(t, self.phase, False, self.center, self.amplitude, out)

    def write_rows(self, times: ArrayLike, out: Array) -> None:
        """:meth:`evaluate` at each of ``times`` (n,) [s], into ``out[k]`` (n, 3, 3), at once."""
        _figure_eight_rows(times, self.phase, False, self.center, self.amplitude, out)


@checked_arguments
@dataclass(frozen=True)
class PaperPrintedPath:
    """The desired path (85) exactly as printed in the paper.

    ``x_d = cx + ax cos(t + 4) / (1 + sin^2 t)``,
    ``y_d = cy + ay sin t cos t / (1 + sin(t + 4) sin t)``, ``phi_d = 0``. The y denominator
    falls to about 0.17, so the path reaches y = 2.84 m at 3.2 m/s and 19 m/s^2.

    Attributes:
        center: ``(cx, cy)`` [m]; default (0, 1.65).
        amplitude: ``(ax, ay)`` [m]; default (0.5, 0.5).
        phase: The ``4`` in ``cos(t + 4)`` and ``sin(t + 4)`` [rad].

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> times = np.linspace(0.0, 2.0 * np.pi, 2001)  # one period [s]
        >>> def highest(path):  # largest y_d over a period [m]
        ...     return round(max(float(path.evaluate(t)[0][1]) for t in times), 2)
        >>> highest(qp.PaperPrintedPath()), highest(qp.Lemniscate())
        (2.84, 1.83)
    """

    center: tuple[float, float] = (0.0, 1.65)
    amplitude: tuple[float, float] = (0.5, 0.5)
    phase: float = 4.0
    name: str = "paper-printed"

    def __post_init__(self) -> None:
        """Validate that every field is finite."""
        _check_finite(self.name, [*self.center, *self.amplitude, self.phase])

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        """Return ``(x_d, xd_d, xdd_d)`` at time ``t`` [s] (exact derivatives)."""
        return _figure_eight(t, self.phase, True, self.center, self.amplitude)

    def write_into(self, t: float, out: Array) -> None:
        """:meth:`evaluate` at ``t`` [s] written into the rows of ``out`` (3, 3)."""
        _write_figure_eight(t, self.phase, True, self.center, self.amplitude, out)

    def write_rows(self, times: ArrayLike, out: Array) -> None:
        """:meth:`evaluate` at each of ``times`` (n,) [s], into ``out[k]`` (n, 3, 3), at once."""
        _figure_eight_rows(times, self.phase, True, self.center, self.amplitude, out)


@checked_arguments
@dataclass(frozen=True)
class ConstantPose:
    """Hold one object pose (regulation): zero desired velocity and acceleration.

    Attributes:
        pose: ``(x, y, phi)`` [m, m, rad].

    Examples:
        >>> import qbss_pin as qp
        >>> hold = qp.ConstantPose((0.1, 1.6, 0.2))  # [m, m, rad]
        >>> [a.tolist() for a in hold.evaluate(3.0)]  # pose, twist, acceleration
        [[0.1, 1.6, 0.2], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        >>> scenario = qp.load_scenario("paper", ["trajectory.name=constant"])
        >>> qp.build_trajectory(scenario)  # a scenario's constant pose: the default one
        ConstantPose(pose=(0.0, 1.65, 0.0), name='constant')
    """

    pose: tuple[float, float, float] = (0.0, 1.65, 0.0)
    name: str = "constant"

    def __post_init__(self) -> None:
        """Validate that the pose is finite."""
        _check_finite(self.name, list(self.pose))

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        """Return ``(pose, 0, 0)``."""
        return np.array(self.pose, dtype=float), np.zeros(3), np.zeros(3)


#: Shipped trajectories by name.
TRAJECTORIES: dict[str, type] = {
    "lemniscate": Lemniscate,
    "paper-printed": PaperPrintedPath,
    "constant": ConstantPose,
}


def trajectory_by_name(name: str) -> Trajectory:
    """Return a shipped trajectory with its default parameters.

    Raises:
        ParameterError: Unknown name (the message lists the shipped ones).
    """
    try:
        return TRAJECTORIES[name]()
    except KeyError:
        raise ParameterError(
            f"unknown trajectory {name!r}; shipped trajectories: {', '.join(TRAJECTORIES)}"
        ) from None


def _check_finite(name: str, values: list[float]) -> None:
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        raise ParameterError(f"trajectory {name!r}: every parameter must be a finite number")
