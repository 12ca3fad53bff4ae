"""The rigid object of a spatial cell: mass, full 3x3 inertia, its Newton-Euler terms in SE(3).

Conventions (DESIGN section 12): world z up, gravity ``(0, 0, -g)``. The object frame's origin is
the centre of mass (a body whose reference point is elsewhere is described in a frame moved to
its centre of mass; the grasps are SE(3) offsets in that frame anyway). The object twist is
``V = [v; w]`` (6,): ``v`` the velocity of the origin, ``w`` the angular velocity, both in world
axes (Pinocchio's ``LOCAL_WORLD_ALIGNED``); its derivative ``Vdot = [a; wdot]`` is the classical
acceleration of the origin and the angular acceleration.

Newton-Euler at the centre of mass, world axes, with ``I_w = R I_b R^T``::

    M_o(R) Vdot + C_o(R, w) V + G_o = W        # W: the wrench applied on the object
    M_o = blkdiag(m I_3, I_w),   C_o = blkdiag(0, [w]x I_w),   G_o = (0, 0, m g, 0, 0, 0)

``C_o V = (0, w x I_w w)`` and, since ``d/dt I_w = [w]x I_w - I_w [w]x``,
``Mdot_o - 2 C_o = blkdiag(0, -([w]x I_w) + ([w]x I_w)^T)`` is skew-symmetric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]


def skew(vector: ArrayLike) -> Array:
    """The cross-product matrix ``[a]x`` (3x3) of a 3-vector: ``[a]x b = a x b``."""
    a0, a1, a2 = np.asarray(vector, dtype=float).reshape(3).tolist()
    return np.array([[0.0, -a2, a1], [a2, 0.0, -a0], [-a1, a0, 0.0]])


@checked_arguments
@dataclass(frozen=True)
class SpatialObject:
    """A rigid body carried by a spatial cell, centre of mass at the object frame origin.

    Attributes:
        mass: ``m_o`` [kg], > 0.
        inertia: Rotational inertia about the centre of mass in the object frame (3x3,
            symmetric positive definite, triangle inequality of principal moments) [kg m^2],
            as a nested tuple.
        size: Box edge lengths (x, y, z) [m], for the viewer (and the box constructor).

    Examples:
        >>> from qbss_pin.model.spatial_object import SpatialObject
        >>> box = SpatialObject.box(2.0, (0.4, 0.2, 0.1))  # 2 kg, 0.4 x 0.2 x 0.1 m
        >>> [round(box.inertia[k][k], 5) for k in range(3)]  # principal moments [kg m^2]
        [0.00833, 0.02833, 0.03333]
    """

    mass: float = 1.0
    inertia: tuple[tuple[float, float, float], ...] = field(
        default=((0.01, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.01))
    )
    size: tuple[float, float, float] = (0.2, 0.2, 0.2)

    def __post_init__(self) -> None:
        """Validate mass, inertia and size."""
        if isinstance(self.mass, bool) or not isinstance(self.mass, (int, float)):
            raise ParameterError(f"SpatialObject.mass = {self.mass!r}: expected a number [kg]")
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ParameterError(
                f"SpatialObject.mass = {self.mass!r} is out of range: must be finite and > 0 [kg]"
            )
        I_b = np.asarray(self.inertia, dtype=float)
        if I_b.shape != (3, 3) or not np.all(np.isfinite(I_b)):
            raise ParameterError(
                f"SpatialObject.inertia must be a finite 3x3 matrix [kg m^2], got {self.inertia!r}"
            )
        if not np.allclose(I_b, I_b.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(I_b).max())):
            raise ParameterError(f"SpatialObject.inertia must be symmetric, got {I_b.tolist()}")
        moments = np.linalg.eigvalsh(I_b)
        if moments[0] <= 0:
            raise ParameterError(
                f"SpatialObject.inertia must be positive definite; principal moments {moments}"
            )
        if moments[2] > moments[0] + moments[1] + 1e-12 * moments[2]:
            raise ParameterError(
                "SpatialObject.inertia violates the triangle inequality of a rigid body "
                f"(principal moments {moments.tolist()} [kg m^2])"
            )
        if len(self.size) != 3 or not all(math.isfinite(s) and s > 0 for s in self.size):
            raise ParameterError(
                f"SpatialObject.size = {self.size!r}: expected three finite edge lengths > 0 [m]"
            )
        object.__setattr__(self, "inertia", tuple(tuple(float(v) for v in row) for row in I_b))

    @classmethod
    def box(cls, mass: float, size: tuple[float, float, float]) -> SpatialObject:
        """A uniform box of ``mass`` [kg] and edge lengths ``size`` (x, y, z) [m]."""
        a, b, c = (float(s) for s in size)
        m = float(mass)
        diagonal = (
            m * (b * b + c * c) / 12.0,
            m * (a * a + c * c) / 12.0,
            m * (a * a + b * b) / 12.0,
        )
        inertia = tuple(tuple(diagonal[i] if i == j else 0.0 for j in range(3)) for i in range(3))
        return cls(mass=m, inertia=inertia, size=(a, b, c))

    def inertia_matrix(self) -> Array:
        """``I_b`` (3x3) about the centre of mass, object axes [kg m^2]."""
        return np.array(self.inertia, dtype=float)

    def mass_matrix(self, rotation: ArrayLike) -> Array:
        """``M_o = blkdiag(m I_3, R I_b R^T)`` (6x6) [kg, kg m^2] at object rotation ``R``."""
        R = np.asarray(rotation, dtype=float)
        out = np.zeros((6, 6))
        out[:3, :3] = self.mass * np.eye(3)
        out[3:, 3:] = R @ self.inertia_matrix() @ R.T
        return out

    def coriolis_matrix(self, rotation: ArrayLike, angular_velocity: ArrayLike) -> Array:
        """``C_o = blkdiag(0, [w]x I_w)`` (6x6) [kg m^2/s], so ``C_o V = (0, w x I_w w)``.

        Args:
            rotation: Object rotation ``R`` (3x3).
            angular_velocity: ``w`` in world axes (3,) [rad/s].
        """
        R = np.asarray(rotation, dtype=float)
        out = np.zeros((6, 6))
        out[3:, 3:] = skew(angular_velocity) @ (R @ self.inertia_matrix() @ R.T)
        return out

    def gravity_wrench(self, gravity: float = 9.81) -> Array:
        """``G_o = (0, 0, m g, 0, 0, 0)`` [N, N m]: the wrench that holds the object up."""
        return np.array([0.0, 0.0, self.mass * gravity, 0.0, 0.0, 0.0])
