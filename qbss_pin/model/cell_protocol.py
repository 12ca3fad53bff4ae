"""What every cooperative cell offers the layers above it, planar or spatial.

:class:`CellModel` is the protocol that :class:`~qbss_pin.model.cooperative_cell.CooperativeCell`
(three task axes, 3R arms) and :class:`~qbss_pin.model.spatial_cell.SpatialCell` (six task axes,
arms of six or more joints) both satisfy, so that a plant, a controller or a study written
against it takes either (docs/spatial-cells-design.md, section 2). ``k = n_task``:

- a *pose* is the planar ``(x, y, phi)`` or a ``pin.SE3``; a *twist* is (k,), world axes;
- :meth:`CellModel.pose_error` is the tracking error ``e`` (k,) of the laws: ``x_o - x_d`` for
  the planar cell (as the planar laws compute it, unwrapped), ``[p - p_d; log3(R R_d^T)]`` on
  the task axes for the spatial one (the rotation error in world axes);
- :meth:`CellModel.twist_error` is the error rate ``e_dot`` (k,) the laws use: the twist
  difference (world axes), the exact rate of ``e`` at zero error;
- :meth:`CellModel.voltage_map` is the voltage map (17) at a pose: ``v = J_e^T F_Ic +
  J_e^T G^+ u`` (n,) [V] (the planar cell reads ``phi`` from its pose);
- :meth:`CellModel.grasp_jacobian` maps the object twist to the two end-effector twists
  (2k x k); its transpose is the grasp matrix of wrenches.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@runtime_checkable
class CellModel(Protocol):
    """The members a cooperative cell offers, whatever its task space.

    Attributes:
        n_task: Number of task axes ``k`` (3 planar, 6 spatial).
        nq: Number of joints of both arms ``n``.
        arm_sizes: Joints of arm 1 and arm 2.
        gravity: Magnitude of gravity [m/s^2].
    """

    n_task: int
    nq: int
    arm_sizes: tuple[int, int]
    gravity: float

    def ik(self, pose: Any) -> Array:
        """Joint angles (n,) [rad] holding the object at ``pose``."""

    def object_pose(self, q: ArrayLike) -> Any:
        """Object pose from the joint angles (through arm 1)."""

    def closure_residual(self, q: ArrayLike, pose: Any) -> float:
        """Largest grasp error [m and rad]."""

    def pose_error(self, pose: Any, pose_d: Any) -> Array:
        """Tracking error ``e`` (k,) [m, rad] of ``pose`` against ``pose_d``."""

    def jacobian_ee_in_world(self, q: ArrayLike) -> Array:
        """``J_e`` (2k x n), world-aligned, on the task axes."""

    def grasp_jacobian(self, pose: Any) -> Array:
        """``J_o`` (2k x k): object twist to the end-effector twists."""

    def grasp_matrix_pinv(self, pose: Any) -> Array:
        """``G^+ = pinv(J_o^T)`` (2k x k), the load sharing of (17)."""

    def internal_wrench_projector(self, pose: Any) -> Array:
        """``I - G^+ G`` (2k x 2k) with ``G = J_o^T``."""

    def internal_wrench(self, pose: Any, F: ArrayLike) -> Array:
        """``F_I = (I - G^+ G) F`` (2k,) [N, N m]: the internal part of grasp wrenches."""

    def twist_error(self, twist: ArrayLike, twist_d: ArrayLike) -> Array:
        """Error rate ``e_dot`` (k,) [m/s, rad/s]: the twist difference, world axes."""

    def voltage_map(self, q: ArrayLike, pose: Any, u: ArrayLike, F_Ic: ArrayLike) -> Array:
        """The voltage map (17) (n,) [V] from ``u`` (k,) and ``F_Ic`` (2k,) at ``pose``."""
