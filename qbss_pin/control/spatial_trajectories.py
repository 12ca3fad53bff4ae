"""Desired paths in SE(3) for spatial cells: the lemniscate (85) in a tilted plane, turning.

:class:`SpatialLemniscate` is the paper's figure eight (85) (the :class:`~qbss_pin.control.
trajectories.Lemniscate` reading, ``1 + sin^2 t``) drawn in a plane through ``center`` whose
axes are the first two columns of ``plane_rotation``, with an orientation motion on two axes
(docs/spatial-cells-design.md, section 8)::

    p_d(t) = c + P [a_x X(t), a_y Y(t), 0]^T
    R_d(t) = R_0 exp([theta_1(t)] e_x) exp([theta_2(t)] e_y),
    theta_1 = alpha_1 sin t,   theta_2 = alpha_2 sin 2t

with ``X = cos(t + 4) / (1 + sin^2 t)``, ``Y = sin t cos t / (1 + sin^2 t)``. The twist is
``V_d = [pdot_d; w_d]`` (world axes, DESIGN section 12) with the analytic
``w_d = R_0 (thetadot_1 e_x + thetadot_2 Rx(theta_1) e_y)`` and
``wdot_d = R_0 (thetaddot_1 e_x + thetaddot_2 Rx(theta_1) e_y
+ thetadot_1 thetadot_2 e_x x Rx(theta_1) e_y)``.

:meth:`SpatialLemniscate.evaluate` returns the pose as ``[p (3), quaternion (x, y, z, w)]``
(7,), the layout of the spatial plant's state, with the twist and its rate (6,) each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.control.kernels import figure_eight_into
from qbss_pin.control.spatial_kernels import spatial_lemniscate_into
from qbss_pin.errors import ParameterError
from qbss_pin.model.spatial_arm import placement_pose, pose_placement
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]
_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])


class SpatialTrajectory(Protocol):
    """A desired object path in SE(3) for a spatial cell.

    Any object with ``evaluate(t)`` returning ``(pose (7,), V_d (6,), Vdot_d (6,))`` at time
    ``t`` [s] is one: the pose ``[p; quaternion (x, y, z, w)]`` [m, 1], the twist ``[v; w]``
    [m/s, rad/s] and its rate [m/s^2, rad/s^2], world axes (:class:`SpatialLemniscate`,
    :class:`ConstantPlacement`). No base class is needed.
    """

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        """``(pose (7,), V_d (6,), Vdot_d (6,))`` at ``t`` [s]."""
        ...


def rotation_from_rpy(rpy: ArrayLike) -> Array:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` (3x3) from ``(roll, pitch, yaw)`` [rad] (URDF's order)."""
    r = np.asarray(rpy, dtype=float)
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise ParameterError(
            f"rpy must be three finite angles (roll, pitch, yaw) [rad], got {rpy!r}"
        )
    return np.array(pin.rpy.rpyToMatrix(r[0], r[1], r[2]))


def _rotation(value: ArrayLike, name: str) -> Array:
    R = np.asarray(value, dtype=float)
    if R.shape == (3,):
        return rotation_from_rpy(R)
    if R.shape != (3, 3) or np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
        raise ParameterError(
            f"SpatialLemniscate.{name} must be a rotation matrix (3x3) or (roll, pitch, yaw) "
            f"[rad], got {value!r}"
        )
    return R


@checked_arguments
@dataclass(frozen=True, eq=False)
class SpatialLemniscate:
    """The lemniscate (85) in a tilted plane with an orientation motion on two axes.

    Attributes:
        center: ``c`` (3,) [m], world axes: the centre of the figure eight.
        amplitude: ``(a_x, a_y)`` [m] along the plane's first two axes.
        plane_rotation: ``P``: the plane's axes are its first two columns (3x3, or
            ``(roll, pitch, yaw)`` [rad]).
        rotation: ``R_0``, the object's orientation at ``theta = 0`` (3x3 or rpy [rad]).
        angles: ``(alpha_1, alpha_2)`` [rad], amplitudes of the turns about ``R_0 e_x``
            and (after the first) ``e_y``.
        phase: The ``4`` in ``cos(t + 4)`` [rad].
        name: Trajectory name.

    Raises:
        ParameterError: A field is not finite or not of its shape.

    Examples:
        >>> import numpy as np
        >>> from qbss_pin.control.spatial_trajectories import SpatialLemniscate
        >>> path = SpatialLemniscate(center=(0.0, 0.0, 0.5), amplitude=(0.15, 0.15),
        ...                          plane_rotation=(0.5, 0.0, 0.0), angles=(0.26, 0.26))
        >>> pose, twist, twist_dot = path.evaluate(0.0)  # [m, quaternion], [m/s, rad/s], ...
        >>> pose.shape, twist.shape, bool(np.isclose(np.linalg.norm(pose[3:]), 1.0))
        ((7,), (6,), True)
    """

    center: tuple[float, float, float] = (0.0, 0.0, 0.5)
    amplitude: tuple[float, float] = (0.15, 0.15)
    plane_rotation: ArrayLike = (0.0, 0.0, 0.0)
    rotation: ArrayLike = (0.0, 0.0, 0.0)
    angles: tuple[float, float] = (math.radians(15.0), math.radians(15.0))
    phase: float = 4.0
    name: str = "spatial-lemniscate"

    def __post_init__(self) -> None:
        """Validate the fields and keep the rotations as matrices."""
        c = np.asarray(self.center, dtype=float)
        a = np.asarray(self.amplitude, dtype=float)
        al = np.asarray(self.angles, dtype=float)
        for label, value, shape in (("center", c, (3,)), ("amplitude", a, (2,)),
                                    ("angles", al, (2,))):  # fmt: skip
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ParameterError(
                    f"SpatialLemniscate.{label} = {value.tolist()!r}: expected {shape[0]} finite "
                    "numbers"
                )
        if not math.isfinite(float(self.phase)):
            raise ParameterError(f"SpatialLemniscate.phase = {self.phase!r}: must be finite")
        object.__setattr__(self, "_c", c)
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_alpha", al)
        object.__setattr__(self, "_P", _rotation(self.plane_rotation, "plane_rotation"))
        object.__setattr__(self, "_R0", _rotation(self.rotation, "rotation"))
        in_plane = np.ascontiguousarray(self._P[:, :2] * a)  # type: ignore[attr-defined]
        object.__setattr__(self, "_in_plane", in_plane)

    def placement(self, t: float) -> pin.SE3:
        """The desired pose ``(R_d, p_d)`` at ``t`` [s] as ``pin.SE3``."""
        R, p, *_ = self._terms(t)
        return pin.SE3(R, p)

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        """``(pose (7,), V_d (6,), Vdot_d (6,))`` at ``t`` [s]: exact derivatives.

        The pose is ``[p_d; quaternion (x, y, z, w)]`` [m, 1]; the twist ``[v; w]`` [m/s,
        rad/s] and its rate [m/s^2, rad/s^2], world axes.
        """
        pose, twist, twist_dot = np.empty(7), np.empty(6), np.empty(6)
        spatial_lemniscate_into(
            float(t), float(self.phase), self._c, self._in_plane,  # type: ignore[attr-defined]
            self._alpha, self._R0, pose, twist, twist_dot, np.empty((3, 3)),  # type: ignore[attr-defined]
        )  # fmt: skip
        return pose, twist, twist_dot

    def _terms(self, t: float) -> tuple[Array, Array, Array, Array, Array, Array]:
        """``(R_d, p_d, v_d, a_d, w_d, wdot_d)`` at ``t`` [s], with NumPy and Pinocchio.

        The reference formulation of :meth:`evaluate`, which is one compiled call
        (:func:`~qbss_pin.control.spatial_kernels.spatial_lemniscate_into`).
        """
        t = float(t)
        rows = np.empty((3, 3))
        figure_eight_into(t, float(self.phase), False, 0.0, 0.0, 1.0, 1.0, rows)
        P, a = self._P, self._a  # type: ignore[attr-defined]
        in_plane = P[:, :2] * a  # (3, 2): the plane's axes times the amplitudes
        p = self._c + in_plane @ rows[0, :2]  # type: ignore[attr-defined]
        v = in_plane @ rows[1, :2]
        acc = in_plane @ rows[2, :2]
        a1, a2 = self._alpha  # type: ignore[attr-defined]
        th1, th1d, th1dd = a1 * math.sin(t), a1 * math.cos(t), -a1 * math.sin(t)
        th2 = a2 * math.sin(2.0 * t)
        th2d, th2dd = 2.0 * a2 * math.cos(2.0 * t), -4.0 * a2 * math.sin(2.0 * t)
        R0 = self._R0  # type: ignore[attr-defined]
        Rx = pin.utils.rotate("x", th1)
        R = R0 @ Rx @ pin.utils.rotate("y", th2)
        ey1 = Rx @ _EY
        w = R0 @ (th1d * _EX + th2d * ey1)
        wdot = R0 @ (th1dd * _EX + th2dd * ey1 + th1d * th2d * np.cross(_EX, ey1))
        return R, p, v, acc, w, wdot


class ConstantPlacement:
    """A desired pose held still: ``(pose (7,), 0 (6,), 0 (6,))`` at every time.

    Args:
        placement: The pose (``pin.SE3``, 4x4 matrix or ``[p, quaternion (x, y, z, w)]``).

    Examples:
        >>> import numpy as np, pinocchio as pin
        >>> from qbss_pin.control.spatial_trajectories import ConstantPlacement
        >>> pose, twist, _ = ConstantPlacement(pin.SE3.Identity()).evaluate(3.0)
        >>> pose.tolist(), bool(np.all(twist == 0.0))
        ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], True)
    """

    name = "constant-placement"

    def __init__(self, placement: pin.SE3 | ArrayLike) -> None:
        array = None if isinstance(placement, pin.SE3) else np.asarray(placement, dtype=float)
        if array is not None and array.shape == (7,):
            self._pose = placement_pose(pose_placement(array))
        else:
            self._pose = placement_pose(placement)
        self._zeros = np.zeros(6)

    def placement(self, t: float) -> pin.SE3:
        """The held pose as ``pin.SE3``."""
        return pose_placement(self._pose)

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        """``(pose (7,), V_d = 0, Vdot_d = 0)``; fresh arrays."""
        return self._pose.copy(), self._zeros.copy(), self._zeros.copy()
