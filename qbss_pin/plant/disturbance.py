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
from qbss_pin.plant.kernels import paper_disturbance_into, paper_pattern_into
from qbss_pin.utils.arguments import checked_arguments


@checked_arguments
@dataclass(frozen=True, repr=False)
class PaperDisturbance:
    """The paper's disturbance (84), the same on every arm, optionally scaled.

    ``tau_d,i(t) = scale * [0.4 cos 2t, 0.1 sin t + cos 2t, 0.2 sin t]`` [N m], ``i = 1, 2``.

    On arms of more joints (a spatial cell, ``arm_joints = (n_1, n_2)``) the pattern repeats
    along each chain: joint ``j`` (1-based, base to tip) gets ``d_((j - 1) mod 3 + 1)(t)``, so
    a UR5 gets ``d_1, d_2, d_3, d_1, d_2, d_3`` and a Panda one more ``d_1``
    (docs/spatial-cells-design.md, section 7); with three joints per arm this is (84).

    Attributes:
        scale: Multiplier (dimensionless, finite); 0 switches the disturbance off. Or one
            multiplier per joint (``n_1 + n_2``, arm-major), to scale joints down to their
            effort limits.
        arm_joints: Joints of arm 1 and arm 2, each >= 1; ``(3, 3)`` is the paper's cell.

    Examples:
        >>> import qbss_pin as qp
        >>> disturbance = qp.PaperDisturbance(scale=2.0)
        >>> disturbance(0.0).tolist()  # tau_d(0) [N m], arm 1 then arm 2
        [0.8, 2.0, 0.0, 0.8, 2.0, 0.0]
        >>> qp.PaperDisturbance(0.0)(1.0).tolist() == [0.0] * 6  # scale 0: off
        True
    """

    scale: float | tuple[float, ...] = 1.0
    arm_joints: tuple[int, int] = (3, 3)

    def __post_init__(self) -> None:
        """Validate the scale and the joint counts."""
        joints = self.arm_joints
        if (
            not isinstance(joints, (tuple, list))
            or len(joints) != 2
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in joints)
        ):
            raise ParameterError(
                f"PaperDisturbance.arm_joints = {joints!r}: expected two joint counts >= 1"
            )
        object.__setattr__(self, "arm_joints", (int(joints[0]), int(joints[1])))
        if isinstance(self.scale, (tuple, list, np.ndarray)):
            values = list(self.scale)
            n = sum(self.arm_joints)
            if len(values) != n or not all(
                isinstance(v, (int, float, np.floating))
                and not isinstance(v, bool)
                and math.isfinite(v)
                for v in values
            ):
                raise ParameterError(
                    f"PaperDisturbance.scale = {self.scale!r}: expected a finite number or "
                    f"{n} (one per joint, arm-major)"
                )
            object.__setattr__(self, "scale", tuple(float(v) for v in values))
        elif isinstance(self.scale, bool) or not (
            isinstance(self.scale, (int, float)) and math.isfinite(self.scale)
        ):
            raise ParameterError(
                f"PaperDisturbance.scale = {self.scale!r}: expected a finite number"
            )
        # the compiled pattern's tables (write_into): joints per arm, one scale per joint
        n = sum(self.arm_joints)
        object.__setattr__(self, "_joint_counts", np.array(self.arm_joints, dtype=np.int64))
        object.__setattr__(self, "_joint_scales", np.broadcast_to(
            np.asarray(self.scale, dtype=float), (n,)).copy())  # fmt: skip

    def __repr__(self) -> str:
        """``PaperDisturbance(scale=...)``, with ``arm_joints`` unless the paper's ``(3, 3)``."""
        joints = "" if self.arm_joints == (3, 3) else f", arm_joints={self.arm_joints!r}"
        return f"PaperDisturbance(scale={self.scale!r}{joints})"

    @property
    def n_joints(self) -> int:
        """Number of joints of both arms."""
        return self.arm_joints[0] + self.arm_joints[1]

    def _is_paper_cell(self) -> bool:
        return self.arm_joints == (3, 3) and not isinstance(self.scale, tuple)

    def _pattern_into(self, t: float, out: NDArray[np.float64]) -> None:
        """The repeating pattern on ``arm_joints``, times the scale(s), into ``out`` (n,)."""
        s, c2 = math.sin(t), math.cos(2.0 * t)
        signals = (0.4 * c2, 0.1 * s + c2, 0.2 * s)
        k = 0
        for n in self.arm_joints:
            for j in range(n):
                out[k] = signals[j % 3]
                k += 1
        out *= np.asarray(self.scale, dtype=float)

    #: Every call returns a new float64 (n,) array (the plant need not copy it).
    returns_fresh_arrays = True

    def __call__(self, t: float) -> NDArray[np.float64]:
        """Joint disturbance torques (n,) [N m] at time ``t`` [s] (six for the paper's cell)."""
        out = np.empty(self.n_joints)
        self.write_into(t, out)
        return out

    def write_into(self, t: float, out: NDArray[np.float64]) -> None:
        """:meth:`__call__` at ``t`` [s] written into ``out`` (n,) [N m]."""
        if self._is_paper_cell():
            paper_disturbance_into(float(t), float(self.scale), out)  # type: ignore[arg-type]
        elif type(out) is np.ndarray and out.dtype == np.float64 and out.shape == (self.n_joints,):
            # _pattern_into compiled, bitwise (signal times scale, one product per joint)
            paper_pattern_into(float(t), self._joint_counts, self._joint_scales, out)
        else:
            self._pattern_into(float(t), out)


@dataclass(frozen=True, repr=False)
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

    #: Joints of both arms (6 for the paper's cell; a spatial plant uses ``n``).
    n_joints: int = 6

    def __post_init__(self) -> None:
        """Validate the joint count."""
        n = self.n_joints
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ParameterError(f"NoDisturbance.n_joints = {n!r}: expected an integer >= 1")

    def __repr__(self) -> str:
        """``NoDisturbance()`` for six joints, else with the count."""
        return (
            "NoDisturbance()" if self.n_joints == 6 else f"NoDisturbance(n_joints={self.n_joints})"
        )

    #: Every call returns a new float64 (n,) array (the plant need not copy it).
    returns_fresh_arrays = True

    def __call__(self, t: float) -> NDArray[np.float64]:
        """Zero torques (n,) [N m]."""
        return np.zeros(self.n_joints)

    def write_into(self, t: float, out: NDArray[np.float64]) -> None:
        """Zero torques written into ``out`` (n,) [N m]."""
        out.fill(0.0)
