"""Joint disturbance torques ``tau_d(t)`` acting on both arms.

A disturbance is any callable ``t -> tau_d`` returning the six joint torques [N m]
(arm-major) that enter the arm equations as ``M qdd + C qd + G + tau_d = tau - J^T F``.

The plant copies what a disturbance returns (it keeps the value, read-only, while ``t``
repeats) unless the disturbance's class sets ``returns_fresh_arrays = True``: a promise that
every call returns a new float64 array of shape (6,), as the shipped ones do. A disturbance
may also have ``write_into(t, out)``, writing the same values into ``out`` (6,) (the shipped
ones do): the compiled closed loop (:mod:`qbss_pin.simulation.kernels.loop`) then writes them
straight
into its workspace.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.plant.kernels import paper_disturbance_into
from qbss_pin.utils.arguments import checked_arguments


@checked_arguments
@dataclass(frozen=True)
class PaperDisturbance:
    """The paper's disturbance (84), the same on every arm, optionally scaled.

    ``tau_d,i(t) = scale * [0.4 cos 2t, 0.1 sin t + cos 2t, 0.2 sin t]`` [N m], ``i = 1, 2``.

    Attributes:
        scale: Multiplier (dimensionless, finite); 0 switches the disturbance off.

    Examples:
        >>> import qbss_pin as qp
        >>> disturbance = qp.PaperDisturbance(scale=2.0)
        >>> disturbance(0.0).tolist()  # tau_d(0) [N m], arm 1 then arm 2
        [0.8, 2.0, 0.0, 0.8, 2.0, 0.0]
        >>> qp.PaperDisturbance(0.0)(1.0).tolist() == [0.0] * 6  # scale 0: off
        True
    """

    scale: float = 1.0

    def __post_init__(self) -> None:
        """Validate the scale."""
        if isinstance(self.scale, bool) or not (
            isinstance(self.scale, (int, float)) and math.isfinite(self.scale)
        ):
            raise ParameterError(
                f"PaperDisturbance.scale = {self.scale!r}: expected a finite number"
            )

    #: Every call returns a new float64 (6,) array (the plant need not copy it).
    returns_fresh_arrays = True

    def __call__(self, t: float) -> NDArray[np.float64]:
        """Joint disturbance torques (6,) [N m] at time ``t`` [s]."""
        out = np.empty(6)
        paper_disturbance_into(float(t), float(self.scale), out)
        return out

    def write_into(self, t: float, out: NDArray[np.float64]) -> None:
        """:meth:`__call__` at ``t`` [s] written into ``out`` (6,) [N m]."""
        paper_disturbance_into(float(t), float(self.scale), out)


@dataclass(frozen=True)
class NoDisturbance:
    """Zero disturbance.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> qp.NoDisturbance()(1.0).tolist()  # tau_d [N m]
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        >>> cell = qp.build_cell(qp.load_scenario("paper"))
        >>> qp.CooperativePlant(cell).disturbance  # the plant's default
        NoDisturbance()
        >>> push = qp.CooperativePlant(cell, disturbance=lambda t: np.full(6, 0.1))  # any t -> (6,)
        >>> push.disturbance_at(0.0).tolist()
        [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
    """

    #: Every call returns a new float64 (6,) array (the plant need not copy it).
    returns_fresh_arrays = True

    def __call__(self, t: float) -> NDArray[np.float64]:
        """Zero torques (6,) [N m]."""
        return np.zeros(6)

    def write_into(self, t: float, out: NDArray[np.float64]) -> None:
        """Zero torques written into ``out`` (6,) [N m]."""
        out.fill(0.0)
