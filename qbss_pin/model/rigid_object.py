"""The rigid object carried by the two arms (DESIGN section 2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments


@checked_arguments
@dataclass(frozen=True)
class RigidObject:
    """A planar rigid body with its centre of mass at the object frame origin.

    Object dynamics: ``M_o xdd_o + G_o = J_o^T F`` with ``M_o = diag(m, m, I_zz)``,
    ``G_o = (0, m g, 0)`` and ``C_o = 0``.

    Attributes:
        mass: ``m_o`` [kg], > 0.
        inertia: ``I_zz`` about the centre of mass [kg m^2], > 0.
        size: Box edge lengths (x, y, z) [m], used by the viewer only.

    Examples:
        >>> import qbss_pin as qp
        >>> box = qp.RigidObject.box(1.0, (0.5, 0.1, 0.05))  # 1 kg, 0.5 x 0.1 x 0.05 m
        >>> round(box.inertia, 5)  # I_zz = m (a^2 + b^2) / 12 [kg m^2]
        0.02167
    """

    mass: float = 1.0
    inertia: float = 1.0 * (0.5**2 + 0.1**2) / 12.0
    size: tuple[float, float, float] = (0.5, 0.1, 0.05)

    def __post_init__(self) -> None:
        """Validate mass, inertia and size."""
        for name in ("mass", "inertia"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"RigidObject.{name} = {value!r}: expected a number")
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(
                    f"RigidObject.{name} = {value!r} is out of range: must be finite and > 0"
                )
        if len(self.size) != 3 or not all(math.isfinite(s) and s > 0 for s in self.size):
            raise ParameterError(
                f"RigidObject.size = {self.size!r}: expected three finite edge lengths > 0 [m]"
            )

    @classmethod
    def box(cls, mass: float, size: tuple[float, float, float]) -> RigidObject:
        """A uniform box of ``mass`` [kg] and edge lengths ``size`` [m]."""
        a, b, _ = size
        return cls(mass=mass, inertia=mass * (a * a + b * b) / 12.0, size=size)

    def mass_matrix(self) -> NDArray[np.float64]:
        """``M_o = diag(m, m, I_zz)`` [kg, kg, kg m^2]."""
        return np.diag([self.mass, self.mass, self.inertia])

    def gravity_vector(self, gravity: float = 9.81) -> NDArray[np.float64]:
        """``G_o = (0, m g, 0)`` [N, N, N m] for gravity ``g`` [m/s^2] along ``-y``."""
        return np.array([0.0, self.mass * gravity, 0.0])
